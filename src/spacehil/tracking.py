"""A run's collisions and energy ends, from the loop's tracker events chunk by chunk.

The compiled loop tracks every tick itself (:mod:`spacehil.trackscan`): a
few running numbers in a state vector and an event at each change of the
contact gate and of the real contact. A :class:`RunTracker` owns that state
and the event buffer, and after each chunk (:meth:`RunTracker.consume`)
turns the events into what the summary needs: the collisions (the records of
:class:`~spacehil.metrics.CollisionTracker`), the identifier's update
counts, the first and last energies, and what the fidelity figures need
beside the collisions (the port's velocity and angular velocity and the
kinetic energy at each collision's end, the intervals of real contact:
:class:`PortTracker`). It never needs the whole time series, so memory stays
flat however long the run (a few numbers per collision).

The same quantities from whole arrays (a saved log, a test's synthetic
signals): :func:`track_rows` makes the :data:`TRACK_ROWS` of a log, which
:class:`~spacehil.metrics.CollisionTracker`, :class:`EnergyEnds` and
:class:`PortTracker` take chunk by chunk; they are the reference the
compiled scan is tested against. Offline analysis, not real-time code.
"""

from __future__ import annotations

import math

import numpy as np

from . import trackscan as ts
from .config import Scenario
from .logcols import col
from .metrics import _add_coefficients, settle_index

__all__ = [
    "RunTracker",
    "EnergyEnds",
    "PortTracker",
    "initial_speed",
    "TRACK_ROWS",
    "track_rows",
]

#: The rows of a track array (:func:`track_rows`): the log columns the
#: trackers read, then three norms.
TRACK_ROWS = (
    "t_s", "in_contact", "k_hat_N_per_m", "c_hat_Ns_per_m", "id_updated", "kinetic_energy_J",
    "E_port_J", "penetration_m", "des_vx_mps", "des_vy_mps", "des_vz_mps", "des_wx_radps",
    "des_wy_radps", "des_wz_radps", "F_mea_norm_N", "v_des_norm_mps", "F_true_norm_N",
    "comp_wrench_zero",
)  # fmt: skip
_T = {name: i for i, name in enumerate(TRACK_ROWS)}
_NORMS = {"F_mea_norm_N": "mea_Fx_N", "v_des_norm_mps": "des_vx_mps", "F_true_norm_N": "true_Fx_N"}


def track_rows(log: np.ndarray) -> np.ndarray:
    """The track rows of a logged run, for the array-based trackers.

    Parameters
    ----------
    log : (n, n_columns) array
        A run's log (``result.log``).

    Returns
    -------
    (len(TRACK_ROWS), n) array
        One row per :data:`TRACK_ROWS` entry; the norms are
        ``sqrt(x*x + y*y + z*z)`` of the three columns, and
        ``comp_wrench_zero`` is 1 where the six ``comp_*`` columns are 0.
    """
    x = np.empty((len(TRACK_ROWS), log.shape[0]))
    for k, name in enumerate(TRACK_ROWS):
        if name == "comp_wrench_zero":
            c = col("comp_Fx_N")
            x[k] = np.all(log[:, c : c + 6] == 0.0, axis=1)
        elif name in _NORMS:
            c = col(_NORMS[name])
            a, b, d = log[:, c], log[:, c + 1], log[:, c + 2]
            x[k] = np.sqrt(a * a + b * b + d * d)
        else:
            x[k] = log[:, col(name)]
    return x


def initial_speed(sc: Scenario) -> float:
    """Return the initial relative speed of a scenario (the CoV's reference).

    Parameters
    ----------
    sc : Scenario

    Returns
    -------
    float
        ``||initial.relative_velocity_mps||`` [m/s].
    """
    return float(np.linalg.norm(sc.initial.relative_velocity_mps))


