"""``spacehil bench``: how fast the loop is, measured in one run, beside its targets.

What is measured (:func:`run_bench`; every figure a median, with the best
run beside it, because a virtual machine's timings are noisy):

1. **Controller tick** (:func:`time_controller_ticks`): the real-time
   controller's sample, :func:`spacehil.loop.controller_tick`, replayed from
   measurements recorded once from a 20 s ``virtual_wall`` run with strategy
   ``paper`` (:func:`record_measurements`), every tick timed individually by
   a cycle counter read inside the compiled loop (:func:`read_cycles`,
   LLVM's ``llvm.readcyclecounter``: ``rdtsc`` on x86), calibrated against
   ``time.perf_counter_ns`` (:func:`calibrate_counter`), with the cost of
   two back-to-back counter reads subtracted. Median and p99.9 in µs.
2. **Offline run** (:func:`bench_offline`): ticks/s of a whole 20 s run with
   logging (``summary["ticks"] / summary["loop_wall_s"]``).
3. **MuJoCo side by side** (:func:`bench_mujoco`, optional): steps/s of
   ``mujoco.mj_step`` on the two free bodies with one contact pair
   (:func:`mujoco_xml`), for the same number of steps.
4. **Batch** (:func:`bench_batch`): scenario-ticks/s of
   :func:`spacehil.batch.run_batch` on all cores, pool start included.
5. **Arithmetic limit** (:data:`FLOP_TABLE`, :func:`peak_scalar_flops`):
   floating-point operations per tick, counted per block from the kernels,
   divided by this machine's measured peak scalar FMA rate.
6. **Start-up** (:func:`bench_startup`): wall time of ``spacehil run
   scenarios/virtual_wall.toml`` as a subprocess, compiled code cached; with
   ``--cold`` also the first run after an install (:func:`bench_cold_start`:
   an empty numba cache, so everything is compiled).
7. **Memory of a 1-hour run** (:func:`bench_memory`, ``--memory`` only).

Targets (:data:`TARGETS`) are shown with a pass/fail mark; a missed target
never makes the command fail. Nothing here is real-time safe except the
compiled replay loop itself.
"""

from __future__ import annotations

import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from ._jit import kernel

__all__ = [
    "read_cycles",
    "counter_overhead_cycles",
    "calibrate_counter",
    "CounterCalibration",
    "Recording",
    "record_measurements",
    "TickTiming",
    "time_controller_ticks",
    "bench_offline",
    "mujoco_xml",
    "mujoco_validate",
    "bench_mujoco",
    "bench_batch",
    "FlopBlock",
    "FLOP_TABLE",
    "LIBM_FLOPS",
    "flops_per_tick",
    "peak_scalar_flops",
    "parallel_fma_scaling",
    "bench_startup",
    "bench_cold_start",
    "bench_memory",
    "machine_info",
    "TARGETS",
    "run_bench",
    "print_bench",
    "default_scenario",
]

#: The counter really is the CPU's cycle counter (False under NUMBA_DISABLE_JIT,
#: where it is ``time.perf_counter_ns`` and a "cycle" is a nanosecond).
COUNTER_IS_CYCLES = not numba.config.DISABLE_JIT

if COUNTER_IS_CYCLES:
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic

    @intrinsic
    def _cycle_counter(typingctx):
        """``llvm.readcyclecounter()`` as an int64 (``rdtsc`` on x86-64).

        The intrinsic is not ``readnone`` in LLVM, so the compiler does not
        move loads or stores across it: what lies between two reads is what
        is timed (the CPU may still overlap a few tens of cycles).
        """
        sig = types.int64()

        def codegen(context, builder, signature, args):
            fnty = ir.FunctionType(ir.IntType(64), [])
            fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.readcyclecounter")
            return builder.call(fn, [])

        return sig, codegen

else:  # plain Python: the kernels below run as Python and call this

    def _cycle_counter():
        return time.perf_counter_ns()


@kernel
def read_cycles():
    """The cycle counter now (nanoseconds under ``NUMBA_DISABLE_JIT=1``)."""
    return _cycle_counter()


@kernel
def _overhead_samples(out):
    for i in range(out.shape[0]):
        t0 = _cycle_counter()
        t1 = _cycle_counter()
        out[i] = t1 - t0


def counter_overhead_cycles(n: int = 100_000) -> float:
    """Median cost [cycles] of two back-to-back counter reads (subtracted from every sample)."""
    out = np.zeros(n, dtype=np.int64)
    _overhead_samples(out)
    return float(np.median(out))


@dataclass(frozen=True)
class CounterCalibration:
    """How to turn counter ticks into nanoseconds on this machine."""

    ns_per_cycle: float
    overhead_cycles: float
    seconds: float
    source: str  # "llvm.readcyclecounter" or "perf_counter_ns"

    @property
    def ghz(self) -> float:
        return 1.0 / self.ns_per_cycle

    @property
    def overhead_ns(self) -> float:
        return self.overhead_cycles * self.ns_per_cycle


def calibrate_counter(seconds: float = 0.2, n_overhead: int = 100_000) -> CounterCalibration:
    """Counter rate against ``time.perf_counter_ns`` over ``seconds`` (busy wait), and
    the overhead of two back-to-back reads."""
    read_cycles()  # compiled / loaded before the interval starts
    overhead = counter_overhead_cycles(n_overhead)
    c0 = read_cycles()
    t0 = time.perf_counter_ns()
    while time.perf_counter_ns() - t0 < seconds * 1e9:
        pass
    c1 = read_cycles()
    t1 = time.perf_counter_ns()
    return CounterCalibration(
        ns_per_cycle=(t1 - t0) / max(c1 - c0, 1),
        overhead_cycles=overhead,
        seconds=(t1 - t0) * 1e-9,
        source="llvm.readcyclecounter" if COUNTER_IS_CYCLES else "perf_counter_ns",
    )


# ------------------------------------------------------------------ 1. controller tick
def default_scenario() -> Path:
    """``scenarios/virtual_wall.toml``: in the working directory, else in the source tree."""
    here = Path("scenarios") / "virtual_wall.toml"
    if here.is_file():
        return here.resolve()
    return Path(__file__).resolve().parents[2] / "scenarios" / "virtual_wall.toml"


