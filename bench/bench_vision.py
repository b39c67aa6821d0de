"""Cost and accuracy of the vision front end (`python -m bench.run_all bench.bench_vision`).

Speed: the same rendered frames (the paper's 4-dot target seen by the Firefly MV, tilted up to 30°,
noise σ 3 grey levels, a 30 % lighting gradient) go through every contender, frame by frame, so a
change of the machine's load hits all of them alike. Each call is timed with time.perf_counter and
gets a fresh copy of the frame (as a ROS node gets one from its message: in memory, none left in the
cache by the call before). The contenders:
- baseline: cv2.threshold (Otsu) + cv2.findContours + cv2.moments of every contour on the whole
  frame: pixel-level centroids of every blob, no shape test, no background model, no order, no pose;
- full detection + pose: `DotTracker.process` with no prior (adaptive threshold on the whole frame,
  shape filters, sub-pixel centroids on the background-subtracted patches, order by size, pose,
  perspective-bias correction);
- tracking: the same tracker on the frames in sequence, so every frame is measured in windows around
  the predicted dots (only their pixels are read), then the bias correction and the pose refinement;
- of which the pose: `refine_pose` alone on the tracked points from the previous frame's pose (the
  tracker's pose step without the bias correction);
- render: the renderer's cost per frame (the mock camera's).
At 640x480 and at 1280x1024 (the same camera scaled by 2). Targets: tracking median <= 1.5x the
baseline's, full detection median <= 3 ms at 640x480.

Clutter: full detection and tracking on cluttered renders of the same poses (the print's edge, digits,
a logo, a second target, all of `vision.conditions`) against the clean ones, frame by frame in one
run; target: every cluttered median <= 1.3x the clean one (CPU time).

Accuracy: RMS error of the centres against the renderer's ground truth (the projected dot centres),
raw centroids (ellipse centres) and with the perspective bias removed, by tilt and distance; and the
pose error at 0.2-1.5 m.
"""
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import invert_transform, theta_u, transform_from_xyz_rpy_deg
from socovs_ros.vision.conditions import CLEAN, CONDITIONS, FIREFLY, path, target_of
from socovs_ros.vision.pose_estimation import refine_pose
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.target import DotTarget, load_target
from socovs_ros.vision.tracker import DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FRAMES = 300
OPTIONS = replace(CLEAN, seed=0)
TRACKING_RATIO_TARGET = 1.5
FULL_DETECTION_TARGET_MS = 3.0
CLUTTER_RATIO_TARGET = 1.3
CLUTTERED = ('print edge 0.5 d', 'print edge 1 d, light on dark', 'digits 0.5 d', 'logo 1 d',
             'second target 1 d', 'edge 1 d + digits + JPEG 60 + vignetting')


def baseline(image: np.ndarray):
    """Plain centroids: Otsu threshold, external contours, their moments."""
    _, binary = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    moments = [cv2.moments(c) for c in contours]
    return [(m['m10'] / m['m00'], m['m01'] / m['m00']) for m in moments if m['m00'] > 0]


def timed(call, data: np.ndarray, *args) -> tuple:
    """(wall-clock ms, CPU ms of the process, result) of call(copy of data, *args): every timed call
    starts from data freshly copied into memory (as a ROS node's frame from its message), none from
    a frame left in the cache by the call before. CPU time leaves out the waits for a core that the
    other jobs on a shared machine add to the wall-clock time."""
    data = data.copy()
    wall, cpu = time.perf_counter(), time.process_time()
    result = call(data, *args)
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3, result


def speed(camera: PinholeCamera, target: DotTarget, frames: int) -> dict:
    """{contender: (wall median, wall p99, CPU median) ms}, and the frames on which the tracker failed."""
    poses = list(path(frames))
    rendered = [render_target(camera, target, T, OPTIONS) for T in poses]
    fresh, tracker = DotTracker(target, camera), DotTracker(target, camera)
    times = {name: ([], []) for name in ('baseline', 'full', 'tracking', 'pose', 'render')}

    def record(name: str, timing: tuple):
        times[name][0].append(timing[0])
        times[name][1].append(timing[1])
        return timing[2]

    failures, previous = 0, None
    for frame, T in zip(rendered, poses):
        fresh.reset()
        record('baseline', timed(baseline, frame.image))
        full = record('full', timed(fresh.process, frame.image))
        tracked = record('tracking', timed(tracker.process, frame.image))
        record('render', timed(_render, frame.image, camera, target, T))
        failures += (full.status != 'ok') + (tracked.status != 'ok')
        if previous is not None and tracked.status == 'ok':
            record('pose', timed(refine_pose, tracked.points_px, target.points, camera, previous))
        previous = tracked.pose.T_camera_target if tracked.pose is not None else None
    stats = {name: (float(np.median(wall)), float(np.percentile(wall, 99)), float(np.median(cpu)))
             for name, (wall, cpu) in times.items()}
    stats['failures'] = failures
    return stats


