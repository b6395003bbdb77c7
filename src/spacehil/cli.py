"""Command line: ``spacehil run SCENARIO [--strategy none] [--out DIR]``,
``spacehil compare SCENARIO [--strategies none,paper] [--out DIR]``,
``spacehil report DIR`` and ``spacehil bench [--json] [--quick] [--memory] [--cold]``.

Typer for the commands, rich for the tables. ``--set key=value`` overrides a
scenario field by its dotted path (values parsed as TOML), e.g.
``--set robot.transport_delay_s=0.0``.
"""

from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .errors import ConfigError, RunFault

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    # help texts are plain text: units in brackets ("[s]") and "[sweep]" are not markup
    rich_markup_mode=None,
    help="spacehil: hardware-in-the-loop simulation of space robotic contact.",
)
console = Console(width=None if sys.stdout.isatty() else 120)
err_console = Console(stderr=True)


def _positive(value: float | None) -> float | None:
    """An option that is a duration or a period: a finite number > 0 (None: not given)."""
    if value is not None and not (math.isfinite(value) and value > 0.0):
        raise typer.BadParameter(f"must be a finite number > 0, got {value:g}")
    return value


def _non_negative(value: float) -> float:
    """An option that is a margin or a hold time: a finite number >= 0."""
    if not (math.isfinite(value) and value >= 0.0):
        raise typer.BadParameter(f"must be a finite number >= 0, got {value:g}")
    return value


def _checked_address(value: str | None, rig: bool) -> str | None:
    """A ``HOST:PORT`` option parsed as its command will parse it, so that a bad one is named:
    ``hil``'s rig addresses by the runner (``PORT`` alone too), the emulator's by the drivers'."""
    if value is None:
        return None
    if rig:
        from .rt.runner import parse_address
    else:
        from .hw.net import parse_address
    try:
        parse_address(value)
    except ValueError as exc:  # ConfigError is one
        raise typer.BadParameter(str(exc)) from None
    return value


def _address(value: str | None) -> str | None:
    """The emulator's ``HOST:PORT`` options."""
    return _checked_address(value, rig=False)


def _rig_address(value: str | None) -> str | None:
    """``hil``'s rig addresses (``HOST:PORT``, ``:PORT`` or ``PORT``)."""
    return _checked_address(value, rig=True)


def _host(value: str) -> str:
    """The live page's bind address: not empty (an empty one would bind every interface)."""
    if not value.strip():
        raise typer.BadParameter(
            f"must be a host name or address (127.0.0.1 by default), got {value!r}"
        )
    return value


def _out_dir(value: Path | None) -> Path | None:
    """An output folder: it, or the nearest of its parents that exists, is a
    folder that can be written (checked before the run, whose results it is to hold)."""
    from .checks import cannot_write, file_in_the_way, what_is_in_the_way

    if value is None:
        return value
    p = file_in_the_way(value)
    if p is not None:
        what = what_is_in_the_way(p)
        where = f"is {what}" if p == value else f"is inside {p}, {what}"
        raise typer.BadParameter(f"{value} {where}, not a folder")
    why = cannot_write(value)
    if why is not None:
        raise typer.BadParameter(f"{value}: {why}")
    return value


def _correction(value: str) -> str:
    """RSI's correction mode: ``absolute`` or ``relative``."""
    if value not in ("absolute", "relative"):
        raise typer.BadParameter(f"must be absolute or relative, got {value!r}")
    return value


def _parse_sets(sets: list[str] | None) -> dict:
    updates = {}
    for item in sets or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected key=value")
        key, raw = item.split("=", 1)
        try:
            value = tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError:
            value = raw
        updates[key.strip()] = value
    return updates


