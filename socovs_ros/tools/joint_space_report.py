"""docs/joint_space.md: the A255 cases run three ways, and how their arm placements were derived.

    python -m socovs_ros.tools.joint_space_report            # runs 5 cases x 3 ways, writes the page
    python -m socovs_ros.tools.joint_space_report --place    # prints the experiments' placements

The three ways: joint-space SOCO (the decision variable q̇), camera-twist SOCO with the ω_y mask whose
twist is executed by damped least squares (as a driver or MoveIt Servo would), and IBVS in joint space.
"""
import argparse
import os
import platform
import sys
from pathlib import Path

import numpy as np

from socovs_ros.core.pose import invert_transform, theta_u, transform, xyz_rpy_deg_from_transform
from socovs_ros.core.scenario import load_scenario
from socovs_ros.tools.sim_cli import simulate

ROOT = Path(__file__).resolve().parents[2]
CASES = ('a255_exp1_translation', 'a255_exp2_pitch', 'a255_exp3_rot60', 'a255_border_rot90',
         'a255_border_rot90_far')
#: the paper's experiments the first three are placed from
PAPER_CASES = {'a255_exp1_translation': 'exp1_translation', 'a255_exp2_pitch': 'exp2_pitch',
               'a255_exp3_rot60': 'exp3_rot60'}
WAYS = (('joint-space SOCO', ['controller.space=joint'], None, 'joint'),
        ('camera-twist SOCO (ω_y mask, DLS)', ['controller.space=camera'], None, 'camera'),
        ('IBVS (joint space, DLS)', [], 'ibvs', 'ibvs'))
#: the cases whose figures (joint and camera space) the page shows
FIGURE_CASES = ('a255_exp2_pitch', 'a255_border_rot90', 'a255_border_rot90_far')
#: where the experiments' target lies in front of the base (m), the camera looking vertically down
TARGET_IN_FRONT = 0.35


def run_all():
    """{case: [(label, tag, result)]} for every case and way."""
    runs = {}
    for case in CASES:
        path = ROOT / 'config' / 'cases' / f'{case}.yaml'
        runs[case] = [(label, tag, simulate(load_scenario(path, overrides), method), load_scenario(path))
                      for label, overrides, method, tag in WAYS]
    return runs


def _row(label, metrics) -> str:
    m = metrics
    cone = '–' if m['error_cone_violations'] is None else \
        f'{m["error_cone_violations"]} / {m["steps"]} (max +{max(m["max_error_cone_excess"], 0.0):.1e})'
    bounds = {None: '', False: ' (bounds held)', True: ' (bounds VIOLATED)'}[m['visibility_violated']]
    return (f'| {label} | {m["status"]} | {m["steps"]} | {m["min_image_margin_px"]:.1f}{bounds} | {cone} | '
            f'{100 * m["max_twist_mismatch"]:.2f}% | {m["min_joint_margin"]:+.4f} | '
            f'{m["max_joint_speed_ratio"]:.3f} | {m["camera_path_m"] * 1000:.1f} | '
            f'{m["feature_path_px_mean"]:.0f} | {m["max_retreat_m"] * 1000:.1f} |')


def write_page(runs, out: Path, figures: Path) -> None:
    from socovs_ros.tools.plots import JointRecord, plot_trajectory
    figures.mkdir(parents=True, exist_ok=True)
    machine = (f'{platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, '
               f'{platform.platform()} (Debian 12 VM)')
    lines = [PAGE_HEAD.format(machine=machine), '']
    for case, entries in runs.items():
        lines += [f'### {case}', '',
                  '| way | status | ticks | min image margin px | cone (3.17) violated, executed | '
                  'max twist mismatch | min joint margin rad | max abs(q̇)/limit | camera path mm | '
                  'feature path px | retreat mm |', '|---|---|---|---|---|---|---|---|---|---|---|']
        lines += [_row(label, result.metrics) for label, _, result, _ in entries]
        pictures = []
        for label, tag, result, scenario in entries[:2] if case in FIGURE_CASES else ():
            joints = JointRecord(result.joint_positions, result.joint_velocities, scenario.robot.model,
                                 scenario.controller.joint_limit_margin)
            path = plot_trajectory(result.trajectory, figures, f'{case} {tag}', joints)[0]
            pictures.append(f'![{case} {tag}]({path.relative_to(out.parent).as_posix()})')
        lines += ['', *pictures, '']
    lines.append(PAGE_TAIL)
    out.write_text('\n'.join(lines) + '\n')


def placements() -> dict:
    """{case: (T_base_target, desired joints, initial joints, missed mm, missed deg)} of the experiments:
    the camera vertically down at the desired pose, its x axis along the pitch axes (tangential), the
    target TARGET_IN_FRONT m in front; the joints by least squares on the arm."""
    from scipy.optimize import least_squares
    found = {}
    for case, paper in PAPER_CASES.items():
        arm = load_scenario(ROOT / 'config' / 'cases' / f'{case}.yaml').robot
        paper_case = load_scenario(ROOT / 'config' / 'cases' / f'{paper}.yaml')
        desired = paper_case.desired_pose
        p = np.array([TARGET_IN_FRONT, 0.0, 0.2])
        for _ in range(50):                      # fixed point: the target centre at (x, 0, 0)
            radial = np.array([p[0], p[1], 0.0]) / np.hypot(p[0], p[1])
            x, z = np.cross([0.0, 0.0, 1.0], radial), np.array([0.0, 0.0, -1.0])
            T_base_target = transform(np.column_stack((x, np.cross(z, x), z)), p) @ invert_transform(desired)
            p = p - (T_base_target[:3, 3] - [TARGET_IN_FRONT, 0.0, 0.0])

        def reach(T_goal, q0):
            def residual(q):
                T = arm.model.forward(q)
                return np.concatenate((T[:3, 3] - T_goal[:3, 3], 0.2 * theta_u(T_goal[:3, :3].T @ T[:3, :3])))
            fit = least_squares(residual, q0, xtol=1e-15, ftol=1e-15, gtol=1e-15)
            angle = float(np.degrees(np.linalg.norm(fit.fun[3:]) / 0.2))
            return fit.x, float(np.abs(fit.fun[:3]).max()) * 1000, angle

        q_desired, _, _ = reach(T_base_target @ desired, np.array([0.0, 0.7, 0.1, 0.8, 1.5]))
        q0, millimetres, degrees = reach(T_base_target @ paper_case.initial_pose, q_desired)
        found[case] = (T_base_target, q_desired, q0, millimetres, degrees)
    return found


def placements_text(found: dict) -> str:
    """The placements as the case files write them."""
    lines = []
    for case, (T_base_target, q_desired, q0, millimetres, degrees) in found.items():
        xyz, rpy = xyz_rpy_deg_from_transform(T_base_target)
        lines += [f'{case}:',
                  f'  target_in_base: {{xyz: [{", ".join(f"{v:.6f}" for v in xyz)}], '
                  f'rpy_deg: [{", ".join(f"{v:.4f}" for v in rpy)}]}}',
                  f'  desired joints: {np.round(q_desired, 5).tolist()}',
                  f'  initial_joints: {np.round(q0, 5).tolist()}  (the paper\'s initial pose missed by '
                  f'{millimetres:.3f} mm, {degrees:.3f} deg)']
    return '\n'.join(lines)


PAGE_HEAD = """# The CRS-A255 in joint space (issue 8)

Generated by `python -m socovs_ros.tools.joint_space_report` (about 30 s; noise-free simulations:
the numbers do not depend on the machine's speed); produced on: {machine}.

The A255 has five joints, so the camera twists it can make are the range of its camera Jacobian J(q), a
5-dimensional subspace. Camera-space SOCO plans a twist with ω_y held at 0 (the mask of
`config/crs_a255.yaml`) and a driver executes its least-squares approximation J J⁺ v; joint-space SOCO
plans q̇ with v = J(q) q̇ substituted into (3.17)-(3.22), the joint speed box and the joint position
limits over the tick as constraints (`socovs_ros/core/soco.py`, `core/robot.py`).

Each case is run three ways (`socovs-sim <case> --set controller.space=joint|camera`, `--method ibvs`):
the camera is carried by the arm (`config/robots/crs_a255.urdf`, joints integrated exactly), the pose is
estimated from the image by solvePnP as in every simulation. Columns: the smallest distance of a TRUE
image point to the image border over the run (and whether the bounds of (3.22) held where the case
sets them); the ticks on which the EXECUTED twist leaves the error-reduction cone (3.17) in the
controller's own linear model by more than 1e-5 (the largest excess of ‖E + J v Δt‖/‖E‖ over λ); the
largest ‖planned − executed‖/‖planned‖ camera twist; the smallest distance of a joint to its range
(rad; negative: passed it); the largest |q̇|/speed limit; the camera and mean feature paths; the retreat.

## Cases

- `a255_exp1_translation`, `a255_exp2_pitch`, `a255_exp3_rot60`: the paper's three experiments (camera,
  target, desired pose and controller of `exp*.yaml`). At the desired pose the camera looks vertically
  down, its x axis along the arm's pitch axes, so the twist the arm cannot make there is about ω_y: the
  mask is the best axis-aligned approximation. The target then lies 0.35 m in front of the base,
  tilted about 3° as the paper's desired pose implies; the initial joints are the arm pose nearest to
  the paper's initial pose (`--place` prints the derivation; Experiment 2 misses it by 0.12°, the others
  reach it).
- `a255_border_rot90`: a 90° rotation about the optical axis with the points 4 px inside the 10..470 px
  bounds at the start (as the paper's Case 2), the camera 0.30 m from an 80 mm square on the table
  0.40 m in front of the base, tilted 30° from the vertical: there the arm's range is not {{ω_y = 0}}.
  `a255_border_rot90_far`: the same 0.45 m in front, where the shoulder has twice the room (0.37 rad
  above its lower limit at the desired pose instead of 0.19).

## Scenario format: the `robot:` section

```yaml
robot:
  model: ../robots/crs_a255.urdf      # relative to the scenario file, or a path
  base_link: base_link                # default base_link
  tip_link: tool0                     # default tool0
  hand_eye: {{xyz: [0.0, 0.0, 0.05], rpy_deg: [0.0, 0.0, 0.0]}}     # camera optical frame in tip_link
  target_in_base: {{xyz: [0.35, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}}  # target frame in base_link
  initial_joints: [0.0, 0.6, -0.1, 1.0, 1.5]                      # rad (m); replaces initial_pose
controller: {{method: soco, space: joint, joint_limit_margin: 0.02}}   # space: joint (default with a
                                                                     # robot) | camera; margin rad (m)
```

`desired_pose` stays the camera in the target frame. The URDF is read with the standard library's XML
parser (`core/robot.py`): the chain base_link → tip_link, fixed joints folded in, origin xyz/rpy, axis,
`<limit lower upper velocity>`; a loop, a missing link, a floating or planar joint, a joint without
limits (other than `continuous`) is refused with one line. A malformed `robot:` section gets the usual
one line naming the field and `socovs-sim` exits 2. In camera space with a robot the planned twist is
executed by damped least squares, scaled into the joint speed box; the run stops with `joint_limit` when
a joint passes its range. `socovs-sim --json` adds `space`, `min_joint_margin`, `joint_limits_violated`,
`max_joint_speed_ratio`, `max_twist_mismatch`, `error_cone_violations`, `max_error_cone_excess`; `--plot`
adds the joint trajectories within their limits and the joint speeds.

## Results
"""

