"""Model (parameters) and Data (state) of one simulated testbed.

Built once from a validated :class:`~spacehil.config.Scenario` and never
changed during a run (MuJoCo's ``MjModel``/``MjData`` split). Both are
namedtuples of float64/int64 arrays, tuples and scalars, so the numba-compiled
tick takes them as plain arguments and nothing inside the tick validates,
allocates or looks anything up by name.

``Model`` holds geometry as tuples (``R_*`` row-major 9-tuples, ``p_*``
3-tuples) and parameter arrays; ``Data`` holds every piece of state the tick
reads and writes, preallocated: the two satellites, the robot axes, the
command and sensor ring buffers, IK scratch, counters and energies.

Building is not real-time safe (it allocates); it is done once per run.
"""

from __future__ import annotations

import math
from collections import namedtuple

import numpy as np

from .compensation import get_strategy
from .compensation.identification import ID_R, ID_STATE_SIZE, RLS, SAGE_HUSA
from .compensation.passivity import PO_STATE_SIZE
from .config import Scenario, deg
from .contact import two_faces
from .dynamics import SERVICER, TARGET
from .math3d import mat_from_array, rpy_to_mat, tf_inv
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
    "F_E_PORT",
    "F_E_PORT_ACT",
]

INTEGRATOR_CODES = {"symplectic_euler": 0, "rk4": 1}

Model = namedtuple(
    "Model",
    [
        "dt",
        "integrator",
        # satellites
        "mass",
        "inertia",
        "inertia_inv",
        "R_tc_S",
        "p_tc_S",
        "R_sc_tool",
        "p_sc_tool",
        # lab and robot
        "R_lab_S",
        "p_lab_S",
        "R_ee_tool",
        "p_ee_tool",
        "R_tool_ee",
        "p_tool_ee",
        "p_lab_mount",
        "dh",
        "q_limits",
        "ik_weights",
        "servo_alpha",
        "axis_delay",
        "qd_max",
        "qdd_max",
        "rail_comfort",
        "rail_band",
        "rail_min",
        "rail_max",
        # contact and sensor
        "faces",
        "sensor_a",
        "sensor_c1",
        "sensor_sigma",
        "sensor_bias",
        "sensor_saturation",
        "sensor_quantum",
        "force_on",
        "force_off",
        "safety_force",
        "safety_speed",
        # compensation chain (spacehil.compensation.chain)
        "comp_lead",
        "comp_ident",
        "comp_po",
        "po_split",
        "po_interval",
        "comp_gate",
        "lead_gain",
        "lead_beta",
        "id_lag",
        "id_ip",
        "id_X0",
        "id_P0",
        "id_Q",
        "id_c_max",
        "pc_v_eps",
        "pc_share_min",
        "pc_F_max",
        "pc_ratio",
    ],
)
Model.__doc__ = """Parameters of one testbed run (see module docstring). Units SI."""

Data = namedtuple(
    "Data",
    [
        "bodies",  # (2, 13) satellites, dynamics.py layout
        "q_act",  # (7,) robot axes actual [rad x6, m]
        "qd_act",  # (7,) their rates
        "q_cmd",  # (7,) last command
        "cmd_buf",  # (d+1, 7) command ring buffer (transport delay)
        "sensor_buf",  # (ds+1, 6) sensor transport-delay ring
        "sensor_filt",  # (6,) sensor lag state
        "sensor_u_prev",  # (6,) sensor lag's previous input
        "w_mea",  # (6,) measured wrench of this tick
        "w_valid",  # (6,) last finite measured wrench
        "w_comp",  # (6,) compensated wrench (input to the dynamics)
        "ik_q",  # (8, 6) IK scratch: all branches
        "ik_ok",  # (8,) int64 validity of each branch
        "q_sel",  # (6,) selected IK solution
        "bodies_tmp",  # (2, 13) scratch for the pre-roll extrapolation
        "w_lead",  # (6,) wrench after Eq. 10 (F_s, M_s)
        "lead_prev",  # (6,) previous measured wrench (lead state)
        "lead_lp",  # (6,) lead low-pass state
        "id_X",  # (2,) identified [k_d, c_d]
        "id_P",  # (2, 2) its covariance
        "id_s",  # identifier scalar state (compensation.identification.ID_*)
        "id_zi",  # (6, 2) replica sensor-lag states of p, v
        "id_buf",  # (n+1, 9) ring of F_mea and lagged p, v
        "po",  # passivity observer/controller state (compensation.passivity.PO_*)
        "ints",  # int64 counters, I_* indices
        "floats",  # float64 accumulators, F_* indices
    ],
)
Data.__doc__ = """Mutable state of one testbed run, preallocated (see module docstring)."""

