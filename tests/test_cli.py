"""The command line (typer CliRunner): outputs, files, round trip, exit codes."""

from __future__ import annotations

import json
import re
import socket
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

import spacehil
from spacehil.cli import app
from spacehil.results import TRUTH_COLUMNS, load_result

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
VW = SCENARIOS / "virtual_wall.toml"
DURATION = 3.0
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
COLLISION_KEYS = {
    "t_start_s",
    "t_end_s",
    "speed_in_mps",
    "speed_out_mps",
    "cov",
    "peak_force_N",
    "cof",
}


def _flat(text: str) -> str:
    """Output with rich's line wrapping undone (for messages, not tables)."""
    return re.sub(r"\s+", " ", text)


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "vw"
    result = CliRunner().invoke(
        app, ["run", str(VW), "--set", f"duration_s={DURATION}", "--out", str(out)]
    )
    return result, out


@pytest.fixture(scope="module")
def in_memory():
    return spacehil.run(VW, duration_s=DURATION)


def test_run_exits_0_and_prints_the_collision_table(cli_run):
    result, out = cli_run
    assert result.exit_code == 0, f"exit code {result.exit_code}: {result.output}"
    assert "CoV" in result.stdout, "the collision table (CoV column) is not printed"
    assert "truth CoV" in result.stdout, "the truth CoV column is not printed"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["collisions"], "test set-up: no collision in 3 s"
    # the first collision's CoV is printed with 4 decimals
    cov1 = f"{summary['collisions'][0]['cov']:.4f}"
    assert cov1 in result.stdout, f"first CoV {cov1} not in the printed table"
    assert "results written to" in _flat(result.stdout), "the output directory is not reported"
    assert "t0 [s]" in result.stdout, "units in the headers (not eaten as markup)"
    # the fidelity table and its one-line summary
    assert "fidelity against the ground truth" in result.stdout
    assert "Δt_c" in result.stdout and "ΔE/E0" in result.stdout
    fid = summary["fidelity"]
    assert f"max |ΔCoV| {fid['max_abs_cov_error']:.4f}" in _flat(result.stdout)


def test_summary_json(cli_run):
    _, out = cli_run
    s = json.loads((out / "summary.json").read_text())
    for key in ("collisions", "truth", "scenario", "software", "fidelity"):
        assert key in s, f"summary.json lacks {key!r}"
    assert s["software"]["version"] == spacehil.__version__, "software.version"
    assert s["scenario"]["name"] == "virtual_wall", "scenario.name"
    assert s["scenario"]["duration_s"] == DURATION, "the --set override is in the scenario"
    assert s["collisions"], "rendered collisions"
    for c in s["collisions"]:
        assert COLLISION_KEYS <= set(c), f"rendered collision lacks {COLLISION_KEYS - set(c)}"
        assert c["t_start_s"] < c["t_end_s"] <= DURATION, "collision times"
        assert c["cov"] == pytest.approx(c["speed_out_mps"] / 0.02), "CoV = v_out / v0"
    tc = s["truth"]["collisions"]
    assert tc, "truth collisions"
    for c in tc:
        assert COLLISION_KEYS <= set(c), f"truth collision lacks {COLLISION_KEYS - set(c)}"
    assert s["collisions"][0]["cof"] == 1.0 and tc[0]["cof"] == 1.0, "first CoF is 1"
    # the paper's observation: rendered rebound grows, the truth's is below 1
    assert s["collisions"][0]["cov"] > 1.0 > tc[0]["cov"], "rendered vs truth CoV of collision 1"


