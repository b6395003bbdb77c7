"""How the real robot and rail follow their commands (the simulated facility's step 1).

Robot and rail response (the paper gives none): a transport delay of
``d`` ticks (ring buffer of commands), then per axis a first-order servo lag
with time constant ``tau``, limited in speed and acceleration::

    u[k]     = c[k - 1 - d]                  (command computed at tick k-1-d)
    q*       = q[k-1] + a (u[k] - q[k-1]),   a = 1 - exp(-T / tau)
    qd[k]    = clip((q* - q[k-1]) / T, qd[k-1] -+ qdd_max T, -+ qd_max)
    q[k]     = q[k-1] + qd[k] T

Axes 0..5 are the arm joints [rad], axis 6 the rail [m]. The command
computed at tick ``k`` is the pose for time ``(k+1) T``, so with ``d = 0`` and
``tau = 0`` the robot is exactly where the dynamics model says, with no delay
at all. Real-time safe.
"""

from __future__ import annotations

from .._jit import kernel

__all__ = ["servo_response", "N_AXES", "RAIL_AXIS"]

N_AXES = 7
RAIL_AXIS = 6


@kernel
def servo_response(q, qd, u, alpha, qd_max, qdd_max, dt):
    """Advance every axis one tick toward its delayed command ``u`` (in place).

    Parameters
    ----------
    q, qd : (7,) arrays
        Axis positions [rad, m] and rates (updated).
    u : 7-sequence
        The delayed commands.
    alpha : (7,) array
        Servo lag coefficients ``1 - exp(-T / tau)``.
    qd_max, qdd_max : (7,) arrays
        Speed and acceleration limits.
    dt : float
        Sample time [s].

    Returns
    -------
    int
        The number of axes whose speed or acceleration limit was active this
        tick (counted by the facility; a limit is the robot's physics, not a
        clamp of the command).
    """
    n_sat = 0
    inv_dt = 1.0 / dt
    for j in range(q.shape[0]):
        target = q[j] + alpha[j] * (u[j] - q[j])
        v = (target - q[j]) * inv_dt
        lo = qd[j] - qdd_max[j] * dt
        hi = qd[j] + qdd_max[j] * dt
        if -qd_max[j] > lo:
            lo = -qd_max[j]
        if qd_max[j] < hi:
            hi = qd_max[j]
        if v < lo:
            v = lo
            n_sat += 1
        elif v > hi:
            v = hi
            n_sat += 1
        q[j] += v * dt
        qd[j] = v
    return n_sat
