"""Dot targets: circular dots at known points, read from YAML or from a scenario's `target:` mapping.

YAML fields: `points` (n >= 4 rows of [x, y, z] metres, target frame), `dot_diameters` (one per
point, metres) or a single `dot_diameter`, `polarity` (dark_on_light | light_on_dark). Each dot
lies in the target's plane when the points are coplanar, otherwise in a plane z = const.
A target file may instead be one marker, `fiducial: {family, id, size}` (vision.fiducial).
"""
from dataclasses import dataclass
from functools import cached_property
from itertools import combinations
from pathlib import Path
from typing import Union

import numpy as np

from socovs_ros.core.config_file import read_yaml_mapping
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import points_in_frame
from socovs_ros.core.scenario import scenario_from_dict
from socovs_ros.vision.fiducial import FiducialTarget, fiducial_from_mapping
from socovs_ros.vision.pose_estimation import is_planar, plane_frame
from socovs_ros.vision.projected_circle import plane_basis

POLARITIES = ('dark_on_light', 'light_on_dark')
#: Sorted diameters must grow at least by this factor for the tracker to tell dots apart by size.
DISTINCT_SIZE_RATIO = 1.1
#: Default diameters (no `target:` mapping): the largest is this fraction of the smallest spacing ...
DEFAULT_LARGEST_DOT = 0.3
#: ... and each next smaller dot is this factor smaller, so that the dots can be told apart.
DEFAULT_SIZE_STEP = 1.15


@dataclass(frozen=True)
class DotTarget:
    """Dot centres `points` (n, 3) in metres, their diameters (n,) and the polarity of the print."""

    points: np.ndarray
    dot_diameters: np.ndarray
    polarity: str = 'dark_on_light'

    def __post_init__(self):
        points = _points_array(self.points)
        diameters = _number_array(self.dot_diameters, 'dot_diameters').reshape(-1)
        if diameters.size == 1:
            diameters = np.full(points.shape[0], diameters[0])
        if diameters.size != points.shape[0]:
            raise ConfigError(f'dot_diameters: expected {points.shape[0]} values (one per point), '
                              f'got {diameters.size}')
        if not np.all(diameters > 0):
            raise ConfigError('dot_diameters: every diameter must be positive')
        if self.polarity not in POLARITIES:
            raise ConfigError(f'polarity: expected one of {", ".join(POLARITIES)}, got {self.polarity!r}')
        for i, j in combinations(range(points.shape[0]), 2):
            if np.linalg.norm(points[i] - points[j]) <= (diameters[i] + diameters[j]) / 2:
                raise ConfigError(f'dot_diameters: dots {i} and {j} overlap (spacing '
                                  f'{np.linalg.norm(points[i] - points[j]):.4g} m)')
        object.__setattr__(self, 'points', points)
        object.__setattr__(self, 'dot_diameters', diameters)

    @cached_property
    def planar(self) -> bool:
        return is_planar(self.points)

    @cached_property
    def normals(self) -> np.ndarray:
        """Unit normal (n, 3) of each dot in the target frame: the target's plane, else +z."""
        if self.planar:
            centred = self.points - self.points.mean(axis=0)
            normal = np.linalg.svd(centred)[2][-1]
            normal = normal if normal[2] >= 0 else -normal
        else:
            normal = np.array([0.0, 0.0, 1.0])
        return np.tile(normal, (len(self.points), 1))

    @cached_property
    def plane_coordinates(self) -> np.ndarray:
        """(n, 2) coordinates of the points in their plane (planar targets: see plane_frame)."""
        return points_in_frame(plane_frame(self.points), self.points)[:, :2]

    @cached_property
    def dot_axes(self) -> tuple:
        """Two unit vectors (n, 3) each spanning each dot's plane (see projected_circle.plane_basis)."""
        return plane_basis(self.normals)

    @cached_property
    def distinct_sizes(self) -> bool:
        """True when the dots can be told apart by their size alone."""
        d = np.sort(self.dot_diameters)
        return bool(np.all(d[1:] >= DISTINCT_SIZE_RATIO * d[:-1]))


def _number_array(value, field: str) -> np.ndarray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f'{field}: expected numbers, got {value!r}') from None
    if not np.all(np.isfinite(array)):
        raise ConfigError(f'{field}: every value must be finite')
    return array


def _points_array(value) -> np.ndarray:
    points = _number_array(value, 'points')
    if points.ndim != 2 or points.shape[1] != 3 or points.shape[0] < 4:
        raise ConfigError(f'points: expected at least 4 rows of [x, y, z], got shape {points.shape}')
    return points


def smallest_spacing(points: np.ndarray) -> float:
    points = np.asarray(points, dtype=float)
    return min(np.linalg.norm(points[i] - points[j]) for i, j in combinations(range(len(points)), 2))


