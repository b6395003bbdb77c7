"""The strategy plug-in interface: what a compensation strategy is made of.

A strategy is one module holding one :class:`Strategy`. It declares

* its config section (a :class:`~spacehil.schema.SectionModel`, validated as
  ``[compensation.<name>]`` of a scenario), if it has parameters of its own;
* its parameter and state fields (:class:`~spacehil.fields.FieldSpec` tables,
  composed into the controller's model and data records);
* its log columns (:class:`~spacehil.logcols.Column`, appended to the log);
* its step kernel, built on the blocks of :mod:`spacehil.compensation`
  (lead, identification, passivity; :mod:`spacehil.compensation.chain`).

The step kernel is called every controller tick, in contact or not, as::

    step(m, d, p_act, v_act, p_des, v_des, in_contact, started, log, i)

with the controller's model and data records ``m``, ``d`` (the measured
wrench, held finite, is ``d.w_valid``), the measured tool position and
velocity ``p_act``, ``v_act`` (forward kinematics of the measured joints),
the dynamics model's port state ``p_des``, ``v_des`` (sensor frame), the
contact gate and whether this tick opened a contact, and the log row. It
must write ``d.w_lead`` (the wrench after its measurement compensation) and
``d.w_comp`` (the wrench the dynamics gets), may write ``d.c_used`` (the
damping it hands a passivity controller) and its own log columns, and may
shape the command (position-side compensation): ``d.cmd_lead_s`` [s] asks
for the model's relative pose extrapolated that far ahead with its twist
(``p + lead v``, ``exp(lead omega) R``), ``d.cmd_dp`` [m] (sensor frame)
for a further shift; both 0 (the default) command the model's pose as it is. It sees
what a real controller sees and nothing of the facility (:mod:`spacehil.boundary`).

Built-in strategies are listed in :mod:`spacehil.compensation.dispatch` (one
line each, so numba's cache serves them); a plug-in registered at run time
with :func:`spacehil.compensation.register_strategy` gets the tick compiled
anew with it (not cached).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ..fields import FieldSpec
from ..logcols import Column

__all__ = ["Strategy"]


@dataclass(frozen=True)
class Strategy:
    """A compensation strategy (see the module docstring).

    Attributes
    ----------
    name : str
        Name used in scenarios (``strategy = "paper"``) and on the command line.
    code : int
        Its number in the dispatch switch (``Model.strategy``); built-ins
        0-99, plug-ins 100 and up.
    step : numba kernel
        The step kernel (module docstring).
    summary : str
        One line for tables and help texts.
    equations : str
        The paper's equations it implements.
    identifies : bool
        It identifies the contact online (the summary reports the estimates).
    blocks : tuple of str
        The shared blocks whose config sections it reads (``"lead"``,
        ``"identification"``, ``"passivity"``).
    config : type, optional
        Its own config section's model.
    params, state : tuple of FieldSpec
        Its own parameter and state fields.
    log_columns : tuple of Column
        Its own log columns.
    build : callable, optional
        ``build(scenario, section) -> dict`` of its parameter values.
    init : callable, optional
        ``init(scenario, section, params) -> dict`` of its initial state.
    """

    name: str
    code: int
    step: Any
    summary: str
    equations: str = ""
    identifies: bool = False
    blocks: tuple[str, ...] = ()
    config: type | None = None
    params: tuple[FieldSpec, ...] = ()
    state: tuple[FieldSpec, ...] = ()
    log_columns: tuple[Column, ...] = field(default_factory=tuple)
    build: Callable | None = None
    init: Callable | None = None

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise ValueError(f"strategy name {self.name!r} must be an identifier")
        unknown = set(self.blocks) - {"lead", "identification", "passivity"}
        if unknown:
            raise ValueError(f"strategy {self.name!r}: unknown blocks {sorted(unknown)}")
