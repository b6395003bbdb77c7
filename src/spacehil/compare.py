"""Compare compensation strategies on a scenario (or on every point of a sweep).

:func:`compare` simulates the ground truth of each point once, runs every
strategy on it with that truth (it does not depend on the strategy), saves
every run and writes the comparison's own files. Layout of a comparison
directory::

    DIR/compare.json              the manifest: scenario, sweep, points, runs and
                                  their statuses (everything figures/report need)
    DIR/comparison.csv            one row per (point, strategy, collision n): CoV, CoF,
                                  and the fidelity against the truth per collision
    DIR/fidelity.csv              one row per (point, strategy): the fidelity over the
                                  first N collisions and the energy error of the run
    DIR/identification.csv        one row per (point, strategy) that identifies
    DIR/<strategy>/               a single scenario's runs (RunResult.save)
    DIR/<point>/<strategy>/       a sweep's runs, one folder per point
    DIR/figures/*.png             the paper's figures (spacehil.figures)

A run that stops at a fault (:class:`~spacehil.errors.RunFault`) does not stop
the comparison: its partial result is saved and its status is ``"fault"``.
A safety stop (the test stopped, as on the testbed) is ``"stopped"``; a run
that went to the end is ``"ok"``.

Offline, not real-time.
"""

from __future__ import annotations

import csv
import json
import math
import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from . import __version__
from .compensation import strategy_names
from .config import Scenario, as_scenario
from .errors import ConfigError, SpacehilError
from .metrics import collision_table, truth_collision_table
from .runner import RunResult, _v0, simulate_scenario_truth
from .truth import TruthResult

__all__ = [
    "compare",
    "CompareResult",
    "PointResult",
    "StrategyRun",
    "point_dirname",
    "parse_strategies",
    "load_manifest",
    "MANIFEST",
    "COMPARISON_CSV",
    "IDENTIFICATION_CSV",
    "FIDELITY_CSV",
    "COMPARISON_COLUMNS",
    "IDENTIFICATION_COLUMNS",
    "FIDELITY_COLUMNS",
    "STATUS_OK",
    "STATUS_STOPPED",
    "STATUS_FAULT",
]

MANIFEST = "compare.json"
COMPARISON_CSV = "comparison.csv"
IDENTIFICATION_CSV = "identification.csv"
FIDELITY_CSV = "fidelity.csv"
MANIFEST_FORMAT = 1

STATUS_OK = "ok"  #: ran to the end
STATUS_STOPPED = "stopped"  #: safety stop (force or speed limit): ended gracefully
STATUS_FAULT = "fault"  #: RunFault (unreachable pose, joint limit, ...): partial result

_FIDELITY_ROW_KEYS = (
    "peak_contact_force_N",
    "peak_force_error_N",
    "peak_force_rel_error",
    "duration_s",
    "truth_duration_s",
    "duration_error_s",
    "rebound_direction_error_deg",
    "angular_speed_out_radps",
    "truth_angular_speed_out_radps",
    "angular_velocity_error_radps",
    "energy_rel_error",
)
COMPARISON_COLUMNS = (
    "point",
    "value",
    "strategy",
    "n",
    "t_start_s",
    "speed_in_mps",
    "speed_out_mps",
    "cov",
    "truth_cov",
    "cov_error",
    "cof",
    "truth_cof",
    "peak_force_N",
    "truth_peak_force_N",
    *_FIDELITY_ROW_KEYS,
    "status",
)
"""The columns of ``comparison.csv``. After the CoV and CoF columns, the per-collision
fidelity against the truth (:func:`spacehil.metrics.fidelity_table`; the run's
``summary["fidelity"]["collisions"]``): ``peak_contact_force_N`` (peak of the true
contact force of the rendered collision), ``peak_force_error_N`` and
``peak_force_rel_error`` (against ``truth_peak_force_N``), ``duration_s``,
``truth_duration_s`` and ``duration_error_s`` (real contact), the
``rebound_direction_error_deg``, the norms of the relative angular velocity after the
collision ``angular_speed_out_radps`` and ``truth_angular_speed_out_radps`` and the
norm of their difference ``angular_velocity_error_radps``, and the
``energy_rel_error`` (kinetic energy after the collision against the truth's, over
the initial kinetic energy)."""

