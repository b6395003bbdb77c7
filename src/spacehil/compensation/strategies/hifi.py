"""Strategy ``hifi``: render space, not the rig - predict the robot, correct the force by the model.

Two errors make the rendered contact differ from space: the robot is late
(transport delay and servo lag), so the real contact happens at a position
the virtual satellites have already left; and the sensor is late (its lag
and delay), so the force the dynamics gets belongs to an even older position.
``hifi`` attacks both, so that what is left is their product:

1. **Position side: the robot is commanded ahead**. The robot's
   axes follow ``u(t - tau_d)`` through a first-order lag ``tau_s``; for them
   to be where the model is, ``q(t) = x(t)``, the command must be
   ``u(t) = x(t + tau_d) + tau_s x'(t + tau_d)``, to second order
   ``x + (tau_d + tau_s) v + (tau_d^2 / 2 + tau_s tau_d) a``: a lead of
   ``tau_d + tau_s`` on the model's relative pose (``cmd_lead_s``) and a shift
   by the model's own relative acceleration ``a`` (``cmd_dp``).
   ``tau_d``, ``tau_s``: this strategy's estimates (config), never the rig's.
   In contact (the gate on) the second-order term misses the contact's jerk
   (by ``L^3 j / 6`` over the lag ``L``), so there, along the face, the
   command is the model's own contact predicted ``tau_d + tau_m`` ahead:
   from the penetration the force rendered now says (no surface estimate),
   with the identified ``k_hat``, ``c_hat`` and the two satellites' mobility
   at the tool tip (``contact_prediction``).
2. **Force side: the measured force, corrected by the contact model to the
   virtual state** (a Smith predictor on the force). The sensor measured the
   contact at the robot's position as the sensor's lag and delay saw it,
   ``x_r``: the replica-lagged, delayed measured kinematics that the
   identifier (Eq. 16-22) keeps. Along the contact normal ``n`` (the measured
   force's direction) the force the dynamics gets is

       F = F_mea + [k_hat (x_des - x_r) . n + c_hat (v_des - v_r) . n] n,

   with ``k_hat``, ``c_hat`` identified online. The surface position cancels
   out of the difference, so no contact geometry is needed. With an exact
   model this is the contact force at the virtual state; with a model error
   ``dk`` it is off by ``dk (x_des - x_r)``, and step 1 keeps ``x_des - x_r``
   small: the errors multiply.
3. **Once a face's surface is known** (identified where the spring's force
   vanishes) the correction is rendered in a window that opens just before
   the surface, whatever the gate says; **before** (a face's first contact),
   the rise the gate did not let through is given back as its impulse when
   the gate opens, including the part below the noise floor (the triangle of
   a straight rise). The stiffness is the identifier's latest update, but in
   the run's first contact, which the identifier (started from the prior, a
   datasheet value that can be far off) takes whole to converge, it is that
   contact's own least-squares slope of force over position, from its rise
   on. Until the identifier has a damping at all (its default prior is 0, its
   first update comes some 40 ticks into the run's first contact, while the
   robot, a delay behind, still moves at the speed of free flight), the
   correction's damping term ``c (v_des - v_r) . n`` is owed: its sum is
   given back as an impulse on the first tick with a damping
   (:func:`_damping_owed`).

The moment gets ``r x dF`` (Eq. 14) with ``r`` the model's contact point.
Out of contact the wrench is zero (gated, as every strategy but ``none``).
It sees only the measured joints and wrench, its own state and its config
(:mod:`spacehil.boundary`). Real-time safe, called every tick.
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from ..._jit import kernel
from ...fields import f8, i8
from ...logcols import C_HIFI_DF, C_HIFI_LAG, STRATEGY_COLUMNS
from ...schema import NonNegFloat, SectionModel
from ..chain import compensated_wrench, identification_block, measured_as_is
from ..strategy import Strategy

__all__ = ["HifiConfig", "STRATEGY", "CODE", "step"]

CODE = 12

#: The longest horizon the in-contact prediction integrates [s] (200 steps at 1 kHz).
_PREDICT_MAX_S = 0.2


class HifiConfig(SectionModel):
    """Section ``[compensation.hifi]``: the strategy's estimates of the rig."""

    robot_delay_s: NonNegFloat = Field(
        0.004, description="estimate of the robot's transport delay tau_d (datasheet: 4 ms)"
    )
    servo_time_constant_s: NonNegFloat = Field(
        0.008, description="estimate of the robot's servo lag tau_s (datasheet: 8 ms)"
    )
    acceleration_lead: bool = Field(
        True, description="add the second-order term (tau_d^2/2 + tau_s tau_d) a to the command"
    )
    sensor_lag_s: NonNegFloat | None = Field(
        None,
        description="estimate of the sensor's lag plus delay, also led (default: the datasheet "
        "values sensor.time_constant_s + sensor.transport_delay_s)",
    )
    sensor_noise_N: NonNegFloat | None = Field(
        None,
        description="estimate of the sensor's force noise sigma, whose four times is the force "
        "that counts as a contact's rise (default: the datasheet value sensor.noise_force_N)",
    )
    lag_adaptation_time_s: NonNegFloat = Field(
        0.1,
        description="time constant of the online estimate of the robot's total lag from "
        "free flight (0: keep the configured estimates)",
    )
    window_margin_m: NonNegFloat = Field(
        0.0002, description="the force is rendered from this far before a known surface on"
    )
    contact_prediction: bool = Field(
        True,
        description="in contact, command along the face the model's contact predicted ahead "
        "from the force rendered now (else the second-order lead throughout)",
    )


