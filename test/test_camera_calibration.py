"""socovs-calibrate camera: known cameras back from rendered grids (the renderer's dot grids for each
distortion model; a chessboard warped by a plain homography, an independent image source)."""
import subprocess
import sys

import cv2
import numpy as np
import pytest

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.pose import invert_transform, rotation_z, transform
from socovs_ros.tools.calibrate_cli import main
from socovs_ros.vision.camera_calibration import Grid, calibrate
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import DotTarget

GRID = Grid('circles', 7, 5, 0.02)
MODELS = {'plumb_bob': (-0.25, 0.08, 0.001, -0.0005, 0.0),
          'rational_polynomial': (0.3, -0.2, 0.001, -0.0005, 0.02, 0.6, -0.1, 0.05),
          'equidistant': (-0.02, 0.01, -0.003, 0.0005)}


def look_at(centre, tilt_x, tilt_y, distance, spin, shift):
    """T_target_camera: the camera `distance` from the grid's centre, tilted, looking at it."""
    d = np.array([np.tan(np.radians(tilt_y)), np.tan(np.radians(tilt_x)), -1.0])
    p = centre + distance * d / np.linalg.norm(d) + np.array([shift[0], shift[1], 0.0])
    z = (centre - p) / np.linalg.norm(centre - p)
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z
    x /= np.linalg.norm(x)
    return transform(np.column_stack((x, np.cross(z, x), z)) @ rotation_z(np.radians(spin)), p)


def views(centre, distances, count=15, seed=0):
    """T_target_camera of `count` random views of `centre` (tilts up to 30 degrees)."""
    rng = np.random.default_rng(seed)
    return [look_at(centre, rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(*distances),
                    rng.uniform(-15, 15), rng.uniform(-0.03, 0.03, 2)) for _ in range(count)]


def rendered_grids(camera):
    target = DotTarget(GRID.points(), np.full(GRID.cols * GRID.rows, 0.008))
    return [render_target(camera, target, invert_transform(T), RenderOptions(noise_sigma=2.0, seed=k)).image
            for k, T in enumerate(views(GRID.points().mean(axis=0), (0.2, 0.3)))]


def close(found: PinholeCamera, true: PinholeCamera):
    assert abs(found.fx / true.fx - 1) < 0.005 and abs(found.fy / true.fy - 1) < 0.005   # 0.5 %
    assert abs(found.cx - true.cx) < 2.0 and abs(found.cy - true.cy) < 2.0


@pytest.mark.parametrize('model', MODELS)
def test_a_known_camera_back_from_rendered_dot_grids(model):
    true = PinholeCamera(640, 480, 600.0, 605.0, 322.0, 238.0, MODELS[model], model)
    result = calibrate(rendered_grids(true), GRID, model, radial=3)
    assert len(result.used) == 15 and result.rms_px < 0.1
    close(result.camera, true)
    assert result.camera.distortion_model == model
    if model == 'plumb_bob':       # the identifiable coefficients themselves
        np.testing.assert_allclose(result.camera.distortion[:4], MODELS[model][:4], atol=0.01)


def test_the_cli_writes_a_camera_calibration_file_the_nodes_read(tmp_path, capsys):
    true = PinholeCamera(640, 480, 600.0, 605.0, 322.0, 238.0, MODELS['plumb_bob'])
    for k, image in enumerate(rendered_grids(true)):
        cv2.imwrite(str(tmp_path / f'grid_{k:02d}.png'), image)
    out = tmp_path / 'camera.yaml'
    assert main(['camera', str(tmp_path), '--pattern', 'circles', '--cols', '7', '--rows', '5',
                 '--spacing', '0.02', '--out', str(out), '--camera-name', 'test_cam']) == 0
    assert '15 of 15 images' in capsys.readouterr().out
    camera = load_camera_info(out)
    close(camera, true)
    text = out.read_text()      # ROS camera_calibration's keys
    keys = ('image_width:', 'image_height:', 'camera_name: test_cam', 'camera_matrix:', 'distortion_model:',
            'distortion_coefficients:', 'rectification_matrix:', 'projection_matrix:')
    for key in keys:
        assert key in text
    assert camera.distortion[4] == 0.0        # k3 = 0 by default, as camera_calibration


def test_a_chessboard_through_a_plain_homography():
    """The chessboard drawn flat and warped by K [r1 r2 t] (no distortion): not the dot renderer."""
    square, cols, rows = 0.025, 8, 6
    px = 40                                          # texture pixels per square
    squares = (np.indices((rows + 1, cols + 1)).sum(axis=0) % 2) * 255
    board = np.kron(squares, np.ones((px, px))).astype(np.uint8)
    board = cv2.copyMakeBorder(board, px, px, px, px, cv2.BORDER_CONSTANT, value=255)
    true = PinholeCamera(640, 480, 700.0, 700.0, 318.0, 242.0)
    texture_to_metres = np.array([[square / px, 0, -square], [0, square / px, -square], [0, 0, 1]])
    grid = Grid('chessboard', cols, rows, square)
    centre = np.array([(cols + 1) * square / 2, (rows + 1) * square / 2, 0.0])
    images = []
    for T in views(centre, (0.38, 0.48), count=12, seed=3):
        T_ct = invert_transform(T)
        H = true.matrix @ np.column_stack((T_ct[:3, 0], T_ct[:3, 1], T_ct[:3, 3])) @ texture_to_metres
        images.append(cv2.warpPerspective(board, H, (640, 480), flags=cv2.INTER_AREA, borderValue=128))
    result = calibrate(images, grid, 'plumb_bob')
    assert len(result.used) >= 10
    close(result.camera, true)


def test_too_few_views_is_one_line_exit_2(tmp_path):
    cv2.imwrite(str(tmp_path / 'blank.png'), np.full((480, 640), 200, np.uint8))
    run = subprocess.run([sys.executable, '-m', 'socovs_ros.tools.calibrate_cli', 'camera', str(tmp_path),
                          '--pattern', 'circles', '--cols', '7', '--rows', '5', '--spacing', '0.02',
                          '--out', str(tmp_path / 'c.yaml')], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and 'found in 0 of 1 images, at least 5 needed' in run.stderr
    assert len(run.stderr.splitlines()) == 1