@dataclass
class Recording:
    """Measurements of one run, as the controller receives them each sample."""

    scenario: Any  # the Scenario the run used
    q: np.ndarray  # (n, 7) robot joints [rad] and rail [m]
    qd: np.ndarray  # (n, 7) their backward-difference rates
    w: np.ndarray  # (n, 6) measured wrench
    q_cmd: np.ndarray  # (n, 7) the commands the run computed (for the replay check)

    @property
    def n(self) -> int:
        return self.q.shape[0]


def record_measurements(
    scenario: str | Path | None = None, strategy: str = "paper", duration_s: float = 20.0
) -> Recording:
    """Run ``scenario`` once (``truth=False``) and keep what the controller was fed.

    Joints from ``q1_rad..q6_rad, rail_m``; rates by the backward difference
    divided by the sample time (what the simulated servo reports; first row
    0); wrench from ``mea_Fx_N..mea_Mz_Nm``.
    """
    from .runner import run

    res = run(scenario or default_scenario(), strategy, truth=False, duration_s=duration_s)
    s = res.series
    names = ["q1_rad", "q2_rad", "q3_rad", "q4_rad", "q5_rad", "q6_rad", "rail_m"]
    q = np.ascontiguousarray(np.column_stack([s[c] for c in names]))
    qd = np.zeros_like(q)
    qd[1:] = (q[1:] - q[:-1]) / res.scenario.sample_time_s
    wn = ["mea_Fx_N", "mea_Fy_N", "mea_Fz_N", "mea_Mx_Nm", "mea_My_Nm", "mea_Mz_Nm"]
    w = np.ascontiguousarray(np.column_stack([s[c] for c in wn]))
    cn = [f"q{j}_cmd_rad" for j in range(1, 7)] + ["rail_cmd_m"]
    q_cmd = np.column_stack([s[c] for c in cn])
    return Recording(res.scenario, q, qd, w, q_cmd)


def _make_replay():
    """The compiled replay loop.

    Not cached (``cache=False``): it links the compiled ``controller_tick``,
    and numba would keep a cached copy of that code when ``loop.py`` or one
    of its callees changes (it checks only this file), while the bench is
    there to measure exactly those changes. The callees come from their own
    caches, so compiling this loop takes a fraction of a second.
    """
    from .loop import controller_tick

    @kernel(cache=False)
    def replay(M, D, Q, QD, W, log, cycles, q_cmd):
        n = Q.shape[0]
        d = D[0]
        for i in range(n):
            q = Q[i]
            qd = QD[i]
            w = W[i]
            t0 = _cycle_counter()
            st = controller_tick(M, D, q, qd, w, log, i)
            t1 = _cycle_counter()
            cycles[i] = t1 - t0
            for j in range(7):
                q_cmd[i, j] = d.q_cmd[j]
            if st != 0:
                return i + 1
        return n

    return replay


_REPLAY = None


@dataclass
class TickTiming:
    """Per-tick times of the replayed controller."""

    ns: np.ndarray  # every tick of every pass, overhead subtracted [ns]
    passes: int
    ticks_per_pass: int
    pass_medians_ns: list[float]
    q_cmd_finite: bool  # every command of every pass finite
    max_cmd_deviation: float  # replayed vs recorded command, max |.| [rad or m]
    calibration: CounterCalibration

    def stats(self) -> dict:
        x = self.ns
        return {
            "tick_median_us": float(np.median(x)) * 1e-3,
            "tick_p99_us": float(np.percentile(x, 99.0)) * 1e-3,
            "tick_p999_us": float(np.percentile(x, 99.9)) * 1e-3,
            "tick_min_us": float(x.min()) * 1e-3,
            "tick_max_us": float(x.max()) * 1e-3,
            "tick_mean_us": float(x.mean()) * 1e-3,
            "tick_n": int(x.size),
            "tick_passes": self.passes,
            "tick_pass_medians_us": [v * 1e-3 for v in self.pass_medians_ns],
            "tick_over_25us": int(np.count_nonzero(x > 25e3)),
            "replay_commands_finite": self.q_cmd_finite,
            "replay_max_command_deviation": self.max_cmd_deviation,
        }


def time_controller_ticks(
    rec: Recording,
    passes: int = 5,
    calibration: CounterCalibration | None = None,
    ticks: int | None = None,
) -> TickTiming:
    """Replay ``rec`` through ``controller_tick`` ``passes`` times, timing every tick.

    Before each pass the Data is made afresh (``make_data`` + ``preroll``),
    so every pass computes the same commands. ``ticks`` replays only the
    first ticks of the recording (tests).
    """
    global _REPLAY
    from .loop import N_COLUMNS, preroll
    from .model import build_model, make_data
    from .runner import preroll_ticks

    if _REPLAY is None:
        _REPLAY = _make_replay()
    cal = calibration or calibrate_counter()
    sc = rec.scenario
    n = rec.n if ticks is None else min(ticks, rec.n)
    Q, QD, W = rec.q[:n], rec.qd[:n], rec.w[:n]
    m = build_model(sc)
    log = np.full((n, N_COLUMNS), np.nan)
    cyc = np.zeros(n, dtype=np.int64)
    q_cmd = np.zeros((n, 7))
    out = []
    medians = []
    finite = True
    dev = 0.0
    for _ in range(passes):
        d = make_data(sc, m)
        st = preroll(m, d, preroll_ticks(sc))
        if st != 0:
            raise RuntimeError(f"pre-roll failed with status {st}")
        k = int(_REPLAY(m.arr, d.arr, Q, QD, W, log, cyc, q_cmd))
        ns = (cyc[:k] - cal.overhead_cycles) * cal.ns_per_cycle
        out.append(ns)
        medians.append(float(np.median(ns)))
        finite = finite and k == n and bool(np.all(np.isfinite(q_cmd[:k])))
        finite = finite and bool(np.all(np.isfinite(d.q_cmd)))
        dev = max(dev, float(np.max(np.abs(q_cmd[:k] - rec.q_cmd[:k]))))
    return TickTiming(np.concatenate(out), passes, n, medians, finite, dev, cal)


# ------------------------------------------------------------------ 2. offline run
#: Whole runs before the timed ones: the first loads the compiled code, and
#: on this VM the next one or two still run slower than the steady state.
OFFLINE_WARM_UP_RUNS = 3


