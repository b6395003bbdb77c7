"""spacehil: hardware-in-the-loop simulation of space robotic contact.

The testbed (an industrial robot on a rail pressing a servicing satellite's
docking mechanism against a target's, a force/torque sensor between), the
free-floating dynamics of both satellites, the ground truth of the same
contact in space, and the compensation strategies of the loop.

Quick start::

    import spacehil
    res = spacehil.run("scenarios/virtual_wall.toml")
    print(res.summary["collisions"])
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("spacehil")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

from .config import Scenario, load_scenario  # noqa: E402
from .errors import ConfigError, RunFault  # noqa: E402
from .runner import RunResult, run, run_sweep  # noqa: E402

__all__ = [
    "run",
    "run_sweep",
    "RunResult",
    "Scenario",
    "load_scenario",
    "ConfigError",
    "RunFault",
    "__version__",
]
