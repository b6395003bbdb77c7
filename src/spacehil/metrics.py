"""Collisions and their figures of merit.

A *collision* of a rendered run is a contiguous interval of contact as the
loop's gate saw it: ``||F_mea||`` rose above ``force_on`` and the interval
ends when it falls below ``force_off`` (hysteresis). For each collision:

* ``speed_in_mps``: the port speed ``||v_des||`` at the last tick before the
  collision whose force was below ``force_off`` (free flight, so the speed is
  not biased by the onset of the force);
* ``speed_out_mps``: ``||v_des||`` once the collision's wrench has ended:
  at the first tick from the gate's closing on at which the dynamics gets no
  wrench (the rendered wrench is zero) while the gate stays shut. A strategy
  may render the force's last newtons after the gate has closed (``hifi``
  renders its contact window), and the rebound is the speed after them; where
  the rendered wrench never becomes zero before the gate opens again
  (``none`` renders the sensor's noise in free flight), or is not given, the
  speed at the closing tick;
* ``peak_force_N``: the largest measured ``||F||`` in the interval
  (``peak_true_force_N``: the same of the true contact force);
* ``cov = speed_out / v0``: coefficient of velocity, rebound speed over the
  initial (desired) speed ``v0`` (the paper's CoV, Section 4.2);
* ``cof = peak_n / peak_1``: coefficient of force.

The ground truth's collisions come from exact contact events
(:mod:`spacehil.truth`) and get the same ``cov``/``cof``. A collision still open
at the end of a run is not reported.

**Fidelity**: how far the rendered run is from the ground truth,
collision by collision, the n-th rendered collision against the n-th of the
truth (:func:`fidelity_table`), and over the run (:func:`fidelity_summary`).
Per collision:

* ``cov_error = |CoV_n - CoV_n(truth)|``;
* ``peak_force_error_N = F_n - F_n(truth)`` and ``peak_force_rel_error =
  (F_n - F_n(truth)) / F_n(truth)`` (signed): ``F_n`` is the peak of the
  *true* contact force of the rendered collision (``peak_true_force_N``, what
  the mechanisms really exchanged; the measured peak where the run has no
  true force), ``F_n(truth)`` the truth's peak;
* ``duration_error_s = d_n - d_n(truth)`` (signed): ``d_n`` is the span of
  the rendered run's real contact (the facility's penetration above zero,
  start and end interpolated between ticks; :class:`spacehil.tracking.PortTracker`),
  ``d_n(truth)`` the time between the truth's exact contact events;
* ``rebound_direction_error_deg``: the angle between the rendered port
  velocity ``v_des`` at the collision's end and the truth's tool velocity at
  its end (both relative to the target, sensor axes);
* ``angular_velocity_error_radps = ||w_n - w_n(truth)||``: the relative
  angular velocity of the bodies ``R_N_S^T (omega_s - omega_t)`` (sensor
  axes; the loop's ``des_w*``) at the ends, rendered against the truth;
* ``energy_rel_error = (E_n - E_n(truth)) / E_0`` (signed): the kinetic
  energy of both bodies (system CoM frame) at the collision's end, rendered
  against the truth, over the initial kinetic energy ``E_0``.

Over the run: the largest absolute value of each over the first ``N``
collisions of the truth (``N`` = :data:`FIDELITY_COLLISIONS` = 10 by default,
or as many as the truth has), ``max_abs_cov_error`` among them; and
``energy_rel_error = (E(t_f) - E_truth(t_f)) / E_0``, the kinetic energy at
the run's last tick ``t_f`` against the truth's at the same time.

The truth sets how many collisions are scored: a run that went to the end of
the scenario with fewer (its contacts last longer, or its rebounds are
slower, than space's) is run again by :func:`spacehil.runner.run_on` with the
same seed for 4 times the duration, and its collisions are scored, so that no
strategy is scored over fewer collisions than another for being slow. A
safety stop or a fault, or contacts that never let go, leave a run with fewer
(``n_compared < n_expected``).

Offline analysis (numpy), not real-time.
"""

from __future__ import annotations

import math

import numpy as np

from ._jit import kernel

