"""Recording the loop: an in-process rclpy node on the loop's domain, and the run it records.

`LoopRecorder` subscribes to the true camera pose, the features, the twist, the controller's and the
command watchdog's status and, with an arm, the joint states and the joint commands (for a rosbag2 of
the run also to the images, CameraInfo, target pose, tracker status and /diagnostics), and calls the
controller's services; `run_loop` enables the controller and waits for convergence or failure;
`build_trajectory` turns the recording into a core.trajectory.Trajectory, `executed_joints` into the
joint positions and velocities the arm reported, and `joint_summary` into the joint metrics of
socovs-sim.
"""
import os
import time
from pathlib import Path
from typing import List, Optional

import numpy as np

from socovs_ros.tools.ros_processes import CONTROLLER, WATCHDOG, NodeProcesses
from socovs_ros.tools.run_bag import RunBag, offered, type_name

#: After servoing began, a loop that stays 'lost' or 'fault' this long has failed.
FAILURE_PERSISTENCE_S = 3.0
PROGRESS_PERIOD_S = 3.0


def bag_topics(debug_image: bool = False) -> dict:
    """What the bag records besides the topics the recorder analyses: topic -> (type, QoS).

    Images and CameraInfo with the camera's sensor-data QoS; with `debug_image` the tracker's JPEG debug
    image too (~/debug_image/compressed: the raw bgr8 one, 0.9 MB a frame, stalled the loop's reliable
    topics by up to 2.9 s when recorded, see docs/demo.md).
    """
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image
    reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    debug = {'feature_tracker/debug_image/compressed': (CompressedImage, qos_profile_sensor_data)}
    return {'camera/image_raw': (Image, qos_profile_sensor_data),
            'camera/camera_info': (CameraInfo, qos_profile_sensor_data),
            'feature_tracker/target_pose': (PoseStamped, reliable),
            'feature_tracker/status': (DiagnosticStatus, reliable),
            '/diagnostics': (DiagnosticArray, reliable), **(debug if debug_image else {})}


