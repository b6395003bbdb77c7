"""Small 3-D math for the hot path: vectors, rotations, unit quaternions, transforms.

Conventions (used everywhere in spacehil)
-----------------------------------------
* A 3-vector is a tuple ``(x, y, z)`` of floats.
* A rotation matrix is a row-major 9-tuple ``(r00, r01, r02, r10, ..., r22)``.
  ``R_a_b`` maps coordinates in frame ``b`` to coordinates in frame ``a``.
* A quaternion is **scalar-first** ``(w, x, y, z)`` (type name ``quat_wxyz``),
  Hamilton product, ``q_a_b`` rotating ``b`` coordinates into ``a``.
* A rigid transform ``T_a_b`` (pose of frame ``b`` in frame ``a``) is the pair
  ``(R_a_b, p_a_b)``; ``p_a_b`` is the origin of ``b`` expressed in ``a``.

Why tuples: inside numba-compiled code a tuple of floats lives in registers or
on the stack, so these functions allocate nothing and inline into the tick.
(DESIGN: ``np.cross`` on 3-vectors costs ~17 us against ~1 us by hand.) Every
function here is real-time safe: no allocation, no branches on data except the
documented guards, O(1).

Functions that build arrays (``*_to_array``, ``rpy_to_mat``) are for set-up and
tests, not for the tick.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel

__all__ = [
    "add",
    "sub",
    "scale",
    "dot",
    "cross",
    "norm",
    "mat_vec",
    "mat_T_vec",
    "mat_mul",
    "mat_T",
    "mat_T_mul",
    "IDENTITY_R",
    "quat_mul",
    "quat_conj",
    "quat_normalize",
    "quat_renormalize",
    "quat_to_mat",
    "mat_to_quat",
    "quat_rotate",
    "quat_exp",
    "quat_integrate",
    "tf_mul",
    "tf_inv",
    "tf_apply",
    "mat_from_array",
    "mat_to_array",
    "tf_from_array",
    "tf_to_array",
    "rpy_to_mat",
    "skew",
    "rot_angle_between",
    "shift_wrench",
]

IDENTITY_R = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


# --------------------------------------------------------------------- vectors
@kernel
def add(a, b):
    """``a + b`` for 3-vectors."""
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


@kernel
def sub(a, b):
    """``a - b`` for 3-vectors."""
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


@kernel
def scale(s, a):
    """``s * a`` for a scalar ``s`` and a 3-vector ``a``."""
    return (s * a[0], s * a[1], s * a[2])


@kernel
def dot(a, b):
    """Inner product of two 3-vectors."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@kernel
def cross(a, b):
    """Cross product ``a x b`` of two 3-vectors."""
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


@kernel
def norm(a):
    """Euclidean norm of a 3-vector."""
    return math.sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])


# -------------------------------------------------------------------- matrices
@kernel
def mat_vec(R, v):
    """``R @ v`` for a row-major 9-tuple ``R``."""
    return (
        R[0] * v[0] + R[1] * v[1] + R[2] * v[2],
        R[3] * v[0] + R[4] * v[1] + R[5] * v[2],
        R[6] * v[0] + R[7] * v[1] + R[8] * v[2],
    )


@kernel
def mat_T_vec(R, v):
    """``R.T @ v`` for a row-major 9-tuple ``R``."""
    return (
        R[0] * v[0] + R[3] * v[1] + R[6] * v[2],
        R[1] * v[0] + R[4] * v[1] + R[7] * v[2],
        R[2] * v[0] + R[5] * v[1] + R[8] * v[2],
    )


@kernel
def mat_mul(A, B):
    """``A @ B`` for row-major 9-tuples."""
    return (
        A[0] * B[0] + A[1] * B[3] + A[2] * B[6],
        A[0] * B[1] + A[1] * B[4] + A[2] * B[7],
        A[0] * B[2] + A[1] * B[5] + A[2] * B[8],
        A[3] * B[0] + A[4] * B[3] + A[5] * B[6],
        A[3] * B[1] + A[4] * B[4] + A[5] * B[7],
        A[3] * B[2] + A[4] * B[5] + A[5] * B[8],
        A[6] * B[0] + A[7] * B[3] + A[8] * B[6],
        A[6] * B[1] + A[7] * B[4] + A[8] * B[7],
        A[6] * B[2] + A[7] * B[5] + A[8] * B[8],
    )


@kernel
def mat_T(A):
    """Transpose of a row-major 9-tuple."""
    return (A[0], A[3], A[6], A[1], A[4], A[7], A[2], A[5], A[8])


@kernel
def mat_T_mul(A, B):
    """``A.T @ B`` for row-major 9-tuples."""
    return mat_mul(mat_T(A), B)


# ----------------------------------------------------------------- quaternions
@kernel
def quat_mul(p, q):
    """Hamilton product ``p ⊗ q`` of scalar-first quaternions."""
    pw, px, py, pz = p
    qw, qx, qy, qz = q
    return (
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    )


