"""The simulated facility: what a real rig replaces (robot response, contact, F/T sensor).

``read`` and ``write`` are the facility's half of the hardware boundary
(ros2_control's ``read -> update -> write``; the controller's half is
:func:`spacehil.controller.controller_tick`). One tick ``k``:

* :func:`facility_read`: every robot and rail axis follows its delayed command
  (:mod:`~spacehil.facility.servo`); forward kinematics of the *true* joints
  gives the rod tip's true pose and twist (Eq. 1-2, 16-17); the contact law
  gives the true wrench (Eq. 23-24, :mod:`spacehil.facility.contact`); the F/T sensor
  model its measurement (:mod:`spacehil.facility.sensor`). It fills the
  :data:`~spacehil.boundary.Measurement` with the joints, their rates and the
  measured wrench, and logs the simulation-only columns (true wrench,
  penetration, the energy that really flowed into the contact).
* :func:`facility_write`: the :data:`~spacehil.boundary.Command` enters the
  robot's transport-delay ring (a stop holds the last pose).

The robot's command period (``robot.command_period_s``, ``P`` ticks; KUKA
RSI's interpolation cycle, 4 ms with ``IPO_FAST``) and its set point in
between (``robot.interpolation``):

* ``P = 1`` (the default): every tick's command enters the ring;
* ``"linear"`` (the default): the command of tick ``k0`` (``k0
  % P == 0``) is taken, and over the period the set point ramps from where
  it was to it, ``u0 + (p + 1) / P (c - u0)`` at tick ``k0 + p``: it
  reaches the command at ``k0 + P - 1``. A drive that gets position set
  points once per interpolation cycle interpolates them at its own
  position-control rate, linearly by default (CiA 402's interpolated
  position modes, the servo amplifiers' "fine interpolation" parameters);
  the KUKA controller's fine interpolator does the same with the IPO
  cycle's set points, RSI's corrections included. The robot's joints then
  show no ripple within the cycle (a step through the servo lag does);
* ``"hold"``: the command is held over the period (a step every ``P`` ticks).

``robot.transport_delay_s`` (``d`` ticks) is the time from the tick whose
command is taken to the first tick the robot moves toward it, ``k0 + 1 +
d``, in both modes. The ramp adds to it: it reaches the command ``P - 1``
ticks after a step does, being the ``P``-tick moving average of the step's
staircase, whose lag is ``(P - 1) / 2`` ticks (1.5 ms at 4 ms and 1 ms
ticks). A fit of the joints against the held commands (``spacehil
identify-delay``, :mod:`spacehil.rt.delay_id`) finds ``d`` plus that, and
says how much of it is the ramp's.

All kernels are real-time safe. Building the records is not (it allocates);
it is done once per run.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from ..boundary import ALL_VALID, N_AXES
from ..discretize import foh_lag_coefficients, lag_coefficient
from ..fields import f8, i8, record_class
from ..logcols import C_E_ACT, C_PEN, C_TRUE
from ..math3d import cross, dot, sub
from ..robot.tool import joint_sincos_step, robot_tool_state_cs
from ..sizes import MAX_DELAY_TICKS
from .contact import contact_wrench, two_faces
from .sensor import sensor_measure
from .servo import servo_response

__all__ = [
    "INTERPOLATION_MODES",
    "FACILITY_PARAMS",
    "FACILITY_STATE",
    "FacilityModel",
    "FacilityData",
    "build_facility",
    "facility_read",
    "facility_write",
    "robot_follow",
    "push_command",
    "read",
    "write",
]

#: ``robot.interpolation``: the facility model's ``cmd_interp`` is the index.
INTERPOLATION_MODES = ("hold", "linear")

FACILITY_PARAMS = (
    f8("dt", (), "s", "sample time T"),
    # the robot as it really is
    f8("dh", (6, 4), "m | rad", "DH table a, alpha, d, theta_offset per joint"),
    f8("p_lab_mount", 3, "m", "robot base origin at rail position 0, lab frame"),
    f8("R_ee_tool", 9, "-", "tool frame in the flange frame, row-major"),
    f8("p_ee_tool", 3, "m", "tool tip in the flange frame"),
    f8("R_lab_S", 9, "-", "sensor frame in the lab, row-major"),
    f8("p_lab_S", 3, "m", "sensor origin in the lab"),
    f8("servo_alpha", N_AXES, "-", "servo lag coefficients 1 - exp(-T / tau) per axis"),
    i8("axis_delay", N_AXES, "tick", "transport delay per axis"),
    i8("cmd_len", (), "tick", "ring length of the command buffer (largest delay + 1)"),
    i8("cmd_period", (), "tick", "the robot takes a new command every this many ticks"),
    i8("cmd_interp", (), "-",
       "between two commands: 0 holds the last (a step), 1 ramps to it (fine interpolation)"),
    f8("qd_max", N_AXES, "rad/s | m/s", "axis speed limits"),
    f8("qdd_max", N_AXES, "rad/s^2 | m/s^2", "axis acceleration limits"),
    # the contact and the sensor
    f8("faces", (2, 10), "m | - | N/m | N s/m",
       "contact faces: point, inward normal, k, c, p_max, unilateral (facility.contact)"),
    f8("sensor_a", (), "-", "sensor lag a = exp(-T / tau_m), first-order hold"),
    f8("sensor_c1", (), "-", "sensor lag c1 = 1 - (1 - a) tau_m / T"),
    i8("sensor_len", (), "tick", "ring length of the sensor delay (delay + 1)"),
    f8("sensor_sigma", 6, "N | N m", "noise standard deviation per channel"),
    f8("sensor_bias", 6, "N | N m", "bias per channel"),
    f8("sensor_saturation", 6, "N | N m", "saturation per channel"),
    f8("sensor_quantum", 6, "N | N m", "quantisation step per channel (0: none)"),
)  # fmt: skip

FACILITY_STATE = (
    i8("tick", (), "tick", "the facility's tick k"),
    f8("q_act", N_AXES, "rad | m", "actual joints and rail"),
    f8("qd_act", N_AXES, "rad/s | m/s", "their rates"),
    f8("cmd_buf", (MAX_DELAY_TICKS + 1, N_AXES), "rad | m", "command ring (transport delay)"),
    i8("cmd_head", (), "tick", "head of cmd_buf"),
    f8("cmd_hold", N_AXES, "rad | m", "the command the robot holds between its command periods"),
    f8("cmd_from", N_AXES, "rad | m", "the set point the robot's ramp to cmd_hold started from"),
    i8("cmd_phase", (), "tick", "ticks since the robot last took a command"),
    f8("sensor_buf", (MAX_DELAY_TICKS + 1, 6), "N | N m", "sensor transport-delay ring"),
    i8("sensor_head", (), "tick", "head of sensor_buf"),
    f8("sensor_filt", 6, "N | N m", "sensor lag state"),
    f8("sensor_u_prev", 6, "N | N m", "sensor lag's previous input"),
    f8("fk_th", 6, "rad", "joint angles q_act + theta_offset of fk_sc"),
    f8("fk_sc", (6, 2), "-", "their sin, cos"),
    i8("fk_age", (), "tick", "ticks until fk_sc is recomputed exactly"),
    f8("E_port_act", (), "J", "energy that really flowed into the contact"),
    i8("limited_axis_ticks", (), "count", "ticks with an axis at its speed/accel limit"),
)

FacilityModel = record_class(
    "FacilityModel", FACILITY_PARAMS, "The simulated facility's parameters (the rig's truth)."
)
FacilityData = record_class(
    "FacilityData", FACILITY_STATE, "The simulated facility's state (preallocated)."
)


def _rad(v) -> np.ndarray:
    return np.asarray(v, dtype=np.float64) * (math.pi / 180.0)


def build_facility(sc, geometry: dict):
    """The facility's model and initial data records for a scenario.

    Parameters
    ----------
    sc : spacehil.config.Scenario
    geometry : dict
        The robot's geometry (:func:`spacehil.controller.records.robot_geometry`).

    Returns
    -------
    tuple
        ``(model, data)`` records; the robot is placed by the pre-roll.
    """
    dt = sc.sample_time_s
    servo = lag_coefficient(sc.robot.servo_time_constant_s, dt)
    rail_alpha = lag_coefficient(sc.rail.time_constant_s, dt)
    c = sc.contact
    faces = two_faces(
        c.center_m,
        c.gap_m,
        c.stiffness_N_per_m,
        c.damping_Ns_per_m,
        c.p_max_m,
        tilt_rad=math.radians(c.wedge_angle_deg),
        unilateral=c.unilateral,
    )
    s = sc.sensor
    delays = np.array(
        [round(sc.robot.transport_delay_s / dt)] * 6 + [round(sc.rail.transport_delay_s / dt)],
        dtype=np.int64,
    )
    sensor_delay = int(round(s.transport_delay_s / dt))  # <= MAX_DELAY_TICKS (config)
    a, c1 = foh_lag_coefficients(s.time_constant_s, dt)
    m = FacilityModel(
        dt=float(dt),
        servo_alpha=np.array([servo] * 6 + [rail_alpha]),
        axis_delay=delays,
        cmd_len=int(delays.max()) + 1,
        cmd_period=(
            1 if sc.robot.command_period_s is None else int(round(sc.robot.command_period_s / dt))
        ),
        cmd_interp=INTERPOLATION_MODES.index(getattr(sc.robot, "interpolation", "linear")),
        qd_max=np.concatenate([_rad(sc.robot.joint_speed_limits_degps), [sc.rail.speed_limit_mps]]),
        qdd_max=np.concatenate(
            [_rad(sc.robot.joint_acceleration_limits_degps2), [sc.rail.acceleration_limit_mps2]]
        ),
        faces=faces,
        sensor_a=float(a),
        sensor_c1=float(c1),
        sensor_len=sensor_delay + 1,
        sensor_sigma=np.array([s.noise_force_N] * 3 + [s.noise_moment_Nm] * 3)
        * np.asarray(s.noise_channel_scale, dtype=np.float64),
        sensor_bias=np.array(list(s.bias_force_N) + list(s.bias_moment_Nm), dtype=np.float64),
        sensor_saturation=np.array([s.saturation_force_N] * 3 + [s.saturation_moment_Nm] * 3),
        sensor_quantum=np.array([s.quantization_force_N] * 3 + [s.quantization_moment_Nm] * 3),
        **geometry,
    )
    return m, FacilityData()


@kernel
def _ring(i, n):
    """``i mod n`` for ``-n <= i < n`` without an integer division."""
    return i + n if i < 0 else i


@kernel
def push_command(m, d, q):
    """The robot receives a command: into the transport-delay ring.

    Parameters
    ----------
    m, d : records
        Facility model and data.
    q : (7,) array
        Joint and rail targets.
    """
    n = m.cmd_len
    h = d.cmd_head + 1
    if h >= n:
        h = 0
    for j in range(7):
        d.cmd_buf[h, j] = q[j]
    d.cmd_head = h


@kernel
def robot_follow(m, d):
    """Every axis follows its own delayed command, one tick (:mod:`~spacehil.facility.servo`).

    Parameters
    ----------
    m, d : records
        Facility model and data.
    """
    n = m.cmd_len
    h = d.cmd_head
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
        d.limited_axis_ticks += 1


@kernel(inline="always")
def facility_read(m, d, noise, meas, log, i):
    """The facility's read: robot response, contact, F/T sensor -> ``meas``.

    Parameters
    ----------
    m, d : records
        Facility model and data.
    noise : 6-tuple
        This tick's standard normal draws for the sensor channels.
    meas : record
        The measurement (written).
    log : (n, n_columns) array
        The log; the simulation-only columns of row ``i`` are written.
    i : int
    """
    robot_follow(m, d)
    ct, st, d.fk_age = joint_sincos_step(d.q_act, m.dh, d.fk_th, d.fk_sc, d.fk_age)
    R_act, p_act, v_act, w_act = robot_tool_state_cs(
        m.dh, ct, st, d.q_act, d.qd_act, m.p_lab_mount, m.R_ee_tool, m.p_ee_tool, m.R_lab_S,
        m.p_lab_S,
    )  # fmt: skip
    F_true, M_true, pen = contact_wrench(m.faces, p_act, v_act)
    w_true = (F_true[0], F_true[1], F_true[2], M_true[0], M_true[1], M_true[2])
    d.sensor_head = sensor_measure(
        w_true,
        d.sensor_buf,
        d.sensor_head,
        d.sensor_filt,
        d.sensor_u_prev,
        m.sensor_a,
        m.sensor_c1,
        noise,
        m.sensor_sigma,
        m.sensor_bias,
        m.sensor_saturation,
        m.sensor_quantum,
        meas.wrench,
        m.sensor_len,
    )
    for j in range(7):
        meas.q[j] = d.q_act[j]
        meas.qd[j] = d.qd_act[j]
    meas.tick = d.tick
    meas.robot_age = 0
    meas.sensor_age = 0
    meas.status = ALL_VALID
    # energy that really flowed into the contact (robot's side)
    M_t_tip = sub(M_true, cross(p_act, F_true))
    d.E_port_act += (dot(F_true, v_act) + dot(M_t_tip, w_act)) * m.dt
    for j in range(6):
        log[i, C_TRUE + j] = w_true[j]
    log[i, C_PEN] = pen
    log[i, C_E_ACT] = d.E_port_act


@kernel(inline="always")
def facility_write(m, d, cmd):
    """The facility's write: the command enters the robot's delay ring.

    The robot takes a new command every ``cmd_period`` ticks
    (``robot.command_period_s``; RSI's interpolation cycle). In between,
    ``cmd_interp`` (``robot.interpolation``) says what its set point does:
    ``"hold"`` (0) holds the command taken (a step every period);
    ``"linear"`` (1, the default) ramps from the set point of the moment
    the command is taken to the command, reaching it ``cmd_period - 1``
    ticks later (a first-order hold: ``u = u0 + (p + 1) / P (c - u0)`` at
    phase ``p = 0 .. P - 1``), as a robot controller's fine interpolator
    does between its interpolation cycle's set points. With
    ``cmd_period = 1`` both are the command of every tick. A stop holds:
    the command then carries the last pose.

    Parameters
    ----------
    m, d : records
        Facility model and data.
    cmd : record
        The command.
    """
    if m.cmd_period <= 1:
        push_command(m, d, cmd.q)
    else:
        if d.cmd_phase == 0:
            h = d.cmd_head
            for j in range(7):
                d.cmd_from[j] = d.cmd_buf[h, j]  # the set point now (where the last ramp is)
                d.cmd_hold[j] = cmd.q[j]
        d.cmd_phase += 1
        if d.cmd_phase >= m.cmd_period:
            d.cmd_phase = 0
        if m.cmd_interp == 0 or d.cmd_phase == 0:
            push_command(m, d, d.cmd_hold)
        else:
            _push_ramp(m, d, d.cmd_phase / m.cmd_period)
    d.tick += 1


@kernel
def _push_ramp(m, d, s):
    """Push ``cmd_from + s (cmd_hold - cmd_from)`` into the delay ring (no allocation)."""
    h = d.cmd_head + 1
    if h >= m.cmd_len:
        h = 0
    for j in range(7):
        d.cmd_buf[h, j] = d.cmd_from[j] + s * (d.cmd_hold[j] - d.cmd_from[j])
    d.cmd_head = h


@kernel
def read(FM, FD, noise, MEAS, log, i):
    """:func:`facility_read` on the 1-element record arrays (an entry for Python callers).

    Parameters
    ----------
    FM, FD, MEAS : 1-element record arrays
        Facility model and data, the measurement (written).
    noise : (6,) array
        This tick's standard normal draws.
    log : (n, n_columns) array
    i : int
        Row.
    """
    w = (noise[0], noise[1], noise[2], noise[3], noise[4], noise[5])
    facility_read(FM[0], FD[0], w, MEAS[0], log, i)


@kernel
def write(FM, FD, CMD):
    """:func:`facility_write` on the 1-element record arrays (an entry for Python callers).

    Parameters
    ----------
    FM, FD, CMD : 1-element record arrays
        Facility model and data, the command (read).
    """
    facility_write(FM[0], FD[0], CMD[0])