__all__ = [
    "CollisionTracker",
    "find_collisions",
    "collision_table",
    "truth_collision_table",
    "contact_intervals",
    "identification_summary",
    "contact_frequency",
    "fidelity_table",
    "fidelity_aggregates",
    "fidelity_summary",
    "rebound_direction_error_deg",
    "FIDELITY_COLLISIONS",
]

#: The number of collisions the run's fidelity figures look at (the first N of the truth).
FIDELITY_COLLISIONS = 10


def contact_intervals(in_contact: np.ndarray) -> list[tuple[int, int]]:
    """``[(i_start, i_end), ...]``: first and one-past-last tick of each contact run.

    Runs still open at the end are dropped.
    """
    c = np.asarray(in_contact) > 0.5
    if c.size == 0:
        return []
    edges = np.diff(c.astype(np.int8))
    starts = list(np.flatnonzero(edges == 1) + 1)
    ends = list(np.flatnonzero(edges == -1) + 1)
    if c[0]:
        starts = [0] + starts
    out = []
    for s in starts:
        e = [x for x in ends if x > s]
        if not e:
            break
        out.append((int(s), int(e[0])))
    return out


_EMPTY = np.empty(0)


@kernel
def _scan_gate(in_contact, fmag, ftrue, upd, c_hat, force_off, was_in, last_free, ev, seg_max):
    """One pass over a chunk: the gate's transitions, the last free-flight tick,
    the segments' peak forces and the identifier's update counts.

    ``ev[:n]`` (returned ``n``) are the transitions in order, coded
    ``2 i + 1`` for a contact start at ``i`` and ``2 i`` for an end;
    ``last_free[i]`` is the last index ``<= i`` with ``fmag < force_off``
    (-1 if none in this chunk). ``seg_max[k]`` is the largest finite
    ``(fmag, ftrue)`` from transition ``k - 1`` (or the chunk's start) up to,
    not including, transition ``k`` (or the chunk's end, ``k = n``); ``-inf``
    where none is finite (a sensor fault is skipped, not propagated).
    ``upd`` and ``c_hat`` may be empty (no counts). Returns ``(n, updates,
    updates with c_hat < 0)``.
    """
    n_ev = 0
    prev = was_in
    lf = -1
    m_f = -np.inf
    m_t = -np.inf
    n_upd = 0
    n_neg = 0
    count = upd.shape[0] > 0
    for i in range(in_contact.shape[0]):
        c = in_contact[i] > 0.5
        if c != prev:
            ev[n_ev] = 2 * i + 1 if c else 2 * i
            seg_max[n_ev, 0] = m_f
            seg_max[n_ev, 1] = m_t
            n_ev += 1
            m_f = -np.inf
            m_t = -np.inf
        prev = c
        f = fmag[i]
        if f < force_off:
            lf = i
        last_free[i] = lf
        if math.isfinite(f) and f > m_f:
            m_f = f
        g = ftrue[i]
        if math.isfinite(g) and g > m_t:
            m_t = g
        if count and upd[i] > 0.5:
            n_upd += 1
            if c_hat[i] < 0.0:
                n_neg += 1
    seg_max[n_ev, 0] = m_f
    seg_max[n_ev, 1] = m_t
    return n_ev, n_upd, n_neg


def settle_index(ok: np.ndarray, opens: np.ndarray, i: int) -> tuple[int | None, bool]:
    """Where a collision that closed at index ``i`` of a chunk rebounds (module docstring).

    Parameters
    ----------
    ok : (m,) int array
        The chunk's indices, ascending, at which the gate is shut and the
        rendered wrench is zero.
    opens : (o,) int array
        The chunk's indices, ascending, at which the gate opens.
    i : int
        The closing's index (0 for a closing carried over from an earlier
        chunk: an opening at 0 then comes first).

    Returns
    -------
    j : int or None
        The rebound's index, None where there is none in this chunk.
    pending : bool
        Whether a later chunk may still hold it (the gate did not open again).
    """
    a = int(np.searchsorted(ok, i))
    b = int(np.searchsorted(opens, i))  # the first opening at or after i (none at a closing)
    nxt = int(opens[b]) if b < len(opens) else None
    if a < len(ok) and (nxt is None or ok[a] < nxt):
        return int(ok[a]), False
    return None, nxt is None


