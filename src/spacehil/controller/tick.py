"""The controller's sample: a :data:`Measurement` in, a :data:`Command` out.

One tick ``k`` (time ``t = k T``), in the order it runs:

1. **Measured tool state**: forward kinematics of the measured joints and
   rail (Eq. 1-2) gives the rod tip's pose and twist in the sensor frame
   (Eq. 16-17); joint rates where the robot reports them, else the backward
   difference of the joints.
2. **Safety monitor** (:mod:`spacehil.controller.safety`): on a stop the
   tick is logged and the command holds.
3. **Measurement check**: a non-finite wrench is never passed on; the last
   finite one is held and the fault counted.
4. **Contact gate**: ``||F_mea||`` against ``force_on``/``force_off`` with
   hysteresis.
5. **Compensation** (the strategy slot, :mod:`spacehil.compensation.dispatch`).
6. **Port bookkeeping**: the port energy ``E(k) = sum F.v T`` (Eq. 7;
   ``P = F.v`` is the power into the environment), at the model's port
   state ``v_des`` of tick ``k``.
7. **Free-floating dynamics** of both satellites, one step (Eq. 3-6).
8. **Command**: the new relative tool pose -> flange pose in the lab -> rail
   rule + closed-form IK -> joint command for time ``(k+1) T``
   (:mod:`spacehil.controller.command`).

It reads only the measurement and its own records: nothing of the facility
(:mod:`spacehil.boundary`). Every kernel here is numba-compiled and real-time safe: it works on
preallocated records and allocates nothing. :func:`controller_tick` is the
entry a real-time runner calls; the simulated testbed
(:mod:`spacehil.loop`) calls the same code, inlined.
"""

from __future__ import annotations

import math

from .. import status
from .._jit import kernel
from ..boundary import RATES_VALID
from ..compensation.chain import log_blocks as _log_blocks
from ..compensation.dispatch import compensate
from ..dynamics import (
    SYMPLECTIC_EULER,
    relative_kinetic_energy,
    step_two_bodies,
    step_two_bodies_frames,
    tool_relative_state_frames,
)
from ..logcols import (
    C_ACT,
    C_COMP,
    C_CONTACT,
    C_DES,
    C_E,
    C_KE,
    C_MEA,
    C_Q,
    C_QCMD,
    C_STRATEGY_START,
    C_T,
)
from ..math3d import cross, dot, mat_mul, mat_to_quat, quat_exp, quat_to_mat, sub
from ..robot.tool import joint_sincos_step, robot_tool_state_cs
from .command import command_from_pose
from .safety import safety_check

__all__ = [
    "controller_tick",
    "controller_step",
    "update_relative_state",
]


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
def _t9(a):
    return (a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8])


@kernel
def _t3(a):
    return (a[0], a[1], a[2])


@kernel
def update_relative_state(m, d):
    """The model's relative tool state of the current bodies, into the ``rel_*`` fields.

    Pose and twist of the tool relative to the target (sensor frame), and the
    frames they came from (reused by the next dynamics step).

    Parameters
    ----------
    m, d : records
        Controller model and data.
    """
    R_n, p_n, v_n, w_n, R_tc, R_sc, R_S, p_S = tool_relative_state_frames(
        d.bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
    )
    for j in range(9):
        d.rel_R[j] = R_n[j]
        d.rel_R_N_tc[j] = R_tc[j]
        d.rel_R_N_sc[j] = R_sc[j]
        d.rel_R_N_S[j] = R_S[j]
    for j in range(3):
        d.rel_p[j] = p_n[j]
        d.rel_v[j] = v_n[j]
        d.rel_w[j] = w_n[j]
        d.rel_p_N_S[j] = p_S[j]
    d.rel_valid = 1


@kernel
def _measured_tool_state(m, d, meas):
    """Step 1: forward kinematics of the measured joints (rates reported or differenced)."""
    q = meas.q
    qd = d.qd_est
    if meas.status & RATES_VALID:
        for j in range(7):
            qd[j] = meas.qd[j]
    else:
        inv_dt = 1.0 / m.dt
        for j in range(7):
            qd[j] = (q[j] - d.q_prev[j]) * inv_dt if d.tick > 0 else 0.0
    for j in range(7):
        d.q_prev[j] = q[j]
    ct, st, d.fk_age = joint_sincos_step(q, m.dh, d.fk_th, d.fk_sc, d.fk_age)
    return robot_tool_state_cs(
        m.dh, ct, st, q, qd, m.p_lab_mount, m.R_ee_tool, m.p_ee_tool, m.R_lab_S, m.p_lab_S
    )


