"""Where socovs-track's images come from: one file, a sequence of files, or a rosbag2.

Bags (MCAP or sqlite3) are read with the `rosbags` library (pure Python, no ROS install): a maintained
reader of both storage formats and of CDR, which a home-made reader would have to re-implement and
keep up with rosbag2's format versions. Images are decoded with `vision.encodings` (as cv_bridge does).
"""
import glob
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Optional

import cv2
import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.vision.camera_info import camera_from_calibration
from socovs_ros.vision.encodings import ImageFormatError, image_from_buffer

IMAGE_SUFFIXES = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')
#: The target file a bag directory may hold (socovs-demo writes the one it used): --target's default.
BAG_TARGET = 'target.yaml'
#: Files of a sequence are taken to be this far apart in time (s) (the node's prior_timeout counts on it).
SEQUENCE_PERIOD_S = 1.0 / 30.0


@dataclass
class Frame:
    name: str              # file name, or the bag's topic and index
    stamp: float           # s: the header stamp of a bag's image, k * SEQUENCE_PERIOD_S for files
    image: Optional[np.ndarray]
    encoding: str
    error: str = ''        # why the image could not be read (image None)


def read_image(path: str):
    """(image, encoding) of an image file as a camera would deliver it; ConfigError if unreadable.
    16-bit grey files are mono16."""
    try:
        data = np.fromfile(path, dtype=np.uint8)
    except OSError as error:
        raise ConfigError(f'{path}: cannot read the image ({error.strerror})') from None
    image = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if data.size else None
    if image is None:
        raise ConfigError(f'{path}: not an image OpenCV can decode')
    if image.ndim == 3 and image.shape[2] == 4:
        return image, 'bgra8' if image.dtype == np.uint8 else 'bgra16'
    if image.ndim == 3:
        return image, 'bgr8' if image.dtype == np.uint8 else 'bgr16'
    grey = {np.dtype(np.uint8): 'mono8', np.dtype(np.uint16): 'mono16'}
    return image, grey.get(image.dtype, str(image.dtype))


def sequence_files(spec: str) -> list:
    """The image files of a directory (by name) or of a glob pattern (sorted); ConfigError if none."""
    path = Path(spec)
    if path.is_dir():
        files = sorted(str(p) for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    else:
        files = sorted(f for f in glob.glob(spec) if Path(f).suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConfigError(f'--sequence {spec}: no image files ({", ".join(IMAGE_SUFFIXES)})')
    return files


def sequence_frames(files: list) -> Iterator[Frame]:
    for k, name in enumerate(files):
        image, encoding = read_image(name)
        yield Frame(Path(name).name, k * SEQUENCE_PERIOD_S, image, encoding)


class Bag:
    """A rosbag2 (directory or .mcap / .db3 file) opened with rosbags' AnyReader."""

    def __init__(self, path: str, topic: str):
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
        self.path, self.topic = Path(path), topic
        if not self.path.exists():
            raise ConfigError(f'--bag {path}: no such file or directory')
        try:
            self.reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_JAZZY))
            self.reader.open()
        except Exception as error:        # rosbags raises its own errors for every kind of bad bag
            raise ConfigError(f'--bag {path}: not a readable rosbag2 ({error})') from None
        self.images = [c for c in self.reader.connections if c.topic == topic]
        if not self.images:
            topics = ', '.join(sorted({c.topic for c in self.reader.connections})) or 'none'
            self.close()
            raise ConfigError(f'--topic {topic}: not in the bag (topics: {topics})')
        if self.images[0].msgtype != 'sensor_msgs/msg/Image':
            self.close()
            raise ConfigError(f'--topic {topic}: is {self.images[0].msgtype}, not sensor_msgs/msg/Image')

    def camera(self) -> Optional[PinholeCamera]:
        """The intrinsics of the bag's first CameraInfo (the image topic's sibling camera_info first)."""
        infos = [c for c in self.reader.connections if c.msgtype == 'sensor_msgs/msg/CameraInfo']
        sibling = self.topic.rsplit('/', 1)[0] + '/camera_info'
        infos.sort(key=lambda c: c.topic != sibling)
        for _, _, raw in self.reader.messages(connections=infos[:1]):
            msg = self.reader.deserialize(raw, infos[0].msgtype)
            try:
                return camera_from_calibration(msg.width, msg.height, msg.k, msg.d, msg.distortion_model)
            except ConfigError as error:
                raise ConfigError(f'--bag {self.path}: CameraInfo on {infos[0].topic}: {error}') from None
        return None

    def frames(self) -> Iterator[Frame]:
        for k, (connection, _, raw) in enumerate(self.reader.messages(connections=self.images)):
            msg = self.reader.deserialize(raw, connection.msgtype)
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            name = f'{self.topic}#{k}'
            try:
                image = image_from_buffer(bytes(msg.data), msg.width, msg.height, msg.step, msg.encoding,
                                          bool(msg.is_bigendian))
            except ImageFormatError as error:
                yield Frame(name, stamp, None, msg.encoding, str(error))
                continue
            yield Frame(name, stamp, image, msg.encoding)

    def close(self) -> None:
        self.reader.close()
