"""The fault matrix: every fault at three severities, with and without a strategy.

:func:`run_matrix` runs one short real-time run (:func:`spacehil.rt.runner.run_hil`)
per case and measures, from the run's summary, its log and the drivers'
counters, what happened:

* ``crashed``: the runner or the emulator raised;
* ``nan_reached_dynamics``: a non-finite value in the log's dynamics columns
  (the compensated wrench fed to the dynamics ``comp_*``, the rendered state
  ``des_*``, ``E_port_J``, ``kinetic_energy_J``), or the controller's own
  ``NONFINITE_STATE`` fault;
* ``detected``, ``detected_after_ticks``: the first sign of the fault the
  controller's side had: a driver counter of the fault's channel (Net F/T:
  ``gaps``, ``out_of_order``, ``duplicates``, ``status_faults``, ``short``,
  ``stuck``; RSI: ``ipoc_gaps``, ``ipoc_backwards``, ``stale``,
  ``malformed``, and for a late packet the robot's ``Delay``; the
  SimDriver's ``dropped``), the controller's count of
  non-finite wrenches held, or the runner's stop; in ticks of the robot's
  clock (``Measurement.tick``) from the first cycle after the onset;
* ``action``: ``safe_stop`` (the runner latched a stop), else ``hold`` (the
  faulty data was detected and refused: the last good data went on), else
  ``none``;
* ``expected_action``: the policy (:func:`expected_action`, the table of
  :mod:`spacehil.faults`), derived from the monitor's limits, the force
  limit and the sensor's range, never from the run.

Sensor and robot faults run through the rig emulator on 127.0.0.1 (the real
drivers see them on the wire, RSI robot-paced at ``cycle_s``); motion and
controller faults through the SimDriver (robot-paced, lockstep: faster than
real time). Not real-time code.
"""

from __future__ import annotations

import json
import math
import shutil
import time
import traceback
from pathlib import Path

import numpy as np

from ..config import Scenario, as_scenario
from .inject import EmulatorFaults, SimFaults
from .schedule import (
    CONTROLLER_KINDS,
    KINDS,
    MOTION_KINDS,
    ROBOT_KINDS,
    SENSOR_KINDS,
    SEVERITY,
    Fault,
)

__all__ = [
    "ACTIONS",
    "ROW_FIELDS",
    "DEFAULT_STUCK_SAMPLES",
    "expected_action",
    "run_case",
    "run_matrix",
    "check_rows",
    "close_rig",
]

#: What the runner does about a fault.
ACTIONS = ("hold", "safe_stop", "none")

#: The fields of a row of ``faults.json``.
ROW_FIELDS = (
    "fault", "severity", "strategy", "path", "crashed", "nan_reached_dynamics", "detected",
    "detected_after_ticks", "detected_by", "action", "expected_action", "why", "stop",
    "applied", "retries_used", "wall_s",
)  # fmt: skip

#: The Net F/T driver's frozen-sensor check in the matrix and the soak [records].
DEFAULT_STUCK_SAMPLES = 10

RUN_S = 2.0
ONSET_S = 0.6  # the first contact of virtual_wall starts near 0.5 s
#: The RSI cycle of the matrix [s] (KUKA's IPO_FAST; the controller and the sensor run at 1 kHz).
CYCLE_S = 0.004
#: The monitor's age limit of robot and sensor data in the matrix [ticks]
#: (the runner's default is 20; this VM, shared, stalls for tens of ms).
MAX_AGE_TICKS = 50

_TIMING_STOPS = ("NO_ROBOT", "STALE_ROBOT", "STALE_SENSOR")
_NETFT_KEYS = ("gaps", "out_of_order", "duplicates", "status_faults", "short", "stuck")
_RSI_KEYS = ("ipoc_gaps", "ipoc_backwards", "stale", "malformed")
_DYN_COLUMNS = (
    "comp_Fx_N", "comp_Fy_N", "comp_Fz_N", "comp_Mx_Nm", "comp_My_Nm", "comp_Mz_Nm",
    "des_x_m", "des_y_m", "des_z_m", "des_vx_mps", "des_vy_mps", "des_vz_mps",
    "des_wx_radps", "des_wy_radps", "des_wz_radps", "E_port_J", "kinetic_energy_J",
)  # fmt: skip


