"""Model (parameters) and Data (state) of one simulated testbed.

Built once from a validated :class:`~spacehil.config.Scenario` and never
changed during a run (MuJoCo's ``MjModel``/``MjData`` split). Each is one
numpy *structured record* of fixed layout (``MODEL_DTYPE``, ``DATA_DTYPE``):
every field is a float64/int64 scalar or a fixed-size nested array, stored
contiguously in one buffer. The numba-compiled tick receives the record and
reads and writes its fields in place; nothing inside the tick validates,
allocates or looks anything up by name.

Why records and not a namedtuple of arrays: every array taken out of a
tuple inside compiled code is reference counted (an atomic increment and
decrement per use, per tick), which cost most of the tick's time; a
record's nested arrays are views into its buffer with no reference count.
The layout is the same for every scenario (ring buffers have a fixed
maximum length, ``MAX_DELAY_TICKS`` and ``MAX_INCREMENT_TICKS``), so the
kernels compile once for all of them.

``Model`` holds geometry (``R_*`` row-major 9-vectors, ``p_*`` 3-vectors)
and parameters; ``Data`` holds every piece of state the tick reads and
writes: the two satellites, the robot axes, the command and sensor ring
buffers, IK scratch, the compensation chain's state, counters and energies.
From Python both behave like namedtuples (``m.dt``, ``d.bodies``; arrays
are writable views into the record); ``.arr`` is the 1-element structured
array the kernels take.

Building is not real-time safe (it allocates); it is done once per run.
"""

from __future__ import annotations

import math

import numpy as np

from .compensation import get_strategy
from .compensation.identification import ID_BPOW, ID_R, ID_STATE_SIZE, RLS, SAGE_HUSA
from .compensation.passivity import PO_STATE_SIZE
from .config import MAX_DELAY_TICKS, MAX_INCREMENT_TICKS, Scenario, deg
from .contact import two_faces
from .dynamics import SERVICER, TARGET
from .errors import ConfigError
from .math3d import cross, mat_to_quat, rpy_to_mat
from .robot.kinematics import (
    KR_QUANTEC_R2700_DH,
    KR_QUANTEC_R2700_HOME_RAD,
    KR_QUANTEC_R2700_JOINT_LIMITS_RAD,
    check_spherical_wrist_dh,
)
from .sensor import foh_lag_coefficients, lag_coefficient

__all__ = [
    "Model",
    "Data",
    "MODEL_DTYPE",
    "DATA_DTYPE",
    "MAX_DELAY_TICKS",
    "MAX_INCREMENT_TICKS",
    "build_model",
    "make_data",
    "I_TICK",
    "I_CMD_HEAD",
    "I_SENSOR_HEAD",
    "I_IN_CONTACT",
    "I_SENSOR_FAULTS",
    "I_LIMITED_AXIS_TICKS",
    "I_STATUS",
    "I_RAIL_FAULTS",
    "I_BRANCH",
    "I_REL_VALID",
    "I_RAIL_PLACED",
    "I_FK_AGE",
    "I_IK_AGE",
    "F_E_PORT",
    "F_E_PORT_ACT",
]

INTEGRATOR_CODES = {"symplectic_euler": 0, "rk4": 1}


