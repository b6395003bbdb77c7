"""KUKA RSI driver: the XML codec, the joint mapping, and the driver against a fake controller.

Everything talks over 127.0.0.1 with ephemeral ports; every socket has a
timeout and every loop a bound. No timing is asserted.
"""

from __future__ import annotations

import math
import socket

import numpy as np
import pytest

from spacehil.boundary import RATES_VALID, ROBOT_VALID, SENSOR_VALID, Command, Measurement
from spacehil.hw.base import Driver
from spacehil.hw.errors import RigError
from spacehil.hw.kuka_rsi import (
    RsiConfig,
    RsiDriver,
    RsiFormatError,
    RsiTags,
    format_rob,
    format_sen,
    parse_rob,
    parse_sen,
    q_from_rsi,
    rsi_from_q,
)
from spacehil.robot.kinematics import q_from_kuka_axes

AXES = (10.5, -80.25, 95.125, 1.0, -30.0, 45.75)
CART = (1800.0, -12.5, 1460.25, 170.0, -5.0, 179.5)


# -- codec ----------------------------------------------------------------------


def test_rob_round_trip():
    data = format_rob(123456, AXES, (4546.164,), CART, 3)
    assert data.startswith(b'<Rob Type="KUKA">')
    pkt = parse_rob(data)
    assert pkt.ipoc == 123456
    assert pkt.axes_deg == pytest.approx(AXES, abs=1e-6)
    assert pkt.ext_mm == pytest.approx((4546.164,), abs=1e-6)
    assert pkt.cart == pytest.approx(CART, abs=1e-6)
    assert pkt.delay == 3


def test_rob_optional_parts_and_kuka_layout():
    """A controller's document with whitespace, extra elements and no RIst/Delay parses."""
    doc = (
        b'<Rob Type="KUKA">\n  <RSol X="1" Y="2" Z="3" A="4" B="5" C="6"/>\n'
        b'  <AIPos A1="0.0" A2="-90.0" A3="90.0" A4="0.0" A5="0.0" A6="0.0"/>\n'
        b'  <EIPos E1="250.0" E2="0.0" E3="0.0"/>\n  <IPOC> 4208761 </IPOC>\n</Rob>\n'
    )
    pkt = parse_rob(doc)
    assert pkt.ipoc == 4208761 and pkt.cart is None and pkt.delay is None
    assert pkt.ext_mm == (250.0,)
    np.testing.assert_allclose(q_from_rsi(pkt.axes_deg, pkt.ext_mm), [0, 0, 0, 0, 0, 0, 0.25])


def test_sen_round_trip():
    data = format_sen(987, AXES, (12.5,), stop=True)
    assert b"<IPOC>987</IPOC>" in data and b"<Stop>1</Stop>" in data
    sen = parse_sen(data)
    assert sen.ipoc == 987 and sen.stop
    assert sen.ak_deg == pytest.approx(AXES, abs=1e-6)
    assert sen.ek_mm == pytest.approx((12.5,))
    assert not parse_sen(format_sen(1, AXES)).stop


def test_tag_names_configurable():
    tags = RsiTags(
        rob_root="Robot", rob_type=None, ipoc="Stamp", axes_actual="AxAct",
        axis_names=("J1", "J2", "J3", "J4", "J5", "J6"), ext_actual="ExtAct",
        ext_names=("Rail", "E2"), delay="Late", delay_attr="N", sen_root="Sensor",
        sen_type="SpaceHIL", axis_corr="AxCorr", ext_corr="ExtCorr", stop="Halt",
    )  # fmt: skip
    rob = format_rob(5, AXES, (100.0, 0.0), None, 1, tags)
    assert b"<AxAct J1=" in rob and b"<Stamp>5</Stamp>" in rob and b"<Late N=" in rob
    pkt = parse_rob(rob, tags)
    assert pkt.axes_deg == pytest.approx(AXES) and pkt.ext_mm == (100.0, 0.0)
    with pytest.raises(RsiFormatError):
        parse_rob(rob)  # the default names do not read it
    sen = format_sen(5, AXES, (1.0, 2.0), True, tags)
    assert b'<Sensor Type="SpaceHIL">' in sen and b"<Halt>1</Halt>" in sen
    assert parse_sen(sen, tags).ek_mm == (1.0, 2.0)
    cfg = RsiConfig(tags=tags, rail_axis="Rail")
    assert q_from_rsi(AXES, (100.0, 0.0), cfg)[6] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="XML name"):
        RsiTags(axes_actual="AIPos/../x")
    with pytest.raises(ValueError, match="rail_axis"):
        RsiConfig(rail_axis="E7")