def _fmt(x, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def print_collision_table(summary: dict) -> None:
    """Per-collision table: rendered beside the ground truth."""
    sc = summary["scenario"]
    table = Table(
        title=f"{sc['name']} - strategy '{summary['strategy']}' "
        f"(v0 = {summary['initial_speed_mps'] * 1e3:.1f} mm/s)",
        show_lines=False,
    )
    for name in (
        "n",
        "t0 [s]",
        "v_in [mm/s]",
        "v_out [mm/s]",
        "CoV",
        "truth CoV",
        "|ΔCoV|",
        "F_peak [N]",
        "CoF",
        "truth CoF",
    ):
        table.add_column(escape(name), justify="right", no_wrap=True)
    for row in summary.get("comparison") or [{**c, "n": c["index"]} for c in summary["collisions"]]:
        table.add_row(
            str(row["n"]),
            _fmt(row.get("t_start_s"), ".3f"),
            _fmt(row.get("speed_in_mps", float("nan")) * 1e3, ".2f"),
            _fmt(row.get("speed_out_mps", float("nan")) * 1e3, ".2f"),
            _fmt(row.get("cov"), ".4f"),
            _fmt(row.get("truth_cov"), ".4f"),
            _fmt(row.get("cov_error"), ".4f"),
            _fmt(row.get("peak_force_N"), ".1f"),
            _fmt(row.get("cof"), ".3f"),
            _fmt(row.get("truth_cof"), ".3f"),
        )
    console.print(table)
    if summary.get("fidelity"):
        print_fidelity_table(summary)
    c = summary.get("counters", {})
    console.print(
        f"status: {summary['status']}; sensor faults: {c.get('sensor_faults', 0)}; "
        f"ticks with an axis at its speed/acceleration limit: {c.get('axis_limited_ticks', 0)}"
    )


def _scaled(x, factor: float, spec: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x * factor, spec)


def _norm(v) -> float | None:
    if v is None:
        return None
    return math.sqrt(sum(float(x) ** 2 for x in v))


def _run_on_note(fid: dict) -> str:
    """``", 2 of them after the scenario's end: the same run carried on to 80 s"`` (or "")."""
    k = fid.get("run_on_collisions") or 0
    if not k:
        return ""
    return (
        f", {k} of them after the scenario's end: the same run carried on to "
        f"{fid.get('scored_until_s', float('nan')):g} s"
    )


def fidelity_line(fid: dict) -> str:
    """One line of a run's fidelity over its first collisions (``summary["fidelity"]``).

    Parameters
    ----------
    fid : dict
        :func:`spacehil.metrics.fidelity_summary`.

    Returns
    -------
    str
    """
    return (
        f"fidelity over the first {fid['n_expected']} collisions of the truth "
        f"(N = {fid['n_collisions']}; {fid['n_compared']} of them rendered{_run_on_note(fid)}): "
        f"max |ΔCoV| {_fmt(fid.get('max_abs_cov_error'), '.4f')}, "
        f"max |ΔF_peak|/F {_scaled(fid.get('max_abs_peak_force_rel_error'), 100, '.2f')} %, "
        f"max |Δt_c| {_scaled(fid.get('max_abs_duration_error_s'), 1e3, '.2f')} ms, "
        f"max Δdir {_fmt(fid.get('max_rebound_direction_error_deg'), '.2f')}°, "
        f"max |Δω| {_scaled(fid.get('max_angular_velocity_error_radps'), 1e3, '.3f')} mrad/s, "
        f"max |ΔE_n|/E0 {_scaled(fid.get('max_abs_energy_rel_error'), 100, '.2f')} %; "
        f"energy at t = {fid.get('t_final_s', float('nan')):.2f} s: "
        f"ΔE/E0 {_scaled(fid.get('energy_rel_error'), 100, '+.2f')} %"
    )


def print_fidelity_table(summary: dict) -> None:
    """Per-collision fidelity against the ground truth, and the run's figures in one line.

    Parameters
    ----------
    summary : dict
        A run's summary with ``fidelity`` (:func:`spacehil.metrics.fidelity_summary`).
    """
    fid = summary["fidelity"]
    table = Table(title="fidelity against the ground truth, per collision", show_lines=False)
    for name in (
        "n",
        "F_c [N]",
        "truth",
        "ΔF/F %",
        "t_c [ms]",
        "truth",
        "Δt_c",
        "Δdir [°]",
        "ω [mrad/s]",
        "truth",
        "|Δω|",
        "ΔE/E0 %",
    ):
        table.add_column(escape(name), justify="right", no_wrap=True)
    for row in fid.get("collisions") or []:
        table.add_row(
            str(row["n"]),
            _fmt(row.get("peak_contact_force_N"), ".1f"),
            _fmt(row.get("truth_peak_force_N"), ".1f"),
            _scaled(row.get("peak_force_rel_error"), 100, "+.2f"),
            _scaled(row.get("duration_s"), 1e3, ".1f"),
            _scaled(row.get("truth_duration_s"), 1e3, ".1f"),
            _scaled(row.get("duration_error_s"), 1e3, "+.2f"),
            _fmt(row.get("rebound_direction_error_deg"), ".2f"),
            _scaled(_norm(row.get("angular_velocity_out_radps")), 1e3, ".3f"),
            _scaled(_norm(row.get("truth_angular_velocity_out_radps")), 1e3, ".3f"),
            _scaled(row.get("angular_velocity_error_radps"), 1e3, ".3f"),
            _scaled(row.get("energy_rel_error"), 100, "+.2f"),
        )
    console.print(table)
    console.print(
        escape(
            "F_c: peak of the true contact force; t_c: real contact duration [ms]; Δdir: angle "
            "between the rebound velocities; ω: relative angular velocity after the collision "
            "[mrad/s]; E: kinetic energy after the collision, E0 the initial one"
        )
    )
    console.print(escape(fidelity_line(fid)))


# the live page's options, shared by `run --realtime`, `hil` and `emulate`
LivePort = Annotated[int, typer.Option(help="--live: the page's port (0: any free)")]
LiveHost = Annotated[str, typer.Option(help="--live: the address the page binds", callback=_host)]
LiveHold = Annotated[
    float,
    typer.Option(
        help="--live: keep serving the page this long after the end [s]", callback=_non_negative
    ),
]


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file")],
    strategy: Annotated[str | None, typer.Option(help="compensation strategy")] = None,
    out: Annotated[
        Path | None,
        typer.Option(help="output directory (default out/<name>_<strategy>)", callback=_out_dir),
    ] = None,
    truth: Annotated[bool, typer.Option(help="also simulate the ground truth")] = True,
    plots: Annotated[bool, typer.Option(help="write PNG plots")] = True,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a field: key.path=value")
    ] = None,
    realtime: Annotated[
        bool,
        typer.Option(
            "--realtime", help="the simulated testbed paced to the wall clock (= spacehil hil)"
        ),
    ] = False,
    live: Annotated[bool, typer.Option(help="--realtime: serve the live page")] = False,
    port: LivePort = 8050,
    host: LiveHost = "127.0.0.1",
    live_hold: LiveHold = 0.5,
) -> None:
    """Run the HIL loop and the ground truth on SCENARIO; print and save the results.

    With --realtime: the simulated testbed on the wall clock instead (``spacehil hil
    SCENARIO`` with the clock-paced SimDriver), and with --live its page.
    """
    if realtime:
        return hil(
            scenario, out=out, strategy=strategy, set_=set_, live=live, port=port, host=host,
            live_hold=live_hold,
        )  # fmt: skip
    if live:
        err_console.print("[red]ConfigError:[/red] --live needs --realtime (or spacehil hil)")
        raise typer.Exit(2)
    from .config import load_scenario
    from .plots import PlotProcess
    from .runner import run as run_scenario

    plotter = PlotProcess() if plots else None  # imports matplotlib while we simulate
    try:
        try:
            sc = load_scenario(scenario, **_parse_sets(set_))  # --set strategy=... too
            res = run_scenario(sc, strategy, truth=truth, quiet=False)
            fault = None
        except ConfigError as exc:
            err_console.print(f"[red]ConfigError:[/red] {exc}")
            raise typer.Exit(2) from None
        except RunFault as exc:
            if exc.partial is None:
                err_console.print(f"[red]RunFault:[/red] {exc}")
                raise typer.Exit(3) from None
            res, fault = exc.partial, exc
        sc = res.scenario
        out_dir = out or Path("out") / f"{sc.name}_{sc.strategy}"
        res.save(out_dir, plots=False)
        if plotter is not None:
            plotter.plot(out_dir)
        print_collision_table(res.summary)
        if plotter is not None:
            plotter.wait()
    finally:
        if plotter is not None:
            plotter.close()
    console.print(f"results written to {out_dir}/")
    if fault is None and res.summary.get("stopped_early"):
        console.print(
            f"[yellow]the test was stopped at t = {res.summary['duration_s']:.3f} s: "
            f"{res.summary['status']}[/yellow]"
        )
    if fault is not None:
        err_console.print(f"[red]RunFault:[/red] {fault} (partial results saved)")
        raise typer.Exit(3)


def _strategy_status(info: dict) -> str:
    status = info.get("status", "missing")
    if status == "ok":
        return "ok"
    if status == "stopped":
        return f"[yellow]safety stop at {info.get('duration_s', 0.0):.2f} s[/yellow]"
    if status == "fault":
        return f"[red]FAULT at {info.get('duration_s', 0.0):.2f} s[/red]"
    return f"[red]{info.get('message') or status}[/red]"


N_COV_SHOWN = 5


def print_compare_tables(manifest: dict, summaries: dict[tuple[int, str], dict | None]) -> None:
    """Print the comparison tables of a ``compare`` run.

    Per point: one row per strategy (first CoVs, max |ΔCoV|, status) under the
    truth's row; then one identification table over all points.

    ``summaries[(point index, strategy)]`` is the run's summary (None if none).
    """
    name = manifest["scenario"]["name"]
    id_rows = []
    for p in manifest["points"]:
        title = f"{name}: {p['label']}" if p["label"] else name
        v0 = p.get("initial_speed_mps") or float("nan")
        table = Table(
            title=f"{title} - CoV per collision (v0 = {v0 * 1e3:.1f} mm/s, "
            f"f = {p['contact_frequency_nominal_Hz']:.2f} Hz)",
            show_lines=False,
        )
        table.add_column("strategy", no_wrap=True)
        for i in range(N_COV_SHOWN):
            table.add_column(f"CoV {i + 1}", justify="right", no_wrap=True)
        table.add_column("n", justify="right", no_wrap=True)
        table.add_column("max |ΔCoV|", justify="right", no_wrap=True)
        table.add_column("status", no_wrap=False, max_width=32)
        truth = [c.get("cov") for c in p.get("truth_collisions") or []]
        table.add_row(
            "[bold]truth[/bold]",
            *[_fmt(truth[i] if i < len(truth) else None, ".4f") for i in range(N_COV_SHOWN)],
            str(len(truth)),
            "",
            "ground truth (space)",
        )
        fid_rows = []
        for strategy, info in p["runs"].items():
            s = summaries.get((p["index"], strategy))
            covs = [c.get("cov") for c in (s or {}).get("collisions") or []]
            fid = (s or {}).get("fidelity")
            if fid:  # over the first N collisions of the truth
                max_err = fid.get("max_abs_cov_error")
                fid_rows.append((strategy, fid))
            else:  # a summary without fidelity figures: over every collision pair
                errs = [r.get("cov_error") for r in (s or {}).get("comparison") or []]
                errs = [e for e in errs if e is not None and math.isfinite(e)]
                max_err = max(errs) if errs else None
            table.add_row(
                strategy,
                *[_fmt(covs[i] if i < len(covs) else None, ".4f") for i in range(N_COV_SHOWN)],
                str(len(covs)),
                _fmt(max_err, ".4f"),
                _strategy_status(info),
            )
            if s is not None and "identification" in s:
                id_rows.append((p, strategy, s))
        console.print(table)
        if fid_rows:
            _print_compare_fidelity(title, fid_rows)
    if not id_rows:
        return
    sweep = manifest.get("sweep")
    over = f" over {sweep['parameter']}" if sweep else ""
    table = Table(title=f"{name} - identified contact parameters{over}")
    if sweep:
        table.add_column("point", justify="right", no_wrap=True)
    for col in (
        "strategy",
        "k_id [N/mm]",
        "k [N/mm]",
        "c_id [Ns/mm]",
        "c [Ns/mm]",
        "c_id<0",
        "f_id [Hz]",
        "f [Hz]",
        "n",
    ):
        table.add_column(col, justify="left" if col == "strategy" else "right", no_wrap=True)
    for p, strategy, s in id_rows:
        ident = s["identification"]
        contact = s["scenario"]["contact"]
        if "stiffness_mean_N_per_m" in ident:
            k = (
                f"{ident['stiffness_mean_N_per_m'] * 1e-3:.2f} ± "
                f"{ident['stiffness_std_N_per_m'] * 1e-3:.2f}"
            )
            c = (
                f"{ident['damping_mean_Ns_per_m'] * 1e-3:.4f} ± "
                f"{ident['damping_std_Ns_per_m'] * 1e-3:.4f}"
            )
        else:
            k = c = "-"
        table.add_row(
            *([_point_value(p["value"])] if sweep else []),
            strategy,
            k,
            _fmt(contact["stiffness_N_per_m"] * 1e-3, ".2f"),
            c,
            _fmt(contact["damping_Ns_per_m"] * 1e-3, ".4f"),
            _fmt(ident.get("negative_damping_fraction"), ".1%"),
            _fmt(ident.get("contact_frequency_Hz"), ".3f"),
            _fmt(s.get("contact_frequency_nominal_Hz"), ".3f"),
            str(ident.get("n_collisions", 0)),
        )
    console.print(table)
    console.print(
        "k_id, c_id: mean ± σ of the estimates at the end of each collision (Eq. 26); "
        "k, c: the scenario's values; f_id: contact frequency (Eq. 25) from k_id, f: from k; "
        "c_id<0: share of identifier updates with a negative raw damping estimate"
    )


def _print_compare_fidelity(title: str, fid_rows: list[tuple[str, dict]]) -> None:
    """One row per strategy: its fidelity over the first N collisions of the truth."""
    from .runner import RUN_ON_FACTOR

    n = max(f.get("n_expected", 0) for _, f in fid_rows)
    table = Table(
        title=f"{title} - fidelity against the truth over its first {n} collisions",
        show_lines=False,
    )
    for name in (
        "strategy",
        "n",
        "max |ΔCoV|",
        "|ΔF_peak|/F",
        "|Δt_c| [ms]",
        "Δdir [°]",
        "|Δω| [mrad/s]",
        "|ΔE_n|/E0",
        "ΔE_end/E0",
    ):
        justify = "left" if name == "strategy" else "right"
        table.add_column(escape(name), justify=justify, no_wrap=True)
    for strategy, f in fid_rows:
        table.add_row(
            strategy,
            f"{f.get('n_compared', 0)}/{f.get('n_expected', 0)}"
            + ("+" if f.get("run_on_collisions") else ""),
            _fmt(f.get("max_abs_cov_error"), ".4f"),
            _scaled(f.get("max_abs_peak_force_rel_error"), 100, ".2f") + " %",
            _scaled(f.get("max_abs_duration_error_s"), 1e3, ".2f"),
            _fmt(f.get("max_rebound_direction_error_deg"), ".2f"),
            _scaled(f.get("max_angular_velocity_error_radps"), 1e3, ".3f"),
            _scaled(f.get("max_abs_energy_rel_error"), 100, ".2f") + " %",
            _scaled(f.get("energy_rel_error"), 100, "+.2f") + " %",
        )
    console.print(table)
    console.print(
        "largest errors over the first collisions of the truth (n: rendered/expected; "
        "+: some only after the scenario's end, the same run carried on for "
        f"{RUN_ON_FACTOR:g} times its duration); "
        "F_peak: true contact force; t_c: real contact duration; Δdir: rebound direction; "
        "ω: relative angular velocity after the collision; E_n: kinetic energy after "
        "collision n, E_end at the run's last tick, E0 the initial one"
    )


