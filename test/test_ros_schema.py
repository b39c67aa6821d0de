"""A misspelled key in a parameters file stops every node with one line naming the nearest known key
(rclpy alone ignores it and the default applies); keys of the other nodes in a shared /** section pass."""
import subprocess

import pytest
import yaml

from socovs_ros.tools.ros_processes import executable


@pytest.mark.parametrize('node, typo, meant', [
    ('visual_servo_controller', 'linear_velocity_limt', 'linear_velocity_limit'),
    ('feature_tracker', 'max_image_ag', 'max_image_age'),
    ('mock_camera_robot', 'command_timout', 'command_timeout')])
def test_a_misspelled_key_is_refused_with_the_nearest_known_one(ros_domain, tmp_path, node, typo, meant):
    params = tmp_path / 'params.yaml'
    shared = {'scenario': 'case1_general', 'twist_topic': 'servo_node/delta_twist_cmds'}
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': shared},
                                      node: {'ros__parameters': {typo: 0.1}}}))
    run = subprocess.run([executable(node), '--ros-args', '--params-file', str(params)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert lines[-1] == f"{node}: error: unknown parameter '{typo}'; did you mean '{meant}'?", run.stderr
    assert 'Traceback' not in run.stderr
