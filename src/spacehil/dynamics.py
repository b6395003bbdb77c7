"""Free-floating rigid bodies and the two-satellite system (Eq. 3-6).

State of one body (a float64 row of length 13, ``BODY_STATE_SIZE``):

======  ==========  =================================================
index   name        meaning
======  ==========  =================================================
0:3     ``r_N``     CoM position in the inertial frame N [m]
3:6     ``v_N``     CoM velocity in N [m/s]
6:10    ``q_N_B``   attitude, unit quaternion scalar-first (w, x, y, z),
                    rotating body coordinates into N
10:13   ``omega_B`` angular velocity of the body w.r.t. N, in body axes [rad/s]
======  ==========  =================================================

The two-satellite system is a (2, 13) array ``bodies``: row ``TARGET`` (0) and
row ``SERVICER`` (1). Parameters are arrays ``mass`` (2,), ``inertia`` (2, 3, 3)
and ``inertia_inv`` (2, 3, 3), inertia about the CoM in body axes.

Equations
---------
Eq. 3 (translation):  ``m dv/dt = F_C``
Eq. 4 (rotation, Euler): ``I domega/dt = tau_C - omega x (I omega)`` (body axes)
Eq. 5-6 (wrench moved to the CoM): ``F_C = R F_s``,
``tau_C = r x (R F_s) + R M_s`` with ``r`` the vector from the CoM to the
sensor origin (the paper words it the other way round; this is the sign that
makes the moment about the CoM right).

Contact wrench convention: ``(F_s, M_s)`` is the wrench the servicing
side exerts ON the target side, expressed in the sensor frame and taken about
the sensor origin. The target receives it; the servicer receives the opposite
wrench. Both are applied as the same wrench about the same point, so the
system's linear and angular momentum are conserved by construction.

Integrators (one step of ``dt`` with the sampled wrench held constant over
the step, in the sensor frame, as a sampled controller applies it):

* ``SYMPLECTIC_EULER`` (0): ``v' = v + F/m dt``, ``r' = r + v' dt``; the
  rotation in momentum form, ``Pi = I omega + tau_B dt``,
  ``phi = I^-1 Pi dt``, ``q' = q ⊗ exp(phi)``, ``Pi' = exp(phi)^T Pi``,
  ``omega' = I^-1 Pi'`` (a first-order Lie-group step; for spherical inertia it
  is the plain ``omega' = omega + I^-1 tau dt``, ``q' = q ⊗ exp(omega' dt)``).
  Because ``r' x v' - r x v = r x F/m dt`` and ``R' Pi' = R Pi + tau_N dt``,
  the system's linear *and* angular momentum are conserved exactly (to
  rounding) for any inertia.
* ``RK4`` (1): classical Runge-Kutta on the 13 states, quaternion
  re-normalised after the step; fourth-order accurate. The held wrench is
  applied at the stage's own sensor origin, so the momentum rate is zero at
  every stage; linear momentum is then exact and angular momentum (a
  nonlinear invariant) is kept to the method's truncation error, in practice
  to rounding.

All kernels are real-time safe (no allocation), called every tick.
"""

from __future__ import annotations

import numpy as np

from ._jit import kernel
from .math3d import (
    add,
    cross,
    dot,
    mat_mul,
    mat_T,
    mat_T_vec,
    mat_vec,
    quat_exp,
    quat_mul,
    quat_renormalize,
    quat_to_mat,
    scale,
    sub,
)

__all__ = [
    "relative_kinetic_energy",
    "BODY_STATE_SIZE",
    "TARGET",
    "SERVICER",
    "SYMPLECTIC_EULER",
    "RK4",
    "body_derivative",
    "body_row",
    "step_body",
    "wrench_about_com",
    "sensor_pose",
    "tool_pose",
    "tool_relative_state",
    "step_two_bodies",
    "step_two_bodies_frames",
    "tool_relative_state_frames",
    "linear_momentum",
    "angular_momentum",
    "kinetic_energy",
    "check_inertia",
    "inertia_from_diagonal",
]

