"""The paper's Section 4 on the simulated testbed, every strategy beside the ground truth.

Golden behaviour from the paper, at the default delays
(4 ms + 8 ms robot, 2 ms sensor) with force noise on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import spacehil
from spacehil.runner import simulate_scenario_truth

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


@pytest.fixture(scope="module")
def virtual_wall():
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml")
    truth = simulate_scenario_truth(sc)
    return {name: spacehil.run(sc, name, truth=truth) for name in ("none", "tdpa", "paper")}


@pytest.fixture(scope="module")
def docking():
    sc = spacehil.load_scenario(SCENARIOS / "docking_2p2hz.toml")
    truth = simulate_scenario_truth(sc)
    return {name: spacehil.run(sc, name, truth=truth) for name in ("none", "paper")}


def _covs(res):
    return [c["cov"] for c in res.summary["collisions"]]


def test_virtual_wall_identification_matches_the_paper(virtual_wall):
    """Paper §4.1: mean identified stiffness 70.23 N/mm (given 70), damping
    0.068 Ns/mm (given 0.1, Step law). Issue: stiffness within 2 %, damping
    0.04-0.1 Ns/mm, no negative damping reaches the controller."""
    res = virtual_wall["paper"]
    ident = res.summary["identification"]
    assert ident["n_collisions"] >= 5
    assert ident["stiffness_mean_N_per_m"] == pytest.approx(70_000.0, rel=0.02)
    assert 40.0 <= ident["damping_mean_Ns_per_m"] <= 100.0, ident["damping_mean_Ns_per_m"]
    assert np.all(res.series["c_used_Ns_per_m"] >= 0.0), "a negative damping reached the PC"
    assert ident["contact_frequency_Hz"] == pytest.approx(
        res.summary["contact_frequency_nominal_Hz"], rel=0.01
    )


def test_virtual_wall_cov_per_strategy(virtual_wall):
    none, tdpa, paper = (_covs(virtual_wall[n]) for n in ("none", "tdpa", "paper"))
    truth = [c["cov"] for c in virtual_wall["paper"].summary["truth"]["collisions"]]
    # none: above 1 and rising over 5 collisions
    assert len(none) >= 5 and all(c > 1.0 for c in none[:5])
    assert all(b > a for a, b in zip(none[:5], none[1:5], strict=False)), none
    # tdpa: every CoV within 1 +- 0.02 (no dissipation at all)
    assert len(tdpa) >= 5
    assert all(abs(c - 1.0) <= 0.02 for c in tdpa[:5]), tdpa
    # paper: below 1 and falling collision after collision
    assert len(paper) >= 5 and all(c < 1.0 for c in paper)
    assert all(b < a for a, b in zip(paper, paper[1:], strict=False)), paper
    # the ground truth also falls; the paper's method dissipates, like space
    assert all(b < a for a, b in zip(truth, truth[1:], strict=False))


def test_docking_contact_frequency_and_divergence(docking):
    """Paper §4.2: k = 78.63 N/mm at m_s = 450 kg gives 2.2 Hz (Eq. 25); without
    control the second collision's force is far larger (the test had to be
    stopped); with the paper's control it is not."""
    ident = docking["paper"].summary["identification"]
    assert ident["contact_frequency_Hz"] == pytest.approx(2.2, abs=0.1)
    cof_none = [c["cof"] for c in docking["none"].summary["collisions"]]
    assert cof_none[1] > 1.2, cof_none
    cof_paper = [c["cof"] for c in docking["paper"].summary["collisions"]]
    assert max(cof_paper) <= 1.02, cof_paper
    assert docking["paper"].summary["status"] == "ok"


def test_frequency_sweep_points_reproduce_their_contact_frequencies():
    res = spacehil.run_sweep(SCENARIOS / "frequency_sweep.toml", "paper", truth=False)
    assert [lab for lab, _ in res] == [f"servicer.mass_kg={m}" for m in (1000.0, 450.0, 250.0)]
    freqs = [r.summary["identification"]["contact_frequency_Hz"] for _, r in res]
    nominal = [r.summary["contact_frequency_nominal_Hz"] for _, r in res]
    np.testing.assert_allclose(freqs, nominal, rtol=0.02)
    np.testing.assert_allclose(nominal, [1.58, 2.21, 2.91], atol=0.01)  # "1.6, 2.2, 3.0 Hz"
    for _, r in res:
        covs = _covs(r)
        assert len(covs) >= 3 and all(c < 1.0 for c in covs)


ZERO = {
    "robot.transport_delay_s": 0.0,
    "robot.servo_time_constant_s": 0.0,
    "rail.transport_delay_s": 0.0,
    "rail.time_constant_s": 0.0,
    "sensor.noise_force_N": 0.0,
    "sensor.noise_moment_Nm": 0.0,
}


