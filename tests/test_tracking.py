"""The compiled in-loop tracker against the array-based reference trackers.

The loop tracks every tick itself (spacehil.trackscan); the reference
(metrics.CollisionTracker, tracking.PortTracker, tracking.EnergyEnds) scans
the logged columns with numpy. On the same runs, chunked differently, both
must give the same collisions, port records, energies and counts.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import spacehil
import spacehil.runner as runner
from spacehil.errors import RunFault
from spacehil.metrics import CollisionTracker
from spacehil.tracking import TRACK_ROWS, EnergyEnds, PortTracker, initial_speed, track_rows

SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"
_T = {n: i for i, n in enumerate(TRACK_ROWS)}


def _reference(sc, log, chunk):
    """Collisions, port records, energy ends and counts of a log, by the array trackers."""
    x = track_rows(log)
    ct = CollisionTracker(sc.detection.force_off_N, initial_speed(sc))
    en, port = EnergyEnds(), PortTracker()
    for a in range(0, x.shape[1], chunk):
        c = x[:, a : a + chunk]
        ct.update(
            *(c[_T[k]] for k in ("t_s", "in_contact", "F_mea_norm_N", "v_des_norm_mps")),
            *(c[_T[k]] for k in ("F_true_norm_N", "k_hat_N_per_m", "c_hat_Ns_per_m")),
            c[_T["id_updated"]],
            c[_T["comp_wrench_zero"]],
        )
        en.update(c)
        port.update(c)
    coll = ct.records()
    return (
        coll,
        port.records(coll),
        (en.ke0, en.ke1, en.e1, en.n_rows),
        (ct.n_updates, ct.n_negative),
    )


def _same(a, b):
    """Equal, with floats to 1e-12 relative (the norms: numpy against the compiled FMA)."""
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            _same(x, y)
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b)
    else:
        assert a == pytest.approx(b, rel=1e-12, abs=0.0)


@pytest.mark.parametrize(
    "scenario, strategy, chunk",
    [
        ("virtual_wall", "paper", 8192),
        ("virtual_wall", "tdpa", 777),
        ("docking_2p2hz", "hifi", 1000),
        ("offcentre_impact", "tdpn2port", 333),
        ("soft_wall", "none", 8192),
        ("soft_wall", "hifi", 97),
    ],
)
def test_the_compiled_tracker_gives_what_the_array_trackers_give(
    scenario, strategy, chunk, monkeypatch
):
    monkeypatch.setattr(runner, "CHUNK_TICKS", chunk)
    sc = spacehil.load_scenario(SCENARIOS / f"{scenario}.toml", strategy=strategy)
    sc = sc.with_updates(duration_s=min(sc.duration_s, 8.0))
    res = spacehil.run(sc, truth=False)
    coll, port, energy, counts = _reference(sc, res.log, 1000 if chunk != 1000 else 4096)
    assert len(coll) >= 2  # collisions to compare
    s = res.summary
    _same(s["collisions"], coll)
    e = s["energy"]
    _same(
        (e["kinetic_energy_initial_J"], e["kinetic_energy_final_J"], e["E_port_final_J"]),
        energy[:3],
    )
    assert energy[3] == s["ticks"]
    if "identification" in s:
        assert s["identification"]["updates"] == counts[0]
    # the port records, through the same tracker the summary's fidelity used
    tracker = runner.RunTracker(sc)
    session = spacehil.session.Session(sc, noise_thread=False, chunk_ticks=chunk)
    session.preroll()
    src = session.noise_source()
    log = np.empty((sc.n_ticks, res.log.shape[1]))
    try:
        while session.ticks_done < sc.n_ticks:
            noise = src.next()
            a = session.ticks_done
            session.run_chunk(noise, log[a : a + len(noise)], tracker)
    finally:
        src.close()
    np.testing.assert_array_equal(log, res.log)
    _same(tracker.port_records(), port)
    assert (tracker.n_updates, tracker.n_negative) == counts
    if strategy == "hifi":  # it renders past the gate's closing: the rebound is later
        v = np.stack([res.series[f"des_v{a}_mps"] for a in "xyz"], axis=1)
        at_close = [float(np.linalg.norm(v[c["i_end"]])) for c in coll]
        assert any(c["speed_out_mps"] != s for c, s in zip(coll, at_close, strict=True))


def test_a_faulting_run_tracks_its_faulting_row(runaway_updates):
    """The row of the tick that faulted (NaN where it did not get) is tracked too."""
    sc = spacehil.load_scenario(SCENARIOS / "virtual_wall.toml").with_updates(**runaway_updates)
    with pytest.raises(RunFault) as exc:
        spacehil.run(sc, truth=False)
    partial = exc.value.partial
    n_rows = len(partial.log)
    assert n_rows == exc.value.tick + 1
    coll, _, energy, _ = _reference(sc, partial.log, 4096)
    _same(partial.summary["collisions"], coll)
    assert energy[3] == n_rows
