"""The real-time runner (``spacehil.rt.runner``) against the SimDriver.

No assertion on timing (this VM stalls for milliseconds): the latency
statistics are printed (``pytest -s``), only the structure is asserted.
"""

from __future__ import annotations

import gc
import os
from pathlib import Path

import numpy as np
import pytest

import spacehil
from spacehil.boundary import RATES_VALID, Measurement
from spacehil.errors import ConfigError
from spacehil.hw.base import Driver
from spacehil.logcols import columns
from spacehil.rt import monitor
from spacehil.rt.log import read_log
from spacehil.rt.runner import parse_address, rig_driver, run_hil
from spacehil.rt.simdriver import SimDriver

SCENARIOS = Path(__file__).parent.parent / "scenarios"


@pytest.fixture(scope="module")
def wall():
    return spacehil.load_scenario(SCENARIOS / "virtual_wall.toml")


def _report(name: str, summary: dict) -> None:
    rt = summary["realtime"]
    lat = rt["reply_latency_us"]
    line = (
        f"\n[{name}] {rt['pacing']}-paced: {rt['cycles']} cycles, reply latency "
        f"p50 {lat['p50']:.1f} p99 {lat['p99']:.1f} p99.9 {lat['p999']:.1f} max {lat['max']:.1f} µs"
    )
    if rt.get("lateness_us"):
        la = rt["lateness_us"]
        line += (
            f"; lateness p50 {la['p50']:.1f} p99 {la['p99']:.1f} p99.9 {la['p999']:.1f} "
            f"max {la['max']:.1f} µs, deadline misses {rt['deadline_misses']}"
        )
    print(line + f"; {rt['os_message']}")


def test_the_simdriver_is_a_driver(wall):
    assert isinstance(SimDriver(wall), Driver)
    assert SimDriver(wall, pacing="robot").cycle_s == pytest.approx(0.004)
    with pytest.raises(ValueError, match="whole number of ticks"):
        SimDriver(wall, pacing="robot", cycle_s=0.0045)


@pytest.mark.parametrize("command_period", [None, 0.004])
def test_a_lockstep_run_equals_the_offline_run_bit_for_bit(wall, tmp_path, command_period):
    """Clock-paced, lockstep SimDriver: the runner's log is the offline run's (every
    controller column), with a command every tick and with the robot's 4 ms period."""
    sc = wall.with_updates(**{"robot.command_period_s": command_period})
    res = run_hil(sc, SimDriver(sc, lockstep=True), 0.8, tmp_path, realtime=False)
    _report(f"lockstep, command period {command_period}", res.summary)
    log = read_log(tmp_path)
    assert log.complete and log.n_rows == 800
    off = spacehil.run(sc, truth=False, duration_s=0.8)
    for c in columns():
        if c.source == "facility":
            assert np.isnan(log.columns[c.name]).all(), c.name  # a rig has no truth
            continue
        a, b = log.columns[c.name], off.series[c.name]
        assert np.array_equal(a, b, equal_nan=True), c.name
    m = 1 if command_period is None else 4
    sent = log.columns["cmd_sent"]
    assert (sent[:-1] == (np.arange(799) % m == 0)).all()


def test_robot_paced_cycles_run_four_ticks_per_packet(wall, tmp_path):
    """A 4 ms robot cycle at 1 ms ticks: each packet runs the three ticks since the
    last one (the robot's joints interpolated between the two reports, the sensor's
    own sample of each tick), then its own, and is answered with its own tick's
    command; the reply latency is measured every cycle; a driver without rates
    gets the runner's."""

    class NoRates(SimDriver):  # not a tamper hook: that one turns the sensor history off
        def read(self, meas, timeout_s=0.0):
            fresh = super().read(meas, timeout_s)
            meas["status"] = meas["status"] & ~RATES_VALID
            return fresh

    drv = NoRates(wall, pacing="robot", lockstep=True)
    res = run_hil(wall, drv, 0.6, tmp_path, realtime=False)
    _report("robot-paced 4 ms", res.summary)
    rt = res.summary["realtime"]
    # the first packet runs its own tick only; then four a packet; the last, three
    assert rt["ticks_per_cycle"] == 4 and rt["ticks"] == 600 and rt["cycles"] == 151
    for key in ("p50", "p99", "p999", "max"):
        assert rt["reply_latency_us"][key] >= 0.0
    for key in ("late_replies", "missed_packets", "sensor_gaps", "safety_stop", "refusals"):
        assert key in rt
    log = read_log(tmp_path)
    c = log.columns
    j = c["rt_tick_in_cycle"]
    assert j[0] == 3 and (j[1:] == np.tile(np.arange(4), 150)[: len(j) - 1]).all()
    assert (c["meas_robot_age"] == (j + 1) % 4).all()  # the packet's tick is the cycle's last
    assert (np.diff(c["meas_tick"]) == 1).all()
    assert (c["cmd_sent"][:-1] == (j[:-1] == 3)).all()  # answered with its own tick's command
    assert c["cmd_sent"][-1] == 1  # the last packet: its tick is past the run, a hold
    assert (c["meas_status"] & RATES_VALID).all()  # the runner's rates
    assert np.isfinite(c["meas_qd2_radps"]).all() and np.abs(c["meas_qd2_radps"]).max() > 0
    assert (c["rt_latency_ns"] > 0).all()
    assert drv.counters()["writes"] >= 150
    # every tick has the sensor's own sample: before the first contact (noise and bias
    # only) the wrench is the offline facility's, tick for tick
    off = spacehil.run(wall, truth=False, duration_s=0.4, **{"robot.command_period_s": 0.004})
    for k in ("mea_Fx_N", "mea_Fy_N", "mea_Mz_Nm"):
        assert np.array_equal(c[k][:400], off.series[k]), k
    # the joints between two reports lie on the curve through them: within a fraction of a
    # tick's motion of the robot's (after the start, whose robot is an RSI cycle ahead)
    q, q_off = c["q2_rad"][100:400], off.series["q2_rad"][100:]
    err, step = np.abs(q - q_off).max(), np.abs(np.diff(q_off)).max()
    print(f"joints between reports: max error {err:.3g} rad, a tick's motion {step:.3g} rad")
    assert err < 0.5 * step


