"""The rig emulator against the drivers, over 127.0.0.1.

The emulator runs the simulated facility behind an RSI client and a Net F/T
RDT server; the drivers (:class:`~spacehil.hw.rig.RigDriver`) answer it as the
real-time runner would. Checked: the emulated robot follows the driver's
corrections through the facility model (replayed offline, tick for tick),
the F/T stream arrives in order, HOLDON, the driver's stop before the
Timeout, and the emulated controller's own Timeout. Latency statistics are
printed (``pytest -s``), never asserted; every wait is bounded.
"""

from __future__ import annotations

import math
import socket
from pathlib import Path

import numpy as np
import pytest

import spacehil.hw.rig
from spacehil.boundary import ROBOT_VALID, Command, Measurement
from spacehil.config import load_scenario
from spacehil.errors import ConfigError
from spacehil.facility import sim as fsim
from spacehil.hw.ati_netft import NetFtDriver
from spacehil.hw.emulator import (
    RigEmulator,
    emulated_rig,
    kuka_abc_deg,
    rsi_robot_delay,
    rsi_robot_start,
)
from spacehil.hw.errors import RigError
from spacehil.hw.kuka_rsi import RsiConfig, RsiDriver
from spacehil.hw.rig import RigDriver
from spacehil.logcols import n_columns
from spacehil.loop import build_sim, preroll
from spacehil.rt.timing import latency_stats
from spacehil.session import preroll_ticks

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "virtual_wall.toml"
#: A step small enough for the facility's servo to follow it as a lag: its speed demand
#: (error / tau) stays below what the acceleration limit can stop within the error
#: (``e < 2 qdd_max tau**2``: 0.68 mrad for the arm, 0.13 mm for the rail); a larger
#: step overshoots (the servo model does not plan its braking).
DELTA = np.array([5e-4, -5e-4, 5e-4, 5e-4, -5e-4, 5e-4, 1e-4])


@pytest.fixture(scope="module")
def scenario():
    return load_scenario(SCENARIO)


def _rig(scenario, correction="absolute", timeout_cycles=100, stop_margin=10, duration_s=3.0):
    """A started emulator and an open RigDriver talking to it."""
    rsi = RsiDriver(
        bind="127.0.0.1:0",
        correction=correction,
        timeout_cycles=timeout_cycles,
        stop_margin_cycles=stop_margin,
    )
    rsi.open()  # listening before the emulated controller starts sending
    emu = RigEmulator(
        scenario,
        rsi_peer=rsi.address,
        netft_bind="127.0.0.1:0",
        rsi=RsiConfig(correction=correction, timeout_cycles=timeout_cycles),
    )
    emu.start(duration_s=duration_s)
    rig = RigDriver(rsi, NetFtDriver(sensor=emu.netft_address, open_timeout_s=2.0))
    rig.open()
    return emu, rig


def _print_stats(title, emu, rig):
    lat = emu.latency()
    print(f"\n{title}")
    for name, st in lat.items():
        if st is not None:
            print(
                f"  emulator {name}: p50 {st.p50:.0f}, p99 {st.p99:.0f}, "
                f"max {st.max:.0f} (n={st.n})"
            )
    for name, x in (
        ("driver turnaround (packet in -> answer out)", rig.rsi.turnaround_s()),
        ("F/T sample age at read", rig.netft.ages_s()),
    ):
        if len(x):
            st = latency_stats(x * 1e6)
            print(f"  {name} [us]: p50 {st.p50:.0f}, p99 {st.p99:.0f}, max {st.max:.0f} (n={st.n})")
    print(f"  emulator counters: {emu.counters()}")
    print(f"  driver counters: {rig.counters()}")


def _replay(scenario, trace, ticks_per_cycle):
    """The facility alone, fed the commands the emulator's robot followed: its joints per cycle.

    The facility of an RSI robot (:func:`~spacehil.hw.emulator.rsi_robot_delay`: the
    scenario's delay includes the cycle the answer waits for the next boundary).
    """
    sim = build_sim(scenario)
    rsi_robot_delay(sim.fm, ticks_per_cycle, scenario)
    assert preroll(sim, preroll_ticks(scenario)) == 0
    rsi_robot_start(sim, ticks_per_cycle)  # takes the command at the emulator's boundaries
    cmd = Command()
    cmd.arr[0]["q"][:] = sim.cd.q_cmd
    log = np.zeros((1, n_columns()))
    q = np.zeros_like(trace["q"])
    i = k = 0
    for _ in range(len(trace["q"]) * ticks_per_cycle + ticks_per_cycle):
        if i >= len(q):
            break
        fsim.read(sim.fm.arr, sim.fd.arr, np.zeros(6), sim.meas.arr, log, 0)
        k += 1
        if k % ticks_per_cycle == 0:
            q[i] = sim.meas.arr[0]["q"]
            cmd.arr[0]["q"][:] = trace["target"][i]
            i += 1
        fsim.write(sim.fm.arr, sim.fd.arr, cmd.arr)
    return q