BODY_STATE_SIZE = 13
#: body indices (numpy ints: numba would type plain ints as literals and
#: compile every callee once per body)
TARGET = np.int64(0)
SERVICER = np.int64(1)
SYMPLECTIC_EULER = 0
RK4 = 1


# ------------------------------------------------------------------ one body
@kernel
def _mat3_vec(A, i, v):
    """``A[i] @ v`` for a (n, 3, 3) array without allocation."""
    return (
        A[i, 0, 0] * v[0] + A[i, 0, 1] * v[1] + A[i, 0, 2] * v[2],
        A[i, 1, 0] * v[0] + A[i, 1, 1] * v[1] + A[i, 1, 2] * v[2],
        A[i, 2, 0] * v[0] + A[i, 2, 1] * v[1] + A[i, 2, 2] * v[2],
    )


@kernel
def _omega_dot(omega_B, tau_B, inertia, inertia_inv, i):
    """Euler's rotational equation (Eq. 4): ``I^-1 (tau - omega x I omega)``."""
    h = _mat3_vec(inertia, i, omega_B)
    rhs = sub(tau_B, cross(omega_B, h))
    return _mat3_vec(inertia_inv, i, rhs)


@kernel
def body_derivative(x, F_N, tau_N, mass, inertia, inertia_inv, i):
    """Time derivative of one body's 13-state under a wrench about its CoM.

    Parameters
    ----------
    x : tuple of 13 floats
        ``(r_N, v_N, q_N_B, omega_B)`` flattened.
    F_N, tau_N : 3-tuples
        Force [N] and moment about the CoM [N m], inertial axes.
    mass, inertia, inertia_inv : arrays
        System parameters.
    i : int
        The body (``TARGET`` or ``SERVICER``).

    Returns
    -------
    tuple of 13 floats
        ``(v_N, F/m, 0.5 q ⊗ (0, omega_B), omega_dot_B)`` (Eq. 3-4).
    """
    q = (x[6], x[7], x[8], x[9])
    w = (x[10], x[11], x[12])
    inv_m = 1.0 / mass[i]
    R = quat_to_mat(q)
    tau_B = mat_T_vec(R, tau_N)
    qd = quat_mul(q, (0.0, w[0], w[1], w[2]))
    wd = _omega_dot(w, tau_B, inertia, inertia_inv, i)
    return (
        x[3], x[4], x[5],
        F_N[0] * inv_m, F_N[1] * inv_m, F_N[2] * inv_m,
        0.5 * qd[0], 0.5 * qd[1], 0.5 * qd[2], 0.5 * qd[3],
        wd[0], wd[1], wd[2],
    )  # fmt: skip


@kernel
def body_row(bodies, i):
    """Body ``i``'s 13-state as a tuple (no allocation)."""
    return (
        bodies[i, 0], bodies[i, 1], bodies[i, 2], bodies[i, 3], bodies[i, 4], bodies[i, 5],
        bodies[i, 6], bodies[i, 7], bodies[i, 8], bodies[i, 9], bodies[i, 10], bodies[i, 11],
        bodies[i, 12],
    )  # fmt: skip


@kernel
def _axpy13(x, h, k):
    """``x + h k`` for 13-tuples (one body's state)."""
    return (
        x[0] + h * k[0], x[1] + h * k[1], x[2] + h * k[2], x[3] + h * k[3],
        x[4] + h * k[4], x[5] + h * k[5], x[6] + h * k[6], x[7] + h * k[7],
        x[8] + h * k[8], x[9] + h * k[9], x[10] + h * k[10], x[11] + h * k[11],
        x[12] + h * k[12],
    )  # fmt: skip


