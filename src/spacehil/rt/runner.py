"""The real-time runner: a scenario's controller against a rig (or the SimDriver) on the wall clock.

``run_hil(scenario, driver, duration_s, out_dir)`` runs the very
:func:`~spacehil.controller.controller_tick` of the offline runs (called
through its compiled entry, :mod:`spacehil.rt.fastcall`) between a driver's
``read`` and ``write`` (:class:`~spacehil.hw.base.Driver`), and writes
``summary.json`` and the crash-safe log (:mod:`spacehil.rt.log`) to
``out_dir``.

One cycle, in both pacings:

1. ``driver.read(meas)``; the receive time is taken when it returns;
2. the runner's monitor (:func:`spacehil.rt.monitor.check_measurement`:
   ages, non-finite values, joint and rail limits; Ctrl-C);
3. the cycle's ticks (``ticks_per_cycle = cycle_s / sample_time_s``), per pacing below;
4. the post-tick check (measured tool speed, :func:`~spacehil.rt.monitor.check_tool_speed`);
5. ``driver.write(cmd)``: the command of the tick the robot takes, or on any breach (the
   monitor's, the controller's own force/speed stop, a fault) a stop that
   holds the joint targets last sent, within the cycle; the reason is
   latched, logged (``cmd_stop``, ``cmd_reason``) and in the summary. After
   a stop the runner keeps answering with the stop for ``linger_s`` (RSI
   wants an answer every cycle) and ends.

Pacing (who owns the clock, ``driver.pacing``):

* **robot-paced** (KUKA RSI): ``read`` blocks until the robot's packet of
  tick ``n`` (its IPOC, :meth:`~spacehil.hw.kuka_rsi.RsiDriver.tick_of`).
  The cycle then runs the ticks since the last packet, ``n - 3 .. n - 1``
  at 4 ms and 1 ms ticks (after a missed packet, all the robot's clock
  advanced, up to four cycles' worth), then tick ``n`` itself, and answers
  with tick ``n``'s command: the very command an offline run with
  ``robot.command_period_s = cycle_s`` lets its robot take at tick ``n``
  (:func:`spacehil.facility.sim.facility_write`). The ticks since the
  last packet are computed once it is in, each on its own measurement
  (:func:`_cycle_measurements`): the sensor's own sample of that tick
  (``driver.fill_sensor_history``: the Net F/T streams at 1 kHz,
  :meth:`~spacehil.hw.ati_netft.NetFtDriver.fill_history`), and the
  joints the robot reported at ``n - 4`` and ``n`` (and ``n - 8``)
  interpolated to that tick on the parabola through them, with its slope
  as the rates (RSI reports no rates; tick ``n`` gets the slope at its
  end: causal) and ``robot_age`` the ticks since the last report. Nothing
  is extrapolated, nothing of the rig's truth is used: only the reports.
  Modelling choice (the robot's side, :func:`spacehil.hw.emulator.rsi_robot_delay`):
  ``robot.transport_delay_s`` is the delay from the report to the robot
  following the command computed on it, RSI's wait for the next cycle
  boundary included, as the offline facility and ``identify-delay`` see it.
  What an RSI controller cannot have is the joints between two reports:
  the offline controller sees the robot's every tick; the runner's
  interpolation is smooth, as the robot is when it ramps each correction
  over the cycle (``robot.interpolation = "linear"``, the default, a KUKA's
  fine interpolation; with ``"hold"`` a staircase through the servo lag
  leaves a ripple of a few µm within the cycle that it misses). The
  reply is written as soon as tick ``n`` is done, and the
  receive-to-reply latency is measured every cycle (the reply must leave
  well inside the cycle; over the cycle it is counted late);
* **clock-paced**: the runner keeps absolute deadlines ``t0 + i cycle_s``
  (:func:`spacehil.rt.pacing.wait_until`: sleep, then a busy-wait tail of
  ``spin_margin_us``), reads at once, and writes the command of every tick
  ``k`` with ``k % m == 0``, ``m = robot.command_period_s / sample_time_s``
  (the robot's own period, default every tick; the ticks the offline
  facility samples the command at), after the cycle that holds it; the
  sensor is read every cycle.
  A late cycle runs at once (catch-up): controller time stays on the wall
  clock, and the lateness of every cycle is measured. The packet's
  measurement feeds the cycle's first tick; the following ticks reuse it
  with the ages growing by one per tick (the joints are not extrapolated).
  A driver that reports no joint rates gets the runner's: the difference
  of successive fresh robot samples over their tick distance, kept while
  the robot data is stale, so the reused ticks do not see a zero rate and
  then a jump.

Around the loop, where the OS allows it: ``SCHED_FIFO``, CPU affinity,
``mlockall``, ``gc.freeze`` + ``gc.disable`` (:class:`~spacehil.rt.pacing.RealtimeSetup`;
refusals are listed, never fatal).

The controller's initial state is the offline run's: the scenario's
pre-roll computed on a simulated facility (the robot in steady free flight
at ``t = 0``). A rig must be brought to that motion by its driver or the
test procedure (not done here: see the report of issue 11).

Not real-time code itself around the loop (building, statistics, files);
the loop allocates nothing but small Python ints and the log's extra
buffers if its writer falls behind (counted).
"""

