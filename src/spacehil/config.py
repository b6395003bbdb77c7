"""Scenario schema and loading: TOML -> validated pydantic models.

A scenario file is validated once, before the first tick; a bad file fails
with a :class:`~spacehil.errors.ConfigError` naming the field, the value and the
rule, e.g. ``target.mass_kg: must be > 0, got -3.0``. Every model forbids
unknown fields. Units are SI and appear in the field names (``_m``, ``_s``,
``_kg``, ``_N_per_m``, ...). Angles given in degrees say so (``_deg``).

Unit conversions from the paper: 1 N/mm = 1000 N/m; 1 Ns/mm = 1000 Ns/m.

Frames: ``lab`` (the paper's O_base), ``target_com``,
``service_com``, ``sensor`` (on the target side, O_S / O_fs), ``ee`` (the
robot flange, O_IE) and ``tool`` (the tip of the servicer's collision rod, the
contact point O_p).
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    Field,
    ValidationError,
    create_model,
    field_validator,
    model_validator,
)
from pydantic.fields import FieldInfo

from .compensation import config_sections, strategy_names
from .compensation.identification import IdentificationConfig
from .compensation.lead import LeadConfig
from .compensation.passivity import PassivityConfig
from .dynamics import check_inertia
from .errors import ConfigError
from .faults.schedule import FaultsConfig
from .schema import Finite, NonNegFloat, PosFloat, SectionModel, Vec3, _not_a_number
from .sizes import MAX_DELAY_TICKS

#: Longest first-order lag (servo, rail, sensor) in ticks: the pre-roll lasts
#: 60 of them and the identifier waits 5 after a contact starts; longer leaves
#: no loop to simulate (and an infinite count would overflow).
MAX_LAG_TICKS = 2**20

__all__ = [
    "Scenario",
    "BodyConfig",
    "TargetConfig",
    "ServicerConfig",
    "InitialConfig",
    "ContactConfig",
    "RobotConfig",
    "RailConfig",
    "LabConfig",
    "SensorConfig",
    "DetectionConfig",
    "SafetyConfig",
    "CompensationConfig",
    "LeadConfig",
    "IdentificationConfig",
    "PassivityConfig",
    "DynamicsConfig",
    "TruthConfig",
    "SweepConfig",
    "FaultsConfig",
    "load_scenario",
    "scenario_from_dict",
    "STRATEGIES",
]

#: Compensation strategies known to the loop (the "strategy" slot of the tick),
#: as registered at import (plug-ins registered later are known to validation too).
STRATEGIES: tuple[str, ...] = strategy_names()

_Model = SectionModel


def _ticks(field: str, value: float, dt: float, most: int = MAX_DELAY_TICKS) -> float:
    """``value / dt`` in ticks, refused (naming ``field``) before rounding if out of range.

    Checked before any rounding (``round(inf)`` raises OverflowError); the
    callers check the finer rules (a whole number of ticks).
    """
    ticks = value / dt
    if not math.isfinite(ticks) or ticks > most + 1e-6:
        raise ValueError(
            f"{field} must be at most {most} ticks "
            f"({most * dt:g} s at sample_time_s = {dt:g} s), got {value:g} s"
        )
    return ticks


def _inertia_field(v: Any, name: str) -> tuple[tuple[float, float, float], ...]:
    what = _not_a_number(v)
    if what:
        raise ValueError(f"must be numbers, not {what}")
    arr = np.asarray(v, dtype=np.float64)
    if arr.shape == (3,):
        arr = np.diag(arr)
    try:
        arr = check_inertia(arr, name)
    except ValueError as exc:
        raise ValueError(str(exc).removeprefix(f"{name} ")) from None
    return tuple(tuple(float(x) for x in row) for row in arr)


class BodyConfig(_Model):
    """Rigid-body parameters of one satellite."""

    mass_kg: PosFloat
    inertia_kg_m2: Any = Field(
        description="inertia about the CoM in body axes: 3 principal moments or a 3x3 matrix"
    )

    @field_validator("inertia_kg_m2", mode="before")
    @classmethod
    def _check_inertia(cls, v):
        try:
            return _inertia_field(v, "inertia")
        except (TypeError, ValueError) as exc:
            raise ValueError(str(exc)) from None

    @property
    def inertia(self) -> np.ndarray:
        """The inertia about the CoM, body axes, as a (3, 3) array [kg m^2]."""
        return np.array(self.inertia_kg_m2, dtype=np.float64)


class TargetConfig(BodyConfig):
    """The target satellite (mock-up on the testbed, carries the F/T sensor)."""

    mass_kg: PosFloat = 4000.0
    inertia_kg_m2: Any = (3684.0, 3684.0, 3684.0)
    sensor_position_m: Vec3 = Field(
        (-1.0, 0.0, 0.0), description="sensor origin in the target CoM frame (T_target_com_sensor)"
    )
    sensor_rpy_deg: Vec3 = (0.0, 0.0, 0.0)


class ServicerConfig(BodyConfig):
    """The servicing satellite (rendered by the robot)."""

    mass_kg: PosFloat = 300.0
    inertia_kg_m2: Any = (98.0, 98.0, 98.0)
    tool_position_m: Vec3 = Field(
        (1.5, 0.0, 0.0),
        description="docking tool tip in the servicer CoM frame (T_service_com_tool)",
    )
    tool_rpy_deg: Vec3 = (0.0, 0.0, 0.0)


class InitialConfig(_Model):
    """Initial relative state; the target starts at rest at the inertial origin."""

    tool_position_m: Vec3 = Field(
        (-0.135, 0.0, 0.0), description="tool tip in the sensor frame at t = 0"
    )
    relative_velocity_mps: Vec3 = Field(
        (0.02, 0.0, 0.0), description="tool tip velocity relative to the target, sensor axes"
    )
    servicer_angular_velocity_radps: Vec3 = (0.0, 0.0, 0.0)
    target_angular_velocity_radps: Vec3 = (0.0, 0.0, 0.0)


class ContactConfig(_Model):
    """Contact law (Eq. 23-24) and geometry: two faces across a gap (sensor frame)."""

    model: Literal["virtual_wall", "docking"] = "virtual_wall"
    stiffness_N_per_m: PosFloat = 70_000.0
    damping_Ns_per_m: NonNegFloat = 100.0
    p_max_m: NonNegFloat = Field(0.001, description="full-damping depth of the Step law (Eq. 24)")
    gap_m: PosFloat = 0.050
    center_m: Vec3 = Field((-0.15, 0.0, 0.0), description="centre of the gap in the sensor frame")
    wedge_angle_deg: Annotated[float, Field(ge=0.0, lt=60.0)] = 0.0
    unilateral: bool = True


# Joint speed limits of the KR QUANTEC R2700 data sheet [deg/s] (A1..A6).
_KR_SPEED_DEGPS = (105.0, 101.0, 107.0, 136.0, 129.0, 206.0)


class RobotConfig(_Model):
    """Industrial robot response and the fixed space robot + collision rod."""

    transport_delay_s: NonNegFloat = 0.004
    servo_time_constant_s: NonNegFloat = 0.008
    command_period_s: PosFloat | None = Field(
        None,
        description="the robot takes a new command every this long and holds it in between "
        "(KUKA RSI: 0.004 with IPO_FAST, 0.012 with IPO); default: every sample. A whole "
        "number of samples",
    )
    interpolation: Literal["linear", "hold"] = Field(
        "linear",
        description="the robot's set point between two commands when command_period_s is longer "
        "than a sample: 'linear' ramps to the new command over the period (a robot "
        "controller's fine interpolation), 'hold' steps to it",
    )
    joint_speed_limits_degps: tuple[PosFloat, ...] = _KR_SPEED_DEGPS
    joint_acceleration_limits_degps2: tuple[PosFloat, ...] = tuple(3.0 * v for v in _KR_SPEED_DEGPS)
    flange_to_tool_m: Vec3 = Field(
        (0.0, 0.0, 0.9), description="tool tip in the flange frame (space robot in its fixed pose)"
    )
    flange_to_tool_rpy_deg: Vec3 = Field(
        (0.0, -90.0, 0.0), description="tool axes in the flange frame: default tool x = flange z"
    )
    dh: tuple[tuple[Finite, Finite, Finite, Finite], ...] | None = Field(
        None, description="optional DH table override, rows [a_m, alpha_rad, d_m, theta_offset_rad]"
    )
    home_deg: tuple[Finite, ...] | None = Field(
        None, description="reference joint vector for the initial IK branch [deg]"
    )

    @field_validator("joint_speed_limits_degps", "joint_acceleration_limits_degps2")
    @classmethod
    def _six(cls, v):
        if len(v) != 6:
            raise ValueError(f"needs 6 values (one per joint), got {len(v)}")
        return v

    @field_validator("dh")
    @classmethod
    def _dh_rows(cls, v):
        if v is not None and len(v) != 6:
            raise ValueError(f"needs 6 rows, got {len(v)}")
        return v

    @field_validator("home_deg")
    @classmethod
    def _home6(cls, v):
        if v is not None and len(v) != 6:
            raise ValueError(f"needs 6 values, got {len(v)}")
        return v


class RailConfig(_Model):
    """Linear rail along lab x carrying the robot base."""

    length_m: PosFloat = 12.0
    speed_limit_mps: PosFloat = 1.6
    acceleration_limit_mps2: PosFloat = 1.0
    transport_delay_s: NonNegFloat = 0.004
    time_constant_s: NonNegFloat = 0.008
    mount_position_m: Vec3 = Field(
        (0.0, 0.0, 0.0), description="robot base origin in the lab at rail position 0"
    )
    comfort_reach_m: PosFloat = Field(
        1.7, description="preferred horizontal reach of the wrist centre in front of the carriage"
    )
    band_m: NonNegFloat = Field(
        0.3, description="the rail holds while the reach stays within comfort +- band"
    )


class LabConfig(_Model):
    """Where the target mock-up's sensor sits in the lab."""

    sensor_position_m: Vec3 = (8.0, 0.0, 1.3)
    sensor_rpy_deg: Vec3 = (0.0, 0.0, 0.0)


