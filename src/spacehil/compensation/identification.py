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
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from .._jit import kernel
from ..discretize import foh_lag_coefficients
from ..fields import f8, i8, record_class
from ..schema import Finite, NonNegFloat, PosFloat, SectionModel
from ..sizes import MAX_DELAY_TICKS, MAX_INCREMENT_TICKS

__all__ = [
    "SAGE_HUSA",
    "RLS",
    "IdentificationConfig",
    "PARAMS",
    "STATE",
    "IdentificationBlock",
    "params",
    "initial_state",
    "lag_replica_step",
    "sage_husa_update",
    "rls_update",
    "identify_step",
    "projected_damping",
]

SAGE_HUSA = 0
RLS = 1


class IdentificationConfig(SectionModel):
    """Online contact identification, Eq. 16-22 (section ``[compensation.identification]``).

    See :mod:`spacehil.compensation.identification`.
    """

    method: Literal["sage_husa", "rls"] = "sage_husa"
    increment_ticks: Annotated[int, Field(ge=1, le=MAX_INCREMENT_TICKS)] = 20
    forgetting_factor: Annotated[float, Field(ge=0.95, le=0.995)] = Field(
        0.98, description="Sage-Husa forgetting factor b of the adaptive noise (0.95-0.995)"
    )
    rls_forgetting_factor: Annotated[float, Field(gt=0.9, le=1.0)] = Field(
        0.999, description="lambda of the recursive least squares (method = 'rls')"
    )
    sensor_time_constant_s: NonNegFloat | None = Field(
        None,
        description="the sensor lag the identifier replicates on the kinematics "
        "(default: sensor.time_constant_s, the datasheet value; independent of the lead's, "
        "so that switching the lead off does not bias the identification)",
    )
    sensor_delay_s: NonNegFloat | None = Field(
        None,
        description="the sensor transport delay the identifier replicates on the kinematics "
        "(default: sensor.transport_delay_s)",
    )
    initial_stiffness_N_per_m: NonNegFloat = 50_000.0
    initial_damping_Ns_per_m: Finite = 0.0
    initial_stiffness_std_N_per_m: PosFloat = 50_000.0
    initial_damping_std_Ns_per_m: PosFloat = 500.0
    process_noise_stiffness_N_per_m: NonNegFloat = 5.0
    process_noise_damping_Ns_per_m: NonNegFloat = 0.1
    initial_measurement_noise_N: PosFloat | None = Field(
        None, description="initial sqrt(R) of Eq. 22 [N]; default: the floor"
    )
    min_measurement_noise_N: PosFloat | None = Field(
        None,
        description="floor of sqrt(R) [N]; default sqrt(2) * sensor.noise_force_N "
        "(an increment holds two independent noise samples), at least 0.5 N (R must also "
        "cover the misfit of the linear Eq. 21 to a Step-law contact, or it collapses on "
        "locally good fits and the estimate chases local behaviour)",
    )
    contact_start: Literal["carry", "reset"] = "carry"
    max_damping_Ns_per_m: PosFloat = 10_000.0
    min_dp_m: NonNegFloat = 1e-6
    min_dv_mps: NonNegFloat = 1e-5
    rls_trace_max: PosFloat = 1e12


#: parameters of the identifier (controller model fields)
PARAMS = (
    i8("id_method", (), "code", "SAGE_HUSA (0) or RLS (1)"),
    i8("id_n", (), "tick", "increment window n: Delta x = x[k] - x[k-n]"),
    f8("id_b", (), "-", "Sage-Husa forgetting factor b, or the RLS lambda"),
    f8("id_R_min", (), "N^2", "floor of the adaptive measurement noise variance R"),
    i8("id_reset", (), "flag", "1: re-initialise X, P at every contact start"),
    f8("id_min_dp", (), "m", "least |Delta p| of an update (excitation)"),
    f8("id_min_dv", (), "m/s", "least |Delta v| of an update (excitation)"),
    f8("id_trace_max", (), "-", "RLS covariance trace bound (anti wind-up)"),
    i8("id_settle", (), "tick", "ticks the replica lag needs to forget pre-contact samples"),
    f8("id_lag", 2, "-", "replica sensor lag coefficients (a, c1), first-order hold"),
    i8("id_len", (), "tick", "ring length of the increment window, n + 1"),
    i8("id_delay_len", (), "tick", "ring length of the replica sensor delay, d_s + 1"),
    f8("id_X0", 2, "N/m | N s/m", "initial estimate [k_d, c_d]"),
    f8("id_P0", 2, "(N/m)^2 | (N s/m)^2", "initial variances of [k_d, c_d]"),
    f8("id_Q", 2, "(N/m)^2 | (N s/m)^2", "process noise variances (A = G = I)"),
    f8("id_c_max", (), "N s/m", "largest damping handed to the controller"),
)

