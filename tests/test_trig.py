"""The inline sincos/atan2 of the hot path against libm (spacehil.trig)."""

import math

import numpy as np
import pytest

from spacehil._jit import kernel
from spacehil.trig import atan2, sincos


@kernel
def _sincos_many(x, s, c):
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])


@kernel
def _atan2_many(y, x, out):
    for i in range(x.shape[0]):
        out[i] = atan2(y[i], x[i])


def _ulps(approx, exact):
    """Error in units of the last place of the exact value (at least of the smallest normal)."""
    spacing = np.spacing(np.maximum(np.abs(exact), np.finfo(float).tiny))
    return np.abs(approx - exact) / spacing


def _abs_err(approx, exact):
    return np.abs(approx - exact)


@pytest.mark.parametrize("scale", [1.0, 7.0, 1e3, 1e7])
def test_sincos_matches_libm_to_two_ulp_or_1e_16_absolute(scale):
    rng = np.random.default_rng(3)
    x = rng.uniform(-scale, scale, 200_000)
    # the octant boundaries and the points where sin or cos is zero are the hard ones
    k = np.arange(-64, 65)
    x = np.concatenate([x, k * math.pi / 4, np.nextafter(k * math.pi / 4, np.inf), [0.0, -0.0]])
    s, c = np.empty_like(x), np.empty_like(x)
    _sincos_many(x, s, c)
    for approx, exact in ((s, np.sin(x)), (c, np.cos(x))):
        err = np.minimum(_ulps(approx, exact), _abs_err(approx, exact) / 1.2e-16)
        assert err.max() <= 2.0, f"worst {err.max():.2f} at x = {x[err.argmax()]!r}"
    assert math.copysign(1.0, s[-1]) < 0.0, "sin(-0) must be -0"


def test_sincos_of_non_finite_is_nan():
    x = np.array([np.inf, -np.inf, np.nan])
    s, c = np.empty(3), np.empty(3)
    _sincos_many(x, s, c)
    assert np.all(np.isnan(s)) and np.all(np.isnan(c))


@pytest.mark.parametrize("scale", [1e-3, 1.0, 1e4])
def test_atan2_matches_libm_to_two_ulp(scale):
    rng = np.random.default_rng(4)
    y = rng.normal(0.0, scale, 300_000)
    x = rng.normal(0.0, scale, 300_000)
    # octant edges: |y| = |x|, |y| = 0.66 |x|, the axes
    t = rng.normal(0.0, scale, 1000)
    y = np.concatenate([y, t, -t, 0.66 * t, t, np.zeros(1000), t])
    x = np.concatenate([x, t, t, t, 0.66 * t, t, np.zeros(1000)])
    out = np.empty_like(x)
    _atan2_many(y, x, out)
    err = _ulps(out, np.arctan2(y, x))
    i = err.argmax()
    assert err.max() <= 2.0, f"worst {err.max():.2f} ulp at (y, x) = ({y[i]!r}, {x[i]!r})"


def test_atan2_signed_zeros_and_special_values_follow_libm():
    pairs = [
        (0.0, 0.0), (-0.0, 0.0), (0.0, -0.0), (-0.0, -0.0), (1.0, 0.0), (-1.0, -0.0),
        (0.0, -1.0), (-0.0, -1.0), (1e-300, 1e300), (1e300, 1e-300), (5e-324, -1.0),
    ]  # fmt: skip
    y = np.array([p[0] for p in pairs])
    x = np.array([p[1] for p in pairs])
    out = np.empty_like(x)
    _atan2_many(y, x, out)
    exact = np.arctan2(y, x)
    assert np.all(_ulps(out, exact) <= 1.0), list(zip(pairs, out, exact, strict=True))
    assert np.array_equal(np.signbit(out), np.signbit(exact)), "sign of zero results"
    bad = np.empty(3)
    _atan2_many(np.array([np.nan, 1.0, np.inf]), np.array([1.0, np.nan, 1.0]), bad)
    assert np.all(np.isnan(bad))
