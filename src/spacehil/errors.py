"""Typed errors of spacehil.

Every error a user can meet names the quantity, the value and the rule, so that
a wrong scenario or an unreachable pose can be fixed without reading the code.
"""

from __future__ import annotations

__all__ = [
    "SpacehilError",
    "ConfigError",
    "KinematicsError",
    "UnreachablePoseError",
    "JointLimitError",
    "RunFault",
]


class SpacehilError(Exception):
    """Base class of all spacehil errors."""


class ConfigError(SpacehilError, ValueError):
    """A scenario or parameter is invalid. The message names the field and the reason."""


class KinematicsError(SpacehilError):
    """Base class of inverse-kinematics failures."""


class UnreachablePoseError(KinematicsError):
    """The requested flange pose lies outside the arm's workspace (no IK solution)."""


class JointLimitError(KinematicsError):
    """IK solutions exist, but every one of them violates a joint limit."""


class RunFault(SpacehilError):
    """A run stopped at a fault (unreachable pose, joint limit, ...).

    ``partial`` holds the result computed up to the faulting tick, so nothing
    already computed is lost; ``tick`` is the index of the faulting tick.
    """

    def __init__(self, message: str, tick: int, partial=None):
        super().__init__(message)
        self.tick = tick
        self.partial = partial