PARAMS = (
    f8("hifi_tau_d", (), "s", "robot transport delay estimate"),
    f8("hifi_tau_s", (), "s", "robot servo lag estimate"),
    f8("hifi_tau_m", (), "s", "sensor lag + delay estimate"),
    f8("hifi_acc_gain", (), "s^2", "tau_d^2 / 2 + tau_s tau_d (0: no acceleration lead)"),
    f8("hifi_margin", (), "m", "the contact window opens this far before a known surface"),
    f8("hifi_s_gain", (), "-", "running-mean gain of the surface estimate per tick"),
    f8("hifi_s_force", (), "N", "least normal force of a surface sample"),
    f8("hifi_noise_floor", (), "N", "a force above it counts as the contact's rise"),
    f8("hifi_adapt", (), "-", "per-tick gain of the online lag estimate (T / time constant)"),
    i8("hifi_predict", (), "flag", "1: in contact, command the model's contact predicted ahead"),
    f8("hifi_W", (3, 3), "1/kg", "the model's mobility at the tool tip at t = 0, sensor frame"),
)
STATE = (
    f8("hifi_v_prev", 3, "m/s", "the model's port velocity of the last tick"),
    f8("hifi_dF", (), "N", "the force correction of this tick, along the normal"),
    f8("hifi_n", (2, 3), "-", "normals of up to two contact faces seen so far (force direction)"),
    f8("hifi_s", 2, "m", "their surface offsets: penetration = x . n - s"),
    i8("hifi_known", 2, "flag", "1 once a face's surface was estimated"),
    i8("hifi_face", (), "code", "the face of the current contact window (-1: none)"),
    f8("hifi_L", (), "s", "robot's total lag estimate tau_d + tau_s (identified in free flight)"),
    f8("hifi_k", (), "N/m", "stiffness in use: identified or the first contact's (nan: prior)"),
    i8("hifi_first", (), "flag", "1 until a contact has ended with the identifier updated"),
    f8("hifi_ls", 22, "-", "first contact: sums n, p, F, p p^T, F p^T of its samples (p from p0)"),
    f8("hifi_ls_p0", 3, "m", "first contact: the position its sums are taken from"),
    f8("hifi_cdv", (), "m", "this contact's (v_des - v_r) . n T while no damping is identified"),
)


