"""A simulated eye-in-hand rig: the A255 of a255_exp3_rot60 carrying the camera at a known, off-nominal
hand-eye, the case's target fixed in the base; stations from the planner. The hand-eye tests use it,
and it measures the table of docs/real_robot.md:

    python -m socovs_ros.tools.hand_eye_sim [--draws 20] [--noise-px 0.3] [--stations 15]

prints the hand-eye error (median and worst over the noise draws) of the refined calibration, of the
linear methods alone and of cv2's AX = YB (Shah).
"""
import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from socovs_ros.core.hand_eye_stations import StationPlan, plan_stations
from socovs_ros.core.pose import invert_transform, theta_u, transform_from_xyz_rpy_deg, transform_points
from socovs_ros.core.robot import RobotModel
from socovs_ros.core.scenario import load_scenario
from socovs_ros.vision.hand_eye import Station, calibrate_hand_eye, solve_ax_yb
from socovs_ros.vision.pose_estimation import estimate_pose
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import target_from_mapping
from socovs_ros.vision.tracker import DotTracker

ROOT = Path(__file__).resolve().parents[2]
CASE = str(ROOT / 'config' / 'cases' / 'a255_exp3_rot60.yaml')
URDF = str(ROOT / 'config' / 'robots' / 'crs_a255.urdf')
#: the true mount: 3 mm, 4 mm, 2 mm and about 1 degree off the nominal one (50 mm along tool0's z)
TRUE_HAND_EYE = transform_from_xyz_rpy_deg([0.003, -0.004, 0.052], [1.0, -0.8, 1.2])


@dataclass
class Rig:
    scenario: object
    chain: RobotModel                # base_link -> tool0, no hand-eye
    target: object
    X_true: np.ndarray

    @property
    def camera(self):
        return self.scenario.camera

    @property
    def T_base_target(self):
        return self.scenario.robot.T_base_target

    def plan(self, **plan) -> list:
        """Stations planned with the NOMINAL hand-eye, from the case's initial joints."""
        nominal = self.chain.with_tool(self.scenario.robot.hand_eye)
        return plan_stations(nominal, self.camera, self.target.points, self.T_base_target,
                             self.scenario.robot.initial_joints, StationPlan(**plan))

    def true_view(self, q) -> np.ndarray:
        """T_camera_target at q with the true hand-eye."""
        return invert_transform(self.chain.forward(q) @ self.X_true) @ self.T_base_target

    def noisy_station(self, q, rng, noise_px: float) -> Station:
        """The exact projection plus Gaussian pixel noise, the pose by the tracker's estimator."""
        uv = self.camera.project(transform_points(self.true_view(q), self.target.points), distort=False)
        uv = uv + rng.normal(0.0, noise_px, uv.shape)
        pose = estimate_pose(uv, self.target.points, self.camera)
        return Station(self.chain.forward(q), pose.T_camera_target, uv)

    def rendered_station(self, q, seed: int) -> Station:
        """The rendered image (noise, blur) through the tracker; None when the tracker loses a dot."""
        image = render_target(self.camera, self.target, self.true_view(q),
                              RenderOptions(noise_sigma=2.0, blur_sigma=0.7, seed=seed)).image
        result = DotTracker(self.target, self.camera).process(image)
        if result.pose is None or result.status != 'ok':
            return None
        return Station(self.chain.forward(q), result.pose.T_camera_target, result.points_px)


def rig() -> Rig:
    scenario = load_scenario(CASE)
    return Rig(scenario, RobotModel.from_urdf(URDF, 'base_link', 'tool0'),
               target_from_mapping(scenario.target_points, scenario.target), TRUE_HAND_EYE)


def hand_eye_error(X: np.ndarray, X_true: np.ndarray):
    """(mm, deg) between two hand-eye transforms."""
    D = invert_transform(X_true) @ X
    return 1e3 * float(np.linalg.norm(D[:3, 3])), float(np.degrees(np.linalg.norm(theta_u(D[:3, :3]))))