@kernel
def _rk4_combine(x, h, k1, k2, k3, k4):
    """``x + h/6 (k1 + 2 k2 + 2 k3 + k4)`` for 13-tuples."""
    c = h / 6.0
    return (
        x[0] + c * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]),
        x[1] + c * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]),
        x[2] + c * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2]),
        x[3] + c * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3]),
        x[4] + c * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4]),
        x[5] + c * (k1[5] + 2.0 * k2[5] + 2.0 * k3[5] + k4[5]),
        x[6] + c * (k1[6] + 2.0 * k2[6] + 2.0 * k3[6] + k4[6]),
        x[7] + c * (k1[7] + 2.0 * k2[7] + 2.0 * k3[7] + k4[7]),
        x[8] + c * (k1[8] + 2.0 * k2[8] + 2.0 * k3[8] + k4[8]),
        x[9] + c * (k1[9] + 2.0 * k2[9] + 2.0 * k3[9] + k4[9]),
        x[10] + c * (k1[10] + 2.0 * k2[10] + 2.0 * k3[10] + k4[10]),
        x[11] + c * (k1[11] + 2.0 * k2[11] + 2.0 * k3[11] + k4[11]),
        x[12] + c * (k1[12] + 2.0 * k2[12] + 2.0 * k3[12] + k4[12]),
    )


@kernel
def _store_body(bodies, i, x):
    """Write a 13-tuple state to body ``i``, its quaternion renormalised."""
    q = quat_renormalize((x[6], x[7], x[8], x[9]))
    for j in range(6):
        bodies[i, j] = x[j]
    bodies[i, 6], bodies[i, 7], bodies[i, 8], bodies[i, 9] = q[0], q[1], q[2], q[3]
    bodies[i, 10], bodies[i, 11], bodies[i, 12] = x[10], x[11], x[12]


@kernel
def _rk4_body(bodies, i, F_N, tau_N, mass, inertia, inertia_inv, dt):
    """Classical RK4 of one body under a constant wrench (13-tuples, no scratch)."""
    x0 = body_row(bodies, i)
    a = (F_N, tau_N, mass, inertia, inertia_inv, i)
    k1 = body_derivative(x0, *a)
    k2 = body_derivative(_axpy13(x0, 0.5 * dt, k1), *a)
    k3 = body_derivative(_axpy13(x0, 0.5 * dt, k2), *a)
    k4 = body_derivative(_axpy13(x0, dt, k3), *a)
    _store_body(bodies, i, _rk4_combine(x0, dt, k1, k2, k3, k4))


@kernel
def step_body(bodies, i, F_N, tau_N, mass, inertia, inertia_inv, dt, integrator):
    """Advance body ``i`` of ``bodies`` (in place) by ``dt`` [s].

    The wrench (``F_N`` [N], ``tau_N`` [N m] about the CoM, inertial axes) is
    held constant over the step. ``integrator`` is ``SYMPLECTIC_EULER`` or
    ``RK4`` (see module docstring). Real-time safe.
    """
    if integrator != SYMPLECTIC_EULER:
        _rk4_body(bodies, i, F_N, tau_N, mass, inertia, inertia_inv, dt)
        return
    R_N_B = quat_to_mat((bodies[i, 6], bodies[i, 7], bodies[i, 8], bodies[i, 9]))
    _step_body_R(bodies, i, F_N, tau_N, R_N_B, mass, inertia, inertia_inv, dt)


