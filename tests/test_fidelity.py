"""Fidelity against the ground truth: the figures, the physics they must show,
and the scenarios shipped for them.

The physics: with no delay, no lag and no noise the loop of ``none`` reproduces the
truth, so every error is tiny; an off-centre impact spins the bodies in the truth and
the loop renders the same spin; the errors of ``none`` grow with the delay; a central
impact rebounds straight back in the loop as in space.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path

import numpy as np
import pytest

import spacehil
import spacehil.runner as runner
from scriptutil import load_script
from spacehil.compare import compare
from spacehil.metrics import (
    FIDELITY_COLLISIONS,
    fidelity_aggregates,
    fidelity_table,
    rebound_direction_error_deg,
)
from spacehil.tracking import TRACK_ROWS, PortTracker

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
VW = SCENARIOS / "virtual_wall.toml"
OFFCENTRE = SCENARIOS / "offcentre_impact.toml"
NEW_SCENARIOS = ("offcentre_impact", "oblique_docking", "soft_wall", "stiff_wall")
#: no delay, no lag, no noise anywhere in the loop
IDEAL = {
    "robot.transport_delay_s": 0.0,
    "robot.servo_time_constant_s": 0.0,
    "sensor.time_constant_s": 0.0,
    "sensor.noise_force_N": 0.0,
    "sensor.noise_moment_Nm": 0.0,
}
QUIET = {"sensor.noise_force_N": 0.0, "sensor.noise_moment_Nm": 0.0}


def _fid(path, strategy="none", **updates):
    res = spacehil.run(path, strategy, **updates)
    return res, res.summary["fidelity"]


@pytest.fixture(scope="module")
def ideal_wall():
    return _fid(VW, duration_s=8.0, **IDEAL)


@pytest.fixture(scope="module")
def ideal_offcentre():
    return _fid(OFFCENTRE, duration_s=8.0, **IDEAL)


# -- the physics ----------------------------------------------------------------------


def test_ideal_loop_reproduces_the_truth_on_the_virtual_wall(ideal_wall):
    res, f = ideal_wall
    assert f["n_expected"] >= 3 and f["n_compared"] == f["n_expected"], f
    # the same sampling bias as the CoV (speeds at the gate's first tick after the
    # contact, at ||F|| < force_off): a few 1e-4
    assert f["max_abs_cov_error"] < 1e-3, f["max_abs_cov_error"]
    assert f["max_abs_peak_force_rel_error"] < 1e-3, f["max_abs_peak_force_rel_error"]
    assert f["max_abs_duration_error_s"] < 1e-4, "real contact lasts as long as in space"
    assert f["max_rebound_direction_error_deg"] < 1e-6, "1-D: straight back"
    assert f["max_angular_velocity_error_radps"] < 1e-12, "1-D: no spin"
    # E after the collision, taken at the gate's end where ~ F_off^2 / 2k is still in
    # the spring: a few 1e-4 of E0; at the end of the run, in free flight: ~1e-4
    assert f["max_abs_energy_rel_error"] < 2e-3, f["max_abs_energy_rel_error"]
    assert abs(f["energy_rel_error"]) < 1e-3, f["energy_rel_error"]
    assert f["peak_force_source"] == "true"
    for row in f["collisions"][: f["n_expected"]]:
        assert row["truth_duration_s"] == pytest.approx(row["duration_s"], abs=1e-4)
        assert row["duration_s"] > 0.15, "test set-up: a 70 N/mm contact lasts ~0.2 s"


def test_offcentre_impact_spins_the_bodies_and_the_ideal_loop_renders_it(ideal_offcentre):
    res, f = ideal_offcentre
    assert f["n_compared"] >= 3, f
    for row in f["collisions"][: f["n_compared"]]:
        w_true = np.array(row["truth_angular_velocity_out_radps"])
        w = np.array(row["angular_velocity_out_radps"])
        # a wall force along x with lever arms in y: the spin is about z, a few mrad/s
        assert abs(w_true[2]) > 3e-3, f"collision {row['n']}: truth spin {w_true}"
        assert np.linalg.norm(w_true[:2]) < 1e-6 * abs(w_true[2]), "the spin is about z"
        assert row["angular_velocity_error_radps"] < 1e-3 * np.linalg.norm(w_true), row
        np.testing.assert_allclose(w, w_true, rtol=0, atol=1e-3 * np.linalg.norm(w_true))
        # the rebound leaves at an angle (rotation of the servicer), rendered alike
        v_true = np.array(row["truth_velocity_out_mps"])
        assert rebound_direction_error_deg(v_true, [np.sign(v_true[0]), 0, 0]) > 1.0
        assert row["rebound_direction_error_deg"] < 0.05, row["rebound_direction_error_deg"]
    # the alternating walls give the spin alternating signs
    spins = [r["truth_angular_velocity_out_radps"][2] for r in f["collisions"][:3]]
    assert spins[0] * spins[1] < 0, spins
    assert f["max_abs_cov_error"] < 2e-3 and f["max_abs_energy_rel_error"] < 2e-3, f


def test_errors_of_none_grow_with_the_delay():
    """The uncompensated loop's first collisions: every error grows with the robot's delay."""
    figures = []
    for delay in (0.0, 0.008, 0.022):
        _, f = _fid(VW, duration_s=6.0, **{"robot.transport_delay_s": delay, **QUIET})
        first = f["collisions"][0]
        assert f["n_compared"] >= 2, (delay, f)
        figures.append(
            (
                f["max_abs_cov_error"],
                first["cov_error"],
                first["peak_force_rel_error"],
                first["energy_rel_error"],
                first["duration_error_s"],
            )
        )
    for k, name in enumerate(("max |dCoV|", "|dCoV_1|", "dF_1/F", "dE_1/E0", "dt_c,1")):
        col = [x[k] for x in figures]
        assert col[0] < col[1] < col[2], f"{name} does not grow with the delay: {col}"
    assert figures[0][0] > 0.1, "test set-up: the servo lag alone makes energy"
    assert figures[2][2] > 0.3, "22 ms: the peak force is well above the truth's"


def test_central_impact_rebounds_straight_back_at_any_delay():
    """In 1-D the direction and the spin are exact, however wrong the rebound speed."""
    _, f = _fid(VW, duration_s=6.0, **{"robot.transport_delay_s": 0.022, **QUIET})
    assert f["max_abs_cov_error"] > 0.5, "test set-up: the delay makes the CoV wrong"
    # ~0: the robot's lateral tracking errors (rounding in IK/FK) give the wall
    # force a lever arm of nanometres
    assert f["max_rebound_direction_error_deg"] < 1e-4, f["max_rebound_direction_error_deg"]
    assert f["max_angular_velocity_error_radps"] < 1e-8, f["max_angular_velocity_error_radps"]


def test_run_energy_error_is_the_final_kinetic_energies(ideal_wall):
    res, f = ideal_wall
    e0 = f["kinetic_energy_initial_J"]
    assert e0 == pytest.approx(res.summary["energy"]["kinetic_energy_initial_J"], rel=1e-12)
    energy = res.summary["energy"]
    assert f["kinetic_energy_final_J"] == energy["kinetic_energy_final_J"]
    assert f["truth_kinetic_energy_final_J"] == energy["truth_kinetic_energy_final_J"]
    expected = (f["kinetic_energy_final_J"] - f["truth_kinetic_energy_final_J"]) / e0
    assert f["energy_rel_error"] == pytest.approx(expected, rel=1e-12)
    assert f["t_final_s"] == pytest.approx(res.summary["duration_s"] - 0.001)


# -- the truth's new records ----------------------------------------------------------


def test_truth_collision_end_state(ideal_offcentre):
    res = ideal_offcentre[0]
    tr = res.truth
    assert len(tr.collisions) >= 3
    for c, nxt in zip(tr.collisions, tr.collisions[1:], strict=False):
        assert np.linalg.norm(c.velocity_out_mps) == pytest.approx(c.speed_out_mps, rel=1e-12)
        # free flight after the contact: the energy stays what it was at its end
        k = int(np.searchsorted(tr.t_s, 0.5 * (c.t_end_s + nxt.t_start_s)))
        assert tr.kinetic_energy_J[k] == pytest.approx(c.kinetic_energy_out_J, rel=1e-8)
        # and the tool moves as it left the contact (no force; slow rotation only)
        assert np.linalg.norm(tr.tool_velocity_mps[k] - c.velocity_out_mps) < 0.05 * c.speed_out_mps


# -- the definitions on hand-made records ---------------------------------------------


def _pairs(n_rendered, n_truth):
    rendered = [
        {"cov": 1.0 + 0.1 * i, "peak_force_N": 110.0, "peak_true_force_N": 100.0 + i}
        for i in range(n_rendered)
    ]
    port = [
        {
            "velocity_out_mps": [-0.02, 0.02 * math.tan(math.radians(30.0)), 0.0],
            "angular_velocity_out_radps": [0.0, 0.0, 0.003],
            "kinetic_energy_out_J": 0.05,
            "duration_s": 0.21,
        }
        for _ in range(n_rendered)
    ]
    truth = [
        {
            "cov": 1.0,
            "peak_force_N": 100.0,
            "t_start_s": 1.0 * i,
            "t_end_s": 1.0 * i + 0.2,
            "duration_s": 0.2,
            "velocity_out_mps": [-0.02, 0.0, 0.0],
            "angular_velocity_out_radps": [0.0, 0.0, 0.001],
            "kinetic_energy_out_J": 0.04,
        }
        for i in range(n_truth)
    ]
    return rendered, port, truth


def test_fidelity_table_definitions():
    rendered, port, truth = _pairs(3, 4)
    rows = fidelity_table(rendered, port, truth, ke0_J=0.1)
    assert [r["n"] for r in rows] == [1, 2, 3, 4], "one row per n up to the longer list"
    r = rows[1]
    assert r["cov_error"] == pytest.approx(0.1)
    assert r["peak_contact_force_N"] == 101.0, "the true contact force's peak, not the measured"
    assert r["peak_force_error_N"] == pytest.approx(1.0)
    assert r["peak_force_rel_error"] == pytest.approx(0.01)
    assert r["duration_error_s"] == pytest.approx(0.01)
    assert r["rebound_direction_error_deg"] == pytest.approx(30.0, rel=1e-12)
    assert r["angular_velocity_error_radps"] == pytest.approx(0.002)
    assert r["energy_rel_error"] == pytest.approx(0.1), "(0.05 - 0.04) / 0.1"
    assert all(math.isnan(rows[3][k]) for k in ("cov_error", "energy_rel_error"))
    # signed: a rendered peak below the truth's is negative
    rendered[0]["peak_true_force_N"] = 90.0
    assert fidelity_table(rendered, port, truth, 0.1)[0]["peak_force_rel_error"] == -0.1


def test_fidelity_aggregates_first_n_collisions():
    rendered, port, truth = _pairs(12, 15)
    rows = fidelity_table(rendered, port, truth, 0.1)
    agg = fidelity_aggregates(rows, len(truth))
    assert FIDELITY_COLLISIONS == 10
    assert (agg["n_collisions"], agg["n_expected"], agg["n_compared"]) == (10, 10, 10)
    assert agg["max_abs_cov_error"] == pytest.approx(0.9), "collision 10, not 12"
    assert fidelity_aggregates(rows, len(truth), 3)["max_abs_cov_error"] == pytest.approx(0.2)
    # the truth has fewer than N; the rendered run stopped before the truth's last
    rendered, port, truth = _pairs(4, 6)
    agg = fidelity_aggregates(fidelity_table(rendered, port, truth, 0.1), len(truth))
    assert (agg["n_truth"], agg["n_expected"], agg["n_compared"]) == (6, 6, 4)
    assert agg["max_abs_cov_error"] == pytest.approx(0.3)
    agg = fidelity_aggregates([], 0)
    assert agg["n_compared"] == 0 and math.isnan(agg["max_abs_cov_error"])
    with pytest.raises(ValueError):
        fidelity_aggregates(rows, 3, 0)


def test_rebound_direction_error():
    assert rebound_direction_error_deg([1, 0, 0], [1, 0, 0]) == 0.0
    assert rebound_direction_error_deg([1, 0, 0], [-1, 0, 0]) == pytest.approx(180.0)
    assert rebound_direction_error_deg([1, 1e-9, 0], [1, 0, 0]) == pytest.approx(
        math.degrees(1e-9), rel=1e-6
    ), "small angles are accurate (no arccos)"
    assert math.isnan(rebound_direction_error_deg([0, 0, 0], [1, 0, 0]))
    assert math.isnan(rebound_direction_error_deg([math.nan, 0, 0], [1, 0, 0]))


def _track(t, gate, pen):
    x = np.zeros((len(TRACK_ROWS), len(t)))
    idx = {name: i for i, name in enumerate(TRACK_ROWS)}
    x[idx["t_s"]] = t
    x[idx["in_contact"]] = gate
    x[idx["penetration_m"]] = pen
    x[idx["des_vx_mps"]] = np.where(t > 0.05, -0.02, 0.02)
    x[idx["des_wz_radps"]] = 1e-3 * t
    x[idx["kinetic_energy_J"]] = 1.0 + t
    return x


@pytest.mark.parametrize("chunk", [1, 7, 1000])
def test_port_tracker_interpolates_the_real_contact_and_ignores_chunking(chunk):
    dt = 0.001
    t = np.arange(100) * dt
    # penetration crosses zero at 0.0103 s and again at 0.0607 s
    pen = np.where(t < 0.0355, t - 0.0103, 0.0607 - t)
    gate = ((t >= 0.015) & (t < 0.064)).astype(float)  # late on, late off
    x = _track(t, gate, pen)
    tr = PortTracker()
    for a in range(0, len(t), chunk):
        tr.update(x[:, a : a + chunk])
    assert tr.intervals == [pytest.approx((0.0103, 0.0607), abs=1e-12)]
    rec = {"i_end": 64, "t_start_s": 0.015, "t_end_s": 0.064}
    (got,) = tr.records([rec])
    assert got["duration_s"] == pytest.approx(0.0504, abs=1e-12)
    assert got["velocity_out_mps"] == [-0.02, 0.0, 0.0]
    assert got["angular_velocity_out_radps"][2] == pytest.approx(0.064e-3)
    assert got["kinetic_energy_out_J"] == pytest.approx(1.064)
    # a gate interval with no real contact (sensor noise): no duration
    (none,) = tr.records([{"i_end": 90, "t_start_s": 0.08, "t_end_s": 0.09}])
    assert math.isnan(none["duration_s"]) and math.isnan(none["kinetic_energy_out_J"])


def test_fidelity_does_not_depend_on_the_chunks(monkeypatch):
    kw = dict(duration_s=5.0, strategy="tdpa")
    whole = spacehil.run(OFFCENTRE, **kw).summary["fidelity"]
    monkeypatch.setattr(runner, "CHUNK_TICKS", 777)  # chunk edges inside collisions
    parts = spacehil.run(OFFCENTRE, **kw).summary["fidelity"]
    assert whole["n_compared"] >= 2
    assert parts == whole


def test_fidelity_is_the_same_without_a_time_series():
    kw = dict(duration_s=5.0, strategy="tdpa")
    mem = spacehil.run(OFFCENTRE, **kw).summary["fidelity"]
    none = spacehil.run(OFFCENTRE, log="none", **kw).summary["fidelity"]
    assert none == mem


# -- the truth sets how many collisions are scored -------------------------------------


@pytest.fixture(scope="module")
def slow_contacts():
    """``tdpn2port`` on the soft wall at 22 ms: its contacts stick for 2.4 s (space's
    last 0.37 s), so it has 4 of the truth's 6 collisions by the scenario's end."""
    return spacehil.run(SCENARIOS / "soft_wall.toml", "tdpn2port",
                        **{"robot.transport_delay_s": 0.022})  # fmt: skip


def test_a_slow_run_is_scored_over_the_truths_collisions(slow_contacts):
    s = slow_contacts.summary
    fid, own, comp = s["fidelity"], s["collisions"], s["comparison"]
    n = fid["n_expected"]
    assert not s["stopped_early"] and len(own) < n  # what the run carried on is for
    assert fid["n_compared"] == n
    assert fid["run_on_collisions"] == n - len(own)
    assert fid["scored_until_s"] == pytest.approx(runner.RUN_ON_FACTOR * s["duration_s"])
    # up to the scenario's end the run carried on is the run itself (the same noise draws)
    for mine, scored in zip(own, comp, strict=False):
        assert (scored["t_start_s"], scored["cov"]) == (mine["t_start_s"], mine["cov"])
    later = comp[len(own) : n]
    assert later and all(r["t_start_s"] > s["duration_s"] for r in later)
    errors = [r["cov_error"] for r in comp[:n]]
    assert fid["max_abs_cov_error"] == max(errors)
    # here the collisions the scenario's end cut off are the run's worst (its bias grows)
    assert max(errors[len(own) :]) > max(errors[: len(own)])
    # the energy over the run stays the run's own
    assert fid["t_final_s"] <= s["duration_s"]
    assert len(fid["collisions"]) == len(comp)


def test_a_run_too_long_to_carry_on_is_scored_over_its_own(monkeypatch):
    monkeypatch.setattr(runner, "RUN_ON_FACTOR", 1e9)  # more ticks than a scenario may have
    res = spacehil.run(SCENARIOS / "soft_wall.toml", "tdpn2port",
                       **{"robot.transport_delay_s": 0.022})  # fmt: skip
    fid = res.summary["fidelity"]
    assert fid["n_compared"] == len(res.summary["collisions"]) < fid["n_expected"]
    assert fid["run_on_collisions"] == 0 and fid["scored_until_s"] == res.summary["duration_s"]


def test_a_run_with_the_truths_collisions_or_stopped_is_not_carried_on():
    _, enough = _fid(VW, "tdpa", duration_s=8.0)
    stopped, short = _fid(VW, "none", **{"robot.transport_delay_s": 0.042})
    assert enough["n_compared"] == enough["n_expected"]
    assert stopped.summary["stopped_early"] and short["n_compared"] < short["n_expected"]
    for res_fid, end in ((enough, 8.0), (short, stopped.summary["duration_s"])):
        assert res_fid["run_on_collisions"] == 0
        assert res_fid["scored_until_s"] == pytest.approx(end)


# -- the scenarios --------------------------------------------------------------------


def test_new_scenarios_are_what_they_say():
    sc = {n: spacehil.load_scenario(SCENARIOS / f"{n}.toml") for n in NEW_SCENARIOS}
    assert sc["offcentre_impact"].servicer.tool_position_m[1] != 0.0, "off the servicer's CoM"
    assert sc["offcentre_impact"].initial.tool_position_m[1] != 0.0, "off the target's CoM"
    assert sc["oblique_docking"].contact.model == "docking"
    assert sc["oblique_docking"].contact.wedge_angle_deg > 0.0
    assert sc["soft_wall"].contact.stiffness_N_per_m == 20_000.0, "20 N/mm"
    assert sc["stiff_wall"].contact.stiffness_N_per_m == 200_000.0, "200 N/mm"
    for name, s in sc.items():
        assert s.name == name and s.duration_s == 20.0


@pytest.mark.parametrize("name", NEW_SCENARIOS)
def test_new_scenario_runs_with_every_strategy(name, tmp_path):
    res = compare(SCENARIOS / f"{name}.toml", tmp_path, plots=False)
    p = res.points[0]
    assert len(p.truth.collisions) >= 5, f"{name}: the truth has few collisions in 20 s"
    assert not res.faults, res.faults
    assert set(p.runs) == set(spacehil.compensation.strategy_names())
    for r in p.runs.values():
        assert r.summary["fidelity"]["n_compared"] >= 1, (name, r.strategy)
    if name in ("offcentre_impact", "oblique_docking"):  # 6 DOF: the bodies spin
        w = [np.linalg.norm(c.angular_velocity_out_radps) for c in p.truth.collisions]
        assert min(w) > 1e-3, f"{name}: truth spin after each collision {w}"


# -- the README's fidelity tables -----------------------------------------------------

DOCS = Path(__file__).resolve().parents[1] / "docs"


def test_readme_fidelity_tables_are_the_measured_file():
    """Each of the README's six tables is what ``docs/fidelity.json`` says, cell by cell."""
    ft = load_script("docs/fidelity_table.py")
    table = json.loads((DOCS / "fidelity.json").read_text())
    readme = (DOCS.parent / "README.md").read_text()
    assert set(ft.SCENARIOS) <= set(table)
    for sc in ft.SCENARIOS:
        block = ft.markdown(table, sc)
        assert block in readme, f"README's {sc} table differs from docs/fidelity.json:\n{block}"
    # "lowest of all strategies in all 24 cells"
    misses = []
    for sc in ft.SCENARIOS:
        for delay in (f"{d:g}" for d in ft.DELAYS):
            ours = table[sc]["hifi"][delay]["max_abs_cov_error"]
            others = [r[delay]["max_abs_cov_error"] for st, r in table[sc].items() if st != "hifi"]
            if any(v is not None and v <= ours for v in others):
                misses.append((sc, delay))
    assert misses == []
    ratios = []
    for sc in ft.SCENARIOS:
        for delay in (f"{d:g}" for d in ft.DELAYS):
            ours = table[sc]["hifi"][delay]["max_abs_cov_error"]
            v, st = min((r[delay]["max_abs_cov_error"], st) for st, r in table[sc].items()
                        if st != "hifi")  # fmt: skip
            ratios.append((v / ours, sc, delay, ours, v, st))
    low, sc, delay, ours, v, st = min(ratios)
    closest = (f"by a factor of {math.floor(100 * low) / 100:.2f} or more (the closest: `{sc}` at "
               f"{1000 * float(delay):g} ms, {ours:.4f} against `{st}`'s {v:.4f})")  # fmt: skip
    flat = " ".join(readme.split())
    assert "lowest of all strategies in all 24 (scenario, delay) cells" in flat
    assert closest in flat, closest
    assert "`hifi` for fidelity. It is the lowest in all 24 cells." in flat
    # the "Which to pick" paragraph's ranges
    central = ("virtual_wall", "docking_2p2hz", "soft_wall", "stiff_wall")
    six_dof = ("offcentre_impact", "oblique_docking")

    def figures(names, strategy, delays=("0", "0.004", "0.022", "0.042")):
        return [table[sc][strategy][d] for sc in names for d in delays]

    assert max(c["max_abs_cov_error"] for c in figures(central, "hifi")) < 0.006
    assert max(c["max_abs_cov_error"] for c in figures(six_dof, "hifi")) < 0.012
    late = ("0.022", "0.042")
    tdpn = figures(central + six_dof, "tdpn2port", late)
    assert all(c["n_compared"] == c["n_expected"] and not c["status"] for c in tdpn)
    off = [c["max_abs_cov_error"] for c in tdpn]
    assert f"{100 * min(off):.1f}-{100 * max(off):.0f} % off" in flat
    paper = [c["max_abs_cov_error"] for c in figures(central, "paper")]
    assert f"({100 * min(paper):.0f}-{100 * max(paper):.0f} % off)" in flat
    for st in ("tdpa", "tank", "wave"):
        assert not any(c["status"] for c in figures(central + six_dof, st)), st
    for st in ("none", "lead", "krenn", "epos_hybrid", "qi_lead", "smith_force", "pos_predict"):
        assert min(c["max_abs_cov_error"] for c in figures(central + six_dof, st, late)) >= 0.4


