"""The collision tracker's per-tick scan, compiled into the tick loop.

:func:`track_tick` runs after every tick of :func:`spacehil.loop.run_ticks`
on the row the tick just logged (still in cache; a scratch row in a batch).
It keeps a few running numbers in a state vector and appends an event row
to an event buffer at each change of the contact gate and of the real
contact; :class:`spacehil.tracking.RunTracker` turns the events into the
summary's collision records after each chunk. Only the events reach Python,
so the tracker costs a few nanoseconds a tick instead of the 30-35 ns a
tick that copying 17 track rows out of the loop and scanning them with
numpy cost (``docs/design.md``).

What is tracked is defined by the array-based reference trackers,
:class:`spacehil.metrics.CollisionTracker` and
:class:`spacehil.tracking.PortTracker` (a test runs both on the same runs):

* the gate (``in_contact > 0.5``): each opening (``START``, with the speed
  ``||v_des||`` at the last tick before it whose ``||F_mea|| < force_off``;
  the run's first tick if there is none) and each closing (``END``, with the
  speed, ``k_hat``, ``c_hat``, the port velocity and angular velocity and the
  kinetic energy at that tick, and the largest finite ``||F_mea||`` and
  ``||F_true||`` over the ticks in contact);
* the rebound: the first tick from a closing on at which the dynamics gets
  no wrench (the rendered wrench ``comp_*`` is zero) while the gate stays
  shut (``SETTLE``, with the speed, the port velocity and angular velocity
  and the kinetic energy there). A strategy may render the force's last
  newtons after the gate has closed (``hifi`` renders its contact window);
  the rebound is the speed once that has ended. There is no ``SETTLE`` where
  the gate opens again first or the wrench is never zero (``none`` renders
  the sensor's noise in free flight): the closing's values stand;
* the real contact (``penetration_m > 0``; NaN is no contact): each
  ``TOUCH`` and ``RELEASE`` with the penetration at the tick before and at
  the tick itself, so that Python interpolates the crossing time;
* the identifier's updates (and those with ``c_hat < 0``), the first and the
  last kinetic energy and the last port energy.

Real-time safe (no allocation); the caller sizes the event buffer for two
events a tick (:func:`event_capacity`).
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel
from .logcols import col
from .math3d import norm

__all__ = [
    "new_state",
    "event_capacity",
    "track_tick",
    "EVENT_WIDTH",
    "START",
    "END",
    "TOUCH",
    "RELEASE",
    "SETTLE",
]

# state vector slots
S_N = 0  # ticks tracked (the global index of the next one)
S_GATE = 1  # the gate at the last tick (0/1)
S_HAS_FREE = 2  # a tick with ||F_mea|| < force_off was seen (0/1)
S_FREE_V = 3  # v_des (3) at the last such tick
S_V0 = 6  # v_des (3) at the run's first tick
S_PEAK_F = 9  # largest finite ||F_mea|| since the gate opened
S_PEAK_T = 10  # ... and ||F_true||
S_N_UPD = 11  # identifier updates
S_N_NEG = 12  # ... with c_hat < 0
S_KE0 = 13  # kinetic energy at the first tick
S_KE1 = 14  # ... at the last tick
S_E1 = 15  # port energy at the last tick
S_LAST_T = 16  # time of the last tick
S_LAST_PEN = 17  # penetration at the last tick
S_TOUCH = 18  # real contact at the last tick (0/1)
S_N_EV = 19  # events in the buffer (the reader sets it back to 0)
S_FORCE_OFF = 20  # the gate's release threshold [N]
S_SETTLE = 21  # a closing waits for its rebound (0/1)
N_STATE = 22

#: event kinds (column 0 of an event row); column 1 is the event's global tick
START, END, TOUCH, RELEASE, SETTLE = 1.0, 2.0, 3.0, 4.0, 5.0
#: columns of an event row: START (t, speed_in), END (t, speed_out, k_hat,
#: c_hat, peak_F, peak_F_true, v_des 3, w_des 3, kinetic energy), TOUCH and
#: RELEASE (t0, pen0, t1, pen1), SETTLE (t, speed_out, -, -, -, -, v_des 3,
#: w_des 3, kinetic energy)
EVENT_WIDTH = 16

_C_T = col("t_s")
_C_GATE = col("in_contact")
_C_F = col("mea_Fx_N")
_C_FT = col("true_Fx_N")
_C_V = col("des_vx_mps")
_C_W = col("des_wx_radps")
_C_K = col("k_hat_N_per_m")
_C_C = col("c_hat_Ns_per_m")
_C_UPD = col("id_updated")
_C_KE = col("kinetic_energy_J")
_C_E = col("E_port_J")
_C_PEN = col("penetration_m")
_C_COMP = col("comp_Fx_N")  # the rendered wrench, six columns


def new_state(force_off_N: float) -> np.ndarray:
    """The state vector of a run that has tracked no tick yet.

    Parameters
    ----------
    force_off_N : float
        The gate's release threshold [N] (a tick with ``||F_mea||`` below it
        is free flight).

    Returns
    -------
    ndarray
        ``(N_STATE,)`` float64.
    """
    st = np.zeros(N_STATE)
    st[S_PEAK_F] = st[S_PEAK_T] = -np.inf
    st[S_KE0] = st[S_KE1] = st[S_E1] = np.nan
    st[S_LAST_T] = st[S_LAST_PEN] = np.nan
    st[S_FORCE_OFF] = float(force_off_N)
    return st


def event_capacity(ticks: int) -> int:
    """Event rows a chunk of ``ticks`` ticks may append (three a tick at most)."""
    return 3 * int(ticks) + 2


@kernel
def _norm_at(row, c):
    """``||row[c : c + 3]||`` (:func:`spacehil.math3d.norm`)."""
    return norm((row[c], row[c + 1], row[c + 2]))


@kernel
def _port_event(e, row, n, t, kind):
    """Fill an event row with the tick's speed, port velocities and kinetic energy."""
    e[0] = kind
    e[1] = n
    e[2] = t
    e[3] = _norm_at(row, _C_V)
    for j in range(3):
        e[8 + j] = row[_C_V + j]
        e[11 + j] = row[_C_W + j]
    e[14] = row[_C_KE]