@kernel
def _step_body_R(bodies, i, F_N, tau_N, R_N_B, mass, inertia, inertia_inv, dt):
    """The symplectic Euler step of :func:`step_body`, with the body's attitude
    matrix ``R_N_B`` (of its current quaternion) given."""
    inv_m = 1.0 / mass[i]
    for j in range(3):
        bodies[i, 3 + j] += F_N[j] * inv_m * dt
        bodies[i, j] += bodies[i, 3 + j] * dt
    # rotation in momentum form: body momentum Pi = I w receives the torque
    # impulse, the attitude turns by phi = I^-1 Pi dt, and Pi is carried
    # along: Pi' = exp(phi)^T Pi, so R' Pi' = R Pi + tau_N dt exactly.
    q = (bodies[i, 6], bodies[i, 7], bodies[i, 8], bodies[i, 9])
    w = (bodies[i, 10], bodies[i, 11], bodies[i, 12])
    tau_B = mat_T_vec(R_N_B, tau_N)
    h = _mat3_vec(inertia, i, w)
    h = (h[0] + tau_B[0] * dt, h[1] + tau_B[1] * dt, h[2] + tau_B[2] * dt)
    w_mid = _mat3_vec(inertia_inv, i, h)
    dq = quat_exp((w_mid[0] * dt, w_mid[1] * dt, w_mid[2] * dt))
    q = quat_renormalize(quat_mul(q, dq))
    h = mat_T_vec(quat_to_mat(dq), h)
    w = _mat3_vec(inertia_inv, i, h)
    bodies[i, 6], bodies[i, 7], bodies[i, 8], bodies[i, 9] = q[0], q[1], q[2], q[3]
    bodies[i, 10], bodies[i, 11], bodies[i, 12] = w[0], w[1], w[2]


# --------------------------------------------------------------- geometry
@kernel
def wrench_about_com(F_S, M_S, R_N_S, p_N_S, r_N_com):
    """Move a sensor-frame wrench to a CoM in inertial axes (Eq. 5-6).

    Parameters
    ----------
    F_S, M_S : 3-tuples
        Force [N] and moment about the sensor origin [N m], sensor axes.
    R_N_S, p_N_S : tuples
        Sensor frame pose in N.
    r_N_com : 3-tuple
        CoM position in N [m].

    Returns
    -------
    (F_N, tau_N) : force and moment about the CoM, inertial axes.
    """
    F_N = mat_vec(R_N_S, F_S)
    M_N = mat_vec(R_N_S, M_S)
    r = sub(p_N_S, r_N_com)  # CoM -> sensor origin
    return F_N, add(M_N, cross(r, F_N))


@kernel
def _frame_on(R_N_B, r_N, R_B_X, p_B_X):
    """Pose ``T_N_X = T_N_B T_B_X`` of a frame fixed on a body (``R_N_B``, CoM ``r_N``)."""
    return mat_mul(R_N_B, R_B_X), add(mat_vec(R_N_B, p_B_X), r_N)


@kernel
def sensor_pose(bodies, R_tc_S, p_tc_S):
    """Pose ``T_N_S`` of the sensor frame fixed on the target: ``T_N_tc T_tc_S``."""
    t = TARGET
    R_N_tc = quat_to_mat((bodies[t, 6], bodies[t, 7], bodies[t, 8], bodies[t, 9]))
    return _frame_on(R_N_tc, (bodies[t, 0], bodies[t, 1], bodies[t, 2]), R_tc_S, p_tc_S)


@kernel
def tool_pose(bodies, R_sc_tool, p_sc_tool):
    """Pose ``T_N_tool`` of the servicer's docking tool (rod tip): ``T_N_sc T_sc_tool``."""
    s = SERVICER
    R_N_sc = quat_to_mat((bodies[s, 6], bodies[s, 7], bodies[s, 8], bodies[s, 9]))
    return _frame_on(R_N_sc, (bodies[s, 0], bodies[s, 1], bodies[s, 2]), R_sc_tool, p_sc_tool)


@kernel
def tool_relative_state(bodies, R_tc_S, p_tc_S, R_sc_tool, p_sc_tool):
    """Relative pose and twist of the servicer's tool w.r.t. the target's sensor frame.

    Returns
    -------
    R_S_tool, p_S_tool : tool pose in the sensor frame (the pose the robot renders).
    v_S : velocity of the tool point relative to the coincident target point,
        sensor axes [m/s]: ``R_N_S^T (v_tip - v_t - omega_t x (p_tip - r_t))``,
        which equals ``d/dt p_S_tool``. This is the port velocity ``v_des``.
    omega_S : relative angular velocity ``R_N_S^T (omega_s - omega_t)`` [rad/s].
    """
    R_S_tool, p_S_tool, v_S, omega_S, _, _, _, _ = tool_relative_state_frames(
        bodies, R_tc_S, p_tc_S, R_sc_tool, p_sc_tool
    )
    return R_S_tool, p_S_tool, v_S, omega_S


