"""Image encodings (issue #10): each converted to mono8 as cv_bridge does; the same scene in every
encoding gives the same centroids within 0.05 px (the median over noise realisations); anything else is
refused by name."""
import sys
from dataclasses import replace

import cv2
import numpy as np
import pytest

from socovs_ros.core.pose import transform_from_xyz_rpy_deg
from socovs_ros.vision.conditions import CLEAN, FIREFLY, target_of
from socovs_ros.vision.encodings import ENCODINGS, ImageFormatError, image_from_buffer, to_mono8
from socovs_ros.vision.renderer import render_target
from socovs_ros.vision.tracker import DotTracker

T = transform_from_xyz_rpy_deg([0.002, 0.001, 0.2], [20, -10, 35])
#: CLEAN's σ 3 sensor noise, a fixed realisation per seed: SCENE is seed 0; the centroid test takes SEEDS
SEEDS = range(10)
SCENE = render_target(FIREFLY, target_of(False), T, replace(CLEAN, seed=0))
#: The scene in colour: each channel a different linear map of the grey levels (coverage stays linear,
#: so the centroids do not move): black dots on white paper under warm light, B, G, R at the print's
#: and the dots' levels.
PRINT_BGR, DOT_BGR = np.array([185.0, 205.0, 225.0]), np.array([30.0, 40.0, 50.0])


def colour(gray: np.ndarray) -> np.ndarray:
    coverage = (200.0 - gray.astype(float)) / (200.0 - 40.0)
    return np.clip(PRINT_BGR + coverage[..., None] * (DOT_BGR - PRINT_BGR), 0, 255).round().astype(np.uint8)


BGR = colour(SCENE.image)
#: Bayer patterns: the colour sampled at (row % 2, column % 2) of the sensor.
CFA = {'bayer_rggb8': 'RGGB', 'bayer_bggr8': 'BGGR', 'bayer_gbrg8': 'GBRG', 'bayer_grbg8': 'GRBG'}


def mosaic(bgr: np.ndarray, pattern: str) -> np.ndarray:
    """The raw image of a Bayer sensor with this pattern (written without OpenCV's names)."""
    raw = np.empty(bgr.shape[:2], np.uint8)
    for k, colour in enumerate(pattern):
        raw[k // 2::2, k % 2::2] = bgr[k // 2::2, k % 2::2, 'BGR'.index(colour)]
    return raw


def yuv422(bgr: np.ndarray, order: str) -> np.ndarray:
    """4:2:2 packed (h, w, 2) from BT.601 YUV: 'UYVY' (ROS yuv422) or 'YUYV' (ROS yuv422_yuy2)."""
    yuv = cv2.cvtColor(bgr, cv2.COLOR_BGR2YUV).astype(float)
    y, u, v = yuv[..., 0], yuv[..., 1], yuv[..., 2]
    u2, v2 = (u[:, 0::2] + u[:, 1::2]) / 2, (v[:, 0::2] + v[:, 1::2]) / 2
    packed = np.empty(bgr.shape[:2] + (2,))
    packed[:, :, 1 if order == 'UYVY' else 0] = y
    chroma = packed[:, :, 0 if order == 'UYVY' else 1]
    chroma[:, 0::2], chroma[:, 1::2] = u2, v2
    return packed.round().astype(np.uint8)


def scene_in(encoding: str, gray: np.ndarray = SCENE.image) -> np.ndarray:
    """The grey scene `gray` (mono8) in `encoding`."""
    if encoding == 'mono8':
        return gray
    bgr = colour(gray)
    if encoding == 'mono16':
        gray = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY).astype(np.uint16)
        return gray * 257 + np.random.default_rng(0).integers(0, 128, gray.shape).astype(np.uint16)
    if encoding in CFA:
        return mosaic(bgr, CFA[encoding])
    if encoding.startswith('yuv422'):
        return yuv422(bgr, 'UYVY' if encoding == 'yuv422' else 'YUYV')
    rgb_order = bgr if encoding.startswith('bgr') else bgr[..., ::-1]
    alpha = np.full(bgr.shape[:2] + (1,), 255, np.uint8)
    return np.ascontiguousarray(np.concatenate((rgb_order, alpha), axis=2) if encoding.endswith('a8')
                                else rgb_order)


