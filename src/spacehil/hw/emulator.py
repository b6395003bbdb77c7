"""The rig emulator: the simulated facility behind real sockets (RSI client, Net F/T server).

What stands in for the rig
--------------------------
The very kernels of the simulated testbed (:mod:`spacehil.facility.sim`,
entry kernels :func:`~spacehil.facility.sim.read` and
:func:`~spacehil.facility.sim.write` on the records of
:func:`spacehil.loop.build_sim`) run in real time, one facility sample
(``sample_time_s``, 1 ms by default) after the other, behind two sockets:

* **the robot controller's RSI client** (:class:`RigEmulator` sends to the
  driver's ``rsi_peer``): every cycle (``cycle_s``, 4 ms by default: a whole
  number of facility samples) it sends one ``<Rob>`` document with the
  emulated robot's axes (``AIPos``, from the facility's actual joints by
  :func:`~spacehil.hw.kuka_rsi.rsi_from_q`), the rail (``EIPos`` E1), the
  flange pose in the robot base frame (``RIst``: X Y Z mm, A B C deg, ZYX
  Euler angles as KUKA's), its count of late answers (``Delay``) and the
  IPOC (a millisecond stamp: ``ipoc0 + n * cycle_ms``). An answer
  (``<Sen>`` echoing that IPOC) that arrives before the next cycle's packet
  is on time (within a cycle of wall-clock time from the packet's sending:
  a boundary the emulator reaches sooner, catching up after a stall of its
  own, waits for the rest); at the next cycle boundary its correction
  becomes the command the facility's robot follows (with the servo lag,
  speed and acceleration limits of the facility model, and the scenario's
  transport delay *less the cycle*: ``robot.transport_delay_s`` counts
  from the packet's sample, RSI's wait for the boundary included, as the
  offline facility counts it from the tick whose command it takes,
  :func:`rsi_robot_delay`; a delay shorter than the cycle is refused). So
  the answer to the packet of sample ``n`` moves the robot from sample ``n
  + 1 + delay`` on, as an offline run with ``robot.command_period_s =
  cycle_s`` moves it with tick ``n``'s command, and as there (the same
  kernel, ``robot.interpolation``) the set point ramps linearly to it over
  the cycle (the robot controller's fine interpolation; ``"hold"``: a
  step). A cycle
  with no on-time answer increments ``Delay`` and the robot repeats the last
  correction (``HOLDON = 1``); an answer for an older IPOC is counted late
  and dropped. After ``timeout_cycles`` consecutive cycles without an
  on-time answer (RSI's ``Timeout``; counted from the first answer unless
  ``timeout_before_first_answer``) the emulated robot stops (state
  ``"timeout"``); an answer with ``Stop = 1`` stops it too (state
  ``"stopped"``). Stopping holds the command at the actual joints of that
  moment (the robot comes to rest through its lag) and ends the RSI
  exchange: no more ``<Rob>`` packets.
* **the ATI Net F/T's RDT server** (on ``netft_bind``, port 49152 by
  default): a start request (``0x0002``) from any client makes it the one
  client (a second one takes the stream over); it then sends one 36-byte
  record every ``1 / netft_rate_hz`` (1 kHz by default, up to 7 kHz) with the
  facility's *measured* wrench (the sensor kernel's lag, noise, bias,
  saturation and quantisation), converted to counts by the emulator's
  :class:`~spacehil.hw.ati_netft.NetFtCalibration`; the record's
  ``ft_sequence`` is the facility's sample count. At a whole number of
  records per sample (1 kHz at 1 ms) the stream is locked to the samples:
  each sample's records go out right after it is computed, before that
  tick's RSI packet (the sensor model is sampled by the facility's clock;
  no extra hold). At other rates the records keep their own schedule with
  the latest sample (zero-order hold). ``0x0000``
  stops the stream, ``0x0042`` biases it (subtracts the present counts).

The sensor noise (``align_noise``, default on) is re-drawn from the start
of the seeded sequence when the driver's first answer comes in: the
samples after that packet's get the noise of an offline run's ticks 1, 2,
..., as the runner's ticks are numbered from that packet on. A loopback
run and the offline run of a scenario then differ by the model and the
timing only, not by the noise draw (the `paper` strategy's CoV moves by
0.02 between seeds).

Pre-roll
--------
The emulated robot must start where the controller's first command puts it.
The emulator therefore runs :func:`spacehil.loop.preroll` on its own
:class:`~spacehil.loop.Sim` before the first packet: that places the robot
on the scenario's initial pose, already following the initial free flight,
exactly as the runner's own pre-roll of the same scenario does. Until the
first answer arrives, the robot holds the pre-roll's last command (the
correction "before any correction").

Timing is Python's (a thread sleeping in ``select`` to each deadline): it
runs late by tens to hundreds of microseconds; :meth:`RigEmulator.latency`
reports how late, and the round trip of the RSI answers. Not real-time code.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time

import numpy as np

from ..boundary import Command
from ..checks import require_positive, require_whole
from ..errors import ConfigError
from ..rt.timing import latency_stats
from .ati_netft import (
    CMD_BIAS,
    CMD_START,
    CMD_STOP,
    RDT_PORT,
    NetFtCalibration,
    NetFtFormatError,
    decode_request,
    encode_record,
)
from .errors import RigError
from .kuka_rsi import (
    RSI_DEFAULT_PORT,
    RsiConfig,
    RsiFormatError,
    format_rob,
    parse_sen,
    q_from_rsi,
    rsi_from_q,
)
from .net import LOOPBACK, format_address, parse_address, resolve, udp_socket

__all__ = [
    "RigEmulator",
    "check_rig_port",
    "emulated_rig",
    "kuka_abc_deg",
    "rsi_robot_delay",
    "rsi_robot_start",
]

_RAD = 180.0 / math.pi
_NOISE_BLOCK = 4096
_TRACE = 1 << 15


def kuka_abc_deg(R) -> tuple[float, float, float]:
    """KUKA's A, B, C angles [deg] of a rotation: ``R = Rz(A) Ry(B) Rx(C)``.

    Parameters
    ----------
    R : sequence of 9 float
        Rotation matrix, row-major.

    Returns
    -------
    tuple of 3 float
    """
    a = math.atan2(R[3], R[0])
    b = math.atan2(-R[6], math.hypot(R[0], R[3]))
    c = math.atan2(R[7], R[8])
    return a * _RAD, b * _RAD, c * _RAD


def rsi_robot_delay(fm, ticks_per_cycle: int, scenario) -> None:
    """Make a facility model an RSI robot's: the scenario's delay includes RSI's cycle.

    ``robot.transport_delay_s`` (and ``rail.transport_delay_s``) is the
    delay from the robot's report (the measurement of tick ``k``) to the
    robot following the command computed on it, as the offline facility
    models it (a command taken at tick ``k`` is followed from tick
    ``k + 1 + delay``) and as :mod:`spacehil.rt.delay_id` measures it on a
    rig. On an RSI robot one cycle of it is the protocol's: the answer to
    the packet of tick ``k`` is taken at the next cycle boundary, ``k +
    ticks_per_cycle``. The robot's own delay behind that boundary is the
    rest, so the model's per-axis ring delay becomes ``delay -
    ticks_per_cycle``, and the robot takes a command once per cycle
    (``cmd_period = ticks_per_cycle``): at each boundary it takes the
    correction and, with ``robot.interpolation = "linear"`` (the
    default), its fine interpolator ramps the set point to it over the
    cycle; ``"hold"`` steps to it (:func:`spacehil.facility.sim.facility_write`).
    So the correction's first tick is ``k + 1 + delay``, as offline, and the
    ramp adds the same ``ticks_per_cycle - 1`` ticks to reach it as offline.
    The facility must take the command at the ticks of the boundaries: a
    caller whose first write is not one sets ``cmd_phase`` (the emulator
    does, after the pre-roll: :func:`rsi_robot_start`).

    Parameters
    ----------
    fm : Record
        The facility model (:func:`spacehil.facility.sim.build_facility`),
        changed in place before the pre-roll.
    ticks_per_cycle : int
        The RSI cycle in samples.
    scenario : spacehil.config.Scenario
        For the error message.

    Raises
    ------
    ValueError
        When a delay is shorter than the cycle (an RSI robot cannot react faster).
    """
    a = fm.arr[0]
    delay = np.asarray(a["axis_delay"]).copy()
    if (delay < ticks_per_cycle).any():
        dt = scenario.sample_time_s
        raise ValueError(
            f"robot.transport_delay_s = {scenario.robot.transport_delay_s:g} s / "
            f"rail.transport_delay_s = {scenario.rail.transport_delay_s:g} s: an RSI robot's "
            f"delay includes its cycle ({ticks_per_cycle * dt:g} s: the answer is taken at the "
            "next cycle boundary), so it cannot be shorter than the cycle"
        )
    a["axis_delay"][:] = delay - ticks_per_cycle
    a["cmd_period"] = ticks_per_cycle


def rsi_robot_start(sim, ticks_per_cycle: int) -> None:
    """Align a pre-rolled RSI robot's facility with the emulator's cycle boundaries.

    The emulator reads sample ``k = 1, 2, ...`` and then writes; the
    correction changes at the samples ``k`` with ``k % ticks_per_cycle ==
    0``, so the facility (``cmd_period = ticks_per_cycle``,
    :func:`rsi_robot_delay`) must take the command at those writes: its
    first write (``k = 1``) is at phase ``1 % ticks_per_cycle``. Until the
    first boundary the robot holds the pre-roll's last command.

    Parameters
    ----------
    sim : spacehil.loop.Sim
        After :func:`spacehil.loop.preroll` (its facility data is changed in place).
    ticks_per_cycle : int
        The RSI cycle in samples.
    """
    fd = sim.fd.arr[0]
    fd["cmd_phase"] = 1 % ticks_per_cycle
    fd["cmd_hold"][:] = sim.cd.q_cmd
    fd["cmd_from"][:] = sim.cd.q_cmd


def _fault_hook(faults, scenario):
    """The emulator's fault injector: ``faults`` or the scenario's ``[faults]`` (None: none)."""
    if faults is None:
        faults = getattr(scenario, "faults", None)
    if faults is None:
        return None
    from ..faults.inject import EmulatorFaults

    return faults if isinstance(faults, EmulatorFaults) else EmulatorFaults(faults, scenario)


class RigEmulator:
    """The simulated facility as a rig: an RSI client and a Net F/T RDT server over UDP.

    Parameters
    ----------
    scenario : spacehil.config.Scenario, str or pathlib.Path
        The scenario (or its TOML file) whose facility is emulated.
    rsi_peer : str or tuple
        The RSI driver's ``HOST:PORT`` (where the packets go; default
        ``127.0.0.1:59152``).
    netft_bind : str or tuple
        Where the emulated sensor listens (default ``127.0.0.1:49152``).
    cycle_s : float
        The RSI cycle [s]: a whole number of the scenario's samples.
    rsi : RsiConfig, optional
        Tag names, joint mapping, correction mode and ``timeout_cycles``
        (the emulated controller's RSI ``Timeout``); its ``cycle_s``,
        ``bind`` and ``peer`` are not used.
    rsi_bind : str or tuple
        The emulated controller's own ``HOST:PORT`` (default ``127.0.0.1:0``).
    netft_rate_hz : float
        RDT records per second (1 to 7000).
    calibration : NetFtCalibration, optional
        The emulated sensor's counts per unit (default :class:`NetFtCalibration`).
    timeout_cycles : int, optional
        Override of ``rsi.timeout_cycles``.
    ipoc0 : int
        The first packet's IPOC.
    seed : int, optional
        Seed of the sensor noise (default the scenario's).
    timeout_before_first_answer : bool
        Count the Timeout from the first packet (True) or only once the
        driver has answered once (False, the default: the emulator may be
        started before the driver, as an operator starts the PC side before
        the robot program; until then the robot holds and ``Delay`` counts).
    align_noise : bool
        Draw the sensor noise of the samples after the first answered packet
        from the start of the seeded sequence, in the offline run's order:
        the runner's tick ``k`` then gets the noise of an offline run's tick
        ``k``, so that a loopback run and the offline run of a scenario differ
        by the model and the timing only, not by the noise draw (the noise
        before the first answer is the sequence from the emulator's start).
    faults : FaultsConfig, list of Fault or EmulatorFaults, optional
        A fault schedule applied on the wire (:mod:`spacehil.faults`; default
        the scenario's ``[faults]``); an emulated robot that halts on a fault
        is in state ``"fault"``. The injector is :attr:`faults`.
    """

    def __init__(
        self,
        scenario,
        rsi_peer=f"{LOOPBACK}:{RSI_DEFAULT_PORT}",
        netft_bind=f"{LOOPBACK}:{RDT_PORT}",
        cycle_s: float = 0.004,
        rsi: RsiConfig | None = None,
        rsi_bind=f"{LOOPBACK}:0",
        netft_rate_hz: float = 1000.0,
        calibration: NetFtCalibration | None = None,
        timeout_cycles: int | None = None,
        ipoc0: int = 1_000_000,
        seed: int | None = None,
        timeout_before_first_answer: bool = False,
        faults=None,
        align_noise: bool = True,
    ):
        from ..config import as_scenario

        scenario = as_scenario(scenario)
        self.scenario = scenario
        self.rsi = rsi or RsiConfig()
        require_positive("cycle_s", cycle_s)
        self.cycle_s = float(cycle_s)
        dt = scenario.sample_time_s
        self.ticks_per_cycle = round(self.cycle_s / dt)
        if self.ticks_per_cycle < 1 or abs(self.ticks_per_cycle * dt - self.cycle_s) > 1e-9:
            raise ValueError(
                f"cycle_s = {self.cycle_s:g} s is not a whole number of the scenario's "
                f"samples ({dt:g} s)"
            )
        if not isinstance(self.rsi, RsiConfig):
            raise ConfigError(f"rsi: expected an RsiConfig, got {rsi!r}")
        if calibration is not None and not isinstance(calibration, NetFtCalibration):
            raise ConfigError(f"calibration: expected a NetFtCalibration, got {calibration!r}")
        for name, v, least in (("timeout_cycles", timeout_cycles, 1), ("ipoc0", ipoc0, 0),
                               ("seed", seed, 0)):  # fmt: skip
            require_whole(name, v, least)
        if isinstance(netft_rate_hz, bool) or not isinstance(netft_rate_hz, int | float):
            raise ConfigError(f"netft_rate_hz: must be a number, got {netft_rate_hz!r}")
        if not 1.0 <= netft_rate_hz <= 7000.0:
            raise ValueError(f"netft_rate_hz = {netft_rate_hz:g}: must be within 1..7000")
        self.netft_rate_hz = float(netft_rate_hz)
        per_tick = self.netft_rate_hz * dt
        # a whole number of records per facility sample: the stream is locked to the samples
        # (each sample's records go out as it is computed, before that tick's RSI packet)
        self._rdt_per_tick = round(per_tick) if abs(per_tick - round(per_tick)) < 1e-9 else 0
        self.calibration = calibration or NetFtCalibration()
        self.timeout_cycles = int(
            self.rsi.timeout_cycles if timeout_cycles is None else timeout_cycles
        )
        self.ipoc0 = int(ipoc0)
        self.ipoc_step = max(1, round(self.cycle_s * 1000.0))
        self.timeout_before_first_answer = bool(timeout_before_first_answer)
        self._rsi_peer = parse_address(rsi_peer)
        self._rsi_bind = parse_address(rsi_bind)
        self._netft_bind = parse_address(netft_bind)
        self._seed = scenario.seed if seed is None else seed
        self._rng = np.random.default_rng(self._seed)
        self.align_noise = bool(align_noise)
        self._noise_k0: int | None = None  # the sample of the first answered packet
        self._ipoc_k = np.full((64, 2), -1, dtype=np.int64)  # (IPOC, sample) of the last packets
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._done = threading.Event()
        self.error: BaseException | None = None
        self._rsi_sock: socket.socket | None = None
        self._netft_sock: socket.socket | None = None
        self._sim = None
        self._build()
        self.faults = _fault_hook(faults, scenario)

    # -- set-up -----------------------------------------------------------------

    def _build(self) -> None:
        from ..logcols import n_columns
        from ..loop import build_sim, preroll
        from ..session import preroll_ticks
        from ..status import message

        sc = self.scenario
        sim = build_sim(sc)
        rsi_robot_delay(sim.fm, self.ticks_per_cycle, sc)
        st = preroll(sim, preroll_ticks(sc))
        if st != 0:
            raise RigError(f"emulator: the pre-roll of {sc.name!r} failed: {message(st)}")
        self._sim = sim
        self._cmd = Command()
        self._cmd.arr[0]["q"][:] = sim.cd.q_cmd  # the pre-roll's last command: held until answered
        rsi_robot_start(sim, self.ticks_per_cycle)
        self._warm_up()
        self._log = np.zeros((1, n_columns()))
        self._noise = self._rng.standard_normal((_NOISE_BLOCK, 6))
        self._noise_i = 0
        self._k = 0
        self._state = "idle"
        self._awaiting: int | None = None  # IPOC of the last packet sent
        self._t_sent = 0.0
        self._answer = None  # the on-time answer of the awaited packet
        self._n_sent = 0
        self._delay = 0
        self._consecutive = 0
        self._armed = self.timeout_before_first_answer
        self._ref_axes: tuple | None = None
        self._ref_ext: tuple | None = None
        self._rtt = np.zeros(1 << 16)
        self._n_rtt = 0
        self._tick_late = np.zeros(1 << 16)
        self._n_tick_late = 0
        self._trace_t = np.zeros(_TRACE)
        self._trace_target = np.zeros((_TRACE, 7))
        self._trace_q = np.zeros((_TRACE, 7))
        self._n_trace = 0
        self._client = None
        self._rdt_seq = 0
        self._rdt_left: int | None = None
        self._bias_counts = (0,) * 6
        self._c = dict.fromkeys(
            (
                "ticks", "rob_sent", "sen_received", "sen_on_time", "late_cycles",
                "late_answers", "duplicate_answers", "unexpected_answers", "malformed",
                "strangers", "rdt_sent", "netft_requests", "netft_bad_requests",
                "netft_clipped", "netft_takeovers", "overruns", "socket_errors",
            ),
            0,
        )  # fmt: skip

    def _warm_up(self) -> None:
        """Load (or compile) the kernels the loop calls, on copies: no stall at the first tick."""
        from ..facility import sim as fsim
        from ..logcols import n_columns
        from ..robot.kinematics import fk

        s = self._sim
        fm, fd, meas = s.fm.arr.copy(), s.fd.arr.copy(), s.meas.arr.copy()
        fsim.read(fm, fd, np.zeros(6), meas, np.zeros((1, n_columns())), 0)
        fsim.write(fm, fd, self._cmd.arr.copy())
        fk(s.fm.dh, np.zeros(6))

    @property
    def sim(self):
        """The emulator's own :class:`~spacehil.loop.Sim` (its facility is the rig's truth)."""
        return self._sim

    @property
    def state(self) -> str:
        """The RSI exchange: ``"idle"``, ``"running"``, ``"stopped"`` (Stop), ``"timeout"``.

        Or ``"fault"``: halted by a scheduled fault (``motion_unreachable``).
        """
        return self._state

    @property
    def rsi_address(self) -> tuple | None:
        """The emulated controller's own ``(host, port)`` (None before :meth:`start`)."""
        return self._rsi_sock.getsockname() if self._rsi_sock is not None else None

    @property
    def netft_address(self) -> tuple | None:
        """The emulated sensor's ``(host, port)`` (None before :meth:`start`)."""
        return self._netft_sock.getsockname() if self._netft_sock is not None else None

    @property
    def rsi_peer(self) -> tuple:
        """The RSI driver's ``(host, port)``, the packets' destination (set it before start)."""
        return self._rsi_peer

    @rsi_peer.setter
    def rsi_peer(self, address) -> None:
        if self._thread is not None:
            raise RigError("rsi_peer: the emulator is running; set it before start()")
        self._rsi_peer = parse_address(address)

    def bind(self) -> None:
        """Bind the emulated sensor's and controller's sockets (:meth:`start` does it if not yet).

        Bound first, a ``netft_bind`` of ``HOST:0`` has its OS-assigned port in
        :attr:`netft_address` before the driver that reads it is built
        (:func:`emulated_rig`). Nothing is sent until :meth:`start`.

        Raises
        ------
        RigError
            If a socket cannot be bound (the message names the address).
        """
        if self._netft_sock is not None:
            return
        netft = udp_socket(self._netft_bind, "emulated Net F/T")
        try:
            self._rsi_sock = udp_socket(self._rsi_bind, "emulated RSI client")
        except RigError:
            netft.close()
            raise
        self._netft_sock = netft
        for s in (self._netft_sock, self._rsi_sock):
            s.setblocking(False)

    def start(self, duration_s: float | None = None) -> None:
        """Bind the sockets (unless :meth:`bind` did) and start the emulator's thread.

        Parameters
        ----------
        duration_s : float, optional
            Stop by itself after this long [s] (None: run until :meth:`stop`).

        Raises
        ------
        RigError
            If a socket cannot be bound (the message names the address).
        """
        if self._thread is not None:
            raise RigError("emulator already started")
        self.bind()
        self._peer_ip = resolve(self._rsi_peer)
        n = None if duration_s is None else max(1, round(duration_s / self.scenario.sample_time_s))
        self._stop.clear()
        self._done.clear()
        self._thread = threading.Thread(target=self._main, args=(n,), name="rig-emulator")
        self._thread.daemon = True
        self._thread.start()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until the emulator ends by itself (its duration) or fails.

        Parameters
        ----------
        timeout_s : float, optional
            Longest wait [s] (None: no limit).

        Returns
        -------
        bool
            True if it has ended.
        """
        return self._done.wait(timeout_s)

    def stop(self) -> None:
        """Stop the thread, close the sockets; re-raise an error the thread met."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        for s in (self._rsi_sock, self._netft_sock):
            if s is not None:
                s.close()
        self._rsi_sock = self._netft_sock = None
        if self.error is not None:
            err, self.error = self.error, None
            raise RigError(f"emulator failed: {type(err).__name__}: {err}") from err

    def run(self, duration_s: float | None = None) -> None:
        """Run in the foreground until the duration ends (or Ctrl-C), then stop.

        Parameters
        ----------
        duration_s : float, optional
            How long [s] (None: until interrupted).
        """
        self.start(duration_s)
        try:
            for _ in range(10**9):
                if self.wait(0.2):
                    break
        finally:
            self.stop()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    # -- the loop ---------------------------------------------------------------

    def _main(self, n_ticks: int | None) -> None:
        try:
            self._loop(n_ticks)
        except BaseException as exc:  # reported by stop()
            self.error = exc
        finally:
            self._done.set()

    def _loop(self, n_ticks: int | None) -> None:
        dt = self.scenario.sample_time_s
        socks = [self._rsi_sock, self._netft_sock]
        self._state = "running"
        t0 = time.perf_counter()
        next_tick = t0
        self._next_rdt = t0
        ended = False
        for _ in range(1 << 62):
            if self._stop.is_set() or ended:
                return
            now = time.perf_counter()
            if now >= next_tick:
                late = now - next_tick
                self._tick_late[self._n_tick_late % self._tick_late.size] = late
                self._n_tick_late += 1
                self._facility_tick(next_tick)
                next_tick += dt
                if late > 50 * dt:  # far behind (a stall): take up the schedule again
                    self._c["overruns"] += 1
                    next_tick = time.perf_counter() + dt
                ended = n_ticks is not None and self._k >= n_ticks
                continue
            if self._client is not None and now >= self._next_rdt and not self._rdt_per_tick:
                self._send_due_rdt(now)
                continue
            if self._client is None or self._rdt_per_tick:
                self._next_rdt = max(self._next_rdt, now)
                wake = next_tick
            else:
                wake = min(next_tick, self._next_rdt)
            timeout = wake - time.perf_counter()
            if timeout > 0.0:
                ready, _, _ = select.select(socks, [], [], timeout)
            else:
                ready = socks
            if self._rsi_sock in ready:
                self._drain_rsi()
            if self._netft_sock in ready:
                self._drain_netft()

    def _send_due_rdt(self, t: float) -> None:
        """Send the RDT records due by time ``t`` (a stall is taken up, not replayed).

        A stream locked to the facility's samples sends that tick's records.
        """
        if self._rdt_per_tick:
            for _ in range(self._rdt_per_tick):
                if self._client is None:
                    return
                self._send_rdt()
            return
        period = 1.0 / self.netft_rate_hz
        for _ in range(8):
            if self._client is None or self._next_rdt > t:
                return
            self._send_rdt()
            self._next_rdt += period
        if t - self._next_rdt > 50 * period:
            self._next_rdt = t + period

    def _facility_tick(self, t_tick: float) -> None:
        """One facility sample: read (robot, contact, sensor), its F/T records, RSI, write."""
        from ..facility import sim as fsim

        s = self._sim
        if self._noise_i >= _NOISE_BLOCK:
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 6))
            self._noise_i = 0
        noise = self._noise[self._noise_i]
        self._noise_i += 1
        fsim.read(s.fm.arr, s.fd.arr, noise, s.meas.arr, self._log, 0)
        self._k += 1
        self._c["ticks"] += 1
        if self.faults is not None:  # the fault schedule (spacehil.faults.inject)
            self.faults.tick(self)
            if self.faults.halt_requested and self._state == "running":
                self._halt("fault")
        if self._client is not None:  # the sample is out before the robot's packet of the tick
            self._send_due_rdt(t_tick)
        if self._k % self.ticks_per_cycle == 0:
            self._rsi_cycle()
        fsim.write(s.fm.arr, s.fd.arr, self._cmd.arr)

    def _halt(self, state: str) -> None:
        self._state = state
        self._cmd.arr[0]["q"][:] = self._sim.meas.arr[0]["q"]
        self._sim.fd.arr[0]["cmd_phase"] = 0  # taken at this tick's write, not the next boundary
        self._awaiting = None

    def _target_of(self, sen) -> np.ndarray | None:
        """The joint target an answer commands (None: unusable)."""
        cfg = self.rsi
        ak = sen.ak_deg
        n_ext = len(cfg.tags.ext_names)
        old_axes, old_ext = rsi_from_q(self._cmd.arr[0]["q"], cfg)
        if self.rsi.correction == "relative":
            axes = tuple(r + a for r, a in zip(self._ref_axes, ak, strict=True))
            ext = list(old_ext)
            for i in range(min(n_ext, len(sen.ek_mm))):
                if not math.isnan(sen.ek_mm[i]):
                    ext[i] = self._ref_ext[i] + sen.ek_mm[i]
        else:
            axes = ak
            ext = list(old_ext)
            for i in range(min(n_ext, len(sen.ek_mm))):
                if not math.isnan(sen.ek_mm[i]):
                    ext[i] = sen.ek_mm[i]
        q = q_from_rsi(axes, ext, cfg)
        return q if np.all(np.isfinite(q)) else None

    def _rsi_cycle(self) -> None:
        """A cycle boundary: take the on-time answer (or count the miss), send the next packet."""
        if self._state != "running":
            return
        c = self._c
        if self._awaiting is not None:
            if self._answer is None and self._noise_k0 is not None:  # once the driver answers
                self._await_answer()
            sen = self._answer
            if sen is None:  # HOLDON: the last correction stays
                self._delay += 1
                c["late_cycles"] += 1
                if self._armed:
                    self._consecutive += 1
                if self._consecutive >= self.timeout_cycles:
                    self._halt("timeout")
                    return
            else:
                self._consecutive = 0
                self._armed = True
                c["sen_on_time"] += 1
                q = self._target_of(sen)
                if q is None:
                    c["malformed"] += 1
                else:
                    self._cmd.arr[0]["q"][:] = q
                if sen.stop:
                    self._halt("stopped")
                    return
        self._send_rob()

    def _send_rob(self) -> None:
        from ..robot.kinematics import fk

        s = self._sim
        cfg = self.rsi
        q = s.meas.arr[0]["q"]
        fh = self.faults
        axes, ext = rsi_from_q(q if fh is None else fh.rob_q(q), cfg)
        d = cfg.decimals
        axes = tuple(round(a, d) for a in axes)
        ext = tuple(round(e, d) for e in ext)
        if self._ref_axes is None:  # the reference of relative corrections: as the driver reads it
            self._ref_axes, self._ref_ext = axes, ext
        R, p = fk(s.fm.dh, np.ascontiguousarray(q[:6]))
        cart = (p[0] * 1e3, p[1] * 1e3, p[2] * 1e3, *kuka_abc_deg(R))
        ipoc = self.ipoc0 + self._n_sent * self.ipoc_step
        if fh is not None:
            ipoc = fh.rob_ipoc(ipoc)
        data = format_rob(ipoc, axes, ext, cart, self._delay, cfg.tags, d)
        self._awaiting = ipoc
        self._ipoc_k[self._n_sent % self._ipoc_k.shape[0]] = (ipoc, self._k)
        self._answer = None
        self._n_sent += 1
        i = self._n_trace % _TRACE
        self._trace_t[i] = self._k * self.scenario.sample_time_s
        self._trace_target[i] = self._cmd.arr[0]["q"]
        self._trace_q[i] = q
        self._n_trace += 1
        self._t_sent = time.perf_counter()
        if fh is not None:
            fh.rob_send(data, self._send_rob_data)
        else:
            self._send_rob_data(data)

    def _send_rob_data(self, data: bytes) -> None:
        try:
            self._rsi_sock.sendto(data, self._peer_ip)
            self._c["rob_sent"] += 1
        except OSError:
            self._c["socket_errors"] += 1

    def _drain_rsi(self) -> None:
        c = self._c
        for _ in range(64):
            try:
                data, addr = self._rsi_sock.recvfrom(self.rsi.max_packet_bytes + 1)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable while the driver is not up yet
                c["socket_errors"] += 1
                continue
            t = time.perf_counter()
            if addr[0] != self._peer_ip[0] or addr[1] != self._peer_ip[1]:
                c["strangers"] += 1
                continue
            try:
                sen = parse_sen(data, self.rsi.tags, self.rsi.max_packet_bytes)
            except RsiFormatError:
                c["malformed"] += 1
                continue
            c["sen_received"] += 1
            if self._noise_k0 is None:
                self._first_answer(sen.ipoc)
            if self._awaiting is None or sen.ipoc < self._awaiting:
                c["late_answers"] += 1
            elif sen.ipoc > self._awaiting:
                c["unexpected_answers"] += 1
            elif self._answer is not None:
                c["duplicate_answers"] += 1
            else:
                self._answer = sen
                self._rtt[self._n_rtt % self._rtt.size] = t - self._t_sent
                self._n_rtt += 1

    def _await_answer(self) -> None:
        """At a cycle boundary with no answer yet: wait for it until a cycle after the packet left.

        The driver has one cycle of wall-clock time from the packet's sending;
        a boundary that comes sooner (the emulator catching up after a stall of
        its own) waits for the rest of it, so the emulator's lateness is not
        counted against the driver.
        """
        end = self._t_sent + self.cycle_s
        for _ in range(1000):
            left = end - time.perf_counter()
            if left <= 0.0 or self._answer is not None:
                return
            ready, _, _ = select.select([self._rsi_sock, self._netft_sock], [], [], left)
            if self._rsi_sock in ready:
                self._drain_rsi()
            if self._netft_sock in ready:
                self._drain_netft()

    def _first_answer(self, ipoc: int) -> None:
        """The runner's tick 0 is the sample of the first packet it answered: noise from there."""
        hit = np.flatnonzero(self._ipoc_k[:, 0] == ipoc)
        k0 = int(self._ipoc_k[hit[0], 1]) if hit.size else self._k
        self._noise_k0 = k0
        if not self.align_noise:
            return
        self._rng = np.random.default_rng(self._seed)
        skip = self._k + 1 - k0  # the next sample is the runner's tick `skip`
        self._noise = self._rng.standard_normal((_NOISE_BLOCK, 6))
        for _ in range(skip // _NOISE_BLOCK):
            self._noise = self._rng.standard_normal((_NOISE_BLOCK, 6))
        self._noise_i = skip % _NOISE_BLOCK

    def _drain_netft(self) -> None:
        c = self._c
        for _ in range(64):
            try:
                data, addr = self._netft_sock.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                c["socket_errors"] += 1
                continue
            c["netft_requests"] += 1
            try:
                command, count = decode_request(data)
            except NetFtFormatError:
                c["netft_bad_requests"] += 1
                continue
            if command == CMD_START:
                if self._client is not None and self._client != addr:
                    c["netft_takeovers"] += 1
                self._client = addr
                self._rdt_seq = 0
                self._rdt_left = count or None
            elif command == CMD_STOP:
                if addr == self._client:
                    self._client = None
            elif command == CMD_BIAS:
                raw, _ = self.calibration.to_counts(self._sim.meas.arr[0]["wrench"])
                self._bias_counts = raw
            else:
                c["netft_bad_requests"] += 1

    def _send_rdt(self) -> None:
        wrench, status = self._sim.meas.arr[0]["wrench"], 0
        if self.faults is not None:
            send, wrench, status = self.faults.rdt(wrench)
            if not send:  # a dropout: the sensor's sequence goes on
                self._rdt_seq += 1
                return
        raw, clipped = self.calibration.to_counts(wrench)
        if clipped:
            self._c["netft_clipped"] += 1
        b = self._bias_counts
        counts = tuple(min(max(r - o, -(2**31)), 2**31 - 1) for r, o in zip(raw, b, strict=True))
        self._rdt_seq += 1
        data = encode_record(self._rdt_seq, self._k, status, counts)
        try:
            self._netft_sock.sendto(data, self._client)
            self._c["rdt_sent"] += 1
        except OSError:
            self._c["socket_errors"] += 1
        if self._rdt_left is not None:
            self._rdt_left -= 1
            if self._rdt_left <= 0:
                self._client = None

    # -- reports ----------------------------------------------------------------

    def counters(self) -> dict:
        """Counted events of both sockets and the schedule.

        Returns
        -------
        dict
            ``ticks`` (facility samples), ``rob_sent``, ``sen_received``,
            ``sen_on_time``, ``late_cycles`` (cycles without an on-time
            answer: the ``Delay`` reported), ``late_answers`` (for an older
            IPOC, dropped), ``duplicate_answers``, ``unexpected_answers``,
            ``malformed``, ``strangers``, ``rdt_sent``, ``netft_requests``,
            ``netft_bad_requests``, ``netft_clipped``, ``netft_takeovers``,
            ``overruns`` (schedule stalls taken up), ``socket_errors``,
            ``consecutive_missed``, ``state``.
        """
        out = dict(self._c)
        out["consecutive_missed"] = self._consecutive
        out["state"] = self._state
        return out

    def trace(self) -> dict:
        """Per RSI cycle sent: the time, the command the robot followed and its actual joints.

        Returns
        -------
        dict
            ``t_s`` (facility time of the packet), ``target`` and ``q``
            (``(n, 7)``: command in force and actual joints, DH [rad] and rail
            [m]) of the last 32768 cycles.
        """
        n = min(self._n_trace, _TRACE)
        start = self._n_trace - n
        idx = (np.arange(n) + start) % _TRACE
        return {
            "t_s": self._trace_t[idx].copy(),
            "target": self._trace_target[idx].copy(),
            "q": self._trace_q[idx].copy(),
        }

    def latency(self) -> dict:
        """Latency statistics [µs]: RSI round trip, facility-tick lateness.

        Returns
        -------
        dict
            ``rsi_round_trip_us`` (packet sent to its on-time answer
            received) and ``tick_late_us`` (each facility sample's start
            behind its deadline), each a
            :class:`~spacehil.rt.timing.LatencyStats` (None without samples).
        """

        def stats(buf, n):
            n = min(n, buf.size)
            return latency_stats(buf[:n] * 1e6) if n else None

        return {
            "rsi_round_trip_us": stats(self._rtt, self._n_rtt),
            "tick_late_us": stats(self._tick_late, self._n_tick_late),
        }

    def __repr__(self) -> str:
        peer = format_address(self._rsi_peer)
        return (
            f"RigEmulator({self.scenario.name!r}, RSI -> {peer} every "
            f"{self.cycle_s * 1e3:g} ms, Net F/T {format_address(self._netft_bind)} "
            f"at {self.netft_rate_hz:g} Hz, {self._state})"
        )


def check_rig_port(port, name: str = "port") -> None:
    """Refuse an emulated rig's port that is not 0 (OS-assigned) or 1..65534.

    Parameters
    ----------
    port : int
        The RSI port; the Net F/T takes ``port + 1``.
    name : str
        How the message names it (``"port (--port)"`` for a command line's).

    Raises
    ------
    ConfigError
        ``port: must be 0 (OS-assigned) or 1..65534 ..., got ...``.
    """
    if isinstance(port, bool) or not isinstance(port, (int, np.integer)) or not 0 <= port <= 65534:
        raise ConfigError(f"{name}: must be 0 (OS-assigned ports) or 1..65534 (the Net F/T "
                          f"on port + 1), got {port!r}")  # fmt: skip


def emulated_rig(scenario, *, port: int = 0, cycle_s: float = 0.004, open_timeout_s: float = 5.0,
                 **emulator_options):  # fmt: skip
    """A rig emulator and the rig driver that talks to it, both on 127.0.0.1.

    Parameters
    ----------
    scenario : spacehil.config.Scenario, str or pathlib.Path
    port : int
        0 (the default): every socket on a port the OS assigns. The emulator's
        sockets are bound and the driver's RSI socket is open on return, so
        that each side knows the other's address: no port is chosen first and
        bound later (where another process could take it in between), and two
        runs on one machine never clash. ``N`` in 1..65534: RSI on ``N``, the
        Net F/T on ``N + 1``, nothing bound yet (for a driver in another
        process, which needs the ports before either side binds).
    cycle_s : float
        The RSI cycle [s], for both sides.
    open_timeout_s : float
        How long the driver waits for the sensor's first record at open.
    **emulator_options
        Further keywords of :class:`RigEmulator` (``faults``, ``timeout_cycles``, ...).

    Returns
    -------
    (RigEmulator, spacehil.hw.rig.RigDriver)
        The emulator, not started, and the driver, for
        :func:`spacehil.rt.runner.run_hil` to open (its RSI side may be open
        already; opening it again is a no-op). :meth:`RigEmulator.stop` and
        the driver's ``close`` release them whether or not they ran.

    Raises
    ------
    ConfigError
        When ``port`` is outside 0..65534 (:func:`check_rig_port`).
    RigError
        When a socket cannot be bound; nothing is left bound.
    """
    from ..config import as_scenario
    from .rig import make_driver

    check_rig_port(port)
    scenario = as_scenario(scenario)
    if port:
        rsi, ft = f"{LOOPBACK}:{port}", f"{LOOPBACK}:{port + 1}"
        emu = RigEmulator(scenario, rsi_peer=rsi, netft_bind=ft, cycle_s=cycle_s,
                          **emulator_options)  # fmt: skip
        return emu, make_driver(scenario, rsi, ft, cycle_s=cycle_s, open_timeout_s=open_timeout_s)
    emu = RigEmulator(scenario, rsi_peer=f"{LOOPBACK}:{RSI_DEFAULT_PORT}",
                      netft_bind=f"{LOOPBACK}:0", cycle_s=cycle_s, **emulator_options)  # fmt: skip
    drv = None
    try:
        emu.bind()
        ft = format_address(emu.netft_address)
        drv = make_driver(scenario, f"{LOOPBACK}:0", ft, cycle_s=cycle_s,
                          open_timeout_s=open_timeout_s)  # fmt: skip
        drv.rsi.open()  # listening before the emulated controller sends its first packet
        emu.rsi_peer = drv.rsi.address
    except BaseException:
        if drv is not None:
            drv.close()
        emu.stop()
        raise
    return emu, drv