@kernel
def tool_relative_state_frames(bodies, R_tc_S, p_tc_S, R_sc_tool, p_sc_tool):
    """:func:`tool_relative_state`, and the frames it computed on the way.

    The frames are ``R_N_tc``, ``R_N_sc`` (both satellites' attitudes),
    ``R_N_S``, ``p_N_S`` (the sensor frame), which the next dynamics step
    reuses while the satellites have not moved (:func:`step_two_bodies_frames`).
    """
    bt = body_row(bodies, TARGET)
    bs = body_row(bodies, SERVICER)
    R_N_tc = quat_to_mat((bt[6], bt[7], bt[8], bt[9]))
    R_N_sc = quat_to_mat((bs[6], bs[7], bs[8], bs[9]))
    # sensor_pose and tool_pose, from these two matrices
    R_N_S, p_N_S = _frame_on(R_N_tc, (bt[0], bt[1], bt[2]), R_tc_S, p_tc_S)
    R_N_tool, p_N_tool = _frame_on(R_N_sc, (bs[0], bs[1], bs[2]), R_sc_tool, p_sc_tool)
    w_t = mat_vec(R_N_tc, (bt[10], bt[11], bt[12]))
    w_s = mat_vec(R_N_sc, (bs[10], bs[11], bs[12]))
    r_t = (bt[0], bt[1], bt[2])
    r_s = (bs[0], bs[1], bs[2])
    v_tip = add((bs[3], bs[4], bs[5]), cross(w_s, sub(p_N_tool, r_s)))
    v_tgt = add((bt[3], bt[4], bt[5]), cross(w_t, sub(p_N_tool, r_t)))
    v_S = mat_T_vec(R_N_S, sub(v_tip, v_tgt))
    omega_S = mat_T_vec(R_N_S, sub(w_s, w_t))
    R_S_tool = mat_mul(mat_T(R_N_S), R_N_tool)
    p_S_tool = mat_T_vec(R_N_S, sub(p_N_tool, p_N_S))
    return R_S_tool, p_S_tool, v_S, omega_S, R_N_tc, R_N_sc, R_N_S, p_N_S


@kernel
def _pair_derivative(xt, xs, F_S, M_S, R_tc_S, p_tc_S, mass, inertia, inertia_inv):
    """Derivatives of both bodies' 13-states (target ``xt``, servicer ``xs``) with the
    wrench applied at the *current* sensor origin of the stage state (so that
    dL/dt = 0 at every stage)."""
    R_N_tc = quat_to_mat((xt[6], xt[7], xt[8], xt[9]))
    R_N_S = mat_mul(R_N_tc, R_tc_S)
    p_N_S = add(mat_vec(R_N_tc, p_tc_S), (xt[0], xt[1], xt[2]))
    F_t, tau_t = wrench_about_com(F_S, M_S, R_N_S, p_N_S, (xt[0], xt[1], xt[2]))
    F_s, tau_s = wrench_about_com(
        scale(-1.0, F_S), scale(-1.0, M_S), R_N_S, p_N_S, (xs[0], xs[1], xs[2])
    )
    kt = body_derivative(xt, F_t, tau_t, mass, inertia, inertia_inv, TARGET)
    ks = body_derivative(xs, F_s, tau_s, mass, inertia, inertia_inv, SERVICER)
    return kt, ks


