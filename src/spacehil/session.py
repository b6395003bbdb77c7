"""One run of a scenario, in reusable parts: the compiled simulation, the pre-roll, the noise.

A :class:`Session` is the state of one HIL run built from a validated
:class:`~spacehil.config.Scenario`: the compiled simulation's records
(:class:`spacehil.loop.Sim`), its pre-roll, the sensor noise (:class:`NoiseSource`) and a method
that runs the next chunk of ticks (:meth:`Session.run_chunk`). The offline
runner (:func:`spacehil.run`), the batch workers and future real-time or sweep
runners compose it with a log sink (:mod:`spacehil.logsink`) and a collision
tracker (:mod:`spacehil.tracking`)::

    s = Session(scenario)
    s.preroll()
    sink = MemorySink(s.n_ticks)
    tracker = RunTracker(scenario)
    s.run(sink, tracker)          # or s.run_chunk(...) chunk by chunk

Every call into the core simulation (:mod:`spacehil.loop`: the facility's
and the controller's records, the compiled loop) is made here, in a few
small methods; the log's columns come from :mod:`spacehil.logcols`.

Not real-time safe itself (it allocates); the per-tick work it calls is.
"""

from __future__ import annotations

import math
import os
from typing import Protocol

import numpy as np

from . import status as _status
from .config import Scenario
from .controller.records import initial_bodies
from .errors import ConfigError, RunFault
from .facility.sensor import standard_normal_into
from .logcols import n_columns
from .loop import build_sim, preroll, run_ticks, truth_model
from .truth import TruthResult, simulate_truth

__all__ = [
    "Session",
    "NoiseSource",
    "preroll_ticks",
    "simulate_scenario_truth",
    "status_message",
    "is_safety_stop",
    "CHUNK_TICKS",
]

#: Ticks per compiled call (the longest chunk; a streamed log holds this many rows).
CHUNK_TICKS = 8192


def preroll_ticks(sc: Scenario) -> int:
    """Length of the pre-roll of a scenario.

    Twice the settling time, which is the delays plus 30 servo time constants
    and at least 0.2 s: the first half ramps the velocity up, the second half
    is steady following.

    Parameters
    ----------
    sc : Scenario
        The scenario.

    Returns
    -------
    int
        The number of pre-roll ticks.
    """
    dt = sc.sample_time_s
    lag = max(sc.robot.servo_time_constant_s, sc.rail.time_constant_s)
    delay = max(sc.robot.transport_delay_s, sc.rail.transport_delay_s)
    settle = max(delay + 30.0 * lag, 0.2)
    return 2 * int(math.ceil(settle / dt))


def status_message(code: int) -> str:
    """Describe a loop status code.

    Parameters
    ----------
    code : int
        A status of the loop (0 is ok).

    Returns
    -------
    str
        Its message, or the code itself when it has none.
    """
    return _status.message(code)


def is_safety_stop(code: int) -> bool:
    """Tell whether a status is a safety stop (an expected end, not a fault).

    Parameters
    ----------
    code : int
        A status of the loop.

    Returns
    -------
    bool
        True for the safety monitor's stops (force, speed).
    """
    return _status.is_safety_stop(code)


def simulate_scenario_truth(sc: Scenario, sim=None) -> TruthResult:
    """Simulate the ground truth of a scenario (independent of its strategy).

    Parameters
    ----------
    sc : Scenario
        The scenario.
    sim : spacehil.loop.Sim, optional
        Its records, if already built (e.g. :attr:`Session.sim`).

    Returns
    -------
    TruthResult
        The exact two-body simulation of the whole duration.
    """
    if sim is None:
        sim = build_sim(sc)
    return simulate_truth(
        truth_model(sim),
        initial_bodies(sc),
        sc.duration_s,
        method=sc.truth.method,
        rtol=sc.truth.rtol,
        atol=sc.truth.atol,
    )


class NoiseSource:
    """The sensor's standard normal draws, chunk by chunk.

    With ``thread`` each chunk is drawn in a thread while the compiled loop
    runs the previous one (both release the GIL): for single runs, where a
    second core is free. Batch workers pass ``thread=False``: there every core
    runs a loop.

    The draws are the same, in the same order, as one ``rng.standard_normal``
    per chunk in sequence (:func:`~spacehil.facility.sensor.standard_normal_into`), so
    the results do not depend on ``thread``. The first chunk is short and
    drawn at once, here, so the loop starts at once; the next ones grow by
    ``GROWTH`` up to ``chunk_ticks``, so each is drawn in less time than the
    loop takes for the one before (without the thread, every chunk is whole).
    Given the whole run's ``log`` buffer, the thread also writes one zero per
    memory page of the next chunk's rows: the operating system maps and
    zeroes fresh pages on their first write, and this way it does so on the
    other core, not inside the loop (the loop then overwrites every value).

    Parameters
    ----------
    rng : numpy.random.Generator
        The run's generator (seeded from the scenario).
    n : int
        Ticks of the run (the draws stop there).
    log : ndarray, optional
        The whole run's log buffer, whose pages the thread touches ahead.
    thread : bool
        Draw ahead in the persistent noise thread (default True).
    chunk_ticks : int
        The longest chunk.
    """

    FIRST = 256
    GROWTH = 4
    PAGE_DOUBLES = 512  # 4 KiB

    def __init__(
        self,
        rng: np.random.Generator,
        n: int,
        log: np.ndarray | None = None,
        *,
        thread: bool = True,
        chunk_ticks: int = CHUNK_TICKS,
    ):
        self.rng = rng
        self.n = n
        self.left = n
        self.log = log
        self.chunk_ticks = chunk_ticks
        self.pool = _noise_pool() if thread else None
        # without the thread nothing is gained by short chunks: whole ones
        self.size = min(self.FIRST, chunk_ticks) if self.pool is not None else chunk_ticks
        first = min(self.size, n)
        self.left -= first
        self.pending = ("now", self._draw(first)) if first > 0 else None

    def _draw(self, size: int, start: int = 0) -> np.ndarray:
        if self.log is not None and self.pool is not None:
            self.log[start : start + size].reshape(-1)[:: self.PAGE_DOUBLES] = 0.0
        return standard_normal_into(self.rng, np.empty((size, 6)))

    def _submit(self, size: int):
        size = min(size, self.left)
        start = self.n - self.left
        self.left -= size
        if size <= 0:
            return None
        return self.pool.submit(self._draw, size, start) if self.pool is not None else size

    def next(self) -> np.ndarray:
        """Return the next chunk's draws and start drawing the one after.

        Returns
        -------
        ndarray
            ``(c, 6)`` standard normal draws; ``c = 0`` once the run's are spent.
        """
        p = self.pending
        if p is None:
            noise = np.zeros((0, 6))
        elif isinstance(p, tuple):  # the first chunk, drawn in __init__
            noise = p[1]
        else:
            noise = p.result() if self.pool is not None else self._draw(p)
        self.size = min(self.size * self.GROWTH, self.chunk_ticks)
        self.pending = self._submit(self.size)
        return noise

    def close(self) -> None:
        """Let a draw still in flight finish.

        So that after a run that stopped early it touches neither the
        generator nor the log.
        """
        p, self.pending = self.pending, None
        if self.pool is not None and p is not None and not isinstance(p, tuple):
            if not p.cancel():
                p.result()


_POOL = None


def _noise_pool():
    """The one thread that draws noise ahead.

    Started on first use and kept for the process's later runs (starting a
    thread per run costs more than a short run's draws); a forked child starts
    its own.
    """
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=1, thread_name_prefix="spacehil-noise")
    return _POOL


def _forget_pool() -> None:
    global _POOL
    _POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


class RowSink(Protocol):
    """What :meth:`Session.run` needs of a log sink (see :mod:`spacehil.logsink`)."""

    prefault: np.ndarray | None

    def rows(self, start: int, count: int) -> np.ndarray:
        """Return the rows buffer for ``count`` ticks from tick ``start``."""

    def write(self, rows: np.ndarray) -> None:
        """Take the rows a chunk filled."""


class TrackConsumer(Protocol):
    """What :meth:`Session.run` needs of a tracker (see :mod:`spacehil.tracking`)."""

    state: np.ndarray

    def events_for(self, ticks: int) -> np.ndarray:
        """Return the event buffer for a chunk of ``ticks`` ticks."""

    def consume(self) -> None:
        """Take the events of the chunk just run."""


