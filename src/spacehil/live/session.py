"""The runner's side of the live page: the ring, the web process, the per-cycle calls.

:class:`LiveSession` creates the telemetry ring (:mod:`spacehil.live.ring`)
and starts the web server (:mod:`spacehil.live.server`) as a separate
process (``python -m spacehil.live.server``), niced, before the runner's
real-time set-up (a forked process would inherit SCHED_FIFO; the web
process also drops a real-time policy it finds). The loop then makes two
calls per cycle:

* :meth:`LiveSession.stop_requested` where the monitor's code is computed
  (one read of a shared int64: the page's Stop button);
* :meth:`LiveSession.publish` after the reply has been sent (one compiled
  call copying the cycle's log rows into the ring).

Neither waits on the web process: if it dies or stalls, the loop writes
into the ring as before and the log is complete. :meth:`LiveSession.finish`
writes the final state (from the run's summary) for the page, and
:meth:`LiveSession.close` ends the web process and removes the ring.

:class:`EmulatorProbe` does the same for ``spacehil emulate``: a thread
samples what the emulator's facility knows (measured and true force, the
robot's tool velocity, penetration, energy, the RSI counters) at 200 Hz.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from . import ring as R

__all__ = ["LiveSession", "EmulatorProbe", "DEFAULT_PORT"]

#: The page's default port.
DEFAULT_PORT = 8050


class LiveSession:
    """The live page of one run: a telemetry ring and its web process.

    Parameters
    ----------
    scenario : spacehil.config.Scenario
        The run's scenario (the page's title, the contact normal, the truth).
    host : str
        Address the page binds (default ``127.0.0.1``: this machine only).
    port : int
        Its port (0: any free port; :attr:`url` says which).
    mode : {"hil", "emulate"}
        What feeds the ring: the real-time runner or the rig emulator.
    truth : bool
        Let the web process simulate the ground truth for the collision table.
    capacity : int
        Ring rows (ticks).
    start_timeout_s : float
        The longest wait for the web server to bind.
    avoid_cpu : int, optional
        A CPU the web process must not run on (default: the last allowed
        one, where the runner pins its loop; -1: no pinning).
    """

    def __init__(
        self,
        scenario,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        *,
        mode: str = "hil",
        truth: bool = True,
        capacity: int = 16384,
        start_timeout_s: float = 60.0,
        avoid_cpu: int | None = None,
    ):
        if not 0 <= int(port) < 65536:
            raise ConfigError(f"--port {port}: must be 0..65535 (0: any free port)")
        if mode not in ("hil", "emulate"):
            raise ConfigError(f"live mode {mode!r}: expected 'hil' or 'emulate'")
        self.scenario = scenario
        self.host = host
        self.port = int(port)
        self.mode = mode
        self.truth = truth
        self.capacity = int(capacity)
        self.start_timeout_s = float(start_timeout_s)
        if avoid_cpu is None:
            allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else {-1}
            avoid_cpu = max(allowed)
        self.avoid_cpu = int(avoid_cpu)
        self.ring: R.TelemetryRing | None = None
        self.process: subprocess.Popen | None = None
        self._pub = None
        self._scenario_file: Path | None = None
        self.web_exit: int | None = None

    # -- the web process ----------------------------------------------------------

    def start(self) -> str:
        """Create the ring, start the web process and wait until it serves.

        Returns
        -------
        str
            The page's URL.

        Raises
        ------
        spacehil.errors.ConfigError
            When the server cannot bind (the port is taken, a bad host) or
            does not start in time; its message is in the error.
        """
        _warm_up()  # compile (or load) the loop's publish now, not in the real-time set-up
        self.ring = R.TelemetryRing.create(self.capacity)
        self.ring.header[R.H_RUNNER_PID] = os.getpid()
        self._scenario_file = self.ring.path.with_name(self.ring.path.name + ".json")
        fd = os.open(self._scenario_file, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="utf-8") as f:  # the ring's own mode: the user's
            f.write(self.scenario.model_dump_json())
        cmd = [
            sys.executable, "-m", "spacehil.live.server", "--ring", str(self.ring.path),
            "--scenario", str(self._scenario_file), "--host", self.host, "--port",
            str(self.port), "--mode", self.mode, "--parent", str(os.getpid()),
            "--avoid-cpu", str(self.avoid_cpu),
        ]  # fmt: skip
        if not self.truth:
            cmd.append("--no-truth")
        self.process = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE
        )
        t_end = time.monotonic() + self.start_timeout_s
        while self.ring.header[R.H_WEB_PORT] == 0:
            rc = self.process.poll()
            if rc is not None:
                err = self.process.stderr.read().decode(errors="replace").strip()
                self._cleanup_files()
                raise ConfigError(
                    f"live page on {self.host}:{self.port}: the web server exited ({rc}): "
                    f"{err.splitlines()[-1] if err else 'no message'}"
                )
            if time.monotonic() > t_end:
                self.close(hold_s=0.0)
                raise ConfigError(
                    f"live page on {self.host}:{self.port}: the web server did not start in "
                    f"{self.start_timeout_s:g} s"
                )
            time.sleep(0.02)
        self.port = int(self.ring.header[R.H_WEB_PORT])
        # its stderr is no longer read: let it go to ours (a pipe nobody reads could fill)
        threading.Thread(target=_drain, args=(self.process.stderr,), daemon=True).start()
        return self.url

    @property
    def url(self) -> str:
        """The page's address (``http://HOST:PORT/``)."""
        host = self.host if ":" not in self.host else f"[{self.host}]"
        return f"http://{host}:{self.port}/"

    @property
    def web_pid(self) -> int | None:
        """The web process's id (None before :meth:`start`)."""
        return None if self.process is None else self.process.pid

    # -- the loop's calls -----------------------------------------------------------

    def bind(
        self,
        log,
        pacing_robot: bool,
        period_ns: int,
        ticks_per_cycle: int,
        driver=None,
        max_rows: int | None = None,
    ) -> None:
        """Before the real-time set-up: resolve the compiled publish for the runner's log.

        Starts the web process first if :meth:`start` was not called (so the
        caller must not have switched to a real-time policy yet: a forked
        process inherits it). Marks the ring running.

        Parameters
        ----------
        log : (n, n_columns) array
            The runner's log buffer (the very array :meth:`publish` gets).
        pacing_robot : bool
            Robot-paced (no deadlines).
        period_ns : int
            The cycle [ns].
        ticks_per_cycle : int
        driver : Driver, optional
            A :class:`~spacehil.rt.simdriver.SimDriver` lends the page its
            facility's simulation-only columns (true force, penetration,
            energy into the contact), which the runner's log leaves NaN.
        max_rows : int, optional
            The most rows one :meth:`publish` copies (default
            ``ticks_per_cycle``; robot-paced with catch-up: more). The reader
            drops that many of the oldest rows as possibly overwritten.

        Raises
        ------
        spacehil.errors.ConfigError
            When the web server does not start (:meth:`start`), or
            ``max_rows`` is not below half the ring's capacity.
        """
        from ..rt.fastcall import entry_point

        k = int(ticks_per_cycle if max_rows is None else max_rows)
        if not 1 <= k < self.capacity // 2:
            raise ConfigError(
                f"live page: {k} rows per publish (max_rows) must be 1 .. {self.capacity // 2 - 1} "
                f"(half the ring's capacity, {self.capacity} rows)"
            )
        if self.ring is None:
            self.start()
        h, rg = self.ring.header, self.ring
        h[R.H_MAX_ROWS] = k
        h[R.H_ROBOT_PACED] = int(pacing_robot)
        h[R.H_PERIOD_NS] = int(period_ns)
        h[R.H_TICKS_PER_CYCLE] = int(ticks_per_cycle)
        # the SimDriver's one-row scratch log, which its facility reads write (read-only here)
        sim_row = getattr(driver, "_scratch", None)
        ok = isinstance(sim_row, np.ndarray) and sim_row.dtype == np.float64
        if not (ok and sim_row.shape == (1, log.shape[1])):
            sim_row = np.full((1, log.shape[1]), math.nan)
        self._sim_row = sim_row
        self._sim_mask = np.array([int(f in R.SIM_FIELDS) for f in R.FIELDS], dtype=np.int64)
        self._pub = entry_point(
            R.publish_rows, log, 0, 0, rg.cols, h, rg.data, sim_row, self._sim_mask, 0, 0, 0,
            0, 0, 0, 0,
        )  # fmt: skip
        self._cols, self._hdr, self._data = rg.cols, h, rg.data
        h[R.H_STATE] = R.STATE_RUNNING

    def publish(self, log, r0, r1, t_recv, t_reply, deadline, ra, sa, fresh, m_tick) -> None:
        """Copy one cycle into the ring, after its reply (:func:`~spacehil.live.ring.publish_rows`).

        Parameters
        ----------
        log : (n, n_columns) array
        r0, r1 : int
            The cycle's log rows.
        t_recv, t_reply, deadline : int
            [ns, perf_counter]
        ra, sa : int
            Data ages [ticks].
        fresh : int
        m_tick : int
            The measurement's tick.
        """
        self._pub(log, r0, r1, self._cols, self._hdr, self._data, self._sim_row, self._sim_mask,
                  t_recv, t_reply, deadline, ra, sa, fresh, m_tick)  # fmt: skip

    def stop_requested(self) -> bool:
        """Whether the page's Stop button was pressed (read once per cycle).

        Returns
        -------
        bool
        """
        return self._hdr[R.H_STOP_REQ] != 0

    def finish(self, summary: dict) -> None:
        """After the run: the final state and the summary's counters, for the page.

        Parameters
        ----------
        summary : dict
            The run's ``summary.json``.
        """
        from ..rt.monitor import CHECKS

        h = self.ring.header if self.ring is not None else None
        if h is None:
            return
        rt = summary.get("realtime", {})
        code_name = rt.get("safety_stop_code")
        code = 0
        if code_name:
            code = next((c for c, (n, _) in CHECKS.items() if n == code_name), -1)
            if code == -1:
                from ..status import STATUSES

                code = next((s.code for s in STATUSES.values() if s.name == code_name), 999)
        h[R.H_CODE] = code
        for slot, key in (
            (R.H_CYCLES, "cycles"), (R.H_TICKS, "ticks"), (R.H_LATE, "late_replies"),
            (R.H_MISSED, "missed_packets"), (R.H_SENSOR_GAPS, "sensor_gaps"),
            (R.H_STALE_ROBOT, "stale_robot_cycles"), (R.H_READ_TIMEOUTS, "read_timeouts"),
            (R.H_DEADLINE, "deadline_misses"),
        ):  # fmt: skip
            if isinstance(rt.get(key), int):
                h[slot] = rt[key]
        c = summary.get("counters", {})
        h[R.H_SENSOR_FAULTS] = int(c.get("sensor_faults", 0))
        h[R.H_RAIL_FAULTS] = int(c.get("rail_faults", 0))
        if summary.get("fault"):
            h[R.H_STATE] = R.STATE_FAULT
        elif summary.get("safety_stop"):
            h[R.H_STATE] = R.STATE_STOPPED
        else:
            h[R.H_STATE] = R.STATE_FINISHED

    def web_alive(self) -> bool:
        """Whether the web process still runs.

        Returns
        -------
        bool
        """
        return self.process is not None and self.process.poll() is None

    def close(self, hold_s: float = 0.5) -> None:
        """End the web process (after ``hold_s``: the page gets the final state) and the ring.

        Parameters
        ----------
        hold_s : float
            Keep serving this long first [s] (Ctrl-C cuts it short).
        """
        p = self.process
        if p is not None:
            if p.poll() is None and hold_s > 0:
                try:
                    p.wait(timeout=hold_s)
                except subprocess.TimeoutExpired:
                    pass
                except KeyboardInterrupt:
                    pass
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
                try:
                    p.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait(timeout=3.0)
            self.web_exit = p.returncode
        self._cleanup_files()

    def _cleanup_files(self) -> None:
        if self._scenario_file is not None:
            self._scenario_file.unlink(missing_ok=True)
            self._scenario_file = None
        if self.ring is not None:
            self._hdr = self._data = None
            self.ring.close()
            self.ring = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.close(hold_s=0.0)
        return False