def _tip_mobility(sc) -> np.ndarray:
    """The two satellites' mobility at the tool tip, at t = 0, in the sensor frame.

    ``W = (1/m_t + 1/m_s) 1 + [r_t]^T I_t^-1 [r_t] + [r_s]^T I_s^-1 [r_s]``
    (``[r]`` the cross-product matrix of the tip's offset from each centre of
    mass): a force ``F`` at the tip changes the tip's relative acceleration by
    ``W F``, so ``n^T W n`` is one over the effective mass along ``n``. The
    controller's own satellites (its dynamics model), not the rig.
    """
    from ...controller.records import initial_bodies
    from ...dynamics import SERVICER, TARGET
    from ...math3d import quat_to_mat, rpy_to_mat, skew

    bodies = initial_bodies(sc)
    q2m = getattr(quat_to_mat, "py_func", quat_to_mat)
    R_tc_S = rpy_to_mat(*np.radians(sc.target.sensor_rpy_deg))  # the target is at rest at t = 0
    p_tip = np.asarray(sc.target.sensor_position_m, dtype=np.float64) + R_tc_S @ np.asarray(
        sc.initial.tool_position_m, dtype=np.float64
    )
    W = (1.0 / sc.target.mass_kg + 1.0 / sc.servicer.mass_kg) * np.eye(3)
    for body, cfg in ((TARGET, sc.target), (SERVICER, sc.servicer)):
        R = np.array(q2m(tuple(bodies[body, 6:10]))).reshape(3, 3)
        I_inv = R @ np.linalg.inv(cfg.inertia) @ R.T
        r = p_tip - bodies[body, 0:3]
        X = skew(r)
        W += X.T @ I_inv @ X
    return R_tc_S.T @ W @ R_tc_S


def _build(sc, cfg: HifiConfig) -> dict:
    td, ts = cfg.robot_delay_s, cfg.servo_time_constant_s
    tm = cfg.sensor_lag_s
    if tm is None:  # the datasheet's values (SPEC 8: tested wrong, tests/test_hifi.py)
        tm = sc.sensor.time_constant_s + sc.sensor.transport_delay_s
    sigma = cfg.sensor_noise_N if cfg.sensor_noise_N is not None else sc.sensor.noise_force_N
    return dict(
        hifi_tau_d=td,
        hifi_tau_s=ts,
        hifi_tau_m=tm,
        hifi_acc_gain=(0.5 * td * td + ts * td) if cfg.acceleration_lead else 0.0,
        hifi_margin=cfg.window_margin_m,
        hifi_s_gain=0.05,
        hifi_s_force=10.0,
        hifi_noise_floor=4.0 * max(sigma, 0.05),
        hifi_predict=1 if cfg.contact_prediction else 0,
        hifi_W=_tip_mobility(sc),
        hifi_adapt=(
            sc.sample_time_s / cfg.lag_adaptation_time_s if cfg.lag_adaptation_time_s > 0 else 0.0
        ),
    )


@kernel
def _model_force(k, c, x, v, n0, n1, n2, s):
    """Unilateral linear contact force along ``n`` at position ``x``, velocity ``v`` [N]."""
    pen = x[0] * n0 + x[1] * n1 + x[2] * n2 - s
    if pen <= 0.0:
        return 0.0, pen
    f = k * pen + c * (v[0] * n0 + v[1] * n1 + v[2] * n2)
    return (f if f > 0.0 else 0.0), pen


@kernel
def _rise_fit(m, d, n0, n1, n2):
    """The force's rise before the gate opened, from the identifier's ring.

    The samples along ``n`` before this tick, back while they stay above
    ``noise_floor`` (at most the ring's length), give

    the impulse of the rise: their sum, plus the part below the floor, where
    the noise hides the force: the triangle of a straight rise from zero,
    ``F_a^2 / (2 dF/dt)``, with ``F_a`` the fitted force at the earliest
    sample's start and ``dF/dt`` the least-squares slope of force over time
    (at most ``F_a / 2`` times the samples' span: a slower rise is a fit the
    noise has spoiled). (The stiffness the rise shows is in the first
    contacts' own sums, :func:`_ls_add`.)

    Returns
    -------
    float
        [N s]
    """
    b = d.id_buf
    n = m.id_len
    h = d.id_head
    dt = m.dt
    imp = 0.0
    cnt = 0
    st = sf = stt = stf = 0.0
    for j in range(1, n):
        r = h - j
        if r < 0:
            r += n
        f = b[r, 0] * n0 + b[r, 1] * n1 + b[r, 2] * n2
        if not f > m.hifi_noise_floor:
            break
        t = -j * dt
        imp += f * dt
        cnt += 1
        st += t
        sf += f
        stt += t * t
        stf += t * f
    if cnt >= 3:
        vt = stt - st * st / cnt
        if vt > 0.0:
            rate = (stf - st * sf / cnt) / vt  # dF/dt
            if rate > 0.0:
                t_a = -cnt * dt - 0.5 * dt  # start of the earliest sample
                f_a = sf / cnt + rate * (t_a - st / cnt)
                if f_a > 0.0:  # a rise slower than the samples': a noisy fit
                    imp += min(f_a * f_a / (2.0 * rate), 0.5 * f_a * cnt * dt)
    return imp


