"""The HIL loop end to end: the paper's problem, zero-delay fidelity, faults."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import spacehil
from spacehil.config import load_scenario
from spacehil.errors import RunFault
from spacehil.loop import N_COLUMNS, build_sim, col, preroll, run_ticks
from spacehil.runner import preroll_ticks

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
ZERO_DELAY = {
    "robot.transport_delay_s": 0.0,
    "robot.servo_time_constant_s": 0.0,
    "rail.transport_delay_s": 0.0,
    "rail.time_constant_s": 0.0,
    "sensor.time_constant_s": 0.0,
    "sensor.noise_force_N": 0.0,
    "sensor.noise_moment_Nm": 0.0,
}


@pytest.fixture(scope="module")
def virtual_wall_none():
    return spacehil.run(SCENARIOS / "virtual_wall.toml", "none")


def test_uncompensated_loop_diverges_while_truth_decays(virtual_wall_none):
    """Done-when of the testbed issue: with the default delays (4 ms + 8 ms
    robot, 2 ms sensor) the rendered CoV is above 1 and rises for at least 4
    collisions; the ground truth's CoV is below 1 and falls."""
    rendered = [c["cov"] for c in virtual_wall_none.summary["collisions"]]
    truth = [c["cov"] for c in virtual_wall_none.summary["truth"]["collisions"]]
    assert len(rendered) >= 4 and len(truth) >= 4
    assert all(c > 1.0 for c in rendered[:4]), rendered
    assert all(b > a for a, b in zip(rendered[:4], rendered[1:4], strict=False)), rendered
    assert all(c < 1.0 for c in truth), truth
    assert all(b < a for a, b in zip(truth, truth[1:], strict=False)), truth
    cof = [c["cof"] for c in virtual_wall_none.summary["collisions"]]
    assert cof[1] > 1.0 and cof[3] > cof[1], cof
    # the loop made energy: between collisions the port energy is negative (the
    # contact gave back more than it took), and the kinetic energy grows
    s = virtual_wall_none.series
    free = s["in_contact"] < 0.5
    assert np.min(s["E_port_J"][free]) < -10.0 * s["kinetic_energy_J"][0]
    assert np.max(s["kinetic_energy_J"][free]) > 2.0 * s["kinetic_energy_J"][0]


def test_zero_delay_loop_renders_the_ground_truth():
    """With no delay, no lag and no noise the robot is exactly where the model
    says, and the rendered rebounds match the ground truth's (symplectic
    Euler at 1 ms against DOP853 at rtol 1e-10)."""
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=8.0, **ZERO_DELAY)
    s = res.series
    for axis in "xyz":
        err = np.abs(s[f"act_{axis}_m"] - s[f"des_{axis}_m"]).max()
        assert err < 1e-12, f"robot pose {axis} differs from the model by {err:.2e} m"
    verr = np.abs(s["act_vx_mps"] - s["des_vx_mps"]).max()
    assert verr < 1e-6, f"robot velocity differs from the model by {verr:.2e} m/s"
    rows = res.summary["comparison"]
    assert len(rows) >= 3
    for r in rows[:3]:
        assert abs(r["cov"] - r["truth_cov"]) < 1e-3, f"collision {r['n']}: {r}"
        assert r["peak_force_N"] == pytest.approx(r["truth_peak_force_N"], rel=2e-3)
    assert res.summary["counters"]["axis_limited_ticks"] == 0


def test_zero_delay_undamped_energy_is_kept():
    res = spacehil.run(
        SCENARIOS / "virtual_wall.toml",
        duration_s=8.0,
        **ZERO_DELAY,
        **{"contact.damping_Ns_per_m": 0.0},
    )
    covs = [c["cov"] for c in res.summary["collisions"]]
    assert len(covs) >= 3
    np.testing.assert_allclose(covs, 1.0, atol=2e-3)


def test_same_seed_same_run_other_seed_other_noise():
    a = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=1.0, truth=False)
    b = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=1.0, truth=False)
    c = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=1.0, truth=False, seed=99)
    np.testing.assert_array_equal(a.log, b.log)
    assert not np.array_equal(a.series["mea_Fx_N"], c.series["mea_Fx_N"])