@pytest.mark.parametrize('encoding', ENCODINGS)
def test_the_same_scene_gives_the_same_centroids_in_every_encoding(encoding):
    """Over the noise realisations of SEEDS: the centroids against mono8's within 0.05 px at the median
    and 0.1 px in each, and within 0.1 px of the true centres. (The Bayer patterns sample each colour at
    half resolution: over 40 seeds their medians were 0.019-0.026 px, their worst 0.064 px.)"""
    differences = []
    for seed in SEEDS:
        scene = render_target(FIREFLY, target_of(False), T, replace(CLEAN, seed=seed))
        reference = DotTracker(target_of(False), FIREFLY).process(scene.image, 'mono8')
        assert reference.status == 'ok'
        result = DotTracker(target_of(False), FIREFLY).process(scene_in(encoding, scene.image), encoding)
        assert result.status == 'ok', result.reason
        differences.append(np.abs(result.points_px - reference.points_px).max())
        assert np.abs(result.points_px - scene.centres_undistorted_px).max() <= 0.1, seed
    assert np.median(differences) <= 0.05 and max(differences) <= 0.1, differences


@pytest.mark.parametrize('encoding', ENCODINGS)
def test_grey_levels_are_those_of_cv_bridge(encoding):
    """Away from the dots (a flat colour), mono8 is the BT.601 luma of the print's colour, as cv_bridge's
    conversions give it: a swapped Bayer pattern or channel order would show here."""
    gray = to_mono8(scene_in(encoding), encoding)
    flat = (slice(20, 60), slice(20, 60))
    if encoding == 'mono8':
        expected = SCENE.image[flat].mean()
    else:
        expected = (BGR[flat].astype(float) @ [0.114, 0.587, 0.299]).mean()
    assert gray.dtype == np.uint8 and gray.shape == SCENE.image.shape
    assert abs(gray[flat].mean() - expected) < 1.5, encoding


@pytest.mark.parametrize('encoding', ENCODINGS)
def test_message_buffers_with_padding_and_byte_order(encoding):
    """A message's data with a padded step (and for mono16 the other byte order) reads back exactly."""
    image = scene_in(encoding)
    height, width = image.shape[:2]
    row = image.reshape(height, -1)
    for big_endian in ((False, True) if image.dtype == np.uint16 else (False,)):
        stored = row.astype(row.dtype.newbyteorder('>' if big_endian else '<'))
        data = np.zeros((height, stored.nbytes // height + 6), np.uint8)
        data[:, :stored.nbytes // height] = stored.view(np.uint8).reshape(height, -1)
        read = image_from_buffer(data.tobytes(), width, height, data.shape[1], encoding, big_endian)
        np.testing.assert_array_equal(read, image)
        assert read.dtype.isnative or sys.byteorder == 'big'


@pytest.mark.parametrize('encoding, fields, expected', [
    ('bgr16', {}, "unsupported encoding 'bgr16'"),
    ('32FC1', {}, "unsupported encoding '32FC1'"),
    ('nv12', {}, "unsupported encoding 'nv12'"),
    ('mono8', {'step': 10}, 'step 10 below'),
    ('mono16', {'step': 641 * 2 + 1}, 'whole number'),
    ('bgr8', {'height': 0}, 'empty'),
    ('mono8', {'data': b'\0' * 10}, r'expected step\*height'),
])
def test_malformed_buffers_and_other_encodings_are_refused_by_name(encoding, fields, expected):
    message = {'data': b'\0' * (641 * 2 + 1) * 480, 'width': 640, 'height': 480, 'step': 641 * 2 + 1,
               'encoding': encoding, 'is_bigendian': False}
    message.update(fields)
    if 'step' in fields and 'data' not in fields:
        message['data'] = b'\0' * message['step'] * message['height']
    with pytest.raises(ImageFormatError, match=expected):
        image_from_buffer(**message)
    with pytest.raises(ImageFormatError, match='unsupported encoding'):
        to_mono8(SCENE.image, 'bgr16')
