"""ATI Net F/T RDT driver: the codec, the calibration file, and the driver against a fake sensor.

Everything talks over 127.0.0.1 with ephemeral ports; every socket has a
timeout and every loop a bound. No timing is asserted.
"""

from __future__ import annotations

import math
import re
import socket
import threading
import time

import numpy as np
import pytest

from spacehil.boundary import ROBOT_VALID, SENSOR_VALID, Measurement
from spacehil.hw.ati_netft import (
    CMD_BIAS,
    CMD_START,
    CMD_STOP,
    RECORD,
    NetFtCalibration,
    NetFtDriver,
    NetFtFormatError,
    decode_record,
    decode_request,
    encode_record,
    encode_request,
)
from spacehil.hw.base import Driver
from spacehil.hw.errors import RigError, RigUnreachableError

#: A netftapi2.xml as a Net F/T serves it (trimmed; written for these tests).
NETFTAPI2_XML = """<?xml version="1.0" encoding="utf-8"?>
<netft>
  <setserial>FT-TEST-0001</setserial>
  <setfwver>1.0.0</setfwver>
  <cfgnam>spacehil test config</cfgnam>
  <cfgcalsel>0</cfgcalsel>
  <cfgfu>2</cfgfu>
  <cfgtu>4</cfgtu>
  <scfgfu>N</scfgfu>
  <scfgtu>N-mm</scfgtu>
  <cfgcpf>1000000</cfgcpf>
  <cfgcpt>1000</cfgcpt>
  <comrdtrate>1000</comrdtrate>
</netft>
"""


@pytest.fixture
def netftapi2(tmp_path):
    """The fixture file on disk."""
    path = tmp_path / "netftapi2.xml"
    path.write_text(NETFTAPI2_XML, encoding="utf-8")
    return path


# -- codec ----------------------------------------------------------------------


def test_request_round_trip():
    data = encode_request(CMD_START, 0)
    assert data == b"\x12\x34\x00\x02\x00\x00\x00\x00"
    assert decode_request(data) == (CMD_START, 0)
    assert decode_request(encode_request(CMD_BIAS, 5)) == (CMD_BIAS, 5)
    assert decode_request(encode_request(CMD_STOP)) == (CMD_STOP, 0)
    with pytest.raises(NetFtFormatError, match="header"):
        decode_request(b"\x43\x21" + data[2:])
    with pytest.raises(NetFtFormatError, match="8"):
        decode_request(data[:6])


def test_record_round_trip():
    counts = (1, -2, 2**31 - 1, -(2**31), 0, 123456)
    data = encode_record(2**32 + 5, 77, 0x80000000, counts)  # sequences wrap modulo 2**32
    assert len(data) == RECORD.size == 36
    rec = decode_record(data)
    assert rec.rdt_sequence == 5 and rec.ft_sequence == 77 and rec.status == 0x80000000
    assert rec.counts == counts
    for bad in (b"", data[:35], data + b"\x00"):
        with pytest.raises(NetFtFormatError):
            decode_record(bad)


def test_calibration_from_netftapi2_xml(netftapi2):
    cal = NetFtCalibration.from_xml(netftapi2)
    assert cal.counts_per_force == 1e6 and cal.counts_per_torque == 1e3
    assert cal.force_unit == "N" and cal.torque_unit == "N-mm"
    w = cal.to_si((1_000_000, -2_500_000, 0, 1000, -500, 250_000))
    np.testing.assert_allclose(w, (1.0, -2.5, 0.0, 1e-3, -5e-4, 0.25))  # N mm -> N m
    counts, clipped = cal.to_counts(w)
    assert counts == (1_000_000, -2_500_000, 0, 1000, -500, 250_000) and clipped == 0
    assert cal.to_counts((1e4, 0, 0, 0, 0, float("nan")))[1] == 2  # beyond int32; non-finite
    assert NetFtCalibration.from_xml(NETFTAPI2_XML) == cal  # the text itself


def test_calibration_unit_codes_and_errors():
    xml = (
        "<netft><cfgcpf>1000</cfgcpf><cfgcpt>1000</cfgcpt><cfgfu>1</cfgfu><cfgtu>1</cfgtu></netft>"
    )
    cal = NetFtCalibration.from_xml(xml)  # codes only: lbf and lbf-in
    w = cal.to_si((1000, 0, 0, 1000, 0, 0))
    assert w[0] == pytest.approx(4.4482216152605) and w[3] == pytest.approx(0.112984829027617)
    with pytest.raises(RigError, match="cfgcpf"):
        NetFtCalibration.from_xml("<netft><cfgcpt>1</cfgcpt></netft>")
    with pytest.raises(RigError, match="unit"):
        NetFtCalibration.from_xml(xml.replace("<cfgtu>1</cfgtu>", "<scfgtu>furlong</scfgtu>"))
    with pytest.raises(RigError, match="cannot read"):
        NetFtCalibration.from_xml("/nonexistent/netftapi2.xml")
    with pytest.raises(ValueError):
        NetFtCalibration(force_unit="stone")


