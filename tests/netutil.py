"""Ports for the socket tests: on 127.0.0.1 only.

In-process tests bind port 0 and pass the bound address on
(:func:`spacehil.hw.emulator.emulated_rig`); only a runner started as another
process needs a port number before it binds, from :func:`free_udp_port`.
"""

from __future__ import annotations

import socket

_BUSY = (59799, 59800, 59801)  # a long soak's ports, elsewhere on this machine


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 the OS has just assigned (free when this returns).

    Another process may take it before the caller's process binds it: use it
    only where the port must be known before the socket exists.
    """
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a:
            a.bind(("127.0.0.1", 0))
            p = a.getsockname()[1]
        if p not in _BUSY:
            return p
    raise RuntimeError("no free UDP port on 127.0.0.1")