@kernel
def _ls_add(d, r):
    """Add ring sample ``r`` (force ``id_buf[r, 0:3]``, position ``[r, 3:6]``) to the sums."""
    b = d.id_buf
    s = d.hifi_ls
    p0 = d.hifi_ls_p0
    q0, q1, q2 = b[r, 3] - p0[0], b[r, 4] - p0[1], b[r, 5] - p0[2]
    f0, f1, f2 = b[r, 0], b[r, 1], b[r, 2]
    s[0] += 1.0
    s[1] += q0
    s[2] += q1
    s[3] += q2
    s[4] += f0
    s[5] += f1
    s[6] += f2
    s[7] += q0 * q0
    s[8] += q0 * q1
    s[9] += q0 * q2
    s[10] += q1 * q1
    s[11] += q1 * q2
    s[12] += q2 * q2
    s[13] += f0 * q0
    s[14] += f0 * q1
    s[15] += f0 * q2
    s[16] += f1 * q0
    s[17] += f1 * q1
    s[18] += f1 * q2
    s[19] += f2 * q0
    s[20] += f2 * q1
    s[21] += f2 * q2


@kernel
def _ls_stiffness(s, sigma):
    """The first contact's stiffness so far: least-squares slope of force over position.

    Both taken along the samples' mean force direction ``e`` (the force's own
    noisy direction would bias both), from the sums of :func:`_ls_add`:
    ``k = e^T C_Fp e / e^T C_pp e`` with ``C`` the samples' covariances. ``nan``
    until the slope's standard error, ``sigma / sqrt(n e^T C_pp e)``, is under
    a tenth of it.

    Returns
    -------
    float
        [N/m]
    """
    n = s[0]
    if n < 5.0:
        return math.nan
    pm0, pm1, pm2 = s[1] / n, s[2] / n, s[3] / n
    fm0, fm1, fm2 = s[4] / n, s[5] / n, s[6] / n
    fm = (fm0 * fm0 + fm1 * fm1 + fm2 * fm2) ** 0.5
    if not fm > 0.0:
        return math.nan
    e0, e1, e2 = fm0 / fm, fm1 / fm, fm2 / fm
    e = (e0, e1, e2)
    pm = (pm0, pm1, pm2)
    fmv = (fm0, fm1, fm2)
    c00 = s[7] / n - pm0 * pm0
    c01 = s[8] / n - pm0 * pm1
    c02 = s[9] / n - pm0 * pm2
    c11 = s[10] / n - pm1 * pm1
    c12 = s[11] / n - pm1 * pm2
    c22 = s[12] / n - pm2 * pm2
    cpp = (e0 * e0 * c00 + e1 * e1 * c11 + e2 * e2 * c22
           + 2.0 * (e0 * e1 * c01 + e0 * e2 * c02 + e1 * e2 * c12))  # fmt: skip
    if not cpp > 0.0:
        return math.nan
    cfp = 0.0
    for a in range(3):
        for j in range(3):
            cfp += e[a] * e[j] * (s[13 + 3 * a + j] / n - fmv[a] * pm[j])
    k = cfp / cpp
    if not sigma / (n * cpp) ** 0.5 < 0.1 * k:
        return math.nan
    return k


@kernel
def _predict_along(k, c, inv_me, pen, vn, H, dt, ts):
    """The command along a face: ``p(H) + tau_s p'(H)`` of the model's own contact.

    The penetration ``p`` (``pen``: the one the force rendered now says, so no
    surface estimate enters) and its rate integrated ``H`` ahead with the
    unilateral linear contact ``F = max(0, k p + c p')`` on the effective mass
    (``m_e p'' = -F``; free flight once it has left), by semi-implicit Euler in
    steps of ``dt``. With ``tau_s`` the servo lag inverted, the robot
    (``tau_d`` late, ``tau_s`` lagged) then stands where the model will be
    ``H - tau_d`` from now.

    Returns
    -------
    float
        [m], in the face's penetration coordinate.
    """
    p = pen
    v = vn
    t = 0.0
    a = 0.0
    while t < H - 1e-12:
        h = dt if H - t > dt else H - t
        f = k * p + c * v if p > 0.0 else 0.0
        a = -(f if f > 0.0 else 0.0) * inv_me
        v += a * h
        p += v * h
        t += h
    return p + ts * v


