"""docs/reproduction.md: the Markdown of socovs-compare, its fixed sections and the paper's figures.

Written deterministically: same code, same cases, same machine -> same bytes (no dates, no timings).
"""
import os
import platform
from pathlib import Path

from socovs_ros.core.pose import xyz_rpy_deg_from_transform
from socovs_ros.tools.paper_claims import CASE_NAMES, PAPER_ALPHAS, Runs, bounds_text, joined

#: The paper's figures of runs: (case, method, figure).
FIGURES = (('case1_general', 'soco', 'Fig. 4'), ('case1_general', 'ibvs', 'Fig. 5'),
           ('case1_general', 'pbvs', 'Fig. 6'), ('case2_rot90_border', 'soco', 'Fig. 7'),
           ('case3_rot180', 'soco', 'Fig. 8'), ('case3_rot180', 'ibvs', 'Fig. 9'),
           ('case3_rot180', 'pbvs', 'Fig. 10'), ('case4_rot180_border', 'soco', 'Fig. 11'),
           ('case5_ibvs_local_minimum', 'ibvs', 'Fig. 12'), ('case5_ibvs_local_minimum', 'pbvs', 'Fig. 13'),
           ('case5_ibvs_local_minimum', 'soco', 'Fig. 14'), ('case6_noncoplanar', 'soco', 'Fig. 15'),
           ('case7_noisy_miscalibrated', 'soco', 'Fig. 16'), ('case8_noisy_translation', 'soco', 'Fig. 17'),
           ('exp1_translation', 'soco', 'Fig. 19'), ('exp2_pitch', 'soco', 'Fig. 20'),
           ('exp3_rot60', 'soco', 'Fig. 21'), ('exp3_rot60', 'ibvs', 'Fig. 22'),
           ('exp3_rot60', 'pbvs', 'Fig. 23'))


def machine() -> str:
    """The OS, CPU and Python the numbers come from."""
    try:
        system = platform.freedesktop_os_release()['PRETTY_NAME']
    except (OSError, KeyError):
        system = f'{platform.system()} {platform.release()}'
    return f'{system}, {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}'


CASE_NOTES = {
    'case1_general': 'translation and rotation; all three methods converge inside the image',
    'case2_rot90_border': '90° about the optical axis, points 1 px inside the bounds 10-500 px',
    'case3_rot180': '179° about the optical axis (180° is a tie between both turning directions)',
    'case4_rot180_border': '179° about the optical axis, points 1 px inside the bounds 10-500 px',
    'case5_ibvs_local_minimum': 'first IBVS stall of the seeded sweep (tilted desired view), rounded',
    'case6_noncoplanar': "90° about the optical axis, the paper's non-coplanar points",
    'case7_noisy_miscalibrated': "Case 1 with ±2 px noise and the paper's miscalibrated intrinsics",
    'case8_noisy_translation': '1 m along the optical axis with the noise and miscalibration of Case 7',
    'exp1_translation': "the paper's pure translation, z sign flipped (the camera moves forward)",
    'exp2_pitch': '40 mm along y and 5°: applied about the camera x axis (see below)',
    'exp3_rot60': "60° about the optical axis, the paper's Case 3 desired pose",
}

ALPHA_NOTE = """α weights the camera-path distance τ_c (pose units: metres and radians) against the
image-path distance τ_s, which this implementation measures in pixels (eq. (5.1), a pixels per pose
unit ratio, gives α = {auto:.0f} for Case 1). The paper's values α ∈ {{0.01, 0.1, 1, 10}} only span
the IBVS-to-PBVS range if its feature distances were in normalised image coordinates (the unit of the
visual-servoing toolbox it used), i.e. {scale:g} times smaller than pixels here; in pixels they all sit
at the IBVS end. Both are listed; the figure shows the paper's values times f = {scale:g} px."""


def pose_text(T) -> str:
    xyz, rpy = xyz_rpy_deg_from_transform(T)
    return f'xyz [{joined(xyz + 0.0, ".4g")}] m, rpy [{joined(rpy + 0.0, ".5g")}]°'


def metrics_table(table) -> list:
    """The table of every case and method: {case: {method: SimulationResult}} -> Markdown lines."""
    lines = ['| case | method | status | ticks | final error px / mm / ° | camera path m (straight) | '
             'image path px (straight) | retreat m | min margin px | bounds | max v m/s | max ω rad/s | α |',
             '|---|---|---|---:|---|---|---|---:|---:|---|---:|---:|---:|']
    for case, by_method in table.items():
        for method, result in by_method.items():
            m = result.metrics
            alpha = '-' if m['alpha'] is None else f'{m["alpha"]:.1f}'
            lines.append(
                f'| {case} | {method} | {m["status"]} | {m["steps"]} | {m["final_feature_error_px"]:.2f} / '
                f'{m["final_position_error_m"] * 1000:.1f} / {m["final_rotation_error_deg"]:.2f} | '
                f'{m["camera_path_m"]:.3f} ({m["camera_straight_m"]:.3f}) | '
                f'{m["feature_path_px_mean"]:.1f} ({m["feature_straight_px_mean"]:.1f}) | '
                f'{m["max_retreat_m"]:.3f} | {m["min_image_margin_px"]:.1f} | {bounds_text(m)} | '
                f'{m["max_linear_speed"]:.3f} | {m["max_angular_speed"]:.3f} | {alpha} |')
    return lines


