"""Running a sweep's tasks: a local process pool (default) or a Dask cluster, with retry.

Both executors run the same two functions in their workers:
:func:`run_batch_task` (a batch of points, each through
:func:`spacehil.sweep.run_point`) and :func:`truth_task` (the ground truth of
one distinct physics, computed once and shipped with the points that need it).

* :class:`ForkPool`: worker processes forked from this one *after* it has
  loaded the compiled kernels (:func:`warm_up`), so no worker loads or
  compiles anything (the idea of :mod:`spacehil.batch`); one pipe per worker,
  so the executor knows which batch each worker holds. A worker that dies
  (killed, out of memory, a crash in compiled code) loses only that batch; a
  new worker is forked in its place.
* :class:`DaskPool`: a ``dask.distributed`` cluster at an address
  (``tcp://host:8786``) or a :class:`~distributed.LocalCluster` started here
  (``"local"``: one single-threaded worker process per core, bound to
  127.0.0.1, no dashboard). Workers load the kernels from numba's cache, which
  :func:`warm_up` has written here before the cluster starts (a remote
  cluster's workers load or compile their own, once, in
  :meth:`DaskPool.warm`).

Retry (:func:`execute`): a batch whose worker died (or whose Dask task failed)
is split and each of its points is run again, alone; a point that fails a
second time gets a row with status ``"failed"`` and ``attempts = 2``, and
the sweep goes on. Errors inside a run never get here: :func:`run_point`
returns them as rows.

Not real-time code.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import signal
import uuid
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import wait as _wait_ready
from typing import Any

from ..batch import default_workers
from ..config import scenario_from_dict
from .run import _empty_row, run_point, truth_table

__all__ = [
    "Task",
    "ForkPool",
    "DaskPool",
    "make_pool",
    "run_batch_task",
    "truth_task",
    "warm_up",
    "execute",
    "compute_truths",
]


@dataclass
class Task:
    """A batch of points sent to one worker.

    Attributes
    ----------
    id : str
        The batch's id (its first task id and its size).
    points : list of dict
        ``{"task_id", "values", "truth"}`` per point.
    attempt : int
        1 the first time, 2 for a retry.
    """

    id: str
    points: list[dict] = field(default_factory=list)
    attempt: int = 1


class _TaskError:
    """What a worker sends back when its function raised (pickles without the exception)."""

    def __init__(self, message: str):
        self.message = message


def run_batch_task(payload: dict) -> list[dict]:
    """Run a batch of points in a worker and return their rows.

    Parameters
    ----------
    payload : dict
        ``"base"``: the base scenario's dict; ``"points"``: ``{"task_id",
        "values", "truth"}`` per point; ``"attempt"``: 1 or 2.

    Returns
    -------
    list of dict
        One :func:`spacehil.sweep.run_point` row per point, in order.
    """
    base = scenario_from_dict(payload["base"])
    rows = []
    for p in payload["points"]:
        row = run_point(
            {
                "scenario": base,
                "values": p["values"],
                "task_id": p["task_id"],
                "truth": p.get("truth") or False,
            }
        )
        row["attempts"] = payload.get("attempt", 1)
        rows.append(row)
    return rows


def truth_task(payload: dict) -> list[dict] | None:
    """Solve the ground truth of one physics in a worker; its collision table.

    Parameters
    ----------
    payload : dict
        ``"base"``: the base scenario's dict; ``"updates"``: the point's
        truth-relevant values (:func:`spacehil.sweep.points.physics_key`).

    Returns
    -------
    list of dict or None
        :func:`spacehil.sweep.run.truth_table`, or None if the values are
        invalid together or the solver failed (the runs then have no truth).
    """
    try:
        sc = scenario_from_dict(payload["base"]).with_updates(**payload["updates"])
        return truth_table(sc)
    except Exception:  # the rows say "no truth" instead
        return None


def warm_up(base: dict, truth: bool = True) -> None:
    """Load (or compile, the first time after an install) the kernels in this process.

    A two-tick run of the loop and, with ``truth``, a two-tick ground truth.
    Called once here before the workers exist, so forked workers inherit the
    loaded code and a cluster's workers find numba's cache written.

    Parameters
    ----------
    base : dict
        A scenario's dict.
    truth : bool
        Also load the ground truth's kernels.
    """
    from ..batch import _load_kernels

    sc = scenario_from_dict(base)
    _load_kernels(sc)
    if truth:
        from ..runner import simulate_scenario_truth

        try:
            simulate_scenario_truth(sc.with_updates(duration_s=2 * sc.sample_time_s))
        except Exception:  # pragma: no cover - the truth tasks report it
            pass


def _worker_main(conn, others, parent_pid: int) -> None:
    for c in others:  # the other workers' parent ends, inherited by the fork
        c.close()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C
    while True:
        if not conn.poll(1.0):
            if os.getppid() != parent_pid:  # the parent is gone (killed): stop
                os._exit(0)
            continue
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            os._exit(0)
        if msg is None:
            os._exit(0)
        fn, payload = msg
        try:
            result = fn(payload)
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            result = _TaskError(f"{type(exc).__name__}: {exc}")
        conn.send(result)


@dataclass
class _Worker:
    proc: Any
    conn: Any
    job: tuple | None = None


class ForkPool:
    """Worker processes forked from this one, one pipe each (module docstring).

    Parameters
    ----------
    n_workers : int
        Number of worker processes.
    """

    def __init__(self, n_workers: int):
        self.n_workers = max(1, int(n_workers))
        self._ctx = mp.get_context("fork")
        self._workers: list[_Worker] = []
        self._queue: deque = deque()
        self.deaths = 0
        for _ in range(self.n_workers):
            self._workers.append(self._spawn())

    def _spawn(self) -> _Worker:
        parent, child = self._ctx.Pipe()
        others = [w.conn for w in self._workers]
        proc = self._ctx.Process(
            target=_worker_main, args=(child, [parent, *others], os.getpid()), daemon=True
        )
        proc.start()
        child.close()
        return _Worker(proc, parent)

    def warm(self, base: dict, truth: bool) -> None:
        """Nothing to do: the workers were forked with the kernels loaded.

        Parameters
        ----------
        base : dict
            Unused.
        truth : bool
            Unused.
        """

    def submit(self, key: str, fn: Callable, payload: Any) -> None:
        """Queue ``fn(payload)``; it runs on the next free worker.

        Parameters
        ----------
        key : str
            Names the job in :meth:`wait`'s results.
        fn : callable
            A module-level function (sent to the worker by reference).
        payload : Any
            Its one argument (pickled).
        """
        self._queue.append((key, fn, payload))
        self._dispatch()

    def _dispatch(self) -> None:
        for w in self._workers:
            if w.job is None and self._queue:
                key, fn, payload = self._queue.popleft()
                w.job = (key, fn, payload)
                w.conn.send((fn, payload))

    def wait(self, timeout: float) -> list[tuple[str, bool, Any]]:
        """Wait up to ``timeout`` seconds for jobs to end; return those that ended.

        Parameters
        ----------
        timeout : float
            Seconds.

        Returns
        -------
        list of (key, ok, result)
            ``ok`` False with a message as ``result`` when the worker died or
            the function raised.
        """
        busy = [w for w in self._workers if w.job is not None]
        if not busy:
            return []
        handles = [w.conn for w in busy] + [w.proc.sentinel for w in busy]
        ready = set(_wait_ready(handles, timeout))
        out = []
        for i, w in enumerate(self._workers):
            if w.job is None or (w.conn not in ready and w.proc.sentinel not in ready):
                continue
            key = w.job[0]
            try:
                if w.conn.poll():
                    result = w.conn.recv()
                    w.job = None
                    if isinstance(result, _TaskError):
                        out.append((key, False, result.message))
                    else:
                        out.append((key, True, result))
                    continue
            except (EOFError, OSError):
                pass
            w.proc.join(timeout=5.0)
            if w.proc.is_alive():  # readable but nothing: not dead after all
                continue
            self.deaths += 1
            out.append((key, False, f"worker died (exit code {w.proc.exitcode})"))
            w.conn.close()
            self._workers[i] = self._spawn()
        self._dispatch()
        return out

    def close(self) -> None:
        """Stop every worker (idle ones asked to exit, busy ones terminated)."""
        for w in self._workers:
            try:
                if w.job is None:
                    w.conn.send(None)
                else:
                    w.proc.terminate()
            except (OSError, ValueError):
                pass
        for w in self._workers:
            w.proc.join(timeout=5.0)
            if w.proc.is_alive():  # pragma: no cover - stuck in compiled code
                w.proc.kill()
                w.proc.join()
            w.conn.close()
        self._workers = []
        self._queue.clear()


#: Dask settings of a LocalCluster started here (passed on to its workers).
_LOCAL_CONFIG = {
    # a task whose worker dies fails at once: execute() retries it once
    "distributed.scheduler.allowed-failures": 0,
    # less bookkeeping beside the runs on a small machine: no statistical
    # profiler sampling every 10 ms, fewer memory and event-loop checks
    "distributed.worker.profile.enabled": False,
    "distributed.worker.memory.monitor-interval": "1s",
    "distributed.admin.system-monitor.interval": "2s",
    "distributed.admin.tick.interval": "200ms",
    # the nanny sets MALLOC_TRIM_THRESHOLD_=65536 in its workers by default,
    # which also fixes glibc's mmap threshold: every run's large buffers (the
    # noise and log chunks) are then mmap'ed and page-faulted anew, 35 %
    # slower runs here; unset, the workers allocate as the local pool's do
    "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_": None,
}


class DaskPool:
    """Jobs on a ``dask.distributed`` cluster (module docstring).

    Parameters
    ----------
    scheduler : str
        ``"local"`` (a LocalCluster started here) or a scheduler address
        (``tcp://host:8786``).
    n_workers : int, optional
        Workers of a LocalCluster (default: one per core); ignored for an
        address.
    """

    def __init__(self, scheduler: str, n_workers: int | None = None):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError as exc:  # pragma: no cover - the 'cluster' extra
            from ..errors import ConfigError

            raise ConfigError(
                f"--scheduler {scheduler}: needs dask.distributed (pip install 'spacehil[cluster]')"
            ) from exc
        self.cluster = None
        if scheduler == "local":
            n = n_workers or default_workers()
            with dask.config.set(_LOCAL_CONFIG):
                self.cluster = LocalCluster(
                    n_workers=n,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    worker_dashboard_address="127.0.0.1:0",
                    silence_logs=logging.ERROR,
                )
            self.client = Client(self.cluster)
        else:
            from ..errors import ConfigError

            try:
                self.client = Client(scheduler)
            except (ValueError, OSError) as exc:  # a malformed address, or nothing answers
                raise ConfigError(
                    f"--scheduler {scheduler}: no Dask scheduler reached "
                    f"({type(exc).__name__}: {exc})"
                ) from None
        info = self.client.scheduler_info()
        self.n_workers = max(1, sum(w.get("nthreads", 1) for w in info["workers"].values()))
        self._futures: dict = {}
        self._tag = uuid.uuid4().hex[:8]

    def warm(self, base: dict, truth: bool) -> None:
        """Load the kernels on every worker at once (from numba's cache), before the tasks.

        Parameters
        ----------
        base : dict
            A scenario's dict.
        truth : bool
            Also load the ground truth's kernels.
        """
        self.client.run(warm_up, base, truth)

    def submit(self, key: str, fn: Callable, payload: Any) -> None:
        """Submit ``fn(payload)`` to the cluster.

        Parameters
        ----------
        key : str
            Names the job in :meth:`wait`'s results.
        fn : callable
            A module-level function importable on the workers.
        payload : Any
            Its one argument.
        """
        fut = self.client.submit(fn, payload, key=f"spacehil-{self._tag}-{key}", pure=False)
        self._futures[fut] = key

    def wait(self, timeout: float) -> list[tuple[str, bool, Any]]:
        """Wait up to ``timeout`` seconds for jobs to end; return those that ended.

        Parameters
        ----------
        timeout : float
            Seconds.

        Returns
        -------
        list of (key, ok, result)
            ``ok`` False with a message when the task failed (its worker died).
        """
        from distributed import wait

        if not self._futures:
            return []
        try:
            done, _ = wait(list(self._futures), timeout=timeout, return_when="FIRST_COMPLETED")
        except TimeoutError:
            return []
        out = []
        for fut in done:
            key = self._futures.pop(fut)
            if fut.status == "finished":
                result = fut.result()
                if isinstance(result, _TaskError):
                    out.append((key, False, result.message))
                else:
                    out.append((key, True, result))
            else:
                exc = fut.exception()
                out.append((key, False, f"{type(exc).__name__}: {exc}"))
            fut.release()
        return out

    def close(self) -> None:
        """Close the client, and the LocalCluster if this pool started it."""
        for fut in list(self._futures):
            fut.cancel()
        self._futures.clear()
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_pool(workers: int | None = None, scheduler: str | None = None):
    """Return the executor: a :class:`ForkPool` (default) or a :class:`DaskPool`.

    Parameters
    ----------
    workers : int, optional
        Worker processes (default: one per core); for ``scheduler="local"``
        the LocalCluster's workers.
    scheduler : str, optional
        None: the local process pool; ``"local"``: a LocalCluster;
        ``"tcp://..."``: that cluster.

    Returns
    -------
    ForkPool or DaskPool
    """
    if scheduler:
        return DaskPool(scheduler, workers)
    if "fork" not in mp.get_all_start_methods():  # pragma: no cover - not Linux/macOS
        return DaskPool("local", workers)
    return ForkPool(workers or default_workers())


def _failed_row(point: dict, message: str) -> dict:
    row = {"task_id": point["task_id"], **point["values"]}
    row.setdefault("strategy", None)
    row.setdefault("seed", None)
    row = _empty_row(row, "failed", message, 0.0)
    row["wall_s"] = float("nan")
    row["attempts"] = 2
    return row


def compute_truths(pool, base: dict, keys: list[tuple]) -> dict[tuple, list[dict] | None]:
    """Solve the ground truth of each distinct physics on the pool (retried once).

    Parameters
    ----------
    pool : ForkPool or DaskPool
        The executor.
    base : dict
        The base scenario's dict.
    keys : list of tuple
        :func:`spacehil.sweep.points.physics_key` of the points to run.

    Returns
    -------
    dict
        Key -> the truth's collision table (None where it failed).
    """
    out: dict[tuple, list[dict] | None] = {}
    names = {f"truth-{i}": k for i, k in enumerate(keys)}
    tries = dict.fromkeys(names, 1)
    for name, k in names.items():
        pool.submit(name, truth_task, {"base": base, "updates": dict(k)})
    while len(out) < len(names):
        for name, ok, result in pool.wait(0.5):
            if ok:
                out[names[name]] = result
            elif tries[name] < 2:
                tries[name] += 1
                pool.submit(name, truth_task, {"base": base, "updates": dict(names[name])})
            else:
                out[names[name]] = None
    return out


def execute(
    pool,
    tasks: list[Task],
    base: dict,
    on_rows: Callable[[list[dict]], None],
    progress: Callable[[int, int], None] | None = None,
) -> int:
    """Run every task on the pool; hand each finished batch's rows to ``on_rows``.

    Parameters
    ----------
    pool : ForkPool or DaskPool
        The executor.
    tasks : list of Task
        The batches.
    base : dict
        The base scenario's dict.
    on_rows : callable(list of dict)
        Called with the rows of each finished batch (and of each point that
        failed twice), in this process.
    progress : callable(done, total), optional
        Called after each batch and at least every half second.

    Returns
    -------
    int
        The number of points that failed twice (status ``"failed"``).
    """
    total = sum(len(t.points) for t in tasks)
    pending: dict[str, Task] = {}
    done = failed = 0

    def submit(task: Task) -> None:
        key = f"{task.id}-a{task.attempt}"
        pending[key] = task
        payload = {"base": base, "points": task.points, "attempt": task.attempt}
        pool.submit(key, run_batch_task, payload)

    for t in tasks:
        submit(t)
    if progress:
        progress(0, total)
    while pending:
        for key, ok, result in pool.wait(0.5):
            task = pending.pop(key)
            if ok:
                on_rows(result)
                done += len(result)
            elif task.attempt >= 2:
                rows = [_failed_row(p, f"failed twice: {result}") for p in task.points]
                on_rows(rows)
                failed += len(rows)
                done += len(rows)
            else:  # lose only this batch: run each of its points again, alone
                for p in task.points:
                    submit(Task(f"{p['task_id']}-1", [p], attempt=task.attempt + 1))
        if progress:
            progress(done, total)
    return failed
