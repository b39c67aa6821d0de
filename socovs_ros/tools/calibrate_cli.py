"""socovs-calibrate: the camera's intrinsics, and the hand-eye transform offline from a bag or online.

    socovs-calibrate camera IMAGES|DIR|GLOB... --pattern circles|chessboard --cols 7 --rows 5 \
        --spacing 0.02 --out camera.yaml [--model plumb_bob|rational_polynomial|equidistant] [--radial 2]

    socovs-calibrate hand-eye --bag BAG --target TARGET.yaml|CASE.yaml --out hand_eye.yaml \\
        [--urdf config/robots/crs_a255.urdf --base-link base_link --tip-link tool0] \\
        [--image-topic /camera/image_raw --joint-topic /joint_states --camera-info CAMERA.yaml]
    socovs-calibrate online --target ... --out hand_eye.yaml [--stations 15] [--ros-args ...]

`camera` finds the grid in each image (vision.camera_calibration: cv2.findCirclesGrid or
findChessboardCorners), calibrates with cv2.calibrateCamera (cv2.fisheye for equidistant) and writes
the camera_calibration YAML that drivers load as camera_info_url (the format of ROS's camera_calibration,
so either tool's file works); it prints the RMS reprojection error of every image used.
`hand-eye` finds the stations of the bag (the arm at rest, `tools.calibrate_bag`), solves AX = XB
(`vision.hand_eye`: the five cv2.calibrateHandEye methods, the robust choice, outlier stations dropped,
the reprojection refinement), prints every station's residual and writes hand_eye.yaml: a ROS 2
parameters file for visual_servo_controller (`--params-file hand_eye.yaml` after the main one) with
the scenario form and T_base_target in its comments. `online` moves the arm through planned stations
and records the bag first (`tools.calibrate_online`).

Exit status: 0 written; 1 the calibration does not meet --max-rms-px or too few stations (nothing
written, the reason printed); 2 a bad file or argument (one line on stderr).
"""
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import xyz_rpy_deg_from_transform
from socovs_ros.core.robot import RobotModel
from socovs_ros.tools.calibrate_bag import RestRule, bag_stations
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.track_sources import Bag, sequence_files
from socovs_ros.vision.camera_calibration import MODELS as CAMERA_MODELS
from socovs_ros.vision.camera_calibration import PATTERNS, Grid, calibrate, calibration_yaml
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.hand_eye import HAND_EYE_METHODS, MIN_STATIONS, calibrate_hand_eye
from socovs_ros.vision.target import load_target_or_case
from socovs_ros.vision.tracker import DotTracker

DEFAULT_URDF = Path(__file__).resolve().parents[2] / 'config' / 'robots' / 'crs_a255.urdf'


def _pose_text(T: np.ndarray) -> tuple:
    xyz, rpy = xyz_rpy_deg_from_transform(T)
    return [round(float(v), 6) for v in xyz], [round(float(v), 4) for v in rpy]


def hand_eye_yaml(result, source: str, tip_link: str) -> str:
    """The parameters file: hand_eye for visual_servo_controller, the rest as comments."""
    xyz, rpy = _pose_text(result.T_tool_camera)
    target_xyz, target_rpy = _pose_text(result.T_base_target)
    used = np.flatnonzero(result.used)
    rms = '' if result.reprojection_px is None else \
        f', reprojection RMS {float(np.sqrt(np.mean(result.reprojection_px[used] ** 2))):.3f} px'
    return '\n'.join([
        f'# socovs-calibrate hand-eye from {source}: the camera optical frame in {tip_link} (T_tool_camera)',
        f'# {len(used)} of {len(result.used)} stations used (rejected: {result.rejected or "none"}); linear '
        f'method {result.method}{", refined on the reprojection error" if rms else ""}{rms}',
        f'# station residuals of T_base_target: median {np.median(result.residual_mm[used]):.3f} mm, '
        f'{np.median(result.residual_deg[used]):.4f} deg; max {result.residual_mm[used].max():.3f} mm, '
        f'{result.residual_deg[used].max():.4f} deg',
        f'# scenario form (robot: section): hand_eye: {{xyz: {xyz}, rpy_deg: {rpy}}}',
        f'#   target_in_base: {{xyz: {target_xyz}, rpy_deg: {target_rpy}}}',
        '# use: visual_servo_controller --ros-args --params-file config/crs_a255.yaml '
        '--params-file THIS_FILE',
        'visual_servo_controller:',
        '  ros__parameters:',
        f'    hand_eye: {xyz + rpy}     # [x, y, z (m), roll, pitch, yaw (deg)]', ''])


