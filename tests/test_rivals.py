"""The rival zoo (issue 12 item 2): each rival runs, is safe, and does what its source says.

Every rival runs the virtual wall and the docking case without a fault and
with finite logs, its wrench zero out of contact; its config section
validates and names a bad field; none of its modules reads the facility,
and its parameters do not change when the facility's truth does. Physics:
wave variables stay passive at a long delay; the tank never goes below zero;
``krenn`` with exact estimates renders the rebound closer to the ground
truth than ``none``; ``smith_force`` and ``pos_predict`` do better than
``none`` at the default delay, also with their estimates off (by ±1 ms and
±20 %, as the fidelity issue asks).
"""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

import spacehil
from spacehil.controller.records import build_controller
from spacehil.errors import ConfigError
from spacehil.runner import simulate_scenario_truth

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"
STRATEGIES_DIR = ROOT / "src" / "spacehil" / "compensation" / "strategies"

RIVALS = (
    "krenn",
    "epos_hybrid",
    "qi_lead",
    "smith_force",
    "pos_predict",
    "tdpn2port",
    "tank",
    "wave",
)

#: one bad value per rival's section: (field, value)
BAD = {
    "krenn": ("transport_delay_s", -0.001),
    "epos_hybrid": ("virtual_stiffness_N_per_m", 0.0),
    "qi_lead": ("servo_time_constant_s", -1.0),
    "smith_force": ("stiffness_prior_N_per_m", -5.0),
    "pos_predict": ("transport_delay_s", 1.0),
    "tdpn2port": ("max_force_N", 0.0),
    "tank": ("initial_level_J", -1.0),
    "wave": ("impedance_Ns_per_m", 0.0),
}

#: columns the controller writes every tick, never NaN
WRITTEN = ("comp_F", "comp_M", "lead_F", "lead_M", "pc_F")


def _covs(res):
    return [c["cov"] for c in res.summary["collisions"]]


def _max_cov_error(res, n):
    rows = res.summary["comparison"][:n]
    errs = [r["cov_error"] for r in rows]
    assert len(errs) == n and not any(math.isnan(e) for e in errs), rows
    return max(errs)


@pytest.fixture(scope="module")
def wall_truth():
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml", duration_s=8.0)
    return sc, simulate_scenario_truth(sc)


@pytest.mark.parametrize("scenario", ["virtual_wall.toml", "docking_2p2hz.toml"])
@pytest.mark.parametrize("name", RIVALS)
def test_rival_runs_without_fault_with_finite_logs(name, scenario):
    res = spacehil.run(SCENARIOS / scenario, name, truth=False, duration_s=6.0)
    assert res.summary["status"] == "ok", res.summary["status"]
    assert len(res.summary["collisions"]) >= 1
    s = res.series
    for col, v in s.items():
        assert not np.any(np.isinf(v)), f"{name}: {col} has inf"
        if col.startswith(WRITTEN) or col in ("E_obs_J", "pc_deficit_J", "E_port_J"):
            assert np.all(np.isfinite(v)), f"{name}: {col} not finite"
    out = s["in_contact"] < 0.5
    for a in ("Fx", "Fy", "Fz"):
        assert np.all(s[f"comp_{a}_N"][out] == 0.0), f"{name}: wrench out of contact"


@pytest.mark.parametrize("name", RIVALS)
def test_rival_config_section_validates(name):
    field, value = BAD[name]
    with pytest.raises(ConfigError, match=rf"compensation\.{name}\.{field}"):
        spacehil.load_scenario(
            SCENARIOS / "virtual_wall.toml",
            strategy=name,
            **{f"compensation.{name}.{field}": value},
        )
    section = getattr(spacehil.load_scenario(SCENARIOS / "virtual_wall.toml").compensation, name)
    assert type(section).__name__.endswith("Config")


def _imports(path: Path) -> set[str]:
    """Absolute names of every module a source file imports (relative ones resolved)."""
    pkg = "spacehil.compensation.strategies"
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = pkg.split(".")
            if node.level:
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.add(mod)
            out.update(f"{mod}.{a.name}" for a in node.names)
    return out


@pytest.mark.parametrize("name", RIVALS)
def test_rival_never_reads_the_facility(name):
    found = _imports(STRATEGIES_DIR / f"{name}.py")
    bad = {m for m in found if m.startswith(("spacehil.facility", "spacehil.truth"))}
    assert not bad, f"{name} imports {bad}"
    assert "spacehil.compensation.chain" in found  # the parser saw the relative imports
    # and its parameters do not move with the facility's truth
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml", strategy=name)
    m0, _ = build_controller(sc)
    for path, value in (
        ("robot.transport_delay_s", 0.042),
        ("robot.servo_time_constant_s", 0.02),
        ("contact.stiffness_N_per_m", 20_000.0),
        ("contact.damping_Ns_per_m", 300.0),
    ):
        m1, _ = build_controller(sc.with_updates(**{path: value}))
        assert m0.arr.tobytes() == m1.arr.tobytes(), f"{name}: {path} reached the controller"


