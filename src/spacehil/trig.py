"""Inline ``sincos`` and ``atan2`` for the tick's hot path.

The tick needs six sine/cosine pairs (forward kinematics of the six joints,
Eq. 2) and six ``atan2`` (the joint angles of the closed-form IK). Through
libm these are opaque calls that cannot be inlined: measured in a numba
loop on the 2-vCPU development VM, ``math.atan2`` costs about 28 ns and a
``sin``/``cos`` pair about 18 ns, together a third of the whole tick; the
kernels here cost about 10 ns each in the same loop. They are plain
arithmetic that LLVM inlines and schedules with the surrounding code: a
Cody-Waite reduction and the minimax polynomials of Cephes' ``sin.c`` /
``atan.c`` (S. L. Moshier, Cephes Math Library 2.8), which are accurate to
about one ulp (``tests/test_trig.py`` checks them against libm to 2 ulp over
the ranges the tick uses and beyond).

Domain: ``sincos`` is accurate for ``|x| < 1e8`` (the three-part Cody-Waite
reduction); joint angles are a few radians. ``atan2`` follows the libm
conventions for finite arguments, signed zeros included; an infinite
argument gives NaN (the tick never has one: it checks its inputs). NaN in
gives NaN out for both. Real-time safe.
"""

from __future__ import annotations

import math

from ._jit import kernel

__all__ = ["sincos", "atan2"]

# Cephes sin.c: pi/4 in three parts (Cody-Waite) and the polynomials of
# sin(z)/z - 1 and cos(z) - 1 + z^2/2 on |z| <= pi/4, in z^2
_DP1 = 7.85398125648498535156e-1
_DP2 = 3.77489470793079817668e-8
_DP3 = 2.69515142907905952645e-15
_FOPI = 1.27323954473516268615  # 4/pi
_S0, _S1, _S2 = 1.58962301576546568060e-10, -2.50507477628578072866e-8, 2.75573136213857245213e-6
_S3, _S4, _S5 = -1.98412698295895385996e-4, 8.33333333332211858878e-3, -1.66666666666666307295e-1
_C0, _C1, _C2 = -1.13585365213876817300e-11, 2.08757008419747316778e-9, -2.75573141792967388112e-7
_C3, _C4, _C5 = 2.48015872888517045348e-5, -1.38888888888730564116e-3, 4.16666666666665929218e-2


@kernel
def sincos(x):
    """``(sin x, cos x)`` with one shared range reduction (Cephes ``sin.c``).

    ``x = j pi/4 + z``, ``|z| <= pi/4``; the octant ``j`` picks which
    polynomial gives which function and the signs. About 30 flops, no call.
    """
    ax = abs(x)
    y = math.floor(ax * _FOPI)
    j = int(y)
    if j & 1:  # map zeros to origin
        j += 1
        y += 1.0
    j &= 7
    z = ((ax - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    ps = z + z * zz * (((((_S0 * zz + _S1) * zz + _S2) * zz + _S3) * zz + _S4) * zz + _S5)
    pc = (
        1.0
        - 0.5 * zz
        + zz * zz * (((((_C0 * zz + _C1) * zz + _C2) * zz + _C3) * zz + _C4) * zz + _C5)
    )
    # octant j (even): 0 -> (s, c), 2 -> (c, -s), 4 -> (-s, -c), 6 -> (-c, s)
    if j == 0:
        s, c = ps, pc
    elif j == 2:
        s, c = pc, -ps
    elif j == 4:
        s, c = -ps, -pc
    else:
        s, c = -pc, ps
    if math.copysign(1.0, x) < 0.0:  # sin is odd (sin(-0) = -0)
        s = -s
    if not math.isfinite(x):
        s = c = x - x  # NaN (inf - inf or NaN)
    return s, c


# Cephes atan.c: atan(u) = u + u^3 P(u^2)/Q(u^2) on |u| <= 0.66
_P0, _P1, _P2 = -8.750608600031904122785e-1, -1.615753718733365076637e1, -7.500855792314704667340e1
_P3, _P4 = -1.228866684490136173410e2, -6.485021904942025371773e1
_Q0, _Q1, _Q2 = 2.485846490142306297962e1, 1.650270098316988542046e2, 4.328810604912902668951e2
_Q3, _Q4 = 4.853903996359136964868e2, 1.945506571482613964425e2
_MOREBITS = 6.123233995736765886130e-17  # pi/2 - fl(pi/2)
_PIO4 = 0.78539816339744830962
_PIO2 = 1.57079632679489661923
_PI = 3.14159265358979323846


@kernel
def atan2(y, x):
    """``atan2(y, x)`` in (-pi, pi] (Cephes ``atan.c`` core, one octant).

    With ``a = min(|x|, |y|)``, ``b = max(|x|, |y|)``: ``atan(a/b)`` for
    ``a <= 0.66 b``, else ``pi/4 + atan((a - b)/(a + b))`` (argument within
    +-0.205), then the octant by symmetry. Two divisions, no call.
    """
    ax = abs(x)
    ay = abs(y)
    swap = ay > ax
    a = ax if swap else ay
    b = ay if swap else ax
    if a > 0.66 * b:
        u = (a - b) / (a + b)
        base = _PIO4
        extra = 0.5 * _MOREBITS
    else:
        u = a / b if b > 0.0 else 0.0
        base = 0.0
        extra = 0.0
    z = u * u
    p = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    q = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    r = base + (u + u * (z * p / q) + extra)
    if swap:
        r = (_PIO2 - r) + _MOREBITS
    if math.copysign(1.0, x) < 0.0:
        r = (_PI - r) + 2.0 * _MOREBITS
    r = math.copysign(r, y)
    if not (math.isfinite(x) and math.isfinite(y)):
        r = x + y if (x != x or y != y) else (x - x) * (y - y)  # NaN in, NaN out
    return r