F8, I8 = np.float64, np.int64
MODEL_DTYPE = np.dtype(
    [
        ("dt", F8),
        ("integrator", I8),
        # satellites
        ("mass", F8, (2,)),
        ("inertia", F8, (2, 3, 3)),
        ("inertia_inv", F8, (2, 3, 3)),
        ("R_tc_S", F8, (9,)),
        ("p_tc_S", F8, (3,)),
        ("R_sc_tool", F8, (9,)),
        ("p_sc_tool", F8, (3,)),
        # lab and robot
        ("R_lab_S", F8, (9,)),
        ("p_lab_S", F8, (3,)),
        ("R_ee_tool", F8, (9,)),
        ("p_ee_tool", F8, (3,)),
        ("R_tool_ee", F8, (9,)),
        ("p_tool_ee", F8, (3,)),
        ("p_lab_mount", F8, (3,)),
        ("dh", F8, (6, 4)),
        ("q_limits", F8, (6, 2)),
        ("ik_weights", F8, (6,)),
        ("servo_alpha", F8, (7,)),
        ("axis_delay", I8, (7,)),
        ("cmd_len", I8),  # ring length of the command buffer (max delay + 1)
        ("qd_max", F8, (7,)),
        ("qdd_max", F8, (7,)),
        ("rail_comfort", F8),
        ("rail_band", F8),
        ("rail_min", F8),
        ("rail_max", F8),
        # contact and sensor
        ("faces", F8, (2, 10)),
        ("sensor_a", F8),
        ("sensor_c1", F8),
        ("sensor_len", I8),  # ring length of the sensor delay (delay + 1)
        ("sensor_sigma", F8, (6,)),
        ("sensor_bias", F8, (6,)),
        ("sensor_saturation", F8, (6,)),
        ("sensor_quantum", F8, (6,)),
        ("force_on", F8),
        ("force_off", F8),
        ("safety_force", F8),
        ("safety_speed", F8),
        # compensation chain (spacehil.compensation.chain)
        ("comp_lead", I8),
        ("comp_ident", I8),
        ("comp_po", I8),
        ("po_split", I8),
        ("po_interval", I8),
        ("comp_gate", I8),
        ("lead_gain", F8),
        ("lead_beta", F8),
        ("id_lag", F8, (2,)),
        ("id_ip", F8, (9,)),
        ("id_len", I8),  # ring length of the identifier (increment + 1)
        ("id_delay_len", I8),  # ring length of its replica sensor delay (delay + 1)
        ("id_X0", F8, (2,)),
        ("id_P0", F8, (2,)),
        ("id_Q", F8, (2,)),
        ("id_c_max", F8),
        ("pc_v_eps", F8),
        ("pc_share_min", F8),
        ("pc_F_max", F8),
        ("pc_ratio", F8),
    ],
    align=True,
)

DATA_DTYPE = np.dtype(
    [
        ("bodies", F8, (2, 13)),  # satellites, dynamics.py layout
        ("q_act", F8, (7,)),  # robot axes actual [rad x6, m]
        ("qd_act", F8, (7,)),  # their rates
        ("q_cmd", F8, (7,)),  # last command
        ("cmd_buf", F8, (MAX_DELAY_TICKS + 1, 7)),  # command ring (transport delay)
        ("sensor_buf", F8, (MAX_DELAY_TICKS + 1, 6)),  # sensor transport-delay ring
        ("sensor_filt", F8, (6,)),  # sensor lag state
        ("sensor_u_prev", F8, (6,)),  # sensor lag's previous input
        ("w_mea", F8, (6,)),  # measured wrench of this tick
        ("w_valid", F8, (6,)),  # last finite measured wrench
        ("w_comp", F8, (6,)),  # compensated wrench (input to the dynamics)
        ("ik_q", F8, (8, 6)),  # IK scratch: all branches
        ("ik_ok", I8, (8,)),  # validity of each branch
        ("q_sel", F8, (6,)),  # selected IK solution
        ("bodies_tmp", F8, (2, 13)),  # scratch for the pre-roll extrapolation
        ("w_lead", F8, (6,)),  # wrench after Eq. 10 (F_s, M_s)
        ("lead_prev", F8, (6,)),  # previous measured wrench (lead state)
        ("lead_lp", F8, (6,)),  # lead low-pass state
        ("id_X", F8, (2,)),  # identified [k_d, c_d]
        ("id_P", F8, (2, 2)),  # its covariance
        ("id_s", F8, (ID_STATE_SIZE,)),  # identifier scalars (identification.ID_*)
        ("id_zi", F8, (6, 2)),  # replica sensor-lag states of p, v
        ("id_dbuf", F8, (MAX_DELAY_TICKS + 1, 6)),  # replica sensor delay of p, v
        ("id_buf", F8, (MAX_INCREMENT_TICKS + 1, 9)),  # ring of F_mea and lagged p, v
        ("po", F8, (PO_STATE_SIZE,)),  # observer/controller state (passivity.PO_*)
        # relative tool state R (9), p, v, omega (sensor frame), then the frames
        # it was computed from: R_N_tc, R_N_sc, R_N_S (9 each), p_N_S
        ("rel", F8, (48,)),
        ("fk_th", F8, (6,)),  # joint angles (q_act + DH offset) of fk_sc
        ("fk_sc", F8, (6, 2)),  # their sin, cos (facility FK, updated incrementally)
        ("ik_yx", F8, (6, 2)),  # IK pairs (y, x) of the last command (loop's fast path)
        ("ints", I8, (13,)),  # counters, I_* indices
        ("floats", F8, (2,)),  # accumulators, F_* indices
    ],
    align=True,
)


