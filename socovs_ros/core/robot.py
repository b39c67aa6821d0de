"""Serial-chain robot model: URDF or DH table, forward kinematics, camera-frame geometric Jacobian.

Pure numpy and the standard library (xml.etree for URDF): the core never imports ROS. A chain is a
sequence of joints, each a fixed transform followed by a motion about (revolute) or along (prismatic)
the joint's local z axis: every URDF axis is rotated onto z once, at load time, the rotation folded
into the neighbouring fixed transforms, so a tick only computes cos/sin of each joint and composes
3x4 transforms in plain float arithmetic (`_kinematics`: for 3x4 matrices, Python floats are about
twice as fast as numpy's per-call overhead allows; a fixed transform that only permutes axes costs no
multiplication).

Frames: `forward(q)` is T_base_tool, the tool being the tip link composed with `tool` (the hand-eye
transform T_tip_camera of `with_tool`). The Jacobian maps q̇ to the tool twist [v, ω] expressed in
the tool frame (the camera optical frame with a hand-eye), v the velocity of the tool origin: the
twist convention of the controllers.
"""
import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np
from scipy.linalg.lapack import dgesdd

from socovs_ros.core.errors import ConfigError
from socovs_ros.core.pose import rotation_from_ypr, transform

JOINT_KINDS = ('revolute', 'prismatic')
#: URDF joint types this model accepts ('continuous' is a revolute joint without position limits)
URDF_JOINT_TYPES = ('revolute', 'continuous', 'prismatic', 'fixed')
DH_CONVENTIONS = ('standard', 'modified')
#: the rotation of a fixed transform that is the identity (see _signed_permutation)
_IDENTITY = ((0, 1.0), (1, 1.0), (2, 1.0))
#: `damped_least_squares` damps when σ_min < DLS_THRESHOLD·σ_max (the classic variable damping)
DLS_THRESHOLD = 1e-2


@dataclass(frozen=True)
class Joint:
    """One moving joint of the chain; limits in rad (revolute) or m (prismatic), inf where none."""

    name: str
    kind: str
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf


class RobotModel:
    """A serial chain: joint i moves by Rz(q_i) or Tz(q_i) after the fixed transform origins[i].

    T_base_tool(q) = origins[0]·M_0(q_0)·origins[1]·M_1(q_1)···M_{n-1}(q_{n-1})·origins[n]. Build
    it with `from_urdf` or `from_dh`; `with_tool` appends a fixed transform (the hand-eye).
    """

    def __init__(self, joints: Sequence[Joint], origins: Sequence[np.ndarray], name: str = 'robot'):
        if len(origins) != len(joints) + 1:
            raise ConfigError(f'robot: {len(joints)} joints need {len(joints) + 1} fixed transforms, '
                              f'got {len(origins)}')
        if not joints:
            raise ConfigError('robot: the chain has no moving joint')
        for joint in joints:
            if joint.kind not in JOINT_KINDS:
                raise ConfigError(f'joint {joint.name}: kind {joint.kind!r} is not one of '
                                  f'{", ".join(JOINT_KINDS)}')
            if not joint.lower <= joint.upper:
                raise ConfigError(f'joint {joint.name}: lower limit {joint.lower} above upper {joint.upper}')
            if not joint.velocity > 0.0:
                raise ConfigError(f'joint {joint.name}: velocity limit must be positive, '
                                  f'got {joint.velocity}')
        self.name = name
        self.joints = tuple(joints)
        self.origins = tuple(np.array(T, dtype=float) for T in origins)
        self.joint_names = tuple(j.name for j in joints)
        self.lower = np.array([j.lower for j in joints])
        self.upper = np.array([j.upper for j in joints])
        self.velocity = np.array([j.velocity for j in joints])
        # per tick: the limits as float lists; the 3x4 fixed transforms as flat tuples, tool end first,
        # each with whether its joint turns (see _kinematics)
        self._limits = (self.lower.tolist(), self.upper.tolist(), self.velocity.tolist())
        fixed = [tuple(T[:3, :4].ravel().tolist()) for T in self.origins]
        self._tool = fixed[-1]
        self._steps = tuple((f, joint.kind == 'revolute', _signed_permutation(f))
                            for f, joint in zip(reversed(fixed[:-1]), reversed(joints)))

    @property
    def limits(self) -> tuple:
        """(lower, upper, velocity) per joint as float lists (the per-tick form)."""
        return self._limits

    @property
    def n(self) -> int:
        """Number of moving joints."""
        return len(self.joints)

    def with_tool(self, T_tip_tool: np.ndarray) -> 'RobotModel':
        """The same chain ending in the tool frame (e.g. T_tip_camera, the hand-eye transform)."""
        return RobotModel(self.joints, self.origins[:-1] + (self.origins[-1] @ T_tip_tool,), self.name)

    # --------------------------------------------------------------------------------- kinematics
    def forward(self, q) -> np.ndarray:
        """T_base_tool(q), 4x4."""
        return self.camera_jacobian(q, jacobian=False)[0]

    def camera_jacobian(self, q, jacobian: bool = True, pose: bool = True):
        """(T_base_tool 4x4, J 6xn): [v; ω] of the tool in the tool frame = J q̇ (None where not asked)."""
        values, columns = _kinematics(joint_vector(q, self.n), self._tool, self._steps)
        T = np.array(values + (0.0, 0.0, 0.0, 1.0)).reshape(4, 4) if pose else None
        if not jacobian:
            return T, None
        columns.reverse()
        return T, np.array(columns).reshape(self.n, 6).T

    # ---------------------------------------------------------------------------------- builders
    @classmethod
    def from_urdf(cls, source, base_link: str, tip_link: str) -> 'RobotModel':
        """The chain base_link -> tip_link of a URDF (a path, or the XML text itself)."""
        return _urdf_chain(_urdf_root(source), base_link, tip_link)

    @classmethod
    def from_dh(cls, rows: Sequence[dict], convention: str = 'standard', name: str = 'robot',
                base: Optional[np.ndarray] = None) -> 'RobotModel':
        """A chain from a DH table: rows of {a, alpha, d, theta, kind, name, lower, upper, velocity}.

        'standard': T_i = Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i); 'modified' (Craig): T_i = Rx(α_{i-1})
        Tx(a_{i-1}) Rz(θ_i) Tz(d_i), with row i holding a_{i-1}, α_{i-1}. The joint variable is added
        to θ (revolute, θ the offset) or to d (prismatic). Lengths in m, angles in rad.
        """
        if convention not in DH_CONVENTIONS:
            raise ConfigError(f'dh: convention {convention!r} is not one of {", ".join(DH_CONVENTIONS)}')
        joints, origins = [], []
        pending = np.eye(4) if base is None else np.asarray(base, dtype=float)
        for i, row in enumerate(rows):
            a, alpha, d, theta = (float(row.get(k, 0.0)) for k in ('a', 'alpha', 'd', 'theta'))
            kind = row.get('kind', 'revolute')
            joints.append(Joint(row.get('name', f'joint{i + 1}'), kind, float(row.get('lower', -math.inf)),
                                float(row.get('upper', math.inf)), float(row.get('velocity', math.inf))))
            offset = _rz(theta) if kind == 'revolute' else _tz(d)
            if convention == 'standard':
                before, after = (offset, _tz(d) @ _tx(a) @ _rx(alpha)) if kind == 'revolute' else \
                    (_rz(theta) @ offset, _tx(a) @ _rx(alpha))
            else:
                motion = _tz(d) @ offset if kind == 'revolute' else _rz(theta) @ offset
                before = _rx(alpha) @ _tx(a) @ motion
                after = np.eye(4)
            origins.append(pending @ before)
            pending = after
        origins.append(pending)
        return cls(joints, origins, name)


def singular_values(J: np.ndarray) -> np.ndarray:
    """σ of J, largest first (LAPACK dgesdd without vectors)."""
    sv, info = dgesdd(J, compute_uv=0)[1::2]
    if info != 0:
        raise np.linalg.LinAlgError(f'SVD of the Jacobian did not converge (dgesdd info {info})')
    return sv