def test_timeseries_parquet_columns_and_units(cli_run):
    _, out = cli_run
    path = out / "timeseries.parquet"
    table = pq.read_table(path)
    cols = set(table.column_names)
    required = {
        "t_s",
        "des_vx_mps",
        "act_vx_mps",
        "mea_Fx_N",
        "comp_Fx_N",
        "E_port_J",
        "truth_vx_mps",
    }
    assert required <= cols, f"timeseries.parquet lacks {required - cols}"
    assert set(TRUTH_COLUMNS) <= cols, "truth_* columns"
    n = table.num_rows
    assert n == round(DURATION / 0.001), f"{n} rows for {DURATION} s at 1 ms"
    t = table.column("t_s").to_numpy()
    assert np.allclose(np.diff(t), 0.001, rtol=1e-9), "t_s steps by the sample time"
    meta = pq.read_schema(path).metadata
    assert b"spacehil.units" in meta, "schema metadata spacehil.units"
    units = json.loads(meta[b"spacehil.units"])
    assert units["mea_Fx_N"] == "N", "unit of mea_Fx_N"
    assert units["t_s"] == "s" and units["des_vx_mps"] == "m/s" and units["E_port_J"] == "J"
    assert units["mea_Mx_Nm"] == "N m", "unit of mea_Mx_Nm"
    assert set(units) == cols, "every column has a unit"


@pytest.mark.parametrize("name", ["contact_velocity.png", "contact_force.png", "energy.png"])
def test_plots_are_png(cli_run, name):
    _, out = cli_run
    data = (out / name).read_bytes()
    assert len(data) > 1000, f"{name} is (nearly) empty: {len(data)} bytes"
    assert data[:8] == PNG_SIGNATURE, f"{name} has no PNG signature"


def test_load_result_round_trip(cli_run, in_memory, tmp_path):
    """Saved and loaded series equal the in-memory RunResult's, bit for bit;
    the CLI run (same scenario, same seed) produced the same series."""
    in_memory.save(tmp_path / "rt", plots=False)
    loaded = load_result(tmp_path / "rt")
    for name, arr in in_memory.series.items():
        assert name in loaded.series, f"column {name} lost"
        np.testing.assert_array_equal(loaded.series[name], arr, err_msg=f"column {name}")
    tr = in_memory.truth
    np.testing.assert_array_equal(
        loaded.series["truth_vx_mps"], tr.tool_velocity_mps[:, 0], err_msg="truth_vx_mps"
    )
    np.testing.assert_array_equal(loaded.series["truth_Fx_N"], tr.force_N[:, 0], "truth_Fx_N")
    assert loaded.units["mea_Fx_N"] == "N", "units read back"

    # JSON keeps floats exactly (repr round trip)
    def pick(cs):
        return [{k: c[k] for k in COLLISION_KEYS} for c in cs]

    assert pick(loaded.summary["collisions"]) == pick(in_memory.summary["collisions"]), (
        "collisions in summary.json differ from the in-memory summary"
    )
    assert pick(loaded.summary["truth"]["collisions"]) == pick(
        in_memory.summary["truth"]["collisions"]
    ), "truth collisions in summary.json differ from the in-memory summary"
    # determinism: the CLI's file holds the same series
    _, out = cli_run
    cli = load_result(out)
    for name in ("t_s", "des_vx_mps", "act_vx_mps", "mea_Fx_N", "comp_Fx_N", "E_port_J"):
        np.testing.assert_array_equal(cli.series[name], in_memory.series[name], err_msg=name)


def test_bad_value_exits_2_naming_the_field(tmp_path):
    result = CliRunner().invoke(
        app, ["run", str(VW), "--set", "servicer.mass_kg=-1", "--out", str(tmp_path / "x")]
    )
    assert result.exit_code == 2, f"exit code {result.exit_code}: {result.output}"
    msg = _flat(result.output)
    assert "servicer.mass_kg" in msg or "servicer.mass_kg" in result.output.replace("\n", ""), (
        f"message does not name servicer.mass_kg: {result.output}"
    )
    assert not (tmp_path / "x").exists(), "nothing may be written for an invalid scenario"


def test_unknown_field_in_toml_exits_2_naming_it(tmp_path):
    bad = tmp_path / "bad.toml"
    text = VW.read_text().replace("[servicer]\n", "[servicer]\nmass_klg = 3.0\n", 1)
    assert "mass_klg" in text, "test set-up"
    bad.write_text(text)
    result = CliRunner().invoke(app, ["run", str(bad), "--out", str(tmp_path / "y")])
    assert result.exit_code == 2, f"exit code {result.exit_code}: {result.output}"
    joined = result.output.replace("\n", "")
    assert "mass_klg" in joined, f"message does not name the unknown field: {result.output}"
    assert "unknown field" in _flat(result.output), f"message: {result.output}"