@kernel(inline="always")
def controller_step(m, d, meas, cmd, stop, log, i, full=True):
    """Steps 1 and 3-8 of the module docstring, after the safety verdict ``stop``.

    Parameters
    ----------
    m, d : records
        Controller model and data.
    meas : record
        This tick's measurement.
    cmd : record
        The command (written: targets, or a stop that holds the last pose).
    stop : int
        The safety monitor's status (``status.OK`` to go on).
    log : (n, n_columns) array
        The log; row ``i`` is written (every column, on every path).
    i : int
        Row.
    full : bool
        Log the whole row; False: a scratch row (only what the collision
        tracker reads of the poses: ``v_des``).

    Returns
    -------
    int
        ``status.OK``, the stop, or the fault that stopped the tick.
    """
    k = d.tick
    dt = m.dt
    R_act, p_act, v_act, w_act = _measured_tool_state(m, d, meas)
    # 3. measurement check: hold the last finite wrench, count the fault
    w_mea = meas.wrench
    finite = True
    for j in range(6):
        if not math.isfinite(w_mea[j]):
            finite = False
    if finite:
        for j in range(6):
            d.w_valid[j] = w_mea[j]
    else:
        d.sensor_faults += 1
    # 4. contact gate with hysteresis on ||F_mea||
    f_mag = math.sqrt(d.w_valid[0] ** 2 + d.w_valid[1] ** 2 + d.w_valid[2] ** 2)
    started = False
    if d.in_contact == 0:
        if f_mag > m.force_on:
            d.in_contact = 1
            started = True
    elif f_mag < m.force_off:
        d.in_contact = 0
    in_contact = d.in_contact == 1
    # port state of the dynamics model at tick k (before its step)
    R_des = _t9(d.rel_R)
    p_des = _t3(d.rel_p)
    v_des = _t3(d.rel_v)
    w_des = _t3(d.rel_w)
    # the strategies' own columns start NaN (the strategy run writes its own);
    # a scratch row (full False: only the tracker's columns are read) skips it
    if full:
        for c in range(C_STRATEGY_START, log.shape[1]):
            log[i, c] = math.nan
    # 5. compensation slot: the strategy's blocks (Eq. 10, 16-22, 8-15)
    compensate(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i)
    # 6. port bookkeeping (Eq. 7): power = F.v_tip + M_tip.omega, with the
    #    moment taken about the tip (the velocity's point)
    F_c = (d.w_comp[0], d.w_comp[1], d.w_comp[2])
    M_c_tip = sub((d.w_comp[3], d.w_comp[4], d.w_comp[5]), cross(p_des, F_c))
    d.E_port += (dot(F_c, v_des) + dot(M_c_tip, w_des)) * dt
    # log (state at tick k, before the dynamics step)
    log[i, C_T] = k * dt
    if full:
        _write_pose_twist(log, i, C_DES, R_des, p_des, v_des, w_des)
        _write_pose_twist(log, i, C_ACT, R_act, p_act, v_act, w_act)
    else:  # a scratch row: of the poses only what the tracker reads (spacehil.trackscan)
        for j in range(3):
            log[i, C_DES + 7 + j] = v_des[j]
            log[i, C_DES + 10 + j] = w_des[j]
    for j in range(6):
        log[i, C_MEA + j] = w_mea[j]
        log[i, C_COMP + j] = d.w_comp[j]
    log[i, C_CONTACT] = d.in_contact
    log[i, C_E] = d.E_port
    log[i, C_KE] = relative_kinetic_energy(d.bodies, m.mass, m.inertia)
    for j in range(7):
        log[i, C_Q + j] = meas.q[j]
    _log_blocks(d, log, i)
    # every column of the row is written on every path: the command's are NaN
    # until a command exists (a stop or fault below leaves them so)
    for j in range(7):
        log[i, C_QCMD + j] = math.nan
    cmd.tick = k
    st = stop
    if st == status.OK:
        st = _dynamics_and_command(m, d, F_c)
    for j in range(7):
        cmd.q[j] = d.q_cmd[j]
    if st != status.OK:
        cmd.stop = 1
        cmd.reason = st
        return st
    cmd.stop = 0
    cmd.reason = status.OK
    for j in range(7):
        log[i, C_QCMD + j] = d.q_cmd[j]
    d.tick += 1
    return status.OK