@kernel
def quat_conj(q):
    """Conjugate (inverse of a unit quaternion), scalar-first."""
    return (q[0], -q[1], -q[2], -q[3])


@kernel
def quat_normalize(q):
    """Unit quaternion in the direction of ``q`` (scalar-first).

    Guard: a zero quaternion (never produced by the integrators) maps to the
    identity rather than to NaN.
    """
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if n == 0.0:
        return (1.0, 0.0, 0.0, 0.0)
    inv = 1.0 / n
    return (q[0] * inv, q[1] * inv, q[2] * inv, q[3] * inv)


@kernel
def quat_renormalize(q):
    """:func:`quat_normalize` for a quaternion that is unit to rounding already.

    For ``|q|^2 = 1 + e`` with ``|e| <= 1e-6`` (a product of unit quaternions,
    an integration step), one Newton step of ``1/sqrt`` from 1, the factor
    ``1 - e/2``, is exact to rounding (its error is ``3 e^2 / 8``) and needs
    no square root and no division; otherwise :func:`quat_normalize`.
    """
    n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]
    e = n2 - 1.0
    if not abs(e) <= 1e-6:  # also NaN
        return quat_normalize(q)
    f = 1.0 - 0.5 * e
    return (q[0] * f, q[1] * f, q[2] * f, q[3] * f)


@kernel
def quat_to_mat(q):
    """Rotation matrix (row-major 9-tuple) of a unit quaternion ``(w, x, y, z)``."""
    w, x, y, z = q
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (
        1.0 - 2.0 * (yy + zz),
        2.0 * (xy - wz),
        2.0 * (xz + wy),
        2.0 * (xy + wz),
        1.0 - 2.0 * (xx + zz),
        2.0 * (yz - wx),
        2.0 * (xz - wy),
        2.0 * (yz + wx),
        1.0 - 2.0 * (xx + yy),
    )