GOOD = format_rob(1, AXES, (0.0,))


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"garbage \x00\xff",
        b"<Rob Type='KUKA'><AIPos A1='0'",  # truncated
        GOOD.replace(b"Rob", b"Sen"),  # wrong root
        GOOD.replace(b'"KUKA"', b'"ABB"'),  # wrong Type
        GOOD.replace(b"<IPOC>1</IPOC>", b""),  # no IPOC
        GOOD.replace(b"<IPOC>1</IPOC>", b"<IPOC>x1</IPOC>"),
        GOOD.replace(b'A3="', b'Q3="'),  # an axis missing
        GOOD.replace(b'A2="-80.250000"', b'A2="abc"'),
        GOOD.replace(b'A2="-80.250000"', b'A2="nan"'),
        b'<!DOCTYPE r [<!ENTITY a "aaaa">]>' + GOOD,  # entities refused outright
        GOOD[:-6] + b"<Pad>" + b"x" * 5000 + b"</Pad></Rob>",  # over the size limit
        GOOD.replace(b"<IPOC>1</IPOC>", b"<IPOC>18446744073709551616</IPOC>"),  # 2^64
        GOOD.replace(b"<IPOC>1</IPOC>", b"<IPOC>" + b"9" * 400 + b"</IPOC>"),
        # an entity declaration in UTF-16, where a byte search for "<!" finds nothing
        (
            '<?xml version="1.0" encoding="UTF-16"?><!DOCTYPE Rob [<!ENTITY n "42">]>'
            + GOOD.decode().replace("<IPOC>1</IPOC>", "<IPOC>&n;</IPOC>")
        ).encode("utf-16"),
        GOOD.replace(b"KUKA", "KÜKA".encode()),  # not ASCII
        GOOD.replace(b"<IPOC>1</IPOC>", b"<IPOC>1_000</IPOC>"),  # Python's int() takes it
        GOOD.replace(b'A2="-80.250000"', b'A2="-80_250"'),
        format_rob(1, AXES, (0.0,), delay=0).replace(b'D="0"', b'D="2.5"'),
        format_rob(1, AXES, (0.0,), delay=0).replace(b'D="0"', b'D="1e300"'),
    ],
)
def test_malformed_rob_raises_format_error(data):
    with pytest.raises(RsiFormatError):
        parse_rob(data)


# -- joint mapping --------------------------------------------------------------


def test_joint_mapping_is_the_kinematics_convention():
    q = q_from_rsi(AXES, (1234.5,))
    np.testing.assert_allclose(q[:6], q_from_kuka_axes(np.radians(AXES)), atol=1e-15)
    assert q[6] == pytest.approx(1.2345)
    np.testing.assert_allclose(q_from_rsi((0, -90, 90, 0, 0, 0), (0.0,)), np.zeros(7), atol=1e-15)
    axes, ext = rsi_from_q(q)
    assert axes == pytest.approx(AXES, abs=1e-12) and ext == pytest.approx((1234.5,))
    cfg = RsiConfig(rail_axis=None, rail_offset_m=2.0)
    assert q_from_rsi(AXES, (), cfg)[6] == 2.0


# -- the driver against a fake controller ---------------------------------------


class FakeRobot:
    """A UDP client playing the robot controller (bounded by socket timeouts)."""

    def __init__(self, driver_addr):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(1.0)
        self.to = driver_addr

    @property
    def address(self):
        return self.sock.getsockname()

    def send(self, data: bytes):
        self.sock.sendto(data, self.to)

    def rob(self, ipoc, axes=AXES, rail_mm=500.0, delay=0):
        self.send(format_rob(ipoc, axes, (rail_mm,), CART, delay))

    def answer(self, timeout=1.0):
        self.sock.settimeout(timeout)
        data, _ = self.sock.recvfrom(4096)
        return parse_sen(data)

    def no_answer(self, timeout=0.05):
        self.sock.settimeout(timeout)
        try:
            self.sock.recvfrom(4096)
        except TimeoutError:
            return True
        return False

    def close(self):
        self.sock.close()


