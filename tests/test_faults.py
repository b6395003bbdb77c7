"""Faults at run time (``spacehil.faults``): the ``[faults]`` section, its injection, the matrix.

The matrix subset runs a few cases through both paths (the SimDriver,
lockstep; the rig emulator on 127.0.0.1) and checks the matrix's bar on each
row: no crash, no NaN into the dynamics, the policy's action, and the
row schema of ``faults.json``. No timing is asserted.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import spacehil
from spacehil.config import scenario_from_dict
from spacehil.errors import ConfigError
from spacehil.faults.inject import NAN_STATUS, EmulatorFaults, SimFaults
from spacehil.faults.matrix import ACTIONS, ROW_FIELDS, expected_action, run_matrix
from spacehil.faults.schedule import KINDS, SEVERITY, SIM_KINDS, Fault, expand_schedule
from spacehil.rt.log import read_log
from spacehil.rt.runner import run_hil
from spacehil.rt.simdriver import SimDriver

ROOT = Path(__file__).parent.parent
SCENARIO = ROOT / "scenarios" / "virtual_wall.toml"


# -- the [faults] section -----------------------------------------------------------


@pytest.mark.parametrize(
    "faults, field",
    [
        (
            {"events": [{"kind": "sensor_nan", "at_s": 1.0, "severity": 4}]},
            "faults.events.0.severity",
        ),
        (
            {"events": [{"kind": "sensor_nan", "at_s": 1.0, "severity": 0}]},
            "faults.events.0.severity",
        ),
        ({"events": [{"kind": "sensor_glitch", "at_s": 1.0}]}, "faults.events.0.kind"),
        ({"events": [{"kind": "sensor_nan", "at_s": -1.0}]}, "faults.events.0.at_s"),
        ({"events": [{"kind": "sensor_nan", "at_s": float("nan")}]}, "faults.events.0.at_s"),
        ({"events": [{"kind": "sensor_nan", "at_s": True}]}, "faults.events.0.at_s"),
        ({"events": [{"kind": "sensor_nan"}]}, "faults.events.0.at_s"),
        ({"events": [{"kind": "sensor_nan", "at_s": 1.0, "when": 2}]}, "faults.events.0.when"),
        (
            {"events": [{"kind": "sensor_nan", "at_s": 1.0, "channel": 9}]},
            "faults.events.0.channel",
        ),
        ({"random": {"every_s": 0.0}}, "faults.random.every_s"),
        ({"random": {"kinds": []}}, "faults.random.kinds"),
        ({"random": {"kinds": ["robot_teleport"]}}, "faults.random.kinds.0"),
        ({"random": {"severities": [2, 5]}}, "faults.random.severities.1"),
        ({"seed": -1}, "faults.seed"),
        ({"seed": 1, "events": "sensor_nan"}, "faults.events"),
    ],
)
def test_a_bad_faults_entry_is_a_config_error_naming_the_field(faults, field):
    with pytest.raises(ConfigError) as err:
        scenario_from_dict({"faults": faults})
    assert str(err.value).startswith(field + ":"), str(err.value)


def test_a_bad_faults_entry_in_a_file_names_the_file_and_the_field(tmp_path):
    text = SCENARIO.read_text() + '\n[faults]\n[[faults.events]]\nkind = "sensor_nan"\nat_s = 1.0\n'
    good = tmp_path / "good.toml"
    good.write_text(text)
    sc = spacehil.load_scenario(good)
    assert sc.faults.events[0].kind == "sensor_nan" and sc.faults.events[0].severity == 2
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "severity = 7\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: faults\.events\.0\.severity: must be <= 3"):
        spacehil.load_scenario(bad)


def test_the_schedule_expands_events_and_seeded_random_draws():
    sc = scenario_from_dict(
        {
            "faults": {
                "seed": 4,
                "events": [{"kind": "sensor_spike", "at_s": 7.5, "severity": 3, "channel": 2}],
                "random": {"every_s": 10.0, "kinds": ["sensor_nan", "robot_late"]},
            }
        }
    )
    a = expand_schedule(sc.faults, 60.0, 0.001)
    b = expand_schedule(sc.faults, 60.0, 0.001)
    assert a == b  # seeded
    assert [f.tick for f in a] == [5000, 7500, 15000, 25000, 35000, 45000, 55000]
    assert a[1] == Fault("sensor_spike", 7500, 3, 2)
    assert {f.kind for f in a if f.tick != 7500} <= {"sensor_nan", "robot_late"}
    # the SimDriver has no packets to delay: random draws keep to what it applies
    sim = expand_schedule(sc.faults, 60.0, 0.001, SIM_KINDS)
    assert all(f.kind in ("sensor_nan", "sensor_spike") for f in sim)
    with pytest.raises(ValueError, match="faults.events.0.kind"):
        bad = scenario_from_dict({"faults": {"events": [{"kind": "robot_late", "at_s": 1.0}]}})
        expand_schedule(bad.faults, 60.0, 0.001, SIM_KINDS)


def test_every_kind_has_three_severities_and_an_expected_action():
    sc = spacehil.load_scenario(SCENARIO)
    assert set(SEVERITY) == set(KINDS)
    for kind in KINDS:
        for sev in (1, 2, 3):
            action, why = expected_action(kind, sev, sc, lever_m=1.0)
            assert action in ACTIONS and why, (kind, sev)


# -- the injectors, without sockets ---------------------------------------------------


def test_the_emulator_injector_loses_doubles_swaps_and_holds_rob_packets():
    sc = spacehil.load_scenario(SCENARIO)

    def wire(kind, n_packets=8, onset=2, calls=False):
        inj = EmulatorFaults([Fault(kind, onset, 2, 0)], sc)
        inj._k0 = 0  # the exchange is live (what tick() sets at the first answer)
        sent = []  # (the rob_send call that put it on the wire, the packet)
        for k in range(n_packets):
            inj._k = k
            inj._start_due(k)
            inj.rob_send(bytes([k]), lambda d, k=k: sent.append((k, d[0])))
        return sent if calls else [d for _, d in sent]

    m = SEVERITY["robot_duplicate"][2][1]
    assert wire("robot_packet_loss") == [0, 1, 5, 6, 7]  # 3 lost from the onset
    # robot_late: the 3 packets of calls 2, 3, 4 are held (nothing goes out at those
    # calls) and all go out, in order, at the next call, before its own packet
    late = wire("robot_late", calls=True)
    assert [c for c, _ in late] == [0, 1, 5, 5, 5, 5, 6, 7], late
    assert [d for c, d in late if c == 5] == [2, 3, 4, 5]
    assert [d for _, d in late] == list(range(8))  # nothing lost
    assert wire("robot_duplicate")[: 2 + 2 * m][2:8] == [2, 2, 3, 3, 4, 4]
    assert wire("robot_reorder", 16)[:8] == [0, 1, 3, 2, 5, 4, 7, 6]


def test_the_emulator_injector_on_the_sensor_records():
    sc = spacehil.load_scenario(SCENARIO)
    inj = EmulatorFaults([Fault("sensor_nan", 1, 2, 0), Fault("sensor_stuck", 20, 2, 0)], sc)
    inj._k0 = 0
    out = []
    for k in range(40):
        inj._k = k
        inj._start_due(k)
        send, w, status = inj.rdt(np.full(6, float(k)))
        out.append((send, w[0], status))
    assert [o[2] for o in out[1:11]] == [NAN_STATUS] * 10 and out[11][2] == 0
    assert [o[1] for o in out[20:35]] == [20.0] * 15 and out[35][1] == 35.0  # stuck 15 samples


def test_a_scenario_with_faults_applies_them_in_the_simdriver(tmp_path):
    """``[faults]`` in a scenario: the SimDriver's default hook; a NaN stops, never in dynamics."""
    sc = spacehil.load_scenario(
        SCENARIO, faults={"events": [{"kind": "sensor_nan", "at_s": 0.3, "severity": 1}]}
    )
    drv = SimDriver(sc, pacing="robot", cycle_s=0.004, lockstep=True)
    assert isinstance(drv.tamper, SimFaults)
    res = run_hil(sc, drv, 1.0, tmp_path / "hil", realtime=False, quiet=True)
    rt = res.summary["realtime"]
    assert rt["safety_stop_code"] == "NONFINITE_MEAS", rt["safety_stop"]
    assert abs(rt["stop_tick"] - 300) <= 8, rt["stop_tick"]  # within a cycle of the onset
    c = read_log(tmp_path / "hil").columns
    for name in ("comp_Fx_N", "des_x_m", "des_vx_mps", "E_port_J"):
        assert np.isfinite(c[name]).all(), name  # the NaN never reached the dynamics
    assert drv.tamper.applied[0]["kind"] == "sensor_nan"


