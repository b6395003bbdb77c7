"""The whole bench: :func:`run_bench` (one flat dict, the JSON), its targets and its table.

:func:`run_bench` calls every measurement of the bench in turn (the package
docstring lists them), adds the machine (:func:`machine_info`) and checks
the figures against :data:`TARGETS`; :func:`print_bench` prints the result
as a rich table.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numba
import numpy as np

from .. import __version__
from ..rt.timing import calibrate_counter
from .controller import record_measurements, time_controller_ticks
from .flops import FLOP_TABLE, LIBM_FLOPS, flops_per_tick, parallel_fma_scaling, peak_scalar_flops
from .mujoco_ref import _mujoco, bench_mujoco
from .offline import OFFLINE_WARM_UP_RUNS, bench_batch, bench_offline
from .startup import bench_cold_start, bench_memory, bench_startup

__all__ = ["machine_info", "TARGETS", "run_bench", "print_bench"]


def _cpu_times() -> list[int] | None:
    """The aggregate CPU times of ``/proc/stat`` [jiffies] (None where there is none)."""
    try:
        with open("/proc/stat") as f:
            return [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None


def machine_info() -> dict:
    """Describe the machine: CPU, cores, clock, OS and the versions that decide the speed.

    Returns
    -------
    dict
        ``cpu``, ``logical_cores``, ``usable_cores``, ``cpu_mhz``,
        ``cpu_max_mhz``, ``virtualised``, ``os``, ``versions`` and ``jit``.
    """
    import llvmlite

    model, mhz, hypervisor = platform.processor() or platform.machine(), None, False
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key, value = key.strip(), value.strip()
                if key == "model name" and model in (platform.processor(), platform.machine()):
                    model = value
                elif key == "cpu MHz" and mhz is None:
                    mhz = float(value)
                elif key == "flags":
                    hypervisor = hypervisor or "hypervisor" in value.split()
    except OSError:
        pass
    max_mhz = None
    try:
        khz = Path("/sys/devices/system/cpu/cpu0/cpufreq/scaling_max_freq").read_text()
        max_mhz = int(khz) / 1000.0
    except (OSError, ValueError):
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()

    versions = {
        "spacehil": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
    }
    mj = _mujoco()
    versions["mujoco"] = mj.__version__ if mj is not None else None
    return {
        "cpu": model,
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "cpu_mhz": mhz,
        "cpu_max_mhz": max_mhz,
        "virtualised": hypervisor,
        "os": platform.platform(),
        "versions": versions,
        "jit": not numba.config.DISABLE_JIT,
    }


#: (key, comparison, value, label) of every target.
TARGETS: tuple[tuple[str, str, float, str], ...] = (
    ("tick_median_us", "<=", 5.0, "≤ 5 µs"),
    ("tick_p999_us", "<=", 25.0, "≤ 25 µs"),
    ("offline_ticks_per_s", ">=", 1e6, "≥ 1e6 /s, > MuJoCo"),
    ("batch_scenario_ticks_per_s", ">=", 2e6, "≥ 2e6 /s"),
    ("startup_warm_s", "<=", 3.0, "≤ 3 s"),
    ("startup_cold_s", "<=", 30.0, "≤ 30 s"),
    # the target is 500 MB (10^6 bytes); the figure is in MiB
    ("memory_1h_MB", "<=", 500e6 / 2**20, "< 500 MB"),
)


def _targets(r: dict) -> dict:
    """Each target's label, value and pass mark (None where ``r`` lacks the figure)."""
    out = {}
    for key, op, value, label in TARGETS:
        x = r.get(key)
        ok = None if x is None else (x <= value if op == "<=" else x >= value)
        if key == "offline_ticks_per_s":
            if r.get("mujoco_ratio") is None:  # not installed: nothing to be faster than
                label = "≥ 1e6 /s (no MuJoCo: ratio not checked)"
            elif ok is not None:
                ok = ok and r["mujoco_ratio"] > 1.0
        out[key] = {"target": label, "value": x, "pass": ok}
    return out


