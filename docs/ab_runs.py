"""Two source trees, alternated: whole-run throughput of each, in separate processes.

Run from the repository root, with a second tree checked out beside it
(``git worktree add /tmp/base <commit>``)::

    python docs/ab_runs.py --tree new=src --tree base=/tmp/base/src [--reps 3] [--what offline]

Each repetition runs every tree once, in its own process, with its own
numba cache (``/tmp/ab_runs_cache_<name>``; the first repetition of a tree
may compile). ``--what offline``: the median ticks/s of 15 logged 20 s runs
of the bench's scenario (:func:`spacehil.bench.offline.bench_offline`, after
its warm-ups; ``--strategy``, default ``paper``). ``--what batch``:
scenario-ticks/s of three batches of 1,000 runs of 20 s
(:func:`spacehil.bench.offline.bench_batch`, after a batch of 100).
Alternating the trees within one hour cancels most of this VM's drift
from hour to hour, which moves either figure by 10-15 %; compare within one
invocation only.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

CHILD = {
    "offline": (
        "import json; from spacehil.bench.offline import bench_offline; "
        "r = bench_offline(runs=15, strategy={strategy!r}); "
        "print(json.dumps([r['offline_ticks_per_s']]))"
    ),
    "batch": (
        "import json; from spacehil.bench.offline import bench_batch; bench_batch(n=100); "
        "print(json.dumps([bench_batch(n=1000)['batch_scenario_ticks_per_s'] for _ in range(3)]))"
    ),
}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tree", action="append", required=True, help="NAME=PATH of a src folder")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--what", choices=sorted(CHILD), default="offline")
    ap.add_argument("--strategy", default="paper", help="the runs' strategy (--what offline)")
    a = ap.parse_args()
    trees = [t.split("=", 1) for t in a.tree]
    out: dict[str, list[float]] = {name: [] for name, _ in trees}
    for rep in range(a.reps):
        for name, path in trees:
            env = {
                **os.environ,
                "PYTHONPATH": os.path.abspath(path),
                "NUMBA_CACHE_DIR": f"/tmp/ab_runs_cache_{name}",
            }
            r = subprocess.run(
                [sys.executable, "-c", CHILD[a.what].format(strategy=a.strategy)],
                env=env,
                capture_output=True,
                text=True,
                check=True,
            )
            rates = json.loads(r.stdout.strip().splitlines()[-1])
            out[name] += rates
            print(f"rep {rep + 1} {name:10s} " + " ".join(f"{x / 1e6:.2f} M/s" for x in rates))
    print(json.dumps({n: [round(x / 1e6, 3) for x in v] for n, v in out.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
