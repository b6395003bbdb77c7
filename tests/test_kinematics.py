"""Tests of the robot kinematics (Eq. 1-2, closed-form IK, branch selection) and the rail rule."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from spacehil.errors import JointLimitError, UnreachablePoseError
from spacehil.math3d import (
    mat_mul,
    quat_exp,
    quat_to_mat,
    rot_angle_between,
    tf_from_array,
)
from spacehil.robot.kinematics import (
    IK_JOINT_LIMIT,
    IK_OK,
    IK_UNREACHABLE,
    KR_QUANTEC_R2700_DH,
    KR_QUANTEC_R2700_HOME_RAD,
    KR_QUANTEC_R2700_JOINT_ACCEL_LIMITS_RADPS2,
    KR_QUANTEC_R2700_JOINT_LIMITS_RAD,
    KR_QUANTEC_R2700_JOINT_SPEED_LIMITS_RADPS,
    N_IK_SOLUTIONS,
    branch_of,
    check_spherical_wrist_dh,
    dh_transform,
    fk,
    fk_array,
    ik_all,
    kuka_axes_from_q,
    point_velocity,
    q_from_kuka_axes,
    select_solution,
    solve_ik,
    wrap_angle,
)
from spacehil.robot.rail import (
    RAIL_CLAMPED_MAX,
    RAIL_CLAMPED_MIN,
    RAIL_OK,
    base_pose,
    rail_command,
    rail_initial,
)

DH = KR_QUANTEC_R2700_DH
LIM = KR_QUANTEC_R2700_JOINT_LIMITS_RAD
TWO_PI = 2.0 * math.pi

# flange z along base +x, flange x down (KUKA $FLANGE at home)
R_FORWARD = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])


def _pose(R, p):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


def _random_class_dh(rng):
    """A random DH table of the spherical-wrist class (generality of the IK)."""
    dh = DH.copy()
    dh[0, 0] = rng.uniform(0.0, 0.5)  # a1
    dh[0, 2] = rng.uniform(0.2, 1.0)  # d1
    dh[1, 0] = rng.uniform(0.5, 1.5)  # a2
    dh[2, 0] = rng.uniform(-0.2, 0.2)  # a3
    dh[3, 2] = rng.uniform(0.5, 1.5)  # d4
    dh[5, 2] = rng.uniform(0.0, 0.3)  # d6
    dh[:, 3] = rng.uniform(-math.pi, math.pi, 6)
    return check_spherical_wrist_dh(dh)


# --------------------------------------------------------------------- tables
def test_default_tables():
    deg = np.degrees(LIM)
    expected = [[-185, 185], [-50, 85], [-210, 78], [-350, 350], [-125, 125], [-350, 350]]
    np.testing.assert_allclose(deg, expected, atol=1e-12, err_msg="joint limits in q [deg]")
    np.testing.assert_allclose(
        np.degrees(KR_QUANTEC_R2700_JOINT_SPEED_LIMITS_RADPS),
        [105, 101, 107, 136, 129, 206],
        err_msg="joint speed limits [deg/s]",
    )
    assert np.all(KR_QUANTEC_R2700_JOINT_ACCEL_LIMITS_RADPS2 > 0), "acceleration limits"
    check_spherical_wrist_dh(DH)
    # reach to the wrist centre of the class: 0.350 + |(1.150 + 1.200, 0.041)| = 2.70 m
    reach = DH[0, 0] + math.hypot(DH[1, 0] + DH[3, 2], DH[2, 0])
    assert abs(reach - 2.700) < 1e-3, f"wrist-centre reach {reach} m"


def test_home_pose_geometry():
    """q = 0 is KUKA home: upper arm up, forearm forward 41 mm below A3, flange z forward."""
    T = fk_array(DH, KR_QUANTEC_R2700_HOME_RAD)
    np.testing.assert_allclose(
        T[:3, 3],
        [0.350 + 1.200 + 0.215, 0.0, 0.675 + 1.150 - 0.041],
        atol=1e-12,
        err_msg="home flange position [m]",
    )
    np.testing.assert_allclose(T[:3, :3], R_FORWARD, atol=1e-12, err_msg="home flange axes")
    np.testing.assert_allclose(
        np.degrees(kuka_axes_from_q(KR_QUANTEC_R2700_HOME_RAD)),
        [0, -90, 90, 0, 0, 0],
        atol=1e-12,
        err_msg="home in KUKA axes [deg]",
    )


def _axis_rot(axis, ang):
    k = np.asarray(axis, float)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(ang) * K + (1 - math.cos(ang)) * K @ K


def _kuka_chain_fk(A):
    """Independent chain in KUKA axis angles (joint origins/axes of the ROS-Industrial
    kuka_experimental description of the KR 210 R2700 extra; tool0 = $FLANGE)."""
    joints = [
        ((0, 0, 0.675), (0, 0, -1)),
        ((0.350, 0, 0), (0, 1, 0)),
        ((1.150, 0, 0), (0, 1, 0)),
        ((0, 0, -0.041), (-1, 0, 0)),
        ((1.200, 0, 0), (0, 1, 0)),
        ((0.215, 0, 0), (-1, 0, 0)),
    ]
    T = np.eye(4)
    for (o, ax), a in zip(joints, A, strict=True):
        J = np.eye(4)
        J[:3, 3] = o
        J[:3, :3] = _axis_rot(ax, a)
        T = T @ J
    F = np.eye(4)
    F[:3, :3] = _axis_rot((0, 1, 0), math.pi / 2)
    return T @ F


def test_kuka_axis_mapping_matches_independent_chain():
    rng = np.random.default_rng(11)
    for _ in range(100):
        A = rng.uniform(-math.pi, math.pi, 6)
        err = np.abs(_kuka_chain_fk(A) - fk_array(DH, q_from_kuka_axes(A))).max()
        assert err < 1e-12, f"DH FK vs KUKA-axis chain: max |dT| = {err} for A = {A}"
        np.testing.assert_allclose(kuka_axes_from_q(q_from_kuka_axes(A)), A, atol=1e-15)


def test_check_dh_names_row_and_reason():
    bad = DH.copy()
    bad[2, 1] = 0.0
    with pytest.raises(ValueError, match=r"row 3 .*alpha"):
        check_spherical_wrist_dh(bad)
    bad = DH.copy()
    bad[1, 2] = 0.1
    with pytest.raises(ValueError, match=r"row 2 .*d = 0.1"):
        check_spherical_wrist_dh(bad)
    bad = DH.copy()
    bad[4, 0] = 0.05
    with pytest.raises(ValueError, match=r"row 5 .*a = 0.05"):
        check_spherical_wrist_dh(bad)
    with pytest.raises(ValueError, match=r"shape"):
        check_spherical_wrist_dh(DH[:5])
    bad = DH.copy()
    bad[3, 2] = np.nan
    with pytest.raises(ValueError, match=r"row 4 .*non-finite"):
        check_spherical_wrist_dh(bad)


# ------------------------------------------------------------------------- FK
def test_dh_transform_is_eq1():
    a, alpha, d, th = 0.3, -0.7, 0.2, 1.1
    R, p = dh_transform(a, alpha, d, th)
    ct, st, ca, sa = math.cos(th), math.sin(th), math.cos(alpha), math.sin(alpha)
    expected = np.array(
        [[ct, -st * ca, st * sa, a * ct], [st, ct * ca, -ct * sa, a * st], [0, sa, ca, d]]
    )
    np.testing.assert_allclose(np.array(R).reshape(3, 3), expected[:, :3], atol=1e-15)
    np.testing.assert_allclose(p, expected[:, 3], atol=1e-15)


@pytest.mark.parametrize("which", ["default", "random_class"])
def test_fk_matches_roboticstoolbox(which):
    rtb = pytest.importorskip("roboticstoolbox")
    rng = np.random.default_rng(3)
    dh = DH if which == "default" else _random_class_dh(rng)
    robot = rtb.DHRobot([rtb.RevoluteDH(a=a, alpha=al, d=d, offset=off) for a, al, d, off in dh])
    worst = 0.0
    for _ in range(200):
        q = rng.uniform(-math.pi, math.pi, 6)
        err = np.abs(robot.fkine(q).A - fk_array(dh, q)).max()
        worst = max(worst, err)
        assert err < 1e-12, f"FK vs roboticstoolbox DHRobot ({which}): max |dT| = {err}, q = {q}"
    assert worst < 1e-12


# ------------------------------------------------------------------------- IK
@njit(cache=True)
def _roundtrip_stats(dh, qs):
    """Max FK position/orientation error over all valid branches, q-recovery error of the
    branch_of(q) solution, and counts of failures (jitted loop)."""
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    q_ref = np.zeros(6)
    max_pos = 0.0
    max_rot = 0.0
    max_dq = 0.0
    worst_dq_idx = -1
    n_missing = 0
    n_label = 0
    n_nonfinite = 0
    n_sol = 0
    for k in range(qs.shape[0]):
        q = qs[k]
        R, p = fk(dh, q)
        n_sol += ik_all(dh, R, p, q_ref, out_q, out_ok)
        for b in range(8):
            if out_ok[b] == 0:
                continue
            for j in range(6):
                if not math.isfinite(out_q[b, j]):
                    n_nonfinite += 1
            R2, p2 = fk(dh, out_q[b])
            dp = max(abs(p2[0] - p[0]), abs(p2[1] - p[1]), abs(p2[2] - p[2]))
            max_pos = max(max_pos, dp)
            max_rot = max(max_rot, rot_angle_between(R, R2))
            if branch_of(dh, out_q[b]) != b:
                n_label += 1
        b = branch_of(dh, q)
        if out_ok[b] == 0:
            n_missing += 1
            continue
        for j in range(6):
            e = abs(wrap_angle(out_q[b, j] - q[j]))
            if e > max_dq:
                max_dq = e
                worst_dq_idx = k
    return max_pos, max_rot, max_dq, worst_dq_idx, n_missing, n_label, n_nonfinite, n_sol


@pytest.mark.parametrize(("which", "n"), [("default", 10_000), ("random_class", 2_000)])
def test_fk_ik_round_trip(which, n):
    rng = np.random.default_rng(7)
    dh = DH if which == "default" else _random_class_dh(rng)
    qs = rng.uniform(LIM[:, 0], LIM[:, 1], size=(n, 6))
    max_pos, max_rot, max_dq, worst, n_missing, n_label, n_nonfinite, n_sol = _roundtrip_stats(
        dh, qs
    )
    assert n_nonfinite == 0, f"{n_nonfinite} non-finite joint angles in valid IK solutions"
    assert max_pos < 1e-9, f"FK(IK) flange position error {max_pos:.3e} m > 1e-9 m ({which})"
    assert max_rot < 1e-9, f"FK(IK) flange orientation error {max_rot:.3e} rad > 1e-9 ({which})"
    assert n_missing == 0, f"{n_missing} poses where branch_of(q) had no valid IK solution"
    assert max_dq < 1e-8, (
        f"original q not recovered by branch branch_of(q): max |dq| = {max_dq:.3e} rad "
        f"at q = {qs[worst]}"
    )
    assert n_label == 0, f"{n_label} IK solutions whose branch_of() differs from their row"
    assert n_sol >= 4 * n, f"only {n_sol} solutions for {n} reachable poses"


def test_branch_labels_are_geometric():
    """bit0 = 0: wrist centre in front of the shoulder; bit1 = 0: elbow above the A2-wrist line."""
    rng = np.random.default_rng(5)
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    checked = 0
    for _ in range(300):
        q = rng.uniform(LIM[:, 0], LIM[:, 1])
        R, p = fk(DH, q)
        ik_all(DH, R, p, q, out_q, out_ok)
        wc = np.array(p) - DH[5, 2] * np.array(R).reshape(3, 3)[:, 2]
        u = np.array([wc[0], wc[1], 0.0]) / math.hypot(wc[0], wc[1])
        for b in range(8):
            if not out_ok[b]:
                continue
            qb = out_q[b]
            T = np.eye(4)
            frames = []
            for i in range(2):
                Ri, pi = dh_transform(DH[i, 0], DH[i, 1], DH[i, 2], qb[i] + DH[i, 3])
                A = np.eye(4)
                A[:3, :3] = np.array(Ri).reshape(3, 3)
                A[:3, 3] = pi
                T = T @ A
                frames.append(T[:3, 3].copy())
            o1, o2 = frames  # A2 axis point, A3 axis point
            front = (o1 - np.array([0, 0, DH[0, 2]])) @ u >= 0.0
            assert front == (not b & 1), f"branch {b}: shoulder bit vs geometry, q = {qb}"
            w = np.array([(wc - o1) @ u, wc[2] - o1[2]])
            e = np.array([(o2 - o1) @ u, o2[2] - o1[2]])
            if w[0] <= 0.05:  # wrist centre not clearly outside the shoulder: 'above' undefined
                continue
            above = w[0] * e[1] - w[1] * e[0] > 0.0
            assert above == (not b & 2), f"branch {b}: elbow bit vs geometry, q = {qb}"
            checked += 1
    assert checked > 1000


def test_unreachable_pose():
    T = _pose(R_FORWARD, (5.0, 0.0, 1.0))
    out_q = np.full((8, 6), np.nan)
    out_ok = np.ones(8, dtype=np.int64)
    R, p = tf_from_array(T)
    assert ik_all(DH, R, p, np.zeros(6), out_q, out_ok) == 0, "solutions for a pose 5 m away"
    assert not out_ok.any() and np.all(out_q == 0.0), "invalid rows must be cleared"
    sel = np.zeros(6)
    status = select_solution(out_q, out_ok, np.zeros(6), LIM, np.ones(6), sel)
    assert status == IK_UNREACHABLE, f"status {status}, expected IK_UNREACHABLE"
    with pytest.raises(UnreachablePoseError, match=r"\(5\.0000, 0\.0000, 1\.0000\) m"):
        solve_ik(DH, T, KR_QUANTEC_R2700_HOME_RAD, LIM)


def test_pose_outside_joint_limits():
    # flange pointing back at the robot base: reachable only with joints outside their limits
    R_back = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    T = _pose(R_back, (1.5, 0.0, 1.3))
    R, p = tf_from_array(T)
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    n = ik_all(DH, R, p, np.zeros(6), out_q, out_ok)
    assert n == 8, f"{n} solutions, expected 8 (pose inside the workspace)"
    sel = np.zeros(6)
    status = select_solution(out_q, out_ok, np.zeros(6), LIM, np.ones(6), sel)
    assert status == IK_JOINT_LIMIT, f"status {status}, expected IK_JOINT_LIMIT"
    with pytest.raises(JointLimitError) as exc:
        solve_ik(DH, T, KR_QUANTEC_R2700_HOME_RAD, LIM)
    msg = str(exc.value)
    assert "(1.5000, 0.0000, 1.3000) m" in msg, msg
    assert "joint " in msg and "limit" in msg and "deg" in msg, msg
    # the same pose with the limits removed is solvable
    wide = np.array([[-10.0, 10.0]] * 6)
    q = solve_ik(DH, T, KR_QUANTEC_R2700_HOME_RAD, wide)
    np.testing.assert_allclose(fk_array(DH, q), T, atol=1e-12, err_msg="FK of solve_ik result")


@pytest.mark.parametrize("q5", [0.0, 1e-12, -1e-13, math.pi])
def test_wrist_singularity(q5):
    q = np.array([0.3, 0.2, -0.4, 1.0, q5, 0.5])
    q_ref = np.array([0.25, 0.25, -0.35, -2.2, 0.0, 0.4])
    R, p = fk(DH, q)
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    n = ik_all(DH, R, p, q_ref, out_q, out_ok)
    assert n >= 4, f"{n} solutions at the wrist singularity"
    assert np.all(np.isfinite(out_q)), f"non-finite IK output at theta5 = {q5}: {out_q}"
    b = branch_of(DH, q) & 3  # arm branch of q (the wrist bit is ambiguous here)
    assert out_ok[b] and out_ok[b + 4], f"arm branch {b} of q missing: {out_ok}"
    for k in range(8):
        if not out_ok[k]:
            continue
        R2, p2 = fk(DH, out_q[k])
        dp = np.abs(np.subtract(p2, p)).max()
        dr = rot_angle_between(R, R2)
        assert dp < 1e-9 and dr < 1e-9, f"FK round trip at singularity, row {k}: {dp}, {dr}"
    for k in (b, b + 4):
        assert abs(math.sin(out_q[k, 4])) < 1e-9, f"row {k}: theta5 = {out_q[k, 4]}"
        assert abs(wrap_angle(out_q[k, 3] - q_ref[3])) < 1e-15, (
            f"row {k}: theta4 = {out_q[k, 3]} not held at q_ref[3] = {q_ref[3]}"
        )
        # the whole wrist rotation went into theta6
        s = 1.0 if math.cos(q5) > 0 else -1.0
        lhs = wrap_angle(out_q[k, 3] + s * out_q[k, 5] - (q[3] + s * q[5]))
        assert abs(lhs) < 1e-9, f"row {k}: theta4 +- theta6 not preserved ({lhs})"
    if abs(q5) < 1.0:
        sel = np.zeros(6)
        status = select_solution(out_q, out_ok, q_ref, LIM, np.ones(6), sel)
        assert status == IK_OK
        assert abs(sel[3] - q_ref[3]) < 1e-12, f"selected q4 = {sel[3]}, q_ref[3] = {q_ref[3]}"


def test_shoulder_singularity_keeps_q1():
    # wrist centre on the A1 axis: theta1 arbitrary, kept at q_ref[0]
    T = _pose(np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]), (DH[5, 2], 0.0, 2.3))
    R, p = tf_from_array(T)
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    q_ref = np.array([0.7, 0, 0, 0, 0, 0.0])
    n = ik_all(DH, R, p, q_ref, out_q, out_ok)
    assert n > 0 and np.all(np.isfinite(out_q))
    for k in range(8):
        if out_ok[k]:
            expect = 0.7 if not k & 1 else wrap_angle(0.7 + math.pi)
            assert abs(out_q[k, 0] - expect) < 1e-12, f"row {k}: q1 = {out_q[k, 0]}"
            R2, p2 = fk(DH, out_q[k])
            assert np.abs(np.subtract(p2, p)).max() < 1e-9, f"row {k}: FK position"
            assert rot_angle_between(R, R2) < 1e-9, f"row {k}: FK orientation"


def test_solve_ik_nominal_pose():
    T = _pose(R_FORWARD, (1.9, 0.0, 1.3))
    q = solve_ik(DH, T, KR_QUANTEC_R2700_HOME_RAD, LIM)
    np.testing.assert_allclose(fk_array(DH, q), T, atol=1e-12, err_msg="FK of nominal solution")
    margin = np.minimum(q - LIM[:, 0], LIM[:, 1] - q)
    assert margin.min() > math.radians(30), f"joint-limit margins {np.degrees(margin)} deg"
    assert abs(math.sin(q[4])) > 0.3, f"near the wrist singularity: q5 = {q[4]}"
    assert branch_of(DH, q) & 3 == 0, "nominal pose: shoulder front, elbow up"


# --------------------------------------------------------------- trajectories
@njit(cache=True)
def _track_cartesian(dh, R0, p0, q0, q_limits, n_steps, dt):
    """Follow a smooth flange-pose trajectory with ik_all + select_solution(q_ref = previous)."""
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    w = np.ones(6)
    q_prev = q0.copy()
    q = np.zeros(6)
    max_step = 0.0
    max_pos = 0.0
    max_rot = 0.0
    n_bad_status = 0
    b0 = branch_of(dh, q0)
    n_branch_change = 0
    for k in range(n_steps):
        t = k * dt
        p = (
            p0[0] + 0.25 * math.sin(0.7 * t),
            p0[1] + 0.20 * math.sin(0.9 * t + 1.0),
            p0[2] + 0.15 * math.sin(1.1 * t + 2.0),
        )
        phi = (0.3 * math.sin(0.5 * t), 0.25 * math.sin(0.8 * t + 0.5), 0.4 * math.sin(0.6 * t))
        R = mat_mul(R0, quat_to_mat(quat_exp(phi)))
        ik_all(dh, R, p, q_prev, out_q, out_ok)
        status = select_solution(out_q, out_ok, q_prev, q_limits, w, q)
        if status != 0:
            n_bad_status += 1
            continue
        R2, p2 = fk(dh, q)
        max_pos = max(max_pos, abs(p2[0] - p[0]), abs(p2[1] - p[1]), abs(p2[2] - p[2]))
        max_rot = max(max_rot, rot_angle_between(R, R2))
        if k > 0:
            for j in range(6):
                max_step = max(max_step, abs(q[j] - q_prev[j]))
        if branch_of(dh, q) != b0:
            n_branch_change += 1
        q_prev[:] = q
    return max_step, max_pos, max_rot, n_bad_status, n_branch_change


def test_branch_consistency_cartesian_trajectory():
    T0 = _pose(R_FORWARD, (1.9, 0.0, 1.3))
    q0 = solve_ik(DH, T0, KR_QUANTEC_R2700_HOME_RAD, LIM)
    R0, p0 = tf_from_array(T0)
    max_step, max_pos, max_rot, n_bad, n_change = _track_cartesian(
        DH, R0, p0, q0, LIM, 20_000, 1e-3
    )
    assert n_bad == 0, f"{n_bad} ticks without an IK solution within limits"
    assert max_pos < 1e-9 and max_rot < 1e-9, f"FK of selection: {max_pos} m, {max_rot} rad"
    # at 1 ms a joint moving at its speed limit (<= 3.6 rad/s) steps < 4e-3 rad
    assert max_step < 4e-3, f"max joint step per 1 ms tick {max_step:.3e} rad: branch jump"
    assert n_change == 0, f"branch changed on {n_change} ticks"


@njit(cache=True)
def _track_joint_space(dh, q_limits, n_steps, dt):
    """Joint trajectory (q4, q6 ramping through +-pi) -> poses -> IK + selection; max |dq|."""
    out_q = np.zeros((8, 6))
    out_ok = np.zeros(8, dtype=np.int64)
    w = np.ones(6)
    q_true = np.zeros(6)
    q_prev = np.zeros(6)
    q = np.zeros(6)
    max_err = 0.0
    n_bad = 0
    for k in range(n_steps):
        t = k * dt
        q_true[0] = 0.4 * math.sin(0.5 * t)
        q_true[1] = 0.2 + 0.3 * math.sin(0.7 * t)
        q_true[2] = 0.1 + 0.4 * math.sin(0.6 * t + 1.0)
        q_true[3] = -0.5 * t  # to -5 rad: past -pi, inside the +-350 deg range
        q_true[4] = -0.4 + 0.25 * math.sin(0.9 * t)
        q_true[5] = 0.6 * t  # to +6 rad
        if k == 0:
            q_prev[:] = q_true
        R, p = fk(dh, q_true)
        ik_all(dh, R, p, q_prev, out_q, out_ok)
        if select_solution(out_q, out_ok, q_prev, q_limits, w, q) != 0:
            n_bad += 1
            continue
        for j in range(6):
            max_err = max(max_err, abs(q[j] - q_true[j]))
        q_prev[:] = q
    return max_err, n_bad, q_prev[3], q_prev[5]


def test_selection_follows_joint_trajectory_through_pi():
    max_err, n_bad, q4_end, q6_end = _track_joint_space(DH, LIM, 10_000, 1e-3)
    assert n_bad == 0, f"{n_bad} ticks without a solution"
    assert max_err < 1e-8, f"selected q differs from the true joint trajectory by {max_err} rad"
    assert q4_end < -4.9 and q6_end > 5.9, f"q4 / q6 not unwrapped: {q4_end}, {q6_end}"


# --------------------------------------------------------- velocity (Jacobian)
def test_point_velocity_matches_finite_differences():
    rng = np.random.default_rng(9)
    h = 1e-6
    for _ in range(30):
        q = rng.uniform(LIM[:, 0], LIM[:, 1])
        qd = rng.uniform(-1.0, 1.0, 6)
        c = rng.uniform(-0.5, 0.5, 3)  # point in flange coordinates

        def point(qq, c=c):
            R, p = fk(DH, qq)
            return np.array(R).reshape(3, 3), np.array(R).reshape(3, 3) @ c + np.array(p)

        R, x = point(q)
        v, w = point_velocity(DH, q, qd, tuple(x))
        Rp, xp = point(q + h * qd)
        Rm, xm = point(q - h * qd)
        v_fd = (xp - xm) / (2 * h)
        W = (Rp - Rm) / (2 * h) @ R.T  # skew(omega)
        w_fd = 0.5 * np.array([W[2, 1] - W[1, 2], W[0, 2] - W[2, 0], W[1, 0] - W[0, 1]])
        assert np.abs(np.array(v) - v_fd).max() < 1e-7, f"point velocity {v} vs FD {v_fd}"
        assert np.abs(np.array(w) - w_fd).max() < 1e-7, f"angular velocity {w} vs FD {w_fd}"


# ------------------------------------------------------ selection (wrapping)
def _brute_force(sols, ok, q_ref, lim, w, shrink):
    best = None
    for k in range(len(ok)):
        if not ok[k]:
            continue
        cost = 0.0
        for i in range(6):
            cands = sols[k, i] + TWO_PI * np.arange(-8, 9)
            inside = cands[(cands >= lim[i, 0] + shrink) & (cands <= lim[i, 1] - shrink)]
            if inside.size == 0:
                cost = None
                break
            cost += w[i] * np.min((inside - q_ref[i]) ** 2)
        if cost is not None and (best is None or cost < best):
            best = cost
    return best


_angle = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=300, deadline=None)
@given(
    sols=st.lists(st.lists(_angle, min_size=6, max_size=6), min_size=8, max_size=8),
    ok=st.lists(st.booleans(), min_size=8, max_size=8),
    q_ref=st.lists(st.floats(-12.0, 12.0, allow_nan=False), min_size=6, max_size=6),
    lo=st.lists(st.floats(-8.0, 4.0, allow_nan=False), min_size=6, max_size=6),
    width=st.lists(st.floats(0.05, 13.0, allow_nan=False), min_size=6, max_size=6),
    w=st.lists(st.floats(0.01, 10.0, allow_nan=False), min_size=6, max_size=6),
)
def test_select_solution_wrapping_property(sols, ok, q_ref, lo, width, w):
    sols = np.array(sols)
    ok_arr = np.array(ok, dtype=np.int64)
    q_ref = np.array(q_ref)
    lim = np.column_stack([lo, np.array(lo) + np.array(width)])
    w = np.array(w)
    sel = np.full(6, np.nan)
    status = select_solution(sols, ok_arr, q_ref, lim, w, sel)
    if not ok_arr.any():
        assert status == IK_UNREACHABLE, f"status {status} with no valid solution"
        return
    bf_inner = _brute_force(sols, ok_arr, q_ref, lim, w, 1e-9)
    if status == IK_OK:
        assert np.all(sel >= lim[:, 0]) and np.all(sel <= lim[:, 1]), (
            f"selected q {sel} outside limits {lim}"
        )
        congruent = [
            k
            for k in range(8)
            if ok_arr[k] and np.all(np.abs([wrap_angle(x) for x in sel - sols[k]]) < 1e-9)
        ]
        assert congruent, f"selected q {sel} is not congruent mod 2 pi to a valid solution"
        cost = float(np.sum(w * (sel - q_ref) ** 2))
        if bf_inner is not None:
            assert cost <= bf_inner + 1e-6 * (1 + bf_inner), (
                f"weighted distance {cost} > brute-force optimum {bf_inner}"
            )
    else:
        assert status == IK_JOINT_LIMIT, f"status {status}"
        assert bf_inner is None, "IK_JOINT_LIMIT although a solution within limits exists"


def test_select_solution_prefers_nearest_and_wraps():
    sols = np.zeros((N_IK_SOLUTIONS, 6))
    ok = np.zeros(N_IK_SOLUTIONS, dtype=np.int64)
    sols[2] = [0.1, 0.2, 0.3, 3.0, 0.5, -3.0]
    sols[5] = [0.1, 0.2, 0.3, -0.5, 0.5, 0.5]
    ok[[2, 5]] = 1
    q_ref = np.array([0.1, 0.2, 0.3, 3.4, 0.5, -3.4])
    sel = np.zeros(6)
    assert select_solution(sols, ok, q_ref, LIM, np.ones(6), sel) == IK_OK
    np.testing.assert_allclose(sel, sols[2], err_msg="nearest solution (row 2) not chosen")
    q_ref = np.array([0.1, 0.2, 0.3, 5.5, 0.5, -5.5])
    assert select_solution(sols, ok, q_ref, LIM, np.ones(6), sel) == IK_OK
    np.testing.assert_allclose(
        sel,
        [0.1, 0.2, 0.3, TWO_PI - 0.5, 0.5, 0.5 - TWO_PI],
        atol=1e-15,
        err_msg="joints 4/6 not shifted by 2 pi towards q_ref",
    )
    # the shift must respect the limits: 0.3 + 2 pi = 6.58 rad is beyond +350 deg = 6.11 rad
    ok[:] = 0
    ok[5] = 1
    sols[5] = [0.1, 0.2, 0.3, 0.3, 0.5, 0.5]
    q_ref = np.array([0.1, 0.2, 0.3, 6.0, 0.5, 0.5])
    assert select_solution(sols, ok, q_ref, LIM, np.ones(6), sel) == IK_OK
    assert sel[3] == 0.3, f"q4 = {sel[3]}: shifted outside its limit {LIM[3, 1]}"
    narrow = LIM.copy()
    narrow[3] = [1.0, 1.2]
    assert select_solution(sols, ok, q_ref, narrow, np.ones(6), sel) == IK_JOINT_LIMIT


# ----------------------------------------------------------------------- rail
def test_rail_holds_inside_band():
    for x in (3.7, 3.41, 3.99, 3.4, 4.0):
        s, status = rail_command(x, 2.0, 1.7, 0.3, 0.0, 12.0)
        assert s == 2.0 and status == RAIL_OK, f"x_wc = {x}: rail moved to {s} inside the band"


def test_rail_follows_at_band_edges():
    s, status = rail_command(4.5, 2.0, 1.7, 0.3, 0.0, 12.0)
    assert abs(s - 2.5) < 1e-12 and status == RAIL_OK, f"s = {s}: reach not at upper edge"
    s, status = rail_command(3.0, 2.0, 1.7, 0.3, 0.0, 12.0)
    assert abs(s - 1.6) < 1e-12 and status == RAIL_OK, f"s = {s}: reach not at lower edge"
    # a ramp out and back: reach always within the band, rail moves only at the edges
    s, _ = rail_initial(1.7, 1.7, 0.0, 12.0)
    xs = np.concatenate([np.linspace(1.7, 11.0, 500), np.linspace(11.0, 3.0, 500)])
    for x in xs:
        s_new, status = rail_command(x, s, 1.7, 0.3, 0.0, 12.0)
        r = x - s_new
        assert status == RAIL_OK
        assert 1.4 - 1e-12 <= r <= 2.0 + 1e-12, f"reach {r} m outside the comfort band"
        if s_new != s:
            assert abs(abs(r - 1.7) - 0.3) < 1e-12, f"rail moved with reach {r} off the edge"
        s = s_new


def test_rail_clamping_is_flagged():
    s, status = rail_command(20.0, 10.0, 1.7, 0.3, 0.0, 12.0)
    assert s == 12.0 and status == RAIL_CLAMPED_MAX, f"({s}, {status})"
    s, status = rail_command(-3.0, 0.5, 1.7, 0.3, 0.0, 12.0)
    assert s == 0.0 and status == RAIL_CLAMPED_MIN, f"({s}, {status})"
    s, status = rail_initial(5.0, 1.7, 0.0, 12.0)
    assert abs(s - 3.3) < 1e-12 and status == RAIL_OK
    s, status = rail_initial(1.0, 1.7, 0.0, 12.0)
    assert s == 0.0 and status == RAIL_CLAMPED_MIN


def test_base_pose_translates_along_lab_x():
    R0 = (0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0)
    R, p = base_pose(R0, (0.5, 1.0, 0.2), 3.0)
    assert R == R0 and np.allclose(p, (3.5, 1.0, 0.2)), f"base pose {R}, {p}"


def test_fk_point_twist_matches_fk_and_point_velocity():
    from spacehil.robot.kinematics import fk_point_twist

    rng = np.random.default_rng(5)
    p_tool = (0.0, 0.0, 0.9)
    for _ in range(500):
        q = rng.uniform(LIM[:, 0], LIM[:, 1])
        qd = rng.normal(size=6)
        R, o, p, v, w = fk_point_twist(DH, q, qd, p_tool)
        R0, o0 = fk(DH, q)
        p0 = np.array(o0) + np.array(R0).reshape(3, 3) @ p_tool
        v0, w0 = point_velocity(DH, q, qd, tuple(p0))
        assert rot_angle_between(R, R0) < 1e-12 and np.allclose(o, o0, atol=1e-12)
        np.testing.assert_allclose(p, p0, atol=1e-12)
        np.testing.assert_allclose(v, v0, atol=1e-11)
        np.testing.assert_allclose(w, w0, atol=1e-12)
