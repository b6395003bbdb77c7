"""Compensation strategies: the strategy slot of the controller's tick.

Blocks (one module each, each declaring its config section, its parameter
and state fields, and its kernels): :mod:`~spacehil.compensation.lead`
(Eq. 10), :mod:`~spacehil.compensation.identification` (Eq. 16-22),
:mod:`~spacehil.compensation.passivity` (Eq. 8-15); strung together in
:mod:`~spacehil.compensation.chain`.

Strategies (one module each in :mod:`spacehil.compensation.strategies`, each
a :class:`Strategy`, selected by :mod:`~spacehil.compensation.dispatch`):

=========  ==========================================================
``none``   measured wrench straight to the dynamics
``lead``   Eq. 10 only
``tdpa``   classic passivity observer/controller on the full force
``paper``  the paper's method: Eq. 10 + Eq. 16-22 + Eq. 8-9, 11-15
``hifi``   robot commanded ahead + measured force corrected by the identified model
=========  ==========================================================

and the rivals of the fidelity comparison, each citing its source:
``krenn``, ``epos_hybrid``, ``qi_lead``, ``smith_force``, ``pos_predict``,
``tdpn2port``, ``tank``, ``wave`` (:func:`~spacehil.compensation.strategy_names`
lists all that are registered).

A new built-in strategy is one new file in ``strategies/`` (found by its
``STRATEGY``) plus its import and branch in the dispatch switch. A plug-in from outside the
package (a user's module, a test) is registered at run time with
:func:`register_strategy`; its config section, fields and log columns join
the scenario schema, the controller's records and the log, and the tick is
compiled anew with it (:func:`plugin_dispatch`).
"""

from __future__ import annotations

import pkgutil
from importlib import import_module

from ..fields import FieldSpec
from ..logcols import register_columns
from . import identification, lead, passivity
from .strategy import Strategy

__all__ = [
    "Strategy",
    "STRATEGIES",
    "BLOCKS",
    "get_strategy",
    "strategy_names",
    "register_strategy",
    "config_sections",
    "param_fields",
    "state_fields",
    "plugin_dispatch",
    "registry_version",
]

#: the shared blocks: name -> module (config section class, PARAMS, STATE, params())
BLOCKS = {"lead": lead, "identification": identification, "passivity": passivity}
_BLOCK_CONFIG = {
    "lead": lead.LeadConfig,
    "identification": identification.IdentificationConfig,
    "passivity": passivity.PassivityConfig,
}


def _builtin_strategies() -> list[Strategy]:
    """Every module of ``strategies/`` holding a ``STRATEGY``, in the order of their codes."""
    from . import strategies as pkg

    found = []
    for info in pkgutil.iter_modules(pkg.__path__):
        mod = import_module(f"{pkg.__name__}.{info.name}")
        if isinstance(getattr(mod, "STRATEGY", None), Strategy):
            found.append(mod.STRATEGY)
    found.sort(key=lambda s: s.code)
    codes = [s.code for s in found]
    if len(set(codes)) != len(codes) or any(c >= 100 for c in codes):
        raise RuntimeError(f"built-in strategy codes must be unique and below 100: {codes}")
    return found


STRATEGIES: dict[str, Strategy] = {s.name: s for s in _builtin_strategies()}

_PLUGINS: list[Strategy] = []
_VERSION = [0]
_DISPATCH = [None]


def strategy_names() -> tuple[str, ...]:
    """Names of all registered strategies, in registration order.

    Returns
    -------
    tuple of str
    """
    return tuple(STRATEGIES)


def get_strategy(name: str) -> Strategy:
    """The strategy called ``name`` (``KeyError`` naming the known ones otherwise).

    Parameters
    ----------
    name : str

    Returns
    -------
    Strategy
    """
    try:
        return STRATEGIES[name]
    except KeyError:
        raise KeyError(f"unknown strategy {name!r}; known: {', '.join(STRATEGIES)}") from None


def config_sections() -> dict[str, type]:
    """Every config section under ``[compensation]``: the blocks', then the strategies' own.

    Returns
    -------
    dict of str -> pydantic model class
    """
    out = dict(_BLOCK_CONFIG)
    for s in STRATEGIES.values():
        if s.config is not None:
            out[s.name] = s.config
    return out


