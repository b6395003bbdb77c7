"""Strategy ``none``: the measured wrench goes straight to the dynamics."""

from .strategy import Strategy

STRATEGY = Strategy(
    name="none",
    lead=False,
    identification=False,
    passivity=False,
    elastic_split=False,
    summary="no compensation: the measured wrench drives the dynamics",
    equations="Eq. 3-6 only",
)
