"""Facility model: how the real robot and rail follow their commands.

Robot and rail response (SPEC §4; the paper gives none): a transport delay of
``d`` ticks (ring buffer of commands), then per axis a first-order servo lag
with time constant ``tau``, limited in speed and acceleration::

    u[k]     = c[k - 1 - d]                  (command computed at tick k-1-d)
    q*       = q[k-1] + a (u[k] - q[k-1]),   a = 1 - exp(-T / tau)
    qd[k]    = clip((q* - q[k-1]) / T, qd[k-1] -+ qdd_max T, -+ qd_max)
    q[k]     = q[k-1] + qd[k] T

Axes 0..5 are the arm joints [rad], axis 6 the rail [m]. The command
computed at tick ``k`` is the pose for time ``(k+1) T``, so with ``d = 0`` and
``tau = 0`` the robot is exactly where the dynamics model says, with no delay
at all.

The robot's tool state (pose and twist of the collision-rod tip in the sensor
frame) follows from forward kinematics (Eq. 1-2) and the contact-point
kinematics of Eq. 16-17. All functions are real-time safe.
"""

from __future__ import annotations

from ._jit import kernel
from .math3d import mat_mul, mat_T_vec, sub
from .robot.kinematics import fk_point_twist_cs, joint_cos_sin

__all__ = ["servo_response", "robot_tool_state", "robot_tool_state_cs", "N_AXES", "RAIL_AXIS"]

N_AXES = 7
RAIL_AXIS = 6


@kernel
def servo_response(q, qd, u, alpha, qd_max, qdd_max, dt):
    """Advance every axis one tick toward its delayed command ``u`` (in place).

    Returns the number of axes whose speed or acceleration limit was active
    this tick (counted by the loop; a limit is the robot's physics, not a
    clamp of the command).
    """
    n_sat = 0
    inv_dt = 1.0 / dt
    for j in range(q.shape[0]):
        target = q[j] + alpha[j] * (u[j] - q[j])
        v = (target - q[j]) * inv_dt
        lo = qd[j] - qdd_max[j] * dt
        hi = qd[j] + qdd_max[j] * dt
        if -qd_max[j] > lo:
            lo = -qd_max[j]
        if qd_max[j] < hi:
            hi = qd_max[j]
        if v < lo:
            v = lo
            n_sat += 1
        elif v > hi:
            v = hi
            n_sat += 1
        q[j] += v * dt
        qd[j] = v
    return n_sat


@kernel
def robot_tool_state(dh, q, qd, p_lab_mount, R_ee_tool, p_ee_tool, R_lab_S, p_lab_S):
    """Tool (rod tip) pose and twist from the robot's joint state, sensor frame.

    Eq. 16: ``p_Op = p_IE + R_IE r_Op``; Eq. 17: ``v_Op = v_IE + omega x (R_IE r_Op)``
    (here from the geometric Jacobian, including the rail speed along lab x).
    The robot base is lab-aligned at ``p_lab_mount + (s, 0, 0)``.

    Returns ``R_S_tool, p_S_tool, v_S, omega_S``.
    """
    ct, st = joint_cos_sin(dh, q)
    return robot_tool_state_cs(
        dh, ct, st, q, qd, p_lab_mount, R_ee_tool, p_ee_tool, R_lab_S, p_lab_S
    )


@kernel
def robot_tool_state_cs(
    dh, ct, st, q, qd, p_lab_mount, R_ee_tool, p_ee_tool, R_lab_S, p_lab_S
):  # fmt: skip
    """:func:`robot_tool_state` with the joint angles' cosines ``ct`` and sines ``st``
    (6-tuples, of ``q_i + theta_offset_i``) given. Real-time safe."""
    R_b_ee, p_b_ee, p_b_tool, v_b, w_b = fk_point_twist_cs(dh, ct, st, qd, p_ee_tool)
    v_lab = (v_b[0] + qd[6], v_b[1], v_b[2])
    p_lab_tool = (
        p_b_tool[0] + p_lab_mount[0] + q[6],
        p_b_tool[1] + p_lab_mount[1],
        p_b_tool[2] + p_lab_mount[2],
    )
    R_lab_tool = mat_mul(R_b_ee, R_ee_tool)
    R_S_lab = (
        R_lab_S[0], R_lab_S[3], R_lab_S[6],
        R_lab_S[1], R_lab_S[4], R_lab_S[7],
        R_lab_S[2], R_lab_S[5], R_lab_S[8],
    )  # fmt: skip
    return (
        mat_mul(R_S_lab, R_lab_tool),
        mat_T_vec(R_lab_S, sub(p_lab_tool, p_lab_S)),
        mat_T_vec(R_lab_S, v_lab),
        mat_T_vec(R_lab_S, w_b),
    )