_TIMING = ("rt_recv_ns", "rt_reply_ns", "rt_latency_ns", "rt_lateness_ns")  # wall clock


def _lockstep_run(sc, out, duration_s, tamper=None):
    drv = SimDriver(sc, pacing="robot", cycle_s=0.004, lockstep=True, tamper=tamper)
    run_hil(sc, drv, duration_s, out, realtime=False, quiet=True)
    return read_log(out).columns, drv


def test_a_fault_not_started_yet_leaves_the_run_bit_identical(tmp_path):
    """A ``[faults]`` section whose fault lies beyond the run changes no logged tick."""
    plain = spacehil.load_scenario(SCENARIO)
    later = spacehil.load_scenario(
        SCENARIO, faults={"events": [{"kind": "sensor_spike", "at_s": 100.0, "severity": 3}]}
    )
    a, _ = _lockstep_run(plain, tmp_path / "plain", 0.4)
    b, drv = _lockstep_run(later, tmp_path / "later", 0.4)
    assert isinstance(drv.tamper, SimFaults) and not drv.tamper.applied
    assert set(a) == set(b) and len(a["mea_Fx_N"]) == 400
    differ = [k for k in a if k not in _TIMING and not np.array_equal(a[k], b[k], equal_nan=True)]
    assert differ == []
    # the ticks between packets carry the sensor's own samples, not the packet's held
    assert len(np.unique(a["mea_Fx_N"][a["rt_tick_in_cycle"] < 3])) > 100