def _point_value(value) -> str:
    if isinstance(value, list | tuple):
        return ",".join(_point_value(v) for v in value)
    return f"{value:g}" if isinstance(value, float) else str(value)


def _print_figures(compare_dir: Path) -> list[Path]:
    from .figures import make_figures

    skipped: list[str] = []
    paths = make_figures(compare_dir, skipped=skipped)
    console.print(f"figures ({len(paths)}) in {compare_dir / 'figures'}/:")
    for path in paths:
        console.print(f"  {path.name}")
    for note in skipped:
        console.print(f"  [yellow]not written:[/yellow] {note}")
    return paths


@app.command()
def compare(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file (with or without [sweep])")],
    out: Annotated[
        Path | None,
        typer.Option(help="output directory (default out/<name>_compare)", callback=_out_dir),
    ] = None,
    strategies: Annotated[
        str | None,
        typer.Option(help="comma-separated strategies (default: all registered), e.g. none,paper"),
    ] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a field: key.path=value")
    ] = None,
    run_plots: Annotated[
        bool, typer.Option(help="also write each run's own plots into its folder")
    ] = True,
) -> None:
    """Run every strategy (and the ground truth) on SCENARIO or each point of its sweep.

    Prints the comparison, saves every run, comparison.csv, identification.csv
    and the paper's figures.
    """
    import time

    from .compare import compare as compare_strategies
    from .compare import parse_strategies
    from .config import load_scenario

    t0 = time.perf_counter()
    try:
        updates = _parse_sets(set_)
        sc = load_scenario(scenario, **updates)
        names = parse_strategies(strategies)
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    out_dir = out or Path("out") / f"{sc.name}_compare"
    try:
        res = compare_strategies(
            scenario,
            out_dir,
            names,
            progress=lambda msg: err_console.print(f"[dim]{msg}[/dim]"),
            plots=run_plots,
            quiet=False,
            **updates,
        )
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    summaries = {(p.index, name): r.summary for p in res.points for name, r in p.runs.items()}
    manifest = res.manifest
    print_compare_tables(manifest, summaries)
    for label, strategy, message in res.faults:
        where = f"{label}: " if label else ""
        console.print(f"[red]RunFault[/red] {where}{strategy}: {message} (partial result saved)")
    _print_figures(out_dir)
    console.print(f"results written to {out_dir}/ ({time.perf_counter() - t0:.1f} s)")


@app.command()
def report(
    compare_dir: Annotated[Path, typer.Argument(help="directory written by `spacehil compare`")],
) -> None:
    """Rebuild the figures of a comparison from its directory alone; print its tables."""
    import json

    from .compare import load_manifest

    try:
        manifest = load_manifest(compare_dir)
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    summaries = {}
    for p in manifest["points"]:
        for strategy, info in p["runs"].items():
            path = compare_dir / info["path"] / "summary.json" if info.get("path") else None
            found = path is not None and path.is_file()
            summaries[(p["index"], strategy)] = json.loads(path.read_text()) if found else None
            if path is not None and not found:
                err_console.print(
                    f"[yellow]missing:[/yellow] {escape(str(path))} ({strategy}): left out"
                )
    print_compare_tables(manifest, summaries)
    _print_figures(compare_dir)


@app.command()
def bench(
    json_: Annotated[
        bool, typer.Option("--json", help="print one JSON object on stdout (table on stderr)")
    ] = False,
    quick: Annotated[
        bool, typer.Option("--quick", help="fewer repetitions and a small batch (tests, CI)")
    ] = False,
    memory: Annotated[
        bool, typer.Option("--memory", help="also measure the memory of a 1-hour run (slow)")
    ] = False,
    cold: Annotated[
        bool,
        typer.Option("--cold", help="also time the first run after an install (empty cache)"),
    ] = False,
    strategy: Annotated[
        str, typer.Option("--strategy", help="strategy of the tick, the runs and the batch")
    ] = "paper",
) -> None:
    """Measure the tick, a run, MuJoCo beside it, a batch, the arithmetic limit, the start-up.

    Prints medians and ratios beside the targets (never fails on a missed one).
    """
    import json

    from .bench import print_bench, run_bench
    from .compensation import strategy_names

    if strategy not in strategy_names():
        err_console.print(
            f"[red]ConfigError:[/red] --strategy {strategy!r}: not a known strategy "
            f"({', '.join(strategy_names())})"
        )
        raise typer.Exit(2)
    result = run_bench(
        quick=quick,
        memory=memory,
        cold=cold,
        strategy=strategy,
        progress=lambda msg: err_console.print(f"[dim]{msg}[/dim]"),
    )
    out = Console(stderr=True, width=None if sys.stderr.isatty() else 120) if json_ else console
    print_bench(result, out)
    if json_:
        sys.stdout.write(json.dumps(result, indent=2) + "\n")
        sys.stdout.flush()


@app.command()
def version() -> None:
    """Print the installed version."""
    from . import __version__

    console.print(__version__)


def _print_sweep_summary(table, title: str) -> None:
    """Per strategy: runs, statuses, diverged fraction, median max |dCoV|, mean wall time."""
    frame = table.to_pandas()
    out = Table(title=title)
    for name in ("strategy", "runs", "ok", "stopped", "other", "diverged", "median max |ΔCoV|",
                 "ms per run"):  # fmt: skip
        out.add_column(name, justify="right" if name != "strategy" else "left", no_wrap=True)
    for strategy, g in frame.groupby("strategy", sort=False):
        counts = g["status"].value_counts()
        other = len(g) - int(counts.get("ok", 0)) - int(counts.get("stopped", 0))
        out.add_row(
            str(strategy),
            str(len(g)),
            str(int(counts.get("ok", 0))),
            str(int(counts.get("stopped", 0))),
            str(other),
            f"{g['diverged'].mean():.0%}",
            _fmt(float(g["max_abs_dcov"].median()), ".4f"),
            _fmt(float(g["wall_s"].mean()) * 1e3, ".1f"),
        )
    console.print(out)