def bench_offline(
    runs: int = 15, scenario: str | Path | None = None, strategy: str = "paper"
) -> dict:
    """Ticks/s of whole runs (logging on, ``truth=False``): :data:`OFFLINE_WARM_UP_RUNS`
    warm-ups, then ``runs`` (a 20 s run takes 15-25 ms here, so many runs make
    the median steady on a noisy machine)."""
    from .runner import run

    path = scenario or default_scenario()
    for _ in range(OFFLINE_WARM_UP_RUNS):
        run(path, strategy, truth=False, log="memory")
    rates, ticks = [], 0
    for _ in range(runs):
        s = run(path, strategy, truth=False, log="memory").summary
        ticks = s["ticks"]
        rates.append(s["ticks"] / s["loop_wall_s"])
    med = float(np.median(rates))
    return {
        "offline_ticks_per_s": med,
        "offline_ticks_per_s_best": float(max(rates)),
        "offline_ticks_per_s_runs": [float(r) for r in rates],
        "offline_ns_per_tick": 1e9 / med,
        "offline_ticks": int(ticks),
        "offline_runs": runs,
        "offline_spread": float((max(rates) - min(rates)) / med),
    }


# ------------------------------------------------------------------ 3. MuJoCo
#: Servicer and target of ``virtual_wall`` (kg, kg m^2).
_MJ_MASS = (300.0, 4000.0)
_MJ_INERTIA = (98.0, 3684.0)
_MJ_V0 = 0.02  # relative speed [m/s]


def mujoco_xml(timestep: float = 0.001) -> str:
    """MJCF of the two free bodies: a sphere on the servicer, a box on the target.

    No gravity, Euler, one explicit contact pair (every geom has
    ``contype = conaffinity = 0``, so no other pair is ever tested). The
    sphere starts 10 mm in front of the box face (the tool tip of
    ``virtual_wall``: 1.5 m ahead of the servicer's CoM). MuJoCo's default
    soft contact, not the project's spring-dashpot law: the point is the
    cost of a step of a problem of the same size, not the same physics.
    """
    (ms, mt), (Is, It) = _MJ_MASS, _MJ_INERTIA
    return f"""<mujoco model="spacehil_two_free_bodies">
  <option timestep="{timestep}" integrator="Euler" gravity="0 0 0"/>
  <worldbody>
    <body name="target" pos="0 0 0">
      <freejoint name="target"/>
      <inertial pos="0 0 0" mass="{mt}" diaginertia="{It} {It} {It}"/>
      <geom name="face" type="box" size="0.05 0.5 0.5" contype="0" conaffinity="0"/>
    </body>
    <body name="servicer" pos="-1.58 0 0">
      <freejoint name="servicer"/>
      <inertial pos="0 0 0" mass="{ms}" diaginertia="{Is} {Is} {Is}"/>
      <geom name="tip" type="sphere" size="0.02" pos="1.5 0 0" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
  <contact>
    <pair geom1="tip" geom2="face"/>
  </contact>
</mujoco>
"""


def _mujoco():
    try:
        import mujoco
    except ImportError:
        return None
    return mujoco


def _mj_reset(mujoco, model, data) -> None:
    """Initial state: zero total momentum, relative speed ``_MJ_V0`` towards the face."""
    mujoco.mj_resetData(model, data)
    ms, mt = _MJ_MASS
    data.qvel[0] = -_MJ_V0 * ms / (ms + mt)  # target (first free joint)
    data.qvel[6] = _MJ_V0 * mt / (ms + mt)  # servicer


def mujoco_validate(steps: int = 2000) -> dict:
    """Step the MuJoCo model from its initial state; it must really collide.

    Returns ``max_ncon`` (largest ``data.ncon`` seen), the time of the first
    contact and the relative velocity after ``steps`` (negative: rebounded).
    """
    mujoco = _mujoco()
    if mujoco is None:
        raise ImportError("mujoco is not installed (pip install -e '.[bench]')")
    model = mujoco.MjModel.from_xml_string(mujoco_xml())
    data = mujoco.MjData(model)
    _mj_reset(mujoco, model, data)
    max_ncon, first = 0, None
    for k in range(steps):
        mujoco.mj_step(model, data)
        if data.ncon > 0 and first is None:
            first = (k + 1) * model.opt.timestep
        max_ncon = max(max_ncon, int(data.ncon))
    return {
        "max_ncon": max_ncon,
        "first_contact_s": first,
        "relative_velocity_mps": float(data.qvel[6] - data.qvel[0]),
        "npair": int(model.npair),
    }


def bench_mujoco(nstep: int = 20_000, repeats: int = 15) -> dict:
    """Steps/s of ``mujoco.mj_step(model, data, nstep=nstep)``, median of ``repeats``."""
    mujoco = _mujoco()
    if mujoco is None:
        return {"mujoco_steps_per_s": None, "mujoco_version": None}
    check = mujoco_validate()
    model = mujoco.MjModel.from_xml_string(mujoco_xml())
    data = mujoco.MjData(model)
    _mj_reset(mujoco, model, data)
    mujoco.mj_step(model, data, nstep=100)  # warm-up
    rates = []
    for _ in range(repeats):
        _mj_reset(mujoco, model, data)
        t0 = time.perf_counter()
        mujoco.mj_step(model, data, nstep=nstep)
        rates.append(nstep / (time.perf_counter() - t0))
    return {
        "mujoco_steps_per_s": float(np.median(rates)),
        "mujoco_steps_per_s_best": float(max(rates)),
        "mujoco_steps": nstep,
        "mujoco_repeats": repeats,
        "mujoco_max_ncon": check["max_ncon"],
        "mujoco_first_contact_s": check["first_contact_s"],
        "mujoco_version": mujoco.__version__,
    }


# ------------------------------------------------------------------ 4. batch
#: Robot transport delays the batch cycles through [s] (0 to 8 ms).
BATCH_DELAYS_S = tuple(k * 0.001 for k in range(9))