class CollisionTracker:
    """Collisions of a run, fed chunk by chunk (the definitions of the module docstring).

    Used for whole runs (one chunk) and for streamed runs whose time series is
    never held in memory, with identical results: only transitions of the
    gate are visited, so the cost per tick is a few vectorised operations.

    Call :meth:`update` with consecutive chunks, then :meth:`records`.
    """

    def __init__(self, force_off_N: float, v0_mps: float):
        self.force_off_N = float(force_off_N)
        self.v0_mps = float(v0_mps)
        self._records: list[dict] = []
        self._n = 0  # ticks seen
        self._in = False  # gate at the last tick seen
        self._free_speed: float | None = None  # speed at the last tick with ||F|| < off
        self._open: dict | None = None  # the collision still in contact
        self.n_updates = 0  # identifier updates seen
        self.n_negative = 0  # ... of them with a negative raw damping estimate
        self._settling: dict | None = None  # a closed collision waiting for its rebound

    def update(
        self,
        t_s,
        in_contact,
        fmag,
        speed,
        ftrue=None,
        k_hat=None,
        c_hat=None,
        updated=None,
        wrench_zero=None,
    ):
        """Feed one chunk of ticks.

        The chunk is the times, gate flags, ``||F_mea||``, ``||v_des||`` (and
        optionally ``||F_true||``, ``k_hat``, ``c_hat``, identifier-update
        flags, and flags of the ticks whose rendered wrench is zero, for the
        rebound: without them a collision's speed out is the closing tick's),
        all (n,).
        """
        n = len(t_s)
        if n == 0:
            return
        in_contact = np.ascontiguousarray(in_contact, dtype=np.float64)
        fmag = np.ascontiguousarray(fmag, dtype=np.float64)
        ft = fmag if ftrue is None else np.ascontiguousarray(ftrue, dtype=np.float64)
        if updated is None or c_hat is None:
            upd = ch = _EMPTY
            if updated is not None:
                self.n_updates += int(np.count_nonzero(np.asarray(updated) > 0.5))
        else:
            upd = np.ascontiguousarray(updated, dtype=np.float64)
            ch = np.ascontiguousarray(c_hat, dtype=np.float64)
        speed = np.asarray(speed)
        last_free = np.empty(n, dtype=np.int64)
        ev = np.empty(n, dtype=np.int64)
        seg_max = np.empty((n + 1, 2))
        n_ev, n_upd, n_neg = _scan_gate(
            in_contact, fmag, ft, upd, ch, self.force_off_N, self._in, last_free, ev, seg_max
        )
        self.n_updates += int(n_upd)
        self.n_negative += int(n_neg)
        if wrench_zero is not None:
            gate = in_contact > 0.5
            ok = np.flatnonzero((np.asarray(wrench_zero) > 0.5) & ~gate)
            opens = np.flatnonzero(gate & ~np.concatenate(([self._in], gate[:-1])))
        if self._settling is not None:  # a closing of an earlier chunk
            if wrench_zero is None:
                self._settling = None
            else:
                j, pending = settle_index(ok, opens, 0)
                if j is not None:
                    self._settling["speed_out_mps"] = float(speed[j])
                if not pending:
                    self._settling = None
        for k in range(n_ev):
            i, is_start = int(ev[k] >> 1), int(ev[k] & 1)
            if is_start:
                j = last_free[i - 1] if i > 0 else -1
                if j >= 0:
                    v_in = float(speed[j])
                elif self._free_speed is not None:
                    v_in = self._free_speed
                else:  # no free-flight tick yet: the first tick of the run
                    v_in = float(speed[0]) if self._n == 0 else float("nan")
                self._open = {
                    "i_start": self._n + i,
                    "t_start_s": float(t_s[i]),
                    "speed_in_mps": v_in,
                    "peak_force_N": -np.inf,
                    "peak_true_force_N": -np.inf,
                }
            elif self._open is not None:
                self._peaks(seg_max[k], ftrue is not None)
                rec = self._open
                rec["i_end"] = self._n + i
                rec["t_end_s"] = float(t_s[i])
                rec["speed_out_mps"] = float(speed[i])
                if k_hat is not None:
                    rec["k_hat_N_per_m"] = float(k_hat[i])
                if c_hat is not None:
                    rec["c_hat_Ns_per_m"] = float(c_hat[i])
                if ftrue is None:
                    del rec["peak_true_force_N"]
                self._records.append(rec)
                self._open = None
                if wrench_zero is not None:
                    j, pending = settle_index(ok, opens, i)
                    if j is not None:
                        rec["speed_out_mps"] = float(speed[j])
                    self._settling = rec if pending else None
        if self._open is not None:  # still in contact at the chunk's end
            self._peaks(seg_max[n_ev], ftrue is not None)
        if last_free[-1] >= 0:
            self._free_speed = float(speed[last_free[-1]])
        self._in = bool(in_contact[-1] > 0.5)
        self._n += n

    def _peaks(self, seg_max, has_true):
        """Running peaks from a segment's finite maxima (:func:`_scan_gate`)."""
        o = self._open
        o["peak_force_N"] = max(o["peak_force_N"], float(seg_max[0]))
        if has_true:
            o["peak_true_force_N"] = max(o["peak_true_force_N"], float(seg_max[1]))

    def records(self) -> list[dict]:
        """The finished collisions (an open one is not reported), with CoV and CoF."""
        return _add_coefficients([dict(r) for r in self._records], self.v0_mps)


