"""Passivity observer and controller, Eq. 8, 9, 11-15.

Port: the contact, with force ``F_s`` (servicer ON target, sensor frame,
after Eq. 10) and port velocity ``v_des`` (the dynamics model's tool
velocity relative to the target). ``P = F . v > 0`` is power into the
environment; a passive contact has ``E >= 0`` (Eq. 7).

Observer (Eq. 8), with the controller's own dissipation included::

    E_obs(k) = E_obs(k-1) + F_ek(k) . v_des(k) T + F_a(k-1) . v_des(k-1) T

Elastic force (Eq. 9), the identified damping ``c_d`` removed, with the
compression/restitution split (compression ``v_des(k) . F_s(k) > 0`` uses
the previous sample)::

    F_ek(k) = F_s(k-1) - c_d(k-1) v_des(k-1)    if v_des(k) . F_s(k) > 0
              F_s(k)   - c_d(k)   v_des(k)      otherwise

The classic Hannaford-Ryu observer (strategy ``tdpa``) is the same with
``F_ek = F_s`` (no split, no damping), plus an *interval correction*
``+ 1/2 F_c(k-1) . (v_des(k) - v_des(k-1)) T`` (``F_c = F_ek + F_a``). The
force held over a step of the dynamics does its work at the step's mean
velocity, not at the sampled ``v_des(k-1)``: without the correction the
sampled observer over-counts the energy the contact absorbed by
``F^T Lambda^-1 F T^2 / 2`` per tick (2.5 % of the impact energy per
collision on the virtual wall), and the controller lets the loop give that
back, collision after collision. The paper's Eq. 9 split compensates most
of the same effect its own way (to first order, for a harmonic contact, the
shift to ``F_s(k-1)`` during compression removes about this amount; a small
leak remains, see docs/design.md), so ``paper`` uses Eq. 8 as written.

Controller (Eq. 11-13). When ``E_obs < 0`` the deficit is split over the
axes by the force (Eq. 11), ``E_i = E_obs |F_s,i| / ||F_s||``, and Eq. 12-13
give per axis ``F_a,i = -E_i / (v_des,i T)``: each axis dissipates its share
in this tick (``F_a,i v_des,i T = -E_i > 0``). Guards (the paper leaves them
open):

* an axis takes part only if it moves (``|v_des,i| >= v_eps``: no
  dissipation is possible without motion) and carries a real share of the
  force (``|F_s,i| / ||F_s|| >= share_min``, default 0.1: a share made of
  sensor noise on an axis that barely moves would ask for a huge force);
  the shares of the others go to the taking part (weights renormalised if
  they sum to less than 1), so at least the whole deficit is removed (Eq.
  11's shares sum to ``||F||_1 / ||F||_2 >= 1``: for an oblique force the
  paper's controller removes more than the deficit, up to sqrt(3) times);
* the force is bounded: ``||F_a|| <= B = max(max_force_N, ratio ||F_ek||)``
  with ``ratio >= 1``. If no axis takes part, or the per-axis force exceeds
  ``B``, the controller falls back to a damper along the elastic force's
  line (the contact normal ``n``): ``F_a = beta sign(v_n) n`` with
  ``v_n = v_des . n`` and ``beta = min(B, -E_obs / (|v_n| T))``. The elastic
  power is ``F_ek . v_des = ||F_ek|| v_n``, so with ``B >= ||F_ek||`` a
  saturated controller still absorbs at least this tick's elastic power:
  the remaining deficit never grows. (Along the normal, not along
  ``v_des``: near a turning point ``v_des`` is mostly lateral, and a bounded
  force along it would kick the satellites sideways.)

So after the controller acts, ``D = E_obs + F_a . v_des T >= 0`` unless the
controller is at its bound, and then ``D(k) >= D(k-1)`` (for ``tdpa``,
``D(k) >= D(k-1) + c(k)`` with ``c(k) <= 0`` the interval correction: energy
the last step already exchanged, which no force of this tick can undo).
A non-finite input is ignored (zero force, state untouched). Compensation
moment (Eq. 14) ``M_a = r_fsp x F_a`` with ``r_fsp`` the model's contact
point; compensated wrench (Eq. 15) ``F_comp = F_s + F_a``,
``M_comp = M_s + M_a``.

Contact gating (the paper leaves it open): observer and controller act only in contact;
outside, ``F_ek = F_a = 0``. The observer starts from ``E(0) = 0`` at every
contact start: every contact must be passive by itself.

``passivity_step`` is real-time safe, called every tick.
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import Field

from .._jit import kernel
from ..fields import f8, record_class
from ..schema import PosFloat, SectionModel

__all__ = [
    "PassivityConfig",
    "PARAMS",
    "STATE",
    "PassivityBlock",
    "params",
    "passivity_step",
]


class PassivityConfig(SectionModel):
    """Passivity observer/controller guards, Eq. 8-15 (section ``[compensation.passivity]``).

    See :mod:`spacehil.compensation.passivity`.
    """

    min_speed_mps: PosFloat = Field(1e-5, description="v_eps: no controller force below it")
    min_axis_share: Annotated[float, Field(ge=0.0, le=0.5)] = Field(
        0.1, description="an axis with a smaller share of ||F_s|| takes no part in Eq. 11-13"
    )
    max_force_N: PosFloat = Field(20.0, description="absolute part of the controller force bound")
    max_force_ratio: Annotated[float, Field(ge=1.0, le=100.0)] = Field(
        1.5, description="relative part: the bound is max(max_force_N, ratio ||F_ek||)"
    )


#: parameters of the observer/controller (controller model fields; T is the model's dt)
PARAMS = (
    f8("pc_v_eps", (), "m/s", "v_eps: an axis slower than this takes no part"),
    f8("pc_share_min", (), "-", "smallest force share of an axis that takes part"),
    f8("pc_F_max", (), "N", "absolute part of the controller force bound"),
    f8("pc_ratio", (), "-", "relative part: bound = max(pc_F_max, pc_ratio ||F_ek||)"),
)
#: state of the observer/controller (controller data fields)
STATE = (
    f8("po_E_obs", (), "J", "E_obs(k), before the controller acts (Eq. 8)"),
    f8("po_deficit", (), "J", "D(k) = E_obs(k) + F_a(k).v(k) T, after it acts"),
    f8("po_E_pc", (), "J", "energy dissipated by the controller so far"),
    f8("po_Fs_prev", 3, "N", "F_s(k-1), sensor frame"),
    f8("po_v_prev", 3, "m/s", "v_des(k-1), sensor frame"),
    f8("po_c_prev", (), "N s/m", "c_d(k-1)"),
    f8("po_Fa_prev", 3, "N", "F_a(k-1), sensor frame"),
    f8("po_at_bound", (), "flag", "1 if the controller could not remove the whole deficit"),
    f8("po_damping", (), "N s/m", "equivalent damping F_a.v / |v|^2 of this tick"),
    f8("po_Fc_prev", 3, "N", "F_ek(k-1) + F_a(k-1): the observed force of the last step"),
)

#: the block alone as one record (parameters, state and the sample time), for tests
PassivityBlock = record_class(
    "PassivityBlock",
    (f8("dt", (), "s", "sample time T"),) + PARAMS + STATE,
    "The passivity observer/controller's parameters and state in one record.",
)


def params(sc, cfg: PassivityConfig) -> dict:
    """The observer/controller's parameter fields from its config section.

    Parameters
    ----------
    sc : spacehil.config.Scenario
    cfg : PassivityConfig

    Returns
    -------
    dict
        Field name -> value.
    """
    return dict(
        pc_v_eps=float(cfg.min_speed_mps),
        pc_share_min=float(cfg.min_axis_share),
        pc_F_max=float(cfg.max_force_N),
        pc_ratio=float(cfg.max_force_ratio),
    )


@kernel
def _store_prev(d, F_s, v, c, Fa, Fek):
    for j in range(3):
        d.po_Fs_prev[j] = F_s[j]
        d.po_v_prev[j] = v[j]
        d.po_Fa_prev[j] = Fa[j]
        d.po_Fc_prev[j] = Fek[j] + Fa[j]
    d.po_c_prev = c


@kernel
def passivity_step(F_s, v, c_d, in_contact, contact_started, split, interval, m, d):
    """One tick of the passivity observer and controller (module docstring).

    Parameters
    ----------
    F_s, v : 3-tuples
        Compensated force [N] and port velocity ``v_des`` [m/s], sensor frame.
    c_d : float
        Identified damping, already projected to ``>= 0`` [N s/m].
    in_contact, contact_started : bool
        Contact gate now, and whether this tick opened a contact.
    split : bool
        Eq. 9 elastic force with the compression/restitution split (``paper``);
        False: the classic observer on the full force (``tdpa``).
    interval : bool
        Add the interval correction ``1/2 F_c(k-1) . (v(k) - v(k-1)) T``
        (module docstring), which makes the observer exact for the
        dynamics' energy (``tdpa``).
    m : record
        With ``dt`` and the parameter fields :data:`PARAMS`.
    d : record
        With the state fields :data:`STATE` (updated).

    Returns
    -------
    3-tuple
        The controller force ``F_a`` [N] (sensor frame).
    """
    zero = (0.0, 0.0, 0.0)
    T = m.dt
    d.po_at_bound = 0.0
    d.po_damping = 0.0
    ok = math.isfinite(c_d)
    for j in range(3):
        ok = ok and math.isfinite(F_s[j]) and math.isfinite(v[j])
    if not ok:
        # a non-finite input never reaches the observer's state or the output
        return zero
    if not in_contact:
        d.po_E_obs = 0.0
        d.po_deficit = 0.0
        _store_prev(d, F_s, v, c_d, zero, zero)
        return zero
    if contact_started:
        d.po_E_obs = 0.0
        for j in range(3):
            d.po_Fa_prev[j] = 0.0
    # Eq. 9: elastic force
    if split:
        if v[0] * F_s[0] + v[1] * F_s[1] + v[2] * F_s[2] > 0.0:
            c0 = d.po_c_prev
            Fp = d.po_Fs_prev
            vp = d.po_v_prev
            Fek = (Fp[0] - c0 * vp[0], Fp[1] - c0 * vp[1], Fp[2] - c0 * vp[2])
        else:
            Fek = (F_s[0] - c_d * v[0], F_s[1] - c_d * v[1], F_s[2] - c_d * v[2])
    else:
        Fek = F_s
    # Eq. 8: observer, including the controller's dissipation of the last tick
    Fa_p = d.po_Fa_prev
    v_p = d.po_v_prev
    pc_prev = (Fa_p[0] * v_p[0] + Fa_p[1] * v_p[1] + Fa_p[2] * v_p[2]) * T
    E = d.po_E_obs + (Fek[0] * v[0] + Fek[1] * v[1] + Fek[2] * v[2]) * T + pc_prev
    if interval and not contact_started:
        # the force held over the last step did work at the step's mean velocity
        corr = 0.0
        for j in range(3):
            fc = d.po_Fc_prev[j]
            corr += fc * (v[j] - v_p[j])
        E += 0.5 * corr * T
    d.po_E_obs = E
    d.po_E_pc += pc_prev
    Fa = zero
    if E < 0.0:
        Fa = _controller(F_s, Fek, v, E, T, m.pc_v_eps, m.pc_share_min, m.pc_F_max, m.pc_ratio, d)
    D = E + (Fa[0] * v[0] + Fa[1] * v[1] + Fa[2] * v[2]) * T
    d.po_deficit = D
    vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
    if vv > 0.0:
        d.po_damping = (Fa[0] * v[0] + Fa[1] * v[1] + Fa[2] * v[2]) / vv
    _store_prev(d, F_s, v, c_d, Fa, Fek)
    return Fa


@kernel
def _controller(F_s, Fek, v, E, T, v_eps, share_min, F_max, ratio, d):
    """PC force for a deficit ``E < 0`` (Eq. 11-13 with the guards)."""
    need = -E
    fn = math.sqrt(F_s[0] * F_s[0] + F_s[1] * F_s[1] + F_s[2] * F_s[2])
    ek = math.sqrt(Fek[0] * Fek[0] + Fek[1] * Fek[1] + Fek[2] * Fek[2])
    B = F_max
    if ratio * ek > B:
        B = ratio * ek
    # Eq. 11 weights, restricted to loaded, moving axes and renormalised
    w0 = abs(F_s[0]) / fn if fn > 0.0 else 0.0
    w1 = abs(F_s[1]) / fn if fn > 0.0 else 0.0
    w2 = abs(F_s[2]) / fn if fn > 0.0 else 0.0
    if w0 < share_min or abs(v[0]) < v_eps:
        w0 = 0.0
    if w1 < share_min or abs(v[1]) < v_eps:
        w1 = 0.0
    if w2 < share_min or abs(v[2]) < v_eps:
        w2 = 0.0
    W = w0 + w1 + w2
    if W > 0.0:
        if W < 1.0:
            w0 /= W
            w1 /= W
            w2 /= W
        # Eq. 12-13: F_a,i = -E_i / (v_i T)
        f0 = need * w0 / (v[0] * T) if w0 > 0.0 else 0.0
        f1 = need * w1 / (v[1] * T) if w1 > 0.0 else 0.0
        f2 = need * w2 / (v[2] * T) if w2 > 0.0 else 0.0
        if math.sqrt(f0 * f0 + f1 * f1 + f2 * f2) <= B:
            return (f0, f1, f2)
    # bounded fallback: a damper along the elastic force's line (the contact
    # normal), F_a = beta sign(v_n) n with beta = min(need / (|v_n| T), B)
    if ek > 0.0:
        n0, n1, n2 = Fek[0] / ek, Fek[1] / ek, Fek[2] / ek
    elif fn > 0.0:
        n0, n1, n2 = F_s[0] / fn, F_s[1] / fn, F_s[2] / fn
    else:
        d.po_at_bound = 1.0
        return (0.0, 0.0, 0.0)
    vn = v[0] * n0 + v[1] * n1 + v[2] * n2
    if vn == 0.0:
        d.po_at_bound = 1.0
        return (0.0, 0.0, 0.0)
    avn = abs(vn)
    beta = B
    if need < B * avn * T:
        beta = need / (avn * T)
    else:
        d.po_at_bound = 1.0
    if vn < 0.0:
        beta = -beta
    return (beta * n0, beta * n1, beta * n2)
