"""Bad input to the command line: exit 2, the option or the file named with the reason.

Every case here is refused before anything runs (no scenario is simulated,
no socket opened), so the table is cheap; the few cases that must run
something first (a sweep folder, a log) build the smallest one.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

import spacehil
import spacehil.errors
from spacehil.cli import app

ROOT = Path(__file__).resolve().parents[1]
VW = str(ROOT / "scenarios" / "virtual_wall.toml")
SWEEP = str(ROOT / "scenarios" / "stability_map_linear.toml")


def _flat(text: str) -> str:
    return " ".join(text.split())


def _invoke(argv: list[str]):
    return CliRunner().invoke(app, argv, terminal_width=200)


@pytest.mark.parametrize(
    "argv, named",
    [
        (["hil", VW, "--duration", "inf"], "'--duration': must be a finite number > 0, got inf"),
        (["hil", VW, "--duration", "0"], "'--duration': must be a finite number > 0, got 0"),
        (["hil", VW, "--duration", "-1"], "'--duration': must be a finite number > 0"),
        (["hil", VW, "--cycle", "nan"], "'--cycle': must be a finite number > 0, got nan"),
        (["hil", VW, "--spin-margin-us", "-5"], "'--spin-margin-us': must be a finite number >= 0"),
        (["hil", VW, "--max-age-ticks", "0"], "'--max-age-ticks'"),
        (["hil", VW, "--rsi-bind", ""], "'--rsi-bind': address '': expected HOST:PORT"),
        (["hil", VW, "--netft", "host"], "'--netft': address 'host': expected HOST:PORT"),
        (["emulate", VW, "--duration", "nan"], "'--duration': must be a finite number > 0"),
        (["emulate", VW, "--cycle-ms", "-4"], "'--cycle-ms': must be a finite number > 0"),
        (["emulate", VW, "--cycle-ms", "2.5"], "--cycle-ms: cycle_s = 0.0025 s is not a whole"),
        (["emulate", VW, "--rsi-peer", "host"], "'--rsi-peer': address 'host'"),
        (["emulate", VW, "--netft-bind", ":"], "'--netft-bind': address ':'"),
        (["emulate", VW, "--timeout-cycles", "0"], "'--timeout-cycles'"),
        (["emulate", VW, "--correction", "sideways"], "'--correction': must be absolute or"),
        (["identify-delay", "x.arrows", "--max-delay", "inf"], "'--max-delay': must be a finite"),
        (["run", VW, "--realtime", "--live", "--host", ""], "'--host': must be a host name"),
        (["run", VW, "--realtime", "--live-hold", "-1"], "'--live-hold': must be a finite number"),
        (["sweep", SWEEP, "--workers", "0"], "'--workers'"),
        (["soak", VW, "--seed", "-1"], "'--seed'"),
        (["soak", VW, "--segment", "0"], "'--segment': must be a finite number > 0"),
        (["faults", VW, "--kinds", ""], "kinds: unknown fault kind ''"),
        (
            ["faults", VW, "--kinds", "sensor_nan", "--strategies", "paper,nosuch"],
            "strategies: 'nosuch' is not a known strategy",
        ),  # before the paper case runs
        (["bench", "--quick", "--strategy", "nosuch"], "--strategy 'nosuch': not a known"),
    ],
)
def test_a_bad_option_exits_2_naming_it_and_the_reason(argv, named, tmp_path):
    out = tmp_path / "out"
    if argv[0] in ("hil", "run", "faults", "soak", "sweep"):
        argv = [*argv, "--out", str(out)]
    res = _invoke(argv)
    assert res.exit_code == 2, f"exit {res.exit_code}: {res.output}"
    assert named in _flat(res.output), res.output
    assert "Traceback" not in res.output
    assert not out.exists(), "refused before anything was written"


def test_an_output_folder_that_is_a_file_is_refused_for_every_command(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("kept\n")
    for argv in (["run", VW], ["compare", VW], ["hil", VW], ["sweep", SWEEP], ["faults", VW],
                 ["soak", VW]):  # fmt: skip
        for out, why in ((afile, "is a file, not a folder"),
                         (afile / "sub", f"is inside {afile}, a file, not a folder")):  # fmt: skip
            res = _invoke([*argv, "--out", str(out)])
            assert res.exit_code == 2, f"{argv[0]}: exit {res.exit_code}: {res.output}"
            assert f"'--out': {out} {why}" in _flat(res.output), res.output
    assert afile.read_text() == "kept\n"


def test_an_output_folder_through_a_link_to_nothing_is_refused(tmp_path):
    (tmp_path / "dangling").symlink_to(tmp_path / "nowhere")
    for out in (tmp_path / "dangling", tmp_path / "dangling" / "run"):
        for argv in (["run", VW], ["hil", VW]):
            res = _invoke([*argv, "--out", str(out)])
            assert res.exit_code == 2, f"{argv[0]}: exit {res.exit_code}: {res.output}"
            assert "a link to nothing, not a folder" in _flat(res.output), res.output
    with pytest.raises(spacehil.errors.ConfigError, match="a link to nothing"):
        spacehil.run(VW, duration_s=0.01, truth=False).save(tmp_path / "dangling" / "x")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_an_output_folder_that_cannot_be_written_is_refused_before_the_run():
    """/proc takes no folders, even from root (whom permission bits would let pass)."""
    out = Path("/proc/spacehil-out/run")
    for argv in (["run", VW], ["compare", VW], ["sweep", SWEEP]):
        res = _invoke([*argv, "--out", str(out)])
        assert res.exit_code == 2, f"{argv[0]}: exit {res.exit_code}: {res.output}"
        assert f"'--out': {out}: /proc cannot be written" in _flat(res.output), res.output
        assert "Traceback" not in res.output


@pytest.mark.parametrize(
    "content, reason",
    [(b"\xff\xfe garbage", "not UTF-8 text (byte 0): not a scenario file"),
     (b"name = [", "not valid TOML")],
)  # fmt: skip
def test_a_scenario_file_that_is_not_toml_is_named_with_the_reason(tmp_path, content, reason):
    bad = tmp_path / "bad.toml"
    bad.write_bytes(content)
    for command in ("run", "compare", "hil", "emulate", "faults", "soak", "sweep"):
        res = _invoke([command, str(bad), "--out", str(tmp_path / "o")]
                      if command != "emulate" else [command, str(bad)])  # fmt: skip
        assert res.exit_code == 2, f"{command}: exit {res.exit_code}: {res.output}"
        why = reason.replace("scenario", "sweep") if command == "sweep" else reason
        text = _flat(res.output)
        assert f"{bad}: " in text and why in text, res.output


def test_a_folder_given_as_the_scenario_is_called_a_folder(tmp_path):
    res = _invoke(["run", str(ROOT / "scenarios")])
    assert res.exit_code == 2
    assert "scenarios: is a folder, not a scenario file" in _flat(res.output), res.output


def test_set_strategy_is_a_scenario_field_like_any_other(tmp_path):
    """``--set strategy=...`` used to collide with the run function's own argument."""
    out = tmp_path / "r"
    res = _invoke(["run", VW, "--set", "strategy=paper", "--set", "duration_s=0.3",
                   "--no-truth", "--no-plots", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert json.loads((out / "summary.json").read_text())["strategy"] == "paper"
    res = _invoke(["run", VW, "--set", "truth=false", "--out", str(tmp_path / "t")])
    assert res.exit_code == 2 and "truth:" in _flat(res.output), res.output


def _tiny_sweep(tmp_path: Path) -> Path:
    f = tmp_path / "tiny.toml"
    f.write_text(f'base = "{VW}"\n[axes]\nstrategy = ["none", "tdpa"]\n'
                 '"robot.transport_delay_s" = [0.0, 0.004]\n[set]\nduration_s = 0.5\n')  # fmt: skip
    return f


def test_a_damaged_results_file_is_named_and_nothing_is_lost(tmp_path):
    spec, out = _tiny_sweep(tmp_path), tmp_path / "sw"
    assert _invoke(["sweep", str(spec), "--out", str(out), "--no-progress"]).exit_code == 0
    parts = sorted((out / "results").glob("part-*.parquet"))
    assert parts
    parts[0].write_bytes(b"junk\n")
    before = {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in out.rglob("*")
              if p.is_file()}  # fmt: skip
    for argv in (["sweep-report", str(out)], ["sweep", str(spec), "--out", str(out)]):
        res = _invoke(argv)
        assert res.exit_code == 2, f"{argv[0]}: {res.output}"
        text = _flat(res.output)
        assert f"{parts[0]}:" in "".join(res.output.split()), res.output  # a wrapped path
        assert "not a readable results file" in text and "run the sweep again" in text
    after = {p.name: hashlib.sha1(p.read_bytes()).hexdigest() for p in out.rglob("*")
             if p.is_file()}  # fmt: skip
    assert after == before  # every file as it was, sweep.json too
    # the maps' axes: named, and the same axis twice refused
    parts[0].unlink()
    res = _invoke(["sweep-report", str(out), "--x", "nosuch"])
    assert res.exit_code == 2 and "x (--x) = 'nosuch': not a numeric axis" in _flat(res.output)
    (out / "results").rename(tmp_path / "moved")
    res = _invoke(["sweep-report", str(out)])
    assert res.exit_code == 2 and "has no results yet" in _flat(res.output), res.output


def test_an_unreachable_dask_scheduler_is_a_clear_error(tmp_path):
    pytest.importorskip("distributed")
    res = _invoke(["sweep", str(_tiny_sweep(tmp_path)), "--out", str(tmp_path / "sw"),
                   "--scheduler", "nosuch"])  # fmt: skip
    assert res.exit_code == 2, res.output
    assert "--scheduler nosuch: no Dask scheduler reached" in _flat(res.output), res.output
    assert not (tmp_path / "sw").exists(), "a sweep that cannot start writes nothing"


def test_a_log_without_a_complete_tick_is_not_replayed(tmp_path):
    out = tmp_path / "hil"
    res = _invoke(["hil", VW, "--duration", "0.2", "--no-realtime", "--pacing", "robot",
                   "--lockstep", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    data = (out / "hil_log.arrows").read_bytes()
    short = tmp_path / "short.arrows"
    for n in (30_000, 2_000):  # within the first batch; within the schema
        short.write_bytes(data[:n])
        res = _invoke(["replay", str(short)])
        assert res.exit_code == 2, res.output
        assert "replayed" not in res.output
        text = _flat(res.output)
        assert "no complete tick to replay" in text or "not a readable Arrow stream" in text


def test_identify_delay_says_what_is_missing(tmp_path):
    spaced = tmp_path / "a b" / "nope"
    res = _invoke(["identify-delay", str(spaced)])
    assert res.exit_code == 2
    assert f"{spaced}: no such file (a HIL log or" in _flat(res.output), res.output
    res = _invoke(["identify-delay", str(tmp_path)])
    assert res.exit_code == 2
    assert "a folder without hil_log.arrows or timeseries.parquet" in _flat(res.output)


def test_report_says_which_run_folder_is_missing(tmp_path):
    out = tmp_path / "cmp"
    res = _invoke(["compare", VW, "--strategies", "none,tdpa", "--set", "duration_s=0.5",
                   "--no-run-plots", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    manifest = json.loads((out / "compare.json").read_text())
    gone = out / manifest["points"][0]["runs"]["tdpa"]["path"]
    for f in gone.iterdir():
        f.unlink()
    gone.rmdir()
    res = _invoke(["report", str(out)])
    assert res.exit_code == 0, res.output
    said = "".join(res.output.split())  # the long path is wrapped
    assert f"missing:{gone / 'summary.json'}(tdpa):leftout" in said, res.output
