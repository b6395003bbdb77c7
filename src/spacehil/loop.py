"""The HIL tick, in the order it runs (SPEC §3, the paper's Fig. 3 and Fig. 9).

One tick ``k`` (time ``t = k T``; time is an integer tick, never accumulated):

1. **Facility** (simulation only): robot and rail axes respond to the delayed
   command (:func:`spacehil.facility.servo_response`); forward kinematics
   gives the actual tool (rod tip) pose and twist in the sensor frame
   (Eq. 1-2, 16-17); the contact model gives the true wrench (Eq. 23-24);
   the F/T sensor model returns the measured wrench.
2. **Measurement check**: a non-finite measurement is never passed on; the
   last finite one is held and the fault counted.
3. **Contact gate**: ``||F_mea||`` against ``force_on``/``force_off`` with
   hysteresis.
4. **Compensation** (the strategy slot, :mod:`spacehil.compensation.chain`):
   lead (Eq. 10), identification (Eq. 16-22), passivity observer and
   controller (Eq. 8-15), as the scenario's strategy switches them on;
   ``none`` passes the measured wrench straight to the dynamics.
5. **Port bookkeeping**: port velocity ``v_des`` (the model's tool velocity
   relative to the target at tick ``k``) and the port energy
   ``E(k) = sum F.v T`` (Eq. 7; ``P = F.v`` is the power into the environment).
6. **Free-floating dynamics** of both satellites, one step (Eq. 3-6).
7. **Command**: the new relative tool pose -> desired flange pose in the lab
   -> rail rule + closed-form IK (nearest branch to the previous command)
   -> joint command for time ``(k+1) T``, pushed into the delay buffer.

Every function here is numba-compiled and real-time safe: it works on the
preallocated arrays of :class:`~spacehil.model.Model` and
:class:`~spacehil.model.Data` and allocates nothing. ``tick`` and its two
halves are inlined by numba into the loops that call them (typed there, not
compiled on their own: the first run compiles about a third faster).
Faults stop the run with a status code (``STATUS_*``); the Python runner
turns that into a typed error that carries everything computed so far.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .compensation.chain import compensate
from .compensation.identification import ID_UPDATED
from .compensation.passivity import PO_AT_BOUND, PO_DAMPING, PO_DEFICIT, PO_E_OBS, PO_E_PC
from .contact import contact_wrench
from .dynamics import (
    SYMPLECTIC_EULER,
    kinetic_energy,
    step_two_bodies,
    step_two_bodies_frames,
    tool_relative_state,
    tool_relative_state_frames,
)
from .facility import robot_tool_state, robot_tool_state_cs, servo_response
from .math3d import (
    add,
    cross,
    dot,
    mat_mul,
    mat_to_quat,
    mat_vec,
    quat_exp,
    quat_mul,
    quat_normalize,
    sub,
)
from .model import (
    F_E_PORT,
    F_E_PORT_ACT,
    I_BRANCH,
    I_CMD_HEAD,
    I_FK_AGE,
    I_IK_AGE,
    I_IN_CONTACT,
    I_LIMITED_AXIS_TICKS,
    I_RAIL_FAULTS,
    I_RAIL_PLACED,
    I_REL_VALID,
    I_SENSOR_FAULTS,
    I_SENSOR_HEAD,
    I_STATUS,
    I_TICK,
)
from .robot.kinematics import (
    IK_JOINT_LIMIT,
    IK_UNREACHABLE,
    branch_of,
    ik_all,
    ik_branch_pairs,
    nearest_in_limits,
    select_solution,
    wrap_angle,
)
from .robot.rail import rail_command, rail_initial
from .sensor import sensor_measure
from .trig import atan2, sincos

__all__ = [
    "COLUMNS",
    "N_COLUMNS",
    "STATUS_OK",
    "STATUS_UNREACHABLE",
    "STATUS_JOINT_LIMIT",
    "STATUS_RAIL_TRAVEL",
    "STATUS_NONFINITE_STATE",
    "STATUS_SAFETY_FORCE",
    "STATUS_SAFETY_SPEED",
    "SAFETY_STOPS",
    "STATUS_MESSAGES",
    "tick",
    "facility_step",
    "controller_step",
    "controller_tick",
    "run_ticks",
    "TRACK_ROWS",
    "command_from_bodies",
    "command_from_pose",
    "preroll",
    "col",
]

#: Largest joint step [rad] the IK fast path accepts from the previous
#: command's branch in one tick (the arm moves at most ~2 mrad per tick at full
#: speed); a larger one means a singularity or a branch change, and all
#: branches are searched.
IK_FAST_PATH_MAX_STEP = 0.05

#: On the fast path each joint steps from the previous command by the small
#: angle between the previous and the new IK pair (:func:`_ik_fast`), a
#: division and a short series instead of an ``atan2``, for steps up to
#: ``IK_INCREMENT_MAX`` [rad]; every ``IK_EXACT_EVERY`` ticks, after a branch
#: search and for larger steps the angles are the exact ``atan2`` of the pairs.
#: In between, rounding drifts by about one ulp a tick (tested).
IK_EXACT_EVERY = 64
IK_INCREMENT_MAX = 0.01
_R3, _R5, _R7, _R9 = 1.0 / 3.0, 1.0 / 5.0, 1.0 / 7.0, 1.0 / 9.0

STATUS_OK = 0
STATUS_UNREACHABLE = 1
STATUS_JOINT_LIMIT = 2
STATUS_RAIL_TRAVEL = 3
STATUS_NONFINITE_STATE = 4
STATUS_SAFETY_FORCE = 5
STATUS_SAFETY_SPEED = 6
#: statuses that end a run gracefully (the test is stopped, not failed)
SAFETY_STOPS = (STATUS_SAFETY_FORCE, STATUS_SAFETY_SPEED)
STATUS_MESSAGES = {
    STATUS_OK: "ok",
    STATUS_UNREACHABLE: "desired flange pose unreachable (no IK solution)",
    STATUS_JOINT_LIMIT: "every IK solution of the desired flange pose violates a joint limit",
    STATUS_RAIL_TRAVEL: "the rail would have to leave its travel",
    STATUS_NONFINITE_STATE: "the dynamics state became non-finite",
    STATUS_SAFETY_FORCE: "safety stop: measured force above safety.max_force_N",
    STATUS_SAFETY_SPEED: "safety stop: rendered speed above safety.max_speed_mps",
}

#: Logged time-series columns, in order; units are part of each name.
COLUMNS: tuple[str, ...] = (
    "t_s",
    # desired = the dynamics model's tool pose/twist relative to the target, sensor frame
    "des_x_m", "des_y_m", "des_z_m",
    "des_qw", "des_qx", "des_qy", "des_qz",
    "des_vx_mps", "des_vy_mps", "des_vz_mps",
    "des_wx_radps", "des_wy_radps", "des_wz_radps",
    # actual = the robot's tool pose/twist, sensor frame
    "act_x_m", "act_y_m", "act_z_m",
    "act_qw", "act_qx", "act_qy", "act_qz",
    "act_vx_mps", "act_vy_mps", "act_vz_mps",
    "act_wx_radps", "act_wy_radps", "act_wz_radps",
    # wrenches, sensor frame, about the sensor origin
    "true_Fx_N", "true_Fy_N", "true_Fz_N", "true_Mx_Nm", "true_My_Nm", "true_Mz_Nm",
    "mea_Fx_N", "mea_Fy_N", "mea_Fz_N", "mea_Mx_Nm", "mea_My_Nm", "mea_Mz_Nm",
    "comp_Fx_N", "comp_Fy_N", "comp_Fz_N", "comp_Mx_Nm", "comp_My_Nm", "comp_Mz_Nm",
    "penetration_m",
    "in_contact",
    "E_port_J",
    "E_port_act_J",
    "kinetic_energy_J",
    "q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad", "rail_m",
    "q1_cmd_rad", "q2_cmd_rad", "q3_cmd_rad", "q4_cmd_rad", "q5_cmd_rad", "q6_cmd_rad",
    "rail_cmd_m",
    # compensation chain
    "lead_Fx_N", "lead_Fy_N", "lead_Fz_N", "lead_Mx_Nm", "lead_My_Nm", "lead_Mz_Nm",
    "k_hat_N_per_m", "c_hat_Ns_per_m", "c_used_Ns_per_m", "id_updated",
    "E_obs_J", "pc_deficit_J", "E_pc_J", "pc_damping_Ns_per_m", "pc_at_bound",
    "pc_Fx_N", "pc_Fy_N", "pc_Fz_N",
)  # fmt: skip
N_COLUMNS = len(COLUMNS)
_IDX = {name: i for i, name in enumerate(COLUMNS)}


def col(name: str) -> int:
    """Column index of a logged quantity (e.g. ``col("des_vx_mps")``)."""
    return _IDX[name]


# column indices as numpy ints: numba types a plain int global as a literal and
# compiles a callee once per value (np.int64 is typed int64)
C_T = np.int64(_IDX["t_s"])
C_DES = np.int64(_IDX["des_x_m"])
C_ACT = np.int64(_IDX["act_x_m"])
C_TRUE = np.int64(_IDX["true_Fx_N"])
C_MEA = np.int64(_IDX["mea_Fx_N"])
C_COMP = np.int64(_IDX["comp_Fx_N"])
C_PEN = np.int64(_IDX["penetration_m"])
C_CONTACT = np.int64(_IDX["in_contact"])
C_E = np.int64(_IDX["E_port_J"])
C_E_ACT = np.int64(_IDX["E_port_act_J"])
C_KE = np.int64(_IDX["kinetic_energy_J"])
C_Q = np.int64(_IDX["q1_rad"])
C_QCMD = np.int64(_IDX["q1_cmd_rad"])
C_LEAD = np.int64(_IDX["lead_Fx_N"])
C_KHAT = np.int64(_IDX["k_hat_N_per_m"])
C_CHAT = np.int64(_IDX["c_hat_Ns_per_m"])
C_CUSED = np.int64(_IDX["c_used_Ns_per_m"])
C_IDUPD = np.int64(_IDX["id_updated"])
C_EOBS = np.int64(_IDX["E_obs_J"])
C_DEF = np.int64(_IDX["pc_deficit_J"])
C_EPC = np.int64(_IDX["E_pc_J"])
C_PCD = np.int64(_IDX["pc_damping_Ns_per_m"])
C_PCB = np.int64(_IDX["pc_at_bound"])
C_PCF = np.int64(_IDX["pc_Fx_N"])


@kernel
def _write_pose_twist(log, i, c0, R, p, v, w):
    """Log a pose (position, quaternion) and twist at columns ``c0 .. c0 + 12``."""
    q = mat_to_quat(R)
    log[i, c0 + 0] = p[0]
    log[i, c0 + 1] = p[1]
    log[i, c0 + 2] = p[2]
    log[i, c0 + 3] = q[0]
    log[i, c0 + 4] = q[1]
    log[i, c0 + 5] = q[2]
    log[i, c0 + 6] = q[3]
    log[i, c0 + 7] = v[0]
    log[i, c0 + 8] = v[1]
    log[i, c0 + 9] = v[2]
    log[i, c0 + 10] = w[0]
    log[i, c0 + 11] = w[1]
    log[i, c0 + 12] = w[2]


@kernel
def relative_kinetic_energy(bodies, mass, inertia):
    """Kinetic energy of both satellites in the system's CoM frame [J].

    Total kinetic energy minus that of the CoM motion (constant in free space),
    so that it is the energy the contact can exchange.
    """
    M = mass[0] + mass[1]
    r = 1.0 / M
    vx = (mass[0] * bodies[0, 3] + mass[1] * bodies[1, 3]) * r
    vy = (mass[0] * bodies[0, 4] + mass[1] * bodies[1, 4]) * r
    vz = (mass[0] * bodies[0, 5] + mass[1] * bodies[1, 5]) * r
    return kinetic_energy(bodies, mass, inertia) - 0.5 * M * (vx * vx + vy * vy + vz * vz)


@kernel
def command_from_bodies(m, d, bodies):
    """Joint + rail command that renders ``bodies``' relative tool pose (step 7)."""
    R_S_tool, p_S_tool, v_S, w_S = tool_relative_state(
        bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
    )
    return command_from_pose(m, d, R_S_tool, p_S_tool)


