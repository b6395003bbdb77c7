"""Contact parameter identification, Eq. 16-22.

Along the force direction ``u = F_s / ||F_s||`` the contact behaves as
``Delta F = k_d Delta p + c_d Delta v`` (Eq. 18-21), where ``p, v`` are the
contact point's position and velocity from the robot's measured state
(Eq. 16-17). The state ``X = [k_d, c_d]`` is estimated with ``A = G = I``
and ``H = [Delta p, Delta v]`` (Eq. 22).

Where the paper's estimator was fragile (its damping went negative), this one
is made robust, in these documented ways:

* **Same lag on both sides.** The regression uses the *measured* force
  ``F_mea`` and passes the contact-point position and velocity through a
  replica of the sensor's first-order lag (first-order-hold exact) and of
  its transport delay. Eq. 21 is linear, so it holds between the lagged
  signals, with no lag between force and kinematics and none of the noise
  that the phase lead of Eq. 10 amplifies (3.6x at ``tau_m = 2 T``). A lag
  ``delta`` left between force and kinematics would bias the damping by
  ``-k delta`` (70 N s/m per millisecond on the virtual wall): the likely
  cause of the paper's negative damping.
* **Increments over n ticks** (``increment_ticks``): ``Delta x = x[k] -
  x[k-n]`` instead of ``x[k] - x[k-1]``. The relation is exact for any ``n``;
  the damping term ``c Delta v`` grows with ``n`` while the noise does not,
  so the damping becomes observable under realistic force noise.
* **Only in contact, only with excitation**: an update needs the whole
  increment window inside the contact, after the replica lag has forgotten
  the samples from before it (``settle_ticks``, five ``tau_m``: before the
  contact ``F = 0`` while ``k p < 0``, so those samples break Eq. 21), and
  ``|Delta p| >= min_dp_m`` or ``|Delta v| >= min_dv_mps``.
* **Sage-Husa adaptive measurement noise** ``R`` with forgetting factor
  ``b``: ``d_j = (1 - b)/(1 - b^(j+1))``,
  ``R_j = (1 - d_j) R_(j-1) + d_j (e_j^2 - H P^- H^T)``, floored at
  ``R_min > 0`` so it stays positive (Sage-Husa's estimate can go negative).
  The process noise ``Q`` is fixed (parameters drift slowly).
* **Joseph-form covariance update**
  ``P = (I - K H) P^- (I - K H)^T + K R K^T`` (stays symmetric positive
  definite under rounding).
* **Contact-start policy** ``carry`` (default): estimates and covariance
  carry over from one contact to the next - it is the same mechanism, so
  every contact refines the same parameters; only the increment window
  restarts. ``reset`` re-initialises ``X`` and ``P`` at every contact start.
* **Projection before use**: the damping handed to the passivity controller
  is ``clip(c_d, 0, max_damping)``; a negative estimate can never inject
  energy (the filter keeps its unprojected estimate so it stays unbiased).

Recursive least squares with forgetting factor ``lambda`` is offered as a
second identifier on the same regression (``method = "rls"``), with the
covariance trace bounded against wind-up.

Kernels are real-time safe (no allocation), called every tick.
"""

from __future__ import annotations

import math

from .._jit import kernel

__all__ = [
    "SAGE_HUSA",
    "RLS",
    "lag_replica_step",
    "sage_husa_update",
    "rls_update",
    "identify_step",
    "ID_R",
    "ID_UPDATES",
    "ID_WINDOW",
    "ID_HEAD",
    "ID_UPDATED",
    "ID_PRIMED",
    "ID_STATE_SIZE",
]

SAGE_HUSA = 0
RLS = 1

# indices of the identifier's scalar state vector
ID_R = 0  # adaptive measurement noise variance [N^2]
ID_UPDATES = 1  # number of updates so far (Sage-Husa's j)
ID_WINDOW = 2  # ticks in contact since the window restarted
ID_HEAD = 3  # ring-buffer head
ID_UPDATED = 4  # 1 if this tick updated the estimate
ID_PRIMED = 5  # 1 once the filters were initialised on the first sample
ID_BPOW = 6  # b^j of the Sage-Husa weights (0 or 1 before the first update)
ID_DHEAD = 7  # head of the replica sensor-delay ring
ID_DFILL = 8  # samples in it so far
ID_STATE_SIZE = 9


@kernel
def lag_replica_step(x, st, j, a, c1):
    """Channel ``j`` of the replica of the sensor's first-order-hold lag.

    ``y[k] = a y[k-1] + (1 - a) x[k-1] + c1 (x[k] - x[k-1])`` (see
    :mod:`spacehil.sensor`); ``st[j] = (y, x_prev)``. Returns ``y[k]``.
    """
    y = a * st[j, 0] + (1.0 - a) * st[j, 1] + c1 * (x - st[j, 1])
    st[j, 0] = y
    st[j, 1] = x
    return y


