"""The results folder of a sweep: a Parquet dataset written batch by batch, and resume.

Layout::

    DIR/sweep.json                 the sweep (spec, axes, base scenario, fingerprint)
    DIR/results/part-<id>.parquet  the rows of one batch of finished tasks
    DIR/maps/*.png                 the stability maps (spacehil sweep-report)

Each task (one run, one row) has an id from its values
(:func:`spacehil.sweep.points.task_id`). The executor sends tasks to the
workers in batches and writes one Parquet file per finished batch, named by
a hash of its task ids: one file per run would cost more than the runs'
bookkeeping is worth (10,000 one-row files take about 5 s to write and 4 s to
read back here, against a 60 s budget for the runs themselves). A file is
written under a temporary name and renamed when complete, so a sweep killed at
any moment leaves only whole files; the tasks of the batches in flight at
that moment are lost and run again on restart.

Resume: a restarted sweep reads the task ids of the files already there
(:func:`finished_ids`) and runs only the others; the final table
(:func:`final_table`) is read from all files, so an interrupted and resumed
sweep gives the same table as an uninterrupted one (the measured
``wall_s`` aside). ``sweep.json`` holds the fingerprint of what every point
shares (the base scenario with ``[set]``): a folder written by a different
sweep is refused, not mixed in. Axes may grow: the points a grown grid shares
with the old one are not run again.

Not real-time code.
"""

from __future__ import annotations

import hashlib
import json
import os
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ConfigError
from .run import ROW_FIELDS

__all__ = [
    "MANIFEST",
    "RESULTS",
    "row_schema",
    "write_batch",
    "finished_ids",
    "read_rows",
    "final_table",
    "write_manifest",
    "read_manifest",
]

MANIFEST = "sweep.json"
RESULTS = "results"
MANIFEST_FORMAT = 1

_TYPES = {
    "string": pa.string(),
    "int64": pa.int64(),
    "double": pa.float64(),
    "bool": pa.bool_(),
    "list<double>": pa.list_(pa.float64()),
}


def _axis_type(values: list[Any]) -> pa.DataType:
    if all(isinstance(v, bool) for v in values):
        return pa.bool_()
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return pa.int64()
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return pa.float64()
    return pa.string()


def row_schema(axis_values: dict[str, list[Any]]) -> pa.Schema:
    """Return the Arrow schema of a sweep's rows: task id, the axes, then the run's fields.

    Parameters
    ----------
    axis_values : dict of str -> list
        Each axis's values (their Python types give the column's type; a
        mixed or non-numeric axis is a string column). ``strategy`` and
        ``seed`` are columns whether they are axes or not.

    Returns
    -------
    pyarrow.Schema
    """
    fixed = dict(ROW_FIELDS)
    fields = [pa.field("task_id", pa.string())]
    for name, values in axis_values.items():
        if name in fixed:
            continue
        fields.append(pa.field(name, _axis_type(values)))
    fields += [pa.field(n, _TYPES[t]) for n, t in ROW_FIELDS if n != "task_id"]
    return pa.schema(fields)


def _coerce(row: dict, schema: pa.Schema) -> dict:
    out = {}
    for f in schema:
        v = row.get(f.name)
        if v is not None and pa.types.is_string(f.type) and not isinstance(v, str):
            v = str(v)
        out[f.name] = v
    return out


def write_batch(out_dir: str | Path, rows: list[dict], schema: pa.Schema) -> Path:
    """Write the rows of one finished batch to ``results/part-<id>.parquet``, atomically.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.
    rows : list of dict
        Rows of :func:`spacehil.sweep.run_point` (extra keys are dropped).
    schema : pyarrow.Schema
        :func:`row_schema`.

    Returns
    -------
    Path
        The file written.
    """
    folder = Path(out_dir) / RESULTS
    folder.mkdir(parents=True, exist_ok=True)
    ids = ",".join(sorted(r["task_id"] for r in rows))
    name = f"part-{hashlib.sha1(ids.encode()).hexdigest()[:16]}.parquet"
    table = pa.Table.from_pylist([_coerce(r, schema) for r in rows], schema=schema)
    tmp = folder / f".{name}.{os.getpid()}.tmp"
    pq.write_table(table, tmp)
    path = folder / name
    os.replace(tmp, path)
    return path


def _parts(out_dir: str | Path) -> list[Path]:
    folder = Path(out_dir) / RESULTS
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.glob("part-*.parquet"))


def _read_part(path: Path, columns: list[str] | None = None) -> pa.Table:
    """One results file; a ConfigError naming it if it cannot be read (a damaged file).

    The parts are written atomically, so a damaged one was damaged afterwards;
    its rows are not guessed at: the message says how to run its tasks again.
    """
    try:
        return pq.read_table(path, columns=columns)
    except (pa.ArrowException, OSError) as exc:
        raise ConfigError(
            f"{path}: not a readable results file ({type(exc).__name__}: {exc}); move it out of "
            f"the folder and run the sweep again to redo its tasks"
        ) from None


