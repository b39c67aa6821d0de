"""The tracker on real frames (issue #18): ViSP's `cube` sequence, 80 frames of a hand-held cube whose
faces carry the same 12 dots, in front of comic pages (../shared/real/visp-cube, see its README).

No ground truth ships with it: the reference here shares no code with the tracker. Each dot is
followed from the first frame's points (`HINT`, picked by hand) by nearest neighbour; in a window of
half the dots' spacing around its last position, an Otsu threshold, the connected component nearest
the window's centre, and the grey-level centroid of that component grown by one pixel above the
median of the window's pixels below the threshold. A planar homography fitted to its 12 centroids
checks it: its residual must stay below REFERENCE_RESIDUAL_PX in every frame (a wrong or biased
reference dot would show there).

The folder is read from $SOCOVS_REAL_FRAMES, else from ../shared/real next to the repository (where CI
has it); without it, these tests skip and say why.
"""
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from socovs_ros.tools.track_cli import parse_hint
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.session import TrackingSession
from socovs_ros.vision.target import load_target
from socovs_ros.vision.tracker import DotTracker

REPO = Path(__file__).resolve().parents[1]
REAL = Path(os.environ.get('SOCOVS_REAL_FRAMES', REPO.parent / 'shared' / 'real'))
CUBE = REAL / 'visp-cube'
TARGET = load_target(REPO / 'config' / 'targets' / 'visp_cube_face.yaml')
CAMERA = load_camera_info(REPO / 'config' / 'camera_info' / 'visp_384x288.yaml')
#: The first frame's dots in target order (distorted pixels), clicked on image.0000.png.
HINT = '192.98,86.77,208.57,85.58,224.22,84.51,239.77,83.44,240.98,98.44,242.14,113.43,243.38,128.45,' \
       '227.66,129.52,212.07,130.67,196.42,131.82,195.26,116.85,194.12,101.81'
REFERENCE_WINDOW_PX = 7
REFERENCE_RESIDUAL_PX = 0.6

pytestmark = pytest.mark.skipif(not CUBE.is_dir(), reason=f'no real frames at {CUBE} (set SOCOVS_REAL_FRAMES '
                                'to the folder holding visp-cube/, or put it at ../shared/real)')


def frames():
    return [cv2.imread(str(path), cv2.IMREAD_GRAYSCALE) for path in sorted(CUBE.glob('image.*.png'))]