# -- the driver against a fake sensor -------------------------------------------


class FakeSensor:
    """A UDP socket playing the Net F/T: answers the start request, then sends what it is told."""

    def __init__(self):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(2.0)
        self.client = None
        self.requests = []

    @property
    def address(self):
        return self.sock.getsockname()

    def serve_start(self, first_record: bytes):
        """In a thread: wait for the start request, answer with one record."""

        def run():
            try:
                data, addr = self.sock.recvfrom(64)
            except TimeoutError:
                return
            self.requests.append(decode_request(data))
            self.client = addr
            self.sock.sendto(first_record, addr)

        t = threading.Thread(target=run, daemon=True)
        t.start()
        return t

    def send(self, data: bytes):
        self.sock.sendto(data, self.client)

    def close(self):
        self.sock.close()


def _wait_for(pred, timeout=2.0):
    """Poll ``pred`` until true or the timeout (bounded)."""
    deadline = time.perf_counter() + timeout
    for _ in range(10_000):
        if pred() or time.perf_counter() > deadline:
            break
        time.sleep(0.001)
    return pred()


@pytest.fixture
def sensor_and_driver():
    sensor = FakeSensor()
    cal = NetFtCalibration.from_xml(NETFTAPI2_XML)
    drv = NetFtDriver(sensor=sensor.address, calibration=cal, open_timeout_s=1.0)
    t = sensor.serve_start(encode_record(1, 10, 0, (1_000_000, 0, 0, 0, 0, 0)))
    drv.open()
    t.join(timeout=2.0)
    yield sensor, drv
    drv.close()
    sensor.close()


def test_stream_sequence_faults_and_conversion(sensor_and_driver):
    sensor, drv = sensor_and_driver
    assert isinstance(drv, Driver) and drv.pacing == "clock"
    assert drv.address[0] == "127.0.0.1"  # not told where: the interface towards the sensor
    assert sensor.requests == [(CMD_START, 0)]
    meas = Measurement()
    m = meas.arr[0]
    m["status"] = ROBOT_VALID
    assert drv.read(m, 0.5)
    assert m["wrench"][0] == pytest.approx(1.0) and m["status"] == ROBOT_VALID | SENSOR_VALID
    good = (2_000_000, -1_000_000, 500_000, 1000, 2000, -3000)
    sensor.send(encode_record(2, 11, 0, (0,) * 6))
    sensor.send(encode_record(4, 13, 0, good))  # 3 lost: one gap
    sensor.send(encode_record(3, 12, 0, (9,) * 6))  # late: out of order, dropped
    sensor.send(encode_record(4, 13, 0, (9,) * 6))  # repeated: dropped
    sensor.send(b"\x00" * 20)  # short: dropped
    sensor.send(encode_record(5, 14, 0, good) + b"\x00")  # too long: dropped
    sensor.send(encode_record(5, 14, 0x00010000, (9,) * 6))  # status fault: invalid sample
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        stranger.bind(("127.0.0.1", 0))
        stranger.sendto(encode_record(6, 15, 0, (9,) * 6), drv.address)
    finally:
        stranger.close()
    assert _wait_for(lambda: drv.poll() >= 6 and drv.counters()["strangers"] == 1)
    assert drv.read(m, 0.0)  # sample 4: the last valid one
    np.testing.assert_allclose(m["wrench"], (2.0, -1.0, 0.5, 1e-3, 2e-3, -3e-3))
    assert m["sensor_age"] >= 0
    assert not drv.read(m, 0.0)  # nothing new: the wrench stays, SENSOR_VALID cleared
    assert not m["status"] & SENSOR_VALID and m["status"] & ROBOT_VALID
    np.testing.assert_allclose(m["wrench"], (2.0, -1.0, 0.5, 1e-3, 2e-3, -3e-3))
    c = drv.counters()
    assert c["packets"] == 6 and c["gaps"] == 1 and c["lost"] == 1
    assert c["out_of_order"] == 1 and c["duplicates"] == 1 and c["short"] == 2
    assert c["status_faults"] == 1 and c["last_status"] == 0x00010000 and c["strangers"] == 1
    sensor.send(encode_record(6, 15, 0, (0,) * 6))  # healthy again
    assert _wait_for(lambda: drv.poll() and drv.latest_sequence == 6)
    assert drv.read(m, 0.0) and m["wrench"][0] == 0.0
    assert len(drv.ages_s()) == 3