_FIDELITY_RUN_KEYS = (
    "n_collisions",
    "n_truth",
    "n_expected",
    "n_compared",
    "max_abs_cov_error",
    "max_abs_peak_force_rel_error",
    "max_abs_duration_error_s",
    "max_rebound_direction_error_deg",
    "max_angular_velocity_error_radps",
    "max_abs_energy_rel_error",
    "energy_rel_error",
    "t_final_s",
    "run_on_collisions",
    "scored_until_s",
)
FIDELITY_COLUMNS = ("point", "value", "strategy", *_FIDELITY_RUN_KEYS, "status")
"""The columns of ``fidelity.csv`` (:func:`spacehil.metrics.fidelity_summary`): over
the first ``n_collisions`` collisions of the truth, the largest errors, and the
energy error at the run's last tick ``t_final_s``. ``run_on_collisions``: how many of
the compared collisions came only after the scenario's end, in the same run carried
on until ``scored_until_s`` (:func:`spacehil.runner.run_on`; 0 where the run's own
were enough)."""

_ID_KEYS = (
    "n_collisions",
    "stiffness_mean_N_per_m",
    "stiffness_std_N_per_m",
    "stiffness_max_rel_error",
    "damping_mean_Ns_per_m",
    "damping_std_Ns_per_m",
    "negative_damping_fraction",
    "contact_frequency_Hz",
)
IDENTIFICATION_COLUMNS = (
    "point",
    "value",
    "strategy",
    *_ID_KEYS,
    "contact_frequency_nominal_Hz",
    "status",
)

Progress = Callable[[str], None]


@dataclass
class StrategyRun:
    """One strategy's run at one point.

    ``result`` is None only for a fault before the first tick (nothing to
    save); ``path`` is then None as well.
    """

    strategy: str
    status: str
    message: str
    result: RunResult | None
    path: Path | None
    wall_s: float

    @property
    def summary(self) -> dict | None:
        """The run's summary (``RunResult.summary``), or None without a result."""
        return self.result.summary if self.result is not None else None


@dataclass
class PointResult:
    """One point of the comparison (the scenario itself when there is no sweep)."""

    index: int
    label: str
    value: Any
    scenario: Scenario
    dirname: str  # "" for a single scenario
    truth: TruthResult
    runs: dict[str, StrategyRun] = field(default_factory=dict)

    @property
    def truth_collisions(self) -> list[dict]:
        """The collision table of the ground truth (:func:`truth_collision_table`)."""
        return truth_collision_table(self.truth.collisions, _v0(self.scenario))


@dataclass
class CompareResult:
    """What :func:`compare` did: the points, their runs, the files it wrote."""

    scenario: Scenario
    out_dir: Path
    points: list[PointResult]
    manifest: dict
    rows: list[dict]
    identification_rows: list[dict]
    wall_s: float = 0.0

    @property
    def faults(self) -> list[tuple[str, str, str]]:
        """``[(point label, strategy, message), ...]`` of the runs that faulted."""
        return [
            (p.label, r.strategy, r.message)
            for p in self.points
            for r in p.runs.values()
            if r.status == STATUS_FAULT
        ]


def _format_value(value: Any) -> str:
    if isinstance(value, list | tuple):
        return ",".join(_format_value(v) for v in value)
    if isinstance(value, float):
        return repr(value)
    return str(value)


def point_dirname(parameter: str, value: Any) -> str:
    """Filesystem-safe folder name of a sweep point, e.g. ``servicer.mass_kg=1000.0``."""
    name = f"{parameter}={_format_value(value)}"
    return re.sub(r"[^A-Za-z0-9._=,+-]", "_", name)


def _status_of(summary: dict) -> str:
    return STATUS_STOPPED if summary.get("stopped_early") else STATUS_OK


def _run_one(point: Scenario, strategy: str, truth: TruthResult, quiet: bool) -> StrategyRun:
    """One strategy on one point, through the sweeps' :func:`spacehil.sweep.run_point`."""
    from .sweep import run_point

    row = run_point(
        {
            "scenario": point,
            "updates": {"strategy": strategy},
            "truth": truth,
            "log": "memory",
            "noise_thread": True,
            "quiet": quiet,
            "keep_result": True,
        }
    )
    if row["status"] not in (STATUS_OK, STATUS_STOPPED, STATUS_FAULT):
        raise SpacehilError(f"{point.name}, strategy {strategy}: {row['message']}")
    return StrategyRun(strategy, row["status"], row["message"], row.pop("result", None), None,
                       row["wall_s"])  # fmt: skip


def _csv_value(x: Any) -> Any:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return ""
    return x


def _norm(v: Any) -> float | None:
    if v is None:
        return None
    return math.sqrt(sum(float(x) ** 2 for x in v))


