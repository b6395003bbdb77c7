"""Strategy ``hifi`` renders space: rebound speeds within 0.5 % of the ground truth.

Measured as the fidelity issue does: the largest |CoV_n - CoV_n(truth)| over
the first 10 collisions (or as many as the truth has), default 0.5 N force
noise. ``hifi`` knows the rig only through its own estimates (4 ms robot
delay, 8 ms servo lag, the sensor's datasheet lag) and what it identifies
online: here the rig's true delay differs from its estimate, and its
estimates are off on purpose.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import spacehil

SCENARIOS = Path(__file__).parent.parent / "scenarios"


def max_cov_error(scenario: str, strategy: str = "hifi", **updates) -> tuple[float, object]:
    """Largest |CoV_n - CoV_n(truth)| over the first 10 collisions, and the result."""
    res = spacehil.run(SCENARIOS / f"{scenario}.toml", strategy, **updates)
    comp = [c for c in res.summary["comparison"][:10] if c.get("truth_cov") is not None]
    assert len(comp) >= 5, f"{scenario}: only {len(comp)} collisions compared"
    return max(abs(c["cov"] - c["truth_cov"]) for c in comp), res


@pytest.mark.parametrize("scenario", ["virtual_wall", "docking_2p2hz"])
def test_hifi_within_half_a_percent_at_the_default_delay(scenario):
    err, _ = max_cov_error(scenario)
    assert err <= 0.005, f"{scenario}: max |dCoV| {err:.4f}"
    paper, _ = max_cov_error(scenario, "paper")
    assert err < paper / 5, f"hifi {err:.4f} should beat paper {paper:.4f} by far"


@pytest.mark.parametrize("scenario", ["virtual_wall", "docking_2p2hz"])
def test_hifi_within_one_percent_at_a_42_ms_delay_it_was_not_told(scenario):
    err, res = max_cov_error(scenario, **{"robot.transport_delay_s": 0.042})
    assert err <= 0.01, f"{scenario}: max |dCoV| {err:.4f} at 42 ms"
    # it found the rig's lag itself (delay + servo lag ~ 50 ms) from free flight
    lag = res.series["hifi_lag_s"][-1]
    assert 0.045 < lag < 0.055, lag


K_TRUE = {"virtual_wall": 70_000.0, "docking_2p2hz": 78_630.0}  # the rigs' stiffness [N/m]


@pytest.mark.parametrize("scenario", ["virtual_wall", "docking_2p2hz"])
@pytest.mark.parametrize(
    "updates",
    [
        {"compensation.hifi.robot_delay_s": 0.005},
        {"compensation.hifi.robot_delay_s": 0.003},
        {"compensation.identification.initial_stiffness_N_per_m": 0.8},
        {"compensation.identification.initial_stiffness_N_per_m": 1.2},
        {"compensation.hifi.sensor_lag_s": 0.003},
    ],
    ids=["delay+1ms", "delay-1ms", "k-20%", "k+20%", "sensor+1ms"],
)
def test_hifi_robust_to_wrong_estimates(scenario, updates):
    key = "compensation.identification.initial_stiffness_N_per_m"
    if key in updates:  # the prior off by a factor of the rig's true stiffness
        updates = {key: updates[key] * K_TRUE[scenario]}
    err, _ = max_cov_error(scenario, **updates)
    assert err <= 0.015, f"{scenario} {updates}: max |dCoV| {err:.4f}"


@pytest.mark.parametrize("delay", [0.004, 0.022])
def test_without_noise_hifi_renders_the_soft_wall_within_five_hundredths_of_a_percent(delay):
    """With the noise off, what is left is the rendering's own error, collision by
    collision. On the 20 N/mm wall the rise below the gate lasts longest, the
    stiffness prior (50 N/mm) is furthest off, and the force's last newtons go
    on after the gate has closed: the first contact of each face used to
    render 0.2 % too much rebound, and every later collision inherited it."""
    err, res = max_cov_error(
        "soft_wall", **{"robot.transport_delay_s": delay, "sensor.noise_force_N": 0.0}
    )
    assert err <= 0.0005, f"{delay * 1e3:g} ms: max |dCoV| {err:.5f}"


def test_without_its_online_lag_estimate_a_wrong_delay_estimate_hurts():
    """The online lag estimate is what makes it robust: frozen, a 42 ms rig with
    a 4 ms estimate renders far worse (the test above can fail)."""
    frozen, _ = max_cov_error(
        "virtual_wall",
        **{"robot.transport_delay_s": 0.042, "compensation.hifi.lag_adaptation_time_s": 0.0},
    )
    adapted, _ = max_cov_error("virtual_wall", **{"robot.transport_delay_s": 0.042})
    assert frozen > 3 * adapted, (frozen, adapted)


def test_hifi_column_is_nan_for_other_strategies_and_its_config_is_validated():
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", truth=False, duration_s=1.0)
    assert np.all(np.isnan(res.series["hifi_lag_s"]))
    with pytest.raises(spacehil.errors.ConfigError, match="compensation.hifi.robot_delay_s"):
        spacehil.load_scenario(SCENARIOS / "virtual_wall.toml", **{
            "compensation.hifi.robot_delay_s": -0.001
        })  # fmt: skip
