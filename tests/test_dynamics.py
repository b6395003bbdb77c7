"""Free-floating dynamics (Eq. 3-6): conservation laws and independent references."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from spacehil.dynamics import (
    RK4,
    SYMPLECTIC_EULER,
    angular_momentum,
    check_inertia,
    kinetic_energy,
    linear_momentum,
    sensor_pose,
    step_body,
    step_two_bodies,
    step_two_bodies_frames,
    tool_relative_state,
    tool_relative_state_frames,
    wrench_about_com,
)
from spacehil.facility.contact import contact_wrench, two_faces
from spacehil.math3d import mat_from_array, mat_to_array, quat_to_mat


def _bodies(r_t, v_t, r_s, v_s, w_t=(0, 0, 0), w_s=(0, 0, 0), q_t=None, q_s=None):
    b = np.zeros((2, 13))
    b[0, 0:3], b[0, 3:6], b[0, 10:13] = r_t, v_t, w_t
    b[1, 0:3], b[1, 3:6], b[1, 10:13] = r_s, v_s, w_s
    b[0, 6:10] = (1, 0, 0, 0) if q_t is None else q_t
    b[1, 6:10] = (1, 0, 0, 0) if q_s is None else q_s
    return b


GEOM = dict(
    R_tc_S=mat_from_array(np.eye(3)),
    p_tc_S=(-1.0, 0.0, 0.0),
    R_sc_tool=mat_from_array(np.eye(3)),
    p_sc_tool=(1.5, 0.0, 0.0),
)


def _contact_run(inertia, integrator, offset_y=0.12, n=600, dt=1e-3):
    """Zero-delay contact of the two satellites; returns momentum histories."""
    mass = np.array([4000.0, 300.0])
    I = np.stack(inertia)
    Iinv = np.linalg.inv(I)
    tilt = 0.2
    faces = two_faces((-0.15, 0.0, 0.0), 0.05, 70_000.0, 100.0, 0.001, tilt_rad=tilt)
    # tip 1 mm in front of the (tilted) front face, off the CoM line, servicer spinning
    tip = np.array([-0.125 + offset_y * math.tan(tilt) - 0.001, offset_y, 0.03])
    p_N_S = np.array([-1.0, 0.0, 0.0])
    r_s = p_N_S + tip - np.array([1.5, 0.0, 0.0])
    b = _bodies((0, 0, 0), (0, 0, 0), r_s, (0.02, 0.001, -0.002), w_t=(0.001, -0.002, 0.003),
                w_s=(0.01, 0.02, -0.015))  # fmt: skip
    P, L, forces = [], [], []
    for _ in range(n):
        P.append(linear_momentum(b, mass))
        L.append(angular_momentum(b, mass, I))
        _, p, v, _ = tool_relative_state(b, *GEOM.values())
        F, M, _ = contact_wrench(faces, p, v)
        forces.append(np.linalg.norm(F))
        step_two_bodies(b, F, M, GEOM["R_tc_S"], GEOM["p_tc_S"], mass, I, Iinv, dt, integrator)
    return np.array(P), np.array(L), np.array(forces), b


SPHERICAL = ([np.eye(3) * 3684.0, np.eye(3) * 98.0], "spherical (paper §4.1)")
ASYMMETRIC = (
    [np.diag([3000.0, 3500.0, 4100.0]), np.array([[90.0, 3.0, -2.0], [3.0, 110.0, 1.0],
                                                  [-2.0, 1.0, 70.0]])],
    "asymmetric",
)  # fmt: skip


@pytest.mark.parametrize("integrator", [SYMPLECTIC_EULER, RK4], ids=["symplectic", "rk4"])
@pytest.mark.parametrize("inertia", [SPHERICAL[0], ASYMMETRIC[0]], ids=["spherical", "asymmetric"])
def test_momentum_conserved_under_contact(inertia, integrator):
    """Linear and angular momentum of the two-satellite system are conserved
    through an off-centre, oblique contact with both bodies spinning, to 1e-9
    relative, by both integrators."""
    P, L, forces, _ = _contact_run(inertia, integrator)
    assert forces.max() > 50.0, "the run must actually contain a collision"
    dP = np.abs(P - P[0]).max() / np.linalg.norm(P[0])
    dL = np.abs(L - L[0]).max() / np.linalg.norm(L[0])
    assert dP < 1e-9, f"linear momentum drift {dP:.3e} relative"
    assert dL < 1e-9, f"angular momentum drift {dL:.3e} relative"


def _torque_free(I, w0, T=100.0, dt=1e-3, integrator=RK4):
    mass = np.array([1.0])
    Ia = I[None]
    Iinv = np.linalg.inv(Ia)
    b = np.zeros((1, 13))
    b[0, 6] = 1.0
    b[0, 10:13] = w0
    n = int(round(T / dt))
    for _ in range(n):
        step_body(b, 0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), mass, Ia, Iinv, dt, integrator)
    return b[0]


def _euler_reference(I, w0, T):
    Iinv = np.linalg.inv(I)

    def f(t, y):
        q = y[0:4]
        w = y[4:7]
        w_, x_, y_, z_ = q
        qd = 0.5 * np.array(
            [
                -x_ * w[0] - y_ * w[1] - z_ * w[2],
                w_ * w[0] + y_ * w[2] - z_ * w[1],
                w_ * w[1] - x_ * w[2] + z_ * w[0],
                w_ * w[2] + x_ * w[1] - y_ * w[0],
            ]
        )
        wd = Iinv @ (-np.cross(w, I @ w))
        return np.concatenate([qd, wd])

    y0 = np.concatenate([[1.0, 0, 0, 0], w0])
    sol = solve_ivp(f, (0, T), y0, method="DOP853", rtol=1e-13, atol=1e-14)
    return sol.y[:, -1]


def test_torque_free_asymmetric_body_rk4():
    """Torque-free rotation: kinetic energy and |L| kept (RK4, 1e-10 relative over 100 s,
    1e5 steps), and the state matches solve_ivp (DOP853, rtol 1e-13) to 1e-8."""
    I = np.diag([10.0, 20.0, 30.0])
    w0 = np.array([0.3, 0.05, 0.4])  # near the unstable intermediate axis: a hard case
    T = 100.0
    x = _torque_free(I, w0, T)
    w = x[10:13]
    q = x[6:10]
    E0, E1 = 0.5 * w0 @ I @ w0, 0.5 * w @ I @ w
    R = mat_to_array(quat_to_mat(tuple(q)))
    L0, L1 = np.linalg.norm(I @ w0), np.linalg.norm(R @ I @ w)
    assert abs(E1 - E0) / E0 < 1e-10, f"kinetic energy drift {abs(E1 - E0) / E0:.2e}"
    assert abs(L1 - L0) / L0 < 1e-10, f"|L| drift {abs(L1 - L0) / L0:.2e}"
    # spatial angular momentum vector itself is constant
    assert np.linalg.norm(R @ I @ w - I @ w0) / L0 < 1e-9
    ref = _euler_reference(I, w0, T)
    assert np.max(np.abs(w - ref[4:7])) < 1e-8, "body rate vs solve_ivp"
    q_ref = ref[0:4] / np.linalg.norm(ref[0:4])
    ang = 2 * math.acos(min(1.0, abs(float(q @ q_ref))))
    assert ang < 1e-8, f"attitude differs from solve_ivp by {ang:.2e} rad"
    assert abs(np.linalg.norm(q) - 1.0) < 1e-14, "quaternion stays unit"


def test_wrench_about_com_matches_eq5_6():
    rng = np.random.default_rng(3)
    R = Rotation.random(random_state=4).as_matrix()
    F, M = rng.normal(size=3), rng.normal(size=3)
    p_N_S, r_com = rng.normal(size=3), rng.normal(size=3)
    F_N, tau = wrench_about_com(tuple(F), tuple(M), mat_from_array(R), tuple(p_N_S), tuple(r_com))
    np.testing.assert_allclose(F_N, R @ F, rtol=0, atol=1e-14)
    np.testing.assert_allclose(tau, np.cross(p_N_S - r_com, R @ F) + R @ M, rtol=0, atol=1e-13)


def test_free_flight_is_exact_and_relative_velocity_is_derivative_of_pose():
    """Without a wrench both integrators move the CoM exactly; the relative
    tool velocity equals the time derivative of the relative tool position."""
    mass = np.array([4000.0, 300.0])
    I = np.stack([np.diag([3000.0, 3500.0, 4100.0]), np.diag([90.0, 100.0, 80.0])])
    Iinv = np.linalg.inv(I)
    q_t = Rotation.from_euler("xyz", [0.1, -0.2, 0.3]).as_quat(scalar_first=True)
    b = _bodies((0.1, 0.2, 0.3), (0.001, -0.002, 0.0005), (-2.5, 0.1, 0.0), (0.02, 0.0, 0.001),
                w_t=(0.002, 0.001, -0.003), w_s=(0.01, -0.02, 0.005), q_t=q_t)  # fmt: skip
    r0 = b[:, 0:3].copy()
    _, p0, v0, _ = tool_relative_state(b, *GEOM.values())
    h = 1e-4
    b2 = b.copy()
    step_two_bodies(b2, (0.0,) * 3, (0.0,) * 3, GEOM["R_tc_S"], GEOM["p_tc_S"], mass, I, Iinv,
                    h, RK4)  # fmt: skip
    _, p1, _, _ = tool_relative_state(b2, *GEOM.values())
    np.testing.assert_allclose((np.array(p1) - p0) / h, v0, atol=1e-7)
    for integ in (SYMPLECTIC_EULER, RK4):
        bb = b.copy()
        for _ in range(1000):
            step_two_bodies(bb, (0.0,) * 3, (0.0,) * 3, GEOM["R_tc_S"], GEOM["p_tc_S"], mass, I,
                            Iinv, 1e-3, integ)  # fmt: skip
        np.testing.assert_allclose(bb[:, 0:3], r0 + b[:, 3:6] * 1.0, rtol=0, atol=1e-12)


def test_kinetic_energy_and_sensor_pose():
    mass = np.array([2.0, 3.0])
    I = np.stack([np.eye(3), 2 * np.eye(3)])
    b = _bodies((0, 0, 0), (1, 0, 0), (0, 0, 0), (0, 2, 0), w_t=(1, 0, 0), w_s=(0, 0, 1))
    assert kinetic_energy(b, mass, I) == pytest.approx(0.5 * 2 + 0.5 * 3 * 4 + 0.5 + 1.0)
    R, p = sensor_pose(b, GEOM["R_tc_S"], GEOM["p_tc_S"])
    assert p == pytest.approx((-1.0, 0.0, 0.0))


@pytest.mark.parametrize(
    "I,reason",
    [
        ([[1, 0, 0], [0, -1, 0], [0, 0, 1]], "positive definite"),
        ([[1, 0.5, 0], [0, 1, 0], [0, 0, 1]], "symmetric"),
        ([[1, 0, 0], [0, 1, 0], [0, 0, 5]], "triangle"),
        ([[1, 0], [0, 1]], "3x3"),
        ([[1e308, 0, 0], [0, 3684, 0], [0, 0, 3684]], "triangle"),  # no overflow on the way
    ],
)
def test_check_inertia_rejects(I, reason):
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a RuntimeWarning (overflow) fails the test
        with pytest.raises(ValueError, match=reason):
            check_inertia(I, "servicer.inertia_kg_m2")


def test_torque_free_asymmetric_body_symplectic():
    """The loop's integrator on torque-free asymmetric rotation: the spatial
    angular momentum is kept to rounding (it is exact by construction), the
    kinetic energy to O(dt) and bounded, and the state converges to the
    solve_ivp reference at first order."""
    I = np.diag([10.0, 20.0, 30.0])
    w0 = np.array([0.3, 0.05, 0.4])
    T = 20.0
    ref = _euler_reference(I, w0, T)
    errs = []
    for dt in (2e-3, 1e-3):
        x = _torque_free(I, w0, T, dt=dt, integrator=SYMPLECTIC_EULER)
        w = x[10:13]
        R = mat_to_array(quat_to_mat(tuple(x[6:10])))
        L0 = I @ w0
        assert np.linalg.norm(R @ I @ w - L0) / np.linalg.norm(L0) < 1e-12, "spatial L"
        E0, E1 = 0.5 * w0 @ I @ w0, 0.5 * w @ I @ w
        assert abs(E1 - E0) / E0 < 1e-2, f"energy drift {abs(E1 - E0) / E0:.2e}"
        errs.append(np.max(np.abs(w - ref[4:7])))
    assert errs[1] < errs[0] / 1.6, f"not first order: {errs}"


def test_the_step_on_the_relative_states_frames_is_the_plain_step():
    """The loop steps the dynamics with the frames its relative-state call just
    computed from the same bodies: bit for bit the plain symplectic step, and
    the frames are those of sensor_pose and of the bodies' quaternions."""
    mass = np.array([4000.0, 300.0])
    I, _ = ASYMMETRIC
    I = np.stack(I)
    Iinv = np.linalg.inv(I)
    rot = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_quat(scalar_first=True)
    b = _bodies((0.1, 0, 0), (0.001, 0, 0), (-2.0, 0.2, 0.1), (0.02, 0.001, 0.0),
                w_t=(0.001, -0.002, 0.003), w_s=(0.01, 0.02, -0.015), q_t=rot)  # fmt: skip
    R_tc_S = mat_from_array(Rotation.from_rotvec([0.0, 0.1, 0.0]).as_matrix())
    geom = (R_tc_S, (-1.0, 0.1, 0.0), GEOM["R_sc_tool"], GEOM["p_sc_tool"])
    *rel, R_tc, R_sc, R_S, p_S = tool_relative_state_frames(b, *geom)
    assert tuple(rel[1]) == tuple(tool_relative_state(b, *geom)[1])
    R_S_ref, p_S_ref = sensor_pose(b, R_tc_S, geom[1])
    assert R_S == R_S_ref and p_S == p_S_ref
    assert R_tc == quat_to_mat(tuple(b[0, 6:10])) and R_sc == quat_to_mat(tuple(b[1, 6:10]))
    F, M = (120.0, -3.0, 5.0), (1.0, 2.0, -0.5)
    a, c = b.copy(), b.copy()
    step_two_bodies(a, F, M, R_tc_S, geom[1], mass, I, Iinv, 1e-3, SYMPLECTIC_EULER)
    step_two_bodies_frames(c, F, M, R_tc, R_sc, R_S, p_S, mass, I, Iinv, 1e-3)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, b)