def find_collisions(
    t_s: np.ndarray,
    in_contact: np.ndarray,
    force_mea: np.ndarray,
    v_des: np.ndarray,
    force_off_N: float,
    v0_mps: float,
    force_true: np.ndarray | None = None,
    wrench_comp: np.ndarray | None = None,
) -> list[dict]:
    """Collision records of a rendered run (module docstring), from whole arrays.

    Parameters
    ----------
    t_s : (n,) array
        Tick times [s].
    in_contact : (n,) array
        Contact gate flags.
    force_mea : (n, 3) array
        Measured force [N].
    v_des : (n, 3) array
        Port velocity [m/s].
    force_off_N : float
        Gate release threshold [N].
    v0_mps : float
        Initial speed for the CoV [m/s].
    force_true : (n, 3) array, optional
        True contact force [N].
    wrench_comp : (n, 6) array, optional
        The rendered wrench (the dynamics' input; ``comp_*``), for the
        rebound; without it a collision's speed out is its closing tick's.

    Returns
    -------
    list of dict
        One record per collision.
    """
    tr = CollisionTracker(force_off_N, v0_mps)
    tr.update(
        t_s,
        in_contact,
        np.linalg.norm(force_mea, axis=1),
        np.linalg.norm(v_des, axis=1),
        np.linalg.norm(force_true, axis=1) if force_true is not None else None,
        wrench_zero=None if wrench_comp is None else np.all(np.asarray(wrench_comp) == 0.0, axis=1),
    )
    return tr.records()


def _add_coefficients(records: list[dict], v0_mps: float) -> list[dict]:
    if not records:
        return records
    f1 = records[0]["peak_force_N"]
    for i, r in enumerate(records):
        r["index"] = i + 1
        r["cov"] = r["speed_out_mps"] / v0_mps if v0_mps > 0 else float("nan")
        r["cof"] = r["peak_force_N"] / f1 if f1 > 0 else float("nan")
    return records


def truth_collision_table(collisions, v0_mps: float) -> list[dict]:
    """Records of ground-truth collisions in the same form as :func:`find_collisions`.

    Parameters
    ----------
    collisions : list of spacehil.truth.Collision
    v0_mps : float
        Initial speed for the CoV [m/s].

    Returns
    -------
    list of dict
        The keys of :func:`find_collisions`' records, and ``duration_s``,
        ``face``, ``velocity_out_mps`` and ``angular_velocity_out_radps``
        (3-lists, sensor axes) and ``kinetic_energy_out_J`` at the contact's end.
    """
    nan3 = (math.nan,) * 3
    recs = [
        {
            "t_start_s": c.t_start_s,
            "t_end_s": c.t_end_s,
            "duration_s": c.t_end_s - c.t_start_s,
            "speed_in_mps": c.speed_in_mps,
            "speed_out_mps": c.speed_out_mps,
            "peak_force_N": c.peak_force_N,
            "face": c.face,
            "velocity_out_mps": list(getattr(c, "velocity_out_mps", nan3)),
            "angular_velocity_out_radps": list(getattr(c, "angular_velocity_out_radps", nan3)),
            "kinetic_energy_out_J": getattr(c, "kinetic_energy_out_J", math.nan),
        }
        for c in collisions
    ]
    return _add_coefficients(recs, v0_mps)


