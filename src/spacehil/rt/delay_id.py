"""The robot's transport delay and servo lag from a log: a first-order-plus-dead-time fit per axis.

Model (the facility's, :mod:`spacehil.facility.servo`, and a fair first
description of a position-controlled industrial axis), on the grid of the
robot's fresh samples ``s`` (every tick of a clock-paced or offline log;
every packet of a robot-paced one, period ``h``)::

    y[s] = y[s-1] + b (u[s-1-d] - y[s-1]),     b = 1 - exp(-h / tau)

with ``y`` the measured axis and ``u`` the command in force at sample
``s`` (the pose meant for sample ``s + 1``: the command of tick ``k`` is the
pose for tick ``k + 1``, so with no delay and no lag ``y[s] = u[s-1]``
exactly, which is ``d = 0``). The transport delay is ``d h``; ``d`` may be
fractional (``u`` linearly interpolated between samples). The command in
force: in a HIL log the last one the runner *sent* (``cmd_sent``), held;
in an offline log (``spacehil run``, ``timeseries.parquet``) every tick's,
held over ``robot.command_period_s`` as the facility holds it. On a
robot-paced log the delay found is the whole one from the answer to the
motion: the robot executes an answer from the next cycle boundary on (KUKA
RSI), so it includes that cycle. That whole delay is ``robot.transport_delay_s``
as the offline facility, the rig emulator and the SimDriver model it
(:func:`spacehil.hw.emulator.rsi_robot_delay`: the robot's own delay behind
the boundary is the rest), and it is what a compensation must lead by.
A robot that ramps each command over its period of ``P`` ticks
(``robot.interpolation = "linear"``, the fine interpolation of
:func:`spacehil.facility.sim.facility_write`) follows the period's moving
average of the held commands, a lag of ``(P - 1) / 2`` ticks more (1.5 ms
at 4 ms): the fit finds it in the delay, and says how much of it that is
(``DelayFit.ramp_lag_s``; the rest is the delay to the first motion).

Fit: for every candidate ``d`` (steps of ``1/20`` sample up to
``max_delay_s``) ``b`` by least squares and the residual; the smallest
residual wins. Its uncertainty is a bootstrap over contiguous segments of
the log (``n_segments``, resampled ``n_boot`` times; the same sufficient
statistics, so it is cheap): the standard deviation of ``d h`` and
``tau``. An axis whose command hardly moves (or whose fit gives ``b``
outside ``(0, 1)``) is reported as not identifiable. Samples near an
irregularity of the grid (a stale or skipped robot sample, a stop) are left
out. Delay and lag separate only where the command's velocity changes (a
constant-velocity ramp shows only their sum): the contacts' rebounds do it.

Not real-time code (offline).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .replay import CMD_COLUMNS, Q_COLUMNS

__all__ = ["AxisFit", "DelayFit", "fit_fopdt", "identify_delay", "load_series", "AXIS_NAMES"]

AXIS_NAMES = ("A1", "A2", "A3", "A4", "A5", "A6", "rail")
_FRAC = 20  # fractional steps per sample


@dataclass
class AxisFit:
    """The fit of one axis.

    Attributes
    ----------
    axis : str
    identifiable : bool
        The command moved enough and the fit is physical (``0 < b < 1``).
    delay_s, delay_std_s : float
        Transport delay and its bootstrap standard deviation [s].
    tau_s, tau_std_s : float
        Servo time constant and its bootstrap standard deviation [s].
    rms_residual : float
        RMS of the one-step prediction error [rad | m].
    samples : int
        Samples in the fit.
    excitation : float
        RMS of the command's sample-to-sample change [rad | m].
    note : str
    """

    axis: str
    identifiable: bool
    delay_s: float = math.nan
    delay_std_s: float = math.nan
    tau_s: float = math.nan
    tau_std_s: float = math.nan
    rms_residual: float = math.nan
    samples: int = 0
    excitation: float = 0.0
    note: str = ""


@dataclass
class DelayFit:
    """The fits of every axis and the estimates to paste into the scenario.

    Attributes
    ----------
    axes : list of AxisFit
    sample_period_s : float
        The grid's period ``h`` [s].
    robot_delay_s, robot_delay_std_s, robot_tau_s, robot_tau_std_s : float
        The arm's estimates: inverse-variance weighted mean over its
        identifiable joints, and the larger of that mean's and the joints'
        spread (NaN if none is identifiable).
    rail : AxisFit
        The rail's fit (it has its own delay and lag, ``[rail]``).
    source : str
    note : str
        What the delay includes (robot-paced: the interface's cycle).
    ramp_lag_s : float
        The part of ``robot_delay_s`` that is the robot's ramp over its
        command period (``robot.interpolation = "linear"``, period ``P``
        ticks): ``(P - 1) T / 2``, 0 where the log's robot steps. The
        transport delay to the first motion is ``robot_delay_s - ramp_lag_s``.
    """

    axes: list[AxisFit]
    sample_period_s: float
    robot_delay_s: float = math.nan
    robot_delay_std_s: float = math.nan
    robot_tau_s: float = math.nan
    robot_tau_std_s: float = math.nan
    rail: AxisFit | None = None
    source: str = ""
    note: str = ""
    ramp_lag_s: float = 0.0

    def compensation_toml(self) -> str:
        """The ``[compensation]`` estimates as TOML to paste into a scenario.

        Returns
        -------
        str
        """
        lines = [f"# identified from {self.source}"]
        if self.note:
            lines.append(f"# {self.note}")
        if math.isfinite(self.robot_delay_s):
            lines += [
                "[compensation.hifi]",
                f"robot_delay_s = {self.robot_delay_s:.4f}  # +- {self.robot_delay_std_s:.4f}",
                f"servo_time_constant_s = {self.robot_tau_s:.4f}  # +- {self.robot_tau_std_s:.4f}",
            ]
        else:
            lines.append("# no arm joint was identifiable (too little motion)")
        r = self.rail
        if r is not None and r.identifiable:
            lines += [
                "# the rail (scenario [rail], not [compensation]):",
                f"# transport_delay_s = {r.delay_s:.4f}, time_constant_s = {r.tau_s:.4f}",
            ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """The fit as plain JSON values.

        Returns
        -------
        dict
        """
        d = dict(self.__dict__)
        d["axes"] = [a.__dict__ for a in self.axes]
        d["rail"] = self.rail.__dict__ if self.rail is not None else None
        return d


def _stats(u: np.ndarray, y: np.ndarray, ok: np.ndarray, n_max: int, seg: np.ndarray):
    """Per segment sufficient statistics of the regression, for every integer delay.

    Returns ``Snz (n_max+2, K)``, ``Snn (n_max+2, K)``, ``Snm (n_max+1, K)``
    (``A_n A_{n+1}``), ``Szz (K,)``, ``cnt (K,)``.
    """
    idx = np.flatnonzero(ok)
    z = y[idx] - y[idx - 1]
    K = int(seg.max()) + 1 if seg.size else 0
    sg = seg
    A = np.empty((n_max + 2, idx.size))
    for n in range(n_max + 2):
        A[n] = u[idx - 1 - n] - y[idx - 1]
    Snz = np.zeros((n_max + 2, K))
    Snn = np.zeros((n_max + 2, K))
    Snm = np.zeros((n_max + 1, K))
    for n in range(n_max + 2):
        Snz[n] = np.bincount(sg, weights=A[n] * z, minlength=K)
        Snn[n] = np.bincount(sg, weights=A[n] * A[n], minlength=K)
        if n <= n_max:
            Snm[n] = np.bincount(sg, weights=A[n] * A[n + 1], minlength=K)
    Szz = np.bincount(sg, weights=z * z, minlength=K)
    cnt = np.bincount(sg, minlength=K).astype(np.float64)
    return Snz, Snn, Snm, Szz, cnt


def _best(Snz, Snn, Snm, Szz):
    """The fractional delay (in samples) with the smallest residual, its ``b`` and residual."""
    n_max = Snm.shape[0] - 1
    f = np.arange(_FRAC) / _FRAC
    # candidate d = n + f, n = 0..n_max
    sxz = (1 - f)[None, :] * Snz[: n_max + 1, None] + f[None, :] * Snz[1 : n_max + 2, None]
    sxx = (
        (1 - f)[None, :] ** 2 * Snn[: n_max + 1, None]
        + 2 * (f * (1 - f))[None, :] * Snm[:, None]
        + f[None, :] ** 2 * Snn[1 : n_max + 2, None]
    )
    with np.errstate(divide="ignore", invalid="ignore"):
        ssr = Szz - np.where(sxx > 0, sxz * sxz / sxx, 0.0)
        b = np.where(sxx > 0, sxz / sxx, np.nan)
    k = int(np.nanargmin(ssr))
    n, j = divmod(k, _FRAC)
    return n + f[j], float(b[n, j]), float(ssr[n, j])


def _tau(b: float, h: float) -> float:
    if not (0.0 < b < 1.0):
        return math.nan
    if b >= 1.0 - 1e-15:
        return 0.0
    return -h / math.log1p(-b)


def fit_fopdt(
    u: np.ndarray,
    y: np.ndarray,
    h: float,
    *,
    max_delay_s: float = 0.1,
    n_segments: int = 20,
    n_boot: int = 200,
    seed: int = 0,
    min_excitation: float = 1e-7,
    axis: str = "",
) -> AxisFit:
    """First-order-plus-dead-time fit of one axis (module docstring).

    Parameters
    ----------
    u : (n,) array
        The command in force at every sample of the grid (the pose for the
        next sample); NaN where unknown.
    y : (n,) array
        The measured axis at every sample; NaN where not measured (a sample
        is used where it and the one before are measured and the commands
        of the delays tried are known).
    h : float
        Sample period [s].
    max_delay_s : float
        Longest delay tried [s].
    n_segments : int
        Contiguous segments of the bootstrap.
    n_boot : int
        Bootstrap resamples.
    seed : int
        The bootstrap's seed.
    min_excitation : float
        Below this RMS of the command's change the axis is not identifiable.
    axis : str
        Its name (reported).

    Returns
    -------
    AxisFit
    """
    u = np.asarray(u, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = u.size
    n_max = max(1, int(math.ceil(max_delay_s / h)))
    # sample s is usable if y[s], y[s-1] and u[s-n_max-2 .. s-1] are all known
    bad_u = (~np.isfinite(u)).astype(np.int64)
    w = n_max + 2
    cs = np.concatenate([[0], np.cumsum(bad_u)])
    ok = np.zeros(n, dtype=bool)
    if n > w:
        s_ = np.arange(w, n)
        ok[w:] = (cs[s_] - cs[s_ - w]) == 0
        ok[w:] &= np.isfinite(y[w:]) & np.isfinite(y[w - 1 : -1])
    idx = np.flatnonzero(ok)
    du = np.diff(u)
    du = du[np.isfinite(du)]
    exc = float(np.sqrt(np.mean(du * du))) if du.size else 0.0
    fit = AxisFit(axis=axis, identifiable=False, samples=int(idx.size), excitation=exc)
    if idx.size < 10 * n_max or exc < min_excitation:
        fit.note = "too little data" if idx.size < 10 * n_max else "the command hardly moves"
        return fit
    K = max(2, min(n_segments, idx.size // max(n_max, 1)))
    seg = np.minimum((np.arange(idx.size) * K) // idx.size, K - 1)
    Snz, Snn, Snm, Szz, cnt = _stats(u, y, ok, n_max, seg)
    d, b, ssr = _best(Snz.sum(1), Snn.sum(1), Snm.sum(1), Szz.sum())
    tau = _tau(b, h)
    fit.delay_s = float(d * h)
    fit.tau_s = tau
    fit.rms_residual = math.sqrt(max(ssr, 0.0) / idx.size)
    if not math.isfinite(tau):
        fit.note = f"unphysical fit (b = {b:.3g})"
        return fit
    if d >= n_max + 1 - 1.0 / _FRAC:
        fit.note = f"delay at the search limit ({max_delay_s:g} s)"
        return fit
    rng = np.random.default_rng(seed)
    ds, ts = [], []
    for _ in range(n_boot):
        pick = rng.integers(0, K, K)
        w_ = np.bincount(pick, minlength=K).astype(np.float64)
        db, bb, _ = _best(Snz @ w_, Snn @ w_, Snm @ w_, Szz @ w_)
        tb = _tau(bb, h)
        if math.isfinite(tb):
            ds.append(db * h)
            ts.append(tb)
    fit.delay_std_s = float(np.std(ds)) if len(ds) > 1 else math.nan
    fit.tau_std_s = float(np.std(ts)) if len(ts) > 1 else math.nan
    fit.identifiable = True
    return fit


def _combine(fits: list[AxisFit], value: str, std: str) -> tuple[float, float]:
    """Inverse-variance weighted mean of ``value`` over ``fits``, and its uncertainty."""
    vals = np.array([getattr(f, value) for f in fits])
    sd = np.array([getattr(f, std) for f in fits])
    if vals.size == 0:
        return math.nan, math.nan
    floor = 1e-6 * max(float(np.nanmax(np.abs(vals))), 1e-9)
    wts = 1.0 / np.maximum(np.nan_to_num(sd, nan=floor), floor) ** 2
    mean = float(np.sum(wts * vals) / np.sum(wts))
    sem = float(1.0 / math.sqrt(np.sum(wts)))
    spread = float(np.sqrt(np.sum(wts * (vals - mean) ** 2) / np.sum(wts)))
    return mean, max(sem, spread)


def _hil_grid(cols: dict, q: np.ndarray, qc: np.ndarray, info: dict):
    """Commands in force and measurements of a HIL log on the robot's sample grid.

    The grid is the robot's samples (``Measurement.tick``: facility ticks
    clock-paced, packets robot-paced). A fresh sample at grid point ``g``
    (row ``r``) follows the one at ``g_prev``; the robot executed, from
    ``g_prev`` up to ``g``, the last command sent before row ``r`` (a
    stall of the runner: the robot held it; a skipped packet likewise).
    Grid points without a fresh sample have no measurement (NaN).
    """
    dt = info["sample_time_s"]
    h_ticks = info["ticks_per_cycle"] if info["pacing"] == "robot" else 1
    rows = np.flatnonzero(cols["meas_robot_age"] == 0)
    sent = (cols["cmd_sent"] == 1) & (cols["cmd_stop"] == 0)
    sent_rows = np.flatnonzero(sent)
    if rows.size < 2:
        return np.full((1, 7), np.nan), np.full((1, 7), np.nan), h_ticks * dt
    g = (cols["meas_tick"][rows] - cols["meas_tick"][rows[0]]) // h_ticks
    keep = np.concatenate([[True], np.diff(g) > 0])  # one sample per grid point
    rows, g = rows[keep], g[keep]
    n = int(g[-1]) + 1
    u = np.full((n, 7), np.nan)
    y = np.full((n, 7), np.nan)
    y[g] = q[rows]
    # the last command sent before each fresh row, held over the grid up to it
    pos = np.searchsorted(sent_rows, rows, side="left") - 1
    for k in range(1, rows.size):
        if pos[k] >= 0:
            u[g[k - 1] : g[k]] = qc[sent_rows[pos[k]]]
    stop = np.flatnonzero(cols["cmd_stop"] == 1)
    if stop.size:  # after a stop the data says nothing more of the servo
        cut = np.searchsorted(rows, stop[0], side="right")
        if cut < rows.size:
            y[g[cut] :] = np.nan
    return u, y, h_ticks * dt


def load_series(path: str | Path) -> tuple[dict[str, np.ndarray], dict]:
    """The columns of a HIL log or an offline result, and what the fit needs to know of it.

    Parameters
    ----------
    path : path
        A HIL log (``.arrows``, or a directory holding one), an offline
        result directory (``timeseries.parquet`` and ``summary.json``) or a
        Parquet file.

    Returns
    -------
    columns : dict of str -> ndarray
    info : dict
        ``kind`` ("hil" or "offline"), ``sample_time_s``, ``command_period_s``,
        ``pacing``, ``ticks_per_cycle``.
    """
    from .log import LOG_NAME, read_log

    p = Path(path)
    if (p.is_dir() and (p / LOG_NAME).is_file()) or p.suffix == ".arrows":
        log = read_log(p)
        sc = log.metadata.get("scenario", {})
        md = log.metadata
        return log.columns, {
            "kind": "hil",
            "sample_time_s": float(md.get("sample_time_s", sc.get("sample_time_s", 0.001))),
            "command_period_s": md.get("command_period_s"),
            "pacing": md.get("pacing", "clock"),
            "ticks_per_cycle": int(md.get("ticks_per_cycle", 1)),
            "interpolation": (sc.get("robot") or {}).get("interpolation"),
            "source": str(log.path),
        }
    import pyarrow.parquet as pq

    parquet = p / "timeseries.parquet" if p.is_dir() else p
    if not parquet.is_file():
        what = f"{p}: a folder without {LOG_NAME} or timeseries.parquet" if p.is_dir() else (
            f"{p}: no such file")  # fmt: skip
        raise FileNotFoundError(f"{what} (a HIL log or an offline result is needed)")
    table = pq.read_table(parquet)
    columns = {n: table.column(n).to_numpy() for n in table.column_names}
    meta = table.schema.metadata or {}
    sc = {}
    if b"spacehil.scenario" in meta:
        sc = json.loads(meta[b"spacehil.scenario"])
    elif (parquet.parent / "summary.json").is_file():
        sc = json.loads((parquet.parent / "summary.json").read_text()).get("scenario", {})
    dt = float(sc.get("sample_time_s", 0.001))
    if "t_s" in columns and len(columns["t_s"]) > 1:
        dt = float(np.median(np.diff(columns["t_s"])))
    return columns, {
        "kind": "offline",
        "sample_time_s": dt,
        "command_period_s": (sc.get("robot") or {}).get("command_period_s"),
        "pacing": "clock",
        "ticks_per_cycle": 1,
        "interpolation": (sc.get("robot") or {}).get("interpolation"),
        "source": str(parquet),
    }


def identify_delay(
    source,
    *,
    max_delay_s: float = 0.1,
    n_segments: int = 20,
    n_boot: int = 200,
    seed: int = 0,
) -> DelayFit:
    """Transport delay and servo time constant of every axis from a log (module docstring).

    Parameters
    ----------
    source : path or (columns, info)
        A HIL log or offline result (:func:`load_series`), or its output.
    max_delay_s : float
        Longest delay tried [s].
    n_segments, n_boot, seed
        The bootstrap (:func:`fit_fopdt`).

    Returns
    -------
    DelayFit
    """
    cols, info = source if isinstance(source, tuple) else load_series(source)
    dt = info["sample_time_s"]
    n_rows = len(cols[Q_COLUMNS[0]])
    q = np.stack([cols[k] for k in Q_COLUMNS], axis=1)
    qc = np.stack([cols[k] for k in CMD_COLUMNS], axis=1)
    if info["kind"] == "hil":
        u, y, h = _hil_grid(cols, q, qc, info)
    else:
        cp = info.get("command_period_s")
        m = 1 if not cp else max(1, int(round(cp / dt)))
        k = np.arange(n_rows)
        u = qc[k - k % m]
        y = q
        h = dt
    fits = [
        fit_fopdt(
            u[:, a], y[:, a], h, max_delay_s=max_delay_s, n_segments=n_segments,
            n_boot=n_boot, seed=seed, axis=AXIS_NAMES[a],
        )
        for a in range(7)
    ]  # fmt: skip
    arm = [f for f in fits[:6] if f.identifiable]
    out = DelayFit(axes=fits, sample_period_s=h, rail=fits[6], source=info.get("source", ""))
    if info["kind"] == "hil" and info["pacing"] == "robot":
        out.note = (
            f"robot-paced: the delay includes the interface's cycle ({h * 1e3:g} ms; an answer "
            "is executed from the next cycle on)"
        )
    if arm:
        out.robot_delay_s, out.robot_delay_std_s = _combine(arm, "delay_s", "delay_std_s")
        out.robot_tau_s, out.robot_tau_std_s = _combine(arm, "tau_s", "tau_std_s")
    # a robot that ramps each command over its period (spacehil.facility.sim): the ramp is
    # the period's moving average of the staircase, whose lag is (P - 1) / 2 ticks
    if info["kind"] == "hil" and info["pacing"] == "robot":
        p_ticks = info["ticks_per_cycle"]
    else:
        cp = info.get("command_period_s")
        p_ticks = 1 if not cp else max(1, int(round(cp / dt)))
    if info.get("interpolation") == "linear" and p_ticks > 1:
        out.ramp_lag_s = (p_ticks - 1) * dt / 2
        ramp = (
            f"the robot ramps each command over its {p_ticks * dt * 1e3:g} ms period "
            f"(robot.interpolation = linear in the log's scenario: the model's, not "
            f"measured), {out.ramp_lag_s * 1e3:g} ms of it on average"
        )
        if math.isfinite(out.robot_delay_s):
            ramp += (
                f": transport delay to the first motion "
                f"{(out.robot_delay_s - out.ramp_lag_s) * 1e3:.1f} ms"
            )
        out.note = f"{out.note}; {ramp}" if out.note else ramp
    return out