def test_no_truth(tmp_path):
    out = tmp_path / "nt"
    result = CliRunner().invoke(
        app,
        ["run", str(VW), "--no-truth", "--no-plots", "--set", "duration_s=1.0", "--out", str(out)],
    )
    assert result.exit_code == 0, f"exit code {result.exit_code}: {result.output}"
    s = json.loads((out / "summary.json").read_text())
    assert s["truth"] is None, "--no-truth: summary.truth must be null"
    assert "fidelity" not in s, "no truth, no fidelity figures"
    assert "fidelity against" not in result.stdout
    assert s["collisions"], "the rendered collisions are still there"
    cols = set(pq.read_table(out / "timeseries.parquet").column_names)
    assert not any(c.startswith("truth_") for c in cols), "--no-truth: no truth_* columns"
    assert "CoV" in result.stdout, "the table is printed without the truth"
    assert not list(out.glob("*.png")), "--no-plots: no PNG"


def test_units_of_identification_columns():
    from spacehil.results import unit_of

    assert unit_of("k_hat_N_per_m") == "N/m"
    assert unit_of("c_hat_Ns_per_m") == "N s/m"
    assert unit_of("pc_damping_Ns_per_m") == "N s/m"
    assert unit_of("des_x_m") == "m"
    assert unit_of("mea_Mz_Nm") == "N m"
    assert unit_of("mea_Fx_N") == "N"
    assert unit_of("in_contact") == "1"


@pytest.mark.parametrize(
    "argv,code,stream,text",
    [
        (["version"], 0, "stdout", spacehil.__version__),
        (["run", "no_such_file.toml"], 2, "stderr", "scenario file not found"),
    ],
)
def test_console_script_exits_with_the_commands_code_and_its_output_flushed(
    argv, code, stream, text, tmp_path
):
    """The console script (``spacehil.cli:main``) skips the interpreter's
    teardown with os._exit: the exit code and the buffered output (a pipe,
    not a terminal) must still come through."""
    import subprocess
    import sys

    proc = subprocess.run(
        [sys.executable, "-c", "import sys; from spacehil.cli import main; "
         f"sys.argv = ['spacehil', *{argv!r}]; main()"],
        capture_output=True, text=True, cwd=tmp_path, timeout=120,
    )  # fmt: skip
    assert proc.returncode == code, proc.stderr
    assert text in _flat(getattr(proc, stream)), f"{stream}: {getattr(proc, stream)!r}"


@pytest.mark.parametrize(
    "command,text",
    [(["run", "--help"], "after the end [s]"), (["compare", "--help"], "without [sweep]"),
     (["soak", "--help"], "RSI cycle [ms]")],
)  # fmt: skip
def test_help_texts_keep_their_units(command, text):
    """Help texts are plain text: a unit in brackets is not taken for rich markup
    (``[s]`` is rich's strike-through tag and vanished from the help)."""
    result = CliRunner().invoke(app, command, terminal_width=200)
    assert result.exit_code == 0, result.output
    assert text in " ".join(result.output.split()), result.output


@pytest.mark.parametrize(
    "args, named",
    [
        (["--netft-bind", "nonsense"], "--netft-bind"),
        (["--rsi-peer", "10.0.0.2"], "--rsi-peer"),
        (["--rsi-bind", "127.0.0.1:70000"], "--rsi-bind"),
        (["--netft", "127.0.0.1:http"], "--netft"),
    ],
)
def test_hil_s_rig_addresses_are_checked_before_any_socket(tmp_path, args, named):
    out = tmp_path / "hil"
    result = CliRunner().invoke(app, ["hil", str(VW), "--out", str(out), *args])
    assert result.exit_code == 2, f"exit code {result.exit_code}: {result.output}"
    assert named in _flat(result.output), result.output
    assert not out.exists(), "nothing may be written for a bad address"


