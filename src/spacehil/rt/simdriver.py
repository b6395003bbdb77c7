"""The simulated facility behind the :class:`~spacehil.hw.base.Driver` protocol (no sockets).

:class:`SimDriver` is what the real-time runner talks to when there is no
rig: the very facility of the offline runs (:mod:`spacehil.facility.sim`:
robot servo with its delay and lag, contact, F/T sensor), pre-rolled like an
offline run, advanced by its ``read``/``write`` entry kernels one facility
tick (``sample_time_s``) at a time.

Pacing (``pacing``):

* ``"clock"``: ``read`` returns at once. The facility is advanced to the
  tick of the wall clock since :meth:`SimDriver.open` (``round(elapsed /
  T)``), so a runner that stalls finds the robot moved on (a gap in
  ``Measurement.tick``) and, catching up, stale data (ages growing, ``read``
  returns False);
* ``"robot"``: the simulated robot controller sends a packet every
  ``cycle_s`` (KUKA RSI: 4 ms with IPO_FAST): ``read`` sleeps until the next
  one is due (a busy-wait tail of 50 µs), advances the facility by the ticks
  of the cycle and returns; packets the runner was too late for are skipped
  and counted (``missed``). As on the KUKA (and in the rig emulator,
  :mod:`spacehil.hw.emulator`) the answer to a packet is executed from the
  next cycle boundary on; that cycle is part of ``robot.transport_delay_s``
  (:func:`spacehil.hw.emulator.rsi_robot_delay`: the robot's own delay is
  the rest), so a robot-paced run has the delay of a clock-paced one with
  ``robot.command_period_s = cycle_s``. The wrench of the ticks between
  two packets is the sensor's own (:meth:`SimDriver.fill_sensor_history`;
  with a ``[faults]`` schedule, each sample with its own tick's fault).
  An answer that comes after the next packet was due is
  late: counted and dropped (``HOLDON``: the last correction stays).

With ``lockstep=True`` the wall clock is ignored: every ``read`` advances
exactly one cycle (tests; a run then equals the offline run bit for bit when
the runner commands every tick).

The robot executes the last command taken (clock-paced: the last written;
robot-paced: the last answer taken at a cycle boundary), every facility
tick, through the offline facility's own ``write`` (so
``robot.command_period_s``, where set, is honoured the offline way: the
robot samples the command once per period and ramps to it over the period,
or holds it, as ``robot.interpolation`` says; robot-paced, the period is the
cycle, sampled at its boundaries). A ``stop`` holds:
the command stays the stop's joint targets (the last pose), and later
writes are ignored.

Every facility tick draws its sensor noise from the scenario's seeded
generator in the offline run's order. Real-time side: ``read`` and
``write`` allocate nothing while the noise block lasts (4096 ticks; refilled
in place); building and opening are not real-time code.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..boundary import Command, Measurement
from ..checks import require_positive, require_whole
from ..config import Scenario, as_scenario
from ..facility.sensor import standard_normal_into
from ..facility.sim import read as _facility_read
from ..facility.sim import write as _facility_write
from ..hw.base import CLOCK_PACED, ROBOT_PACED
from ..logcols import n_columns
from ..loop import build_sim, preroll
from ..session import preroll_ticks
from .fastcall import entry_point
from .pacing import wait_until

__all__ = ["SimDriver", "DEFAULT_ROBOT_CYCLE_S"]

#: Default cycle of a robot-paced SimDriver [s] (KUKA RSI with IPO_FAST).
DEFAULT_ROBOT_CYCLE_S = 0.004

_NOISE_BLOCK = 4096


class SimDriver:
    """The simulated facility as a driver: clock-paced or robot-paced, no sockets.

    Parameters
    ----------
    scenario : Scenario or path
        The run's scenario (the facility's truth: delays, lags, contact, sensor).
    pacing : {"clock", "robot"}
        Who owns the clock (module docstring).
    cycle_s : float, optional
        The cycle: robot-paced, the packet period (default
        ``robot.command_period_s`` where the scenario has it, else
        :data:`DEFAULT_ROBOT_CYCLE_S`); clock-paced, the runner's period
        (default ``sample_time_s``). A whole number of ticks.
    lockstep : bool
        Ignore the wall clock: one cycle per ``read`` (deterministic).
    seed : int, optional
        Seed of the sensor noise (default: the scenario's).
    tamper : callable, optional
        ``tamper(meas, n_read)`` is called on every filled measurement (tests:
        inject faults); a False return drops the packet (``read`` returns False).
        A hook with a ``sample(tick, wrench)`` method (:class:`spacehil.faults.inject.SimFaults`)
        is also given every facility tick's sensor sample, in order, before the
        packet's hook call: the sensor history between packets is then the
        hook's (:meth:`fill_sensor_history`). Default: the scenario's
        ``[faults]`` schedule, if it has one (:class:`~spacehil.faults.inject.SimFaults`).

    Attributes
    ----------
    pacing : str
    cycle_s : float
    ticks_per_cycle : int
    """

    def __init__(
        self,
        scenario: Scenario | str | Path,
        *,
        pacing: str = CLOCK_PACED,
        cycle_s: float | None = None,
        lockstep: bool = False,
        seed: int | None = None,
        tamper: Callable | None = None,
    ):
        sc = as_scenario(scenario)
        if pacing not in (CLOCK_PACED, ROBOT_PACED):
            raise ValueError(f"pacing must be {CLOCK_PACED!r} or {ROBOT_PACED!r}, got {pacing!r}")
        dt = sc.sample_time_s
        if cycle_s is None:
            cp = getattr(sc.robot, "command_period_s", None)
            if pacing == ROBOT_PACED:
                cycle_s = DEFAULT_ROBOT_CYCLE_S if cp is None else float(cp)
            else:
                cycle_s = dt
        require_positive("cycle_s", cycle_s)
        n = round(cycle_s / dt)
        if n < 1 or abs(cycle_s / dt - n) > 1e-6:
            raise ValueError(
                f"cycle_s must be a whole number of ticks of {dt:g} s, got {cycle_s:g} s"
            )
        self.scenario = sc
        self.pacing = pacing
        self.cycle_s = float(cycle_s)
        self.ticks_per_cycle = int(n)
        self.lockstep = bool(lockstep)
        if tamper is None and getattr(sc, "faults", None) is not None:
            from ..faults.inject import SimFaults  # the scenario's fault schedule

            tamper = SimFaults(sc.faults, sc)
        self.tamper = tamper
        self._sample = getattr(tamper, "sample", None)  # per-tick sensor hook (SimFaults)
        self._dt_ns = int(round(dt * 1e9))
        self._cycle_ns = int(round(self.cycle_s * 1e9))
        require_whole("seed", seed, 0)
        self._seed = sc.seed if seed is None else int(seed)
        self._noise = np.empty((_NOISE_BLOCK, 6))
        self._noise_i = _NOISE_BLOCK
        self._sim = None
        self._open = False
        self._stopped = False

    # -- protocol ------------------------------------------------------------

    def open(self) -> None:
        """Build and pre-roll the facility, load its kernels, start the clock."""
        sc = self.scenario
        sim = build_sim(sc)
        if self.pacing == ROBOT_PACED:  # an RSI robot: its delay includes the cycle
            from ..hw.emulator import rsi_robot_delay

            rsi_robot_delay(sim.fm, self.ticks_per_cycle, sc)
        if preroll(sim, preroll_ticks(sc)) != 0:
            raise RuntimeError("SimDriver: the scenario's initial pose cannot be rendered")
        self._sim = sim
        if hasattr(self.tamper, "limits"):  # motion faults read past the controller's limits
            self.tamper.limits(sim.cm.q_limits, sim.cm.rail_min, sim.cm.rail_max)
        self._FM, self._FD = sim.fm.arr, sim.fd.arr
        self._MEAS = Measurement().arr
        self._CMD = Command().arr
        self._scratch = np.full((1, n_columns()), np.nan)
        z = np.zeros(6)
        # entry points resolved on copies (nothing runs on the real records)
        self._read = entry_point(
            _facility_read, self._FM.copy(), self._FD.copy(), z, self._MEAS.copy(), self._scratch, 0
        )
        self._write = entry_point(
            _facility_write, self._FM.copy(), self._FD.copy(), self._CMD.copy()
        )
        # the first block of noise now (its kernel is compiled or loaded here, not in the loop)
        self._rng = np.random.default_rng(self._seed)
        standard_normal_into(self._rng, self._noise)
        self._noise_i = 0
        fd = sim.fd
        # what the robot executes until the first write: the pre-roll's last command
        self._CMD[0]["q"][:] = fd.cmd_buf[int(fd.cmd_head)]
        self._ticks = 0  # facility ticks read (tick of the last read = _ticks - 1)
        self._h_w = np.zeros((4 * self.ticks_per_cycle + 1, 6))  # the last ticks' wrenches (a ring)
        self._h_ok = np.ones(self._h_w.shape[0], dtype=np.bool_)  # each a valid, sent sample
        self._cycle = -1  # robot-paced: the last packet's cycle
        self._stale = 0
        self._packet_ns = 0
        self._replied = True
        self._pending = np.zeros(7)
        self._pending_stop = False
        self._has_pending = False
        self.n_reads = 0
        self._counts = dict(packets=0, stale_reads=0, missed=0, writes=0, late=0, dropped=0)
        self._open = True
        self._stopped = False
        self._t0 = None  # the clock starts at the first read (the first packet)

    def read(self, meas, timeout_s: float = 0.0) -> bool:
        """Advance the facility to now (or one cycle, lockstep) and fill ``meas``.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]``, filled in place.
        timeout_s : float
            Robot-paced: the longest wait for the next packet [s] (False if it
            is not due by then). Clock-paced: unused.

        Returns
        -------
        bool
            True for fresh data; False for no packet (robot-paced timeout,
            a dropped packet) or no new facility tick (clock-paced: the ages
            grow).
        """
        if not self._open:
            raise RuntimeError("SimDriver.read before open()")
        self.n_reads += 1
        n = self.ticks_per_cycle
        if self._t0 is None:
            self._t0 = time.perf_counter_ns()
        if self.pacing == ROBOT_PACED:
            if self.lockstep:
                cycle = self._cycle + 1
            else:
                now = time.perf_counter_ns()
                due = self._t0 + (self._cycle + 1) * self._cycle_ns
                if due > now + timeout_s * 1e9:
                    wait_until(now + int(timeout_s * 1e9), 0)
                    return False
                now = wait_until(due, 50_000)
                cycle = max(self._cycle + 1, (now - self._t0) // self._cycle_ns)
                self._counts["missed"] += cycle - self._cycle - 1
            if not self._replied and self._cycle >= 0:
                self._counts["late"] += 1  # no answer to the last packet: HOLDON
            self._advance(cycle * n + 1 - self._ticks)
            if self._has_pending and not self._stopped:  # the cycle boundary: take the answer
                C = self._CMD[0]
                C["q"][:] = self._pending
                self._stopped = self._pending_stop
            self._has_pending = False
            self._cycle = cycle
            self._packet_ns = self._t0 + cycle * self._cycle_ns
            self._replied = False
            fresh = True
        else:
            if self.lockstep:
                target = self._ticks + n if self._ticks > 0 else 1
            else:
                elapsed = time.perf_counter_ns() - self._t0
                target = (elapsed + self._dt_ns // 2) // self._dt_ns + 1
            fresh = target > self._ticks
            if fresh:
                self._advance(target - self._ticks)
        M = self._MEAS
        if fresh:
            self._stale = 0
            self._counts["packets"] += 1
        else:
            self._stale += 1
            M[0]["robot_age"] = self._stale
            M[0]["sensor_age"] = self._stale
            self._counts["stale_reads"] += 1
        self._copy_out(meas)
        if self.tamper is not None and self.tamper(meas, self.n_reads) is False:
            self._counts["dropped"] += 1
            return False
        return fresh

    def write(self, cmd) -> None:
        """Take a command: executed from the next tick (clock) or cycle boundary (robot) on.

        Parameters
        ----------
        cmd : numpy.void
            ``Command().arr[0]``: ``q`` targets, ``stop``.
        """
        self._counts["writes"] += 1
        if self._stopped:
            return
        if self.pacing == ROBOT_PACED:
            late = (
                not self.lockstep
                and time.perf_counter_ns() > self._packet_ns + self._cycle_ns
                or self._replied
            )
            self._replied = True
            if late:  # after the next packet was due (or a second answer): dropped
                self._counts["late"] += 1
                return
            self._pending[:] = cmd["q"]
            self._pending_stop = bool(cmd["stop"])
            self._has_pending = True
            return
        C = self._CMD[0]
        C["q"][:] = cmd["q"]
        C["tick"] = cmd["tick"]
        if cmd["stop"]:
            self._stopped = True
            C["stop"] = 1
            C["reason"] = cmd["reason"]

    def fill_sensor_history(self, wrench, ages) -> int:
        """The wrench of the ticks before the last read, one row per tick back (robot-paced).

        Parameters
        ----------
        wrench : (n, 6) ndarray
            Row ``b``: the sensor's wrench ``b + 1`` ticks before the last
            read's (written).
        ages : (n,) integer ndarray
            Their ages at their ticks: 0 (written).

        Returns
        -------
        int
            Rows filled (at most four cycles' ticks, and the ticks there
            were). With a ``sample`` hook (:class:`~spacehil.faults.inject.SimFaults`)
            the rows are the samples as the hook left them (each tick's own
            fault, if it had one), up to the first one back that was not sent
            or is invalid (the runner holds the last packet's wrench from
            there on: a bad sample never reaches the controller through the
            history). 0 with a plain ``tamper`` hook: it models faulty
            packet readings, which clean samples between packets would bypass.
        """
        if self.tamper is not None and self._sample is None:
            return 0
        h, ok = self._h_w, self._h_ok
        n = max(min(wrench.shape[0], h.shape[0] - 1, self._ticks - 1), 0)
        for b in range(n):
            i = (self._ticks - 2 - b) % h.shape[0]
            if not ok[i]:
                return b
            wrench[b] = h[i]
            ages[b] = 0
        return n

    def close(self) -> None:
        """Stop the simulated robot where it is (nothing to release)."""
        self._stopped = True
        self._open = False

    def counters(self) -> dict:
        """Counted events: packets, stale reads, missed packets, writes, late replies, drops.

        Returns
        -------
        dict
        """
        c = dict(getattr(self, "_counts", {}))
        c["facility_ticks"] = int(getattr(self, "_ticks", 0))
        c["axis_limited_ticks"] = (
            int(self._sim.fd.limited_axis_ticks) if self._sim is not None else 0
        )
        return c

    # -- the facility ----------------------------------------------------------

    @property
    def facility(self):
        """The facility's records ``(model, data)`` (the rig's truth; for tests)."""
        return (self._sim.fm, self._sim.fd) if self._sim is not None else None

    @property
    def executed_command(self) -> np.ndarray:
        """The joint and rail command the robot executes now (a copy)."""
        return np.array(self._CMD[0]["q"])

    def _advance(self, k: int) -> None:
        """Run ``k`` facility ticks: the executed command into the robot, then a read."""
        FM, FD, MEAS, CMD, log = self._FM, self._FD, self._MEAS, self._CMD, self._scratch
        rd, wr = self._read, self._write
        for _ in range(k):
            if self._ticks > 0:  # tick 0 is the pre-roll's continuation: read only
                wr(FM, FD, CMD)
            if self._noise_i >= _NOISE_BLOCK:
                standard_normal_into(self._rng, self._noise)
                self._noise_i = 0
            rd(FM, FD, self._noise[self._noise_i], MEAS, log, 0)
            self._noise_i += 1
            i = self._ticks % self._h_w.shape[0]
            self._h_w[i] = MEAS[0]["wrench"]
            if self._sample is not None:  # the tick's own sensor fault, if any
                self._h_ok[i] = self._sample(int(MEAS[0]["tick"]), self._h_w[i])
            self._ticks += 1

    def _copy_out(self, meas) -> None:
        src = self._MEAS[0]
        meas["tick"] = src["tick"]
        meas["q"][:] = src["q"]
        meas["qd"][:] = src["qd"]
        meas["wrench"][:] = src["wrench"]
        meas["robot_age"] = src["robot_age"]
        meas["sensor_age"] = src["sensor_age"]
        meas["status"] = src["status"]
