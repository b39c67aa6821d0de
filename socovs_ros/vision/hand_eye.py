"""Eye-in-hand calibration: the camera optical frame in the tool frame, X = T_tool_camera, from stations.

A station is one arm pose at rest: T_base_tool (the joint states through the robot model) and the
target seen from there, T_camera_target (the tracker's pose). The target is fixed in the base, so every
station gives the same T_base_target = T_base_tool_i · X · T_camera_target_i, and between stations i, j

    A_ij X = X B_ij,  A_ij = T_base_tool_i⁻¹ T_base_tool_j,  B_ij = T_camera_target_i T_camera_target_j⁻¹

(AX = XB). OpenCV's `calibrateHandEye` solves it with Tsai, Park, Horaud, Andreff or Daniilidis; each
candidate X is scored by how well the stations agree on T_base_target (a station's residual: its
T_base_target against the consensus, mm and degrees). The method of the smallest median residual is
kept; the worst station is dropped while its residual is beyond the outlier threshold, and the
methods are solved again without it. With the stations' image points, X and T_base_target are then
refined together by least squares on the reprojection error of every target point of every kept
station (the linear methods only see the poses, whose depth and tilt are the least accurate parts).
`calibrateRobotWorldHandEye` (Shah, Li: AX = YB with both X and T_base_target unknown) is a second,
independent formulation to check the result against.
"""
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, theta_u, transform

#: The AX = XB solvers of cv2.calibrateHandEye, by the names the tool accepts.
HAND_EYE_METHODS = {'tsai': cv2.CALIB_HAND_EYE_TSAI, 'park': cv2.CALIB_HAND_EYE_PARK,
                    'horaud': cv2.CALIB_HAND_EYE_HORAUD, 'andreff': cv2.CALIB_HAND_EYE_ANDREFF,
                    'daniilidis': cv2.CALIB_HAND_EYE_DANIILIDIS}
#: The AX = YB solvers of cv2.calibrateRobotWorldHandEye (the independent check).
ROBOT_WORLD_METHODS = {'shah': cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, 'li': cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
#: At least this many stations (AX = XB needs two motions about non-parallel axes).
MIN_STATIONS = 3


@dataclass(frozen=True)
class Station:
    """One arm pose at rest and the target seen from it (both 4x4), with the undistorted pixels of the
    target points (n, 2, target order) that gave T_camera_target, when known."""

    T_base_tool: np.ndarray
    T_camera_target: np.ndarray
    points_px: Optional[np.ndarray] = None


@dataclass(frozen=True)
class OutlierRule:
    """A station is an outlier when its residual exceeds both a floor and k robust deviations
    (1.4826 · median absolute deviation) above the median: first its T_base_target against the
    consensus of the linear solution (floor_mm, floor_deg: gross errors only, as the poses' own noise
    is about a millimetre and a degree), then, when refined, its RMS reprojection error (floor_px)."""

    k: float = 5.0
    floor_mm: float = 5.0
    floor_deg: float = 2.0
    floor_px: float = 1.0

    def validate(self) -> 'OutlierRule':
        for name in ('k', 'floor_mm', 'floor_deg', 'floor_px'):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f'outlier rule: {name} must be positive, got {getattr(self, name)!r}')
        return self


@dataclass
class HandEyeResult:
    """The chosen X = T_tool_camera, the target in the base, and every station's residual."""

    T_tool_camera: np.ndarray
    T_base_target: np.ndarray
    method: str
    residual_mm: np.ndarray          # (n,) every station, also the rejected ones
    residual_deg: np.ndarray
    used: np.ndarray                 # (n,) bool: the stations of the final solution
    candidates: Dict[str, float] = field(default_factory=dict)   # method -> median mm + median deg on `used`
    reprojection_px: Optional[np.ndarray] = None   # (n,) RMS after the refinement (None: not refined)

    @property
    def rejected(self) -> List[int]:
        return [int(i) for i in np.flatnonzero(~self.used)]


def _split(transforms: Sequence[np.ndarray]):
    return [T[:3, :3] for T in transforms], [T[:3, 3].reshape(3, 1) for T in transforms]