@pytest.mark.slow
def test_fidelity_file_is_what_the_code_measures(monkeypatch):
    """One column of ``docs/fidelity.json`` measured again: the contested cell, soft_wall at 22 ms.

    Every strategy's status and the collisions it reached, and the max |dCoV| of
    those the safety stop did not end (a diverging run's last figure is the
    divergence's, not a fidelity); a stale file (a strategy changed since it was
    measured) fails here.
    """
    monkeypatch.chdir(DOCS.parent)  # the script's scenarios/ is relative
    ft = load_script("docs/fidelity_table.py")
    table = json.loads((DOCS / "fidelity.json").read_text())["soft_wall"]
    truth = True
    for name in spacehil.compensation.strategy_names():
        fresh, tr = ft.cell("soft_wall", name, 0.022, truth)
        truth = tr if tr is not None else True
        filed = table[name]["0.022"]
        assert fresh["status"] == filed["status"], name
        assert fresh["n_compared"] == filed["n_compared"], name
        if filed["status"]:
            continue
        assert fresh["max_abs_cov_error"] == pytest.approx(
            filed["max_abs_cov_error"], rel=1e-6, abs=1e-9
        ), name


def test_contested_cell_with_the_noise_off_is_each_strategys_bias(monkeypatch, slow_contacts):
    """soft_wall at 22 ms, the closest cell: the README's figures.

    With the noise, ``tdpn2port``'s collisions after the scenario's end (the run
    carried on) and the cell against ``hifi``'s; with the sensor's noise off, what
    is left is each strategy's bias, and ``hifi``'s is under a tenth of
    ``tdpn2port``'s.
    """
    monkeypatch.chdir(DOCS.parent)
    ft = load_script("docs/fidelity_table.py")
    flat = " ".join((DOCS.parent / "README.md").read_text().split())
    filed = json.loads((DOCS / "fidelity.json").read_text())["soft_wall"]
    ours_filed = filed["hifi"]["0.022"]["max_abs_cov_error"]
    theirs_filed = filed["tdpn2port"]["0.022"]["max_abs_cov_error"]
    assert ours_filed < theirs_filed
    assert f"`hifi` {ours_filed:.4f}, `tdpn2port` {theirs_filed:.4f}" in flat
    s = slow_contacts.summary  # the same cell's tdpn2port run
    own = len(s["collisions"])
    late = [r["cov_error"] for r in s["comparison"][own : s["fidelity"]["n_expected"]]]
    assert len(late) == 2 and s["fidelity"]["max_abs_cov_error"] == theirs_filed
    assert f"`tdpn2port`'s fifth and sixth are {late[0]:.4f} and {late[1]:.4f} off" in flat
    quiet = {"sensor.noise_force_N": 0.0, "sensor.noise_moment_Nm": 0.0}
    ours, truth = ft.cell("soft_wall", "hifi", 0.022, True, **quiet)
    rival, _ = ft.cell("soft_wall", "tdpn2port", 0.022, truth, **quiet)
    a, b = ours["max_abs_cov_error"], rival["max_abs_cov_error"]
    assert ours["n_compared"] == ours["n_expected"] == rival["n_compared"] == 6
    off = json.loads((DOCS / "fidelity_noise_off.json").read_text())["soft_wall"]
    for fresh, name in ((ours, "hifi"), (rival, "tdpn2port")):  # the file: what the code measures
        kept = off[name]["0.022"]
        assert fresh["n_compared"] == kept["n_compared"] and not fresh["status"], name
        want = pytest.approx(kept["max_abs_cov_error"], rel=1e-6, abs=1e-9)
        assert fresh["max_abs_cov_error"] == want, name
    assert a < 0.1 * b and b > theirs_filed, (a, b)
    assert f"`hifi` is {a:.4f} and `tdpn2port` {b:.4f}" in flat
    assert f"22 ms `tdpn2port` has a bias of {b:.4f} (noise off, below)" in flat


