"""Two strategies' max |dCoV| over noise seeds: how much of a fidelity cell is the noise.

Run from the repository root, e.g. ``python docs/noise_floor.py`` (the
README's soft_wall cell at 22 ms: ``hifi`` against ``tdpn2port``, seeds
1-24). Each seed is ``spacehil.run(scenario, strategy, seed=N,
robot.transport_delay_s=X)`` against its ground truth; printed: per seed the
largest |CoV_n - CoV_n(truth)| over all the collisions each strategy reached
(and how many), and over the first K collisions that both reached, then the
medians and how often the first strategy is lower (over all each reached,
as the fidelity issue scores a cell, and over the first K).
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import spacehil


def errors(scenario: str, strategy: str, seed: int, delay: float) -> list[float]:
    """Signed CoV_n - CoV_n(truth) of one run, over the collisions both have."""
    res = spacehil.run(
        Path("scenarios") / f"{scenario}.toml",
        strategy,
        truth=True,
        seed=seed,
        **{"robot.transport_delay_s": delay},
    )
    truth = res.summary["truth"]["collisions"]
    return [c["cov"] - t["cov"] for c, t in zip(res.summary["collisions"], truth, strict=False)]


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
    print(f"median: {a} {med[0]:.4f}, {b} {med[1]:.4f} (all each reached); first {args.first}: "
          f"{a} {med[2]:.4f}, {b} {med[3]:.4f}; {a} lower in "
          f"{sum(r[0] < r[1] for r in rows)} of {len(rows)} (all each reached), "
          f"{sum(r[2] < r[3] for r in rows)} (first {args.first})")  # fmt: skip


if __name__ == "__main__":
    main()
