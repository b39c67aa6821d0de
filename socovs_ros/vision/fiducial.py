"""Fiducial marker targets: one AprilTag or ArUco marker of OpenCV's predefined dictionaries.

A target file `fiducial: {family: apriltag_36h11, id: 8, size: 0.053}`: `family` is the lower-case
name of a cv2.aruco dictionary without its DICT_ prefix (apriltag_36h11, 4x4_50, aruco_original, ...:
FAMILIES), `id` the marker's index in it, `size` the edge of the black square (outer border included)
in metres. The target points are the square's 4 outer corners in the tag frame (origin at the centre,
x to the right and y up as printed, z = 0, out of the print towards the camera), in OpenCV's order:
top-left, top-right, bottom-right, bottom-left as printed (cv2.SOLVEPNP_IPPE_SQUARE's order).
"""
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from socovs_ros.core.errors import ConfigError

#: Family name -> cv2.aruco dictionary constant (every predefined AprilTag and ArUco dictionary).
FAMILIES = {name[5:].lower(): getattr(cv2.aruco, name) for name in dir(cv2.aruco) if name.startswith('DICT_')}
#: White margin printed and rendered around the black square, in marker cells (2 as the AprilTag
#: library's own images; the detector needs at least 1).
QUIET_ZONE_CELLS = 2


@dataclass(frozen=True)
class FiducialTarget:
    """One marker: its family (FAMILIES), id and black square's edge `size` (m)."""

    family: str
    id: int
    size: float

    polarity = 'dark_on_light'
    planar = True
    distinct_sizes = False

    def __post_init__(self):
        if self.family not in FAMILIES:
            raise ConfigError(f'fiducial: family: expected one of {", ".join(sorted(FAMILIES))}, '
                              f'got {self.family!r}')
        count = self.dictionary.bytesList.shape[0]
        integer = isinstance(self.id, (int, np.integer)) and not isinstance(self.id, bool)
        if not integer or not 0 <= self.id < count:
            raise ConfigError(f'fiducial: id: expected an integer in 0..{count - 1} for {self.family}, '
                              f'got {self.id!r}')
        if isinstance(self.size, bool) or not isinstance(self.size, (int, float)) or \
                not (np.isfinite(self.size) and self.size > 0):
            raise ConfigError(f'fiducial: size: expected the black square\'s edge in metres (> 0), '
                              f'got {self.size!r}')

    @cached_property
    def dictionary(self):
        return cv2.aruco.getPredefinedDictionary(FAMILIES[self.family])

    @property
    def cells(self) -> int:
        """Cells across the black square: the marker's bits and its one-cell black border."""
        return int(self.dictionary.markerSize) + 2

    @cached_property
    def points(self) -> np.ndarray:
        """(4, 3) outer corners: top-left, top-right, bottom-right, bottom-left as printed."""
        h = self.size / 2
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    @cached_property
    def normals(self) -> np.ndarray:
        return np.tile([0.0, 0.0, 1.0], (4, 1))

    def bits(self, pixels_per_cell: int = 1) -> np.ndarray:
        """The black square as printed (row 0 at the top): uint8, 0 black, 255 white (generateImageMarker)."""
        side = self.cells * pixels_per_cell
        return cv2.aruco.generateImageMarker(self.dictionary, int(self.id), side, borderBits=1)


def fiducial_from_mapping(mapping, where: str = 'fiducial') -> FiducialTarget:
    """A FiducialTarget from {family, id, size}; ConfigError (one line) naming the bad field."""
    if not isinstance(mapping, dict):
        raise ConfigError(f'{where}: fiducial: expected a mapping {{family, id, size}}, got {mapping!r}')
    fields = ('family', 'id', 'size')
    unknown = sorted(set(mapping) - set(fields))
    if unknown:
        raise ConfigError(f'{where}: fiducial: {unknown[0]}: unknown field (expected family, id, size)')
    for name in fields:
        if name not in mapping:
            raise ConfigError(f'{where}: fiducial: {name}: missing')
    try:
        return FiducialTarget(mapping['family'], mapping['id'], mapping['size'])
    except ConfigError as error:
        raise ConfigError(f'{where}: {error}') from None
