"""Strategy ``tdpa``: classic time-domain passivity (Hannaford and Ryu).

Observer and controller on the full (lead-compensated) force, no
identification: the contact's real damping is counted as stored energy and
given back, so rebounds keep their speed (CoV ~ 1). The observer is
the exact energy of the sampled dynamics (interval correction, see
:mod:`spacehil.compensation.passivity`).
"""

from .strategy import Strategy

STRATEGY = Strategy(
    name="tdpa",
    lead=True,
    identification=False,
    passivity=True,
    elastic_split=False,
    summary="Hannaford-Ryu passivity observer/controller on the full force",
    equations="Eq. 7, 8 (F_ek = F_s), 10, 11-15",
    interval_observer=True,
)
