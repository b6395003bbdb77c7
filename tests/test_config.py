"""Scenario validation: bad files fail before the first tick, naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from spacehil.config import Scenario, load_scenario, scenario_from_dict
from spacehil.errors import ConfigError

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _is_sweep_file(path: Path) -> bool:
    """A sweep file (spacehil.sweep) names a base scenario; it is not a scenario itself."""
    import tomllib

    return "base" in tomllib.loads(path.read_text())


SCENARIO_FILES = [p for p in sorted(SCENARIOS.glob("*.toml")) if not _is_sweep_file(p)]


@pytest.mark.parametrize("path", SCENARIO_FILES, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    sc = load_scenario(path)
    assert sc.name == path.stem
    assert sc.n_ticks == round(sc.duration_s / sc.sample_time_s)


def test_paper_parameters_in_shipped_scenarios():
    vw = load_scenario(SCENARIOS / "virtual_wall.toml")
    assert vw.servicer.mass_kg == 300.0 and vw.target.mass_kg == 4000.0
    assert vw.contact.stiffness_N_per_m == 70_000.0  # 70 N/mm, paper §4.1
    assert vw.contact.damping_Ns_per_m == 100.0  # 0.1 Ns/mm
    assert vw.servicer.inertia[0, 0] == 98.0 and vw.target.inertia[2, 2] == 3684.0
    dk = load_scenario(SCENARIOS / "docking_2p2hz.toml")
    assert dk.servicer.mass_kg == 450.0 and dk.contact.model == "docking"
    assert dk.contact.gap_m == 0.040


@pytest.mark.parametrize(
    "data,field,reason",
    [
        ({"servicer": {"mass_kg": -3.0}}, "servicer.mass_kg", "must be > 0, got -3.0"),
        ({"target": {"mass_kg": 0}}, "target.mass_kg", "must be > 0"),
        (
            {"servicer": {"inertia_kg_m2": [[1, 0, 0], [0, -2, 0], [0, 0, 1]]}},
            "servicer.inertia_kg_m2",
            "positive definite",
        ),
        (
            {"target": {"inertia_kg_m2": [[1, 2, 0], [0, 1, 0], [0, 0, 1]]}},
            "target.inertia_kg_m2",
            "symmetric",
        ),
        ({"robot": {"transport_delay_s": -0.004}}, "robot.transport_delay_s", "must be >= 0"),
        ({"sensor": {"time_constant_s": -1.0}}, "sensor.time_constant_s", "must be >= 0"),
        ({"contact": {"stiffnes_N_per_m": 1.0}}, "contact.stiffnes_N_per_m", "unknown field"),
        ({"colour": "red"}, "colour", "unknown field"),
        ({"strategy": "magic"}, "strategy", "not a known strategy (known: none, "),
        ({"strategy": "magic"}, "strategy", "hifi"),
        ({"strategy": "magic"}, "strategy", "), got 'magic'"),
        (
            {"detection": {"force_on_N": 2.0, "force_off_N": 5.0}},
            "detection",
            "force_off_N must be < force_on_N",
        ),
        (
            {"initial": {"tool_position_m": [0.5, 0, 0]}},
            "initial.tool_position_m",
            "inside the gap",
        ),
        ({"contact": {"stiffness_N_per_m": float("nan")}}, "contact.stiffness_N_per_m", "finite"),
        (
            {"initial": {"tool_position_m": [-0.14, 0.0]}},
            "initial.tool_position_m: expected 3 values, got [-0.14, 0.0]",
            "",
        ),
        (
            {"initial": {"relative_velocity_mps": [0.02, 0, 0, 0]}},
            "initial.relative_velocity_mps: expected 3 values, got [0.02, 0, 0, 0]",
            "",
        ),
        ({"sensor": {"time_constant_s": 1e308}}, "sensor.time_constant_s", "must be at most"),
        ({"robot": {"servo_time_constant_s": 1e308}}, "robot.servo_time_constant_s", "at most"),
        ({"rail": {"time_constant_s": 2.0**63}}, "rail.time_constant_s", "must be at most"),
        (
            {"sensor": {"noise_channel_scale": [1, 1]}},
            "sensor.noise_channel_scale: expected 6 values",
            "",
        ),
    ],
)
def test_bad_configs_name_the_field(data, field, reason):
    with pytest.raises(ConfigError) as exc:
        scenario_from_dict(data)
    msg = str(exc.value)
    assert field in msg, msg
    assert reason in msg, msg
    assert len(msg.splitlines()) == 1, msg  # one problem, one line


def test_bad_file_message_names_file_and_field(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('name = "bad"\n[servicer]\nmass_kg = -1.0\n')
    with pytest.raises(ConfigError, match=r"bad\.toml: servicer\.mass_kg: must be > 0, got -1\.0"):
        load_scenario(p)
    p.write_text("name = \n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(p)
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "missing.toml")


def test_with_updates_validates_and_rejects_unknown_paths():
    sc = Scenario()
    assert sc.with_updates(**{"robot.transport_delay_s": 0.0}).robot.transport_delay_s == 0.0
    with pytest.raises(ConfigError, match="robot.transport_delay_s: must be >= 0"):
        sc.with_updates(**{"robot.transport_delay_s": -1.0})
    with pytest.raises(ConfigError, match="unknown field 'nope'"):
        sc.with_updates(**{"robot.nope": 1})