class SensorConfig(_Model):
    """Six-axis F/T sensor model (see :mod:`spacehil.facility.sensor`)."""

    time_constant_s: NonNegFloat = Field(0.002, description="first-order lag tau_m (Eq. 10)")
    transport_delay_s: NonNegFloat = 0.0
    noise_force_N: NonNegFloat = 0.5
    noise_moment_Nm: NonNegFloat = 0.05
    noise_channel_scale: tuple[
        NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat, NonNegFloat
    ] = Field(
        (1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
        description="multiplies each channel's noise draw (Fx Fy Fz Mx My Mz, sensor frame); "
        "for experiments that switch some channels' noise off while everything set from "
        "noise_force_N (the strategies' noise floors) stays as it is",
    )
    bias_force_N: Vec3 = (0.0, 0.0, 0.0)
    bias_moment_Nm: Vec3 = (0.0, 0.0, 0.0)
    saturation_force_N: PosFloat = 2500.0
    saturation_moment_Nm: PosFloat = 400.0
    quantization_force_N: NonNegFloat = 0.0
    quantization_moment_Nm: NonNegFloat = 0.0


class DetectionConfig(_Model):
    """Contact detection on the measured force magnitude, with hysteresis."""

    force_on_N: PosFloat = 5.0
    force_off_N: PosFloat = 2.0

    @model_validator(mode="after")
    def _hysteresis(self):
        if self.force_off_N >= self.force_on_N:
            raise ValueError(
                f"force_off_N must be < force_on_N, got {self.force_off_N} >= {self.force_on_N}"
            )
        return self


class _CompensationBase(_Model):
    """Parameters of the compensation: the shared blocks' sections and the strategies' own.

    The sections (``lead``, ``identification``, ``passivity``, and one per
    strategy that declares one) come from :mod:`spacehil.compensation`; the
    class is composed from them (:func:`rebuild_compensation_section`).
    """

    zero_wrench_out_of_contact: bool = Field(
        True,
        description="every strategy but 'none' gives the dynamics no wrench out of contact "
        "(sensor noise and bias must not push the satellites between collisions)",
    )


def _compose_compensation() -> type:
    sections = config_sections()
    return create_model(
        "CompensationConfig",
        __base__=_CompensationBase,
        __module__=__name__,
        __doc__=_CompensationBase.__doc__,
        **{name: (klass, klass()) for name, klass in sections.items()},
    )


CompensationConfig = _compose_compensation()


class SafetyConfig(_Model):
    """Safety stop of the test, as on the real testbed (the paper stops diverging runs).

    A run ends (gracefully, with what it computed) when the measured force or
    the rendered port speed exceeds these limits, before the robot is
    commanded further.
    """

    max_force_N: PosFloat = 1500.0
    max_speed_mps: PosFloat = 0.5


class DynamicsConfig(_Model):
    """Integrator of the free-floating dynamics in the loop."""

    integrator: Literal["symplectic_euler", "rk4"] = "symplectic_euler"


class TruthConfig(_Model):
    """Ground-truth integration (scipy ``solve_ivp`` with contact events)."""

    method: Literal["DOP853", "RK45", "Radau", "LSODA"] = "DOP853"
    rtol: Annotated[float, Field(gt=0.0, lt=1e-3)] = 1e-10
    atol: Annotated[float, Field(gt=0.0, lt=1e-3)] = 1e-12


class SweepConfig(_Model):
    """A one-parameter sweep: the scenario is run once per value.

    ``parameter`` is a dotted path into the scenario (e.g.
    ``"servicer.mass_kg"``); every value is validated as a whole scenario at
    load time.
    """

    parameter: str
    values: list[Any] = Field(min_length=1)
    label: str | None = Field(None, description="axis label for tables and figures")


class Scenario(_Model):
    """A whole scenario: both satellites, the testbed, the contact and the run."""

    name: str = "scenario"
    description: str = ""
    duration_s: PosFloat = 20.0
    sample_time_s: Annotated[float, Field(gt=0.0, le=0.1, allow_inf_nan=False)] = 0.001
    strategy: str = "none"
    seed: Annotated[int, Field(ge=0)] = 0
    target: TargetConfig = TargetConfig()
    servicer: ServicerConfig = ServicerConfig()
    initial: InitialConfig = InitialConfig()
    contact: ContactConfig = ContactConfig()
    robot: RobotConfig = RobotConfig()
    rail: RailConfig = RailConfig()
    lab: LabConfig = LabConfig()
    sensor: SensorConfig = SensorConfig()
    detection: DetectionConfig = DetectionConfig()
    safety: SafetyConfig = SafetyConfig()
    compensation: CompensationConfig = CompensationConfig()
    dynamics: DynamicsConfig = DynamicsConfig()
    truth: TruthConfig = TruthConfig()
    sweep: SweepConfig | None = None
    faults: FaultsConfig | None = None

    @field_validator("strategy")
    @classmethod
    def _known_strategy(cls, v):
        known = strategy_names()
        if v not in known:
            raise ValueError(f"not a known strategy (known: {', '.join(known)})")
        return v

    @model_validator(mode="after")
    def _whole(self):
        for field, delay in (
            ("robot.transport_delay_s", self.robot.transport_delay_s),
            ("rail.transport_delay_s", self.rail.transport_delay_s),
            ("sensor.transport_delay_s", self.sensor.transport_delay_s),
        ):
            exact = _ticks(field, delay, self.sample_time_s)
            ticks = round(exact)
            if abs(exact - ticks) > 1e-6:
                raise ValueError(
                    f"{field} must be a whole number of ticks (time is an integer tick), "
                    f"got {delay:g} s at sample_time_s = {self.sample_time_s:g} s"
                )
            if ticks > MAX_DELAY_TICKS:
                raise ValueError(
                    f"{field} must be at most {MAX_DELAY_TICKS} ticks "
                    f"({MAX_DELAY_TICKS * self.sample_time_s:g} s at this sample time), "
                    f"got {delay:g} s = {ticks} ticks"
                )
        cp = self.robot.command_period_s
        if cp is not None:
            ticks = _ticks("robot.command_period_s", cp, self.sample_time_s)
            if abs(ticks - round(ticks)) > 1e-6 or round(ticks) < 1:
                raise ValueError(
                    f"robot.command_period_s must be a whole number (>= 1) of samples, got "
                    f"{cp:g} s at sample_time_s = {self.sample_time_s:g} s"
                )
            if round(ticks) > MAX_DELAY_TICKS:
                raise ValueError(
                    f"robot.command_period_s must be at most {MAX_DELAY_TICKS} samples, got "
                    f"{round(ticks)}"
                )
        for field, lag in (
            ("robot.servo_time_constant_s", self.robot.servo_time_constant_s),
            ("rail.time_constant_s", self.rail.time_constant_s),
            ("sensor.time_constant_s", self.sensor.time_constant_s),
        ):  # the pre-roll and the identifier's settling are counted in multiples of them
            _ticks(field, lag, self.sample_time_s, MAX_LAG_TICKS)
        n = self.duration_s / self.sample_time_s
        if not math.isfinite(n) or n > 2**31:
            raise ValueError(f"duration_s / sample_time_s = {n:.3g} ticks is too many")
        if round(n) < 1:
            raise ValueError(
                f"duration_s = {self.duration_s:g} s is less than one tick "
                f"(sample_time_s = {self.sample_time_s:g} s)"
            )
        ident = getattr(self.compensation, "identification", None)
        for field, value, most in (
            ("sensor_delay_s", getattr(ident, "sensor_delay_s", None), MAX_DELAY_TICKS),
            (
                "sensor_time_constant_s",
                getattr(ident, "sensor_time_constant_s", None),
                MAX_LAG_TICKS,
            ),
        ):
            if value is not None:  # rounded in identification.params
                _ticks(f"compensation.identification.{field}", value, self.sample_time_s, most)
        gap = self.contact.gap_m
        x = self.initial.tool_position_m[0] - self.contact.center_m[0]
        if abs(x) >= 0.5 * gap:
            raise ValueError(
                f"initial.tool_position_m must start the tool inside the gap "
                f"(|x - contact.center_m[0]| < gap_m/2 = {0.5 * gap:g} m), got x = {x:g} m"
            )
        return self

    def expand(self) -> list[tuple[str, Scenario]]:
        """The scenarios of the sweep as ``[(label, scenario), ...]`` (one, unlabelled, if none).

        Each point is the base scenario with the swept field set, ``sweep``
        removed, and ``name`` suffixed with the value.
        """
        if self.sweep is None:
            return [("", self)]
        out = []
        for value in self.sweep.values:
            label = f"{self.sweep.parameter}={value}"
            data = self.model_dump()
            data["sweep"] = None
            data["name"] = f"{self.name}_{value}"
            sc = scenario_from_dict(data).with_updates(**{self.sweep.parameter: value})
            out.append((label, sc))
        return out

    @property
    def n_ticks(self) -> int:
        """Number of ticks of the run, ``round(duration / T)`` (time is an integer tick)."""
        return int(round(self.duration_s / self.sample_time_s))

    def with_updates(self, /, **updates: Any) -> Scenario:
        """A validated copy with dotted-path updates, e.g. ``{"robot.transport_delay_s": 0}``."""
        data = self.model_dump()
        for path, value in updates.items():
            node = data
            keys = path.split(".")
            for key in keys[:-1]:
                if key not in node or not isinstance(node[key], dict):
                    raise ConfigError(f"{path}: unknown section {key!r}")
                node = node[key]
            if keys[-1] not in node:
                raise ConfigError(f"{path}: unknown field {keys[-1]!r}")
            node[keys[-1]] = value
        return scenario_from_dict(data)


def rebuild_compensation_section() -> None:
    """Compose ``[compensation]`` anew from the registered sections (after a plug-in).

    Not real-time code; :func:`spacehil.compensation.register_strategy` calls it.
    """
    global CompensationConfig
    CompensationConfig = _compose_compensation()
    Scenario.model_fields["compensation"] = FieldInfo.from_annotated_attribute(
        CompensationConfig, CompensationConfig()
    )
    Scenario.model_rebuild(force=True)


def _format_error(err: dict, source: str) -> str:
    loc = ".".join(str(p) for p in err.get("loc", ())) or "(scenario)"
    kind = err.get("type", "")
    value = err.get("input")
    if kind == "extra_forbidden":
        return f"{source}{loc}: unknown field (check the spelling; see spacehil.config)"
    msg = err.get("msg", "invalid").removeprefix("Value error, ")
    msg = msg.replace("Input should be greater than or equal to", "must be >=")
    msg = msg.replace("Input should be greater than", "must be >")
    msg = msg.replace("Input should be less than or equal to", "must be <=")
    msg = msg.replace("Input should be less than", "must be <")
    if kind in ("missing",):
        return f"{source}{loc}: required field is missing"
    if isinstance(value, dict):
        return f"{source}{loc}: {msg}"
    return f"{source}{loc}: {msg}, got {value!r}"


def scenario_from_dict(data: dict, source: str = "") -> Scenario:
    """Validate a scenario given as a dict (e.g. parsed TOML).

    Raises
    ------
    ConfigError
        One line per problem, each naming the field, the rule and the value.
    """
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        prefix = f"{source}: " if source else ""
        lines = [_format_error(e, prefix) for e in _merge_length_errors(exc.errors())]
        raise ConfigError("\n".join(lines)) from None


def _merge_length_errors(errors: list[dict]) -> list[dict]:
    """A vector of the wrong length as one error naming the length expected.

    pydantic reports a short tuple as one ``missing`` error per absent item
    (``loc`` ending in its index) and a long one as ``too_long``; both become
    ``expected N values`` (the value follows, as in every error).
    """
    out: list[dict] = []
    short: dict[tuple, dict] = {}
    for e in errors:
        loc = tuple(e.get("loc", ()))
        if e.get("type") == "missing" and loc and isinstance(loc[-1], int):
            merged = short.get(loc[:-1])
            if merged is None:
                merged = short[loc[:-1]] = {"loc": loc[:-1], "input": e.get("input"), "n": 0}
                out.append(merged)
            merged["n"] = max(merged["n"], loc[-1] + 1)
            merged["msg"] = f"expected {merged['n']} values"
            continue
        if e.get("type") == "too_long" and "max_length" in e.get("ctx", {}):
            e = dict(e, msg=f"expected {e['ctx']['max_length']} values")
        out.append(e)
    return out


def read_toml(path: str | Path, what: str = "scenario file") -> dict:
    """Read a TOML file, or a ConfigError naming it and the reason.

    Parameters
    ----------
    path : str or Path
    what : str
        What the file is, for the messages (``"scenario file"``, ``"sweep file"``).

    Returns
    -------
    dict

    Raises
    ------
    ConfigError
        ``{what} not found``, ``... is a folder``, ``not UTF-8 text`` or
        ``not valid TOML`` (with the parser's line and column).
    """
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: is a folder, not a {what}")
    if not p.is_file():
        raise ConfigError(f"{what} not found: {p}")
    try:
        return tomllib.loads(p.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.start}): not a {what}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot be read: {exc.strerror or exc}") from None


