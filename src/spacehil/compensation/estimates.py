"""Config fields shared by the strategies that need estimates of the rig.

A strategy never reads the facility (:mod:`spacehil.boundary`): what it must know of the rig
it is told in its own config section, with datasheet-like defaults (4 ms
robot transport delay, 8 ms servo lag, 2 ms sensor lag, a 50 N/mm stiffness
prior), and the tests run it with those estimates wrong. These two mixins
declare the fields once for every strategy that takes them.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ..schema import SectionModel

__all__ = ["Delay", "Stiffness", "LagEstimates", "StiffnessEstimate"]

Delay = Annotated[float, Field(ge=0.0, le=0.5, allow_inf_nan=False)]
Stiffness = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class LagEstimates(SectionModel):
    """Estimates of the rig's delays and lags (never the rig's true values)."""

    transport_delay_s: Delay = Field(0.004, description="robot transport delay estimate")
    servo_time_constant_s: Delay = Field(0.008, description="robot servo lag estimate")
    sensor_time_constant_s: Delay = Field(0.002, description="F/T sensor lag estimate")


class StiffnessEstimate(SectionModel):
    """Where the contact stiffness estimate comes from: identified online or a prior."""

    stiffness: Literal["identified", "prior"] = Field(
        "identified", description="k^: identified online (Eq. 22) or the prior below"
    )
    stiffness_prior_N_per_m: Stiffness = Field(50_000.0, description="stiffness prior (50 N/mm)")
    max_stiffness_N_per_m: Stiffness = Field(1e6, description="bound of the identified stiffness")