#: state of the identifier (controller data fields)
STATE = (
    f8("id_X", 2, "N/m | N s/m", "identified [k_d, c_d] (unprojected)"),
    f8("id_P", (2, 2), "(N/m)^2 | (N s/m)^2", "its covariance"),
    f8("id_R", (), "N^2", "adaptive measurement noise variance R of Eq. 22"),
    i8("id_updates", (), "count", "updates so far (Sage-Husa's j)"),
    i8("id_window", (), "tick", "ticks in contact since the window restarted"),
    i8("id_head", (), "tick", "head of the increment ring id_buf"),
    i8("id_updated", (), "flag", "1 if this tick updated the estimate"),
    i8("id_primed", (), "flag", "1 once the replica lag was started on the first sample"),
    f8("id_bpow", (), "-", "b^j of the Sage-Husa weights (0 before the first update)"),
    i8("id_dhead", (), "tick", "head of the replica sensor-delay ring id_dbuf"),
    i8("id_dfill", (), "tick", "samples in id_dbuf so far"),
    f8("id_zi", (6, 2), "m | m/s", "replica-lag states (y, x_prev) of the lagged p, v"),
    f8("id_dbuf", (MAX_DELAY_TICKS + 1, 6), "m | m/s", "replica sensor delay of the lagged p, v"),
    f8("id_buf", (MAX_INCREMENT_TICKS + 1, 9), "N | m | m/s",
       "ring of F_mea and the lagged, delayed p, v (increments over n ticks)"),
    f8("c_used", (), "N s/m", "damping handed to the controller: clip(c_d, 0, id_c_max)"),
)  # fmt: skip

#: the block alone as one record (parameters and state), for tests and tools
IdentificationBlock = record_class(
    "IdentificationBlock", PARAMS + STATE, "The identifier's parameters and state in one record."
)


def _r_min(sc, cfg: IdentificationConfig) -> float:
    """Floor of the identifier's measurement noise std [N] (see the config)."""
    if cfg.min_measurement_noise_N is not None:
        return cfg.min_measurement_noise_N
    return max(math.sqrt(2.0) * sc.sensor.noise_force_N, 0.5)


def params(sc, cfg: IdentificationConfig) -> dict:
    """The identifier's parameter fields from its config section.

    The defaults of the replica lag and delay come from the sensor's
    datasheet values (``sensor.time_constant_s``, ``sensor.transport_delay_s``),
    as the boundary rule (:mod:`spacehil.boundary`) allows; nothing comes from the contact.

    Parameters
    ----------
    sc : spacehil.config.Scenario
    cfg : IdentificationConfig

    Returns
    -------
    dict
        Field name -> value.
    """
    from ..errors import ConfigError

    dt = sc.sample_time_s
    tau_id = cfg.sensor_time_constant_s
    if tau_id is None:
        tau_id = sc.sensor.time_constant_s
    delay_id = cfg.sensor_delay_s
    if delay_id is None:
        delay_id = sc.sensor.transport_delay_s
    delay_id_ticks = int(round(delay_id / dt))
    if delay_id_ticks > MAX_DELAY_TICKS:
        raise ConfigError(
            f"compensation.identification.sensor_delay_s must be at most {MAX_DELAY_TICKS} "
            f"ticks, got {delay_id:g} s"
        )
    # five time constants of the replica lag, plus its delay
    settle_ticks = math.ceil(5.0 * tau_id / dt) + delay_id_ticks
    b = cfg.forgetting_factor if cfg.method == "sage_husa" else cfg.rls_forgetting_factor
    return dict(
        id_method={"sage_husa": SAGE_HUSA, "rls": RLS}[cfg.method],
        id_n=cfg.increment_ticks,
        id_b=b,
        id_R_min=_r_min(sc, cfg) ** 2,
        id_reset=1 if cfg.contact_start == "reset" else 0,
        id_min_dp=cfg.min_dp_m,
        id_min_dv=cfg.min_dv_mps,
        id_trace_max=cfg.rls_trace_max,
        id_settle=settle_ticks,
        id_lag=np.array(foh_lag_coefficients(tau_id, dt)),
        id_len=cfg.increment_ticks + 1,
        id_delay_len=delay_id_ticks + 1,
        id_X0=np.array([cfg.initial_stiffness_N_per_m, cfg.initial_damping_Ns_per_m]),
        id_P0=np.array([cfg.initial_stiffness_std_N_per_m**2, cfg.initial_damping_std_Ns_per_m**2]),
        id_Q=np.array(
            [cfg.process_noise_stiffness_N_per_m**2, cfg.process_noise_damping_Ns_per_m**2]
        ),
        id_c_max=float(cfg.max_damping_Ns_per_m),
    )


