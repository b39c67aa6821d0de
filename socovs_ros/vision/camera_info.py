"""Camera calibration files in the ROS camera_calibration YAML format -> PinholeCamera.

Fields: image_width, image_height, camera_name, camera_matrix {rows, cols, data}, distortion_model,
distortion_coefficients {rows, cols, data}, rectification_matrix, projection_matrix. A monocular
camera is assumed: the intrinsics are K and the coefficients of the distortion model (plumb_bob,
rational_polynomial, equidistant; none or '' for none); R and P are checked for shape only.
`undistort_points` undistorts with OpenCV's model of the camera's distortion_model.
"""
import cv2
import numpy as np

from socovs_ros.core.camera import DISTORTION_COEFFICIENTS, PinholeCamera
from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError

#: The distortion models accepted; 'none' and '' mean no distortion (all coefficients zero).
DISTORTION_MODELS = tuple(DISTORTION_COEFFICIENTS) + ('none', '')


def _check_matrix(K: np.ndarray, where: str) -> None:
    if K.size != 9:
        raise ConfigError(f'{where}: camera_matrix: expected 9 values, got {K.size}')
    if not np.any(K):
        raise ConfigError(f'{where}: camera not calibrated: camera_matrix K is all zeros (calibrate the '
                          'camera and point the driver\'s camera_info_url at the file)')
    if K[1] != 0.0 or K[3] != 0.0 or K[6] != 0.0 or K[7] != 0.0 or K[8] != 1.0:
        raise ConfigError(f'{where}: camera_matrix: expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), '
                          f'got {K.tolist()}')


def camera_from_calibration(width, height, K, D, distortion_model: str = 'plumb_bob',
                            where: str = 'camera_info') -> PinholeCamera:
    """A PinholeCamera from the fields of a calibration (also those of a sensor_msgs/CameraInfo)."""
    if distortion_model not in DISTORTION_MODELS:
        raise ConfigError(f'{where}: distortion_model: expected one of '
                          f'{", ".join(m for m in DISTORTION_MODELS if m)}, got {distortion_model!r}')
    K = np.asarray(K, dtype=float).reshape(-1)
    D = np.asarray(D, dtype=float).reshape(-1)
    _check_matrix(K, where)
    model = distortion_model if distortion_model in DISTORTION_COEFFICIENTS else 'plumb_bob'
    sizes = {len(DISTORTION_COEFFICIENTS[model]), 0} | ({4} if model == 'plumb_bob' else set())
    if D.size not in sizes:
        raise ConfigError(f'{where}: distortion_coefficients: expected {len(DISTORTION_COEFFICIENTS[model])} '
                          f'{model} values, got {D.size}')
    if distortion_model in ('none', '') and np.any(D != 0.0):
        raise ConfigError(f'{where}: distortion_model {distortion_model!r} (no distortion) with non-zero '
                          f'distortion_coefficients {D.tolist()}: which one is true?')
    for name, value, size in (('cx', K[2], width), ('cy', K[5], height)):
        if not 0.0 <= value <= size:
            raise ConfigError(f'{where}: camera_matrix: principal point {name} = {value:g} px lies outside '
                              f'the {width}x{height} image')
    try:
        return PinholeCamera(int(width), int(height), float(K[0]), float(K[4]), float(K[2]), float(K[5]),
                             tuple(float(d) for d in D), model)
    except ConfigError as error:
        raise ConfigError(f'{where}: {error}') from None


def undistort_points(camera: PinholeCamera, pixels: np.ndarray, criteria) -> np.ndarray:
    """Undistorted pixels (..., 2) of distorted ones (P = K): cv2.undistortPoints, or cv2.fisheye's for
    the equidistant model."""
    points = np.ascontiguousarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
    K, D = camera.matrix, np.asarray(camera.distortion)
    if camera.distortion_model == 'equidistant':
        out = cv2.fisheye.undistortPoints(points, K, D, P=K, criteria=criteria)
    else:
        out = cv2.undistortPoints(points, K, D, P=K, criteria=criteria)
    return out.reshape(np.shape(pixels))


def _matrix(data: dict, key: str, shape: tuple, where: str, required: bool = True):
    if key not in data:
        if required:
            raise ConfigError(f'{where}: {key}: missing')
        return None
    value = data[key]
    if not isinstance(value, dict) or 'data' not in value:
        raise ConfigError(f'{where}: {key}: expected a mapping {{rows, cols, data}}')
    try:
        array = np.asarray(value['data'], dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ConfigError(f'{where}: {key}: data must be numbers') from None
    rows, cols = value.get('rows', shape[0]), value.get('cols', shape[1])
    if shape[0] is not None and (rows, cols) != shape:
        raise ConfigError(f'{where}: {key}: expected {shape[0]}x{shape[1]}, got {rows}x{cols}')
    if not isinstance(rows, int) or not isinstance(cols, int) or array.size != rows * cols:
        raise ConfigError(f'{where}: {key}: data has {array.size} values for {rows}x{cols}')
    if not np.all(np.isfinite(array)):
        raise ConfigError(f'{where}: {key}: every value must be finite')
    return array


def load_camera_info(path) -> PinholeCamera:
    """Read a ROS camera_calibration YAML file; ConfigError with one line naming the bad field."""
    data = read_yaml_mapping(path, 'ROS camera_calibration file (image_width, camera_matrix, ...)')
    for key in ('image_width', 'image_height'):
        if key not in data:
            raise ConfigError(f'{path}: {key}: missing')
        if isinstance(data[key], bool) or not isinstance(data[key], int):
            raise ConfigError(f'{path}: {key}: expected an integer, got {data[key]!r}')
    K = _matrix(data, 'camera_matrix', (3, 3), path)
    D = _matrix(data, 'distortion_coefficients', (None, None), path, required=False)
    _matrix(data, 'rectification_matrix', (3, 3), path, required=False)
    _matrix(data, 'projection_matrix', (3, 4), path, required=False)
    model = data.get('distortion_model', 'plumb_bob' if D is not None and D.size else 'none')
    return camera_from_calibration(data['image_width'], data['image_height'], K,
                                   D if D is not None else [], model, where=str(path))