def test_readme_noise_off_table_is_the_measured_file():
    """The README's table of the biases (noise off) is ``docs/fidelity_noise_off.json``'s,
    and ``hifi`` is the lowest in every cell by the factor the README states."""
    ft = load_script("docs/fidelity_table.py")
    table = json.loads((DOCS / "fidelity_noise_off.json").read_text())
    readme = (DOCS.parent / "README.md").read_text()
    flat = "\n".join(line.strip() for line in readme.splitlines())  # the table is in a bullet
    assert ft.markdown_versus(table) in flat
    ratios = []
    for sc in ft.SCENARIOS:
        for delay in (f"{d:g}" for d in ft.DELAYS):
            ours = table[sc]["hifi"][delay]
            assert ours["n_compared"] == ours["n_expected"] and not ours["status"], (sc, delay)
            others = [(r[delay]["max_abs_cov_error"], st) for st, r in table[sc].items()
                      if st != "hifi" and r[delay]["max_abs_cov_error"] is not None]  # fmt: skip
            v, st = min(others)
            ratios.append(
                (v / ours["max_abs_cov_error"], sc, delay, ours["max_abs_cov_error"], v, st)
            )
    low = min(ratios)
    assert len(ratios) == 24 and low[0] > 1.0
    words = " ".join(readme.split())
    assert f"`hifi` is the lowest in all 24 cells, at least {int(low[0])} times lower" in words
    _, sc, delay, ours, theirs, name = low
    at = f"(`{sc}` at {1000 * float(delay):g} ms: {ours:.4f} against `{name}`'s {theirs:.4f})"
    assert at in words, at


