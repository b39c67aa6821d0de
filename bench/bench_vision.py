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
from socovs_ros.vision.pose_estimation import refine_pose
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import DotTarget, load_target
from socovs_ros.vision.tracker import DotTracker

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FIREFLY = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
FRAMES = 300
OPTIONS = RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, lighting_direction_deg=30.0, seed=0)
TRACKING_RATIO_TARGET = 1.5
FULL_DETECTION_TARGET_MS = 3.0


def sequence(frames: int):
    """A smooth path of target poses at about 0.2 m: tilts up to 30°, a turn about the optical axis."""
    s = np.linspace(0.0, 1.0, frames)
    for k in range(frames):
        angle = 2 * np.pi * s[k]
        xyz = [0.004 * np.cos(angle), 0.003 * np.sin(2 * angle), 0.2 + 0.02 * s[k]]
        yield transform_from_xyz_rpy_deg(xyz, [30 * np.sin(angle), 20 * np.cos(1.5 * angle), 120 * s[k]])


def baseline(image: np.ndarray):
    """Plain centroids: Otsu threshold, external contours, their moments."""
    _, binary = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(binary, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    moments = [cv2.moments(c) for c in contours]
    return [(m['m10'] / m['m00'], m['m01'] / m['m00']) for m in moments if m['m00'] > 0]


def timed(call, data: np.ndarray, *args) -> tuple:
    """(milliseconds, result) of call(copy of data, *args): every timed call starts from a frame
    freshly copied into memory (as a ROS node's from its message), none from one left in the cache by
    the call before."""
    data = data.copy()
    start = time.perf_counter()
    result = call(data, *args)
    return (time.perf_counter() - start) * 1e3, result


def speed(camera: PinholeCamera, target: DotTarget, frames: int) -> dict:
    poses = list(sequence(frames))
    rendered = [render_target(camera, target, T, OPTIONS) for T in poses]
    fresh, tracker = DotTracker(target, camera), DotTracker(target, camera)
    times = {'baseline': [], 'full': [], 'tracking': [], 'pose': [], 'render': []}
    failures, previous = 0, None
    for frame, T in zip(rendered, poses):
        times['baseline'].append(timed(baseline, frame.image)[0])
        fresh.reset()
        elapsed, full = timed(fresh.process, frame.image)
        times['full'].append(elapsed)
        elapsed, tracked = timed(tracker.process, frame.image)
        times['tracking'].append(elapsed)
        failures += (full.status != 'ok') + (tracked.status != 'ok')
        if previous is not None and tracked.status == 'ok':
            times['pose'].append(timed(refine_pose, tracked.points_px, target.points, camera, previous)[0])
        previous = tracked.pose.T_camera_target if tracked.pose is not None else None
        start = time.perf_counter()
        render_target(camera, target, T, OPTIONS)
        times['render'].append((time.perf_counter() - start) * 1e3)
    stats = {name: (float(np.median(v)), float(np.percentile(v, 99))) for name, v in times.items()}
    stats['failures'] = failures
    return stats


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
             'copy of the frame (ms, median and p99; the 1280x1024 row on a third as many). Baseline: Otsu '
             'threshold + external contours + their moments, pixel-level centroids of every blob, nothing '
             'else. Tracker: shape filters, sub-pixel centroids on background-subtracted patches, order, '
             'pose and perspective-bias correction; tracking reads only the windows around the predicted '
             'dots.', '',
             '| image | baseline findContours+moments | full detection + pose | tracking (windows) + pose | '
             'of which refine_pose | tracking / baseline | render (mock camera) | failures |',
             '|---|---|---|---|---|---|---|---|']
    for name, s in results.items():
        ratio = s['tracking'][0] / s['baseline'][0]
        lines.append(f'| {name} | {s["baseline"][0]:.3f} (p99 {s["baseline"][1]:.3f}) | '
                     f'{s["full"][0]:.3f} (p99 {s["full"][1]:.3f}) | {s["tracking"][0]:.3f} '
                     f'(p99 {s["tracking"][1]:.3f}) | {s["pose"][0]:.3f} | {ratio:.2f}x | '
                     f'{s["render"][0]:.2f} (p99 {s["render"][1]:.2f}) | {s["failures"]} |')
    small = results['640x480']
    ratio_ok = small['tracking'][0] <= TRACKING_RATIO_TARGET * small['baseline'][0]
    full_ok = small['full'][0] <= FULL_DETECTION_TARGET_MS
    ok = ratio_ok and full_ok and all(s['failures'] == 0 for s in results.values())
    lines += ['', f'Targets at 640x480: tracking ≤ {TRACKING_RATIO_TARGET}x baseline: '
              f'{"met" if ratio_ok else "NOT met"}; full detection ≤ {FULL_DETECTION_TARGET_MS} ms: '
              f'{"met" if full_ok else "NOT met"}.', '',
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
    return '\n'.join(lines) + '\n', ok


if __name__ == '__main__':
    report, passed = run()
    print(report)
