"""One strategy's fidelity cells over noise seeds, optionally against a variant of it.

Run from the repository root, e.g. ``python docs/seed_spread.py --seeds 12``
(the README's seed medians), or ``--ab
compensation.hifi.contact_prediction=false`` to set a variant beside each
seed. A cell of the README's fidelity tables
is one draw of the sensor's noise (each scenario's own ``seed``); this prints,
per scenario and delay, the median and the mean of ``max_abs_cov_error`` over
seeds 1..N (or ``--first-seed S``: S..S+N-1), each cell run as
:func:`fidelity_table.cell` runs it. With
``--ab KEY=VALUE`` every seed also runs with that setting (a TOML value:
``false``, ``0.003``, ``"reset"``), and the line adds the variant's median and
mean and in how many seeds the strategy as configured is lower.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import tomllib
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from fidelity_table import DELAYS, SCENARIOS, cell  # noqa: E402


def max_error(scenario: str, strategy: str, seed: int, delay: float, updates: dict) -> float:
    """``max_abs_cov_error`` of one run (a fault's partial run counts as it stands)."""
    figures, _ = cell(scenario, strategy, delay, True, seed=seed, **updates)
    value = figures["max_abs_cov_error"]
    return float("nan") if value is None else value


def _setting(text: str) -> dict:
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise SystemExit(f"--ab: expected KEY=VALUE, got {text!r}")
    return {key: tomllib.loads(f"v = {value}")["v"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="hifi")
    ap.add_argument("--seeds", type=int, default=12, help="seeds 1..N")
    ap.add_argument("--first-seed", type=int, default=1,
                    help="start there instead: seeds S..S+N-1 (a held-out set)")  # fmt: skip
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--delays", default=",".join(f"{d:g}" for d in DELAYS),
                    help="robot.transport_delay_s values [s]")  # fmt: skip
    ap.add_argument("--ab", help="KEY=VALUE: also run every seed with this setting")
    ap.add_argument("--out", help="write the per-seed figures to this JSON file")
    args = ap.parse_args()
    variant = _setting(args.ab) if args.ab else None
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    t0 = time.perf_counter()
    table: dict = {}
    for sc in args.scenarios.split(","):
        for delay in (float(d) for d in args.delays.split(",")):
            a = [max_error(sc, args.strategy, s, delay, {}) for s in seeds]
            line = f"{sc:17s} {delay * 1e3:4g} ms  median {statistics.median(a):.4f}  " \
                   f"mean {statistics.fmean(a):.4f}"  # fmt: skip
            cell = {"seeds": list(seeds), "max_abs_cov_error": a}
            if variant:
                b = [max_error(sc, args.strategy, s, delay, variant) for s in seeds]
                lower = sum(x < y for x, y in zip(a, b, strict=True))
                line += (f"  | {args.ab}: median {statistics.median(b):.4f}  mean "
                         f"{statistics.fmean(b):.4f}  as configured lower in "
                         f"{lower} of {len(a)}")  # fmt: skip
                cell["variant"] = b
            print(line, flush=True)
            table.setdefault(sc, {})[f"{delay:g}"] = cell
    print(f"{time.perf_counter() - t0:.0f} s")
    if args.out:
        Path(args.out).write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