def collision_table(rendered: list[dict], truth: list[dict]) -> list[dict]:
    """Rows pairing the n-th rendered collision with the n-th of the ground truth."""
    rows = []
    for i in range(max(len(rendered), len(truth))):
        r = rendered[i] if i < len(rendered) else None
        g = truth[i] if i < len(truth) else None
        rows.append(
            {
                "n": i + 1,
                "t_start_s": r["t_start_s"] if r else float("nan"),
                "speed_in_mps": r["speed_in_mps"] if r else float("nan"),
                "speed_out_mps": r["speed_out_mps"] if r else float("nan"),
                "cov": r["cov"] if r else float("nan"),
                "cof": r["cof"] if r else float("nan"),
                "peak_force_N": r["peak_force_N"] if r else float("nan"),
                "truth_t_start_s": g["t_start_s"] if g else float("nan"),
                "truth_cov": g["cov"] if g else float("nan"),
                "truth_cof": g["cof"] if g else float("nan"),
                "truth_peak_force_N": g["peak_force_N"] if g else float("nan"),
                "cov_error": abs(r["cov"] - g["cov"]) if (r and g) else float("nan"),
            }
        )
    return rows


def contact_frequency(stiffness_N_per_m: float, m_s: float, m_t: float) -> float:
    """Contact frequency of Eq. 25: ``f = sqrt(k / m_e) / (2 pi)``.

    ``m_e = m_s m_t / (m_s + m_t)`` is the relative (effective) mass.
    """
    m_e = m_s * m_t / (m_s + m_t)
    return float(np.sqrt(max(stiffness_N_per_m, 0.0) / m_e) / (2.0 * np.pi))


def identification_summary(
    collisions: list[dict],
    n_updates: int,
    n_negative: int,
    m_s: float,
    m_t: float,
    k_ref: float,
) -> dict:
    """Statistics of the identified contact parameters (paper §4, Eq. 25-26).

    One sample per collision: the estimate at the collision's end (the
    identification "every time" of Eq. 26; ``k_hat_N_per_m`` and
    ``c_hat_Ns_per_m`` of each record). Mean and population standard
    deviation (Eq. 26) of stiffness and damping; the largest relative
    stiffness error against ``k_ref`` (the scenario's stiffness); the fraction
    of identifier updates whose raw damping estimate was negative (the
    projected value handed to the controller never is); the contact frequency
    of Eq. 25 from the mean stiffness.
    """
    ks = np.array([c["k_hat_N_per_m"] for c in collisions], dtype=np.float64)
    cs = np.array([c["c_hat_Ns_per_m"] for c in collisions], dtype=np.float64)
    if len(ks) == 0:
        return {"n_collisions": 0, "updates": int(n_updates)}
    k_mean = float(ks.mean())
    return {
        "n_collisions": len(ks),
        "stiffness_per_collision_N_per_m": ks.tolist(),
        "damping_per_collision_Ns_per_m": cs.tolist(),
        "stiffness_mean_N_per_m": k_mean,
        "stiffness_std_N_per_m": float(np.sqrt(np.mean((ks - k_mean) ** 2))),
        "stiffness_max_rel_error": float(np.max(np.abs(ks - k_ref)) / k_ref),
        "damping_mean_Ns_per_m": float(cs.mean()),
        "damping_std_Ns_per_m": float(np.sqrt(np.mean((cs - cs.mean()) ** 2))),
        "negative_damping_fraction": n_negative / n_updates if n_updates else 0.0,
        "updates": int(n_updates),
        "contact_frequency_Hz": contact_frequency(k_mean, m_s, m_t),
    }


def _nan(x) -> float:
    return float("nan") if x is None else float(x)


