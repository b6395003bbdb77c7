"""Figures from saved results (so they can always be regenerated).

:func:`plot_run` draws, for one run, the contact velocity, the contact force
and the energy against time, rendered versus ground truth, as PNG files.
Matplotlib with the non-interactive Agg backend; not real-time safe.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["plot_run", "PLOT_FILES"]

PLOT_FILES = ("contact_velocity.png", "contact_force.png", "energy.png")

_TRUTH = dict(color="black", lw=1.0, ls="--", label="ground truth (space)")
_DES = dict(color="tab:blue", lw=1.2, label="rendered (dynamics model, v_des)")
_ACT = dict(color="tab:orange", lw=0.8, alpha=0.8, label="robot (v_act)")


def _title(res) -> str:
    sc = res.summary.get("scenario", {})
    return f"{sc.get('name', '')} - strategy {res.summary.get('strategy', '')}"


def plot_run(res, out_dir: str | Path) -> list[Path]:
    """Write the three PNG plots of a run; returns their paths.

    ``res`` is a :class:`~spacehil.results.LoadedResult` (or anything with
    ``summary`` and ``series``).
    """
    out = Path(out_dir)
    # at most ~5000 points a line: a figure shows no more, and long runs plot fast
    step = max(1, -(-len(res.series["t_s"]) // 5000))
    s = {k: np.asarray(v)[::step] for k, v in res.series.items()}
    t = s["t_s"]
    has_truth = "truth_vx_mps" in s
    paths = []

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, s["des_vx_mps"] * 1e3, **_DES)
    ax.plot(t, s["act_vx_mps"] * 1e3, **_ACT)
    if has_truth:
        ax.plot(t, s["truth_vx_mps"] * 1e3, **_TRUTH)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("contact-point velocity $v_x$ (sensor frame) [mm/s]")
    ax.set_title(_title(res))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.11, right=0.98, top=0.91, bottom=0.12, hspace=0.12)
    paths.append(out / PLOT_FILES[0])
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t, s["mea_Fx_N"], color="tab:blue", lw=0.8, label="measured $F_x$")
    ax.plot(t, s["true_Fx_N"], color="tab:orange", lw=0.8, alpha=0.8, label="true contact $F_x$")
    if has_truth:
        ax.plot(t, s["truth_Fx_N"], **{**_TRUTH, "label": "ground truth $F_x$"})
    ax.set_xlabel("time [s]")
    ax.set_ylabel("contact force on the target $F_x$ [N]")
    ax.set_title(_title(res))
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.11, right=0.98, top=0.91, bottom=0.12, hspace=0.12)
    paths.append(out / PLOT_FILES[1])
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax.semilogy(t, s["kinetic_energy_J"] * 1e3, **{**_DES, "label": "rendered"})
    if has_truth:
        ax.semilogy(t, s["truth_kinetic_energy_J"] * 1e3, **{**_TRUTH, "label": "ground truth"})
    ax.set_ylabel("relative kinetic energy [mJ]")
    ax.set_title(_title(res))
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    port_label = (
        r"port energy $E = \sum F_{comp} \cdot v_{des} T$ (Eq. 7); < 0: the loop made energy"
    )
    ax2.plot(t, np.asarray(s["E_port_J"]) * 1e3, color="tab:green", lw=1.0, label=port_label)
    ax2.axhline(0.0, color="black", lw=0.5)
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("port energy [mJ]")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="best", fontsize=8)
    fig.subplots_adjust(left=0.11, right=0.98, top=0.91, bottom=0.12, hspace=0.12)
    paths.append(out / PLOT_FILES[2])
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths
