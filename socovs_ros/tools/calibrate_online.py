"""socovs-calibrate online: move the arm through hand-eye stations, record a bag, then solve it.

The routine (an rclpy node of its own) needs the arm's `joint_states` and velocity controller
(`<joint_controller>/commands`, std_msgs/Float64MultiArray, the chain's joint order) and the camera's
`camera/image_raw` and `camera/camera_info`; the target must be in view at the start. It
1. tracks the target in the first image and places it in the base with the nominal hand-eye;
2. plans `--stations` arm poses inside the joint limits with the target in view (core.hand_eye_stations);
3. drives the joints to each in turn (q̇ = gain·(q* − q), inside --max-joint-speed and the URDF's speed
   limits), commands zero and rests --rest-s while everything is recorded; then back to the start;
4. solves the bag like `socovs-calibrate hand-eye`.
It stops the arm (zero command) and exits 2 on any gate: joint_states older than --joint-timeout,
a joint leaving its range by the margin, a station not reached within --move-timeout, no target at
the start, Ctrl-C. The bag stays in --bag-dir for a rerun offline.
"""
import time
from pathlib import Path

import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.hand_eye_stations import StationPlan, plan_stations
from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.core.robot import RobotModel
from socovs_ros.tools.run_bag import RunBag, offered, type_name
from socovs_ros.vision.hand_eye import MIN_STATIONS
from socovs_ros.vision.target import load_target_or_case
from socovs_ros.vision.tracker import DotTracker

CONTROL_PERIOD_S = 0.02
REACHED_RAD = 1e-3
GAIN = 2.0                     # 1/s: the joint error's time constant is 0.5 s away from the speed limit


def add_online_arguments(parser) -> None:
    parser.add_argument('--stations', type=int, default=15, help='how many stations (>= 3)')
    parser.add_argument('--nominal-hand-eye', default='0,0,0.05,0,0,0', metavar='X,Y,Z,ROLL,PITCH,YAW_DEG',
                        help='the mount as designed (T_tool_camera), to plan stations with the target '
                        'in view')
    parser.add_argument('--spread-rad', type=float, default=StationPlan.spread_rad,
                        help='stations within this many rad of the start in every joint')
    parser.add_argument('--image-margin-px', type=float, default=80.0,
                        help='planned target points this far inside the image (covers the mount\'s error)')
    parser.add_argument('--joint-margin-rad', type=float, default=StationPlan.joint_margin_rad)
    parser.add_argument('--max-joint-speed', type=float, default=0.3, help='rad/s, every joint')
    parser.add_argument('--rest-s', type=float, default=1.5, help='rest at each station (s)')
    parser.add_argument('--move-timeout', type=float, default=20.0, help='s to reach a station')
    parser.add_argument('--joint-timeout', type=float, default=0.5, help='joint_states older than this stop')
    parser.add_argument('--joint-controller', default='forward_velocity_controller')
    parser.add_argument('--bag-dir', default='hand_eye_bag', help='where the recording goes (replaced)')


