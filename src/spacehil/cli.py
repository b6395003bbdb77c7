"""Command line: ``spacehil run SCENARIO [--strategy none] [--out DIR]``.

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
from rich.table import Table

from .errors import ConfigError, RunFault

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    help="spacehil: hardware-in-the-loop simulation of space robotic contact.",
)
console = Console(width=None if sys.stdout.isatty() else 120)
err_console = Console(stderr=True)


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
        table.add_column(name, justify="right", no_wrap=True)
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
    c = summary.get("counters", {})
    console.print(
        f"status: {summary['status']}; sensor faults: {c.get('sensor_faults', 0)}; "
        f"ticks with an axis at its speed/acceleration limit: {c.get('axis_limited_ticks', 0)}"
    )


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file")],
    strategy: Annotated[str | None, typer.Option(help="compensation strategy")] = None,
    out: Annotated[
        Path | None, typer.Option(help="output directory (default out/<name>_<strategy>)")
    ] = None,
    truth: Annotated[bool, typer.Option(help="also simulate the ground truth")] = True,
    plots: Annotated[bool, typer.Option(help="write PNG plots")] = True,
    set_: Annotated[
        list[str] | None, typer.Option("--set", help="override a field: key.path=value")
    ] = None,
) -> None:
    """Run the HIL loop and the ground truth on SCENARIO; print and save the results."""
    from .runner import run as run_scenario

    try:
        updates = _parse_sets(set_)
        res = run_scenario(scenario, strategy, truth=truth, quiet=False, **updates)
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
    res.save(out_dir, plots=plots)
    print_collision_table(res.summary)
    console.print(f"results written to {out_dir}/")
    if fault is None and res.summary.get("stopped_early"):
        console.print(
            f"[yellow]the test was stopped at t = {res.summary['duration_s']:.3f} s: "
            f"{res.summary['status']}[/yellow]"
        )
    if fault is not None:
        err_console.print(f"[red]RunFault:[/red] {fault} (partial results saved)")
        raise typer.Exit(3)


@app.command()
def version() -> None:
    """Print the installed version."""
    from . import __version__

    console.print(__version__)


if __name__ == "__main__":  # pragma: no cover
    app()
