"""Crash safety against the rig emulator: ``kill -9`` of ``spacehil hil`` at a random moment.

The runner (``spacehil hil --rsi-bind --netft``, a child process) talks to a
:class:`~spacehil.hw.emulator.RigEmulator` in this process over 127.0.0.1,
RSI robot-paced at 4 ms. It is killed with SIGKILL at a seeded random moment
of the run. Then:

* the log reads back: complete rows, every tick in order, and the tail lost
  (the kill's time less the last logged cycle's receive time, both
  ``CLOCK_MONOTONIC``) at most 1 s (the log is flushed every 0.5 s);
* the emulated robot gets no more answers and stops on its RSI ``Timeout``
  (state ``"timeout"``), as a KUKA would: the command it follows stays the
  last correction it got, and no packet is sent after it stopped.

The waits are bounded; the lost tail is the issue's requirement (<= 1 s),
with the flush period's margin on a machine that stalls for tens of ms.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import spacehil
from netutil import free_udp_port
from spacehil.hw.emulator import RigEmulator
from spacehil.rt.log import LOG_NAME, read_log

ROOT = Path(__file__).parent.parent
SCENARIO = ROOT / "scenarios" / "virtual_wall.toml"


SEED = 15


def _wait(cond, timeout_s: float, what: str, proc=None) -> None:
    t_end = time.monotonic() + timeout_s
    while not cond():
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"the runner ended early: {proc.stderr.read()[-3000:]}")
        if time.monotonic() > t_end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_kill_9_of_the_runner_against_the_emulator(tmp_path):
    sc = spacehil.load_scenario(SCENARIO, strategy="paper")
    rsi = f"127.0.0.1:{free_udp_port()}"  # the child binds it: a number it must be told
    emu = RigEmulator(sc, rsi_peer=rsi, netft_bind="127.0.0.1:0", cycle_s=0.004,
                      timeout_cycles=100)  # fmt: skip
    emu.bind()  # the emulated sensor's port, OS-assigned, before the child is told it
    host, port = emu.netft_address
    ft = f"{host}:{port}"
    out = tmp_path / "hil"
    cmd = [sys.executable, "-m", "spacehil.cli", "hil", str(SCENARIO), "--strategy", "paper",
           "--rsi-bind", rsi, "--netft", ft, "--duration", "60", "--out", str(out),
           "--no-realtime", "--max-age-ticks", "1000"]  # fmt: skip
    emu.start(duration_s=120.0)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=os.environ.copy())  # fmt: skip
    try:
        log_path = out / LOG_NAME
        _wait(lambda: log_path.is_file() and log_path.stat().st_size > 0, 120.0, "the log", proc)
        _wait(lambda: emu.counters()["sen_on_time"] > 50, 30.0, "answers", proc)
        delay = random.Random(SEED).uniform(1.0, 4.0)  # a random moment within the run
        time.sleep(delay)
        answered = emu.counters()["sen_on_time"]
        assert answered > 100 and emu.state == "running", (answered, emu.state)
        proc.send_signal(signal.SIGKILL)
        t_kill_ns = time.perf_counter_ns()
        proc.wait(timeout=30)
        # the robot: no more answers; it stops on its Timeout (100 cycles: 0.4 s)
        _wait(lambda: emu.state != "running", 10.0, "the emulator's Timeout")
        t_stop = time.perf_counter_ns()
        c_stop = emu.counters()
        q_held = np.array(emu._cmd.arr[0]["q"])
        time.sleep(0.3)
        c_later = emu.counters()
    finally:
        if proc.poll() is None:
            proc.kill()
        emu.stop()
    print(
        f"\nkilled after {delay:.2f} s of answers; emulator: {c_stop['state']} "
        f"{(t_stop - t_kill_ns) * 1e-9:.3f} s after the kill; answers {answered} -> "
        f"{c_stop['sen_on_time']}; late cycles {c_stop['late_cycles']}"
    )
    assert c_stop["state"] == "timeout"
    assert c_stop["sen_on_time"] - answered <= 2  # at most the answers already in flight
    assert c_later["rob_sent"] == c_stop["rob_sent"]  # the exchange ended: no more packets
    assert c_later["sen_on_time"] == c_stop["sen_on_time"]
    assert np.array_equal(np.array(emu._cmd.arr[0]["q"]), q_held)  # no further correction
    tr = emu.trace()
    assert np.isfinite(tr["target"]).all()
    # the log
    log = read_log(out / LOG_NAME)
    c = log.columns
    dt = log.metadata["sample_time_s"]
    last_recv = int(c["rt_recv_ns"][-1])
    lost_s = (t_kill_ns - last_recv) * 1e-9
    print(
        f"log: {log.n_rows} rows in {log.batches} batches ({log.n_rows * dt:.2f} s of ticks); "
        f"lost tail {lost_s:.3f} s (flush every {log.metadata['flush_s']} s); "
        f"tail: {log.tail_error or 'clean'}"
    )
    assert not log.complete and log.batches >= 1
    assert np.array_equal(c["t_s"], np.arange(log.n_rows) * dt)  # every tick, in order
    assert (np.diff(c["rt_cycle"]) >= 0).all()
    for name in ("q1_rad", "q1_cmd_rad", "mea_Fx_N", "des_vx_mps", "E_port_J"):
        assert np.isfinite(c[name]).all(), name  # complete rows
    assert 0.0 <= lost_s <= 1.0, lost_s