def test_readme_over_noise_draws_is_the_measured_file():
    """The README's "over noise draws" table, its accuracy figures and the table of
    ``hifi``'s medians over seeds 1-12 are ``docs/best_over_seeds.json``'s, and the
    file's counts are its own seeds' figures."""
    bos = load_script("docs/best_over_seeds.py")
    table = json.loads((DOCS / "best_over_seeds.json").read_text())
    readme = (DOCS.parent / "README.md").read_text()
    flat = "\n".join(line.strip() for line in readme.splitlines())  # the table is in a bullet
    assert bos.markdown(table) in flat
    for sc, cells in table.items():
        for delay, c in cells.items():
            rows = c["errors"]
            assert len(rows) == c["seeds"] == 12, (sc, delay)
            # the script's rule: a rival's NaN never beats, hifi's NaN is beaten by all
            lowest = sum(
                r["hifi"] == r["hifi"] and all(not v < r["hifi"] for v in r.values()) for r in rows
            )
            assert lowest == c["lowest"], (sc, delay)
    # "within 0.005 in 11 of 12 draws at 4 ms ... within 0.01 in all, worst 0.0074"
    for sc in ("virtual_wall", "docking_2p2hz"):
        hifi = {d: [r["hifi"] for r in c["errors"]] for d, c in table[sc].items()}
        assert sum(v <= 0.005 for v in hifi["0.004"]) == 11, sc
        assert all(9 <= sum(v <= 0.005 for v in h) <= 11 for h in hifi.values()), sc
    # the table of hifi's median and mean over the same seeds
    for sc, cells in table.items():
        hifi = [[r["hifi"] for r in c["errors"]] for c in cells.values()]
        med = " / ".join(f"{statistics.median(h):.4f}" for h in hifi)
        mean = " / ".join(f"{statistics.mean(h):.4f}" for h in hifi)
        assert f"| {sc} | {med} | {mean} |" in flat, sc
    worst = max(r["hifi"] for sc in ("virtual_wall", "docking_2p2hz")
                for c in table[sc].values() for r in c["errors"])  # fmt: skip
    assert f"worst {100 * worst:.2f} %" in flat.replace("\n", " ")