def station_table(result) -> str:
    lines = ['station  residual_mm  residual_deg  reprojection_px  used']
    for i, (mm, deg) in enumerate(zip(result.residual_mm, result.residual_deg)):
        px = 'n/a' if result.reprojection_px is None else f'{result.reprojection_px[i]:.3f}'
        lines.append(f'{i:7d}  {mm:11.3f}  {deg:12.4f}  {px:>15}  {"yes" if result.used[i] else "REJECTED"}')
    return '\n'.join(lines)


def add_hand_eye_arguments(parser) -> None:
    parser.add_argument('--target', required=True, metavar='TARGET.yaml',
                        help='the dot target: a target file (config/targets) or a case file (config/cases)')
    parser.add_argument('--out', required=True, metavar='hand_eye.yaml', help='the parameters file to write')
    parser.add_argument('--urdf', default=str(DEFAULT_URDF), help='the arm\'s URDF (default: the A255\'s)')
    parser.add_argument('--base-link', default='base_link')
    parser.add_argument('--tip-link', default='tool0')
    parser.add_argument('--image-topic', default='/camera/image_raw')
    parser.add_argument('--joint-topic', default='/joint_states')
    parser.add_argument('--camera-info', metavar='CAMERA.yaml',
                        help='intrinsics (default: the bag\'s CameraInfo)')
    parser.add_argument('--settle-s', type=float, default=RestRule.settle_s,
                        help='the arm must be still this long (s) before and after an image')
    parser.add_argument('--still-rad', type=float, default=RestRule.still_rad,
                        help='still: every joint within this many rad')
    parser.add_argument('--methods', default=','.join(HAND_EYE_METHODS),
                        help='comma-separated AX = XB methods to choose from')
    parser.add_argument('--max-rms-px', type=float, default=1.0,
                        help='refuse a calibration whose reprojection RMS over the used stations is above')


def calibrate_bag(args) -> int:
    """Stations from args.bag, the calibration, the report and the file; the exit status."""
    start = time.perf_counter()
    target = load_target_or_case(args.target)
    chain = RobotModel.from_urdf(args.urdf, args.base_link, args.tip_link)
    methods = [m.strip() for m in args.methods.split(',') if m.strip()]
    bag = Bag(args.bag, args.image_topic)
    try:
        camera = load_camera_info(args.camera_info) if args.camera_info else bag.camera()
        if camera is None:
            raise ConfigError('--camera-info: required (the bag has no CameraInfo)')
        rule = RestRule(args.settle_s, args.still_rad)
        stations, _, frames, tracked = bag_stations(bag, chain, DotTracker(target, camera), args.joint_topic,
                                                    rule)
    finally:
        bag.close()
    print(f'{frames} images, {tracked} tracked with the arm at rest, {len(stations)} stations')
    if len(stations) < MIN_STATIONS:
        print(f'socovs-calibrate: {len(stations)} stations, at least {MIN_STATIONS} needed: nothing written')
        return 1
    result = calibrate_hand_eye(stations, methods, K=camera.matrix, target_points=target.points)
    print(station_table(result))
    rms = float(np.sqrt(np.mean(result.reprojection_px[result.used] ** 2)))
    print(f'method {result.method} (median mm + deg: ' +
          ', '.join(f'{m} {v:.3f}' for m, v in result.candidates.items()) +
          f'), reprojection RMS {rms:.3f} px')
    if not rms <= args.max_rms_px:
        print(f'socovs-calibrate: reprojection RMS {rms:.3f} px above --max-rms-px {args.max_rms_px}: '
              'nothing written')
        return 1
    Path(args.out).write_text(hand_eye_yaml(result, args.bag, args.tip_link), encoding='utf-8')
    xyz, rpy = _pose_text(result.T_tool_camera)
    print(f'hand_eye: {xyz + rpy} -> {args.out} ({time.perf_counter() - start:.2f} s)')
    return 0


