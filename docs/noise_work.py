"""What moves a rendered rebound: the sensor noise's *work* at the model's velocity.

Run from the repository root, e.g. ``python docs/noise_work.py`` (soft_wall,
22 ms, ``hifi``, seeds 1-8). For each collision ``n`` of each run it
compares two numbers, both as a fraction of the approach speed ``v0``:

* the collision's own rebound error: ``(v_after - e_n v_before) / v0``,
  with ``v_before``, ``v_after`` the model's relative speed 80 ticks before
  the gate opens and after it closes, and ``e_n`` the truth's restitution of
  its collision ``n`` (``CoV_n / CoV_(n-1)``). Unlike ``CoV_n - CoV_n(truth)``
  it does not carry the earlier collisions' errors;
* the prediction from the noise alone: the energy the noise fed the model,
  ``W = sum n_k . v_des,k T`` over the ticks the rendered force is non-zero,
  as a speed, ``-W / (mu v_after)``; ``n_k`` is the noise's draw, the measured
  force less the sensor's lag of the true force (the sensor model of
  :mod:`spacehil.facility.sensor`, first-order hold), ``mu`` the two
  satellites' reduced mass (central, 1-D scenarios only).

Printed: per collision both, then their correlation, the residual's rms (the
strategy's own error with the noise's work taken out), the rms of the noise's
*impulse* ``sum n_k T / mu`` for contrast (it does not predict the error), and
the floor ``sigma T sqrt(sum v_k^2) / (mu v)`` of one contact: the noise's
projection on the contact's velocity, which is also what any estimate of the
contact's dissipation from that contact's samples is left with. Last, the
exposure outside the rig's contact: the ``sum v_k^2`` of the rendered ticks
where the facility's true force is zero, over that of the ticks where it is
not. Those ticks hold no contact (at most the sensor lag's tail of it), so
a window that dropped them all without bias would take the floor down by
``1 - 1/sqrt(1 + share)`` at most.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import spacehil
from spacehil.discretize import foh_lag_coefficients
from spacehil.logcols import BUILTIN_COLUMNS

_NAMES = [c.name for c in BUILTIN_COLUMNS]


def _col(log: np.ndarray, name: str) -> np.ndarray:
    return log[:, _NAMES.index(name)]


def sensor_lag(x: np.ndarray, tau: float, dt: float) -> np.ndarray:
    """The sensor's first-order-hold lag of ``x`` (``spacehil.facility.sensor``, step 2)."""
    a, c1 = foh_lag_coefficients(tau, dt)
    y = np.empty_like(x)
    y[0] = x[0]
    for k in range(1, len(x)):
        y[k] = a * y[k - 1] + (1.0 - a) * x[k - 1] + c1 * (x[k] - x[k - 1])
    return y


def collision_errors(res, margin: int = 80) -> list[tuple[float, float, float, float, float]]:
    """Per collision: (own rebound error, noise-work prediction, noise impulse, floor) / v0,
    and the exposure outside the rig's contact (a fraction of the contact's ``sum v^2``).

    ``res`` is a :class:`spacehil.runner.RunResult` of a central 1-D scenario
    run with ``truth=True``.
    """
    sc = res.scenario
    dt = sc.sample_time_s
    if sc.sensor.transport_delay_s > 0.0:
        raise ValueError("sensor.transport_delay_s: this script assumes none")
    mu = sc.target.mass_kg * sc.servicer.mass_kg / (sc.target.mass_kg + sc.servicer.mass_kg)
    log = res.log
    v0 = float(np.linalg.norm(sc.initial.relative_velocity_mps))
    lagged = sensor_lag(_col(log, "true_Fx_N"), sc.sensor.time_constant_s, dt)
    noise = _col(log, "mea_Fx_N") - lagged
    v_des = _col(log, "des_vx_mps")
    rendered = _col(log, "comp_Fx_N") != 0.0
    rig = _col(log, "true_Fx_N") != 0.0
    out = []
    truth = res.summary["truth"]["collisions"]
    for n, (c, t) in enumerate(zip(res.summary["collisions"], truth, strict=False)):
        i0, i1 = c["i_start"] - margin, c["i_end"] + margin
        if i0 < 0 or i1 >= len(log):
            break
        e_n = t["cov"] / (truth[n - 1]["cov"] if n else 1.0)
        v_before, v_after = abs(v_des[i0]), abs(v_des[i1])
        on = rendered[i0:i1]
        work = float(np.sum((noise[i0:i1] * v_des[i0:i1])[on])) * dt
        impulse = float(np.sum(noise[i0:i1][on])) * dt
        floor = sc.sensor.noise_force_N * dt * float(np.sqrt(np.sum(v_des[i0:i1][on] ** 2)))
        v2, touch = v_des[i0:i1] ** 2, rig[i0:i1]
        outside = float(np.sum(v2[on & ~touch]) / np.sum(v2[touch]))
        out.append(
            (
                (v_after - e_n * v_before) / v0,
                -work / (mu * v_after) / v0,
                impulse / mu / v0,
                floor / (mu * v_after) / v0,
                outside,
            )
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="soft_wall")
    ap.add_argument("--strategy", default="hifi")
    ap.add_argument("--delay", type=float, default=0.022, help="robot.transport_delay_s [s]")
    ap.add_argument("--seeds", type=int, default=8, help="seeds 1..N")
    args = ap.parse_args()
    rows = []
    print("seed  n  own error  noise work  noise impulse")
    for seed in range(1, args.seeds + 1):
        res = spacehil.run(
            Path("scenarios") / f"{args.scenario}.toml",
            args.strategy,
            truth=True,
            seed=seed,
            **{"robot.transport_delay_s": args.delay},
        )
        for n, row in enumerate(collision_errors(res), start=1):
            rows.append(row)
            print(f"{seed:4d} {n:2d}  {row[0]:+.5f}   {row[1]:+.5f}    {row[2]:+.5f}")
    a = np.array(rows)
    rms = lambda x: float(np.sqrt(np.mean(x**2)))  # noqa: E731
    print(
        f"{len(a)} collisions: own error rms {rms(a[:, 0]):.5f}; noise work rms {rms(a[:, 1]):.5f},"
        f" correlation {np.corrcoef(a[:, 0], a[:, 1])[0, 1]:.3f}, residual rms "
        f"{rms(a[:, 0] - a[:, 1]):.5f}; noise impulse rms {rms(a[:, 2]):.5f}, correlation "
        f"{np.corrcoef(a[:, 0], a[:, 2])[0, 1]:+.3f}; one contact's floor {np.mean(a[:, 3]):.5f}"
    )
    share = float(np.mean(a[:, 4]))
    print(
        f"rendered outside the rig's contact: +{share:.1%} of the contact's sum v^2 (mean); "
        f"a window without them, unbiased, would lower the floor by at most "
        f"{1.0 - 1.0 / np.sqrt(1.0 + share):.1%}"
    )


if __name__ == "__main__":
    main()