class EnergyEnds:
    """First and last port/kinetic energies of a run, chunk by chunk (track rows).

    Attributes
    ----------
    ke0, ke1 : float or None
        The first and last kinetic energy [J] (None before any row).
    e1 : float or None
        The last port energy [J].
    n_rows : int
        Rows seen (the last one is the final energies' tick).
    """

    def __init__(self):
        self.ke0 = self.ke1 = self.e1 = None
        self.n_rows = 0

    def update(self, x: np.ndarray) -> None:
        """Take one chunk of track rows.

        Parameters
        ----------
        x : ndarray
            ``(len(TRACK_ROWS), r)``.
        """
        n = x.shape[1]
        self.n_rows += n
        if n:
            ke, e = x[_T["kinetic_energy_J"]], x[_T["E_port_J"]]
            if self.ke0 is None:
                self.ke0 = float(ke[0])
            self.ke1 = float(ke[-1])
            self.e1 = float(e[-1])


_V = [_T[f"des_v{a}_mps"] for a in "xyz"]
_W = [_T[f"des_w{a}_radps"] for a in "xyz"]


class PortTracker:
    """Per-collision port state and the intervals of real contact, chunk by chunk.

    What the fidelity figures (:func:`spacehil.metrics.fidelity_table`) need
    of a rendered run beside its collision records, kept apart from them (the
    collision records are the golden reference and keep their keys):

    * at every end of a gate interval (keyed by the tick a collision
      record's ``i_end`` names): the port velocity ``v_des``, the relative
      angular velocity ``w_des`` (sensor axes) and the kinetic energy at the
      rebound, the first tick from the closing on at which the rendered
      wrench is zero while the gate stays shut (the closing tick's where
      there is none: :mod:`spacehil.metrics`);
    * every interval of *real* contact: the facility's penetration
      (``penetration_m``) above zero, its start and end located between ticks
      by linear interpolation of the penetration. A collision's contact
      duration is the span of the real-contact intervals that overlap its
      gate interval (the gate opens late and closes late by the sensor's
      thresholds and lag; the mechanisms touch from the first crossing to
      the last).

    Attributes
    ----------
    ends : dict of int -> dict
        Keyed by the global tick of each gate end: ``velocity_out_mps``,
        ``angular_velocity_out_radps`` (3-lists), ``kinetic_energy_out_J``.
    intervals : list of (float, float)
        The closed intervals of real contact ``(t_touch_s, t_release_s)``.
    """

    def __init__(self):
        self.ends: dict[int, dict] = {}
        self.intervals: list[tuple[float, float]] = []
        self._n = 0
        self._in = False  # gate at the last tick seen
        self._last: tuple[float, float] | None = None  # (t, penetration) of the last tick
        self._touch: float | None = None  # start of the real contact still open
        self._settling: int | None = None  # the closing (global tick) waiting for its rebound

    def _port_at(self, i_end: int, x: np.ndarray, j: int) -> None:
        self.gate_end(
            i_end,
            [float(x[r, j]) for r in _V],
            [float(x[r, j]) for r in _W],
            float(x[_T["kinetic_energy_J"], j]),
        )

    def update(self, x: np.ndarray) -> None:
        """Take one chunk of track rows.

        Parameters
        ----------
        x : ndarray
            ``(len(TRACK_ROWS), r)``: the chunk's ticks, in order.
        """
        n = x.shape[1]
        if n == 0:
            return
        t = x[_T["t_s"]]
        gate = x[_T["in_contact"]] > 0.5
        prev = np.empty(n, dtype=bool)
        prev[0] = self._in
        prev[1:] = gate[:-1]
        ok = np.flatnonzero((x[_T["comp_wrench_zero"]] > 0.5) & ~gate)
        opens = np.flatnonzero(gate & ~prev)
        if self._settling is not None:  # a closing of an earlier chunk
            j, pending = settle_index(ok, opens, 0)
            if j is not None:
                self._port_at(self._settling, x, j)
            if not pending:
                self._settling = None
        for i in np.flatnonzero(prev & ~gate):
            i = int(i)
            self._port_at(self._n + i, x, i)
            j, pending = settle_index(ok, opens, i)
            if j is not None:
                self._port_at(self._n + i, x, j)
            self._settling = self._n + i if pending else None
        self._in = bool(gate[-1])
        pen = x[_T["penetration_m"]]
        touching = pen > 0.0  # NaN (a faulting tick, a real rig): not touching
        was = np.empty(n, dtype=bool)
        was[0] = self._last is not None and self._last[1] > 0.0
        was[1:] = touching[:-1]
        for i in np.flatnonzero(touching != was):
            i = int(i)
            if i > 0:
                t0, p0 = float(t[i - 1]), float(pen[i - 1])
            elif self._last is not None:
                t0, p0 = self._last
            else:  # in contact at the first tick of the run
                t0, p0 = float(t[0]), math.nan
            self.crossing(bool(touching[i]), t0, p0, float(t[i]), float(pen[i]))
        self._last = (float(t[-1]), float(pen[-1]))
        self._n += n

    def gate_end(self, i: int, v: list[float], w: list[float], ke: float) -> None:
        """Take one end of a gate interval.

        Parameters
        ----------
        i : int
            Its global tick.
        v, w : list of float
            The port velocity [m/s] and relative angular velocity [rad/s]
            there (sensor axes).
        ke : float
            The kinetic energy there [J].
        """
        self.ends[i] = {
            "velocity_out_mps": v,
            "angular_velocity_out_radps": w,
            "kinetic_energy_out_J": ke,
        }

    def crossing(self, touching: bool, t0: float, p0: float, t1: float, p1: float) -> None:
        """Take one change of the real contact between two ticks.

        Parameters
        ----------
        touching : bool
            True where the contact starts at the second tick, False where it ends.
        t0, p0 : float
            Time [s] and penetration [m] at the tick before (``p0`` NaN at
            the run's first tick).
        t1, p1 : float
            The same at the tick of the change.
        """
        tc = _crossing(t0, p0, t1, p1)
        if touching:
            self._touch = tc
        elif self._touch is not None:
            self.intervals.append((self._touch, tc))
            self._touch = None

    def records(self, collisions: list[dict]) -> list[dict]:
        """The port state and the real contact of each collision record.

        Parameters
        ----------
        collisions : list of dict
            The run's collision records
            (:meth:`spacehil.metrics.CollisionTracker.records`: ``i_end``,
            ``t_start_s``, ``t_end_s``).

        Returns
        -------
        list of dict
            One per record, in order: ``velocity_out_mps``,
            ``angular_velocity_out_radps``, ``kinetic_energy_out_J`` (at the
            record's ``i_end``), ``contact_start_s``, ``contact_end_s`` and
            ``duration_s`` of the real contact (NaN where the gate's interval
            met none: a contact the sensor saw but the mechanisms did not
            make, e.g. noise).
        """
        nan3 = [math.nan] * 3
        starts = np.array([a for a, _ in self.intervals])
        stops = np.array([b for _, b in self.intervals])
        out = []
        for c in collisions:
            rec = dict(
                self.ends.get(
                    c["i_end"],
                    {
                        "velocity_out_mps": nan3,
                        "angular_velocity_out_radps": nan3,
                        "kinetic_energy_out_J": math.nan,
                    },
                )
            )
            # the real-contact intervals overlapping [t_start, t_end]
            lo = int(np.searchsorted(stops, c["t_start_s"], side="left"))
            hi = int(np.searchsorted(starts, c["t_end_s"], side="right"))
            if hi > lo:
                a, b = float(starts[lo]), float(stops[hi - 1])
                rec.update(contact_start_s=a, contact_end_s=b, duration_s=b - a)
            else:
                rec.update(contact_start_s=math.nan, contact_end_s=math.nan, duration_s=math.nan)
            out.append(rec)
        return out