def load_scenario(path: str | Path, /, **updates: Any) -> Scenario:
    """Load and validate a TOML scenario file; optional dotted-path ``updates``.

    A sweep is validated point by point here, so a bad value fails at load
    time, naming the swept field and the value.
    """
    if not isinstance(path, str | Path):
        raise ConfigError(
            f"path: expected the path of a TOML scenario file, got {type(path).__name__}"
            + (" (a Scenario needs no loading: sc.with_updates(...))" if isinstance(path, Scenario)
               else "")
        )  # fmt: skip
    p = Path(path)
    data = read_toml(p)
    sc = scenario_from_dict(data, source=str(p))
    if updates:
        sc = sc.with_updates(**updates)
    if sc.sweep is not None:
        for value in sc.sweep.values:
            try:
                sc.with_updates(sweep=None, **{sc.sweep.parameter: value})
            except ConfigError as exc:
                raise ConfigError(f"{p}: sweep {sc.sweep.parameter} = {value!r}: {exc}") from None
    return sc


def as_scenario(scenario) -> Scenario:
    """A :class:`Scenario` as given, or loaded from a TOML file's path.

    Raises
    ------
    spacehil.errors.ConfigError
        For anything else (``scenario: expected ...``), or a file that does
        not load (:func:`spacehil.config.load_scenario`).
    """
    if isinstance(scenario, Scenario):
        return scenario
    if isinstance(scenario, str | Path):
        return load_scenario(scenario)
    raise ConfigError(
        f"scenario: expected a Scenario or the path of a TOML file, got {type(scenario).__name__} "
        "(a dict: spacehil.config.scenario_from_dict)"
    )


def deg(v) -> np.ndarray:
    """Degrees -> radians as a float64 array."""
    return np.asarray(v, dtype=np.float64) * (math.pi / 180.0)
