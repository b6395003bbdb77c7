"""Run a scenario: the HIL loop over all ticks, the ground truth, the summary.

``spacehil.run(scenario)`` is the one call a notebook needs::

    import spacehil
    res = spacehil.run("scenarios/virtual_wall.toml")
    res.summary["collisions"][0]["cov"]
    res.series["des_vx_mps"]          # numpy array per logged column
    res.save("out/virtual_wall")      # summary.json, timeseries.parquet, plots

The loop runs in compiled chunks of ticks (:func:`spacehil.loop.run_ticks`);
sensor noise for each chunk is drawn from one seeded ``numpy.random.Generator``
(PCG64), so a run is reproducible from its scenario alone. Not real-time safe
itself (it allocates the log); the per-tick work it calls is.
"""

from __future__ import annotations

import json
import math
import os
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
from .compensation import get_strategy
from .config import Scenario, load_scenario
from .errors import ConfigError, RunFault
from .loop import (
    COLUMNS,
    N_COLUMNS,
    SAFETY_STOPS,
    STATUS_MESSAGES,
    TRACK_ROWS,
    preroll,
    run_ticks,
)
from .metrics import (
    CollisionTracker,
    collision_table,
    contact_frequency,
    identification_summary,
    truth_collision_table,
)
from .model import (
    I_LIMITED_AXIS_TICKS,
    I_RAIL_FAULTS,
    I_SENSOR_FAULTS,
    I_STATUS,
    build_model,
    initial_bodies,
    make_data,
)
from .sensor import standard_normal_into
from .truth import TruthResult, simulate_truth

__all__ = ["run", "run_sweep", "RunResult", "preroll_ticks", "simulate_scenario_truth"]

CHUNK_TICKS = 8192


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
        """Write ``summary.json``, ``timeseries.parquet`` and (optionally) PNG plots."""
        from .results import save_result

        return save_result(self, out_dir, plots=plots)


def preroll_ticks(sc: Scenario) -> int:
    """Length of the pre-roll [ticks]: twice the settling time, which is the
    delays plus 30 servo time constants and at least 0.2 s: the first half
    ramps the velocity up, the second half is steady following."""
    dt = sc.sample_time_s
    lag = max(sc.robot.servo_time_constant_s, sc.rail.time_constant_s)
    delay = max(sc.robot.transport_delay_s, sc.rail.transport_delay_s)
    settle = max(delay + 30.0 * lag, 0.2)
    return 2 * int(math.ceil(settle / dt))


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