@kernel
def _ik_fast(m, d, R_lab_ee, p_b_ee, b):
    """The IK fast path of :func:`command_from_pose`: branch ``b`` only.

    Writes the joint vector to ``d.q_sel`` and returns True if the branch has
    a solution within the joint limits, every joint within
    ``IK_FAST_PATH_MAX_STEP`` of the previous command ``d.q_cmd``; else False.
    With valid previous pairs ``(y0, x0)`` (``d.ik_yx``) and every joint's
    step within ``IK_INCREMENT_MAX``, each new angle is ``q_cmd + delta``,
    ``tan(delta) = (y x0 - x y0) / (x x0 + y y0)`` (the angle between the
    pairs), ``delta`` by the series of ``atan`` to ``t^9`` (exact to rounding
    there). Otherwise (every ``IK_EXACT_EVERY`` ticks, after a branch search,
    for a larger step) the exact ``atan2`` of each pair, wrapped and shifted
    into the limits nearest ``q_cmd``
    (:func:`~spacehil.robot.kinematics.nearest_in_limits`). Real-time safe.
    """
    ok, P = ik_branch_pairs(m.dh, R_lab_ee, p_b_ee, d.q_cmd, b)
    if ok == 0:
        return False
    exact = d.ints[I_IK_AGE] <= 0
    if not exact:  # one test for all joints, then a straight loop
        for j in range(6):
            y, x = P[2 * j], P[2 * j + 1]
            y0, x0 = d.ik_yx[j, 0], d.ik_yx[j, 1]
            den = x * x0 + y * y0
            if not (den > 0.0 and abs(y * x0 - x * y0) <= IK_INCREMENT_MAX * den):
                exact = True
    fast = True
    if exact:
        for j in range(6):
            q0 = d.q_cmd[j]
            v, inside = nearest_in_limits(
                wrap_angle(atan2(P[2 * j], P[2 * j + 1]) - m.dh[j, 3]),
                q0, m.q_limits[j, 0], m.q_limits[j, 1],
            )  # fmt: skip
            d.q_sel[j] = v
            if not inside or abs(v - q0) > IK_FAST_PATH_MAX_STEP:
                fast = False
    else:  # |delta| <= IK_INCREMENT_MAX, well within IK_FAST_PATH_MAX_STEP
        for j in range(6):
            y, x = P[2 * j], P[2 * j + 1]
            y0, x0 = d.ik_yx[j, 0], d.ik_yx[j, 1]
            t = (y * x0 - x * y0) / (x * x0 + y * y0)
            t2 = t * t
            v = d.q_cmd[j] + t * (1.0 - t2 * (_R3 - t2 * (_R5 - t2 * (_R7 - t2 * _R9))))
            d.q_sel[j] = v
            if v < m.q_limits[j, 0] or v > m.q_limits[j, 1]:
                fast = False
    for j in range(6):
        d.ik_yx[j, 0] = P[2 * j]
        d.ik_yx[j, 1] = P[2 * j + 1]
    d.ints[I_IK_AGE] = (IK_EXACT_EVERY - 1 if exact else d.ints[I_IK_AGE] - 1) if fast else 0
    return fast