def _as_kernel_arg(arr: np.ndarray) -> np.ndarray:
    """The record array as the kernels take it: plain for numba; with
    ``NUMBA_DISABLE_JIT=1`` a ``recarray``, whose element reads its fields as
    attributes (``d.bodies``) like a numba record does."""
    from numba.core import config

    return arr.view(np.recarray) if config.DISABLE_JIT else arr


class _Record:
    """A one-element structured array with namedtuple-like access.

    ``rec.name`` gives the field (a writable view for array fields, a numpy
    scalar otherwise); ``rec.arr`` is the array the compiled kernels take.
    """

    _dtype: np.dtype

    def __init__(self, **values):
        arr = np.zeros(1, dtype=self._dtype)
        missing = set(self._dtype.names) - set(values)
        unknown = set(values) - set(self._dtype.names)
        if missing or unknown:
            raise TypeError(
                f"{type(self).__name__}: missing {sorted(missing)}, unknown {sorted(unknown)}"
            )
        for name, value in values.items():
            arr[0][name] = value
        object.__setattr__(self, "arr", _as_kernel_arg(arr))

    def __getattr__(self, name):
        if name in self._dtype.names:
            return self.arr[0][name]
        raise AttributeError(f"{type(self).__name__} has no field {name!r}")

    def __setattr__(self, name, value):
        raise AttributeError(f"{type(self).__name__} fields are set through their arrays")

    def _fields(self):
        return self._dtype.names

    def copy(self):
        """An independent copy (same values, own buffer)."""
        new = object.__new__(type(self))
        object.__setattr__(new, "arr", _as_kernel_arg(self.arr.copy()))
        return new


class Model(_Record):
    """Parameters of one testbed run (see module docstring). Units SI."""

    _dtype = MODEL_DTYPE


class Data(_Record):
    """Mutable state of one testbed run, preallocated (see module docstring)."""

    _dtype = DATA_DTYPE


# indices into Data.ints
I_TICK = 0
I_CMD_HEAD = 1
I_SENSOR_HEAD = 2
I_IN_CONTACT = 3
I_SENSOR_FAULTS = 4
I_LIMITED_AXIS_TICKS = 5
I_STATUS = 6
I_RAIL_FAULTS = 7
I_BRANCH = 8  # IK branch of the last command (-1: unknown)
I_REL_VALID = 9  # 1 if Data.rel holds the current relative tool state
I_RAIL_PLACED = 10  # 1 once the rail was placed (first command: mid-band)
I_FK_AGE = 11  # ticks until fk_sc is recomputed exactly (0: now)
I_IK_AGE = 12  # ticks the IK fast path may still step incrementally (0: exact now)
N_INTS = 13
# indices into Data.floats
F_E_PORT = 0
F_E_PORT_ACT = 1
N_FLOATS = 2


def _R(rpy_deg) -> tuple:
    return tuple(float(x) for x in rpy_to_mat(*deg(rpy_deg)).ravel())


