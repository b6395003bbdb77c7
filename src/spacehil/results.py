"""Saving and loading run results: ``summary.json`` and ``timeseries.parquet``.

Layout of a result directory::

    DIR/summary.json          collisions, truth.collisions, scenario, version, ...
    DIR/timeseries.parquet    one row per tick: the loop's columns
                              (spacehil.loop.COLUMNS) and the ground truth's
                              (``truth_*``), units in the column names
    DIR/*.png                 plots (spacehil.plots), rebuilt from the two files

The Parquet schema metadata carries ``spacehil.units`` (column -> unit) and
``spacehil.scenario`` (the scenario as JSON), so a file explains itself.
Not real-time safe.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

__all__ = [
    "save_result",
    "load_result",
    "LoadedResult",
    "TRUTH_COLUMNS",
    "unit_of",
    "read_json_manifest",
]

TRUTH_COLUMNS = (
    "truth_x_m",
    "truth_y_m",
    "truth_z_m",
    "truth_vx_mps",
    "truth_vy_mps",
    "truth_vz_mps",
    "truth_Fx_N",
    "truth_Fy_N",
    "truth_Fz_N",
    "truth_Mx_Nm",
    "truth_My_Nm",
    "truth_Mz_Nm",
    "truth_kinetic_energy_J",
)

_UNITS = {
    "_Ns_per_m": "N s/m",
    "_N_per_m": "N/m",
    "_mps": "m/s",
    "_radps": "rad/s",
    "_rad": "rad",
    "_Nm": "N m",
    "_N": "N",
    "_J": "J",
    "_m": "m",
    "_s": "s",
}


def unit_of(column: str) -> str:
    """Unit of a column from its name suffix (``"1"`` for dimensionless).

    The longest matching suffix wins (``k_hat_N_per_m`` is N/m, not m).
    """
    for suffix, unit in sorted(_UNITS.items(), key=lambda kv: -len(kv[0])):
        if column.endswith(suffix):
            return unit
    return "1"


def _clean(x: Any) -> Any:
    """JSON-safe: NaN/inf -> None, numpy scalars -> Python."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _truth_columns(result) -> dict[str, np.ndarray]:
    tr = result.truth
    n = len(result.series["t_s"])
    if tr is None:
        return {}
    cols = {}
    blocks = (tr.tool_position_m, tr.tool_velocity_mps, tr.force_N, tr.moment_Nm)
    names = iter(TRUTH_COLUMNS)
    for block in blocks:
        for j in range(3):
            cols[next(names)] = block[:n, j]
    cols[next(names)] = tr.kinetic_energy_J[:n]
    return cols


def save_result(result, out_dir: str | Path, plots: bool = True) -> Path:
    """Write a :class:`~spacehil.runner.RunResult` to ``out_dir`` (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(_clean(result.summary), indent=2) + "\n")
    cols = dict(result.series)
    cols.update(_truth_columns(result))
    table = pa.table({k: pa.array(np.asarray(v, dtype=np.float64)) for k, v in cols.items()})
    meta = {
        b"spacehil.units": json.dumps({k: unit_of(k) for k in cols}).encode(),
        b"spacehil.scenario": json.dumps(result.summary.get("scenario", {})).encode(),
        b"spacehil.version": str(result.summary.get("software", {}).get("version", "")).encode(),
    }
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), **meta})
    pq.write_table(table, out / "timeseries.parquet", compression="zstd")
    if plots:
        from .plots import plot_run

        plot_run(load_result(out), out)
    return out


class LoadedResult:
    """A result directory read back: ``summary`` (dict) and ``series`` (dict of arrays)."""

    def __init__(self, path: Path, summary: dict, series: dict[str, np.ndarray], units: dict):
        self.path = path
        self.summary = summary
        self.series = series
        self.units = units

    def __repr__(self) -> str:
        return f"LoadedResult({str(self.path)!r}, {len(self.series.get('t_s', []))} ticks)"


def load_result(path: str | Path) -> LoadedResult:
    """Read ``summary.json`` and ``timeseries.parquet`` of a result directory.

    Raises
    ------
    spacehil.errors.ConfigError
        Naming the folder or the file and what is wrong with it (missing,
        not a folder, not valid JSON or Parquet, no units), so that a damaged
        result is told apart from a bug.
    """
    import pyarrow as pa

    from .errors import ConfigError

    p = Path(path)
    if not p.is_dir():
        why = "is a file, not a result folder" if p.exists() else "no such result folder"
        raise ConfigError(f"{p}: {why} (spacehil run ... --out DIR writes one)")
    for name in ("summary.json", "timeseries.parquet"):
        if not (p / name).is_file():
            raise ConfigError(f"{p}: not a result folder (no {name})")
    try:
        summary = json.loads((p / "summary.json").read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p / 'summary.json'}: not valid JSON: {exc}") from None
    if not isinstance(summary, dict):
        raise ConfigError(f"{p / 'summary.json'}: not a run's summary (a {type(summary).__name__})")
    try:
        table = pq.read_table(p / "timeseries.parquet")
    except (pa.ArrowException, OSError) as exc:
        raise ConfigError(
            f"{p / 'timeseries.parquet'}: not a readable Parquet file: {exc}"
        ) from None
    meta = table.schema.metadata or {}
    try:
        units = json.loads(meta.get(b"spacehil.units", b"{}"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(
            f"{p / 'timeseries.parquet'}: its units metadata is not JSON: {exc}"
        ) from None
    series = {name: table.column(name).to_numpy() for name in table.column_names}
    return LoadedResult(p, summary, series, units)


def read_json_manifest(folder: str | Path, name: str, kind: str, what: str, make: str) -> dict:
    """Read the JSON manifest ``name`` of an output folder, checking its ``kind``.

    Parameters
    ----------
    folder : path
        The output folder.
    name : str
        The manifest's file name (``compare.json``, ``sweep.json``).
    kind : str
        The ``"kind"`` it must declare (``"spacehil.compare"``, ...).
    what : str
        What the folder is, for the messages ("a comparison directory").
    make : str
        The command that makes one, for the messages.

    Returns
    -------
    dict

    Raises
    ------
    spacehil.errors.ConfigError
        If the folder holds no manifest, or not valid JSON, or one of another kind.
    """
    from .errors import ConfigError

    path = Path(folder) / name
    if not path.is_file():
        raise ConfigError(f"{folder}: not {what} (no {name}; make one with `{make}`)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(data, dict) or data.get("kind") != kind:
        raise ConfigError(f"{path}: not a {kind.replace('.', ' ')} manifest")
    return data
