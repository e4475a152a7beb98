"""Geometry shared by the filters, the fuser and the simulator (no rclpy).

Conventions, written once here and used everywhere in relloc:

* Axes follow REP 103 (x forward, y left, z up); angles in radians, lengths in
  metres.
* ``R_θ`` is the rotation about +z by θ (thesis §4.3.1), a 3x3 matrix.
* A *pose* of the 2.5D group G = SE(2)×ℝ is the 4-vector ``g = (x, y, z, θ)``;
  the translation p = (x, y, z) lives in ℝ³ and only the heading θ rotates.
  The group operation is the left action of eq. (4.2), thesis §4.3.1::

      g_a ⊕ g_b = (R_θa p_b + p_a,  θ_a + θ_b)        identity e = 0
      ⊖g        = (−R_θᵀ p, −θ)                       g ⊕ ⊖g = e

  Read ``x^{l,i} ⊕ x^{i,j} = x^{l,j}``: the pose of frame J seen from L is the
  pose of I seen from L composed with the pose of J seen from I.
* A *track state* (thesis eq. 5.5) is the 8-vector
  ``x = (x, y, z, θ, vx, vy, vz, ω)``: the pose of the tracked robot's
  zero-roll-pitch frame relative to the reference frame, then the tracked
  robot's *own* body velocity and yaw rate, expressed in its own frame.
* Jacobians are named ``J_out_in`` and are returned by the ``*_jacobians``
  functions; they are exact derivatives of the functions beside them
  (checked by finite differences in the tests).
* Quaternions carry their component order in their names: ``q_wxyz`` (scalar
  first) inside the math, ``q_xyzw`` only at the ROS message boundary. They
  are Hamilton quaternions; ``quat_wxyz_to_rotmat(q)`` maps body vectors into
  the reference frame.
"""

from __future__ import annotations

import math
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

POSE_DIM = 4
TRACK_DIM = 8
_EPS_NORM = 1e-12


# ----------------------------------------------------------------------------
# Angles, skew matrices, planar rotations
# ----------------------------------------------------------------------------


@overload
def wrap_angle(angle: float) -> float: ...


@overload
def wrap_angle(angle: NDArray[Any]) -> FloatArray: ...


