"""The controller's parameters and state: field tables, records, building.

The controller is what runs on the testbed's real-time PC: safety monitor,
contact gate, compensation, free-floating dynamics, command. Its model record
holds what such a controller knows - the satellites it simulates, the robot's
calibrated geometry, its limits, its strategy's parameters - and its data
record its own state. Nothing of the facility's truth (delays, servo lag,
contact stiffness, damping or geometry) is in either (:mod:`spacehil.boundary`): a test checks
that changing those leaves the controller's model bit-identical.

The records are composed of the tables below plus every registered
compensation block's and strategy's fields (:mod:`spacehil.compensation`).
Building is not real-time safe (it allocates); it is done once per run.
"""

from __future__ import annotations

import math

import numpy as np

from .. import compensation
from ..boundary import N_AXES
from ..errors import ConfigError
from ..fields import compose, f8, i8, record_class
from ..math3d import rpy_to_mat
from ..robot.kinematics import (
    KR_QUANTEC_R2700_DH,
    KR_QUANTEC_R2700_HOME_RAD,
    KR_QUANTEC_R2700_JOINT_LIMITS_RAD,
    N_IK_SOLUTIONS,
    check_spherical_wrist_dh,
)

__all__ = [
    "CONTROLLER_PARAMS",
    "CONTROLLER_STATE",
    "INTEGRATOR_CODES",
    "controller_records",
    "build_controller",
    "initial_bodies",
    "robot_geometry",
]

INTEGRATOR_CODES = {"symplectic_euler": 0, "rk4": 1}

CONTROLLER_PARAMS = (
    f8("dt", (), "s", "sample time T"),
    i8("integrator", (), "code", "0 symplectic Euler, 1 RK4 (spacehil.dynamics)"),
    i8("strategy", (), "code", "the compensation strategy's code (compensation.dispatch)"),
    i8("comp_gate", (), "flag", "1: the dynamics gets no wrench out of contact"),
    # the satellites the dynamics simulates (Eq. 3-6)
    f8("mass", 2, "kg", "target, servicer"),
    f8("inertia", (2, 3, 3), "kg m^2", "inertia about the CoM, body axes"),
    f8("inertia_inv", (2, 3, 3), "1/(kg m^2)", "its inverse"),
    f8("R_tc_S", 9, "-", "sensor frame in the target CoM frame, row-major"),
    f8("p_tc_S", 3, "m", "sensor origin in the target CoM frame"),
    f8("R_sc_tool", 9, "-", "tool frame in the servicer CoM frame, row-major"),
    f8("p_sc_tool", 3, "m", "tool tip in the servicer CoM frame"),
    # the robot as calibrated (Eq. 1-2, 16-17)
    f8("R_lab_S", 9, "-", "sensor frame in the lab, row-major"),
    f8("p_lab_S", 3, "m", "sensor origin in the lab"),
    f8("R_ee_tool", 9, "-", "tool frame in the flange frame, row-major"),
    f8("p_ee_tool", 3, "m", "tool tip in the flange frame"),
    f8("R_tool_ee", 9, "-", "flange frame in the tool frame (inverse)"),
    f8("p_tool_ee", 3, "m", "flange origin in the tool frame"),
    f8("p_lab_mount", 3, "m", "robot base origin at rail position 0, lab frame"),
    f8("dh", (6, 4), "m | rad", "DH table a, alpha, d, theta_offset per joint"),
    f8("q_limits", (6, 2), "rad", "joint limits (min, max)"),
    f8("ik_weights", 6, "-", "joint weights of the nearest-solution choice"),
    f8("rail_comfort", (), "m", "comfortable reach of the rail rule"),
    f8("rail_band", (), "m", "dead band of the rail rule"),
    f8("rail_min", (), "m", "rail travel start"),
    f8("rail_max", (), "m", "rail travel end"),
    # contact gate and safety
    f8("force_on", (), "N", "contact gate on above this ||F_mea||"),
    f8("force_off", (), "N", "contact gate off below this ||F_mea||"),
    f8("safety_force", (), "N", "safety stop above this ||F_mea||"),
    f8("safety_speed", (), "m/s", "safety stop above this rendered port speed"),
)