@pytest.mark.parametrize("strategy", ["paper", "lead"])
def test_zero_delay_zero_noise_renders_the_first_rebound(strategy):
    """With no robot delay and no noise (the sensor lag stays, compensated by
    Eq. 10) the first rendered rebound is within 2 % of the ground truth's."""
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", strategy, duration_s=3.0, **ZERO)
    first = res.summary["comparison"][0]
    assert first["cov"] == pytest.approx(first["truth_cov"], rel=0.02), first


@given(
    delay_ticks=st.integers(0, 100),
    sensor_delay_ticks=st.integers(0, 5),
    stiffness=st.floats(30_000.0, 150_000.0),
    noise=st.floats(0.0, 2.0),
)
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_observer_invariant_in_closed_loop(delay_ticks, sensor_delay_ticks, stiffness, noise):
    """In every tick of a closed-loop run with random delay (0-100 ms),
    stiffness, noise and sensor transport delay (0-5 ms): after the controller
    acts the observer is >= -1e-9 J
    unless the controller is at its bound, and then the deficit does not grow
    (for tdpa: by no more than the interval correction, energy the last step
    already exchanged). And the loop stays passive: no rebound gains energy."""
    delay = delay_ticks * 1e-3
    kw = {
        "robot.transport_delay_s": delay,
        "sensor.transport_delay_s": sensor_delay_ticks * 1e-3,
        "contact.stiffness_N_per_m": stiffness,
        "sensor.noise_force_N": noise,
    }
    T = 1e-3
    for strategy in ("tdpa", "paper"):
        res = spacehil.run(SCENARIOS / "virtual_wall.toml", strategy, truth=False,
                           duration_s=4.0, **kw)  # fmt: skip
        s = res.series
        ic = s["in_contact"] > 0.5
        D = s["pc_deficit_J"]
        at = s["pc_at_bound"] > 0.5
        free = ic & ~at
        assert np.all(D[free] >= -1e-9), f"{strategy}: deficit {D[free].min():.3e} J not at bound"
        idx = np.flatnonzero(at & ic)
        idx = idx[(idx > 0) & ic[idx - 1]]
        if len(idx):
            allowance = np.zeros(len(idx))
            if strategy == "tdpa":
                Fc = np.stack([s[f"comp_F{a}_N"] for a in "xyz"], 1)
                v = np.stack([s[f"des_v{a}_mps"] for a in "xyz"], 1)
                corr = 0.5 * np.einsum("ij,ij->i", Fc[idx - 1], v[idx] - v[idx - 1]) * T
                allowance = np.minimum(corr, 0.0)
            assert np.all(D[idx] >= D[idx - 1] + allowance - 1e-9), f"{strategy}: deficit grew"
        covs = _covs(res)
        assert all(c <= 1.02 for c in covs), f"{strategy} at {delay * 1e3:.0f} ms: {covs}"


def test_identification_survives_a_sensor_transport_delay():
    """A sensor that reports late (transport delay) must not bias the damping:
    the identifier replicates the delay on the kinematics (a delay of d between
    force and kinematics would bias c by -k d: -140 N s/m at 2 ms)."""
    for ticks in (2, 5):
        res = spacehil.run(
            SCENARIOS / "virtual_wall.toml",
            "paper",
            truth=False,
            **{"sensor.transport_delay_s": ticks * 1e-3},
        )
        ident = res.summary["identification"]
        assert ident["stiffness_mean_N_per_m"] == pytest.approx(70_000.0, rel=0.02)
        assert 40.0 <= ident["damping_mean_Ns_per_m"] <= 120.0, ident["damping_mean_Ns_per_m"]
        assert ident["negative_damping_fraction"] < 0.05
        covs = _covs(res)
        assert all(b < a for a, b in zip(covs, covs[1:], strict=False)), covs


def test_paper_observer_leak_without_damping_is_small_and_documented():
    """Eq. 8-9 as written are not exactly passive: with the identified damping
    forced to 0 the elastic observer lets the loop gain a little energy every
    collision (the Eq. 9 split removes most, not all, of the sampling bias;
    docs/design.md). Bound the leak so that a regression shows: over 8
    collisions at the default delays the rebound gains less than 4 %."""
    res = spacehil.run(
        SCENARIOS / "virtual_wall.toml",
        "paper",
        truth=False,
        **{"compensation.identification.max_damping_Ns_per_m": 1e-9},
    )
    covs = _covs(res)
    assert len(covs) >= 8
    assert np.all(res.series["c_used_Ns_per_m"] <= 1e-9)
    assert 1.0 < covs[7] < 1.04, covs