def test_wave_variables_stay_passive_at_a_long_delay():
    """At 42 + 8 ms robot delay (``none`` diverges in two collisions) the wave
    channel's energy never goes below zero, no rebound gains energy, and the
    rebound speed does not grow from one collision to the next."""
    res = spacehil.run(
        SCENARIOS / "virtual_wall.toml", "wave", truth=False, duration_s=12.0,
        **{"robot.transport_delay_s": 0.042},
    )  # fmt: skip
    assert res.summary["status"] == "ok"
    covs = _covs(res)
    assert len(covs) >= 3
    assert all(c <= 1.005 for c in covs), covs
    assert all(b <= a + 1e-3 for a, b in zip(covs, covs[1:], strict=False)), covs
    s = res.series
    ic = s["in_contact"] > 0.5
    assert s["E_obs_J"][ic].min() >= -1e-6, s["E_obs_J"][ic].min()
    ke = s["kinetic_energy_J"]
    assert ke.max() <= ke[0] * 1.01, (ke.max(), ke[0])


@pytest.mark.parametrize("delay", [0.004, 0.042])
def test_tank_level_never_negative(delay):
    res = spacehil.run(
        SCENARIOS / "virtual_wall.toml", "tank", truth=False, duration_s=10.0,
        **{"robot.transport_delay_s": delay},
    )  # fmt: skip
    assert res.summary["status"] == "ok"
    s = res.series
    level = s["E_obs_J"]
    assert level.min() >= -1e-9, level.min()
    assert level.max() > 0.01, "the tank never filled"
    assert np.any(s["pc_at_bound"] > 0.5), "the tank never limited the loop"
    # the satellites never get more energy than they started with (plus the tank's initial 0 J)
    ke = s["kinetic_energy_J"]
    assert ke.max() <= ke[0] * 1.01, (ke.max(), ke[0])
    assert all(c <= 1.01 for c in _covs(res)), _covs(res)


def test_krenn_with_exact_estimates_is_closer_to_the_truth_than_none(wall_truth):
    sc, truth = wall_truth
    k_true = sc.contact.stiffness_N_per_m  # the experimenter's knowledge, handed to the prior
    exact = {
        "compensation.krenn.stiffness": "prior",
        "compensation.krenn.stiffness_prior_N_per_m": k_true,
    }
    krenn = spacehil.run(sc, "krenn", truth=truth, **exact)
    none = spacehil.run(sc, "none", truth=truth)
    assert _max_cov_error(krenn, 3) < 0.1 * _max_cov_error(none, 3)


@pytest.mark.parametrize("name", ["smith_force", "pos_predict", "krenn", "qi_lead", "tdpn2port"])
def test_rival_does_better_than_none_at_the_default_delay(name, wall_truth):
    sc, truth = wall_truth
    err = _max_cov_error(spacehil.run(sc, name, truth=truth), 3)
    assert err < 0.25 * _max_cov_error(spacehil.run(sc, "none", truth=truth), 3), err


@pytest.mark.parametrize(
    "name, off",
    [
        ("pos_predict", {"transport_delay_s": 0.005}),
        ("pos_predict", {"transport_delay_s": 0.003}),
        ("pos_predict", {"stiffness": "prior", "stiffness_prior_N_per_m": 56_000.0}),
        ("pos_predict", {"stiffness": "prior", "stiffness_prior_N_per_m": 84_000.0}),
        ("krenn", {"servo_time_constant_s": 0.009}),
        ("krenn", {"servo_time_constant_s": 0.007}),
        ("qi_lead", {"transport_delay_s": 0.005}),
        ("qi_lead", {"transport_delay_s": 0.003}),
        ("smith_force", {"stiffness": "prior", "stiffness_prior_N_per_m": 56_000.0}),
        ("smith_force", {"stiffness": "prior", "stiffness_prior_N_per_m": 84_000.0}),
    ],
)
def test_rival_with_its_estimates_off_still_beats_none(name, off, wall_truth):
    """Estimates that default to datasheet values are also tested wrong,
    delays by ±1 ms, a stiffness by ±20 % (of the true 70 N/mm)."""
    sc, truth = wall_truth
    kw = {f"compensation.{name}.{k}": v for k, v in off.items()}
    res = spacehil.run(sc, name, truth=truth, **kw)
    assert res.summary["status"] == "ok"
    assert _max_cov_error(res, 3) < 0.25 * _max_cov_error(spacehil.run(sc, "none", truth=truth), 3)


def test_rivals_write_their_own_columns_where_the_log_has_them():
    """Each rival's own column (spacehil.logcols.STRATEGY_COLUMNS) is written
    every tick of its runs, finite, and NaN in the runs of other strategies;
    the tank logs its level, the wave its channel energy, as in E_obs_J."""
    from spacehil.compensation import get_strategy

    other = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", truth=False, duration_s=1.0)
    for n in RIVALS:
        col = get_strategy(n).log_columns[0].name
        s = spacehil.run(SCENARIOS / "virtual_wall.toml", n, truth=False, duration_s=3.0).series
        assert np.all(np.isfinite(s[col])), n
        assert np.all(np.isnan(other.series[col])), f"{col} should be NaN for paper"
        if n in ("tank", "wave"):
            np.testing.assert_array_equal(s[col], s["E_obs_J"])