def test_an_identifier_outlier_reaches_the_controller_on_one_tick(tmp_path):
    """One in-contact sample of +0.7 max_force_N: one logged tick, before it none changed."""
    sc = spacehil.load_scenario(SCENARIO)
    a, _ = _lockstep_run(sc, tmp_path / "plain", 1.0)
    inj = SimFaults([Fault("identifier_outlier", 600, 3, 0)], sc)
    b, _ = _lockstep_run(sc, tmp_path / "outlier", 1.0, tamper=inj)
    rec = inj.applied[0]
    assert rec["samples"] == 1 and rec["tick"] >= 600 + 40  # after 40 samples in contact
    amp = SEVERITY["identifier_outlier"][2][2] * sc.safety.max_force_N
    d = b["mea_Fx_N"] - a["mea_Fx_N"]
    i = int(np.flatnonzero(b["meas_tick"] - b["meas_tick"][0] == rec["tick"])[0])
    assert np.all(d[:i] == 0.0)  # nothing before it
    assert abs(abs(d[i]) - amp) < 1e-6 * amp  # the outlier, on its own tick
    big = np.flatnonzero(np.abs(d) > 0.25 * amp)
    assert big.tolist() == [i], big  # and on no other (the controller's reaction is small)


def test_sensor_faults_apply_per_sample_between_the_packets():
    """SimFaults.sample: a 10-sample NaN is 10 facility samples, whatever the cycle."""
    sc = spacehil.load_scenario(SCENARIO)
    inj = SimFaults([Fault("sensor_nan", 5, 2, 0)], sc)
    ok = [inj.sample(1000 + k, np.full(6, 1.0)) for k in range(30)]
    assert ok == [True] * 5 + [False] * 10 + [True] * 15
    assert inj.applied[0]["samples"] == 10


def test_random_faults_are_drawn_as_the_run_gets_to_them():
    """No schedule is expanded ahead: an open-ended run holds what it has reached."""
    cfg = {"seed": 2, "random": {"every_s": 0.1, "kinds": ["sensor_spike"]}}
    sc = scenario_from_dict({"faults": cfg})
    inj = SimFaults(sc.faults, sc)
    assert len(inj.faults) == 0
    w = np.zeros(6)
    for k in range(1000):  # 1 s of samples: draws at 0.05, 0.15, ... 0.95 s
        inj.sample(k, w)
    assert len(inj.applied) == 10 and len(inj.faults) == 10
    assert [f.tick for f in inj.faults] == [
        f.tick for f in expand_schedule(sc.faults, 1.0, sc.sample_time_s, SIM_KINDS)
    ]
    bounded = SimFaults(sc.faults, sc, duration_s=0.5)
    for k in range(1000):
        bounded.sample(k, w)
    assert len(bounded.applied) == 5
    with pytest.raises(ConfigError, match=r"^faults\.random\.every_s: must be >= 0\.1"):
        scenario_from_dict({"faults": {"random": {"every_s": 1e-9}}})