@kernel
def sage_husa_update(X, P, s, h0, h1, z, Q, b, R_min):
    """One Sage-Husa adaptive Kalman update of ``X = [k_d, c_d]`` (Eq. 22).

    ``A = G = I``: predict ``P^- = P + Q``; innovation ``e = z - H X``;
    adapt ``R`` (module docstring); gain ``K = P^- H^T / (H P^- H^T + R)``;
    ``X += K e``; Joseph-form ``P``. Returns the innovation.
    """
    P00 = P[0, 0] + Q[0]
    P01 = P[0, 1]
    P10 = P[1, 0]
    P11 = P[1, 1] + Q[1]
    e = z - (h0 * X[0] + h1 * X[1])
    Ph0 = P00 * h0 + P01 * h1
    Ph1 = P10 * h0 + P11 * h1
    hPh = h0 * Ph0 + h1 * Ph1
    j = s[ID_UPDATES]
    # b^(j+1) as a running product (no pow per update); 0 means "not started"
    bpow = (s[ID_BPOW] if s[ID_BPOW] > 0.0 else 1.0) * b
    s[ID_BPOW] = bpow
    d = (1.0 - b) / (1.0 - bpow)
    R = (1.0 - d) * s[ID_R] + d * (e * e - hPh)
    if not R > R_min:  # also catches NaN
        R = R_min
    s[ID_R] = R
    S = hPh + R
    K0 = Ph0 / S
    K1 = Ph1 / S
    X[0] += K0 * e
    X[1] += K1 * e
    # Joseph form: (I - K H) P (I - K H)^T + K R K^T
    a00 = 1.0 - K0 * h0
    a01 = -K0 * h1
    a10 = -K1 * h0
    a11 = 1.0 - K1 * h1
    m00 = a00 * P00 + a01 * P10
    m01 = a00 * P01 + a01 * P11
    m10 = a10 * P00 + a11 * P10
    m11 = a10 * P01 + a11 * P11
    n00 = m00 * a00 + m01 * a01 + K0 * R * K0
    n01 = m00 * a10 + m01 * a11 + K0 * R * K1
    n11 = m10 * a10 + m11 * a11 + K1 * R * K1
    P[0, 0] = n00
    P[0, 1] = n01
    P[1, 0] = n01
    P[1, 1] = n11
    s[ID_UPDATES] = j + 1.0
    return e


@kernel
def rls_update(X, P, h0, h1, z, lam, trace_max):
    """Recursive least squares with forgetting ``lam`` on ``z = h . X``.

    ``K = P h / (lam + h P h)``, ``X += K e``, ``P = (P - K h^T P) / lam``,
    with ``trace(P)`` capped at ``trace_max`` against wind-up. Returns ``e``.
    """
    e = z - (h0 * X[0] + h1 * X[1])
    Ph0 = P[0, 0] * h0 + P[0, 1] * h1
    Ph1 = P[1, 0] * h0 + P[1, 1] * h1
    den = lam + h0 * Ph0 + h1 * Ph1
    K0 = Ph0 / den
    K1 = Ph1 / den
    X[0] += K0 * e
    X[1] += K1 * e
    p00 = (P[0, 0] - K0 * Ph0) / lam
    p01 = (P[0, 1] - K0 * Ph1) / lam
    p11 = (P[1, 1] - K1 * Ph1) / lam
    tr = p00 + p11
    if tr > trace_max:
        f = trace_max / tr
        p00 *= f
        p01 *= f
        p11 *= f
    P[0, 0] = p00
    P[0, 1] = p01
    P[1, 0] = p01
    P[1, 1] = p11
    return e


@kernel
def _reset_estimate(X, P, X0, P0):
    X[0] = X0[0]
    X[1] = X0[1]
    P[0, 0] = P0[0]
    P[0, 1] = 0.0
    P[1, 0] = 0.0
    P[1, 1] = P0[1]


