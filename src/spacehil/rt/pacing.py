"""Keeping the period: absolute deadlines, sleep then a busy-wait tail; the OS's real-time settings.

Clock-paced loop (a driver that does not set the clock): deadline ``i`` is
``t0 + i P`` on ``time.perf_counter_ns`` (absolute, never re-based, so
lateness does not accumulate); :func:`wait_until` sleeps until
``spin_margin`` before the deadline and busy-waits the rest (measured on this
kind of VM when the project was specified: plain sleep p50 100 µs late,
sleep to -200 µs then spin p50 0.2 µs). A cycle that starts after its
deadline runs at once (catch-up), so controller time stays on the wall clock.

:class:`RealtimeSetup` asks the OS, each where it allows it, for what a
real-time loop wants, and undoes it afterwards:

======================  =========================================================
setting                 how
======================  =========================================================
``SCHED_FIFO``          ``os.sched_setscheduler(0, SCHED_FIFO, priority)`` (this
                        thread only; Linux schedules threads)
CPU affinity            ``os.sched_setaffinity(0, {cpu})``: the last allowed CPU
                        unless told (this thread only)
``mlockall``            libc ``mlockall(MCL_CURRENT | MCL_FUTURE | MCL_ONFAULT)``:
                        no page is swapped out; later mappings are locked as
                        they are touched, not populated at once (with plain
                        ``MCL_FUTURE`` an allocator reserving a large arena,
                        pyarrow's, stalled the loop for 0.6 s here); without
                        ``MCL_ONFAULT`` (Linux < 4.4) ``MCL_CURRENT`` only
``gc.freeze``           ``gc.freeze()`` then ``gc.disable()``: no collector pause
                        in the loop (the loop allocates only small ints)
======================  =========================================================

A refusal is recorded with its reason (:attr:`RealtimeSetup.refused`),
never raised. Not real-time code itself (run before and after the loop).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time

__all__ = [
    "DEFAULT_SPIN_MARGIN_NS",
    "wait_until",
    "RealtimeSetup",
]

#: Default busy-wait tail before a deadline [ns] (200 µs on this kind of VM).
DEFAULT_SPIN_MARGIN_NS = 200_000

_MCL_CURRENT = 1
_MCL_FUTURE = 2
_MCL_ONFAULT = 4


def wait_until(deadline_ns: int, spin_margin_ns: int = DEFAULT_SPIN_MARGIN_NS) -> int:
    """Wait until ``time.perf_counter_ns() >= deadline_ns``: sleep, then busy-wait the tail.

    Parameters
    ----------
    deadline_ns : int
        Absolute deadline on ``time.perf_counter_ns``.
    spin_margin_ns : int
        Busy-wait this long before the deadline (0: sleep only, then at most
        a few spins).

    Returns
    -------
    int
        ``perf_counter_ns()`` on return (``>= deadline_ns``).
    """
    now = time.perf_counter_ns()
    rest = deadline_ns - now - spin_margin_ns
    if rest > 0:
        time.sleep(rest * 1e-9)
        now = time.perf_counter_ns()
    while now < deadline_ns:
        now = time.perf_counter_ns()
    return now


def _libc():
    name = ctypes.util.find_library("c") or "libc.so.6"
    return ctypes.CDLL(name, use_errno=True)


class RealtimeSetup:
    """The OS's real-time settings for the calling thread, applied and undone.

    Parameters
    ----------
    fifo_priority : int or None
        ``SCHED_FIFO`` priority (1-99); None: leave the scheduler alone.
    cpu : int or None
        CPU to pin this thread to; None: the last of the allowed CPUs; -1:
        leave the affinity alone.
    mlock : bool
        Lock the process's memory (``mlockall``).
    freeze_gc : bool
        ``gc.freeze()`` and ``gc.disable()`` for the loop.

    Attributes
    ----------
    applied : list of str
        What the OS granted, e.g. ``"SCHED_FIFO 50"``, ``"affinity cpu 1"``.
    refused : dict of str -> str
        What it refused, with the reason (never raised).
    """

    def __init__(
        self,
        fifo_priority: int | None = 50,
        cpu: int | None = None,
        mlock: bool = True,
        freeze_gc: bool = True,
    ):
        self.fifo_priority = fifo_priority
        self.cpu = cpu
        self.mlock = mlock
        self.freeze_gc = freeze_gc
        self.applied: list[str] = []
        self.refused: dict[str, str] = {}
        self._undo: list = []

    def apply(self) -> RealtimeSetup:
        """Ask for every setting; record what was granted and what was refused.

        Returns
        -------
        RealtimeSetup
            ``self``.
        """
        if self.fifo_priority is not None:
            self._try("SCHED_FIFO", self._fifo)
        if self.cpu != -1:
            self._try("affinity", self._affinity)
        if self.mlock:
            self._try("mlockall", self._mlockall)
        if self.freeze_gc:
            self._try("gc.freeze", self._gc)
        return self

    def restore(self) -> None:
        """Undo what :meth:`apply` got, in reverse order (errors are ignored)."""
        while self._undo:
            undo = self._undo.pop()
            try:
                undo()
            except Exception:  # noqa: BLE001 - restoring is best effort
                pass

    def message(self) -> str:
        """One line: what was applied and what was refused (with the reasons).

        Returns
        -------
        str
        """
        ok = ", ".join(self.applied) or "nothing"
        if not self.refused:
            return f"realtime: applied {ok}; nothing refused"
        no = "; ".join(f"{k} ({v})" for k, v in self.refused.items())
        return f"realtime: applied {ok}; refused {no}"

    def __enter__(self) -> RealtimeSetup:
        return self.apply()

    def __exit__(self, *exc) -> None:
        self.restore()

    def _try(self, name: str, fn) -> None:
        try:
            what = fn()
        except Exception as exc:  # noqa: BLE001 - a refusal is recorded, never raised
            self.refused[name] = f"{type(exc).__name__}: {exc}"
            return
        if what:
            self.applied.append(what)

    def _fifo(self) -> str:
        if not hasattr(os, "sched_setscheduler"):
            raise OSError("os.sched_setscheduler is not available on this platform")
        old_policy = os.sched_getscheduler(0)
        old_param = os.sched_getparam(0)
        prio = int(self.fifo_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        self._undo.append(lambda: os.sched_setscheduler(0, old_policy, old_param))
        return f"SCHED_FIFO {prio}"

    def _affinity(self) -> str:
        if not hasattr(os, "sched_setaffinity"):
            raise OSError("os.sched_setaffinity is not available on this platform")
        old = os.sched_getaffinity(0)
        cpu = max(old) if self.cpu is None else int(self.cpu)
        os.sched_setaffinity(0, {cpu})
        self._undo.append(lambda: os.sched_setaffinity(0, old))
        return f"affinity cpu {cpu} (of {len(old)})"

    def _mlockall(self) -> str:
        libc = _libc()
        what = "mlockall(CURRENT|FUTURE|ONFAULT)"
        if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE | _MCL_ONFAULT) != 0:
            what = "mlockall(CURRENT)"
            if libc.mlockall(_MCL_CURRENT) != 0:
                err = ctypes.get_errno()
                raise OSError(err, os.strerror(err))
        self._undo.append(libc.munlockall)
        return what

    def _gc(self) -> str:
        was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        gc.disable()

        def undo():
            gc.unfreeze()
            if was_enabled:
                gc.enable()

        self._undo.append(undo)
        return "gc frozen and disabled"
