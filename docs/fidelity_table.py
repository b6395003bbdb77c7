"""Measure the README's fidelity table: max |dCoV| of every strategy, scenario and delay.

Run from the repository root: ``python docs/fidelity_table.py [--out docs/fidelity.json]``.
Each cell is ``summary["fidelity"]["max_abs_cov_error"]`` of ``spacehil.run`` with
``robot.transport_delay_s = X`` set (nothing else: every strategy keeps its own
estimates), the ground truth simulated once per scenario (it does not depend
on the robot's delay), and the run's status (``S`` safety stop, ``F`` fault)
with the number of collisions compared where fewer than the truth has. The
same figures come from ``spacehil compare SCENARIO --strategies ...
--set robot.transport_delay_s=X`` (its ``fidelity.csv``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import spacehil
from spacehil.compensation import strategy_names
from spacehil.errors import RunFault

SCENARIOS = ("virtual_wall", "docking_2p2hz", "offcentre_impact", "oblique_docking",
             "soft_wall", "stiff_wall")  # fmt: skip
DELAYS = (0.0, 0.004, 0.022, 0.042)


def cell(scenario: str, strategy: str, delay: float, truth, **updates) -> tuple[dict, object]:
    """One cell's figures and the run's ground truth (to pass on as ``truth``).

    ``updates`` are further settings (``seed=3``, a dotted path), for the
    scripts that run a cell over noise draws or with a variant.
    """
    path = Path("scenarios") / f"{scenario}.toml"
    try:
        res = spacehil.run(path, strategy, truth=truth, **{"robot.transport_delay_s": delay},
                           **updates)  # fmt: skip
        status = "S" if res.summary["stopped_early"] else ""
    except RunFault as exc:
        res = exc.partial
        status = "F"
    fid = res.summary.get("fidelity") or {}
    return {
        "max_abs_cov_error": fid.get("max_abs_cov_error"),
        "n_compared": fid.get("n_compared"),
        "n_expected": fid.get("n_expected"),
        "status": status,
    }, res.truth


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default="docs/fidelity.json")
    args = ap.parse_args()
    t0 = time.perf_counter()
    table: dict = {}
    for sc in SCENARIOS:
        truth = True
        for delay in DELAYS:
            for st in strategy_names():
                c, tr = cell(sc, st, delay, truth)
                truth = tr if tr is not None else True
                table.setdefault(sc, {}).setdefault(st, {})[f"{delay:g}"] = c
            print(sc, delay, "done", flush=True)
    table["_wall_s"] = time.perf_counter() - t0
    Path(args.out).write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
