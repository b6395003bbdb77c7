"""Batches: the same summaries as single runs, on all cores."""

from __future__ import annotations

from pathlib import Path

import numpy as np

import spacehil
from spacehil.batch import run_batch

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def _strip(summary: dict) -> dict:
    s = dict(summary)
    s.pop("loop_wall_s")
    return s


def test_batch_gives_exactly_the_single_run_summaries():
    base = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml")
    scenarios = [
        base.with_updates(duration_s=4.0, strategy=st, seed=s, **{"robot.transport_delay_s": delay})
        for st, s, delay in [
            ("paper", 1, 0.004),
            ("tdpa", 2, 0.02),
            ("none", 3, 0.0),
            ("paper", 4, 0.05),
        ]
    ]
    seen = []
    batch = run_batch(scenarios, workers=2, progress=lambda done, total: seen.append((done, total)))
    assert seen[-1] == (4, 4)
    for sc, got in zip(scenarios, batch, strict=True):
        alone = spacehil.run(sc, truth=False, log="none").summary
        assert _strip(got) == _strip(alone), sc.strategy
    covs = [np.array([c["cov"] for c in s["collisions"]]) for s in batch]
    assert len(covs[0]) >= 1 and not np.array_equal(covs[0], covs[3])  # the delay matters


def test_batch_reports_a_fault_without_stopping():
    base = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml")
    bad = base.with_updates(
        duration_s=20.0,
        **{
            "initial.relative_velocity_mps": [0.0, 0.0, 0.4],
            "safety.max_speed_mps": 5.0,
            "contact.gap_m": 1.0,
        },
    )
    good = base.with_updates(duration_s=2.0)
    out = run_batch([bad, good], workers=1)
    assert "fault" in out[0] and out[0]["ticks"] > 0
    assert out[1]["status"] == "ok"


def test_the_first_run_is_detected_by_an_empty_numba_cache(tmp_path):
    """spacehil._compile starts its side process only when the tick loop has no
    valid cache entry: an empty NUMBA_CACHE_DIR is cold, this checkout's cache
    (warm after the tests above ran the loop) is not."""
    import os
    import subprocess
    import sys

    code = "from spacehil._compile import is_cold; print(is_cold())"
    cold = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)},
        capture_output=True,
        text=True,
        check=True,
    )
    assert cold.stdout.strip() == "True"
    # compile (or load) and so cache the loop here, then the same check is warm
    spacehil.run(SCENARIOS / "virtual_wall.toml", truth=False, log="none", duration_s=0.01)
    warm = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert warm.stdout.strip() == "False"
