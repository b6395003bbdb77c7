"""The sweep file: a base scenario, the axes to vary, how to sample them, fixed overrides.

A sweep file is TOML::

    name = "stability_map"                 # optional (default: the file's stem)
    base = "virtual_wall.toml"             # the scenario every point starts from
    truth = true                           # also compare each run with the ground truth

    [axes]                                 # any scenario field (dotted path), strategy, seed
    "robot.transport_delay_s" = { from = 0.0, to = 0.05, num = 26 }
    "contact.stiffness_N_per_m" = { values = [2e4, 7e4, 2e5], log = true }
    strategy = ["none", "tdpa", "paper"]
    seed = { range = 3 }                   # 0, 1, 2 (optional: start = 10)

    [sampling]                             # optional
    method = "grid"                        # "grid" (default), "random" or "latin"
    n = 200                                # random / latin: number of samples
    seed = 0                               # random / latin: the sampler's seed

    [set]                                  # fixed overrides of every point
    duration_s = 20.0
    "sensor.noise_force_N" = 0.0           # or as a nested table: [set.sensor]

Axis forms:

* ``{ from, to, num }``: ``num`` values from ``from`` to ``to`` inclusive,
  evenly spaced (``log = true``: geometrically); ``{ from, to, step }``:
  ``from, from + step, ...`` up to ``to``;
* ``{ values = [...] }`` or a plain list: exactly those values;
* ``{ range = n }``: the integers ``start .. start + n - 1``.

``log = true`` also draws the axis log-scaled on the maps. With ``random`` or
``latin`` sampling the ``{ from, to }`` axes are sampled (uniformly, or
log-uniformly with ``log``; rounded to a multiple of ``step`` when given, e.g.
a delay to whole ticks) and every listed axis (values, lists, ranges) is
crossed with the samples, so each sample is run with every strategy and seed.

``base`` is resolved against the sweep file's folder, then against the
current directory. Every value of every axis and the ``[set]`` overrides are
validated against the base scenario when the file is loaded: a bad file fails
with a :class:`~spacehil.errors.ConfigError` naming the field (``axes.X``,
``set``, ``sampling.n``, ...), before anything runs. A combination of valid
values that is invalid together is reported per run (status ``"invalid"``).

Not real-time code.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, ValidationError, field_validator

from ..errors import ConfigError
from ..schema import SectionModel

__all__ = [
    "SweepSpec",
    "SamplingConfig",
    "RangeAxis",
    "ValuesAxis",
    "IntRangeAxis",
    "Axis",
    "load_sweep",
    "flatten_set",
    "clean_value",
]

#: Scenario fields that are not sweep axes (they name or describe a point).
_NOT_AXES = frozenset({"name", "description", "sweep"})


class RangeAxis(SectionModel):
    """An axis over an interval: ``num`` values or a ``step`` (grid), or samples (random, latin).

    ``from`` is spelled ``from`` in the file (``from_`` in Python).
    """

    from_: float = Field(alias="from", allow_inf_nan=False)
    to: float = Field(allow_inf_nan=False)
    num: int | None = Field(None, ge=2, le=100_000)
    step: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    log: bool = False

    model_config = {**SectionModel.model_config, "populate_by_name": True}

    def grid(self) -> list[float]:
        """Return the grid values, ``from`` to ``to`` inclusive (clean floats).

        Returns
        -------
        list of float
        """
        a, b = self.from_, self.to
        if self.num is not None:
            n = self.num
            if self.log:
                la, lb = math.log(a), math.log(b)
                return [clean_value(math.exp(la + (lb - la) * i / (n - 1))) for i in range(n)]
            return [clean_value(a + (b - a) * i / (n - 1)) for i in range(n)]
        n = int(math.floor((b - a) / self.step * (1.0 + 1e-12))) + 1
        return [clean_value(a + i * self.step) for i in range(n)]

    def sample(self, u: float) -> float:
        """Map a uniform number ``u`` in [0, 1) into the interval (log-uniform with ``log``).

        Parameters
        ----------
        u : float
            A uniform number in [0, 1).

        Returns
        -------
        float
            Rounded to a multiple of ``step`` (from ``from``) when one is given.
        """
        a, b = self.from_, self.to
        if self.log:
            x = math.exp(math.log(a) + (math.log(b) - math.log(a)) * u)
        else:
            x = a + (b - a) * u
        if self.step is not None:
            x = a + round((x - a) / self.step) * self.step
            x = min(max(x, a), b)
        return clean_value(x)


class ValuesAxis(SectionModel):
    """An axis over listed values (numbers, strings, booleans)."""

    values: list[Any] = Field(min_length=1)
    log: bool = False

    def grid(self) -> list[Any]:
        """Return the values (floats cleaned, see :func:`clean_value`).

        Returns
        -------
        list
        """
        return [clean_value(v) for v in self.values]


class IntRangeAxis(SectionModel):
    """An axis over the integers ``start .. start + range - 1`` (seeds)."""

    range: int = Field(ge=1, le=1_000_000)
    start: int = 0
    log: bool = False

    def grid(self) -> list[int]:
        """Return the integers.

        Returns
        -------
        list of int
        """
        return list(range(self.start, self.start + self.range))


Axis = RangeAxis | ValuesAxis | IntRangeAxis


class SamplingConfig(SectionModel):
    """How the axes are sampled: the full grid, random samples or a Latin hypercube."""

    method: Literal["grid", "random", "latin"] = "grid"
    n: int | None = Field(None, ge=1, le=10_000_000)
    seed: int = Field(0, ge=0)


class SweepSpec(SectionModel):
    """A validated sweep file (the module docstring shows the format).

    ``base_scenario`` is the base scenario with ``[set]`` applied (a
    :class:`~spacehil.config.Scenario`); ``source`` the file it came from.
    """

    name: str = "sweep"
    description: str = ""
    base: str
    truth: bool = True
    axes: dict[str, Any] = Field(min_length=1)
    sampling: SamplingConfig = SamplingConfig()
    set: dict[str, Any] = Field(default_factory=dict)
    batch_size: int | None = Field(None, ge=1, le=10_000)

    model_config = {**SectionModel.model_config, "arbitrary_types_allowed": True}

    @field_validator("axes")
    @classmethod
    def _axes(cls, v):
        out = {}
        for name, raw in v.items():
            out[name] = _parse_axis(name, raw)
        return out

    # filled in by load_sweep (not part of the file)
    _base_scenario: Any = None
    _source: str = ""

    @property
    def base_scenario(self):
        """The base scenario with ``[set]`` applied (validated)."""
        return self._base_scenario

    @property
    def source(self) -> str:
        """Where the sweep came from (a path, or ``"<dict>"``)."""
        return self._source

    def axis_names(self) -> list[str]:
        """Return the axis names, in the file's order.

        Returns
        -------
        list of str
        """
        return list(self.axes)

    def fingerprint(self) -> str:
        """Return a hash of what every point shares: the base scenario with ``[set]``, ``truth``.

        Two sweeps with the same fingerprint may share a results folder: a
        point's results depend only on this and the point's axis values.

        Returns
        -------
        str
            16 hexadecimal digits.
        """
        data = {"base": self.base_scenario.model_dump(mode="json"), "truth": self.truth}
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha1(text.encode()).hexdigest()[:16]

    def describe(self) -> dict:
        """Return the sweep as plain JSON data (for ``sweep.json``).

        Returns
        -------
        dict
        """
        return {
            "name": self.name,
            "description": self.description,
            "source": self.source,
            "base": self.base,
            "truth": self.truth,
            "axes": {
                name: {"kind": type(ax).__name__, "log": ax.log, **_axis_json(ax)}
                for name, ax in self.axes.items()
            },
            "sampling": self.sampling.model_dump(mode="json"),
            "set": dict(self.set),
            "base_scenario": self.base_scenario.model_dump(mode="json"),
        }


def _axis_json(ax) -> dict:
    if isinstance(ax, RangeAxis):
        return {"from": ax.from_, "to": ax.to, "num": ax.num, "step": ax.step}
    if isinstance(ax, IntRangeAxis):
        return {"range": ax.range, "start": ax.start}
    return {"values": ax.grid()}


def clean_value(v: Any) -> Any:
    """Round a float to 12 significant digits (``0.006000000000000001`` -> ``0.006``).

    Grid values computed in floating point then read, print and hash as
    written. Other values are returned as they are (a bool stays a bool).

    Parameters
    ----------
    v : Any
        An axis value.

    Returns
    -------
    Any
    """
    if isinstance(v, float) and math.isfinite(v):
        return float(f"{v:.12g}")
    return v


def _parse_axis(name: str, raw: Any):
    if isinstance(raw, list):
        raw = {"values": raw}
    if not isinstance(raw, dict):
        raise ValueError(
            f"axis {name!r}: expected {{ from, to, num }}, {{ values = [...] }}, a list or "
            f"{{ range = n }}, got {raw!r} (a fixed value belongs in [set])"
        )
    if "from" in raw or "to" in raw:
        klass = RangeAxis
    elif "values" in raw:
        klass = ValuesAxis
    elif "range" in raw:
        klass = IntRangeAxis
    else:
        raise ValueError(
            f"axis {name!r}: expected {{ from, to, num }}, {{ values = [...] }}, a list or "
            f"{{ range = n }}, got the keys {sorted(raw)}"
        )
    try:
        return klass.model_validate(raw)
    except ValidationError as exc:
        raise ValueError(
            "; ".join(_format_error(e, f"axis {name!r}") for e in exc.errors())
        ) from None


def _format_error(err: dict, prefix: str) -> str:
    loc = ".".join(str(p) for p in err.get("loc", ()))
    where = f"{prefix}.{loc}" if loc else prefix
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        return f"{where}: unknown field"
    if kind == "missing":
        return f"{where}: required field is missing"
    msg = err.get("msg", "invalid").removeprefix("Value error, ")
    msg = msg.replace("Input should be greater than or equal to", "must be >=")
    msg = msg.replace("Input should be greater than", "must be >")
    msg = msg.replace("Input should be less than or equal to", "must be <=")
    return f"{where}: {msg}, got {err.get('input')!r}"


def flatten_set(data: dict, prefix: str = "") -> dict[str, Any]:
    """Flatten nested ``[set]`` tables into dotted paths (``{"a": {"b": 1}}`` -> ``{"a.b": 1}``).

    Parameters
    ----------
    data : dict
        The ``[set]`` table.
    prefix : str
        The dotted path above it.

    Returns
    -------
    dict
    """
    out: dict[str, Any] = {}
    for key, value in data.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_set(value, f"{path}."))
        else:
            out[path] = value
    return out


def _resolve_base(base: str, folder: Path | None) -> Path:
    p = Path(base)
    if p.is_absolute():
        return p
    candidates = ([folder / p] if folder is not None else []) + [Path.cwd() / p]
    for c in candidates:
        if c.is_file():
            return c
    return candidates[0]


def load_sweep(source: str | Path | dict | SweepSpec) -> SweepSpec:
    """Load and validate a sweep: a TOML file, a dict of the same content, or a spec.

    Parameters
    ----------
    source : path, dict or SweepSpec
        A sweep file (module docstring), its content as a dict (``base``
        then resolved against the current directory), or an already
        validated spec (returned as it is).

    Returns
    -------
    SweepSpec
        With :attr:`SweepSpec.base_scenario` set.

    Raises
    ------
    ConfigError
        Naming the field: ``base``, ``set``, ``axes.NAME``, ``sampling.n``, ...
    """
    from ..compensation import strategy_names
    from ..config import load_scenario, read_toml

    if isinstance(source, SweepSpec):
        return source
    folder = None
    if isinstance(source, dict):
        data, where = dict(source), "<dict>"
    elif isinstance(source, str | Path):
        path = Path(source)
        where = str(path)
        data = read_toml(path, "sweep file")
        folder = path.parent
        data.setdefault("name", path.stem)
    else:
        raise ConfigError(
            f"sweep: expected a SweepSpec, a dict or the path of a TOML file, got "
            f"{type(source).__name__}"
        )
    pre = f"{where}: "
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        lines = []
        for e in exc.errors():
            loc = ".".join(str(p) for p in e.get("loc", ()))
            if e.get("type") == "value_error" and loc == "axes":
                lines.append(pre + "axes: " + e["msg"].removeprefix("Value error, "))
            else:
                lines.append(pre + _format_error(e, "").lstrip("."))
        raise ConfigError("\n".join(lines)) from None

    base_path = _resolve_base(spec.base, folder)
    try:
        base = load_scenario(base_path)
    except ConfigError as exc:
        raise ConfigError(f"{pre}base = {spec.base!r}: {exc}") from None
    if base.sweep is not None:
        raise ConfigError(
            f"{pre}base = {spec.base!r}: the base scenario has a [sweep] "
            f"({base.sweep.parameter}); put it in [axes] instead"
        )
    sets = flatten_set(spec.set)
    for name in spec.axes:
        if name in _NOT_AXES:
            raise ConfigError(f"{pre}axes.{name}: not a sweep axis (it names the scenario)")
        if name in sets:
            raise ConfigError(f"{pre}axes.{name}: also given in [set]; pick one")
    try:
        base = base.with_updates(**sets) if sets else base
    except ConfigError as exc:
        raise ConfigError(f"{pre}set: {exc}") from None

    known = strategy_names()
    for name, ax in spec.axes.items():
        if isinstance(ax, RangeAxis):
            _check_range(pre, name, ax, spec.sampling.method)
            values = ax.grid() if spec.sampling.method == "grid" else [ax.from_, ax.to]
        else:
            values = ax.grid()
        if name == "strategy":
            bad = [v for v in values if v not in known]
            if bad:
                raise ConfigError(
                    f"{pre}axes.strategy: unknown {', '.join(map(repr, bad))}; "
                    f"known: {', '.join(known)}"
                )
            continue
        if len(set(map(repr, values))) != len(values):
            raise ConfigError(f"{pre}axes.{name}: repeated values in {values!r}")
        for v in values:
            try:
                base.with_updates(**{name: v})
            except ConfigError as exc:
                raise ConfigError(f"{pre}axes.{name} = {v!r}: {exc}") from None

    s = spec.sampling
    if s.method == "grid" and s.n is not None:
        raise ConfigError(f"{pre}sampling.n: only for method = 'random' or 'latin'")
    if s.method != "grid":
        if s.n is None:
            raise ConfigError(f"{pre}sampling.n: required for method = {s.method!r}")
        if not any(isinstance(ax, RangeAxis) for ax in spec.axes.values()):
            raise ConfigError(
                f"{pre}sampling.method = {s.method!r}: needs at least one "
                "{ from, to } axis to sample (the listed axes are crossed with the samples)"
            )
    spec._base_scenario = base
    spec._source = where
    return spec


def _check_range(pre: str, name: str, ax: RangeAxis, method: str) -> None:
    if not ax.to > ax.from_:
        raise ConfigError(f"{pre}axes.{name}.to: must be > from = {ax.from_!r}, got {ax.to!r}")
    if ax.log and ax.from_ <= 0.0:
        raise ConfigError(f"{pre}axes.{name}.from: must be > 0 with log = true, got {ax.from_!r}")
    if method == "grid":
        if (ax.num is None) == (ax.step is None):
            raise ConfigError(f"{pre}axes.{name}: give exactly one of num and step for a grid")
        if ax.step is not None and ax.log:
            raise ConfigError(f"{pre}axes.{name}.step: not with log = true (use num)")
        if ax.step is not None and (ax.to - ax.from_) / ax.step > 100_000:
            raise ConfigError(
                f"{pre}axes.{name}.step: {ax.step!r} gives more than 100000 values from "
                f"{ax.from_!r} to {ax.to!r} (the most an axis may have, as with num)"
            )
