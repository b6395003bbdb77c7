"""Fault injection: the schedule applied to the simulated facility and to the rig emulator.

Two front ends share one schedule (:func:`~spacehil.faults.schedule.expand_schedule`)
and one record of what was applied (:attr:`FaultInjector.applied`):

* :class:`SimFaults`: the :class:`~spacehil.rt.simdriver.SimDriver`'s
  hooks: ``sample(tick, wrench)`` on every facility sample of the sensor
  (those between two packets included), ``tamper(meas, n_read)`` on the
  measurement the driver hands the runner (what a driver would deliver
  from a faulty rig);
* :class:`EmulatorFaults`: the :class:`~spacehil.hw.emulator.RigEmulator`'s
  hooks, on the wire: sensor faults on the RDT records it sends (counts,
  status word, records not sent), robot faults on the ``<Rob>`` packets
  (lost, held and sent late, sent twice, swapped, a frozen IPOC, a jump of
  the reported axes), motion faults on the reported axes and rail (read past
  a limit) or the robot halting (a pose it refuses).

What each kind does per severity is :data:`~spacehil.faults.schedule.SEVERITY`;
what detects it and the action expected is the table of :mod:`spacehil.faults`.
Not real-time code in the strict sense (small Python objects per call), but
bounded: a few comparisons per sample or packet outside a fault.
"""

from __future__ import annotations

import bisect
import math
import time

import numpy as np

from ..boundary import SENSOR_VALID
from ..errors import ConfigError
from .schedule import EMULATOR_KINDS, SIM_KINDS, Fault, FaultsConfig, listed_events, random_draws

__all__ = ["FaultInjector", "SimFaults", "EmulatorFaults", "NAN_STATUS"]

#: The RDT status word the emulated sensor sends for a sample it cannot give
#: (the record format has no NaN: a Net F/T flags a bad sample in its status).
NAN_STATUS = 0x80000000

_CONTACT_N = 20.0  # |F| above this (for _CONTACT_SAMPLES samples): in contact
_CONTACT_SAMPLES = 40
_DRIFT_RAMP_S = 1.0