def calibrate_camera(args) -> int:
    """Intrinsics from the grid images; the exit status."""
    files = [f for spec in args.images for f in sequence_files(spec)]
    images = []
    for name in files:
        image = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise ConfigError(f'{name}: not an image OpenCV can decode')
        images.append(image)
    grid = Grid(args.pattern, args.cols, args.rows, args.spacing)
    result = calibrate(images, grid, args.model, args.radial)
    for k, error in zip(result.used, result.per_view_px):
        print(f'{files[k]}: RMS {error:.3f} px')
    c = result.camera
    print(f'{len(result.used)} of {len(files)} images; RMS {result.rms_px:.3f} px; fx {c.fx:.2f}, '
          f'fy {c.fy:.2f}, cx {c.cx:.2f}, cy {c.cy:.2f} px; {c.distortion_model} '
          f'{[round(d, 5) for d in c.distortion]}')
    Path(args.out).write_text(calibration_yaml(c, args.camera_name), encoding='utf-8')
    print(f'wrote {args.out}')
    return 0


def add_camera_parser(commands) -> None:
    camera = commands.add_parser('camera', help='intrinsics from images of a dot grid or a chessboard')
    camera.add_argument('images', nargs='+', help='image files, directories or glob patterns')
    camera.add_argument('--pattern', choices=PATTERNS, required=True,
                        help='circles: a symmetric grid of dark dots; chessboard: its inner corners')
    camera.add_argument('--cols', type=int, required=True, help='dots or inner corners per row')
    camera.add_argument('--rows', type=int, required=True, help='dots or inner corners per column')
    camera.add_argument('--spacing', type=float, required=True, help='centre or square spacing, m')
    camera.add_argument('--model', choices=CAMERA_MODELS, default='plumb_bob')
    camera.add_argument('--radial', type=int, default=2, help='plumb_bob: 2 radial coefficients (k3 = 0, as '
                        'camera_calibration) or 3')
    camera.add_argument('--camera-name', default='camera')
    camera.add_argument('--out', required=True, metavar='camera.yaml')


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-calibrate',
                           description='Hand-eye calibration of an eye-in-hand camera.')
    commands = parser.add_subparsers(dest='command', required=True, parser_class=OneLineParser)
    offline = commands.add_parser('hand-eye', help='from a rosbag2 of joint_states and images')
    offline.add_argument('--bag', required=True, metavar='PATH', help='rosbag2 directory or file')
    add_hand_eye_arguments(offline)
    add_camera_parser(commands)
    online = commands.add_parser('online', help='move the arm through stations, record, then solve')
    add_hand_eye_arguments(online)
    from socovs_ros.tools.calibrate_online import add_online_arguments, run_online
    add_online_arguments(online)
    args, ros_args = parser.parse_known_args(argv)
    try:
        if args.command == 'online':
            return run_online(args, ros_args, calibrate_bag)
        if ros_args:
            raise ConfigError(f'unrecognized arguments: {" ".join(ros_args)}')
        return calibrate_camera(args) if args.command == 'camera' else calibrate_bag(args)
    except (ConfigError, OSError, cv2.error) as error:
        print(f'socovs-calibrate: error: {error}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