def initial_state(sc, cfg: IdentificationConfig, p: dict) -> dict:
    """The identifier's initial state fields.

    Parameters
    ----------
    sc : spacehil.config.Scenario
    cfg : IdentificationConfig
    p : dict
        Its parameter fields (:func:`params`).

    Returns
    -------
    dict
        Field name -> value (fields not named start at zero).
    """
    r0 = cfg.initial_measurement_noise_N
    return dict(
        id_X=p["id_X0"].copy(),
        id_P=np.diag(p["id_P0"]),
        id_R=(r0 if r0 is not None else _r_min(sc, cfg)) ** 2,
        id_bpow=1.0,
    )


@kernel
def lag_replica_step(x, st, j, a, c1):
    """Channel ``j`` of the replica of the sensor's first-order-hold lag.

    ``y[k] = a y[k-1] + (1 - a) x[k-1] + c1 (x[k] - x[k-1])`` (see
    :mod:`spacehil.facility.sensor`); ``st[j] = (y, x_prev)``.

    Parameters
    ----------
    x : float
        This tick's input.
    st : (6, 2) array
        Lag states (updated).
    j : int
        Channel.
    a, c1 : float
        Lag coefficients.

    Returns
    -------
    float
        ``y[k]``.
    """
    y = a * st[j, 0] + (1.0 - a) * st[j, 1] + c1 * (x - st[j, 1])
    st[j, 0] = y
    st[j, 1] = x
    return y


@kernel
def sage_husa_update(d, h0, h1, z, Q, b, R_min):
    """One Sage-Husa adaptive Kalman update of ``X = [k_d, c_d]`` (Eq. 22).

    ``A = G = I``: predict ``P^- = P + Q``; innovation ``e = z - H X``;
    adapt ``R`` (module docstring); gain ``K = P^- H^T / (H P^- H^T + R)``;
    ``X += K e``; Joseph-form ``P``.

    Parameters
    ----------
    d : record
        Holds the state fields ``id_X``, ``id_P``, ``id_R``, ``id_updates``,
        ``id_bpow`` (:data:`STATE`); updated.
    h0, h1 : float
        ``H = [Delta p, Delta v]`` [m, m/s].
    z : float
        ``Delta F`` [N].
    Q : (2,) array
        Process noise variances.
    b : float
        Forgetting factor.
    R_min : float
        Floor of ``R`` [N^2].

    Returns
    -------
    float
        The innovation ``e`` [N].
    """
    X = d.id_X
    P = d.id_P
    P00 = P[0, 0] + Q[0]
    P01 = P[0, 1]
    P10 = P[1, 0]
    P11 = P[1, 1] + Q[1]
    e = z - (h0 * X[0] + h1 * X[1])
    Ph0 = P00 * h0 + P01 * h1
    Ph1 = P10 * h0 + P11 * h1
    hPh = h0 * Ph0 + h1 * Ph1
    # b^(j+1) as a running product (no pow per update); 0 means "not started"
    bpow = (d.id_bpow if d.id_bpow > 0.0 else 1.0) * b
    d.id_bpow = bpow
    dj = (1.0 - b) / (1.0 - bpow)
    R = (1.0 - dj) * d.id_R + dj * (e * e - hPh)
    if not R > R_min:  # also catches NaN
        R = R_min
    d.id_R = R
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
    d.id_updates += 1
    return e