# indices into Data.ints
I_TICK = 0
I_CMD_HEAD = 1
I_SENSOR_HEAD = 2
I_IN_CONTACT = 3
I_SENSOR_FAULTS = 4
I_LIMITED_AXIS_TICKS = 5
I_STATUS = 6
I_RAIL_FAULTS = 7
N_INTS = 8
# indices into Data.floats
F_E_PORT = 0
F_E_PORT_ACT = 1
N_FLOATS = 2


def _R(rpy_deg) -> tuple:
    return mat_from_array(rpy_to_mat(*deg(rpy_deg)))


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
    # five time constants of the replica lag
    settle_ticks = math.ceil(5.0 * tau_m / dt)
    b = idc.forgetting_factor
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
        comp_lead=bool(st.lead),
        comp_ident=bool(st.identification),
        comp_po=bool(st.passivity),
        po_split=bool(st.elastic_split),
        po_interval=bool(st.interval_observer),
        comp_gate=bool(st.name != "none" and cc.zero_wrench_out_of_contact),
        lead_gain=float(tau_m / dt),
        lead_beta=float(lag_coefficient(cc.lead.lowpass_time_constant_s, dt)),
        id_lag=np.array(foh_lag_coefficients(tau_m, dt)),
        id_ip=ip,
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
    R_tool_ee, p_tool_ee = tf_inv(R_ee_tool, p_ee_tool)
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
    return Model(
        dt=float(dt),
        integrator=int({"symplectic_euler": 0, "rk4": 1}[sc.dynamics.integrator]),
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
        axis_delay=np.array(
            [round(sc.robot.transport_delay_s / dt)] * 6 + [round(sc.rail.transport_delay_s / dt)],
            dtype=np.int64,
        ),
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
    from .math3d import mat_to_quat

    bodies[SERVICER, 6:10] = mat_to_quat(mat_from_array(R_N_sc))
    r_s = p_N_tip - R_N_sc @ np.asarray(sc.servicer.tool_position_m, dtype=np.float64)
    bodies[SERVICER, 0:3] = r_s
    v_rel_N = R_tc_S @ np.asarray(sc.initial.relative_velocity_mps, dtype=np.float64)
    # v_tip_s - (v_t + w_t x (p - r_t)) = v_rel, with v_t = 0 and r_t = 0
    v_tgt_point = np.cross(w_t, p_N_tip)
    w_s_N = R_N_sc @ w_s
    bodies[SERVICER, 3:6] = v_rel_N + v_tgt_point - np.cross(w_s_N, p_N_tip - r_s)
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
    return s


def make_data(sc: Scenario, m: Model) -> Data:
    """Preallocated state for a run of ``sc`` (robot placed by :func:`spacehil.loop.reset`)."""
    d_cmd = int(round(sc.robot.transport_delay_s / sc.sample_time_s))
    d_rail = int(round(sc.rail.transport_delay_s / sc.sample_time_s))
    d_sen = int(round(sc.sensor.transport_delay_s / sc.sample_time_s))
    home = deg(sc.robot.home_deg) if sc.robot.home_deg is not None else KR_QUANTEC_R2700_HOME_RAD
    q_cmd = np.zeros(7)
    q_cmd[:6] = home
    ints = np.zeros(N_INTS, dtype=np.int64)
    return Data(
        bodies=initial_bodies(sc),
        q_act=q_cmd.copy(),
        qd_act=np.zeros(7),
        q_cmd=q_cmd,
        cmd_buf=np.zeros((max(d_cmd, d_rail) + 1, 7)),
        sensor_buf=np.zeros((d_sen + 1, 6)),
        sensor_filt=np.zeros(6),
        sensor_u_prev=np.zeros(6),
        w_mea=np.zeros(6),
        w_valid=np.zeros(6),
        w_comp=np.zeros(6),
        ik_q=np.zeros((8, 6)),
        ik_ok=np.zeros(8, dtype=np.int64),
        q_sel=np.zeros(6),
        bodies_tmp=np.zeros((2, 13)),
        w_lead=np.zeros(6),
        lead_prev=np.zeros(6),
        lead_lp=np.zeros(6),
        id_X=m.id_X0.copy(),
        id_P=np.diag(m.id_P0),
        id_s=_id_state(sc),
        id_zi=np.zeros((6, 2)),
        id_buf=np.zeros((sc.compensation.identification.increment_ticks + 1, 9)),
        po=np.zeros(PO_STATE_SIZE),
        ints=ints,
        floats=np.zeros(N_FLOATS),
    )