def test_noise_channel_scale_switches_channels_off_and_keeps_the_others_draws():
    """``sensor.noise_channel_scale`` multiplies each channel's draw: in free
    flight (no contact force before ~0.5 s) a zero leaves that channel's
    measurement exactly the true (zero) force, a one leaves the channel's draws
    as the default run draws them (one stream for all six channels), and a
    negative scale is refused naming the field."""
    dur = {"duration_s": 0.3}
    base = spacehil.run(SCENARIOS / "virtual_wall.toml", "hifi", **dur).series
    scale = [1.0, 0.0, 0.0, 1.0, 0.0, 0.5]
    part = spacehil.run(
        SCENARIOS / "virtual_wall.toml", "hifi", **dur, **{"sensor.noise_channel_scale": scale}
    ).series
    names = [f"mea_F{a}_N" for a in "xyz"] + [f"mea_M{a}_Nm" for a in "xyz"]
    assert np.all(base["true_Fx_N"] == 0.0)  # free flight throughout
    for name, k in zip(names, scale, strict=True):
        assert np.std(base[name]) > 0.0, name
        np.testing.assert_allclose(part[name], k * base[name], rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="noise_channel_scale"):
        load_scenario(SCENARIOS / "virtual_wall.toml").with_updates(
            **{"sensor.noise_channel_scale": [1.0, -1.0, 1.0, 1.0, 1.0, 1.0]}
        )


def test_nan_from_the_sensor_is_held_counted_and_never_reaches_the_dynamics():
    sc = load_scenario(SCENARIOS / "virtual_wall.toml")
    sim = build_sim(sc)
    assert preroll(sim, preroll_ticks(sc)) == 0
    d = sim.cd
    n = 1000
    noise = np.zeros((n, 6))
    noise[600:620, 0] = np.nan  # a burst of NaN on F_x during the first contact
    noise[700, 4] = np.inf
    log = np.full((n, N_COLUMNS), np.nan)
    assert run_ticks(sim, noise, log) == n
    assert d.sensor_faults == 21
    assert np.all(np.isnan(log[600:620, col("mea_Fx_N")]))
    comp = log[:, col("comp_Fx_N") : col("comp_Mz_Nm") + 1]
    assert np.all(np.isfinite(comp)), "a non-finite wrench reached the dynamics"
    # the held value is the last finite measurement
    np.testing.assert_array_equal(comp[600:620], np.repeat(comp[599:600], 20, axis=0))
    assert np.all(np.isfinite(d.bodies))


@pytest.mark.parametrize("strategy", ["none", "paper"])
def test_every_tick_writes_its_whole_log_row_also_the_faulting_one(strategy):
    """The runner's log buffer is never pre-filled: each tick writes every
    column of its row, and a tick that stops at a fault writes NaN where it
    did not get (here: the command of a safety-stopped tick)."""
    sc = load_scenario(SCENARIOS / "virtual_wall.toml").with_updates(
        strategy=strategy, **{"safety.max_force_N": 60.0}
    )
    sim = build_sim(sc)
    assert preroll(sim, preroll_ticks(sc)) == 0
    n = 3000
    sentinel = 1.2345e300
    log = np.full((n, N_COLUMNS), sentinel)
    k = run_ticks(sim, np.random.default_rng(0).standard_normal((n, 6)), log)
    assert 0 < k < n, "the safety stop should end the run in the first contact"
    written = log[: k + 1]
    assert not np.any(written == sentinel), [
        c for c in range(N_COLUMNS) if np.any(written[:, c] == sentinel)
    ]
    assert np.all(log[k + 1 :] == sentinel), "no row after the fault is touched"
    q_cmd = written[:, col("q1_cmd_rad") : col("rail_cmd_m") + 1]
    assert np.all(np.isfinite(q_cmd[:k])) and np.all(np.isnan(q_cmd[k]))


def test_unreachable_pose_stops_the_run_with_everything_computed_so_far():
    with pytest.raises(RunFault) as exc:
        spacehil.run(
            SCENARIOS / "virtual_wall.toml",
            duration_s=20.0,
            truth=False,
            **{
                "initial.relative_velocity_mps": [0.0, 0.0, 0.4],
                "safety.max_speed_mps": 5.0,
                "contact.gap_m": 1.0,  # no contact on the way up
            },
        )
    err = exc.value
    assert "IK" in str(err) or "joint limit" in str(err)
    assert err.tick > 100
    part = err.partial
    assert part is not None and part.summary["status"] != "ok"
    assert len(part.series["t_s"]) == err.tick + 1
    assert np.all(np.isfinite(part.series["des_z_m"][: err.tick]))