def _comparison_rows(p: PointResult, r: StrategyRun) -> list[dict]:
    if r.result is not None and r.summary.get("comparison"):
        table = r.summary["comparison"]
    else:
        rendered = r.summary["collisions"] if r.result is not None else []
        table = collision_table(rendered, p.truth_collisions)
    fid = []
    if r.result is not None:
        fid = (r.summary.get("fidelity") or {}).get("collisions") or []
    by_n = {f["n"]: f for f in fid}
    rows = []
    for row in table:
        out = {"point": p.label, "value": p.value, "strategy": r.strategy, "status": r.status}
        f = dict(by_n.get(row["n"], {}))
        f["angular_speed_out_radps"] = _norm(f.get("angular_velocity_out_radps"))
        f["truth_angular_speed_out_radps"] = _norm(f.get("truth_angular_velocity_out_radps"))
        for key in COMPARISON_COLUMNS:
            if key not in out:
                out[key] = f.get(key) if key in _FIDELITY_ROW_KEYS else row.get(key)
        rows.append(out)
    return rows


def _fidelity_row(p: PointResult, r: StrategyRun) -> dict | None:
    if r.result is None or not r.summary.get("fidelity"):
        return None
    fid = r.summary["fidelity"]
    row = {"point": p.label, "value": p.value, "strategy": r.strategy}
    row.update({k: fid.get(k) for k in _FIDELITY_RUN_KEYS})
    row["status"] = r.status
    return row


def _identification_row(p: PointResult, r: StrategyRun) -> dict | None:
    if r.result is None or "identification" not in r.summary:
        return None
    ident = r.summary["identification"]
    row = {"point": p.label, "value": p.value, "strategy": r.strategy}
    row.update({k: ident.get(k) for k in _ID_KEYS})
    row["contact_frequency_nominal_Hz"] = r.summary.get("contact_frequency_nominal_Hz")
    row["status"] = r.status
    return row


def _write_csv(path: Path, columns: Sequence[str], rows: list[dict]) -> None:
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns))
        w.writeheader()
        for row in rows:
            w.writerow({k: _csv_value(row.get(k)) for k in columns})


def _manifest(
    sc: Scenario, source: str | None, points: list[PointResult], strategies: Sequence[str]
) -> dict:
    from .metrics import contact_frequency

    sweep = None
    if sc.sweep is not None:
        sweep = {
            "parameter": sc.sweep.parameter,
            "label": sc.sweep.label,
            "values": list(sc.sweep.values),
        }
    pts = []
    for p in points:
        runs = {}
        for name, r in p.runs.items():
            s = r.summary
            runs[name] = {
                "path": r.path.as_posix() if r.path is not None else None,
                "status": r.status,
                "message": r.message,
                "duration_s": s["duration_s"] if s else 0.0,
                "n_collisions": len(s["collisions"]) if s else 0,
                "wall_s": r.wall_s,
                "fidelity": (
                    {k: s["fidelity"].get(k) for k in _FIDELITY_RUN_KEYS}
                    if s and s.get("fidelity")
                    else None
                ),
            }
        c = p.scenario.contact
        pts.append(
            {
                "index": p.index,
                "label": p.label,
                "value": p.value,
                "name": p.scenario.name,
                "dir": p.dirname or ".",
                "contact_frequency_nominal_Hz": contact_frequency(
                    c.stiffness_N_per_m, p.scenario.servicer.mass_kg, p.scenario.target.mass_kg
                ),
                "stiffness_N_per_m": c.stiffness_N_per_m,
                "damping_Ns_per_m": c.damping_Ns_per_m,
                "initial_speed_mps": _v0(p.scenario),
                "truth_collisions": p.truth_collisions,
                "runs": runs,
            }
        )
    return {
        "kind": "spacehil.compare",
        "format": MANIFEST_FORMAT,
        "software": {"name": "spacehil", "version": __version__},
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "scenario": {
            "name": sc.name,
            "description": sc.description,
            "source": source,
            "config": sc.model_dump(mode="json"),
        },
        "sweep": sweep,
        "strategies": list(strategies),
        "points": pts,
        "files": {
            "comparison": COMPARISON_CSV,
            "identification": IDENTIFICATION_CSV,
            "fidelity": FIDELITY_CSV,
        },
    }


def parse_strategies(strategies: Sequence[str] | str | None) -> list[str]:
    """Strategy names from a list or a comma-separated string (None: all registered).

    Raises
    ------
    ConfigError
        For an unknown name or an empty list.
    """
    known = strategy_names()
    if strategies is None:
        return list(known)
    if isinstance(strategies, str):
        strategies = strategies.split(",")
    if not isinstance(strategies, list | tuple) or not all(isinstance(s, str) for s in strategies):
        raise ConfigError(f"strategies: expected names (a list or 'a,b'), got {strategies!r}")
    names = [s.strip() for s in strategies if s.strip()]
    if not names:
        raise ConfigError("strategies: at least one strategy is needed")
    unknown = [s for s in names if s not in known]
    if unknown:
        raise ConfigError(
            f"strategies: unknown {', '.join(map(repr, unknown))}; known: {', '.join(known)}"
        )
    return list(dict.fromkeys(names))  # unique, in the given order