def wrap_angle(angle: ArrayLike) -> FloatArray | float:
    """Wrap an angle (scalar or array) [rad] into (−π, π]; a scalar in gives a float out."""
    a = np.asarray(angle, dtype=float)
    wrapped = np.pi - np.mod(np.pi - a, 2.0 * np.pi)
    if wrapped.ndim == 0:
        return float(wrapped)
    return wrapped


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix ``[v]×`` (3x3) with ``[v]× u = v × u``."""
    x, y, z = np.asarray(v, dtype=float).reshape(3)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def rot_z(theta: float) -> FloatArray:
    """``R_θ``: 3x3 rotation about +z by ``theta`` [rad] (thesis §4.3.1)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rot_z_derivative(theta: float) -> FloatArray:
    """dR_θ/dθ (3x3) = R_θ [e_z]×."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[-s, -c, 0.0], [c, -s, 0.0], [0.0, 0.0, 0.0]])


# ----------------------------------------------------------------------------
# Quaternions (Hamilton, scalar first in the math)
# ----------------------------------------------------------------------------


def quat_wxyz_normalize(q_wxyz: ArrayLike) -> FloatArray:
    """Unit quaternion of ``q_wxyz``; raises ValueError for zero or non-finite input."""
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    n = float(np.linalg.norm(q))
    if not math.isfinite(n) or n < _EPS_NORM:
        raise ValueError(f"quaternion {q.tolist()} has zero or non-finite norm")
    return q / n


def quat_wxyz_multiply(a_wxyz: ArrayLike, b_wxyz: ArrayLike) -> FloatArray:
    """Hamilton product a ⊗ b (both wxyz)."""
    aw, ax, ay, az = np.asarray(a_wxyz, dtype=float).reshape(4)
    bw, bx, by, bz = np.asarray(b_wxyz, dtype=float).reshape(4)
    return np.array(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ]
    )


def quat_wxyz_conjugate(q_wxyz: ArrayLike) -> FloatArray:
    """Conjugate (the inverse of a unit quaternion)."""
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quat_wxyz_to_rotmat(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation matrix (3x3) of a quaternion; the input is normalised first."""
    w, x, y, z = quat_wxyz_normalize(q_wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotmat_to_quat_wxyz(R: ArrayLike) -> FloatArray:
    """Unit quaternion (w ≥ 0) of a rotation matrix (Shepperd's method)."""
    m = np.asarray(R, dtype=float).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    qa = quat_wxyz_normalize(q)
    return qa if qa[0] >= 0.0 else -qa


def quat_wxyz_rotate(q_wxyz: ArrayLike, v: ArrayLike) -> FloatArray:
    """Rotate the 3-vector ``v`` by the quaternion (R(q) v)."""
    return quat_wxyz_to_rotmat(q_wxyz) @ np.asarray(v, dtype=float).reshape(3)


_I3 = np.eye(3)
_I3.setflags(write=False)  # read-only: so3_exp adds to it, never into it


def so3_exp(phi: ArrayLike) -> FloatArray:
    """Rotation matrix exp([φ]×) (Rodrigues), φ a rotation vector [rad]."""
    phi = np.asarray(phi, dtype=float).reshape(3)
    angle = float(np.linalg.norm(phi))
    K = skew(phi)
    if angle < 1e-9:
        return _I3 + K + 0.5 * K @ K
    return _I3 + math.sin(angle) / angle * K + (1.0 - math.cos(angle)) / angle**2 * K @ K


def so3_log(R: ArrayLike) -> FloatArray:
    """Rotation vector φ with exp([φ]×) = R (|φ| ≤ π)."""
    q = rotmat_to_quat_wxyz(R)
    return quat_wxyz_log(q)


def quat_wxyz_exp(phi: ArrayLike) -> FloatArray:
    """Unit quaternion of the rotation vector φ [rad]."""
    phi = np.asarray(phi, dtype=float).reshape(3)
    angle = float(np.linalg.norm(phi))
    if angle < 1e-12:
        return quat_wxyz_normalize(np.array([1.0, 0.5 * phi[0], 0.5 * phi[1], 0.5 * phi[2]]))
    axis = phi / angle
    return np.concatenate([[math.cos(0.5 * angle)], math.sin(0.5 * angle) * axis])


def quat_wxyz_log(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation vector φ [rad] of a quaternion, |φ| ≤ π (q and −q give the same φ)."""
    q = quat_wxyz_normalize(q_wxyz)
    if q[0] < 0.0:
        q = -q
    vnorm = float(np.linalg.norm(q[1:]))
    if vnorm < 1e-12:
        return 2.0 * q[1:]
    angle = 2.0 * math.atan2(vnorm, q[0])
    return angle * q[1:] / vnorm


def quat_wxyz_from_rpy(roll: float, pitch: float, yaw: float) -> FloatArray:
    """Quaternion of intrinsic Z-Y-X Euler angles: R = R_z(yaw) R_y(pitch) R_x(roll)."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def quat_wxyz_to_rpy(q_wxyz: ArrayLike) -> tuple[float, float, float]:
    """(roll, pitch, yaw) [rad] of a quaternion, Z-Y-X convention, pitch in [−π/2, π/2]."""
    w, x, y, z = quat_wxyz_normalize(q_wxyz)
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quat_wxyz_yaw(q_wxyz: ArrayLike) -> float:
    """Heading (Z-Y-X yaw) [rad] of a quaternion."""
    return quat_wxyz_to_rpy(q_wxyz)[2]


def quat_xyzw_to_wxyz(q_xyzw: ArrayLike) -> FloatArray:
    """Reorder a ROS (x, y, z, w) quaternion to (w, x, y, z)."""
    x, y, z, w = np.asarray(q_xyzw, dtype=float).reshape(4)
    return np.array([w, x, y, z])


def quat_wxyz_to_xyzw(q_wxyz: ArrayLike) -> FloatArray:
    """Reorder a (w, x, y, z) quaternion to ROS (x, y, z, w)."""
    w, x, y, z = np.asarray(q_wxyz, dtype=float).reshape(4)
    return np.array([x, y, z, w])


def leveling_rotation(q_wxyz: ArrayLike) -> FloatArray:
    """Rotation (3x3) from the body frame {L} to its zero-roll-pitch frame {L*}.

    Thesis §3.3.4: the 2.5D problem is posed in the zero-roll-pitch frames;
    a body-frame relative position ``p_body`` measured by the sensor becomes
    ``leveling_rotation(q) @ p_body``. With the Z-Y-X attitude
    R(q) = R_z(ψ) R_y(ϑ) R_x(φ) this is R_y(ϑ) R_x(φ) = R_z(ψ)ᵀ R(q).
    """
    yaw = quat_wxyz_yaw(q_wxyz)
    return rot_z(yaw).T @ quat_wxyz_to_rotmat(q_wxyz)


# ----------------------------------------------------------------------------
# The 2.5D pose group G = SE(2) x R, eq. (4.2) thesis §4.3.1
# ----------------------------------------------------------------------------


def _as_vec(x: ArrayLike, n: int, name: str) -> FloatArray:
    v = np.asarray(x, dtype=float).reshape(-1)
    if v.shape != (n,):
        raise ValueError(f"{name} must have {n} elements, got shape {np.shape(x)}")
    return v


def pose_compose(g_a: ArrayLike, g_b: ArrayLike) -> FloatArray:
    """g_a ⊕ g_b = (R_θa p_b + p_a, θa + θb), eq. (4.2); θ wrapped to (−π, π]."""
    a = _as_vec(g_a, POSE_DIM, "g_a")
    b = _as_vec(g_b, POSE_DIM, "g_b")
    out = np.empty(POSE_DIM)
    out[:3] = rot_z(a[3]) @ b[:3] + a[:3]
    out[3] = wrap_angle(a[3] + b[3])
    return out


def pose_compose_jacobians(g_a: ArrayLike, g_b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(J_out_a, J_out_b), both 4x4, of :func:`pose_compose`."""
    a = _as_vec(g_a, POSE_DIM, "g_a")
    b = _as_vec(g_b, POSE_DIM, "g_b")
    J_a = np.eye(POSE_DIM)
    J_a[:3, 3] = rot_z_derivative(a[3]) @ b[:3]
    J_b = np.eye(POSE_DIM)
    J_b[:3, :3] = rot_z(a[3])
    return J_a, J_b


def pose_inverse(g: ArrayLike) -> FloatArray:
    """⊖g = (−R_θᵀ p, −θ), the group inverse of thesis §4.3.1."""
    v = _as_vec(g, POSE_DIM, "g")
    out = np.empty(POSE_DIM)
    out[:3] = -rot_z(v[3]).T @ v[:3]
    out[3] = wrap_angle(-v[3])
    return out


def pose_inverse_jacobian(g: ArrayLike) -> FloatArray:
    """J_out_g (4x4) of :func:`pose_inverse`."""
    v = _as_vec(g, POSE_DIM, "g")
    J = -np.eye(POSE_DIM)
    J[:3, :3] = -rot_z(v[3]).T
    J[:3, 3] = -rot_z_derivative(v[3]).T @ v[:3]
    return J


# ----------------------------------------------------------------------------
# 8-D track states, eq. (5.5) and the sensor registration of eq. (5.8), §5.3.6
# ----------------------------------------------------------------------------


def track_compose(x_li: ArrayLike, x_ij: ArrayLike) -> FloatArray:
    """x^{l,i} ⊕ x^{i,j}: the track of robot j re-expressed in frame {L}.

    Pose rows follow eq. (4.2). The velocity rows are those of ``x_ij``
    unchanged: the track state carries robot j's *own* body velocity and yaw
    rate (eq. 5.5), which do not depend on who observes j.

    Deviation from the thesis, on purpose: eq. (5.8) writes the composition
    with ``R_θ^{i,j} p^{i,j}`` and velocity rows ``v^{l,i} + R_θ^{i,j} v^{i,j}``.
    The rotation that maps vectors of frame {I} into {L} is ``R_θ^{l,i}``
    (eq. 4.2 and Algorithm 1's ``p̃ = p_v2 − R_θ̃ p_v4`` both use the left
    operand's heading), and adding the velocities of two different robots has
    no meaning for the state of eq. (5.5). Only the pose rows enter the fusion
    (``H = [I_4 0_4]`` in eq. 5.8), so the choice of velocity rows does not
    change any fused estimate; it keeps ``track_compose`` a group action.
    """
    a = _as_vec(x_li, TRACK_DIM, "x_li")
    b = _as_vec(x_ij, TRACK_DIM, "x_ij")
    out = np.empty(TRACK_DIM)
    out[:POSE_DIM] = pose_compose(a[:POSE_DIM], b[:POSE_DIM])
    out[POSE_DIM:] = b[POSE_DIM:]
    return out


def track_compose_jacobians(x_li: ArrayLike, x_ij: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(J_out_li, J_out_ij), both 8x8, of :func:`track_compose`."""
    a = _as_vec(x_li, TRACK_DIM, "x_li")
    b = _as_vec(x_ij, TRACK_DIM, "x_ij")
    Ja4, Jb4 = pose_compose_jacobians(a[:POSE_DIM], b[:POSE_DIM])
    J_li = np.zeros((TRACK_DIM, TRACK_DIM))
    J_li[:POSE_DIM, :POSE_DIM] = Ja4
    J_ij = np.zeros((TRACK_DIM, TRACK_DIM))
    J_ij[:POSE_DIM, :POSE_DIM] = Jb4
    J_ij[POSE_DIM:, POSE_DIM:] = np.eye(TRACK_DIM - POSE_DIM)
    return J_li, J_ij


def track_inverse(x_il: ArrayLike, u_i: ArrayLike) -> FloatArray:
    """⊖x^{i,l} completed with robot i's own velocities: the track x^{l,i}.

    The pose rows are ⊖ of eq. (5.8) (mutual frame fusion): the pose of {I}
    seen from {L}. ``x_il`` holds robot l's velocities, not robot i's, so the
    velocity rows of the result come from ``u_i = (vx, vy, vz, ω)`` of robot i
    (its navigation-frame track x^{i,i*}, which robot i communicates). The
    thesis' velocity rows ``−R_θᵀ v, −ω`` would assign l's velocity to i.
    """
    x = _as_vec(x_il, TRACK_DIM, "x_il")
    u = _as_vec(u_i, TRACK_DIM - POSE_DIM, "u_i")
    out = np.empty(TRACK_DIM)
    out[:POSE_DIM] = pose_inverse(x[:POSE_DIM])
    out[POSE_DIM:] = u
    return out


def track_inverse_jacobians(x_il: ArrayLike, u_i: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """(J_out_il 8x8, J_out_u 8x4) of :func:`track_inverse`."""
    x = _as_vec(x_il, TRACK_DIM, "x_il")
    _as_vec(u_i, TRACK_DIM - POSE_DIM, "u_i")
    J_x = np.zeros((TRACK_DIM, TRACK_DIM))
    J_x[:POSE_DIM, :POSE_DIM] = pose_inverse_jacobian(x[:POSE_DIM])
    J_u = np.zeros((TRACK_DIM, TRACK_DIM - POSE_DIM))
    J_u[POSE_DIM:, :] = np.eye(TRACK_DIM - POSE_DIM)
    return J_x, J_u


def pose_difference(g_a: ArrayLike, g_b: ArrayLike) -> FloatArray:
    """g_a − g_b with the heading difference wrapped to (−π, π] (Euclidean innovation)."""
    a = _as_vec(g_a, POSE_DIM, "g_a")
    b = _as_vec(g_b, POSE_DIM, "g_b")
    d = a - b
    d[3] = wrap_angle(d[3])
    return d


# ----------------------------------------------------------------------------
# Polar measurements, thesis §3.2.3.1 (eq. 3.11 -> 3.12)
# ----------------------------------------------------------------------------


def polar_to_cartesian(r: float, azimuth: float, elevation: float) -> FloatArray:
    """p = r (cos el cos az, cos el sin az, sin el) [m]."""
    ce = math.cos(elevation)
    return np.array(
        [r * ce * math.cos(azimuth), r * ce * math.sin(azimuth), r * math.sin(elevation)]
    )


def polar_to_cartesian_jacobian(r: float, azimuth: float, elevation: float) -> FloatArray:
    """J_p_(r, az, el), 3x3."""
    ca, sa = math.cos(azimuth), math.sin(azimuth)
    ce, se = math.cos(elevation), math.sin(elevation)
    return np.array(
        [
            [ce * ca, -r * ce * sa, -r * se * ca],
            [ce * sa, r * ce * ca, -r * se * sa],
            [se, 0.0, r * ce],
        ]
    )


def polar_to_cartesian_cov(
    r: float,
    azimuth: float,
    elevation: float,
    var_r: float,
    var_azimuth: float,
    var_elevation: float,
) -> tuple[FloatArray, FloatArray]:
    """Cartesian position (3,) and its first-order covariance (3x3).

    Thesis §3.2.3.1: the polar sensor model (3.11) is replaced by the
    Cartesian one (3.12) with additive noise of covariance J diag(σ²) Jᵀ,
    valid while the polar noise is small (Figure 3.2).
    """
    if min(var_r, var_azimuth, var_elevation) < 0.0:
        raise ValueError("polar variances must be non-negative")
    p = polar_to_cartesian(r, azimuth, elevation)
    J = polar_to_cartesian_jacobian(r, azimuth, elevation)
    cov = J @ np.diag([var_r, var_azimuth, var_elevation]) @ J.T
    return p, 0.5 * (cov + cov.T)


def cartesian_to_polar(p: ArrayLike) -> FloatArray:
    """(r, azimuth, elevation) of a Cartesian position; inverse of :func:`polar_to_cartesian`."""
    x, y, z = _as_vec(p, 3, "p")
    rho = math.hypot(x, y)
    return np.array([math.sqrt(rho * rho + z * z), math.atan2(y, x), math.atan2(z, rho)])


def cartesian_to_polar_jacobian(p: ArrayLike) -> FloatArray:
    """J_(r, az, el)_p, 3x3; undefined at the origin and on the z axis (raises)."""
    x, y, z = _as_vec(p, 3, "p")
    rho2 = x * x + y * y
    r2 = rho2 + z * z
    if rho2 < 1e-18:
        raise ValueError("polar Jacobian undefined on the z axis")
    rho, r = math.sqrt(rho2), math.sqrt(r2)
    return np.array(
        [
            [x / r, y / r, z / r],
            [-y / rho2, x / rho2, 0.0],
            [-x * z / (r2 * rho), -y * z / (r2 * rho), rho / r2],
        ]
    )
