"""Collision metrics (spacehil.metrics) on synthetic series built by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spacehil.metrics import (
    collision_table,
    contact_intervals,
    find_collisions,
    truth_collision_table,
)
from spacehil.truth import Collision

DT = 0.001
F_OFF = 2.0


def _intervals_ref(flags):
    """Plain loop: closed runs of ones as (start, one-past-end)."""
    out, start = [], None
    for i, f in enumerate(flags):
        if f and start is None:
            start = i
        elif not f and start is not None:
            out.append((start, i))
            start = None
    return out  # a run still open at the end is dropped


# --------------------------------------------------------------- intervals
@pytest.mark.parametrize(
    "flags,expected",
    [
        ([], []),
        ([0, 0, 0], []),
        ([1, 1, 1], []),  # open at the end: dropped
        ([1, 1, 0, 0], [(0, 2)]),  # starts at tick 0
        ([0, 1, 1, 0], [(1, 3)]),
        ([0, 1, 0, 1, 1, 0, 0, 1, 0], [(1, 2), (3, 5), (7, 8)]),
        ([1, 0, 1, 1, 0, 1, 1], [(0, 1), (2, 4)]),  # first at 0, last open
        ([0, 0, 1], []),
    ],
)
def test_contact_intervals_cases(flags, expected):
    got = contact_intervals(np.array(flags, dtype=float))
    assert got == expected, f"intervals of {flags}: {got} != {expected}"


@settings(deadline=None, max_examples=300)
@given(st.lists(st.booleans(), max_size=80))
def test_contact_intervals_matches_plain_loop(flags):
    got = contact_intervals(np.array(flags, dtype=float))
    assert got == _intervals_ref(flags), f"intervals of {flags}"
    for s, e in got:
        assert all(flags[s:e]), "an interval contains a tick out of contact"
        assert s == 0 or not flags[s - 1], "an interval does not start at a rising edge"
        assert not flags[e], "an interval does not end at a falling edge"
    assert all(isinstance(i, int) for iv in got for i in iv), "indices must be Python ints"


def test_contact_intervals_threshold_is_half():
    assert contact_intervals(np.array([0.0, 0.6, 0.4, 0.51, 0.0])) == [(1, 2), (3, 4)], ">0.5"


# --------------------------------------------------------------- collisions
def _synthetic():
    """Free flight at 0.020 m/s; before the gate turns on at tick 20 the force
    ramps above force_off (ticks 14..19, 3 -> 4.5 N) and the speed already drops;
    contact ticks 20..39 with a peak of 100 N at tick 30; the rebound speed
    (tick 40) is 0.018 m/s. A second collision at ticks 70..84 (peak 80 N),
    rebound 0.015 m/s, preceded by free flight at 0.018 m/s with no ramp."""
    n = 120
    t = np.arange(n) * DT
    F = np.zeros((n, 3))
    v = np.zeros((n, 3))
    gate = np.zeros(n)
    v[:, 0] = 0.020
    # onset ramp below the gate's on-threshold but above force_off
    F[14:20, 0] = np.linspace(3.0, 4.5, 6)
    v[14:20, 0] = np.linspace(0.0199, 0.0194, 6)
    # first collision
    gate[20:40] = 1.0
    F[20:40, 0] = 100.0 * np.sin(np.linspace(0.05, math.pi - 0.05, 20)) + 5.0
    F[30, 0] = 100.0
    v[20:40, 0] = np.linspace(0.019, -0.017, 20)
    v[40:70, 0] = -0.018
    # second collision (lateral direction as well: the norm is used)
    gate[70:85] = 1.0
    F[70:85, 0] = -60.0
    F[70:85, 1] = 30.0
    F[77, :] = (-64.0, 48.0, 0.0)  # |F| = 80
    v[70:85, 0] = np.linspace(-0.018, 0.014, 15)
    v[85:, 0] = 0.0
    v[85:, 1] = 0.015
    return t, gate, F, v


def test_find_collisions_speeds_outside_the_force_onset():
    t, gate, F, v = _synthetic()
    v0 = 0.020
    recs = find_collisions(t, gate, F, v, F_OFF, v0)
    assert len(recs) == 2, f"{len(recs)} collisions found, expected 2"
    r1, r2 = recs
    # speed_in from tick 13 (last tick with |F| < force_off), not from the ramp
    assert r1["speed_in_mps"] == 0.020, f"speed_in {r1['speed_in_mps']} not the free-flight speed"
    assert r1["t_start_s"] == pytest.approx(20 * DT), "t_start is the gate's first tick"
    assert r1["t_end_s"] == pytest.approx(40 * DT), "t_end is the first tick after the contact"
    assert r1["speed_out_mps"] == pytest.approx(0.018), "speed_out at the first tick after"
    peak1 = float(np.abs(F[20:40, 0]).max())  # the force is along x only here
    assert peak1 > 100.0, "test set-up: peak of the first collision"
    assert r1["peak_force_N"] == pytest.approx(peak1, rel=1e-15), "peak |F| of collision 1"
    assert r2["speed_in_mps"] == pytest.approx(0.018), "second speed_in"
    assert r2["speed_out_mps"] == pytest.approx(0.015), "second speed_out (norm of v)"
    assert r2["peak_force_N"] == pytest.approx(80.0), "second peak = |(-64, 48, 0)|"
    # coefficients
    assert r1["cov"] == pytest.approx(0.018 / v0), "CoV = speed_out / v0"
    assert r2["cov"] == pytest.approx(0.015 / v0), "CoV = speed_out / v0 (2nd)"
    assert r1["cof"] == 1.0, "CoF of the first collision is 1"
    assert r2["cof"] == pytest.approx(80.0 / r1["peak_force_N"]), "CoF = peak / first peak"
    assert [r["index"] for r in recs] == [1, 2], "collision indices"
    assert "peak_true_force_N" not in r1, "no true force given"


def test_find_collisions_true_peak_and_open_collision_dropped():
    t, gate, F, v = _synthetic()
    gate[110:] = 1.0  # a third contact still open at the end
    F[110:, 0] = 50.0
    F_true = 0.9 * F
    recs = find_collisions(t, gate, F, v, F_OFF, 0.02, force_true=F_true)
    assert len(recs) == 2, "the open collision at the end must not be reported"
    assert recs[0]["peak_true_force_N"] == pytest.approx(0.9 * recs[0]["peak_force_N"]), "true"


def test_find_collisions_no_contact_and_zero_v0():
    t, gate, F, v = _synthetic()
    assert find_collisions(t, np.zeros_like(gate), F, v, F_OFF, 0.02) == [], "no gate, no record"
    recs = find_collisions(t, gate, F, v, F_OFF, 0.0)
    assert all(math.isnan(r["cov"]) for r in recs), "CoV with v0 = 0 must be NaN"


def test_find_collisions_gate_at_tick_zero():
    """A contact already on at tick 0: speed_in comes from tick 0 (nothing before)."""
    n = 30
    t = np.arange(n) * DT
    gate = np.zeros(n)
    gate[:10] = 1
    F = np.zeros((n, 3))
    F[:10, 0] = 20.0
    v = np.zeros((n, 3))
    v[:, 0] = np.linspace(0.01, 0.02, n)
    (r,) = find_collisions(t, gate, F, v, F_OFF, 0.01)
    assert r["t_start_s"] == 0.0, "t_start"
    assert r["speed_in_mps"] == pytest.approx(0.01), "speed_in from tick 0"
    assert r["speed_out_mps"] == pytest.approx(v[10, 0]), "speed_out at tick 10"


# ------------------------------------------------------------------- truth
def test_truth_collision_table_from_collisions():
    cs = [
        Collision(0.5, 0.7, 0.020, 0.0196, 87.6, 0),
        Collision(2.5, 2.7, 0.0196, 0.0193, 86.0, 1),
        Collision(4.6, 4.8, 0.0193, 0.0189, 84.4, 0),
    ]
    v0 = 0.020
    recs = truth_collision_table(cs, v0)
    assert len(recs) == 3, "one record per collision"
    for i, (r, c) in enumerate(zip(recs, cs, strict=True)):
        assert r["index"] == i + 1, "index"
        for key in ("t_start_s", "t_end_s", "speed_in_mps", "speed_out_mps", "peak_force_N"):
            assert r[key] == getattr(c, key), f"{key} copied from the Collision"
        assert r["face"] == c.face, "face"
        assert r["cov"] == pytest.approx(c.speed_out_mps / v0), f"truth CoV of collision {i + 1}"
        assert r["cof"] == pytest.approx(c.peak_force_N / 87.6), f"truth CoF of collision {i + 1}"
    assert truth_collision_table([], v0) == [], "no collisions"
    # the same form as the rendered records
    common = {"index", "t_start_s", "t_end_s", "speed_in_mps", "speed_out_mps", "peak_force_N"}
    common |= {"cov", "cof"}
    t, gate, F, v = _synthetic()
    rendered = find_collisions(t, gate, F, v, F_OFF, v0)
    assert common <= set(rendered[0]), f"rendered record lacks {common - set(rendered[0])}"
    assert common <= set(recs[0]), f"truth record lacks {common - set(recs[0])}"


def test_truth_collision_table_zero_first_peak_gives_nan_cof():
    recs = truth_collision_table([Collision(0.0, 0.1, 0.01, 0.01, 0.0, 0)], 0.01)
    assert math.isnan(recs[0]["cof"]), "CoF with a zero first peak must be NaN"


def test_collision_table_pairs_and_cov_error():
    rendered = [{"t_start_s": 0.5, "speed_in_mps": 0.02, "speed_out_mps": 0.027, "cov": 1.35,
                 "cof": 1.0, "peak_force_N": 100.0}]  # fmt: skip
    truth = truth_collision_table(
        [Collision(0.5, 0.7, 0.02, 0.0196, 87.6, 0), Collision(2.5, 2.7, 0.0196, 0.0193, 86, 1)],
        0.02,
    )
    rows = collision_table(rendered, truth)
    assert [r["n"] for r in rows] == [1, 2], "one row per collision of the longer list"
    assert rows[0]["cov_error"] == pytest.approx(abs(1.35 - 0.0196 / 0.02)), "|dCoV|"
    assert math.isnan(rows[1]["cov"]) and math.isnan(rows[1]["cov_error"]), "missing rendered"
    assert rows[1]["truth_cov"] == pytest.approx(0.0193 / 0.02), "truth CoV of row 2"


def _tracker_ref(gate, fmag, ftrue, upd, c_hat):
    """Plain loop: per finished collision (start, end, finite peak of fmag and
    ftrue over [start, end)); identifier updates and negative estimates."""
    out, start = [], None
    for i, g in enumerate(gate):
        if g > 0.5 and start is None:
            start = i
        elif g <= 0.5 and start is not None:
            fin = [x for x in fmag[start:i] if math.isfinite(x)]
            tin = [x for x in ftrue[start:i] if math.isfinite(x)]
            out.append((start, i, max(fin, default=-math.inf), max(tin, default=-math.inf)))
            start = None
    n_upd = sum(1 for u in upd if u > 0.5)
    n_neg = sum(1 for u, c in zip(upd, c_hat, strict=True) if u > 0.5 and c < 0.0)
    return out, n_upd, n_neg


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.booleans(), st.floats(0.0, 100.0), st.booleans()), max_size=80),
    st.lists(st.integers(1, 20), min_size=1, max_size=10),
)
def test_tracker_fed_in_chunks_equals_a_plain_pass(ticks, cuts):
    """The collision tracker fed chunk by chunk (any chunk edges, collisions
    across them, NaN samples from a sensor fault) finds the collisions, their
    finite peaks and the identifier counts of a plain loop over the whole run."""
    from spacehil.metrics import CollisionTracker

    n = len(ticks)
    gate = np.array([1.0 if g else 0.0 for g, _, _ in ticks])
    fmag = np.array([f for _, f, _ in ticks])
    fmag[[i for i, (_, _, bad) in enumerate(ticks) if bad]] = np.nan
    ftrue = 0.5 * np.nan_to_num(fmag, nan=3.0)
    upd = (np.arange(n) % 3 == 0).astype(float)
    c_hat = np.where(np.arange(n) % 2 == 0, -1.0, 1.0)
    t = np.arange(n) * DT
    speed = np.full(n, 0.01)
    tr = CollisionTracker(F_OFF, 0.02)
    a = 0
    for c in cuts * (n // max(1, sum(cuts)) + 1):
        b = min(n, a + c)
        s = slice(a, b)
        tr.update(t[s], gate[s], fmag[s], speed[s], ftrue[s], fmag[s], c_hat[s], upd[s])
        a = b
        if a >= n:
            break
    ref, n_upd, n_neg = _tracker_ref(gate, fmag, ftrue, upd, c_hat)
    recs = tr.records()
    got = [(r["i_start"], r["i_end"], r["peak_force_N"], r["peak_true_force_N"]) for r in recs]
    assert got == ref
    assert (tr.n_updates, tr.n_negative) == (n_upd, n_neg)


# ------------------------------------------------------------------ rebound
def _two_collisions(tail_ticks: int, reopen_at: int | None = None):
    """Gate open over ticks 10-19 and 60-69; the rendered wrench goes on for
    ``tail_ticks`` after each closing (a strategy rendering the force's last
    newtons); the speed is the tick index (so the record names the tick)."""
    n = 100
    gate = np.zeros(n)
    gate[10:20] = gate[60:70] = 1.0
    if reopen_at is not None:
        gate[reopen_at : reopen_at + 3] = 1.0
    comp = np.zeros((n, 6))
    comp[10 : 20 + tail_ticks, 0] = 3.0
    comp[60 : 70 + tail_ticks, 0] = 3.0
    t = np.arange(n) * DT
    force = np.zeros((n, 3))
    force[:, 0] = np.where(gate > 0.5, 10.0, 0.0)
    v = np.zeros((n, 3))
    v[:, 0] = np.arange(n, dtype=float)
    return t, gate, force, v, comp


def test_speed_out_is_taken_once_the_rendered_wrench_has_ended():
    t, gate, force, v, comp = _two_collisions(tail_ticks=4)
    recs = find_collisions(t, gate, force, v, F_OFF, 1.0, wrench_comp=comp)
    assert [r["i_end"] for r in recs] == [20, 70], "the collision still ends at the gate's closing"
    assert [r["speed_out_mps"] for r in recs] == [24.0, 74.0], "the first tick with no wrench"
    assert [r["speed_out_mps"] for r in find_collisions(t, gate, force, v, F_OFF, 1.0)] == [
        20.0,
        70.0,
    ], "without the rendered wrench: the closing tick, as before"
    # a gated strategy: the wrench ends with the gate, so nothing changes
    t, gate, force, v, comp = _two_collisions(tail_ticks=0)
    recs = find_collisions(t, gate, force, v, F_OFF, 1.0, wrench_comp=comp)
    assert [r["speed_out_mps"] for r in recs] == [20.0, 70.0]


def test_speed_out_falls_back_to_the_closing_where_the_wrench_never_ends():
    t, gate, force, v, comp = _two_collisions(tail_ticks=4)
    comp[:, 3] = 1e-3  # a strategy rendering the sensor's noise all the time (`none`)
    recs = find_collisions(t, gate, force, v, F_OFF, 1.0, wrench_comp=comp)
    assert [r["speed_out_mps"] for r in recs] == [20.0, 70.0]
    # the gate opens again (tick 22) before the tail (to tick 23) has ended
    t, gate, force, v, comp = _two_collisions(tail_ticks=4, reopen_at=22)
    recs = find_collisions(t, gate, force, v, F_OFF, 1.0, wrench_comp=comp)
    assert recs[0]["i_end"] == 20 and recs[0]["speed_out_mps"] == 20.0


@pytest.mark.parametrize("chunk", [1, 3, 7, 11, 21, 100])
@pytest.mark.parametrize("reopen", [False, True])
def test_the_rebound_is_found_across_chunks(chunk, reopen):
    """The same rebound however the run is chunked; a reopening gate (at tick
    22, a chunk's first tick with chunks of 1 and 11) ends the wait."""
    from spacehil.metrics import CollisionTracker

    t, gate, force, v, comp = _two_collisions(tail_ticks=6, reopen_at=22 if reopen else None)
    zero = np.all(comp == 0.0, axis=1)
    tr = CollisionTracker(F_OFF, 1.0)
    for a in range(0, len(t), chunk):
        s = slice(a, a + chunk)
        tr.update(t[s], gate[s], np.linalg.norm(force[s], axis=1), v[s, 0], wrench_zero=zero[s])
    recs = tr.records()
    if reopen:  # closings at 20, 25 (the short one) and 70
        assert [r["speed_out_mps"] for r in recs] == [20.0, 26.0, 76.0]
    else:
        assert [r["speed_out_mps"] for r in recs] == [26.0, 76.0]