def bench_batch(
    n: int = 1000,
    duration_s: float = 20.0,
    scenario: str | Path | None = None,
    strategy: str = "paper",
    workers: int | None = None,
) -> dict:
    """Scenario-ticks/s of :func:`spacehil.batch.run_batch` on ``n`` scenarios.

    Scenario ``i`` has seed ``i`` and robot transport delay
    ``BATCH_DELAYS_S[i % 9]``. Throughput = total ticks / wall time of
    ``run_batch`` (pool start included; building the scenarios not).
    """
    from .batch import default_workers, run_batch
    from .config import load_scenario

    base = load_scenario(scenario or default_scenario()).with_updates(
        strategy=strategy, duration_s=duration_s
    )
    scs = [
        base.with_updates(
            seed=i, **{"robot.transport_delay_s": BATCH_DELAYS_S[i % len(BATCH_DELAYS_S)]}
        )
        for i in range(n)
    ]
    w = workers or default_workers()
    t0 = time.perf_counter()
    out = run_batch(scs, workers=w)
    wall = time.perf_counter() - t0
    ticks = sum(int(s.get("ticks", 0)) for s in out)
    return {
        "batch_scenario_ticks_per_s": ticks / wall,
        "batch_scenarios": n,
        "batch_duration_s": duration_s,
        "batch_ticks": ticks,
        "batch_wall_s": wall,
        "batch_workers": w,
        "batch_faults": sum(1 for s in out if "fault" in s),
        "batch_stopped_early": sum(1 for s in out if s.get("stopped_early")),
        "batch_delays_s": list(BATCH_DELAYS_S),
    }


# ------------------------------------------------------------------ 5. arithmetic limit
#: Flop-equivalents charged for one libm call (sin, cos, atan2, acos, pow) or sqrt.
LIBM_FLOPS = 20


@dataclass(frozen=True)
class FlopBlock:
    """Floating-point work of one block of the tick, counted from its kernel.

    ``flops``: adds, subtracts, multiplies, divides (1 each; an FMA-able
    ``a*x+b`` is 2), ``floor``/``ceil`` 1; negation, ``abs``, comparisons,
    ``isfinite`` and integer index arithmetic 0. ``libm``: calls of sin,
    cos, atan2, acos, pow and sqrt, charged :data:`LIBM_FLOPS` each.
    ``controller``: part of ``controller_tick`` (the real-time sample) as
    well as of the offline tick; the facility blocks are simulation only.
    ``contact``: done only in contact (else the block costs ~0).
    """

    name: str
    kernel: str
    flops: int
    libm: int
    controller: bool
    contact: bool
    count: str

    @property
    def total(self) -> int:
        return self.flops + LIBM_FLOPS * self.libm


#: Per-block estimate of one tick of ``virtual_wall`` with ``paper``, symplectic
#: Euler, in contact with the passivity controller acting (the costliest common
#: path). Counted by reading the kernels as of commit 5f7e8eb; it estimates the
#: work, not the instructions (a division counts 1 whether or not the kernel
#: multiplies by a reciprocal instead). Since then the work shrank a little and
#: the table was kept as the reference: the facility's six sin/cos pairs are
#: mostly an incremental rotation (about 13 flops instead of a libm call), the
#: quaternions are re-normalised by a Newton step (no sqrt), sin, cos and
#: atan2 are inline polynomials (``spacehil.trig``, 25-30 flops, about the
#: 20 charged for a libm call), and on the IK's fast path the six atan2 are
#: mostly one division and a five-term series each, with three square roots
#: and two divisions fewer in its geometry.
#: Building blocks: 3x3 mat-mat 45, mat-vec 15, cross 9, dot 5, quat->mat 30,
#: quat product 28, quat normalise 12 + 1 sqrt.
FLOP_TABLE: tuple[FlopBlock, ...] = (
    FlopBlock(
        "facility servo, 7 axes", "facility.servo_response", 77, 0, False, False,
        "per axis: lag 3, rate 2, accel window 4, position 2",
    ),
    FlopBlock(
        "FK + tool twist, 6 links", "facility.robot_tool_state", 485, 12, True, False,
        "per link 52 (w 6, z x o 9, u 6, sparse link 30, theta 1) + cos, sin; "
        "tip point/velocity 30; frames: 2 mat-mat, 3 mat-T-vec, 5 adds 143",
    ),
    FlopBlock(
        "contact, 2 faces", "contact.contact_wrench", 45, 0, False, True,
        "penetration 8 per face; rate 5, Step law 9, force 6 on the touching face; moment 9",
    ),
    FlopBlock(
        "actual port energy", "loop.facility_step", 25, 0, False, False,
        "M about the tip 12, two dots 11, T and sum 2",
    ),
    FlopBlock(
        "F/T sensor, 6 channels", "sensor.sensor_measure", 60, 0, False, False,
        "FOH lag 7, bias + noise 3 per channel (no quantisation by default)",
    ),
    FlopBlock(
        "measurement check, gate, safety", "loop.controller_step", 10, 2, True, False,
        "||F|| 5 + sqrt; ||v_des|| 5 + sqrt",
    ),
    FlopBlock(
        "lead (Eq. 10) + low-pass", "compensation.lead.lead_compensate", 36, 0, True, False,
        "per channel: lead 3, low-pass 3",
    ),
    FlopBlock(
        "identifier: replica lag", "compensation.identification.identify_step", 42, 0,
        True, False, "6 channels x 7",
    ),
    FlopBlock(
        "identifier: Sage-Husa update", "compensation.identification.sage_husa_update",
        102, 1, True, True,
        "||F|| 5 + sqrt, unit 3, increments 24; predict 2, innovation 4, HPH 9, "
        "Sage-Husa R 11 (running b^j), gain 3, state 4, Joseph form 36, count 1",
    ),
    FlopBlock(
        "passivity observer (Eq. 8-9)", "compensation.passivity.passivity_step", 47, 0,
        True, True,
        "split test 5, F_ek 6, last PC power 6, E 8, E_pc 1, deficit 7, "
        "|v|^2 5, damping 6, stored sum 3",
    ),
    FlopBlock(
        "passivity controller (Eq. 11-13)", "compensation.passivity._controller", 34, 3,
        True, True, "||F_s||, ||F_ek||, ||F_a|| 15 + 3 sqrt, bound 2, shares 8, forces 9",
    ),
    FlopBlock(
        "compensated wrench (Eq. 14-15)", "compensation.chain.compensate", 15, 0, True, False,
        "r x F_a 9, sums 6",
    ),
    FlopBlock(
        "port energy (Eq. 7)", "loop.controller_step", 25, 0, True, False,
        "M about the tip 12, two dots 11, T and sum 2",
    ),
    FlopBlock(
        "dynamics of two bodies", "dynamics.step_two_bodies", 647, 2, True, False,
        "sensor pose 93, wrench to both CoMs 90; per body 232: translation 16, "
        "quat->mat 30, tau_B 15, I w 15, impulse 6, I^-1 h 15, Taylor exp 35, "
        "quat product 28, normalise 12 + sqrt, rotate h 45, omega 15",
    ),
    FlopBlock(
        "relative tool state", "dynamics.tool_relative_state", 405, 0, True, False,
        "sensor pose 93, tool pose 93, 2 quat->mat 60, 2 rates 30, point velocities 30, "
        "relative twist 36, relative pose 63",
    ),
    FlopBlock(
        "tool pose -> flange in the lab", "loop.command_from_pose", 128, 0, True, False,
        "2 mat-mat 90, 2 mat-vec + add 36, wrist centre x 2",
    ),
    FlopBlock(
        "rail rule", "robot.rail.rail_command", 10, 0, True, False,
        "reach 2, band 4, move 2, base offset 2",
    ),
    FlopBlock(
        "IK, single branch + limits", "robot.kinematics.ik_branch", 277, 12, True, False,
        "wrist centre 6, shoulder 5, law of cosines 20, elbow 12, shoulder angle 14, "
        "R_0_3 sparse 90, R_3_6 45, wrap 36; 6 sqrt + 6 atan2; nearest in limits 6 x 7",
    ),
    FlopBlock(
        "logging (one row)", "loop.controller_step", 129, 4, True, False,
        "2 poses to quaternions 44 + 4 sqrt, relative kinetic energy 81, time 1, PC force 3",
    ),
)  # fmt: skip


def flops_per_tick(part: str = "tick", contact: bool = True) -> int:
    """Sum of :data:`FLOP_TABLE` in flop-equivalents.

    ``part``: ``"tick"`` (the offline tick: facility + controller) or
    ``"controller"`` (``controller_tick``). ``contact=False``: a free-flight
    tick (the blocks done only in contact left out).
    """
    if part not in ("tick", "controller"):
        raise ValueError(f"part must be 'tick' or 'controller', got {part!r}")
    return sum(
        b.total
        for b in FLOP_TABLE
        if (part == "tick" or b.controller) and (contact or not b.contact)
    )


#: Independent FMA chains of the peak-rate loop (FMA latency 4 cycles x 2 units
#: needs >= 8 in flight; 12 leaves a margin and fits the registers).
PEAK_CHAINS = 12


@kernel(cache=False, fastmath={"contract"})
def _fma_chains(n, a, b):
    """``PEAK_CHAINS`` dependent scalar chains ``x = x*a + b`` (2 flops each per step).

    ``contract`` lets LLVM fuse the pair into one FMA; no reassociation, so
    every chain stays a serial dependency and nothing can be folded. The
    chains are separate scalars (the assembly is checked for packed FMAs by
    :func:`peak_scalar_flops`).
    """
    x0 = 0.10
    x1 = 0.11
    x2 = 0.12
    x3 = 0.13
    x4 = 0.14
    x5 = 0.15
    x6 = 0.16
    x7 = 0.17
    x8 = 0.18
    x9 = 0.19
    x10 = 0.20
    x11 = 0.21
    for _ in range(n):
        x0 = x0 * a + b
        x1 = x1 * a + b
        x2 = x2 * a + b
        x3 = x3 * a + b
        x4 = x4 * a + b
        x5 = x5 * a + b
        x6 = x6 * a + b
        x7 = x7 * a + b
        x8 = x8 * a + b
        x9 = x9 * a + b
        x10 = x10 * a + b
        x11 = x11 * a + b
    return x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7 + x8 + x9 + x10 + x11


def peak_scalar_flops(seconds: float = 0.2, repeats: int = 3) -> dict:
    """This machine's peak scalar double rate [flop/s]: the best of ``repeats`` runs of
    :func:`_fma_chains` lasting about ``seconds`` each.

    Also reports whether the compiled loop really used scalar FMAs (``vfmadd*sd``,
    no packed ``*pd``) and the rate per counter cycle.
    """
    import re

    _fma_chains(10, 0.999999, 1e-6)
    asm = ""
    if COUNTER_IS_CYCLES:
        try:
            asm = _fma_chains.inspect_asm(_fma_chains.signatures[0])
        except Exception:  # pragma: no cover - inspection is best effort
            asm = ""
    scalar = len(re.findall(r"\bv?fn?madd\w*sd\b", asm))
    packed = len(re.findall(r"\bv?fn?madd\w*pd\b", asm))
    n = 1000
    while True:  # size n so that one call lasts `seconds`
        t0 = time.perf_counter()
        _fma_chains(n, 0.999999, 1e-6)
        dt = time.perf_counter() - t0
        if dt > 0.02 or n > 1e10:
            break
        n *= 4
    n = max(1000, int(n * seconds / dt))
    best = 0.0
    for _ in range(repeats):
        t0 = time.perf_counter()
        _fma_chains(n, 0.999999, 1e-6)
        dt = time.perf_counter() - t0
        best = max(best, 2.0 * PEAK_CHAINS * n / dt)
    return {
        "peak_scalar_flops_per_s": best,
        "peak_fma_chains": PEAK_CHAINS,
        "peak_scalar_fma_instructions": scalar,
        "peak_packed_fma_instructions": packed,
        "peak_vectorised": packed > 0,
        "peak_compiled": COUNTER_IS_CYCLES,
    }


def _peak_worker(seconds: float) -> float:
    return peak_scalar_flops(seconds, 1)["peak_scalar_flops_per_s"]


def parallel_fma_scaling(seconds: float = 0.3, workers: int | None = None) -> dict:
    """Aggregate FMA rate of one process per usable core, divided by one process's rate.

    About the number of cores on real cores; about 1.2 where the "cores" are
    two hyperthreads of one core or the host is oversubscribed (what bounds
    the batch). ``None`` where processes cannot be forked.
    """
    import multiprocessing as mp

    from .batch import default_workers

    n = workers or default_workers()
    if "fork" not in mp.get_all_start_methods() or n < 2:
        return {"parallel_fma_scaling": None, "parallel_workers": n}
    single = _peak_worker(seconds)
    with mp.get_context("fork").Pool(n) as pool:
        rates = pool.map(_peak_worker, [seconds] * n, chunksize=1)
    return {"parallel_fma_scaling": float(sum(rates) / single), "parallel_workers": n}


# ------------------------------------------------------------------ 6. start-up, 7. memory
def _spacehil_command() -> list[str]:
    exe = Path(sys.executable).parent / "spacehil"
    if exe.is_file():
        return [str(exe)]
    found = shutil.which("spacehil")
    return [found] if found else [sys.executable, "-m", "spacehil.cli"]


def bench_startup(runs: int = 3, scenario: str | Path | None = None) -> dict:
    """Wall time of ``spacehil run SCENARIO --out TMP`` as a subprocess.

    The command is run once first (so numba's cache is warm), then ``runs``
    times. It is the whole command as a user types it: imports, loading the
    compiled code, the 20 s run, the ground truth, the files and the plots.
    """
    path = str(scenario or default_scenario())
    cmd = _spacehil_command()
    times = []
    with tempfile.TemporaryDirectory(prefix="spacehil-bench-") as tmp:
        for k in range(runs + 1):
            dt, _ = _timed_spacehil_run(cmd, path, Path(tmp) / f"run{k}", tmp)
            if k > 0:
                times.append(dt)
    return {
        "startup_warm_s": float(np.median(times)),
        "startup_warm_s_best": float(min(times)),
        "startup_runs": runs,
        "startup_command": " ".join(
            ["spacehil", "run", "scenarios/virtual_wall.toml", "--out", "<tmp>"]
        ),
    }


def bench_cold_start(scenario: str | Path | None = None) -> dict:
    """Wall time of the first ``spacehil run`` after an install: numba's cache empty.

    ``NUMBA_CACHE_DIR`` points at an empty temporary folder, so every kernel is
    compiled (and cached there, then thrown away); the user's cache is not
    touched. Also checks that the command said it was compiling.
    """
    path = str(scenario or default_scenario())
    cmd = _spacehil_command()
    with tempfile.TemporaryDirectory(prefix="spacehil-cold-") as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache")}
        dt, p = _timed_spacehil_run(cmd, path, Path(tmp) / "run", tmp, env)
    return {"startup_cold_s": dt, "startup_cold_progress_message": "compiling" in p.stderr}


def _timed_spacehil_run(cmd, path, out, cwd, env=None):
    """Wall time and result of ``spacehil run path --out out`` as a subprocess;
    raises ``RuntimeError`` with its stderr if it fails."""
    t0 = time.perf_counter()
    p = subprocess.run(
        [*cmd, "run", path, "--out", str(out)], capture_output=True, text=True, cwd=cwd, env=env
    )
    dt = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"`spacehil run` failed ({p.returncode}): {p.stderr[-2000:]}")
    return dt, p


_MEMORY_CHILD = """
import json, sys, time
import spacehil
t0 = time.perf_counter()
res = spacehil.run(
    sys.argv[1], "paper", truth=False, log=sys.argv[2], duration_s=float(sys.argv[3])
)
s = res.summary
print(json.dumps({"ticks": s["ticks"], "status": s["status"], "loop_wall_s": s["loop_wall_s"],
                  "run_s": time.perf_counter() - t0}))
"""


def bench_memory(duration_s: float = 3600.0, scenario: str | Path | None = None) -> dict:
    """Peak RSS and wall time of a ``duration_s`` run streamed to Parquet, in a subprocess.

    ``virtual_wall``, ``paper``, ``truth=False``, ``log=<tmp>.parquet``. The
    peak RSS is the child's own ``ru_maxrss`` (from ``os.wait4``: the same
    figure ``getrusage(RUSAGE_CHILDREN)`` gives, but for this child alone,
    not the largest of all children reaped so far, such as batch workers).
    """
    path = str(scenario or default_scenario())
    with tempfile.TemporaryDirectory(prefix="spacehil-mem-") as tmp:
        pq_path = Path(tmp) / "run.parquet"
        out_path, err_path = Path(tmp) / "out.json", Path(tmp) / "err.txt"
        t0 = time.perf_counter()
        with open(out_path, "w") as out, open(err_path, "w") as err:
            p = subprocess.Popen(
                [sys.executable, "-c", _MEMORY_CHILD, path, str(pq_path), str(duration_s)],
                stdout=out,
                stderr=err,
            )
            if hasattr(os, "wait4"):
                _, status, ru = os.wait4(p.pid, 0)
                p.returncode = os.waitstatus_to_exitcode(status)
                maxrss = ru.ru_maxrss
            else:  # pragma: no cover - not POSIX
                import resource

                p.wait()
                maxrss = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        wall = time.perf_counter() - t0
        if p.returncode != 0:
            raise RuntimeError(
                f"the {duration_s:g} s memory run failed ({p.returncode}): "
                f"{err_path.read_text()[-2000:]}"
            )
        info = json.loads(out_path.read_text().strip().splitlines()[-1])
        size = pq_path.stat().st_size if pq_path.is_file() else 0
    # ru_maxrss is in KiB on Linux, in bytes on macOS; reported in MiB
    mib = maxrss / (1024.0 * 1024.0) if sys.platform == "darwin" else maxrss / 1024.0
    return {
        "memory_1h_MB": mib,
        "memory_1h_wall_s": wall,
        "memory_1h_duration_s": duration_s,
        "memory_1h_ticks": info["ticks"],
        "memory_1h_status": info["status"],
        "memory_1h_loop_wall_s": info["loop_wall_s"],
        "memory_1h_parquet_MB": size / (1024.0 * 1024.0),
    }


# ------------------------------------------------------------------ machine
def _cpu_times() -> list[int] | None:
    try:
        with open("/proc/stat") as f:
            return [int(x) for x in f.readline().split()[1:]]
    except OSError:
        return None


def machine_info() -> dict:
    """CPU, cores, clock, OS and the versions that decide the speed."""
    import llvmlite

    model, mhz, hypervisor = platform.processor() or platform.machine(), None, False
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                key, value = key.strip(), value.strip()
                if key == "model name" and model in (platform.processor(), platform.machine()):
                    model = value
                elif key == "cpu MHz" and mhz is None:
                    mhz = float(value)
                elif key == "flags":
                    hypervisor = hypervisor or "hypervisor" in value.split()
    except OSError:
        pass
    max_mhz = None
    try:
        khz = Path("/sys/devices/system/cpu/cpu0/cpufreq/scaling_max_freq").read_text()
        max_mhz = int(khz) / 1000.0
    except (OSError, ValueError):
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count()
    from . import __version__

    versions = {
        "spacehil": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "llvmlite": llvmlite.__version__,
    }
    mj = _mujoco()
    versions["mujoco"] = mj.__version__ if mj is not None else None
    return {
        "cpu": model,
        "logical_cores": os.cpu_count(),
        "usable_cores": usable,
        "cpu_mhz": mhz,
        "cpu_max_mhz": max_mhz,
        "virtualised": hypervisor,
        "os": platform.platform(),
        "versions": versions,
        "jit": not numba.config.DISABLE_JIT,
    }


# ------------------------------------------------------------------ all of it
#: (key, comparison, value, label) of every target.
TARGETS: tuple[tuple[str, str, float, str], ...] = (
    ("tick_median_us", "<=", 5.0, "≤ 5 µs"),
    ("tick_p999_us", "<=", 25.0, "≤ 25 µs"),
    ("offline_ticks_per_s", ">=", 1e6, "≥ 1e6 /s, > MuJoCo"),
    ("batch_scenario_ticks_per_s", ">=", 2e6, "≥ 2e6 /s"),
    ("startup_warm_s", "<=", 3.0, "≤ 3 s"),
    ("startup_cold_s", "<=", 30.0, "≤ 30 s"),
    # the target is 500 MB (10^6 bytes); the figure is in MiB
    ("memory_1h_MB", "<=", 500e6 / 2**20, "< 500 MB"),
)


def _targets(r: dict) -> dict:
    out = {}
    for key, op, value, label in TARGETS:
        x = r.get(key)
        ok = None if x is None else (x <= value if op == "<=" else x >= value)
        if key == "offline_ticks_per_s" and ok is not None and r.get("mujoco_ratio") is not None:
            ok = ok and r["mujoco_ratio"] > 1.0
        out[key] = {"target": label, "value": x, "pass": ok}
    return out


def run_bench(
    quick: bool = False,
    memory: bool = False,
    scenario: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    cold: bool = False,
) -> dict:
    """Measure everything (module docstring) and return one flat dict (the JSON)."""
    say = progress or (lambda msg: None)
    t_all = time.perf_counter()
    cpu0 = _cpu_times()
    r: dict[str, Any] = {"quick": quick}
    r["machine"] = machine_info()

    say("calibrating the cycle counter")
    cal = calibrate_counter(0.2)
    r["counter"] = {**asdict(cal), "ghz": cal.ghz, "overhead_ns": cal.overhead_ns}

    say("controller tick: recording a 20 s virtual_wall run (paper)")
    rec = record_measurements(scenario, "paper", 20.0)
    passes = max(5, math.ceil(100_000 / rec.n)) * (1 if quick else 2)
    say(f"controller tick: replaying {passes} x {rec.n} ticks")
    timing = time_controller_ticks(rec, passes, cal)
    r.update(timing.stats())

    runs = 2 if quick else 15
    say(f"offline run: {OFFLINE_WARM_UP_RUNS} + {runs} runs of 20 s")
    r.update(bench_offline(runs, scenario))

    say("MuJoCo side by side")
    r.update(bench_mujoco(r["offline_ticks"] or 20_000, runs))
    sps = r.get("mujoco_steps_per_s")
    r["mujoco_ratio"] = r["offline_ticks_per_s"] / sps if sps else None

    n_batch, dur_batch = (40, 2.0) if quick else (1000, 20.0)
    say(f"batch: {n_batch} scenarios x {dur_batch:g} s on all cores")
    r.update(bench_batch(n_batch, dur_batch, scenario))

    say("arithmetic limit: peak scalar FMA rate")
    r.update(peak_scalar_flops(0.1 if quick else 0.2, 3))
    r["machine"].update(parallel_fma_scaling(0.1 if quick else 0.3))
    peak = r["peak_scalar_flops_per_s"]
    f_tick, f_ctrl = flops_per_tick("tick"), flops_per_tick("controller")
    r["flops_per_tick"] = f_tick
    r["flops_per_tick_free_flight"] = flops_per_tick("tick", contact=False)
    r["flops_per_controller_tick"] = f_ctrl
    r["flops_per_controller_tick_free_flight"] = flops_per_tick("controller", contact=False)
    r["libm_flop_equivalent"] = LIBM_FLOPS
    r["peak_flops_per_cycle"] = peak * cal.ns_per_cycle * 1e-9
    r["arithmetic_limit_ns_per_tick"] = f_tick / peak * 1e9
    r["arithmetic_limit_controller_ns"] = f_ctrl / peak * 1e9
    r["actual_over_limit"] = r["offline_ns_per_tick"] / r["arithmetic_limit_ns_per_tick"]
    r["controller_actual_over_limit"] = (
        r["tick_median_us"] * 1e3 / r["arithmetic_limit_controller_ns"]
    )
    r["flops_table"] = [{**asdict(b), "total": b.total} for b in FLOP_TABLE]

    say(f"start-up: `spacehil run` as a subprocess, 1 + {1 if quick else 3} runs")
    r.update(bench_startup(1 if quick else 3, scenario))

    r["startup_cold_s"] = None
    if cold:
        say("first run after an install: `spacehil run` with an empty numba cache")
        r.update(bench_cold_start(scenario))

    r["memory_1h_MB"] = None
    if memory:
        say("memory: a 3600 s run streamed to Parquet, in a subprocess (slow)")
        r.update(bench_memory(3600.0, scenario))
        r["memory_baseline_MB"] = bench_memory(1.0, scenario)["memory_1h_MB"]

    cpu1 = _cpu_times()
    steal = None
    if cpu0 and cpu1 and len(cpu0) > 7:
        d = [b - a for a, b in zip(cpu0, cpu1, strict=False)]
        steal = d[7] / max(sum(d), 1)
    spread = max(r["offline_spread"], _rel_spread(r["tick_pass_medians_us"]))
    r["machine"]["steal_fraction"] = steal
    r["machine"]["offline_spread"] = r["offline_spread"]
    r["machine"]["tick_pass_median_spread"] = _rel_spread(r["tick_pass_medians_us"])
    r["machine"]["noisy"] = bool(spread > 0.10 or (steal or 0.0) > 0.02)
    r["versions"] = r["machine"]["versions"]
    r["targets"] = _targets(r)
    r["bench_wall_s"] = time.perf_counter() - t_all
    return r


def _rel_spread(xs) -> float:
    xs = [x for x in xs if x is not None]
    if not xs:
        return 0.0
    return float((max(xs) - min(xs)) / np.median(xs))


# ------------------------------------------------------------------ table
def _si(x: float | None, unit: str = "") -> str:
    if x is None:
        return "-"
    for div, p in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(x) >= div:
            return f"{x / div:.3g} {p}{unit}"
    return f"{x:.3g} {unit}".rstrip()


def _mark(ok: bool | None) -> str:
    if ok is None:
        return "-"
    return "[green]pass[/green]" if ok else "[red]FAIL[/red]"