from __future__ import annotations

import json
import math
import signal
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from .._jit import kernel
from ..boundary import RATES_VALID, ROBOT_VALID, SENSOR_VALID, Command, Measurement
from ..config import Scenario, as_scenario
from ..errors import ConfigError, RunFault
from ..hw.base import CLOCK_PACED, ROBOT_PACED
from ..logcols import col
from ..loop import build_sim, kernels, preroll
from ..session import preroll_ticks
from ..status import is_fault, is_safety_stop
from .fastcall import entry_point
from .log import LOG_NAME, RT_INT_COLUMNS, HilLogWriter
from .monitor import (
    DRIVER_ERROR,
    INTERRUPTED,
    NO_ROBOT,
    OPERATOR_STOP,
    MonitorLimits,
    check_measurement,
    check_tool_speed,
    reason_message,
    reason_name,
)
from .pacing import DEFAULT_SPIN_MARGIN_NS, RealtimeSetup, wait_until
from .simdriver import SimDriver
from .timing import latency_stats

__all__ = [
    "HilResult",
    "run_hil",
    "rig_driver",
    "parse_address",
]

_I = {name: k for k, (name, _, _) in enumerate(RT_INT_COLUMNS)}

#: Robot-paced: the most cycles of ticks one packet runs (after missed packets).
_CATCH_UP_CYCLES = 4


