"""socovs-track: find a dot target in one image, print the dots and the pose.

    socovs-track IMAGE --camera-info config/camera_info/firefly_mv.yaml \\
        --target config/targets/crs_a255_dots.yaml [--json OUT] [--debug-image OUT.png]

Exit status: 0 when the target was found (status ok), 1 when the tracker reports another status
(lost, ambiguous, bad_image: the reason is printed and written to the JSON), 2 for a bad file or
argument (one line on stderr).
"""
import json
import sys

import cv2
import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, xyz_rpy_deg_from_transform
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.pose_estimation import POSE_METHODS
from socovs_ros.vision.target import load_target
from socovs_ros.vision.tracker import DotTracker, TrackResult


def read_image(path: str):
    """(image, encoding) of an image file as a camera would deliver it; ConfigError if unreadable."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as error:
        raise ConfigError(f'{path}: cannot read the image ({error.strerror})') from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise ConfigError(f'{path}: not an image OpenCV can decode')
    if image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    return image, 'bgr8' if image.ndim == 3 else 'mono8'


def result_record(result: TrackResult) -> dict:
    """The JSON record of a frame; camera_in_target as in scenarios: xyz, rpy_deg [roll, pitch, yaw]."""
    record = {
        'status': result.status,
        'reason': result.reason,
        'points_px': [None if lost else [float(u), float(v)]
                      for (u, v), lost in zip(result.points_px, result.lost)],
        'camera_in_target': None,
        'reprojection_error_px': None,
        'depths_m': None,
        'time_ms': result.time_ms,
    }
    if result.pose is not None:
        xyz, rpy_deg = xyz_rpy_deg_from_transform(invert_transform(result.pose.T_camera_target))
        record['camera_in_target'] = {'xyz': [float(v) for v in xyz], 'rpy_deg': [float(v) for v in rpy_deg]}
        record['reprojection_error_px'] = result.pose.reprojection_error_px
        record['depths_m'] = [float(z) for z in result.pose.depths_m]
    return record


def describe(record: dict) -> str:
    lines = [f'status: {record["status"]}' + (f' ({record["reason"]})' if record['reason'] else '')]
    for i, point in enumerate(record['points_px']):
        where = 'lost' if point is None else f'u {point[0]:.3f} px, v {point[1]:.3f} px'
        lines.append(f'  dot {i}: {where}')
    pose = record['camera_in_target']
    if pose is not None:
        lines.append('  camera in target: xyz [{:.4f}, {:.4f}, {:.4f}] m, rpy_deg [{:.3f}, {:.3f}, {:.3f}]'
                     .format(*pose['xyz'], *pose['rpy_deg']))
        lines.append(f'  reprojection error {record["reprojection_error_px"]:.3f} px, depths '
                     + ', '.join(f'{z:.4f}' for z in record['depths_m']) + ' m')
    lines.append(f'  {record["time_ms"]:.2f} ms')
    return '\n'.join(lines)


def debug_image(image: np.ndarray, result: TrackResult, tracker: DotTracker) -> np.ndarray:
    """The image with each found dot circled and numbered, and the model reprojected from the pose (+)."""
    if image.dtype != np.uint8:
        image = cv2.normalize(image, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)
    canvas = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    for i, (u, v) in enumerate(result.image_points_px):
        if not result.lost[i]:
            centre = (int(round(u)), int(round(v)))
            cv2.circle(canvas, centre, 6, (0, 200, 0), 1, cv2.LINE_AA)
            cv2.putText(canvas, str(i), (centre[0] + 8, centre[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.5,
                        (0, 200, 0), 1, cv2.LINE_AA)
    if result.pose is not None:
        for u, v in tracker.project(result.pose.T_camera_target):
            cv2.drawMarker(canvas, (int(round(u)), int(round(v))), (0, 0, 255), cv2.MARKER_CROSS, 10, 1)
    cv2.putText(canvas, result.status + (f': {result.reason}' if result.reason else ''), (5, 15),
                cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 255), 1, cv2.LINE_AA)
    return canvas


def main(argv=None) -> int:
    parser = OneLineParser(prog='socovs-track', description='Find a dot target in an image; print the dots '
                           'and the pose.')
    parser.add_argument('image', help='image file (8-bit grey or colour)')
    parser.add_argument('--camera-info', required=True, metavar='CAMERA.yaml',
                        help='ROS camera_calibration YAML (see config/camera_info/)')
    parser.add_argument('--target', required=True, metavar='TARGET.yaml',
                        help='dot target (see config/targets/)')
    parser.add_argument('--pose-method', choices=POSE_METHODS, default='auto', help='pose estimation method')
    parser.add_argument('--json', metavar='OUT', help='write the result as JSON')
    parser.add_argument('--debug-image', metavar='OUT.png',
                        help='write the image with what was found drawn on it')
    args = parser.parse_args(argv)
    try:
        camera = load_camera_info(args.camera_info)
        target = load_target(args.target)
        image, encoding = read_image(args.image)
        tracker = DotTracker(target, camera, pose_method=args.pose_method)
    except ConfigError as error:
        print(f'socovs-track: error: {error}', file=sys.stderr)
        return 2
    result = tracker.process(image, encoding)
    record = result_record(result)
    print(describe(record))
    try:
        if args.json:
            with open(args.json, 'w', encoding='utf-8') as stream:
                json.dump(record, stream, indent=2)
        if args.debug_image and not cv2.imwrite(args.debug_image, debug_image(image, result, tracker)):
            raise OSError(f'cannot write {args.debug_image} (unknown extension or directory)')
    except (OSError, cv2.error) as error:
        print(f'socovs-track: error: {error}', file=sys.stderr)
        return 2
    return 0 if result.status == 'ok' else 1


if __name__ == '__main__':
    sys.exit(main())
