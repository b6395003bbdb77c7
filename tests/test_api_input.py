"""Bad input to the Python API: a ConfigError naming the argument or the field, before a tick."""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import pytest

import spacehil
import spacehil.compare
import spacehil.hw.emulator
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


def test_a_bad_plug_in_is_refused_before_it_is_registered(tmp_path):
    """In a child process (a registration is for the process's life): each bad strategy is
    refused naming what is wrong, and ``none`` still runs afterwards."""
    import subprocess
    import sys

    script = tmp_path / "bad_plugins.py"
    script.write_text(f"""
import dataclasses, sys
sys.path.insert(0, {str(ROOT / "tests")!r})
import spacehil
from spacehil.compensation import register_strategy
from plugin_toy import TOY
bad = [
    (dict(name="toy2", code=121, step=None), "step must be callable"),
    (dict(name="toy3", code=100.5), "code must be a whole number"),
    (dict(name="toy4", code=122, config=int), "config must be a spacehil.schema.SectionModel"),
    (dict(name="toy5", code=123, build=5), "build must be callable"),
]
for changes, why in bad:
    try:
        register_strategy(dataclasses.replace(TOY, **changes))
    except ValueError as exc:
        assert why in str(exc), (why, str(exc))
    else:
        raise SystemExit(f"accepted: {{changes}}")
try:
    register_strategy("toy")
except ValueError as exc:
    assert "expected a Strategy, got str" in str(exc), str(exc)
res = spacehil.run({str(VW)!r}, "none", duration_s=0.2, truth=False)
print("none ran", res.summary["ticks"])

def broken(sc, section):
    raise KeyError("gain")

register_strategy(dataclasses.replace(TOY, name="toy6", code=124, build=broken))
try:
    spacehil.run({str(VW)!r}, "none", duration_s=0.2, truth=False)
except spacehil.errors.ConfigError as exc:
    assert "strategy 'toy6': its build/init raised KeyError" in str(exc), str(exc)
    print("named the plug-in")
""")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          timeout=300)  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "none ran 200" in proc.stdout and "named the plug-in" in proc.stdout


