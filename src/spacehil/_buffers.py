"""Large run buffers that a later run of the same process reuses once they are released.

A 20 s logged run writes a 14.7 MB log (20,000 rows of 92 float64). A fresh
``np.empty`` of that size is new memory from the kernel: every 4 KiB page is
faulted in and zeroed on first touch (the noise thread touches them ahead of
the loop, :class:`spacehil.session.NoiseSource`), which made the loop of a
logged run about 6 % slower than the same loop writing into memory it had
written before (``docs/bench/``). Processes that run many scenarios (the
benchmark, ``spacehil compare``, the fidelity table, sweeps with their logs
in memory) therefore keep the last few buffers (at most :data:`POOL_BYTES`)
and hand one out again once nothing else refers to it.

"Nothing else refers to it" is CPython's reference count: the pool's list
holds one reference and :func:`sys.getrefcount` its argument another, so a
count of 2 means no array, view (a view keeps its base alive), memoryview or
Arrow array built on the buffer is left. A run's result (its ``series`` and
``log`` are views of the buffer) therefore keeps the buffer out of the pool
for as long as the result, or any one of its columns, is alive. Elsewhere
than on CPython nothing is reused. Not real-time safe (it may allocate).
"""

from __future__ import annotations

import sys
import threading

import numpy as np

__all__ = ["take_buffer", "release_all", "POOL_BYTES"]

#: The most memory the pool keeps [bytes] (the oldest buffer is dropped
#: first; a larger buffer is never pooled): a few 20 s logs, so a process
#: that drops its results holds at most this much more than it would.
POOL_BYTES = 64 * 2**20

_POOL: list[np.ndarray] = []
_LOCK = threading.Lock()
_REUSE = sys.implementation.name == "cpython"


def take_buffer(shape: tuple[int, ...]) -> tuple[np.ndarray, bool]:
    """Return an uninitialised float64 array, reusing a released one of the same shape.

    Parameters
    ----------
    shape : tuple of int
        The array's shape.

    Returns
    -------
    buf : ndarray
        C-contiguous float64, contents undefined (as :func:`numpy.empty`):
        either a fresh array or a pooled one that no other object refers to
        any more. It is (or stays) in the pool, so a later call can reuse it
        once the caller has released it.
    reused : bool
        True for a pooled buffer (its pages are already in memory).
    """
    shape = tuple(int(s) for s in shape)
    with _LOCK:
        if _REUSE:
            for k in range(len(_POOL)):
                # 2: the pool's reference and getrefcount's argument
                if _POOL[k].shape == shape and sys.getrefcount(_POOL[k]) == 2:
                    buf = _POOL.pop(k)
                    _POOL.append(buf)  # most recently used last
                    return buf, True
        buf = np.empty(shape)
        if _REUSE and buf.nbytes <= POOL_BYTES:
            _POOL.append(buf)
            while sum(b.nbytes for b in _POOL) > POOL_BYTES:
                del _POOL[0]
        return buf, False


def release_all() -> None:
    """Drop the pool's references (the memory goes back once nothing else holds it)."""
    with _LOCK:
        _POOL.clear()