def run_bench(
    quick: bool = False,
    memory: bool = False,
    scenario: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    cold: bool = False,
    strategy: str = "paper",
) -> dict:
    """Measure everything (the package docstring's list) and return one flat dict (the JSON).

    Parameters
    ----------
    quick : bool
        Fewer repetitions and a small batch (tests, CI).
    memory : bool
        Also the memory of a 1-hour run (slow).
    scenario : str or Path, optional
        Scenario file (default :func:`~spacehil.bench.scenario.default_scenario`).
    progress : callable, optional
        Called with a line of text before each measurement.
    cold : bool
        Also the first run after an install (empty numba cache).
    strategy : str
        The strategy of the controller tick, the offline runs and the batch
        (default ``paper``; the MuJoCo ratio and the targets are read with it).

    Returns
    -------
    dict
        Every figure, the machine, the versions and ``targets`` (each
        target's label, value and pass mark; None where not measured).
    """
    say = progress or (lambda msg: None)
    t_all = time.perf_counter()
    cpu0 = _cpu_times()
    r: dict[str, Any] = {"quick": quick, "strategy": strategy}
    r["machine"] = machine_info()

    say("calibrating the cycle counter")
    cal = calibrate_counter(0.2)
    r["counter"] = {**asdict(cal), "ghz": cal.ghz, "overhead_ns": cal.overhead_ns}

    say(f"controller tick: recording a 20 s virtual_wall run ({strategy})")
    rec = record_measurements(scenario, strategy, 20.0)
    passes = max(5, math.ceil(100_000 / rec.n)) * (1 if quick else 2)
    say(f"controller tick: replaying {passes} x {rec.n} ticks")
    timing = time_controller_ticks(rec, passes, cal)
    r.update(timing.stats())

    runs = 2 if quick else 15
    say(f"offline run: {OFFLINE_WARM_UP_RUNS} + {runs} runs of 20 s")
    r.update(bench_offline(runs, scenario, strategy))

    say("MuJoCo side by side")
    r.update(bench_mujoco(r["offline_ticks"] or 20_000, runs))
    sps = r.get("mujoco_steps_per_s")
    r["mujoco_ratio"] = r["offline_ticks_per_s"] / sps if sps else None

    n_batch, dur_batch = (40, 2.0) if quick else (1000, 20.0)
    say(f"batch: {n_batch} scenarios x {dur_batch:g} s on all cores")
    r.update(bench_batch(n_batch, dur_batch, scenario, strategy))

    say("arithmetic limit: peak scalar FMA rate")
    r.update(peak_scalar_flops(0.1 if quick else 0.2, 3))
    r["machine"].update(parallel_fma_scaling(0.1 if quick else 0.3))
    peak = r["peak_scalar_flops_per_s"]
    f_tick, f_ctrl = flops_per_tick("tick"), flops_per_tick("controller")
    r["flops_per_tick"] = f_tick
    r["flops_per_tick_free_flight"] = flops_per_tick("tick", contact=False)
    r["flops_per_controller_tick"] = f_ctrl
    r["flops_per_controller_tick_free_flight"] = flops_per_tick("controller", contact=False)
    r["libm_flop_equivalent"] = LIBM_FLOPS
    r["peak_flops_per_cycle"] = peak * cal.ns_per_cycle * 1e-9
    r["arithmetic_limit_ns_per_tick"] = f_tick / peak * 1e9
    r["arithmetic_limit_controller_ns"] = f_ctrl / peak * 1e9
    r["actual_over_limit"] = r["offline_ns_per_tick"] / r["arithmetic_limit_ns_per_tick"]
    r["controller_actual_over_limit"] = (
        r["tick_median_us"] * 1e3 / r["arithmetic_limit_controller_ns"]
    )
    r["flops_table"] = [{**asdict(b), "total": b.total} for b in FLOP_TABLE]

    say(f"start-up: `spacehil run` as a subprocess, 1 + {1 if quick else 3} runs")
    r.update(bench_startup(1 if quick else 3, scenario))

    r["startup_cold_s"] = None
    if cold:
        say("first run after an install: `spacehil run` with an empty numba cache")
        r.update(bench_cold_start(scenario))

    r["memory_1h_MB"] = None
    if memory:
        say("memory: a 3600 s run streamed to Parquet, in a subprocess (slow)")
        r.update(bench_memory(3600.0, scenario))
        r["memory_baseline_MB"] = bench_memory(1.0, scenario)["memory_1h_MB"]

    cpu1 = _cpu_times()
    steal = None
    if cpu0 and cpu1 and len(cpu0) > 7:
        d = [b - a for a, b in zip(cpu0, cpu1, strict=False)]
        steal = d[7] / max(sum(d), 1)
    spread = max(r["offline_spread"], _rel_spread(r["tick_pass_medians_us"]))
    r["machine"]["steal_fraction"] = steal
    r["machine"]["offline_spread"] = r["offline_spread"]
    r["machine"]["tick_pass_median_spread"] = _rel_spread(r["tick_pass_medians_us"])
    r["machine"]["noisy"] = bool(spread > 0.10 or (steal or 0.0) > 0.02)
    r["versions"] = r["machine"]["versions"]
    r["targets"] = _targets(r)
    r["bench_wall_s"] = time.perf_counter() - t_all
    return r


