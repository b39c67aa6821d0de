"""socovs-track run as a subprocess on rendered images, sequences and rosbag2 files."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from socovs_ros.core.pose import invert_transform, transform_from_xyz_rpy_deg, xyz_rpy_deg_from_transform
from socovs_ros.vision.camera_info import load_camera_info
from socovs_ros.vision.debug_view import REJECTION_COLOURS
from socovs_ros.vision.renderer import RenderOptions, render_target
from socovs_ros.vision.target import load_target, load_target_or_case, target_yaml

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


def test_a_tracker_option_flag_changes_what_is_found(image_file, tmp_path):
    """--min-area-px (the feature_tracker parameter min_area_px) above the two smaller dots' areas
    (about 600 and 880 px² at 0.2 m) leaves two dot-like blobs: lost, exit 1; the debug image shows them
    rejected as 'small'."""
    path, rendered = image_file
    out, debug = tmp_path / 'out.json', tmp_path / 'debug.png'
    done = run(path, '--camera-info', CAMERA_INFO, '--target', TARGET, '--json', out, '--min-area-px', 1000,
               '--debug-image', debug)
    assert done.returncode == 1 and 'found 2 dot-like blobs' in done.stdout, done.stdout + done.stderr
    rejected = json.loads(out.read_text())['rejected']
    for u, v in rendered.centres_px[:2]:
        assert any(r['reason'] == 'small' and np.hypot(r['u'] - u, r['v'] - v) < 1.5 for r in rejected)
    drawn = cv2.imread(str(debug))
    small = np.all(drawn == np.array(REJECTION_COLOURS['small'], np.uint8), axis=2)
    for u, v in np.round(rendered.centres_px[:2]).astype(int):
        assert small[v - 6:v + 7, u - 6:u + 7].sum() >= 10


@pytest.mark.parametrize('flags, message', [
    (('--min-area-px', '-1'), 'min_area_px: must lie in [0, 1e+07], got -1.0'),
    (('--block-size', '10'), 'block_size: expected an odd integer >= 3'),
    (('--edge-px', '2.5'), "argument --edge-px: invalid int value: '2.5'"),
    (('--correct-perspective-bias', 'maybe'), 'argument --correct-perspective-bias: invalid'),
    (('--pose-method', 'dlt'), 'argument --pose-method: invalid choice'),
    (('--min-aera-px', '30'), 'unrecognized arguments: --min-aera-px 30; did you mean --min-area-px?'),
])
def test_a_bad_tracker_option_flag_exits_2_in_one_line(image_file, flags, message):
    path, _ = image_file
    done = run(path, '--camera-info', CAMERA_INFO, '--target', TARGET, *flags)
    assert done.returncode == 2 and message in done.stderr, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr


# ---------------------------------------------------------------- hints, sequences and bags (issue #10)
@pytest.fixture(scope='module')
def equal_target(tmp_path_factory):
    """The paper's square with four identical 5 mm dots: ordered only by a hint or a previous frame."""
    path = tmp_path_factory.mktemp('target') / 'equal.yaml'
    path.write_text('points: [[0.015, 0.015, 0], [0.015, -0.015, 0], [-0.015, -0.015, 0], '
                    '[-0.015, 0.015, 0]]\ndot_diameter: 0.005\n')
    return path


def sequence_poses(count=8):
    """T_camera_target of a short smooth motion (a turn about the optical axis, a little tilt)."""
    return [transform_from_xyz_rpy_deg([0.002, -0.001, 0.2 + 0.001 * k], [10 + k, -5, 30 + 2 * k])
            for k in range(count)]


def render_equal(equal_target, T, seed=0):
    return render_target(load_camera_info(CAMERA_INFO), load_target(equal_target), T,
                         RenderOptions(noise_sigma=3.0, lighting_gradient=0.3, seed=seed))


def hint_text(T):
    xyz, rpy = xyz_rpy_deg_from_transform(T)
    return ','.join(f'{v:.5f}' for v in [*xyz, *rpy])


