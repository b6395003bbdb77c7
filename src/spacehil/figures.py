"""The paper's Section 4 figures, from a comparison directory alone.

:func:`make_figures` reads ``compare.json`` and each run's ``summary.json``
and ``timeseries.parquet`` (via :func:`spacehil.results.load_result`) written
by :func:`spacehil.compare.compare`, and writes PNGs into ``DIR/figures/``.
Every figure overlays the ground truth where one exists (the ``truth_*``
columns; ``summary["truth"]["collisions"]``).

Per point (a single scenario; or each point of a sweep, with the suffix
``_<f>Hz``, the point's nominal contact frequency by Eq. 25):

=================================  ============================================
``fig11_estimates.png``            identified stiffness and damping against time
                                   (``paper``), the scenario's values as lines
                                   (the docking scenario's Fig. 13a/14a)
``fig12_velocity_force.png``       contact velocity and force, ``paper`` vs truth
``fig15_with_without_control.png`` the same for ``none`` and ``paper``
``fig16_energy.png``               kinetic energy of every strategy vs truth
``fig_cov_by_strategy.png``        CoV per collision, every strategy and truth
=================================  ============================================

For a sweep, across its points (the paper's Fig. 13b, 14b, 17):
``fig13_stiffness_vs_frequency.png``, ``fig14_damping_vs_frequency.png``
(mean +- sigma of the per-collision estimates, Eq. 26, of ``paper``) and
``fig17_cov_cof_vs_frequency.png`` (CoV and CoF per collision, one line per
point, dashed: the truth's).

A strategy missing from the comparison, or stopped early, is plotted as far as
it exists and said so in the legend. Stiffness and damping are shown in the
paper's N/mm and Ns/mm (1 N/mm = 1000 N/m). Matplotlib, Agg backend; offline.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from .compare import STATUS_FAULT, STATUS_OK, STATUS_STOPPED, load_manifest  # noqa: E402
from .results import load_result  # noqa: E402

__all__ = ["make_figures", "FIGURE_DIR", "POINT_FIGURES", "SWEEP_FIGURES"]

FIGURE_DIR = "figures"
POINT_FIGURES = (
    "fig11_estimates",
    "fig12_velocity_force",
    "fig15_with_without_control",
    "fig16_energy",
    "fig_cov_by_strategy",
)
SWEEP_FIGURES = (
    "fig13_stiffness_vs_frequency",
    "fig14_damping_vs_frequency",
    "fig17_cov_cof_vs_frequency",
)

DPI = 120
_COLORS = {
    "none": "tab:red",
    "lead": "tab:orange",
    "tdpa": "tab:purple",
    "paper": "tab:blue",
}
_EXTRA_COLORS = ("tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
_TRUTH = dict(color="black", lw=1.0, ls="--")
_TRUTH_LABEL = "ground truth (space)"


def _color(name: str, order: list[str]) -> str:
    if name in _COLORS:
        return _COLORS[name]
    extra = [s for s in order if s not in _COLORS]
    i = extra.index(name) if name in extra else len(extra)
    return _EXTRA_COLORS[i % len(_EXTRA_COLORS)]


@dataclass
class _Run:
    name: str
    status: str  # ok / stopped / fault / missing
    message: str
    duration_s: float
    res: Any = None  # LoadedResult or None

    @property
    def note(self) -> str:
        """What the legend says about the run beyond its name."""
        if self.status == STATUS_OK:
            return ""
        if self.status == STATUS_STOPPED:
            return f" (safety stop at {self.duration_s:.2f} s)"
        if self.status == STATUS_FAULT:
            return f" (fault at {self.duration_s:.2f} s)" if self.res is not None else " (fault)"
        return f" ({self.message})"

    def label(self, text: str | None = None) -> str:
        return f"{text or self.name}{self.note}"


@dataclass
class _Point:
    index: int
    label: str
    value: Any
    name: str
    freq_Hz: float
    stiffness: float
    damping: float
    truth_collisions: list[dict]
    runs: dict[str, _Run] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)
    truth_series: dict | None = None

    def run(self, name: str) -> _Run:
        return self.runs.get(name) or _Run(name, "missing", "not in this comparison", 0.0)

    def loaded(self) -> list[_Run]:
        return [self.runs[n] for n in self.order if n in self.runs and self.runs[n].res]


def _load_point(d: Path, p: dict, strategies: list[str]) -> _Point:
    pt = _Point(
        index=p["index"],
        label=p.get("label", ""),
        value=p.get("value"),
        name=p.get("name", ""),
        freq_Hz=p.get("contact_frequency_nominal_Hz") or float("nan"),
        stiffness=p.get("stiffness_N_per_m") or float("nan"),
        damping=p.get("damping_Ns_per_m") or float("nan"),
        truth_collisions=p.get("truth_collisions") or [],
        order=list(strategies),
    )
    for name, info in p.get("runs", {}).items():
        if name not in pt.order:
            pt.order.append(name)
        res = None
        msg = info.get("message", "")
        status = info.get("status", "missing")
        if info.get("path"):
            try:
                res = load_result(d / info["path"])
            except (OSError, ValueError) as exc:
                status, msg = "missing", f"files unreadable: {type(exc).__name__}"
        pt.runs[name] = _Run(name, status, msg, float(info.get("duration_s") or 0.0), res)
    # the ground truth: from the longest run that carries it
    best = None
    for r in pt.loaded():
        if "truth_vx_mps" in r.res.series:
            if best is None or len(r.res.series["t_s"]) > len(best.res.series["t_s"]):
                best = r
    if best is not None:
        pt.truth_series = best.res.series
        tc = (best.res.summary.get("truth") or {}).get("collisions")
        if tc and not pt.truth_collisions:
            pt.truth_collisions = tc
    return pt


def _missing_handle(text: str) -> Line2D:
    return Line2D([], [], color="none", label=text)


def _legend(ax, extra: list[Line2D] | None = None, **kw) -> None:
    handles, labels = ax.get_legend_handles_labels()
    for h in extra or []:
        handles.append(h)
        labels.append(h.get_label())
    if handles:
        ax.legend(handles, labels, fontsize=8, loc=kw.pop("loc", "best"), **kw)


def _shade_contacts(ax, series: dict) -> None:
    from .metrics import contact_intervals

    t = series["t_s"]
    for s, e in contact_intervals(series["in_contact"]):
        ax.axvspan(t[s], t[min(e, len(t) - 1)], color="0.85", lw=0, zorder=0)


def _save(fig, path: Path, paths: list[Path]) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    paths.append(path)


def _point_title(manifest: dict, pt: _Point) -> str:
    base = manifest["scenario"]["name"]
    if manifest.get("sweep") is None:
        return f"{base}  (f = {pt.freq_Hz:.2f} Hz by Eq. 25)"
    return f"{base}: {pt.label}  (f = {pt.freq_Hz:.2f} Hz)"


def _fig_estimates(manifest, pt: _Point, path: Path, paths, skipped) -> None:
    r = pt.run("paper")
    if r.res is None or "k_hat_N_per_m" not in r.res.series:
        skipped.append(f"{path.name}: strategy 'paper' {r.message or r.status}")
        return
    s = r.res.series
    t = s["t_s"]
    ident = r.res.summary.get("identification") or {}
    coll = r.res.summary.get("collisions") or []
    t_samples = [c["t_end_s"] for c in coll][: ident.get("n_collisions", 0)]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    for ax in (ax1, ax2):
        _shade_contacts(ax, s)
    ax1.plot(
        t,
        s["k_hat_N_per_m"] * 1e-3,
        color="tab:blue",
        lw=1.2,
        label=r.label("identified stiffness $\\hat k$ ('paper')"),
    )
    ks = ident.get("stiffness_per_collision_N_per_m") or []
    if ks:
        ax1.plot(
            t_samples[: len(ks)],
            np.asarray(ks) * 1e-3,
            "o",
            color="tab:blue",
            ms=4,
            label="end of each collision (Eq. 26 samples)",
        )
    ax1.axhline(pt.stiffness * 1e-3, **_TRUTH, label=f"given $k$ = {pt.stiffness * 1e-3:.2f} N/mm")
    if "stiffness_mean_N_per_m" in ident:
        m, sd = ident["stiffness_mean_N_per_m"] * 1e-3, ident["stiffness_std_N_per_m"] * 1e-3
        ax1.set_title(
            f"{_point_title(manifest, pt)}\nmean $\\hat k$ = {m:.2f} ± {sd:.2f} N/mm "
            f"(given {pt.stiffness * 1e-3:.2f})",
            fontsize=10,
        )
    else:
        ax1.set_title(_point_title(manifest, pt), fontsize=10)
    ax1.set_ylabel("stiffness [N/mm]")
    ax1.grid(alpha=0.3)
    _legend(ax1, [_missing_handle("grey: in contact")])
    ax2.plot(
        t,
        s["c_hat_Ns_per_m"] * 1e-3,
        color="tab:green",
        lw=1.0,
        label="identified damping $\\hat c$ (raw)",
    )
    if "c_used_Ns_per_m" in s:
        ax2.plot(
            t,
            s["c_used_Ns_per_m"] * 1e-3,
            color="tab:blue",
            lw=1.2,
            label="damping used (projected, $\\geq 0$)",
        )
    cs = ident.get("damping_per_collision_Ns_per_m") or []
    if cs:
        ax2.plot(
            t_samples[: len(cs)],
            np.asarray(cs) * 1e-3,
            "o",
            color="tab:green",
            ms=4,
            label="end of each collision",
        )
    ax2.axhline(pt.damping * 1e-3, **_TRUTH, label=f"given $c$ = {pt.damping * 1e-3:.3f} Ns/mm")
    ax2.set_ylabel("damping [Ns/mm]")
    ax2.set_xlabel("time [s]")
    ax2.grid(alpha=0.3)
    _robust_ylim(ax2, [s["c_hat_Ns_per_m"] * 1e-3, np.asarray([pt.damping * 1e-3])], s)
    _legend(ax2)
    _save(fig, path, paths)


def _robust_ylim(ax, arrays, series) -> None:
    """Clip the y range to the in-contact values (the estimate between contacts is held)."""
    c = np.asarray(series.get("in_contact", []), dtype=float) > 0.5
    vals = []
    for a in arrays:
        a = np.asarray(a, dtype=float)
        if a.shape == c.shape and c.any():
            a = a[c]
        vals.append(a[np.isfinite(a)])
    v = np.concatenate(vals) if vals else np.array([])
    if v.size < 2:
        return
    lo, hi = np.percentile(v, [0.5, 99.5])
    span = max(hi - lo, 1e-6)
    ax.set_ylim(lo - 0.15 * span, hi + 0.15 * span)


def _velocity_force(manifest, pt: _Point, names: list[str], path: Path, paths, title: str):
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True)
    missing = []
    for name in names:
        r = pt.run(name)
        if r.res is None:
            missing.append(_missing_handle(f"{name}: {r.message or r.status}"))
            continue
        s = r.res.series
        kw = dict(color=_color(name, pt.order), lw=1.1, label=r.label())
        ax1.plot(s["t_s"], s["des_vx_mps"] * 1e3, **kw)
        ax2.plot(s["t_s"], s["mea_Fx_N"], **{**kw, "lw": 0.8})
        if r.status in (STATUS_STOPPED, STATUS_FAULT):
            for ax in (ax1, ax2):
                ax.axvline(s["t_s"][-1], color=kw["color"], lw=0.8, ls=":")
    ts = pt.truth_series
    if ts is not None:
        ax1.plot(ts["t_s"], ts["truth_vx_mps"] * 1e3, **_TRUTH, label=_TRUTH_LABEL)
        ax2.plot(ts["t_s"], ts["truth_Fx_N"], **_TRUTH, label=_TRUTH_LABEL)
    ax1.set_ylabel("contact velocity $v_x$ [mm/s]")
    ax1.set_title(f"{_point_title(manifest, pt)}\n{title}", fontsize=10)
    ax2.set_ylabel("contact force $F_x$ (measured) [N]")
    ax2.set_xlabel("time [s]")
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
    _legend(ax1, missing)
    _legend(ax2)
    _save(fig, path, paths)


def _fig_energy(manifest, pt: _Point, path: Path, paths) -> None:
    fig, ax = plt.subplots(figsize=(9, 4.5))
    missing = []
    for name in pt.order:
        r = pt.run(name)
        if r.res is None:
            missing.append(_missing_handle(f"{name}: {r.message or r.status}"))
            continue
        s = r.res.series
        e = np.where(s["kinetic_energy_J"] > 0, s["kinetic_energy_J"], np.nan) * 1e3
        ax.semilogy(s["t_s"], e, color=_color(name, pt.order), lw=1.1, label=r.label())
    ts = pt.truth_series
    if ts is not None:
        ax.semilogy(ts["t_s"], ts["truth_kinetic_energy_J"] * 1e3, **_TRUTH, label=_TRUTH_LABEL)
    e0 = [
        float(r.res.series["kinetic_energy_J"][0]) for r in pt.loaded() if len(r.res.series["t_s"])
    ]
    if e0 and e0[0] > 0:  # the dips at full compression would take most of the axis
        ax.set_ylim(bottom=1e-3 * e0[0] * 1e3)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("relative kinetic energy [mJ]")
    ax.set_title(
        f"{_point_title(manifest, pt)}\nkinetic energy of the rendered satellites", fontsize=10
    )
    ax.grid(alpha=0.3, which="both")
    _legend(ax, missing)
    _save(fig, path, paths)


def _cov(records: list[dict], key: str = "cov") -> tuple[np.ndarray, np.ndarray]:
    n = np.arange(1, len(records) + 1)
    v = np.array([r.get(key) if r.get(key) is not None else np.nan for r in records], float)
    return n, v


def _fig_cov_by_strategy(manifest, pt: _Point, path: Path, paths) -> None:
    """CoV per collision; a second, zoomed panel when a diverging run squeezes the rest."""
    series = []  # (n, cov, plot kwargs)
    missing = []
    for name in pt.order:
        r = pt.run(name)
        if r.res is None:
            missing.append(_missing_handle(f"{name}: {r.message or r.status}"))
            continue
        n, v = _cov(r.res.summary.get("collisions") or [])
        series.append((n, v, dict(fmt="o-", color=_color(name, pt.order), label=r.label())))
    if pt.truth_collisions:
        n, v = _cov(pt.truth_collisions)
        series.append((n, v, dict(fmt="s--", color="black", label=_TRUTH_LABEL, mfc="none")))
    values = np.concatenate([v for _, v, _ in series]) if series else np.array([])
    values = values[np.isfinite(values)]
    near = values[(values > 0.5) & (values < 1.5)]
    zoom = values.size > 0 and near.size > 0 and values.max() > 1.5
    if zoom:
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
        axes = (ax, ax2)
    else:
        fig, ax = plt.subplots(figsize=(9, 4.5))
        axes = (ax,)
    for a in axes:
        for n, v, kw in series:
            kw = dict(kw)
            fmt = kw.pop("fmt")
            a.plot(n, v, fmt, ms=4, lw=1.1, **kw)
        a.axhline(1.0, color="0.5", lw=0.6)
        a.grid(alpha=0.3, which="both")
        a.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel("CoV = rebound speed / initial speed")
    if zoom:
        ax.set_yscale("log")
        span = max(near.max() - near.min(), 0.02)
        ax2.set_ylim(near.min() - 0.25 * span, near.max() + 0.25 * span)
        ax2.set_ylabel("CoV (zoom)")
    axes[-1].set_xlabel("collision n")
    ax.set_title(
        f"{_point_title(manifest, pt)}\ncoefficient of velocity per collision", fontsize=10
    )
    _legend(ax, missing)
    _save(fig, path, paths)


def _point_figures(manifest, pt: _Point, out: Path, suffix: str, skipped) -> list[Path]:
    paths: list[Path] = []
    _fig_estimates(manifest, pt, out / f"fig11_estimates{suffix}.png", paths, skipped)
    _velocity_force(
        manifest,
        pt,
        ["paper"],
        out / f"fig12_velocity_force{suffix}.png",
        paths,
        "rendered with the 'paper' method vs ground truth",
    )
    _velocity_force(
        manifest,
        pt,
        ["none", "paper"],
        out / f"fig15_with_without_control{suffix}.png",
        paths,
        "without ('none') and with ('paper') compensation vs ground truth",
    )
    _fig_energy(manifest, pt, out / f"fig16_energy{suffix}.png", paths)
    _fig_cov_by_strategy(manifest, pt, out / f"fig_cov_by_strategy{suffix}.png", paths)
    return paths


def _sweep_axis(manifest, points: list[_Point]) -> tuple[np.ndarray, str]:
    f = np.array([p.freq_Hz for p in points], float)
    if np.all(np.isfinite(f)) and len(np.unique(np.round(f, 3))) == len(f):
        return f, "nominal contact frequency (Eq. 25) [Hz]"
    sweep = manifest["sweep"]
    try:
        x = np.array([float(p.value) for p in points])
    except (TypeError, ValueError):
        x = np.arange(1, len(points) + 1, dtype=float)
        return x, "sweep point"
    return x, sweep.get("label") or sweep["parameter"]


def _fig_ident_vs_x(manifest, points, x, xlabel, which: str, path: Path, paths, skipped):
    key = "stiffness" if which == "stiffness" else "damping"
    unit_key = "N_per_m" if key == "stiffness" else "Ns_per_m"
    unit = "N/mm" if key == "stiffness" else "Ns/mm"
    xs, ms, sds, given_x, given = [], [], [], [], []
    missing = []
    for xi, pt in zip(x, points, strict=True):
        given_x.append(xi)
        given.append((pt.stiffness if key == "stiffness" else pt.damping) * 1e-3)
        r = pt.run("paper")
        ident = (r.res.summary.get("identification") if r.res is not None else None) or {}
        if f"{key}_mean_{unit_key}" not in ident:
            missing.append(_missing_handle(f"{pt.label}: no estimate ({r.message or r.status})"))
            continue
        xs.append(xi)
        ms.append(ident[f"{key}_mean_{unit_key}"] * 1e-3)
        sds.append(ident[f"{key}_std_{unit_key}"] * 1e-3)
        if r.status != STATUS_OK:
            missing.append(_missing_handle(f"{pt.label}: 'paper'{r.note}"))
    if not xs:
        skipped.append(f"{path.name}: no point has an identification of 'paper'")
        return
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    ax.errorbar(
        xs,
        ms,
        yerr=sds,
        fmt="o",
        color="tab:blue",
        capsize=5,
        ms=6,
        label=f"identified {key} ('paper'), mean ± σ over the collisions (Eq. 26)",
    )
    ax.plot(given_x, given, "x", **{**_TRUTH, "lw": 0.8}, ms=8, label=f"given {key}")
    for xi, m, sd in zip(xs, ms, sds, strict=True):
        right = xi < max(xs) or len(xs) == 1  # the rightmost label goes to the left
        ax.annotate(
            f"{m:.4g} ± {sd:.2g}",
            (xi, m),
            textcoords="offset points",
            xytext=(8, 6) if right else (-8, 6),
            ha="left" if right else "right",
            fontsize=8,
        )
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{key} [{unit}]")
    ax.set_title(f"{manifest['scenario']['name']}: identified {key} against the sweep", fontsize=10)
    lo, hi = min(x), max(x)
    pad = 0.15 * (hi - lo) if hi > lo else 0.5
    ax.set_xlim(lo - pad, hi + pad)
    ax.grid(alpha=0.3)
    _legend(ax, missing, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=1)
    _save(fig, path, paths)


def _fig17(manifest, points, x, xlabel, path: Path, paths) -> None:
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 7), sharex=True)
    cmap = plt.get_cmap("viridis")
    missing = []
    freq_axis = xlabel.startswith("nominal contact frequency")
    for i, (xi, pt) in enumerate(zip(x, points, strict=True)):
        color = cmap(0.85 * i / max(len(points) - 1, 1))
        tag = f"{xi:.1f} Hz" if freq_axis else pt.label
        r = pt.run("paper")
        if r.res is not None:
            coll = r.res.summary.get("collisions") or []
            for ax, key in ((ax1, "cov"), (ax2, "cof")):
                n, v = _cov(coll, key)
                ax.plot(n, v, "o-", color=color, ms=4, lw=1.2, label=r.label(f"'paper', {tag}"))
        else:
            missing.append(_missing_handle(f"'paper', {tag}: {r.message or r.status}"))
        if pt.truth_collisions:
            for ax, key in ((ax1, "cov"), (ax2, "cof")):
                n, v = _cov(pt.truth_collisions, key)
                ax.plot(n, v, "--", color=color, lw=1.0, label=f"ground truth, {tag}")
    ax1.set_ylabel("CoV")
    ax2.set_ylabel("CoF = peak force / first peak")
    ax2.set_xlabel("collision n")
    ax1.set_title(
        f"{manifest['scenario']['name']}: CoV and CoF per collision "
        "(solid: 'paper', dashed: ground truth)",
        fontsize=10,
    )
    for ax in (ax1, ax2):
        ax.grid(alpha=0.3)
        ax.xaxis.get_major_locator().set_params(integer=True)
    _legend(ax1, missing, ncol=2)
    _save(fig, path, paths)


def _suffixes(points: list[_Point]) -> list[str]:
    tags = [f"_{p.freq_Hz:.1f}Hz" if math.isfinite(p.freq_Hz) else "" for p in points]
    if len(set(tags)) == len(tags) and all(tags):
        return tags
    return [f"_p{p.index + 1}" for p in points]


def make_figures(compare_dir: str | Path, skipped: list[str] | None = None) -> list[Path]:
    """Write the comparison's figures into ``compare_dir/figures/``; return their paths.

    Reads only the files in ``compare_dir`` (see the module docstring). PNGs
    left in ``figures/`` by an earlier call are removed first. A figure that
    has nothing to show (e.g. the estimates without a ``paper`` run) is not
    written; the reason is appended to ``skipped`` if given.

    Raises
    ------
    spacehil.errors.ConfigError
        If ``compare_dir`` holds no ``compare.json``.
    """
    d = Path(compare_dir)
    manifest = load_manifest(d)
    skipped = skipped if skipped is not None else []
    out = d / FIGURE_DIR
    out.mkdir(parents=True, exist_ok=True)
    for old in out.glob("*.png"):
        old.unlink()
    strategies = list(manifest.get("strategies") or [])
    points = [_load_point(d, p, strategies) for p in manifest["points"]]
    paths: list[Path] = []
    if manifest.get("sweep") is None:
        for pt in points:
            paths += _point_figures(manifest, pt, out, "", skipped)
        return paths
    for pt, suffix in zip(points, _suffixes(points), strict=True):
        paths += _point_figures(manifest, pt, out, suffix, skipped)
    x, xlabel = _sweep_axis(manifest, points)
    _fig_ident_vs_x(
        manifest,
        points,
        x,
        xlabel,
        "stiffness",
        out / "fig13_stiffness_vs_frequency.png",
        paths,
        skipped,
    )
    _fig_ident_vs_x(
        manifest,
        points,
        x,
        xlabel,
        "damping",
        out / "fig14_damping_vs_frequency.png",
        paths,
        skipped,
    )
    _fig17(manifest, points, x, xlabel, out / "fig17_cov_cof_vs_frequency.png", paths)
    return paths