def jacobian_svd(J: np.ndarray):
    """(U, σ, Vᵀ) of the thin SVD of J (LAPACK dgesdd, without numpy's per-call overhead)."""
    U, sv, Vt, info = dgesdd(J, full_matrices=0)
    if info != 0:
        raise np.linalg.LinAlgError(f'SVD of the Jacobian did not converge (dgesdd info {info})')
    return U, sv, Vt


def damped_least_squares(J: np.ndarray, twist, svd=None) -> np.ndarray:
    """q̇ = Σ σ_i/(σ_i² + μ²) v_i u_iᵀ v: exactly J⁺v while σ_min ≥ ε = DLS_THRESHOLD·σ_max, else damped
    with μ² = (1 - (σ_min/ε)²) ε² (Nakamura and Hanafusa's variable damping). `svd`: jacobian_svd(J)."""
    U, sv, Vt = jacobian_svd(J) if svd is None else svd
    epsilon = DLS_THRESHOLD * sv[0]
    mu2 = 0.0 if sv[-1] >= epsilon else (1.0 - (sv[-1] / epsilon) ** 2) * epsilon ** 2
    return Vt.T @ ((sv / (sv * sv + mu2)) * (U.T @ np.asarray(twist, dtype=float)))


def scale_into_box(qdot: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """q̇ scaled uniformly (direction kept) so that |q̇_i| ≤ limit_i."""
    ratio = float(np.max(np.abs(qdot) / limit))
    return qdot / ratio if ratio > 1.0 else qdot


def joint_margins(robot: RobotModel, q) -> np.ndarray:
    """Signed distance of each joint to its nearer limit (negative: outside its range)."""
    q = np.asarray(q, dtype=float)
    return np.minimum(q - robot.lower, robot.upper - q)


def _kinematics(q: list, tool: tuple, steps: tuple):
    """(3x4 T_base_tool as a flat row-major tuple, the Jacobian's entries as a list, in reverse).

    S, the tool in the frame of joint i after its motion, is composed from the tool end: S ← F_i M_i(q_i) S
    (F_i the fixed transform before joint i, M_i(q_i) = Rz(q_i) or Tz(q_i)), and ends as T_base_tool.
    Before joint i's step, S = [R p] gives its column of the tool-frame Jacobian directly: turning about
    z moves the tool origin by z × p, so v = Rᵀ (z × p) = R[1] p_x - R[0] p_y, ω = Rᵀ z = R[2];
    sliding along z, v = R[2], ω = 0. Each column is appended reversed (ω_z ... v_x), so the whole
    list reversed is J column by column. An F_i whose rotation is a signed permutation (most URDF
    origins, once the axes are turned onto z) only reorders the rows of M_i S: no multiplication.
    """
    s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23 = tool
    columns = []
    for (f, revolute, permutation), qi in zip(steps, reversed(q)):
        if revolute:
            columns += (s22, s21, s20, s12 * s03 - s02 * s13, s11 * s03 - s01 * s13, s10 * s03 - s00 * s13)
            c, s = math.cos(qi), math.sin(qi)
            m = ((c * s00 - s * s10, c * s01 - s * s11, c * s02 - s * s12, c * s03 - s * s13),
                 (s * s00 + c * s10, s * s01 + c * s11, s * s02 + c * s12, s * s03 + c * s13),
                 (s20, s21, s22, s23))
        else:
            columns += (0.0, 0.0, 0.0, s22, s21, s20)
            m = ((s00, s01, s02, s03), (s10, s11, s12, s13), (s20, s21, s22, s23 + qi))
        if permutation is _IDENTITY:        # F only moves the origin
            (s00, s01, s02, s03), (s10, s11, s12, s13), (s20, s21, s22, s23) = m
            s03, s13, s23 = s03 + f[3], s13 + f[7], s23 + f[11]
            continue
        if permutation is not None:         # row r of F M S is sign_r · row p_r of M S, plus F's origin
            (i0, g0), (i1, g1), (i2, g2) = permutation
            a, b, d = m[i0], m[i1], m[i2]
            s00, s01, s02, s03 = g0 * a[0], g0 * a[1], g0 * a[2], g0 * a[3] + f[3]
            s10, s11, s12, s13 = g1 * b[0], g1 * b[1], g1 * b[2], g1 * b[3] + f[7]
            s20, s21, s22, s23 = g2 * d[0], g2 * d[1], g2 * d[2], g2 * d[3] + f[11]
            continue
        (m00, m01, m02, m03), (m10, m11, m12, m13), (m20, m21, m22, m23) = m
        f00, f01, f02, f03, f10, f11, f12, f13, f20, f21, f22, f23 = f
        s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23 = (
            f00 * m00 + f01 * m10 + f02 * m20, f00 * m01 + f01 * m11 + f02 * m21,
            f00 * m02 + f01 * m12 + f02 * m22, f00 * m03 + f01 * m13 + f02 * m23 + f03,
            f10 * m00 + f11 * m10 + f12 * m20, f10 * m01 + f11 * m11 + f12 * m21,
            f10 * m02 + f11 * m12 + f12 * m22, f10 * m03 + f11 * m13 + f12 * m23 + f13,
            f20 * m00 + f21 * m10 + f22 * m20, f20 * m01 + f21 * m11 + f22 * m21,
            f20 * m02 + f21 * m12 + f22 * m22, f20 * m03 + f21 * m13 + f22 * m23 + f23)
    return (s00, s01, s02, s03, s10, s11, s12, s13, s20, s21, s22, s23), columns


def _signed_permutation(f: tuple):
    """((column, sign) of each row) when the rotation of a flat 3x4 transform has exactly one entry ±1
    per row and zeros elsewhere, else None."""
    rows = []
    for row in (f[0:3], f[4:7], f[8:11]):
        nonzero = [(j, v) for j, v in enumerate(row) if v != 0.0]
        if len(nonzero) != 1 or abs(nonzero[0][1]) != 1.0:
            return None
        rows.append(nonzero[0])
    return _IDENTITY if tuple(rows) == _IDENTITY else tuple(rows)


# ------------------------------------------------------------------------------------------- URDF
def _urdf_root(source):
    text = str(source)
    if not text.lstrip().startswith('<'):
        path = Path(text)
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f'robot model {path}: cannot read it ({exc.strerror or exc})') from None
    try:
        root = ElementTree.fromstring(text)
    except ElementTree.ParseError as exc:
        raise ConfigError(f'URDF: not well-formed XML ({exc})') from None
    if root.tag != 'robot':
        raise ConfigError(f'URDF: the root element is <{root.tag}>, expected <robot>')
    return root


