"""The hardware boundary holds: the controller sees only the Measurement.

* No module under ``controller/`` or ``compensation/`` imports
  ``spacehil.facility`` (parsed imports, absolute and relative).
* The controller's model record does not change when only the facility's
  truth changes (contact stiffness, damping and geometry, robot and rail
  delays and lags): nothing of it reaches the controller.
* One controller path: a run through the compiled simulated tick and the
  same run driven from Python step by step through ``facility.read``,
  ``controller_tick`` and ``facility.write`` give bit-identical logs.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

import spacehil
from spacehil.controller import build_controller, controller_tick
from spacehil.facility.sim import read, write
from spacehil.loop import N_COLUMNS, build_sim, preroll, run_ticks
from spacehil.runner import preroll_ticks

PKG = Path(spacehil.__file__).parent
SCENARIOS = Path(__file__).parent.parent / "scenarios"
FORBIDDEN = ("spacehil.facility", "spacehil.sensor", "spacehil.contact")


def _imports(path: Path) -> list[str]:
    """Absolute module names imported by a module of the package."""
    rel = path.relative_to(PKG.parent).with_suffix("")
    package = list(rel.parts[:-1])  # e.g. ["spacehil", "controller"]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.extend(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[: len(package) - node.level + 1] if node.level else []
            mod = ".".join(base + ([node.module] if node.module else []))
            out.append(mod)
            out.extend(f"{mod}.{a.name}" for a in node.names)  # from .. import facility
    return out


@pytest.mark.parametrize("sub", ["controller", "compensation"])
def test_controller_and_compensation_never_import_the_facility(sub):
    files = sorted((PKG / sub).rglob("*.py"))
    assert len(files) >= 4, files
    bad = [
        (str(f.relative_to(PKG)), m)
        for f in files
        for m in _imports(f)
        if any(m == x or m.startswith(x + ".") for x in FORBIDDEN)
    ]
    assert not bad, f"the facility leaks into the controller: {bad}"


def test_the_import_parser_sees_a_relative_facility_import(tmp_path):
    """The check above can fail: a relative import of the facility is caught."""
    mod = PKG / "controller" / "_probe_tmp.py"
    mod.write_text("from ..facility.sim import facility_read\nfrom .. import facility\n")
    try:
        found = _imports(mod)
    finally:
        mod.unlink()
    assert "spacehil.facility.sim" in found and "spacehil.facility" in found


@pytest.mark.parametrize(
    "path, value",
    [
        ("contact.stiffness_N_per_m", 20_000.0),
        ("contact.damping_Ns_per_m", 300.0),
        ("contact.gap_m", 0.06),
        ("contact.p_max_m", 0.002),
        ("robot.transport_delay_s", 0.042),
        ("robot.servo_time_constant_s", 0.02),
        ("rail.transport_delay_s", 0.01),
        ("rail.time_constant_s", 0.05),
    ],
)
def test_the_facility_truth_never_reaches_the_controller(path, value):
    sc = spacehil.load_scenario(SCENARIOS / "docking_2p2hz.toml", strategy="paper")
    m0, d0 = build_controller(sc)
    m1, d1 = build_controller(sc.with_updates(**{path: value}))
    assert m0.arr.tobytes() == m1.arr.tobytes(), f"{path} changed the controller's model"
    assert d0.arr.tobytes() == d1.arr.tobytes(), f"{path} changed the controller's state"
    # while the facility does see it
    f0, f1 = build_sim(sc).fm, build_sim(sc.with_updates(**{path: value})).fm
    assert f0.arr.tobytes() != f1.arr.tobytes(), f"{path} should change the facility"


@pytest.mark.parametrize("strategy", ["none", "paper"])
def test_one_controller_path_tick_equals_read_controller_tick_write(strategy):
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml", strategy=strategy)
    n = 1500  # the first contact starts at ~0.52 s
    noise = np.random.default_rng(3).standard_normal((n, 6))
    a, b = build_sim(sc), build_sim(sc)
    assert preroll(a, preroll_ticks(sc)) == 0 and preroll(b, preroll_ticks(sc)) == 0
    log_a = np.full((n, N_COLUMNS), np.nan)
    assert run_ticks(a, noise, log_a) == n
    compiled = hasattr(controller_tick, "signatures")  # False with NUMBA_DISABLE_JIT=1
    log_b = np.full((n, N_COLUMNS), np.nan)
    FM, FD, CM, CD, MEAS, CMD = b.args()
    for i in range(n):
        read(FM, FD, noise[i], MEAS, log_b, i)
        assert controller_tick(CM, CD, MEAS, CMD, log_b, i, True) == 0, f"tick {i}"
        write(FM, FD, CMD)
    assert np.nanmax(np.abs(log_a[:, spacehil.logcols.col("true_Fx_N")])) > 10, "no contact"
    assert np.array_equal(log_a, log_b, equal_nan=True), (
        "logs differ at "
        f"{np.argwhere(~((log_a == log_b) | (np.isnan(log_a) & np.isnan(log_b))))[:5]}"
    )
    for name in ("fd", "cd"):
        ra, rb = getattr(a, name).arr, getattr(b, name).arr
        assert ra.tobytes() == rb.tobytes(), f"final {name} differs"
    if compiled:  # Python's call hit the specialisation the loop calls (full: a runtime bool)
        import numba

        sig = tuple(numba.typeof(x) for x in (CM, CD, MEAS, CMD, log_b, n - 1, True))
        assert sig[-1] == numba.types.boolean and sig in controller_tick.signatures


def test_without_reported_rates_the_controller_differentiates_the_joints():
    """A robot that reports no joint rates (RSI does not): the controller takes
    the backward difference of the measured joints; with the rates reported
    it takes those."""
    from spacehil.boundary import ROBOT_VALID, SENSOR_VALID

    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml")
    sim = build_sim(sc)
    assert preroll(sim, preroll_ticks(sc)) == 0
    FM, FD, CM, CD, MEAS, CMD = sim.args()
    log = np.full((3, N_COLUMNS), np.nan)
    zero = np.zeros(6)
    for i in range(3):
        read(FM, FD, zero, MEAS, log, i)
        q_prev = sim.cd.q_prev.copy()
        if i == 2:
            MEAS[0]["status"] = ROBOT_VALID | SENSOR_VALID  # rates not reported,
            true_qd = sim.meas.qd.copy()
            MEAS[0]["qd"][:] = 99.0  # and what stands in the field is not used
        assert controller_tick(CM, CD, MEAS, CMD, log, i, True) == 0
        write(FM, FD, CMD)
        if i < 2:
            np.testing.assert_array_equal(sim.cd.qd_est, sim.meas.qd)
    expected = (sim.meas.q - q_prev) / sc.sample_time_s
    np.testing.assert_allclose(sim.cd.qd_est, expected, rtol=1e-12, atol=0)
    assert np.abs(sim.cd.qd_est - true_qd).max() < 1e-9  # the servo's rate is a difference too


def test_a_strategy_can_lead_the_command():
    """``cmd_lead_s`` (written by a position-side strategy) commands the model's
    pose extrapolated ahead: in free flight at constant velocity (the virtual
    wall before its first contact) a 5 ms lead commands now what the plain run
    commands 5 ticks later; ``cmd_dp`` shifts it further."""
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml").with_updates(
        **{"sensor.noise_force_N": 0.0}
    )
    n = 300  # free flight (first contact at ~0.5 s)
    runs = []
    for lead, dp in ((0.0, 0.0), (0.005, 0.0), (0.0, 0.02 * 0.005)):
        sim = build_sim(sc)
        assert preroll(sim, preroll_ticks(sc)) == 0
        sim.cd.set(cmd_lead_s=lead)
        sim.cd.cmd_dp[0] = dp  # along the approach (sensor x), 5 ms of 0.02 m/s
        log = np.full((n, N_COLUMNS), np.nan)
        assert run_ticks(sim, np.zeros((n, 6)), log) == n
        c = spacehil.logcols.col("q1_cmd_rad")
        runs.append(log[:, c : c + 7])
    plain, led, shifted = runs
    np.testing.assert_allclose(led[:-5], plain[5:], rtol=0, atol=1e-9)
    np.testing.assert_allclose(shifted[:-5], plain[5:], rtol=0, atol=1e-9)
    assert np.abs(led[:-5] - plain[:-5]).max() > 1e-6  # it did move the command


#: every estimate whose default copies the rig's sensor (its datasheet values, SPEC 8),
#: set as the shipped scenarios' sensor says
SENSOR_ESTIMATES = {
    "compensation.lead.time_constant_s": 0.002,
    "compensation.identification.sensor_time_constant_s": 0.002,
    "compensation.identification.sensor_delay_s": 0.0,
    "compensation.identification.min_measurement_noise_N": 0.5 * 2**0.5,
    "compensation.hifi.sensor_lag_s": 0.002,
    "compensation.hifi.sensor_noise_N": 0.5,
}
#: the datasheet copies in the controller's records: what the sensor's fields may move
DATASHEET_FIELDS = {
    "lead_gain", "id_R_min", "id_settle", "id_lag", "id_delay_len", "hifi_tau_m",
    "hifi_noise_floor", "id_R",
}  # fmt: skip
OTHER_SENSOR = {
    "sensor.time_constant_s": 0.004,
    "sensor.transport_delay_s": 0.003,
    "sensor.noise_force_N": 1.0,
    "sensor.noise_moment_Nm": 0.2,
}


def _moved(a, b) -> set[str]:
    return {n for n in a.arr.dtype.names if a.arr[n].tobytes() != b.arr[n].tobytes()}


@pytest.mark.parametrize("strategy", spacehil.compensation.strategy_names())
def test_the_rigs_sensor_reaches_a_controller_only_through_its_datasheet_defaults(strategy):
    """With its sensor estimates given, a controller is the same whatever the rig's sensor;
    without, only the fields that copy the datasheet move (SPEC 8: tested wrong in
    ``docs/sensor_estimate.py``, whose table the README has)."""
    sc = spacehil.load_scenario(SCENARIOS / "docking_2p2hz.toml", strategy=strategy)
    given = sc.with_updates(**SENSOR_ESTIMATES)
    m0, d0 = build_controller(given)
    m1, d1 = build_controller(given.with_updates(**OTHER_SENSOR))
    assert _moved(m0, m1) == set() and _moved(d0, d1) == set()
    m0, d0 = build_controller(sc)
    m1, d1 = build_controller(sc.with_updates(**OTHER_SENSOR))
    moved = _moved(m0, m1) | _moved(d0, d1)
    assert moved and moved <= DATASHEET_FIELDS, moved
    # the estimates given are the defaults' values here: the same controller
    assert build_controller(given)[0].arr.tobytes() == build_controller(sc)[0].arr.tobytes()