class LoopRecorder:
    """An in-process rclpy node on the loop's domain that records topics and calls the services.

    `joint_states` (best effort: it accepts a reliable joint_state_broadcaster too) and
    `<joint_controller>/commands` appear only when an arm publishes them. With `bag`, every topic of the
    run (bag_topics(debug_image) and the ones it analyses) is also written, as received, to a rosbag2 in
    MCAP at that directory (run_bag.RunBag), closed by `close`. With `enclave` (the operator's, under the
    ROS_SECURITY_* environment), it joins a loop that runs with security enforced.
    """

    def __init__(self, domain_id: int, twist_topic: str = 'servo_node/delta_twist_cmds',
                 bag: Optional[Path] = None, joint_controller: str = 'forward_velocity_controller',
                 watchdog: bool = True, enclave: Optional[str] = None, debug_image: bool = False):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from geometry_msgs.msg import PolygonStamped, PoseStamped, TwistStamped
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from rclpy.signals import SignalHandlerOptions
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import SetBool

        from socovs_ros.nodes import conversions as c

        self._rclpy, self._c = rclpy, c
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'   # read by the middleware at init
        self.context = rclpy.Context()
        args = ['socovs_loop_recorder'] + (['--ros-args', '--enclave', enclave] if enclave else [])
        rclpy.init(args=args, context=self.context, domain_id=domain_id,
                   signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node('socovs_loop_recorder', context=self.context)
        self.executor = rclpy.executors.SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        reliable = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
        self.poses: List[tuple] = []       # (stamp s, T_target_camera)
        self.features: List[tuple] = []    # (stamp s, (n, 2) px)
        self.twists: List[tuple] = []      # (stamp s, twist (6,))
        self.statuses: List[tuple] = []    # (receive time s, state, values dict)
        self.joint_states: List[tuple] = []    # (stamp s, names, positions, velocities) as received
        self.joint_commands: List[tuple] = []  # (receive time s, joint velocities) as commanded
        self.watchdog_statuses: List[tuple] = []   # (receive time s, state, values) of command_watchdog
        self.watchdog = watchdog           # the loop has a command_watchdog: ready() waits for it too
        self.bag = None if bag is None else RunBag(bag)
        self.closed = False

        def stamp(m):
            return c.stamp_to_seconds(m.header.stamp)

        self._subscribe(PoseStamped, 'mock_camera_robot/camera_pose', reliable,
                        lambda m: self.poses.append((stamp(m), c.transform_from_pose_msg(m))))
        self._subscribe(PolygonStamped, 'feature_tracker/features', reliable,
                        lambda m: self.features.append((stamp(m),
                                                        np.array([[p.x, p.y] for p in m.polygon.points]))))
        self._subscribe(TwistStamped, twist_topic, reliable,
                        lambda m: self.twists.append((stamp(m), c.twist_from_msg(m))))
        self._subscribe(DiagnosticStatus, f'{CONTROLLER}/status', reliable,
                        lambda m: self.statuses.append((time.time(), m.message, c.diagnostic_values(m))))
        self._subscribe(DiagnosticStatus, f'{WATCHDOG}/status', reliable,
                        lambda m: self.watchdog_statuses.append((time.time(), m.message,
                                                                 c.diagnostic_values(m))))
        self._subscribe(JointState, 'joint_states', qos_profile_sensor_data,
                        lambda m: self.joint_states.append((stamp(m), tuple(m.name), np.array(m.position),
                                                            np.array(m.velocity))))
        self._subscribe(Float64MultiArray, f'{joint_controller}/commands', reliable,
                        lambda m: self.joint_commands.append((time.time(), np.array(m.data))))
        if self.bag is not None:
            for topic, (msg_type, qos) in bag_topics(debug_image).items():
                self._subscribe(msg_type, topic, qos, None)
        self.enable_client = self.node.create_client(SetBool, f'{CONTROLLER}/enable')
        self.enabled_at = -np.inf          # wall-clock time of the last successful ~/enable call

    def _subscribe(self, msg_type, topic: str, qos, handler) -> None:
        """A raw subscription: the CDR bytes go to the bag (if any), `handler` gets the message."""
        from rclpy.serialization import deserialize_message
        name, type_text = '/' + topic.lstrip('/'), type_name(msg_type)

        def on_message(data: bytes) -> None:
            if self.bag is not None:
                self.bag.write(name, type_text, data, time.time_ns(), offered(self.node, name, self.bag))
            if handler is not None:
                handler(deserialize_message(data, msg_type))
        self.node.create_subscription(msg_type, topic, on_message, qos, raw=True)

    def spin(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=min(0.05, max(0.0, deadline - time.monotonic())))

    def spin_until(self, condition, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if condition():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(condition())

    def call(self, client, request, timeout: float = 10.0):
        """Call a service and wait for the response (None on timeout)."""
        if not client.wait_for_service(timeout_sec=timeout):
            return None
        future = client.call_async(request)
        self.spin_until(future.done, timeout)
        return future.result() if future.done() else None

    def enable(self, on: bool = True, timeout: float = 10.0) -> bool:
        from std_srvs.srv import SetBool
        response = self.call(self.enable_client, SetBool.Request(data=on), timeout)
        return bool(response and response.success)

    def set_parameters(self, node: str, values: dict, timeout: float = 10.0):
        """SetParameters on a node (what `ros2 param set` does): the list of SetParametersResult."""
        from rclpy.parameter import Parameter
        from rclpy.parameter_client import AsyncParameterClient
        client = AsyncParameterClient(self.node, node)
        if not client.wait_for_services(timeout_sec=timeout):
            raise TimeoutError(f'{node}: parameter services not available')
        future = client.set_parameters([Parameter(k, value=v) for k, v in values.items()])
        self.spin_until(future.done, timeout)
        if not future.done():
            raise TimeoutError(f'{node}: set_parameters timed out')
        return list(future.result().results)

    def state(self) -> Optional[str]:
        return self.statuses[-1][1] if self.statuses else None

    def ready(self) -> bool:
        """Images, features, a controller that reports no missing input (camera_info, goal, ...) and, in
        a loop with one, the command watchdog up."""
        return bool(self.statuses) and self.statuses[-1][2].get('reason') == '' and bool(self.features) \
            and bool(self.poses) and (bool(self.watchdog_statuses) or not self.watchdog)

    def close(self) -> None:
        """Stop the node and finish the bag; once (later calls do nothing)."""
        if self.closed:
            return
        self.closed = True
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
        if self.bag is not None:
            self.bag.close()


def build_trajectory(recorder: LoopRecorder, scenario, start: float = -np.inf):
    """The run as a Trajectory sampled at the camera poses, from the last pose before `start` (s).

    Features are the true projections of the target at the true pose, as in the simulator. The twist
    after each sample is the last one commanded before the next; with an arm that reports its joint
    states, the camera twist it executed, J(q) q̇ in the camera frame (joint space commands no twist).
    """
    from socovs_ros.core.pose import points_in_frame
    from socovs_ros.core.trajectory import Trajectory
    poses = sorted(recorder.poses, key=lambda p: p[0])
    poses = poses[_first_at(np.array([p[0] for p in poses]), start):]
    if not poses:
        raise RuntimeError('no camera pose was recorded')
    times = sample_times(recorder, start)
    if scenario.robot is not None and recorder.joint_states:
        q, qdot = executed_joints(recorder, scenario.robot.model, times)
        twists = np.array([scenario.robot.model.camera_jacobian(qk, pose=False)[1] @ vk
                           for qk, vk in zip(q, qdot)])
    else:
        twists = _held(recorder.twists, times)

    def project(T):
        return scenario.camera.project(points_in_frame(T, scenario.target_points))

    return Trajectory(times=times - times[0], camera_poses=np.array([p[1] for p in poses]),
                      features_px=np.array([project(p[1]) for p in poses]), twists=twists,
                      desired_features_px=project(scenario.desired_pose), desired_pose=scenario.desired_pose,
                      target_points=scenario.target_points,
                      image_size=(scenario.camera.width, scenario.camera.height),
                      image_bounds=scenario.image_bounds)


def sample_times(recorder: LoopRecorder, start: float = -np.inf) -> np.ndarray:
    """The stamps (s) of build_trajectory's samples: the camera poses from the last before `start` on."""
    stamps = np.sort([p[0] for p in recorder.poses])
    return stamps[_first_at(stamps, start):]


def _first_at(stamps: np.ndarray, start: float) -> int:
    """Index of the last stamp at or before `start` (0 when none is)."""
    return max(0, int(np.searchsorted(stamps, start, side='right')) - 1)


def _held(commands: List[tuple], times: np.ndarray) -> np.ndarray:
    """(N, 6): after each sample time, the last twist commanded before the next sample (zero before any)."""
    command_times = np.array([t for t, _ in commands])
    values = np.array([w for _, w in commands]).reshape(-1, 6)
    held = np.zeros((len(times), 6))
    for k in range(len(times)):
        end = times[k + 1] if k + 1 < len(times) else np.inf
        before = np.flatnonzero(command_times < end)
        if before.size:
            held[k] = values[before[-1]]
    return held


def executed_joints(recorder: LoopRecorder, robot, times: Optional[np.ndarray] = None,
                    start: float = -np.inf) -> tuple:
    """The joint states the arm reported, in `robot`'s joint order: (q (N, n), q̇ (N, n)).

    All of them from the last before `start` on, or at `times` (s: the last state stamped at or before
    each; the mock stamps its joint states, image and camera pose alike). q̇ is the reported velocity
    (a joint_state_broadcaster's velocity interface); a message without one gets the positions'
    difference quotient.
    """
    states = sorted(recorder.joint_states, key=lambda s: s[0])
    if not states:
        raise RuntimeError('no joint_states were recorded')
    stamps = np.array([s[0] for s in states])
    order = [[list(names).index(name) for name in robot.joint_names] for _, names, _, _ in states]
    q = np.array([position[k] for (_, _, position, _), k in zip(states, order)])
    qdot = np.array([velocity[k] if len(velocity) == len(position) else np.full(robot.n, np.nan)
                     for (_, _, position, velocity), k in zip(states, order)])
    if len(states) > 1:
        qdot = np.where(np.isnan(qdot), np.gradient(q, stamps, axis=0), qdot)
    qdot = np.nan_to_num(qdot)
    if times is None:
        first = _first_at(stamps, start)
        return q[first:], qdot[first:]
    index = np.clip(np.searchsorted(stamps, times, side='right') - 1, 0, len(stamps) - 1)
    return q[index], qdot[index]


def joint_summary(recorder: LoopRecorder, robot, start: float = -np.inf) -> dict:
    """socovs-sim's joint metrics of the EXECUTED joint states from `start` on: min_joint_margin (signed,
    rad or m; negative: outside the range), joint_limits_violated, max_joint_speed_ratio (|q̇|/limit),
    and how many joint states and joint commands were received."""
    from socovs_ros.core.metrics import joint_metrics
    q, qdot = executed_joints(recorder, robot, start=start)
    metrics = joint_metrics(robot, q, qdot, [], [])
    keys = ('min_joint_margin', 'joint_limits_violated', 'max_joint_speed_ratio')
    return {**{key: metrics[key] for key in keys}, 'joint_states_received': len(recorder.joint_states),
            'joint_commands_received': len(recorder.joint_commands)}


def run_loop(recorder: LoopRecorder, processes: NodeProcesses, timeout: float,
             progress=None, start_timeout: float = 30.0) -> tuple:
    """Enable the controller once it reports, servo until converged; (status, reason, servo seconds)."""
    started = recorder.spin_until(lambda: recorder.ready() or bool(processes.dead()), start_timeout)
    if not started or processes.dead():
        return 'failed', _start_problem(recorder, processes), 0.0
    recorder.enabled_at = time.time()
    if not recorder.enable(True):
        return 'failed', f'{CONTROLLER}/enable did not answer', 0.0
    start = time.monotonic()
    last_progress, bad_since = start, None
    while True:
        recorder.spin(0.05)
        now = time.monotonic()
        state = recorder.state()
        values = recorder.statuses[-1][2] if recorder.statuses else {}
        if progress is not None and now - last_progress >= PROGRESS_PERIOD_S:
            last_progress = now
            progress(now - start, state, values)
        if state == 'converged':
            return 'converged', f'converged at controller tick {values.get("tick")}', now - start
        dead = processes.dead()
        if dead:
            name = next(iter(dead))
            return 'failed', f'{name} exited with code {dead[name]}: {processes.log_tail(name)}', now - start
        bad_since = (bad_since or now) if state in ('lost', 'fault') else None
        if bad_since is not None and now - bad_since > FAILURE_PERSISTENCE_S:
            return state, f'{state} for {FAILURE_PERSISTENCE_S:g} s: {values.get("reason", "")}', now - start
        if now - start > timeout:
            return 'timeout', (f'not converged after {timeout:g} s (state {state}, feature error '
                               f'{values.get("feature_error_max_px", "?")} px)'), now - start


def _start_problem(recorder: LoopRecorder, processes: NodeProcesses) -> str:
    dead = processes.dead()
    if dead:
        name = next(iter(dead))
        return f'{name} exited with code {dead[name]}: {processes.log_tail(name)}'
    received = (('controller status', recorder.statuses), ('features', recorder.features),
                ('camera poses', recorder.poses),
                ('command watchdog status', recorder.watchdog_statuses or not recorder.watchdog))
    missing = [what for what, got in received if not got]
    if not missing:
        return f'the controller is not ready: {recorder.statuses[-1][2].get("reason")}'
    return f'no {", ".join(missing)} within the start timeout (logs in {processes.log_dir})'


def longest_gap(stamps) -> float:
    """Longest interval between successive stamps (s); 0 for fewer than two."""
    return float(np.diff(np.sort(stamps)).max()) if len(stamps) > 1 else 0.0