class Routine:
    """The node: records every input to the bag, keeps the newest joints and image, commands the arm."""

    def __init__(self, args, chain: RobotModel):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
        from sensor_msgs.msg import CameraInfo, Image, JointState
        from std_msgs.msg import Float64MultiArray
        self.rclpy, self.chain, self.args = rclpy, chain, args
        self.node = rclpy.create_node('hand_eye_calibration')
        self.bag = RunBag(Path(args.bag_dir))
        self.joints, self.joints_at, self.image, self.camera_info = None, -np.inf, None, None
        self.command = Float64MultiArray
        self.publisher = self.node.create_publisher(
            Float64MultiArray, f'{args.joint_controller}/commands',
            QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE))
        for msg_type, topic, handler in ((JointState, args.joint_topic, self._on_joints),
                                         (Image, args.image_topic, self._on_image),
                                         (CameraInfo, args.image_topic.rsplit('/', 1)[0] + '/camera_info',
                                          self._on_camera_info)):
            self._record(msg_type, topic, handler, qos_profile_sensor_data)

    def _record(self, msg_type, topic: str, handler, qos) -> None:
        from rclpy.serialization import deserialize_message
        name, text = '/' + topic.lstrip('/'), type_name(msg_type)

        def on_message(data: bytes) -> None:
            self.bag.write(name, text, data, time.time_ns(), offered(self.node, name, self.bag))
            handler(deserialize_message(data, msg_type))
        self.node.create_subscription(msg_type, topic, on_message, qos, raw=True)

    def _on_joints(self, msg) -> None:
        index = {n: i for i, n in enumerate(msg.name)}
        if all(n in index for n in self.chain.joint_names) and len(msg.position) == len(msg.name):
            self.joints = np.array([msg.position[index[n]] for n in self.chain.joint_names])
            self.joints_at = time.monotonic()

    def _on_image(self, msg) -> None:
        self.image = msg

    def _on_camera_info(self, msg) -> None:
        self.camera_info = msg

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            left = max(end - time.monotonic(), 0.0)
            self.rclpy.spin_once(self.node, timeout_sec=min(CONTROL_PERIOD_S, left))

    def publish(self, qdot) -> None:
        self.publisher.publish(self.command(data=[float(v) for v in qdot]))

    def current(self) -> np.ndarray:
        """The newest joints, or ConfigError (after a zero command) when they are too old."""
        if time.monotonic() - self.joints_at > self.args.joint_timeout:
            self.publish(np.zeros(self.chain.n))
            raise ConfigError(f'{self.args.joint_topic}: no joint_states for {self.args.joint_timeout} s: '
                              'stopped')
        return self.joints

    def move_to(self, goal: np.ndarray) -> None:
        """Drive the joints to goal (gates: joint_states age, joint range, move_timeout)."""
        speed = np.minimum(self.chain.velocity, self.args.max_joint_speed)
        low = self.chain.lower + 0.5 * self.args.joint_margin_rad
        high = self.chain.upper - 0.5 * self.args.joint_margin_rad
        deadline = time.monotonic() + self.args.move_timeout
        while True:
            q = self.current()
            if np.any(q < low) or np.any(q > high):
                self.publish(np.zeros(self.chain.n))
                worst = self.chain.joint_names[int(np.argmin(np.minimum(q - low, high - q)))]
                raise ConfigError(f'joint {worst} '
                                  'within half the joint margin of its limit: stopped')
            error = goal - q
            if np.abs(error).max() < REACHED_RAD:
                break
            if time.monotonic() > deadline:
                self.publish(np.zeros(self.chain.n))
                raise ConfigError(f'station not reached within {self.args.move_timeout} s: stopped')
            self.publish(np.clip(GAIN * error, -speed, speed))
            self.spin(CONTROL_PERIOD_S)
        self.publish(np.zeros(self.chain.n))

    def close(self) -> None:
        try:
            self.publish(np.zeros(self.chain.n))
            self.spin(0.1)
        finally:
            self.bag.close()
            self.node.destroy_node()


def _start(routine: Routine, args, target):
    """(q0, T_base_target) from the first joints and image (a gate: the target in view)."""
    from socovs_ros.nodes.conversions import camera_from_msg, image_from_msg
    deadline = time.monotonic() + 10.0
    while routine.joints is None or routine.image is None or routine.camera_info is None:
        if time.monotonic() > deadline:
            raise ConfigError(f'no joint_states, image or camera_info within 10 s on {args.joint_topic}, '
                              f'{args.image_topic}')
        routine.spin(0.1)
    camera = camera_from_msg(routine.camera_info)
    result = DotTracker(target, camera).process(image_from_msg(routine.image), routine.image.encoding)
    if result.status != 'ok':
        raise ConfigError(f'the target is not in view at the start ({result.status}: {result.reason})')
    nominal = [float(v) for v in args.nominal_hand_eye.split(',')]
    X = transform_from_xyz_rpy_deg(nominal[:3], nominal[3:])
    q0 = routine.current().copy()
    return q0, routine.chain.forward(q0) @ X @ result.pose.T_camera_target, routine.chain.with_tool(X), camera


def run_online(args, ros_args, solve) -> int:
    """The routine, then `solve(args)` on its bag (the exit status)."""
    import rclpy
    if args.stations < MIN_STATIONS:
        raise ConfigError(f'--stations: at least {MIN_STATIONS}, got {args.stations}')
    target = load_target_or_case(args.target)
    chain = RobotModel.from_urdf(args.urdf, args.base_link, args.tip_link)
    rclpy.init(args=['socovs-calibrate', *ros_args])
    routine = Routine(args, chain)
    try:
        q0, T_base_target, camera_arm, camera = _start(routine, args, target)
        plan = StationPlan(count=args.stations, spread_rad=args.spread_rad,
                           joint_margin_rad=args.joint_margin_rad,
                           image_margin_px=args.image_margin_px)
        stations = plan_stations(camera_arm, camera, target.points, T_base_target, q0, plan)
        routine.spin(0.5)                 # the newest joint_states again after planning
        for k, q in enumerate(stations):
            routine.move_to(q)
            routine.spin(args.rest_s)
            print(f'station {k + 1}/{len(stations)} recorded', flush=True)
        routine.move_to(q0)
    except KeyboardInterrupt:
        raise ConfigError('interrupted: stopped') from None
    finally:
        routine.close()
        rclpy.try_shutdown()
    args.bag = args.bag_dir
    return solve(args)
