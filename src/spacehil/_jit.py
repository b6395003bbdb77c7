"""The one decorator every per-tick kernel is compiled with.

``kernel`` is ``numba.njit`` with the project's options:

* ``cache=True``: compiled code is written next to the sources and loaded
  in later processes (start-up in a fraction of a second instead of a
  compile);
* ``error_model="numpy"``: a float division by zero gives inf/NaN (which
  the kernels guard explicitly) instead of raising, so no hidden branch
  and exception path sits in every division of the hot loop;
* ``nogil=True``: a compiled tick releases the GIL (threads of a real-time
  runner or a batch can run beside it);
* ``_nrt=False``: numba's reference-counting runtime is off. A kernel
  never allocates, so it needs none, and without it no array view or
  argument costs an ``NRT_incref``/``NRT_decref`` call (with it on, those
  calls were about a sixth of the tick's time). The few offline kernels that
  return a new array (the ground truth's right-hand side) ask for it back
  with ``@kernel(_nrt=True)``;
* ``forceinline=True``: LLVM inlines every kernel into its caller, so a
  whole tick is one straight function with no calls (numba's calling
  convention passes each nested array as seven words on the stack and
  checks a status after every call; inlined, the tick ran about 25 %
  faster). Typing is unchanged (this is LLVM's ``alwaysinline``, not
  numba's IR-level ``inline="always"``), so compile time barely moves;
* ``fastmath={"contract"}``: the one fast-math flag that is on. It lets
  LLVM fuse ``a * b + c`` into a fused multiply-add (one rounding instead
  of two, half the latency of a dependent chain: the polynomials, the
  matrix products); the tick ran about 17 % faster. The other flags stay
  off: the kernels rely on ``isfinite`` checks to catch faults, which the
  no-NaN/no-inf assumptions would delete, and on IEEE signed zeros.

Set ``NUMBA_DISABLE_JIT=1`` to run the same kernels as plain Python.
"""

from __future__ import annotations

from numba import njit

__all__ = ["kernel"]

_OPTIONS = dict(
    cache=True,
    error_model="numpy",
    nogil=True,
    _nrt=False,
    forceinline=True,
    fastmath={"contract"},
)


def kernel(fn=None, **options):
    """Compile ``fn`` as a spacehil kernel (``@kernel``, or ``@kernel(**numba_options)``)."""
    opts = {**_OPTIONS, **options}
    if fn is None:
        return njit(**opts)
    return njit(**opts)(fn)