def print_bench(r: dict, console) -> None:
    """The rich table of :func:`run_bench`'s result (medians, best, targets)."""
    from rich.markup import escape
    from rich.table import Table

    mc = r["machine"]
    cnt = r["counter"]
    clock = f", {cnt['ghz']:.2f} GHz TSC" if cnt["source"] != "perf_counter_ns" else ""
    console.print(
        f"[bold]machine[/bold]: {mc['cpu']}, {mc['logical_cores']} logical cores "
        f"({mc['usable_cores']} usable){clock}"
        f"{', virtualised' if mc.get('virtualised') else ''}; {mc['os']}"
    )
    v = mc["versions"]
    console.print(
        f"python {v['python']}, numpy {v['numpy']}, numba {v['numba']}, "
        f"llvmlite {v['llvmlite']}, mujoco {v['mujoco'] or 'not installed'}; "
        f"spacehil {v['spacehil']}{' (--quick)' if r.get('quick') else ''}"
    )
    t = r["targets"]
    table = Table(title="spacehil bench", show_lines=False)
    table.add_column("measure", no_wrap=True, min_width=26)
    table.add_column("median", justify="right", no_wrap=True, min_width=6)
    table.add_column("best", justify="right", no_wrap=True, min_width=6)
    table.add_column("target", no_wrap=True)
    wide = console.width >= 110  # else the "of" column (what was measured) is left out
    if wide:
        table.add_column("of", no_wrap=False)

    def target(key: str) -> str:
        return f"{t[key]['target']} {_mark(t[key]['pass'])}"

    def row(label: str, *cells: str) -> None:  # "[µs]" in a label is text, not markup
        table.add_row(escape(label), *(cells if wide else cells[:3]))

    row(
        "controller tick [µs]",
        f"{r['tick_median_us']:.2f}",
        f"{r['tick_min_us']:.2f}",
        target("tick_median_us"),
        f"{r['tick_n']:,} ticks, {r['tick_passes']} passes",
    )
    row(
        "controller tick p99.9 [µs]",
        f"{r['tick_p999_us']:.2f}",
        "",
        target("tick_p999_us"),
        f"p99 {r['tick_p99_us']:.2f}, max {r['tick_max_us']:.0f}",
    )
    row(
        "offline run [ticks/s]",
        _si(r["offline_ticks_per_s"]),
        _si(r["offline_ticks_per_s_best"]),
        target("offline_ticks_per_s"),
        f"{r['offline_runs']} runs x {r['offline_ticks']:,} ticks, logged",
    )
    if r.get("mujoco_steps_per_s") is not None:
        row(
            "MuJoCo mj_step [steps/s]",
            _si(r["mujoco_steps_per_s"]),
            _si(r["mujoco_steps_per_s_best"]),
            "",
            f"{r['mujoco_repeats']} x {r['mujoco_steps']:,} steps, max ncon {r['mujoco_max_ncon']}",
        )
        row(
            "spacehil / MuJoCo",
            f"{r['mujoco_ratio']:.2f}",
            "",
            f"> 1 {_mark(r['mujoco_ratio'] > 1.0)}",
            "offline ticks/s ÷ steps/s",
        )
    else:
        row("MuJoCo mj_step", "-", "", "", escape("not installed (pip install -e '.[bench]')"))
    row(
        "batch [scenario-ticks/s]",
        _si(r["batch_scenario_ticks_per_s"]),
        "",
        target("batch_scenario_ticks_per_s"),
        f"{r['batch_scenarios']:,} x {r['batch_duration_s']:g} s, {r['batch_workers']} workers, "
        f"{r['batch_wall_s']:.1f} s",
    )
    if mc.get("parallel_fma_scaling") is not None:
        row(
            "parallel FMA scaling",
            f"{mc['parallel_fma_scaling']:.2f}",
            "",
            "",
            f"{mc['parallel_workers']} processes ÷ 1 (≈ cores if the cores are real)",
        )
    row(
        "flops per tick",
        f"{r['flops_per_tick']:,}",
        "",
        "",
        f"controller tick {r['flops_per_controller_tick']:,}; libm = "
        f"{r['libm_flop_equivalent']} flop",
    )
    row(
        "peak scalar rate [flop/s]",
        "",
        _si(r["peak_scalar_flops_per_s"]),
        "",
        f"{r['peak_fma_chains']} FMA chains, {r['peak_flops_per_cycle']:.2f} flop/TSC cycle",
    )
    row(
        "arithmetic limit [ns/tick]",
        f"{r['arithmetic_limit_ns_per_tick']:.0f}",
        "",
        "",
        f"controller tick {r['arithmetic_limit_controller_ns']:.0f}",
    )
    row(
        "actual / limit",
        f"{r['actual_over_limit']:.1f}",
        "",
        "",
        f"offline tick; controller tick {r['controller_actual_over_limit']:.1f}",
    )
    row(
        "start-up, warm [s]",
        f"{r['startup_warm_s']:.2f}",
        f"{r['startup_warm_s_best']:.2f}",
        target("startup_warm_s"),
        f"{r['startup_runs']} runs of `spacehil run`",
    )
    if r.get("startup_cold_s") is not None:
        said = "said so" if r["startup_cold_progress_message"] else "NO progress message"
        row(
            "first run, cold cache [s]",
            f"{r['startup_cold_s']:.1f}",
            "",
            target("startup_cold_s"),
            f"empty NUMBA_CACHE_DIR, all compiled; {said}",
        )
    if r.get("memory_1h_MB") is not None:
        row(
            "memory, 1 h run [MiB]",
            f"{r['memory_1h_MB']:.0f}",
            "",
            target("memory_1h_MB"),
            f"peak RSS (1 s run: {r['memory_baseline_MB']:.0f}), "
            f"{r['memory_1h_wall_s']:.0f} s wall, {r['memory_1h_ticks']:,} ticks to Parquet",
        )
    console.print(table)
    steal = mc.get("steal_fraction")
    console.print(
        f"noise: offline runs spread {mc['offline_spread']:.0%}, tick pass medians spread "
        f"{mc['tick_pass_median_spread']:.0%}"
        f"{f', CPU steal {steal:.0%}' if steal is not None else ''}"
        f" -> {'noisy' if mc['noisy'] else 'quiet'}; counter overhead "
        f"{cnt['overhead_ns']:.0f} ns subtracted per tick; bench {r['bench_wall_s']:.0f} s"
    )