@kernel
def mat_to_quat(R):
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix.

    Shepperd's method: the largest of the four candidate pivots is used, so
    the result is accurate for every rotation (no division by a small number).
    """
    tr = R[0] + R[4] + R[8]
    if tr >= R[0] and tr >= R[4] and tr >= R[8]:
        s = math.sqrt(1.0 + tr) * 2.0
        r = 1.0 / s
        w = 0.25 * s
        x = (R[7] - R[5]) * r
        y = (R[2] - R[6]) * r
        z = (R[3] - R[1]) * r
    elif R[0] >= R[4] and R[0] >= R[8]:
        s = math.sqrt(1.0 + R[0] - R[4] - R[8]) * 2.0
        r = 1.0 / s
        w = (R[7] - R[5]) * r
        x = 0.25 * s
        y = (R[1] + R[3]) * r
        z = (R[2] + R[6]) * r
    elif R[4] >= R[8]:
        s = math.sqrt(1.0 + R[4] - R[0] - R[8]) * 2.0
        r = 1.0 / s
        w = (R[2] - R[6]) * r
        x = (R[1] + R[3]) * r
        y = 0.25 * s
        z = (R[5] + R[7]) * r
    else:
        s = math.sqrt(1.0 + R[8] - R[0] - R[4]) * 2.0
        r = 1.0 / s
        w = (R[3] - R[1]) * r
        x = (R[2] + R[6]) * r
        y = (R[5] + R[7]) * r
        z = 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    # unit to rounding for a rotation matrix: a Newton step, no sqrt/division
    return quat_renormalize((w, x, y, z))


@kernel
def quat_rotate(q, v):
    """Rotate the 3-vector ``v`` by the unit quaternion ``q`` (``R(q) @ v``)."""
    return mat_vec(quat_to_mat(q), v)


_R6, _R20, _R42, _R72 = 1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 72.0
_R12, _R30, _R56 = 1.0 / 12.0, 1.0 / 30.0, 1.0 / 56.0


@kernel
def quat_exp(phi):
    """Unit quaternion of the rotation vector ``phi`` [rad] (exponential map).

    ``quat_exp(phi) = (cos(|phi|/2), sin(|phi|/2) phi/|phi|)``. Below
    ``|phi| = 1e-2`` (every step of a satellite's rotation) the Taylor series
    of ``cos(h)`` and ``sin(h)/h`` to ``h^8`` is used, which is exact to
    rounding there (the next terms are below ``1e-24``) and avoids two libm
    calls per step.
    """
    a2 = phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]
    if a2 < 1e-8:
        # |phi| < 1e-4 (a satellite turning below 0.1 rad/s at 1 kHz, the usual
        # case): the h^4 terms are below 3e-19, so two terms are exact to rounding
        h2 = 0.25 * a2
        return (1.0 - 0.5 * h2, (0.5 - h2 * _R12) * phi[0], (0.5 - h2 * _R12) * phi[1],
                (0.5 - h2 * _R12) * phi[2])  # fmt: skip
    if a2 < 1e-4:
        h2 = 0.25 * a2  # (|phi|/2)^2
        # sin(h)/h and cos(h) as polynomials in h^2
        # (reciprocals of the factorial ratios as constants: no divisions)
        sh = 1.0 - h2 * _R6 * (1.0 - h2 * _R20 * (1.0 - h2 * _R42 * (1.0 - h2 * _R72)))
        c = 1.0 - h2 * 0.5 * (1.0 - h2 * _R12 * (1.0 - h2 * _R30 * (1.0 - h2 * _R56)))
        s = 0.5 * sh
    else:
        a = math.sqrt(a2)
        s = math.sin(0.5 * a) / a
        c = math.cos(0.5 * a)
    return (c, s * phi[0], s * phi[1], s * phi[2])


@kernel
def quat_integrate(q, omega_B, dt):
    """Attitude after ``dt`` seconds at constant body rate ``omega_B`` [rad/s].

    ``q(t+dt) = q(t) ⊗ exp(omega_B dt)`` (body-frame rate, right product),
    re-normalised so the quaternion stays unit to rounding.
    """
    dq = quat_exp((omega_B[0] * dt, omega_B[1] * dt, omega_B[2] * dt))
    return quat_normalize(quat_mul(q, dq))


# ------------------------------------------------------------------ transforms
@kernel
def tf_mul(R_ab, p_ab, R_bc, p_bc):
    """Compose ``T_a_c = T_a_b T_b_c``; returns ``(R_a_c, p_a_c)``."""
    return mat_mul(R_ab, R_bc), add(mat_vec(R_ab, p_bc), p_ab)


@kernel
def tf_inv(R_ab, p_ab):
    """Inverse ``T_b_a`` of ``T_a_b``; returns ``(R_b_a, p_b_a)``."""
    R_ba = mat_T(R_ab)
    p = mat_vec(R_ba, p_ab)
    return R_ba, (-p[0], -p[1], -p[2])


@kernel
def tf_apply(R_ab, p_ab, x_b):
    """Point ``x`` given in ``b`` expressed in ``a``: ``R_a_b x_b + p_a_b``."""
    return add(mat_vec(R_ab, x_b), p_ab)


@kernel
def shift_wrench(F, M, r):
    """Moment of a wrench about a new point (Eq. 6's lever-arm term).

    A wrench ``(F, M)`` taken about point A is the same wrench ``(F, M + r x F)``
    about point B, where ``r`` is the vector from B to A. Returns the new moment.
    """
    return add(M, cross(r, F))


@kernel
def mat_from_array(A):
    """Row-major 9-tuple from a (3, 3) array (reads only; no allocation)."""
    return (A[0, 0], A[0, 1], A[0, 2], A[1, 0], A[1, 1], A[1, 2], A[2, 0], A[2, 1], A[2, 2])


@kernel
def tf_from_array(T):
    """``(R, p)`` tuples from a (4, 4) homogeneous transform array."""
    return (
        (T[0, 0], T[0, 1], T[0, 2], T[1, 0], T[1, 1], T[1, 2], T[2, 0], T[2, 1], T[2, 2]),
        (T[0, 3], T[1, 3], T[2, 3]),
    )


# ----------------------------------------------------- set-up helpers (numpy)
def mat_to_array(R) -> np.ndarray:
    """(3, 3) array of a row-major 9-tuple. Not real-time safe (allocates)."""
    return np.array(R, dtype=np.float64).reshape(3, 3)


def tf_to_array(R, p) -> np.ndarray:
    """(4, 4) homogeneous array of ``(R, p)``. Not real-time safe (allocates)."""
    T = np.eye(4)
    T[:3, :3] = mat_to_array(R)
    T[:3, 3] = p
    return T


def rpy_to_mat(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """(3, 3) rotation ``Rz(yaw) Ry(pitch) Rx(roll)`` [rad] (fixed-axis x-y-z).

    Used for configuration input; not real-time safe.
    """
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def skew(r) -> np.ndarray:
    """(3, 3) cross-product matrix ``[r]``: ``skew(r) @ b == r x b``.

    Used at set-up (mobility and inertia terms); not real-time safe.
    """
    x, y, z = (float(c) for c in r)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


@kernel
def rot_angle_between(R_a, R_b):
    """Angle [rad] of the rotation ``R_a^T R_b`` (geodesic distance), in [0, pi].

    Computed from the quaternion (atan2 of vector and scalar part), which is
    accurate near 0 where ``acos((tr - 1)/2)`` loses half the digits.
    """
    q = mat_to_quat(mat_T_mul(R_a, R_b))
    v = math.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return 2.0 * math.atan2(v, abs(q[0]))
