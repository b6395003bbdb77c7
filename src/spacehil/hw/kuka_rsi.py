"""KUKA RSI (Ethernet) driver: the PC side of the robot controller's UDP exchange.

The protocol
------------
RSI over Ethernet is UDP, and the **robot controller is the client**: every
interpolation cycle (4 ms with ``IPO_FAST``, 12 ms with ``IPO``) it sends one
``<Rob Type="KUKA">`` document to the PC and waits for the answer::

    <Rob Type="KUKA">
      <RIst X=".." Y=".." Z=".." A=".." B=".." C=".."/>   Cartesian actual [mm, deg]
      <AIPos A1=".." ... A6=".."/>                      axis actual [deg]
      <EIPos E1=".." .../>                              external axes (E1: the rail) [mm]
      <Delay D=".."/>                                   the robot's count of late answers
      <IPOC>123456</IPOC>                               the cycle's time stamp [ms]
    </Rob>

and the PC (this driver, a UDP *server*) answers within the cycle::

    <Sen Type="ImFree">
      <AK A1=".." ... A6=".."/>    axis correction [deg]
      <EK E1=".."/>                rail correction [mm]
      <Stop>0</Stop>               1: stop the RSI motion
      <IPOC>123456</IPOC>          the Rob packet's IPOC, echoed verbatim
    </Sen>

Every tag and attribute name comes from the controller's RSI Ethernet XML
(``RSI_EthernetConfig.xml``), so they are all configurable
(:class:`RsiTags`); the defaults are the names above.

Conventions
-----------
* **Joint mapping** (:func:`q_from_rsi`, :func:`rsi_from_q`): the
  controller's joint vector ``q`` (:data:`~spacehil.boundary.Measurement`)
  holds DH joint coordinates, not KUKA axis angles. For the default KR
  QUANTEC R2700 DH table (:mod:`spacehil.robot.kinematics`) they differ by a
  sign and an offset per axis, ``q_i = s_i A_i + o_i`` with
  ``s = (-1, 1, 1, -1, 1, -1)`` and ``o = (0, 90, -90, 0, 0, 0)`` deg
  (:data:`~spacehil.robot.kinematics.KUKA_AXIS_SIGN`,
  :data:`~spacehil.robot.kinematics.KUKA_AXIS_OFFSET_RAD`); the rail is
  ``q_7 = rail_sign E1 / 1000 + rail_offset_m``. Both are configurable
  (:class:`RsiConfig`) for another DH table.
* **Correction** (``RsiConfig.correction``):

  - ``"absolute"``: ``AK A_i`` is the target axis angle itself [deg] and
    ``EK E1`` the rail target [mm] (the RSI context feeds AK/EK to an
    absolute axis position);
  - ``"relative"``: ``AK A_i = A_i,target - A_i,0`` and
    ``EK E1 = E1,target - E1,0``, the offsets from the **reference pose**:
    the ``AIPos``/``EIPos`` of the first Rob packet received after
    :meth:`RsiDriver.open` (the robot's pose when RSI started, so the driver
    must be listening before RSI starts; KUKA's axis-correction object in
    its absolute-to-start mode, as the open ROS drivers use it).

* **HOLDON = 1**: a cycle the robot gets no answer for, it repeats the last
  correction it received; the driver's idea of the robot's correction is
  therefore always the last one it *sent* (``last_correction``), and that is
  what a stop reply carries.
* **Missed cycles and the Timeout**: the robot stops with a fault after
  ``timeout_cycles`` consecutive cycles without an on-time answer (RSI's
  ``Timeout``, often 100). The driver counts, per received packet, the cycles
  since the last one that went without an answer: the increase of the
  robot's own ``Delay`` count where the packets carry it (the count the
  Timeout is judged on), else the driver's view: the IPOC gap (Rob packets
  that never reached the driver, or were dropped) plus its own unanswered or
  late answer. When the consecutive count reaches ``timeout_cycles -
  stop_margin_cycles`` it answers **at once** with ``Stop = 1`` (and keeps
  answering every later packet so, holding the last correction): a
  controlled stop before the robot's Timeout would trip.

Never raises on input from the network: a packet too long, not ASCII, not
XML, with DTD/entity declarations (refused outright), a wrong root or
``Type``, a missing or non-numeric field or an IPOC beyond 2^53 is counted
(``malformed``) and dropped; a packet from any host but the peer (the
configured one, or the first sender of a valid ``<Rob>`` if none is
configured) is counted (``strangers``) and dropped. An IPOC that is not
ahead of the last one is dropped (``ipoc_backwards``), and after three in a
row further back than the RSI Timeout reaches, counting up again, the
driver takes up the new sequence (``ipoc_resyncs``), so neither a restarted
controller nor one bogus packet far ahead locks the link; a repeated
(frozen) IPOC never does, and ages into a safe stop. Parsing uses
the standard library's ElementTree on a packet of at most
``max_packet_bytes``.

Real-time notes: :meth:`RsiDriver.read` and :meth:`RsiDriver.write`
allocate small Python objects (the XML tree, the reply's bytes); they do not
block beyond their timeout, take no lock and make one or two system calls.
"""

from __future__ import annotations

import math
import operator
import re
import socket
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Literal
from xml.sax.saxutils import quoteattr

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from ..boundary import RATES_VALID, ROBOT_VALID
from ..robot.kinematics import KUKA_AXIS_OFFSET_RAD, KUKA_AXIS_SIGN
from .base import ROBOT_PACED
from .net import LOOPBACK, SequenceResync, format_address, parse_address, resolve, udp_socket