@app.command()
def sweep(
    sweep_file: Annotated[
        Path, typer.Argument(help="sweep TOML file: base scenario, axes, sampling, set")
    ],
    out: Annotated[
        Path | None,
        typer.Option(
            help="results folder (default out/<name>); resumed if present", callback=_out_dir
        ),
    ] = None,
    workers: Annotated[
        int | None, typer.Option(help="worker processes (default: one per core)", min=1)
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option(help="Dask: 'local' starts a LocalCluster; or a scheduler tcp://host:8786"),
    ] = None,
    progress: Annotated[bool, typer.Option(help="show a progress bar (rate, ETA)")] = True,
    maps: Annotated[bool, typer.Option(help="also draw the stability maps")] = False,
) -> None:
    """Run every point of SWEEP_FILE not yet in OUT; write one Parquet file per batch of runs.

    A restarted sweep skips the tasks already finished in OUT and gives the
    same table as an uninterrupted one. Maps: `spacehil sweep-report OUT`.
    """
    from .sweep import load_sweep
    from .sweep import sweep as run_sweep_points

    try:
        spec = load_sweep(sweep_file)
        out_dir = out or Path("out") / spec.name
        res = run_sweep_points(
            spec, out_dir, workers=workers, scheduler=scheduler, progress=progress
        )
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    _print_sweep_summary(res.table, f"{spec.name}: {res.n_points} runs")
    console.print(
        f"ran {res.n_run}, found finished {res.n_skipped}, failed {res.n_failed}; "
        f"results in {out_dir}/results/ ({res.wall_s:.1f} s)"
    )
    if maps:
        _sweep_maps(out_dir, None, None)
    else:
        console.print(f"maps: spacehil sweep-report {out_dir}")


def _sweep_maps(out_dir: Path, x: str | None, y: str | None) -> None:
    from .sweep import read_sweep
    from .sweep.maps import make_maps
    from .sweep.results import read_manifest

    info = read_manifest(out_dir)["sweep"]
    try:
        paths = make_maps(read_sweep(out_dir), out_dir / "maps", info, x=x, y=y)
    except ValueError as exc:
        err_console.print(f"[red]no maps:[/red] {exc}")
        raise typer.Exit(2) from None
    console.print(f"maps ({len(paths)}) in {out_dir / 'maps'}/:")
    for p in paths:
        console.print(f"  {p.name}")


@app.command("sweep-report")
def sweep_report(
    sweep_dir: Annotated[Path, typer.Argument(help="folder written by `spacehil sweep`")],
    x: Annotated[str | None, typer.Option(help="axis across the maps (default: a delay)")] = None,
    y: Annotated[str | None, typer.Option(help="axis up the maps (default: the next)")] = None,
) -> None:
    """Rebuild the stability maps of a sweep from its results folder alone; print its table."""
    from .sweep import read_sweep
    from .sweep.results import read_manifest

    try:
        info = read_manifest(sweep_dir)["sweep"]
        table = read_sweep(sweep_dir)
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    _print_sweep_summary(table, f"{info.get('name', 'sweep')}: {table.num_rows} runs")
    _sweep_maps(sweep_dir, x, y)


def _us(stats: dict | None, key: str) -> str:
    return "-" if not stats else _fmt(stats.get(key), ".1f")


def print_realtime_table(summary: dict) -> None:
    """The timing of a real-time run (``summary["realtime"]``) as a table.

    Parameters
    ----------
    summary : dict
        A ``spacehil hil`` summary.
    """
    rt = summary["realtime"]
    table = Table(
        title=f"{summary['scenario']['name']} ({summary['strategy']}): {rt['pacing']}-paced, "
        f"cycle {rt['cycle_s'] * 1e3:g} ms, {rt['cycles']} cycles, {rt['ticks']} ticks"
    )
    for name in ("[µs]", "p50", "p99", "p99.9", "max"):
        table.add_column(escape(name), justify="right", no_wrap=True)
    rows = [("receive-to-reply latency", rt.get("reply_latency_us"))]
    if rt.get("lateness_us") is not None:
        rows.append(("lateness against the deadline", rt["lateness_us"]))
    if rt.get("jitter_us") is not None:
        rows.append(("|cycle interval - cycle|", rt["jitter_us"]))
    for label, stats in rows:
        table.add_row(label, *(_us(stats, k) for k in ("p50", "p99", "p999", "max")))
    console.print(table)
    misses = f"; deadline misses {rt['deadline_misses']}" if "deadline_misses" in rt else ""
    console.print(
        f"late replies {rt['late_replies']}, missed packets {rt['missed_packets']}, "
        f"sensor gaps {rt['sensor_gaps']}{misses}; stop: {rt['safety_stop'] or 'none'}"
    )
    faults = link_faults((summary.get("driver") or {}).get("counters") or {})
    if faults:
        console.print(
            "dropped or taken up anew from the network: "
            + ", ".join(f"{k} {v}" for k, v in faults.items())
        )
    console.print(escape(rt["os_message"]))


#: The driver counters that count input from the network refused or resynchronised
LINK_FAULTS = (
    "rsi_malformed", "rsi_strangers", "rsi_ipoc_backwards", "rsi_ipoc_resyncs",
    "rsi_socket_errors", "rsi_nonfinite_commands", "netft_short", "netft_strangers",
    "netft_out_of_order", "netft_duplicates", "netft_resyncs", "netft_status_faults",
    "netft_stuck", "netft_socket_errors",
)  # fmt: skip


def link_faults(counters: dict) -> dict:
    """The non-zero counters of :data:`LINK_FAULTS` (a rig driver's ``counters()``).

    Parameters
    ----------
    counters : dict
        ``summary["driver"]["counters"]`` of a ``spacehil hil`` run.

    Returns
    -------
    dict
        Name -> count, in :data:`LINK_FAULTS`' order; empty without any.
    """
    return {k: int(counters[k]) for k in LINK_FAULTS if counters.get(k)}


def _live_page(sc, mode: str, host: str, port: int):
    """Start the live page of a run (:class:`spacehil.live.LiveSession`); say where it is.

    Parameters
    ----------
    sc : Scenario
    mode : {"hil", "emulate"}
    host : str
    port : int

    Returns
    -------
    spacehil.live.LiveSession
        Started.
    """
    from .checks import is_loopback
    from .live import LiveSession

    try:  # a name (the machine's own, say) is judged by the address it stands for
        import socket

        address = socket.gethostbyname(host) if not is_loopback(host) else host
    except OSError:
        address = host
    if not is_loopback(address):
        print(
            f"spacehil: warning: the live page on {host} is open to the network, without any "
            "authentication: anyone who reaches it can read the run and press Stop",
            file=sys.stderr,
            flush=True,
        )
    page = LiveSession(sc, host, port, mode=mode)
    url = page.start()
    print(f"spacehil: live page at {url} (its Stop button stops the test)", file=sys.stderr,
          flush=True)  # fmt: skip
    return page


def _close_live(page, hold_s: float) -> None:
    """Keep the live page ``hold_s`` more seconds (the final state), then end it."""
    if page is None:
        return
    if hold_s > 1.0:
        print(f"spacehil: live page kept {hold_s:g} s more at {page.url} (Ctrl-C ends it)",
              file=sys.stderr, flush=True)  # fmt: skip
    alive = page.web_alive()
    page.close(hold_s=hold_s)
    if not alive:
        print(f"spacehil: the live page's process had ended ({page.web_exit}); the run was not "
              "affected", file=sys.stderr, flush=True)  # fmt: skip


