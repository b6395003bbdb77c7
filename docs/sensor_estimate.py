"""Every strategy with its estimate of the sensor's lag wrong: the table SPEC 8 asks for.

Run from the repository root: ``python docs/sensor_estimate.py [--out
docs/sensor_estimate.json]`` (130 runs, a few seconds once compiled);
``--markdown docs/sensor_estimate.json`` prints the README's table from a
measured file.

A strategy's defaults copy the sensor's datasheet lag (``sensor.time_constant_s``,
2 ms in every shipped scenario) into three estimates of its own: the lead's
``compensation.lead.time_constant_s``, the identifier's replica
``compensation.identification.sensor_time_constant_s`` (which lags the measured
kinematics to align them with the measured force) and ``hifi``'s
``compensation.hifi.sensor_lag_s``. Here all three are set to the same wrong
value (the rig's lag stays 2 ms): 1 ms long or short, and 20 % long or short.
Each cell is ``summary["fidelity"]["max_abs_cov_error"]`` at the default
robot delay (4 ms) on ``virtual_wall`` / ``docking_2p2hz``, with the run's
status (``S`` safety stop, ``F`` fault) where it did not go to the end.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from fidelity_table import cell  # noqa: E402

from spacehil.compensation import strategy_names  # noqa: E402

SCENARIOS = ("virtual_wall", "docking_2p2hz")
DATASHEET_S = 0.002  #: the shipped scenarios' sensor.time_constant_s (no sensor delay)
#: the wrong estimates: label -> the lag they all say [s]
VARIANTS = {
    "right": DATASHEET_S,
    "+1 ms": DATASHEET_S + 0.001,
    "-1 ms": DATASHEET_S - 0.001,
    "+20 %": 1.2 * DATASHEET_S,
    "-20 %": 0.8 * DATASHEET_S,
}


def estimates(lag_s: float) -> dict:
    """The three estimates of the sensor's lag, all set to ``lag_s``."""
    return {
        "compensation.lead.time_constant_s": lag_s,
        "compensation.identification.sensor_time_constant_s": lag_s,
        "compensation.hifi.sensor_lag_s": lag_s,
    }


def measure() -> dict:
    """``{scenario: {strategy: {variant: {"max_abs_cov_error", "status"}}}}``."""
    out: dict = {}
    for scenario in SCENARIOS:
        truth = True
        rows: dict = {}
        for st in strategy_names():
            rows[st] = {}
            for label, lag in VARIANTS.items():
                figures, tr = cell(scenario, st, 0.004, truth, **estimates(lag))
                truth = tr if tr is not None else truth
                rows[st][label] = {
                    "max_abs_cov_error": figures["max_abs_cov_error"],
                    "status": figures["status"],
                }
        out[scenario] = rows
        print(f"{scenario} done", flush=True)
    return out


def _value(c: dict) -> str:
    v = c["max_abs_cov_error"]
    if v is None:
        return "-"
    s = f"{v:.2f}" if v >= 1 else f"{v:.4f}"
    return f"{s} {c['status']}" if c["status"] else s


def markdown(table: dict) -> str:
    """The README's table: per strategy and variant, ``virtual_wall / docking_2p2hz``."""
    labels = list(VARIANTS)
    lines = [
        "| strategy | " + " | ".join(f"lag estimate {lb}" for lb in labels) + " |",
        "|---|" + "---|" * len(labels),
    ]
    for st in table[SCENARIOS[0]]:
        cells = [" / ".join(_value(table[sc][st][lb]) for sc in SCENARIOS) for lb in labels]
        lines.append(f"| `{st}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/sensor_estimate.json"))
    ap.add_argument("--markdown", type=Path, help="print the README's table from this file")
    args = ap.parse_args()
    if args.markdown:
        print(markdown(json.loads(args.markdown.read_text())))
        return
    t0 = time.perf_counter()
    table = measure()
    table_out = {**table, "_wall_s": time.perf_counter() - t0}
    args.out.write_text(json.dumps(table_out, indent=1) + "\n")
    print(markdown(table))
    print(f"{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