def test_unrenderable_initial_pose_fails_before_the_first_tick():
    with pytest.raises(RunFault, match="pre-roll") as exc:
        spacehil.run(
            SCENARIOS / "virtual_wall.toml", truth=False, **{"lab.sensor_position_m": [8, 0, 6.0]}
        )
    assert exc.value.tick == -1


def test_safety_stop_ends_the_run_gracefully():
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", **{"safety.max_force_N": 150.0})
    assert res.summary["stopped_early"] is True
    assert "safety stop" in res.summary["status"]
    assert res.summary["duration_s"] < 20.0
    assert np.nanmax(np.abs(res.series["mea_Fx_N"])) > 150.0


def test_docking_offset_gives_moments_and_rotation():
    res = spacehil.run(
        SCENARIOS / "docking_2p2hz.toml",
        duration_s=2.0,
        truth=False,
        **{"initial.tool_position_m": [-0.14, 0.05, 0.0], "sensor.noise_moment_Nm": 0.0},
    )
    s = res.series
    Fx, Mz = s["true_Fx_N"], s["true_Mz_Nm"]
    i = int(np.argmax(np.abs(Fx)))
    assert abs(Fx[i]) > 50.0
    # M = p x F about the sensor origin, contact point at y = 0.05 m
    assert Mz[i] == pytest.approx(-s["act_y_m"][i] * Fx[i], rel=1e-6)
    assert np.abs(s["des_wz_radps"]).max() > 1e-6, "an off-centre hit must spin the satellites"


def test_logged_command_is_where_the_robot_is_one_tick_later_without_delay():
    """The command of tick k (the pose for (k+1) T) is the robot's joint state
    at tick k + 1 when it has no delay or lag: every log row holds its own tick."""
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=1.0, truth=False, **ZERO_DELAY)
    s = res.series
    for j in range(1, 7):
        cmd, act = s[f"q{j}_cmd_rad"], s[f"q{j}_rad"]
        np.testing.assert_allclose(cmd[:-1], act[1:], rtol=0, atol=1e-12, err_msg=f"joint {j}")
    np.testing.assert_allclose(s["rail_cmd_m"][:-1], s["rail_m"][1:], rtol=0, atol=1e-12)
    assert np.ptp(s["q1_cmd_rad"]) > 0.0 or np.ptp(s["q2_cmd_rad"]) > 0.0, "the arm must move"


def _strip(summary):
    s = dict(summary)
    s.pop("loop_wall_s")
    s.pop("timeseries", None)
    return s


def test_streamed_runs_give_the_same_summary_and_series(tmp_path, monkeypatch):
    """Streaming (no series kept, or written to Parquet chunk by chunk) changes
    nothing: same summary, same time series, whatever the chunk size."""
    import pyarrow.parquet as pq

    import spacehil.runner as runner

    kw = dict(duration_s=8.0, truth=False)
    mem = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", **kw)
    monkeypatch.setattr(runner, "CHUNK_TICKS", 777)  # chunk edges inside collisions
    none = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", log="none", **kw)
    path = tmp_path / "ts.parquet"
    pqr = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", log=path, **kw)
    assert len(mem.summary["collisions"]) >= 3
    assert _strip(none.summary) == _strip(mem.summary)
    assert _strip(pqr.summary) == _strip(mem.summary)
    assert none.series == {} and pqr.series == {}
    table = pq.read_table(path)
    np.testing.assert_array_equal(table.column("des_vx_mps").to_numpy(), mem.series["des_vx_mps"])
    np.testing.assert_array_equal(
        table.column("k_hat_N_per_m").to_numpy(), mem.series["k_hat_N_per_m"]
    )
    assert table.schema.metadata[b"spacehil.units"]


@pytest.mark.parametrize("ticks", [1, 4, 12])
def test_robot_transport_delay_is_exactly_d_ticks(ticks):
    """With a transport delay of d ticks and no servo lag, the robot's joints at
    tick k are the command computed at tick k - 1 - d."""
    kw = {
        **ZERO_DELAY,
        "robot.transport_delay_s": ticks * 1e-3,
        "rail.transport_delay_s": ticks * 1e-3,
    }
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", duration_s=1.0, truth=False, **kw)
    s = res.series
    d = ticks + 1
    for j in range(1, 7):
        np.testing.assert_allclose(
            s[f"q{j}_rad"][d:], s[f"q{j}_cmd_rad"][:-d], rtol=0, atol=1e-12, err_msg=f"joint {j}"
        )