def test_rsi_exchange_follows_the_facility_and_ft_stream(scenario):
    emu, rig = _rig(scenario)
    meas, cmd = Measurement(), Command()
    m, c = meas.arr[0], cmd.arr[0]
    qs, ipocs, seqs, ok_n = [], [], [], 0
    q0 = None
    i_step = 50
    try:
        for _ in range(200):
            if not rig.read(m, 0.5):
                continue
            ok_n += 1
            if q0 is None:
                q0 = m["q"].copy()
            qs.append(m["q"].copy())
            ipocs.append(rig.rsi.last_packet.ipoc)
            seqs.append(rig.netft.latest_sequence)
            c["q"][:] = q0 if len(qs) <= i_step else q0 + DELTA
            rig.write(c)
            assert m["status"] & ROBOT_VALID and m["robot_age"] == 0
        wrench = m["wrench"].copy()
    finally:
        rig.close()
        emu.stop()
    _print_stats("RSI exchange, 200 cycles of 4 ms over 127.0.0.1", emu, rig)
    assert ok_n >= 190
    qs = np.array(qs)
    target = q0 + DELTA
    # settled on q0 before the step; the packet after the step answer shows no motion yet
    assert np.abs(qs[i_step - 1] - q0).max() < 1e-6
    step = emu.ipoc_step
    nxt = [j for j, ip in enumerate(ipocs) if ip == ipocs[i_step] + step]  # the next cycle's
    if nxt:
        assert np.abs(qs[nxt[0]] - qs[i_step]).max() < 1e-9
    # then it moves toward the target and gets there
    err = np.abs(qs[i_step:] - target)
    assert np.abs(qs[-1] - target).max() < 1e-3 * np.abs(DELTA).max()
    assert (err[-1] < err[3]).all()
    # exactly the facility model: the offline facility fed the same commands moves the same
    trace = emu.trace()
    replay = _replay(scenario, trace, emu.ticks_per_cycle)
    np.testing.assert_allclose(trace["q"], replay, rtol=0, atol=1e-12)
    # the F/T stream: in order, fresh, plausible (no contact: bias and noise only)
    seqs = [s for s in seqs if s is not None]
    assert len(seqs) >= 150 and all(b >= a for a, b in zip(seqs, seqs[1:], strict=False))
    assert seqs[-1] - seqs[0] >= 100
    cnt = rig.counters()
    assert cnt["netft_out_of_order"] == 0 and cnt["netft_status_faults"] == 0
    assert np.all(np.isfinite(wrench)) and np.abs(wrench[:3]).max() < 20.0
    # the close answered the next packet with Stop = 1 (seen by the emulator if it was still on)
    assert cnt["rsi_stop_replies"] == 1 and emu.state in ("running", "stopped")


def test_holdon_then_stop_before_the_timeout_relative(scenario):
    """Relative corrections; unanswered cycles hold the last correction; the driver stops first."""
    emu, rig = _rig(
        scenario, correction="relative", timeout_cycles=40, stop_margin=15, duration_s=10.0
    )
    meas, cmd = Measurement(), Command()
    m, c = meas.arr[0], cmd.arr[0]
    q0 = None
    try:
        for _ in range(80):  # answered: toward q0 + DELTA
            if rig.read(m, 0.5):
                q0 = m["q"].copy() if q0 is None else q0
                c["q"][:] = q0 + DELTA
                rig.write(c)
        late_before = emu.counters()["late_cycles"]
        n_held = 0
        for _ in range(6):  # read, never answered: HOLDON
            n_held += rig.read(m, 0.5)
        q_held = m["q"].copy()
        for _ in range(10):  # answered again
            if rig.read(m, 0.5):
                rig.write(c)
        for _ in range(60):  # never answered: the driver answers Stop = 1 by itself in time
            if not rig.read(m, 0.5):
                break
        for _ in range(200):
            if emu.state != "running":
                break
            rig.read(m, 0.01)
    finally:
        rig.close()
        emu.stop()
    _print_stats("HOLDON and the stop before the Timeout (relative corrections)", emu, rig)
    cnt = emu.counters()
    assert cnt["late_cycles"] - late_before >= n_held - 1 >= 4
    np.testing.assert_allclose(q_held, q0 + DELTA, atol=1e-4)  # held at the last correction
    trace = emu.trace()
    held = trace["target"][-40:]  # the last cycles: nothing new was commanded
    np.testing.assert_allclose(held, np.broadcast_to(q0 + DELTA, held.shape), atol=1e-7)
    assert rig.rsi.stop_reason is not None and "consecutive" in rig.rsi.stop_reason
    assert emu.state == "stopped"  # by the driver's Stop, not by the Timeout
    assert rig.counters()["rsi_max_consecutive_missed"] >= 25


