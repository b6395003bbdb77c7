"""Ground truth: what would happen in space.

The same two satellites and the same contact law as the testbed, with no
robot, no sensor and no delay, integrated by scipy's adaptive ``solve_ivp``
(DOP853 by default, ``rtol = 1e-10``) on the 26 states of both bodies. Contact
start and end are located exactly as terminal events on the penetration of
each face, and the integration restarts there, so no step straddles the kink
of the force law.

The right-hand side reuses the compiled kernels of :mod:`spacehil.dynamics`
and :mod:`spacehil.facility.contact` (one implementation of the physics); what is
independent is the integrator and the event location. Its per-collision
rebound speeds are the reference every strategy is judged against.

Not real-time safe (offline reference).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ._jit import kernel
from .dynamics import (
    SERVICER,
    TARGET,
    _pair_derivative,
    body_row,
    relative_kinetic_energy,
    tool_relative_state,
)
from .facility.contact import contact_wrench
from .fields import f8, record_class
from .math3d import dot, sub

__all__ = [
    "TruthResult",
    "simulate_truth",
    "truth_derivative",
    "Collision",
    "relative_angular_velocity",
]


#: the fields of the model record the truth reads (the controller's and the facility's)
TRUTH_FIELDS = ("dt", "mass", "inertia", "inertia_inv", "R_tc_S", "p_tc_S", "R_sc_tool",
                "p_sc_tool", "faces")  # fmt: skip

_Scratch = record_class(
    "TruthScratch",
    (f8("bodies", (2, 13), "m | m/s | - | rad/s", "both satellites, dynamics.py layout"),),
    "Scratch state of the ground truth's compiled right-hand side.",
)


@kernel
def _load(y, d):
    for i in range(2):
        for j in range(13):
            d.bodies[i, j] = y[13 * i + j]


@kernel(_nrt=True)
def truth_derivative(y, M, D):
    """``dy/dt`` of both satellites (26 states) under the contact wrench of state ``y``.

    ``M``, ``D``: the model's record and a scratch data record (the state is
    copied into it, so these kernels share their compiled callees with the
    tick's). Not real-time safe (returns a new array, for ``solve_ivp``).
    """
    m = M[0]
    d = D[0]
    _load(y, d)
    R_S_tool, p_S, v_S, w_S = tool_relative_state(
        d.bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
    )
    F_S, M_S, pen = contact_wrench(m.faces, p_S, v_S)
    kt, ks = _pair_derivative(
        body_row(d.bodies, TARGET), body_row(d.bodies, SERVICER), F_S, M_S, m.R_tc_S, m.p_tc_S,
        m.mass, m.inertia, m.inertia_inv,
    )  # fmt: skip
    out = np.empty(26)
    for j in range(13):
        out[13 * TARGET + j] = kt[j]
        out[13 * SERVICER + j] = ks[j]
    return out


@kernel(_nrt=True)
def _port_states(Y, M, D):
    """Per row of ``Y`` (n, 26): tool position, velocity (sensor frame), wrench,
    penetration of each face, and the relative kinetic energy: (n, 12 + nf + 1)."""
    m = M[0]
    d = D[0]
    nf = m.faces.shape[0]
    out = np.empty((Y.shape[0], 13 + nf))
    for i in range(Y.shape[0]):
        _load(Y[i], d)
        R_S_tool, p_S, v_S, w_S = tool_relative_state(
            d.bodies, m.R_tc_S, m.p_tc_S, m.R_sc_tool, m.p_sc_tool
        )
        F_S, M_S, pen = contact_wrench(m.faces, p_S, v_S)
        for j in range(3):
            out[i, j] = p_S[j]
            out[i, 3 + j] = v_S[j]
            out[i, 6 + j] = F_S[j]
            out[i, 9 + j] = M_S[j]
        for f in range(nf):
            n = (m.faces[f, 3], m.faces[f, 4], m.faces[f, 5])
            out[i, 12 + f] = -dot(sub(p_S, (m.faces[f, 0], m.faces[f, 1], m.faces[f, 2])), n)
        out[i, 12 + nf] = relative_kinetic_energy(d.bodies, m.mass, m.inertia)
    return out


_NAN3 = (math.nan, math.nan, math.nan)


@dataclass
class Collision:
    """One contact interval of the ground truth.

    Attributes
    ----------
    t_start_s, t_end_s : float
        Contact start and end [s]: the exact events where the penetration of
        the face crosses zero.
    speed_in_mps, speed_out_mps : float
        ``||v_S||`` of the tool tip at the start and at the end [m/s].
    peak_force_N : float
        The largest ``||F||`` of the contact [N].
    face : int
        The face touched (row of the contact faces).
    velocity_out_mps : 3-tuple
        The tool tip's velocity relative to the target at the end, sensor
        axes [m/s] (the rebound; ``speed_out_mps`` is its norm).
    angular_velocity_out_radps : 3-tuple
        The relative angular velocity of the bodies at the end,
        ``R_N_S^T (omega_s - omega_t)``, sensor axes [rad/s]
        (:func:`relative_angular_velocity`; the loop's ``des_w*``).
    kinetic_energy_out_J : float
        The kinetic energy of both bodies at the end, system CoM frame [J].
    """

    t_start_s: float
    t_end_s: float
    speed_in_mps: float
    speed_out_mps: float
    peak_force_N: float
    face: int
    velocity_out_mps: tuple = _NAN3
    angular_velocity_out_radps: tuple = _NAN3
    kinetic_energy_out_J: float = math.nan


def _quat_mat(q) -> np.ndarray:
    """Rotation matrix of a scalar-first unit quaternion (numpy, offline)."""
    w, x, y, z = q
    return np.array(
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    )


def relative_angular_velocity(state: np.ndarray, R_tc_S: np.ndarray) -> np.ndarray:
    """Relative angular velocity of the servicer w.r.t. the target, sensor axes.

    The same quantity as :func:`spacehil.dynamics.tool_relative_state`'s
    ``omega_S`` (and the loop's ``des_wx_radps`` ...), in numpy for the
    ground truth's few samples (no compiled call, no new specialisation).

    Parameters
    ----------
    state : (26,) or (2, 13) array
        Both bodies, :mod:`spacehil.dynamics` layout (target first; body
        rates in body axes, quaternions scalar-first).
    R_tc_S : (9,) or (3, 3) array
        The sensor frame in the target CoM frame (row-major).

    Returns
    -------
    (3,) ndarray
        ``R_N_S^T (omega_s - omega_t)`` [rad/s].
    """
    b = np.asarray(state, dtype=np.float64).reshape(2, 13)
    bt, bs = b[int(TARGET)], b[int(SERVICER)]
    R_N_tc = _quat_mat(bt[6:10])
    R_N_sc = _quat_mat(bs[6:10])
    R_N_S = R_N_tc @ np.asarray(R_tc_S, dtype=np.float64).reshape(3, 3)
    return R_N_S.T @ (R_N_sc @ bs[10:13] - R_N_tc @ bt[10:13])


@dataclass
class TruthResult:
    """Ground truth sampled at the loop's ticks, plus exact collision records."""

    t_s: np.ndarray
    states: np.ndarray  # (n, 26)
    tool_position_m: np.ndarray  # (n, 3) sensor frame
    tool_velocity_mps: np.ndarray  # (n, 3)
    force_N: np.ndarray  # (n, 3) sensor wrench force
    moment_Nm: np.ndarray  # (n, 3)
    kinetic_energy_J: np.ndarray  # (n,) in the system CoM frame
    collisions: list[Collision] = field(default_factory=list)
    n_rhs: int = 0


def simulate_truth(
    m,
    bodies0: np.ndarray,
    duration_s: float,
    t_eval: np.ndarray | None = None,
    method: str = "DOP853",
    rtol: float = 1e-10,
    atol: float = 1e-12,
) -> TruthResult:
    """Integrate the ideal two-satellite contact problem from ``bodies0``.

    Parameters
    ----------
    m : spacehil.model.Model
        Uses the satellites, the tool/sensor geometry and the contact faces.
    bodies0 : (2, 13) array
        Initial state (e.g. :func:`spacehil.model.initial_bodies`).
    duration_s : float
    t_eval : array, optional
        Sample times (default: every ``m.dt``, like the loop's ticks).
    method, rtol, atol : solve_ivp settings.
    """
    from scipy.integrate import solve_ivp  # imported here: scipy is slow to import
    from scipy.optimize import minimize_scalar

    faces = m.faces
    nf = faces.shape[0]
    D = _Scratch().arr  # scratch record
    M = m.arr
    if t_eval is None:
        n = int(round(duration_s / m.dt))
        t_eval = np.arange(n) * m.dt
    counter = [0]

    def rhs(t, y):
        counter[0] += 1
        return truth_derivative(y, M, D)

    def port_of(y):
        return _port_states(np.ascontiguousarray(y).reshape(1, 26), M, D)[0]

    def pen_of(y, f):
        return port_of(y)[12 + f]

    y = bodies0.reshape(-1).astype(np.float64).copy()
    t = 0.0
    segments: list = []  # (t0, t1, sol, contact_face or -1)
    p0 = port_of(y)[12 : 12 + nf]
    face = int(np.argmax(p0)) if np.max(p0) > 0 else -1
    guard = 0
    while t < duration_s - 1e-15 and guard < 100_000:
        guard += 1
        events = []
        if face < 0:
            for f in range(nf):
                ev = lambda tt, yy, f=f: pen_of(yy, f)  # noqa: E731
                ev.terminal = True
                ev.direction = 1.0
                events.append(ev)
        else:
            ev = lambda tt, yy, f=face: pen_of(yy, f)  # noqa: E731
            ev.terminal = True
            ev.direction = -1.0
            events.append(ev)
        max_step = np.inf if face < 0 else 0.01
        # a rotating free flight lets the solver try huge steps whose stages
        # overflow (quaternions); it rejects them by itself: no warning
        with np.errstate(over="ignore", invalid="ignore"):
            sol = solve_ivp(
                rhs,
                (t, duration_s),
                y,
                method=method,
                rtol=rtol,
                atol=atol,
                events=events,
                dense_output=True,
                max_step=max_step,
            )
        if sol.status < 0:
            raise RuntimeError(f"ground truth integration failed at t = {t:.6g} s: {sol.message}")
        segments.append((t, float(sol.t[-1]), sol.sol, face))
        y = sol.y[:, -1].copy()
        t = float(sol.t[-1])
        if sol.status == 1:  # an event ended the segment
            if face < 0:
                hit = [i for i, te in enumerate(sol.t_events) if len(te)]
                face = hit[0] if hit else -1
            else:
                face = -1
        else:
            break
    if t < duration_s - 1e-9:
        raise RuntimeError(
            f"ground truth stopped at t = {t:.6g} s of {duration_s:g} s after {guard} contact "
            "segments (the contact chatters: check the contact parameters)"
        )

    # sample at the ticks, segment by segment (OdeSolution takes arrays)
    t_eval = np.asarray(t_eval, dtype=np.float64)
    states = np.empty((len(t_eval), 26))
    filled = np.zeros(len(t_eval), dtype=bool)
    for t0, t1, s, _ in segments:
        sel = (~filled) & (t_eval >= t0) & (t_eval <= t1)
        if np.any(sel):
            states[sel] = s(t_eval[sel]).T
            filled |= sel
    if not np.all(filled):  # beyond the last segment (only after a failed integration)
        states[~filled] = segments[-1][2](segments[-1][1])
    port = _port_states(np.ascontiguousarray(states), M, D)
    ke = port[:, 12 + nf]

    collisions: list[Collision] = []
    for t0, t1, s, f in segments:
        if f < 0:
            continue
        ps0 = port_of(s(t0))
        y1 = s(t1)
        ps1 = port_of(y1)

        def neg_force(tt, s=s):
            return -float(np.linalg.norm(port_of(s(tt))[6:9]))

        grid = np.linspace(t0, t1, 401)
        vals = np.linalg.norm(_port_states(np.ascontiguousarray(s(grid).T), M, D)[:, 6:9], axis=1)
        i_max = int(np.argmax(vals))
        lo, hi = grid[max(i_max - 1, 0)], grid[min(i_max + 1, len(grid) - 1)]
        res = minimize_scalar(neg_force, bounds=(lo, hi), method="bounded", options={"xatol": 1e-9})
        peak = max(float(vals[i_max]), float(-res.fun))
        collisions.append(
            Collision(
                t_start_s=t0,
                t_end_s=t1,
                speed_in_mps=float(np.linalg.norm(ps0[3:6])),
                speed_out_mps=float(np.linalg.norm(ps1[3:6])),
                peak_force_N=peak,
                face=f,
                velocity_out_mps=tuple(float(x) for x in ps1[3:6]),
                angular_velocity_out_radps=tuple(
                    float(x) for x in relative_angular_velocity(y1, m.R_tc_S)
                ),
                kinetic_energy_out_J=float(ps1[12 + nf]),
            )
        )
    # the last segment may end inside a contact at the end of the run
    if segments and segments[-1][3] >= 0 and segments[-1][1] >= duration_s - 1e-12:
        collisions = collisions[:-1]
    return TruthResult(
        t_s=t_eval,
        states=states,
        tool_position_m=port[:, 0:3],
        tool_velocity_mps=port[:, 3:6],
        force_N=port[:, 6:9],
        moment_Nm=port[:, 9:12],
        kinetic_energy_J=ke,
        collisions=collisions,
        n_rhs=counter[0],
    )