@kernel
def command_from_pose(m, d, R_S_tool, p_S_tool):
    """Joint + rail command that renders the tool pose ``T_S_tool`` (step 7).

    ``T_lab_ee = T_lab_S T_S_tool T_tool_ee``; the rail rule places the
    carriage, the arm's IK takes the rest, choosing the solution nearest to
    the previous command ``d.q_cmd`` (a consistent branch over time). Writes
    ``d.q_cmd`` on success. Returns a ``STATUS_*`` code.
    """
    R_lab_tool = mat_mul(m.R_lab_S, R_S_tool)
    p_lab_tool = add(mat_vec(m.R_lab_S, p_S_tool), m.p_lab_S)
    R_lab_ee = mat_mul(R_lab_tool, m.R_tool_ee)
    p_lab_ee = add(mat_vec(R_lab_tool, m.p_tool_ee), p_lab_tool)
    # wrist centre = flange - d6 z6 (z6 = third column of R_lab_ee)
    d6 = m.dh[5, 2]
    x_wc = p_lab_ee[0] - d6 * R_lab_ee[2]
    if d.ints[I_RAIL_PLACED] == 0:  # first command: the wrist centre mid-band
        s_cmd, rail_status = rail_initial(
            x_wc - m.p_lab_mount[0], m.rail_comfort, m.rail_min, m.rail_max
        )
        d.ints[I_RAIL_PLACED] = 1
    else:
        s_cmd, rail_status = rail_command(
            x_wc - m.p_lab_mount[0], d.q_cmd[6], m.rail_comfort, m.rail_band, m.rail_min,
            m.rail_max,
        )  # fmt: skip
    if rail_status != 0:
        d.ints[I_RAIL_FAULTS] += 1
        return STATUS_RAIL_TRAVEL
    p_b_ee = (
        p_lab_ee[0] - m.p_lab_mount[0] - s_cmd,
        p_lab_ee[1] - m.p_lab_mount[1],
        p_lab_ee[2] - m.p_lab_mount[2],
    )
    # fast path: the branch of the previous command, if its solution is
    # within limits and a small step away (away from singularities it is the
    # nearest solution); otherwise all branches and the nearest one
    b = d.ints[I_BRANCH]
    fast = b >= 0 and _ik_fast(m, d, R_lab_ee, p_b_ee, b)
    if not fast:
        ik_all(m.dh, R_lab_ee, p_b_ee, d.q_cmd, d.ik_q, d.ik_ok)
        st = select_solution(d.ik_q, d.ik_ok, d.q_cmd, m.q_limits, m.ik_weights, d.q_sel)
        if st == IK_UNREACHABLE:
            return STATUS_UNREACHABLE
        if st == IK_JOINT_LIMIT:
            return STATUS_JOINT_LIMIT
        d.ints[I_BRANCH] = branch_of(m.dh, d.q_sel)
        d.ints[I_IK_AGE] = 0  # d.ik_yx is not this solution's: exact next tick
    for j in range(6):
        d.q_cmd[j] = d.q_sel[j]
    d.q_cmd[6] = s_cmd
    return STATUS_OK


