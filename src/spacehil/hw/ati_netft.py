"""ATI Net F/T driver: the sensor's raw data transfer (RDT) over UDP.

The protocol
------------
The sensor listens on UDP port 49152. A request is 8 bytes, ``'>HHI'``:
header ``0x1234``, a command, a sample count (0: endless). Commands:
``0x0002`` start real-time streaming, ``0x0000`` stop, ``0x0042`` software
bias (zero the readings at the present load). While streaming, the sensor
sends one 36-byte record per sample to the address the start request came
from, ``'>III6i'``: ``rdt_sequence`` (one per record sent: a gap is a lost
record), ``ft_sequence`` (the sensor's internal sample count), ``status``
(0: healthy; anything else is a fault), then Fx, Fy, Fz, Tx, Ty, Tz in
*counts*. One client only: a second client's start request takes the stream
over. Rates go up to about 7 kHz.

Counts per unit are the sensor's ``cfgcpf`` (force) and ``cfgcpt`` (torque),
read from its ``netftapi2.xml`` (:meth:`NetFtCalibration.from_xml`, units
from ``scfgfu``/``scfgtu``, or the unit codes ``cfgfu``/``cfgtu``) or given
in the configuration. The driver converts to SI: N and N·m (a sensor set to
N·mm is divided by 1000).

The driver (:class:`NetFtDriver`) has no thread: each read drains the
socket to the latest sample (non-blocking), checking every record on the
way, so the sample read is the newest that has arrived. It counts records
lost (``rdt_sequence`` gaps), out of order or repeated (dropped), short or
garbled (dropped), from strangers (dropped), and records with a nonzero
status (counted; the sample is invalid: the wrench keeps its last good value
and ``SENSOR_VALID`` is not set). A sensor that sends nothing within
``open_timeout_s`` of the start request is unreachable (UDP has no
connection to fail): :meth:`NetFtDriver.open` raises
:class:`~spacehil.hw.errors.RigUnreachableError` naming the address.

Frame and sign: ``Measurement.wrench`` is the sensor's own reading, in its
frame, about its origin. ``NetFtDriver(signs=...)`` flips channels where a
rig's mounting makes the sensor read the opposite of the model's convention
(what the servicer exerts on the target).
"""

from __future__ import annotations

import codecs
import math
import re
import select
import socket
import struct
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..boundary import SENSOR_VALID
from .base import CLOCK_PACED
from .errors import RigError, RigUnreachableError
from .net import (
    LOOPBACK,
    SequenceResync,
    format_address,
    local_address_towards,
    parse_address,
    resolve,
    udp_socket,
)

__all__ = [
    "RDT_PORT",
    "RDT_HEADER",
    "CMD_STOP",
    "CMD_START",
    "CMD_BIAS",
    "REQUEST",
    "RECORD",
    "FORCE_UNITS",
    "TORQUE_UNITS",
    "NetFtFormatError",
    "RdtRecord",
    "encode_request",
    "decode_request",
    "encode_record",
    "decode_record",
    "NetFtCalibration",
    "NetFtDriver",
]

RDT_PORT = 49152
RDT_HEADER = 0x1234
CMD_STOP = 0x0000
CMD_START = 0x0002
CMD_BIAS = 0x0042

#: The 8-byte request: header, command, sample count.
REQUEST = struct.Struct(">HHI")
#: The 36-byte record: rdt_sequence, ft_sequence, status, Fx..Tz counts.
RECORD = struct.Struct(">III6i")

#: Force units [N per unit], by name (``scfgfu``) and by ATI's unit code (``cfgfu``).
FORCE_UNITS = {
    "N": 1.0, "kN": 1e3, "lbf": 4.4482216152605, "klbf": 4448.2216152605, "kgf": 9.80665,
    "gf": 9.80665e-3, 1: 4.4482216152605, 2: 1.0, 3: 4448.2216152605, 4: 1e3, 5: 9.80665,
    6: 9.80665e-3,
}  # fmt: skip
#: Torque units [N m per unit], by name (``scfgtu``) and by ATI's unit code (``cfgtu``).
TORQUE_UNITS = {
    "N-m": 1.0, "Nm": 1.0, "N-mm": 1e-3, "Nmm": 1e-3, "kN-m": 1e3, "kNm": 1e3,
    "lbf-in": 0.112984829027617, "lbf-ft": 1.3558179483314, "kgf-cm": 0.0980665,
    1: 0.112984829027617, 2: 1.3558179483314, 3: 1.0, 4: 1e-3, 5: 0.0980665, 6: 1e3,
}  # fmt: skip

