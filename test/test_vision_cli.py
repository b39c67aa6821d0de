"""socovs-track run as a subprocess on rendered images."""
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from socovs_ros.core.pose import invert_transform, transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import load_target

ROOT = Path(__file__).resolve().parents[1]
TRACK = Path(sys.executable).parent / 'socovs-track'
CAMERA_INFO = ROOT / 'config' / 'camera_info' / 'firefly_mv.yaml'
TARGET = ROOT / 'config' / 'targets' / 'crs_a255_dots.yaml'
POSE = transform_from_xyz_rpy_deg([0.003, -0.004, 0.2], [170, 10, 30])   # T_camera_target


def run(*args):
    return subprocess.run([str(TRACK), *map(str, args)], capture_output=True, text=True, timeout=60)


@pytest.fixture(scope='module')
def image_file(tmp_path_factory):
    rendered = render_target(load_camera_info(CAMERA_INFO), load_target(TARGET), POSE,
                             RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, seed=1))
    path = tmp_path_factory.mktemp('track') / 'frame.png'
    cv2.imwrite(str(path), rendered.image)
    return path, rendered


def test_finds_the_target_and_writes_json_and_debug_image(image_file, tmp_path):
    path, rendered = image_file
    out, debug = tmp_path / 'out.json', tmp_path / 'debug.png'
    done = run(path, '--camera-info', CAMERA_INFO, '--target', TARGET, '--json', out, '--debug-image', debug)
    assert done.returncode == 0, done.stderr
    assert 'status: ok' in done.stdout and 'camera in target' in done.stdout
    record = json.loads(out.read_text())
    assert record['status'] == 'ok' and record['reason'] == ''
    np.testing.assert_allclose(record['points_px'], rendered.centres_undistorted_px, atol=0.2)
    xyz, rpy_deg = xyz_rpy_deg_from_transform(invert_transform(POSE))
    np.testing.assert_allclose(record['camera_in_target']['xyz'], xyz, atol=0.001)
    np.testing.assert_allclose(record['camera_in_target']['rpy_deg'], rpy_deg, atol=0.3)
    assert len(record['depths_m']) == 4 and record['reprojection_error_px'] < 0.5 and record['time_ms'] > 0
    drawn = cv2.imread(str(debug))
    assert drawn.shape == (480, 640, 3) and np.any(drawn[..., 1] > drawn[..., 0] + 100)   # green circles


def test_lost_dots_are_null_and_exit_1(tmp_path):
    away = transform_from_xyz_rpy_deg([0.3, 0, 0.2], [0, 0, 0])      # the target is beside the view
    rendered = render_target(load_camera_info(CAMERA_INFO), load_target(TARGET), away,
                             RenderOptions(noise_sigma=3.0, texture_amplitude=0.05, seed=2))
    path, out = tmp_path / 'empty.png', tmp_path / 'out.json'
    cv2.imwrite(str(path), rendered.image)
    done = run(path, '--camera-info', CAMERA_INFO, '--target', TARGET, '--json', out)
    assert done.returncode == 1
    record = json.loads(out.read_text())
    assert record['status'] == 'lost' and record['points_px'] == [None] * 4
    assert record['camera_in_target'] is None


def test_a_16_bit_image_is_a_bad_image_status(tmp_path):
    path, out = tmp_path / 'deep.png', tmp_path / 'out.json'
    cv2.imwrite(str(path), np.full((480, 640), 30000, np.uint16))
    done = run(path, '--camera-info', CAMERA_INFO, '--target', TARGET, '--json', out)
    assert done.returncode == 1 and json.loads(out.read_text())['status'] == 'bad_image'


@pytest.mark.parametrize('case', ['missing image', 'bad target', 'bad camera', 'missing option',
                                  'bad json dir'])
def test_bad_files_and_arguments_one_line_exit_2(image_file, tmp_path, case):
    path, _ = image_file
    bad = tmp_path / 'bad.yaml'
    bad.write_text('points: [[0, 0, 0]]\n')
    args = {
        'missing image': (tmp_path / 'nope.png', '--camera-info', CAMERA_INFO, '--target', TARGET),
        'bad target': (path, '--camera-info', CAMERA_INFO, '--target', bad),
        'bad camera': (path, '--camera-info', bad, '--target', TARGET),
        'missing option': (path, '--target', TARGET),
        'bad json dir': (path, '--camera-info', CAMERA_INFO, '--target', TARGET,
                         '--json', tmp_path / 'x' / 'o.json'),
    }[case]
    done = run(*args)
    assert done.returncode == 2
    assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr
