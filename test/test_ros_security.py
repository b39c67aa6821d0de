"""DDS security through ROS: the permissions against the running nodes, rcl with Enforce, the intruders.

- The permissions come from security_policy.INTERFACES. The nodes' graph, as the other participants see
  it (topics, services, clients by node), in camera space and in joint space (with the
  robot_description topic), must stay within each node's table, and together use all of it.
- rcl and rmw with ROS_SECURITY_STRATEGY=Enforce take a keystore made by socovs-keystore: a node with a
  stack enclave passes rcl's keystore checks, one with an enclave the keystore lacks is refused.
- The intruders (needs a middleware with the DDS-Security plugins; the PyPI wheels of rmw_fastrtps and
  Fast DDS are built without them, and the test says so when it skips): with the loop running
  enforced, a participant without security and one with an enclave that lacks the permission try to
  enable the controller, set a parameter, publish features, poses, joint states and commands and
  subscribe to the images. Nothing reaches the stack: the controller stays disabled, the parameter
  unchanged, the camera still, no image received. Then the operator enables it and the loop converges.
"""
import json
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import pytest

from socovs_ros.core.scenario import load_scenario
from socovs_ros.nodes.runtime import config_dir, resolve_case
from socovs_ros.tools.keystore import create_keystore, probe
from socovs_ros.tools.loop_parameters import loop_parameters
from socovs_ros.tools.loop_recorder import LoopRecorder, run_loop
from socovs_ros.tools.ros_processes import CONTROLLER, NodeProcesses, ros_environment, secure_environment
from socovs_ros.tools.security_policy import (ENCLAVE_NODE, NODE_DEFAULTS, OPERATOR, dds_grant,
                                              enclave_interfaces, enclave_path, grants, qualified)
from conftest import FAST

KINDS = ('publishes', 'subscribes', 'serves', 'calls')
GRAPH_TIMEOUT_S = 40.0
#: the graph is complete when it stayed the same this long
GRAPH_STABLE_S = 3.0
NO_SECURITY_PLUGINS = "doesn't have the security libraries"
INTRUSION_S = 4.0
#: What the tracker's enclave may not publish (features and poses it may: they are its own).
TRACKER_FORBIDDEN = ('joint_states', 'forward_velocity_controller/commands')


def table(enclave: str, node: str) -> dict:
    """kind -> the fully qualified ROS names the enclave's table allows its node."""
    interfaces = enclave_interfaces()[enclave]
    return {kind: set(qualified(node, getattr(interfaces, kind))) for kind in KINDS}


def graph(recorder: LoopRecorder, nodes) -> dict:
    """node -> kind -> the names the ROS graph shows for it, once stable (unchanged GRAPH_STABLE_S)."""
    node = recorder.node
    queries = {'publishes': node.get_publisher_names_and_types_by_node,
               'subscribes': node.get_subscriber_names_and_types_by_node,
               'serves': node.get_service_names_and_types_by_node,
               'calls': node.get_client_names_and_types_by_node}

    def snapshot():
        try:
            return {name: {kind: {t for t, _ in query(name, '/')} for kind, query in queries.items()}
                    for name in nodes}
        except Exception:           # NodeNameNonExistentError: not discovered yet
            return None
    deadline, last, since = time.monotonic() + GRAPH_TIMEOUT_S, None, time.monotonic()
    while time.monotonic() < deadline:
        recorder.spin(0.5)
        current = snapshot()
        if current != last:
            last, since = current, time.monotonic()
        elif current is not None and time.monotonic() - since >= GRAPH_STABLE_S:
            return current
    raise AssertionError(f'the graph of {nodes} did not settle within {GRAPH_TIMEOUT_S:g} s: {last}')


CONFIGURATIONS = {
    'camera': ('case1_general', {}),
    # joint space, the model from the robot_description topic (as from robot_state_publisher)
    'joint': ('a255_exp3_rot60', {'robot_description_file': ''}),
}


def test_the_permissions_cover_exactly_what_the_nodes_create(loop):
    used = {}
    for configuration, (case, extra) in CONFIGURATIONS.items():
        running = loop(case, 'soco', extra, mock={'fps': 2.0})
        nodes = running.processes.nodes
        seen = graph(running.recorder, nodes + (ENCLAVE_NODE[OPERATOR],))
        for name in nodes:
            allowed = table(enclave_path(name), name)
            for kind in KINDS:
                extra_names = seen[name][kind] - allowed[kind]
                assert not extra_names, f'{configuration}: {name} {kind} {sorted(extra_names)}: not permitted'
                used.setdefault(name, {}).setdefault(kind, set()).update(seen[name][kind])
        recorder = ENCLAVE_NODE[OPERATOR]
        operator = table(enclave_path(OPERATOR), recorder)
        for kind in KINDS:
            assert seen[recorder][kind] <= operator[kind], (configuration, kind)
        running.close()
    for name, kinds in used.items():
        for kind in KINDS:
            unused = table(enclave_path(name), name)[kind] - kinds[kind]
            assert not unused, f'{name} {kind} {sorted(unused)}: permitted, never created (least privilege)'


def test_rcl_takes_the_keystore_with_security_enforced(tmp_path, ros_domain):
    keystore = tmp_path / 'keystore'
    create_keystore(keystore)
    accepted = probe(keystore, enclave_path(CONTROLLER), ros_domain)
    # '' with a DDS-Security middleware; the PyPI rmw refuses only after rcl took the enclave
    assert accepted == '' or NO_SECURITY_PLUGINS in accepted, accepted
    refused = probe(keystore, '/socovs/intruder', ros_domain)
    assert 'SECURITY ERROR' in refused and 'socovs/intruder' in refused, refused


INTRUDER = r'''
import json, sys, time
import rclpy
from geometry_msgs.msg import PolygonStamped, PoseStamped
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import Image, JointState
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

enclave, seconds = sys.argv[1], float(sys.argv[2])
rclpy.init(args=['intruder'] + (['--ros-args', '--enclave', enclave] if enclave else []))
node = rclpy.create_node(enclave.rsplit('/', 1)[1] if enclave else 'intruder')   # the enclave's own node
reliable = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
result = {}

def attempt(name, action):
    try:
        result[name] = action()
    except Exception as error:          # the middleware refused to create the endpoint
        result[name] = f'refused: {type(error).__name__}'

def enable():
    client = node.create_client(SetBool, 'visual_servo_controller/enable')
    if not client.wait_for_service(timeout_sec=seconds):
        return 'no service'
    future = client.call_async(SetBool.Request(data=True))
    rclpy.spin_until_future_complete(node, future, timeout_sec=seconds)
    return f'answered: {future.result()}'

def set_parameter():
    client = AsyncParameterClient(node, 'visual_servo_controller')
    if not client.wait_for_services(timeout_sec=seconds):
        return 'no service'
    future = client.set_parameters([Parameter('linear_velocity_limit', value=4.5)])
    rclpy.spin_until_future_complete(node, future, timeout_sec=seconds)
    return f'answered: {future.result()}'

publishers = {}
def publishers_of():
    for topic, kind in (('feature_tracker/features', PolygonStamped),
                        ('feature_tracker/target_pose', PoseStamped), ('joint_states', JointState),
                        ('forward_velocity_controller/commands', Float64MultiArray)):
        attempt(f'publish {topic}', lambda: publishers.setdefault(topic, node.create_publisher(
            kind, topic, reliable)) and 'created')

images = []
attempt('subscribe camera/image_raw', lambda: node.create_subscription(
    Image, 'camera/image_raw', images.append, qos_profile_sensor_data) and 'created')
attempt('enable', enable)
attempt('set_parameter', set_parameter)
publishers_of()
end = time.monotonic() + seconds
while time.monotonic() < end:
    for topic, publisher in publishers.items():
        publisher.publish(publisher.msg_type())
    rclpy.spin_once(node, timeout_sec=0.05)
result['images_received'] = len(images)
result['matched'] = {t: p.get_subscription_count() for t, p in publishers.items()}
print(json.dumps(result))
'''


def intrude(env: dict, enclave: str) -> dict:
    done = subprocess.run([sys.executable, '-c', INTRUDER, enclave, str(INTRUSION_S)], env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


def refused(outcome) -> bool:
    return isinstance(outcome, str) and (outcome.startswith('refused') or outcome == 'no service')


#: An authenticated participant (a certificate of the keystore's CA) that may do nothing of the stack's.
INTRUDER_ENCLAVE = '/socovs/intruder'


@pytest.fixture(scope='module')
def keystore(tmp_path_factory):
    root = tmp_path_factory.mktemp('secure') / 'keystore'
    create_keystore(root, enclaves={**grants(), INTRUDER_ENCLAVE: dds_grant('intruder', NODE_DEFAULTS)})
    return root


def parameter(recorder: LoopRecorder, node: str, name: str):
    from rclpy.parameter_client import AsyncParameterClient
    client = AsyncParameterClient(recorder.node, node)
    assert client.wait_for_services(timeout_sec=10.0)
    future = client.get_parameters([name])
    assert recorder.spin_until(future.done, 10.0)
    return future.result().values[0].double_value


@contextmanager
def running_loop(tmp_path, monkeypatch, keystore=None):
    """case1_general's loop, disabled, with data flowing: (processes, recorder (the operator), the
    environment of a participant without security, that of one with it)."""
    path = resolve_case('case1_general')
    parameters = loop_parameters(path, load_scenario(path), 'soco', FAST)
    processes = NodeProcesses(config_dir() / 'mock_demo.yaml', parameters, log_dir=tmp_path / 'logs',
                              keystore=keystore)
    open_env = {k: v for k, v in ros_environment(processes.domain_id).items()
                if not k.startswith('ROS_SECURITY_')}
    secure = {**open_env, **secure_environment(keystore)} if keystore else open_env
    for key, value in secure.items():
        monkeypatch.setenv(key, value)
    recorder = LoopRecorder(processes.domain_id, enclave=enclave_path(OPERATOR) if keystore else None)
    try:
        processes.start()
        assert recorder.spin_until(recorder.ready, 60.0), {n: processes.log_tail(n) for n in processes.nodes}
        yield processes, recorder, open_env, secure
    finally:
        processes.stop()
        recorder.close()


def test_without_security_an_intruder_enables_the_controller_and_moves_the_camera(tmp_path, monkeypatch):
    """The default stays open, as ROS 2's: what the secure test refuses reaches the stack here."""
    with running_loop(tmp_path, monkeypatch) as (processes, recorder, open_env, _):
        first_pose = recorder.poses[-1][1]
        outcome = intrude(open_env, '')
        assert outcome['enable'].startswith('answered') and 'success=True' in outcome['enable'], outcome
        assert outcome['set_parameter'].startswith('answered'), outcome
        assert parameter(recorder, CONTROLLER, 'linear_velocity_limit') == 4.5
        assert all(outcome['matched'].values()) and outcome['images_received'] > 0, outcome
        recorder.spin_until(lambda: recorder.state() not in (None, 'disabled'), 10.0)
        assert recorder.state() != 'disabled'
        recorder.spin(2.0)
        assert not np.allclose(recorder.poses[-1][1], first_pose, atol=1e-6), 'the camera did not move'


def test_intruders_cannot_reach_the_stack_and_the_operator_can(keystore, tmp_path, monkeypatch, ros_domain):
    problem = probe(keystore, enclave_path(CONTROLLER), ros_domain)
    if problem:
        pytest.skip(f'no DDS security in this middleware: {problem}')
    with running_loop(tmp_path, monkeypatch, keystore) as (processes, recorder, open_env, secure):
        first_pose = recorder.poses[-1][1]
        outcomes = {'no security': intrude(open_env, ''),
                    'an enclave without permissions': intrude(secure, INTRUDER_ENCLAVE),
                    'the tracker enclave': intrude(secure, enclave_path('feature_tracker'))}
        recorder.spin(1.0)
        for who, outcome in outcomes.items():
            assert refused(outcome['enable']) and refused(outcome['set_parameter']), (who, outcome)
            topics = TRACKER_FORBIDDEN if who == 'the tracker enclave' else outcome['matched']
            forbidden = {t: outcome['matched'].get(t, 0) for t in topics}
            assert not any(forbidden.values()), (who, outcome)
        for who in ('no security', 'an enclave without permissions'):
            assert outcomes[who]['images_received'] == 0, (who, outcomes[who])
        assert recorder.state() == 'disabled'
        assert parameter(recorder, CONTROLLER, 'linear_velocity_limit') == FAST['linear_velocity_limit']
        assert np.allclose(recorder.poses[-1][1], first_pose, atol=1e-9), 'the camera moved'
        values = recorder.set_parameters(CONTROLLER, {'linear_velocity_limit': 3.5})
        assert values[0].successful, values   # the operator may (up: a lower limit may leave λ infeasible)
        assert parameter(recorder, CONTROLLER, 'linear_velocity_limit') == 3.5
        status, reason, _ = run_loop(recorder, processes, 60.0)
        assert status == 'converged', reason
