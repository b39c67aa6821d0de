"""socovs-track: find a dot target in an image, a sequence of images or a rosbag2; the dots and the pose.

    socovs-track IMAGE --camera-info config/camera_info/firefly_mv.yaml \\
        --target config/targets/crs_a255_dots.yaml [--hint POSE|POINTS] [--json OUT] [--debug-image OUT.png]
    socovs-track --sequence DIR|GLOB --camera-info CAMERA.yaml --target TARGET.yaml --out DIR [--hint ...]
    socovs-track --bag PATH --topic /camera/image_raw [--target TARGET.yaml] --out DIR [--camera-info ...]

`--target` is a target file or a case file (its target_points and target: mapping); a bag directory
holding target.yaml (socovs-demo writes the target it used there) needs none.

`--hint` orders dots of identical sizes at the first frame: the pose of the target in the camera,
`x,y,z,roll,pitch,yaw_deg` (m, degrees), or the image points `u0,v0,u1,v1,...` (distorted pixels, in
target order). A sequence or a bag is tracked in order the way the feature_tracker node does
(`vision.session`: the hint at the first frame, then the previous frame; after a loss the last good
pose) and writes to --out: frames.json and frames.csv (per frame: status, reason, points: the
undistorted `points_px`, which feed the controller, and the measured centroids in the distorted
image, `image_points_px`; pose, reprojection error) and contact_sheet.png (every frame's debug image,
at most CONTACT_SHEET_FRAMES evenly spaced), and prints how many frames were not ok for each reason.
A bag's CameraInfo (the image topic's sibling camera_info first) is used unless --camera-info is given.

Every tracker option is a flag named like the feature_tracker parameter (core.schema.TRACKER,
docs/parameters.md): `--min-area-px 30`, `--max-axis-ratio 5`, `--correct-perspective-bias false`;
a value outside its range, or a misspelt flag, exits 2 with one line (naming the nearest flag). Each
record lists the blobs the frame did not use as dots, `rejected` ({u, v, reason}: distorted px and
vision.dot_measurement.REJECTIONS), which the debug image draws.

Exit status: 0 when the target was found in every frame (status ok), 1 when the tracker reports
another status for some frame (lost, ambiguous, bad_image: the reason is printed and written), 2 for
a bad file or argument (one line on stderr).
"""
import csv
import json
import re
import sys
from dataclasses import asdict
from pathlib import Path

import cv2
import numpy as np

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.tools.cli import OneLineParser
from socovs_ros.tools.track_sources import BAG_TARGET, Bag, Frame, read_image, sequence_files, sequence_frames
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.debug_view import debug_image
from socovs_ros.vision.fiducial_tracker import make_tracker
from socovs_ros.vision.pose_estimation import estimate_pose, undistort_pixels
from socovs_ros.vision.session import TrackingSession
from socovs_ros.vision.target import load_target_or_case
from socovs_ros.vision.tracker import TrackResult
from socovs_ros.vision.tracker_parameters import OPTION_SPECS, tracker_options

CONTACT_SHEET_FRAMES = 48
CONTACT_SHEET_COLUMNS = 6
THUMBNAIL_WIDTH = 320


def result_record(result: TrackResult) -> dict:
    """The JSON record of a frame; camera_in_target as in scenarios: xyz, rpy_deg [roll, pitch, yaw]."""
    record = {
        'status': result.status,
        'reason': result.reason,
        'points_px': _points(result.points_px, result.lost),
        'image_points_px': _points(result.image_points_px, result.lost),
        'camera_in_target': None,
        'reprojection_error_px': None,
        'depths_m': None,
        'time_ms': result.time_ms,
        'rejected': [{'u': float(u), 'v': float(v), 'reason': tag} for u, v, tag in result.rejected],
    }
    if result.pose is not None:
        xyz, rpy_deg = xyz_rpy_deg_from_transform(invert_transform(result.pose.T_camera_target))
        record['camera_in_target'] = {'xyz': [float(v) for v in xyz], 'rpy_deg': [float(v) for v in rpy_deg]}
        record['reprojection_error_px'] = result.pose.reprojection_error_px
        record['depths_m'] = [float(z) for z in result.pose.depths_m]
    return record


def _points(points: np.ndarray, lost: np.ndarray) -> list:
    return [None if gone else [float(u), float(v)] for (u, v), gone in zip(points, lost)]


def reason_counts(records: list) -> dict:
    """How many frames were not ok for each reason, its numbers left out (the dots' indices, pixels)."""
    counts = {}
    for r in records:
        if r['status'] != 'ok':
            key = f'{r["status"]}: ' + re.sub(r'\d+(\.\d+)?', '#', r['reason'])
            counts[key] = counts.get(key, 0) + 1
    return dict(sorted(counts.items(), key=lambda item: -item[1]))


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


