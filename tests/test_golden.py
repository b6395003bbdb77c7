"""The physics did not change: the four strategies of cd1476c reproduce its golden summaries.

The files in ``tests/golden/`` were captured by ``tests/golden/make_golden.py``
at commit cd1476c, before the redesign of issue 10 (boundary records,
strategies as plug-ins). Each holds the collisions of one scenario and
strategy (CoV, CoF, peak force, ...), the counters, the identification and
energy summaries, and a sample of the time series. A run of today's code must
give them back to 1e-9 relative (the issue's bound; in practice they are
bit-identical).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from scriptutil import load_script

HERE = Path(__file__).parent
GOLDEN = HERE / "golden"
ROOT = HERE.parent
CASES = sorted(p.stem for p in GOLDEN.glob("*.json"))
RTOL = 1e-9


def _close(a, b, path: str) -> None:
    """Assert that two JSON values agree (numbers to RTOL relative), naming the place."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{path}: keys {sorted(a)} != {sorted(b)}"
        for k in a:
            _close(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: length {len(a)} != {len(b)}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{path}[{i}]")
    elif isinstance(a, bool) or a is None or isinstance(a, str):
        assert a == b, f"{path}: {a!r} != {b!r}"
    else:
        ok = (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=RTOL, abs_tol=1e-300)
        assert ok, f"{path}: {b!r} differs from the golden {a!r} by more than {RTOL:g} relative"


def test_golden_files_cover_every_builtin_strategy_on_both_scenarios():
    assert len(CASES) == 8, CASES
    for scenario in ("virtual_wall", "docking_2p2hz"):
        for strategy in ("none", "lead", "tdpa", "paper"):
            assert f"{scenario}_{strategy}" in CASES


@pytest.mark.parametrize("case", CASES)
def test_run_reproduces_golden_summary(case):
    make_golden = load_script("tests/golden/make_golden.py")
    scenario, strategy = case.rsplit("_", 1)
    golden = json.loads((GOLDEN / f"{case}.json").read_text())
    got = json.loads(json.dumps(make_golden.golden(scenario, strategy)))
    assert len(golden["collisions"]) >= 3, "a golden case needs collisions to mean something"
    _close(golden, got, case)
