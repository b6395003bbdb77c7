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
from scriptutil import load_script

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


def test_the_run_s_first_contact_uses_its_own_stiffness_on_a_wall_four_times_the_prior():
    """On the 200 N/mm wall the identifier, started from the 50 N/mm prior, needs
    the whole first contact to converge, and the rise before the gate is too
    short for a slope: with the prior the first collision rebounded 1.4 % too
    slowly at 22 ms (noise off), and every later one inherited it. With the
    contact's own least-squares slope of force over position the first
    collision is within 0.1 % (the prior's 1.4 % fails that 14 times over)
    and the run within 0.25 %."""
    err, res = max_cov_error(
        "stiff_wall", **{"robot.transport_delay_s": 0.022, "sensor.noise_force_N": 0.0}
    )
    assert err <= 0.0025, f"max |dCoV| {err:.4f}"
    first = res.summary["comparison"][0]
    assert abs(first["cov"] - first["truth_cov"]) <= 0.001, first


def test_in_contact_the_predicted_contact_beats_the_second_order_lead_at_a_50_ms_lag():
    """At 42 ms (50 ms of lag with the servo) a 200 N/mm contact turns through
    1.3 rad while the command is on its way; the second-order lead misses the
    contact's jerk and the rendering gains energy every collision. The model's
    own contact, predicted ahead in contact from the force rendered now, halves
    the error (noise off); with the prediction switched off the test shows
    what it is worth."""
    updates = {"robot.transport_delay_s": 0.042, "sensor.noise_force_N": 0.0}
    err, _ = max_cov_error("stiff_wall", **updates)
    off = {**updates, "compensation.hifi.contact_prediction": False}
    lead, _ = max_cov_error("stiff_wall", **off)
    assert err <= 0.0075, f"max |dCoV| {err:.4f}"
    assert lead > 1.5 * err, (lead, err)


def test_the_stiff_wall_s_remainder_at_a_50_ms_lag_is_the_step_law_s():
    """README and docs/design.md item 19: noise off, 200 N/mm, 42 ms. On the Step
    law (damping growing with depth) the linear Eq. 21 ends each contact from
    the second on with the stiffness 0.7-1.1 % low, and after the first
    collision each one loses another 0.045 % of rebound; on a linear wall
    (``contact.p_max_m = 0``) the stiffness converges and nothing is added
    after the first collision."""

    def run(**extra):
        updates = {"robot.transport_delay_s": 0.042, "sensor.noise_force_N": 0.0, **extra}
        _, res = max_cov_error("stiff_wall", **updates)
        comp = res.summary["comparison"]
        err = [c["cov"] - c["truth_cov"] for c in comp if c.get("truth_cov") is not None]
        k_end = [c["k_hat_N_per_m"] / 200_000.0 - 1.0 for c in res.summary["collisions"]]
        return np.diff(err), np.array(k_end[1:])

    step_drift, step_k = run()
    lin_drift, lin_k = run(**{"contact.p_max_m": 0.0})
    assert np.all((-0.012 < step_k) & (step_k < -0.006)), step_k
    assert np.all(np.abs(lin_k) < 0.005), lin_k
    assert -0.0006 < step_drift[1:].mean() < -0.0003, step_drift
    assert abs(lin_drift[1:].mean()) < 0.0001, lin_drift


def test_the_first_contact_is_given_the_damping_the_identifier_did_not_have_yet():
    """The identifier's damping starts at 0 and its first update comes about 40
    ticks into the run's first contact. At 42 ms the robot, whose commands are
    50 ms old, still moves at the speed of free flight then, and the correction
    lacked its damping term ``c (v_des - v_r) . n``: the first collision
    rebounded 0.105 % too slowly (noise off, linear wall), and every later one
    inherited it. Owed and given back once the damping is known, the run is
    within 0.05 %, and the first collision within 0.08 % of a run whose
    identifier started from the wall's true damping (the oracle; 0.058 %
    measured, 0.122 % without the owed damping)."""
    updates = {
        "robot.transport_delay_s": 0.042, "sensor.noise_force_N": 0.0, "contact.p_max_m": 0.0
    }  # fmt: skip
    err, res = max_cov_error("virtual_wall", **updates)
    _, oracle = max_cov_error(
        "virtual_wall", **updates, **{"compensation.identification.initial_damping_Ns_per_m": 100.0}
    )
    first = [r.summary["comparison"][0]["cov"] - r.summary["comparison"][0]["truth_cov"]
             for r in (res, oracle)]  # fmt: skip
    assert err <= 0.0005, f"max |dCoV| {err:.5f}"
    assert abs(first[0] - first[1]) <= 0.0008, first


def test_with_the_noise_what_is_left_of_each_rebound_error_is_the_noises_work():
    """At the noise's floor: each collision's own rebound error (the part it does
    not inherit) is the energy the sensor noise fed the model, its draws
    times the model's velocity, and not the noise's impulse. What is left once
    that work is taken out is the rendering's own error (0.0004 rms over seeds
    1-8, ``python docs/noise_work.py``); the floor itself, the noise's projection
    on the contact's velocity, is what any estimate of one contact's
    dissipation from its own samples keeps."""
    nw = load_script("docs/noise_work.py")
    rows = []
    for seed in (1, 2):
        res = spacehil.run(
            SCENARIOS / "soft_wall.toml",
            "hifi",
            truth=True,
            seed=seed,
            **{"robot.transport_delay_s": 0.022},
        )
        rows += nw.collision_errors(res)
    a = np.array(rows)
    assert len(a) >= 10, len(a)
    own, work, impulse, floor, outside = a.T
    # hifi's window: the sensor lag's tail and the margins, some tenth of the contact's sum v^2
    assert 0.03 < np.mean(outside) < 0.3, outside
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    assert 0.5 < rms(own) / np.mean(floor) < 2.0, (rms(own), np.mean(floor))
    assert np.corrcoef(own, work)[0, 1] > 0.85, np.corrcoef(own, work)
    assert rms(own - work) < 0.5 * rms(own), (rms(own - work), rms(own))
    assert abs(np.corrcoef(own, impulse)[0, 1]) < 0.6, np.corrcoef(own, impulse)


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