def solve_ax_xb(stations: Sequence[Station], method: str) -> np.ndarray:
    """X = T_tool_camera of one cv2.calibrateHandEye method (AX = XB)."""
    if method not in HAND_EYE_METHODS:
        raise ConfigError(f'hand-eye method: expected one of {", ".join(HAND_EYE_METHODS)}, got {method!r}')
    R_bt, t_bt = _split([s.T_base_tool for s in stations])
    R_ct, t_ct = _split([s.T_camera_target for s in stations])
    R, t = cv2.calibrateHandEye(R_bt, t_bt, R_ct, t_ct, method=HAND_EYE_METHODS[method])
    return transform(R, t.reshape(3))


def solve_ax_yb(stations: Sequence[Station], method: str = 'shah'):
    """(X = T_tool_camera, T_base_target) of cv2.calibrateRobotWorldHandEye (AX = YB, Shah or Li)."""
    if method not in ROBOT_WORLD_METHODS:
        raise ConfigError(f'robot-world method: expected one of {", ".join(ROBOT_WORLD_METHODS)}, '
                          f'got {method!r}')
    # OpenCV's world is our target; its world2cam is T_camera_target, its base2gripper T_tool_base
    R_tc, t_tc = _split([s.T_camera_target for s in stations])
    R_tb, t_tb = _split([invert_transform(s.T_base_tool) for s in stations])
    R_bw, t_bw, R_gc, t_gc = cv2.calibrateRobotWorldHandEye(R_tc, t_tc, R_tb, t_tb,
                                                            method=ROBOT_WORLD_METHODS[method])
    X = invert_transform(transform(R_gc, t_gc.reshape(3)))
    return X, invert_transform(transform(R_bw, t_bw.reshape(3)))


def target_in_base(stations: Sequence[Station], X: np.ndarray) -> np.ndarray:
    """(n, 4, 4): each station's T_base_target = T_base_tool · X · T_camera_target."""
    return np.array([s.T_base_tool @ X @ s.T_camera_target for s in stations])


def mean_pose(poses: np.ndarray) -> np.ndarray:
    """The chordal mean of rotations (the SVD projection of their sum) and the mean translation."""
    U, _, Vt = np.linalg.svd(poses[:, :3, :3].sum(axis=0))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    return transform(R, poses[:, :3, 3].mean(axis=0))


def residuals(stations: Sequence[Station], X: np.ndarray, T_base_target: np.ndarray):
    """(mm, deg) per station: how far its T_base_target lies from the given one."""
    poses = target_in_base(stations, X)
    mm = 1e3 * np.linalg.norm(poses[:, :3, 3] - T_base_target[:3, 3], axis=1)
    deg = np.degrees([np.linalg.norm(theta_u(T_base_target[:3, :3].T @ P[:3, :3])) for P in poses])
    return mm, deg


def _outlier(values: np.ndarray, k: float, floor: float) -> np.ndarray:
    """How far beyond its threshold (max(floor, median + k·1.4826·MAD)) each value lies; > 0: outlier."""
    median = np.median(values)
    spread = 1.4826 * np.median(np.abs(values - median))
    return values / max(floor, median + k * spread) - 1.0


def _best(stations: Sequence[Station], methods: Sequence[str]):
    """(method, X, T_base_target, median residual mm of each method) of the smallest median residual."""
    scores, solutions = {}, {}
    for method in methods:
        X = solve_ax_xb(stations, method)
        if not np.all(np.isfinite(X)):
            continue
        T_bt = mean_pose(target_in_base(stations, X))
        mm, deg = residuals(stations, X, T_bt)
        scores[method], solutions[method] = float(np.median(mm) + np.median(deg)), (X, T_bt)
    if not scores:
        raise ConfigError('hand-eye: no method gave a finite solution (are the stations all alike?)')
    method = min(scores, key=scores.get)
    return method, solutions[method][0], solutions[method][1], scores


def _vector(T: np.ndarray) -> np.ndarray:
    return np.concatenate((cv2.Rodrigues(T[:3, :3])[0].reshape(3), T[:3, 3]))


def _matrix(v: np.ndarray) -> np.ndarray:
    return transform(cv2.Rodrigues(v[:3])[0], v[3:6])


