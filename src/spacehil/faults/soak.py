"""The soak: the rig emulator against the real-time runner on 127.0.0.1 for an hour, with faults.

:func:`run_soak` runs the runner (:func:`spacehil.rt.runner.run_hil`, the
real drivers of :func:`~spacehil.rt.runner.rig_driver`) against a
:class:`~spacehil.hw.emulator.RigEmulator` in the same process, RSI
robot-paced at ``cycle_s`` (4 ms by default: KUKA's IPO_FAST; the controller
ticks and the Net F/T streams at 1 kHz), and injects one fault drawn at
random (seeded; kind among all, severity 1..3) every ``every_s``, half-way
through each period. Before each segment the process's objects are
collected and frozen (``gc.freeze``) while the emulator is not running yet:
the runner's realtime set-up collects them too, and in one process that
full collection (tens of ms) stalled the emulator's first cycles
(``STALE_SENSOR`` at the first tick).

The soak runs in **segments** of at most ``segment_s`` (default five
minutes: each a new emulator and a new runner run in the same process, so
that a segment's per-cycle arrays and log stay bounded). A fault that ends
in a safe stop ends its segment early; the next segment starts at once and
the soak goes on until ``duration_s``. Every segment's log is checked for
non-finite values in the dynamics columns (batch by batch) and removed.

Recorded (``soak.json``):

* resident memory (``VmRSS`` of ``/proc/self/status``) at the start, after
  the first segment (warm: compiled kernels loaded) and every minute; the
  growth is the end's less the warm value;
* per minute: the receive-to-reply latency of the runner's cycles (p50,
  p99, p99.9, max), the replies later than the cycle, the emulator's
  facility-tick lateness (per segment);
* every fault: its kind, severity, onset, the segment's outcome after it
  (``safe_stop`` with the stop's code, or ``went_on``), the policy's action
  (:func:`spacehil.faults.matrix.expected_action`) and whether it was
  handled. **Unhandled**: the runner or the emulator raised, or a NaN
  reached the dynamics. Stops that no fault explains (a stall of the VM:
  robot or sensor data older than the limit) are counted apart, with those
  of segments where the emulator itself stalled (its ``overruns``).

Not real-time code around the segments.
"""

from __future__ import annotations

import gc
import json
import math
import shutil
import threading
import time
from pathlib import Path

import numpy as np

from ..config import Scenario, as_scenario
from ..errors import ConfigError
from .inject import EmulatorFaults
from .matrix import (
    _DYN_COLUMNS,
    CYCLE_S,
    DEFAULT_STUCK_SAMPLES,
    MAX_AGE_TICKS,
    _flange_lever_m,
    close_rig,
    expected_action,
)
from .schedule import EMULATOR_KINDS, MIN_EVERY_S, Fault

__all__ = ["rss_bytes", "run_soak", "check_soak_parameters", "print_summary"]


def _minute_stats(minute: int, chunks: list, cycle_s: float) -> dict:
    """One minute's receive-to-reply statistics from its cycles' latencies [ns]."""
    lat = np.concatenate(chunks)
    return {
        "minute": minute,
        "reply_latency_us": _stats_us(lat),
        "late_replies": int((lat > cycle_s * 1e9).sum()),
    }


def rss_bytes() -> int:
    """Resident memory of this process [bytes] (``VmRSS``; 0 where unavailable).

    Returns
    -------
    int
    """
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        import resource

        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024
    except (ImportError, OSError):
        return 0


def _stats_us(x_ns: np.ndarray) -> dict | None:
    if x_ns.size == 0:
        return None
    us = x_ns.astype(np.float64) * 1e-3
    p50, p99, p999 = np.percentile(us, [50.0, 99.0, 99.9])
    return {
        "p50": float(p50),
        "p99": float(p99),
        "p999": float(p999),
        "max": float(us.max()),
        "n": int(us.size),
    }