@dataclass
class HilResult:
    """What a real-time run produced.

    Attributes
    ----------
    scenario : Scenario
    summary : dict
        The content of ``summary.json`` (``realtime`` holds the timing).
    out_dir : Path
    log_path : Path
        The Arrow IPC log (:func:`spacehil.rt.log.read_log`).
    cycle_latency_ns : ndarray
        Receive-to-reply latency of every cycle [ns].
    """

    scenario: Scenario
    summary: dict[str, Any]
    out_dir: Path
    log_path: Path
    cycle_latency_ns: np.ndarray = field(default=None, repr=False)


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``"HOST:PORT"`` (or ``":PORT"``, ``"PORT"``) -> ``(host, port)``.

    :func:`spacehil.hw.net.parse_address` (the drivers' and the emulator's),
    taking a port alone as well, and raising a ``ConfigError``.

    Parameters
    ----------
    text : str
    default_host : str
        Where no host is given.

    Returns
    -------
    tuple of (str, int)

    Raises
    ------
    spacehil.errors.ConfigError
        For anything else.
    """
    from ..hw.net import parse_address as parse_host_port

    try:
        return parse_host_port(text, default_host, bare_port=True)
    except ValueError as exc:
        raise ConfigError(str(exc)) from None


def rig_driver(scenario: Scenario, rsi_bind: str | None, netft: str | None, **options):
    """The real rig's driver: KUKA RSI and ATI Net F/T (:func:`spacehil.hw.rig.make_driver`).

    Parameters
    ----------
    scenario : Scenario
    rsi_bind : str or None
        ``HOST:PORT`` the RSI server binds (the robot controller is the client;
        default ``127.0.0.1:59152``).
    netft : str or None
        ``HOST:PORT`` of the Net F/T sensor (default ``127.0.0.1:49152``).
    **options
        Passed on to :func:`~spacehil.hw.rig.make_driver` (its keywords, or
        fields of :class:`~spacehil.hw.kuka_rsi.RsiConfig`).

    Returns
    -------
    spacehil.hw.rig.RigDriver
        Built, not opened: :func:`run_hil` opens it.

    Raises
    ------
    spacehil.errors.ConfigError
        When an address is not ``HOST:PORT`` with a port in 0..65535 (the
        message names the command line's option).
    """
    from ..hw.rig import make_driver

    try:
        rsi = parse_address(rsi_bind) if rsi_bind else None
    except ConfigError as exc:
        raise ConfigError(f"--rsi-bind: {exc}") from None
    try:
        ft = parse_address(netft) if netft else None
    except ConfigError as exc:
        raise ConfigError(f"--netft: {exc}") from None
    return make_driver(scenario, rsi_bind=rsi, netft=ft, **options)


@kernel
def _runner_rates(MEAS, q_last, qd_last, last_tick, dt):
    """Rates for a driver that reports none: difference of successive fresh robot samples.

    Sets ``RATES_VALID``; a stale sample keeps the last rates; the first gives zero.
    """
    m = MEAS[0]
    if m.status & RATES_VALID:
        return
    if m.robot_age == 0 and m.tick != last_tick[0]:
        if last_tick[0] >= 0 and m.tick > last_tick[0]:
            inv = 1.0 / ((m.tick - last_tick[0]) * dt)
            for j in range(7):
                qd_last[j] = (m.q[j] - q_last[j]) * inv
        else:
            for j in range(7):
                qd_last[j] = 0.0
        for j in range(7):
            q_last[j] = m.q[j]
        last_tick[0] = m.tick
    for j in range(7):
        m.qd[j] = qd_last[j]
    m.status = m.status | RATES_VALID


@kernel
def _report_at(qh, th, nh, x, dt, j, want_rate):
    """Joint ``j`` (or its rate) at tick ``x`` from the last robot reports (``nh`` of them).

    One report: held (rate 0); two: the line through them; three: the
    parabola through them (Lagrange). ``x`` at or before the newest report.
    """
    if nh == 1:
        return 0.0 if want_rate else qh[0, j]
    if nh == 2:
        slope = (qh[0, j] - qh[1, j]) / (th[0] - th[1])
        return slope / dt if want_rate else qh[1, j] + slope * (x - th[1])
    x0, x1, x2 = th[0], th[1], th[2]
    d0 = (x0 - x1) * (x0 - x2)
    d1 = (x1 - x0) * (x1 - x2)
    d2 = (x2 - x0) * (x2 - x1)
    if want_rate:
        v = (qh[0, j] * ((x - x1) + (x - x2)) / d0 + qh[1, j] * ((x - x0) + (x - x2)) / d1
             + qh[2, j] * ((x - x0) + (x - x1)) / d2)  # fmt: skip
        return v / dt
    return (qh[0, j] * (x - x1) * (x - x2) / d0 + qh[1, j] * (x - x0) * (x - x2) / d1
            + qh[2, j] * (x - x0) * (x - x1) / d2)  # fmt: skip


@kernel
def _cycle_measurements(MEAS, SEQ, qh, th, nh, w_prev, sage_prev, H_W, H_AGE, n_hist, k_fill, dt):
    """Robot-paced: the measurement of each tick of a cycle into ``SEQ[0 .. k_fill]``.

    ``SEQ[k_fill]`` is the packet's own (``MEAS[0]``): its joints; its rates
    the driver's, or (RSI reports none) the derivative at the packet of the
    parabola through the last three robot reports (``qh``, ``th``: joints
    and ticks, newest first; a line through two; causal). The ``k_fill``
    ticks before it (since the last packet) get the joints and rates of that
    curve at their ticks (the reports bracket them: interpolation, not
    extrapolation) and ``robot_age`` the ticks since the last report; the
    sensor's own sample of that tick, ``H_W[b]``/``H_AGE[b]`` for ``b + 1``
    ticks back (rows below ``n_hist``), else the tick before's held with its
    age grown. Then ``w_prev`` and ``sage_prev`` become the packet's.
    """
    m = MEAS[0]
    if nh[0] > 0 and m.tick <= th[0]:  # not newer than the last report: start again
        nh[0] = 0
    for r in range(2, 0, -1):
        th[r] = th[r - 1]
        for j in range(7):
            qh[r, j] = qh[r - 1, j]
    th[0] = m.tick
    for j in range(7):
        qh[0, j] = m.q[j]
    if nh[0] < 3:
        nh[0] += 1
    n = nh[0]
    own = (m.status & RATES_VALID) != 0
    for i in range(k_fill + 1):
        s = SEQ[i]
        back = k_fill - i
        x = m.tick - back
        s.tick = x
        for j in range(7):
            if back == 0:
                s.q[j] = m.q[j]
                s.qd[j] = m.qd[j] if own else _report_at(qh, th, n, x, dt, j, True)
            else:
                s.q[j] = _report_at(qh, th, n, x, dt, j, False)
                s.qd[j] = _report_at(qh, th, n, x, dt, j, True)
        for j in range(6):
            s.wrench[j] = m.wrench[j]
        s.robot_age = m.robot_age
        s.sensor_age = m.sensor_age
        s.status = m.status | RATES_VALID
    for i in range(k_fill):
        s = SEQ[i]
        s.robot_age = i + 1
        st = (m.status | RATES_VALID) & ~(ROBOT_VALID | SENSOR_VALID)
        b = k_fill - i - 1
        if b < n_hist:
            for j in range(6):
                s.wrench[j] = H_W[b, j]
            s.sensor_age = H_AGE[b]
            st = st | SENSOR_VALID
        elif i == 0:
            for j in range(6):
                s.wrench[j] = w_prev[j]
            s.sensor_age = sage_prev[0] + 1
        else:
            p = SEQ[i - 1]
            for j in range(6):
                s.wrench[j] = p.wrench[j]
            s.sensor_age = p.sensor_age + 1
        s.status = st
    for j in range(6):
        w_prev[j] = m.wrench[j]
    sage_prev[0] = m.sensor_age


def _stats_us(ns) -> dict | None:
    x = np.asarray(ns, dtype=np.float64)
    if x.size == 0:
        return None
    s = latency_stats(x * 1e-3)
    return {
        "p50": s.p50,
        "p99": s.p99,
        "p999": s.p99_9,
        "max": s.max,
        "min": s.min,
        "mean": s.mean,
        "n": s.n,
    }


class _Interrupt:
    """SIGINT sets a flag the loop reads at its next cycle (main thread only)."""

    def __init__(self):
        self.flag = False
        self._old = None

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)

    def _handler(self, signum, frame) -> None:
        self.flag = True

    def restore(self) -> None:
        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None


def _check_run_arguments(duration_s, dt: float, **non_negative) -> None:
    """Refuse a run length that is not a finite number of at least one tick (None: the
    scenario's) and a margin, period or timeout that is not a finite number >= 0."""

    def number(v) -> bool:
        return not isinstance(v, bool) and isinstance(v, int | float) and math.isfinite(v)

    if duration_s is not None and not (number(duration_s) and round(duration_s / dt) >= 1):
        raise ConfigError(
            f"duration_s: must be a finite number of at least one tick ({dt:g} s), "
            f"got {duration_s!r}"
        )
    if duration_s is not None and duration_s / dt > 2**31:
        raise ConfigError(f"duration_s: {duration_s:g} s is too many ticks of {dt:g} s")
    for name, v in non_negative.items():
        if not (number(v) and v >= 0):
            raise ConfigError(f"{name}: must be a finite number >= 0, got {v!r}")


def run_hil(
    scenario: Scenario | str | Path,
    driver=None,
    duration_s: float | None = None,
    out_dir: str | Path | None = None,
    *,
    strategy: str | None = None,
    realtime: bool = True,
    spin_margin_us: float = DEFAULT_SPIN_MARGIN_NS / 1000,
    fifo_priority: int | None = 50,
    cpu: int | None = None,
    limits: MonitorLimits | dict | None = None,
    flush_s: float = 0.5,
    linger_s: float = 0.1,
    first_packet_timeout_s: float = 10.0,
    quiet: bool = True,
    live=None,
    **updates: Any,
) -> HilResult:
    """Run a scenario's controller against a driver in real time; write the log and summary.

    Parameters
    ----------
    scenario : Scenario or path
        The scenario (its strategy, controller, safety limits).
    driver : Driver, optional
        The rig (:func:`rig_driver`) or :class:`~spacehil.rt.simdriver.SimDriver`
        (default: a clock-paced SimDriver of the scenario). Opened and closed here.
    duration_s : float, optional
        Length of the run (default ``scenario.duration_s``).
    out_dir : path, optional
        Where ``summary.json`` and :data:`~spacehil.rt.log.LOG_NAME` go
        (default ``out/<name>_<strategy>_hil``).
    strategy : str, optional
        Overrides ``scenario.strategy``.
    realtime : bool
        Ask for SCHED_FIFO, affinity, mlockall and a frozen gc (refusals are
        reported, never fatal).
    spin_margin_us : float
        Clock-paced: the busy-wait tail before each deadline [µs].
    fifo_priority : int or None
        SCHED_FIFO priority (None: no scheduler change).
    cpu : int or None
        CPU for the loop's thread (None: the last allowed; -1: no pinning).
    limits : MonitorLimits or dict, optional
        The monitor's limits, or overrides of the defaults
        (:meth:`MonitorLimits.from_scenario`).
    flush_s : float
        Longest time between two log batches [s] (crash safety).
    linger_s : float
        After a stop, keep answering with the stop this long [s].
    first_packet_timeout_s : float
        Robot-paced: the wait for the first packet [s].
    quiet : bool
        False: say on stderr what the OS granted, and the end.
    live : spacehil.live.LiveSession, optional
        The live page: each cycle's rows are published to its ring after the
        reply, and its Stop button is read where the monitor's code is
        computed (``OPERATOR_STOP``). Never waited on. Bound (and started,
        if it was not) before the real-time set-up; one started here is
        closed here if the set-up fails, else the caller closes it.
    **updates
        Dotted-path scenario overrides.

    Returns
    -------
    HilResult

    Raises
    ------
    spacehil.errors.ConfigError
        For an invalid scenario or a driver cycle that is not a whole number of ticks.
    spacehil.errors.RunFault
        When the pre-roll cannot render the initial pose.
    Exception
        What the driver raised (after the stop was sent, the log completed and
        the summary written: ``safety_stop`` says ``DRIVER_ERROR``), with the
        run's :class:`HilResult` as its ``hil_result`` attribute.
    """
    sc = as_scenario(scenario)
    if strategy is not None:
        updates = {"strategy": strategy, **updates}
    if updates:
        sc = sc.with_updates(**updates)
    if sc.sweep is not None:
        raise ConfigError(f"scenario {sc.name!r} defines a sweep; run one point in real time")
    dt = sc.sample_time_s
    _check_run_arguments(
        duration_s, dt, spin_margin_us=spin_margin_us, flush_s=flush_s, linger_s=linger_s,
        first_packet_timeout_s=first_packet_timeout_s,
    )  # fmt: skip
    for name, v, lo, hi, note in (("fifo_priority", fifo_priority, 1, 99, ""),
                                  ("cpu", cpu, -1, 4096, " (-1: no pinning)")):  # fmt: skip
        if v is not None and (isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi):
            raise ConfigError(
                f"{name}: must be a whole number in {lo}..{hi}{note} or None, got {v!r}"
            )
    if driver is not None:
        lacks = [a for a in ("pacing", "cycle_s", "open", "read", "write", "close")
                 if not hasattr(driver, a)]  # fmt: skip
        if lacks:
            raise ConfigError(
                f"driver: {type(driver).__name__} is not a driver (it lacks {', '.join(lacks)}; "
                "see spacehil.hw.base)"
            )
    if limits is not None and not isinstance(limits, MonitorLimits | dict):
        raise ConfigError(f"limits: expected a MonitorLimits or a dict, got {limits!r}")
    if isinstance(limits, dict):
        known = set(MonitorLimits.__dataclass_fields__)
        unknown = sorted(set(limits) - known)
        if unknown:
            raise ConfigError(f"limits: unknown {unknown}; known: {', '.join(sorted(known))}")
    duration = float(sc.duration_s if duration_s is None else duration_s)
    n_ticks = int(round(duration / dt))
    if driver is None:
        driver = SimDriver(sc)
    pacing = driver.pacing
    if pacing not in (CLOCK_PACED, ROBOT_PACED):
        raise ConfigError(f"driver.pacing must be 'robot' or 'clock', got {pacing!r}")
    cycle_s = float(driver.cycle_s)
    n_per = round(cycle_s / dt)
    if n_per < 1 or abs(cycle_s / dt - n_per) > 1e-6:
        raise ConfigError(
            f"driver.cycle_s = {cycle_s:g} s is not a whole number of ticks of {dt:g} s"
        )
    cp = getattr(sc.robot, "command_period_s", None)
    cmd_period = dt if cp is None else float(cp)
    m_cmd = max(1, round(cmd_period / dt))
    notes = []
    if pacing == ROBOT_PACED and m_cmd != n_per:
        notes.append(
            f"robot-paced: the driver's cycle ({cycle_s:g} s) sets the command period "
            f"(robot.command_period_s = {cmd_period:g} s not used)"
        )
        m_cmd = n_per
    out = Path(out_dir) if out_dir is not None else Path("out") / f"{sc.name}_{sc.strategy}_hil"

    # the controller, as the offline run starts it
    sim = build_sim(sc)
    st = preroll(sim, preroll_ticks(sc))
    if st != 0:
        raise RunFault(f"pre-roll: {reason_message(st)} (the initial pose cannot be rendered)", -1)
    CM, CD = sim.cm.arr, sim.cd.arr
    MEAS, CMD, OUT = Measurement().arr, Command().arr, Command().arr
    if isinstance(limits, MonitorLimits):
        lim_obj = limits
    else:
        lim_obj = MonitorLimits.from_scenario(sc, sim.cm, n_per, **(limits or {}))
    lim = lim_obj.as_array()

    # robot-paced: a cycle runs the ticks the robot's clock advanced (after a missed packet
    # more than one cycle's), at most _CATCH_UP_CYCLES cycles' worth
    n_max = _CATCH_UP_CYCLES * n_per if pacing == ROBOT_PACED else n_per
    rows = int(math.ceil(flush_s / dt)) + 2 * n_max + 16
    meta = {
        "scenario": sc.model_dump(mode="json"),
        "strategy": sc.strategy,
        "sample_time_s": dt,
        "pacing": pacing,
        "cycle_s": cycle_s,
        "ticks_per_cycle": n_per,
        "command_period_s": m_cmd * dt,
        "driver": type(driver).__name__,
        "duration_s": duration,
        "flush_s": flush_s,
    }
    writer = HilLogWriter(out / LOG_NAME, meta, rows, flush_s=flush_s)

    # compiled entries, resolved on copies (nothing runs on the real records)
    tick_fn = kernels()[1]
    ctl = entry_point(tick_fn, CM.copy(), CD.copy(), MEAS.copy(), CMD.copy(), writer.log, 0, True)
    chk = entry_point(check_measurement, MEAS, lim)
    c_v = col("act_vx_mps")
    spd = entry_point(check_tool_speed, writer.log, 0, c_v, lim)
    q_last, qd_last = np.zeros(7), np.zeros(7)
    last_tick = np.full(1, -1, dtype=np.int64)
    rates = entry_point(_runner_rates, MEAS, q_last, qd_last, last_tick, dt)
    # robot-paced: the measurements of a cycle's ticks (the ticks since the last packet are
    # computed when the next one is in: joints interpolated, the sensor's own samples)
    robot = pacing == ROBOT_PACED
    SEQ = np.zeros(n_max, dtype=MEAS.dtype)
    H_W = np.zeros((n_max, 6))
    H_AGE = np.zeros(n_max, dtype=np.int64)
    qh, th, nh = np.zeros((3, 7)), np.zeros(3, dtype=np.int64), np.zeros(1, dtype=np.int64)
    w_prev, sage_prev = np.zeros(6), np.zeros(1, dtype=np.int64)
    history = getattr(driver, "fill_sensor_history", None) if robot else None
    last_pkt = [0]  # the last packet's Measurement.tick
    fill = entry_point(
        _cycle_measurements, MEAS.copy(), SEQ.copy(), qh.copy(), th.copy(), nh.copy(),
        w_prev.copy(), sage_prev.copy(), H_W, H_AGE, 0, 0, dt,
    )  # fmt: skip

    n_cyc_max = (n_ticks + n_per - 1) // n_per + 8
    c_recv = np.zeros(n_cyc_max, dtype=np.int64)
    c_reply = np.zeros(n_cyc_max, dtype=np.int64)
    c_deadline = np.zeros(n_cyc_max, dtype=np.int64)
    c_wake = np.zeros(n_cyc_max, dtype=np.int64)
    c_meas_tick = np.zeros(n_cyc_max, dtype=np.int64)
    c_rage = np.zeros(n_cyc_max, dtype=np.int64)
    c_sage = np.zeros(n_cyc_max, dtype=np.int64)
    c_fresh = np.zeros(n_cyc_max, dtype=np.int8)

    st_ = {"code": 0, "stop_tick": None, "stop_cycle": None, "error": None, "timeouts": 0}
    m0 = MEAS[0]
    o0 = OUT[0]
    cmd0 = CMD[0]
    period_ns = int(round(cycle_s * 1e9))
    spin_ns = int(spin_margin_us * 1000)
    intr = _Interrupt()
    rt = RealtimeSetup(fifo_priority, cpu) if realtime else None

    # the live page's web process (started here if it was not) is never forked after the
    # real-time set-up (it would inherit SCHED_FIFO); a set-up error undoes all of it
    live_own = live is not None and live.ring is None
    try:
        if live_own:
            live.start()
        driver.open()
        if live is not None:  # after the driver's open: a SimDriver lends its facility's row
            live.bind(writer.log, pacing == ROBOT_PACED, period_ns, n_per, driver, n_max)
        o0["q"][:] = sim.cd.q_cmd  # what a stop before any command holds: the pre-roll's pose
        last_sent = np.array(sim.cd.q_cmd, dtype=np.float64)
        meta["start_unix_ns"] = time.time_ns()
        meta["start_perf_ns"] = time.perf_counter_ns()
        writer.open()
        intr.install()
        if rt is not None:
            rt.apply()
    except BaseException:
        if rt is not None:
            rt.restore()
        intr.restore()
        _try(writer.close)
        _try(driver.close)
        if live_own:
            _try(live.close, 0.0)
        raise
    if rt is not None and not quiet:
        print(f"spacehil hil: {rt.message()}", file=sys.stderr, flush=True)
    if not quiet:
        print(
            f"spacehil hil: {sc.name} ({sc.strategy}), {pacing}-paced, cycle {cycle_s * 1e3:g} ms "
            f"({n_per} ticks), {duration:g} s; Ctrl-C stops safely",
            file=sys.stderr,
            flush=True,
        )

    tick = 0
    cyc = 0
    wall0 = time.perf_counter_ns()

    def send_stop(code: int) -> None:
        o0["q"][:] = last_sent
        o0["stop"] = 1
        o0["reason"] = code
        o0["tick"] = tick
        driver.write(o0)

    def run_cycle(t_recv: int, lateness: int, fresh: bool) -> int:
        """The ticks of one cycle and its reply; returns the latched code (0: go on)."""
        nonlocal tick
        code = INTERRUPTED if intr.flag else chk(MEAS, lim)
        if code == 0 and live is not None and live.stop_requested():
            code = OPERATOR_STOP
        if not robot:  # robot-paced: the rates come with the cycle's measurements (below)
            rates(MEAS, q_last, qd_last, last_tick, dt)
        ra = int(m0["robot_age"])
        sa = int(m0["sensor_age"])
        c_meas_tick[cyc] = m0["tick"]
        c_rage[cyc] = ra
        c_sage[cyc] = sa
        c_fresh[cyc] = fresh
        wlog, wints, wflts = writer.log, writer.ints, writer.flts
        r0 = writer.row
        r = r0
        due = robot
        n_run = n_per
        pkt_done = False
        if robot:  # the ticks since the last packet, then the packet's own (the cycle's last)
            k_fill = 0
            if tick > 0:  # the ticks of the robot's clock since the last packet (IPOC)
                k_fill = min(max(int(m0["tick"]) - last_pkt[0] - 1, n_per - 1), n_max - 1)
            last_pkt[0] = int(m0["tick"])
            n_hist = history(H_W[:k_fill], H_AGE[:k_fill]) if history is not None and k_fill else 0
            fill(MEAS, SEQ, qh, th, nh, w_prev, sage_prev, H_W, H_AGE, n_hist, k_fill, dt)
            n_run = k_fill + 1
        j0 = max(n_per - n_run, 0)
        for j in range(n_run):
            if tick >= n_ticks:
                break
            if robot:
                MEAS[0] = SEQ[j]
                pkt_done = j == n_run - 1
            elif j:
                m0["robot_age"] = ra + j
                m0["sensor_age"] = sa + j
            if tick % m_cmd == 0:
                due = True
            s = ctl(CM, CD, MEAS, CMD, wlog, r, True)
            wints[r] = (cyc, j0 + j, t_recv, 0, 0, lateness, m0["tick"], m0["robot_age"],
                        m0["sensor_age"], m0["status"], 0, 0, 0, s)  # fmt: skip
            wflts[r] = m0["qd"]
            r += 1
            tick += 1
            if s != 0:
                if code == 0:
                    code = s
                break
        writer.row = r
        if code == 0 and r > r0:
            code = spd(wlog, r - 1, c_v, lim)
        sent = False
        if code != 0:
            send_stop(code)
            sent = True
        elif due:  # robot-paced: the packet's own tick's command (else, at the end: a hold)
            o0["q"][:] = cmd0["q"] if pkt_done or not robot else last_sent
            o0["tick"] = cmd0["tick"]
            o0["stop"] = 0
            o0["reason"] = 0
            driver.write(o0)
            last_sent[:] = o0["q"]
            sent = True
        t_reply = time.perf_counter_ns()
        if r > r0:
            wints[r0:r, 3] = t_reply if sent else 0
            wints[r0:r, 4] = t_reply - t_recv
            if sent:
                wints[r - 1, _I["cmd_sent"]] = 1
                wints[r - 1, _I["cmd_stop"]] = o0["stop"]
                wints[r - 1, _I["cmd_reason"]] = o0["reason"]
        c_recv[cyc] = t_recv
        c_reply[cyc] = t_reply
        if live is not None:
            live.publish(wlog, r0, r, t_recv, t_reply, int(c_deadline[cyc]), ra, sa, int(fresh),
                         int(c_meas_tick[cyc]))  # fmt: skip
        if code != 0:
            st_["stop_tick"] = tick
            st_["stop_cycle"] = cyc
        return code

    try:
        if pacing == CLOCK_PACED:
            t0 = time.perf_counter_ns() + 1_000_000
            while tick < n_ticks:
                deadline = t0 + cyc * period_ns
                t_wake = wait_until(deadline, spin_ns)
                fresh = driver.read(m0, 0.0)
                t_recv = time.perf_counter_ns()
                c_deadline[cyc] = deadline
                c_wake[cyc] = t_wake
                code = run_cycle(t_recv, t_wake - deadline, bool(fresh))
                cyc += 1
                if code:
                    st_["code"] = code
                    break
                now = time.perf_counter_ns()
                if writer.due(now, n_per):
                    writer.hand_off(now)
        else:
            timeout_ns = max(int(lim_obj.max_robot_age_ticks * dt * 1e9), 2 * period_ns)
            last_ok = time.perf_counter_ns() + int(first_packet_timeout_s * 1e9) - timeout_ns
            while tick < n_ticks:
                left = last_ok + timeout_ns - time.perf_counter_ns()
                ok = driver.read(m0, max(left, 0) * 1e-9)
                t_recv = time.perf_counter_ns()
                if not ok:
                    st_["timeouts"] += 1
                    if t_recv - last_ok > timeout_ns:
                        send_stop(NO_ROBOT)
                        st_["code"] = NO_ROBOT
                        st_["stop_tick"] = tick
                        st_["stop_cycle"] = cyc
                        break
                    if intr.flag:
                        send_stop(INTERRUPTED)
                        st_["code"] = INTERRUPTED
                        st_["stop_tick"] = tick
                        break
                    continue
                last_ok = t_recv
                c_wake[cyc] = t_recv
                code = run_cycle(t_recv, 0, True)
                cyc += 1
                if code:
                    st_["code"] = code
                    break
                now = time.perf_counter_ns()
                if writer.due(now, n_max):
                    writer.hand_off(now)
    except KeyboardInterrupt:
        st_["code"] = INTERRUPTED
        st_["stop_tick"] = tick
        _try(send_stop, INTERRUPTED)
    except Exception as exc:  # noqa: BLE001 - the driver's: stop, complete the log, re-raise
        st_["code"] = DRIVER_ERROR
        st_["stop_tick"] = tick
        st_["error"] = exc
        _try(send_stop, DRIVER_ERROR)
    finally:
        if rt is not None:
            rt.restore()
        intr.restore()
    wall_s = (time.perf_counter_ns() - wall0) * 1e-9
    if st_["code"] and st_["error"] is None:
        _linger(driver, o0, m0, pacing, period_ns, linger_s)
    _try(driver.close)
    writer.close()

    summary = _summary(
        sc, driver, lim_obj, rt, notes, st_, writer, tick, cyc, wall_s, period_ns, pacing,
        n_per, m_cmd, dt, sim, c_recv[:cyc], c_reply[:cyc], c_deadline[:cyc], c_wake[:cyc],
        c_meas_tick[:cyc], c_rage[:cyc], c_sage[:cyc], c_fresh[:cyc],
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_json_default))
    if live is not None:
        live.finish(summary)
    if not quiet:
        rtm = summary["realtime"]
        lat = rtm["reply_latency_us"] or {}
        print(
            f"spacehil hil: {tick} ticks in {wall_s:.2f} s, {cyc} cycles; reply latency p50 "
            f"{lat.get('p50', float('nan')):.1f} µs, p99.9 {lat.get('p999', float('nan')):.1f} "
            f"µs; stop: {rtm['safety_stop'] or 'none'}; written to {out}/",
            file=sys.stderr,
            flush=True,
        )
    result = HilResult(sc, summary, out, out / LOG_NAME, c_reply[:cyc] - c_recv[:cyc])
    if st_["error"] is not None:
        exc = st_["error"]
        try:  # what was computed goes with the error: the command line reports it
            exc.hil_result = result
        except AttributeError:  # pragma: no cover - an exception without a __dict__
            pass
        exc.add_note(
            f"spacehil: the run was stopped safely (DRIVER_ERROR) at tick {tick}; "
            f"its log and summary are in {out}/"
        )
        raise exc
    return result


def _try(fn, *args) -> None:
    try:
        fn(*args)
    except Exception:  # noqa: BLE001 - best effort while stopping
        pass


def _linger(driver, o0, m0, pacing: str, period_ns: int, linger_s: float) -> None:
    """After a stop: answer every cycle with the stop for ``linger_s``."""
    end = time.perf_counter_ns() + int(linger_s * 1e9)
    try:
        while time.perf_counter_ns() < end:
            if pacing == CLOCK_PACED:
                wait_until(time.perf_counter_ns() + period_ns, 0)
                driver.read(m0, 0.0)
            else:
                driver.read(m0, period_ns * 2e-9)
            driver.write(o0)
    except Exception:  # noqa: BLE001 - the stop was already sent
        pass


def _json_default(x):
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.floating):
        return float(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    return str(x)


def _summary(
    sc, driver, lim_obj, rt, notes, st_, writer, tick, cyc, wall_s, period_ns, pacing, n_per,
    m_cmd, dt, sim, recv, reply, deadline, wake, meas_tick, rage, sage, fresh,
) -> dict:  # fmt: skip
    """The ``summary.json`` of a real-time run."""
    latency = reply - recv
    cycle_ns = period_ns
    robot = pacing == ROBOT_PACED
    # packets the runner never saw: gaps in Measurement.tick between fresh samples
    t_fresh = meas_tick[(fresh > 0) & (rage == 0)]
    gaps = np.diff(t_fresh) if t_fresh.size > 1 else np.zeros(0, dtype=np.int64)
    per = n_per if robot else 1
    missed = int(np.maximum(np.round(gaps / per) - 1, 0).sum()) + int(st_["timeouts"])
    intervals = np.diff(wake) if wake.size > 1 else np.zeros(0, dtype=np.int64)
    code = int(st_["code"])
    counters = {}
    try:
        counters = dict(driver.counters())
    except Exception as exc:  # noqa: BLE001
        counters = {"error": f"{type(exc).__name__}: {exc}"}
    realtime = {
        "pacing": pacing,
        "cycle_s": cycle_ns * 1e-9,
        "ticks_per_cycle": n_per,
        "command_period_s": m_cmd * dt,
        "cycles": int(cyc),
        "ticks": int(tick),
        "late_replies": int((latency > cycle_ns).sum()),
        "replies_over_half_cycle": int((latency > cycle_ns // 2).sum()),
        "missed_packets": missed,
        "read_timeouts": int(st_["timeouts"]),
        "reply_latency_us": _stats_us(latency),
        "jitter_us": _stats_us(np.abs(intervals - cycle_ns)) if intervals.size else None,
        "sensor_gaps": int((sage > 0).sum()),
        "stale_robot_cycles": int((rage > 0).sum()),
        "safety_stop": reason_message(code) if code else None,
        "safety_stop_code": reason_name(code) if code else None,
        "stop_tick": st_["stop_tick"],
        "refusals": dict(rt.refused) if rt is not None else {},
        "applied": list(rt.applied) if rt is not None else [],
        "os_message": rt.message() if rt is not None else "realtime settings not requested",
        "log": {
            "rows": writer.rows_written,
            "batches": writer.batches_written,
            "extra_buffers": writer.extra_buffers,
            "error": None if writer.error is None else repr(writer.error),
        },
    }
    if not robot:
        lateness = wake - deadline
        realtime["lateness_us"] = _stats_us(lateness)
        realtime["deadline_misses"] = int((reply > deadline + cycle_ns).sum())
    if st_["error"] is not None:
        realtime["driver_error"] = f"{type(st_['error']).__name__}: {st_['error']}"
    status = "ok"
    if code:
        status = reason_message(code)
    return {
        "software": {"name": "spacehil", "version": __version__},
        "scenario": sc.model_dump(mode="json"),
        "strategy": sc.strategy,
        "status": status,
        "fault": bool(code) and code < 100 and is_fault(code),
        "safety_stop": bool(code) and (code >= 100 or is_safety_stop(code)),
        "ticks": int(tick),
        "duration_s": tick * dt,
        "wall_s": wall_s,
        "driver": {
            "class": type(driver).__name__,
            "pacing": pacing,
            "cycle_s": cycle_ns * 1e-9,
            "counters": counters,
        },
        "realtime": realtime,
        "monitor": lim_obj.to_dict(),
        "counters": {
            "sensor_faults": int(sim.cd.sensor_faults),
            "rail_faults": int(sim.cd.rail_faults),
        },
        "E_port_final_J": float(sim.cd.E_port),
        "log": LOG_NAME,
        "notes": notes,
    }
