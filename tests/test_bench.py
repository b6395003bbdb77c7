"""``spacehil bench``: the cycle counter, the per-tick harness, the MuJoCo model,
the flop table and the command's JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
from typer.testing import CliRunner

from spacehil import bench
from spacehil.bench.report import _targets
from spacehil.cli import app
from spacehil.rt.timing import _overhead_samples

REQUIRED_KEYS = {
    "tick_median_us",
    "tick_p999_us",
    "offline_ticks_per_s",
    "mujoco_ratio",
    "batch_scenario_ticks_per_s",
    "flops_per_tick",
    "startup_warm_s",
    "machine",
    "mujoco_steps_per_s",
    "arithmetic_limit_ns_per_tick",
    "peak_scalar_flops_per_s",
    "tick_n",
    "batch_scenarios",
    "versions",
}


def _python(code: str, **env: str) -> str:
    out = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


# ---------------------------------------------------------------- cycle counter
def test_cycle_counter_is_monotonic():
    reads = [bench.read_cycles() for _ in range(2000)]
    assert all(b >= a for a, b in zip(reads, reads[1:], strict=False))
    assert reads[-1] > reads[0]
    # inside a compiled loop too: two back-to-back reads never go backwards
    out = np.full(20_000, -1, dtype=np.int64)
    _overhead_samples(out)
    assert out.min() >= 0
    assert np.median(out) < 2000  # tens of cycles, not a system call


def test_counter_calibration_agrees_with_perf_counter():
    cal = bench.calibrate_counter(0.1, n_overhead=10_000)
    assert cal.source == "llvm.readcyclecounter"
    assert 0.2 < cal.ghz < 10.0
    c0, t0 = bench.read_cycles(), time.perf_counter_ns()
    time.sleep(0.15)
    c1, t1 = bench.read_cycles(), time.perf_counter_ns()
    assert (c1 - c0) * cal.ns_per_cycle == pytest.approx(t1 - t0, rel=0.10)


def test_counter_kernel_is_loaded_from_the_cache():
    code = """
        from spacehil.bench import read_cycles
        read_cycles()
        print(sum(read_cycles.stats.cache_hits.values()))
    """
    _python(code)  # writes the cache if this checkout has none yet
    assert int(_python(code).split()[-1]) >= 1


def test_counter_falls_back_to_perf_counter_without_jit():
    code = """
        from spacehil import bench
        assert not bench.COUNTER_IS_CYCLES
        a = bench.read_cycles()
        b = bench.read_cycles()
        assert b >= a
        cal = bench.calibrate_counter(0.02, n_overhead=100)
        assert cal.source == "perf_counter_ns" and abs(cal.ns_per_cycle - 1.0) < 0.05
        assert bench.peak_scalar_flops(0.005, 1)["peak_scalar_flops_per_s"] > 0
        print("ok")
    """
    assert _python(code, NUMBA_DISABLE_JIT="1").split()[-1] == "ok"


# ---------------------------------------------------------------- per-tick harness
@pytest.fixture(scope="module")
def recording():
    return bench.record_measurements(duration_s=2.0)


def test_recording_is_what_the_controller_was_fed(recording):
    rec = recording
    assert rec.n == 2000
    assert rec.q.shape == rec.qd.shape == (2000, 7) and rec.w.shape == (2000, 6)
    assert np.all(rec.qd[0] == 0.0)
    dt = rec.scenario.sample_time_s
    np.testing.assert_allclose(rec.qd[5], (rec.q[5] - rec.q[4]) / dt)
    assert np.all(np.isfinite(rec.w)) and np.abs(rec.w[:, 0]).max() > 5.0  # it collided


def test_tick_harness_times_every_tick(recording):
    timing = bench.time_controller_ticks(recording, passes=50)
    ns = timing.ns
    assert ns.size >= 100_000
    assert np.all(np.isfinite(ns)) and np.all(ns > 0)
    assert timing.q_cmd_finite
    # the replay computes the recorded run's commands (same controller, same inputs)
    assert timing.max_cmd_deviation < 1e-9
    st = timing.stats()
    assert 0 < st["tick_min_us"] <= st["tick_median_us"] <= st["tick_p999_us"] <= st["tick_max_us"]
    assert st["tick_median_us"] < 1000.0


# ---------------------------------------------------------------- MuJoCo
def test_mujoco_model_really_collides():
    pytest.importorskip("mujoco")
    check = bench.mujoco_validate(steps=1000)
    assert check["npair"] == 1
    assert check["max_ncon"] > 0
    assert 0.3 < check["first_contact_s"] < 0.7  # 10 mm at 20 mm/s
    assert check["relative_velocity_mps"] < 0.0  # it rebounded


# ---------------------------------------------------------------- flop table
def test_flop_table_sums_to_the_reported_flops():
    total = sum(b.flops + bench.LIBM_FLOPS * b.libm for b in bench.FLOP_TABLE)
    assert bench.flops_per_tick() == total
    ctrl = sum(b.total for b in bench.FLOP_TABLE if b.controller)
    assert bench.flops_per_tick("controller") == ctrl < total
    assert bench.flops_per_tick(contact=False) < total
    assert all(b.flops >= 0 and b.libm >= 0 and b.count for b in bench.FLOP_TABLE)
    with pytest.raises(ValueError):
        bench.flops_per_tick("facility")


def test_peak_rate_is_scalar_and_plausible():
    p = bench.peak_scalar_flops(0.05, 2)
    assert not p["peak_vectorised"]
    assert p["peak_scalar_fma_instructions"] >= bench.PEAK_CHAINS
    assert 1e8 < p["peak_scalar_flops_per_s"] < 1e11


def test_memory_run_reports_peak_rss():
    m = bench.bench_memory(duration_s=0.5)
    assert m["memory_1h_ticks"] == 500
    assert 30.0 < m["memory_1h_MB"] < 4000.0
    assert m["memory_1h_parquet_MB"] > 0.0


def test_memory_target_is_500_MB_of_a_MiB_figure():
    # 476 MiB = 499.1 MB passes, 477 MiB = 500.2 MB does not; no run, no verdict
    assert _targets({"memory_1h_MB": 476.0})["memory_1h_MB"]["pass"] is True
    assert _targets({"memory_1h_MB": 477.0})["memory_1h_MB"]["pass"] is False
    assert _targets({})["memory_1h_MB"]["pass"] is None


def test_offline_target_checks_the_mujoco_ratio_only_where_there_is_one():
    alone = _targets({"offline_ticks_per_s": 2e6})["offline_ticks_per_s"]
    assert alone["pass"] is True and "ratio not checked" in alone["target"]
    slower = _targets({"offline_ticks_per_s": 2e6, "mujoco_ratio": 0.9})["offline_ticks_per_s"]
    assert slower["pass"] is False and slower["target"] == "≥ 1e6 /s, > MuJoCo"
    faster = _targets({"offline_ticks_per_s": 2e6, "mujoco_ratio": 3.5})["offline_ticks_per_s"]
    assert faster["pass"] is True


# ---------------------------------------------------------------- the command
def test_bench_command_prints_json_with_every_key():
    result = CliRunner().invoke(app, ["bench", "--json", "--quick"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert REQUIRED_KEYS <= set(data)
    assert data["flops_per_tick"] == bench.flops_per_tick()
    assert sum(row["total"] for row in data["flops_table"]) == data["flops_per_tick"]
    assert data["tick_n"] >= 100_000 and data["tick_median_us"] > 0
    assert data["batch_scenarios"] == 40 and data["batch_ticks"] > 0
    assert data["offline_ticks_per_s"] > 0 and data["startup_warm_s"] > 0
    assert data["machine"]["logical_cores"] >= 1 and data["machine"]["cpu"]
    if data["mujoco_steps_per_s"] is not None:
        expected = data["offline_ticks_per_s"] / data["mujoco_steps_per_s"]
        assert data["mujoco_ratio"] == pytest.approx(expected)
    else:
        assert data["mujoco_ratio"] is None
    assert "spacehil bench" in result.stderr  # the table goes to stderr with --json