@app.command()
def hil(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file")],
    duration: Annotated[
        float | None,
        typer.Option(help="run length [s] (default: the scenario's)", callback=_positive),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            help="output directory (default out/<name>_<strategy>_hil)", callback=_out_dir
        ),
    ] = None,
    strategy: Annotated[str | None, typer.Option(help="compensation strategy")] = None,
    pacing: Annotated[
        str, typer.Option(help="SimDriver pacing: clock (the runner's deadlines) or robot")
    ] = "clock",
    cycle: Annotated[
        float | None,
        typer.Option(help="SimDriver cycle [s] (robot default 0.004)", callback=_positive),
    ] = None,
    lockstep: Annotated[
        bool, typer.Option(help="SimDriver: one cycle per read, ignoring the wall clock")
    ] = False,
    rsi_bind: Annotated[
        str | None,
        typer.Option(
            "--rsi-bind", help="the rig: RSI server address HOST:PORT", callback=_rig_address
        ),
    ] = None,
    netft: Annotated[
        str | None,
        typer.Option(
            "--netft", help="the rig: Net F/T sensor address HOST:PORT", callback=_rig_address
        ),
    ] = None,
    rsi_peer: Annotated[
        str | None,
        typer.Option(
            "--rsi-peer",
            help="the rig: the robot controller's HOST:PORT (port 0: any of its ports); "
            "packets from others are dropped (default: the first sender of a valid <Rob>)",
            callback=_rig_address,
        ),
    ] = None,
    netft_bind: Annotated[
        str | None,
        typer.Option(
            "--netft-bind",
            help="the rig: local HOST:PORT of the Net F/T client (default: a free port on the "
            "interface the route to the sensor takes)",
            callback=_rig_address,
        ),
    ] = None,
    realtime: Annotated[
        bool, typer.Option(help="ask for SCHED_FIFO, affinity, mlockall, frozen gc")
    ] = True,
    spin_margin_us: Annotated[
        float,
        typer.Option(
            help="clock-paced: busy-wait tail before each deadline [µs]", callback=_non_negative
        ),
    ] = 200.0,
    max_age_ticks: Annotated[
        int | None,
        typer.Option(
            help="safe stop when robot or sensor data is older [ticks] (default 20)", min=1
        ),
    ] = None,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a field: key.path=value")
    ] = None,
    live: Annotated[bool, typer.Option(help="serve the live page (spacehil.live)")] = False,
    port: LivePort = 8050,
    host: LiveHost = "127.0.0.1",
    live_hold: LiveHold = 0.5,
) -> None:
    """Run SCENARIO's controller in real time against the rig or the simulated facility.

    Without --rsi-bind/--netft/--rsi-peer/--netft-bind the simulated facility
    (SimDriver) stands in.
    Writes summary.json and the crash-safe log hil_log.arrows; Ctrl-C stops safely.
    With --live, the page at http://127.0.0.1:8050/ shows the run and can stop it.
    Exits 0 when the run ended (its duration or a safe stop), 2 on a bad option, 3 when
    the rig cannot be opened or a fault of the motion ended it, 4 when a driver failed
    during the run (stopped safely first, everything written).
    """
    from .config import load_scenario
    from .hw.errors import RigError
    from .rt.runner import parse_address, rig_driver, run_hil
    from .rt.simdriver import SimDriver

    page = None
    try:
        sc = load_scenario(scenario, **_parse_sets(set_))
        if strategy is not None:
            sc = sc.with_updates(strategy=strategy)
        if rsi_bind is not None or netft is not None or rsi_peer is not None or netft_bind:
            options = {}
            for option, key, value in (("--rsi-peer", "peer", rsi_peer),
                                       ("--netft-bind", "netft_bind", netft_bind)):  # fmt: skip
                if value:
                    try:
                        host, p = parse_address(value)
                    except ConfigError as exc:
                        raise ConfigError(f"{option}: {exc}") from None
                    options[key] = f"{host}:{p}"
            driver = rig_driver(sc, rsi_bind, netft, **options)
        else:
            driver = SimDriver(sc, pacing=pacing, cycle_s=cycle, lockstep=lockstep)
        limits = None
        if max_age_ticks is not None:
            limits = {"max_robot_age_ticks": max_age_ticks, "max_sensor_age_ticks": max_age_ticks}
        page = _live_page(sc, "hil", host, port) if live else None
        res = run_hil(
            sc, driver, duration, out, realtime=realtime, spin_margin_us=spin_margin_us,
            limits=limits, quiet=False, live=page,
        )  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - sorted below; anything else goes on up
        failed = getattr(exc, "hil_result", None)
        if failed is not None:  # the driver failed during the run: stopped, all written
            print_realtime_table(failed.summary)
            console.print(f"results written to {failed.out_dir}/")
            err_console.print(
                f"[red]driver error during the run:[/red] {type(exc).__name__}: "
                f"{escape(str(exc))} (safe stop DRIVER_ERROR)"
            )
            raise typer.Exit(4) from None
        if isinstance(exc, ConfigError | ValueError):
            err_console.print(f"[red]ConfigError:[/red] {exc}")
            raise typer.Exit(2) from None
        if isinstance(exc, RunFault):
            err_console.print(f"[red]RunFault:[/red] {exc}")
            raise typer.Exit(3) from None
        if isinstance(exc, RigError):  # the rig could not be opened (nothing was commanded)
            err_console.print(f"[red]{type(exc).__name__}:[/red] {escape(str(exc))}")
            raise typer.Exit(3) from None
        raise
    finally:
        _close_live(page, live_hold)
    print_realtime_table(res.summary)
    console.print(f"results written to {res.out_dir}/")
    if res.summary["fault"]:
        err_console.print(f"[red]fault:[/red] {res.summary['status']}")
        raise typer.Exit(3)


