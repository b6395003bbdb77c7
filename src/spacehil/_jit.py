"""The one decorator every per-tick kernel is compiled with.

``kernel`` is ``numba.njit`` with the project's options:

* ``cache=True``: compiled code is written next to the sources and loaded
  in later processes (start-up in a fraction of a second instead of a
  compile);
* ``error_model="numpy"``: a float division by zero gives inf/NaN (which
  the kernels guard explicitly) instead of raising, so no hidden branch
  and exception path sits in every division of the hot loop;
* ``nogil=True``: a compiled tick releases the GIL (threads of a real-time
  runner or a batch can run beside it).

``fastmath`` is deliberately off: the kernels rely on ``isfinite`` checks
to catch faults, which ``fastmath``'s no-NaN assumption would delete.

Set ``NUMBA_DISABLE_JIT=1`` to run the same kernels as plain Python.
"""

from __future__ import annotations

from numba import njit

__all__ = ["kernel"]

_OPTIONS = dict(cache=True, error_model="numpy", nogil=True)


def kernel(fn=None, **options):
    """Compile ``fn`` as a spacehil kernel (``@kernel``, or ``@kernel(**numba_options)``)."""
    opts = {**_OPTIONS, **options}
    if fn is None:
        return njit(**opts)
    return njit(**opts)(fn)