PAGE_TAIL = """## What it shows

- **Joint-space SOCO** converges in all five cases with every true image point inside the image (and
  the bounds of the border case), every joint inside its range less the 0.02 rad margin, and the error
  cone (3.17) holding on every tick for the motion executed: planned and executed are the same twist.
- **Border case**: the retreat the rotation needs pulls the shoulder back towards its lower limit.
  Joint-space SOCO holds the shoulder at the margin (min joint margin +0.0200) and converges through the
  other joints; the camera-twist version, executed by damped least squares, drives the shoulder past its
  range (−0.013 rad) within 12 ticks, and IBVS stops at tick 4 with `joint_limit` before passing it.
- **Border case, farther out**: joint-space SOCO's own plan (it turns about ω_y where the tilted arm
  does, see the figure) never comes within 0.1 rad of a limit (min joint margin +0.103); the masked
  twist, executed, still drives the shoulder past its range (−0.003 rad) after 36 ticks, with a 6.9%
  twist mismatch; IBVS stops with `joint_limit` at tick 6.
- **Experiment 2** (a 5° rotation with translations): the masked twist is not in the arm's range; its
  execution misses the plan by up to 3.2% and leaves the cone on most ticks (by up to 1e-3 of λ). Both
  converge; the visibility margins are the same to 0.1 px.
- **Experiments 1 and 3**: the camera-twist version is NOT measurably worse. A pure translation needs
  no rotation (mismatch 3e-6); Experiment 3's rotation is about the optical axis, which the tool roll
  makes: 0.6% mismatch, a few ticks just outside the cone (5e-5), the same ticks and paths.
- IBVS in joint space converges on the three experiments in fewer ticks (its gain is per tick) and
  stops with `joint_limit` on the border case.

Through ROS: `mock_camera_robot` with an arm scenario (`scenario: a255_exp3_rot60`) is a kinematic arm:
`joint_states`, joint velocities on `forward_velocity_controller/commands` (held until the next, zero
after `command_timeout`, each joint stopped at its limit), twists executed by damped least squares, its
model replaceable by a URDF on `robot_description`. `visual_servo_controller` does not yet publish joint
velocities (issue 8's controller-node part is not done).

The A255 geometry and joint ranges are nominal (see the URDF's comment): the border case's outcome
depends on the shoulder's lower limit (−10° here).

## Speed

`python -m bench.run_all bench.bench_joint_space`: forward kinematics + camera Jacobian of the 5-joint
chain, and the joint-space SOCO tick against the camera-space tick on the same measurements (see
docs/benchmarks.md for the numbers).
"""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog='joint_space_report', description=__doc__.splitlines()[0])
    parser.add_argument('--place', action='store_true', help="print the experiments' placements and exit")
    parser.add_argument('--out', default=str(ROOT / 'docs' / 'joint_space.md'))
    args = parser.parse_args(argv)
    if args.place:
        print(placements_text(placements()))
        return 0
    out = Path(args.out)
    write_page(run_all(), out, out.parent / 'figures' / 'joint_space')
    print(f'wrote {out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