def test_emulated_controller_times_out_without_answers(scenario):
    emu, rig = _rig(scenario, timeout_cycles=15, stop_margin=5, duration_s=10.0)
    meas, cmd = Measurement(), Command()
    m, c = meas.arr[0], cmd.arr[0]
    try:
        for _ in range(20):
            if rig.read(m, 0.5):
                c["q"][:] = m["q"]
                rig.write(c)
        for _ in range(300):  # the driver goes silent (reads nothing): bounded wait for the stop
            if emu.state != "running":
                break
            emu.wait(0.01)
        sent = emu.counters()["rob_sent"]
        emu.wait(0.05)
        assert emu.counters()["rob_sent"] == sent  # RSI ended: no more packets
    finally:
        rig.close()
        emu.stop()
    cnt = emu.counters()
    assert emu.state == "timeout"
    assert cnt["consecutive_missed"] == 15


def _free(address) -> bool:
    """Whether a UDP ``(host, port)`` can be bound again (nothing holds it)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(address)
        except OSError:
            return False
    return True


def test_emulated_rig_wires_os_assigned_ports_and_exchanges(scenario):
    emu, rig = emulated_rig(scenario, cycle_s=0.004, open_timeout_s=2.0)
    emu2, rig2 = emulated_rig(scenario)  # a second one at once: ports of its own
    held = [rig.rsi.address, emu.netft_address, rig2.rsi.address, emu2.netft_address]
    ok_n = 0
    try:
        assert all(a[0] == "127.0.0.1" and a[1] > 0 for a in held) and len(set(held)) == 4
        assert emu.rsi_peer == rig.rsi.address and rig.netft.sensor == emu.netft_address
        assert not any(_free(a) for a in held)  # bound on return, not merely chosen
        emu.start(duration_s=3.0)
        rig.open()  # the RSI side is open already: opening it again keeps its socket
        assert rig.rsi.address == held[0]
        meas, cmd = Measurement(), Command()
        for _ in range(60):
            if rig.read(meas.arr[0], 0.5):
                ok_n += 1
                cmd.arr[0]["q"][:] = meas.arr[0]["q"]
                rig.write(cmd.arr[0])
        with pytest.raises(RigError, match="rsi_peer"):
            emu.rsi_peer = "127.0.0.1:1"
    finally:
        rig.close()
        emu.stop()
        rig2.close()
        emu2.stop()  # never started: its sockets are closed all the same
    assert ok_n >= 50, ok_n
    assert all(_free(a) for a in held)


def test_emulated_rig_refuses_a_bad_port_and_leaves_nothing_bound(scenario, monkeypatch):
    for bad in (-1, 65535, 1.5, True, "59152"):
        with pytest.raises(
            ConfigError, match=r"^port: must be 0 \(OS-assigned ports\) or 1\.\.65534"
        ):
            emulated_rig(scenario, port=bad)
    emu, rig = emulated_rig(scenario, port=59152)  # a fixed port: nothing bound yet
    assert emu.netft_address is None and rig.rsi.address is None
    assert emu.rsi_peer == ("127.0.0.1", 59152) and rig.netft.sensor == ("127.0.0.1", 59153)
    bound = []
    real_bind = RigEmulator.bind

    def bind(self):
        real_bind(self)
        bound.append(self)

    def refuse(*a, **k):
        raise RuntimeError("no driver (a test)")

    monkeypatch.setattr(RigEmulator, "bind", bind)
    monkeypatch.setattr(spacehil.hw.rig, "make_driver", refuse)
    with pytest.raises(RuntimeError, match="no driver"):
        emulated_rig(scenario)
    assert len(bound) == 1 and bound[0].netft_address is None  # closed again


def test_kuka_abc_and_bad_arguments(scenario):
    a, b, cc = (math.radians(x) for x in (30.0, -20.0, 10.0))
    Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
    Ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    Rx = np.array([[1, 0, 0], [0, math.cos(cc), -math.sin(cc)], [0, math.sin(cc), math.cos(cc)]])
    assert kuka_abc_deg((Rz @ Ry @ Rx).ravel()) == pytest.approx((30.0, -20.0, 10.0))
    with pytest.raises(ValueError, match="whole number"):
        RigEmulator(scenario, cycle_s=0.0045)
    with pytest.raises(ValueError, match="netft_rate_hz"):
        RigEmulator(scenario, netft_rate_hz=10_000.0)


def test_emulate_command_runs_and_exits_normally():
    """``spacehil emulate`` with nobody listening: the robot waits for a first answer."""
    from typer.testing import CliRunner

    from spacehil.cli import OFFLINE_COMMANDS, app

    assert "emulate" not in OFFLINE_COMMANDS  # sockets and threads: the normal exit
    res = CliRunner().invoke(
        app,
        [
            "emulate", str(SCENARIO), "--duration", "0.3", "--rsi-peer", "127.0.0.1:9",
            "--netft-bind", "127.0.0.1:0", "--cycle-ms", "4",
        ],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "RSI: running" in res.output and "rob_sent" in res.output
    bad = CliRunner().invoke(app, ["emulate", str(SCENARIO), "--cycle-ms", "4.5"])
    assert bad.exit_code == 2