@kernel
def _ring(i, n):
    """``i mod n`` for ``-n <= i < n`` without an integer division."""
    return i + n if i < 0 else i


@kernel
def _push_command(m, d):
    n = m.cmd_len
    h = d.ints[I_CMD_HEAD] + 1
    if h >= n:
        h = 0
    for j in range(7):
        d.cmd_buf[h, j] = d.q_cmd[j]
    d.ints[I_CMD_HEAD] = h


@kernel
def _robot_follow(m, d):
    """Facility step 1a: every axis follows its own delayed command."""
    n = m.cmd_len
    h = d.ints[I_CMD_HEAD]
    # read the delayed command per axis without allocating
    u0 = d.cmd_buf[_ring(h - m.axis_delay[0], n), 0]
    u1 = d.cmd_buf[_ring(h - m.axis_delay[1], n), 1]
    u2 = d.cmd_buf[_ring(h - m.axis_delay[2], n), 2]
    u3 = d.cmd_buf[_ring(h - m.axis_delay[3], n), 3]
    u4 = d.cmd_buf[_ring(h - m.axis_delay[4], n), 4]
    u5 = d.cmd_buf[_ring(h - m.axis_delay[5], n), 5]
    u6 = d.cmd_buf[_ring(h - m.axis_delay[6], n), 6]
    u = (u0, u1, u2, u3, u4, u5, u6)
    n_sat = servo_response(d.q_act, d.qd_act, u, m.servo_alpha, m.qd_max, m.qdd_max, m.dt)
    if n_sat > 0:
        d.ints[I_LIMITED_AXIS_TICKS] += 1