def compare(
    scenario: Scenario | str | Path,
    out_dir: str | Path,
    strategies: Sequence[str] | str | None = None,
    progress: Progress | None = None,
    *,
    plots: bool = True,
    quiet: bool = True,
    **updates: Any,
) -> CompareResult:
    """Run every strategy on every point of ``scenario``; save everything to ``out_dir``.

    Parameters
    ----------
    scenario : Scenario or path to a TOML file
        With or without a ``[sweep]``.
    out_dir : path
        Created if needed (see the module docstring for its layout).
    strategies : list of names, or a comma-separated string, optional
        Default: every registered strategy (:func:`spacehil.compensation.strategy_names`).
    progress : callable(str), optional
        Called with one line before the ground truth of each point and after
        each run (e.g. ``print``).
    plots : bool
        Also write each run's own PNG plots (:func:`spacehil.plots.plot_run`).
        The comparison's figures are made separately,
        :func:`spacehil.figures.make_figures`.
    quiet : bool
        Passed to :func:`spacehil.runner.run`.
    **updates
        Dotted-path overrides applied to the scenario before expanding it.

    Raises
    ------
    ConfigError
        Before anything is run or written, for an invalid scenario or an
        unknown strategy. A :class:`~spacehil.errors.RunFault` is never raised.
    """
    t_start = time.perf_counter()
    source = None
    if isinstance(scenario, Scenario):
        sc = scenario.with_updates(**updates) if updates else scenario
    else:
        source = str(scenario)
        sc = as_scenario(scenario)
        sc = sc.with_updates(**updates) if updates else sc
    names = parse_strategies(strategies)
    if progress is not None and not callable(progress):
        raise ConfigError(f"progress: must be a callable or None, got {progress!r}")
    expanded = sc.expand()  # validates every point before anything is written
    say = progress or (lambda _msg: None)

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    points: list[PointResult] = []
    used: set[str] = set()
    for i, (label, point) in enumerate(expanded):
        value = sc.sweep.values[i] if sc.sweep is not None else None
        dirname = ""
        if sc.sweep is not None:
            dirname = point_dirname(sc.sweep.parameter, value)
            if dirname in used:
                dirname = f"{dirname}_{i}"
            used.add(dirname)
        where = f"point {i + 1}/{len(expanded)} {label}: " if label else ""
        say(f"{where}ground truth ...")
        t0 = time.perf_counter()
        truth = simulate_scenario_truth(point)
        say(
            f"{where}ground truth: {len(truth.collisions)} collisions "
            f"({time.perf_counter() - t0:.1f} s)"
        )
        p = PointResult(i, label, value, point, dirname, truth)
        for name in names:
            r = _run_one(point, name, truth, quiet)
            if r.result is not None:
                rel = Path(dirname, name) if dirname else Path(name)
                r.result.save(out / rel, plots=plots)
                r.path = rel
            p.runs[name] = r
            n_coll = len(r.summary["collisions"]) if r.summary else 0
            say(
                f"{where}{name}: {r.status}, {n_coll} collisions ({r.wall_s:.1f} s)"
                + (f" - {r.message}" if r.status != STATUS_OK else "")
            )
        points.append(p)

    rows = [row for p in points for r in p.runs.values() for row in _comparison_rows(p, r)]
    id_rows = [
        row
        for p in points
        for r in p.runs.values()
        if (row := _identification_row(p, r)) is not None
    ]
    fid_rows = [
        row for p in points for r in p.runs.values() if (row := _fidelity_row(p, r)) is not None
    ]
    _write_csv(out / COMPARISON_CSV, COMPARISON_COLUMNS, rows)
    _write_csv(out / IDENTIFICATION_CSV, IDENTIFICATION_COLUMNS, id_rows)
    _write_csv(out / FIDELITY_CSV, FIDELITY_COLUMNS, fid_rows)
    manifest = _manifest(sc, source, points, names)
    manifest["wall_s"] = time.perf_counter() - t_start
    (out / MANIFEST).write_text(json.dumps(_json_safe(manifest), indent=2) + "\n")
    return CompareResult(sc, out, points, manifest, rows, id_rows, manifest["wall_s"])


def _json_safe(x: Any) -> Any:
    from .results import _clean

    return _clean(x)


def load_manifest(compare_dir: str | Path) -> dict:
    """Read ``compare.json`` of a comparison directory.

    Raises
    ------
    ConfigError
        If the directory holds no (readable) manifest.
    """
    from .results import read_json_manifest

    return read_json_manifest(
        compare_dir, MANIFEST, "spacehil.compare", "a comparison directory",
        "spacehil compare SCENARIO --out DIR",
    )  # fmt: skip
