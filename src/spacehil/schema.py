"""Building blocks of the scenario schema, shared by every config section.

:class:`SectionModel` is the pydantic base of every section (unknown fields
forbidden, frozen, defaults validated, booleans refused where a number is
expected); the annotated float types carry the common rules. The scenario
itself is composed in :mod:`spacehil.config`; compensation blocks and
strategies declare their own sections with these (:mod:`spacehil.compensation`).
"""

from __future__ import annotations

import typing
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

__all__ = ["SectionModel", "PosFloat", "NonNegFloat", "Finite", "Vec3"]

PosFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
#: a 3-vector of finite numbers (a NaN in a position or a velocity would reach the dynamics)
Vec3 = tuple[Finite, Finite, Finite]


def _numeric(annotation: Any) -> bool:
    """True if ``annotation`` expects a number (float or int), and never a bool or a string."""
    seen: set[int] = set()
    found = [False, False]  # [number, bool or str]

    def walk(t: Any) -> None:
        if id(t) in seen:
            return
        seen.add(id(t))
        if t is bool or t is str:
            found[1] = True
        elif t is float or t is int:
            found[0] = True
        if typing.get_origin(t) is typing.Literal:
            return
        for a in typing.get_args(t):
            walk(a)

    walk(annotation)
    return found[0] and not found[1]


def _not_a_number(v: Any) -> str | None:
    """``"a boolean"`` or ``"a string"`` if ``v`` is one or a (nested) list or tuple holds one."""
    if v is True or v is False:
        return "a boolean"
    if type(v) is str:
        return "a string"
    if type(v) is list or type(v) is tuple:
        for x in v:
            if x is True or x is False or type(x) is str:
                return _not_a_number(x)
            if type(x) is list or type(x) is tuple:
                what = _not_a_number(x)
                if what:
                    return what
    return None


class SectionModel(BaseModel):
    """Base of every scenario section: unknown fields forbidden, frozen, defaults validated.

    A boolean (``mass_kg = true``) or a string (``mass_kg = "300"``) is
    refused where the field expects a number, instead of pydantic's lax
    reading of it as 1 or 0, or as the number the string spells. The check is
    one model-level validator per section (a per-field one cost a Python call
    for every field of every section: a third of a scenario's validation),
    and its error carries the field's location as pydantic's own do.
    """

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)

    @model_validator(mode="before")
    @classmethod
    def _numbers_only(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        errors = []
        for name in _numeric_fields(cls):
            what = _not_a_number(data[name]) if name in data else None
            if what:
                error = PydanticCustomError(
                    "not_a_number", "must be a number, not {what}", {"what": what}
                )
                errors.append(InitErrorDetails(type=error, loc=(name,), input=data[name]))
        if errors:
            raise ValidationError.from_exception_data(cls.__name__, errors)
        return data


_NUMERIC: dict[type, tuple[str, ...]] = {}


def _numeric_fields(cls: type[BaseModel]) -> tuple[str, ...]:
    """The names of ``cls``'s fields that expect a number (cached per class)."""
    names = _NUMERIC.get(cls)
    if names is None:
        names = tuple(n for n, f in cls.model_fields.items() if _numeric(f.annotation))
        _NUMERIC[cls] = names
    return names