def test_the_os_settings_are_asked_for_and_undone(wall, tmp_path):
    policy = os.sched_getscheduler(0)
    affinity = os.sched_getaffinity(0)
    ages = {"max_robot_age_ticks": 10**6, "max_sensor_age_ticks": 10**6}  # VM stalls
    res = run_hil(wall, SimDriver(wall), 0.3, tmp_path, realtime=True, limits=ages)
    _report("realtime settings", res.summary)
    rt = res.summary["realtime"]
    granted = " ".join(rt["applied"]) + " " + " ".join(rt["refusals"])
    for name in ("SCHED_FIFO", "affinity", "mlockall", "gc"):
        assert name in granted
    assert os.sched_getscheduler(0) == policy
    assert os.sched_getaffinity(0) == affinity
    assert gc.isenabled()


def _stopped(summary: dict, code: int) -> None:
    rt = summary["realtime"]
    assert rt["safety_stop_code"] == monitor.reason_name(code), rt["safety_stop"]
    assert summary["safety_stop"] and not summary["fault"]


@pytest.mark.parametrize(
    "case",
    ["stale_robot", "stale_sensor", "nonfinite", "joint_limit", "rail_limit", "tool_speed"],
)
def test_every_monitor_check_stops_within_the_cycle(wall, tmp_path, case):
    """The breach's cycle sends the stop (hold of the last targets sent), the
    reason is latched, logged and in the summary."""
    at = 50  # the read whose measurement is bad
    code = {
        "stale_robot": monitor.STALE_ROBOT,
        "stale_sensor": monitor.STALE_SENSOR,
        "nonfinite": monitor.NONFINITE_MEAS,
        "joint_limit": monitor.JOINT_LIMIT,
        "rail_limit": monitor.RAIL_LIMIT,
        "tool_speed": monitor.TOOL_SPEED,
    }[case]
    limits = None

    def tamper(meas, n):
        if n < at:
            return
        if case == "stale_robot":
            meas["robot_age"] = 100
        elif case == "stale_sensor":
            meas["sensor_age"] = 100
        elif case == "nonfinite":
            meas["wrench"][2] = np.nan
        elif case == "joint_limit":
            meas["q"][1] = 10.0
        elif case == "rail_limit":
            meas["q"][6] = -50.0

    if case == "tool_speed":
        limits = {"max_tool_speed_mps": 1e-9}
        at = 1
    drv = SimDriver(wall, lockstep=True, tamper=tamper)
    res = run_hil(wall, drv, 0.5, tmp_path, realtime=False, limits=limits, linger_s=0.01)
    _stopped(res.summary, code)
    log = read_log(tmp_path)
    c = log.columns
    assert log.complete and log.n_rows == at
    assert c["cmd_stop"][-1] == 1 and c["cmd_reason"][-1] == code and c["cmd_sent"][-1] == 1
    assert (c["cmd_stop"][:-1] == 0).all()
    # the stop holds the last targets sent: the robot's command did not change
    if at > 1:
        held = np.array([c[f"q{j}_cmd_rad"][-2] for j in range(1, 7)])
        np.testing.assert_array_equal(drv.executed_command[:6], held)
    assert drv._stopped


