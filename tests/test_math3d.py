"""spacehil.math3d against scipy.spatial.transform.Rotation, numpy and identities.

Quaternions are scalar-first ``(w, x, y, z)`` in spacehil; scipy is asked for the
same order with ``scalar_first=True``. A unit quaternion and its negative are
the same rotation, so quaternions are compared up to sign where the sign is
not specified.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spacehil.math3d import (
    IDENTITY_R,
    cross,
    dot,
    mat_from_array,
    mat_to_array,
    mat_to_quat,
    quat_exp,
    quat_integrate,
    quat_mul,
    quat_normalize,
    quat_renormalize,
    quat_to_mat,
    rot_angle_between,
    rpy_to_mat,
    shift_wrench,
    skew,
    tf_apply,
    tf_from_array,
    tf_inv,
    tf_mul,
    tf_to_array,
)

EPS = np.finfo(float).eps
SETTINGS = settings(deadline=None, max_examples=150)

# ----------------------------------------------------------------- strategies
unit = st.floats(-1.0, 1.0, allow_nan=False)
coord = st.floats(-10.0, 10.0, allow_nan=False)
vec3 = st.tuples(coord, coord, coord)


@st.composite
def unit_quats(draw):
    q = np.array([draw(unit) for _ in range(4)])
    n = np.linalg.norm(q)
    assume(n > 0.1)
    return tuple(float(x) for x in q / n)


@st.composite
def unit_axes(draw):
    a = np.array([draw(unit) for _ in range(3)])
    n = np.linalg.norm(a)
    assume(n > 0.1)
    return a / n


@st.composite
def near_half_turn(draw, dominant):
    """A rotation by an angle in [pi - 0.3, pi] about an axis whose ``dominant``
    component is the largest (so Shepperd's method takes that pivot)."""
    a = np.array([draw(st.floats(-0.3, 0.3)) for _ in range(3)])
    a[dominant] = draw(st.sampled_from([-1.0, 1.0]))
    a /= np.linalg.norm(a)
    # angle pi - eps with eps spanning 0 (exact half turn) .. 0.3, log-spread
    eps = draw(st.one_of(st.just(0.0), st.floats(1e-12, 0.3)))
    return Rotation.from_rotvec((math.pi - eps) * a)


def _tup(a) -> tuple:
    return tuple(float(x) for x in np.ravel(a))


def _quat_close(q, ref, tol):
    """Distance between two quaternions up to sign."""
    q = np.asarray(q)
    ref = np.asarray(ref)
    return min(np.abs(q - ref).max(), np.abs(q + ref).max()) <= tol


# -------------------------------------------------------- quaternion <-> matrix
@SETTINGS
@given(unit_quats())
def test_quat_to_mat_matches_scipy(q):
    R = mat_to_array(quat_to_mat(q))
    ref = Rotation.from_quat(q, scalar_first=True).as_matrix()
    err = np.abs(R - ref).max()
    assert err < 1e-14, f"quat_to_mat({q}) differs from scipy by {err:.2e}"
    # it is a rotation
    assert np.abs(R @ R.T - np.eye(3)).max() < 1e-14, "quat_to_mat is not orthonormal"
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14), "det(quat_to_mat) != 1"


@SETTINGS
@given(unit_quats())
def test_mat_to_quat_matches_scipy_and_has_nonnegative_w(q):
    R = Rotation.from_quat(q, scalar_first=True)
    got = mat_to_quat(_tup(R.as_matrix()))
    ref = R.as_quat(scalar_first=True)
    assert got[0] >= 0.0, f"mat_to_quat returned w = {got[0]} < 0"
    assert abs(np.linalg.norm(got) - 1.0) < 4 * EPS, "mat_to_quat is not unit"
    assert _quat_close(got, ref, 1e-14), f"mat_to_quat {got} != scipy {ref}"


