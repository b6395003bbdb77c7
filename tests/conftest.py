"""Shared test fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture
def runaway_updates() -> dict:
    """Scenario updates for a run that faults: the tool drifts sideways at 0.4 m/s
    (walls 1 m apart, the speed limit raised) until the robot cannot reach the
    pose (no IK solution, about 3.2 s into the 20 s run)."""
    return {
        "duration_s": 20.0,
        "initial.relative_velocity_mps": [0.0, 0.0, 0.4],
        "safety.max_speed_mps": 5.0,
        "contact.gap_m": 1.0,
    }