@pytest.fixture
def link():
    drivers, robots = [], []

    def make(**cfg):
        d = RsiDriver(bind="127.0.0.1:0", **cfg)
        d.open()
        r = FakeRobot(d.address)
        drivers.append(d)
        robots.append(r)
        return d, r

    yield make
    for d in drivers:
        d.close()
    for r in robots:
        r.close()


def _records():
    meas, cmd = Measurement(), Command()
    return meas, meas.arr[0], cmd, cmd.arr[0]


def test_driver_protocol_and_ipoc_echo_absolute(link):
    drv, robot = link()
    assert isinstance(drv, Driver) and drv.pacing == "robot" and drv.cycle_s == 0.004
    _, m, _, c = _records()
    m["status"] = SENSOR_VALID | RATES_VALID
    robot.rob(4711, rail_mm=500.0)
    assert drv.read(m, 1.0)
    np.testing.assert_allclose(m["q"], q_from_rsi(AXES, (500.0,)))
    assert m["robot_age"] == 0
    assert m["status"] == ROBOT_VALID | SENSOR_VALID  # RATES_VALID cleared, the sensor's kept
    target = q_from_rsi((1, 2, 3, 4, 5, 6), (600.0,))
    c["q"][:] = target
    drv.write(c)
    sen = robot.answer()
    assert sen.ipoc == 4711 and not sen.stop
    assert sen.ak_deg == pytest.approx((1, 2, 3, 4, 5, 6), abs=1e-6)
    assert sen.ek_mm == pytest.approx((600.0,), abs=1e-6)
    drv.write(c)  # nothing left to answer
    assert robot.no_answer()
    cnt = drv.counters()
    assert cnt["packets"] == 1 and cnt["replies"] == 1 and cnt["writes_without_packet"] == 1


def test_relative_correction_is_offset_from_first_pose(link):
    drv, robot = link(correction="relative")
    _, m, _, c = _records()
    robot.rob(10, rail_mm=500.0)
    assert drv.read(m, 1.0)
    assert drv.reference == (pytest.approx(AXES), pytest.approx((500.0,)))
    c["q"][:] = q_from_rsi(tuple(a + 0.5 for a in AXES), (510.0,))
    drv.write(c)
    sen = robot.answer()
    assert sen.ak_deg == pytest.approx((0.5,) * 6, abs=1e-6)
    assert sen.ek_mm == pytest.approx((10.0,), abs=1e-6)
    robot.rob(14, axes=tuple(a + 0.2 for a in AXES), rail_mm=505.0)  # the robot moved
    assert drv.read(m, 1.0)
    drv.write(c)  # same target: same offset from the *first* pose
    assert robot.answer().ak_deg == pytest.approx((0.5,) * 6, abs=1e-6)


def test_malformed_and_strangers_counted_and_dropped(link):
    drv, robot = link(peer=None)
    _, m, _, c = _records()
    robot.rob(100)
    assert drv.read(m, 1.0)  # the first sender becomes the peer
    assert drv.peer == robot.address
    stranger = FakeRobot(drv.address)
    try:
        stranger.rob(104, axes=(0,) * 6)
        robot.send(b"<Rob Type='KUKA'>broken")
        robot.send(b"\x00" * 10)
        robot.send(format_rob(104, AXES, ()))  # no rail axis: unusable
        robot.rob(104)
        ok = False
        for _ in range(5):
            ok = drv.read(m, 1.0)
            if ok:
                break
        assert ok and drv.last_packet.ipoc == 104
        np.testing.assert_allclose(m["q"], q_from_rsi(AXES, (500.0,)))
        assert stranger.no_answer()
    finally:
        stranger.close()
    cnt = drv.counters()
    assert cnt["strangers"] == 1 and cnt["malformed"] == 3 and cnt["packets"] == 2