@kernel(inline="always")
def _dynamics_and_command(m, d, F_c):
    """Steps 7-8: one dynamics step, then the command for tick k + 1."""
    # symplectic Euler reuses the frames the last tick's step 8 computed from these bodies
    M_c = (d.w_comp[3], d.w_comp[4], d.w_comp[5])
    if m.integrator == SYMPLECTIC_EULER:
        step_two_bodies_frames(
            d.bodies, F_c, M_c, _t9(d.rel_R_N_tc), _t9(d.rel_R_N_sc), _t9(d.rel_R_N_S),
            _t3(d.rel_p_N_S), m.mass, m.inertia, m.inertia_inv, m.dt,
        )  # fmt: skip
    else:
        step_two_bodies(
            d.bodies, F_c, M_c, m.R_tc_S, m.p_tc_S, m.mass, m.inertia, m.inertia_inv, m.dt,
            m.integrator,
        )  # fmt: skip
    d.rel_valid = 0
    for b in range(2):
        for c in range(13):
            if not math.isfinite(d.bodies[b, c]):
                return status.NONFINITE_STATE
    # 8. command for time (k+1) T, from the new relative pose (kept for tick k+1)
    update_relative_state(m, d)
    R_c = _t9(d.rel_R)
    p_c = _t3(d.rel_p)
    if d.cmd_lead_s != 0.0 or d.cmd_dp[0] != 0.0 or d.cmd_dp[1] != 0.0 or d.cmd_dp[2] != 0.0:
        R_c, p_c = _led_pose(d, R_c, p_c)
    return command_from_pose(m, d, R_c, p_c)


@kernel
def _led_pose(d, R, p):
    """The pose the strategy asks to command: extrapolated by ``cmd_lead_s``, shifted by ``cmd_dp``.

    ``p_c = p + lead v + dp``, ``R_c = exp(lead omega) R`` (the relative
    twist ``v, omega`` of the new state, sensor frame).
    """
    lead = d.cmd_lead_s
    v = d.rel_v
    w = d.rel_w
    p_c = (
        p[0] + lead * v[0] + d.cmd_dp[0],
        p[1] + lead * v[1] + d.cmd_dp[1],
        p[2] + lead * v[2] + d.cmd_dp[2],
    )
    R_c = mat_mul(quat_to_mat(quat_exp((lead * w[0], lead * w[1], lead * w[2]))), R)
    return R_c, p_c


@kernel(inline="always")
def controller_tick_records(m, d, meas, cmd, log, i, full=True):
    """Safety monitor, then :func:`controller_step`, on records (inlined into the sim tick).

    Parameters
    ----------
    m, d, meas, cmd : records
    log : array
    i : int
    full : bool

    Returns
    -------
    int
        A :mod:`spacehil.status` code.
    """
    if d.rel_valid == 0:
        update_relative_state(m, d)
    stop = safety_check(m, d, meas)
    return controller_step(m, d, meas, cmd, stop, log, i, full)


@kernel(forceinline=False)
def controller_tick(CM, CD, MEAS, CMD, log, i, full):
    """The real-time controller's sample: measurement in, command out.

    Compiled without forced inlining: the simulated loop (:mod:`spacehil.loop`)
    calls this very function, so its body is compiled once, the same for an
    offline run, a Python-driven run and a real-time runner (inlined, LLVM
    would fuse multiply-adds differently in each context; the call costs
    nothing measurable per tick).

    Parameters
    ----------
    CM, CD : 1-element record arrays
        The controller's model and data (``Record.arr``).
    MEAS : 1-element record array
        This tick's :data:`~spacehil.boundary.Measurement` (read).
    CMD : 1-element record array
        The :data:`~spacehil.boundary.Command` (written) for the caller to send.
    log : (n, n_columns) array
        The log; row ``i`` is written.
    i : int
    full : bool
        Log the whole row (True, what a real-time runner passes; False: a
        scratch row, see :func:`controller_step`). Required, not defaulted: a
        call that left it out would compile a second body, specialised on the
        default, which LLVM may optimise (fuse multiply-adds) differently.

    Returns
    -------
    int
        ``status.OK``, a safety stop or a fault (the command then holds).
    """
    return controller_tick_records(CM[0], CD[0], MEAS[0], CMD[0], log, i, full)
