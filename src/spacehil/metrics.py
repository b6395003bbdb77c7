"""Collisions and their figures of merit (SPEC §6).

A *collision* of a rendered run is a contiguous interval of contact as the
loop's gate saw it: ``||F_mea||`` rose above ``force_on`` and the interval
ends when it falls below ``force_off`` (hysteresis). For each collision:

* ``speed_in_mps``: the port speed ``||v_des||`` at the last tick before the
  collision whose force was below ``force_off`` (free flight, so the speed is
  not biased by the onset of the force);
* ``speed_out_mps``: ``||v_des||`` at the first tick after the collision;
* ``peak_force_N``: the largest measured ``||F||`` in the interval
  (``peak_true_force_N``: the same of the true contact force);
* ``cov = speed_out / v0``: coefficient of velocity, rebound speed over the
  initial (desired) speed ``v0`` (the paper's CoV, Section 4.2);
* ``cof = peak_n / peak_1``: coefficient of force.

The ground truth's collisions come from exact contact events
(:mod:`spacehil.truth`) and get the same ``cov``/``cof``. A collision still open
at the end of a run is not reported.

Offline analysis (numpy), not real-time.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "find_collisions",
    "collision_table",
    "truth_collision_table",
    "contact_intervals",
    "identification_summary",
    "contact_frequency",
]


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


def find_collisions(
    t_s: np.ndarray,
    in_contact: np.ndarray,
    force_mea: np.ndarray,
    v_des: np.ndarray,
    force_off_N: float,
    v0_mps: float,
    force_true: np.ndarray | None = None,
) -> list[dict]:
    """Collision records of a rendered run (module docstring).

    Parameters
    ----------
    t_s : (n,) tick times; in_contact : (n,) gate flags;
    force_mea : (n, 3) measured force [N]; v_des : (n, 3) port velocity [m/s];
    force_off_N : gate release threshold; v0_mps : initial speed for CoV;
    force_true : (n, 3), optional true contact force.
    """
    fmag = np.linalg.norm(force_mea, axis=1)
    speed = np.linalg.norm(v_des, axis=1)
    ftrue = np.linalg.norm(force_true, axis=1) if force_true is not None else None
    records: list[dict] = []
    for s, e in contact_intervals(in_contact):
        i_in = s - 1
        while i_in > 0 and fmag[i_in] >= force_off_N:
            i_in -= 1
        i_in = max(i_in, 0)
        i_out = min(e, len(t_s) - 1)
        rec = {
            "i_start": int(s),
            "i_end": int(i_out),
            "t_start_s": float(t_s[s]),
            "t_end_s": float(t_s[i_out]),
            "speed_in_mps": float(speed[i_in]),
            "speed_out_mps": float(speed[i_out]),
            "peak_force_N": float(fmag[s:e].max()),
        }
        if ftrue is not None:
            rec["peak_true_force_N"] = float(ftrue[s:e].max())
        records.append(rec)
    return _add_coefficients(records, v0_mps)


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
    """Records of ground-truth collisions in the same form as :func:`find_collisions`."""
    recs = [
        {
            "t_start_s": c.t_start_s,
            "t_end_s": c.t_end_s,
            "speed_in_mps": c.speed_in_mps,
            "speed_out_mps": c.speed_out_mps,
            "peak_force_N": c.peak_force_N,
            "face": c.face,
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
    k_hat: np.ndarray,
    c_hat: np.ndarray,
    updated: np.ndarray,
    m_s: float,
    m_t: float,
    k_ref: float,
) -> dict:
    """Statistics of the identified contact parameters (paper §4, Eq. 25-26).

    One sample per collision: the estimate at the collision's end (the
    identification "every time" of Eq. 26). Mean and population standard
    deviation (Eq. 26) of stiffness and damping; the largest relative
    stiffness error against ``k_ref`` (the scenario's stiffness); the fraction
    of identifier updates whose raw damping estimate was negative (the
    projected value handed to the controller never is); the contact frequency
    of Eq. 25 from the mean stiffness.
    """
    ks = np.array([k_hat[c["i_end"]] for c in collisions], dtype=np.float64)
    cs = np.array([c_hat[c["i_end"]] for c in collisions], dtype=np.float64)
    upd = np.asarray(updated) > 0.5
    if len(ks) == 0:
        return {"n_collisions": 0}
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
        "negative_damping_fraction": float(np.mean(np.asarray(c_hat)[upd] < 0.0))
        if upd.any()
        else 0.0,
        "updates": int(upd.sum()),
        "contact_frequency_Hz": contact_frequency(k_mean, m_s, m_t),
    }