def run(
    scenario: Scenario | str | Path,
    strategy: str | None = None,
    *,
    truth: bool | TruthResult = True,
    quiet: bool = True,
    log: str | Path = "memory",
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
    **updates
        Dotted-path overrides, e.g. ``**{"robot.transport_delay_s": 0.0}``.

    Raises
    ------
    spacehil.errors.ConfigError
        Before the first tick, for an invalid scenario.
    spacehil.errors.RunFault
        When the loop stops at a fault (unreachable pose, joint limit, ...);
        ``exc.partial`` is a RunResult of everything computed until then.
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    if strategy is not None:
        updates = {"strategy": strategy, **updates}
    if updates:
        sc = sc.with_updates(**updates)
    if sc.sweep is not None:
        raise ConfigError(
            f"scenario {sc.name!r} defines a sweep over {sc.sweep.parameter}; run its points "
            "with spacehil.run_sweep(...) or `spacehil compare`"
        )
    m = build_model(sc)
    d = make_data(sc, m)
    # first run after an install: a second process compiles the pre-roll and
    # the truth while this one compiles the loop (spacehil._compile)
    side = start_side_compile(sc.model_dump_json()) if truth is True else None
    notice = _compile_notice(quiet)
    if side is not None or notice is not None:  # compile (or load) the loop now
        run_ticks(m, make_data(sc, m), np.zeros((0, 6)), np.empty((0, N_COLUMNS)),
                  np.empty((len(TRACK_ROWS), 0)))  # fmt: skip
        if notice is not None:
            notice.cancel()
    st = preroll(m, d, preroll_ticks(sc))
    t_wall = time.perf_counter()
    if st != 0:
        raise RunFault(
            f"pre-roll: {STATUS_MESSAGES.get(st, st)} (the initial pose cannot be rendered; "
            "check lab.sensor_position_m, rail and initial.tool_position_m)",
            tick=-1,
        )
    n = sc.n_ticks
    streamed = log != "memory"
    if log not in ("memory", "none") and not isinstance(log, str | Path):
        raise ConfigError(f"log must be 'memory', 'none' or a Parquet path, got {log!r}")
    # every tick writes its whole row (also the faulting one, NaN where it did
    # not get), so the buffer needs no initial fill
    # (without a log, one scratch row: only the tracker's columns are kept)
    rows_needed = 1 if log == "none" else min(CHUNK_TICKS, n) if streamed else n
    buf = np.empty((rows_needed, N_COLUMNS))
    writer = _ParquetStream(Path(log), sc) if streamed and log != "none" else None
    tracker = CollisionTracker(sc.detection.force_off_N, _v0(sc))
    ends = _EnergyEnds()
    noise_ahead = _NoiseAhead(np.random.default_rng(sc.seed), n, None if streamed else buf)
    # the tracker's inputs, contiguous rows (a chunk fills the first columns)
    track = np.empty((len(TRACK_ROWS), min(CHUNK_TICKS, n)))
    done = 0
    fault = 0
    try:
        while done < n:
            noise = noise_ahead.next()  # and the next chunk's is drawn meanwhile
            c = len(noise)
            rows = buf if log == "none" else buf[:c] if streamed else buf[done : done + c]
            k = int(run_ticks(m, d, noise, rows, track))
            fault = int(d.ints[I_STATUS]) if k < c else 0
            r = k + (1 if fault else 0)
            _track(tracker, track[:, :r])
            ends.update(track[:, :r])
            if writer is not None:
                writer.write(rows[:r])
            done += k
            if fault:
                break
    finally:
        noise_ahead.close()
        if writer is not None:
            writer.close()
    loop_wall = time.perf_counter() - t_wall
    if streamed:
        series: dict[str, np.ndarray] = {}
        full = None
    else:
        full = buf[: done + (1 if fault else 0)]
        series = {name: full[:, i] for i, name in enumerate(COLUMNS)}

    tr = None
    if isinstance(truth, TruthResult):
        tr = truth
    elif truth:
        if side is not None:  # it is compiling the truth's kernels: let it finish
            try:
                side.wait(timeout=300)
            except subprocess.TimeoutExpired:  # pragma: no cover - compile here instead
                side.kill()
        tr = simulate_scenario_truth(sc, m)
    summary = summarize(sc, tracker, ends, tr, d, fault, done, loop_wall)
    if writer is not None:
        summary["timeseries"] = str(writer.path)
    result = RunResult(scenario=sc, series=series, summary=summary, truth=tr, log=full)
    if fault and fault not in SAFETY_STOPS:
        raise RunFault(
            f"tick {done} (t = {done * sc.sample_time_s:.3f} s): "
            f"{STATUS_MESSAGES.get(fault, fault)}",
            tick=done,
            partial=result,
        )
    return result


#: Draw the sensor noise in a thread beside the loop (single runs: the second
#: core is free). Batch workers set it False: there every core runs a loop.
DRAW_NOISE_AHEAD = True


class _NoiseAhead:
    """The sensor's standard normal draws, chunk by chunk; with
    :data:`DRAW_NOISE_AHEAD` each is drawn in a thread while the compiled loop
    runs the previous one (both release the GIL).

    The draws are the same, in the same order, as one ``rng.standard_normal``
    per chunk in sequence (:func:`~spacehil.sensor.standard_normal_into`).
    The first chunk is short and drawn at once, here, so the loop starts at
    once; the next ones grow by ``GROWTH`` up to :data:`CHUNK_TICKS`, so each
    is drawn in less time than the loop takes for the one before (without the
    thread, every chunk is whole). Given the whole run's ``log`` buffer, the
    thread also writes one zero per memory page of the next chunk's rows: the
    operating system maps and zeroes fresh pages on their first write, and
    this way it does so on the other core, not inside the loop (the loop then
    overwrites every value).
    """

    FIRST = 256
    GROWTH = 4
    PAGE_DOUBLES = 512  # 4 KiB

    def __init__(self, rng: np.random.Generator, n: int, log: np.ndarray | None = None):
        self.rng = rng
        self.n = n
        self.left = n
        self.log = log
        self.pool = _noise_pool() if DRAW_NOISE_AHEAD else None
        # without the thread nothing is gained by short chunks: whole ones
        self.size = min(self.FIRST, CHUNK_TICKS) if self.pool is not None else CHUNK_TICKS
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
        """The next chunk's draws (``(c, 6)``); the one after is started."""
        p = self.pending
        if p is None:
            noise = np.zeros((0, 6))
        elif isinstance(p, tuple):  # the first chunk, drawn in __init__
            noise = p[1]
        else:
            noise = p.result() if self.pool is not None else self._draw(p)
        self.size = min(self.size * self.GROWTH, CHUNK_TICKS)
        self.pending = self._submit(self.size)
        return noise

    def close(self) -> None:
        """Let a draw still in flight (a run that stopped early) finish, so it
        touches neither the generator nor the log after the run."""
        p, self.pending = self.pending, None
        if self.pool is not None and p is not None and not isinstance(p, tuple):
            if not p.cancel():
                p.result()


_POOL = None


def _noise_pool():
    """The one thread that draws noise ahead, started on first use and kept
    for the process's later runs (starting a thread per run costs more than a
    short run's draws); a forked child starts its own."""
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


_T = {name: i for i, name in enumerate(TRACK_ROWS)}


def _track(tracker: CollisionTracker, x: np.ndarray) -> None:
    """Feed the tracker one chunk of :data:`~spacehil.loop.TRACK_ROWS` rows."""
    tracker.update(
        x[_T["t_s"]],
        x[_T["in_contact"]],
        x[_T["F_mea_norm_N"]],
        x[_T["v_des_norm_mps"]],
        x[_T["F_true_norm_N"]],
        x[_T["k_hat_N_per_m"]],
        x[_T["c_hat_Ns_per_m"]],
        x[_T["id_updated"]],
    )


class _EnergyEnds:
    """First and last port/kinetic energies of a run, chunk by chunk (track rows)."""

    def __init__(self):
        self.ke0 = self.ke1 = self.e1 = None
        self.n_rows = 0  # rows seen (the last one is the final energies' tick)

    def update(self, x: np.ndarray) -> None:
        n = x.shape[1]
        self.n_rows += n
        if n:
            ke, e = x[_T["kinetic_energy_J"]], x[_T["E_port_J"]]
            if self.ke0 is None:
                self.ke0 = float(ke[0])
            self.ke1 = float(ke[-1])
            self.e1 = float(e[-1])


class _ParquetStream:
    """Writes a run's time series to Parquet chunk by chunk (memory stays flat)."""

    def __init__(self, path: Path, sc: Scenario):
        import pyarrow as pa
        import pyarrow.parquet as pq

        from .results import unit_of

        self.pa = pa
        self.path = path
        path.parent.mkdir(parents=True, exist_ok=True)
        self.schema = pa.schema(
            [pa.field(c, pa.float64()) for c in COLUMNS],
            metadata={
                b"spacehil.units": json.dumps({c: unit_of(c) for c in COLUMNS}).encode(),
                b"spacehil.scenario": sc.model_dump_json().encode(),
                b"spacehil.version": __version__.encode(),
            },
        )
        self.writer = pq.ParquetWriter(path, self.schema, compression="zstd")

    def write(self, chunk: np.ndarray) -> None:
        if len(chunk):
            arrays = [self.pa.array(chunk[:, i]) for i in range(chunk.shape[1])]
            self.writer.write_table(self.pa.Table.from_arrays(arrays, schema=self.schema))

    def close(self) -> None:
        self.writer.close()


def simulate_scenario_truth(sc: Scenario, m=None) -> TruthResult:
    """The ground truth of a scenario (independent of its strategy)."""
    if m is None:
        m = build_model(sc)
    return simulate_truth(
        m,
        initial_bodies(sc),
        sc.duration_s,
        method=sc.truth.method,
        rtol=sc.truth.rtol,
        atol=sc.truth.atol,
    )


def run_sweep(
    scenario: Scenario | str | Path, strategy: str | None = None, **kwargs: Any
) -> list[tuple[str, RunResult]]:
    """Run every point of a sweep scenario: ``[(label, RunResult), ...]``.

    A scenario without a sweep gives one point with an empty label.
    """
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    return [(label, run(point, strategy, **kwargs)) for label, point in sc.expand()]


def _v0(sc: Scenario) -> float:
    return float(np.linalg.norm(sc.initial.relative_velocity_mps))


def summarize(sc, tracker, ends, tr, d, fault: int, done: int, loop_wall: float) -> dict:
    """The ``summary.json`` content of a run (from its collision tracker)."""
    v0 = _v0(sc)
    rendered = tracker.records()
    truth_coll = truth_collision_table(tr.collisions, v0) if tr is not None else []
    summary: dict[str, Any] = {
        "software": {"name": "spacehil", "version": __version__},
        "scenario": sc.model_dump(mode="json"),
        "strategy": sc.strategy,
        "status": STATUS_MESSAGES.get(fault, str(fault)) if fault else "ok",
        "stopped_early": bool(fault),
        "ticks": done,
        "duration_s": done * sc.sample_time_s,
        "loop_wall_s": loop_wall,
        "initial_speed_mps": v0,
        "counters": {
            "sensor_faults": int(d.ints[I_SENSOR_FAULTS]),
            "axis_limited_ticks": int(d.ints[I_LIMITED_AXIS_TICKS]),
            "rail_faults": int(d.ints[I_RAIL_FAULTS]),
        },
        "collisions": rendered,
        "truth": {"collisions": truth_coll} if tr is not None else None,
        "comparison": collision_table(rendered, truth_coll) if tr is not None else [],
    }
    if get_strategy(sc.strategy).identification:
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
    return summary