def _rel_spread(xs) -> float:
    xs = [x for x in xs if x is not None]
    if not xs:
        return 0.0
    return float((max(xs) - min(xs)) / np.median(xs))


def _si(x: float | None, unit: str = "") -> str:
    if x is None:
        return "-"
    for div, p in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g} {p}{unit}"
    return f"{x:.3g} {unit}".rstrip()


def _mark(ok: bool | None) -> str:
    if ok is None:
        return "-"
    return "[green]pass[/green]" if ok else "[red]FAIL[/red]"


def print_bench(r: dict, console) -> None:
    """Print the rich table of :func:`run_bench`'s result (medians, best, targets).

    Parameters
    ----------
    r : dict
        The result of :func:`run_bench`.
    console : rich.console.Console
        Where to print; below 110 columns the "of" column is left out.
    """
    from rich.markup import escape
    from rich.table import Table

    mc = r["machine"]
    cnt = r["counter"]
    clock = f", {cnt['ghz']:.2f} GHz TSC" if cnt["source"] != "perf_counter_ns" else ""
    console.print(
        f"[bold]machine[/bold]: {mc['cpu']}, {mc['logical_cores']} logical cores "
        f"({mc['usable_cores']} usable){clock}"
        f"{', virtualised' if mc.get('virtualised') else ''}; {mc['os']}"
    )
    v = mc["versions"]
    console.print(
        f"python {v['python']}, numpy {v['numpy']}, numba {v['numba']}, "
        f"llvmlite {v['llvmlite']}, mujoco {v['mujoco'] or 'not installed'}; "
        f"spacehil {v['spacehil']}{' (--quick)' if r.get('quick') else ''}"
    )
    t = r["targets"]
    table = Table(title=f"spacehil bench (strategy {r.get('strategy', 'paper')})", show_lines=False)
    table.add_column("measure", no_wrap=True, min_width=26)
    table.add_column("median", justify="right", no_wrap=True, min_width=6)
    table.add_column("best", justify="right", no_wrap=True, min_width=6)
    table.add_column("target", no_wrap=True)
    wide = console.width >= 110  # else the "of" column (what was measured) is left out
    if wide:
        table.add_column("of", no_wrap=False)

    def target(key: str) -> str:
        return f"{t[key]['target']} {_mark(t[key]['pass'])}"

    def row(label: str, *cells: str) -> None:  # "[µs]" in a label is text, not markup
        table.add_row(escape(label), *(cells if wide else cells[:3]))

    row(
        "controller tick [µs]",
        f"{r['tick_median_us']:.2f}",
        f"{r['tick_min_us']:.2f}",
        target("tick_median_us"),
        f"{r['tick_n']:,} ticks, {r['tick_passes']} passes",
    )
    row(
        "controller tick p99.9 [µs]",
        f"{r['tick_p999_us']:.2f}",
        "",
        target("tick_p999_us"),
        f"p99 {r['tick_p99_us']:.2f}, max {r['tick_max_us']:.0f}",
    )
    row(
        "offline run [ticks/s]",
        _si(r["offline_ticks_per_s"]),
        _si(r["offline_ticks_per_s_best"]),
        target("offline_ticks_per_s"),
        f"{r['offline_runs']} runs x {r['offline_ticks']:,} ticks, logged",
    )
    if r.get("mujoco_steps_per_s") is not None:
        row(
            "MuJoCo mj_step [steps/s]",
            _si(r["mujoco_steps_per_s"]),
            _si(r["mujoco_steps_per_s_best"]),
            "",
            f"{r['mujoco_repeats']} x {r['mujoco_steps']:,} steps, max ncon {r['mujoco_max_ncon']}",
        )
        row(
            "spacehil / MuJoCo",
            f"{r['mujoco_ratio']:.2f}",
            "",
            f"> 1 {_mark(r['mujoco_ratio'] > 1.0)}",
            "offline ticks/s ÷ steps/s",
        )
    else:
        row("MuJoCo mj_step", "-", "", "", escape("not installed (pip install -e '.[bench]')"))
    row(
        "batch [scenario-ticks/s]",
        _si(r["batch_scenario_ticks_per_s"]),
        "",
        target("batch_scenario_ticks_per_s"),
        f"{r['batch_scenarios']:,} x {r['batch_duration_s']:g} s, {r['batch_workers']} workers, "
        f"{r['batch_wall_s']:.1f} s",
    )
    if mc.get("parallel_fma_scaling") is not None:
        row(
            "parallel FMA scaling",
            f"{mc['parallel_fma_scaling']:.2f}",
            "",
            "",
            f"{mc['parallel_workers']} processes ÷ 1 (≈ cores if the cores are real)",
        )
    row(
        "flops per tick",
        f"{r['flops_per_tick']:,}",
        "",
        "",
        f"controller tick {r['flops_per_controller_tick']:,}; libm = "
        f"{r['libm_flop_equivalent']} flop",
    )
    row(
        "peak scalar rate [flop/s]",
        "",
        _si(r["peak_scalar_flops_per_s"]),
        "",
        f"{r['peak_fma_chains']} FMA chains, {r['peak_flops_per_cycle']:.2f} flop/TSC cycle",
    )
    row(
        "arithmetic limit [ns/tick]",
        f"{r['arithmetic_limit_ns_per_tick']:.0f}",
        "",
        "",
        f"controller tick {r['arithmetic_limit_controller_ns']:.0f}",
    )
    row(
        "actual / limit",
        f"{r['actual_over_limit']:.1f}",
        "",
        "",
        f"offline tick; controller tick {r['controller_actual_over_limit']:.1f}",
    )
    row(
        "start-up, warm [s]",
        f"{r['startup_warm_s']:.2f}",
        f"{r['startup_warm_s_best']:.2f}",
        target("startup_warm_s"),
        f"{r['startup_runs']} runs of `spacehil run`",
    )
    if r.get("startup_cold_s") is not None:
        said = "said so" if r["startup_cold_progress_message"] else "NO progress message"
        row(
            "first run, cold cache [s]",
            f"{r['startup_cold_s']:.1f}",
            "",
            target("startup_cold_s"),
            f"empty NUMBA_CACHE_DIR, all compiled; {said}",
        )
    if r.get("memory_1h_MB") is not None:
        row(
            "memory, 1 h run [MiB]",
            f"{r['memory_1h_MB']:.0f}",
            "",
            target("memory_1h_MB"),
            f"peak RSS (1 s run: {r['memory_baseline_MB']:.0f}), "
            f"{r['memory_1h_wall_s']:.0f} s wall, {r['memory_1h_ticks']:,} ticks to Parquet",
        )
    console.print(table)
    steal = mc.get("steal_fraction")
    console.print(
        f"noise: offline runs spread {mc['offline_spread']:.0%}, tick pass medians spread "
        f"{mc['tick_pass_median_spread']:.0%}"
        f"{f', CPU steal {steal:.0%}' if steal is not None else ''}"
        f" -> {'noisy' if mc['noisy'] else 'quiet'}; counter overhead "
        f"{cnt['overhead_ns']:.0f} ns subtracted per tick; bench {r['bench_wall_s']:.0f} s"
    )