def test_readme_sensor_lag_table_is_the_measured_file(monkeypatch):
    """The README's table of every strategy with its sensor-lag estimates wrong is
    ``docs/sensor_estimate.json``'s; ``hifi``'s +1 ms cell on the virtual wall measured
    again, and the README's range for it."""
    monkeypatch.chdir(DOCS.parent)
    se = load_script("docs/sensor_estimate.py")
    table = json.loads((DOCS / "sensor_estimate.json").read_text())
    readme = (DOCS.parent / "README.md").read_text()
    flat = "\n".join(line.strip() for line in readme.splitlines())  # the table is in a bullet
    assert se.markdown(table) in flat
    ft = load_script("docs/fidelity_table.py")
    fresh, _ = ft.cell("virtual_wall", "hifi", 0.004, True, **se.estimates(0.003))
    filed = table["virtual_wall"]["hifi"]["+1 ms"]["max_abs_cov_error"]
    assert fresh["max_abs_cov_error"] == pytest.approx(filed, rel=1e-6, abs=1e-9)
    hifi = [table[sc]["hifi"][lb]["max_abs_cov_error"] for sc in se.SCENARIOS
            for lb in se.VARIANTS if lb != "right"]  # fmt: skip
    right = max(table[sc]["hifi"]["right"]["max_abs_cov_error"] for sc in se.SCENARIOS)
    assert min(hifi) > 20 * right  # the finding: misaligned force and kinematics
    words = " ".join(readme.split())
    assert f"`hifi` and `tdpn2port` {100 * min(hifi):.0f}-{100 * max(hifi):.0f} %" in words
    assert f"a wrong estimate there costs {100 * min(hifi):.0f}-{100 * max(hifi):.0f} %" in words


def test_a_misaligned_replica_shifts_the_identified_damping_by_k_times_the_misalignment():
    """The README's reason for the table above: force and kinematics misaligned by
    ``D = tau - tau'`` are, to first order, a damping ``-k D``. The identifier's replica
    lag 1 ms long (short) moves the identified damping by ``+k`` (``-k``) x 1 ms, 70 N s/m
    on the 70 N/mm wall, however far that is from the contact's own damping."""
    k = spacehil.load_scenario(VW).contact.stiffness_N_per_m

    def damping(lag_s):
        res = spacehil.run(VW, "hifi", **{"compensation.identification.sensor_time_constant_s":
                                          lag_s})  # fmt: skip
        return res.summary["identification"]["damping_mean_Ns_per_m"]

    right, long_, short = damping(0.002), damping(0.003), damping(0.001)
    for shift, want in ((long_ - right, k * 0.001), (short - right, -k * 0.001)):
        assert shift == pytest.approx(want, rel=0.1), (shift, want)  # first order, noise