def test_the_controllers_own_safety_stop_is_latched(wall, tmp_path):
    sc = wall.with_updates(**{"safety.max_force_N": 20.0})
    res = run_hil(sc, SimDriver(sc, lockstep=True), 1.0, tmp_path, realtime=False)
    _stopped(res.summary, spacehil.status.SAFETY_FORCE)
    assert 500 < res.summary["ticks"] < 1000  # the first contact starts at ~0.52 s


class _Failing(SimDriver):
    def read(self, meas, timeout_s=0.0):
        if self.n_reads >= 30:
            raise OSError("link down")
        return super().read(meas, timeout_s)


def test_a_driver_error_stops_completes_the_log_and_is_raised(wall, tmp_path):
    drv = _Failing(wall, lockstep=True)
    with pytest.raises(OSError, match="link down"):
        run_hil(wall, drv, 0.5, tmp_path, realtime=False)
    import json

    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["realtime"]["safety_stop_code"] == "DRIVER_ERROR"
    log = read_log(tmp_path)
    assert log.complete and log.n_rows == 30
    assert drv._stopped  # the stop went out before the error was raised


def test_no_robot_packet_stops(wall, tmp_path):
    def silence(meas, n):
        return n < 20

    # lockstep: the facility advances one cycle per read, so a VM stall cannot add packets
    drv = SimDriver(wall, pacing="robot", tamper=silence, lockstep=True)
    res = run_hil(wall, drv, 1.0, tmp_path, realtime=False, linger_s=0.0)
    _stopped(res.summary, monitor.NO_ROBOT)
    assert res.summary["realtime"]["read_timeouts"] >= 1
    assert res.summary["ticks"] == 1 + 18 * 4  # 19 packets: the first runs its own tick only


def test_the_rig_driver_is_built_from_the_addresses_given(wall):
    assert parse_address("10.0.0.2:49152") == ("10.0.0.2", 49152)
    assert parse_address(":49001") == ("127.0.0.1", 49001)
    assert parse_address(" 49001 ") == ("127.0.0.1", 49001)  # hil's options take a port alone
    with pytest.raises(ConfigError, match="HOST:PORT"):
        parse_address("localhost:http")
    for bad in ("", "sensor", "-1", "host:65536"):
        with pytest.raises(ConfigError, match=f"address '{bad}'"):
            parse_address(bad)
    # the one parser underneath, the drivers' and the emulator's: no port alone there
    from spacehil.hw import net

    assert net.parse_address("10.0.0.2:7", bare_port=False) == parse_address("10.0.0.2:7")
    with pytest.raises(ValueError, match="expected HOST:PORT"):
        net.parse_address("49001")
    with pytest.raises(ConfigError, match="--rsi-bind: .*0..65535"):
        rig_driver(wall, "127.0.0.1:70000", None)
    with pytest.raises(ConfigError, match="--netft: .*HOST:PORT"):
        rig_driver(wall, None, "sensor")
    # built, not opened (no socket yet): the sensor's address as given, or the RDT default
    drv = rig_driver(wall, "127.0.0.1:0", "127.0.0.1:49001")
    assert isinstance(drv, Driver) and drv.pacing == "robot"
    assert drv.rsi.address is None and repr(drv.netft) == "NetFtDriver(127.0.0.1:49001)"
    assert repr(rig_driver(wall, None, None).netft) == "NetFtDriver(127.0.0.1:49152)"
    assert drv.cycle_s == pytest.approx(0.004)  # the RSI cycle: the scenario's, else 4 ms
    # the options of `spacehil hil --rsi-peer/--netft-bind` reach the drivers
    drv = rig_driver(wall, None, None, peer="10.0.0.2:0", netft_bind="127.0.0.1:0")
    assert drv.rsi.config.peer == "10.0.0.2:0" and drv.netft._bind_cfg == ("127.0.0.1", 0)


def test_a_measurement_record_is_what_the_driver_fills(wall):
    drv = SimDriver(wall, lockstep=True, pacing="robot")
    drv.open()
    M = Measurement().arr
    ticks = []
    for _ in range(3):
        assert drv.read(M[0], 0.1)
        ticks.append(int(M[0]["tick"]))
    drv.close()
    assert ticks == [0, 4, 8]
    clock = SimDriver(wall)
    clock.open()
    assert clock.read(M[0]) and M[0]["robot_age"] == 0 and M[0]["tick"] == 0
    if clock.read(M[0]):  # the VM stalled half a tick: the facility moved on
        assert M[0]["tick"] >= 1 and M[0]["robot_age"] == 0
    else:  # no new facility tick yet: the same sample, one tick older
        assert M[0]["tick"] == 0 and M[0]["robot_age"] == 1
    clock.close()