_INT32 = (-(2**31), 2**31 - 1)


class NetFtFormatError(ValueError):
    """An RDT request or record that cannot be used: the message says why."""


class RdtRecord(NamedTuple):
    """One decoded RDT record.

    Attributes
    ----------
    rdt_sequence : int
        Record count of the stream (a gap is a lost record).
    ft_sequence : int
        The sensor's internal sample count.
    status : int
        Status word (0: healthy).
    counts : tuple of 6 int
        Fx, Fy, Fz, Tx, Ty, Tz [counts].
    """

    rdt_sequence: int
    ft_sequence: int
    status: int
    counts: tuple


def encode_request(command: int, count: int = 0) -> bytes:
    """The 8-byte request ``'>HHI'`` (header 0x1234, command, sample count).

    Parameters
    ----------
    command : int
        :data:`CMD_START`, :data:`CMD_STOP` or :data:`CMD_BIAS`.
    count : int
        Samples to send (0: endless).

    Returns
    -------
    bytes
    """
    return REQUEST.pack(RDT_HEADER, int(command), int(count))


def decode_request(data: bytes) -> tuple[int, int]:
    """Decode a request (the emulated sensor's side).

    Parameters
    ----------
    data : bytes
        The UDP payload.

    Returns
    -------
    tuple of (int, int)
        ``(command, count)``.

    Raises
    ------
    NetFtFormatError
        If it is not 8 bytes or the header is not 0x1234.
    """
    if len(data) != REQUEST.size:
        raise NetFtFormatError(f"request of {len(data)} bytes, expected {REQUEST.size}")
    header, command, count = REQUEST.unpack(data)
    if header != RDT_HEADER:
        raise NetFtFormatError(f"request header 0x{header:04x}, expected 0x{RDT_HEADER:04x}")
    return command, count


def encode_record(rdt_sequence: int, ft_sequence: int, status: int, counts) -> bytes:
    """The 36-byte record ``'>III6i'`` (sequences taken modulo 2**32).

    Parameters
    ----------
    rdt_sequence, ft_sequence : int
        Record and sample counts.
    status : int
        Status word.
    counts : sequence of 6 int
        Fx..Tz [counts], each within int32.

    Returns
    -------
    bytes
    """
    m = 0xFFFFFFFF
    return RECORD.pack(rdt_sequence & m, ft_sequence & m, status & m, *(int(c) for c in counts))


def decode_record(data: bytes) -> RdtRecord:
    """Decode one RDT record.

    Parameters
    ----------
    data : bytes
        The UDP payload.

    Returns
    -------
    RdtRecord

    Raises
    ------
    NetFtFormatError
        If it is not 36 bytes.
    """
    if len(data) != RECORD.size:
        raise NetFtFormatError(f"record of {len(data)} bytes, expected {RECORD.size}")
    v = RECORD.unpack(data)
    return RdtRecord(v[0], v[1], v[2], v[3:])


def _unit(table: dict, value, what: str) -> float:
    key = value
    if isinstance(value, str):
        s = value.strip()
        key = int(s) if s.isdigit() else s
    if key not in table:
        names = ", ".join(k for k in table if isinstance(k, str))
        raise ValueError(f"unknown {what} unit {value!r} (known: {names}, or ATI's codes 1-6)")
    return table[key]