def write_figures(runs: Runs, figures_dir: Path) -> None:
    """The paper's figures of runs and of the α sweep (PNGs in figures_dir, overwritten)."""
    from socovs_ros.tools.plots import plot_alpha_sweep, plot_trajectory
    for case, method, _ in FIGURES:
        plot_trajectory(runs.get(case, method).trajectory, figures_dir, f'{case} {method}')
    alphas = [a * runs.alpha_scale() for a in PAPER_ALPHAS]
    plot_alpha_sweep([runs.get('case1_general', 'soco', alpha=a).trajectory for a in alphas],
                     [f'α = {a:g}' for a in alphas], figures_dir / 'alpha_sweep_case1.png',
                     'Case 1, SOCO: image (top) and camera (bottom) paths')


def document(runs: Runs, claims, figures: str) -> str:
    """The Markdown of docs/reproduction.md: every case and method, the claims, the α and λ sweeps."""
    out = HEADER.format(machine=machine()).splitlines()
    for name in CASE_NAMES:
        s = runs.scenario(name)
        bounds = '-' if s.image_bounds is None else f'{s.image_bounds[0]:g}-{s.image_bounds[2]:g} px'
        out.append(f'| {name} | {pose_text(s.desired_pose)} | {pose_text(s.initial_pose)} | {s.noise_px:g} | '
                   f'{bounds} | {CASE_NOTES[name]} |')
    out += CLAIMS_INTRO.splitlines()
    out += [f'| {c.where} | {c.claim} | {c.measured} | {"yes" if c.reproduced else "**no**"} |'
            for c in claims]
    out += ['', f'{sum(c.reproduced for c in claims)} of {len(claims)} claims reproduced.']
    table = runs.every_case()
    failed = [f'- {case} {method}: {r.reason}' for case, by_method in table.items()
              for method, r in by_method.items() if r.status == 'solver_failed']
    out += ['', 'Runs stopped by the pose estimator or the solver (not by the servo behaviour):', '']
    out += failed or ['- none']
    out += TABLE_INTRO.splitlines() + metrics_table(table)
    auto = runs.metrics('case1_general', 'soco')['alpha']
    out += ['', '## Figs. 2-3: the weight α (Case 1, SOCO)', '']
    out += ALPHA_NOTE.format(auto=auto, scale=runs.alpha_scale()).splitlines()
    out += ['', '| α | status | ticks | camera path m | mean image path px | retreat m | min margin px |',
            '|---:|---|---:|---:|---:|---:|---:|']
    for alpha, result in sorted(runs.alpha_sweep().items()):
        m = result.metrics
        out.append(f'| {alpha:g} | {m["status"]} | {m["steps"]} | {m["camera_path_m"]:.3f} | '
                   f'{m["feature_path_px_mean"]:.1f} | {m["max_retreat_m"]:.3f} | '
                   f'{m["min_image_margin_px"]:.1f} |')
    out += ['', f'![alpha sweep]({figures}/alpha_sweep_case1.png)', '',
            '## λ: speed of convergence (Case 1, SOCO)', '',
            '| λ | status | ticks | camera path m | mean image path px |', '|---:|---|---:|---:|---:|']
    for lam, result in runs.lambda_sweep().items():
        m = result.metrics
        out.append(f'| {lam:g} | {m["status"]} | {m["steps"]} | {m["camera_path_m"]:.3f} | '
                   f'{m["feature_path_px_mean"]:.1f} |')
    out += ['', 'λ bounds the error decrease per tick, so it sets a number of ticks, not of seconds.', '']
    out += STATIC_SECTIONS.splitlines() + ['', '## Figures', '']
    out += [f'- {figure} ({case}, {method}): ![{case} {method}]({figures}/{case}_{method}.png)'
            for case, method, figure in FIGURES]
    return '\n'.join(out) + '\n'


