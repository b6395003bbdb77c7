"""The strategy interface: what a compensation strategy is made of.

A strategy is a small immutable object that says which blocks of the
compensation chain it switches on. The blocks are compiled kernels shared by
all strategies (:mod:`spacehil.compensation.chain`), so every strategy runs
in the same compiled tick and a new strategy that recombines blocks is one
new file holding one ``Strategy`` (registered in
:mod:`spacehil.compensation`).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Strategy"]


@dataclass(frozen=True)
class Strategy:
    """A compensation strategy.

    Attributes
    ----------
    name : str
        Name used in scenarios and on the command line.
    lead : bool
        Measurement-delay compensation, Eq. 10.
    identification : bool
        Online contact stiffness/damping identification, Eq. 16-22.
    passivity : bool
        Passivity observer and controller, Eq. 8, 11-15.
    elastic_split : bool
        Observe the elastic force only (Eq. 9, with the identified damping);
        False observes the full force (classic time-domain passivity).
    interval_observer : bool
        Add the interval correction to the observer (exact energy of the
        sampled dynamics, see :mod:`spacehil.compensation.passivity`).
    summary : str
        One line for tables and help texts.
    equations : str
        The paper's equations the strategy implements.
    """

    name: str
    lead: bool
    identification: bool
    passivity: bool
    elastic_split: bool
    summary: str
    equations: str
    interval_observer: bool = False

    def __post_init__(self):
        if self.elastic_split and not (self.passivity and self.identification):
            raise ValueError(
                f"strategy {self.name!r}: elastic_split needs passivity and identification"
            )
