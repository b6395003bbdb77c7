"""Stability maps of a sweep: per strategy, max |dCoV| and the diverged fraction over two axes.

For each strategy, two heatmaps over two of the sweep's axes (default: the
first delay-like axis across, the next numeric axis up):

* **max |ΔCoV|**: the largest ``|CoV_n - CoV_n(truth)|`` of a run (how far the
  testbed's rebounds are from what would happen in space), the mean over the
  other axes (seeds, ...), on a log colour scale;
* **diverged / safety-stopped**: the fraction of the runs at the cell that the
  safety monitor stopped or whose largest CoV exceeded
  :data:`spacehil.sweep.DIVERGED_COV` (the loop made energy).

Overlaid on both, the analytic stability boundary of the *uncompensated* loop
for a linear contact (:func:`spacehil.stability.critical_delay`): the curve
where the loop's effective delay (``loop_delay_s`` of the rows:
:func:`spacehil.sweep.loop_delay`, the robot's transport delay plus the servo
and sensor time constants, the sensor's delay and one tick) equals the
critical delay ``tau_c`` of ``m_e x'' + c x' + k x = 0`` delayed. It is the
zero contour of ``loop_delay_s - critical_delay_s`` over the two axes, so it
can be drawn over any pair of axes; drawn solid when the sweep's contact is
linear (``contact.p_max_m = 0``), dashed otherwise (Eq. 24's Step law damps
less at shallow depth, so the linear boundary is then only a guide). When the
curve misses the map, the titles say on which side of it the whole map lies.

The maps are made from the results table alone (:func:`make_maps`), so
``spacehil sweep-report DIR`` rebuilds them without running anything.
Matplotlib with the Agg backend. Not real-time code.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["make_maps", "map_axes", "cell_grid", "axis_label"]

_METRICS = (
    ("max_abs_dcov", "max |ΔCoV| (mean over the other axes)"),
    ("diverged", "diverged / safety-stopped (fraction)"),
)
_NOT_MAP_AXES = frozenset({"seed", "strategy"})
_SCALES = (
    ("_Ns_per_m", 1e-3, "Ns/mm"),
    ("_N_per_m", 1e-3, "N/mm"),
    ("_s", 1e3, "ms"),
    ("_kg", 1.0, "kg"),
    ("_m", 1e3, "mm"),
    ("_N", 1.0, "N"),
)


def axis_label(name: str) -> tuple[str, float]:
    """Return an axis's label with its display unit, and the factor from SI to it.

    Parameters
    ----------
    name : str
        A dotted scenario path (``robot.transport_delay_s``).

    Returns
    -------
    (str, float)
        E.g. ``("robot.transport_delay [ms]", 1000.0)``.
    """
    for suffix, factor, unit in _SCALES:
        if name.endswith(suffix):
            return f"{name[: -len(suffix)]} [{unit}]", factor
    return name, 1.0


def map_axes(frame, axes: list[str], x: str | None = None, y: str | None = None):
    """Choose the two axes of the maps: given, else a delay-like axis across and the next up.

    Parameters
    ----------
    frame : pandas.DataFrame
        The results table.
    axes : list of str
        The sweep's axis names, in order.
    x, y : str, optional
        Forced choices.

    Returns
    -------
    (str, str or None)
        ``y`` is None when the sweep has a single numeric axis.

    Raises
    ------
    ValueError
        For a named axis that is not a numeric axis of the sweep with at
        least two values.
    """
    numeric = [
        a
        for a in axes
        if a not in _NOT_MAP_AXES
        and a in frame.columns
        and np.issubdtype(frame[a].dtype, np.number)
        and frame[a].nunique() > 1
    ]
    if frame.empty:
        raise ValueError("the sweep folder has no results yet (results/ is empty or missing)")
    for which, name in (("x", x), ("y", y)):
        if name is not None and name not in numeric:
            raise ValueError(
                f"{which} (--{which}) = {name!r}: not a numeric axis of the sweep with 2+ "
                f"values (those are: {', '.join(numeric) or 'none'})"
            )
    if x is not None and x == y:
        raise ValueError(f"x and y (--x, --y) are the same axis, {x!r}: a map needs two")
    if x is None:
        rest = [a for a in numeric if a != y]
        delays = [a for a in rest if "delay" in a]
        x = (delays or rest or [None])[0]
    if x is None:
        raise ValueError("the sweep has no numeric axis with 2+ values to map")
    if y is None:
        rest = [a for a in numeric if a != x]
        y = rest[0] if rest else None
    return x, y


def cell_grid(frame, x: str, y: str | None, metric: str):
    """Aggregate a metric over the cells of two axes (mean over every other axis).

    Parameters
    ----------
    frame : pandas.DataFrame
        Rows of one strategy.
    x, y : str
        The axes (``y`` None: one row of cells).
    metric : str
        A numeric or boolean column.

    Returns
    -------
    (ndarray, ndarray, ndarray)
        The sorted ``x`` values, ``y`` values and the ``(ny, nx)`` means (NaN
        where a cell has no finite value).
    """
    xs = np.sort(frame[x].unique())
    ys = np.sort(frame[y].unique()) if y is not None else np.array([0.0])
    values = frame[metric].astype(float)
    keys = [x] if y is None else [y, x]
    means = values.groupby([frame[k] for k in keys]).mean()
    grid = np.full((len(ys), len(xs)), np.nan)
    xi = {v: i for i, v in enumerate(xs)}
    yi = {v: i for i, v in enumerate(ys)}
    for key, v in means.items():
        if y is None:
            grid[0, xi[key]] = v
        else:
            grid[yi[key[0]], xi[key[1]]] = v
    return xs, ys, grid


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5]) if not log else np.array([v[0] / 1.5, v[0] * 1.5])
    w = np.log(v) if log else v
    mid = 0.5 * (w[1:] + w[:-1])
    e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def _is_log(info: dict, name: str | None, values: np.ndarray) -> bool:
    if name is None:
        return False
    ax = (info.get("axes") or {}).get(name, {})
    return bool(ax.get("log")) and bool(np.all(values > 0))


def _boundary(ax, frame, x, y, fx, fy, linear: bool) -> str:
    """Draw the zero contour of loop_delay - tau_c; return a note when it misses the map."""
    if y is None or "loop_delay_s" not in frame or frame["critical_delay_s"].isna().all():
        return ""
    margin = frame["loop_delay_s"] - frame["critical_delay_s"]
    xs, ys, grid = cell_grid(frame.assign(_margin=margin), x, y, "_margin")
    if np.all(np.isnan(grid)):
        return ""
    if np.nanmin(grid) > 0:
        return "loop delay > τ_c of none everywhere"
    if np.nanmax(grid) < 0:
        return "loop delay < τ_c of none everywhere"
    style = "solid" if linear else "dashed"
    for color, width in (("white", 2.4), ("black", 1.0)):
        ax.contour(xs * fx, ys * fy, grid, levels=[0.0], colors=color, linewidths=width,
                   linestyles=style)  # fmt: skip
    return ""


def _panel(fig, ax, frame, x, y, metric, info) -> str:
    from matplotlib.colors import LogNorm, Normalize
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    xs, ys, grid = cell_grid(frame, x, y, metric)
    lx, fx = axis_label(x)
    xlog = _is_log(info, x, xs)
    if y is not None:
        ly, fy = axis_label(y)
        ylog = _is_log(info, y, ys)
    else:
        ly, fy, ylog = "", 1.0, False
    if metric == "max_abs_dcov":
        norm, cmap = LogNorm(vmin=1e-3, vmax=1.0), "viridis"
        grid = np.clip(grid, 1e-3, 1.0)
    else:
        norm, cmap = Normalize(vmin=0.0, vmax=1.0), "RdYlGn_r"
    mesh = ax.pcolormesh(
        _edges(xs, xlog) * fx,
        _edges(ys, ylog) * fy if y is not None else np.array([0.0, 1.0]),
        np.ma.masked_invalid(grid),
        norm=norm,
        cmap=cmap,
        shading="flat",
    )
    fig.colorbar(mesh, ax=ax, fraction=0.046, pad=0.03)
    for on, axis, setter in ((xlog, ax.xaxis, ax.set_xscale), (ylog, ax.yaxis, ax.set_yscale)):
        if on:
            setter("log")
            axis.set_major_locator(LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))
            axis.set_minor_formatter(NullFormatter())
    ax.set_xlabel(lx)
    if y is not None:
        ax.set_ylabel(ly)
    else:
        ax.set_yticks([])
    linear = bool(frame["linear_contact"].all()) if "linear_contact" in frame else False
    return _boundary(ax, frame, x, y, fx, fy, linear)


def make_maps(
    table: Any,
    out_dir: str | Path,
    info: dict | None = None,
    *,
    x: str | None = None,
    y: str | None = None,
    strategies: list[str] | None = None,
    dpi: int = 90,
) -> list[Path]:
    """Draw the stability maps of a sweep's table (module docstring); return the PNG paths.

    Parameters
    ----------
    table : pyarrow.Table or pandas.DataFrame
        The sweep's rows (:func:`spacehil.sweep.sweep` or
        :func:`spacehil.sweep.read_sweep`).
    out_dir : path
        Where the PNG files go (created if needed): ``stability_maps.png``
        (a column per strategy) and ``map_<strategy>.png``.
    info : dict, optional
        The ``"sweep"`` entry of ``sweep.json`` (axis order and log scales).
    x, y : str, optional
        The axes of the maps (default: :func:`map_axes`).
    strategies : list of str, optional
        Which strategies, in order (default: those in the table, in the
        sweep's order).
    dpi : int
        Resolution of the PNG files.

    Returns
    -------
    list of Path
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frame = table.to_pandas() if hasattr(table, "to_pandas") else table
    info = info or {}
    axes = list((info.get("axes") or {}).keys()) or [
        c for c in frame.columns if "." in c or c in ("seed", "strategy")
    ]
    x, y = map_axes(frame, axes, x, y)
    order = list((info.get("axes") or {}).get("strategy", {}).get("values") or [])
    present = list(dict.fromkeys(frame["strategy"]))
    names = strategies or [s for s in order if s in present] + [
        s for s in present if s not in order
    ]
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    title = info.get("name") or "sweep"

    def draw(columns: list[str], path: Path) -> None:
        n = len(columns)
        height = 3.2 if y is not None else 1.6
        fig, axs = plt.subplots(
            2, n, figsize=(4.2 * n, 2 * height + 0.8), squeeze=False, constrained_layout=True
        )
        for j, name in enumerate(columns):
            sub = frame[frame["strategy"] == name]
            for i, (metric, label) in enumerate(_METRICS):
                ax = axs[i, j]
                note = _panel(fig, ax, sub, x, y, metric, info)
                ax.set_title(f"{name}: {label}" + (f"\n({note})" if note else ""), fontsize=9)
        n_runs = int((frame["strategy"] == columns[0]).sum())
        linear = (
            "linear contact"
            if bool(frame["linear_contact"].all())
            else ("dashed: the contact is not linear, a guide only")
        )
        fig.suptitle(
            f"{title}: {n_runs} runs per strategy\n"
            f"line: loop delay = analytic critical delay τ_c of 'none' ({linear})",
            fontsize=10,
        )
        fig.savefig(path, dpi=dpi)
        plt.close(fig)

    combined = out / "stability_maps.png"
    draw(names, combined)
    paths.append(combined)
    for name in names:
        p = out / f"map_{_safe(name)}.png"
        draw([name], p)
        paths.append(p)
    return paths


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in str(name))