def _warm_up() -> None:
    """Resolve :func:`~spacehil.live.ring.publish_rows` for the runner's argument types."""
    from ..logcols import n_columns
    from ..rt.fastcall import entry_point

    nc, nf = n_columns(), len(R.FIELDS)
    entry_point(
        R.publish_rows, np.zeros((2, nc)), 0, 0, np.zeros(nf, dtype=np.int64),
        np.zeros(R.N_HEADER, dtype=np.int64), np.zeros((16, nf)), np.zeros((1, nc)),
        np.zeros(nf, dtype=np.int64), 0, 0, 0, 0, 0, 0, 0,
    )  # fmt: skip


def _drain(stream) -> None:
    try:
        for line in iter(stream.readline, b""):
            sys.stderr.write("live page: " + line.decode(errors="replace"))
    except (OSError, ValueError):
        pass


class EmulatorProbe:
    """What the rig emulator knows, sampled into a live session's ring by a thread.

    Every ``period_s``: the facility's measured wrench (the emulated sensor's
    output), the true force, the penetration, the energy that flowed into
    the contact, the robot's actual tool velocity (forward kinematics of its
    actual joints and rates), and the emulator's counters (RSI packets sent,
    late cycles, Net F/T records). The emulator has no controller: the
    compensated force, the commanded velocity and the identifier stay empty.
    The Stop button ends the emulation (:attr:`stop_requested`).

    Parameters
    ----------
    emulator : spacehil.hw.emulator.RigEmulator
    live : LiveSession
        Started, in ``mode="emulate"``.
    period_s : float
        Sampling period [s].
    """

    def __init__(self, emulator, live: LiveSession, period_s: float = 0.005):
        self.emu = emulator
        self.live = live
        self.period_s = float(period_s)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def stop_requested(self) -> bool:
        """Whether the page asked for a stop."""
        return self.live.ring is not None and self.live.ring.stop_requested()

    def start(self) -> None:
        """Start the sampling thread."""
        self.live.ring.header[R.H_STATE] = R.STATE_RUNNING
        self._thread = threading.Thread(target=self._run, name="live-probe", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop sampling and write the final state (stopped from the page, or finished)."""
        from ..rt.monitor import OPERATOR_STOP

        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        if self.live.ring is not None:
            self._counters()
            h = self.live.ring.header
            if self.stop_requested:
                h[R.H_CODE] = OPERATOR_STOP
                h[R.H_STATE] = R.STATE_STOPPED
            else:
                h[R.H_STATE] = R.STATE_FINISHED

    def _counters(self) -> None:
        h = self.live.ring.header
        c = self.emu.counters()
        h[R.H_CYCLES] = int(c.get("rob_sent", 0))
        h[R.H_TICKS] = int(c.get("ticks", 0))
        h[R.H_LATE] = int(c.get("late_cycles", 0))
        h[R.H_MISSED] = int(c.get("late_answers", 0)) + int(c.get("unexpected_answers", 0))
        h[R.H_DEADLINE] = int(c.get("overruns", 0))
        h[R.H_SENSOR_GAPS] = int(c.get("netft_clipped", 0))
        h[R.H_SENSOR_FAULTS] = int(c.get("malformed", 0)) + int(c.get("socket_errors", 0))
        h[R.H_FREE] = int(c.get("rdt_sent", 0))
        h[R.H_FREE + 1] = int(c.get("sen_on_time", 0))

    def _run(self) -> None:
        from ..logcols import col
        from ..robot.tool import robot_tool_state

        emu, rg = self.emu, self.live.ring
        sim = emu.sim
        fm, fd, meas = sim.fm, sim.fd, sim.meas.arr
        log = emu._log  # the facility's simulation-only columns of the last sample
        c_true, c_pen, c_e = col("true_Fx_N"), col("penetration_m"), col("E_port_act_J")
        fi = {n: i for i, n in enumerate(R.FIELDS)}
        row = np.full(len(R.FIELDS), math.nan)
        dt = emu.scenario.sample_time_s
        h = rg.header
        k = 0
        while not self._stop.wait(self.period_s):
            m = meas[0]
            q, qd = np.array(fd.q_act), np.array(fd.qd_act)
            try:
                _, _, v, _ = robot_tool_state(
                    fm.dh, q, qd, fm.p_lab_mount, fm.R_ee_tool, fm.p_ee_tool, fm.R_lab_S,
                    fm.p_lab_S,
                )  # fmt: skip
            except Exception:  # noqa: BLE001 - display only
                v = (math.nan,) * 3
            row[:] = math.nan
            row[fi["t_s"]] = int(m["tick"]) * dt
            row[fi["mea_Fx_N"] : fi["mea_Fx_N"] + 3] = m["wrench"][:3]
            row[fi["true_Fx_N"] : fi["true_Fx_N"] + 3] = log[0, c_true : c_true + 3]
            row[fi["act_vx_mps"] : fi["act_vx_mps"] + 3] = v
            row[fi["penetration_m"]] = log[0, c_pen]
            row[fi["E_port_act_J"]] = log[0, c_e]
            seq = int(h[R.H_SEQ])
            rg.data[seq % rg.capacity] = row
            h[R.H_SEQ] = seq + 1
            h[R.H_LAST_NS] = time.perf_counter_ns()
            k += 1
            if k % 20 == 0:
                self._counters()
