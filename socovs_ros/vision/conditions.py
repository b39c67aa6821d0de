"""Rendered test conditions of real prints and cameras, and the tracker's ok rate and accuracy on them.

Each condition is the paper's 4-dot target (`config/targets/crs_a255_dots.yaml`) seen by the
Firefly MV along a smooth path (tilts up to 30°, a turn about the optical axis) at about 0.2 m (dots
28-45 px across) and at about 0.45 m (12-20 px: the clutter is as many diameters away but fewer
pixels, so that it reaches into the measurement's ring), with
noise σ 3 and a 30 % lighting gradient as in the clean renders, plus what the condition adds. Every
dot stays whole in the image and at least `gap` diameters from the clutter. `evaluate` runs the
tracker the way the feature_tracker node does (the true pose as the hint at the first frame, after
a loss the last good pose, the previous frame otherwise) and, separately, full detection on every
frame without a prior.

    python -m socovs_ros.vision.conditions [--frames 200]      # the table in docs/vision.md
"""
import argparse
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Optional

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.vision.print_layout import PrintLayout
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.session import TrackingSession
from socovs_ros.vision.target import DotTarget, load_target
from socovs_ros.vision.tracker import DotTracker

FIREFLY = PinholeCamera(640, 480, 1395.92, 1397.88, 296.54, 266.04)
CRS_TARGET = Path(__file__).resolve().parents[2] / 'config' / 'targets' / 'crs_a255_dots.yaml'
CLEAN = RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, lighting_direction_deg=30.0)
DISTANCES = (0.2, 0.45)

#: name -> (render options, light dots on a dark print?, full detection applies?)
CONDITIONS = {
    'clean': (CLEAN, False, True),
    'print edge 0.5 d': (replace(CLEAN, print_layout=PrintLayout(print_margin=0.5)), False, True),
    'print edge 1 d': (replace(CLEAN, print_layout=PrintLayout(print_margin=1.0)), False, True),
    'print edge 2 d': (replace(CLEAN, print_layout=PrintLayout(print_margin=2.0)), False, True),
    'print edge 1 d, light on dark': (replace(CLEAN, print_layout=PrintLayout(print_margin=1.0)), True, True),
    'digits 1 d': (replace(CLEAN, print_layout=PrintLayout(digits=True)), False, True),
    'digits 0.5 d': (replace(CLEAN, print_layout=PrintLayout(digits=True, gap=0.5)), False, True),
    'logo 1 d': (replace(CLEAN, print_layout=PrintLayout(logo=True)), False, True),
    'digits 0.2 d': (replace(CLEAN, print_layout=PrintLayout(digits=True, gap=0.2)), False, True),
    'large disc 0.3 d': (replace(CLEAN, print_layout=PrintLayout(disc=True, gap=0.3)), False, True),
    'second target 1 d': (replace(CLEAN, print_layout=PrintLayout(second_target=True)), False, False),
    'motion blur 4 px': (replace(CLEAN, motion_blur_px=4.0, motion_direction_deg=20.0), False, True),
    'defocus σ 1.5 px': (replace(CLEAN, blur_sigma=1.5), False, True),
    'vignetting 0.6': (replace(CLEAN, vignetting=0.6), False, True),
    'lighting gradient 1.0': (replace(CLEAN, lighting_gradient=1.0), False, True),
    'JPEG quality 40': (replace(CLEAN, jpeg_quality=40), False, True),
    'noise σ 8': (replace(CLEAN, noise_sigma=8.0), False, True),
    'noise σ 5 + motion blur 2 px + defocus σ 0.6 px': (replace(
        CLEAN, noise_sigma=5.0, motion_blur_px=2.0, motion_direction_deg=60.0, blur_sigma=0.6), False, True),
    'edge 1 d + digits + JPEG 60 + vignetting': (replace(
        CLEAN, print_layout=PrintLayout(print_margin=1.0, digits=True), jpeg_quality=60, vignetting=0.4),
        False, True),
}


