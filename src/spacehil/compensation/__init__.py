"""Compensation strategies: the strategy slot of the tick.

Registered strategies (``STRATEGIES``), each in its own file:

=========  ==========================================================
``none``   measured wrench straight to the dynamics
``lead``   Eq. 10 only
``tdpa``   classic passivity observer/controller on the full force
``paper``  the paper's method: Eq. 10 + Eq. 16-22 + Eq. 8-9, 11-15
=========  ==========================================================

To add a strategy that recombines the blocks, add a file with a
``STRATEGY = Strategy(...)`` and list it in ``_MODULES`` below.
"""

from __future__ import annotations

from importlib import import_module

from .strategy import Strategy

__all__ = ["Strategy", "STRATEGIES", "get_strategy", "strategy_names"]

_MODULES = ("none", "lead_only", "tdpa", "paper")

STRATEGIES: dict[str, Strategy] = {}
for _mod in _MODULES:
    _s = import_module(f"{__name__}.{_mod}").STRATEGY
    STRATEGIES[_s.name] = _s


def strategy_names() -> tuple[str, ...]:
    """Names of all registered strategies, in registration order."""
    return tuple(STRATEGIES)


def get_strategy(name: str) -> Strategy:
    """The strategy called ``name`` (``KeyError`` naming the known ones otherwise)."""
    try:
        return STRATEGIES[name]
    except KeyError:
        raise KeyError(f"unknown strategy {name!r}; known: {', '.join(STRATEGIES)}") from None