__all__ = [
    "RSI_DEFAULT_PORT",
    "RsiTags",
    "RsiConfig",
    "RsiFormatError",
    "RobPacket",
    "SenPacket",
    "parse_rob",
    "format_rob",
    "parse_sen",
    "format_sen",
    "q_from_rsi",
    "rsi_from_q",
    "RsiDriver",
]

#: The PC port the controller's RSI Ethernet XML sends to by default here
#: (``<PORT>`` in ``RSI_EthernetConfig.xml``; KUKA's examples use 49152 or
#: 59152; 49152 is the Net F/T's, so not that one).
RSI_DEFAULT_PORT = 59152

_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.-]*$")


def _xml_name(v: str) -> str:
    if not _NAME.match(v):
        raise ValueError(f"{v!r} is not an XML name")
    return v


class RsiTags(BaseModel):
    """Tag and attribute names of the RSI documents (from the controller's RSI Ethernet XML).

    ``rob_root``/``rob_type``: the robot's root element and its ``Type``
    (``rob_type`` None: any type accepted); ``ipoc``: the time-stamp element
    of both documents; ``cart_actual``/``cart_names``: the Cartesian actual
    pose (``RIst`` X Y Z A B C); ``axes_actual``/``axis_names``: the axis
    actual positions (``AIPos`` A1..A6); ``ext_actual``/``ext_names``: the
    external axes (``EIPos`` E1..); ``delay``/``delay_attr``: the late-packet
    count (``Delay`` D); ``sen_root``/``sen_type``: the answer's root and its
    ``Type``; ``axis_corr``: the axis correction (``AK``, attributes
    ``axis_names``); ``ext_corr``: the external-axis correction (``EK``,
    attributes ``ext_names``); ``stop``: the stop flag element (text 0/1).
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    rob_root: str = "Rob"
    rob_type: str | None = "KUKA"
    ipoc: str = "IPOC"
    cart_actual: str = "RIst"
    cart_names: tuple[str, str, str, str, str, str] = ("X", "Y", "Z", "A", "B", "C")
    axes_actual: str = "AIPos"
    axis_names: tuple[str, str, str, str, str, str] = ("A1", "A2", "A3", "A4", "A5", "A6")
    ext_actual: str = "EIPos"
    ext_names: tuple[str, ...] = ("E1",)
    delay: str = "Delay"
    delay_attr: str = "D"
    sen_root: str = "Sen"
    sen_type: str = "ImFree"
    axis_corr: str = "AK"
    ext_corr: str = "EK"
    stop: str = "Stop"

    @field_validator(
        "rob_root", "ipoc", "cart_actual", "axes_actual", "ext_actual", "delay", "delay_attr",
        "sen_root", "axis_corr", "ext_corr", "stop",
    )  # fmt: skip
    @classmethod
    def _names(cls, v):
        return _xml_name(v)

    @field_validator("cart_names", "axis_names", "ext_names")
    @classmethod
    def _name_lists(cls, v):
        for n in v:
            _xml_name(n)
        return v


class RsiConfig(BaseModel):
    """Configuration of the RSI driver (and of the emulator's RSI client).

    ``bind``: the ``HOST:PORT`` the driver listens on (default
    ``127.0.0.1:59152``; on a rig, the PC's address on the RSI network);
    ``peer``: the controller's ``HOST:PORT`` (port 0: any port of that host;
    None: the first sender of a valid ``<Rob>``); ``cycle_s``: the interpolation cycle (0.004
    ``IPO_FAST``, 0.012 ``IPO``); ``ipoc_step``: IPOC increase per cycle
    (default the cycle in ms); ``correction``: ``"absolute"`` or
    ``"relative"`` (module docstring); ``timeout_cycles``: the controller's
    RSI ``Timeout``; ``stop_margin_cycles``: stop this many cycles before it;
    ``late_reply_s``: an answer written later than this after its packet
    arrived is counted late (default 0.75 of the cycle); ``tick_s``: the
    controller's sample time, the unit of ``robot_age``; ``axis_sign``,
    ``axis_offset_deg``: ``q_i = sign_i A_i + offset_i``; ``rail_axis``: the
    external axis that is the rail (None: no rail, ``q_7 = rail_offset_m``);
    ``rail_sign``, ``rail_offset_m``: ``q_7 = rail_sign E / 1000 +
    rail_offset_m``; ``decimals``: digits after the point in the documents;
    ``max_packet_bytes``: longer packets are malformed; ``close_timeout_s``:
    how long :meth:`RsiDriver.close` waits for a packet to answer with a stop.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    tags: RsiTags = RsiTags()
    bind: str = f"{LOOPBACK}:{RSI_DEFAULT_PORT}"
    peer: str | None = None
    cycle_s: float = Field(0.004, gt=0.0, le=1.0)
    ipoc_step: int | None = Field(None, gt=0)
    correction: Literal["absolute", "relative"] = "absolute"
    timeout_cycles: int = Field(100, ge=1)
    stop_margin_cycles: int = Field(10, ge=0)
    late_reply_s: float | None = Field(None, gt=0.0)
    tick_s: float = Field(0.001, gt=0.0)
    axis_sign: tuple[float, float, float, float, float, float] = tuple(
        float(s) for s in KUKA_AXIS_SIGN
    )
    axis_offset_deg: tuple[float, float, float, float, float, float] = tuple(
        float(math.degrees(o)) for o in KUKA_AXIS_OFFSET_RAD
    )
    rail_axis: str | None = "E1"
    rail_sign: float = 1.0
    rail_offset_m: float = 0.0
    decimals: int = Field(6, ge=0, le=12)
    max_packet_bytes: int = Field(4096, ge=256, le=65507)
    close_timeout_s: float = Field(0.05, ge=0.0, le=5.0)

    @field_validator("bind", "peer")
    @classmethod
    def _address(cls, v):
        if v is not None:
            parse_address(v)
        return v

    @model_validator(mode="after")
    def _rail_known(self):
        if self.rail_axis is not None and self.rail_axis not in self.tags.ext_names:
            raise ValueError(
                f"rail_axis {self.rail_axis!r} is not one of tags.ext_names {self.tags.ext_names}"
            )
        if self.stop_margin_cycles >= self.timeout_cycles:
            raise ValueError(
                f"stop_margin_cycles ({self.stop_margin_cycles}) must be below timeout_cycles "
                f"({self.timeout_cycles})"
            )
        return self

    @property
    def ipoc_per_cycle(self) -> int:
        """IPOC increase per cycle (``ipoc_step``, or the cycle in ms)."""
        return self.ipoc_step or max(1, round(self.cycle_s * 1000.0))

    @property
    def stop_after_cycles(self) -> int:
        """Consecutive missed cycles after which the driver answers with Stop = 1."""
        return self.timeout_cycles - self.stop_margin_cycles

    @property
    def late_after_s(self) -> float:
        """An answer written later than this after its packet arrived is late [s]."""
        return self.late_reply_s if self.late_reply_s is not None else 0.75 * self.cycle_s


class RsiFormatError(ValueError):
    """An RSI document that cannot be used: the message says why."""


@dataclass(frozen=True, slots=True)
class RobPacket:
    """One parsed ``<Rob>`` document.

    Attributes
    ----------
    ipoc : int
        The cycle's time stamp (echoed in the answer).
    axes_deg : tuple of 6 float
        ``AIPos`` A1..A6 [deg].
    ext_mm : tuple of float
        ``EIPos`` in the order of ``RsiTags.ext_names`` [mm] (NaN where an
        attribute is absent); empty if the element is absent.
    cart : tuple of 6 float or None
        ``RIst`` X, Y, Z [mm], A, B, C [deg]; None if absent.
    delay : int or None
        ``Delay`` D: the robot's count of late answers; None if absent.
    """

    ipoc: int
    axes_deg: tuple
    ext_mm: tuple
    cart: tuple | None
    delay: int | None


@dataclass(frozen=True, slots=True)
class SenPacket:
    """One parsed ``<Sen>`` document (what the emulated controller reads).

    Attributes
    ----------
    ipoc : int
        The echoed time stamp.
    ak_deg : tuple of 6 float
        ``AK`` A1..A6 [deg].
    ek_mm : tuple of float
        ``EK`` in the order of ``RsiTags.ext_names`` [mm] (NaN where absent);
        empty if the element is absent.
    stop : bool
        The ``Stop`` flag.
    """

    ipoc: int
    ak_deg: tuple
    ek_mm: tuple
    stop: bool


#: The largest IPOC taken (2^53: exact as a float, and far beyond any controller's
#: millisecond count); a larger one is malformed, not a time stamp.
MAX_IPOC = 2**53

#: Packets of the peer in a row whose IPOC is behind the last one accepted by more
#: than the RSI Timeout's cycles, each ahead of the one before it (a new sequence),
#: after which the driver takes it up (``ipoc_resyncs``): a controller restarted, or
#: one bogus packet far ahead, must not lock the link. A repeated IPOC (a frozen
#: controller) or a late, reordered or replayed packet never counts; the first ages
#: into a safe stop.
IPOC_RESYNC_AFTER = 3


def _root(data: bytes, name: str, type_: str | None, max_bytes: int) -> ET.Element:
    if len(data) > max_bytes:
        raise RsiFormatError(f"{len(data)} bytes, more than the {max_bytes} allowed")
    try:  # the controller's XML is ASCII; UTF-16 would hide a "<!" from the check below
        text = data.decode("ascii")
    except UnicodeDecodeError as exc:
        raise RsiFormatError(f"not ASCII text (byte {exc.start})") from None
    if "<!" in text:
        raise RsiFormatError("DTD, entity or comment declarations are refused")
    try:
        root = ET.fromstring(text)
    except (ET.ParseError, ValueError, LookupError) as exc:  # LookupError: unknown encoding
        raise RsiFormatError(f"not XML: {exc}") from None
    if root.tag != name:
        raise RsiFormatError(f"root <{root.tag}>, expected <{name}>")
    if type_ is not None and root.get("Type") != type_:
        raise RsiFormatError(f"<{name} Type={root.get('Type')!r}>, expected {type_!r}")
    return root


def _number(text, what: str) -> float:
    if isinstance(text, str) and "_" in text:  # float("1_0") is 10: not the controller's
        raise RsiFormatError(f"{what} = {text!r} is not a number")
    try:
        x = float(text)
    except (TypeError, ValueError):
        raise RsiFormatError(f"{what} = {text!r} is not a number") from None
    if not math.isfinite(x):
        raise RsiFormatError(f"{what} = {text!r} is not finite")
    return x


def _ipoc(root: ET.Element, tag: str) -> int:
    el = root.find(tag)
    if el is None or el.text is None:
        raise RsiFormatError(f"no <{tag}>")
    try:
        if "_" in el.text:  # int("1_000") is 1000: not the controller's
            raise ValueError
        v = int(el.text.strip())
    except ValueError:
        raise RsiFormatError(f"<{tag}>{el.text!r}</{tag}> is not an integer") from None
    if v < 0:
        raise RsiFormatError(f"<{tag}> {v} is negative")
    if v > MAX_IPOC:
        raise RsiFormatError(f"<{tag}> {v} is beyond {MAX_IPOC} (2^53)")
    return v


def _attrs(root: ET.Element, tag: str, names, required: bool, partial: bool) -> tuple | None:
    el = root.find(tag)
    if el is None:
        if required:
            raise RsiFormatError(f"no <{tag}>")
        return None
    out = []
    for n in names:
        raw = el.get(n)
        if raw is None:
            if not partial:
                raise RsiFormatError(f"<{tag}> has no {n}")
            out.append(math.nan)
        else:
            out.append(_number(raw, f"{tag} {n}"))
    return tuple(out)


def parse_rob(data: bytes, tags: RsiTags | None = None, max_bytes: int = 4096) -> RobPacket:
    """Parse one ``<Rob>`` document.

    Parameters
    ----------
    data : bytes
        The UDP payload.
    tags : RsiTags, optional
        Tag names (default :class:`RsiTags`).
    max_bytes : int
        Longest packet accepted.

    Returns
    -------
    RobPacket

    Raises
    ------
    RsiFormatError
        If the packet is too long, not XML, declares a DTD or entities, has
        the wrong root or ``Type``, lacks ``IPOC`` or ``AIPos`` (or one of its
        axes), or holds a non-numeric or non-finite value.
    """
    tags = tags or _DEFAULT_TAGS
    root = _root(data, tags.rob_root, tags.rob_type, max_bytes)
    ipoc = _ipoc(root, tags.ipoc)
    axes = _attrs(root, tags.axes_actual, tags.axis_names, required=True, partial=False)
    ext = _attrs(root, tags.ext_actual, tags.ext_names, required=False, partial=True) or ()
    cart = _attrs(root, tags.cart_actual, tags.cart_names, required=False, partial=False)
    delay = None
    el = root.find(tags.delay)
    if el is not None:
        d = _number(el.get(tags.delay_attr), f"{tags.delay} {tags.delay_attr}")
        if d < 0 or d != int(d) or d > MAX_IPOC:
            raise RsiFormatError(
                f"{tags.delay} {tags.delay_attr} = {d:g} is not a count of late packets"
            )
        delay = int(d)
    return RobPacket(ipoc, axes, ext, cart, delay)


def _fmt_attrs(tag: str, names, values, decimals: int) -> str:
    body = " ".join(f'{n}="{v:.{decimals}f}"' for n, v in zip(names, values, strict=True))
    return f"<{tag} {body}/>"


def format_rob(
    ipoc: int,
    axes_deg,
    ext_mm=(),
    cart=None,
    delay: int | None = 0,
    tags: RsiTags | None = None,
    decimals: int = 6,
) -> bytes:
    """Format one ``<Rob>`` document (what the emulated controller sends).

    Parameters
    ----------
    ipoc : int
        The cycle's time stamp.
    axes_deg : sequence of 6 float
        ``AIPos`` A1..A6 [deg].
    ext_mm : sequence of float
        ``EIPos`` in the order of ``tags.ext_names`` [mm] (empty: no element).
    cart : sequence of 6 float, optional
        ``RIst`` X, Y, Z [mm], A, B, C [deg] (None: no element).
    delay : int or None
        ``Delay`` D (None: no element).
    tags : RsiTags, optional
        Tag names (default :class:`RsiTags`).
    decimals : int
        Digits after the decimal point.

    Returns
    -------
    bytes
    """
    tags = tags or _DEFAULT_TAGS
    type_attr = f" Type={quoteattr(tags.rob_type)}" if tags.rob_type is not None else ""
    parts = [f"<{tags.rob_root}{type_attr}>"]
    if cart is not None:
        parts.append(_fmt_attrs(tags.cart_actual, tags.cart_names, cart, decimals))
    parts.append(_fmt_attrs(tags.axes_actual, tags.axis_names, axes_deg, decimals))
    if len(ext_mm):
        parts.append(_fmt_attrs(tags.ext_actual, tags.ext_names, ext_mm, decimals))
    if delay is not None:
        parts.append(f'<{tags.delay} {tags.delay_attr}="{int(delay)}"/>')
    parts.append(f"<{tags.ipoc}>{int(ipoc)}</{tags.ipoc}></{tags.rob_root}>")
    return "".join(parts).encode("ascii")


def parse_sen(data: bytes, tags: RsiTags | None = None, max_bytes: int = 4096) -> SenPacket:
    """Parse one ``<Sen>`` document (the emulated controller's side).

    Parameters
    ----------
    data : bytes
        The UDP payload.
    tags : RsiTags, optional
        Tag names (default :class:`RsiTags`).
    max_bytes : int
        Longest packet accepted.

    Returns
    -------
    SenPacket

    Raises
    ------
    RsiFormatError
        As :func:`parse_rob`; ``AK`` with all six axes and ``IPOC`` are required,
        ``EK`` and ``Stop`` optional (0).
    """
    tags = tags or _DEFAULT_TAGS
    root = _root(data, tags.sen_root, tags.sen_type, max_bytes)
    ipoc = _ipoc(root, tags.ipoc)
    ak = _attrs(root, tags.axis_corr, tags.axis_names, required=True, partial=False)
    ek = _attrs(root, tags.ext_corr, tags.ext_names, required=False, partial=True) or ()
    stop = False
    el = root.find(tags.stop)
    if el is not None:
        s = (el.text or "").strip()
        if s not in ("0", "1", "true", "false", "TRUE", "FALSE"):
            raise RsiFormatError(f"<{tags.stop}>{s!r}</{tags.stop}> is not 0 or 1")
        stop = s in ("1", "true", "TRUE")
    return SenPacket(ipoc, ak, ek, stop)


def format_sen(
    ipoc: int,
    ak_deg,
    ek_mm=(),
    stop: bool = False,
    tags: RsiTags | None = None,
    decimals: int = 6,
) -> bytes:
    """Format one ``<Sen>`` answer.

    Parameters
    ----------
    ipoc : int
        The IPOC of the packet answered (echoed verbatim).
    ak_deg : sequence of 6 float
        ``AK`` A1..A6 [deg].
    ek_mm : sequence of float
        ``EK`` in the order of ``tags.ext_names`` [mm] (empty: no element).
    stop : bool
        The ``Stop`` flag.
    tags : RsiTags, optional
        Tag names (default :class:`RsiTags`).
    decimals : int
        Digits after the decimal point.

    Returns
    -------
    bytes
    """
    tags = tags or _DEFAULT_TAGS
    parts = [f"<{tags.sen_root} Type={quoteattr(tags.sen_type)}>"]
    parts.append(_fmt_attrs(tags.axis_corr, tags.axis_names, ak_deg, decimals))
    if len(ek_mm):
        parts.append(_fmt_attrs(tags.ext_corr, tags.ext_names, ek_mm, decimals))
    parts.append(f"<{tags.stop}>{1 if stop else 0}</{tags.stop}>")
    parts.append(f"<{tags.ipoc}>{int(ipoc)}</{tags.ipoc}></{tags.sen_root}>")
    return "".join(parts).encode("ascii")


_DEFAULT_TAGS = RsiTags()
_DEG = math.pi / 180.0


def q_from_rsi(axes_deg, ext_mm, config: RsiConfig | None = None) -> np.ndarray:
    """The controller's joint vector of KUKA axis angles and the rail (the one mapping).

    ``q_i = axis_sign_i A_i + axis_offset_i`` [rad] for the six arm axes
    (default: :data:`~spacehil.robot.kinematics.KUKA_AXIS_SIGN` and
    :data:`~spacehil.robot.kinematics.KUKA_AXIS_OFFSET_RAD`, the KR QUANTEC
    R2700 DH table's), and ``q_7 = rail_sign E / 1000 + rail_offset_m`` [m]
    with ``E`` the rail axis of ``ext_mm`` [mm].

    Parameters
    ----------
    axes_deg : sequence of 6 float
        KUKA axis angles A1..A6 [deg].
    ext_mm : sequence of float
        External axes in the order of ``config.tags.ext_names`` [mm].
    config : RsiConfig, optional
        The mapping (default :class:`RsiConfig`).

    Returns
    -------
    numpy.ndarray
        ``(7,)``: DH joint coordinates [rad], rail [m].
    """
    cfg = config or _DEFAULT_CONFIG
    q = np.empty(7)
    for i in range(6):
        q[i] = cfg.axis_sign[i] * axes_deg[i] * _DEG + cfg.axis_offset_deg[i] * _DEG
    q[6] = cfg.rail_offset_m
    if cfg.rail_axis is not None:
        k = cfg.tags.ext_names.index(cfg.rail_axis)
        e = ext_mm[k] if k < len(ext_mm) else math.nan
        q[6] += cfg.rail_sign * e * 1e-3
    return q


def rsi_from_q(q, config: RsiConfig | None = None) -> tuple[tuple, tuple]:
    """KUKA axis angles and external axes of a joint vector (:func:`q_from_rsi` inverted).

    Parameters
    ----------
    q : sequence of 7 float
        DH joint coordinates [rad] and the rail [m].
    config : RsiConfig, optional
        The mapping (default :class:`RsiConfig`).

    Returns
    -------
    axes_deg : tuple of 6 float
        A1..A6 [deg].
    ext_mm : tuple of float
        External axes in the order of ``config.tags.ext_names`` [mm]: the rail
        axis set, the others 0.
    """
    cfg = config or _DEFAULT_CONFIG
    axes = tuple(
        (float(q[i]) - cfg.axis_offset_deg[i] * _DEG) / (cfg.axis_sign[i] * _DEG) for i in range(6)
    )
    ext = [0.0] * len(cfg.tags.ext_names)
    if cfg.rail_axis is not None:
        k = cfg.tags.ext_names.index(cfg.rail_axis)
        ext[k] = (float(q[6]) - cfg.rail_offset_m) * 1e3 / cfg.rail_sign
    return axes, tuple(ext)


_DEFAULT_CONFIG = RsiConfig()

_COUNTERS = (
    "packets", "replies", "malformed", "strangers", "ipoc_gaps", "ipoc_missing",
    "ipoc_backwards", "stale", "unanswered", "late_replies", "stop_replies",
    "nonfinite_commands", "writes_without_packet", "socket_errors", "ipoc_resyncs",
)  # fmt: skip

#: Most packets :meth:`RsiDriver.read` looks at in one call (strangers and
#: malformed ones included), whatever the timeout.
MAX_PACKETS_PER_READ = 1000


class RsiDriver:
    """The KUKA RSI driver: a robot-paced :class:`~spacehil.hw.base.Driver` (a UDP server).

    :meth:`read` blocks until the next ``<Rob>`` packet of the peer (or the
    timeout) and fills the measurement's joints (``q``, DH convention, rail
    in m: :func:`q_from_rsi`), ``robot_age`` and ``ROBOT_VALID`` (RSI reports
    no rates: ``RATES_VALID`` is cleared, ``qd`` untouched); :meth:`write`
    answers that packet with the command as a correction. Conventions,
    counting and the stop before the Timeout: module docstring.

    Parameters
    ----------
    config : RsiConfig, optional
        Default :class:`RsiConfig` (binds ``127.0.0.1:59152``).
    **overrides
        Fields of :class:`RsiConfig` to override (``peer="10.0.0.2:0"``).

    Attributes
    ----------
    pacing : str
        ``"robot"``.
    cycle_s : float
        The interpolation cycle [s].
    config : RsiConfig
    """

    pacing = ROBOT_PACED

    def __init__(self, config: RsiConfig | None = None, **overrides):
        cfg = config or RsiConfig()
        if overrides:
            cfg = RsiConfig(**{**cfg.model_dump(), **overrides})
        self.config = cfg
        self.cycle_s = cfg.cycle_s
        self._bind = parse_address(cfg.bind)
        self._peer_cfg = parse_address(cfg.peer) if cfg.peer is not None else None
        self._sock: socket.socket | None = None
        self._peer: tuple | None = None
        self._buf = bytearray(cfg.max_packet_bytes + 1)
        self._c = dict.fromkeys(_COUNTERS, 0)
        self._turnaround = np.zeros(1 << 16)
        self._n_turnaround = 0
        self._reset_link()

    def _reset_link(self) -> None:
        self._pending: RobPacket | None = None  # the packet read() returned, not yet answered
        self._pending_addr = None
        self._pending_t = 0.0
        self._last: RobPacket | None = None
        self._last_t: float | None = None
        self._last_ipoc: int | None = None
        self._resync = SequenceResync(IPOC_RESYNC_AFTER)
        self._last_delay: int | None = None
        self._late_prev = 0
        self._unanswered_prev = 0
        self._consecutive = 0
        self._max_consecutive = 0
        self._ref_axes: tuple | None = None
        self._ref_ext: tuple | None = None
        self._ipoc0 = 0
        self._ak: tuple | None = None
        self._ek: tuple = ()
        self.stop_reason: str | None = None

    # -- life cycle -------------------------------------------------------------

    def open(self) -> None:
        """Bind the UDP socket (a :class:`~spacehil.hw.errors.RigError` naming it if it cannot)."""
        if self._sock is not None:
            return
        self._reset_link()
        self._peer = None
        if self._peer_cfg is not None:
            self._peer = resolve(self._peer_cfg)
        # room for a burst of strangers beside the robot's packets (each read drains up to
        # MAX_PACKETS_PER_READ of them, counted): 256 KiB, as the Net F/T driver asks
        self._sock = udp_socket(self._bind, "KUKA RSI driver", rcvbuf=1 << 18)

    @property
    def address(self) -> tuple | None:
        """The ``(host, port)`` the driver listens on (None while closed)."""
        return self._sock.getsockname() if self._sock is not None else None

    @property
    def peer(self) -> tuple | None:
        """The controller's ``(ip, port)`` packets are accepted from (None: not yet known)."""
        return self._peer

    @property
    def last_packet(self) -> RobPacket | None:
        """The last ``<Rob>`` packet accepted."""
        return self._last

    @property
    def last_correction(self) -> tuple | None:
        """The last correction sent ``(AK [deg], EK [mm])``: what the robot repeats (HOLDON)."""
        return None if self._ak is None else (self._ak, self._ek)

    @property
    def reference(self) -> tuple | None:
        """The reference of relative corrections ``(AIPos [deg], EIPos [mm])``: the first packet."""
        return None if self._ref_axes is None else (self._ref_axes, self._ref_ext)

    def close(self) -> None:
        """Answer with Stop = 1 if the robot is still sending, then close the socket."""
        sock = self._sock
        if sock is None:
            return
        try:
            if self._pending is not None:
                self._reply_stop("driver closed")
            elif self._last_t is not None and (
                time.perf_counter() - self._last_t < 10.0 * self.cycle_s
            ):
                pkt = self._receive(self.config.close_timeout_s)
                if pkt is not None:
                    self._reply_stop("driver closed")
        finally:
            sock.close()
            self._sock = None

    # -- the cycle --------------------------------------------------------------

    def _accept(self, data: bytes, addr) -> RobPacket | None:
        """Check the sender and parse; count and drop what is not a usable packet."""
        if self._peer is not None and (
            addr[0] != self._peer[0] or (self._peer[1] != 0 and addr[1] != self._peer[1])
        ):
            self._c["strangers"] += 1
            return None
        cfg = self.config
        try:
            pkt = parse_rob(data, cfg.tags, cfg.max_packet_bytes)
        except RsiFormatError:
            self._c["malformed"] += 1
            return None
        if self._peer is None:  # the first sender of a valid <Rob>, not of any datagram
            self._peer = addr
        if cfg.rail_axis is not None:  # the rail is part of q: a packet without it is unusable
            k = cfg.tags.ext_names.index(cfg.rail_axis)
            if k >= len(pkt.ext_mm) or math.isnan(pkt.ext_mm[k]):
                self._c["malformed"] += 1
                return None
        if self._ref_axes is None:  # the first packet received: the reference pose
            self._ipoc0 = pkt.ipoc
            self._ref_axes = pkt.axes_deg
            self._ref_ext = pkt.ext_mm
            if cfg.correction == "absolute":
                self._ak = pkt.axes_deg  # before any command: hold the pose
                self._ek = tuple(0.0 if math.isnan(e) else e for e in pkt.ext_mm)
            else:
                self._ak = (0.0,) * 6
                self._ek = (0.0,) * len(pkt.ext_mm)
        return pkt

    def _receive(self, timeout_s: float) -> RobPacket | None:
        """The newest acceptable packet within the timeout (older queued ones: ``stale``).

        Newest by IPOC: a queued packet with an IPOC not ahead of one read
        before it (out of order, or repeated) is dropped (``ipoc_backwards``).
        """
        sock = self._sock
        if sock is None:
            return None
        deadline = time.perf_counter() + max(timeout_s, 0.0)
        got = None
        got_addr = None
        got_t = 0.0
        for _ in range(MAX_PACKETS_PER_READ):
            wait = 0.0 if got is not None else deadline - time.perf_counter()
            try:
                if wait <= 0.0:
                    sock.setblocking(False)
                else:
                    sock.settimeout(wait)
                n, addr = sock.recvfrom_into(self._buf)
            except (BlockingIOError, TimeoutError):
                if got is None:
                    return None  # nothing within the timeout
                pkt = self._process(got, got_addr, got_t)
                if pkt is not None:
                    return pkt
                got = None  # an old IPOC: wait on for the next one
                if time.perf_counter() >= deadline:
                    return None
                continue
            except OSError:
                self._c["socket_errors"] += 1
                continue
            t = time.perf_counter()
            pkt = self._accept(bytes(self._buf[:n]), addr)
            if pkt is None:
                continue
            if got is not None:
                if pkt.ipoc <= got.ipoc:  # out of order or repeated: the newer one is kept
                    self._c["ipoc_backwards"] += 1
                    continue
                self._c["stale"] += 1
            got, got_addr, got_t = pkt, addr, t
        if got is not None:
            return self._process(got, got_addr, got_t)
        return None

    def _process(self, pkt: RobPacket, addr, t: float) -> RobPacket | None:
        """Sequence, miss and stop bookkeeping of an accepted packet."""
        cfg = self.config
        c = self._c
        missing = 0
        if self._last_ipoc is not None:
            d = pkt.ipoc - self._last_ipoc
            if d <= 0:
                # a new sequence: packets further behind the last one taken than RSI's own
                # Timeout reaches, each ahead of the one before it. A frozen IPOC (d == 0,
                # a stalled controller), a late, reordered or replayed packet never is one
                far = -d > cfg.timeout_cycles * cfg.ipoc_per_cycle
                if not self._resync.behind(pkt.ipoc, far, operator.gt):
                    c["ipoc_backwards"] += 1
                    return None
                c["ipoc_resyncs"] += 1  # the peer's sequence restarted: follow it
                # the ticks go on from the last packet's (tick_of)
                self._ipoc0 += pkt.ipoc - self._last_ipoc - cfg.ipoc_per_cycle
                d = cfg.ipoc_per_cycle
            self._resync.reset()
            step = cfg.ipoc_per_cycle
            if d > step:
                missing = max(1, round(d / step) - 1)
                c["ipoc_gaps"] += 1
                c["ipoc_missing"] += missing
        c["packets"] += 1
        if self._pending is not None:  # the runner never answered the previous packet
            c["unanswered"] += 1
            self._unanswered_prev = 1
        if pkt.delay is not None and self._last_delay is not None:
            miss = max(0, pkt.delay - self._last_delay)  # the robot's own count decides
        elif self._last_ipoc is not None:
            miss = missing + self._unanswered_prev + self._late_prev
        else:
            miss = 0
        self._consecutive = self._consecutive + miss if miss > 0 else 0
        self._max_consecutive = max(self._max_consecutive, self._consecutive)
        self._late_prev = 0
        self._unanswered_prev = 0
        self._last_ipoc = pkt.ipoc
        if pkt.delay is not None:
            self._last_delay = pkt.delay
        self._last = pkt
        self._last_t = t
        self._pending, self._pending_addr, self._pending_t = pkt, addr, t
        if self.stop_reason is None and self._consecutive >= cfg.stop_after_cycles:
            self.stop_reason = (
                f"{self._consecutive} consecutive cycles without an on-time answer "
                f"(stop at {cfg.stop_after_cycles}, RSI Timeout {cfg.timeout_cycles})"
            )
        if self.stop_reason is not None:  # answer at once: never let the Timeout trip
            self._reply_stop(self.stop_reason)
        return pkt

    def _send(self, ak, ek, stop: bool) -> None:
        cfg = self.config
        data = format_sen(self._pending.ipoc, ak, ek, stop, cfg.tags, cfg.decimals)
        try:
            self._sock.sendto(data, self._pending_addr)
            self._c["replies"] += 1
            if stop:
                self._c["stop_replies"] += 1
        except OSError:
            self._c["socket_errors"] += 1
        dt = time.perf_counter() - self._pending_t
        self._turnaround[self._n_turnaround % self._turnaround.size] = dt
        self._n_turnaround += 1
        if dt > cfg.late_after_s:
            self._c["late_replies"] += 1
            self._late_prev = 1
        self._pending = None

    def _reply_stop(self, reason: str) -> None:
        if self.stop_reason is None:
            self.stop_reason = reason
        if self._pending is not None and self._ak is not None:
            self._send(self._ak, self._ek, True)

    def read(self, meas, timeout_s: float) -> bool:
        """Wait for the next ``<Rob>`` packet and fill the robot's part of ``meas``.

        Parameters
        ----------
        meas : numpy.void
            ``Measurement().arr[0]``: ``q`` (DH joints [rad], rail [m]),
            ``tick`` (the packet's time stamp as a controller tick:
            :meth:`tick_of`), ``robot_age`` [ticks of ``tick_s``] and the
            status bits ``ROBOT_VALID``/``RATES_VALID`` are written, nothing
            else.
        timeout_s : float
            Longest wait [s].

        Returns
        -------
        bool
            True if a fresh packet was read; else ``meas`` keeps its joints,
            ``robot_age`` grows and ``ROBOT_VALID`` is cleared.
        """
        pkt = self._receive(timeout_s)
        status = int(meas["status"]) & ~(ROBOT_VALID | RATES_VALID)
        if pkt is None:
            if self._last_t is None:
                meas["robot_age"] = int(meas["robot_age"]) + max(
                    1, int(timeout_s / self.config.tick_s)
                )
            else:
                age = (time.perf_counter() - self._last_t) / self.config.tick_s
                meas["robot_age"] = int(age)
            meas["status"] = status
            return False
        meas["q"][:] = q_from_rsi(pkt.axes_deg, pkt.ext_mm, self.config)
        meas["tick"] = self.tick_of(pkt.ipoc)
        meas["robot_age"] = 0
        meas["status"] = status | ROBOT_VALID
        return True

    def tick_of(self, ipoc: int) -> int:
        """The controller tick of a packet: its IPOC since the first packet's, in ``tick_s``.

        Parameters
        ----------
        ipoc : int
            A packet's IPOC.

        Returns
        -------
        int
            ``round((ipoc - ipoc_first) / ipoc_per_cycle * cycle_s / tick_s)``:
            the robot's own clock, not the arrival time.
        """
        cfg = self.config
        return round((ipoc - self._ipoc0) / cfg.ipoc_per_cycle * cfg.cycle_s / cfg.tick_s)

    def correction_of(self, q) -> tuple[tuple, tuple]:
        """The ``(AK [deg], EK [mm])`` correction that commands joint vector ``q``.

        Parameters
        ----------
        q : sequence of 7 float
            DH joint targets [rad] and the rail target [m].

        Returns
        -------
        tuple
            ``(ak, ek)`` as sent (absolute or relative to the reference pose).
        """
        axes, ext = rsi_from_q(q, self.config)
        n_ext = len(self._ref_ext) if self._ref_ext is not None else len(ext)
        ext = ext[:n_ext] if n_ext else ()
        if self.config.correction == "relative":
            ra, re_ = self._ref_axes, self._ref_ext
            axes = tuple(a - r for a, r in zip(axes, ra, strict=True))
            ext = tuple(e - (0.0 if math.isnan(r) else r) for e, r in zip(ext, re_, strict=False))
        return axes, ext

    def write(self, cmd) -> None:
        """Answer the packet :meth:`read` returned with a Command record element.

        Parameters
        ----------
        cmd : numpy.void
            ``Command().arr[0]``: ``q`` (targets) and ``stop``. A stop (or
            the driver's own stop before the Timeout) answers ``Stop = 1``
            with the last correction (the robot holds); a non-finite target
            is counted and answered with the last correction. A write with
            no packet to answer is counted and sends nothing.
        """
        if self._pending is None or self._sock is None:
            self._c["writes_without_packet"] += 1
            return
        if int(cmd["stop"]) != 0:
            self._reply_stop(f"commanded stop (reason {int(cmd['reason'])})")
            return
        if self.stop_reason is not None:
            self._reply_stop(self.stop_reason)
            return
        q = cmd["q"]
        if not np.all(np.isfinite(q)):
            self._c["nonfinite_commands"] += 1
            self._send(self._ak, self._ek, False)
            return
        ak, ek = self.correction_of(q)
        self._ak, self._ek = ak, ek
        self._send(ak, ek, False)

    def counters(self) -> dict:
        """Counted events of the link.

        Returns
        -------
        dict
            ``packets`` accepted, ``replies`` sent, ``malformed``, ``strangers``,
            ``ipoc_gaps`` (gap events) and ``ipoc_missing`` (cycles missing in them),
            ``ipoc_backwards`` (old or repeated IPOC, dropped), ``ipoc_resyncs`` (the
            sequence taken up anew after :data:`IPOC_RESYNC_AFTER` such packets in a
            row), ``stale`` (queued packets skipped for a newer one), ``unanswered``
            (packets the runner never answered), ``late_replies``, ``stop_replies``,
            ``nonfinite_commands``, ``writes_without_packet``, ``socket_errors``,
            ``robot_delay`` (the last ``Delay`` D, -1 if none), ``consecutive_missed``
            and ``max_consecutive_missed``, ``stopped`` (1 once a stop was sent or
            latched).
        """
        out = dict(self._c)
        out["robot_delay"] = -1 if self._last_delay is None else int(self._last_delay)
        out["consecutive_missed"] = self._consecutive
        out["max_consecutive_missed"] = self._max_consecutive
        out["stopped"] = int(self.stop_reason is not None)
        return out

    def turnaround_s(self) -> np.ndarray:
        """Times from a packet's arrival to its answer [s] (the last 65536).

        Returns
        -------
        numpy.ndarray
        """
        n = min(self._n_turnaround, self._turnaround.size)
        return self._turnaround[:n].copy()

    def __repr__(self) -> str:
        where = format_address(self.address) if self.address else "closed"
        return f"RsiDriver({where}, cycle {self.cycle_s * 1e3:g} ms, {self.config.correction})"