CONTROLLER_STATE = (
    i8("tick", (), "tick", "the controller's tick k"),
    i8("status", (), "code", "spacehil.status code that stopped the run (0: running)"),
    f8("bodies", (2, 13), "m | m/s | - | rad/s", "both satellites, dynamics.py layout"),
    f8("q_cmd", N_AXES, "rad | m", "last joint and rail command"),
    f8("q_prev", N_AXES, "rad | m", "last measured joints (rates by difference)"),
    f8("qd_est", N_AXES, "rad/s | m/s", "joint rates used this tick (reported or differenced)"),
    f8("w_valid", 6, "N | N m", "last finite measured wrench"),
    f8("w_lead", 6, "N | N m", "wrench after the strategy's measurement compensation"),
    f8("w_comp", 6, "N | N m", "compensated wrench: the dynamics' input"),
    i8("in_contact", (), "flag", "contact gate (hysteresis on ||F_mea||)"),
    i8("sensor_faults", (), "count", "non-finite measurements held"),
    i8("rail_faults", (), "count", "rail commands outside the travel"),
    f8("E_port", (), "J", "port energy sum F_comp . v_des T (Eq. 7)"),
    # the model's relative tool state for the next tick, and the frames it came from
    i8("rel_valid", (), "flag", "1 if the rel_* fields hold the current bodies' state"),
    f8("rel_R", 9, "-", "tool attitude in the sensor frame, row-major"),
    f8("rel_p", 3, "m", "tool position in the sensor frame"),
    f8("rel_v", 3, "m/s", "tool velocity relative to the target, sensor frame (v_des)"),
    f8("rel_w", 3, "rad/s", "tool angular velocity relative to the target, sensor frame"),
    f8("rel_R_N_tc", 9, "-", "target attitude in the inertial frame"),
    f8("rel_R_N_sc", 9, "-", "servicer attitude in the inertial frame"),
    f8("rel_R_N_S", 9, "-", "sensor frame in the inertial frame"),
    f8("rel_p_N_S", 3, "m", "sensor origin in the inertial frame"),
    # forward kinematics of the measured joints (incremental sin/cos)
    f8("fk_th", 6, "rad", "joint angles q + theta_offset of fk_sc"),
    f8("fk_sc", (6, 2), "-", "their sin, cos"),
    i8("fk_age", (), "tick", "ticks until fk_sc is recomputed exactly"),
    # inverse kinematics
    f8("ik_q", (N_IK_SOLUTIONS, 6), "rad", "IK scratch: every branch's solution"),
    i8("ik_ok", N_IK_SOLUTIONS, "flag", "validity of each branch"),
    f8("q_sel", 6, "rad", "the selected IK solution"),
    f8("ik_yx", (6, 2), "-", "IK pairs (y, x) of the last command (fast path)"),
    i8("ik_age", (), "tick", "ticks the IK fast path may still step incrementally"),
    i8("branch", (), "code", "IK branch of the last command (-1: unknown)"),
    i8("rail_placed", (), "flag", "1 once the rail was placed (first command mid-band)"),
    f8("bodies_tmp", (2, 13), "m | m/s | - | rad/s", "scratch of the pre-roll"),
    # the strategy's say in the command (compensation.strategy): 0 = the model's pose as it is
    f8("cmd_lead_s", (), "s", "command the relative pose extrapolated this far ahead"),
    f8("cmd_dp", 3, "m", "and shifted by this much, sensor frame"),
)

_CACHE: dict[int, tuple[type, type]] = {}


def controller_records() -> tuple[type, type]:
    """The controller's model and data record classes, with every registered strategy.

    Returns
    -------
    tuple of type
        ``(ControllerModel, ControllerData)``.
    """
    v = compensation.registry_version()
    if v not in _CACHE:
        _CACHE[v] = (
            record_class(
                "ControllerModel",
                compose(CONTROLLER_PARAMS, compensation.param_fields()),
                "The controller's parameters (built once per run, never changed).",
            ),
            record_class(
                "ControllerData",
                compose(CONTROLLER_STATE, compensation.state_fields()),
                "The controller's state (preallocated, updated in place every tick).",
            ),
        )
    return _CACHE[v]


def _rad(v) -> np.ndarray:
    """Degrees -> radians as a float64 array."""
    return np.asarray(v, dtype=np.float64) * (math.pi / 180.0)


def _R(rpy_deg) -> np.ndarray:
    return rpy_to_mat(*_rad(rpy_deg)).ravel()


def robot_geometry(sc) -> dict:
    """The robot's geometry as the scenario gives it (shared by controller and facility).

    Parameters
    ----------
    sc : spacehil.config.Scenario

    Returns
    -------
    dict
        ``dh``, ``p_lab_mount``, ``R_ee_tool``, ``p_ee_tool``, ``R_lab_S``, ``p_lab_S``.
    """
    dh = (
        np.array(sc.robot.dh, dtype=np.float64)
        if sc.robot.dh is not None
        else KR_QUANTEC_R2700_DH.copy()
    )
    check_spherical_wrist_dh(dh)
    return dict(
        dh=dh,
        p_lab_mount=np.asarray(sc.rail.mount_position_m, dtype=np.float64),
        R_ee_tool=_R(sc.robot.flange_to_tool_rpy_deg),
        p_ee_tool=np.asarray(sc.robot.flange_to_tool_m, dtype=np.float64),
        R_lab_S=_R(sc.lab.sensor_rpy_deg),
        p_lab_S=np.asarray(sc.lab.sensor_position_m, dtype=np.float64),
    )