def _urdf_chain(root, base_link: str, tip_link: str) -> RobotModel:
    links = {link.get('name') for link in root.findall('link')}
    parent_joint = {}                       # child link -> joint element
    for joint in root.findall('joint'):
        name = joint.get('name') or '?'
        for tag in ('parent', 'child'):
            element = joint.find(tag)
            link = None if element is None else element.get('link')
            if link is None:
                raise ConfigError(f'URDF joint {name}: missing <{tag} link="...">')
            if link not in links:
                raise ConfigError(f'URDF joint {name}: {tag} link {link!r} is not defined')
        child = joint.find('child').get('link')
        if child in parent_joint:
            raise ConfigError(f'URDF: link {child!r} is the child of two joints '
                              f'({parent_joint[child].get("name")}, {name}): not a tree')
        parent_joint[child] = joint
    for link in (base_link, tip_link):
        if link not in links:
            raise ConfigError(f'URDF: link {link!r} is not defined')
    chain, link, seen = [], tip_link, {tip_link}
    while link != base_link:
        joint = parent_joint.get(link)
        if joint is None:
            raise ConfigError(f'URDF: tip link {tip_link!r} is not below base link {base_link!r}')
        link = joint.find('parent').get('link')
        if link in seen:
            raise ConfigError(f'URDF: the chain from {tip_link!r} has a loop through link {link!r}')
        seen.add(link)
        chain.append(joint)
    joints, origins, pending = [], [], np.eye(4)
    for element in reversed(chain):
        name, kind = element.get('name') or '?', element.get('type')
        if kind not in URDF_JOINT_TYPES:
            raise ConfigError(f'URDF joint {name}: type {kind!r} is not supported '
                              f'(only {", ".join(URDF_JOINT_TYPES)})')
        pending = pending @ _urdf_origin(element, name)
        if kind == 'fixed':
            continue
        axis = np.array(_floats(element.find('axis'), 'xyz', '1 0 0', 3, f'URDF joint {name}: axis'))
        norm = float(np.linalg.norm(axis))
        if norm < 1e-9:
            raise ConfigError(f'URDF joint {name}: axis is zero')
        align = _rotation_onto_z(axis / norm)         # R with R·z = axis
        joints.append(_urdf_joint(element, name, kind))
        origins.append(pending @ align)
        pending = align.T                              # undo the alignment after the motion
    origins.append(pending)
    return RobotModel(joints, origins, root.get('name') or 'robot')