class Session:
    """One run of a scenario: the compiled simulation and its state between chunks.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario of one run (not a sweep).
    noise_thread : bool
        Draw the sensor noise ahead in a thread beside the loop (default
        True; False where every core runs a loop, e.g. batch workers). The
        results are the same either way.
    chunk_ticks : int
        The longest chunk of ticks of one compiled call.

    Attributes
    ----------
    scenario : Scenario
    model, data
        The compiled simulation's records.
    ticks_done : int
        Ticks completed so far (the pre-roll not counted).
    fault : int
        The status of the tick that stopped the run (0 while none did).

    Raises
    ------
    spacehil.errors.ConfigError
        For a scenario that defines a sweep.
    """

    def __init__(
        self, scenario: Scenario, *, noise_thread: bool = True, chunk_ticks: int = CHUNK_TICKS
    ):
        sc = scenario
        if sc.sweep is not None:
            raise ConfigError(
                f"scenario {sc.name!r} defines a sweep over {sc.sweep.parameter}; run its "
                "points with spacehil.run_sweep(...) or `spacehil compare`"
            )
        self.scenario = sc
        self.noise_thread = bool(noise_thread)
        self.chunk_ticks = int(chunk_ticks)
        self.sim = build_sim(sc)
        self.ticks_done = 0
        self.fault = 0

    @property
    def n_ticks(self) -> int:
        """Ticks of the whole run (``scenario.n_ticks``)."""
        return self.scenario.n_ticks

    @property
    def status(self) -> int:
        """The loop's current status code (0: ok)."""
        return self.sim.status

    def counters(self) -> dict[str, int]:
        """Return the run's fault and limit counters.

        Returns
        -------
        dict
            ``sensor_faults``, ``axis_limited_ticks``, ``rail_faults``.
        """
        return self.sim.counters()

    def load_loop(self) -> None:
        """Compile (or load from the cache) the tick loop with a run of no ticks.

        It runs on fresh data, so this session's state is untouched.
        """
        run_ticks(build_sim(self.scenario), np.zeros((0, 6)), np.empty((0, n_columns())))

    def preroll(self, ticks: int | None = None) -> None:
        """Run the pre-roll: the rail and the arm settle to the initial motion.

        Parameters
        ----------
        ticks : int, optional
            Its length; default :func:`preroll_ticks` of the scenario.

        Raises
        ------
        spacehil.errors.RunFault
            When the initial pose cannot be rendered (``tick = -1``).
        """
        n = preroll_ticks(self.scenario) if ticks is None else ticks
        st = preroll(self.sim, n)
        if st != 0:
            raise RunFault(
                f"pre-roll: {_status.message(st)} (the initial pose cannot be rendered; "
                "check lab.sensor_position_m, rail and initial.tool_position_m)",
                tick=-1,
            )

    def noise_source(self, log: np.ndarray | None = None) -> NoiseSource:
        """Make the run's noise source, seeded from the scenario.

        Parameters
        ----------
        log : ndarray, optional
            The whole run's log buffer (its pages are touched ahead).

        Returns
        -------
        NoiseSource
            Close it after the run.
        """
        return NoiseSource(
            np.random.default_rng(self.scenario.seed),
            self.n_ticks,
            log,
            thread=self.noise_thread,
            chunk_ticks=self.chunk_ticks,
        )

    def run_chunk(self, noise: np.ndarray, rows: np.ndarray, tracker=None) -> int:
        """Run ``len(noise)`` ticks (fewer if one faults).

        Parameters
        ----------
        noise : ndarray
            ``(c, 6)`` standard normal draws, one row per tick.
        rows : ndarray
            The log rows of the chunk: ``(c, N_COLUMNS)``, or one scratch row.
        tracker : RunTracker, optional
            Tracks the chunk's ticks (in the compiled loop) and takes its
            events afterwards (:class:`spacehil.tracking.RunTracker`).

        Returns
        -------
        int
            The rows filled: the ticks completed, plus the faulting tick's row
            when one stopped the run (then :attr:`fault` is its status).
            :attr:`ticks_done` counts the completed ticks.
        """
        c = len(noise)
        if tracker is None:
            k = int(run_ticks(self.sim, noise, rows))
        else:
            k = int(run_ticks(self.sim, noise, rows, tracker.state, tracker.events_for(c)))
            tracker.consume()
        self.fault = self.status if k < c else 0
        self.ticks_done += k
        return k + (1 if self.fault else 0)

    def run(self, sink: RowSink, tracker: TrackConsumer | None = None) -> None:
        """Run the remaining ticks chunk by chunk, up to the end or the first fault.

        Parameters
        ----------
        sink : log sink
            Gives each chunk's rows buffer and takes the filled rows
            (:mod:`spacehil.logsink`); it is not closed here.
        tracker : optional
            Tracks the ticks (:class:`spacehil.tracking.RunTracker`).
        """
        noise_src = self.noise_source(sink.prefault)
        n = self.n_ticks
        try:
            while self.ticks_done < n:
                noise = noise_src.next()  # and the next chunk's is drawn meanwhile
                rows = sink.rows(self.ticks_done, len(noise))
                r = self.run_chunk(noise, rows, tracker)
                sink.write(rows[:r])
                if self.fault:
                    break
        finally:
            noise_src.close()

    def simulate_truth(self) -> TruthResult:
        """Simulate the scenario's ground truth with this session's model.

        Returns
        -------
        TruthResult
        """
        return simulate_scenario_truth(self.scenario, self.sim)

    def __repr__(self) -> str:
        return (
            f"Session({self.scenario.name!r}, strategy={self.scenario.strategy!r}, "
            f"ticks_done={self.ticks_done}/{self.n_ticks}, fault={self.fault})"
        )
