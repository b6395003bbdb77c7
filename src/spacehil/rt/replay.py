"""Replaying a HIL log: the controller open loop on the recorded measurements.

A HIL log (:mod:`spacehil.rt.log`) holds, for every tick, the whole
:data:`~spacehil.boundary.Measurement` the controller was fed (joints and
rail ``q*_rad``/``rail_m``, the wrench ``mea_*``, the runner's
``meas_qd*``, ``meas_tick``, ages and status bits) and what it commanded
(``q*_cmd_rad``, ``rail_cmd_m``). :func:`replay` builds the controller of
the log's scenario as the runner did (same pre-roll), feeds it those
measurements tick by tick through the same compiled
:func:`~spacehil.controller.controller_tick`, and compares its commands
with the recorded ones:

* with the recorded strategy the commands come back bit for bit
  (``identical``): the log is a complete record of the controller's inputs;
* with another strategy (``strategy=``) it tells what that strategy would
  have commanded on the same measurements (open loop: the robot did not
  follow these commands), and what it identified (``k_hat``, ``c_hat``) and
  its port energy.

Not real-time code (offline; a few µs per tick).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..boundary import Command, Measurement
from ..compensation import get_strategy
from ..logcols import col, column_names
from ..loop import build_sim, kernels, preroll
from ..session import preroll_ticks
from .fastcall import entry_point
from .log import HilLog, read_log
from .monitor import reason_message

__all__ = ["ReplayResult", "replay", "measurements_of", "CMD_COLUMNS", "Q_COLUMNS"]

#: The joint and rail command columns of a log row.
CMD_COLUMNS = tuple(f"q{j}_cmd_rad" for j in range(1, 7)) + ("rail_cmd_m",)
#: The measured joint and rail columns.
Q_COLUMNS = tuple(f"q{j}_rad" for j in range(1, 7)) + ("rail_m",)
_WRENCH = ("mea_Fx_N", "mea_Fy_N", "mea_Fz_N", "mea_Mx_Nm", "mea_My_Nm", "mea_Mz_Nm")
_QD = tuple(f"meas_qd{j}_radps" for j in range(1, 7)) + ("meas_rail_qd_mps",)

_CHUNK = 4096


@dataclass
class ReplayResult:
    """What :func:`replay` found.

    Attributes
    ----------
    strategy, recorded_strategy : str
        The strategy replayed and the one recorded.
    ticks : int
        Ticks replayed (all the log's, or up to the replayed strategy's stop).
    identical : bool
        Every command bit-identical to the recorded one (NaN where NaN).
    max_abs_cmd_diff : float
        Largest ``|replayed - recorded|`` over the axes and the ticks where
        both are finite [rad | m].
    max_abs_cmd_diff_axis : list of float
        The same per axis (A1..A6, rail).
    first_difference_tick : int or None
        First tick whose command differs.
    stop : str or None
        Why the replayed controller stopped before the log's end (its own
        safety stop or a fault), if it did.
    k_hat_N_per_m, c_hat_Ns_per_m : float or None
        The last identified stiffness and damping (None for a strategy that
        does not identify).
    id_updates : int
        Ticks on which the identifier updated.
    E_port_final_J : float
        The replayed controller's port energy at the end.
    recorded_E_port_final_J : float
        The recorded one.
    commands : ndarray
        ``(ticks, 7)`` replayed commands.
    """

    strategy: str
    recorded_strategy: str
    ticks: int
    identical: bool
    max_abs_cmd_diff: float
    max_abs_cmd_diff_axis: list[float]
    first_difference_tick: int | None
    stop: str | None
    k_hat_N_per_m: float | None
    c_hat_Ns_per_m: float | None
    id_updates: int
    E_port_final_J: float
    recorded_E_port_final_J: float
    commands: np.ndarray = field(repr=False, default=None)

    def to_dict(self) -> dict:
        """The result without the command array (JSON-able).

        Returns
        -------
        dict
        """
        d = dict(self.__dict__)
        d.pop("commands", None)
        return d


def measurements_of(log: HilLog) -> np.ndarray:
    """The recorded Measurement of every tick, as a Measurement record array.

    Parameters
    ----------
    log : HilLog

    Returns
    -------
    ndarray
        ``(n,)`` with the :data:`~spacehil.boundary.Measurement` dtype.

    Raises
    ------
    ValueError
        When the log lacks a Measurement column (not a HIL log).
    """
    c = log.columns
    missing = [k for k in Q_COLUMNS + _WRENCH + _QD + ("meas_tick", "meas_status") if k not in c]
    if missing:
        raise ValueError(
            f"{log.path}: not a HIL log with the measurements (missing {', '.join(missing[:4])})"
        )
    n = log.n_rows
    meas = np.zeros(n, dtype=Measurement().arr.dtype)
    meas["tick"] = c["meas_tick"]
    meas["q"] = np.stack([c[k] for k in Q_COLUMNS], axis=1)
    meas["qd"] = np.stack([c[k] for k in _QD], axis=1)
    meas["wrench"] = np.stack([c[k] for k in _WRENCH], axis=1)
    meas["robot_age"] = c["meas_robot_age"]
    meas["sensor_age"] = c["meas_sensor_age"]
    meas["status"] = c["meas_status"]
    return meas


def _last_finite(x: np.ndarray) -> float | None:
    f = x[np.isfinite(x)]
    return float(f[-1]) if f.size else None


def replay(log: HilLog | str | Path, strategy: str | None = None) -> ReplayResult:
    """Re-run the controller open loop on a HIL log's measurements.

    Parameters
    ----------
    log : HilLog or path
        A HIL log (or its file or run directory).
    strategy : str, optional
        Replay with this strategy (default: the recorded one).

    Returns
    -------
    ReplayResult
    """
    if not isinstance(log, HilLog):
        log = read_log(log)
    if log.n_rows == 0:
        raise ValueError(
            "the log holds no complete tick to replay"
            + (f" ({log.tail_error})" if getattr(log, "tail_error", None) else "")
        )
    sc = log.scenario()
    recorded = sc.strategy
    if strategy is not None and strategy != recorded:
        sc = sc.with_updates(strategy=strategy)
    sim = build_sim(sc)
    st = preroll(sim, preroll_ticks(sc))
    if st != 0:
        raise RuntimeError(f"pre-roll: {reason_message(st)}")
    CM, CD = sim.cm.arr, sim.cd.arr
    MEAS, CMD = Measurement().arr, Command().arr
    meas = measurements_of(log)
    n = len(meas)
    buf = np.full((_CHUNK, len(column_names())), np.nan)
    ctl = entry_point(kernels()[1], CM.copy(), CD.copy(), MEAS.copy(), CMD.copy(), buf, 0, True)
    c_cmd = np.array([col(k) for k in CMD_COLUMNS])
    c_k, c_c, c_u = col("k_hat_N_per_m"), col("c_hat_Ns_per_m"), col("id_updated")
    cmds = np.full((n, 7), np.nan)
    k_hat = np.full(n, np.nan)
    c_hat = np.full(n, np.nan)
    upd = np.zeros(n)
    done = 0
    stop = None
    while done < n and stop is None:
        m = min(_CHUNK, n - done)
        r = 0
        while r < m:
            MEAS[0] = meas[done + r]
            s = ctl(CM, CD, MEAS, CMD, buf, r, True)
            r += 1
            if s != 0:
                stop = reason_message(s)
                break
        cmds[done : done + r] = buf[:r, c_cmd]
        k_hat[done : done + r] = buf[:r, c_k]
        c_hat[done : done + r] = buf[:r, c_c]
        upd[done : done + r] = buf[:r, c_u]
        done += r
    rec = np.stack([log.columns[k][:done] for k in CMD_COLUMNS], axis=1)
    same = (cmds[:done] == rec) | (np.isnan(cmds[:done]) & np.isnan(rec))
    identical = bool(same.all()) and done == n
    bad = np.flatnonzero(~same.all(axis=1))
    both = np.isfinite(cmds[:done]) & np.isfinite(rec)
    diff = np.where(both, np.abs(cmds[:done] - rec), 0.0)
    per_axis = [float(x) for x in diff.max(axis=0)] if done else [0.0] * 7
    e_rec = log.columns.get("E_port_J", np.zeros(0))
    identifies = bool(get_strategy(sc.strategy).identifies)
    return ReplayResult(
        strategy=sc.strategy,
        recorded_strategy=recorded,
        ticks=done,
        identical=identical,
        max_abs_cmd_diff=max(per_axis) if per_axis else 0.0,
        max_abs_cmd_diff_axis=per_axis,
        first_difference_tick=int(bad[0]) if bad.size else None,
        stop=stop,
        k_hat_N_per_m=_last_finite(k_hat[:done]) if identifies else None,
        c_hat_Ns_per_m=_last_finite(c_hat[:done]) if identifies else None,
        id_updates=int(np.nansum(upd[:done] > 0.5)),
        E_port_final_J=float(sim.cd.E_port),
        recorded_E_port_final_J=float(e_rec[-1]) if len(e_rec) else float("nan"),
        commands=cmds[:done],
    )