def param_fields() -> tuple[FieldSpec, ...]:
    """The compensation's parameter fields of the controller's model record.

    Returns
    -------
    tuple of FieldSpec
    """
    out: list[FieldSpec] = []
    for b in BLOCKS.values():
        out.extend(b.PARAMS)
    for s in STRATEGIES.values():
        out.extend(s.params)
    return tuple(out)


def state_fields() -> tuple[FieldSpec, ...]:
    """The compensation's state fields of the controller's data record.

    Returns
    -------
    tuple of FieldSpec
    """
    out: list[FieldSpec] = []
    for b in BLOCKS.values():
        out.extend(b.STATE)
    for s in STRATEGIES.values():
        out.extend(s.state)
    return tuple(out)


def registry_version() -> int:
    """A number that changes whenever a plug-in is registered (for caches of records).

    Returns
    -------
    int
    """
    return _VERSION[0]


def plugin_dispatch():
    """The compiled switch over the plug-ins (None while there are none).

    Returns
    -------
    numba dispatcher or None
    """
    return _DISPATCH[0]


def _chain_dispatch(prev, code, step):
    from .._jit import kernel

    @kernel(cache=False)
    def dispatch(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i):
        if m.strategy == code:
            step(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i)
        else:
            prev(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i)

    return dispatch


def register_strategy(strategy: Strategy) -> Strategy:
    """Register a plug-in strategy (not real-time safe; once per process).

    Its config section (``[compensation.<name>]``), fields and log columns
    join the schema, the controller's records and the log; the tick that runs
    it is compiled anew (not cached), on first use.

    Parameters
    ----------
    strategy : Strategy
        With a ``code`` of 100 or more, unique, and a new name.

    Returns
    -------
    Strategy
        The same strategy.

    Raises
    ------
    ValueError
        For a name or code already taken, a code below 100 or not a whole
        number, a ``step``, ``build`` or ``init`` that is not callable, or a
        ``config`` that is not a section model; checked before anything is
        registered, so that a bad plug-in leaves every other strategy as it was.
    """
    from ..schema import SectionModel

    if not isinstance(strategy, Strategy):
        raise ValueError(f"strategy: expected a Strategy, got {type(strategy).__name__}")
    if isinstance(strategy.code, bool) or not isinstance(strategy.code, int):
        raise ValueError(f"strategy {strategy.name!r}: code must be a whole number, got "
                         f"{strategy.code!r}")  # fmt: skip
    for attr in ("step", "build", "init"):
        fn = getattr(strategy, attr)
        if (fn is not None or attr == "step") and not callable(fn):
            raise ValueError(f"strategy {strategy.name!r}: {attr} must be callable, got {fn!r}")
    cfg = strategy.config
    if cfg is not None and not (isinstance(cfg, type) and issubclass(cfg, SectionModel)):
        raise ValueError(
            f"strategy {strategy.name!r}: config must be a spacehil.schema.SectionModel "
            f"subclass, got {cfg!r}"
        )
    if strategy.name in STRATEGIES:
        raise ValueError(f"strategy {strategy.name!r} is registered already")
    if strategy.code < 100 or any(s.code == strategy.code for s in STRATEGIES.values()):
        raise ValueError(
            f"strategy {strategy.name!r}: code {strategy.code} must be >= 100 and unused"
        )
    if strategy.config is not None and strategy.name in _BLOCK_CONFIG:
        raise ValueError(f"strategy {strategy.name!r}: its section name is a block's")
    names = {f.name for f in param_fields() + state_fields()}
    clash = names & {f.name for f in strategy.params + strategy.state}
    if clash:
        raise ValueError(f"strategy {strategy.name!r}: fields {sorted(clash)} exist already")
    register_columns(strategy.log_columns)
    STRATEGIES[strategy.name] = strategy
    _PLUGINS.append(strategy)
    from .strategies.none import step as none_step

    prev = _DISPATCH[0] if _DISPATCH[0] is not None else none_step
    _DISPATCH[0] = _chain_dispatch(prev, strategy.code, strategy.step)
    _VERSION[0] += 1
    from .. import config

    config.rebuild_compensation_section()
    return strategy
