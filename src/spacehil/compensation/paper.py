"""Strategy ``paper``: the passivity-based velocity control of the paper (Section 3.4).

Steps (1)-(5): lead compensation of the sensor lag (Eq. 10); online
identification of the contact damping (Eq. 16-22, Sage-Husa adaptive
Kalman filter); observer on the elastic force only (Eq. 8-9), so the real
damping still dissipates as it would in space; controller (Eq. 11-14) and
compensated wrench (Eq. 15) into the dynamics (Eq. 3-6).
"""

from .strategy import Strategy

STRATEGY = Strategy(
    name="paper",
    lead=True,
    identification=True,
    passivity=True,
    elastic_split=True,
    summary="lead + Sage-Husa damping identification + PO/PC on the elastic force",
    equations="Eq. 7-22",
)