@kernel
def step_two_bodies(bodies, F_S, M_S, R_tc_S, p_tc_S, mass, inertia, inertia_inv, dt, integrator):
    """One integration step of both satellites under the contact wrench (Eq. 3-6).

    ``(F_S, M_S)`` acts on the target (about the sensor origin, sensor axes)
    and is held constant in the sensor frame over the step (zero-order hold of
    the sampled measurement); the servicer receives ``(-F_S, -M_S)`` about the
    same point. Symplectic Euler takes the sensor pose at the start of the
    step; RK4 re-evaluates it at every stage, so both bodies always receive the
    wrench at the same point and the system's momentum has zero rate at every
    stage. In place; real-time safe (the RK4 stages are tuples, no scratch).
    """
    if integrator == SYMPLECTIC_EULER:
        R_N_S, p_N_S = sensor_pose(bodies, R_tc_S, p_tc_S)
        r_t = (bodies[TARGET, 0], bodies[TARGET, 1], bodies[TARGET, 2])
        r_s = (bodies[SERVICER, 0], bodies[SERVICER, 1], bodies[SERVICER, 2])
        F_t, tau_t = wrench_about_com(F_S, M_S, R_N_S, p_N_S, r_t)
        F_s, tau_s = wrench_about_com(scale(-1.0, F_S), scale(-1.0, M_S), R_N_S, p_N_S, r_s)
        step_body(bodies, TARGET, F_t, tau_t, mass, inertia, inertia_inv, dt, integrator)
        step_body(bodies, SERVICER, F_s, tau_s, mass, inertia, inertia_inv, dt, integrator)
        return
    _rk4_pair(bodies, F_S, M_S, R_tc_S, p_tc_S, mass, inertia, inertia_inv, dt)


@kernel
def step_two_bodies_frames(bodies, F_S, M_S, R_N_tc, R_N_sc, R_N_S, p_N_S, mass, inertia,
                           inertia_inv, dt):  # fmt: skip
    """The symplectic Euler step of :func:`step_two_bodies`, with the current frames given.

    The frames of the current state come from :func:`tool_relative_state_frames`
    of these very bodies, so they are not computed twice. Real-time safe.
    """
    r_t = (bodies[TARGET, 0], bodies[TARGET, 1], bodies[TARGET, 2])
    r_s = (bodies[SERVICER, 0], bodies[SERVICER, 1], bodies[SERVICER, 2])
    F_t, tau_t = wrench_about_com(F_S, M_S, R_N_S, p_N_S, r_t)
    F_s, tau_s = wrench_about_com(scale(-1.0, F_S), scale(-1.0, M_S), R_N_S, p_N_S, r_s)
    _step_body_R(bodies, TARGET, F_t, tau_t, R_N_tc, mass, inertia, inertia_inv, dt)
    _step_body_R(bodies, SERVICER, F_s, tau_s, R_N_sc, mass, inertia, inertia_inv, dt)


@kernel
def _rk4_pair(bodies, F_S, M_S, R_tc_S, p_tc_S, mass, inertia, inertia_inv, dt):
    """Classical RK4 of both satellites (see :func:`step_two_bodies`), on 13-tuples."""
    a = (F_S, M_S, R_tc_S, p_tc_S, mass, inertia, inertia_inv)
    t0 = body_row(bodies, TARGET)
    s0 = body_row(bodies, SERVICER)
    h = 0.5 * dt
    kt1, ks1 = _pair_derivative(t0, s0, *a)
    kt2, ks2 = _pair_derivative(_axpy13(t0, h, kt1), _axpy13(s0, h, ks1), *a)
    kt3, ks3 = _pair_derivative(_axpy13(t0, h, kt2), _axpy13(s0, h, ks2), *a)
    kt4, ks4 = _pair_derivative(_axpy13(t0, dt, kt3), _axpy13(s0, dt, ks3), *a)
    _store_body(bodies, TARGET, _rk4_combine(t0, dt, kt1, kt2, kt3, kt4))
    _store_body(bodies, SERVICER, _rk4_combine(s0, dt, ks1, ks2, ks3, ks4))


# ------------------------------------------------------ conserved quantities
@kernel
def linear_momentum(bodies, mass):
    """Total linear momentum ``sum m v`` [kg m/s], inertial axes."""
    px = py = pz = 0.0
    for i in range(bodies.shape[0]):
        px += mass[i] * bodies[i, 3]
        py += mass[i] * bodies[i, 4]
        pz += mass[i] * bodies[i, 5]
    return (px, py, pz)