def test_a_sensor_that_restarts_its_sequence_is_followed_after_three_records(
    sensor_and_driver,
):
    sensor, drv = sensor_and_driver
    meas = Measurement()
    m = meas.arr[0]
    for seq in range(5000, 5004):
        sensor.send(encode_record(seq, seq, 0, (1_000_000,) * 3 + (0,) * 3))
    assert _wait_for(lambda: drv.poll() >= 0 and drv.latest_sequence == 5003)
    for seq in (1, 2, 3, 4):  # restarted: far behind the last one taken (5003)
        sensor.send(encode_record(seq, seq, 0, (2_000_000, 0, 0, 0, 0, 0)))
    assert _wait_for(lambda: drv.poll() >= 0 and drv.latest_sequence == 4)
    c = drv.counters()
    assert c["out_of_order"] == 2 and c["resyncs"] == 1  # the third is taken
    assert c["gaps"] == 1  # 1 -> 5000 only: none at the restart
    assert drv.read(m, 0.0) and m["wrench"][0] == pytest.approx(2.0)


def test_old_records_that_do_not_count_up_are_never_a_new_sequence(sensor_and_driver):
    sensor, drv = sensor_and_driver
    for seq in range(5000, 5004):
        sensor.send(encode_record(seq, seq, 0, (0,) * 6))
    assert _wait_for(lambda: drv.poll() >= 0 and drv.latest_sequence == 5003)
    # far behind but not counting up three in a row; then near behind, counting up
    for seq in (3, 2, 4, 1, 3, 2, 4990, 4991, 4992, 4993):
        sensor.send(encode_record(seq, seq, 0, (0,) * 6))
    assert _wait_for(lambda: drv.poll() >= 0 and drv.counters()["out_of_order"] == 10)
    assert drv.counters()["resyncs"] == 0 and drv.latest_sequence == 5003


def test_a_calibration_that_would_make_forces_zero_or_infinite_is_refused():
    for bad in (math.inf, math.nan, 1e-320, 0.0, -1.0):
        with pytest.raises(ValueError, match="counts_per_force"):
            NetFtCalibration(counts_per_force=bad)
    doc = NETFTAPI2_XML if isinstance(NETFTAPI2_XML, str) else NETFTAPI2_XML.decode()
    hidden = ('<?xml version="1.0" encoding="UTF-16"?><!DOCTYPE n [<!ENTITY c "1">]>'
              + doc[doc.index("<", 1):]).encode("utf-16")  # fmt: skip
    with pytest.raises(RigError, match="not UTF-8"):
        NetFtCalibration.from_xml(hidden)
    with pytest.raises(RigError, match="DTD or entities"):
        NetFtCalibration.from_xml('<!DOCTYPE n [<!ENTITY c "1">]>' + doc)
    # a sensor's file in Latin-1, as it declares, with a non-ASCII name: read
    body = doc[doc.index("<", 1) :].replace("<cfgcpf>", "<name>Kraftsensor µ</name><cfgcpf>", 1)
    latin = ('<?xml version="1.0" encoding="ISO-8859-1"?>' + body).encode("latin-1")
    assert NetFtCalibration.from_xml(latin) == NetFtCalibration.from_xml(NETFTAPI2_XML)
    with pytest.raises(RigError, match="encoding 'UTF-16' not taken"):
        NetFtCalibration.from_xml(b'<?xml version="1.0" encoding="UTF-16"?>' + body.encode())


def test_bias_and_stop_requests(sensor_and_driver):
    sensor, drv = sensor_and_driver
    drv.bias()
    assert decode_request(sensor.sock.recvfrom(64)[0]) == (CMD_BIAS, 0)
    drv.close()
    assert decode_request(sensor.sock.recvfrom(64)[0]) == (CMD_STOP, 0)
    assert drv.address is None


def test_unreachable_sensor_names_the_address():
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # takes the requests, never answers
    try:
        host, port = silent.getsockname()
        drv = NetFtDriver(sensor=f"{host}:{port}", open_timeout_s=0.2)
        with pytest.raises(RigUnreachableError, match=f"{host}:{port}") as err:
            drv.open()
        assert drv.address is None
        # the local address it was sent from, as bound (the OS's port, not the 0 asked for)
        local = re.search(r"reach it from 127\.0\.0\.1:(\d+)\?", str(err.value))
        assert local and int(local.group(1)) > 0, str(err.value)
        silent.settimeout(1.0)
        assert decode_request(silent.recvfrom(64)[0]) == (CMD_START, 0)
    finally:
        silent.close()


def test_the_client_binds_the_interface_the_route_to_the_sensor_takes():
    """A client bound to 127.0.0.1 cannot reach a sensor on the rig's network.

    ``local_address_towards`` only consults the routing table (a UDP
    ``connect`` sends nothing), so the non-loopback case sends no packet.
    """
    from spacehil.hw.errors import RigError
    from spacehil.hw.net import local_address_towards

    assert local_address_towards(("127.0.0.1", 49152)) == "127.0.0.1"
    assert local_address_towards(("localhost", 0)) == "127.0.0.1"
    try:
        ip = local_address_towards(("192.0.2.1", 49152))  # TEST-NET-1: never a real host
    except RigError as exc:  # a machine with no route off loopback
        assert "no route to 192.0.2.1:49152" in str(exc)
    else:
        assert not ip.startswith("127."), ip