@kernel
def identify_step(
    F_mea, p, v, in_contact, contact_started, X, P, s, zi, buf, lag, ip, X0, P0, Q, n_buf=-1,
    dbuf=None, n_dbuf=1,
):  # fmt: skip
    """One tick of the identifier (Eq. 16-22, with the robustness of the module docstring).

    Parameters
    ----------
    F_mea, p, v : 3-tuples
        Measured force [N] (not lead-compensated), contact-point position [m]
        and velocity [m/s] from the robot's measured state, sensor frame.
    in_contact, contact_started : bool
        Contact gate now, and whether this tick opened a contact.
    X, P : (2,), (2, 2) arrays
        Estimate ``[k_d, c_d]`` and its covariance (state).
    s : (ID_STATE_SIZE,) array
        Scalar state (``ID_*`` indices).
    zi : (6, 2) array
        Replica-lag states of the six kinematic channels ``p, v``.
    buf : (n + 1, 9) array
        Ring of ``F_mea`` and the lagged ``p, v`` (increments over ``n`` ticks).
    lag : (2,) array
        Replica-lag coefficients ``(a, c1)``.
    ip : (9,) array
        ``[method, n, b_or_lambda, R_min, reset_at_contact, min_dp, min_dv,
        trace_max, settle_ticks]``.
    X0, P0, Q : (2,) arrays
        Initial estimate, initial variances, process noise variances.
    n_buf : int, optional
        Ring length ``n + 1``; default the buffer's first dimension.
    dbuf, n_dbuf : (>= n_dbuf, 6) array and int, optional
        Delay line of the lagged kinematics, length ``d_s + 1`` for a sensor
        transport delay of ``d_s`` ticks: the force arrives ``d_s`` ticks late,
        so the kinematics are made to arrive as late (default: no delay).

    Returns
    -------
    bool
        Whether the estimate was updated this tick.
    """
    if n_buf < 0:
        n_buf = buf.shape[0]
    n = n_buf - 1
    s[ID_UPDATED] = 0.0
    for j in range(3):
        if not (math.isfinite(F_mea[j]) and math.isfinite(p[j]) and math.isfinite(v[j])):
            # a non-finite sample never enters the filter's state; the window
            # restarts so that no increment spans the gap
            s[ID_WINDOW] = 0.0
            return False
    x6 = (p[0], p[1], p[2], v[0], v[1], v[2])
    if s[ID_PRIMED] == 0.0:  # start the replica lag in steady state
        for j in range(6):
            zi[j, 0] = x6[j]
            zi[j, 1] = x6[j]
        s[ID_PRIMED] = 1.0
    head = int(s[ID_HEAD])
    head = head + 1
    if head >= n_buf:
        head = 0
    buf[head, 0] = F_mea[0]
    buf[head, 1] = F_mea[1]
    buf[head, 2] = F_mea[2]
    if dbuf is None or n_dbuf <= 1:
        for j in range(6):
            buf[head, 3 + j] = lag_replica_step(x6[j], zi, j, lag[0], lag[1])
    else:  # replica of the sensor's transport delay: a ring of n_dbuf samples
        dh = int(s[ID_DHEAD]) + 1
        if dh >= n_dbuf:
            dh = 0
        old = dh + 1
        if old >= n_dbuf:
            old = 0
        for j in range(6):
            dbuf[dh, j] = lag_replica_step(x6[j], zi, j, lag[0], lag[1])
        if s[ID_DFILL] < n_dbuf - 1:  # the first d_s ticks of a run: no history yet
            s[ID_DFILL] += 1.0
            old = dh
        for j in range(6):
            buf[head, 3 + j] = dbuf[old, j]
        s[ID_DHEAD] = dh
    s[ID_HEAD] = head
    if contact_started:
        s[ID_WINDOW] = 0.0
        if ip[4] > 0.5:
            _reset_estimate(X, P, X0, P0)
    if not in_contact:
        s[ID_WINDOW] = 0.0
        return False
    s[ID_WINDOW] += 1.0
    # the replica lag must forget the samples from before the contact (where
    # the contact law does not hold: F = 0 while k p < 0) before the window opens
    if s[ID_WINDOW] <= n + ip[8]:
        return False
    old = head + 1  # written n ticks ago
    if old >= n_buf:
        old = 0
    fx, fy, fz = buf[head, 0], buf[head, 1], buf[head, 2]
    fn = math.sqrt(fx * fx + fy * fy + fz * fz)
    if not fn > 0.0:
        return False
    ux, uy, uz = fx / fn, fy / fn, fz / fn
    dF = ux * (fx - buf[old, 0]) + uy * (fy - buf[old, 1]) + uz * (fz - buf[old, 2])
    dp = ux * (buf[head, 3] - buf[old, 3]) + uy * (buf[head, 4] - buf[old, 4])
    dp += uz * (buf[head, 5] - buf[old, 5])
    dv = ux * (buf[head, 6] - buf[old, 6]) + uy * (buf[head, 7] - buf[old, 7])
    dv += uz * (buf[head, 8] - buf[old, 8])
    if abs(dp) < ip[5] and abs(dv) < ip[6]:
        return False
    if not (math.isfinite(dF) and math.isfinite(dp) and math.isfinite(dv)):
        return False
    if ip[0] == RLS:
        rls_update(X, P, dp, dv, dF, ip[2], ip[7])
        s[ID_UPDATES] += 1.0
    else:
        sage_husa_update(X, P, s, dp, dv, dF, Q, ip[2], ip[3])
    s[ID_UPDATED] = 1.0
    return True