@kernel
def angular_momentum(bodies, mass, inertia):
    """Total angular momentum about the inertial origin [kg m^2/s].

    ``sum r x m v + R (I omega_B)``.
    """
    L = (0.0, 0.0, 0.0)
    for i in range(bodies.shape[0]):
        b = body_row(bodies, i)
        r = (b[0], b[1], b[2])
        p = (mass[i] * b[3], mass[i] * b[4], mass[i] * b[5])
        h_B = _mat3_vec(inertia, i, (b[10], b[11], b[12]))
        h_N = mat_vec(quat_to_mat((b[6], b[7], b[8], b[9])), h_B)
        L = add(L, add(cross(r, p), h_N))
    return L


@kernel
def kinetic_energy(bodies, mass, inertia):
    """Total kinetic energy ``sum 1/2 m v.v + 1/2 omega.I omega`` [J]."""
    E = 0.0
    for i in range(bodies.shape[0]):
        v = (bodies[i, 3], bodies[i, 4], bodies[i, 5])
        w = (bodies[i, 10], bodies[i, 11], bodies[i, 12])
        E += 0.5 * mass[i] * dot(v, v) + 0.5 * dot(w, _mat3_vec(inertia, i, w))
    return E


# ------------------------------------------------------------- set-up checks
def check_inertia(I, name: str = "inertia") -> np.ndarray:
    """Validate a 3x3 inertia about the CoM: finite, symmetric, positive definite.

    Also checks the triangle inequality of the principal moments
    (``I1 + I2 >= I3``), which every physical rigid body satisfies.
    Raises ``ValueError`` naming ``name``; returns the inertia as a float64 array.
    Not real-time safe.
    """
    A = np.asarray(I, dtype=np.float64)
    if A.shape != (3, 3):
        raise ValueError(f"{name} must be a 3x3 matrix, got shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError(f"{name} must be finite, got {A.tolist()}")
    scale_ = max(float(np.max(np.abs(A))), 1e-300)
    if np.max(np.abs(A - A.T)) > 1e-9 * scale_:
        raise ValueError(f"{name} must be symmetric, got {A.tolist()}")
    S = 0.5 * A + 0.5 * A.T  # not 0.5 (A + A^T): that overflows near the float64 limit
    eig = np.linalg.eigvalsh(S)
    if eig[0] <= 0.0:
        raise ValueError(f"{name} must be positive definite, got eigenvalues {eig.tolist()} kg m^2")
    if eig[0] + eig[1] < eig[2] * (1.0 - 1e-9):
        raise ValueError(
            f"{name} violates the triangle inequality of principal moments "
            f"(I1 + I2 >= I3), got {eig.tolist()} kg m^2"
        )
    return S


def inertia_from_diagonal(d) -> np.ndarray:
    """Diagonal inertia matrix from principal moments [kg m^2]."""
    return np.diag(np.asarray(d, dtype=np.float64))


@kernel
def relative_kinetic_energy(bodies, mass, inertia):
    """Kinetic energy of both satellites in the system's CoM frame [J].

    Total kinetic energy minus that of the CoM motion (constant in free space),
    so that it is the energy the contact can exchange.

    Parameters
    ----------
    bodies : (2, 13) array
    mass : (2,) array
    inertia : (2, 3, 3) array

    Returns
    -------
    float
    """
    M = mass[0] + mass[1]
    r = 1.0 / M
    vx = (mass[0] * bodies[0, 3] + mass[1] * bodies[1, 3]) * r
    vy = (mass[0] * bodies[0, 4] + mass[1] * bodies[1, 4]) * r
    vz = (mass[0] * bodies[0, 5] + mass[1] * bodies[1, 5]) * r
    return kinetic_energy(bodies, mass, inertia) - 0.5 * M * (vx * vx + vy * vy + vz * vz)