@kernel
def _damping_owed(d, c, v_des, v_r, n0, n1, n2, dt):
    """The damping part of the correction, ``c (v_des - v_r) . n``, owed since the contact began.

    Until the identifier has a damping (``c`` is 0: its prior, in the run's
    first contact, for its first 40-odd ticks), the correction has no damping
    term, and the model misses ``c (v_des - v_r) . n`` while the robot, whose
    commands are a delay old, still moves at the speed of free flight. The
    sum of ``(v_des - v_r) . n T`` is kept meanwhile, and on the first tick
    with ``c > 0`` its impulse ``c sum`` is returned, as the rise's is when
    the gate opens.

    Returns
    -------
    float
        The force to add this tick [N].
    """
    if c > 0.0:
        owed = c * d.hifi_cdv / dt
        d.hifi_cdv = 0.0
        return owed
    d.hifi_cdv += ((v_des[0] - v_r[0]) * n0 + (v_des[1] - v_r[1]) * n1
                   + (v_des[2] - v_r[2]) * n2) * dt  # fmt: skip
    return 0.0


@kernel
def _face_of(d, n0, n1, n2):
    """The index of the known face with this normal, else a free slot (-1: none left)."""
    free = -1
    for f in range(2):
        if d.hifi_known[f] != 0:
            if d.hifi_n[f, 0] * n0 + d.hifi_n[f, 1] * n1 + d.hifi_n[f, 2] * n2 > 0.9:
                return f
        elif free < 0:
            free = f
    return free