@dataclass
class ConditionResult:
    name: str
    distance: float
    frames: int
    tracked_ok: float            # fraction of frames 'ok' in the node's call pattern
    tracked_rms_px: float        # centroid RMS error (undistorted, bias-corrected) of those frames
    detected_ok: float           # fraction 'ok' by full detection without a prior (NaN: not applicable)
    detected_rms_px: float
    reasons: dict                # reason -> count of the frames not ok (both modes)
    time_ms: float               # median tracker time per frame, node call pattern


def path(frames: int, distance: float = 0.2, period: Optional[int] = None):
    """A smooth path of target poses at about `distance`: tilts up to 30°, a turn about the optical axis;
    `frames` of it, of `period` frames in all (None: all of it in `frames`)."""
    s = np.arange(frames) / max((period or frames) - 1, 1)
    for k in range(frames):
        angle = 2 * np.pi * s[k]
        xyz = np.array([0.02 * np.cos(angle), 0.015 * np.sin(2 * angle), 1 + 0.1 * s[k]]) * distance
        yield transform_from_xyz_rpy_deg(xyz, [30 * np.sin(angle), 20 * np.cos(1.5 * angle), 120 * s[k]])


def target_of(light_on_dark: bool) -> DotTarget:
    target = load_target(CRS_TARGET)
    return DotTarget(target.points, target.dot_diameters, 'light_on_dark') if light_on_dark else target


def evaluate(name: str, frames: int, distance: float = 0.2, period: Optional[int] = None,
             camera: PinholeCamera = FIREFLY) -> ConditionResult:
    """The tracker on `frames` renders of a condition at `distance` along `path` (seeded: the same numbers
    every run)."""
    options, light_on_dark, detect = CONDITIONS[name]
    target = target_of(light_on_dark)
    poses = list(path(frames, distance, period))
    session, fresh = TrackingSession(DotTracker(target, camera), hint=poses[0]), DotTracker(target, camera)
    tracked, detected, reasons, times = [], [], {}, []
    for k, T in enumerate(poses):
        rendered = render_target(camera, target, T, replace(options, seed=k))
        assert rendered.visible.all()
        start = time.perf_counter()
        result, _ = session.process(rendered.image, options.encoding, now=k / 30.0)
        times.append((time.perf_counter() - start) * 1e3)
        runs = [(result, tracked)]
        if detect:
            fresh.reset()
            runs.append((fresh.process(rendered.image, options.encoding), detected))
        for outcome, errors in runs:
            if outcome.status == 'ok':
                errors.append(np.sum((outcome.points_px - rendered.centres_undistorted_px) ** 2, axis=1))
            else:
                key = f'{outcome.status}: {outcome.reason}'
                reasons[key] = reasons.get(key, 0) + 1
    return ConditionResult(name, distance, frames, len(tracked) / frames, _rms(tracked),
                           len(detected) / frames if detect else float('nan'), _rms(detected), reasons,
                           float(np.median(times)))


def _rms(squared: list) -> float:
    return float(np.sqrt(np.mean(np.concatenate(squared)))) if squared else float('nan')


def table(results: list) -> str:
    """Markdown table of condition results."""
    lines = ['| condition | distance m | tracked ok | RMS px | detected ok | RMS px | ms |',
             '|---|---|---|---|---|---|---|']
    for r in results:
        detected = '–' if np.isnan(r.detected_ok) else f'{100 * r.detected_ok:.1f} %'
        detected_rms = '–' if np.isnan(r.detected_rms_px) else f'{r.detected_rms_px:.3f}'
        lines.append(f'| {r.name} | {r.distance:g} | {100 * r.tracked_ok:.1f} % | {r.tracked_rms_px:.3f} | '
                     f'{detected} | {detected_rms} | {r.time_ms:.2f} |')
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--frames', type=int, default=200, help='frames per condition')
    args = parser.parse_args(argv)
    results = [evaluate(name, args.frames, distance) for name in CONDITIONS for distance in DISTANCES]
    print(table(results))
    for r in results:
        for reason, count in sorted(r.reasons.items(), key=lambda item: -item[1]):
            print(f'{r.name} at {r.distance:g} m: {count} x {reason}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