def parse_hint(text: str, target, camera) -> np.ndarray:
    """T_camera_target from --hint: 6 numbers (a pose) or 2 per target dot (image points)."""
    try:
        values = [float(v) for v in text.replace(' ', '').split(',') if v]
    except ValueError:
        raise ConfigError(f'--hint {text!r}: expected comma-separated numbers') from None
    n = len(target.points)
    if len(values) == 6 and n != 3:
        return transform_from_xyz_rpy_deg(values[:3], values[3:])
    if len(values) != 2 * n or not np.all(np.isfinite(values)):
        raise ConfigError(f'--hint: expected x,y,z,roll,pitch,yaw_deg or {n} image points u,v '
                          f'({2 * n} numbers), got {len(values)} numbers')
    points, _ = undistort_pixels(camera, np.array(values).reshape(n, 2))
    pose = estimate_pose(points, target.points, camera, planar=target.planar)
    if pose is None or pose.failure:
        raise ConfigError(f'--hint: no pose of the target fits these image points'
                          f'{f" ({pose.failure})" if pose is not None else ""}')
    return pose.T_camera_target


def track_stream(frames, session: TrackingSession, out: Path) -> int:
    """Track frames in order; write frames.json, frames.csv and contact_sheet.png to `out`; exit code."""
    records, sheet = [], []
    for frame in frames:
        result = _track(session, frame)
        record = {'frame': frame.name, 'stamp': frame.stamp, **result_record(result)}
        records.append(record)
        print(f'{frame.name}: {record["status"]}' + (f' ({record["reason"]})' if record['reason'] else ''))
        if frame.image is not None:
            sheet.append((frame.name, debug_image(frame.image, result, session.tracker)))
    if not records:
        raise ConfigError('no frames to track')
    out.mkdir(parents=True, exist_ok=True)
    with open(out / 'frames.json', 'w', encoding='utf-8') as stream:
        json.dump(records, stream, indent=1)
    write_csv(out / 'frames.csv', records)
    if sheet and not cv2.imwrite(str(out / 'contact_sheet.png'), contact_sheet(sheet)):
        raise OSError(f'cannot write {out / "contact_sheet.png"}')
    ok = sum(r['status'] == 'ok' for r in records)
    for reason, count in reason_counts(records).items():
        print(f'{count} x {reason}')
    print(f'{ok} of {len(records)} frames ok; wrote {out}/frames.json, frames.csv, contact_sheet.png')
    return 0 if ok == len(records) else 1


def _track(session: TrackingSession, frame: Frame) -> TrackResult:
    if frame.image is None:      # a bag message that does not decode: bad_image, with the reason
        return TrackResult.nothing(len(session.tracker.target.points), 'bad_image', frame.error)
    return session.process(frame.image, frame.encoding, frame.stamp)[0]


def write_csv(path: Path, records: list) -> None:
    """One row per frame: frame, stamp, status, reason, u0, v0, ... (points_px: undistorted), image_u0,
    image_v0, ... (image_points_px: the measured centroids, distorted), x, y, z, roll, pitch, yaw_deg
    (camera in target), reprojection_error_px (empty where lost or unknown)."""
    n = len(records[0]['points_px'])
    header = ['frame', 'stamp', 'status', 'reason'] + [f'{axis}{i}' for i in range(n) for axis in 'uv'] + \
        [f'image_{axis}{i}' for i in range(n) for axis in 'uv'] + \
        ['x', 'y', 'z', 'roll_deg', 'pitch_deg', 'yaw_deg', 'reprojection_error_px']
    with open(path, 'w', newline='', encoding='utf-8') as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        for r in records:
            points = [c for key in ('points_px', 'image_points_px') for p in r[key]
                      for c in (p if p is not None else ('', ''))]
            pose = r['camera_in_target']
            pose = pose['xyz'] + pose['rpy_deg'] if pose is not None else [''] * 6
            error = '' if r['reprojection_error_px'] is None else r['reprojection_error_px']
            writer.writerow([r['frame'], f'{r["stamp"]:.9f}', r['status'], r['reason'], *points, *pose,
                             error])


def contact_sheet(frames: list) -> np.ndarray:
    """A grid of labelled thumbnails of at most CONTACT_SHEET_FRAMES frames, evenly spaced."""
    if len(frames) > CONTACT_SHEET_FRAMES:
        frames = [frames[int(k)] for k in np.linspace(0, len(frames) - 1, CONTACT_SHEET_FRAMES)]
    tiles = []
    for name, image in frames:
        height = int(round(image.shape[0] * THUMBNAIL_WIDTH / image.shape[1]))
        tile = cv2.resize(image, (THUMBNAIL_WIDTH, height), interpolation=cv2.INTER_AREA)
        cv2.putText(tile, name, (4, height - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 0), 1, cv2.LINE_AA)
        tiles.append(tile)
    height = max(t.shape[0] for t in tiles)
    tiles = [cv2.copyMakeBorder(t, 0, height - t.shape[0], 0, 0, cv2.BORDER_CONSTANT) for t in tiles]
    while len(tiles) % CONTACT_SHEET_COLUMNS and len(tiles) > CONTACT_SHEET_COLUMNS:
        tiles.append(np.zeros_like(tiles[0]))
    columns = min(CONTACT_SHEET_COLUMNS, len(tiles))
    return np.vstack([np.hstack(tiles[i:i + columns]) for i in range(0, len(tiles), columns)])


