"""socovs-calibrate hand-eye on a bag of the simulated rig (tools/hand_eye_sim.py): the true mount back."""
import subprocess
import sys

import pytest
import yaml

from socovs_ros.tools.hand_eye_sim import hand_eye_error, rig, write_station_bag
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.tools.calibrate_cli import main

CASE = 'config/cases/a255_exp3_rot60.yaml'


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    r = rig()
    path = tmp_path_factory.mktemp('bags') / 'stations'
    write_station_bag(path, r, r.plan(count=15, image_margin_px=80.0))
    return r, path


def test_the_bag_gives_the_true_mount_within_1_mm_and_0_2_deg(bag, tmp_path, capsys):
    r, path = bag
    out = tmp_path / 'hand_eye.yaml'
    assert main(['hand-eye', '--bag', str(path), '--target', CASE, '--out', str(out)]) == 0
    printed = capsys.readouterr().out
    assert '15 stations' in printed
    # a ROS 2 parameters file for the controller
    values = yaml.safe_load(out.read_text())['visual_servo_controller']['ros__parameters']['hand_eye']
    assert len(values) == 6 and all(isinstance(v, float) for v in values)
    mm, deg = hand_eye_error(transform_from_xyz_rpy_deg(values[:3], values[3:]), r.X_true)
    assert mm < 1.0 and deg < 0.2


def test_too_few_stations_writes_nothing(bag, tmp_path, capsys):
    r, _ = bag
    path = tmp_path / 'two'
    write_station_bag(path, r, r.plan(count=3, image_margin_px=80.0)[:2])
    out = tmp_path / 'hand_eye.yaml'
    assert main(['hand-eye', '--bag', str(path), '--target', CASE, '--out', str(out)]) == 1
    assert 'at least 3 needed' in capsys.readouterr().out and not out.exists()


def test_bad_input_is_one_line_exit_2(bag, tmp_path):
    _, path = bag
    for args, message in ((['--target', 'config/crs_a255.yaml'], 'neither a target file'),
                          (['--target', CASE, '--joint-topic', '/nope'],
                           '--joint-topic /nope: not in the bag')):
        run = subprocess.run([sys.executable, '-m', 'socovs_ros.tools.calibrate_cli', 'hand-eye', '--bag',
                              str(path), '--out', str(tmp_path / 'x.yaml'), *args],
                             capture_output=True, text=True, timeout=120)
        assert run.returncode == 2, run.stderr
        assert message in run.stderr and 'Traceback' not in run.stderr and len(run.stderr.splitlines()) == 1
