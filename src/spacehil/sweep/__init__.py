"""Sweeps at scale: N-D grids of runs on a process pool or a Dask cluster, resumable, mapped.

::

    from spacehil.sweep import sweep
    res = sweep("scenarios/stability_map.toml", "out/stability_map", workers=2)
    res.table            # pyarrow.Table, one row per run
    res.frame            # the same as a pandas DataFrame

The parts, one module each:

* :mod:`~spacehil.sweep.spec`: the sweep file (base scenario, ``[axes]``,
  ``[sampling]``, ``[set]``), validated with errors naming the field;
* :mod:`~spacehil.sweep.points`: the grid, random or Latin-hypercube points
  and their task ids (from the values: deterministic);
* :mod:`~spacehil.sweep.run`: ``run_point(dict) -> row``, the one call the
  pool, Dask and :mod:`spacehil.compare` share;
* :mod:`~spacehil.sweep.execute`: the fork-based process pool, Dask, retry;
* :mod:`~spacehil.sweep.results`: the Parquet dataset in ``DIR/results/`` and
  resume;
* :mod:`~spacehil.sweep.maps`: the stability maps (``spacehil sweep-report``).

Not real-time code.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pyarrow as pa

from ..checks import require_whole
from ..errors import ConfigError
from .points import physics_key, points, task_id
from .results import final_table, finished_ids, read_manifest, row_schema, write_manifest
from .run import DIVERGED_COV, STATUSES, loop_delay, run_point, truth_table
from .spec import SweepSpec, load_sweep

__all__ = [
    "sweep",
    "SweepResult",
    "run_point",
    "load_sweep",
    "SweepSpec",
    "points",
    "task_id",
    "read_sweep",
    "truth_table",
    "loop_delay",
    "DIVERGED_COV",
    "STATUSES",
]


@dataclass
class SweepResult:
    """What :func:`sweep` did and the table it gave.

    Attributes
    ----------
    table : pyarrow.Table
        One row per point of the sweep, in the sweep's order.
    out_dir : Path
        The results folder.
    n_points : int
        Points of the sweep.
    n_run : int
        Points run this time (the others were found finished).
    n_failed : int
        Points whose worker died twice (status ``"failed"``), this time.
    wall_s : float
        Wall time of the call [s].
    """

    table: pa.Table
    out_dir: Path
    n_points: int
    n_run: int
    n_failed: int
    wall_s: float

    @property
    def frame(self):
        """The table as a pandas DataFrame (needs pandas)."""
        return self.table.to_pandas()

    @property
    def n_skipped(self) -> int:
        """Points found finished in the folder and not run again."""
        return self.n_points - self.n_run


def _batch_size(n_todo: int, n_workers: int, given: int | None) -> int:
    if given:
        return given
    return max(1, min(64, n_todo // (16 * n_workers)))


def _schema(spec: SweepSpec, pts: list[dict]) -> pa.Schema:
    values: dict[str, list] = {name: [] for name in spec.axis_names()}
    for p in pts:
        for name, v in p.items():
            values[name].append(v)
    return row_schema(values)


def sweep(
    spec: str | Path | dict | SweepSpec,
    out_dir: str | Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: bool | Callable[[int, int], None] = False,
    batch_size: int | None = None,
) -> SweepResult:
    """Run every point of a sweep not yet in ``out_dir``; return the whole table.

    Parameters
    ----------
    spec : path, dict or SweepSpec
        The sweep file (:mod:`spacehil.sweep.spec`), its content, or a spec.
    out_dir : path
        The results folder (:mod:`spacehil.sweep.results`); created if
        needed. Finished tasks found there are not run again.
    workers : int, optional
        Worker processes (default: one per core).
    scheduler : str, optional
        None: the local process pool; ``"local"``: a Dask LocalCluster of
        ``workers`` processes; ``"tcp://host:port"``: that Dask cluster.
    progress : bool or callable(done, total)
        True: a rich progress bar on stderr (rate, ETA); a callable: called
        after each batch and at least every half second.
    batch_size : int, optional
        Points per batch sent to a worker (default: the spec's
        ``batch_size``, else up to 64 so that each worker gets at least 16).

    Returns
    -------
    SweepResult

    Raises
    ------
    ConfigError
        For an invalid sweep, before anything runs, or a folder holding
        another sweep's results.
    """
    from .execute import Task, compute_truths, execute, make_pool, warm_up
    from .results import check_manifest, write_batch

    t0 = time.perf_counter()
    require_whole("workers", workers, 1)
    require_whole("batch_size", batch_size, 1)
    if not (isinstance(progress, bool) or callable(progress)):
        raise ConfigError(f"progress: must be True, False or a callable, got {progress!r}")
    spec = load_sweep(spec)
    out = Path(out_dir)
    pts = points(spec)
    ids = [task_id(v) for v in pts]
    schema = _schema(spec, pts)
    # refused before any write: a damaged results file, another sweep's folder, and
    # (below) workers that cannot start, such as an unreachable --scheduler
    finished = finished_ids(out)
    check_manifest(out, spec.fingerprint())
    todo = [(tid, v) for tid, v in zip(ids, pts, strict=True) if tid not in finished]
    n_failed = 0
    if not todo:
        write_manifest(out, spec.describe(), spec.fingerprint(), len(pts))
    else:
        base = spec.base_scenario.model_dump(mode="json")
        warm_up(base, truth=spec.truth)  # here, once, before any worker exists
        bar = _RichProgress() if progress is True else None
        report = bar.update if bar is not None else (progress or None)
        pool = make_pool(workers, scheduler)
        try:
            write_manifest(out, spec.describe(), spec.fingerprint(), len(pts))
            pool.warm(base, spec.truth)
            truths: dict = {}
            if spec.truth:
                keys = list(dict.fromkeys(physics_key(v) for _, v in todo))
                if bar is not None:
                    bar.note(f"ground truth of {len(keys)} distinct physics ...")
                truths = compute_truths(pool, base, keys)
            size = batch_size or spec.batch_size or _batch_size(len(todo), pool.n_workers, None)
            tasks = []
            for i in range(0, len(todo), size):
                chunk = todo[i : i + size]
                tasks.append(
                    Task(
                        f"{chunk[0][0]}-{len(chunk)}",
                        [
                            {
                                "task_id": tid,
                                "values": v,
                                "truth": truths.get(physics_key(v)) if spec.truth else None,
                            }
                            for tid, v in chunk
                        ],
                    )
                )
            if bar is not None:
                bar.start(len(todo), len(pts) - len(todo))
            n_failed = execute(
                pool,
                tasks,
                base,
                on_rows=lambda rows: write_batch(out, rows, schema),
                progress=report,
            )
        finally:
            if bar is not None:
                bar.stop()
            pool.close()
    table = final_table(out, ids, schema)
    return SweepResult(table, out, len(pts), len(todo), n_failed, time.perf_counter() - t0)


def read_sweep(out_dir: str | Path) -> pa.Table:
    """Return the table of a sweep folder from its files alone (``sweep.json`` and results).

    Parameters
    ----------
    out_dir : path
        A folder written by :func:`sweep`.

    Returns
    -------
    pyarrow.Table
        One row per finished point of the sweep, in the sweep's order.

    Raises
    ------
    ConfigError
        If the folder is not a sweep folder.
    """
    manifest = read_manifest(out_dir)
    described = manifest["sweep"]
    spec_dict = {
        k: described[k] for k in ("name", "description", "base", "truth", "sampling", "set")
    }
    spec_dict["axes"] = {name: _axis_from_json(ax) for name, ax in described["axes"].items()}
    spec = SweepSpec.model_validate(spec_dict)
    from ..config import scenario_from_dict

    spec._base_scenario = scenario_from_dict(described["base_scenario"])
    pts = points(spec)
    return final_table(out_dir, [task_id(v) for v in pts], _schema(spec, pts))


def _axis_from_json(ax: dict) -> dict[str, Any]:
    kind = ax["kind"]
    if kind == "RangeAxis":
        out = {"from": ax["from"], "to": ax["to"], "log": ax["log"]}
        for k in ("num", "step"):
            if ax.get(k) is not None:
                out[k] = ax[k]
        return out
    if kind == "IntRangeAxis":
        return {"range": ax["range"], "start": ax["start"], "log": ax["log"]}
    return {"values": ax["values"], "log": ax["log"]}


class _RichProgress:
    """The rich progress bar of a sweep: done / total, runs per second, elapsed, ETA."""

    def __init__(self):
        from rich.console import Console

        self.console = Console(stderr=True)
        self.progress = None
        self.task = None
        self.skipped = 0

    def note(self, message: str) -> None:
        self.console.print(f"[dim]{message}[/dim]")

    def start(self, total: int, skipped: int) -> None:
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class RateColumn(ProgressColumn):
            def render(self, task):
                speed = task.finished_speed or task.speed
                return Text(f"{speed:,.0f} runs/s" if speed else "- runs/s", style="cyan")

        if skipped:
            self.note(f"{skipped} finished tasks found in the folder: not run again")
        # no refresh thread: the bar is redrawn from the executor's loop (the
        # process forks replacement workers, which must not inherit a thread)
        self.progress = Progress(
            TextColumn("sweep"),
            BarColumn(),
            MofNCompleteColumn(),
            RateColumn(),
            TimeElapsedColumn(),
            TextColumn("ETA"),
            TimeRemainingColumn(),
            console=self.console,
            auto_refresh=False,
        )
        self.progress.start()
        self.task = self.progress.add_task("sweep", total=total)

    def update(self, done: int, total: int) -> None:
        if self.progress is not None:
            self.progress.update(self.task, completed=done)
            self.progress.refresh()

    def stop(self) -> None:
        if self.progress is not None:
            self.progress.stop()
            self.progress = None