def clutter_speed(frames: int) -> dict:
    """{condition: (full detection CPU median ms, tracking CPU median ms, failures)} on the same poses,
    'clean' first; every condition's frame k is timed right after the clean one's."""
    names = ('clean',) + CLUTTERED
    poses = list(path(frames))
    images, trackers, times = {}, {}, {name: ([], [], [0]) for name in names}
    for name in names:
        options, light_on_dark, _ = CONDITIONS[name]
        target = target_of(light_on_dark)
        images[name] = [render_target(FIREFLY, target, T, replace(options, seed=k)).image
                        for k, T in enumerate(poses)]
        trackers[name] = DotTracker(target, FIREFLY), DotTracker(target, FIREFLY)
    for k, T in enumerate(poses):
        for name in names:
            fresh, tracker = trackers[name]
            fresh.reset()
            full = timed(fresh.process, images[name][k])
            tracked = timed(tracker.process, images[name][k], 'mono8', T if k == 0 else None)
            full_times, tracking_times, failures = times[name]
            full_times.append(full[1])
            tracking_times.append(tracked[1])
            failures[0] += (tracked[2].status != 'ok') + (full[2].status != 'ok' and CONDITIONS[name][2])
    return {name: (float(np.median(f)), float(np.median(t)), n[0]) for name, (f, t, n) in times.items()}


def _render(_image, camera, target, T):
    """The renderer's frame for T (the image argument only keeps the timed calls alike)."""
    return render_target(camera, target, T, OPTIONS)


def bias_table() -> list:
    """Rows (distance, tilt, raw RMS px, corrected RMS px) over 8 view directions and turns each."""
    target = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
    rows = []
    for distance in (0.15, 0.2, 0.25):
        for tilt in (0, 15, 30, 45):
            raw, corrected = [], []
            for k in range(8):
                azimuth = np.radians(45 * k)
                T = transform_from_xyz_rpy_deg([0.0, -0.002, distance],
                                               [tilt * np.cos(azimuth), tilt * np.sin(azimuth), 37 * k])
                frame = render_target(FIREFLY, target, T)
                if not frame.visible.all():
                    continue
                for errors, correct in ((raw, False), (corrected, True)):
                    tracker = DotTracker(target, FIREFLY, correct_perspective_bias=correct)
                    result = tracker.process(frame.image)
                    if result.status == 'ok':
                        errors.append(np.sum((result.points_px - frame.centres_undistorted_px) ** 2, axis=1))
            if raw and corrected:
                rows.append((distance, tilt, float(np.sqrt(np.mean(raw))),
                             float(np.sqrt(np.mean(corrected))), len(raw)))
    return rows


def pose_table() -> list:
    """Rows (distance, centroid RMS px, worst position error %, worst rotation error °, frames): the
    paper's target scaled with the distance (it fills the view as at 0.2 m), tilts up to 45°, noise σ 3
    and a 30 % lighting gradient."""
    base = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
    rng = np.random.default_rng(0)
    rows = []
    for distance in (0.2, 0.5, 1.0, 1.5):
        target = DotTarget(base.points * distance / 0.2, base.dot_diameters * distance / 0.2)
        squared, position, rotation = [], [], []
        while len(position) < 8:
            tilt, azimuth = rng.uniform(0, 45), rng.uniform(0, 2 * np.pi)
            rpy = [tilt * np.cos(azimuth), tilt * np.sin(azimuth), rng.uniform(-180, 180)]
            T = transform_from_xyz_rpy_deg([*rng.uniform(-0.02, 0.02, 2) * distance, distance], rpy)
            frame = render_target(FIREFLY, target, T, replace(OPTIONS, seed=len(position)))
            result = DotTracker(target, FIREFLY).process(frame.image)
            if not frame.visible.all() or result.status != 'ok':
                continue
            squared.append(np.sum((result.points_px - frame.centres_undistorted_px) ** 2, axis=1))
            delta = invert_transform(T) @ result.pose.T_camera_target
            position.append(100 * np.linalg.norm(delta[:3, 3]) / np.linalg.norm(T[:3, 3]))
            rotation.append(np.degrees(np.linalg.norm(theta_u(delta[:3, :3]))))
        rows.append((distance, float(np.sqrt(np.mean(squared))), max(position), max(rotation), len(position)))
    return rows