#: The facility's forward kinematics turns each joint's sine and cosine by the
#: tick's small increment (a few flops) instead of computing them afresh, and
#: recomputes them exactly every ``FK_EXACT_EVERY`` ticks or after a step
#: larger than ``FK_INCREMENT_MAX`` [rad]; in between, rounding drifts by about
#: one ulp a tick, 1e-14 m at the tool at most (tested).
FK_EXACT_EVERY = 64
FK_INCREMENT_MAX = 0.01
#: the sin and cos series factors (Horner form)
_R6, _R20, _R42, _R12, _R30 = 1.0 / 6.0, 1.0 / 20.0, 1.0 / 42.0, 1.0 / 12.0, 1.0 / 30.0


@kernel
def _joint_sincos(m, d):
    """``(cos, sin)`` 6-tuples of the robot's joint angles ``q_act + theta_offset``.

    Incremental rotation by ``delta = theta - theta_prev`` with the series of
    ``sin`` and ``cos`` to ``delta^7`` and ``delta^6`` (exact to rounding for
    ``|delta| <= FK_INCREMENT_MAX``), exact :func:`~spacehil.trig.sincos`
    when ``d.ints[I_FK_AGE]`` is 0. Real-time safe.
    """
    exact = d.ints[I_FK_AGE] <= 0
    if not exact:  # one test for all joints, then a straight loop
        for j in range(6):
            if not abs(d.q_act[j] + m.dh[j, 3] - d.fk_th[j]) <= FK_INCREMENT_MAX:
                exact = True
    if exact:
        for j in range(6):
            th = d.q_act[j] + m.dh[j, 3]
            s, c = sincos(th)
            d.fk_th[j] = th
            d.fk_sc[j, 0] = s
            d.fk_sc[j, 1] = c
    else:
        for j in range(6):
            th = d.q_act[j] + m.dh[j, 3]
            delta = th - d.fk_th[j]
            d2 = delta * delta
            sd = delta * (1.0 - d2 * _R6 * (1.0 - d2 * _R20 * (1.0 - d2 * _R42)))
            cd = 1.0 - 0.5 * d2 * (1.0 - d2 * _R12 * (1.0 - d2 * _R30))
            s0, c0 = d.fk_sc[j, 0], d.fk_sc[j, 1]
            d.fk_th[j] = th
            d.fk_sc[j, 0] = s0 * cd + c0 * sd
            d.fk_sc[j, 1] = c0 * cd - s0 * sd
    d.ints[I_FK_AGE] = FK_EXACT_EVERY - 1 if exact else d.ints[I_FK_AGE] - 1
    sc = d.fk_sc
    return (
        (sc[0, 1], sc[1, 1], sc[2, 1], sc[3, 1], sc[4, 1], sc[5, 1]),
        (sc[0, 0], sc[1, 0], sc[2, 0], sc[3, 0], sc[4, 0], sc[5, 0]),
    )


@kernel
def _ramp(j, n_ramp):
    """Smoothstep velocity fraction 0 -> 1 over the first ``n_ramp`` pre-roll ticks."""
    if j >= n_ramp:
        return 1.0
    x = j / n_ramp
    return x * x * (3.0 - 2.0 * x)


def preroll(m, d, n_warm: int) -> int:
    """Pre-roll of :func:`_preroll` on a :class:`~spacehil.model.Model` / ``Data`` pair."""
    return int(_preroll(m.arr, d.arr, n_warm))


@kernel
def _preroll(M, D, n_warm):
    """Bring the robot from rest into steady free-flight following before t = 0.

    The paper's step (1): the simulator follows the initial motion before the
    first collision. Over ``n_warm`` ticks before ``t = 0`` the desired
    trajectory is the free flight that arrives at the initial state, with the
    velocities (and body rates) ramped smoothly from zero over the first half
    (so the robot starts at rest on its first pose) and constant over the
    second half (so delays and lags settle). The dynamics state itself is not
    touched; the counters are reset afterwards. Returns a ``STATUS_*``.
    ``M``, ``D``: the model's and data's 1-element record arrays.
    """
    m = M[0]
    d = D[0]
    tmp = d.bodies_tmp
    n_ramp = n_warm // 2
    # equivalent free-flight time of each pre-roll pose: tau_eff(n_warm) = 0
    tau = 0.0
    for j in range(1, n_warm + 1):
        tau -= _ramp(j, n_ramp) * m.dt
    for j in range(n_warm + 1):
        if j > 0:
            tau += _ramp(j, n_ramp) * m.dt
        for i in range(2):
            for c in range(13):
                tmp[i, c] = d.bodies[i, c]
            tmp[i, 0] += tau * d.bodies[i, 3]
            tmp[i, 1] += tau * d.bodies[i, 4]
            tmp[i, 2] += tau * d.bodies[i, 5]
            q = quat_normalize(
                quat_mul(
                    (d.bodies[i, 6], d.bodies[i, 7], d.bodies[i, 8], d.bodies[i, 9]),
                    quat_exp((tau * d.bodies[i, 10], tau * d.bodies[i, 11], tau * d.bodies[i, 12])),
                )
            )
            tmp[i, 6], tmp[i, 7], tmp[i, 8], tmp[i, 9] = q[0], q[1], q[2], q[3]
        st = command_from_bodies(m, d, tmp)
        if st != STATUS_OK:
            return st
        if j == 0:
            for a in range(7):
                d.q_act[a] = d.q_cmd[a]
                d.qd_act[a] = 0.0
            for r in range(m.cmd_len):
                for a in range(7):
                    d.cmd_buf[r, a] = d.q_cmd[a]
        else:
            _robot_follow(m, d)
            _push_command(m, d)
    d.ints[I_LIMITED_AXIS_TICKS] = 0
    d.ints[I_RAIL_FAULTS] = 0
    d.ints[I_REL_VALID] = 0
    d.ints[I_FK_AGE] = 0  # the facility's joint sines and cosines: exact at the first tick
    d.ints[I_IK_AGE] = 0  # and the IK angles
    return STATUS_OK