def _p(v) -> tuple:
    return tuple(float(x) for x in v)


def _compensation_params(sc: Scenario) -> dict:
    """Model fields of the compensation chain, from the strategy and its config."""
    dt = sc.sample_time_s
    st = get_strategy(sc.strategy)
    cc = sc.compensation
    tau_m = cc.lead.time_constant_s
    if tau_m is None:
        tau_m = sc.sensor.time_constant_s
    idc = cc.identification
    tau_id = idc.sensor_time_constant_s
    if tau_id is None:
        tau_id = sc.sensor.time_constant_s
    delay_id = idc.sensor_delay_s
    if delay_id is None:
        delay_id = sc.sensor.transport_delay_s
    delay_id_ticks = int(round(delay_id / dt))
    if delay_id_ticks > MAX_DELAY_TICKS:
        raise ConfigError(
            f"compensation.identification.sensor_delay_s must be at most {MAX_DELAY_TICKS} "
            f"ticks, got {delay_id:g} s"
        )
    # five time constants of the replica lag, plus its delay
    settle_ticks = math.ceil(5.0 * tau_id / dt) + delay_id_ticks
    b = idc.forgetting_factor if idc.method == "sage_husa" else idc.rls_forgetting_factor
    ip = np.array(
        [
            {"sage_husa": SAGE_HUSA, "rls": RLS}[idc.method],
            idc.increment_ticks,
            b,
            _r_min(sc) ** 2,
            1.0 if idc.contact_start == "reset" else 0.0,
            idc.min_dp_m,
            idc.min_dv_mps,
            idc.rls_trace_max,
            settle_ticks,
        ]
    )
    return dict(
        comp_lead=int(st.lead),
        comp_ident=int(st.identification),
        comp_po=int(st.passivity),
        po_split=int(st.elastic_split),
        po_interval=int(st.interval_observer),
        comp_gate=int(st.name != "none" and cc.zero_wrench_out_of_contact),
        lead_gain=float(tau_m / dt),
        lead_beta=float(lag_coefficient(cc.lead.lowpass_time_constant_s, dt)),
        id_lag=np.array(foh_lag_coefficients(tau_id, dt)),
        id_delay_len=delay_id_ticks + 1,
        id_ip=ip,
        id_len=idc.increment_ticks + 1,
        id_X0=np.array([idc.initial_stiffness_N_per_m, idc.initial_damping_Ns_per_m]),
        id_P0=np.array([idc.initial_stiffness_std_N_per_m**2, idc.initial_damping_std_Ns_per_m**2]),
        id_Q=np.array(
            [idc.process_noise_stiffness_N_per_m**2, idc.process_noise_damping_Ns_per_m**2]
        ),
        id_c_max=float(idc.max_damping_Ns_per_m),
        pc_v_eps=float(cc.passivity.min_speed_mps),
        pc_share_min=float(cc.passivity.min_axis_share),
        pc_F_max=float(cc.passivity.max_force_N),
        pc_ratio=float(cc.passivity.max_force_ratio),
    )


