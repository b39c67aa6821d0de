"""Stations for a hand-eye calibration: arm poses inside the joint limits with the whole target in view.

Candidates are random joint offsets around the pose the arm starts from (where the target is in view)
and around the candidate that sees the target nearest the image centre,
inside q_lo + margin ≤ q ≤ q_hi − margin; a candidate is kept when every target point lies in front of
the camera and inside the image by `image_margin_px`, at a distance within `distance_range` of the
start's and with the optical axis within `max_tilt_deg` of the target's normal (predicted with the
nominal hand-eye and the target's pose estimated at the start). From those, the stations are chosen
one at a time, each the candidate whose camera orientation is the farthest from every station chosen
before (AX = XB is best conditioned with large rotations about many axes).
"""
from dataclasses import dataclass
from typing import List

import numpy as np

from socovs_ros.core.camera import PinholeCamera
from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import invert_transform, theta_u, transform_points


@dataclass(frozen=True)
class StationPlan:
    """How stations are drawn around the start pose."""

    count: int = 15
    spread_rad: float = 0.6              # joint offsets uniform in ±spread at most (`joint_spread`)
    view_shift: float = 0.5              # ... and so that the target moves this fraction of the image width
    joint_margin_rad: float = 0.05
    image_margin_px: float = 40.0
    distance_range: tuple = (0.8, 1.3)   # relative to the start's camera-target distance
    max_tilt_deg: float = 35.0
    candidates: int = 4000
    seed: int = 0

    def validate(self) -> 'StationPlan':
        if not self.count >= 3:
            raise ConfigError(f'stations: count must be at least 3, got {self.count}')
        for name in ('spread_rad', 'view_shift', 'max_tilt_deg', 'candidates'):
            if not getattr(self, name) > 0:
                raise ConfigError(f'stations: {name} must be positive, got {getattr(self, name)!r}')
        low, high = self.distance_range
        if not 0.0 < low <= 1.0 <= high:
            raise ConfigError(f'stations: distance_range must hold 1.0, got {self.distance_range}')
        return self


def in_view(camera: PinholeCamera, T_camera_target: np.ndarray, points: np.ndarray, margin_px: float) -> bool:
    """Every target point in front of the camera and at least margin_px inside the image."""
    p = transform_points(T_camera_target, points)
    if np.any(p[:, 2] <= 0.0):
        return False
    uv = camera.project(p, distort=False)
    high = (camera.width - margin_px, camera.height - margin_px)
    return bool(np.all(uv >= margin_px) and np.all(uv <= high))


def _acceptable(plan: StationPlan, camera, points, T_ct: np.ndarray, distance0: float) -> bool:
    """The view test of a candidate: in view, distance in range, tilt below the limit."""
    distance = np.linalg.norm(T_ct[:3, 3])
    tilt = np.degrees(np.arccos(np.clip(abs(T_ct[2, 2]), -1.0, 1.0)))
    low, high = plan.distance_range
    return low * distance0 <= distance <= high * distance0 and tilt <= plan.max_tilt_deg and \
        in_view(camera, T_ct, points, plan.image_margin_px)


def joint_spread(camera_arm, camera, points, T_base_target, q, plan: StationPlan) -> np.ndarray:
    """Per joint: the offset amplitude, spread_rad or less so that the target's centroid moves at most
    view_shift of the image width (to first order: finite differences of its projection). Larger
    rotations condition AX = XB better (measured: 0.25 of the width gave 0.9 mm at worst over 20 noise
    draws, 0.5 gave 0.27 mm)."""
    def centroid(joints):
        T_ct = invert_transform(camera_arm.forward(joints)) @ T_base_target
        return camera.project(transform_points(T_ct, points.mean(axis=0, keepdims=True)), distort=False)[0]
    h = 1e-4
    rate = np.array([np.linalg.norm(centroid(q + h * e) - centroid(q)) / h for e in np.eye(q.size)])
    return np.minimum(plan.spread_rad, plan.view_shift * camera.width / np.maximum(rate, 1e-9))


def _candidates(camera_arm, camera, points, T_base_target, centre, bounds, plan, rng, distance0,
                with_centre: bool):
    """(joints, camera rotations, off-centre px of the target's centroid) of the acceptable candidates
    among plan.candidates / 2 drawn around `centre` (the first: centre itself, if with_centre)."""
    kept, rotations, off = [], [], []
    middle = np.array([camera.width, camera.height]) / 2.0
    spread = joint_spread(camera_arm, camera, points, T_base_target, centre, plan)
    for k in range(plan.candidates // 2):
        offset = 0.0 if k == 0 and with_centre else rng.uniform(-1.0, 1.0, centre.size) * spread
        q = np.clip(centre + offset, *bounds)
        T_bc = camera_arm.forward(q)
        T_ct = invert_transform(T_bc) @ T_base_target
        if _acceptable(plan, camera, points, T_ct, distance0):
            kept.append(q)
            rotations.append(T_bc[:3, :3])
            uv = camera.project(transform_points(T_ct, points.mean(axis=0, keepdims=True)), distort=False)
            off.append(float(np.linalg.norm(uv[0] - middle)))
    return kept, rotations, off


def plan_stations(camera_arm, camera: PinholeCamera, points: np.ndarray,
                  T_base_target: np.ndarray, q0, plan: StationPlan = StationPlan()) -> List[np.ndarray]:
    """`plan.count` joint positions, or ConfigError when too few qualify. Half the candidates are drawn
    around q0, the other half around the one of them that sees the target nearest the image centre.

    camera_arm: the chain with the nominal hand-eye as its tool (forward(q) = T_base_camera).
    """
    plan.validate()
    q0 = np.asarray(q0, dtype=float)
    bounds = (camera_arm.lower + plan.joint_margin_rad, camera_arm.upper - plan.joint_margin_rad)
    if np.any(q0 < bounds[0]) or np.any(q0 > bounds[1]):
        raise ConfigError('stations: the start pose is within joint_margin_rad of a joint limit')
    distance0 = np.linalg.norm((invert_transform(camera_arm.forward(q0)) @ T_base_target)[:3, 3])
    rng = np.random.default_rng(plan.seed)
    kept, rotations, off = _candidates(camera_arm, camera, points, T_base_target, q0, bounds, plan, rng,
                                       distance0, True)
    centre = kept[int(np.argmin(off))] if kept else q0
    more = _candidates(camera_arm, camera, points, T_base_target, centre, bounds, plan, rng, distance0, False)
    kept, rotations = kept + more[0], rotations + more[1]
    if len(kept) < plan.count:
        raise ConfigError(f'stations: only {len(kept)} poses with the target in view, {plan.count} needed '
                          '(start closer to the target\'s centre, or lower image_margin_px / max_tilt_deg)')
    chosen = [0]
    nearest = np.array([np.linalg.norm(theta_u(rotations[0].T @ R)) for R in rotations])
    while len(chosen) < plan.count:
        k = int(np.argmax(nearest))
        chosen.append(k)
        nearest = np.minimum(nearest, [np.linalg.norm(theta_u(rotations[k].T @ R)) for R in rotations])
    return [kept[k] for k in chosen]
