"""Bad input to the Python API: a ConfigError naming the argument or the field, before a tick."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import spacehil
import spacehil.compare
import spacehil.schema
import spacehil.sweep
from spacehil.config import Scenario
from spacehil.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
VW = ROOT / "scenarios" / "virtual_wall.toml"


def _vector_fields(model, prefix=""):
    """Every 3-vector field of the scenario's sections, by dotted path."""
    out = []
    for name, f in type(model).model_fields.items():
        value = getattr(model, name)
        if isinstance(value, spacehil.schema.SectionModel):
            out += _vector_fields(value, f"{prefix}{name}.")
        elif f.annotation == spacehil.schema.Vec3:
            out.append(f"{prefix}{name}")
    return out


def test_a_nan_or_inf_in_any_vector_field_is_refused_naming_the_element():
    sc = spacehil.load_scenario(VW)
    fields = _vector_fields(sc)
    assert len(fields) >= 15 and "contact.center_m" in fields and "sensor.bias_force_N" in fields
    for path in fields:
        for bad in (math.nan, math.inf):
            with pytest.raises(ConfigError, match=rf"^{path}\.1: Input should be a finite number"):
                sc.with_updates(**{path: [0.0, bad, 0.0]})


def test_a_run_shorter_than_one_tick_and_a_nan_sample_time_are_refused():
    sc = spacehil.load_scenario(VW)
    with pytest.raises(ConfigError, match=r"duration_s = 0.0004 s is less than one tick"):
        sc.with_updates(duration_s=0.0004)
    with pytest.raises(ConfigError, match=r"^sample_time_s: Input should be a finite number"):
        sc.with_updates(sample_time_s=math.nan)


@pytest.mark.parametrize("bad", [{"name": "x"}, None, 5])
def test_a_scenario_that_is_neither_a_path_nor_a_scenario_is_named(bad, tmp_path):
    with pytest.raises(ConfigError, match=r"^scenario: expected a Scenario or the path"):
        spacehil.run(bad)
    with pytest.raises(ConfigError, match=r"^scenario: expected a Scenario or the path"):
        spacehil.compare.compare(bad, tmp_path / "c")
    assert not (tmp_path / "c").exists()
    with pytest.raises(ConfigError, match=r"^path: expected the path of a TOML scenario file"):
        spacehil.load_scenario(bad)
    with pytest.raises(ConfigError, match=r"^sweep: expected a SweepSpec, a dict or the path"):
        spacehil.sweep.load_sweep(bad if bad is not None and not isinstance(bad, dict) else 5.0)


def test_load_scenario_of_a_scenario_says_it_needs_no_loading():
    sc = spacehil.load_scenario(VW)
    assert isinstance(sc, Scenario)
    with pytest.raises(ConfigError, match=r"a Scenario needs no loading"):
        spacehil.load_scenario(sc)


def test_the_truth_argument_is_a_bool_or_a_ground_truth_of_the_runs_length():
    short = spacehil.run(VW, duration_s=0.1)
    assert len(short.truth.t_s) == 100
    for bad in ("no", [1], 1):
        with pytest.raises(ConfigError, match=r"^truth: expected True, False or a TruthResult"):
            spacehil.run(VW, duration_s=0.1, truth=bad)
    with pytest.raises(ConfigError, match=r"^truth: a ground truth of 100 ticks for a run of 500"):
        spacehil.run(VW, duration_s=0.5, truth=short.truth)
    again = spacehil.run(VW, duration_s=0.1, strategy="paper", truth=short.truth)
    assert again.truth is short.truth  # the same scenario's: reused as it is
