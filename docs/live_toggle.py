"""Does a connected browser disturb the loop? One real-time run, the page open and not, alternated.

Run from the repository root::

    python docs/live_toggle.py [--duration 120] [--period 4] [--settle 0.5] [--json OUT]
                               [--browser-cpus 0] [--replay-cpus 0]

One run of ``spacehil hil scenarios/virtual_wall.toml --strategy paper --live
--port 0 --max-age-ticks 1000`` (the simulated testbed, clock-paced at 1 kHz,
SCHED_FIFO on CPU 1 of 2; the age limit so that a VM stall does not end it).
Headless Chromium (in a thread of this process) switches every ``--period``
seconds between the live page (connected, receiving its updates, drawing)
and ``about:blank`` (idle, the page's updates stopped). Meanwhile this
process replays the bench's recording through ``controller_tick`` in
batches of 2,000 ticks (:func:`spacehil.bench.controller.time_controller_ticks`).

Every cycle of the run's log (``rt_recv_ns``, ``rt_latency_ns``,
``rt_lateness_ns``) and every batch of replayed ticks is given to the phase it
lies in, dropping the first ``--settle`` seconds after each switch. Because
the phases alternate within one run, a drift of the machine touches both
alike, unlike separate runs (which spread by about 30 % here). Printed: the
figures of each phase and their ratio, page / idle; and the idle phases'
first half against their second half, which shows how far the machine
drifted within the run (the alternation cancels such a drift); and the
paired ratios: the median over adjacent phase pairs of each phase's
percentile against the one before it. Unpinned, the browser and the replay
also run on the loop's CPU between its ticks (reply p50 page / idle
1.02-1.39 in eleven runs here); with ``--browser-cpus 0 --replay-cpus 0``
the loop has CPU 1 to itself (0.954-1.040 in nine runs). Repeat the run.

The loop's own work for the page (the stop flag before the reply, the ring
publish after it) is the same in both phases: this measures the browser and
the page's updates, not the ``--live`` option (``docs/live_overhead.py``
compares runs with and without it).
"""

from __future__ import annotations

import argparse
import bisect
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from live_overhead import CHROMIUM_ARGS, start_run  # noqa: E402 - the sibling script's

PAGE, IDLE = "page", "idle"


def _browser(url, period_s, chromium, switches, stop, cpus=None):
    """Alternate the page and about:blank every ``period_s`` until ``stop``; log the switches.

    ``cpus``: pin this thread first, so that Playwright's driver and the
    browser it starts (its children) inherit that affinity.
    """
    from playwright.sync_api import sync_playwright

    if cpus:
        os.sched_setaffinity(0, cpus)  # 0: this thread (Linux)
    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS, headless=True)
        page = b.new_page(viewport={"width": 1500, "height": 860})
        state = IDLE
        while not stop.is_set():
            state = PAGE if state == IDLE else IDLE
            switches.append((time.perf_counter_ns(), state))
            try:
                page.goto(url if state == PAGE else "about:blank", timeout=10_000)
            except Exception:  # noqa: BLE001 - the run ended under it
                break
            stop.wait(period_s)
        b.close()


def _phase(t_ns, switches, settle_ns):
    """The phase of each time (None: before the first switch or within ``settle_ns`` of one)."""
    ts = [s[0] for s in switches]
    out = []
    for t in np.asarray(t_ns).tolist():
        k = bisect.bisect_right(ts, t) - 1
        out.append(None if k < 0 or t - ts[k] < settle_ns else switches[k][1])
    return np.array(out, dtype=object)


