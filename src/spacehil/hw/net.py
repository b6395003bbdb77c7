"""Small UDP helpers shared by the drivers and the emulator (not real-time code).

Addresses are ``(host, port)`` tuples of a numeric IPv4 host or a name that
resolves to one; ``"HOST:PORT"`` strings are parsed by :func:`parse_address`.
Everything binds ``127.0.0.1`` unless told otherwise.
"""

from __future__ import annotations

import socket

from .errors import RigError

__all__ = [
    "SequenceResync",
    "LOOPBACK",
    "parse_address",
    "format_address",
    "udp_socket",
    "resolve",
    "local_address_towards",
]

#: The default host every socket binds.
LOOPBACK = "127.0.0.1"


def parse_address(
    text: str | tuple, default_host: str = LOOPBACK, *, bare_port: bool = False
) -> tuple[str, int]:
    """Parse ``"HOST:PORT"`` (or ``":PORT"``, or a ``(host, port)`` tuple) into ``(host, port)``.

    Parameters
    ----------
    text : str or tuple
        The address; a missing host is ``default_host``.
    default_host : str
        Host used when ``text`` gives only a port.
    bare_port : bool
        Also take ``"PORT"`` alone (``spacehil hil``'s options).

    Returns
    -------
    tuple of (str, int)

    Raises
    ------
    ValueError
        If the port is not an integer in 0..65535.
    """
    if isinstance(text, tuple | list):
        host, port = text
    else:
        host, sep, port = str(text).strip().rpartition(":")
        if not sep and not (bare_port and port.isdigit()):
            raise ValueError(f"address {text!r}: expected HOST:PORT")
    host = str(host).strip() or default_host
    try:
        port = int(port)
    except (TypeError, ValueError):
        raise ValueError(
            f"address {text!r}: port {port!r} is not an integer (expected HOST:PORT)"
        ) from None
    if not 0 <= port <= 65535:
        raise ValueError(f"address {text!r}: port {port} is outside 0..65535")
    return host, port


def format_address(addr: tuple) -> str:
    """Format ``(host, port)`` as ``"host:port"``.

    Parameters
    ----------
    addr : tuple
        ``(host, port)``.

    Returns
    -------
    str
    """
    return f"{addr[0]}:{addr[1]}"


def resolve(addr: tuple) -> tuple[str, int]:
    """The numeric ``(ip, port)`` of an address, as ``recvfrom`` reports a sender.

    Parameters
    ----------
    addr : tuple
        ``(host, port)``; a host name is resolved once (IPv4).

    Returns
    -------
    tuple of (str, int)

    Raises
    ------
    RigError
        If the host does not resolve.
    """
    host, port = addr
    try:
        ip = socket.gethostbyname(host)
    except OSError as exc:
        raise RigError(f"cannot resolve host {host!r} of {format_address(addr)}: {exc}") from None
    return ip, int(port)


def local_address_towards(peer: tuple) -> str:
    """The local IPv4 address the routing table sends ``peer``'s packets from.

    A client socket bound to ``127.0.0.1`` cannot reach a host on another
    network (``sendto`` fails), and one bound to ``0.0.0.0`` listens on every
    interface; a client on a rig binds the one interface its peer is on. The
    address is found with a ``connect`` of a scratch UDP socket, which only
    consults the routing table and sends nothing.

    Parameters
    ----------
    peer : tuple
        ``(host, port)`` of the peer.

    Returns
    -------
    str
        ``"127.0.0.1"`` for a peer on loopback.

    Raises
    ------
    RigError
        If the host does not resolve or no route leads to it.
    """
    ip, port = resolve(peer)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect((ip, port or 9))
        except OSError as exc:
            raise RigError(f"no route to {format_address(peer)}: {exc}") from None
        return s.getsockname()[0]


def udp_socket(bind: tuple, what: str, rcvbuf: int | None = None) -> socket.socket:
    """A bound UDP socket (IPv4), with a clear error naming the address if it cannot bind.

    Parameters
    ----------
    bind : tuple
        ``(host, port)`` to bind (port 0: any free port).
    what : str
        What the socket is for, for the error message.
    rcvbuf : int, optional
        Receive buffer size to ask for [bytes].

    Returns
    -------
    socket.socket

    Raises
    ------
    RigError
        If the socket cannot be created or bound.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if rcvbuf:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(rcvbuf))
        sock.bind(resolve(bind))
    except (OSError, RigError) as exc:
        sock.close()
        raise RigError(f"{what}: cannot bind UDP {format_address(bind)}: {exc}") from None
    return sock


class SequenceResync:
    """When a link's sequence numbers jumped back for good: a new sequence to take up.

    Both drivers drop a packet whose sequence number (RSI's IPOC, Net F/T's
    ``rdt_sequence``) is not ahead of the last one taken. A peer that
    restarted, or one bogus packet far ahead, would then have every later
    packet dropped. :meth:`behind` counts the dropped packets in a row that
    are *far* behind (beyond what lateness or reordering explains, the caller
    says) and count up among themselves; at ``after`` of them the caller takes
    the sequence up anew. A repeated number, or an old one out of order, resets
    the count, so a frozen peer never passes for a live one.

    Parameters
    ----------
    after : int
        Far-behind packets in a row, counting up, that make a new sequence.
    """

    def __init__(self, after: int = 3):
        self.after = after
        self._n = 0
        self._last = 0

    def behind(self, seq: int, far: bool, counts_up) -> bool:
        """One packet behind the last one taken: True if it starts the new sequence.

        Parameters
        ----------
        seq : int
            Its sequence number.
        far : bool
            It is further behind than lateness or reordering explains.
        counts_up : callable
            ``counts_up(a, b)``: ``a`` comes after ``b`` in the peer's numbering.
        """
        ahead = self._n == 0 or counts_up(seq, self._last)
        self._n = (self._n + 1 if ahead else 1) if far else 0
        self._last = seq
        return self._n >= self.after

    def reset(self) -> None:
        """A packet ahead of the last one was taken."""
        self._n = 0