def finished_ids(out_dir: str | Path) -> set[str]:
    """Return the ids of the tasks whose rows are already in the folder.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.

    Returns
    -------
    set of str
    """
    ids: set[str] = set()
    for p in _parts(out_dir):
        ids.update(_read_part(p, columns=["task_id"]).column(0).to_pylist())
    return ids


def read_rows(out_dir: str | Path) -> pa.Table | None:
    """Read every row in the folder (all batches), or None when there is none.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.

    Returns
    -------
    pyarrow.Table or None
        Each task once (the first file's row if a task was written twice).
    """
    parts = _parts(out_dir)
    if not parts:
        return None
    table = pa.concat_tables([_read_part(p) for p in parts], promote_options="permissive")
    ids = table.column("task_id").to_pylist()
    seen: set[str] = set()
    keep = []
    for i, t in enumerate(ids):
        if t not in seen:
            seen.add(t)
            keep.append(i)
    if len(keep) != len(ids):
        table = table.take(pa.array(keep))
    return table


def final_table(out_dir: str | Path, ids: list[str], schema: pa.Schema) -> pa.Table:
    """Return the sweep's table: one row per task of ``ids``, in that order.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.
    ids : list of str
        The task ids of the sweep's points, in the sweep's order; a task
        without a row is left out, a row of a task not in ``ids`` too.
    schema : pyarrow.Schema
        :func:`row_schema` (the table is cast to it).

    Returns
    -------
    pyarrow.Table
    """
    table = read_rows(out_dir)
    if table is None:
        return schema.empty_table()
    index = {t: i for i, t in enumerate(table.column("task_id").to_pylist())}
    order = [index[t] for t in ids if t in index]
    table = table.take(pa.array(order, type=pa.int64()))
    return table.select(schema.names).cast(schema)


def check_manifest(out_dir: str | Path, fingerprint: str) -> None:
    """Refuse a folder whose ``sweep.json`` is another sweep's, beside results; write nothing.

    :func:`write_manifest` calls it first; :func:`spacehil.sweep.sweep` also calls it
    before it starts its workers, so that nothing is written for a sweep that
    cannot start.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.
    fingerprint : str
        :meth:`spacehil.sweep.SweepSpec.fingerprint`.

    Raises
    ------
    ConfigError
        If the folder holds the results of a sweep with another fingerprint, or
        results beside a ``sweep.json`` that cannot be read.
    """
    out = Path(out_dir)
    path = out / MANIFEST
    if path.is_file():
        try:
            old = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            if _parts(out):  # results of a sweep that cannot be told: not overwritten
                raise ConfigError(
                    f"{path}: not valid JSON ({exc}), beside results: which sweep they are "
                    "cannot be told; use another --out, or mend or delete the folder"
                ) from None
            old = {}
        if not isinstance(old, dict):
            old = {}
        if old.get("fingerprint") != fingerprint and _parts(out):
            raise ConfigError(
                f"{out}: holds the results of another sweep (its base scenario or [set] "
                "differs); use another --out, or delete the folder"
            )


def write_manifest(out_dir: str | Path, described: dict, fingerprint: str, n_points: int) -> None:
    """Write ``sweep.json``, or check that the one there is the same sweep's.

    Parameters
    ----------
    out_dir : path
        The sweep's folder (created if needed).
    described : dict
        :meth:`spacehil.sweep.SweepSpec.describe`.
    fingerprint : str
        :meth:`spacehil.sweep.SweepSpec.fingerprint`.
    n_points : int
        Points of the sweep.

    Raises
    ------
    ConfigError
        If the folder holds the results of a sweep with another fingerprint.
    """
    check_manifest(out_dir, fingerprint)
    out = Path(out_dir)
    path = out / MANIFEST
    from .. import __version__

    out.mkdir(parents=True, exist_ok=True)
    data = {
        "kind": "spacehil.sweep",
        "format": MANIFEST_FORMAT,
        "software": {"name": "spacehil", "version": __version__},
        "created_utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "fingerprint": fingerprint,
        "n_points": n_points,
        "sweep": described,
        "files": {"results": RESULTS},
    }
    tmp = out / f".{MANIFEST}.tmp"
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def read_manifest(out_dir: str | Path) -> dict:
    """Read ``sweep.json`` of a sweep folder.

    Parameters
    ----------
    out_dir : path
        The sweep's folder.

    Returns
    -------
    dict

    Raises
    ------
    ConfigError
        If the folder holds no (readable) sweep manifest.
    """
    from ..results import read_json_manifest

    data = read_json_manifest(
        out_dir, MANIFEST, "spacehil.sweep", "a sweep folder", "spacehil sweep SWEEP.toml --out DIR"
    )
    if not isinstance(data.get("sweep"), dict):
        raise ConfigError(f"{Path(out_dir) / MANIFEST}: no 'sweep' entry (a damaged manifest)")
    return data
