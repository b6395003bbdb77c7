"""Run a scenario: the HIL loop over all ticks, the ground truth, the summary.

``spacehil.run(scenario)`` is the one call a notebook needs::

    import spacehil
    res = spacehil.run("scenarios/virtual_wall.toml")
    res.summary["collisions"][0]["cov"]
    res.series["des_vx_mps"]          # numpy array per logged column
    res.save("out/virtual_wall")      # summary.json, timeseries.parquet, plots

The loop runs in compiled chunks of ticks; sensor noise for each chunk is
drawn from one seeded ``numpy.random.Generator`` (PCG64), so a run is
reproducible from its scenario alone. :func:`run` is composed of reusable
parts, which a real-time runner or a sweep engine can use directly:

* :class:`spacehil.session.Session`: the compiled simulation, the pre-roll,
  the noise source and the chunk of ticks;
* :mod:`spacehil.logsink`: where the time series goes (memory, none, Parquet);
* :class:`spacehil.tracking.RunTracker`: the collisions and energies, chunk by
  chunk;
* :func:`summarize`: the summary from those.

Not real-time safe itself (it allocates the log); the per-tick work it calls is.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from ._compile import start_side_compile
from .checks import file_in_the_way, what_is_in_the_way
from .compensation import get_strategy
from .config import Scenario, as_scenario
from .errors import ConfigError, RunFault
from .logsink import make_sink
from .metrics import (
    FIDELITY_COLLISIONS,
    collision_table,
    contact_frequency,
    fidelity_summary,
    identification_summary,
    truth_collision_table,
)
from .session import CHUNK_TICKS as _DEFAULT_CHUNK_TICKS
from .session import (
    Session,
    is_safety_stop,
    preroll_ticks,
    simulate_scenario_truth,
    status_message,
)
from .tracking import RunTracker, initial_speed
from .truth import TruthResult

__all__ = [
    "run",
    "run_sweep",
    "RunResult",
    "summarize",
    "run_on",
    "RUN_ON_FACTOR",
    "preroll_ticks",
    "simulate_scenario_truth",
]

#: The longest chunk of ticks of one compiled call (read by :func:`run` at each
#: call and passed on to the session and the log sink).
CHUNK_TICKS = _DEFAULT_CHUNK_TICKS

#: How many times the scenario's duration a run is carried on for (all of it:
#: the loop has no stop on a count) to render the collisions its fidelity is
#: scored over (:func:`run_on`).
RUN_ON_FACTOR = 4.0


@dataclass
class RunResult:
    """Everything one run produced.

    Attributes
    ----------
    scenario : Scenario
    series : dict of str -> ndarray
        The logged time series, one array per column of
        :data:`spacehil.loop.COLUMNS` (units in the names).
    summary : dict
        ``collisions``, ``truth.collisions``, counters, status, version.
    truth : TruthResult or None
    """

    scenario: Scenario
    series: dict[str, np.ndarray]
    summary: dict[str, Any]
    truth: TruthResult | None = None
    log: np.ndarray = field(default=None, repr=False)

    def save(self, out_dir: str | Path, plots: bool = True) -> Path:
        """Write ``summary.json``, ``timeseries.parquet`` and (optionally) PNG plots.

        Raises
        ------
        spacehil.errors.ConfigError
            When ``out_dir`` is not a path, or is or lies inside a file (the
            result stays in memory, to be saved elsewhere).
        """
        from .results import save_result

        if not isinstance(out_dir, str | Path) or not str(out_dir).strip():
            raise ConfigError(f"out_dir: expected a folder's path, got {out_dir!r}")
        p = file_in_the_way(out_dir)
        if p is not None:
            what = what_is_in_the_way(p)
            where = f"is {what}" if p == Path(out_dir) else f"lies inside {p}, {what}"
            raise ConfigError(f"out_dir: {out_dir} {where}, not a folder")
        return save_result(self, out_dir, plots=plots)


def _compile_notice(quiet: bool) -> threading.Timer | None:
    """Say so when the compiled code takes a while to load (i.e. is being built)."""
    if quiet:
        return None
    timer = threading.Timer(
        1.5,
        lambda: print(
            "spacehil: compiling the tick (first run after installation only; "
            "cached afterwards) ...",
            file=sys.stderr,
            flush=True,
        ),
    )
    timer.daemon = True
    timer.start()
    return timer


def check_truth_argument(truth, sc: Scenario) -> None:
    """Refuse a ``truth`` that is neither a bool nor a ground truth of this run's length.

    A :class:`~spacehil.truth.TruthResult` is reused as it is (the caller
    vouches that it is the same scenario's: the truth does not depend on the
    strategy or the robot's delay); one of another length would misalign every
    figure and fail only when the result is saved.
    """
    if truth is True or truth is False:
        return
    if not isinstance(truth, TruthResult):
        raise ConfigError(
            f"truth: expected True, False or a TruthResult, got {type(truth).__name__}"
        )
    if len(truth.t_s) != sc.n_ticks:
        raise ConfigError(
            f"truth: a ground truth of {len(truth.t_s)} ticks for a run of {sc.n_ticks} "
            f"(duration_s = {sc.duration_s:g} s): not this scenario's"
        )


def run(
    scenario: Scenario | str | Path,
    strategy: str | None = None,
    *,
    truth: bool | TruthResult = True,
    quiet: bool = True,
    log: str | Path = "memory",
    noise_thread: bool = True,
    **updates: Any,
) -> RunResult:
    """Run the HIL loop (and the ground truth) on a scenario.

    Parameters
    ----------
    scenario : Scenario or path to a TOML file
    strategy : str, optional
        Overrides ``scenario.strategy``.
    truth : bool or TruthResult
        Also simulate the ground truth (default True); or a ground truth
        already simulated for the same scenario (it does not depend on the
        strategy), to reuse it.
    quiet : bool
        If False, say when the compiled code is built for the first time.
    log : "memory", "none" or a path
        ``"memory"`` keeps the whole time series (``result.series``);
        ``"none"`` keeps none (sweeps: only the summary, computed on the fly);
        a path streams it to that Parquet file chunk by chunk, so memory
        stays flat however long the run (``result.series`` is then empty).
    noise_thread : bool
        Draw the sensor noise in a thread beside the loop (default True: a
        single run has a second core free); batch workers pass False, as
        there every core runs a loop. The results are the same either way.
    **updates
        Dotted-path overrides, e.g. ``**{"robot.transport_delay_s": 0.0}``.

    Returns
    -------
    RunResult

    Raises
    ------
    spacehil.errors.ConfigError
        Before the first tick, for an invalid scenario (or a sweep) or
        ``log`` value.
    spacehil.errors.RunFault
        When the loop stops at a fault (unreachable pose, joint limit, ...);
        ``exc.partial`` is a RunResult of everything computed until then.
    """
    sc = as_scenario(scenario)
    if strategy is not None:
        updates = {"strategy": strategy, **updates}
    if updates:
        sc = sc.with_updates(**updates)
    check_truth_argument(truth, sc)
    chunk = CHUNK_TICKS  # read at each call (tests shorten it)
    session = Session(sc, noise_thread=noise_thread, chunk_ticks=chunk)
    sink = make_sink(log, sc, session.n_ticks, chunk_ticks=chunk)
    # first run after an install: a second process compiles the pre-roll and
    # the truth while this one compiles the loop (spacehil._compile)
    side = start_side_compile(sc.model_dump_json()) if truth is True else None
    notice = _compile_notice(quiet)
    if side is not None or notice is not None:  # compile (or load) the loop now
        session.load_loop()
        if notice is not None:
            notice.cancel()
    session.preroll()
    t_wall = time.perf_counter()
    tracker = RunTracker(sc)
    try:
        session.run(sink, tracker)
    finally:
        sink.close()
    loop_wall = time.perf_counter() - t_wall
    done, fault = session.ticks_done, session.fault
    series, full = sink.result(done + (1 if fault else 0))

    tr = None
    if isinstance(truth, TruthResult):
        tr = truth
    elif truth:
        if side is not None:  # it is compiling the truth's kernels: let it finish
            try:
                side.wait(timeout=300)
            except subprocess.TimeoutExpired:  # pragma: no cover - compile here instead
                side.kill()
        tr = session.simulate_truth()
    scored = run_on(sc, tracker, tr, noise_thread=noise_thread) if not fault else None
    summary = summarize(sc, tracker, tr, session.counters(), fault, done, loop_wall, scored=scored)
    summary.update(sink.summary_entries())
    result = RunResult(scenario=sc, series=series, summary=summary, truth=tr, log=full)
    if fault and not is_safety_stop(fault):
        raise RunFault(
            f"tick {done} (t = {done * sc.sample_time_s:.3f} s): {status_message(fault)}",
            tick=done,
            partial=result,
        )
    return result


def run_on(
    sc: Scenario,
    tracker: RunTracker,
    tr: TruthResult | None,
    *,
    n_fidelity: int | None = None,
    noise_thread: bool = False,
) -> RunTracker | None:
    """The same run carried on past the scenario's end, to score the truth's first collisions.

    A run's fidelity is scored over the first ``N`` collisions of the truth
    (:data:`spacehil.metrics.FIDELITY_COLLISIONS`, or as many as the truth
    has in the scenario's duration). A strategy that renders the contact
    longer or the rebound slower than space has fewer of them by the end of
    the scenario, and scoring it over those alone would spare it its later
    collisions, whose errors are the larger (CoV_n is a product of the
    collisions' restitutions). So a run that went to the end (no safety
    stop, no fault) with fewer finished collisions than that is run again,
    with the same scenario and seed for :data:`RUN_ON_FACTOR` times its
    duration and nothing logged: its ticks up to the scenario's end are the
    run's own (the sensor noise is drawn per chunk from the same seeded
    generator), and its later collisions are the ones the run would have
    rendered had it gone on. Whatever stops that run (a safety stop or a
    fault after the scenario's end) ends the collisions it adds.

    Parameters
    ----------
    sc : Scenario
        The run's scenario.
    tracker : RunTracker
        The run's own tracker, at its end.
    tr : TruthResult or None
        The ground truth (None: nothing is scored, nothing is run).
    n_fidelity : int, optional
        ``N`` (default :data:`spacehil.metrics.FIDELITY_COLLISIONS`).
    noise_thread : bool
        As for :func:`run`.

    Returns
    -------
    RunTracker or None
        The tracker of the longer run, or None where the run's own
        collisions are enough, there is no truth, or the longer run would
        have more ticks than a scenario may (the run is then scored over
        its own collisions).
    """
    if tr is None:
        return None
    n_expected = min(FIDELITY_COLLISIONS if n_fidelity is None else n_fidelity, len(tr.collisions))
    if len(tracker.collisions()) >= n_expected:
        return None
    try:
        longer = sc.with_updates(duration_s=RUN_ON_FACTOR * sc.duration_s)
    except ConfigError:  # more ticks than a run may have: scored over its own
        return None
    chunk = CHUNK_TICKS
    session = Session(longer, noise_thread=noise_thread, chunk_ticks=chunk)
    sink = make_sink("none", longer, session.n_ticks, chunk_ticks=chunk)
    scored = RunTracker(longer)
    session.preroll()
    try:
        session.run(sink, scored)
    finally:
        sink.close()
    return scored


def run_sweep(
    scenario: Scenario | str | Path, strategy: str | None = None, **kwargs: Any
) -> list[tuple[str, RunResult]]:
    """Run every point of a sweep scenario: ``[(label, RunResult), ...]``.

    A scenario without a sweep gives one point with an empty label.
    """
    sc = as_scenario(scenario)
    return [(label, run(point, strategy, **kwargs)) for label, point in sc.expand()]


def _v0(sc: Scenario) -> float:
    return initial_speed(sc)


def summarize(
    sc: Scenario,
    tracker: RunTracker,
    tr: TruthResult | None,
    counters: dict[str, int],
    fault: int,
    done: int,
    loop_wall: float,
    n_fidelity: int | None = None,
    *,
    scored: RunTracker | None = None,
) -> dict:
    """Build the ``summary.json`` content of a run (from its tracker).

    Parameters
    ----------
    sc : Scenario
        The run's scenario.
    tracker : RunTracker
        That tracked all the run's ticks (:meth:`spacehil.session.Session.run`).
    tr : TruthResult or None
        The ground truth, if simulated.
    counters : dict
        :meth:`spacehil.session.Session.counters` at the end of the run.
    fault : int
        The status that stopped the run (0: it ran to the end).
    done : int
        Ticks completed.
    loop_wall : float
        Wall time of the loop [s].
    n_fidelity : int, optional
        The number ``N`` of the truth's first collisions the run's fidelity
        figures look at (default :data:`spacehil.metrics.FIDELITY_COLLISIONS`).
    scored : RunTracker, optional
        The same run carried on past the scenario's end (:func:`run_on`):
        ``comparison`` and the per-collision ``fidelity`` figures are then
        taken from its collisions, as many as the run's own or the truth's
        first ``N``, whichever is more; ``fidelity["scored_until_s"]`` says
        how far it went (without it: the run's own end) and
        ``fidelity["run_on_collisions"]`` how many of the compared
        collisions only it rendered. ``collisions``, the identification and
        the energy over the run stay the run's own.

    Returns
    -------
    dict
        ``software``, ``scenario``, ``status``, ``counters``, ``collisions``,
        ``truth``, ``comparison`` (and ``identification``, ``energy``, ...).
        With a ground truth, ``fidelity``: the run against the truth
        (:func:`spacehil.metrics.fidelity_summary`; per collision under
        ``fidelity["collisions"]``, kept out of ``collisions``, whose records
        keep their keys).
    """
    v0 = _v0(sc)
    ends = tracker.energy
    rendered = tracker.collisions()
    truth_coll = truth_collision_table(tr.collisions, v0) if tr is not None else []
    if scored is not None:
        n_keep = max(
            len(rendered),
            min(FIDELITY_COLLISIONS if n_fidelity is None else n_fidelity, len(truth_coll)),
        )
        score_coll, score_port = scored.collisions()[:n_keep], scored.port_records()[:n_keep]
        scored_until = scored.energy.n_rows * sc.sample_time_s
    else:
        score_coll, score_port = rendered, tracker.port_records()
        scored_until = None
    summary: dict[str, Any] = {
        "software": {"name": "spacehil", "version": __version__},
        "scenario": sc.model_dump(mode="json"),
        "strategy": sc.strategy,
        "status": status_message(fault) if fault else "ok",
        "stopped_early": bool(fault),
        "ticks": done,
        "duration_s": done * sc.sample_time_s,
        "loop_wall_s": loop_wall,
        "initial_speed_mps": v0,
        "counters": dict(counters),
        "collisions": rendered,
        "truth": {"collisions": truth_coll} if tr is not None else None,
        "comparison": collision_table(score_coll, truth_coll) if tr is not None else [],
    }
    if get_strategy(sc.strategy).identifies:
        summary["identification"] = identification_summary(
            rendered,
            tracker.n_updates,
            tracker.n_negative,
            sc.servicer.mass_kg,
            sc.target.mass_kg,
            sc.contact.stiffness_N_per_m,
        )
    summary["contact_frequency_nominal_Hz"] = contact_frequency(
        sc.contact.stiffness_N_per_m, sc.servicer.mass_kg, sc.target.mass_kg
    )
    if ends.ke0 is not None:
        summary["energy"] = {
            "E_port_final_J": ends.e1,
            "kinetic_energy_initial_J": ends.ke0,
            "kinetic_energy_final_J": ends.ke1,
            "truth_kinetic_energy_final_J": (
                float(tr.kinetic_energy_J[min(ends.n_rows, len(tr.kinetic_energy_J)) - 1])
                if tr is not None and ends.n_rows > 0
                else None
            ),
        }
    if tr is not None:
        n_last = min(ends.n_rows, len(tr.kinetic_energy_J)) - 1
        summary["fidelity"] = fidelity_summary(
            score_coll,
            score_port,
            truth_coll,
            float(tr.kinetic_energy_J[0]) if len(tr.kinetic_energy_J) else float("nan"),
            ends.ke1,
            float(tr.kinetic_energy_J[n_last]) if n_last >= 0 else None,
            max(n_last, 0) * sc.sample_time_s,
            n_fidelity,
        )
        fid = summary["fidelity"]
        fid["scored_until_s"] = (
            scored_until if scored_until is not None else done * sc.sample_time_s
        )
        fid["run_on_collisions"] = max(0, fid["n_compared"] - min(len(rendered), fid["n_expected"]))
    return summary