def write_station_bag(path, r: Rig, stations, images_per_station: int = 4, rate_hz: float = 10.0,
                      joint_rate_hz: float = 50.0, move_s: float = 0.6) -> None:
    """A rosbag2 (MCAP) as socovs-calibrate online records it: at each station the arm rests for
    images_per_station images (rendered through the true mount), moving linearly in joint space between
    stations (images while moving too); joint_states at joint_rate_hz, CameraInfo with every image."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    Time, Header = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']

    def header(t, frame=''):
        return Header(stamp=Time(sec=int(t), nanosec=int(round((t - int(t)) * 1e9)) % 1_000_000_000),
                      frame_id=frame)
    schedule, t = [], 100.0           # (start, end, q_from, q_to): rest when q_from is q_to
    for i, q in enumerate(stations):
        if i:
            schedule.append((t, t + move_s, stations[i - 1], q))
            t += move_s
        schedule.append((t, t + images_per_station / rate_hz + 0.8, q, q))
        t = schedule[-1][1]

    def joints_at(time_s):
        for start, end, a, b in schedule:
            if start <= time_s <= end:
                return a + (b - a) * (time_s - start) / (end - start)
        return schedule[-1][3]
    cam = r.camera
    K = cam.matrix.reshape(-1)
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        c_js = writer.add_connection('/joint_states', 'sensor_msgs/msg/JointState', typestore=store)
        c_im = writer.add_connection('/camera/image_raw', 'sensor_msgs/msg/Image', typestore=store)
        c_ci = writer.add_connection('/camera/camera_info', 'sensor_msgs/msg/CameraInfo', typestore=store)
        for k in range(int((t - 100.0) * joint_rate_hz)):
            ts = 100.0 + k / joint_rate_hz
            msg = types['sensor_msgs/msg/JointState'](header=header(ts), name=list(r.chain.joint_names),
                                                      position=joints_at(ts), velocity=np.zeros(0),
                                                      effort=np.zeros(0))
            writer.write(c_js, int(ts * 1e9), store.serialize_cdr(msg, msg.__msgtype__))
        for k in range(int((t - 100.0) * rate_hz)):
            ts = 100.0 + (k + 0.5) / rate_hz
            view = invert_transform(r.chain.forward(joints_at(ts)) @ r.X_true) @ r.T_base_target
            options = RenderOptions(noise_sigma=2.0, blur_sigma=0.7, seed=k)
            image = render_target(cam, r.target, view, options).image
            msg = types['sensor_msgs/msg/Image'](header=header(ts, 'camera'), height=cam.height,
                                                 width=cam.width,
                                                 encoding='mono8', is_bigendian=0, step=cam.width,
                                                 data=image.reshape(-1))
            writer.write(c_im, int(ts * 1e9), store.serialize_cdr(msg, msg.__msgtype__))
            info = types['sensor_msgs/msg/CameraInfo'](
                header=header(ts, 'camera'), height=cam.height, width=cam.width, distortion_model='plumb_bob',
                d=np.zeros(5), k=K, r=np.eye(3).reshape(-1),
                p=np.hstack((cam.matrix, np.zeros((3, 1)))).reshape(-1),
                binning_x=0, binning_y=0,
                roi=types['sensor_msgs/msg/RegionOfInterest'](x_offset=0, y_offset=0, height=0, width=0,
                                                              do_rectify=False))
            writer.write(c_ci, int(ts * 1e9), store.serialize_cdr(info, info.__msgtype__))


def noise_table(draws: int, noise_px: float, stations: int) -> list:
    """[(what, (n, 2) errors mm, deg)] over `draws` noise draws (seeds 0..draws-1)."""
    r = rig()
    qs = r.plan(count=stations, image_margin_px=80.0)
    rows = {'refined on the reprojection error': [], 'linear methods alone (robust choice)': [],
            "cv2's AX = YB (Shah)": []}
    for seed in range(draws):
        rng = np.random.default_rng(seed)
        st = [r.noisy_station(q, rng, noise_px) for q in qs]
        refined = calibrate_hand_eye(st, K=r.camera.matrix, target_points=r.target.points)
        results = (refined.T_tool_camera, calibrate_hand_eye(st).T_tool_camera, solve_ax_yb(st)[0])
        for errors, X in zip(rows.values(), results):
            errors.append(hand_eye_error(X, r.X_true))
    return [(name, np.array(errors)) for name, errors in rows.items()]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description='Hand-eye calibration of the simulated A255 rig.')
    parser.add_argument('--draws', type=int, default=20)
    parser.add_argument('--noise-px', type=float, default=0.3)
    parser.add_argument('--stations', type=int, default=15)
    args = parser.parse_args(argv)
    print(f'{args.stations} stations, {args.noise_px} px noise, {args.draws} draws')
    for name, e in noise_table(args.draws, args.noise_px, args.stations):
        print(f'{name}: median {np.median(e[:, 0]):.2f} mm, {np.median(e[:, 1]):.3f} deg; '
              f'worst {e[:, 0].max():.2f} mm, {e[:, 1].max():.3f} deg')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