def test_identical_dots_need_a_hint_a_pose_or_image_points(equal_target, tmp_path):
    T = sequence_poses()[0]
    rendered = render_equal(equal_target, T)
    path = tmp_path / 'equal.png'
    cv2.imwrite(str(path), rendered.image)
    done = run(path, '--camera-info', CAMERA_INFO, '--target', equal_target)
    assert done.returncode == 1 and 'ambiguous' in done.stdout
    rough = T @ transform_from_xyz_rpy_deg([0.001, 0.001, 0.005], [3, -2, 8])        # a rough hint
    points = ','.join(f'{v:.1f}' for v in (rendered.centres_px + [2.0, -1.5]).ravel())  # a few px off
    for hint in (hint_text(rough), points):
        out = tmp_path / 'out.json'
        done = run(path, '--camera-info', CAMERA_INFO, '--target', equal_target, '--hint', hint,
                   '--json', out)
        assert done.returncode == 0, done.stdout + done.stderr
        np.testing.assert_allclose(json.loads(out.read_text())['points_px'], rendered.centres_undistorted_px,
                                   atol=0.2)
    done = run(path, '--camera-info', CAMERA_INFO, '--target', equal_target, '--hint', '1,2,3')
    assert done.returncode == 2 and '--hint' in done.stderr and len(done.stderr.strip().splitlines()) == 1


def check_stream_outputs(out, truths, names):
    records = json.loads((out / 'frames.json').read_text())
    assert [r['frame'] for r in records] == names
    for record, truth in zip(records, truths):
        assert record['status'] == 'ok', record['reason']
        np.testing.assert_allclose(record['points_px'], truth, atol=0.2)
        # the measured centroids (no distortion here): the undistorted points but for the perspective bias
        np.testing.assert_allclose(record['image_points_px'], record['points_px'], atol=0.5)
        assert record['image_points_px'] != record['points_px']
        assert record['reprojection_error_px'] < 0.5 and record['camera_in_target'] is not None
    with open(out / 'frames.csv', newline='') as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == len(records) and rows[0]['status'] == 'ok'
    assert float(rows[-1]['image_v3']) == records[-1]['image_points_px'][3][1]
    np.testing.assert_allclose([float(rows[-1]['u0']), float(rows[-1]['v3'])],
                               [truths[-1][0, 0], truths[-1][3, 1]], atol=0.2)
    sheet = cv2.imread(str(out / 'contact_sheet.png'))
    assert sheet is not None and sheet.shape[1] >= 320


def test_a_sequence_is_tracked_in_order_from_a_hint(equal_target, tmp_path):
    frames = tmp_path / 'frames'
    frames.mkdir()
    truths = []
    for k, T in enumerate(sequence_poses()):
        rendered = render_equal(equal_target, T, seed=k)
        cv2.imwrite(str(frames / f'frame_{k:03d}.png'), rendered.image)
        truths.append(rendered.centres_undistorted_px)
    out = tmp_path / 'out'
    done = run('--sequence', frames, '--camera-info', CAMERA_INFO, '--target', equal_target,
               '--hint', hint_text(sequence_poses()[0]), '--out', out)
    assert done.returncode == 0, done.stdout + done.stderr
    check_stream_outputs(out, truths, [f'frame_{k:03d}.png' for k in range(8)])
    glob_out = tmp_path / 'glob'
    done = run('--sequence', frames / 'frame_00[0-3].png', '--camera-info', CAMERA_INFO, '--target',
               equal_target, '--hint', hint_text(sequence_poses()[0]), '--out', glob_out)
    assert done.returncode == 0 and len(json.loads((glob_out / 'frames.json').read_text())) == 4
    done = run('--sequence', frames, '--camera-info', CAMERA_INFO, '--target', equal_target, '--out', out)
    assert done.returncode == 1 and 'ambiguous' in done.stdout          # no hint: not guessed
    assert '\n8 x ambiguous: the dots have identical sizes' in done.stdout     # the count per reason
    done = run('--sequence', tmp_path / 'nothing_*.png', '--camera-info', CAMERA_INFO, '--target',
               equal_target, '--out', out)
    assert done.returncode == 2 and 'no image files' in done.stderr