@pytest.mark.parametrize("value", ["4", "0", "a", "1,,2"])
def test_the_faults_command_refuses_a_bad_severity(tmp_path, value):
    from typer.testing import CliRunner

    from spacehil.cli import app

    args = ["faults", str(SCENARIO), "--out", str(tmp_path), "--kinds", "motion_unreachable"]
    res = CliRunner().invoke(app, [*args, "--severities", value])
    assert res.exit_code == 2, res.output
    assert "--severities" in res.output and "1, 2 or 3" in res.output, res.output
    assert "Traceback" not in res.output and not (tmp_path / "faults.json").exists()
    with pytest.raises(ValueError, match="severities"):
        run_matrix(SCENARIO, tmp_path, kinds=("motion_unreachable",), severities=(0,))


@pytest.mark.parametrize("value", ["-1", "65535"])
def test_the_faults_command_refuses_a_bad_port_before_any_case(tmp_path, value):
    from typer.testing import CliRunner

    from spacehil.cli import app

    args = ["faults", str(SCENARIO), "--out", str(tmp_path), "--kinds", "sensor_nan"]
    res = CliRunner().invoke(app, [*args, "--port", value])
    assert res.exit_code == 2, res.output
    flat = " ".join(res.output.split())
    assert "port (--port): must be 0 (OS-assigned ports)" in flat, res.output
    assert "Traceback" not in res.output and not (tmp_path / "faults.json").exists()


def test_close_rig_releases_an_emulated_rig_that_run_hil_never_opened(tmp_path):
    """The RSI side of an emulated rig is open before ``run_hil``; a run that raises before
    opening the driver (here a bad limit) must not leave its socket bound."""
    import socket

    from spacehil.faults.matrix import close_rig
    from spacehil.hw.emulator import emulated_rig
    from spacehil.rt.runner import run_hil

    sc = spacehil.load_scenario(SCENARIO)
    emu, drv = emulated_rig(sc)
    held = [drv.rsi.address, emu.netft_address]
    with pytest.raises(ConfigError, match=r"^limits: unknown \['no_such_limit'\]"):
        run_hil(sc, drv, 0.1, tmp_path / "hil", limits={"no_such_limit": 1})
    assert drv.rsi.address == held[0]  # still open: run_hil raised before its own open
    assert close_rig(drv, emu) == (None, None)
    assert drv.rsi.address is None and emu.netft_address is None
    for addr in held:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(addr)  # free again


# -- the matrix ---------------------------------------------------------------------

SUBSET = [
    ("motion_joint_limit", 1, "none"),  # SimDriver
    ("identifier_outlier", 3, "paper"),  # SimDriver
    ("sensor_nan", 3, "paper"),  # emulator: a long invalid stretch is a stale sensor
    ("robot_packet_loss", 2, "none"),  # emulator: a short loss is ridden through
    ("sensor_spike", 2, "paper"),  # emulator: below the force limit, not refused
    ("robot_frozen_ipoc", 3, "none"),  # emulator: a frozen controller is a safe stop
]


def test_a_matrix_subset_meets_the_bar_and_the_schema(tmp_path):
    rows = []
    for kind, sev, strat in SUBSET:
        rows += run_matrix(SCENARIO, tmp_path / kind, kinds=(kind,), severities=(sev,),
                           strategies=(strat,))  # fmt: skip
    doc = json.loads((tmp_path / SUBSET[-1][0] / "faults.json").read_text())
    assert set(doc) >= {"scenario", "rows", "failures", "severity_table", "wall_s"}
    assert doc["rows"] == json.loads(json.dumps(rows[-1:], default=str))
    for r in rows:
        print(f"{r['fault']} s{r['severity']} {r['strategy']}: {r['action']} (expected "
              f"{r['expected_action']}), detected {r['detected']} after "
              f"{r['detected_after_ticks']} by {r['detected_by']}, {r['wall_s']} s")  # fmt: skip
        assert set(ROW_FIELDS) <= set(r), set(ROW_FIELDS) - set(r)
        assert isinstance(r["crashed"], bool) and isinstance(r["detected"], bool)
        assert r["action"] in ACTIONS and r["expected_action"] in ACTIONS
        assert r["detected_after_ticks"] is None or r["detected_after_ticks"] >= 0
        assert not r["crashed"], r.get("traceback")
        assert not r["nan_reached_dynamics"]
        assert r["applied"], r
        assert r["action"] == r["expected_action"], r
    by = {(r["fault"], r["severity"]): r for r in rows}
    assert by[("motion_joint_limit", 1)]["detected_by"] == "JOINT_LIMIT"
    assert by[("sensor_nan", 3)]["stop"] == "STALE_SENSOR"
    ident = by[("identifier_outlier", 3)]["identifier"]
    assert ident["finite"] and ident["bounded"], ident