def path_of(kind: str) -> str:
    """Where a kind runs in the matrix: ``"emulator"`` (sensor, robot) or ``"sim"``.

    Parameters
    ----------
    kind : str

    Returns
    -------
    str
    """
    return "emulator" if kind in SENSOR_KINDS + ROBOT_KINDS else "sim"


def _flange_lever_m(sc: Scenario) -> float:
    """Horizontal distance of the flange from axis A1 at the pre-roll pose [m]."""
    from ..loop import build_sim, preroll
    from ..robot.kinematics import fk
    from ..session import preroll_ticks

    sim = build_sim(sc)
    preroll(sim, preroll_ticks(sc))
    _, p = fk(sim.fm.dh, np.ascontiguousarray(np.array(sim.cd.q_cmd[:6])))
    return float(math.hypot(p[0], p[1]))


def expected_action(
    kind: str,
    severity: int,
    sc: Scenario,
    *,
    max_age_ticks: int = MAX_AGE_TICKS,
    stuck_samples: int = DEFAULT_STUCK_SAMPLES,
    cycle_s: float = CYCLE_S,
    counts_range_N: float | None = None,
    lever_m: float | None = None,
) -> tuple[str, str]:
    """The policy's action for a fault, and why (the table of :mod:`spacehil.faults`).

    Parameters
    ----------
    kind : str
    severity : int
        1..3 (:data:`~spacehil.faults.schedule.SEVERITY`).
    sc : Scenario
        Its force limit and sensor range.
    max_age_ticks : int
        The monitor's age limit of robot and sensor data [ticks].
    stuck_samples : int
        The Net F/T driver's frozen-sensor check [records] (0: off).
    cycle_s : float
        The RSI cycle [s].
    counts_range_N : float, optional
        The largest force the RDT counts carry (int32 / counts per N; default
        the emulator's calibration).
    lever_m : float, optional
        Lower bound of the tool's lever about A1 [m] (default: the flange's, computed).

    Returns
    -------
    tuple of (str, str)
        ``(action, reason)``.
    """
    v = SEVERITY[kind][2][severity - 1]
    f_max = sc.safety.max_force_N
    dt = sc.sample_time_s
    per = max(1, round(cycle_s / dt))
    if kind in ("sensor_nan", "sensor_dropout"):
        if v > max_age_ticks:
            return "safe_stop", f"{v:g} samples > the sensor age limit ({max_age_ticks})"
        return "hold", f"{v:g} samples held (age limit {max_age_ticks})"
    if kind in ("sensor_spike", "identifier_outlier"):
        if counts_range_N is None:
            from ..hw.ati_netft import NetFtCalibration

            counts_range_N = (2**31 - 1) * NetFtCalibration().force_per_count
        peak = min(v * f_max, counts_range_N)
        if peak > f_max:
            return "safe_stop", f"{peak:g} N > max_force_N ({f_max:g})"
        return "none", f"one sample of {v * f_max:g} N < max_force_N: an impact's, not refused"
    if kind == "sensor_saturation":
        if counts_range_N is None:
            from ..hw.ati_netft import NetFtCalibration

            counts_range_N = (2**31 - 1) * NetFtCalibration().force_per_count
        rng = min(sc.sensor.saturation_force_N, counts_range_N)
        if rng > f_max:
            return "safe_stop", f"the range ({rng:g} N) > max_force_N ({f_max:g})"
        return "none", f"the range ({rng:g} N) is within max_force_N: a load like any"
    if kind == "sensor_stuck":
        if stuck_samples <= 0 or v - 1 < stuck_samples:
            return "none", f"{v:g} samples: fewer repeats than the check ({stuck_samples})"
        refused = v - stuck_samples
        if refused > max_age_ticks:
            return "safe_stop", f"{refused:g} repeats refused > the age limit"
        return "hold", f"{refused:g} repeats refused (age limit {max_age_ticks})"
    if kind == "sensor_bias_drift":
        if v * f_max > f_max:
            return "safe_stop", f"the bias reaches {v * f_max:g} N > max_force_N"
        return "none", f"a bias of {v * f_max:g} N: a load like any, not refused"
    if kind == "sensor_sign_flip":
        m_s = sc.servicer.mass_kg
        dv = 2.0 * f_max * v * dt / m_s
        if dv < sc.safety.max_speed_mps:
            return "none", f"not detected; |dv| <= 2 F_max n T / m_s = {dv:.3g} m/s < max_speed_mps"
        from ..compensation import get_strategy

        if "passivity" in get_strategy(sc.strategy).blocks:
            return "none", "not detected; the energy the flip generates is dissipated (passivity)"
        return "safe_stop", "not detected; the contact turns active: it grows to a limit"
    if kind in ("robot_packet_loss", "robot_late", "robot_frozen_ipoc"):
        gap = (v + 1) * per
        if gap > max_age_ticks:
            return "safe_stop", f"{gap:g} ticks without a packet > the read timeout"
        return "hold", f"{gap:g} ticks without a packet (timeout {max_age_ticks})"
    if kind == "robot_duplicate":
        return "hold", "the repeated packets are refused (IPOC not ahead)"
    if kind == "robot_reorder":
        from ..hw.kuka_rsi import RsiConfig

        stop_after = RsiConfig().stop_after_cycles
        if v >= stop_after:  # every packet taken shows one more Delay: a streak to the driver
            return "safe_stop", f"{v:g} pairs >= the driver's stop before the Timeout"
        return "hold", f"the older of each pair is refused; {v:g} pairs < {stop_after} cycles"
    if kind == "robot_joint_jump":
        lever = _flange_lever_m(sc) if lever_m is None else lever_m
        speed = lever * math.radians(v) / cycle_s
        if speed > sc.safety.max_speed_mps:
            return "safe_stop", f"tool speed >= {speed:.3g} m/s > max_speed_mps"
        return "none", f"tool speed {speed:.3g} m/s within max_speed_mps"
    if kind == "motion_unreachable":
        return "safe_stop", "the robot halts: no packet within the read timeout"
    if kind in ("motion_joint_limit", "motion_rail_limit"):
        return "safe_stop", "a measured position past its limit"
    raise ValueError(f"unknown fault kind {kind!r}")


