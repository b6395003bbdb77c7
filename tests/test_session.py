"""The runner's reusable parts used directly: Session, the log sinks, RunTracker.

Composed by hand they give exactly what :func:`spacehil.run` gives (bit for
bit), whatever the sink, the chunk size or the noise thread.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import spacehil
from spacehil import runner
from spacehil.errors import ConfigError, RunFault
from spacehil.logsink import MemorySink, NullSink, ParquetSink, make_sink
from spacehil.loop import COLUMNS, N_COLUMNS
from spacehil.session import NoiseSource, Session
from spacehil.tracking import RunTracker

ROOT = Path(__file__).resolve().parents[1]
VW = ROOT / "scenarios" / "virtual_wall.toml"
DURATION = 4.0


def _strip(summary: dict) -> dict:
    s = dict(summary)
    s.pop("loop_wall_s")
    s.pop("timeseries", None)
    return s


@pytest.fixture(scope="module")
def scenario():
    return spacehil.load_scenario(VW).with_updates(strategy="paper", duration_s=DURATION)


@pytest.fixture(scope="module")
def reference(scenario):
    return spacehil.run(scenario, truth=False)


def _compose(sc, sink, *, noise_thread=True, chunk_ticks=runner.CHUNK_TICKS):
    """A run from the parts: (session, tracker, summary)."""
    session = Session(sc, noise_thread=noise_thread, chunk_ticks=chunk_ticks)
    session.preroll()
    tracker = RunTracker(sc)
    try:
        session.run(sink, tracker)
    finally:
        sink.close()
    summary = runner.summarize(
        sc, tracker, None, session.counters(), session.fault, session.ticks_done, 0.0
    )
    summary.update(sink.summary_entries())
    return session, tracker, summary


def test_session_with_memory_sink_equals_run_bit_for_bit(scenario, reference):
    assert len(reference.summary["collisions"]) >= 2, "test set-up: collisions in 4 s"
    sink = MemorySink(scenario.n_ticks)
    session, _, summary = _compose(scenario, sink)
    assert session.ticks_done == scenario.n_ticks and session.fault == 0
    series, log = sink.result(session.ticks_done)
    assert set(series) == set(COLUMNS) == set(reference.series)
    assert log.shape == (scenario.n_ticks, N_COLUMNS)
    np.testing.assert_array_equal(log, reference.log)
    for name in COLUMNS:
        np.testing.assert_array_equal(series[name], reference.series[name], err_msg=name)
    assert _strip(summary) == _strip(reference.summary)


def test_parquet_sink_streams_what_the_memory_run_keeps(scenario, reference, tmp_path):
    path = tmp_path / "sub" / "ts.parquet"
    sink = make_sink(path, scenario, scenario.n_ticks, chunk_ticks=777)
    assert isinstance(sink, ParquetSink)
    assert not path.exists(), "the file is made only once the run writes"
    _, _, summary = _compose(scenario, sink, chunk_ticks=777)  # chunk edges inside collisions
    assert summary["timeseries"] == str(path)
    assert sink.result(scenario.n_ticks) == ({}, None)
    table = pq.read_table(path)
    assert table.column_names == list(COLUMNS)
    for name in COLUMNS:
        np.testing.assert_array_equal(
            table.column(name).to_numpy(), reference.series[name], err_msg=name
        )
    meta = table.schema.metadata
    assert b"spacehil.units" in meta and b"spacehil.version" in meta
    assert spacehil.Scenario.model_validate_json(meta[b"spacehil.scenario"]) == scenario
    assert _strip(summary) == _strip(reference.summary)


def test_null_sink_gives_the_same_summary(scenario, reference):
    sink = make_sink("none", scenario, scenario.n_ticks)
    assert isinstance(sink, NullSink) and sink.rows(0, 500).shape == (1, N_COLUMNS)
    _, tracker, summary = _compose(scenario, sink, chunk_ticks=1000)
    assert sink.result(scenario.n_ticks) == ({}, None)
    assert summary["collisions"] == reference.summary["collisions"]
    assert tracker.collisions() == reference.summary["collisions"]
    assert _strip(summary) == _strip(reference.summary)
    none = spacehil.run(scenario, truth=False, log="none")
    assert none.series == {} and none.log is None
    assert _strip(none.summary) == _strip(reference.summary)


@pytest.mark.parametrize("log", ["memory", "none"])
def test_noise_thread_false_gives_identical_results(scenario, log):
    on = spacehil.run(scenario, truth=False, log=log, noise_thread=True)
    off = spacehil.run(scenario, truth=False, log=log, noise_thread=False)
    assert _strip(on.summary) == _strip(off.summary)
    assert set(on.series) == set(off.series)
    for name in on.series:
        np.testing.assert_array_equal(on.series[name], off.series[name], err_msg=name)


def test_noise_source_draws_do_not_depend_on_the_thread():
    n = 5000
    got = {}
    for thread in (True, False):
        src = NoiseSource(np.random.default_rng(7), n, thread=thread, chunk_ticks=1000)
        chunks = []
        while True:
            c = src.next()
            if not len(c):
                break
            chunks.append(c)
        src.close()
        assert all(len(c) <= 1000 for c in chunks)
        got[thread] = np.concatenate(chunks)
    assert got[True].shape == (n, 6)
    np.testing.assert_array_equal(got[True], got[False])


def test_run_chunk_by_hand_like_a_real_time_runner(scenario, reference):
    """Fixed chunks of 100 ticks, the log kept by the caller: the same series."""
    session = Session(scenario, noise_thread=False, chunk_ticks=100)
    session.preroll()
    src = session.noise_source()
    log = np.empty((scenario.n_ticks, N_COLUMNS))
    tracker = RunTracker(scenario)
    try:
        while session.ticks_done < session.n_ticks:
            noise = src.next()
            start = session.ticks_done
            r = session.run_chunk(noise, log[start : start + len(noise)], tracker)
            assert r == len(noise) and session.status == 0
    finally:
        src.close()
    np.testing.assert_array_equal(log, reference.log)
    assert tracker.collisions() == reference.summary["collisions"]
    assert tracker.energy.n_rows == scenario.n_ticks
    assert session.counters() == reference.summary["counters"]


def test_a_fault_stops_the_session_with_its_row(scenario, runaway_updates):
    bad = scenario.with_updates(**runaway_updates)
    with pytest.raises(RunFault) as exc:
        spacehil.run(bad, truth=False)
    partial = exc.value.partial
    sink = MemorySink(bad.n_ticks)
    session, _, summary = _compose(bad, sink)
    assert session.fault != 0 and session.ticks_done == exc.value.tick < bad.n_ticks
    series, log = sink.result(session.ticks_done + 1)
    assert len(log) == session.ticks_done + 1, "the faulting tick's row is kept"
    np.testing.assert_array_equal(log, partial.log)
    assert _strip(summary) == _strip(partial.summary)
    assert summary["stopped_early"] and summary["status"] != "ok"


def test_bad_log_value_raises_config_error_naming_it(scenario):
    with pytest.raises(ConfigError, match="12345"):
        make_sink(12345, scenario, scenario.n_ticks)
    with pytest.raises(ConfigError, match="log must be"):
        spacehil.run(scenario, truth=False, log=12345)


def test_a_sweep_scenario_is_not_a_session():
    sweep = spacehil.load_scenario(ROOT / "scenarios" / "frequency_sweep.toml")
    assert sweep.sweep is not None
    with pytest.raises(ConfigError, match="sweep"):
        Session(sweep)


def test_options_are_explicit_not_module_globals():
    from spacehil import batch

    assert not hasattr(runner, "DRAW_NOISE_AHEAD")
    assert not hasattr(batch, "_worker_init")


def test_the_core_is_called_from_the_session_only():
    """runner, batch, logsink and tracking import nothing of loop/model."""
    src = ROOT / "src" / "spacehil"
    for name in ("runner", "batch", "logsink", "tracking"):
        tree = ast.parse((src / f"{name}.py").read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                mod = ("." * node.level) + (node.module or "")
                assert mod not in (".loop", ".model", "spacehil.loop", "spacehil.model"), (
                    f"{name}.py imports {mod}"
                )
                if mod == ".":
                    assert not {a.name for a in node.names} & {"loop", "model"}, name


def test_only_offline_commands_exit_with_os_exit():
    from spacehil import cli

    registered = {c.name or c.callback.__name__ for c in cli.app.registered_commands}
    assert cli.OFFLINE_COMMANDS <= registered
    assert {"run", "compare", "report", "bench"} <= cli.OFFLINE_COMMANDS
    assert cli._command_of(["run", "x.toml", "--set", "a=1"]) == "run"
    assert cli._command_of(["--help"]) is None
    assert cli._command_of(["serve"]) not in cli.OFFLINE_COMMANDS