def build_model(sc: Scenario) -> Model:
    """Plain parameter arrays from a validated scenario (done once per run)."""
    dt = sc.sample_time_s
    dh = (
        np.array(sc.robot.dh, dtype=np.float64)
        if sc.robot.dh is not None
        else KR_QUANTEC_R2700_DH.copy()
    )
    check_spherical_wrist_dh(dh)
    inertia = np.stack([sc.target.inertia, sc.servicer.inertia])
    R_ee_tool = _R(sc.robot.flange_to_tool_rpy_deg)
    p_ee_tool = _p(sc.robot.flange_to_tool_m)
    R_inv = np.array(R_ee_tool).reshape(3, 3).T  # T_tool_ee = T_ee_tool^-1
    R_tool_ee = tuple(R_inv.ravel())
    p_tool_ee = tuple(-(R_inv @ np.array(p_ee_tool)))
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
    sig = np.array([s.noise_force_N] * 3 + [s.noise_moment_Nm] * 3)
    delays = np.array(
        [round(sc.robot.transport_delay_s / dt)] * 6 + [round(sc.rail.transport_delay_s / dt)],
        dtype=np.int64,
    )
    sensor_delay = int(round(s.transport_delay_s / dt))  # <= MAX_DELAY_TICKS (config)
    return Model(
        dt=float(dt),
        integrator=int(INTEGRATOR_CODES[sc.dynamics.integrator]),
        mass=np.array([sc.target.mass_kg, sc.servicer.mass_kg]),
        inertia=inertia,
        inertia_inv=np.linalg.inv(inertia),
        R_tc_S=_R(sc.target.sensor_rpy_deg),
        p_tc_S=_p(sc.target.sensor_position_m),
        R_sc_tool=_R(sc.servicer.tool_rpy_deg),
        p_sc_tool=_p(sc.servicer.tool_position_m),
        R_lab_S=_R(sc.lab.sensor_rpy_deg),
        p_lab_S=_p(sc.lab.sensor_position_m),
        R_ee_tool=R_ee_tool,
        p_ee_tool=p_ee_tool,
        R_tool_ee=R_tool_ee,
        p_tool_ee=p_tool_ee,
        p_lab_mount=_p(sc.rail.mount_position_m),
        dh=dh,
        q_limits=KR_QUANTEC_R2700_JOINT_LIMITS_RAD.copy(),
        ik_weights=np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]),
        servo_alpha=np.array([servo] * 6 + [rail_alpha]),
        axis_delay=delays,
        cmd_len=int(delays.max()) + 1,
        qd_max=np.concatenate([deg(sc.robot.joint_speed_limits_degps), [sc.rail.speed_limit_mps]]),
        qdd_max=np.concatenate(
            [deg(sc.robot.joint_acceleration_limits_degps2), [sc.rail.acceleration_limit_mps2]]
        ),
        rail_comfort=float(sc.rail.comfort_reach_m),
        rail_band=float(sc.rail.band_m),
        rail_min=0.0,
        rail_max=float(sc.rail.length_m),
        faces=faces,
        sensor_a=float(foh_lag_coefficients(s.time_constant_s, dt)[0]),
        sensor_c1=float(foh_lag_coefficients(s.time_constant_s, dt)[1]),
        sensor_len=sensor_delay + 1,
        sensor_sigma=sig,
        sensor_bias=np.array(list(s.bias_force_N) + list(s.bias_moment_Nm), dtype=np.float64),
        sensor_saturation=np.array([s.saturation_force_N] * 3 + [s.saturation_moment_Nm] * 3),
        sensor_quantum=np.array([s.quantization_force_N] * 3 + [s.quantization_moment_Nm] * 3),
        force_on=float(sc.detection.force_on_N),
        force_off=float(sc.detection.force_off_N),
        safety_force=float(sc.safety.max_force_N),
        safety_speed=float(sc.safety.max_speed_mps),
        **_compensation_params(sc),
    )