def _shepperd_pivot(R: np.ndarray) -> int:
    """Index of the pivot Shepperd's method must choose: 0 = w (trace), 1..3 = x, y, z."""
    cands = [np.trace(R), R[0, 0], R[1, 1], R[2, 2]]
    return int(np.argmax(cands))


@pytest.mark.parametrize("dominant", [0, 1, 2], ids=["x-pivot", "y-pivot", "z-pivot"])
@SETTINGS
@given(data=st.data())
def test_mat_to_quat_near_half_turn_every_pivot(dominant, data):
    """Near 180 deg the trace is ~ -1 and the diagonal pivots x, y, z are taken;
    the result must still agree with scipy to rounding."""
    rot = data.draw(near_half_turn(dominant))
    R = rot.as_matrix()
    assert _shepperd_pivot(R) == dominant + 1, "test set-up: wrong Shepperd pivot"
    got = np.array(mat_to_quat(_tup(R)))
    ref = rot.as_quat(scalar_first=True)
    assert got[0] >= 0.0, f"w = {got[0]} < 0"
    assert _quat_close(got, ref, 1e-14), f"near-half-turn quaternion {got} != scipy {ref}"
    # and it reproduces the matrix
    back = mat_to_array(quat_to_mat(tuple(got)))
    assert np.abs(back - R).max() < 1e-14, "quat_to_mat(mat_to_quat(R)) != R near a half turn"


@SETTINGS
@given(unit_axes(), st.floats(0.0, 1.0))
def test_mat_to_quat_trace_pivot_small_angles(axis, angle):
    """Small and moderate rotations use the trace (w) pivot."""
    rot = Rotation.from_rotvec(angle * axis)
    R = rot.as_matrix()
    assert _shepperd_pivot(R) == 0, "test set-up: expected the trace pivot"
    got = mat_to_quat(_tup(R))
    assert _quat_close(got, rot.as_quat(scalar_first=True), 1e-14), "trace-pivot quaternion"


@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 1, 0), (1, 1, 1)])
def test_mat_to_quat_exact_half_turns(axis):
    """Exact 180 deg rotations (w = 0): the vector part is the axis up to sign."""
    a = np.array(axis, float) / np.linalg.norm(axis)
    R = 2.0 * np.outer(a, a) - np.eye(3)  # Rodrigues at pi
    q = np.array(mat_to_quat(_tup(R)))
    assert abs(q[0]) < 1e-15, f"w of a half turn = {q[0]}"
    assert _quat_close(q[1:], a, 1e-14), f"half-turn axis {q[1:]} != {a}"