def default_dot_diameters(points: np.ndarray) -> np.ndarray:
    """Distinct diameters, growing in target order, the largest 0.3 × the smallest spacing."""
    n = len(points)
    return DEFAULT_LARGEST_DOT * smallest_spacing(points) / DEFAULT_SIZE_STEP ** np.arange(n - 1, -1, -1)


def target_from_mapping(points, mapping, where: str = 'target') -> Union[DotTarget, FiducialTarget]:
    """A target from points and an optional mapping {dot_diameters | dot_diameter, polarity}, or
    {fiducial: {family, id, size}} (then the points must be the marker's corners).

    Without a mapping (None) or without diameters: `default_dot_diameters`, dark on light.
    """
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise ConfigError(f'{where}: expected a mapping with dot_diameters or dot_diameter, polarity')
    if 'fiducial' in mapping:
        return _fiducial_of_points(points, mapping, where)
    unknown = sorted(set(mapping) - {'dot_diameters', 'dot_diameter', 'polarity'})
    if unknown:
        raise ConfigError(f'{where}: {unknown[0]}: unknown field (expected dot_diameters or dot_diameter, '
                          'polarity)')
    if 'dot_diameters' in mapping and 'dot_diameter' in mapping:
        raise ConfigError(f'{where}: dot_diameter: give either dot_diameter or dot_diameters, not both')
    diameters = mapping.get('dot_diameters', mapping.get('dot_diameter'))
    single = mapping.get('dot_diameter')
    if 'dot_diameter' in mapping and (isinstance(single, bool) or not isinstance(single, (int, float))):
        raise ConfigError(f'{where}: dot_diameter: expected one number (dot_diameters for a list), '
                          f'got {single!r}')
    try:
        points = _points_array(points)
        if diameters is None:
            diameters = default_dot_diameters(points)
        return DotTarget(points, diameters, mapping.get('polarity', 'dark_on_light'))
    except ConfigError as error:
        raise ConfigError(f'{where}: {error}') from None


def _only_fiducial(mapping: dict, where: str) -> FiducialTarget:
    """The marker of a mapping whose one key is `fiducial`."""
    if len(mapping) > 1:
        raise ConfigError(f'{where}: {sorted(set(mapping) - {"fiducial"})[0]}: not allowed beside fiducial')
    return fiducial_from_mapping(mapping['fiducial'], where)


def _fiducial_of_points(points, mapping: dict, where: str) -> FiducialTarget:
    """The marker of a {fiducial: ...} mapping, whose corners must be `points` (a case's target_points)."""
    target = _only_fiducial(mapping, where)
    points = _number_array(points, 'points')
    if points.shape != target.points.shape or not np.allclose(points, target.points, atol=1e-9):
        raise ConfigError(f'{where}: points: must be the marker\'s corners {target.points.tolist()} '
                          '(top-left, top-right, bottom-right, bottom-left)')
    return target


def load_target(path) -> Union[DotTarget, FiducialTarget]:
    """Read a target YAML file; ConfigError with one line naming the bad field."""
    data = read_yaml_mapping(path, 'target file (points, dot_diameters, polarity, or fiducial)')
    if 'fiducial' in data:
        return _only_fiducial(data, str(path))
    if 'points' not in data:
        raise ConfigError(f'{path}: points: missing')
    mapping = {key: value for key, value in data.items() if key != 'points'}
    return target_from_mapping(data['points'], mapping, where=str(path))


def load_target_or_case(path) -> Union[DotTarget, FiducialTarget]:
    """The target of a target file (`points`, ...) or of a scenario file (`target_points` and its
    `target:` mapping, e.g. config/cases/*.yaml); ConfigError naming the file otherwise."""
    data = read_yaml_mapping(path, 'target file (points, dot_diameters, polarity) or case file')
    if 'points' in data or 'fiducial' in data:
        return load_target(path)
    if 'target_points' not in data:
        raise ConfigError(f'{path}: neither a target file (points: missing) nor a case file '
                          '(target_points: missing)')
    scenario = scenario_from_dict(data, default_name=Path(path).stem, base_dir=Path(path).parent)
    return target_from_mapping(scenario.target_points, scenario.target, where=f'{path}: target')


def target_yaml(target: Union[DotTarget, FiducialTarget], comment: str = '') -> str:
    """The target as a target file (points, dot_diameters, polarity; or fiducial) that load_target reads
    back."""
    lines = [f'# {line}' for line in comment.splitlines()]
    if isinstance(target, FiducialTarget):
        return '\n'.join(lines + [f'fiducial: {{family: {target.family}, id: {int(target.id)}, '
                                  f'size: {float(target.size)!r}}}', ''])
    lines += ['points:']
    lines += [f'  - [{", ".join(repr(float(v)) for v in p)}]' for p in target.points]
    lines += [f'dot_diameters: [{", ".join(repr(float(d)) for d in target.dot_diameters)}]   # metres',
              f'polarity: {target.polarity}', '']
    return '\n'.join(lines)
