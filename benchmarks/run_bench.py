"""Run spacehil's benchmark (the same as ``spacehil bench``) and optionally keep its JSON.

    python benchmarks/run_bench.py [--quick] [--memory] [--out results.json]

Everything is measured by :func:`spacehil.bench.run_bench`; this script only
prints the table and writes the JSON file.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from rich.console import Console

from spacehil.bench import print_bench, run_bench


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions (CI)")
    parser.add_argument("--memory", action="store_true", help="also the 1-hour memory run")
    parser.add_argument("--out", type=Path, help="write the JSON result to this file")
    args = parser.parse_args(argv)
    err = Console(stderr=True)
    result = run_bench(
        quick=args.quick, memory=args.memory, progress=lambda m: err.print(f"[dim]{m}[/dim]")
    )
    print_bench(result, Console())
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