@app.command()
def replay(
    log: Annotated[Path, typer.Argument(help="HIL log (hil_log.arrows or its run directory)")],
    strategy: Annotated[
        str | None, typer.Option(help="replay with this strategy (default: the recorded one)")
    ] = None,
) -> None:
    """Re-run the controller open loop on a HIL log's recorded measurements; compare commands."""
    from .rt.replay import replay as replay_log

    try:
        r = replay_log(log, strategy)
    except (FileNotFoundError, ValueError, ConfigError) as exc:
        err_console.print(f"[red]error:[/red] {exc}")
        raise typer.Exit(2) from None
    console.print(
        f"replayed {r.ticks} ticks with '{r.strategy}' (recorded: '{r.recorded_strategy}')"
    )
    if r.strategy == r.recorded_strategy:
        verdict = "bit-identical" if r.identical else "DIFFERENT"
        first = f" (first at tick {r.first_difference_tick})" if not r.identical else ""
        console.print(f"commands: {verdict} to the recorded ones{first}")
    axes = ", ".join(f"{x:.3g}" for x in r.max_abs_cmd_diff_axis)
    diff = f"max |command - recorded|: {r.max_abs_cmd_diff:.4g} (A1..A6 [rad], rail [m]: {axes})"
    console.print(escape(diff))
    if r.k_hat_N_per_m is not None:
        console.print(
            f"identified: k_hat {r.k_hat_N_per_m / 1e3:.2f} N/mm, "
            f"c_hat {_fmt(r.c_hat_Ns_per_m and r.c_hat_Ns_per_m / 1e3, '.4f')} Ns/mm "
            f"({r.id_updates} updates)"
        )
    console.print(
        f"port energy at the end: {r.E_port_final_J:.4g} J "
        f"(recorded {r.recorded_E_port_final_J:.4g} J)"
    )
    if r.stop:
        console.print(f"[yellow]the replayed controller stopped: {r.stop}[/yellow]")
    if r.strategy == r.recorded_strategy and not r.identical:
        raise typer.Exit(1)


@app.command("identify-delay")
def identify_delay_cmd(
    log: Annotated[
        Path, typer.Argument(help="HIL log, or an offline result directory / timeseries.parquet")
    ],
    max_delay: Annotated[
        float, typer.Option(help="longest delay tried [s]", callback=_positive)
    ] = 0.1,
) -> None:
    """Fit transport delay and servo lag per axis (measured against commanded joints)."""
    from .rt.delay_id import identify_delay

    try:
        fit = identify_delay(log, max_delay_s=max_delay)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        err_console.print(f"[red]error:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from None
    h_ms = fit.sample_period_s * 1e3
    table = Table(title=f"first-order plus dead time per axis (h = {h_ms:g} ms)")
    for name in ("axis", "delay [ms]", "±", "tau [ms]", "±", "rms residual", "samples", "note"):
        table.add_column(escape(name), justify="right" if name != "note" else "left")
    for a in fit.axes:
        table.add_row(
            a.axis,
            _scaled(a.delay_s, 1e3, ".3f"),
            _scaled(a.delay_std_s, 1e3, ".3f"),
            _scaled(a.tau_s, 1e3, ".3f"),
            _scaled(a.tau_std_s, 1e3, ".3f"),
            _fmt(a.rms_residual, ".2e"),
            str(a.samples),
            escape(a.note if a.note or a.identifiable else "not identifiable"),
        )
    console.print(table)
    console.print("paste into the scenario:")
    console.print(escape(fit.compensation_toml()), highlight=False)


#: The offline commands: each does its work (files written and closed, plot
#: process joined) and ends, so :func:`main` skips the interpreter's teardown
#: after them with ``os._exit`` (numba's compiled code and thousands of loaded
#: modules take about 0.4 s of the warm start-up to tear down). Only commands
#: listed here exit that way: a future real-time or server command (threads,
#: sockets, atexit handlers, hardware to release) must NOT be added; it exits
#: the normal way, with the interpreter's full teardown.
OFFLINE_COMMANDS = frozenset(
    {"run", "compare", "report", "bench", "version", "sweep", "sweep-report", "replay",
     "identify-delay"}
)  # fmt: skip


def _command_of(argv: list[str]) -> str | None:
    """Return the command named on a command line (its first non-option word).

    Parameters
    ----------
    argv : list of str
        The arguments after the program's name.

    Returns
    -------
    str or None
        The command, or None when there is none (e.g. ``--help``).
    """
    return next((a for a in argv if not a.startswith("-")), None)


def main() -> None:
    """Run the ``spacehil`` console script: the Typer app, then a prompt exit.

    An offline command (:data:`OFFLINE_COMMANDS`) exits, once it has done its
    work, with ``os._exit`` after flushing stdout, stderr and logging, which
    skips the interpreter's teardown (about 0.4 s of the warm start-up). An
    exception that escapes a command takes the normal way out; so does
    everything else (no command, ``--help``, any command not in the list),
    which exits as a normal Python program.
    """
    import logging
    import os

    if _command_of(sys.argv[1:]) not in OFFLINE_COMMANDS:
        app()
        return
    try:
        app()
        code = 0
    except SystemExit as exc:
        if exc.code is None or isinstance(exc.code, int):
            code = exc.code or 0
        else:  # a message: the interpreter would print it and exit with 1
            print(exc.code, file=sys.stderr)
            code = 1
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


@app.command()
def emulate(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file whose rig is emulated")],
    rsi_peer: Annotated[
        str,
        typer.Option(
            help="HOST:PORT of the RSI driver the emulated controller sends to", callback=_address
        ),
    ] = "127.0.0.1:59152",
    netft_bind: Annotated[
        str,
        typer.Option(
            help="HOST:PORT the emulated Net F/T RDT server listens on", callback=_address
        ),
    ] = "127.0.0.1:49152",
    cycle_ms: Annotated[
        float, typer.Option(help="RSI cycle in ms (4: IPO_FAST, 12: IPO)", callback=_positive)
    ] = 4.0,
    duration: Annotated[
        float | None,
        typer.Option(
            help="stop after this many seconds (default: until Ctrl-C)", callback=_positive
        ),
    ] = None,
    netft_rate: Annotated[float, typer.Option(help="RDT records per second (1 to 7000)")] = 1000.0,
    timeout_cycles: Annotated[
        int,
        typer.Option(help="RSI Timeout: cycles without an on-time answer before it stops", min=1),
    ] = 100,
    correction: Annotated[
        str,
        typer.Option(
            help="axis corrections: absolute, or relative to the first pose",
            callback=_correction,
        ),
    ] = "absolute",
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a field: key.path=value")
    ] = None,
    live: Annotated[bool, typer.Option(help="serve the live page of the emulated rig")] = False,
    port: LivePort = 8050,
    host: LiveHost = "127.0.0.1",
    live_hold: LiveHold = 0.5,
) -> None:
    """Emulate SCENARIO's rig on real sockets: a KUKA RSI client and an ATI Net F/T RDT server.

    The simulated facility (robot response, contact, F/T sensor) runs in real
    time; the robot is pre-rolled onto the scenario's initial pose before the
    first RSI packet, as the runner's own pre-roll places it. Prints the
    counters and latency statistics at the end. With --live, a page shows
    what the emulator knows (its sensor's force, the robot's velocity, the
    counters); its Stop button ends the emulation.
    """
    from .config import load_scenario
    from .hw.emulator import RigEmulator
    from .hw.errors import RigError
    from .hw.kuka_rsi import RsiConfig

    try:
        sc = load_scenario(scenario, **_parse_sets(set_))
        emu = RigEmulator(
            sc,
            rsi_peer=rsi_peer,
            netft_bind=netft_bind,
            cycle_s=cycle_ms * 1e-3,
            rsi=RsiConfig(correction=correction, timeout_cycles=timeout_cycles),
            netft_rate_hz=netft_rate,
        )
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    except (ValueError, RigError) as exc:
        text = str(exc)
        for field, option in (("cycle_s", "--cycle-ms"), ("netft_rate_hz", "--netft-rate")):
            if text.startswith(field):
                text = f"{option}: {text}"
        err_console.print(f"[red]error:[/red] {escape(text)}")
        raise typer.Exit(2) from None
    page = probe = None
    try:
        if live:
            from .live import EmulatorProbe

            page = _live_page(sc, "emulate", host, port)
            probe = EmulatorProbe(emu, page)
        emu.start(duration)
    except RigError as exc:
        _close_live(page, 0.0)
        err_console.print(f"[red]RigError:[/red] {escape(str(exc))}")
        raise typer.Exit(3) from None
    except ConfigError as exc:
        err_console.print(f"[red]ConfigError:[/red] {exc}")
        raise typer.Exit(2) from None
    if probe is not None:
        probe.start()
    console.print(escape(f"{emu!r}; robot pre-rolled onto the initial pose. Ctrl-C stops."))
    failed = None
    try:
        for _ in range(10**9):
            if emu.wait(0.25):
                break
            if probe is not None and probe.stop_requested:
                console.print("stopped from the live page")
                break
    except KeyboardInterrupt:
        console.print("interrupted")
    finally:
        try:
            emu.stop()
        except RigError as exc:
            failed = exc
        if probe is not None:
            probe.stop()
        _close_live(page, live_hold)
    console.print(escape(f"RSI: {emu.state}; counters: {emu.counters()}"))
    for name, st in emu.latency().items():
        if st is not None:
            console.print(
                f"{name}: p50 {st.p50:.0f}, p99 {st.p99:.0f}, p99.9 {st.p99_9:.0f}, "
                f"max {st.max:.0f} (n = {st.n})"
            )
    if failed is not None:
        err_console.print(f"[red]RigError:[/red] {escape(str(failed))}")
        raise typer.Exit(3)