@kernel
def track_tick(log, r, st, ev):
    """Track the tick whose row is ``log[r]`` (see the module docstring).

    Parameters
    ----------
    log : (n, n_columns) array
        The log; row ``r`` is the tick's, just written.
    r : int
    st : (N_STATE,) array
        The run's state vector (:func:`new_state`), updated.
    ev : (m, EVENT_WIDTH) array
        The event buffer; rows ``st[S_N_EV]`` on are free.
    """
    row = log[r]
    n = st[S_N]
    t = row[_C_T]
    g = row[_C_GATE] > 0.5
    f = _norm_at(row, _C_F)
    if n == 0.0:
        st[S_KE0] = row[_C_KE]
        for j in range(3):
            st[S_V0 + j] = row[_C_V + j]
    if g != (st[S_GATE] > 0.5):
        k = int(st[S_N_EV])
        e = ev[k]
        e[1] = n
        e[2] = t
        if g:
            e[0] = START
            e[3] = _norm_at(st, S_FREE_V if st[S_HAS_FREE] > 0.5 else S_V0)
            st[S_SETTLE] = 0.0
        else:
            _port_event(e, row, n, t, END)
            e[4] = row[_C_K]
            e[5] = row[_C_C]
            e[6] = st[S_PEAK_F]
            e[7] = st[S_PEAK_T]
            st[S_SETTLE] = 1.0
        st[S_N_EV] = k + 1
        st[S_PEAK_F] = -np.inf
        st[S_PEAK_T] = -np.inf
        st[S_GATE] = 1.0 if g else 0.0
    if st[S_SETTLE] > 0.5:
        zero = True
        for j in range(6):
            if row[_C_COMP + j] != 0.0:  # NaN too
                zero = False
        if zero:
            k = int(st[S_N_EV])
            _port_event(ev[k], row, n, t, SETTLE)
            st[S_N_EV] = k + 1
            st[S_SETTLE] = 0.0
    if f < st[S_FORCE_OFF]:
        st[S_HAS_FREE] = 1.0
        for j in range(3):
            st[S_FREE_V + j] = row[_C_V + j]
    if g:
        if math.isfinite(f) and f > st[S_PEAK_F]:
            st[S_PEAK_F] = f
        ft = _norm_at(row, _C_FT)
        if math.isfinite(ft) and ft > st[S_PEAK_T]:
            st[S_PEAK_T] = ft
    if row[_C_UPD] > 0.5:
        st[S_N_UPD] += 1.0
        if row[_C_C] < 0.0:
            st[S_N_NEG] += 1.0
    p = row[_C_PEN]
    touching = p > 0.0  # NaN (a faulting tick, a real rig): not touching
    if touching != (st[S_TOUCH] > 0.5):
        k = int(st[S_N_EV])
        e = ev[k]
        e[0] = TOUCH if touching else RELEASE
        e[1] = n
        if n > 0.0:
            e[2] = st[S_LAST_T]
            e[3] = st[S_LAST_PEN]
        else:  # in contact at the run's first tick
            e[2] = t
            e[3] = np.nan
        e[4] = t
        e[5] = p
        st[S_N_EV] = k + 1
        st[S_TOUCH] = 1.0 if touching else 0.0
    st[S_LAST_T] = t
    st[S_LAST_PEN] = p
    st[S_KE1] = row[_C_KE]
    st[S_E1] = row[_C_E]
    st[S_N] = n + 1.0
