"""Batches of runs on all cores: sweeps of thousands of scenarios.

``run_batch(scenarios)`` runs every scenario with the same compiled code as a
single run (:func:`spacehil.run` with ``log="none"``: the summary is computed
on the fly and no time series is kept), one worker process per core, and
returns the summaries in order. A scenario run in a batch gives exactly the
summary it gives alone.

Why processes and not one compiled call over many scenarios: the tick is
already compiled and allocation-free, a process pool costs about a
millisecond to start, and a worker runs each scenario through the one code
path that single runs use (so the batch cannot drift from it). The standard
library's ``concurrent.futures`` is all it needs; for clusters the same
``_run_one`` can be mapped with Dask.

Not real-time safe.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from .config import Scenario, scenario_from_dict
from .errors import RunFault

__all__ = ["run_batch", "default_workers"]


def default_workers() -> int:
    """One worker per core the process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _run_one(args: tuple[dict | Scenario, bool], noise_thread: bool = False) -> dict:
    """Run one scenario and return its summary (in a worker).

    Parameters
    ----------
    args : (dict or Scenario, bool)
        The scenario (a validated :class:`~spacehil.config.Scenario`, or its
        ``model_dump(mode="json")``, which is validated here) and whether to
        simulate its ground truth.
    noise_thread : bool
        Draw the noise in a thread beside the loop: False (the default) in the
        pool's workers, where every core runs a loop; True only where the
        batch runs in this one process.

    Returns
    -------
    dict
        The run's summary (a partial one with a ``"fault"`` entry for a fault).
    """
    from .runner import run

    data, truth = args
    sc = data if isinstance(data, Scenario) else scenario_from_dict(data)
    try:
        return run(sc, truth=truth, log="none", noise_thread=noise_thread).summary
    except RunFault as exc:
        if exc.partial is not None:
            return {**exc.partial.summary, "fault": str(exc)}
        dump = sc.model_dump(mode="json") if isinstance(data, Scenario) else data
        return {"scenario": dump, "status": "fault", "fault": str(exc), "ticks": 0}


#: The scenarios of the batches now running on forked pools, by batch: a
#: forked worker inherits them, so only ``(batch, index)`` crosses the pipe
#: (no dump in the parent, no pickling, no second validation in the worker:
#: 0.3 ms of a 9 ms run).
_SHARED: dict[int, tuple[list[Scenario], bool]] = {}


def _run_shared(args: tuple[int, int]) -> dict:
    """Run scenario ``index`` of the inherited batch ``batch`` (in a forked worker)."""
    batch, index = args
    scenarios, truth = _SHARED[batch]
    return _run_one((scenarios[index], truth))


def _load_kernels(sc: Scenario) -> None:
    """Load (or compile) the compiled tick in this process with a two-tick run."""
    from .runner import run

    try:
        run(
            sc.with_updates(duration_s=2 * sc.sample_time_s),
            truth=False,
            log="none",
            noise_thread=False,  # no thread started here just before the fork
        )
    except RunFault:  # the batch reports it for that scenario
        pass


def run_batch(
    scenarios: Iterable[Scenario],
    *,
    workers: int | None = None,
    truth: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run many scenarios on ``workers`` processes (default: all cores).

    Parameters
    ----------
    scenarios : iterable of Scenario
        Each one a whole scenario (build variations with
        :meth:`Scenario.with_updates`); sweeps must be expanded first.
    workers : int, optional
        Number of worker processes; 1 runs in this process.
    truth : bool
        Also simulate each scenario's ground truth (slower).
    progress : callable, optional
        Called as ``progress(done, total)`` after each scenario.

    Returns
    -------
    list of dict
        The summaries, in the order of ``scenarios``. A faulting scenario
        gives its partial summary with a ``"fault"`` entry instead of
        stopping the batch.
    """
    scs = list(scenarios)
    total = len(scs)
    n_workers = workers or default_workers()
    out: list[dict[str, Any]] = []
    if n_workers <= 1 or total <= 1:
        for i, sc in enumerate(scs):
            out.append(_run_one((sc, truth), noise_thread=True))  # this process only
            if progress:
                progress(i + 1, total)
        return out
    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    chunksize = max(1, min(16, total // (4 * n_workers)))
    if ctx is not None:
        _load_kernels(scs[0])  # once here: the workers inherit them
        batch = id(scs)
        _SHARED[batch] = (scs, truth)  # before the pool forks its workers
        fn, items = _run_shared, [(batch, i) for i in range(total)]
    else:  # spawned workers: each scenario travels as its dump
        batch = None
        fn = _run_one
        items = [(sc.model_dump(mode="json"), truth) for sc in scs]
    try:
        # the workers run _run_one with its default noise_thread=False
        with ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx) as pool:
            for i, summary in enumerate(pool.map(fn, items, chunksize=chunksize)):
                out.append(summary)
                if progress:
                    progress(i + 1, total)
    finally:
        _SHARED.pop(batch, None)
    return out