def reprojection(stations: Sequence[Station], X: np.ndarray, T_base_target: np.ndarray, K: np.ndarray,
                 target_points: np.ndarray) -> np.ndarray:
    """(n, m, 2): predicted minus measured undistorted pixels of every station's target points."""
    out = []
    for s in stations:
        T_ct = invert_transform(s.T_base_tool @ X) @ T_base_target
        p = target_points @ T_ct[:3, :3].T + T_ct[:3, 3]
        out.append(p[:, :2] / p[:, 2:] * (K[0, 0], K[1, 1]) + (K[0, 2], K[1, 2]) - s.points_px)
    return np.array(out)


def refine_reprojection(stations: Sequence[Station], X: np.ndarray, T_base_target: np.ndarray, K: np.ndarray,
                        target_points: np.ndarray):
    """(X, T_base_target) minimising Σ ‖π(K, (T_base_tool_i X)⁻¹ T_base_target P_k) − u_ik‖² (Levenberg-
    Marquardt from the given X, T_base_target)."""
    points = np.asarray(target_points, dtype=float).reshape(-1, 3)

    def error(v):
        return reprojection(stations, _matrix(v[:6]), _matrix(v[6:]), K, points).reshape(-1)
    solution = least_squares(error, np.concatenate((_vector(X), _vector(T_base_target))), method='lm')
    return _matrix(solution.x[:6]), _matrix(solution.x[6:])


def _reject(stations: Sequence[Station], methods: Sequence[str], rule: OutlierRule):
    """The linear choice on the stations left after dropping outliers one at a time: (method, X, T_bt,
    scores, used)."""
    used = np.ones(len(stations), dtype=bool)
    while True:
        method, X, T_bt, scores = _best([s for s, u in zip(stations, used) if u], methods)
        mm, deg = residuals(stations, X, T_bt)
        beyond = np.maximum(_outlier(mm[used], rule.k, rule.floor_mm),
                            _outlier(deg[used], rule.k, rule.floor_deg))
        if beyond.max() <= 0.0 or used.sum() <= MIN_STATIONS:
            return method, X, T_bt, scores, used
        used[np.flatnonzero(used)[int(np.argmax(beyond))]] = False


def _refine(stations: Sequence[Station], used: np.ndarray, X, T_bt, K, target_points, rule: OutlierRule):
    """Refine on the used stations; then a station whose RMS reprojection error is within the threshold
    of the used ones is (re)admitted, and else the worst outlier dropped, until neither changes
    anything: (X, T_bt, used, RMS px of every station)."""
    points = np.asarray(target_points, dtype=float).reshape(-1, 3)
    used = used.copy()
    for _ in range(2 * len(stations)):
        X, T_bt = refine_reprojection([s for s, u in zip(stations, used) if u], X, T_bt, K, points)
        rms = np.sqrt(np.mean(np.sum(reprojection(stations, X, T_bt, K, points) ** 2, axis=2), axis=1))
        median = np.median(rms[used])
        threshold = max(rule.floor_px, median + rule.k * 1.4826 * np.median(np.abs(rms[used] - median)))
        inside = rms <= threshold
        if np.any(inside & ~used):
            used |= inside
        elif np.any(~inside & used) and used.sum() > MIN_STATIONS:
            used[int(np.argmax(np.where(used, rms, -np.inf)))] = False
        else:
            break
    return X, T_bt, used, rms


def calibrate_hand_eye(stations: Sequence[Station], methods: Sequence[str] = tuple(HAND_EYE_METHODS),
                       rule: OutlierRule = OutlierRule(), K: Optional[np.ndarray] = None,
                       target_points: Optional[np.ndarray] = None) -> HandEyeResult:
    """The robust choice among the AX = XB methods, rejecting outlier stations one at a time; refined on
    the reprojection error when K, target_points and every station's points_px are given."""
    rule.validate()
    if len(stations) < MIN_STATIONS:
        raise ConfigError(f'hand-eye: {len(stations)} stations, at least {MIN_STATIONS} needed')
    method, X, T_bt, scores, used = _reject(stations, methods, rule)
    rms = None
    if K is not None and target_points is not None and all(s.points_px is not None for s in stations):
        X, T_bt, used, rms = _refine(stations, used, X, T_bt, K, target_points, rule)
    mm, deg = residuals(stations, X, T_bt)
    return HandEyeResult(X, T_bt, method, mm, deg, used, scores, rms)