def initial_bodies(sc: Scenario) -> np.ndarray:
    """The two satellites at t = 0: target at rest (unless given a rate) at the origin.

    The servicer is placed so its tool tip sits at ``initial.tool_position_m``
    in the sensor frame, and moves so the tip's velocity relative to the
    target is ``initial.relative_velocity_mps`` (sensor axes), both satellites
    attitude-aligned with the inertial frame.
    """
    bodies = np.zeros((2, 13))
    bodies[:, 6] = 1.0  # identity quaternions
    w_t = np.asarray(sc.initial.target_angular_velocity_radps, dtype=np.float64)
    w_s = np.asarray(sc.initial.servicer_angular_velocity_radps, dtype=np.float64)
    bodies[TARGET, 10:13] = w_t
    bodies[SERVICER, 10:13] = w_s
    R_tc_S = rpy_to_mat(*deg(sc.target.sensor_rpy_deg))
    p_N_S = np.asarray(sc.target.sensor_position_m, dtype=np.float64)
    p_N_tip = p_N_S + R_tc_S @ np.asarray(sc.initial.tool_position_m, dtype=np.float64)
    R_sc_tool = rpy_to_mat(*deg(sc.servicer.tool_rpy_deg))
    # servicer attitude: tool axes aligned with the sensor axes at t = 0
    R_N_sc = R_tc_S @ R_sc_tool.T
    bodies[SERVICER, 6:10] = getattr(mat_to_quat, "py_func", mat_to_quat)(tuple(R_N_sc.ravel()))
    r_s = p_N_tip - R_N_sc @ np.asarray(sc.servicer.tool_position_m, dtype=np.float64)
    bodies[SERVICER, 0:3] = r_s
    v_rel_N = R_tc_S @ np.asarray(sc.initial.relative_velocity_mps, dtype=np.float64)
    # v_tip_s - (v_t + w_t x (p - r_t)) = v_rel, with v_t = 0 and r_t = 0
    cross3 = getattr(cross, "py_func", cross)  # on 3-vectors ~20x np.cross's speed
    v_tgt_point = np.array(cross3(tuple(w_t), tuple(p_N_tip)))
    w_s_N = R_N_sc @ w_s
    bodies[SERVICER, 3:6] = (
        v_rel_N + v_tgt_point - np.array(cross3(tuple(w_s_N), tuple(p_N_tip - r_s)))
    )
    return bodies


def _r_min(sc: Scenario) -> float:
    """Floor of the identifier's measurement noise std [N] (see config)."""
    idc = sc.compensation.identification
    if idc.min_measurement_noise_N is not None:
        return idc.min_measurement_noise_N
    return max(math.sqrt(2.0) * sc.sensor.noise_force_N, 0.5)


def _id_state(sc: Scenario) -> np.ndarray:
    s = np.zeros(ID_STATE_SIZE)
    r0 = sc.compensation.identification.initial_measurement_noise_N
    s[ID_R] = (r0 if r0 is not None else _r_min(sc)) ** 2
    s[ID_BPOW] = 1.0
    return s


def make_data(sc: Scenario, m: Model) -> Data:
    """Preallocated state for a run of ``sc`` (the robot is placed by the pre-roll)."""
    home = deg(sc.robot.home_deg) if sc.robot.home_deg is not None else KR_QUANTEC_R2700_HOME_RAD
    q_cmd = np.zeros(7)
    q_cmd[:6] = home
    z = np.zeros
    return Data(
        bodies=initial_bodies(sc),
        q_act=q_cmd.copy(),
        qd_act=z(7),
        q_cmd=q_cmd,
        cmd_buf=z((MAX_DELAY_TICKS + 1, 7)),
        sensor_buf=z((MAX_DELAY_TICKS + 1, 6)),
        sensor_filt=z(6),
        sensor_u_prev=z(6),
        w_mea=z(6),
        w_valid=z(6),
        w_comp=z(6),
        ik_q=z((8, 6)),
        ik_ok=z(8, dtype=np.int64),
        q_sel=z(6),
        bodies_tmp=z((2, 13)),
        w_lead=z(6),
        lead_prev=z(6),
        lead_lp=z(6),
        id_X=m.id_X0.copy(),
        id_P=np.diag(m.id_P0),
        id_s=_id_state(sc),
        id_zi=z((6, 2)),
        fk_th=z(6),
        fk_sc=z((6, 2)),
        ik_yx=z((6, 2)),
        id_dbuf=z((MAX_DELAY_TICKS + 1, 6)),
        id_buf=z((MAX_INCREMENT_TICKS + 1, 9)),
        po=z(PO_STATE_SIZE),
        rel=z(48),
        ints=np.array([0] * I_BRANCH + [-1] + [0] * (N_INTS - I_BRANCH - 1), dtype=np.int64),
        floats=z(N_FLOATS),
    )
