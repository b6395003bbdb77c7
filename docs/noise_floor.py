"""Two strategies' max |dCoV| over noise seeds: how much of a fidelity cell is the noise.

Run from the repository root, e.g. ``python docs/noise_floor.py`` (the
README's soft_wall cell at 22 ms: ``hifi`` against ``tdpn2port``, seeds
1-24). Each seed is ``spacehil.run(scenario, strategy, seed=N,
robot.transport_delay_s=X)`` against its ground truth, scored as the fidelity
figures are: over the truth's collisions, a run that has fewer by the
scenario's end carried on until it has them (``spacehil.runner.run_on``).
Printed: per seed the largest |CoV_n - CoV_n(truth)| over the truth's
collisions (and how many each strategy reached), and over the first K
collisions, then the medians and how often the first strategy is lower (over
the truth's collisions, as the fidelity issue scores a cell, and over the
first K).
"""

from __future__ import annotations

import argparse
import math
import statistics
from pathlib import Path

import spacehil


def errors(scenario: str, strategy: str, seed: int, delay: float) -> list[float]:
    """Signed CoV_n - CoV_n(truth) of one run, over the truth's collisions that it has."""
    res = spacehil.run(
        Path("scenarios") / f"{scenario}.toml",
        strategy,
        truth=True,
        seed=seed,
        **{"robot.transport_delay_s": delay},
    )
    n = res.summary["fidelity"]["n_expected"]
    rows = res.summary["comparison"][:n]  # the scored collisions, paired with the truth's
    return [r["cov"] - r["truth_cov"] for r in rows if math.isfinite(r["cov"])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="soft_wall")
    ap.add_argument("--strategies", default="hifi,tdpn2port")
    ap.add_argument("--delay", type=float, default=0.022, help="robot.transport_delay_s [s]")
    ap.add_argument("--seeds", type=int, default=24, help="seeds 1..N")
    ap.add_argument("--first", type=int, default=4, help="K: the first K collisions")
    args = ap.parse_args()
    a, b = args.strategies.split(",")
    rows = []
    print(f"seed  {a}: max (n)  {b}: max (n)  first {args.first}: {a}  {b}")
    for seed in range(1, args.seeds + 1):
        ea = errors(args.scenario, a, seed, args.delay)
        eb = errors(args.scenario, b, seed, args.delay)
        k = min(args.first, len(ea), len(eb))
        row = (
            max(map(abs, ea)),
            max(map(abs, eb)),
            max(map(abs, ea[:k])),
            max(map(abs, eb[:k])),
        )
        rows.append(row)
        print(
            f"{seed:4d}  {row[0]:.4f} ({len(ea)})  {row[1]:.4f} ({len(eb)})  "
            f"{row[2]:.4f}  {row[3]:.4f}"
        )
    med = [statistics.median(r[j] for r in rows) for j in range(4)]
    print(f"median: {a} {med[0]:.4f}, {b} {med[1]:.4f} (the truth's); first {args.first}: "
          f"{a} {med[2]:.4f}, {b} {med[3]:.4f}; {a} lower in "
          f"{sum(r[0] < r[1] for r in rows)} of {len(rows)} (the truth's), "
          f"{sum(r[2] < r[3] for r in rows)} (first {args.first})")  # fmt: skip


if __name__ == "__main__":
    main()
