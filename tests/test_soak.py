"""``spacehil soak`` in short: the emulator against the runner, a random fault every few seconds.

The hour is a command (README); this runs 20 s with a fault every 5 s in
segments of 10 s and checks the report: every fault handled, memory and
per-minute latency recorded, a safe stop ends a segment and the soak goes on.
No timing is asserted.
"""

from __future__ import annotations

import gc
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import spacehil.hw.rig
from spacehil.cli import app
from spacehil.errors import ConfigError
from spacehil.faults.soak import rss_bytes, run_soak
from spacehil.hw.emulator import RigEmulator

SCENARIO = Path(__file__).parent.parent / "scenarios" / "virtual_wall.toml"


def test_rss_is_read():
    assert rss_bytes() > 10 * 2**20


@pytest.fixture(scope="module")
def warm(tmp_path_factory):
    """Compile (or load) the runner's and the emulator's kernels before the timed soak.

    On an empty numba cache the first segment would otherwise spend most of
    the 20 s compiling, and the soak would have room for one segment only.
    """
    from spacehil.config import load_scenario
    from spacehil.rt.runner import run_hil
    from spacehil.rt.simdriver import SimDriver

    sc = load_scenario(SCENARIO, strategy="paper")
    RigEmulator(sc)  # its constructor warms the facility's kernels
    out = tmp_path_factory.mktemp("warm")
    run_hil(sc, SimDriver(sc, pacing="robot", lockstep=True), 0.02, out, realtime=False)


def test_a_short_soak_handles_every_fault(tmp_path, warm):
    rep = run_soak(
        SCENARIO, 20.0, tmp_path / "soak", every_s=5.0, segment_s=10.0, seed=3, realtime=False
    )  # OS-assigned ports (port=0)
    doc = json.loads((tmp_path / "soak" / "soak.json").read_text())
    assert doc["unhandled_faults"] == rep["unhandled_faults"] == 0, doc["segments"]
    print(
        f"\nsoak 20 s: {rep['segments_run']} segments, {rep['safe_stop_segments']} safe stops, "
        f"{rep['faults_injected']} faults: {rep['faults_by_outcome']}; RSS "
        f"{rep['rss_warm_MiB']:.1f} -> {rep['rss_end_MiB']:.1f} MiB"
    )
    assert rep["faults_injected"] >= 3
    assert rep["faults_handled"] == rep["faults_injected"]
    assert rep["segments_run"] >= 2  # segments of 10 s, and more after a safe stop
    assert rep["safe_stop_segments"] <= rep["segments_run"]
    assert all(s["nan_reached_dynamics"] is False and "error" not in s for s in rep["segments"])
    assert rep["per_minute"] and rep["per_minute"][0]["reply_latency_us"]["p999"] > 0
    assert rep["rss_end_MiB"] > 0 and len(rep["rss_samples"]) >= 2
    for f in rep["faults"]:
        assert f["outcome"] == "went_on" or f["outcome"].startswith("safe_stop"), f
    assert not list((tmp_path / "soak").glob("segment_*"))  # the segments' logs are removed


def test_the_soak_command_prints_its_summary(tmp_path):
    res = CliRunner().invoke(
        app,
        ["soak", str(SCENARIO), "--duration", "8", "--every", "4", "--out", str(tmp_path),
         "--seed", "5"],
    )  # fmt: skip
    print(res.output[-1500:])
    assert res.exit_code == 0, res.output
    assert "unhandled" in res.output and "RSS start" in res.output
    assert (tmp_path / "soak.json").is_file()


@pytest.mark.parametrize(
    "args, option",
    [
        (["--cycle-ms", "0"], "--cycle-ms"),
        (["--cycle-ms", "2.5"], "--cycle-ms"),
        (["--cycle-ms", "nan"], "--cycle-ms"),
        (["--duration", "0"], "--duration"),
        (["--duration", "inf"], "--duration"),
        (["--every", "0.01"], "--every"),
        (["--every", "-1"], "--every"),
        (["--port", "65535"], "--port"),
    ],
)
def test_the_soak_command_refuses_bad_parameters_up_front(tmp_path, args, option):
    res = CliRunner().invoke(app, ["soak", str(SCENARIO), "--out", str(tmp_path), *args])
    assert res.exit_code == 2, res.output
    assert option in res.output, res.output
    assert not (tmp_path / "soak.json").exists()  # refused before a segment ran


def test_a_configuration_error_in_a_segment_ends_the_soak(tmp_path, monkeypatch):
    def refuse(self, *a, **k):
        raise ConfigError("rsi_peer: refused (a test)")

    monkeypatch.setattr(RigEmulator, "__init__", refuse)
    with pytest.raises(ConfigError, match="refused"):
        run_soak(SCENARIO, 600.0, tmp_path, every_s=5.0, segment_s=10.0, realtime=False,
                 pause_s=0.0)  # fmt: skip


def test_a_segment_that_fails_before_the_run_closes_its_driver_and_unfreezes_gc(
    tmp_path, monkeypatch
):
    made, closed = [], []
    real = spacehil.hw.rig.make_driver

    def make_driver(*a, **k):
        drv = real(*a, **k)
        close = drv.close
        drv.close = lambda: (closed.append(drv), close())[1]
        made.append(drv)
        return drv

    def start(self, *a, **k):
        raise RuntimeError("the emulator did not start (a test)")

    monkeypatch.setattr(spacehil.hw.rig, "make_driver", make_driver)
    monkeypatch.setattr(RigEmulator, "start", start)
    gc.unfreeze()
    rep = run_soak(SCENARIO, 3.0, tmp_path, every_s=1.0, segment_s=1.0, realtime=False,
                   pause_s=0.2)  # fmt: skip
    assert rep["segments_run"] >= 1 and len(made) == rep["segments_run"]
    assert closed == made  # each segment's driver closed (run_hil never had it)
    assert all("did not start" in s["error"] for s in rep["segments"])
    assert rep["unhandled_faults"] >= 1  # a failure at run time is not a configuration error
    assert gc.get_freeze_count() == 0  # every segment's freeze undone