class _Watch:
    """A driver wrapper that samples the fault-relevant counters after every read."""

    def __init__(self, driver, keys, n: int):
        self._d = driver
        self._keys = keys
        self.t_ns = np.zeros(n, dtype=np.int64)
        self.tick = np.zeros(n, dtype=np.int64)
        self.count = np.zeros(n, dtype=np.int64)
        self.n = 0

    def __getattr__(self, name):
        return getattr(self._d, name)

    def read(self, meas, timeout_s: float = 0.0) -> bool:
        ok = self._d.read(meas, timeout_s)
        if self.n < self.t_ns.size:
            c = self._d.counters()
            i = self.n
            self.t_ns[i] = time.perf_counter_ns()
            self.tick[i] = meas["tick"]
            self.count[i] = sum(int(c.get(k, 0)) for k in self._keys)
            self.n += 1
        return ok

    def write(self, cmd) -> None:
        self._d.write(cmd)

    def open(self) -> None:
        self._d.open()

    def close(self) -> None:
        self._d.close()

    def counters(self) -> dict:
        return self._d.counters()


def _keys_for(kind: str) -> tuple[str, ...]:
    if kind in SENSOR_KINDS or kind in CONTROLLER_KINDS:
        return tuple(f"netft_{k}" for k in _NETFT_KEYS)
    keys = tuple(f"rsi_{k}" for k in _RSI_KEYS) + ("dropped",)
    if kind == "robot_late":  # a packet answered late: the robot's own Delay count says so
        keys += ("rsi_robot_delay",)
    return keys