@kernel(inline="always")
def facility_step(m, d, noise, log, i):
    """Step 1, the simulated facility: robot response, contact, F/T sensor.

    The robot's axes follow the delayed command; forward kinematics gives
    the actual tool pose and twist (Eq. 1-2, 16-17); the contact law gives the
    true wrench (Eq. 23-24); the sensor model writes the measured wrench to
    ``d.w_mea``. Only in simulation: on a testbed the same values come from
    the robot's encoders and the F/T sensor. ``noise``: this tick's six
    standard normal draws. Logs the facility's columns of row ``i`` and
    returns the actual tool state ``R, p, v, omega`` (sensor frame).
    Real-time safe.
    """
    _robot_follow(m, d)
    ct, st = _joint_sincos(m, d)
    R_act, p_act, v_act, w_act = robot_tool_state_cs(
        m.dh, ct, st, d.q_act, d.qd_act, m.p_lab_mount, m.R_ee_tool, m.p_ee_tool, m.R_lab_S,
        m.p_lab_S,
    )  # fmt: skip
    F_true, M_true, pen = contact_wrench(m.faces, p_act, v_act)
    w_true = (F_true[0], F_true[1], F_true[2], M_true[0], M_true[1], M_true[2])
    d.ints[I_SENSOR_HEAD] = sensor_measure(
        w_true,
        d.sensor_buf,
        d.ints[I_SENSOR_HEAD],
        d.sensor_filt,
        d.sensor_u_prev,
        m.sensor_a,
        m.sensor_c1,
        noise,
        m.sensor_sigma,
        m.sensor_bias,
        m.sensor_saturation,
        m.sensor_quantum,
        d.w_mea,
        m.sensor_len,
    )
    # energy that really flowed into the contact (robot's side)
    M_t_tip = sub(M_true, cross(p_act, F_true))
    d.floats[F_E_PORT_ACT] += (dot(F_true, v_act) + dot(M_t_tip, w_act)) * m.dt
    for j in range(6):
        log[i, C_TRUE + j] = w_true[j]
    log[i, C_PEN] = pen
    log[i, C_E_ACT] = d.floats[F_E_PORT_ACT]
    for j in range(7):
        log[i, C_Q + j] = d.q_act[j]
    return R_act, p_act, v_act, w_act