def test_a_garbage_datagram_first_does_not_become_the_peer(link):
    drv, robot = link(peer=None)
    _, m, _, _ = _records()
    first = FakeRobot(drv.address)
    try:
        first.send(b"garbage")  # before the robot's first packet
        robot.rob(100)
        ok = any(drv.read(m, 1.0) for _ in range(3))
        assert ok and drv.peer == robot.address
    finally:
        first.close()
    assert drv.counters()["malformed"] == 1 and drv.counters()["strangers"] == 0


def test_one_packet_far_ahead_does_not_lock_the_link(link):
    """A bogus IPOC far ahead (or a restarted controller): the next packets look old;
    after three in a row the driver takes up the sequence again and answers."""
    drv, robot = link()
    _, m, _, c = _records()
    answered = []
    for ipoc in (1000, 1004, 10**12, 1008, 1012, 1016, 1020, 1024):
        robot.rob(ipoc)
        if drv.read(m, 0.5):
            c["q"][:] = m["q"]
            drv.write(c)
            answered.append(robot.answer().ipoc)
    assert answered == [1000, 1004, 10**12, 1016, 1020, 1024]
    cnt = drv.counters()
    assert cnt["ipoc_backwards"] == 2 and cnt["ipoc_resyncs"] == 1  # the third is taken
    assert drv.tick_of(1024) - drv.tick_of(1016) == 8  # the ticks go on from the last


def test_a_frozen_ipoc_or_a_replay_is_never_taken_up_as_a_new_sequence(link):
    """A stalled controller repeats its IPOC, a late burst replays old ones: dropped every
    time (each read on its own), so the robot's data age into the monitor's safe stop."""
    drv, robot = link()
    _, m, _, c = _records()
    for ipoc in (1000, 1004, 1008, 1012):
        robot.rob(ipoc)
        assert drv.read(m, 0.5)
        c["q"][:] = m["q"]
        drv.write(c)
        robot.answer()
    # frozen; old ones counting up (a replay); far back but not counting up three in a row
    for ipoc in [1012] * 8 + [996, 1000, 1004, 1008] + [100, 96, 92, 100, 96]:
        robot.rob(ipoc)
        assert not drv.read(m, 0.2), ipoc
    cnt = drv.counters()
    assert cnt["ipoc_resyncs"] == 0 and cnt["ipoc_backwards"] == 17 and cnt["packets"] == 4


def test_configured_peer_only(link):
    other = FakeRobot(("127.0.0.1", 9))
    try:
        drv, robot = link(peer=f"127.0.0.1:{other.address[1]}")
        _, m, _, _ = _records()
        robot.rob(1)  # not the configured peer
        assert not drv.read(m, 0.05)
        assert drv.counters()["strangers"] == 1
        assert not m["status"] & ROBOT_VALID
    finally:
        other.close()


def test_ipoc_gaps_and_old_packets(link):
    drv, robot = link()
    _, m, _, c = _records()
    for ipoc in (1000, 1004, 1016, 1012, 1020):  # 1008, 1012 missing; 1012 then late: dropped
        robot.rob(ipoc)
        if drv.read(m, 0.5):
            c["q"][:] = m["q"]
            drv.write(c)
            robot.answer()
    cnt = drv.counters()
    assert cnt["ipoc_gaps"] == 1 and cnt["ipoc_missing"] == 2
    assert cnt["ipoc_backwards"] == 1 and cnt["packets"] == 4


def test_read_timeout_keeps_values_and_ages(link):
    drv, robot = link()
    _, m, _, _ = _records()
    robot.rob(1)
    assert drv.read(m, 1.0)
    q = m["q"].copy()
    assert not drv.read(m, 0.01)
    assert not m["status"] & ROBOT_VALID
    assert m["robot_age"] >= 1
    np.testing.assert_array_equal(m["q"], q)