def _measure(res, watch: _Watch, applied: list, stop_code: int) -> dict:
    """detected, detected_after_ticks, detected_by, nan_reached_dynamics from a finished run."""
    from ..rt.log import read_log
    from ..rt.monitor import NO_ROBOT, reason_name

    out = {"detected": False, "detected_after_ticks": None, "detected_by": None}
    log = read_log(res.log_path)
    cols = log.columns
    nan = any(not np.isfinite(cols[c]).all() for c in _DYN_COLUMNS if c in cols)
    nan = nan or stop_code == 4 or not math.isfinite(res.summary.get("E_port_final_J", 0.0))
    out["nan_reached_dynamics"] = bool(nan)
    onset = next((a["onset_ns"] for a in applied if a["onset_ns"] is not None), None)
    if onset is None:
        return out
    n = watch.n
    i0 = int(np.searchsorted(watch.t_ns[:n], onset))
    if i0 >= n:
        i0 = n - 1
    # the onset on the robot's clock: the last read before it, plus the wall time since
    if i0 > 0:
        dt = res.scenario.sample_time_s
        tick0 = int(watch.tick[i0 - 1]) + int((onset - watch.t_ns[i0 - 1]) * 1e-9 / dt)
        tick0 = min(tick0, int(watch.tick[i0]))
    else:
        tick0 = int(watch.tick[i0])
    cands = []
    base = watch.count[i0 - 1] if i0 > 0 else watch.count[0]
    up = np.flatnonzero(watch.count[i0:n] > base)
    if up.size:
        cands.append((int(watch.tick[i0 + up[0]]) - tick0, "driver counter"))
    if stop_code == NO_ROBOT:  # no packet: the stop is the read timeout, on the wall clock
        dt = res.scenario.sample_time_s
        cands.append((int((watch.t_ns[n - 1] - onset) * 1e-9 / dt), reason_name(stop_code)))
    elif stop_code:
        stop_rows = np.flatnonzero(cols["cmd_stop"] == 1)
        t_stop = int(cols["meas_tick"][stop_rows[0]]) if stop_rows.size else int(watch.tick[n - 1])
        cands.append((t_stop - tick0, reason_name(stop_code)))
    bad = np.flatnonzero(~np.isfinite(cols["mea_Fx_N"]))
    if bad.size:
        cands.append((int(cols["meas_tick"][bad[0]]) - tick0, "controller (non-finite held)"))
    if cands:
        after, by = min(cands)
        out.update(detected=True, detected_after_ticks=max(int(after), 0), detected_by=by)
    return out


def run_case(
    sc: Scenario,
    kind: str,
    severity: int,
    strategy: str,
    out_dir: Path,
    *,
    port: int = 0,
    run_s: float = RUN_S,
    onset_s: float = ONSET_S,
    cycle_s: float = CYCLE_S,
    max_age_ticks: int = MAX_AGE_TICKS,
    stuck_samples: int = DEFAULT_STUCK_SAMPLES,
    lever_m: float | None = None,
    retries: int = 2,
) -> dict:
    """Run one case of the matrix and measure it (module docstring).

    A run that stopped before the fault was applied (a stall of the machine:
    robot or sensor data older than the limit), or stopped on the age of its
    data while the rig emulator itself stalled (``overruns``: its schedule
    50 ticks late; ``emulator_overruns`` in the row), did not test the fault:
    it is run again, at most ``retries`` times (``retries_used`` in the row).

    Parameters
    ----------
    sc : Scenario
    kind : str
    severity : int
    strategy : str
    out_dir : Path
        The run's folder (summary and log).
    port : int
        Emulator cases: 0 for OS-assigned ports on 127.0.0.1, or RSI on
        ``port`` and the Net F/T on ``port + 1``
        (:func:`spacehil.hw.emulator.emulated_rig`).
    run_s, onset_s : float
        Length of the run and onset of the fault [s].
    cycle_s : float
        The RSI (emulator) or SimDriver cycle [s].
    max_age_ticks : int
        The monitor's age limit of robot and sensor data [ticks].
    stuck_samples : int
        The Net F/T driver's frozen-sensor check.
    lever_m : float, optional
        See :func:`expected_action`.
    retries : int
        Runs again of a run stopped before the fault's onset.

    Returns
    -------
    dict
        A row (:data:`ROW_FIELDS`).
    """
    sc = sc.with_updates(strategy=strategy)
    exp, why = expected_action(kind, severity, sc, max_age_ticks=max_age_ticks,
                               stuck_samples=stuck_samples, cycle_s=cycle_s,
                               lever_m=lever_m)  # fmt: skip
    for attempt in range(retries + 1):
        row = _run_once(sc, kind, severity, strategy, Path(out_dir), port, run_s, onset_s,
                        cycle_s, max_age_ticks, stuck_samples)  # fmt: skip
        row["retries_used"] = attempt
        stalled = row["stop"] in _TIMING_STOPS and row.get("emulator_overruns", 0) > 0
        if row["crashed"] or row["stop"] is None or (row["applied"] and not stalled):
            break
    row["expected_action"] = exp
    row["why"] = why
    return row


