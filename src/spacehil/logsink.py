"""Where a run's time series goes: kept in memory, dropped, or streamed to Parquet.

A log sink has one small interface, used by :meth:`spacehil.session.Session.run`
(or by a runner that calls :meth:`~spacehil.session.Session.run_chunk` itself):

* :meth:`LogSink.rows` gives the rows buffer the next chunk of ticks writes;
* :meth:`LogSink.write` takes the rows that chunk filled;
* :meth:`LogSink.close` ends the log (files closed);
* :meth:`LogSink.result` and :meth:`LogSink.summary_entries` say what the run's
  result gets (its series, its log array, entries of its summary).

:func:`make_sink` maps the ``log="memory" | "none" | path`` argument of
:func:`spacehil.run` to a sink. Not real-time safe (the sinks allocate).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from . import __version__
from ._buffers import take_buffer
from .checks import file_in_the_way, what_is_in_the_way
from .config import Scenario
from .errors import ConfigError
from .logcols import column_names, n_columns
from .results import unit_of as results_unit_of
from .session import CHUNK_TICKS

__all__ = ["LogSink", "MemorySink", "NullSink", "ParquetSink", "make_sink"]


class LogSink:
    """The interface of a log sink (the base class does nothing with the rows).

    Attributes
    ----------
    prefault : ndarray or None
        A buffer of the whole run whose memory pages the noise thread may
        touch ahead of the loop (only :class:`MemorySink` has one).
    """

    prefault: np.ndarray | None = None

    def rows(self, start: int, count: int) -> np.ndarray:
        """Return the rows buffer of a chunk.

        Parameters
        ----------
        start : int
            The chunk's first tick (from the run's start).
        count : int
            Its ticks.

        Returns
        -------
        ndarray
            ``(count, n_columns)`` rows, or one scratch row every tick overwrites.
        """
        raise NotImplementedError

    def write(self, rows: np.ndarray) -> None:
        """Take the rows a chunk filled (its completed ticks and a faulting one).

        Parameters
        ----------
        rows : ndarray
            ``(r, n_columns)``, the first ``r`` rows of the buffer :meth:`rows` gave.
        """

    def close(self) -> None:
        """End the log (a file is completed and closed)."""

    def result(self, n_rows: int) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Return what the run's result keeps of the log.

        Parameters
        ----------
        n_rows : int
            The rows the run filled in all.

        Returns
        -------
        series : dict of str -> ndarray
            One array per column (empty when the series is not kept).
        log : ndarray or None
            The whole ``(n_rows, n_columns)`` log, if kept.
        """
        return {}, None

    def summary_entries(self) -> dict[str, Any]:
        """Return the entries the sink adds to the run's summary.

        Returns
        -------
        dict
            E.g. ``{"timeseries": path}`` for a streamed log; else empty.
        """
        return {}


class MemorySink(LogSink):
    """The whole time series kept in memory (``result.series``).

    Parameters
    ----------
    n_ticks : int
        Ticks of the run (the buffer holds them all).
    """

    def __init__(self, n_ticks: int):
        # every tick writes its whole row (also the faulting one, NaN where it
        # did not get), so the buffer needs no initial fill; a released one of
        # an earlier run is reused (spacehil._buffers), else the noise thread
        # touches the fresh one's pages ahead of the loop
        self.buf, reused = take_buffer((n_ticks, n_columns()))
        self.prefault = None if reused else self.buf

    def rows(self, start: int, count: int) -> np.ndarray:
        """Return the run buffer's rows ``start : start + count``.

        Parameters
        ----------
        start : int
            The chunk's first tick.
        count : int
            Its ticks.

        Returns
        -------
        ndarray
            A view of the whole run's buffer.
        """
        return self.buf[start : start + count]

    def result(self, n_rows: int) -> tuple[dict[str, np.ndarray], np.ndarray | None]:
        """Return the series (views of the log) and the log itself.

        Parameters
        ----------
        n_rows : int
            The rows the run filled.

        Returns
        -------
        series : dict of str -> ndarray
        log : ndarray
        """
        full = self.buf[:n_rows]
        return {name: full[:, i] for i, name in enumerate(column_names())}, full


class NullSink(LogSink):
    """No time series kept: one scratch row, the summary only (sweeps, batches)."""

    def __init__(self):
        self.buf = np.empty((1, n_columns()))

    def rows(self, start: int, count: int) -> np.ndarray:
        """Return the one scratch row (every tick overwrites it).

        Parameters
        ----------
        start : int
            The chunk's first tick (unused).
        count : int
            Its ticks (unused).

        Returns
        -------
        ndarray
            ``(1, n_columns)``.
        """
        return self.buf