def build_controller(sc):
    """The controller's model and initial data records for a scenario.

    Reads the satellites, the robot's calibrated geometry and limits, the
    gate and safety limits, the strategy and its sections; never the
    facility's delays, lags or contact (:mod:`spacehil.boundary`).

    Parameters
    ----------
    sc : spacehil.config.Scenario

    Returns
    -------
    tuple
        ``(model, data)`` records.
    """
    ModelCls, DataCls = controller_records()
    st = compensation.get_strategy(sc.strategy)
    cc = sc.compensation
    geo = robot_geometry(sc)
    R_ee_tool = geo["R_ee_tool"].reshape(3, 3)
    R_tool_ee = R_ee_tool.T
    inertia = np.stack([sc.target.inertia, sc.servicer.inertia])
    params = dict(
        dt=float(sc.sample_time_s),
        integrator=INTEGRATOR_CODES[sc.dynamics.integrator],
        strategy=st.code,
        comp_gate=int(cc.zero_wrench_out_of_contact),
        mass=np.array([sc.target.mass_kg, sc.servicer.mass_kg]),
        inertia=inertia,
        inertia_inv=np.linalg.inv(inertia),
        R_tc_S=_R(sc.target.sensor_rpy_deg),
        p_tc_S=np.asarray(sc.target.sensor_position_m, dtype=np.float64),
        R_sc_tool=_R(sc.servicer.tool_rpy_deg),
        p_sc_tool=np.asarray(sc.servicer.tool_position_m, dtype=np.float64),
        R_tool_ee=R_tool_ee.ravel(),
        p_tool_ee=-(R_tool_ee @ geo["p_ee_tool"]),
        q_limits=KR_QUANTEC_R2700_JOINT_LIMITS_RAD.copy(),
        ik_weights=np.array([1.0, 1.0, 1.0, 0.5, 0.5, 0.5]),
        rail_comfort=float(sc.rail.comfort_reach_m),
        rail_band=float(sc.rail.band_m),
        rail_min=0.0,
        rail_max=float(sc.rail.length_m),
        force_on=float(sc.detection.force_on_N),
        force_off=float(sc.detection.force_off_N),
        safety_force=float(sc.safety.max_force_N),
        safety_speed=float(sc.safety.max_speed_mps),
        **geo,
    )
    state: dict = {}
    for name, block in compensation.BLOCKS.items():
        section = getattr(cc, name)
        p = block.params(sc, section)
        params.update(p)
        init = getattr(block, "initial_state", None)
        if init is not None:
            state.update(init(sc, section, p))
    for s in compensation.STRATEGIES.values():
        section = getattr(cc, s.name) if s.config is not None else None
        if s.build is not None:
            try:
                p = s.build(sc, section)
                params.update(p)
                if s.init is not None:
                    state.update(s.init(sc, section, p))
            except ConfigError:
                raise
            except Exception as exc:  # a plug-in's code: named, whichever strategy runs
                raise ConfigError(
                    f"strategy {s.name!r}: its build/init raised {type(exc).__name__}: {exc} "
                    f"(every registered strategy's parameters are built for every run)"
                ) from exc
    m = ModelCls(**params)
    home = _rad(sc.robot.home_deg) if sc.robot.home_deg is not None else KR_QUANTEC_R2700_HOME_RAD
    q_cmd = np.zeros(N_AXES)
    q_cmd[:6] = home
    d = DataCls(bodies=initial_bodies(sc), q_cmd=q_cmd, q_prev=q_cmd, branch=-1, **state)
    return m, d


def initial_bodies(sc) -> np.ndarray:
    """The two satellites at t = 0: target at rest (unless given a rate) at the origin.

    The servicer is placed so its tool tip sits at ``initial.tool_position_m``
    in the sensor frame, and moves so the tip's velocity relative to the
    target is ``initial.relative_velocity_mps`` (sensor axes), both satellites
    attitude-aligned with the inertial frame.

    Parameters
    ----------
    sc : spacehil.config.Scenario

    Returns
    -------
    (2, 13) array
        The bodies in :mod:`spacehil.dynamics` layout.
    """
    from ..dynamics import SERVICER, TARGET
    from ..math3d import cross, mat_to_quat

    bodies = np.zeros((2, 13))
    bodies[:, 6] = 1.0  # identity quaternions
    w_t = np.asarray(sc.initial.target_angular_velocity_radps, dtype=np.float64)
    w_s = np.asarray(sc.initial.servicer_angular_velocity_radps, dtype=np.float64)
    bodies[TARGET, 10:13] = w_t
    bodies[SERVICER, 10:13] = w_s
    R_tc_S = _R(sc.target.sensor_rpy_deg).reshape(3, 3)
    p_N_S = np.asarray(sc.target.sensor_position_m, dtype=np.float64)
    p_N_tip = p_N_S + R_tc_S @ np.asarray(sc.initial.tool_position_m, dtype=np.float64)
    R_sc_tool = _R(sc.servicer.tool_rpy_deg).reshape(3, 3)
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