def _scan_log(path: Path) -> tuple[bool, int | None]:
    """A HIL log, batch by batch: any non-finite dynamics value; the last row's receive time."""
    import pyarrow as pa

    if not path.is_file():
        return False, None
    bad = False
    last = None
    with open(path, "rb") as f:
        try:
            reader = pa.ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError):
            return False, None
        names = [c for c in _DYN_COLUMNS if c in reader.schema.names]
        for _ in range(10**9):
            try:
                batch = reader.read_next_batch()
            except StopIteration:
                break
            except (pa.ArrowInvalid, OSError):  # a truncated tail
                break
            for c in names:
                a = batch.column(c).to_numpy(zero_copy_only=False)
                if not np.isfinite(a).all():
                    bad = True
            if batch.num_rows:
                last = int(batch.column("rt_recv_ns")[batch.num_rows - 1].as_py())
    return bad, last


class _MemorySampler(threading.Thread):
    """Samples the resident memory every ``period_s`` (a daemon thread)."""

    def __init__(self, t0: float, period_s: float = 60.0):
        super().__init__(name="soak-rss", daemon=True)
        self.t0 = t0
        self.period_s = period_s
        self.samples: list[tuple[float, int]] = []
        self._stop_evt = threading.Event()

    def run(self) -> None:
        for _ in range(10**9):
            self.samples.append((time.perf_counter() - self.t0, rss_bytes()))
            if self._stop_evt.wait(self.period_s):
                return

    def stop(self) -> None:
        self._stop_evt.set()
        self.join(timeout=2.0)


def check_soak_parameters(
    sc: Scenario, duration_s: float, every_s: float, segment_s: float, cycle_s: float
) -> None:
    """Refuse a soak's bad parameters up front, naming the option (``spacehil soak``'s).

    Parameters
    ----------
    sc : Scenario
        Its sample time (the cycle is a whole number of samples).
    duration_s, every_s, segment_s, cycle_s : float
        :func:`run_soak`'s.

    Raises
    ------
    ConfigError
        ``duration_s (--duration): must be > 0 ...``, and so on.
    """

    def bad(name: str, opt: str, why: str, v) -> ConfigError:
        return ConfigError(f"{name} ({opt}): {why}, got {v!r}")

    for name, opt, v in (("duration_s", "--duration", duration_s),
                         ("every_s", "--every", every_s),
                         ("segment_s", "--segment", segment_s)):  # fmt: skip
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise bad(name, opt, "must be a finite number", v)
    if duration_s <= 0:
        raise bad("duration_s", "--duration", "must be > 0 s", duration_s)
    if every_s < MIN_EVERY_S:
        raise bad("every_s", "--every", f"must be >= {MIN_EVERY_S:g} s", every_s)
    if segment_s < every_s:
        raise bad("segment_s", "--segment", f"must be >= every_s ({every_s:g} s)", segment_s)
    dt = sc.sample_time_s
    if isinstance(cycle_s, bool) or not isinstance(cycle_s, (int, float)):
        raise bad("cycle_s", "--cycle-ms", "must be a number", cycle_s)
    n = cycle_s / dt if math.isfinite(cycle_s) else 0.0
    if not (n >= 1 and abs(n - round(n)) <= 1e-6):
        raise ConfigError(
            f"cycle_s (--cycle-ms): must be a whole number (>= 1) of samples of "
            f"{dt * 1e3:g} ms, got {cycle_s * 1e3:g} ms"
        )


