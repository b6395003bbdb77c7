"""In how many noise draws is one strategy the lowest of all, cell by cell.

Run from the repository root, e.g. ``python docs/best_over_seeds.py --seeds 12
--workers 2 --out docs/best_over_seeds.json`` (the README's "over noise draws"
table, 30-60 s on 2 cores once compiled; ``--markdown FILE`` prints it from a
written file). The
README's fidelity table is one draw of the sensor noise per cell (each
scenario's own ``seed``); this runs every strategy of every cell
(:func:`fidelity_table.cell`: ``robot.transport_delay_s`` set, nothing else)
with seeds 1..N instead and counts, per cell, the seeds in which ``--strategy``
(default ``hifi``) has the lowest ``max_abs_cov_error`` of all, each strategy
scored as the issue scores it (over the truth's collisions that it reaches;
a run without a figure counts as not lower). For the other seeds it names the
strategy that was lower. The ground truth does not depend on the seed or the
delay: it is simulated once per scenario.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from fidelity_table import DELAYS, SCENARIOS, cell  # noqa: E402

from spacehil.compensation import strategy_names  # noqa: E402


def scenario_cells(scenario: str, seeds: int, strategy: str) -> dict:
    """``{delay: {"lowest": k, "seeds": N, "beaten_by": {rival: count}, "errors": ...}}``."""
    truth = True
    out: dict = {}
    for delay in DELAYS:
        per_seed = []
        for seed in range(1, seeds + 1):
            row = {}
            for st in strategy_names():
                figures, tr = cell(scenario, st, delay, truth, seed=seed)
                value = figures["max_abs_cov_error"]
                row[st] = float("nan") if value is None else float(value)
                truth = tr if tr is not None else truth
            per_seed.append(row)
        beaten = collections.Counter()
        lowest = 0
        for row in per_seed:
            ours = row[strategy]
            lower = [st for st, v in row.items() if st != strategy and not v >= ours]
            # "not v >= ours": a rival's NaN never beats, our NaN is beaten by all
            if lower:
                beaten[min(lower, key=lambda st: row[st] if row[st] == row[st] else 1e300)] += 1
            else:
                lowest += 1
        out[f"{delay:g}"] = {"lowest": lowest, "seeds": seeds, "beaten_by": dict(beaten),
                             "errors": per_seed}  # fmt: skip
        print(f"{scenario:17s} {delay * 1e3:4g} ms  {strategy} lowest in {lowest} of {seeds}"
              + (f"  (lower: {dict(beaten)})" if beaten else ""), flush=True)  # fmt: skip
    return out


def markdown(table: dict) -> str:
    """The README's table: per scenario and delay, in how many seeds the strategy was lowest."""
    lines = [
        f"| scenario | {' | '.join(f'{d * 1e3:g} ms' for d in DELAYS)} |",
        "|---|" + "---|" * len(DELAYS),
    ]
    for sc, cells in table.items():
        row = [f"{c['lowest']}/{c['seeds']}" for c in cells.values()]
        lines.append(f"| `{sc}` | {' | '.join(row)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strategy", default="hifi")
    ap.add_argument("--seeds", type=int, default=12, help="seeds 1..N")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--workers", type=int, default=1, help="scenarios run in parallel")
    ap.add_argument("--out", help="write every seed's figures to this JSON file")
    ap.add_argument("--markdown", metavar="JSON", help="measure nothing: the table of this file")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(Path(args.markdown).read_text())))
        return
    if args.strategy not in strategy_names():
        raise SystemExit(f"--strategy: unknown strategy {args.strategy!r}")
    names = args.scenarios.split(",")
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        results = list(pool.map(scenario_cells, names, [args.seeds] * len(names),
                                [args.strategy] * len(names)))  # fmt: skip
    table = dict(zip(names, results, strict=True))
    print(f"{time.perf_counter() - t0:.0f} s\n")
    print(markdown(table))
    if args.out:
        Path(args.out).write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
