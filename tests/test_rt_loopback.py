"""Loopback HIL against the offline run (issue 11's first Done-when, shortened).

The rig emulator (:class:`~spacehil.hw.emulator.RigEmulator`, a thread) and the
real-time runner (:func:`~spacehil.rt.runner.run_hil`) talk over 127.0.0.1 as on
a testbed: KUKA RSI robot-paced at 4 ms, the Net F/T streaming at 1 kHz. The
collisions the runner's controller renders must have the CoV of the offline
run of the same scenario with ``robot.command_period_s = 0.004``, within 0.02
each: the emulated robot is the offline facility's (RSI's cycle counted in
``robot.transport_delay_s``), every tick gets the sensor's own sample, and the
emulated sensor draws the offline run's noise from the runner's first tick on.
What remains is what RSI does not report: the joints between two packets
(interpolated by the runner; the offline controller sees every tick's). The
robot's fine interpolation (``robot.interpolation = "linear"``, the default:
the set point ramps over the cycle, offline and in the emulator alike) makes
them smooth, so the runner's interpolation finds them; with ``"hold"`` the
staircase's ripple through the servo lag is what it misses (0.03-0.05 over 60 s).

Timing is not asserted (the VM is shared and stalls for milliseconds): the
latency statistics are printed (``pytest -s``). The full 60 s check is
``python docs/loopback_check.py`` (two processes, the CLI commands).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

import spacehil
from scriptutil import load_script
from spacehil.hw.emulator import emulated_rig
from spacehil.rt.log import read_log
from spacehil.rt.runner import run_hil

ROOT = Path(__file__).parent.parent
SCENARIO = ROOT / "scenarios" / "virtual_wall.toml"
DURATION_S = 9.0  # three collisions (0.5, 3.4, 6.3 s)
TOLERANCE = 0.02


def test_loopback_renders_the_offline_runs_collisions(tmp_path):
    covs = load_script("docs/loopback_check.py").collision_covs
    sc = spacehil.load_scenario(SCENARIO, strategy="paper")
    emu, drv = emulated_rig(sc, cycle_s=0.004)  # OS-assigned ports: no clash with another suite
    switch = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # two threads of one process: hand the GIL over promptly
    emu.start(duration_s=DURATION_S + 30.0)
    try:
        res = run_hil(
            sc, drv, DURATION_S, tmp_path / "hil", realtime=False, quiet=True,
            first_packet_timeout_s=10.0,
            # a VM stall must not end the comparison with a (correct) stale-data stop
            limits={"max_robot_age_ticks": 5000, "max_sensor_age_ticks": 5000},
        )  # fmt: skip
    finally:
        emu.stop()
        sys.setswitchinterval(switch)
    rt = res.summary["realtime"]
    lat = rt["reply_latency_us"]
    c_hil = covs(read_log(tmp_path / "hil").columns, sc)
    off = spacehil.run(sc, truth=False, duration_s=DURATION_S, **{"robot.command_period_s": 0.004})
    c_off = covs(off.series, sc)
    print(f"\noffline  CoV {np.round(c_off, 4)}\nloopback CoV {np.round(c_hil, 4)}")
    print(
        f"cycles {rt['cycles']}, late replies {rt['late_replies']}, missed packets "
        f"{rt['missed_packets']}, sensor gaps {rt['sensor_gaps']}; reply latency p50 "
        f"{lat['p50']:.0f} p99 {lat['p99']:.0f} p99.9 {lat['p999']:.0f} max {lat['max']:.0f} µs; "
        f"emulator {emu.counters()}"
    )
    assert rt["safety_stop"] is None, rt["safety_stop"]
    assert len(c_off) >= 3, "the offline run has its collisions"
    assert len(c_hil) == len(c_off), "the same collisions"
    d = np.abs(c_hil - c_off)
    print(f"|dCoV| per collision {np.round(d, 4)} (max {d.max():.4f})")
    assert (d <= TOLERANCE).all(), d