def test_quat_normalize_guard_and_scaling():
    assert quat_normalize((0.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0), "zero quaternion guard"
    q = quat_normalize((2.0, 0.0, 0.0, 0.0))
    assert q == (1.0, 0.0, 0.0, 0.0), f"normalize((2,0,0,0)) = {q}"
    q = np.array(quat_normalize((1.0, 2.0, -2.0, 4.0)))
    assert np.allclose(q, np.array([1.0, 2.0, -2.0, 4.0]) / 5.0, atol=1e-16), "normalize scale"


# ------------------------------------------------------------ quaternion product
@SETTINGS
@given(unit_quats(), unit_quats())
def test_quat_mul_is_matrix_product(p, q):
    Rpq = mat_to_array(quat_to_mat(quat_mul(p, q)))
    RpRq = mat_to_array(quat_to_mat(p)) @ mat_to_array(quat_to_mat(q))
    assert np.abs(Rpq - RpRq).max() < 1e-14, "R(p*q) != R(p) R(q)"
    ref = Rotation.from_quat(p, scalar_first=True) * Rotation.from_quat(q, scalar_first=True)
    assert _quat_close(quat_mul(p, q), ref.as_quat(scalar_first=True), 1e-14), "p*q vs scipy"


def test_quat_mul_hamilton_units():
    """i j = k, j k = i, k i = j, i^2 = -1 (Hamilton convention)."""
    i, j, k = (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    assert quat_mul(i, j) == k, "i j != k"
    assert quat_mul(j, k) == i, "j k != i"
    assert quat_mul(k, i) == j, "k i != j"
    assert quat_mul(i, i) == (-1.0, 0.0, 0.0, 0.0), "i i != -1"


# ---------------------------------------------------------------- exponential
@SETTINGS
@given(vec3)
def test_quat_exp_matches_scipy_from_rotvec(phi):
    phi = _tup(phi)
    got = quat_exp(phi)
    ref = Rotation.from_rotvec(phi).as_quat(scalar_first=True)
    assert abs(np.linalg.norm(got) - 1.0) < 4 * EPS, "quat_exp is not unit"
    assert _quat_close(got, ref, 1e-14), f"quat_exp({phi}) = {got} != scipy {ref}"
    if np.linalg.norm(phi) < math.pi:
        # the principal branch: w = cos(|phi|/2) > 0, same sign as scipy
        assert np.abs(np.array(got) - ref).max() < 1e-14, "quat_exp sign for |phi| < pi"


@SETTINGS
@given(unit_axes(), st.floats(1e-300, 1e-8, exclude_max=True))
def test_quat_exp_tiny_angles_relative_accuracy(axis, angle):
    """Below 1e-8 rad the Taylor branch must be accurate *relative* to the tiny
    vector part (sin(a/2)/a = 1/2 to rounding), and w = 1 to rounding."""
    phi = _tup(angle * axis)
    assume(all(abs(c) > 1e-300 or c == 0.0 for c in phi))
    w, x, y, z = quat_exp(phi)
    assert w == pytest.approx(1.0, abs=EPS), f"w = {w} for |phi| = {angle:.2e}"
    for got, p in zip((x, y, z), phi, strict=True):
        ref = 0.5 * p  # sin(a/2)/a * p with sin(a/2)/a = 1/2 - a^2/48 = 1/2 to rounding
        assert abs(got - ref) <= 2 * EPS * abs(ref), f"vector part {got} != {ref}"
    ref = Rotation.from_rotvec(phi).as_quat(scalar_first=True)
    assert np.allclose((x, y, z), ref[1:], rtol=1e-14, atol=0.0), "tiny-angle quat_exp vs scipy"


def test_quat_exp_zero_and_branch_boundary():
    assert quat_exp((0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0), "quat_exp(0) must be the identity"
    # both sides of the 1e-8 switch agree with the closed form to rounding
    for a in (1e-8 * (1 - 1e-12), 1e-8, 1e-8 * (1 + 1e-12), 3e-8):
        w, x, _, _ = quat_exp((a, 0.0, 0.0))
        assert w == pytest.approx(math.cos(a / 2), abs=EPS), f"w at |phi| = {a}"
        assert x == pytest.approx(math.sin(a / 2), rel=2 * EPS), f"x at |phi| = {a}"


@settings(deadline=None, max_examples=30)
@given(unit_quats(), vec3, st.floats(1e-4, 1e-2))
def test_quat_integrate_unit_norm_and_body_rate_composition(q0, omega, dt):
    """Constant body rate: q_N = q0 exp(omega N dt) (right product); the
    quaternion stays unit to rounding at every step."""
    omega = _tup(omega)
    q = q0
    n_steps = 500
    worst = 0.0
    for _ in range(n_steps):
        q = quat_integrate(q, omega, dt)
        worst = max(worst, abs(math.sqrt(sum(c * c for c in q)) - 1.0))
    assert worst < 4 * EPS, f"|q| - 1 reached {worst:.2e}"
    ref = Rotation.from_quat(q0, scalar_first=True) * Rotation.from_rotvec(
        np.array(omega) * dt * n_steps
    )
    err = np.abs(mat_to_array(quat_to_mat(q)) - ref.as_matrix()).max()
    assert err < 1e-11, f"integrated attitude differs from q0 exp(omega t) by {err:.2e}"


# ------------------------------------------------------------------ transforms
@st.composite
def transforms(draw):
    q = draw(unit_quats())
    p = _tup(draw(vec3))
    return quat_to_mat(q), p


@SETTINGS
@given(transforms(), transforms(), vec3)
def test_tf_mul_inv_apply_round_trips(T_ab, T_bc, x_c):
    x_c = _tup(x_c)
    R_ab, p_ab = T_ab
    R_bc, p_bc = T_bc
    R_ac, p_ac = tf_mul(R_ab, p_ab, R_bc, p_bc)
    # against 4x4 homogeneous matrices
    A = tf_to_array(R_ab, p_ab) @ tf_to_array(R_bc, p_bc)
    assert np.abs(tf_to_array(R_ac, p_ac) - A).max() < 1e-13, "tf_mul != 4x4 product"
    # T T^-1 = identity
    R_ba, p_ba = tf_inv(R_ab, p_ab)
    R_aa, p_aa = tf_mul(R_ab, p_ab, R_ba, p_ba)
    assert np.abs(np.array(R_aa) - np.array(IDENTITY_R)).max() < 1e-14, "R T T^-1 != I"
    assert np.abs(p_aa).max() < 1e-13, f"p of T T^-1 = {p_aa}"
    assert np.abs(tf_to_array(R_ba, p_ba) - np.linalg.inv(tf_to_array(R_ab, p_ab))).max() < 1e-13
    # apply composes like the transforms, and the inverse undoes it
    x_a1 = tf_apply(R_ac, p_ac, x_c)
    x_a2 = tf_apply(R_ab, p_ab, tf_apply(R_bc, p_bc, x_c))
    assert np.abs(np.subtract(x_a1, x_a2)).max() < 1e-12, "tf_apply(T_ac) != T_ab(T_bc x)"
    back = tf_apply(R_ba, p_ba, tf_apply(R_ab, p_ab, x_c))
    assert np.abs(np.subtract(back, x_c)).max() < 1e-12, "T^-1 (T x) != x"
    # array helpers round trip
    R2, p2 = tf_from_array(tf_to_array(R_ab, p_ab))
    assert R2 == R_ab and p2 == p_ab, "tf_from_array(tf_to_array(T)) != T"
    assert mat_from_array(mat_to_array(R_ab)) == R_ab, "mat_from_array(mat_to_array(R)) != R"


# ------------------------------------------------------------- angle between
@SETTINGS
@given(unit_quats(), unit_quats())
def test_rot_angle_between_matches_scipy(qa, qb):
    Ra = Rotation.from_quat(qa, scalar_first=True)
    Rb = Rotation.from_quat(qb, scalar_first=True)
    got = rot_angle_between(_tup(Ra.as_matrix()), _tup(Rb.as_matrix()))
    ref = (Ra.inv() * Rb).magnitude()
    assert 0.0 <= got <= math.pi, f"angle {got} outside [0, pi]"
    assert got == pytest.approx(ref, abs=1e-13), f"rot_angle_between {got} != scipy {ref}"


@SETTINGS
@given(unit_quats(), unit_axes(), st.floats(1e-12, 1e-5))
def test_rot_angle_between_small_angles_relative(qa, axis, angle):
    """Near 0 the angle is accurate relative to itself (acos would lose half the digits)."""
    Ra = Rotation.from_quat(qa, scalar_first=True)
    Rb = Ra * Rotation.from_rotvec(angle * axis)
    got = rot_angle_between(_tup(Ra.as_matrix()), _tup(Rb.as_matrix()))
    # the matrices themselves carry ~1e-16 absolute rounding, hence the atol
    assert got == pytest.approx(angle, rel=1e-6, abs=2e-15), f"small angle {got} != {angle}"


def test_rot_angle_between_half_turn():
    R = Rotation.from_rotvec([0.0, 0.0, math.pi]).as_matrix()
    got = rot_angle_between(IDENTITY_R, _tup(R))
    assert got == pytest.approx(math.pi, abs=1e-15), f"half-turn angle {got}"


# -------------------------------------------------------------- vector algebra
@SETTINGS
@given(vec3, vec3)
def test_cross_and_dot_match_numpy(a, b):
    a, b = _tup(a), _tup(b)
    c = cross(a, b)
    assert np.allclose(c, np.cross(a, b), rtol=0, atol=1e-12), f"cross {c} != numpy"
    assert dot(a, b) == pytest.approx(float(np.dot(a, b)), abs=1e-12), "dot != numpy"
    # the cross product is orthogonal to both factors
    scale = 1.0 + np.linalg.norm(a) * np.linalg.norm(b) * (np.linalg.norm(a) + np.linalg.norm(b))
    assert abs(dot(c, a)) <= 1e-13 * scale, "a x b not orthogonal to a"
    assert abs(dot(c, b)) <= 1e-13 * scale, "a x b not orthogonal to b"


def test_cross_right_handed():
    assert cross((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)) == (0.0, 0.0, 1.0), "x cross y != z"
    assert cross((0.0, 1.0, 0.0), (1.0, 0.0, 0.0)) == (0.0, 0.0, -1.0), "y cross x != -z"


@SETTINGS
@given(vec3, vec3, vec3, vec3)
def test_shift_wrench_moment_transfer(F, x, A, B):
    """A force F applied at x has moment (x - A) x F about A and (x - B) x F
    about B; shift_wrench with r = A - B maps one to the other."""
    F, x, A, B = (np.array(v, float) for v in (F, x, A, B))
    M_A = np.cross(x - A, F)
    M_B = np.cross(x - B, F)
    got = shift_wrench(_tup(F), _tup(M_A), _tup(A - B))
    assert np.allclose(got, M_B, rtol=0, atol=1e-10), f"moment about B {got} != {M_B}"


@SETTINGS
@given(
    st.floats(-math.pi, math.pi), st.floats(-math.pi / 2, math.pi / 2), st.floats(-math.pi, math.pi)
)
def test_rpy_to_mat_matches_scipy_extrinsic_xyz(roll, pitch, yaw):
    R = rpy_to_mat(roll, pitch, yaw)
    ref = Rotation.from_euler("xyz", [roll, pitch, yaw]).as_matrix()  # lowercase = extrinsic
    assert np.abs(R - ref).max() < 1e-14, f"rpy_to_mat({roll}, {pitch}, {yaw}) != scipy"
    # and it is Rz(yaw) Ry(pitch) Rx(roll)
    Rz = Rotation.from_rotvec([0, 0, yaw]).as_matrix()
    Ry = Rotation.from_rotvec([0, pitch, 0]).as_matrix()
    Rx = Rotation.from_rotvec([roll, 0, 0]).as_matrix()
    assert np.abs(R - Rz @ Ry @ Rx).max() < 1e-14, "rpy_to_mat != Rz Ry Rx"


def test_quat_renormalize_is_normalize_to_rounding_and_falls_back_far_from_unit():
    rng = np.random.default_rng(5)
    for _ in range(200):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q *= 1.0 + rng.uniform(-1e-9, 1e-9)  # a product of unit quaternions, drifted
        got = np.array(quat_renormalize(tuple(q)))
        assert abs(np.linalg.norm(got) - 1.0) < 3e-16
        np.testing.assert_allclose(got, quat_normalize(tuple(q)), rtol=0, atol=3e-16)
    far = (2.0, 0.0, 0.0, 0.0)  # outside the Newton step's range: the full normalisation
    assert quat_renormalize(far) == (1.0, 0.0, 0.0, 0.0)


@given(vec3, vec3)
def test_skew_is_the_cross_product_matrix(a, b):
    """``skew(a) @ b`` is ``a x b`` (numpy's), and ``skew(a)`` is antisymmetric."""
    S = skew(a)
    np.testing.assert_allclose(S @ np.asarray(b), np.cross(a, b), rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(S, -S.T)