def test_hil_against_a_silent_sensor_stops_with_a_clear_error(tmp_path):
    silent = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    silent.bind(("127.0.0.1", 0))  # takes the start request, never answers
    try:
        host, port = silent.getsockname()
        result = CliRunner().invoke(
            app, ["hil", str(VW), "--out", str(tmp_path / "hil"), "--no-realtime",
                  "--rsi-bind", "127.0.0.1:0", "--netft", f"{host}:{port}"],
        )  # fmt: skip
    finally:
        silent.close()
    assert result.exit_code == 3, f"exit code {result.exit_code}: {result.output}"
    msg = _flat(result.output)
    assert "RigUnreachableError" in msg and f"{host}:{port}" in msg, result.output
    assert isinstance(result.exception, SystemExit), result.exception  # a clean exit, no traceback


def test_the_hil_table_names_what_the_network_sent_that_was_refused(capsys):
    from spacehil.cli import link_faults, print_realtime_table

    counters = {"rsi_packets": 500, "rsi_malformed": 2, "rsi_strangers": 0, "netft_resyncs": 1,
                "netft_out_of_order": 3, "rsi_replies": 500}  # fmt: skip
    assert link_faults(counters) == {"rsi_malformed": 2, "netft_out_of_order": 3,
                                     "netft_resyncs": 1}  # fmt: skip
    assert link_faults({"rsi_packets": 9}) == {}
    stats = {"p50": 10.0, "p99": 20.0, "p999": 30.0, "max": 40.0}
    summary = {
        "scenario": {"name": "virtual_wall"},
        "strategy": "paper",
        "driver": {"counters": counters},
        "realtime": {"pacing": "robot", "cycle_s": 0.004, "cycles": 500, "ticks": 2000,
                     "reply_latency_us": stats, "late_replies": 0, "missed_packets": 0,
                     "sensor_gaps": 0, "safety_stop": None, "os_message": "ok"},
    }  # fmt: skip
    print_realtime_table(summary)
    out = " ".join(capsys.readouterr().out.split())
    assert ("dropped or taken up anew from the network: rsi_malformed 2, "
            "netft_out_of_order 3, netft_resyncs 1") in out  # fmt: skip
    del summary["driver"]
    print_realtime_table(summary)
    assert "from the network" not in capsys.readouterr().out


def test_a_driver_error_during_hil_exits_4_with_everything_written(tmp_path, monkeypatch):
    import spacehil.rt.simdriver as simdriver

    read = simdriver.SimDriver.read

    def failing(self, meas, timeout_s=0.0):
        if self.n_reads >= 30:
            raise OSError("link down")
        return read(self, meas, timeout_s)

    monkeypatch.setattr(simdriver.SimDriver, "read", failing)
    out = tmp_path / "hil"
    res = CliRunner().invoke(app, ["hil", str(VW), "--duration", "0.2", "--no-realtime",
                                   "--lockstep", "--out", str(out)])  # fmt: skip
    assert res.exit_code == 4, res.output
    text = " ".join(res.output.split())
    assert "driver error during the run: OSError: link down (safe stop DRIVER_ERROR)" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["realtime"]["safety_stop_code"] == "DRIVER_ERROR" and summary["ticks"] == 30


@pytest.mark.parametrize("host, warned", [("0.0.0.0", True), ("10.0.0.5", True),
                                          ("127.0.0.1", False), ("localhost", False),
                                          ("::1", False)])  # fmt: skip
def test_a_live_page_open_to_the_network_is_warned_of(host, warned, monkeypatch, capsys):
    """No socket: the page's session is a stand-in that says where it would be."""
    import spacehil.cli as cli
    import spacehil.live

    class Page:
        def __init__(self, sc, host, port, mode):
            self.host = host

        def start(self):
            return f"http://{self.host}:8050/"

    monkeypatch.setattr(spacehil.live, "LiveSession", Page)
    cli._live_page(spacehil.load_scenario(VW), "hil", host, 8050)
    err = " ".join(capsys.readouterr().err.split())
    assert ("open to the network, without any authentication" in err) is warned, err