HEADER = """# Reproducing the paper: SOCO visual servoing vs. IBVS and PBVS

Generated by `.venv/bin/socovs-compare` (it writes this file and `docs/figures/`; about 2 minutes) on
{machine}. Every number below comes from that command: rerun it to check them. One run:
`.venv/bin/socovs-sim config/cases/<case>.yaml --method soco|ibvs|pbvs --json out.json --plot out/`.
Solver timings vary from run to run and are not here: see `make bench`.

## How the simulation works

- The true camera projects the target points; uniform noise in [-noise_px, +noise_px] is added to every
  coordinate (seeded) and the controller sees those points. Its depths and camera pose come from
  solvePnP (`vision.pose_estimation.estimate_pose`) of the noisy points through the intrinsics the
  controller *believes* (`controller_camera`), so noise and calibration errors reach PBVS and SOCO as in
  the paper.
- Teaching by showing: s* is what the true camera sees at the desired pose (noise-free); P* and Z* are
  estimated from s* with the believed intrinsics, exactly like the current pose and depths.
- The commanded twist moves the true camera by exact rigid-body integration over Δt.
- Poses are in the target frame, the camera looking along its z axis (θ stays far from ±90°).
- A run stops when every convergence threshold holds for the true, noise-free state (`converged`), when
  a point leaves the true image (`features_lost`) or goes behind the camera (`behind_camera`), when the
  camera is 20x its start distance away (`diverged`), when pose estimation or 5 controller ticks in a
  row fail (`solver_failed`), or after max_steps.
- Controllers: SOCO with α of eq. (5.1) at the first tick and the feature error weighted 1/f inside the
  cone (3.17); IBVS v = -(gain/Δt)·L⁺e with L at the current features and estimated depths; PBVS on the
  roll-pitch-yaw error (2.4) through G_c⁻¹. Gains are per tick: 0.125 in simulation, 0.075 in the
  experiments, as in the paper.

## The cases

The paper gives no initial poses for its simulations; each file in `config/cases/` says in comments how
its poses were chosen.

| case | desired pose (target frame) | initial pose (target frame) | noise px | bounds | why |
|---|---|---|---:|---|---|"""

CLAIMS_INTRO = """
How the poses of Cases 2, 4 and 6 were chosen so that they also run through ROS (`make demo`, where a
tracker measures rendered dots):
- Case 6: from the goal's distance (1.5 m) the 90° turn takes the point at z = -0.1 m (1.4 m from the
  camera, 252 px from the image centre) on a circle that passes 3.5 px from the border (SOCO and PBVS),
  where no dot is whole. Starting 0.3 m further back keeps the image path 26 px inside the image
  (1.6 m: 12 px, 1.7 m: 19 px; socovs-sim, SOCO), with room for the loop's latency; SOCO, IBVS and
  PBVS all still converge.
- Cases 2 and 4: the initial points sit 1 px inside the 10-500 px bounds (Case 2 at 1.025 m, Case 4
  turned by 179° at 1.042 m; the camera 1 mm off the axis so that the square is centred on the bounds,
  which are not centred on the principal point). Constraint (3.22) predicts one tick ahead, but through
  ROS a command acts until the image it causes has been answered: from 18 px of room the points
  overshot to 3.5 px from the border and were lost; with 1 px of room SOCO retreats from the first
  tick. The dots are 10 mm (`target:`; the paper's points have no size): 6.9-9.8 px at every distance
  of the runs, whole and measurable with their centre 10 px inside the image.

Convergence thresholds: 0.5 px, 1 mm, 0.1° (experiments 0.5 px, 0.5 mm, 0.1°). Cases 7-8 (±2 px noise):
2 px, 2 cm, 1°, about the steady-state jitter of the true pose of IBVS under that noise (with four points
±0.25 m at 1.5 m a sideways translation and a tilt nearly cancel in the image).

## The paper's claims

| where | claim | measured | reproduced |
|---|---|---|---|"""

TABLE_INTRO = """
## Every case and method

Final error: largest distance of a point to its desired position, camera position and rotation errors.
Paths: length of the camera centre's path (of the straight line to the desired pose); mean length of a
point's image path (of its straight segment). Retreat: largest excess of the camera-to-target distance
over the larger of its start and desired values. Margin: smallest signed distance of a point to the true
image border (negative: outside). α: the resolved eq. (5.1) value (SOCO).
"""