class FaultInjector:
    """A run's fault schedule and the record of the faults applied.

    Parameters
    ----------
    faults : FaultsConfig or list of Fault
        The schedule (a scenario's ``[faults]``) or the faults themselves.
    scenario : spacehil.config.Scenario
        Sample time, force limit, sensor range.
    applicable : tuple of str
        Kinds the target applies.
    duration_s : float, optional
        Length of the run [s]: random draws up to it (default: the run's
        end, whenever it comes; they are drawn as the run gets to them,
        :func:`~spacehil.faults.schedule.random_draws`).

    Attributes
    ----------
    faults : list of Fault
        In onset order: the listed faults and the random ones drawn so far.
    applied : list of dict
        One per fault applied: ``kind``, ``severity``, ``channel``, ``tick``
        (its sample of the run), ``onset_ns`` (``perf_counter_ns`` when it
        was first applied), ``end_ns`` (when it ended; None while active or
        for a lasting fault), ``samples`` (samples or packets affected).
    """

    def __init__(self, faults, scenario, applicable, duration_s: float | None = None):
        dt = float(scenario.sample_time_s)
        self._draws = None  # the random draws still to come (a generator), and the next
        self._draw: Fault | None = None
        self._end_tick = math.inf if duration_s is None else round(float(duration_s) / dt)
        if isinstance(faults, FaultsConfig):
            cfg = faults
            faults = listed_events(cfg, dt, applicable)
            if cfg.random is not None:
                self._draws = random_draws(cfg, dt, applicable)
                self._draw = next(self._draws)  # raises here for kinds none of which apply
        else:
            if not isinstance(faults, list | tuple) or not all(
                isinstance(f, Fault) for f in faults
            ):
                raise ConfigError(
                    f"faults: expected a FaultsConfig or a list of Fault, got {faults!r}"
                )
            faults = sorted(faults, key=lambda f: f.tick)
            for f in faults:
                if f.kind not in applicable:
                    raise ValueError(f"fault kind {f.kind!r} is not applied here")
        self.faults: list[Fault] = list(faults)
        self.scenario = scenario
        self.dt = dt
        self.f_max = float(scenario.safety.max_force_N)
        s = scenario.sensor
        self.sensor_range = (s.saturation_force_N,) * 3 + (s.saturation_moment_Nm,) * 3
        self.applied: list[dict] = []
        self._next = 0  # index of the next fault to start
        self._active: list[list] = []  # [fault, record, state dict]

    # -- scheduling ---------------------------------------------------------------

    def _start_due(self, k: int) -> None:
        """Start the faults whose onset is at or before sample ``k``."""
        while self._draw is not None and self._draw.tick <= k:  # drawn as they come due
            d = self._draw
            if d.tick >= self._end_tick:
                self._draw = self._draws = None
                break
            i = bisect.bisect_right([f.tick for f in self.faults[self._next :]], d.tick)
            self.faults.insert(self._next + i, d)
            self._draw = next(self._draws)
        while self._next < len(self.faults) and self.faults[self._next].tick <= k:
            f = self.faults[self._next]
            self._next += 1
            rec = {
                "kind": f.kind,
                "severity": f.severity,
                "channel": f.channel,
                "tick": f.tick,
                "onset_ns": None,
                "end_ns": None,
                "samples": 0,
            }
            self.applied.append(rec)
            self._active.append([f, rec, {}])

    def _touch(self, rec: dict) -> None:
        if rec["onset_ns"] is None:
            rec["onset_ns"] = time.perf_counter_ns()
        rec["samples"] += 1

    def _end(self, entry) -> None:
        entry[1]["end_ns"] = time.perf_counter_ns()
        self._active.remove(entry)

    @property
    def active(self) -> bool:
        """Whether a fault is being applied now."""
        return bool(self._active)

    # -- the sensor ---------------------------------------------------------------

    def sensor(self, k: int, w: np.ndarray) -> tuple[bool, bool]:
        """Apply the sensor faults of sample ``k`` to wrench ``w`` (in place).

        Parameters
        ----------
        k : int
            Sample of the run.
        w : (6,) ndarray
            The sensor's wrench [N, N m] (modified).

        Returns
        -------
        tuple of (bool, bool)
            ``(send, valid)``: False ``send``: the sample never leaves the
            sensor (dropout); False ``valid``: the sample is a bad one (NaN).
        """
        send, valid = True, True
        for entry in list(self._active):
            f, rec, st = entry
            kind = f.kind
            if not (kind.startswith("sensor_") or kind == "identifier_outlier"):
                continue
            n = f.magnitude
            ch = f.channel
            if kind == "identifier_outlier":  # in contact for _CONTACT_SAMPLES samples
                if abs(w[0]) > _CONTACT_N:
                    st.setdefault("since", k)
                else:
                    st.pop("since", None)
                if k - st.get("since", k + 1) >= _CONTACT_SAMPLES:
                    self._touch(rec)
                    w[0] += math.copysign(n * self.f_max, w[0])
                    rec["tick"] = k
                    self._end(entry)
                continue
            if kind == "sensor_spike":
                self._touch(rec)
                w[ch] += n * self.f_max
                self._end(entry)
                continue
            if kind == "sensor_bias_drift":  # lasting: ramp, then kept
                self._touch(rec)
                ramp = min(1.0, (k - f.tick + 1) * self.dt / _DRIFT_RAMP_S)
                w[ch] += ramp * n * self.f_max
                continue
            if rec["samples"] >= n:
                self._end(entry)
                continue
            self._touch(rec)
            if kind == "sensor_nan":
                valid = False
                w[:] = math.nan
            elif kind == "sensor_dropout":
                send = False
            elif kind == "sensor_saturation":
                w[ch] = self.sensor_range[ch]
            elif kind == "sensor_stuck":
                if "w" not in st:
                    st["w"] = w.copy()
                w[:] = st["w"]
            elif kind == "sensor_sign_flip":
                w[ch] = -w[ch]
        return send, valid


class SimFaults(FaultInjector):
    """The schedule on a :class:`~spacehil.rt.simdriver.SimDriver`'s measurements (its ``tamper``).

    The run's sample is counted from the first facility tick the driver
    reads. Sensor faults apply to each facility sample (:meth:`sample`, which
    the driver calls every tick, in order), as on the rig emulator: the
    packet's measurement carries its own tick's sample, and the ticks between
    two packets (robot-paced, :meth:`~spacehil.rt.simdriver.SimDriver.fill_sensor_history`)
    each theirs: a sample is faulty only when its tick is, so a schedule whose
    faults have not started leaves the run as it is without one. Robot and
    motion faults apply to the packets (:meth:`__call__`). Kinds:
    :data:`~spacehil.faults.schedule.SIM_KINDS`.

    Parameters
    ----------
    faults : FaultsConfig or list of Fault
    scenario : spacehil.config.Scenario
    duration_s : float, optional
    """

    def __init__(self, faults, scenario, duration_s: float | None = None):
        super().__init__(faults, scenario, SIM_KINDS, duration_s)
        self._tick0: int | None = None
        self._w_last = np.zeros(6)  # the last sample sent and valid
        self._w = np.zeros(6)  # the last sample as faulted
        self._faulted = False  # whether the last sample was changed
        self._sent = True
        self._gone = False
        self._age = 0  # samples since the last one sent
        self._cm = None

    def limits(self, q_limits, rail_min: float, rail_max: float) -> None:
        """Set the joint and rail limits the motion faults read past (the controller's).

        Parameters
        ----------
        q_limits : (6, 2) array
            Joint limits [rad].
        rail_min, rail_max : float
            Rail travel [m].
        """
        self._cm = (np.asarray(q_limits, dtype=np.float64), float(rail_min), float(rail_max))

    def _k(self, tick: int) -> int:
        if self._tick0 is None:
            self._tick0 = tick
        return tick - self._tick0

    def sample(self, tick: int, w: np.ndarray) -> bool:
        """A facility sample of the sensor: apply its sensor faults to ``w`` (in place).

        Parameters
        ----------
        tick : int
            The facility's tick of the sample.
        w : (6,) ndarray
            Its wrench [N, N m] (modified: a dropped sample becomes the last
            one sent).

        Returns
        -------
        bool
            Whether the sample was sent and is valid.
        """
        k = self._k(tick)
        self._start_due(k)
        if not self._active:
            self._w_last[:] = w
            self._age = 0
            self._faulted = False
            self._sent = True
            return True
        send, valid = self.sensor(k, w)
        if not send:  # dropout: the last sample stays, and ages
            self._age += 1
            w[:] = self._w_last
        else:
            self._age = 0
            if valid:
                self._w_last[:] = w
        self._w[:] = w
        self._faulted = True
        self._sent = send
        return send and valid

    def __call__(self, meas, n_read: int) -> bool:
        """The tamper hook: the packet's sample as faulted, and the packet's faults (in place).

        Parameters
        ----------
        meas : numpy.void
            The measurement the SimDriver filled (its tick the last sample's).
        n_read : int
            Reads so far (unused: the sample is ``meas["tick"]``).

        Returns
        -------
        bool
            False: no packet (the robot's is lost, or the robot halted).
        """
        k = self._k(int(meas["tick"]))
        self._start_due(k)
        if self._gone:
            return False
        if self._faulted:
            meas["wrench"][:] = self._w
            if not self._sent:
                meas["sensor_age"] = int(meas["sensor_age"]) + self._age
                meas["status"] = int(meas["status"]) & ~SENSOR_VALID
        if not self._active:
            return True
        ok = True
        for entry in list(self._active):
            f, rec, st = entry
            kind = f.kind
            if kind == "robot_packet_loss":
                if rec["samples"] >= f.magnitude:
                    self._end(entry)
                    continue
                self._touch(rec)
                ok = False
            elif kind == "robot_joint_jump":  # a step of the reading: it stays off
                self._touch(rec)
                meas["q"][min(f.channel, 5)] += math.radians(f.magnitude)
            elif kind == "motion_unreachable":
                self._touch(rec)
                self._gone = True
                ok = False
            elif kind in ("motion_joint_limit", "motion_rail_limit"):
                self._touch(rec)
                _past_limit(meas["q"], f, self._cm)
        return ok


def _past_limit(q, f: Fault, cm) -> None:
    """Put joint ``f.channel`` (or the rail) past its limit by the severity's amount."""
    if cm is None:
        raise RuntimeError("motion faults need the limits (SimFaults.limits)")
    q_lim, r_min, r_max = cm
    if f.kind == "motion_rail_limit":
        q[6] = r_max + f.magnitude * 1e-3
    else:
        j = min(f.channel, 5)
        q[j] = q_lim[j, 1] + math.radians(f.magnitude)