def _run_once(sc, kind, severity, strategy, out_dir, port, run_s, onset_s, cycle_s,
              max_age_ticks, stuck_samples) -> dict:  # fmt: skip
    from ..rt.monitor import CHECKS
    from ..rt.runner import run_hil
    from ..rt.simdriver import SimDriver
    from ..status import STATUSES

    dt = sc.sample_time_s
    fault = Fault(kind, int(round(onset_s / dt)), severity, 0)
    path = path_of(kind)
    row = {"fault": kind, "severity": severity, "strategy": strategy, "path": path,
           "crashed": False, "nan_reached_dynamics": False, "detected": False,
           "detected_after_ticks": None, "detected_by": None, "action": None,
           "expected_action": None, "why": None, "stop": None, "applied": False}  # fmt: skip
    t0 = time.perf_counter()
    n_reads = int(run_s / cycle_s) + 2000
    limits = {"max_robot_age_ticks": max_age_ticks, "max_sensor_age_ticks": max_age_ticks}
    emu = None
    drv = None
    try:
        if path == "emulator":
            from ..hw.emulator import emulated_rig

            inj = EmulatorFaults([fault], sc)
            emu, drv = emulated_rig(sc, port=port, cycle_s=cycle_s, faults=inj)
            drv.netft.stuck_samples = stuck_samples
            emu.start(duration_s=run_s + 30.0)
        else:
            inj = SimFaults([fault], sc)
            drv = SimDriver(sc, pacing="robot", cycle_s=cycle_s, lockstep=True, tamper=inj)
        watch = _Watch(drv, _keys_for(kind), n_reads)
        res = run_hil(sc, watch, run_s, out_dir, realtime=False, quiet=True, limits=limits,
                      first_packet_timeout_s=10.0, linger_s=0.05)  # fmt: skip
        if emu is not None:
            emu.stop()
            row["emulator_overruns"] = int(emu.counters()["overruns"])
            emu = None
        code_name = res.summary["realtime"].get("safety_stop_code")
        by_name = {v[0]: k for k, v in CHECKS.items()}
        by_name.update({st.name: c for c, st in STATUSES.items()})
        code = by_name.get(code_name, 0) if code_name else 0
        row["stop"] = code_name
        row["applied"] = bool(inj.applied and inj.applied[0]["onset_ns"] is not None)
        row.update(_measure(res, watch, inj.applied, code))
        if kind == "identifier_outlier" and row["applied"]:
            row["identifier"] = _identifier_check(res, inj.applied[0]["tick"], sc)
        if code:
            row["action"] = "safe_stop"
        elif row["detected"]:
            row["action"] = "hold"
        else:
            row["action"] = "none"
    except Exception as exc:  # noqa: BLE001 - a crash is what the matrix reports
        row["crashed"] = True
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc()[-2000:]
    finally:
        drv_err, emu_err = close_rig(drv, emu)
        if drv_err:
            row.setdefault("error", drv_err)
        if emu_err:
            row["crashed"] = True
            row.setdefault("error", emu_err)
    row["wall_s"] = round(time.perf_counter() - t0, 3)
    return row


