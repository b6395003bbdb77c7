"""Measure the README's fidelity table: max |dCoV| of every strategy, scenario and delay.

Run from the repository root: ``python docs/fidelity_table.py [--out docs/fidelity.json]``;
``--markdown docs/fidelity.json`` prints the README's tables from a measured file;
``--noise-off --out docs/fidelity_noise_off.json`` measures every cell with the
sensor's noise off (each strategy's bias alone), and ``--noise-off --markdown
docs/fidelity_noise_off.json`` prints the README's table of ``hifi`` against
the lowest other strategy from it.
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
#: ``--noise-off``: the settings that leave each strategy's bias alone
NOISE_OFF = {"sensor.noise_force_N": 0.0, "sensor.noise_moment_Nm": 0.0}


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


def _value(c: dict, best: float | None) -> str:
    """One cell as the README prints it: the figure (bold: the column's lowest), S, (k/n)."""
    v = c["max_abs_cov_error"]
    if v is None:
        return "-"
    s = f"{v:.2f}" if v >= 1 else f"{v:.4f}"
    if v == best:
        s = f"**{s}**"
    if c["status"]:
        s += f" {c['status']}"
    k, n = c["n_compared"], c["n_expected"]
    if k is not None and n is not None and k < n:
        s += f" ({k}/{n})"
    return s


def markdown(table: dict, scenario: str) -> str:
    """The README's table of one scenario from a ``fidelity.json`` (strategies x delays)."""
    rows = table[scenario]
    keys = [f"{d:g}" for d in DELAYS]
    best = {}
    for key in keys:
        vals = [r[key]["max_abs_cov_error"] for r in rows.values()]
        vals = [v for v in vals if v is not None]
        best[key] = min(vals) if vals else None
    heads = " | ".join("X = 0" if d == 0 else f"{d * 1000:g} ms" for d in DELAYS)
    lines = [
        f"**{scenario}** (max |ΔCoV|; total robot delay = X + 8 ms servo lag)",
        "",
        f"| strategy | {heads} |",
        "|---" * (len(DELAYS) + 1) + "|",
    ]
    for name, r in rows.items():
        cells = " | ".join(_value(r[key], best[key]) for key in keys)
        lines.append(f"| `{name}` | {cells} |")
    return "\n".join(lines)


def markdown_versus(table: dict, ours: str = "hifi") -> str:
    """One table of all scenarios: ``ours`` against the lowest of the others, cell by cell.

    A cell is ``ours' figure / the lowest other's figure `its name``` (with the
    rival's status and ``(k/n)`` as in :func:`markdown`); for the README's
    table of the biases (``--noise-off``).
    """
    keys = [f"{d:g}" for d in DELAYS]
    heads = " | ".join("X = 0" if d == 0 else f"{d * 1000:g} ms" for d in DELAYS)
    lines = [f"| scenario | {heads} |", "|---" * (len(DELAYS) + 1) + "|"]
    for sc in SCENARIOS:
        cells = []
        for key in keys:
            others = [(r[key]["max_abs_cov_error"], name) for name, r in table[sc].items()
                      if name != ours and r[key]["max_abs_cov_error"] is not None]  # fmt: skip
            v, name = min(others)
            rival = _value(table[sc][name][key], None)
            cells.append(f"{_value(table[sc][ours][key], None)} / {rival} `{name}`")
        lines.append(f"| `{sc}` | {' | '.join(cells)} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--out",
        help="where the measured table goes (default docs/fidelity.json, with --noise-off "
        "docs/fidelity_noise_off.json)",
    )
    ap.add_argument(
        "--noise-off",
        action="store_true",
        help="every cell with the sensor's noise off (force and moment): the biases alone",
    )
    ap.add_argument(
        "--markdown",
        metavar="JSON",
        help="measure nothing: print the README's tables from this fidelity.json",
    )
    args = ap.parse_args()
    if args.markdown:
        table = json.loads(Path(args.markdown).read_text())
        if args.noise_off:
            print(markdown_versus(table))
        else:
            print("\n\n".join(markdown(table, sc) for sc in SCENARIOS))
        return
    t0 = time.perf_counter()
    table: dict = {}
    for sc in SCENARIOS:
        truth = True
        for delay in DELAYS:
            for st in strategy_names():
                c, tr = cell(sc, st, delay, truth, **(NOISE_OFF if args.noise_off else {}))
                truth = tr if tr is not None else True
                table.setdefault(sc, {}).setdefault(st, {})[f"{delay:g}"] = c
            print(sc, delay, "done", flush=True)
    table["_wall_s"] = time.perf_counter() - t0
    out = args.out or ("docs/fidelity_noise_off.json" if args.noise_off else "docs/fidelity.json")
    Path(out).write_text(json.dumps(table, indent=1))


if __name__ == "__main__":
    main()