def write_bag(path, storage, equal_target, with_camera_info=True, encoding='mono8'):
    """A rosbag2 written with rosbags: the images (and the CameraInfo) of the sequence."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    types = store.types
    Time, Header = types['builtin_interfaces/msg/Time'], types['std_msgs/msg/Header']
    Image, CameraInfo = types['sensor_msgs/msg/Image'], types['sensor_msgs/msg/CameraInfo']
    RegionOfInterest = types['sensor_msgs/msg/RegionOfInterest']
    camera = load_camera_info(CAMERA_INFO)
    truths = []
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        images = writer.add_connection('/camera/image_raw', Image.__msgtype__, typestore=store)
        infos = writer.add_connection('/camera/camera_info', CameraInfo.__msgtype__, typestore=store)
        for k, T in enumerate(sequence_poses()):
            stamp_ns = 1_000_000_000 + k * 33_333_333
            header = Header(stamp=Time(sec=stamp_ns // 10 ** 9, nanosec=stamp_ns % 10 ** 9),
                            frame_id='camera_optical_frame')
            rendered = render_equal(equal_target, T, seed=k)
            truths.append(rendered.centres_undistorted_px)
            # a grey scene: every Bayer site sees the same level, the mono8 image is the raw one too
            image = Image(header=header, height=480, width=640, encoding=encoding, is_bigendian=0, step=640,
                          data=np.ascontiguousarray(rendered.image).ravel())
            if with_camera_info:
                info = CameraInfo(header=header, height=480, width=640, distortion_model='plumb_bob',
                                  d=np.zeros(5), k=camera.matrix.ravel(), r=np.eye(3).ravel(),
                                  p=np.column_stack((camera.matrix, np.zeros(3))).ravel(), binning_x=0,
                                  binning_y=0, roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0,
                                                                    do_rectify=False))
                writer.write(infos, stamp_ns, store.serialize_cdr(info, CameraInfo.__msgtype__))
            writer.write(images, stamp_ns, store.serialize_cdr(image, Image.__msgtype__))
    return truths


@pytest.mark.parametrize('storage', ['mcap', 'sqlite3'])
def test_a_bag_is_tracked_with_its_own_camera_info(equal_target, tmp_path, storage):
    bag = tmp_path / f'run_{storage}'
    truths = write_bag(bag, storage, equal_target, encoding='bayer_rggb8')
    out = tmp_path / 'out'
    done = run('--bag', bag, '--topic', '/camera/image_raw', '--target', equal_target,
               '--hint', hint_text(sequence_poses()[0]), '--out', out)
    assert done.returncode == 0, done.stdout + done.stderr
    check_stream_outputs(out, truths, [f'/camera/image_raw#{k}' for k in range(8)])
    records = json.loads((out / 'frames.json').read_text())
    assert records[1]['stamp'] == pytest.approx(1.033333333)


def test_bag_errors_are_one_line_exit_2(equal_target, tmp_path):
    bag = tmp_path / 'no_info'
    write_bag(bag, 'mcap', equal_target, with_camera_info=False)
    cases = {'no camera_info': (('--bag', bag), 'the bag has no CameraInfo'),
             'wrong topic': (('--bag', bag, '--topic', '/nope', '--camera-info', CAMERA_INFO),
                             'not in the bag'),
             'not a bag': (('--bag', CAMERA_INFO, '--camera-info', CAMERA_INFO), 'not a readable rosbag2'),
             'two sources': ((CAMERA_INFO, '--bag', bag), 'expected one of')}
    for args, expected in cases.values():
        done = run(*args, '--target', equal_target, '--out', tmp_path / 'o')
        assert done.returncode == 2 and expected in done.stderr, done.stderr
        assert len(done.stderr.strip().splitlines()) == 1 and 'Traceback' not in done.stderr
    done = run('--bag', bag, '--camera-info', CAMERA_INFO, '--target', equal_target,
               '--hint', hint_text(sequence_poses()[0]), '--out', tmp_path / 'o')
    assert done.returncode == 0, done.stdout + done.stderr


def test_a_bag_with_its_own_target_file_and_a_case_file_as_target(equal_target, tmp_path):
    bag = tmp_path / 'run'
    truths = write_bag(bag, 'mcap', equal_target)
    hint = hint_text(sequence_poses()[0])
    done = run('--bag', bag, '--hint', hint, '--out', tmp_path / 'o')
    assert done.returncode == 2 and '--target: required (the bag holds no target.yaml)' in done.stderr
    # socovs-demo's layout: the target it used inside the bag directory, read back as a target file
    target = load_target(equal_target)
    (bag / 'target.yaml').write_text(target_yaml(target, 'test'))
    assert np.array_equal(load_target(bag / 'target.yaml').points, target.points)
    out = tmp_path / 'own'
    done = run('--bag', bag, '--hint', hint, '--out', out)
    assert done.returncode == 0, done.stdout + done.stderr
    check_stream_outputs(out, truths, [f'/camera/image_raw#{k}' for k in range(8)])
    # a case file names its target too: the demo's a255 case (dots of 3.5-5 mm)
    case = ROOT / 'config' / 'cases' / 'a255_exp3_rot60.yaml'
    case_target = load_target_or_case(case)
    path = tmp_path / 'case.png'
    cv2.imwrite(str(path), render_target(load_camera_info(CAMERA_INFO), case_target, POSE).image)
    done = run(path, '--camera-info', CAMERA_INFO, '--target', case)
    assert done.returncode == 0 and 'status: ok' in done.stdout, done.stdout + done.stderr
    done = run(path, '--camera-info', CAMERA_INFO, '--target', ROOT / 'config' / 'crs_a255.yaml')
    assert done.returncode == 2 and 'neither a target file' in done.stderr