@kernel(inline="always")
def controller_step(m, d, R_act, p_act, v_act, w_act, log, i, full=True):
    """Steps 2-7, what the real-time controller computes every sample.

    Inputs: the measured wrench ``d.w_mea`` and the measured tool state
    ``R_act, p_act, v_act, w_act`` (sensor frame, from the robot's joints).
    Output: the next joint + rail command in ``d.q_cmd`` (not yet sent).
    Logs the controller's columns of row ``i`` (with ``full`` False, a
    scratch row: the two poses are left out but for ``v_des``, which the
    collision tracker reads). Returns ``STATUS_OK`` or the fault that stopped
    it before the command. Real-time safe.
    """
    k = d.ints[I_TICK]
    dt = m.dt
    # 2. measurement check: hold the last finite wrench, count the fault
    finite = True
    for j in range(6):
        if not math.isfinite(d.w_mea[j]):
            finite = False
    if finite:
        for j in range(6):
            d.w_valid[j] = d.w_mea[j]
    else:
        d.ints[I_SENSOR_FAULTS] += 1
    # 3. contact gate with hysteresis on ||F_mea||
    f_mag = math.sqrt(d.w_valid[0] ** 2 + d.w_valid[1] ** 2 + d.w_valid[2] ** 2)
    started = False
    if d.ints[I_IN_CONTACT] == 0:
        if f_mag > m.force_on:
            d.ints[I_IN_CONTACT] = 1
            started = True
    elif f_mag < m.force_off:
        d.ints[I_IN_CONTACT] = 0
    in_contact = d.ints[I_IN_CONTACT] == 1
    # port state of the dynamics model at tick k (before its step): v_des;
    # computed at the end of the previous tick (d.rel), else now
    if d.ints[I_REL_VALID] == 0:
        R_des, p_des, v_des, w_des = tool_relative_state(
            d.bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
        )
    else:
        r = d.rel
        R_des = (r[0], r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])
        p_des = (r[9], r[10], r[11])
        v_des = (r[12], r[13], r[14])
        w_des = (r[15], r[16], r[17])
    # 4. compensation slot: the strategy's blocks (Eq. 10, 16-22, 8-15)
    c_used = compensate(m, d, p_act, v_act, p_des, v_des, in_contact, started)
    # 5. port bookkeeping (Eq. 7): power = F.v_tip + M_tip.omega, with the
    #    moment taken about the tip (the velocity's point)
    F_c = (d.w_comp[0], d.w_comp[1], d.w_comp[2])
    M_c_tip = sub((d.w_comp[3], d.w_comp[4], d.w_comp[5]), cross(p_des, F_c))
    d.floats[F_E_PORT] += (dot(F_c, v_des) + dot(M_c_tip, w_des)) * dt
    # log (state at tick k, before the dynamics step)
    log[i, C_T] = k * dt
    if full:
        _write_pose_twist(log, i, C_DES, R_des, p_des, v_des, w_des)
        _write_pose_twist(log, i, C_ACT, R_act, p_act, v_act, w_act)
    else:  # a scratch row: of the poses only what the tracker reads (TRACK_ROWS)
        for j in range(3):
            log[i, C_DES + 7 + j] = v_des[j]
    for j in range(6):
        log[i, C_MEA + j] = d.w_mea[j]
        log[i, C_COMP + j] = d.w_comp[j]
        log[i, C_LEAD + j] = d.w_lead[j]
    log[i, C_CONTACT] = d.ints[I_IN_CONTACT]
    log[i, C_E] = d.floats[F_E_PORT]
    log[i, C_KE] = relative_kinetic_energy(d.bodies, m.mass, m.inertia)
    log[i, C_KHAT] = d.id_X[0]
    log[i, C_CHAT] = d.id_X[1]
    log[i, C_CUSED] = c_used
    log[i, C_IDUPD] = d.id_s[ID_UPDATED]
    log[i, C_EOBS] = d.po[PO_E_OBS]
    log[i, C_DEF] = d.po[PO_DEFICIT]
    log[i, C_EPC] = d.po[PO_E_PC]
    log[i, C_PCD] = d.po[PO_DAMPING]
    log[i, C_PCB] = d.po[PO_AT_BOUND]
    for j in range(3):
        log[i, C_PCF + j] = d.w_comp[j] - d.w_lead[j]
    # every column of the row is written on every path: the command's are NaN
    # until a command exists (a fault below leaves them so)
    for j in range(7):
        log[i, C_QCMD + j] = math.nan
    if f_mag > m.safety_force:
        return STATUS_SAFETY_FORCE
    # 6. free-floating dynamics of both satellites (Eq. 3-6); symplectic Euler
    #    reuses the frames step 7 of the last tick computed from these bodies
    M_c = (d.w_comp[3], d.w_comp[4], d.w_comp[5])
    if m.integrator == SYMPLECTIC_EULER and d.ints[I_REL_VALID] == 1:
        r = d.rel
        step_two_bodies_frames(
            d.bodies, F_c, M_c,
            (r[18], r[19], r[20], r[21], r[22], r[23], r[24], r[25], r[26]),
            (r[27], r[28], r[29], r[30], r[31], r[32], r[33], r[34], r[35]),
            (r[36], r[37], r[38], r[39], r[40], r[41], r[42], r[43], r[44]),
            (r[45], r[46], r[47]),
            m.mass, m.inertia, m.inertia_inv, dt,
        )  # fmt: skip
    else:
        step_two_bodies(
            d.bodies, F_c, M_c, m.R_tc_S, m.p_tc_S, m.mass, m.inertia, m.inertia_inv, dt,
            m.integrator,
        )  # fmt: skip
    for b in range(2):
        for c in range(13):
            if not math.isfinite(d.bodies[b, c]):
                return STATUS_NONFINITE_STATE
    if math.sqrt(dot(v_des, v_des)) > m.safety_speed:
        return STATUS_SAFETY_SPEED
    # 7. command for time (k+1) T, from the new relative pose (kept for tick k+1)
    R_n, p_n, v_n, w_n, R_tc, R_sc, R_S, p_S = tool_relative_state_frames(
        d.bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
    )
    for j in range(9):
        d.rel[j] = R_n[j]
        d.rel[18 + j] = R_tc[j]
        d.rel[27 + j] = R_sc[j]
        d.rel[36 + j] = R_S[j]
    for j in range(3):
        d.rel[9 + j] = p_n[j]
        d.rel[12 + j] = v_n[j]
        d.rel[15 + j] = w_n[j]
        d.rel[45 + j] = p_S[j]
    d.ints[I_REL_VALID] = 1
    st = command_from_pose(m, d, R_n, p_n)
    if st == STATUS_OK:
        for j in range(7):
            log[i, C_QCMD + j] = d.q_cmd[j]
    return st