STATIC_SECTIONS = """## Case 5: searching for an IBVS local minimum

`socovs-compare --search-case5` runs classical IBVS from seeded random camera poses looking at the
target (distance, tilt, azimuth, aim point and rotation about the optical axis drawn uniformly) and
counts the runs that end with zero velocity and image error left; it writes `docs/case5_search.md`
(about 1.5 minutes). With the fronto-parallel desired pose of Cases 1-4 it found no stall (the failures
are points lost or a retreat near 180° rotations); with tilted desired views (the camera looking at the
target from the side) IBVS with the current L, the shipped default, stalls in about one run in five,
with L^T e = 0 at the stall for the true depths: real local minima, not pose-estimation artefacts.
Case 5 is the first stall of that sweep, its poses rounded (it still stalls). The desired-L and mean-L
variants are swept the same way.

## Experimental cases: decisions

- Desired pose: the paper's (x, y, z, φ, θ, ψ) in the object frame with its angle order [φ yaw, θ pitch,
  ψ roll], i.e. rpy_deg = [ψ, θ, φ] = [179.73, -3.06, -1.36]: the camera about 180 mm above the target,
  looking down at it (its optical axis along the target's -z).
- Initial poses "in the desired camera frame": `initial_pose_in_desired`, the last angle about the
  optical axis (Case 3's text: "rotational motion ... around the optical axis of 60°").
- Sign of z: with z = +65/+75/+60 mm along the desired optical axis the camera would start 60-75 mm
  *closer* to the target, two or more dots would start outside the 640x480 image, and the camera would
  move backwards; the text has it move forward ("forward motion of the camera"). So z is negative: the
  camera starts farther away, every dot starts inside the image.
- Experiment 2 (10, 40, 75, 0, 5, 0): with the 5° about the camera y axis the target starts outside the
  image for either sign of z (the 40 mm offset along y moves it 220 px vertically). The 5° is applied
  about the camera x axis instead, the nodding rotation that brings the target back into view (the
  paper says the pitch is limited "due to features visibility"). This is a deviation from the literal
  reading, recorded in `config/cases/exp2_pitch.yaml`.
- Δt = 0.2 s (the paper's SOCO rate); the classical laws ran at 30 ms in the paper, but their gain is
  per tick, so their number of ticks does not depend on Δt (`--set controller.rate_hz=33.3` for their
  time axis).
- Dots: 3.5, 4, 4.5 and 5 mm, black on white: about 27-39 px across at 180 mm, 20-28 px at the start.

## Scenario file format

```yaml
name: case3_rot180
camera: {width: 512, height: 512, fx: 1000.0, fy: 1000.0, cx: 256.0, cy: 256.0}  # true camera
#   (+ optional distortion: [k1, k2, p1, p2, k3], plumb_bob)
controller_camera: {fx: 850.0, fy: 1150.0, cx: 230.0, cy: 276.0}   # optional: the controller's belief
target_points: [[0.25, -0.25, 0.0], [0.25, 0.25, 0.0], [-0.25, 0.25, 0.0], [-0.25, -0.25, 0.0]]  # m
desired_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 0.0]}    # camera in the target frame
initial_pose: {xyz: [0.0, 0.0, -1.5], rpy_deg: [0.0, 0.0, 179.0]}  # or initial_pose_in_desired: {...}
max_steps: 3000          # default 3000
noise_px: 0.0            # uniform in [-noise_px, +noise_px] on every coordinate (default 0)
seed: 0
controller:              # the controller node's parameters, same names, types and ranges (docs/parameters.md)
  method: soco           # soco | ibvs | pbvs
  rate_hz: 10.0          # Δt = 1/rate_hz (default 10)
  lambda: 0.99
  gain: 0.125
  alpha: -1.0            # -1: automatic, eq. (5.1)
  image_bounds: [10.0, 10.0, 500.0, 500.0]   # optional visibility constraint (3.22), inside the image
  linear_velocity_limit: 0.5                 # optional, per axis, m/s (3.23); unset: no limit
  angular_velocity_limit: 1.0                # optional, per axis, rad/s
  converged_feature_px: 0.5                  # the thresholds on the true state (defaults 0.5, 0.001, 0.1)
#   also: convergence_time_constant, feature_weight (0: 1/f), depth_mode (current | desired | mean),
#   pbvs_rotation (rpy | theta_u), axis_mask (6 booleans [vx, vy, vz, wx, wy, wz]), space,
#   joint_limit_margin, uncertainty_focal_rel, _principal_px, _depth_rel, _noise_px, _latency_s
target: {dot_diameter: 0.03, polarity: dark_on_light}    # optional hints for the rendered mock camera
#   (or dot_diameters: one per point, metres; polarity: dark_on_light | light_on_dark)
```

rpy_deg = [roll, pitch, yaw] with R = Rz(yaw)·Ry(pitch)·Rx(roll); `initial_pose_in_desired` is expressed
in the desired camera frame. A malformed file (missing or mistyped key, unknown key, λ outside (0, 1),
fewer than 3 or collinear points, a point behind the camera or outside the image at the initial or
desired pose) is refused with one line naming the field; `socovs-sim` exits 2 with that line.
`--set key.sub=value` overrides any field with a YAML value (`--set controller.alpha=10`). A controller
key that is not the node's is refused with the nearest name (`controller.lamda: unknown key; did you
mean 'lambda'?`)."""