@kernel
def step(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i):
    """Identification, the model-corrected force and the led command (module docstring)."""
    measured_as_is(d)
    c = identification_block(m, d, p_act, v_act, in_contact, started)
    # the stiffness: the identifier's latest update, else the first rise's (the
    # prior, a datasheet value, can be far off the contact at hand)
    if d.id_updated != 0:
        d.hifi_k = d.id_X[0]
    w = d.w_valid
    h = d.id_head
    b = d.id_buf
    # the run's first contact (each contact until one has ended with the identifier
    # updated): the identifier starts from the prior and takes the whole contact to
    # converge; the contact's own force-over-position slope, from its first
    # samples on (the rise the gate did not let through too), is the better
    # stiffness until the contact ends
    if d.hifi_first != 0:
        if in_contact:
            if started:
                for j in range(22):
                    d.hifi_ls[j] = 0.0
                for j in range(3):
                    d.hifi_ls_p0[j] = b[h, 3 + j]
                n_ring = m.id_len
                for j in range(1, n_ring):  # the rise before the gate: back while above the floor
                    r = h - j
                    if r < 0:
                        r += n_ring
                    if not (b[r, 0] ** 2 + b[r, 1] ** 2 + b[r, 2] ** 2) ** 0.5 > m.hifi_noise_floor:
                        break
                    _ls_add(d, r)
            _ls_add(d, h)
            k_ls = _ls_stiffness(d.hifi_ls, 0.25 * m.hifi_noise_floor)
            k0 = m.id_X0[0]
            if 0.1 * k0 < k_ls < 10.0 * k0:
                d.hifi_k = k_ls
        elif d.hifi_ls[0] > 0.0 and d.id_updates > 0:
            d.hifi_first = 0  # it has ended, identified: the identifier's updates from now on
    k = d.hifi_k if d.hifi_k == d.hifi_k else d.id_X[0]
    if not k > 0.0:
        k = 0.0
    pr = (b[h, 3], b[h, 4], b[h, 5])  # measured kinematics as the sensor saw them
    vr = (b[h, 6], b[h, 7], b[h, 8])
    fn = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]) ** 0.5
    # the face of this contact: the measured force's direction while the gate is on
    # (kept while the force is too small for its direction to tell the faces apart)
    if in_contact and fn > 0.0:
        n0, n1, n2 = w[0] / fn, w[1] / fn, w[2] / fn
        f = d.hifi_face
        if f < 0 or fn > m.hifi_s_force:
            f = _face_of(d, n0, n1, n2)
        if f >= 0:
            d.hifi_face = f
            if d.hifi_known[f] == 0:
                d.hifi_n[f, 0], d.hifi_n[f, 1], d.hifi_n[f, 2] = n0, n1, n2
            # the surface: where the identified spring says the force would vanish
            if fn > m.hifi_s_force and k > 0.0 and d.id_updates > 0:
                fnn = fn - c * (vr[0] * n0 + vr[1] * n1 + vr[2] * n2)
                sample = pr[0] * n0 + pr[1] * n1 + pr[2] * n2 - fnn / k
                g = m.hifi_s_gain
                if d.hifi_known[f] == 0:
                    d.hifi_s[f] = sample
                    d.hifi_known[f] = 1
                else:
                    d.hifi_s[f] += g * (sample - d.hifi_s[f])
                    for j in range(3):
                        d.hifi_n[f, j] += g * (w[j] / fn - d.hifi_n[f, j])
    # the force: F_mea + F_model(x_des) - F_model(x_r), in a window around a known surface
    dF = 0.0
    window = in_contact
    f = d.hifi_face
    if in_contact:
        if f >= 0 and d.hifi_known[f] == 0:
            f = -1  # this face's first contact: the offset-free form below
    else:  # out of the gate: the known surface the model is nearest to, if any
        f = -1
        best = -1e300
        for g in range(2):
            if d.hifi_known[g] != 0:
                pv = (p_des[0] * d.hifi_n[g, 0] + p_des[1] * d.hifi_n[g, 1]
                      + p_des[2] * d.hifi_n[g, 2] - d.hifi_s[g])  # fmt: skip
                if pv > best:
                    best = pv
                    f = g
    pf = -1  # the known face of the window, whose normal the command's prediction takes
    pn0 = pn1 = pn2 = 0.0
    if f >= 0 and d.hifi_known[f] != 0:
        nn = d.hifi_n[f]
        q = (nn[0] * nn[0] + nn[1] * nn[1] + nn[2] * nn[2]) ** 0.5
        n0, n1, n2 = nn[0] / q, nn[1] / q, nn[2] / q
        s = d.hifi_s[f]
        fv, pen_v = _model_force(k, c, p_des, v_des, n0, n1, n2, s)
        pf = f
        pn0, pn1, pn2 = n0, n1, n2
        fr, pen_r = _model_force(k, c, pr, vr, n0, n1, n2, s)
        window = in_contact or pen_v > -m.hifi_margin or pen_r > -m.hifi_margin
        if window:
            dF = fv - fr
            if pen_v > 0.0 and pen_r > 0.0:
                dF += _damping_owed(d, c, v_des, vr, n0, n1, n2, m.dt)
            for j in range(3):
                d.w_lead[j] = w[j]
            d.w_lead[0] += dF * n0
            d.w_lead[1] += dF * n1
            d.w_lead[2] += dF * n2
            d.w_lead[3] += p_des[1] * dF * n2 - p_des[2] * dF * n1
            d.w_lead[4] += p_des[2] * dF * n0 - p_des[0] * dF * n2
            d.w_lead[5] += p_des[0] * dF * n1 - p_des[1] * dF * n0
        else:
            d.hifi_face = -1
    elif in_contact and fn > 0.0:  # the first contact: no surface yet, the offset-free form
        n0, n1, n2 = w[0] / fn, w[1] / fn, w[2] / fn
        dx = (p_des[0] - pr[0]) * n0 + (p_des[1] - pr[1]) * n1 + (p_des[2] - pr[2]) * n2
        dv = (v_des[0] - vr[0]) * n0 + (v_des[1] - vr[1]) * n1 + (v_des[2] - vr[2]) * n2
        dF = k * dx + c * dv + _damping_owed(d, c, v_des, vr, n0, n1, n2, m.dt)
        if started:  # the impulse of the rise the gate did not let through, given now
            dF += _rise_fit(m, d, n0, n1, n2) / m.dt
        d.w_lead[0] += dF * n0
        d.w_lead[1] += dF * n1
        d.w_lead[2] += dF * n2
        d.w_lead[3] += p_des[1] * dF * n2 - p_des[2] * dF * n1
        d.w_lead[4] += p_des[2] * dF * n0 - p_des[0] * dF * n2
        d.w_lead[5] += p_des[0] * dF * n1 - p_des[1] * dF * n0
    d.hifi_dF = dF
    if not window:  # the damping owed belongs to one contact window
        d.hifi_cdv = 0.0
    compensated_wrench(d, (0.0, 0.0, 0.0), p_des, window, m.comp_gate != 0)
    # the robot's total lag, identified in free flight: the measured tool runs
    # ahead of the model by the sensor lag when the lead is right; a residual
    # time offset e = (p_act - p_des) . v / |v|^2 - tau_m moves the estimate
    vv = v_des[0] * v_des[0] + v_des[1] * v_des[1] + v_des[2] * v_des[2]
    if m.hifi_adapt > 0.0 and not window and vv > 1e-6:
        e = (
            (p_act[0] - p_des[0]) * v_des[0]
            + (p_act[1] - p_des[1]) * v_des[1]
            + (p_act[2] - p_des[2]) * v_des[2]
        ) / vv - m.hifi_tau_m
        L = d.hifi_L - m.hifi_adapt * e
        d.hifi_L = L if L > 0.0 else 0.0
    # the command: the model's pose ahead by the robot's delay and lag
    inv_T = 1.0 / m.dt
    ts = m.hifi_tau_s
    td = d.hifi_L - ts
    if td < 0.0:
        td = 0.0
    gain = (0.5 * td * td + ts * td) if m.hifi_acc_gain > 0.0 else 0.0
    for j in range(3):
        a = (v_des[j] - d.hifi_v_prev[j]) * inv_T
        d.cmd_dp[j] = gain * a
        d.hifi_v_prev[j] = v_des[j]
    d.cmd_lead_s = d.hifi_L + m.hifi_tau_m
    if m.hifi_predict != 0 and k > 0.0 and in_contact and fn > 0.0:
        # in contact, the model's own contact predicted ahead along the face, in
        # place of the second-order lead (which misses the contact's jerk); it
        # starts from the force rendered now, not from the surface's estimate
        if pf < 0:
            pn0, pn1, pn2 = w[0] / fn, w[1] / fn, w[2] / fn
        F0 = d.w_comp[0] * pn0 + d.w_comp[1] * pn1 + d.w_comp[2] * pn2
        if F0 > 0.0:
            vn = v_des[0] * pn0 + v_des[1] * pn1 + v_des[2] * pn2
            H = td + m.hifi_tau_m
            if H > _PREDICT_MAX_S:  # a lag estimate run away (a stalled rig) must not
                H = _PREDICT_MAX_S  # cost the tick its deadline
            W = m.hifi_W
            pn = (pn0, pn1, pn2)
            inv_me = 0.0  # one over the effective mass along the face
            for r in range(3):
                inv_me += pn[r] * (W[r, 0] * pn0 + W[r, 1] * pn1 + W[r, 2] * pn2)
            cc = c if c > 0.0 else 0.0
            p0 = (F0 - cc * vn) / k  # the penetration the rendered force says
            u = _predict_along(k, cc, inv_me, p0, vn, H, m.dt, ts)
            an = d.cmd_dp[0] * pn0 + d.cmd_dp[1] * pn1 + d.cmd_dp[2] * pn2
            dn = u - (p0 + (H + ts) * vn) - an
            d.cmd_dp[0] += dn * pn0
            d.cmd_dp[1] += dn * pn1
            d.cmd_dp[2] += dn * pn2
    log[i, C_HIFI_LAG] = d.hifi_L
    log[i, C_HIFI_DF] = dF


STRATEGY = Strategy(
    name="hifi",
    code=CODE,
    step=step,
    summary="robot commanded ahead + measured force corrected by the identified model",
    equations="Eq. 10 (sensor replica), 14, 16-22; the robot led by its delay and lag",
    identifies=True,
    blocks=("identification",),
    config=HifiConfig,
    params=PARAMS,
    state=STATE,
    build=_build,
    log_columns=tuple(c for c in STRATEGY_COLUMNS if c.name.startswith("hifi_")),
    init=lambda sc, cfg, p: {
        "hifi_face": -1,
        "hifi_L": p["hifi_tau_d"] + p["hifi_tau_s"],
        "hifi_k": float("nan"),
        "hifi_first": 1,
    },
)