@kernel
def rls_update(X, P, h0, h1, z, lam, trace_max):
    """Recursive least squares with forgetting ``lam`` on ``z = h . X``.

    ``K = P h / (lam + h P h)``, ``X += K e``, ``P = (P - K h^T P) / lam``,
    with ``trace(P)`` capped at ``trace_max`` against wind-up.

    Parameters
    ----------
    X, P : (2,), (2, 2) arrays
        Estimate and covariance (updated).
    h0, h1, z : float
        Regressor and measurement.
    lam : float
        Forgetting factor.
    trace_max : float
        Bound of ``trace(P)``.

    Returns
    -------
    float
        The innovation ``e``.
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
def identify_step(F_mea, p, v, in_contact, contact_started, m, d):
    """One tick of the identifier (Eq. 16-22, with the robustness of the module docstring).

    Parameters
    ----------
    F_mea, p, v : 3-tuples
        Measured force [N] (not lead-compensated), contact-point position [m]
        and velocity [m/s] from the robot's measured state, sensor frame.
    in_contact, contact_started : bool
        Contact gate now, and whether this tick opened a contact.
    m : record
        Holds the parameter fields :data:`PARAMS`.
    d : record
        Holds the state fields :data:`STATE` (updated).

    Returns
    -------
    bool
        Whether the estimate was updated this tick.
    """
    n_buf = m.id_len
    n = n_buf - 1
    buf = d.id_buf
    zi = d.id_zi
    lag = m.id_lag
    d.id_updated = 0
    for j in range(3):
        if not (math.isfinite(F_mea[j]) and math.isfinite(p[j]) and math.isfinite(v[j])):
            # a non-finite sample never enters the filter's state; the window
            # restarts so that no increment spans the gap
            d.id_window = 0
            return False
    x6 = (p[0], p[1], p[2], v[0], v[1], v[2])
    if d.id_primed == 0:  # start the replica lag in steady state
        for j in range(6):
            zi[j, 0] = x6[j]
            zi[j, 1] = x6[j]
        d.id_primed = 1
    head = d.id_head + 1
    if head >= n_buf:
        head = 0
    buf[head, 0] = F_mea[0]
    buf[head, 1] = F_mea[1]
    buf[head, 2] = F_mea[2]
    n_dbuf = m.id_delay_len
    if n_dbuf <= 1:
        for j in range(6):
            buf[head, 3 + j] = lag_replica_step(x6[j], zi, j, lag[0], lag[1])
    else:  # replica of the sensor's transport delay: a ring of n_dbuf samples
        dbuf = d.id_dbuf
        dh = d.id_dhead + 1
        if dh >= n_dbuf:
            dh = 0
        old = dh + 1
        if old >= n_dbuf:
            old = 0
        for j in range(6):
            dbuf[dh, j] = lag_replica_step(x6[j], zi, j, lag[0], lag[1])
        if d.id_dfill < n_dbuf - 1:  # the first d_s ticks of a run: no history yet
            d.id_dfill += 1
            old = dh
        for j in range(6):
            buf[head, 3 + j] = dbuf[old, j]
        d.id_dhead = dh
    d.id_head = head
    if contact_started:
        d.id_window = 0
        if m.id_reset != 0:
            _reset_estimate(d.id_X, d.id_P, m.id_X0, m.id_P0)
    if not in_contact:
        d.id_window = 0
        return False
    d.id_window += 1
    # the replica lag must forget the samples from before the contact (where
    # the contact law does not hold: F = 0 while k p < 0) before the window opens
    if d.id_window <= n + m.id_settle:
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
    if abs(dp) < m.id_min_dp and abs(dv) < m.id_min_dv:
        return False
    if not (math.isfinite(dF) and math.isfinite(dp) and math.isfinite(dv)):
        return False
    if m.id_method == RLS:
        rls_update(d.id_X, d.id_P, dp, dv, dF, m.id_b, m.id_trace_max)
        d.id_updates += 1
    else:
        sage_husa_update(d, dp, dv, dF, m.id_Q, m.id_b, m.id_R_min)
    d.id_updated = 1
    return True


@kernel
def projected_damping(m, d):
    """The damping the passivity controller may use: ``clip(c_d, 0, c_max)``.

    A negative (or NaN) estimate never reaches the controller, so it can
    never inject energy; the filter keeps its unprojected estimate. Writes
    ``d.c_used``.

    Parameters
    ----------
    m, d : records
        With ``id_c_max`` and ``id_X``, ``c_used``.

    Returns
    -------
    float
        The projected damping [N s/m].
    """
    c = d.id_X[1]
    if c > m.id_c_max:
        c = m.id_c_max
    if not c > 0.0:  # negative (or NaN) damping never reaches the controller
        c = 0.0
    d.c_used = c
    return c
