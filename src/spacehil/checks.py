"""Argument checks shared by the command line and the Python functions (no heavy imports).

Each returns the reason a value is refused, or raises
:class:`~spacehil.errors.ConfigError` naming the argument, so that a bad
value is refused the same way wherever it enters.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path

from .errors import ConfigError

__all__ = [
    "file_in_the_way",
    "what_is_in_the_way",
    "cannot_write",
    "is_loopback",
    "require_positive",
    "require_whole",
]


def file_in_the_way(path: str | Path) -> Path | None:
    """The file that stops ``path`` from being (or lying in) a folder, or None.

    ``path`` itself when it is a file, else the nearest of its parents that
    exists when that one is a file (or a symbolic link to nothing); None when
    the folder can be there.
    """
    p = _nearest_there(path)
    if _dangling(p):  # a link to nothing (or a loop): no folder there
        return p
    return p if os.path.lexists(p) and not p.is_dir() else None


def _nearest_there(path: str | Path) -> Path:
    """``path``, or the nearest of its parents that exists (a link counts, even to nothing)."""
    p = Path(path)
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    return p


def _dangling(p: Path) -> bool:
    return p.is_symlink() and not p.exists()


def what_is_in_the_way(p: Path) -> str:
    """``"a file"`` or ``"a link to nothing"``: what :func:`file_in_the_way` found."""
    return "a link to nothing" if _dangling(p) else "a file"


def cannot_write(path: str | Path) -> str | None:
    """Why the folder ``path`` cannot be written (or created), or None if it can.

    Tried, not guessed from permission bits (root passes those, and a
    read-only mount or ``/proc`` does not say so in them): a temporary
    folder is made in ``path``, or in the nearest of its parents that
    exists, and removed at once. Call :func:`file_in_the_way` first.
    """
    p = _nearest_there(path)
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".spacehil-", dir=p))
    except OSError as exc:
        return f"{p} cannot be written ({exc.strerror or exc})"
    return None


def is_loopback(host: str) -> bool:
    """True for an address of 127.0.0.0/8 or ``::1`` (bracketed or not), and ``localhost``."""
    import ipaddress

    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def require_positive(name: str, value) -> float:
    """``value`` as a float if it is a finite number > 0, else a ConfigError naming ``name``."""
    if (
        isinstance(value, bool)
        or not isinstance(value, int | float)
        or not (math.isfinite(value) and value > 0)
    ):
        raise ConfigError(f"{name}: must be a finite number > 0, got {value!r}")
    return float(value)


def require_whole(name: str, value, least: int) -> None:
    """Refuse a ``value`` that is not None and not a whole number >= ``least``."""
    if value is not None and (
        isinstance(value, bool) or not isinstance(value, int) or value < least
    ):
        raise ConfigError(f"{name}: must be a whole number >= {least}, got {value!r}")