def test_stop_sent_before_the_timeout(link):
    """The robot reports every answer late: the driver stops it before its Timeout trips."""
    drv, robot = link(timeout_cycles=10, stop_margin_cycles=3)
    _, m, _, c = _records()
    stop_at = None
    for i in range(12):
        robot.rob(100 + 4 * i, delay=i)  # Delay grows every cycle
        assert drv.read(m, 1.0)
        c["q"][:] = m["q"]
        drv.write(c)  # answered (the robot says: too late)
        sen = robot.answer()
        assert sen.ipoc == 100 + 4 * i
        if sen.stop and stop_at is None:
            stop_at = i
    assert stop_at == 7  # 7 consecutive late cycles = Timeout 10 - margin 3
    assert drv.stop_reason is not None and "consecutive" in drv.stop_reason
    cnt = drv.counters()
    assert cnt["stopped"] == 1 and cnt["max_consecutive_missed"] == 11
    assert cnt["stop_replies"] == 12 - stop_at


def test_stop_before_timeout_from_missing_packets(link):
    """Without a Delay count, IPOC gaps and unanswered packets are the driver's evidence."""
    drv, robot = link(timeout_cycles=10, stop_margin_cycles=2, late_reply_s=0.5)
    _, m, _, c = _records()
    robot.send(format_rob(0, AXES, (0.0,), delay=None))
    assert drv.read(m, 1.0)
    drv.write(c)
    robot.answer()
    robot.send(format_rob(4 * 5, AXES, (0.0,), delay=None))  # 4 cycles lost on the way
    assert drv.read(m, 1.0)  # no stop yet: 4 missed
    c["q"][:] = m["q"]
    drv.write(c)
    assert not robot.answer().stop
    robot.send(format_rob(4 * 10, AXES, (0.0,), delay=None))  # 4 more: 8 consecutive
    assert drv.read(m, 1.0)
    assert robot.answer().stop  # answered at once, inside read()
    drv.write(c)  # already answered
    assert robot.no_answer()


def test_holdon_unanswered_packets_and_last_correction(link):
    """A packet the runner never answers is counted; the robot repeats the last correction."""
    drv, robot = link(late_reply_s=0.5)
    _, m, _, c = _records()
    robot.rob(0)
    assert drv.read(m, 1.0)
    target = q_from_rsi((1, 2, 3, 4, 5, 6), (7.0,))
    c["q"][:] = target
    drv.write(c)
    assert robot.answer().ak_deg == pytest.approx((1, 2, 3, 4, 5, 6), abs=1e-6)
    for i in (1, 2, 3):  # read, never answered
        robot.rob(4 * i)
        assert drv.read(m, 1.0)
    assert drv.counters()["unanswered"] == 2  # the third is still pending
    assert drv.last_correction[0] == pytest.approx((1, 2, 3, 4, 5, 6), abs=1e-6)
    c["q"][:] = np.nan  # a non-finite target: the last correction again
    drv.write(c)
    assert robot.answer().ak_deg == pytest.approx((1, 2, 3, 4, 5, 6), abs=1e-6)
    assert drv.counters()["nonfinite_commands"] == 1


def test_commanded_stop_and_close_send_stop(link):
    drv, robot = link()
    _, m, _, c = _records()
    robot.rob(8)
    assert drv.read(m, 1.0)
    c["q"][:] = q_from_rsi((1, 1, 1, 1, 1, 1), (1.0,))
    c["stop"] = 1
    c["reason"] = 7
    drv.write(c)
    sen = robot.answer()
    assert sen.stop and sen.ipoc == 8
    assert sen.ak_deg == pytest.approx(AXES, abs=1e-6)  # holds: the last correction (the pose)
    assert "reason 7" in drv.stop_reason
    robot.rob(12)
    assert drv.read(m, 1.0)  # stopped: every later packet is answered with a stop at once
    assert robot.answer().stop
    drv2, robot2 = link()
    robot2.rob(3)
    assert drv2.read(_records()[1], 1.0)
    drv2.close()  # the pending packet is answered with Stop = 1
    sen = robot2.answer()
    assert sen.stop and sen.ipoc == 3
    assert drv2.address is None


def test_bind_error_names_the_address(link):
    drv, _ = link()
    host, port = drv.address
    other = RsiDriver(bind=f"{host}:{port}")
    with pytest.raises(RigError, match=f"{host}:{port}"):
        other.open()
    assert math.isfinite(drv.cycle_s)