@kernel(inline="always")
def tick(m, d, noise, log, i, full=True):
    """One simulated HIL tick: facility (step 1), controller (steps 2-7), command sent.

    Parameters
    ----------
    m, d : records
        The model's and data's records (``Model.arr[0]``, ``Data.arr[0]``).
    noise : 6-tuple
        This tick's standard normal draws for the sensor channels.
    log : (n, N_COLUMNS) array
        The log; row ``i`` is this tick's (written).
    i : int
    full : bool
        Log the whole row (False: a scratch row, see :func:`controller_step`).

    Returns
    -------
    int
        ``STATUS_OK`` or the fault that stopped the tick before its command.
        Real-time safe.
    """
    R_act, p_act, v_act, w_act = facility_step(m, d, noise, log, i)
    st = controller_step(m, d, R_act, p_act, v_act, w_act, log, i, full)
    if st != STATUS_OK:
        return st
    _push_command(m, d)  # the robot receives it (the facility's transport delay)
    d.ints[I_TICK] += 1
    return STATUS_OK


@kernel
def controller_tick(M, D, q_meas, qd_meas, w_meas, log, i):
    """The real-time controller's sample: measurements in, command out.

    ``q_meas``, ``qd_meas`` (7,): robot joints [rad] and rail [m] and their
    rates, as read from the robot; ``w_meas`` (6,): the F/T sensor's wrench.
    Forward kinematics of the measured joints gives the contact point
    (Eq. 16-17); then :func:`controller_step`. The command is left in
    ``D[0].q_cmd`` for the caller to write to the robot. Real-time safe.
    """
    m = M[0]
    d = D[0]
    R_act, p_act, v_act, w_act = robot_tool_state(
        m.dh, q_meas, qd_meas, m.p_lab_mount, m.R_ee_tool, m.p_ee_tool, m.R_lab_S, m.p_lab_S
    )
    for j in range(6):
        d.w_mea[j] = w_meas[j]
    st = controller_step(m, d, R_act, p_act, v_act, w_act, log, i)
    if st == STATUS_OK:
        d.ints[I_TICK] += 1
    return st


def run_ticks(m, d, noise: np.ndarray, log: np.ndarray, track: np.ndarray | None = None) -> int:
    """Run ``len(noise)`` ticks of a :class:`~spacehil.model.Model` / ``Data`` pair.

    Row ``i`` of ``noise`` (standard normal draws) feeds tick ``i``, whose log
    row is ``log[i]`` (every column written; NaN where a faulting tick did not
    get); a ``log`` of one row is a scratch row every tick overwrites (when
    only ``track`` is wanted: sweeps). Stops at the first fault. Returns the
    number of ticks completed; the fault (if any) is in ``d.ints[I_STATUS]``.
    ``track``, if given, ``(len(TRACK_ROWS), >= len(noise))``, receives the
    collision tracker's inputs of each tick as contiguous rows (cheaper than
    reading strided log columns later).
    """
    if log.shape[0] < len(noise) and log.shape[0] != 1:
        raise ValueError(
            f"log has {log.shape[0]} rows for {len(noise)} ticks (needs that many, or 1)"
        )
    if track is None:
        track = np.empty((len(TRACK_ROWS), len(noise)))
    elif track.shape[0] != len(TRACK_ROWS) or track.shape[1] < len(noise):
        raise ValueError(f"track must be ({len(TRACK_ROWS)}, >= {len(noise)}), got {track.shape}")
    return int(_run_ticks(m.arr, d.arr, noise, log, _TRACK_COLS, track))


#: Rows of the ``track`` array :func:`run_ticks` fills beside the log: what the
#: collision tracker reads, contiguous (plain columns, then 3-vector norms).
TRACK_PLAIN = (
    "t_s", "in_contact", "k_hat_N_per_m", "c_hat_Ns_per_m", "id_updated", "kinetic_energy_J",
    "E_port_J",
)  # fmt: skip
TRACK_NORMS = ("mea_Fx_N", "des_vx_mps", "true_Fx_N")
TRACK_ROWS = TRACK_PLAIN + ("F_mea_norm_N", "v_des_norm_mps", "F_true_norm_N")
_TRACK_COLS = np.array([_IDX[c] for c in TRACK_PLAIN + TRACK_NORMS], dtype=np.int64)
_N_PLAIN = len(TRACK_PLAIN)


@kernel
def _track_row(log, r, cols, track, i):
    """Copy log row ``r``'s tracked columns into ``track[:, i]`` (the row is still in cache)."""
    for k in range(_N_PLAIN):
        track[k, i] = log[r, cols[k]]
    for k in range(_N_PLAIN, cols.shape[0]):
        c = cols[k]
        x, y, z = log[r, c], log[r, c + 1], log[r, c + 2]
        track[k, i] = math.sqrt(x * x + y * y + z * z)


@kernel
def _run_ticks(M, D, noise, log, cols, track):
    """Compiled loop of :func:`run_ticks` over the 1-element record arrays."""
    m = M[0]
    d = D[0]
    n = noise.shape[0]
    keep = log.shape[0] >= n  # else one scratch row, overwritten every tick
    for i in range(n):
        r = i if keep else 0
        w = (noise[i, 0], noise[i, 1], noise[i, 2], noise[i, 3], noise[i, 4], noise[i, 5])
        st = tick(m, d, w, log, r, keep)
        _track_row(log, r, cols, track, i)
        if st != STATUS_OK:
            d.ints[I_STATUS] = st
            return i
    return n