def test_delays_must_be_whole_ticks():
    with pytest.raises(
        spacehil.ConfigError, match="robot.transport_delay_s must be a whole number"
    ):
        spacehil.load_scenario(
            SCENARIOS / "virtual_wall.toml", **{"robot.transport_delay_s": 0.0045}
        )


def test_incremental_joint_sines_keep_the_facility_fk_exact_to_rounding():
    """The facility turns each joint's sine and cosine by the tick's increment
    (exact only every FK_EXACT_EVERY ticks): over a whole run the logged
    actual tool pose equals the exact forward kinematics of the logged joints."""
    from spacehil.math3d import mat_to_quat
    from spacehil.robot.tool import FK_EXACT_EVERY, robot_tool_state

    res = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", truth=False, duration_s=6.0)
    m = build_sim(res.scenario).cm
    log = res.log
    q_cols = [col(f"q{j}_rad") for j in range(1, 7)] + [col("rail_m")]
    rows = range(1, len(log), 37)  # every phase of the exact/incremental cycle
    assert len(rows) > 4 * FK_EXACT_EVERY // 37
    worst_p = worst_q = 0.0
    for i in rows:
        q = np.ascontiguousarray(log[i, q_cols])
        R, p, _, _ = robot_tool_state(
            m.dh, q, np.zeros(7), m.p_lab_mount, m.R_ee_tool, m.p_ee_tool, m.R_lab_S, m.p_lab_S
        )
        worst_p = max(
            worst_p, float(np.abs(np.array(p) - log[i, col("act_x_m") : col("act_z_m") + 1]).max())
        )
        qq = np.array(mat_to_quat(R))
        worst_q = max(worst_q, float(np.abs(qq - log[i, col("act_qw") : col("act_qz") + 1]).max()))
    assert worst_p < 1e-13, f"tool position off by {worst_p:.2e} m"
    assert worst_q < 1e-13, f"tool attitude off by {worst_q:.2e}"


def _tool_pose_of(m, q7):
    from spacehil.robot.tool import robot_tool_state

    R, p, _, _ = robot_tool_state(
        m.dh, np.ascontiguousarray(q7), np.zeros(7), m.p_lab_mount, m.R_ee_tool, m.p_ee_tool,
        m.R_lab_S, m.p_lab_S,
    )  # fmt: skip
    return np.array(R), np.array(p)


def test_incremental_ik_steps_render_the_commanded_pose_exactly_to_rounding():
    """The IK fast path steps each joint by the small angle between consecutive
    ticks' IK pairs (exact atan2 only every IK_EXACT_EVERY ticks): over a whole
    run the forward kinematics of each logged command is the pose it was
    computed for, the next row's desired pose."""
    from spacehil.controller.command import IK_EXACT_EVERY

    res = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", truth=False, duration_s=6.0)
    m = build_sim(res.scenario).cm
    log = res.log
    q_cols = [col(f"q{j}_cmd_rad") for j in range(1, 7)] + [col("rail_cmd_m")]
    rows = range(0, len(log) - 1, 29)  # every phase of the exact/incremental cycle
    assert len(rows) > 4 * IK_EXACT_EVERY // 29
    worst_p = worst_R = 0.0
    for i in rows:
        R, p = _tool_pose_of(m, log[i, q_cols])
        worst_p = max(
            worst_p, float(np.abs(p - log[i + 1, col("des_x_m") : col("des_z_m") + 1]).max())
        )
        q_des = log[i + 1, col("des_qw") : col("des_qz") + 1]
        R_des = np.array(spacehil.math3d.quat_to_mat(tuple(q_des))).reshape(3, 3)
        worst_R = max(worst_R, float(np.abs(R.reshape(3, 3) - R_des).max()))
    assert worst_p < 1e-13, f"tool position off by {worst_p:.2e} m"
    assert worst_R < 1e-13, f"tool attitude off by {worst_R:.2e}"


