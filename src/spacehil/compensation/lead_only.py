"""Strategy ``lead``: only the measurement-delay compensation of Eq. 10."""

from .strategy import Strategy

STRATEGY = Strategy(
    name="lead",
    lead=True,
    identification=False,
    passivity=False,
    elastic_split=False,
    summary="phase lead 1 + tau_m s on the measured wrench (sensor lag only)",
    equations="Eq. 10",
)