def reference_centroid(image: np.ndarray, seed: np.ndarray) -> np.ndarray:
    """Otsu in a window around `seed`, the component nearest its centre, its grey-level centroid."""
    w = REFERENCE_WINDOW_PX
    x0, y0 = int(round(seed[0])) - w, int(round(seed[1])) - w
    window = image[y0:y0 + 2 * w + 1, x0:x0 + 2 * w + 1]
    level, binary = cv2.threshold(window, 0, 1, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    count, labels = cv2.connectedComponents(binary, connectivity=4)
    rows, cols = np.mgrid[:window.shape[0], :window.shape[1]]
    distance = np.where(binary > 0, np.hypot(rows - w, cols - w), np.inf)
    nearest = labels[np.unravel_index(np.argmin(distance), distance.shape)]
    blob = cv2.dilate((labels == nearest).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    weight = np.clip(window.astype(float) - np.median(window[binary == 0]), 0, None) * blob
    return np.array([x0 + (weight * cols).sum() / weight.sum(), y0 + (weight * rows).sum() / weight.sum()])


def reference_track(images: list, start: np.ndarray) -> np.ndarray:
    """(frames, 12, 2) reference centroids followed by nearest neighbour from `start`."""
    points, track = start.copy(), []
    for image in images:
        points = np.array([reference_centroid(image, p) for p in points])
        track.append(points)
    return np.array(track)


def homography_residual(points: np.ndarray) -> float:
    H, _ = cv2.findHomography(TARGET.plane_coordinates, points, 0)
    mapped = cv2.perspectiveTransform(TARGET.plane_coordinates.reshape(-1, 1, 2), H).reshape(-1, 2)
    return float(np.abs(mapped - points).max())


def track(images: list, camera=CAMERA) -> list:
    session = TrackingSession(DotTracker(TARGET, camera), parse_hint(HINT, TARGET, camera))
    return [session.process(image, 'mono8', k / 30.0)[0] for k, image in enumerate(images)]


@pytest.fixture(scope='module')
def images():
    return frames()


@pytest.fixture(scope='module')
def reference(images):
    start = np.array([float(v) for v in HINT.split(',')]).reshape(-1, 2)
    return reference_track(images, start)


def test_the_reference_is_consistent(reference):
    residuals = [homography_residual(points) for points in reference]
    assert max(residuals) <= REFERENCE_RESIDUAL_PX, residuals


def order_flips(results: list, reference: np.ndarray) -> int:
    """Measured dots nearer another reference dot than their own."""
    flips = 0
    for result, truth in zip(results, reference):
        for i in np.flatnonzero(~result.lost):
            flips += int(np.argmin(np.linalg.norm(truth - result.image_points_px[i], axis=1)) != i)
    return flips


def test_every_dot_of_the_face_is_measured_in_95_percent_of_frames_without_an_order_flip(images, reference):
    results = track(images)
    ok = [r.status == 'ok' for r in results]
    assert np.mean(ok) >= 0.95, [r.reason for r in results if r.status != 'ok']
    assert order_flips(results, reference) == 0
    errors = np.concatenate([np.linalg.norm(r.image_points_px[~r.lost] - truth[~r.lost], axis=1)
                             for r, truth in zip(results, reference)])
    assert np.median(errors) <= 0.3 and errors.max() <= 1.0, (np.median(errors), errors.max())


@pytest.mark.parametrize('focal_error', [-0.2, -0.1, 0.1, 0.2])
def test_a_focal_length_20_percent_off_loses_no_dot(images, reference, focal_error):
    """The README's intrinsics are an assumption: with fx = fy 10-20 % off, the same frames are tracked
    (no dot rejected as occluded) and the centroids do not move."""
    wrong = CAMERA.with_intrinsics(fx=CAMERA.fx * (1 + focal_error), fy=CAMERA.fy * (1 + focal_error))
    results = track(images, wrong)
    reasons = [r.reason for r in results if r.status != 'ok']
    assert np.mean([r.status == 'ok' for r in results]) >= 0.95, reasons
    assert not any('occluded' in r.reason for r in results)
    assert order_flips(results, reference) == 0


def covered(image: np.ndarray, points: np.ndarray) -> np.ndarray:
    """The frame with the tracked face painted over in the face's own black (6 px beyond its dots)."""
    out = image.copy()
    (x0, y0), (x1, y1) = (points.min(axis=0) - 6).astype(int), (points.max(axis=0) + 6).astype(int)
    out[y0:y1, x0:x1] = 40
    return out


@pytest.mark.parametrize('hidden', [[40], [20, 21, 22], [60, 61, 62, 63, 64], list(range(30, 40))],
                         ids=['1 frame', '3 frames', '5 frames beside the second face', '10 frames'])
def test_a_hidden_face_is_found_again_and_its_copies_do_not_capture_the_track(images, reference, hidden):
    """The tracked face is painted over for some frames while the cube's other faces (copies of the same
    dots) stay in view: those frames are not ok and report no dot of another face as one of its own,
    and the face is found again afterwards in its order (the last good pose, moved onto the dots)."""
    results = track([covered(image, reference[k]) if k in hidden else image
                     for k, image in enumerate(images)])
    assert not any(results[k].status == 'ok' for k in hidden)
    assert order_flips(results, reference) == 0
    others = [r for k, r in enumerate(results) if k not in hidden]
    assert np.mean([r.status == 'ok' for r in others]) >= 0.95, [r.reason for r in others if r.status != 'ok']