def run():
    target = load_target(CONFIG / 'targets' / 'crs_a255_dots.yaml')
    large = PinholeCamera(1280, 1024, 2 * FIREFLY.fx, 2 * FIREFLY.fy, 2 * FIREFLY.cx, 2 * FIREFLY.cy + 32)
    results = {'640x480': speed(FIREFLY, target, FRAMES), '1280x1024': speed(large, target, FRAMES // 3)}
    lines = ['## Vision front end', '',
             f'{FRAMES} rendered frames of the paper\'s target at 0.2-0.22 m (tilt up to 30°, noise σ 3, '
             '30 % lighting gradient), mono8, the same frames for every column, each call timed on a fresh '
             'copy of the frame; ms: wall-clock median / CPU-time median (p99 wall-clock); the 1280x1024 '
             'row on a third as many frames. Baseline: Otsu threshold + external contours + their moments, '
             'pixel-level centroids of every blob, nothing else. Tracker: shape filters, sub-pixel centroids '
             'on background-subtracted patches, order, pose and perspective-bias correction; tracking reads '
             'only the windows around the predicted dots.', '',
             '| image | baseline findContours+moments | full detection + pose | tracking (windows) + pose | '
             'of which refine_pose | tracking / baseline | render (mock camera) | failures |',
             '|---|---|---|---|---|---|---|---|']

    def cell(stats: tuple) -> str:
        return f'{stats[0]:.3f} / {stats[2]:.3f} (p99 {stats[1]:.2f})'

    for name, s in results.items():
        ratios = s['tracking'][0] / s['baseline'][0], s['tracking'][2] / s['baseline'][2]
        lines.append(f'| {name} | {cell(s["baseline"])} | {cell(s["full"])} | {cell(s["tracking"])} | '
                     f'{s["pose"][0]:.3f} / {s["pose"][2]:.3f} | {ratios[0]:.2f}x / {ratios[1]:.2f}x | '
                     f'{cell(s["render"])} | {s["failures"]} |')
    small, verdicts = results['640x480'], []
    lines.append('')
    for clock, k in (('wall-clock', 0), ('CPU-time', 2)):
        ratio_ok = small['tracking'][k] <= TRACKING_RATIO_TARGET * small['baseline'][k]
        full_ok = small['full'][k] <= FULL_DETECTION_TARGET_MS
        verdicts.append(ratio_ok and full_ok)
        lines.append(f'Targets at 640x480, {clock} medians: tracking ≤ {TRACKING_RATIO_TARGET}x baseline: '
                     f'{"met" if ratio_ok else "NOT met"}; full detection ≤ {FULL_DETECTION_TARGET_MS} ms: '
                     f'{"met" if full_ok else "NOT met"}.')
    ok = verdicts[0] and all(s['failures'] == 0 for s in results.values())     # judged on wall-clock time
    clutter = clutter_speed(FRAMES // 3)
    clean_full, clean_tracking, _ = clutter['clean']
    lines += ['', f'Clutter, {FRAMES // 3} frames of the same poses per condition (vision.conditions), '
              'CPU-time medians ms, ratios to clean; the second target is tracked only (two copies of the '
              'target are ambiguous without a prior, by design):', '',
              '| condition | full detection + pose | ratio | tracking + pose | ratio | failures |',
              '|---|---|---|---|---|---|']
    clutter_ok = True
    for name, (full, tracking, failures) in clutter.items():
        ratios = full / clean_full, tracking / clean_tracking
        clutter_ok &= max(ratios) <= CLUTTER_RATIO_TARGET and failures == 0
        lines.append(f'| {name} | {full:.3f} | {ratios[0]:.2f}x | {tracking:.3f} | {ratios[1]:.2f}x | '
                     f'{failures} |')
    lines.append(f'Target: cluttered ≤ {CLUTTER_RATIO_TARGET}x clean, full detection and tracking, no '
                 f'failure: {"met" if clutter_ok else "NOT met"}.')
    ok &= clutter_ok
    return '\n'.join(lines + _accuracy_lines()) + '\n', ok


def _accuracy_lines() -> list:
    """The centre-bias and pose-accuracy tables."""
    lines = ['',
             'Centre error against the projected dot centres (RMS px, no noise); raw centroid = the '
             'ellipse centre:', '',
             '| distance m | tilt ° | raw centroid | bias removed | views |', '|---|---|---|---|---|']
    for distance, tilt, raw, corrected, views in bias_table():
        lines.append(f'| {distance:.2f} | {tilt} | {raw:.4f} | {corrected:.4f} | {views} |')
    lines += ['', 'Pose from the tracked points (the paper\'s target scaled with the distance, tilt up to '
              '45°, noise σ 3, 30 % gradient):', '',
              '| distance m | centre RMS px | worst position error % of distance | worst rotation error ° | '
              'frames |', '|---|---|---|---|---|']
    for distance, centre, position, rotation, frames in pose_table():
        lines.append(f'| {distance:.1f} | {centre:.4f} | {position:.4f} | {rotation:.4f} | {frames} |')
    return lines


if __name__ == '__main__':
    report, passed = run()
    print(report)