def test_ik_fast_path_matches_the_exact_ik_on_every_kind_of_step():
    """Small steps take the incremental path (the age counts down), a step
    above IK_INCREMENT_MAX the exact atan2 (the age restarts); either way the
    command equals the exact IK of the pose to rounding, and the exact
    re-anchoring comes every IK_EXACT_EVERY ticks."""
    from spacehil.controller.command import (
        IK_EXACT_EVERY,
        IK_FAST_PATH_MAX_STEP,
        IK_INCREMENT_MAX,
        command_from_pose,
    )
    from spacehil.math3d import mat_mul, quat_exp, quat_to_mat
    from spacehil.robot.kinematics import solve_ik

    sc = load_scenario(SCENARIOS / "virtual_wall.toml")
    sim = build_sim(sc)
    assert preroll(sim, preroll_ticks(sc)) == 0
    m, d = sim.cm, sim.cd
    R0, p0 = _tool_pose_of(m, d.q_cmd.copy())
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    big = IK_EXACT_EVERY + 3
    steps = [2e-4] * big + [1.2 * IK_INCREMENT_MAX] + [1e-4] * 3 + [0.03] + [1e-4] * 2
    angle, ages, moved, worst = 0.0, [], [], 0.0
    for step in steps:
        angle += step
        dR = quat_to_mat(quat_exp(tuple(angle * axis)))
        R = mat_mul(tuple(R0), dR)
        p = tuple(p0 + angle * np.array([0.05, 0.02, -0.03]))
        q_prev = d.q_cmd.copy()
        assert command_from_pose(m.arr[0], d.arr[0], R, p) == 0
        moved.append(float(np.abs(d.q_cmd[:6] - q_prev[:6]).max()))
        ages.append(int(d.ik_age))
        # the exact IK of the same flange pose, from the same reference
        R_lab_S, p_lab_S = np.array(m.R_lab_S).reshape(3, 3), np.array(m.p_lab_S)
        R_lab_tool = R_lab_S @ np.array(R).reshape(3, 3)
        p_lab_tool = R_lab_S @ np.array(p) + p_lab_S
        R_tool_ee = np.array(m.R_tool_ee).reshape(3, 3)
        T = np.eye(4)
        T[:3, :3] = R_lab_tool @ R_tool_ee
        T[:3, 3] = R_lab_tool @ np.array(m.p_tool_ee) + p_lab_tool - m.p_lab_mount
        T[0, 3] -= d.q_cmd[6]
        q_exact = solve_ik(m.dh, T, q_prev[:6], m.q_limits)
        worst = max(worst, float(np.abs(d.q_cmd[:6] - q_exact).max()))
    assert worst < 1e-13, f"fast-path IK off the exact IK by {worst:.2e} rad"
    # exact at the first call, then counting down; re-anchored when it reaches 0
    assert ages[0] == IK_EXACT_EVERY - 1
    assert ages[1:IK_EXACT_EVERY] == list(range(IK_EXACT_EVERY - 2, -1, -1))
    assert ages[IK_EXACT_EVERY] == IK_EXACT_EVERY - 1
    # a larger step: the exact atan2, still on the fast path (the branch kept)
    assert IK_FAST_PATH_MAX_STEP > moved[big] > IK_INCREMENT_MAX
    assert ages[big - 1] < IK_EXACT_EVERY - 1 and ages[big] == IK_EXACT_EVERY - 1
    # a step beyond the fast path's: all branches searched, then exact again
    jump = big + 4
    assert moved[jump] > IK_FAST_PATH_MAX_STEP
    assert ages[jump] == 0 and ages[jump + 1] == IK_EXACT_EVERY - 1


def test_the_same_kernels_run_as_plain_python_with_numba_disabled():
    """NUMBA_DISABLE_JIT=1 (for debugging) runs the very same kernels as Python;
    through the first contact they give the compiled loop's log (to rounding:
    the compiled code fuses multiply-adds)."""
    import json
    import os
    import subprocess
    import sys

    path = str(SCENARIOS / "virtual_wall.toml")
    code = (
        f"import json, spacehil; r = spacehil.run({path!r}, 'paper', truth=False, "
        "duration_s=0.6); print(json.dumps(r.log[::7].tolist()))"
    )
    p = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, "NUMBA_DISABLE_JIT": "1"},
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    plain = np.array(json.loads(p.stdout))
    res = spacehil.run(SCENARIOS / "virtual_wall.toml", "paper", truth=False, duration_s=0.6)
    compiled = res.log[::7]
    assert plain.shape == compiled.shape
    assert np.max(compiled[:, col("true_Fx_N")]) > 10.0, "the window should include a contact"
    np.testing.assert_allclose(plain, compiled, rtol=1e-7, atol=1e-9)
