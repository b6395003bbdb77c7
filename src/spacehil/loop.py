"""The simulated testbed's tick: ``facility.read -> safety -> controller -> facility.write``.

One tick ``k`` (time ``t = k T``; time is an integer tick, never accumulated):

1. :func:`~spacehil.facility.sim.facility_read` (simulation only): the robot
   follows the delayed command, the contact and the F/T sensor give the
   :data:`~spacehil.boundary.Measurement`;
2. the safety monitor (:mod:`spacehil.controller.safety`);
3. the controller (:mod:`spacehil.controller.tick`): measurement check,
   contact gate, compensation, port energy, free-floating dynamics, command;
4. :func:`~spacehil.facility.sim.facility_write`: the
   :data:`~spacehil.boundary.Command` enters the robot's delay ring.

Steps 2-3 are the very :func:`~spacehil.controller.controller_tick` a
real-time runner calls against a real rig, called (not inlined: one compiled
body, so a loop here and a step-by-step drive from Python give bit-identical
results, tested) from a compiled loop over many ticks (:func:`run_ticks`),
with the sensor noise of each tick drawn outside. Faults stop the loop with
a :mod:`spacehil.status` code; the Python runner turns that into a typed
error carrying everything computed so far. The kernels are real-time safe;
:class:`Sim` and the builders are not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import compensation, status, trackscan
from ._jit import kernel
from ._rebind import rebind
from .boundary import Command, Measurement
from .controller.command import command_from_bodies
from .controller.records import build_controller, robot_geometry
from .controller.tick import controller_tick, update_relative_state
from .facility.sim import build_facility, facility_read, facility_write, push_command, robot_follow
from .logcols import N_BUILTIN_COLUMNS, column_names, n_columns
from .logcols import col as col
from .math3d import quat_exp, quat_mul, quat_normalize
from .trackscan import track_tick

__all__ = [
    "Sim",
    "build_sim",
    "tick",
    "run_ticks",
    "preroll",
    "COLUMNS",
    "N_COLUMNS",
    "col",
    "kernels",
]

#: the built-in log columns (a plug-in strategy appends its own: logcols.column_names())
COLUMNS: tuple[str, ...] = column_names()[:N_BUILTIN_COLUMNS]
N_COLUMNS = N_BUILTIN_COLUMNS


@dataclass
class Sim:
    """The simulated testbed of one run: facility, controller and boundary records.

    Attributes
    ----------
    fm, fd : Record
        Facility model and data.
    cm, cd : Record
        Controller model and data.
    meas, cmd : Record
        The :data:`~spacehil.boundary.Measurement` and :data:`~spacehil.boundary.Command`.
    """

    fm: object
    fd: object
    cm: object
    cd: object
    meas: object
    cmd: object

    @property
    def status(self) -> int:
        """The :mod:`spacehil.status` code that stopped the run (0 while running)."""
        return int(self.cd.status)

    def counters(self) -> dict:
        """The run's fault and limit counters.

        Returns
        -------
        dict
            ``sensor_faults``, ``axis_limited_ticks``, ``rail_faults``.
        """
        return {
            "sensor_faults": int(self.cd.sensor_faults),
            "axis_limited_ticks": int(self.fd.limited_axis_ticks),
            "rail_faults": int(self.cd.rail_faults),
        }

    def args(self) -> tuple:
        """The records as the compiled kernels take them (1-element arrays).

        Returns
        -------
        tuple
            ``(FM, FD, CM, CD, MEAS, CMD)``.
        """
        return (self.fm.arr, self.fd.arr, self.cm.arr, self.cd.arr, self.meas.arr, self.cmd.arr)


def build_sim(sc) -> Sim:
    """The records of a simulated run of a validated scenario (once per run).

    Parameters
    ----------
    sc : spacehil.config.Scenario

    Returns
    -------
    Sim
    """
    cm, cd = build_controller(sc)
    fm, fd = build_facility(sc, robot_geometry(sc))
    return Sim(fm, fd, cm, cd, Measurement(), Command())


@kernel(inline="always")
def tick(fm, fd, CM, CD, MEAS, CMD, noise, log, i, full=True):
    """One simulated HIL tick: read, safety, controller, write.

    Parameters
    ----------
    fm, fd : records
        Facility model and data (``Record.arr[0]``).
    CM, CD, MEAS, CMD : 1-element record arrays
        Controller model and data, measurement and command (``Record.arr``),
        as :func:`~spacehil.controller.controller_tick` takes them.
    noise : 6-tuple
        This tick's standard normal draws for the sensor channels.
    log : (n, n_columns) array
        The log; row ``i`` is this tick's (written).
    i : int
    full : bool
        Log the whole row (False: a scratch row, see
        :func:`~spacehil.controller.tick.controller_step`).

    Returns
    -------
    int
        ``status.OK`` or the stop or fault that ended the tick before its command.
    """
    facility_read(fm, fd, noise, MEAS[0], log, i)
    st = controller_tick(CM, CD, MEAS, CMD, log, i, full)
    if st != status.OK:
        return st
    facility_write(fm, fd, CMD[0])
    return status.OK


@kernel
def _run_ticks(FM, FD, CM, CD, MEAS, CMD, noise, log, trk, ev):
    """Compiled loop of :func:`run_ticks` over the 1-element record arrays."""
    fm = FM[0]
    fd = FD[0]
    cd = CD[0]
    n = noise.shape[0]
    keep = log.shape[0] >= n  # else one scratch row, overwritten every tick
    for i in range(n):
        r = i if keep else 0
        w = (noise[i, 0], noise[i, 1], noise[i, 2], noise[i, 3], noise[i, 4], noise[i, 5])
        st = tick(fm, fd, CM, CD, MEAS, CMD, w, log, r, keep)
        track_tick(log, r, trk, ev)  # the faulting tick's row too
        if st != status.OK:
            cd.status = st
            return i
    return n


_KERNELS: dict[int, tuple] = {}


def kernels() -> tuple:
    """The compiled loop and controller tick for the registered strategies.

    With only built-in strategies they are the cached module kernels; after a
    plug-in is registered, copies compiled with the plug-ins' dispatch
    (:mod:`spacehil._rebind`).

    Returns
    -------
    tuple
        ``(run_ticks_kernel, controller_tick_kernel)``.
    """
    v = compensation.registry_version()
    if v not in _KERNELS:
        plugin = compensation.plugin_dispatch()
        if plugin is None:
            _KERNELS[v] = (_run_ticks, controller_tick)
        else:
            memo: dict = {}
            _KERNELS[v] = (
                rebind(_run_ticks, "_plugin_step", plugin, memo),
                rebind(controller_tick, "_plugin_step", plugin, memo),
            )
    return _KERNELS[v]


def run_ticks(
    sim: Sim,
    noise: np.ndarray,
    log: np.ndarray,
    track: np.ndarray | None = None,
    events: np.ndarray | None = None,
) -> int:
    """Run ``len(noise)`` ticks of a :class:`Sim`.

    Parameters
    ----------
    sim : Sim
    noise : (n, 6) array
        Row ``i`` (standard normal draws) feeds tick ``i``.
    log : (n, n_columns) or (1, n_columns) array
        Row ``i`` is tick ``i``'s (every column written; NaN where a faulting
        tick did not get); a log of one row is a scratch row every tick
        overwrites (when only the tracker is wanted: sweeps).
    track : (trackscan.N_STATE,) array, optional
        The collision tracker's state (:func:`spacehil.trackscan.new_state`),
        carried from chunk to chunk (:class:`spacehil.tracking.RunTracker`);
        default a fresh one, for a caller that wants the log only.
    events : (>= trackscan.event_capacity(n), EVENT_WIDTH) array, optional
        Receives the tracker's events from row ``track[S_N_EV]`` on.

    Returns
    -------
    int
        The number of ticks completed; the fault (if any) is ``sim.status``.
    """
    n = len(noise)
    if log.shape[0] < n and log.shape[0] != 1:
        raise ValueError(f"log has {log.shape[0]} rows for {n} ticks (needs that many, or 1)")
    if log.shape[1] != n_columns():
        raise ValueError(f"log must have {n_columns()} columns, got {log.shape[1]}")
    if track is None:
        track = trackscan.new_state(float(sim.cm.force_off))
    elif track.shape != (trackscan.N_STATE,):
        raise ValueError(f"track must be ({trackscan.N_STATE},), got {track.shape}")
    need = int(track[trackscan.S_N_EV]) + trackscan.event_capacity(n)
    if events is None:
        events = np.empty((need, trackscan.EVENT_WIDTH))
    elif events.shape[0] < need or events.shape[1] != trackscan.EVENT_WIDTH:
        raise ValueError(
            f"events must be (>= {need}, {trackscan.EVENT_WIDTH}) for {n} ticks, got {events.shape}"
        )
    loop = kernels()[0]
    return int(loop(*sim.args(), noise, log, track, events))


@kernel
def _ramp(j, n_ramp):
    """Smoothstep velocity fraction 0 -> 1 over the first ``n_ramp`` pre-roll ticks."""
    if j >= n_ramp:
        return 1.0
    x = j / n_ramp
    return x * x * (3.0 - 2.0 * x)


def preroll(sim: Sim, n_warm: int) -> int:
    """Bring the robot from rest into steady free-flight following before t = 0.

    Parameters
    ----------
    sim : Sim
    n_warm : int
        Pre-roll ticks.

    Returns
    -------
    int
        A :mod:`spacehil.status` code.
    """
    return int(_preroll(sim.fm.arr, sim.fd.arr, sim.cm.arr, sim.cd.arr, n_warm))


@kernel
def _preroll(FM, FD, CM, CD, n_warm):
    """The pre-roll of :func:`preroll` on the record arrays.

    The paper's step (1): the simulator follows the initial motion before the
    first collision. Over ``n_warm`` ticks before ``t = 0`` the desired
    trajectory is the free flight that arrives at the initial state, with the
    velocities (and body rates) ramped smoothly from zero over the first half
    (so the robot starts at rest on its first pose) and constant over the
    second half (so delays and lags settle). The dynamics state itself is not
    touched; the counters are reset afterwards.
    """
    fm = FM[0]
    fd = FD[0]
    m = CM[0]
    d = CD[0]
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
        if st != status.OK:
            return st
        if j == 0:  # the robot starts at rest on the first pose
            for a in range(7):
                fd.q_act[a] = d.q_cmd[a]
                fd.qd_act[a] = 0.0
            for r in range(fm.cmd_len):
                for a in range(7):
                    fd.cmd_buf[r, a] = d.q_cmd[a]
        else:
            robot_follow(fm, fd)
            push_command(fm, fd, d.q_cmd)
    fd.limited_axis_ticks = 0
    fd.fk_age = 0  # the facility's joint sines and cosines: exact at the first tick
    d.rail_faults = 0
    d.fk_age = 0  # and the controller's
    d.ik_age = 0  # and the IK angles
    for a in range(7):
        d.q_prev[a] = fd.q_act[a]
    update_relative_state(m, d)
    return status.OK


_TRUTH_MODEL: list = []


def truth_model(sim: Sim):
    """The record the ground truth reads: the satellites (controller) and the contact (facility).

    Parameters
    ----------
    sim : Sim

    Returns
    -------
    Record
        With the fields :data:`spacehil.truth.TRUTH_FIELDS`.
    """
    from .fields import record_class
    from .truth import TRUTH_FIELDS

    def owner(name):
        return sim.cm if name in sim.cm.dtype.names else sim.fm

    if not _TRUTH_MODEL:
        _TRUTH_MODEL.append(
            record_class(
                "TruthModel",
                [type(owner(n)).field(n) for n in TRUTH_FIELDS],
                "What the ground truth reads of the model: satellites, geometry, contact.",
            )
        )
    return _TRUTH_MODEL[0](**{n: getattr(owner(n), n) for n in TRUTH_FIELDS})