class ParquetSink(LogSink):
    """The time series streamed to a Parquet file chunk by chunk (memory stays flat).

    The file's schema carries the units of the columns, the scenario and the
    software version as metadata (``spacehil.units``, ``spacehil.scenario``,
    ``spacehil.version``). It is opened (and its folder made) on the first
    :meth:`write` or at :meth:`close`, so a run that never starts leaves no file.

    Parameters
    ----------
    path : path
        The Parquet file (overwritten).
    scenario : Scenario
        The run's scenario (for the metadata).
    n_ticks : int
        Ticks of the run.
    chunk_ticks : int
        The longest chunk (the rows buffer holds that many).
    """

    def __init__(
        self, path: str | Path, scenario: Scenario, n_ticks: int, chunk_ticks: int = CHUNK_TICKS
    ):
        import pyarrow as pa

        self.pa = pa
        self.path = Path(path)
        self.schema = pa.schema(
            [pa.field(c, pa.float64()) for c in column_names()],
            metadata={
                b"spacehil.units": json.dumps(
                    {c: results_unit_of(c) for c in column_names()}
                ).encode(),
                b"spacehil.scenario": scenario.model_dump_json().encode(),
                b"spacehil.version": __version__.encode(),
            },
        )
        self.buf = take_buffer((min(chunk_ticks, n_ticks), n_columns()))[0]
        self.writer = None
        self.closed = False

    def _open(self):
        if self.writer is None:
            import pyarrow.parquet as pq

            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.writer = pq.ParquetWriter(self.path, self.schema, compression="zstd")
        return self.writer

    def rows(self, start: int, count: int) -> np.ndarray:
        """Return the chunk buffer's first ``count`` rows.

        Parameters
        ----------
        start : int
            The chunk's first tick (unused: the buffer is reused).
        count : int
            Its ticks (at most ``chunk_ticks``).

        Returns
        -------
        ndarray
            ``(count, n_columns)``.
        """
        return self.buf[:count]

    def write(self, rows: np.ndarray) -> None:
        """Append the filled rows to the file as one row group.

        Parameters
        ----------
        rows : ndarray
            ``(r, n_columns)``.
        """
        writer = self._open()
        if len(rows):
            arrays = [self.pa.array(rows[:, i]) for i in range(rows.shape[1])]
            writer.write_table(self.pa.Table.from_arrays(arrays, schema=self.schema))

    def close(self) -> None:
        """Complete and close the file (made, with no rows, if nothing was written)."""
        if not self.closed:
            self.closed = True
            self._open().close()

    def summary_entries(self) -> dict[str, Any]:
        """Return ``{"timeseries": path}``: where the series went.

        Returns
        -------
        dict
        """
        return {"timeseries": str(self.path)}


def make_sink(
    log: str | Path, scenario: Scenario, n_ticks: int, *, chunk_ticks: int = CHUNK_TICKS
) -> LogSink:
    """Make the log sink of a ``log`` argument.

    Parameters
    ----------
    log : "memory", "none" or a path
        ``"memory"`` keeps the whole time series; ``"none"`` keeps none;
        a path (any other string, or a :class:`~pathlib.Path`) streams it to
        that Parquet file.
    scenario : Scenario
        The run's scenario (Parquet metadata).
    n_ticks : int
        Ticks of the run.
    chunk_ticks : int
        The longest chunk of the run.

    Returns
    -------
    LogSink

    Raises
    ------
    spacehil.errors.ConfigError
        For any other ``log`` value.
    """
    if isinstance(log, str) and log == "memory":
        return MemorySink(n_ticks)
    if isinstance(log, str) and log == "none":
        return NullSink()
    if isinstance(log, str | Path):
        p = Path(log)
        if isinstance(log, str) and log.strip().lower() in ("memory", "none", ""):
            raise ConfigError(
                f"log: 'memory' or 'none' (lower case), or a Parquet path, got {log!r}"
            )
        if p.is_dir():
            raise ConfigError(f"log: {p} is a folder; a Parquet file's path is needed")
        blocker = file_in_the_way(p.parent)
        if blocker is not None:
            raise ConfigError(f"log: {p} lies inside {blocker}, {what_is_in_the_way(blocker)}")
        return ParquetSink(p, scenario, n_ticks, chunk_ticks)
    raise ConfigError(f"log must be 'memory', 'none' or a Parquet path, got {log!r}")
