"""
Joint motion of the spec: constant-curvature configurations and pose -> configuration.

``U_k = body_k o Rz(-k tau)``, ``U_{k+1} = U_k o T(0, 0, rho h (1 - c)) o R`` and
``body_k = U_k o Rz(k tau)``; the end-effector frame is ``U_{N-1} o T(0, 0, h)``.
Quaternions are ``[x, y, z, w]``. Plain numpy, vectorised over bodies.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import brentq

EZ = np.array([0.0, 0.0, 1.0])


def quat_to_matrix(quat):
    """Return the rotation matrix of a unit quaternion ``[x, y, z, w]``."""
    x, y, z, w = quat
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def matrix_to_quat(mat):
    """Return the quaternion ``[x, y, z, w]`` (w >= 0) of a rotation matrix."""
    m = np.asarray(mat)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, s / 4]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4, (m[1, 0] - m[0, 1]) / s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def axis_angle_matrix(axis, angle):
    """Return the rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    x, y, z = axis
    kmat = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + math.sin(angle) * kmat + (1.0 - math.cos(angle)) * (kmat @ kmat)


def rotation_angle(mat):
    """Return the angle (rad, 0..pi) of a rotation matrix."""
    return math.acos(max(-1.0, min(1.0, (np.trace(mat) - 1.0) / 2.0)))


def joint_rotation(bend, direction, twist, n_joints):
    """
    Return the per-joint rotation ``R`` of a constant-curvature shape.

    ``R = Rot(axis (-sin phi, cos phi, 0), bend / n) o Rz(twist / n)``.
    """
    axis = (-math.sin(direction), math.cos(direction), 0.0)
    swing = axis_angle_matrix(axis, bend / n_joints)
    return swing @ axis_angle_matrix((0.0, 0.0, 1.0), twist / n_joints)


def decompose_joint(rot):
    """Split a joint rotation into (bend, direction, twist) per joint (swing o Rz(twist))."""
    bend = math.acos(max(-1.0, min(1.0, rot[2, 2])))
    if bend < 1e-12:
        direction = 0.0
        swing = np.eye(3)
    else:
        direction = math.atan2(rot[1, 2], rot[0, 2])
        swing = axis_angle_matrix((-math.sin(direction), math.cos(direction), 0.0), bend)
    tw = swing.T @ rot
    return bend, direction, math.atan2(tw[1, 0], tw[0, 0])


def rotation_powers(rot, count):
    """Return ``[R^0, R^1, ..., R^(count-1)]`` as an array (count, 3, 3)."""
    quat = matrix_to_quat(rot)
    vec = quat[:3]
    sin_half = np.linalg.norm(vec)
    angle = 2.0 * math.atan2(sin_half, quat[3])
    out = np.empty((count, 3, 3))
    if sin_half < 1e-15:
        out[:] = np.eye(3)
        return out
    x, y, z = vec / sin_half
    kmat = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    ang = angle * np.arange(count)
    out[:] = np.eye(3)
    out += np.sin(ang)[:, None, None] * kmat
    out += (1.0 - np.cos(ang))[:, None, None] * (kmat @ kmat)
    return out


@dataclass
class Configuration:
    """Poses of every body (frame hedra_base) and the shape that produced them."""

    rotations: np.ndarray  # (N, 3, 3) body orientations
    positions: np.ndarray  # (N, 3) body origins (apexes)
    ee_position: np.ndarray
    ee_rotation: np.ndarray
    bend: float  # total bend, rad
    direction: float  # bend direction, rad
    twist: float  # total twist, rad
    contraction: float


def configuration(model, rot, contraction, powers=None):
    """
    Return the constant-curvature configuration with joint rotation ``rot`` and ``c``.

    :param model: :class:`hedra_ik.model.RobotModel`
    :param rot: per-joint rotation R (3x3)
    :param contraction: axial shortening c as a fraction of rho h
    :param powers: optional precomputed :func:`rotation_powers` of ``rot``
    """
    n = model.n_bodies
    if powers is None:
        powers = rotation_powers(rot, n)
    step = powers[:, :, 2] * (model.spacing * (1.0 - contraction))
    positions = np.zeros((n, 3))
    positions[1:] = np.cumsum(step[:-1], axis=0)
    tau = model.module_twist
    ang = tau * np.arange(n)
    twist = np.zeros((n, 3, 3))
    twist[:, 0, 0] = twist[:, 1, 1] = np.cos(ang)
    twist[:, 0, 1] = -np.sin(ang)
    twist[:, 1, 0] = np.sin(ang)
    twist[:, 2, 2] = 1.0
    rotations = powers @ twist
    ee_rot = powers[-1]
    ee_pos = positions[-1] + ee_rot[:, 2] * model.h
    bend, direction, tw = decompose_joint(rot)
    return Configuration(rotations, positions, ee_pos, ee_rot, bend * (n - 1), direction,
                         tw * (n - 1), contraction)


def shape_configuration(model, bend, direction, twist=0.0, contraction=0.0):
    """Return the configuration of named shape parameters (total bend/twist, rad)."""
    rot = joint_rotation(bend, direction, twist, model.n_bodies - 1)
    return configuration(model, rot, contraction)


def _position_terms(model, rot):
    """Return (a, b, powers) with ee position = (1 - c) a + b for joint rotation ``rot``."""
    powers = rotation_powers(rot, model.n_bodies)
    a = powers[:-1, :, 2].sum(axis=0) * model.spacing
    b = powers[-1][:, 2] * model.h
    return a, b, powers


@dataclass
class PoseFit:
    """Result of fitting a configuration to a goal."""

    config: Configuration
    reachable: bool
    position_error: float  # m
    orientation_error: float  # rad
    reason: str