def test_run_hil_and_the_drivers_name_a_bad_argument(tmp_path):
    from spacehil.rt.runner import run_hil
    from spacehil.rt.simdriver import SimDriver

    for kw, msg in [
        ({"duration_s": math.nan}, r"^duration_s: must be a finite number of at least one tick"),
        ({"duration_s": 0.0}, r"^duration_s: must be a finite number of at least one tick"),
        ({"duration_s": 1e12}, r"^duration_s: 1e\+12 s is too many ticks"),
        ({"flush_s": -1.0}, r"^flush_s: must be a finite number >= 0"),
        ({"spin_margin_us": math.nan}, r"^spin_margin_us: must be a finite number >= 0"),
        ({"limits": 5}, r"^limits: expected a MonitorLimits or a dict"),
        ({"limits": {"bogus": 1}}, r"^limits: unknown \['bogus'\]"),
        ({"fifo_priority": 500}, r"^fifo_priority: must be a whole number in 1..99"),
        ({"cpu": "x"}, r"^cpu: must be a whole number in -1..4096 \(-1: no pinning\)"),
        ({"cpu": -2}, r"^cpu: must be a whole number in -1..4096"),
        ({"driver": object()}, r"^driver: object is not a driver \(it lacks pacing"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            run_hil(VW, **{"driver": None, "out_dir": tmp_path / "hil", **kw})
    assert not (tmp_path / "hil").exists()
    with pytest.raises(ConfigError, match=r"^cycle_s: must be a finite number > 0, got nan"):
        SimDriver(VW, cycle_s=math.nan)
    with pytest.raises(ConfigError, match=r"^cycle_s: must be a finite number > 0, got inf"):
        spacehil.hw.emulator.RigEmulator(VW, cycle_s=math.inf)


def test_the_log_argument_of_run_names_what_is_wrong(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    for log, msg in [("MEMORY", r"'memory' or 'none' \(lower case\)"), ("", r"'memory' or 'none'"),
                     (tmp_path, r"is a folder; a Parquet file's path"),
                     (afile / "x.parquet", r"lies inside .*afile, a file")]:  # fmt: skip
        with pytest.raises(ConfigError, match=rf"^log: .*{msg}"):
            spacehil.run(VW, duration_s=0.1, truth=False, log=log)
    assert not (tmp_path / "MEMORY").exists()


def test_load_result_names_a_damaged_result(tmp_path):
    from spacehil.results import load_result

    good = tmp_path / "good"
    spacehil.run(VW, duration_s=0.1, truth=False).save(good, plots=False)
    assert load_result(good).summary["ticks"] == 100
    with pytest.raises(ConfigError, match=r"no such result folder"):
        load_result(tmp_path / "nope")
    with pytest.raises(ConfigError, match=r"is a file, not a result folder"):
        load_result(good / "summary.json")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match=r"not a result folder \(no summary.json\)"):
        load_result(tmp_path / "empty")
    damages = [
        ("summary.json", b'{"ticks": 1', r"summary.json: not valid JSON"),
        ("summary.json", b"\xff\xfe", r"summary.json: not valid JSON"),
        ("summary.json", b"[1, 2]", r"not a run's summary \(a list\)"),
        ("timeseries.parquet", b"junk", r"not a readable Parquet file"),
    ]
    for i, (name, content, msg) in enumerate(damages):
        bad = tmp_path / f"bad_{i}"
        shutil.copytree(good, bad)
        (bad / name).write_bytes(content)
        with pytest.raises(ConfigError, match=msg):
            load_result(bad)


def test_sweep_keywords_and_a_step_axis_are_checked_before_anything_runs(tmp_path):
    from spacehil.sweep import load_sweep, sweep

    spec = {"base": str(VW), "axes": {"strategy": ["none"]}, "set": {"duration_s": 0.2}}
    for kw, msg in [
        ({"batch_size": -1}, r"^batch_size: must be a whole number >= 1"),
        ({"workers": 2.5}, r"^workers: must be a whole number >= 1"),
        ({"workers": 0}, r"^workers: must be a whole number >= 1"),
        ({"progress": "x"}, r"^progress: must be True, False or a callable"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            sweep(spec, tmp_path / "sw", **kw)
    assert not (tmp_path / "sw").exists()
    tiny = {"base": str(VW), "axes": {"robot.transport_delay_s": {"from": 0.0, "to": 0.01,
                                                                  "step": 1e-12}}}  # fmt: skip
    with pytest.raises(ConfigError, match=r"step: 1e-12 gives more than 100000 values"):
        load_sweep(tiny)


def test_a_damaged_sweep_manifest_beside_results_is_not_overwritten(tmp_path):
    from spacehil.sweep import read_sweep, sweep

    spec = {"base": str(VW), "axes": {"strategy": ["none"]}, "set": {"duration_s": 0.2}}
    out = tmp_path / "sw"
    sweep(spec, out)
    (out / "sweep.json").write_text("{ not json")
    with pytest.raises(ConfigError, match=r"sweep.json: not valid JSON .*beside results"):
        sweep(spec, out)
    assert (out / "sweep.json").read_text() == "{ not json"
    (out / "sweep.json").write_text('{"kind": "spacehil.sweep"}')
    with pytest.raises(ConfigError, match=r"no 'sweep' entry"):
        read_sweep(out)


def test_compare_save_critical_delay_and_the_simdriver_seed_name_a_bad_argument(tmp_path):
    from spacehil.rt.simdriver import SimDriver
    from spacehil.stability import critical_delay

    for bad in (5, [5], ["none", None]):
        with pytest.raises(ConfigError, match=r"^strategies: expected names"):
            spacehil.compare.compare(VW, tmp_path / "c", bad)
    with pytest.raises(ConfigError, match=r"^progress: must be a callable or None"):
        spacehil.compare.compare(VW, tmp_path / "c", "none", progress="x")
    assert not (tmp_path / "c").exists()
    res = spacehil.run(VW, duration_s=0.1, truth=False)
    afile = tmp_path / "afile"
    afile.write_text("")
    for out, msg in [(None, r"expected a folder's path"), (afile, r"is a file, not a folder"),
                     (afile / "sub", r"lies inside .*afile, a file")]:  # fmt: skip
        with pytest.raises(ConfigError, match=rf"^out_dir: .*{msg}"):
            res.save(out)
    assert res.save(tmp_path / "ok", plots=False).is_dir()  # the result was kept to save
    for args, msg in [(("1", 1.0, 1.0), r"^m must be a real number"),
                      ((1.0, None, 1.0), r"^k must be a real number"),
                      ((1e200, 1e200, 1e200), r"the crossing frequency overflows")]:  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            critical_delay(*args)
    for seed in (-1, "x", 1.5):
        with pytest.raises(ConfigError, match=r"^seed: must be a whole number >= 0"):
            SimDriver(VW, seed=seed)


@pytest.mark.parametrize("spell", ["nan", "string"])
def test_a_nan_or_a_string_in_any_numeric_field_of_a_scenario_is_refused(spell):
    """Every number of the scenario (scalars, vectors, tables), one at a time: a NaN,
    or the same number spelled as a string (pydantic's lax mode read it as the number)."""
    sc = spacehil.load_scenario(VW)

    def leaves(model, prefix=""):
        for name in type(model).model_fields:
            v = getattr(model, name)
            if isinstance(v, spacehil.schema.SectionModel):
                yield from leaves(v, f"{prefix}{name}.")
            else:
                yield f"{prefix}{name}", v

    def number(x):
        return isinstance(x, int | float) and not isinstance(x, bool)

    def bad_of(x):
        return math.nan if spell == "nan" else str(x)

    tried, accepted = 0, []
    for path, v in leaves(sc):
        if number(v):
            bad = bad_of(v)
        elif isinstance(v, tuple) and v and all(number(x) for x in v):
            bad = [bad_of(v[0]), *v[1:]]
        elif isinstance(v, tuple) and v and all(isinstance(r, tuple) for r in v):
            bad = [[bad_of(v[0][0]), *v[0][1:]], *map(list, v[1:])]
        else:
            continue
        tried += 1
        try:
            sc.with_updates(**{path: bad})
        except ConfigError as exc:
            assert str(exc).startswith(path), str(exc)
            assert spell == "nan" or "not a string" in str(exc), str(exc)
        else:
            accepted.append(path)
    assert tried >= 100 and accepted == []


def test_the_rig_emulator_names_a_bad_argument():
    from spacehil.hw.emulator import RigEmulator

    for kw, msg in [
        ({"netft_rate_hz": "1000"}, r"^netft_rate_hz: must be a number"),
        ({"timeout_cycles": 0}, r"^timeout_cycles: must be a whole number >= 1, got 0"),
        ({"timeout_cycles": "x"}, r"^timeout_cycles: must be a whole number >= 1"),
        ({"ipoc0": -5}, r"^ipoc0: must be a whole number >= 0"),
        ({"seed": "x"}, r"^seed: must be a whole number >= 0"),
        ({"faults": 5}, r"^faults: expected a FaultsConfig or a list of Fault"),
        ({"rsi": 5}, r"^rsi: expected an RsiConfig"),
        ({"calibration": 5}, r"^calibration: expected a NetFtCalibration"),
    ]:
        with pytest.raises(ConfigError, match=msg):
            RigEmulator(VW, **kw)