def run_soak(
    scenario: Scenario | str | Path,
    duration_s: float = 3600.0,
    out_dir: str | Path = "out/soak",
    *,
    every_s: float = 60.0,
    segment_s: float = 300.0,
    cycle_s: float = CYCLE_S,
    strategy: str = "paper",
    max_age_ticks: int = MAX_AGE_TICKS,
    seed: int = 1,
    port: int = 0,
    kinds: tuple[str, ...] = EMULATOR_KINDS,
    stuck_samples: int = DEFAULT_STUCK_SAMPLES,
    realtime: bool = True,
    cpu: int | None = -1,
    fifo_priority: int | None = 50,
    pause_s: float = 0.5,
    attribute_s: float = 5.0,
    progress=None,
) -> dict:
    """Run the soak and write ``out_dir/soak.json`` (module docstring).

    Parameters
    ----------
    scenario : Scenario or path
    duration_s : float
        Length of the soak [s] (wall clock).
    out_dir : path
    every_s : float
        One fault every this long [s], half-way through each period.
    segment_s : float
        Longest segment [s] (a whole number of ``every_s`` is best).
    cycle_s : float
        RSI cycle [s].
    strategy : str
    seed : int
        Seed of the fault draws.
    port : int
        0 (the default): OS-assigned ports on 127.0.0.1 for each segment;
        ``N``: RSI on 127.0.0.1:``N``, Net F/T on ``N + 1``
        (:func:`spacehil.hw.emulator.emulated_rig`).
    kinds : tuple of str
        The kinds drawn.
    max_age_ticks : int
        The monitor's age limit of robot and sensor data [ticks].
    stuck_samples : int
        The Net F/T driver's frozen-sensor check.
    realtime : bool
        Ask the runner for SCHED_FIFO, affinity, mlockall, frozen gc.
    cpu : int or None
        The runner's CPU (-1, the default: not pinned, as the emulator's
        thread shares the process; None: the runner's default, the last CPU).
    fifo_priority : int or None
        The runner's SCHED_FIFO priority (None: the default scheduler).
    pause_s : float
        Pause between two segments [s].
    attribute_s : float
        A stop is the fault's if it comes at most this long after the onset
        [s] (a bias drifting to the force limit takes 0.5 s; a flipped sign
        0.3 s); a later stop is one no fault explains.
    progress : callable, optional
        ``progress(line)`` once per segment.

    Returns
    -------
    dict
        The report (also ``soak.json``).

    Raises
    ------
    ConfigError
        A bad parameter (:func:`check_soak_parameters`), or a configuration
        the emulator or the drivers refuse before a segment's run starts: the
        soak ends there (it is not counted as an unhandled fault).
    """
    from ..hw.emulator import check_rig_port, emulated_rig
    from ..rt.runner import run_hil

    sc = as_scenario(scenario)
    check_soak_parameters(sc, duration_s, every_s, segment_s, cycle_s)
    check_rig_port(port, "port (--port)")
    sc = sc.with_updates(strategy=strategy, duration_s=max(sc.duration_s, segment_s + 1.0))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    dt = sc.sample_time_s
    rng = np.random.default_rng(seed)
    lever = _flange_lever_m(sc)
    limits = {"max_robot_age_ticks": max_age_ticks, "max_sensor_age_ticks": max_age_ticks}
    t0 = time.perf_counter()
    rss0 = rss_bytes()
    mem = _MemorySampler(t0, period_s=min(60.0, every_s))
    mem.start()
    minutes: dict[int, list] = {}  # the cycle latencies of minutes not complete yet
    per_minute: list[dict] = []
    segments, fault_rows = [], []
    unhandled = 0
    rss_warm = None
    config_error = None
    seg = 0
    for _ in range(10**6):
        elapsed = time.perf_counter() - t0
        left = duration_s - elapsed
        if left < min(2.0, duration_s / 2):
            break
        seg_len = min(segment_s, left)
        n_f = max(0, int((seg_len - every_s / 2) // every_s) + 1)
        faults = []
        for i in range(n_f):
            kind = kinds[int(rng.integers(len(kinds)))]
            sev = int(rng.integers(1, 4))
            faults.append(Fault(kind, int(round((every_s / 2 + i * every_s) / dt)), sev, 0))
        inj = EmulatorFaults(faults, sc)
        seg_dir = out / f"segment_{seg:03d}"
        rec = {"segment": seg, "start_s": round(elapsed, 3), "planned_s": seg_len}
        emu = None
        drv = None
        res = None
        hil = False  # whether run_hil was reached (a ValueError before it is the configuration's)
        t_return = None
        t_seg = time.perf_counter()
        try:
            emu, drv = emulated_rig(sc, port=port, cycle_s=cycle_s, faults=inj)
            # the runner's realtime set-up collects the garbage before freezing it: done
            # here, before the emulator's thread runs, so that it does not stall that thread
            gc.collect()
            gc.freeze()
            drv.netft.stuck_samples = stuck_samples
            emu.start(duration_s=seg_len + 60.0)
            hil = True
            res = run_hil(sc, drv, seg_len, seg_dir, realtime=realtime, quiet=True,
                          first_packet_timeout_s=10.0, limits=limits, cpu=cpu,
                          fifo_priority=fifo_priority)  # fmt: skip
            t_return = time.perf_counter() - t0
        except Exception as exc:  # noqa: BLE001 - an unhandled fault: reported
            rec["error"] = f"{type(exc).__name__}: {exc}"
            if isinstance(exc, ValueError) and not hil:  # the configuration's: the soak ends
                config_error = exc
        finally:
            for err in close_rig(drv, emu):
                if err:
                    rec.setdefault("error", err)
            gc.unfreeze()  # the segment's freeze (the runner's, when realtime, is undone by it)
        if config_error is not None:
            mem.stop()
            raise config_error
        rec["wall_s"] = round(time.perf_counter() - t_seg, 3)
        stop_code = None
        nan = False
        if res is not None:
            rt = res.summary["realtime"]
            stop_code = rt.get("safety_stop_code")
            nan, last_ns = _scan_log(res.log_path)
            rec["last_cycle_s"] = None if last_ns is None else round(last_ns * 1e-9 - t0, 3)
            nan = nan or res.summary.get("status", "").startswith("non-finite")
            nan = nan or not math.isfinite(res.summary.get("E_port_final_J", 0.0))
            lat = np.asarray(res.cycle_latency_ns)
            # per minute of the soak: cycle i of the segment is at about i * cycle_s
            t_c = (t_seg - t0) + np.arange(lat.size) * cycle_s
            mins = (t_c // 60.0).astype(np.int64)
            for m in np.unique(mins):
                minutes.setdefault(int(m), []).append(lat[mins == m])
            # the minutes before this one are complete (later segments start later):
            # their statistics now, their samples dropped (memory stays flat for the hour)
            now_min = int((time.perf_counter() - t0) // 60.0)
            for m in [m for m in minutes if m < now_min]:
                per_minute.append(_minute_stats(m, minutes.pop(m), cycle_s))
            rec.update(
                stop=stop_code,
                stop_tick=rt.get("stop_tick"),
                ticks=res.summary["ticks"],
                cycles=rt["cycles"],
                late_replies=rt["late_replies"],
                missed_packets=rt["missed_packets"],
                reply_latency_us=rt["reply_latency_us"],
                os_message=rt.get("os_message"),
                emulator_tick_late_us=_lat_dict(emu.latency()["tick_late_us"]) if emu else None,
                emulator_state=emu.state if emu else None,
                emulator_overruns=int(emu.counters()["overruns"]) if emu else None,
                counters=res.summary["driver"]["counters"],
            )
        rec["nan_reached_dynamics"] = bool(nan)
        # each fault: what followed it; a stop is the latest fault's before it (wall clock)
        applied = [a for a in inj.applied if a["onset_ns"] is not None]
        stop_s = t_return if stop_code else None  # the stop is before run_hil returned
        culprit = None
        if stop_s is not None:  # the latest fault at most attribute_s before the stop
            before = [
                j
                for j, a in enumerate(applied)
                if 0.0 <= stop_s - (a["onset_ns"] * 1e-9 - t0) <= attribute_s
            ]
            culprit = before[-1] if before else None
        handled = "error" not in rec and not nan
        for j, a in enumerate(applied):
            exp, why = expected_action(a["kind"], a["severity"], sc, cycle_s=cycle_s,
                                       max_age_ticks=max_age_ticks,
                                       stuck_samples=stuck_samples, lever_m=lever)  # fmt: skip
            outcome = f"safe_stop ({stop_code})" if j == culprit else "went_on"
            fault_rows.append(
                {
                    "segment": seg,
                    "kind": a["kind"],
                    "severity": a["severity"],
                    "onset_s": round(a["onset_ns"] * 1e-9 - t0, 3),
                    "outcome": outcome,
                    "expected_action": exp,
                    "as_expected": (exp == "safe_stop") == (j == culprit),
                    "why": why,
                    "handled": handled,
                }
            )
            unhandled += 0 if handled else 1
        if not handled and not applied:
            unhandled += 1  # an exception or NaN with no fault applied: still unhandled
        rec["faults"] = len(applied)
        rec["stopped_without_fault"] = bool(stop_code) and culprit is None
        segments.append(rec)
        if rss_warm is None:
            rss_warm = rss_bytes()
        shutil.rmtree(seg_dir, ignore_errors=True)
        if progress is not None:
            lat = rec.get("reply_latency_us") or {}
            progress(
                f"segment {seg}: {rec['wall_s']:.1f} s, {len(applied)} faults, stop "
                f"{stop_code or 'none'}, p99.9 {lat.get('p999', float('nan')):.0f} µs, "
                f"RSS {rss_bytes() / 2**20:.1f} MiB" + (f", ERROR {rec['error']}" if "error"
                                                         in rec else "")
            )  # fmt: skip
        seg += 1
        if stop_code == "INTERRUPTED":
            break
        time.sleep(pause_s)  # the last segment's sockets and threads are gone
    mem.stop()
    rss_end = rss_bytes()
    for m in sorted(minutes):
        per_minute.append(_minute_stats(m, minutes.pop(m), cycle_s))
    per_minute.sort(key=lambda x: x["minute"])
    stops = [s for s in segments if s.get("stop")]
    report = {
        "scenario": sc.name,
        "strategy": strategy,
        "duration_s": round(time.perf_counter() - t0, 1),
        "requested_duration_s": duration_s,
        "cycle_s": cycle_s,
        "max_age_ticks": max_age_ticks,
        "every_s": every_s,
        "segment_s": segment_s,
        "seed": seed,
        "attribute_s": attribute_s,
        "rss_start_MiB": rss0 / 2**20,
        "rss_warm_MiB": (rss_warm or rss0) / 2**20,
        "rss_end_MiB": rss_end / 2**20,
        "rss_growth_MiB": (rss_end - (rss_warm or rss0)) / 2**20,
        "rss_samples": [{"t_s": round(t, 1), "MiB": r / 2**20} for t, r in mem.samples],
        "segments_run": len(segments),
        "safe_stop_segments": len(stops),
        "stops_without_fault": sum(1 for s in segments if s.get("stopped_without_fault")),
        "stops_without_fault_emulator_stalled": sum(
            1 for s in segments if s.get("stopped_without_fault") and s.get("emulator_overruns")
        ),
        "faults_injected": len(fault_rows),
        "faults_handled": sum(1 for f in fault_rows if f["handled"]),
        "faults_not_as_expected": sum(1 for f in fault_rows if not f["as_expected"]),
        "unhandled_faults": unhandled,
        "faults_by_outcome": _count(fault_rows),
        "per_minute": per_minute,
        "segments": segments,
        "faults": fault_rows,
    }
    (out / "soak.json").write_text(json.dumps(report, indent=2, default=str))
    return report


def _lat_dict(st) -> dict | None:
    if st is None:
        return None
    return {"p50": st.p50, "p99": st.p99, "p999": st.p99_9, "max": st.max, "n": st.n}


def _count(rows: list[dict]) -> dict:
    out: dict[str, int] = {}
    for r in rows:
        key = f"{r['kind']} -> {r['outcome'].split(' ')[0]}"
        out[key] = out.get(key, 0) + 1
    return dict(sorted(out.items()))


def print_summary(report: dict, console) -> None:
    """Print a soak report: memory, per-minute latency, faults.

    Parameters
    ----------
    report : dict
        What :func:`run_soak` returned.
    console : rich.console.Console
    """
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"soak per minute (RSI cycle {report['cycle_s'] * 1e3:g} ms)")
    for name in ("minute", "cycles", "p50 [µs]", "p99 [µs]", "p99.9 [µs]", "max [µs]", "late"):
        table.add_column(escape(name), justify="right")
    for m in report["per_minute"]:
        s = m["reply_latency_us"] or {}
        table.add_row(
            str(m["minute"]), str(s.get("n", 0)), f"{s.get('p50', math.nan):.0f}",
            f"{s.get('p99', math.nan):.0f}", f"{s.get('p999', math.nan):.0f}",
            f"{s.get('max', math.nan):.0f}", str(m["late_replies"]),
        )  # fmt: skip
    console.print(table)
    console.print(
        f"soak {report['duration_s']:.0f} s: {report['segments_run']} segments, "
        f"{report['safe_stop_segments']} ended in a safe stop "
        f"({report['stops_without_fault']} without a fault); {report['faults_injected']} "
        f"faults injected, {report['faults_handled']} handled "
        f"({report['faults_not_as_expected']} not as the policy expects), "
        f"{report['unhandled_faults']} unhandled; RSS start {report['rss_start_MiB']:.1f} MiB, "
        f"warm {report['rss_warm_MiB']:.1f} MiB, end {report['rss_end_MiB']:.1f} MiB "
        f"(growth {report['rss_growth_MiB']:+.2f} MiB)"
    )