def _limit_rotation(model, rot):
    """Clamp a joint rotation to the per-joint bend and twist limits."""
    n_j = model.n_bodies - 1
    bend, direction, twist = decompose_joint(rot)
    max_bend = model.limits['max_bend'] / n_j
    max_twist = model.limits['max_twist'] / n_j
    reasons = []
    if bend > max_bend + 1e-12:
        reasons.append(f'bend {math.degrees(bend * n_j):.2f} deg exceeds the limit '
                       f'{math.degrees(model.limits["max_bend"]):.2f} deg')
        bend = max_bend
    if abs(twist) > max_twist + 1e-12:
        reasons.append(f'twist {math.degrees(twist * n_j):.2f} deg exceeds the limit '
                       f'{math.degrees(model.limits["max_twist"]):.2f} deg')
        twist = math.copysign(max_twist, twist)
    if reasons:
        rot = joint_rotation(bend * n_j, direction, twist * n_j, n_j)
    return rot, reasons


def _fit_contraction(model, a, b, goal):
    """Best (1 - c) for ``goal`` within the contraction limits; returns (c, reason)."""
    u = float(a @ (goal - b)) / float(a @ a)
    c = 1.0 - u
    lo, hi = model.limits['min_contraction'], model.limits['max_contraction']
    if c < lo - 1e-12 or c > hi + 1e-12:
        clamped = min(max(c, lo), hi)
        return clamped, f'contraction {c:.4f} outside [{lo:g}, {hi:g}]'
    return c, ''


def fit_pose(model, position, rot_goal):
    """
    Pose -> configuration: ``R = R_goal^(1/(N-1))``, then the best spacing.

    :param model: robot model
    :param position: goal ee position (3,)
    :param rot_goal: goal ee rotation (3x3)
    :return: :class:`PoseFit` (nearest reachable configuration when not reachable)
    """
    n_j = model.n_bodies - 1
    quat = matrix_to_quat(rot_goal)
    half = math.atan2(np.linalg.norm(quat[:3]), quat[3])
    if half < 1e-15:
        rot = np.eye(3)
    else:
        axis = quat[:3] / np.linalg.norm(quat[:3])
        rot = axis_angle_matrix(axis, 2.0 * half / n_j)
    rot, reasons = _limit_rotation(model, rot)
    a, b, powers = _position_terms(model, rot)
    c, reason = _fit_contraction(model, a, b, position)
    if reason:
        reasons.append(reason)
    config = configuration(model, rot, c, powers)
    pos_err = float(np.linalg.norm(config.ee_position - position))
    ori_err = rotation_angle(config.ee_rotation.T @ rot_goal)
    tol = model.tolerances
    if pos_err > tol['position']:
        reasons.append(f'position error {pos_err * 1000:.3f} mm > '
                       f'{tol["position"] * 1000:g} mm')
    if ori_err > tol['orientation']:
        reasons.append(f'orientation error {math.degrees(ori_err):.4f} deg')
    ok = pos_err <= tol['position'] and ori_err <= tol['orientation']
    return PoseFit(config, ok, pos_err, ori_err, '; '.join(dict.fromkeys(reasons)))


def _planar_terms(model, alpha):
    """In-plane (x, z) position terms a(alpha), b(alpha) for per-joint bend ``alpha``."""
    k = np.arange(model.n_bodies - 1)
    ang = np.multiply.outer(np.atleast_1d(alpha), k)
    a = model.spacing * np.stack([np.sin(ang).sum(-1), np.cos(ang).sum(-1)], -1)
    last = np.atleast_1d(alpha) * (model.n_bodies - 1)
    b = model.h * np.stack([np.sin(last), np.cos(last)], -1)
    return a, b


def fit_position(model, position):
    """
    Position-only goal: solve bend, direction and contraction (twist 0) for a point.

    :return: :class:`PoseFit`; orientation_error is 0 (orientation free)
    """
    n_j = model.n_bodies - 1
    gx, gy, gz = (float(v) for v in position)
    rho = math.hypot(gx, gy)
    direction = math.atan2(gy, gx) if rho > 1e-15 else 0.0
    target = np.array([rho, gz])
    alpha_max = model.limits['max_bend'] / n_j

    def cross(alpha):
        a, b = _planar_terms(model, alpha)
        d = target - b
        return a[..., 0] * d[..., 1] - a[..., 1] * d[..., 0]

    def cross_scalar(alpha):
        return float(cross(alpha)[0])

    grid = np.linspace(0.0, alpha_max, 65)
    values = cross(grid)
    candidates = [0.0, alpha_max]
    for i in range(len(grid) - 1):
        if values[i] == 0.0:
            candidates.append(grid[i])
        elif values[i] * values[i + 1] < 0.0:
            candidates.append(brentq(cross_scalar, grid[i], grid[i + 1], xtol=1e-15))
    best = None
    for alpha in candidates:
        rot = joint_rotation(alpha * n_j, direction, 0.0, n_j)
        a, b, _ = _position_terms(model, rot)
        c, reason = _fit_contraction(model, a, b, np.asarray(position, dtype=float))
        err = float(np.linalg.norm((1.0 - c) * a + b - position))
        if best is None or err < best[0] - 1e-15:
            best = (err, rot, c, reason)
    err, rot, c, reason = best
    config = configuration(model, rot, c)
    err = float(np.linalg.norm(config.ee_position - position))
    reasons = [reason] if reason else []
    ok = err <= model.tolerances['position']
    if not ok:
        reasons.append(f'position error {err * 1000:.3f} mm > '
                       f'{model.tolerances["position"] * 1000:g} mm')
        if not reason:
            reasons.insert(0, 'point outside the bend limit '
                           f'{math.degrees(model.limits["max_bend"]):.1f} deg')
    return PoseFit(config, ok, err, 0.0, '; '.join(reasons))