def rebound_direction_error_deg(v, v_ref) -> float:
    """Angle between two rebound velocities [deg] (NaN if either is zero or missing).

    ``atan2(||v x v_ref||, v . v_ref)``: accurate for small angles too.

    Parameters
    ----------
    v, v_ref : 3-sequences
        Velocities [m/s].

    Returns
    -------
    float
        In [0, 180].
    """
    a = np.asarray(v, dtype=np.float64)
    b = np.asarray(v_ref, dtype=np.float64)
    if a.shape != (3,) or b.shape != (3,):
        return float("nan")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.any(a) and np.any(b)):
        return float("nan")
    return float(np.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), float(a @ b))))


def fidelity_table(
    rendered: list[dict], port: list[dict], truth: list[dict], ke0_J: float
) -> list[dict]:
    """Per-collision fidelity: the n-th rendered collision against the n-th of the truth.

    The definitions are those of the module docstring.

    Parameters
    ----------
    rendered : list of dict
        The rendered run's collision records (:func:`find_collisions`).
    port : list of dict
        Their port state and real contact, in the same order
        (:meth:`spacehil.tracking.RunTracker.port_records`); may be shorter
        (missing entries count as NaN).
    truth : list of dict
        The truth's records (:func:`truth_collision_table`).
    ke0_J : float
        The initial kinetic energy ``E_0`` [J] of the energy errors.

    Returns
    -------
    list of dict
        One row per ``n`` up to the longer of the two lists: ``n``,
        ``cov_error``, ``peak_contact_force_N``, ``truth_peak_force_N``,
        ``peak_force_error_N``, ``peak_force_rel_error``, ``duration_s``,
        ``truth_duration_s``, ``duration_error_s``, ``velocity_out_mps``,
        ``truth_velocity_out_mps``, ``rebound_direction_error_deg``,
        ``angular_velocity_out_radps``, ``truth_angular_velocity_out_radps``,
        ``angular_velocity_error_radps``, ``kinetic_energy_out_J``,
        ``truth_kinetic_energy_out_J``, ``energy_rel_error``. NaN where
        either side is missing.
    """
    nan = float("nan")
    nan3 = [nan] * 3
    rows = []
    for i in range(max(len(rendered), len(truth))):
        r = rendered[i] if i < len(rendered) else None
        q = port[i] if (r is not None and i < len(port)) else {}
        g = truth[i] if i < len(truth) else None
        f_r = nan if r is None else _nan(r.get("peak_true_force_N", r.get("peak_force_N")))
        f_g = nan if g is None else _nan(g.get("peak_force_N"))
        d_r = _nan(q.get("duration_s"))
        d_g = nan if g is None else _nan(g.get("duration_s", g["t_end_s"] - g["t_start_s"]))
        v_r = list(q.get("velocity_out_mps", nan3))
        v_g = list(g.get("velocity_out_mps", nan3)) if g else nan3
        w_r = list(q.get("angular_velocity_out_radps", nan3))
        w_g = list(g.get("angular_velocity_out_radps", nan3)) if g else nan3
        e_r = _nan(q.get("kinetic_energy_out_J"))
        e_g = nan if g is None else _nan(g.get("kinetic_energy_out_J"))
        rows.append(
            {
                "n": i + 1,
                "cov_error": abs(r["cov"] - g["cov"]) if (r and g) else nan,
                "peak_contact_force_N": f_r,
                "truth_peak_force_N": f_g,
                "peak_force_error_N": f_r - f_g,
                "peak_force_rel_error": (f_r - f_g) / f_g if f_g > 0 else nan,
                "duration_s": d_r,
                "truth_duration_s": d_g,
                "duration_error_s": d_r - d_g,
                "velocity_out_mps": v_r,
                "truth_velocity_out_mps": v_g,
                "rebound_direction_error_deg": rebound_direction_error_deg(v_r, v_g),
                "angular_velocity_out_radps": w_r,
                "truth_angular_velocity_out_radps": w_g,
                "angular_velocity_error_radps": float(
                    np.linalg.norm(np.subtract(w_r, w_g, dtype=np.float64))
                ),
                "kinetic_energy_out_J": e_r,
                "truth_kinetic_energy_out_J": e_g,
                "energy_rel_error": (e_r - e_g) / ke0_J if ke0_J > 0 else nan,
            }
        )
    return rows