class NetFtCalibration(BaseModel):
    """Counts per unit of a Net F/T and its units (``netftapi2.xml``: cfgcpf, cfgcpt, units).

    ``counts_per_force``: counts per force unit (``cfgcpf``);
    ``counts_per_torque``: counts per torque unit (``cfgcpt``);
    ``force_unit``: a name of :data:`FORCE_UNITS` (``"N"``, ``"lbf"``, ...)
    or ATI's code; ``torque_unit``: a name of :data:`TORQUE_UNITS`
    (``"N-mm"``, ``"N-m"``, ...) or ATI's code. Defaults: 1e6 counts/N and
    1e3 counts/N·mm.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    counts_per_force: float = Field(1e6, ge=1e-3, allow_inf_nan=False)
    counts_per_torque: float = Field(1e3, ge=1e-3, allow_inf_nan=False)
    force_unit: str = "N"
    torque_unit: str = "N-mm"

    @field_validator("force_unit")
    @classmethod
    def _force(cls, v):
        _unit(FORCE_UNITS, v, "force")
        return v

    @field_validator("torque_unit")
    @classmethod
    def _torque(cls, v):
        _unit(TORQUE_UNITS, v, "torque")
        return v

    @classmethod
    def from_xml(cls, source) -> NetFtCalibration:
        """Read a sensor's ``netftapi2.xml`` (a path, or its text or bytes).

        ``cfgcpf`` and ``cfgcpt`` are required; the units are ``scfgfu`` and
        ``scfgtu`` where present, else the codes ``cfgfu`` and ``cfgtu``,
        else N and N·mm.

        Parameters
        ----------
        source : str, pathlib.Path or bytes
            The file, or the document itself (text starting with ``<``).

        Returns
        -------
        NetFtCalibration

        Raises
        ------
        RigError
            If the document cannot be read or lacks the counts.
        """
        if isinstance(source, bytes):
            data, where = source, "netftapi2.xml document"
        elif isinstance(source, str) and source.lstrip().startswith("<"):
            data, where = source.encode(), "netftapi2.xml document"
        else:
            where = str(source)
            try:
                data = Path(source).read_bytes()
            except OSError as exc:
                raise RigError(f"cannot read {where}: {exc}") from None
        if len(data) > 1 << 20:
            raise RigError(f"{where}: refused (over 1 MiB)")
        # decoded as it declares (UTF-8 if it does not): a byte search would not see a
        # declaration in UTF-16; only the ASCII-compatible encodings are taken
        m = re.match(rb"""\s*<\?xml[^>]*?encoding\s*=\s*["']([A-Za-z0-9._-]+)["']""", data)
        encoding = m.group(1).decode() if m else "UTF-8"
        try:
            if codecs.lookup(encoding).name not in ("utf-8", "ascii", "iso8859-1", "cp1252"):
                raise LookupError(encoding)
            doc = data.decode(encoding)
        except LookupError:
            raise RigError(f"{where}: encoding {encoding!r} not taken (UTF-8 or Latin-1)") from None
        except UnicodeDecodeError as exc:
            raise RigError(f"{where}: not {encoding} text (byte {exc.start})") from None
        if "<!ENTITY" in doc or "<!DOCTYPE" in doc:
            raise RigError(f"{where}: refused (declares a DTD or entities)")
        try:
            root = ET.fromstring(doc)
        except (ET.ParseError, ValueError, LookupError) as exc:  # LookupError: unknown encoding
            raise RigError(f"{where}: not XML: {exc}") from None

        def text(tag):
            el = root.find(f".//{tag}")
            return None if el is None or el.text is None else el.text.strip()

        cpf, cpt = text("cfgcpf"), text("cfgcpt")
        if cpf is None or cpt is None:
            raise RigError(f"{where}: no <cfgcpf> and <cfgcpt> (counts per force and torque)")
        try:
            return cls(
                counts_per_force=float(cpf),
                counts_per_torque=float(cpt),
                force_unit=text("scfgfu") or text("cfgfu") or "N",
                torque_unit=text("scfgtu") or text("cfgtu") or "N-mm",
            )
        except ValueError as exc:
            raise RigError(f"{where}: {exc}") from None

    @property
    def force_per_count(self) -> float:
        """Newtons per force count."""
        return _unit(FORCE_UNITS, self.force_unit, "force") / self.counts_per_force

    @property
    def torque_per_count(self) -> float:
        """Newton metres per torque count."""
        return _unit(TORQUE_UNITS, self.torque_unit, "torque") / self.counts_per_torque

    def to_si(self, counts) -> tuple:
        """Wrench [N, N m] of six counts.

        Parameters
        ----------
        counts : sequence of 6 int
            Fx..Tz [counts].

        Returns
        -------
        tuple of 6 float
        """
        f, t = self.force_per_count, self.torque_per_count
        return (
            counts[0] * f, counts[1] * f, counts[2] * f, counts[3] * t, counts[4] * t, counts[5] * t
        )  # fmt: skip

    def to_counts(self, wrench) -> tuple[tuple, int]:
        """Counts of a wrench [N, N m], rounded and clipped to int32 (the emulated sensor's side).

        Parameters
        ----------
        wrench : sequence of 6 float
            Fx, Fy, Fz [N], Tx, Ty, Tz [N m].

        Returns
        -------
        counts : tuple of 6 int
        clipped : int
            How many channels were clipped (non-finite values count and give 0).
        """
        f, t = self.force_per_count, self.torque_per_count
        out = []
        clipped = 0
        for i in range(6):
            x = wrench[i] / (f if i < 3 else t)
            if not math.isfinite(x):
                out.append(0)
                clipped += 1
                continue
            c = round(x)
            if c < _INT32[0] or c > _INT32[1]:
                c = min(max(c, _INT32[0]), _INT32[1])
                clipped += 1
            out.append(c)
        return tuple(out), clipped


class _Sample(NamedTuple):
    t: float
    rdt_sequence: int
    ft_sequence: int
    wrench: tuple


_COUNTERS = (
    "packets", "short", "strangers", "gaps", "lost", "out_of_order", "duplicates",
    "status_faults", "socket_errors", "requests", "stuck", "resyncs",
)  # fmt: skip

#: Records in a row more than :data:`SEQUENCE_RESYNC_BEHIND` behind the last one
#: taken, each ahead of the one before it, after which the sequence is taken up
#: anew (``resyncs``): a restarted sensor, or one record far ahead, must not leave
#: every later record out of order; a reordered record never counts.
SEQUENCE_RESYNC_AFTER = 3
#: How far behind the last record taken a record must be to count toward a resync
#: (0.15 s of records at the Net F/T's 7 kHz).
SEQUENCE_RESYNC_BEHIND = 1024


def _counts_up(a: int, b: int) -> bool:
    """``a`` comes after ``b`` in the 32-bit ``rdt_sequence`` (which wraps)."""
    return 0 < (a - b) & 0xFFFFFFFF < 1 << 31


#: Most datagrams one drain reads (a 7 kHz stream leaves 28 per 4 ms cycle).
MAX_DRAIN = 4096

#: Valid samples kept for :meth:`NetFtDriver.fill_history` (a 7 kHz stream: 9 ms).
HISTORY = 64

#: Linux's ``SO_TIMESTAMPNS`` / ``SCM_TIMESTAMPNS`` (not in Python's socket module).
_SO_TIMESTAMPNS = 35
_TIMESPEC = struct.Struct("@qq")


class NetFtDriver:
    """The ATI Net F/T RDT driver: the wrench channel (a clock-paced Driver).

    No thread: :meth:`fill` drains the (non-blocking) socket to the latest
    record, so the sample a reader gets is the newest that has arrived, with
    the sequence checks done on every record on the way. Each record's
    arrival time is the kernel's receive time stamp (``SO_TIMESTAMPNS``, on
    Linux) where available, else the time it was drained; ``sensor_age``
    and :meth:`ages_s` count from it.

    Parameters
    ----------
    sensor : str or tuple
        The sensor's ``HOST:PORT`` (default ``127.0.0.1:49152``, where
        ``spacehil emulate`` listens; a real sensor's factory address is
        192.168.1.1).
    bind : str or tuple, optional
        Local ``HOST:PORT`` (default: any free port on the interface the
        route to the sensor takes, :func:`~spacehil.hw.net.local_address_towards`:
        ``127.0.0.1`` for a sensor on loopback, the rig-side interface's
        address for a real one).
    calibration : NetFtCalibration, str or pathlib.Path, optional
        Counts per unit, or the path or text of a ``netftapi2.xml`` (default
        :class:`NetFtCalibration`).
    open_timeout_s : float
        How long :meth:`open` waits for the first record after the start request.
    tick_s : float
        The controller's sample time, the unit of ``sensor_age`` [s].
    cycle_s : float
        The period a clock-paced runner keeps [s].
    bias_on_open : bool
        Send a software bias request once streaming.
    signs : sequence of 6 float
        Factors per channel applied after the conversion (default all +1).
    kernel_timestamps : bool
        Use the kernel's receive time stamps where the platform has them.
    rate_hz : float, optional
        The RDT output rate set on the sensor [Hz] (default ``1 / tick_s``):
        how many records :meth:`fill_history` steps back per tick.
    stuck_samples : int
        Plausibility check of a frozen sensor (0: off, the default): a record
        whose six counts repeat the previous record's for this many records
        in a row is counted (``stuck``) and not taken as a new sample (the
        last one stays and ages, so a long freeze is a stale sensor). A live
        sensor's noise never repeats six channels of counts; a noise-free
        emulated one, or a stream faster than its samples, does: leave it off there.

    Attributes
    ----------
    pacing : str
        ``"clock"``.
    cycle_s : float
    calibration : NetFtCalibration
    """

    pacing = CLOCK_PACED

    def __init__(
        self,
        sensor=f"{LOOPBACK}:{RDT_PORT}",
        bind=None,
        calibration=None,
        open_timeout_s: float = 0.5,
        tick_s: float = 0.001,
        cycle_s: float = 0.001,
        bias_on_open: bool = False,
        signs=(1.0,) * 6,
        kernel_timestamps: bool = True,
        rate_hz: float | None = None,
        stuck_samples: int = 0,
    ):
        if calibration is None:
            calibration = NetFtCalibration()
        elif not isinstance(calibration, NetFtCalibration):
            calibration = NetFtCalibration.from_xml(calibration)
        self.calibration = calibration
        self._sensor = parse_address(sensor)
        self._bind_cfg = None if bind is None else parse_address(bind)  # None: chosen at open
        self.open_timeout_s = float(open_timeout_s)
        self.tick_s = float(tick_s)
        self.cycle_s = float(cycle_s)
        self.bias_on_open = bool(bias_on_open)
        self.stuck_samples = int(stuck_samples)
        self.rate_hz = 1.0 / self.tick_s if rate_hz is None else float(rate_hz)
        if not self.rate_hz > 0.0:
            raise ValueError(f"rate_hz = {rate_hz!r}: must be > 0")
        self._h_seq = np.zeros(HISTORY, dtype=np.int64)
        self._h_t = np.zeros(HISTORY)
        self._h_w = np.zeros((HISTORY, 6))
        self._signs = tuple(float(s) for s in signs)
        if len(self._signs) != 6:
            raise ValueError(f"signs needs 6 values, got {len(self._signs)}")
        self._want_ts = bool(kernel_timestamps) and sys.platform.startswith("linux")
        self._ts = False
        self._sock: socket.socket | None = None
        self._buf = bytearray(RECORD.size + 64)
        self._anc = socket.CMSG_SPACE(_TIMESPEC.size) if hasattr(socket, "CMSG_SPACE") else 0
        self._c = dict.fromkeys(_COUNTERS, 0)
        self._ages = np.zeros(1 << 16)
        self._n_ages = 0
        self._reset()

    def _reset(self) -> None:
        self._latest: _Sample | None = None
        self._any = False
        self._last_seq: int | None = None
        self._resync = SequenceResync(SEQUENCE_RESYNC_AFTER)
        self._last_status = 0
        self._filled_seq: int | None = None
        self._t_open = time.perf_counter()
        self._last_counts = None
        self._n_same = 0
        self._n_hist = 0

    # -- life cycle -------------------------------------------------------------

    @property
    def sensor(self) -> tuple:
        """The sensor's ``(host, port)``."""
        return self._sensor

    @property
    def address(self) -> tuple | None:
        """The local ``(host, port)`` (None while closed)."""
        return self._sock.getsockname() if self._sock is not None else None

    @property
    def kernel_timestamps(self) -> bool:
        """Whether arrival times are the kernel's receive time stamps."""
        return self._ts

    @property
    def latest_sequence(self) -> int | None:
        """The ``rdt_sequence`` of the latest valid sample drained (None before the first)."""
        s = self._latest
        return None if s is None else s.rdt_sequence

    def _request(self, command: int, count: int = 0) -> None:
        try:
            self._sock.sendto(encode_request(command, count), self._sensor_ip)
            self._c["requests"] += 1
        except OSError:
            self._c["socket_errors"] += 1

    def open(self) -> None:
        """Bind, start the stream and wait for the first record.

        Raises
        ------
        RigUnreachableError
            If no record came within ``open_timeout_s`` after the start
            request (the message names the sensor's address).
        RigError
            If the local socket cannot be bound.
        """
        if self._sock is not None:
            return
        self._reset()
        self._sensor_ip = resolve(self._sensor)
        bind = self._bind_cfg or (local_address_towards(self._sensor_ip), 0)
        sock = udp_socket(bind, "ATI Net F/T driver", rcvbuf=1 << 18)
        sock.setblocking(False)
        self._ts = False
        if self._want_ts and self._anc:
            try:
                sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self._ts = True
            except OSError:
                pass
        self._sock = sock
        deadline = time.perf_counter() + self.open_timeout_s
        resend = max(self.open_timeout_s / 4, 0.01)
        next_request = 0.0
        for _ in range(100_000):  # the start request, repeated a few times (UDP may drop it)
            now = time.perf_counter()
            if now >= next_request:
                self._request(CMD_START, 0)
                next_request = now + resend
            left = deadline - now
            if left <= 0.0:
                break
            select.select([sock], [], [], min(left, next_request - now))
            self._drain()
            if self._any:
                break
        if not self._any:
            local = sock.getsockname()
            sock.close()
            self._sock = None
            raise RigUnreachableError(
                f"ATI Net F/T at {format_address(self._sensor)}: no RDT record within "
                f"{self.open_timeout_s:g} s after the start request (is the sensor at that "
                f"address, powered, and does UDP reach it from {format_address(local)}?)"
            )
        if self.bias_on_open:
            self.bias()

    def bias(self) -> None:
        """Ask the sensor for a software bias (zero its readings at the present load)."""
        if self._sock is not None:
            self._request(CMD_BIAS, 0)

    def close(self) -> None:
        """Stop the stream (request 0x0000) and close the socket."""
        sock = self._sock
        if sock is None:
            return
        self._request(CMD_STOP, 0)
        sock.close()
        self._sock = None

    # -- receiving --------------------------------------------------------------

    def _drain(self) -> None:
        """Read every datagram waiting (at most :data:`MAX_DRAIN`), newest kept."""
        sock = self._sock
        if sock is None:
            return
        buf = self._buf
        now_perf = now_real = None
        for _ in range(MAX_DRAIN):
            try:
                if self._ts:
                    n, anc, _, addr = sock.recvmsg_into([buf], self._anc)
                else:
                    n, addr = sock.recvfrom_into(buf)
                    anc = ()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP error reported on the socket
                self._c["socket_errors"] += 1
                continue
            if now_perf is None:
                now_perf, now_real = time.perf_counter(), time.time_ns()
            t = now_perf
            for level, kind, data in anc:
                if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                    if len(data) >= _TIMESPEC.size:
                        sec, nsec = _TIMESPEC.unpack_from(data)
                        age = (now_real - (sec * 1_000_000_000 + nsec)) * 1e-9
                        if 0.0 <= age < 10.0:
                            t = now_perf - age
            self._on_packet(bytes(buf[:n]), addr, t)

    def _on_packet(self, data: bytes, addr, t: float) -> None:
        """Count, check and keep one received datagram."""
        c = self._c
        if addr[0] != self._sensor_ip[0] or addr[1] != self._sensor_ip[1]:
            c["strangers"] += 1
            return
        try:
            rec = decode_record(data)
        except NetFtFormatError:
            c["short"] += 1
            return
        c["packets"] += 1
        self._any = True
        if self._last_seq is not None:
            d = (rec.rdt_sequence - self._last_seq) & 0xFFFFFFFF
            if d == 0:
                c["duplicates"] += 1
                return
            if d >= 1 << 31:
                # a new sequence only far behind (not a reordered record) and counting up
                far = (1 << 32) - d > SEQUENCE_RESYNC_BEHIND
                if not self._resync.behind(rec.rdt_sequence, far, _counts_up):
                    c["out_of_order"] += 1
                    return
                c["resyncs"] += 1  # the sensor restarted, or one record was far ahead
            elif d > 1:
                c["gaps"] += 1
                c["lost"] += d - 1
        self._resync.reset()
        self._last_seq = rec.rdt_sequence
        self._last_status = rec.status
        if rec.status != 0:
            c["status_faults"] += 1
            return
        if self.stuck_samples > 0:  # a frozen sensor: its counts repeat
            if rec.counts == self._last_counts:
                self._n_same += 1
                if self._n_same >= self.stuck_samples:
                    c["stuck"] += 1
                    return
            else:
                self._n_same = 0
                self._last_counts = rec.counts
        w = self.calibration.to_si(rec.counts)
        s = self._signs
        w = (w[0] * s[0], w[1] * s[1], w[2] * s[2], w[3] * s[3], w[4] * s[4], w[5] * s[5])
        self._latest = _Sample(t, rec.rdt_sequence, rec.ft_sequence, w)
        i = self._n_hist % HISTORY
        self._h_seq[i] = rec.rdt_sequence
        self._h_t[i] = t
        self._h_w[i] = w
        self._n_hist += 1

    # -- the Driver -------------------------------------------------------------

    def poll(self) -> int:
        """Drain the socket now: counters and the latest sample are brought up to date.

        Returns
        -------
        int
            The number of valid records from the sensor so far (``packets``).
        """
        self._drain()
        return self._c["packets"]

    def fill(self, meas) -> bool:
        """Drain the socket and copy the latest sample into the sensor's part of ``meas``.

        Never blocks.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]``: ``wrench`` [N, N m], ``sensor_age``
            [ticks of ``tick_s`` since the sample arrived] and the
            ``SENSOR_VALID`` bit are written.

        Returns
        -------
        bool
            True if a new valid sample arrived since the last call
            (``SENSOR_VALID`` set); else the wrench keeps its last value.
        """
        self._drain()
        s = self._latest
        now = time.perf_counter()
        status = int(meas["status"]) & ~SENSOR_VALID
        if s is None:
            meas["sensor_age"] = int((now - self._t_open) / self.tick_s)
            meas["status"] = status
            return False
        age_s = max(now - s.t, 0.0)
        meas["sensor_age"] = int(age_s / self.tick_s)
        fresh = s.rdt_sequence != self._filled_seq
        if fresh:
            self._filled_seq = s.rdt_sequence
            w = meas["wrench"]
            for i in range(6):
                w[i] = s.wrench[i]
            status |= SENSOR_VALID
            self._ages[self._n_ages % self._ages.size] = age_s
            self._n_ages += 1
        meas["status"] = status
        return fresh

    @property
    def newest_sequence(self) -> int | None:
        """The ``rdt_sequence`` of the newest valid record kept (None before the first)."""
        if self._n_hist == 0:
            return None
        return int(self._h_seq[(self._n_hist - 1) % HISTORY])

    def _entry_back(self, want: int, start: int = 0) -> int:
        """Entries back from the newest of the newest record ``want`` or more sequence numbers
        older than the newest (searching from ``start`` entries back); -1 if none is kept."""
        n_h = min(self._n_hist, HISTORY)
        newest = int(self._h_seq[(self._n_hist - 1) % HISTORY])
        for j in range(start, n_h):
            i = (self._n_hist - 1 - j) % HISTORY
            if (newest - int(self._h_seq[i])) & 0xFFFFFFFF >= want:
                return j
        return -1

    def fill_back(self, meas, records: int) -> bool:
        """Copy the record ``records`` sequence numbers before the newest into ``meas``.

        Where that one was lost, the newest before it. ``wrench``,
        ``sensor_age`` (from that record's arrival) and ``SENSOR_VALID`` are
        written. Never blocks, does not drain.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]``.
        records : int
            How far back (0: the newest).

        Returns
        -------
        bool
            False when no such record is kept (``meas`` unchanged).
        """
        if self._n_hist == 0:
            return False
        j = self._entry_back(int(records))
        if j < 0:
            return False
        i = (self._n_hist - 1 - j) % HISTORY
        w = meas["wrench"]
        for c in range(6):
            w[c] = self._h_w[i, c]
        meas["sensor_age"] = int(max(time.perf_counter() - self._h_t[i], 0.0) / self.tick_s)
        meas["status"] = int(meas["status"]) | SENSOR_VALID
        return True

    def fill_history(self, wrench, ages, skip: int = 0) -> int:
        """The samples before a reference one, one per tick back: the sensor's own 1 kHz.

        Row ``b`` gets the sample of ``b + 1`` ticks (of ``tick_s``) before
        the reference (the record ``skip`` sequence numbers before the newest
        valid one; 0: the one :meth:`fill` copies): the record
        ``skip + round((b + 1) tick_s rate_hz)`` sequence numbers before the
        newest, or, where that one was lost, the newest record before it. A
        robot-paced runner computes the ticks between two robot packets with
        them. Never blocks, does not drain.

        Parameters
        ----------
        wrench : (n, 6) ndarray
            Written [N, N m].
        ages : (n,) integer ndarray
            Written: each sample's age at its tick [ticks of ``tick_s``]
            (its arrival's age now, less the ticks back; at least 0).
        skip : int
            Records between the newest and the reference.

        Returns
        -------
        int
            Rows filled (from row 0; fewer than ``n`` where the history is shorter).
        """
        if self._n_hist == 0:
            return 0
        per_tick = self.tick_s * self.rate_hz
        now = time.perf_counter()
        j = 0
        filled = 0
        for b in range(wrench.shape[0]):
            j = self._entry_back(int(skip) + round((b + 1) * per_tick), j)
            if j < 0:
                break
            i = (self._n_hist - 1 - j) % HISTORY
            wrench[b] = self._h_w[i]
            age = int(max(now - self._h_t[i], 0.0) / self.tick_s)
            ages[b] = max(age - (b + 1) - int(skip / per_tick), 0)
            filled += 1
        return filled

    def read(self, meas, timeout_s: float = 0.0) -> bool:
        """Fill ``meas`` with the latest sample, waiting up to ``timeout_s`` for a new one.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]`` (see :meth:`fill`).
        timeout_s : float
            Longest wait for a sample newer than the last one filled [s]
            (0: return at once, clock-paced).

        Returns
        -------
        bool
            True if a new valid sample was filled.
        """
        if timeout_s > 0.0 and self._sock is not None:
            deadline = time.perf_counter() + timeout_s
            for _ in range(100_000):
                self._drain()
                s = self._latest
                if s is not None and s.rdt_sequence != self._filled_seq:
                    break
                left = deadline - time.perf_counter()
                if left <= 0.0:
                    break
                select.select([self._sock], [], [], left)
        return self.fill(meas)

    def write(self, cmd) -> None:
        """Do nothing: a sensor takes no command.

        Parameters
        ----------
        cmd : numpy.void
            Ignored.
        """

    def counters(self) -> dict:
        """Counted events of the stream.

        Returns
        -------
        dict
            ``packets`` (records of the right size from the sensor),
            ``short`` (wrong size: dropped), ``strangers``, ``gaps`` and
            ``lost`` (records missing in them), ``out_of_order`` and
            ``duplicates`` (dropped), ``resyncs`` (the sequence taken up anew
            after :data:`SEQUENCE_RESYNC_AFTER` records in a row far behind
            and counting up; the last of them is taken, not counted out of
            order), ``status_faults`` (nonzero status:
            invalid samples), ``stuck`` (repeated counts refused, see
            ``stuck_samples``), ``socket_errors``, ``requests`` sent,
            ``last_status``, ``last_rdt_sequence`` (-1 if none).
        """
        out = dict(self._c)
        out["last_status"] = int(self._last_status)
        out["last_rdt_sequence"] = -1 if self._last_seq is None else int(self._last_seq)
        return out

    def ages_s(self) -> np.ndarray:
        """The age of each fresh sample when it was filled [s] (the last 65536).

        Returns
        -------
        numpy.ndarray
        """
        n = min(self._n_ages, self._ages.size)
        return self._ages[:n].copy()

    def __repr__(self) -> str:
        return f"NetFtDriver({format_address(self._sensor)})"