def _target_path(args) -> str:
    """--target, or the bag directory's own target file."""
    if args.target:
        return args.target
    if args.bag and (Path(args.bag) / BAG_TARGET).is_file():
        return str(Path(args.bag) / BAG_TARGET)
    raise ConfigError('--target: required' + (f' (the bag holds no {BAG_TARGET})' if args.bag else ''))


def _parser():
    parser = OneLineParser(prog='socovs-track', description='Find a dot target in an image, a sequence or a '
                           'rosbag2; print the dots and the pose.')
    parser.add_argument('image', nargs='?', help='image file (8-bit grey or colour, or 16-bit grey)')
    parser.add_argument('--sequence', metavar='DIR|GLOB', help='track the image files of a directory or glob '
                        'in order (name order); needs --out')
    parser.add_argument('--bag', metavar='PATH', help='track the images of a rosbag2 (MCAP or sqlite3); '
                        'needs --topic and --out')
    parser.add_argument('--topic', default='/camera/image_raw', help='the bag\'s image topic')
    parser.add_argument('--out', metavar='DIR', help='sequence and bag: where frames.json, frames.csv and '
                        'contact_sheet.png go')
    parser.add_argument('--camera-info', metavar='CAMERA.yaml',
                        help='ROS camera_calibration YAML (see config/camera_info/); a bag\'s own CameraInfo '
                        'otherwise')
    parser.add_argument('--target', metavar='TARGET.yaml', help='a target file (config/targets/) or a case '
                        f'file (config/cases/); default for a bag: the {BAG_TARGET} in its directory')
    parser.add_argument('--hint', metavar='POSE|POINTS', help='x,y,z,roll,pitch,yaw_deg of the target in the '
                        'camera, or u0,v0,u1,v1,... (image points in target order): orders identical dots')
    parser.add_argument('--json', metavar='OUT', help='one image: write the result as JSON')
    parser.add_argument('--debug-image', metavar='OUT.png',
                        help='one image: write the image with what was found drawn on it')
    _add_option_flags(parser)
    return parser


def _add_option_flags(parser) -> None:
    """One flag per tracker option, from its Spec (vision.tracker_parameters.OPTION_SPECS: the
    feature_tracker parameter of the same name): --min-area-px 30, --correct-perspective-bias false."""
    group = parser.add_argument_group('tracker options (the feature_tracker node\'s parameters of the same '
                                      'names, docs/parameters.md)')
    for spec in OPTION_SPECS:
        kind = type(spec.default)
        allowed = f', in [{spec.range[0]:g}, {spec.range[1]:g}]' if spec.range else ''
        text = f'{spec.description} (default {_default(spec.default)}{allowed})'
        group.add_argument('--' + spec.name.replace('_', '-'), dest=spec.name, type=_FLAG_TYPES[kind],
                           choices=spec.choices or None,
                           metavar=None if spec.choices else kind.__name__.upper(),
                           help=text.replace('%', '%%'))


def _default(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


def _boolean(text: str) -> bool:
    if text.lower() not in ('true', 'false'):
        raise ValueError(text)
    return text.lower() == 'true'


_FLAG_TYPES = {bool: _boolean, int: int, float: float, str: str}


def _options(args, target):
    """The tracker's options from the flags given (the others: their defaults); ConfigError if bad."""
    return tracker_options({s.name: getattr(args, s.name) for s in OPTION_SPECS
                            if getattr(args, s.name) is not None}, target)


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    bag = None
    sources = [name for name, given in (('IMAGE', args.image), ('--sequence', args.sequence),
                                        ('--bag', args.bag)) if given]
    try:
        if len(sources) != 1:
            raise ConfigError(f'expected one of IMAGE, --sequence, --bag, got {len(sources) or "none"}'
                              f'{": " + ", ".join(sources) if sources else ""}')
        if not args.image and not args.out:
            raise ConfigError(f'{sources[0]}: needs --out DIR')
        target = load_target_or_case(_target_path(args))
        bag = Bag(args.bag, args.topic) if args.bag else None
        camera = load_camera_info(args.camera_info) if args.camera_info else (bag.camera() if bag else None)
        if camera is None:
            raise ConfigError('--camera-info: required' + (' (the bag has no CameraInfo)' if bag else ''))
        tracker = make_tracker(target, camera, **asdict(_options(args, target)))
        hint = parse_hint(args.hint, target, camera) if args.hint else None
        if args.image:
            image, encoding = read_image(args.image)
        else:
            frames = bag.frames() if bag else sequence_frames(sequence_files(args.sequence))
            return track_stream(frames, TrackingSession(tracker, hint), Path(args.out))
    except (ConfigError, OSError, cv2.error) as error:
        print(f'socovs-track: error: {error}', file=sys.stderr)
        return 2
    finally:
        if bag is not None:
            bag.close()
    result = tracker.process(image, encoding, pose_hint=hint)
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