#: (aggregate key, per-collision key, take the absolute value)
_AGGREGATES = (
    ("max_abs_cov_error", "cov_error", True),
    ("max_abs_peak_force_rel_error", "peak_force_rel_error", True),
    ("max_abs_duration_error_s", "duration_error_s", True),
    ("max_rebound_direction_error_deg", "rebound_direction_error_deg", False),
    ("max_angular_velocity_error_radps", "angular_velocity_error_radps", False),
    ("max_abs_energy_rel_error", "energy_rel_error", True),
)


def fidelity_aggregates(rows: list[dict], n_truth: int, n_collisions: int | None = None) -> dict:
    """The largest per-collision errors over the first ``N`` collisions of the truth.

    Parameters
    ----------
    rows : list of dict
        :func:`fidelity_table` (or a summary's ``fidelity["collisions"]``).
    n_truth : int
        The number of collisions of the truth.
    n_collisions : int, optional
        ``N`` (default :data:`FIDELITY_COLLISIONS`); fewer if the truth has
        fewer.

    Returns
    -------
    dict
        ``n_collisions`` (``N``), ``n_truth``, ``n_expected = min(N,
        n_truth)``, ``n_compared`` (of those, how many the rendered run has:
        fewer when it stopped early, and the maxima are then over those;
        :func:`spacehil.runner.run_on` carries on a run that has not) and
        ``max_abs_cov_error``, ``max_abs_peak_force_rel_error``,
        ``max_abs_duration_error_s``, ``max_rebound_direction_error_deg``,
        ``max_angular_velocity_error_radps``, ``max_abs_energy_rel_error``
        (NaN where nothing was compared).
    """
    n = FIDELITY_COLLISIONS if n_collisions is None else int(n_collisions)
    if n < 1:
        raise ValueError(f"n_collisions must be >= 1, got {n}")
    n_expected = min(n, int(n_truth))
    first = rows[:n_expected]
    out: dict = {
        "n_collisions": n,
        "n_truth": int(n_truth),
        "n_expected": n_expected,
        "n_compared": sum(1 for r in first if math.isfinite(_nan(r.get("cov_error")))),
    }
    for key, src, absolute in _AGGREGATES:
        vals = [_nan(r.get(src)) for r in first]
        vals = [abs(v) if absolute else v for v in vals if math.isfinite(v)]
        out[key] = max(vals) if vals else float("nan")
    return out


def fidelity_summary(
    rendered: list[dict],
    port: list[dict],
    truth: list[dict],
    ke0_J: float,
    ke_final_J: float | None,
    truth_ke_final_J: float | None,
    t_final_s: float,
    n_collisions: int | None = None,
) -> dict:
    """A run's fidelity against the ground truth (module docstring): per collision and over the run.

    Parameters
    ----------
    rendered, port, truth : list of dict
        As for :func:`fidelity_table`.
    ke0_J : float
        The initial kinetic energy ``E_0`` [J].
    ke_final_J, truth_ke_final_J : float or None
        The kinetic energy at the run's last tick, rendered and truth [J].
    t_final_s : float
        The time of that tick [s].
    n_collisions : int, optional
        ``N`` of :func:`fidelity_aggregates`.

    Returns
    -------
    dict
        :func:`fidelity_aggregates`, and ``energy_rel_error`` (over the run:
        ``(E(t_f) - E_truth(t_f)) / E_0``), ``t_final_s``,
        ``kinetic_energy_initial_J``, ``kinetic_energy_final_J``,
        ``truth_kinetic_energy_final_J``, ``peak_force_source``
        (``"true"``: the rendered peaks are of the true contact force;
        ``"measured"``) and ``collisions`` (:func:`fidelity_table`).
    """
    rows = fidelity_table(rendered, port, truth, ke0_J)
    out = fidelity_aggregates(rows, len(truth), n_collisions)
    e1, g1 = _nan(ke_final_J), _nan(truth_ke_final_J)
    out.update(
        energy_rel_error=(e1 - g1) / ke0_J if ke0_J > 0 else float("nan"),
        t_final_s=float(t_final_s),
        kinetic_energy_initial_J=float(ke0_J),
        kinetic_energy_final_J=e1,
        truth_kinetic_energy_final_J=g1,
        peak_force_source=(
            "true" if all("peak_true_force_N" in r for r in rendered) else "measured"
        ),
        collisions=rows,
    )
    return out