def close_rig(drv, emu) -> tuple[str | None, str | None]:
    """Close a case's driver and stop its emulator, whatever happened before.

    ``run_hil`` closes the driver once it has opened it, but not when it
    raises before (a bad limit, a pre-roll fault), and the emulated rig's RSI
    side is open from :func:`~spacehil.hw.emulator.emulated_rig` on: so the
    driver is closed here in any case (a second close is a no-op for every
    driver), else its sockets would stay bound.

    Parameters
    ----------
    drv : Driver or None
    emu : RigEmulator or None

    Returns
    -------
    (str or None, str or None)
        The driver's and the emulator's error, as ``"driver: ..."`` / ``"emulator: ..."``.
    """
    errors: list[str | None] = [None, None]
    if drv is not None:
        try:
            drv.close()
        except Exception as exc:  # noqa: BLE001 - reported by the caller
            errors[0] = f"driver: {type(exc).__name__}: {exc}"
    if emu is not None:
        try:
            emu.stop()
        except Exception as exc:  # noqa: BLE001 - reported by the caller
            errors[1] = f"emulator: {type(exc).__name__}: {exc}"
    return errors[0], errors[1]


def _identifier_check(res, tick: int, sc: Scenario) -> dict | None:
    """The identifier around an outlier: finite, bounded, its damping projected."""
    from ..rt.log import read_log

    c = read_log(res.log_path).columns
    if "k_hat_N_per_m" not in c or not np.isfinite(c["k_hat_N_per_m"]).any():
        return None  # no identifier in this strategy
    k, ch, cu = c["k_hat_N_per_m"], c["c_hat_Ns_per_m"], c["c_used_Ns_per_m"]
    i = int(np.clip(np.searchsorted(c["meas_tick"], tick) - 1, 0, k.size - 1))
    c_max = sc.compensation.identification.max_damping_Ns_per_m
    finite = bool(np.isfinite(k[i:]).all() and np.isfinite(ch[i:]).all())
    shift = float(abs(k[-1] / k[i] - 1.0)) if k[i] else math.inf
    bounded = finite and shift < 0.5 and bool(((cu >= 0) & (cu <= c_max)).all())
    return {
        "k_before_N_per_m": float(k[i]),
        "k_end_N_per_m": float(k[-1]),
        "k_shift": shift,
        "c_before_Ns_per_m": float(ch[i]),
        "c_end_Ns_per_m": float(ch[-1]),
        "finite": finite,
        "bounded": bounded,
    }


def check_rows(rows: list[dict]) -> list[str]:
    """The rows that miss the matrix's bar: crashed, NaN into the dynamics, wrong action.

    Parameters
    ----------
    rows : list of dict

    Returns
    -------
    list of str
        One line per failing row (empty: all pass).
    """
    bad = []
    for r in rows:
        why = []
        if r["crashed"]:
            why.append(f"crashed ({r.get('error')})")
        if r["nan_reached_dynamics"]:
            why.append("NaN reached the dynamics")
        if r["action"] != r["expected_action"]:
            why.append(f"action {r['action']} != expected {r['expected_action']}")
        ident = r.get("identifier")
        if ident is not None and not ident["bounded"]:
            why.append(f"the identifier diverged ({ident})")
        if why:
            bad.append(f"{r['fault']} s{r['severity']} {r['strategy']}: " + "; ".join(why))
    return bad