def _urdf_origin(element, name: str) -> np.ndarray:
    origin = element.find('origin')
    xyz = _floats(origin, 'xyz', '0 0 0', 3, f'URDF joint {name}: origin xyz')
    roll, pitch, yaw = _floats(origin, 'rpy', '0 0 0', 3, f'URDF joint {name}: origin rpy')
    return transform(rotation_from_ypr(yaw, pitch, roll), xyz)


def _urdf_joint(element, name: str, kind: str) -> Joint:
    limit = element.find('limit')
    where = f'URDF joint {name}: limit'
    if limit is None:
        if kind != 'continuous':
            raise ConfigError(f'{where}: missing (a {kind} joint needs <limit lower upper velocity>)')
        return Joint(name, 'revolute')
    velocity = _floats(limit, 'velocity', None, 1, f'{where} velocity')[0]
    if kind == 'continuous':
        return Joint(name, 'revolute', velocity=velocity)
    lower, upper = (_floats(limit, key, '0', 1, f'{where} {key}')[0] for key in ('lower', 'upper'))
    return Joint(name, kind, lower, upper, velocity)


def _floats(element, key: str, default: Optional[str], count: int, where: str) -> List[float]:
    raw = default if element is None else element.get(key, default)
    if raw is None:
        raise ConfigError(f'{where}: missing')
    try:
        values = [float(x) for x in raw.split()]
    except ValueError:
        raise ConfigError(f'{where}: expected {count} number(s), got {raw!r}') from None
    if len(values) != count or not all(map(math.isfinite, values)):
        raise ConfigError(f'{where}: expected {count} finite number(s), got {raw!r}')
    return values


def _rotation_onto_z(axis: np.ndarray) -> np.ndarray:
    """A rotation R with R·[0, 0, 1] = axis (unit): the joint's motion about z in the aligned frame."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(axis @ z)
    if c > 1.0 - 1e-12:
        return np.eye(4)
    if c < -1.0 + 1e-12:
        return transform(np.diag([1.0, -1.0, -1.0]), np.zeros(3))
    v = np.cross(z, axis)
    s = float(np.linalg.norm(v))
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]]) / s
    return transform(np.eye(3) + s * K + (1.0 - c) * (K @ K), np.zeros(3))


# -------------------------------------------------------------------------------------- helpers
def joint_vector(q, n: int) -> list:
    if isinstance(q, np.ndarray) and q.ndim == 1:
        values = q.tolist()
    else:
        values = np.asarray(q, dtype=float).reshape(-1).tolist()
    if len(values) != n:
        raise ConfigError(f'joint positions: expected {n} values, got {len(values)}')
    return values


def _rz(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return transform(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))


def _rx(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return transform(np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]), np.zeros(3))


def _tz(d: float) -> np.ndarray:
    return transform(np.eye(3), [0.0, 0.0, d])


def _tx(a: float) -> np.ndarray:
    return transform(np.eye(3), [a, 0.0, 0.0])
