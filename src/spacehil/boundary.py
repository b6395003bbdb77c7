"""The hardware boundary: the only traffic between the facility and the controller.

ros2_control's ``read -> update -> write``: every sample the facility (the
simulated one in :mod:`spacehil.facility`, or a real robot and F/T sensor
behind a driver) fills a :data:`Measurement`; the controller
(:func:`spacehil.controller.controller_tick`) reads it and its own state, and
fills a :data:`Command`, which the facility executes. The controller never
sees anything else of the facility: not its true tool pose, delays, lags,
stiffness or damping.

Status bits of :data:`Measurement` (``status``): :data:`ROBOT_VALID` (the
joint and rail positions are this sample's), :data:`RATES_VALID` (the robot
reported joint rates: ``qd`` holds them; without it the controller
differentiates ``q``), :data:`SENSOR_VALID` (``wrench`` is this sample's).
Ages count the ticks since each channel last delivered (0: this tick).
"""

from __future__ import annotations

from .fields import f8, i8, record_class

__all__ = [
    "MEASUREMENT_FIELDS",
    "COMMAND_FIELDS",
    "Measurement",
    "Command",
    "ROBOT_VALID",
    "RATES_VALID",
    "SENSOR_VALID",
    "ALL_VALID",
    "N_AXES",
]

#: robot axes: six arm joints [rad], then the rail [m]
N_AXES = 7

ROBOT_VALID = 1
RATES_VALID = 2
SENSOR_VALID = 4
ALL_VALID = ROBOT_VALID | RATES_VALID | SENSOR_VALID

MEASUREMENT_FIELDS = (
    i8("tick", (), "tick", "the sample this measurement belongs to"),
    f8("q", N_AXES, "rad | m", "joint angles A1..A6 (DH convention) [rad] and rail position [m]"),
    f8("qd", N_AXES, "rad/s | m/s", "their rates, where the robot reports them (RATES_VALID)"),
    f8("wrench", 6, "N | N m", "F/T sensor wrench: what the servicer exerts on the target, "
       "sensor frame, about the sensor origin (Fx, Fy, Fz, Mx, My, Mz)"),
    i8("robot_age", (), "tick", "ticks since the robot's last reading (0: this tick)"),
    i8("sensor_age", (), "tick", "ticks since the sensor's last reading (0: this tick)"),
    i8("status", (), "flag", "bit set: ROBOT_VALID | RATES_VALID | SENSOR_VALID"),
)  # fmt: skip

COMMAND_FIELDS = (
    i8("tick", (), "tick", "the sample that computed it (the pose is for tick + 1)"),
    f8("q", N_AXES, "rad | m", "joint targets A1..A6 [rad] and rail target [m]"),
    i8("stop", (), "flag", "1: safe stop, hold the last pose (RSI Stop)"),
    i8("reason", (), "code", "spacehil.status code of the stop (0 while running)"),
)

Measurement = record_class(
    "Measurement",
    MEASUREMENT_FIELDS,
    "What the controller reads each sample: robot joints and rail, sensor wrench.",
)
Command = record_class(
    "Command",
    COMMAND_FIELDS,
    "What the controller writes each sample: joint and rail targets, stop flag.",
)