def run_matrix(
    scenario: Scenario | str | Path,
    out_dir: str | Path,
    *,
    kinds: tuple[str, ...] | None = None,
    severities: tuple[int, ...] = (1, 2, 3),
    strategies: tuple[str, ...] = ("paper", "none"),
    port: int = 0,
    keep_logs: bool = False,
    progress=None,
    **options,
) -> list[dict]:
    """Run the matrix and write ``out_dir/faults.json``.

    Parameters
    ----------
    scenario : Scenario or path
    out_dir : path
    kinds : tuple of str, optional
        Default all (:data:`~spacehil.faults.schedule.KINDS`).
    severities : tuple of int
    strategies : tuple of str
        With (``paper``) and without (``none``) a strategy.
    port : int
        0 (the default): OS-assigned ports for each case; else the emulator's
        RSI port on 127.0.0.1 (Net F/T on the next).
    keep_logs : bool
        Keep each case's run folder (default: removed once measured).
    progress : callable, optional
        ``progress(row)`` after each case.
    **options
        Passed to :func:`run_case`.

    Returns
    -------
    list of dict
        The rows (:data:`ROW_FIELDS`).
    """
    sc = as_scenario(scenario)
    kinds = tuple(kinds or KINDS)
    for k in kinds:
        if k not in KINDS:
            raise ValueError(f"kinds: unknown fault kind {k!r}; known: {', '.join(KINDS)}")
    for v in severities:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or not 1 <= v <= 3:
            raise ValueError(f"severities: each must be 1, 2 or 3, got {v!r}")
    from ..compensation import strategy_names
    from ..hw.emulator import check_rig_port

    for st in strategies:
        if st not in strategy_names():
            raise ValueError(
                f"strategies: {st!r} is not a known strategy; known: {', '.join(strategy_names())}"
            )
    check_rig_port(port, "port (--port)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    lever = _flange_lever_m(sc) if "robot_joint_jump" in kinds else None
    rows = []
    t0 = time.perf_counter()
    for kind in kinds:
        for sev in severities:
            for strat in strategies:
                case = out / "runs" / f"{kind}_s{sev}_{strat}"
                row = run_case(sc, kind, sev, strat, case, port=port, lever_m=lever, **options)
                rows.append(row)
                if not keep_logs:
                    shutil.rmtree(case, ignore_errors=True)
                if progress is not None:
                    progress(row)
    if not keep_logs:
        shutil.rmtree(out / "runs", ignore_errors=True)
    doc = {
        "scenario": sc.name,
        "kinds": list(kinds),
        "severities": list(severities),
        "strategies": list(strategies),
        "severity_table": {k: list(SEVERITY[k][2]) for k in kinds},
        "wall_s": round(time.perf_counter() - t0, 1),
        "failures": check_rows(rows),
        "rows": rows,
    }
    (out / "faults.json").write_text(json.dumps(doc, indent=2, default=str))
    return rows


# the kinds by group, for the CLI's help and the README
GROUPS = {
    "sensor": SENSOR_KINDS,
    "robot": ROBOT_KINDS,
    "motion": MOTION_KINDS,
    "controller": CONTROLLER_KINDS,
}


def print_table(rows: list[dict], console) -> None:
    """Print the matrix as a rich table (one line per case).

    Parameters
    ----------
    rows : list of dict
    console : rich.console.Console
    """
    from rich.markup import escape
    from rich.table import Table

    table = Table(title="fault matrix", show_lines=False)
    for name in ("fault", "sev", "strategy", "path", "crashed", "NaN->dyn", "detected",
                 "after [ticks]", "by", "action", "expected"):  # fmt: skip
        table.add_column(escape(name), justify="left" if name in ("fault", "by") else "right")
    for r in rows:
        ok = r["action"] == r["expected_action"] and not r["crashed"]
        ok = ok and not r["nan_reached_dynamics"]
        mark = "" if ok else "[red]"
        after = r["detected_after_ticks"]
        table.add_row(
            escape(r["fault"]), str(r["severity"]), r["strategy"], r["path"],
            str(r["crashed"]).lower(), str(r["nan_reached_dynamics"]).lower(),
            str(r["detected"]).lower(), "-" if after is None else str(after),
            escape(r["detected_by"] or "-"), f"{mark}{r['action']}", r["expected_action"],
        )  # fmt: skip
    console.print(table)