def _severities(text: str) -> tuple[int, ...]:
    """``--severities``: comma-separated 1, 2 or 3 (a BadParameter naming the option)."""
    out = []
    for part in text.split(","):
        try:
            v = int(part.strip())
        except ValueError:
            v = None
        if v not in (1, 2, 3):
            raise typer.BadParameter(
                f"each must be 1, 2 or 3, got {part.strip()!r}", param_hint="--severities"
            )
        out.append(v)
    return tuple(out)


@app.command()
def faults(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file")],
    out: Annotated[
        Path, typer.Option(help="output directory (faults.json)", callback=_out_dir)
    ] = Path("out/faults"),
    kinds: Annotated[
        str | None, typer.Option(help="comma-separated fault kinds (default: all)")
    ] = None,
    severities: Annotated[str, typer.Option(help="comma-separated severities 1..3")] = "1,2,3",
    strategies: Annotated[str, typer.Option(help="with and without a strategy")] = "paper,none",
    port: Annotated[
        int, typer.Option(help="emulator RSI port on 127.0.0.1 (Net F/T: +1); 0: OS-assigned")
    ] = 0,
) -> None:
    """Run the fault matrix: every fault at three severities, with and without a strategy.

    Sensor and robot faults go through the rig emulator on 127.0.0.1, motion
    and controller faults through the SimDriver. Writes OUT/faults.json and
    prints the table; exits 1 if a row crashed, let a NaN into the dynamics or
    met another action than the policy's (spacehil.faults).
    """
    from .faults.matrix import check_rows, print_table, run_matrix

    try:
        rows = run_matrix(
            scenario, out, kinds=None if kinds is None else tuple(kinds.split(",")),
            severities=_severities(severities),
            strategies=tuple(strategies.split(",")), port=port,
            progress=lambda r: err_console.print(
                escape(f"{r['fault']} s{r['severity']} {r['strategy']}: {r['action']} "
                       f"(expected {r['expected_action']}), {r['wall_s']:.1f} s")
            ),
        )  # fmt: skip
    except (ConfigError, ValueError) as exc:
        err_console.print(f"[red]ConfigError:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from None
    print_table(rows, console)
    bad = check_rows(rows)
    console.print(f"{len(rows) - len(bad)} of {len(rows)} rows pass; written to {out}/faults.json")
    for line in bad:
        err_console.print(f"[red]{escape(line)}[/red]")
    if bad:
        raise typer.Exit(1)


@app.command()
def soak(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file")],
    duration: Annotated[float, typer.Option(help="length of the soak [s]")] = 3600.0,
    every: Annotated[float, typer.Option(help="one random fault every this long [s]")] = 60.0,
    segment: Annotated[
        float, typer.Option(help="longest segment (one runner run) [s]", callback=_positive)
    ] = 300.0,
    out: Annotated[
        Path, typer.Option(help="output directory (soak.json)", callback=_out_dir)
    ] = Path("out/soak"),
    cycle_ms: Annotated[float, typer.Option(help="RSI cycle [ms] (4: IPO_FAST)")] = 4.0,
    strategy: Annotated[str, typer.Option(help="compensation strategy")] = "paper",
    seed: Annotated[int, typer.Option(help="seed of the fault draws", min=0)] = 1,
    port: Annotated[
        int, typer.Option(help="emulator RSI port on 127.0.0.1 (Net F/T: +1); 0: OS-assigned")
    ] = 0,
) -> None:
    """Soak: the rig emulator against the runner on 127.0.0.1, a random fault every EVERY s.

    Records resident memory, per-minute latency statistics and every fault
    handled; a fault that ends in a safe stop ends its segment and a new one
    starts. Writes OUT/soak.json; exits 1 on an unhandled fault (an exception,
    a crash, or a NaN into the dynamics).
    """
    from .faults.soak import print_summary, run_soak

    try:
        report = run_soak(
            scenario, duration, out, every_s=every, segment_s=max(segment, every),
            cycle_s=cycle_ms * 1e-3,
            strategy=strategy, seed=seed, port=port,
            progress=lambda line: err_console.print(escape(line)),
        )  # fmt: skip
    except (ConfigError, ValueError) as exc:
        err_console.print(f"[red]ConfigError:[/red] {escape(str(exc))}")
        raise typer.Exit(2) from None
    print_summary(report, console)
    if report["unhandled_faults"]:
        raise typer.Exit(1)


if __name__ == "__main__":  # pragma: no cover
    main()