class EmulatorFaults(FaultInjector):
    """The schedule on the wire of a :class:`~spacehil.hw.emulator.RigEmulator`.

    The run's sample is counted from the first on-time RSI answer (the
    controller is live); until then nothing is applied. The emulator calls
    :meth:`tick` every facility sample, :meth:`rdt` for every RDT record,
    :meth:`rob_q` / :meth:`rob_ipoc` while it builds a ``<Rob>`` packet and
    :meth:`rob_send` to send it. Kinds: all
    (:data:`~spacehil.faults.schedule.EMULATOR_KINDS`).

    Parameters
    ----------
    faults : FaultsConfig or list of Fault
    scenario : spacehil.config.Scenario
    duration_s : float, optional
    """

    def __init__(self, faults, scenario, duration_s: float | None = None):
        super().__init__(faults, scenario, EMULATOR_KINDS, duration_s)
        self._k0: int | None = None
        self._k = -1
        self._sample_k = -10
        self._sample = (True, True)
        self._w = np.zeros(6)
        self._held: list[bytes] = []
        self._last_ipoc: int | None = None
        self._cm = None
        self.halt_requested = False

    @property
    def k(self) -> int:
        """The run's sample now (-1 before the first answer)."""
        return self._k

    def tick(self, emu) -> None:
        """A facility sample of the emulator: start due faults.

        Parameters
        ----------
        emu : RigEmulator
        """
        if self._k0 is None:
            if emu.counters()["sen_on_time"] == 0:
                return
            self._k0 = emu._k
            cm = emu.sim.cm
            self._cm = (np.array(cm.q_limits, dtype=np.float64), float(cm.rail_min),
                        float(cm.rail_max))  # fmt: skip
        self._k = emu._k - self._k0
        self._start_due(self._k)

    def rdt(self, wrench) -> tuple[bool, np.ndarray, int]:
        """The record of the current sample: whether to send it, its wrench, its status.

        Parameters
        ----------
        wrench : (6,) array
            The facility's measured wrench [N, N m].

        Returns
        -------
        tuple
            ``(send, wrench, status)``.
        """
        w = self._w
        w[:] = wrench
        if self._k < 0 or not self._active:
            return True, w, 0
        if self._sample_k != self._k:  # once per sample (records above 1 kHz repeat it)
            self._sample = self.sensor(self._k, w)
            self._w_sample = w.copy()
            self._sample_k = self._k
        else:
            w[:] = self._w_sample
        send, valid = self._sample
        return send, w, (0 if valid else NAN_STATUS)

    def _robot_entries(self):
        return [e for e in self._active if not e[0].kind.startswith("sensor_")]

    def rob_q(self, q) -> np.ndarray:
        """The joints and rail the ``<Rob>`` packet reports (a copy when changed).

        Parameters
        ----------
        q : (7,) array
            The facility's actual joints [rad] and rail [m].

        Returns
        -------
        ndarray
        """
        if self._k < 0 or not self._active:
            return q
        out = q
        for entry in self._robot_entries():
            f, rec, _ = entry
            if f.kind == "robot_joint_jump":  # a step of the reading: it stays off
                out = np.array(out)
                self._touch(rec)
                out[min(f.channel, 5)] += math.radians(f.magnitude)
            elif f.kind in ("motion_joint_limit", "motion_rail_limit"):
                out = np.array(out)
                self._touch(rec)
                _past_limit(out, f, self._cm)
            elif f.kind == "motion_unreachable":
                self._touch(rec)
                self.halt_requested = True
        return out

    def rob_ipoc(self, ipoc: int) -> int:
        """The IPOC the ``<Rob>`` packet carries (frozen during ``robot_frozen_ipoc``).

        Parameters
        ----------
        ipoc : int

        Returns
        -------
        int
        """
        out = ipoc
        if self._k >= 0 and self._active:
            for entry in self._robot_entries():
                f, rec, _ = entry
                if f.kind == "robot_frozen_ipoc" and self._last_ipoc is not None:
                    if rec["samples"] >= f.magnitude:
                        self._end(entry)
                        continue
                    self._touch(rec)
                    out = self._last_ipoc
        self._last_ipoc = out
        return out

    def rob_send(self, data: bytes, send) -> None:
        """Send a ``<Rob>`` packet through ``send(data)``: lost, held, doubled or swapped.

        Parameters
        ----------
        data : bytes
            The packet.
        send : callable
            ``send(data)`` puts one datagram on the wire.
        """
        if self._k < 0 or not self._active:
            self._release(send)
            send(data)
            return
        for entry in self._robot_entries():
            f, rec, st = entry
            kind = f.kind
            if kind not in ("robot_packet_loss", "robot_late", "robot_duplicate", "robot_reorder"):
                continue
            if rec["samples"] >= f.magnitude:
                self._end(entry)
                continue
            self._touch(rec)
            if kind == "robot_packet_loss":
                return
            if kind == "robot_late":  # released with the next packet after the n-th
                self._held.append(data)
                return
            if kind == "robot_duplicate":
                send(data)
                send(data)
                return
            if kind == "robot_reorder":
                if "held" not in st:
                    rec["samples"] -= 1  # a pair counts once
                    st["held"] = data
                    return
                send(data)
                send(st.pop("held"))
                return
        self._release(send)
        send(data)

    def _release(self, send) -> None:
        for d in self._held:
            send(d)
        self._held.clear()