def _figures(lat_ns, late_ns, tick_ns) -> dict:
    return {
        "reply_p50_us": float(np.percentile(lat_ns, 50)) * 1e-3,
        "reply_p99_us": float(np.percentile(lat_ns, 99)) * 1e-3,
        "reply_p999_us": float(np.percentile(lat_ns, 99.9)) * 1e-3,
        "late_p99_us": float(np.percentile(late_ns, 99)) * 1e-3,
        "late_p999_us": float(np.percentile(late_ns, 99.9)) * 1e-3,
        "tick_median_us": float(np.median(tick_ns)) * 1e-3 if tick_ns.size else float("nan"),
        "tick_p99_us": float(np.percentile(tick_ns, 99)) * 1e-3 if tick_ns.size else float("nan"),
        "cycles": int(lat_ns.size),
        "ticks": int(tick_ns.size),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=120.0)
    ap.add_argument("--period", type=float, default=4.0, help="seconds per phase")
    ap.add_argument("--settle", type=float, default=0.5, help="seconds dropped after a switch")
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--json", default=None)
    ap.add_argument("--browser-cpus", default=None, help="pin the browser to these CPUs, e.g. 0")
    ap.add_argument("--replay-cpus", default=None, help="pin the tick replay to these CPUs, e.g. 0")
    a = ap.parse_args()
    cpus = lambda v: {int(c) for c in v.split(",")} if v else None  # noqa: E731
    from spacehil.bench.controller import record_measurements, time_controller_ticks
    from spacehil.rt.log import read_log
    from spacehil.rt.timing import calibrate_counter

    rec = record_measurements(duration_s=5.0)
    cal = calibrate_counter()
    out = Path(tempfile.mkdtemp(prefix="live_toggle_"))
    cmd = [sys.executable, "-m", "spacehil.cli", "hil", "scenarios/virtual_wall.toml",
           "--strategy", "paper", "--max-age-ticks", "1000", "--set",
           f"duration_s={a.duration}", "--out", str(out), "--live", "--port", "0"]  # fmt: skip
    p, found = start_run(cmd)
    if "url" not in found:
        p.kill()
        raise RuntimeError("the run serves no live page")
    switches: list = []
    stop = threading.Event()
    args = (found["url"], a.period, a.chromium, switches, stop, cpus(a.browser_cpus))
    th = threading.Thread(target=_browser, args=args, daemon=True)
    th.start()
    if a.replay_cpus:
        os.sched_setaffinity(0, cpus(a.replay_cpus))  # this (the main) thread
    batches = []  # (t_start, t_end, ns per tick)
    while p.poll() is None:
        t0 = time.perf_counter_ns()
        ns = time_controller_ticks(rec, passes=1, calibration=cal, ticks=2000).ns
        batches.append((t0, time.perf_counter_ns(), ns))
    stop.set()
    th.join(30)
    p.wait(60)
    c = read_log(out).columns
    first = c["rt_tick_in_cycle"] == 0
    t_recv = c["rt_recv_ns"][first].astype(np.int64)
    lat = c["rt_latency_ns"][first].astype(np.float64)
    late = c["rt_lateness_ns"][first].astype(np.float64)
    settle = int(a.settle * 1e9)
    ph = _phase(t_recv, switches, settle)
    b_start = _phase([b[0] for b in batches], switches, settle)
    b_end = _phase([b[1] for b in batches], switches, 0)
    # a batch counts where it starts and ends in the same phase, with no switch between
    ts = [s[0] for s in switches]
    same = [bisect.bisect_right(ts, b[0]) == bisect.bisect_right(ts, b[1]) for b in batches]

    def ticks_of(state, keep=None):
        sel = [b[2] for b, s0, s1, ok in zip(batches, b_start, b_end, same, strict=True)
               if ok and s0 == state and s1 == state and (keep is None or keep(b[0]))]  # fmt: skip
        return np.concatenate(sel) if sel else np.zeros(0)

    res = {}
    for state in (PAGE, IDLE):
        m = ph == state
        res[state] = _figures(lat[m], late[m], ticks_of(state))
    # the noise level: idle phases of the first half against those of the second
    idle = np.flatnonzero(ph == IDLE)
    mid = t_recv[idle[len(idle) // 2]] if idle.size else 0
    h1, h2 = idle[t_recv[idle] < mid], idle[t_recv[idle] >= mid]
    res["idle_1st_half"] = _figures(lat[h1], late[h1], ticks_of(IDLE, lambda t: t < mid))
    res["idle_2nd_half"] = _figures(lat[h2], late[h2], ticks_of(IDLE, lambda t: t >= mid))
    # paired: each phase against the phase before it (idle->page and page->idle), the
    # median of those ratios (a stall or a drift moves single pairs, not their median)
    k_ph = np.array([bisect.bisect_right(ts, t) - 1 for t in t_recv.tolist()])
    ratios: dict = {"reply_p50_us": [], "reply_p99_us": [], "reply_p999_us": []}
    q = {"reply_p50_us": 50, "reply_p99_us": 99, "reply_p999_us": 99.9}
    for j in range(1, len(switches)):
        a_m = (k_ph == j - 1) & (ph != None)  # noqa: E711 - an object array
        b_m = (k_ph == j) & (ph != None)  # noqa: E711
        if a_m.sum() < 1000 or b_m.sum() < 1000:
            continue
        pg, il = (b_m, a_m) if switches[j][1] == PAGE else (a_m, b_m)
        for key, pct in q.items():
            ratios[key].append(float(np.percentile(lat[pg], pct) / np.percentile(lat[il], pct)))
    res["paired"] = {k: float(np.median(v)) if v else float("nan") for k, v in ratios.items()}
    res["paired"]["pairs"] = len(ratios["reply_p50_us"])
    s = json.loads((out / "summary.json").read_text())
    res["run"] = {"status": s["status"], "ticks": s["ticks"], "switches": len(switches),
                  "out": str(out)}  # fmt: skip
    keys = [k for k in res[PAGE] if k not in ("cycles", "ticks")]
    print(f"one run of {s['ticks']} ticks ({s['status']}), {len(switches)} switches; "
          f"cycles page {res[PAGE]['cycles']}, idle {res[IDLE]['cycles']}")  # fmt: skip
    print(f"{'':18s} {'idle':>9s} {'page':>9s} {'page/idle':>10s}   {'idle 1st/2nd half':>18s}")
    for k in keys:
        i, g = res[IDLE][k], res[PAGE][k]
        h = res["idle_1st_half"][k] / res["idle_2nd_half"][k]
        print(f"{k:18s} {i:9.2f} {g:9.2f} {g / i:10.3f}   {h:18.3f}")
    pr = res["paired"]
    print(f"paired (median of {pr['pairs']} adjacent-phase ratios, page/idle): "
          f"p50 {pr['reply_p50_us']:.3f}, p99 {pr['reply_p99_us']:.3f}, "
          f"p99.9 {pr['reply_p999_us']:.3f}")  # fmt: skip
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