def _crossing(t0: float, p0: float, t1: float, p1: float) -> float:
    """Time where the penetration crosses zero between two ticks (linear interpolation).

    ``t1`` where the previous value is not finite or equal to the new one.
    """
    if not (math.isfinite(p0) and math.isfinite(p1)) or p1 == p0:
        return t1 if math.isfinite(p1) else t0
    return t0 + (t1 - t0) * (-p0) / (p1 - p0)


class RunTracker:
    """The collisions and energy ends of a run, from the compiled loop's tracker events.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (gate release threshold, initial speed).

    Attributes
    ----------
    state : ndarray
        The compiled tracker's state (:func:`spacehil.trackscan.new_state`),
        passed to :func:`spacehil.loop.run_ticks` with :meth:`events_for`.
    energy : EnergyEnds
    port : PortTracker
    """

    def __init__(self, scenario: Scenario):
        self.state = ts.new_state(scenario.detection.force_off_N)
        self.v0_mps = initial_speed(scenario)
        self._events = np.empty((0, ts.EVENT_WIDTH))
        self._records: list[dict] = []
        self._open: dict | None = None
        self._settling: tuple[int, dict | None] | None = None  # (i_end, its record)
        self.energy = EnergyEnds()
        self.port = PortTracker()

    def events_for(self, ticks: int) -> np.ndarray:
        """The event buffer for a chunk of ``ticks`` ticks (grown when needed).

        Parameters
        ----------
        ticks : int

        Returns
        -------
        ndarray
            ``(>= event_capacity(ticks), EVENT_WIDTH)``.
        """
        need = ts.event_capacity(ticks)
        if self._events.shape[0] < need:
            self._events = np.empty((need, ts.EVENT_WIDTH))
        return self._events

    def consume(self) -> None:
        """Take the events of the chunk just run and empty the buffer."""
        st = self.state
        n_ev = int(st[ts.S_N_EV])
        for e in self._events[:n_ev].tolist():
            kind, i = e[0], int(e[1])
            if kind == ts.START:
                self._settling = None
                self._open = {
                    "i_start": i,
                    "t_start_s": e[2],
                    "speed_in_mps": e[3],
                    "peak_force_N": -math.inf,
                    "peak_true_force_N": -math.inf,
                }
            elif kind == ts.END:
                if self._open is not None:
                    rec = self._open
                    rec["peak_force_N"] = max(rec["peak_force_N"], e[6])
                    rec["peak_true_force_N"] = max(rec["peak_true_force_N"], e[7])
                    rec["i_end"] = i
                    rec["t_end_s"] = e[2]
                    rec["speed_out_mps"] = e[3]
                    rec["k_hat_N_per_m"] = e[4]
                    rec["c_hat_Ns_per_m"] = e[5]
                    self._records.append(rec)
                    self._open = None
                    self._settling = (i, rec)
                else:
                    self._settling = (i, None)
                self.port.gate_end(i, e[8:11], e[11:14], e[14])
            elif kind == ts.SETTLE:
                if self._settling is not None:  # the rebound, once the wrench has ended
                    i_end, rec = self._settling
                    if rec is not None:
                        rec["speed_out_mps"] = e[3]
                    self.port.gate_end(i_end, e[8:11], e[11:14], e[14])
                    self._settling = None
            else:
                self.port.crossing(kind == ts.TOUCH, e[2], e[3], e[4], e[5])
        st[ts.S_N_EV] = 0.0
        en = self.energy
        en.n_rows = int(st[ts.S_N])
        if en.n_rows:
            en.ke0 = float(st[ts.S_KE0])
            en.ke1 = float(st[ts.S_KE1])
            en.e1 = float(st[ts.S_E1])

    def collisions(self) -> list[dict]:
        """Return the finished collisions, with CoV and CoF.

        Returns
        -------
        list of dict
            The records of :meth:`spacehil.metrics.CollisionTracker.records`.
        """
        return _add_coefficients([dict(r) for r in self._records], self.v0_mps)

    def port_records(self) -> list[dict]:
        """Return the port state and real contact of each finished collision.

        Returns
        -------
        list of dict
            :meth:`PortTracker.records` of :meth:`collisions`, in the same order.
        """
        return self.port.records(self.collisions())

    @property
    def n_updates(self) -> int:
        """Identifier updates seen."""
        return int(self.state[ts.S_N_UPD])

    @property
    def n_negative(self) -> int:
        """Identifier updates seen with a negative raw damping estimate."""
        return int(self.state[ts.S_N_NEG])
