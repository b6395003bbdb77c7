"""The analytic stability boundary of the uncompensated loop, for a linear contact.

Without compensation the testbed renders the contact force of a delayed
position: for a linear spring-damper contact ``F = k x + c xdot`` on the
effective mass ``m`` (``m_e = m_s m_t / (m_s + m_t)`` for a central impact)
and a total loop delay ``tau``, the rendered motion obeys the delay
differential equation

    m x''(t) + c x'(t - tau) + k x(t - tau) = 0,

with the characteristic equation ``m s^2 + (c s + k) exp(-s tau) = 0``. At
``tau = 0`` every root has ``Re s < 0`` (for ``c > 0``); as ``tau`` grows a
pair of roots crosses the imaginary axis at ``s = +-i omega``, where

* the magnitudes match: ``m omega^2 = |k + i c omega|``, so
  ``omega^2 = (c^2 + sqrt(c^4 + 4 m^2 k^2)) / (2 m^2)``;
* the phases match: ``omega tau = arg(k + i c omega) = atan2(c omega, k)``
  (mod 2 pi; the first crossing is the smallest positive ``tau``).

So the critical delay is ``tau_c = atan2(c omega, k) / omega`` (about
``c / k`` for light damping): below it the delayed contact still dissipates,
above it the loop makes energy and every rebound grows. An undamped spring
(``c = 0``) is unstable at any delay. ``tau`` is the whole loop's delay: the
robot's transport delay plus, to first order, the servo and sensor lags'
time constants (a lag ``1/(1 + T s)`` is ``exp(-T s)`` to first order) and
about one sample of the discrete loop.

Not real-time code (plain Python, used by tests, sweeps and their maps).
"""

from __future__ import annotations

import cmath
import math

__all__ = ["critical_delay", "crossing_frequency", "characteristic"]


def crossing_frequency(m: float, k: float, c: float) -> float:
    """The frequency ``omega`` [rad/s] at which the characteristic roots cross ``Re s = 0``.

    Parameters
    ----------
    m : float
        Effective mass [kg], > 0.
    k : float
        Contact stiffness [N/m], > 0.
    c : float
        Contact damping [N s/m], >= 0.

    Returns
    -------
    float
    """
    _check(m, k, c)
    return math.sqrt((c * c + math.sqrt(c**4 + 4.0 * m * m * k * k)) / (2.0 * m * m))


def critical_delay(m: float, k: float, c: float) -> float:
    """The critical loop delay ``tau_c`` [s] of an uncompensated linear contact (module docstring).

    Parameters
    ----------
    m : float
        Effective mass [kg], > 0.
    k : float
        Contact stiffness [N/m], > 0.
    c : float
        Contact damping [N s/m], >= 0 (0 gives 0: unstable at any delay).

    Returns
    -------
    float

    Raises
    ------
    ValueError
        For an argument that is not a real number in its range, or values so
        extreme that the crossing frequency overflows a float.
    """
    try:
        w = crossing_frequency(m, k, c)
    except OverflowError:
        raise ValueError(
            f"m = {m!r}, k = {k!r}, c = {c!r}: the crossing frequency overflows a float"
        ) from None
    return math.atan2(c * w, k) / w


def characteristic(s: complex, m: float, k: float, c: float, tau: float) -> complex:
    """The characteristic function ``m s^2 + (c s + k) exp(-s tau)``.

    Parameters
    ----------
    s : complex
    m, k, c : float
        Effective mass [kg], stiffness [N/m], damping [N s/m].
    tau : float
        Loop delay [s].

    Returns
    -------
    complex
    """
    return m * s * s + (c * s + k) * cmath.exp(-s * tau)


def _check(m: float, k: float, c: float) -> None:
    for name, v in (("m", m), ("k", k), ("c", c)):
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise ValueError(f"{name} must be a real number, got {v!r}")
    if not (m > 0.0 and math.isfinite(m)):
        raise ValueError(f"m must be > 0 and finite, got {m!r}")
    if not (k > 0.0 and math.isfinite(k)):
        raise ValueError(f"k must be > 0 and finite, got {k!r}")
    if not (c >= 0.0 and math.isfinite(c)):
        raise ValueError(f"c must be >= 0 and finite, got {c!r}")
