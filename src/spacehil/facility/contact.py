"""Contact models: the virtual wall (Eq. 23-24) and the rod-in-frame docking mechanism.

Both are sets of planar faces seen by a point (the servicer's docking tool
tip, the contact point ``O_p``), with a spring and the paper's Step damping law.
The geometry lives in the sensor frame ``S`` (target side). A face ``f`` is a
row of the float64 array ``faces`` (``FACE_SIZE`` columns):

=====  ==========================  ==============================================
col    name                        meaning
=====  ==========================  ==============================================
0:3    ``c_S``                     a point on the face [m], sensor frame
3:6    ``n_S``                     unit normal pointing *out of* the face, into
                                   the free space where the tip moves
6      ``stiffness_N_per_m``       ``k_g``
7      ``damping_Ns_per_m``        ``c_g``
8      ``p_max_m``                 depth of full damping of the Step law;
                                   0 gives a constant (linear) dashpot
9      ``unilateral``              1: the normal force never pulls (clamped at 0)
=====  ==========================  ==============================================

Penetration ``p = -(x_tip - c) . n`` (> 0 inside the face), rate
``dp/dt = -v_tip . n``. Normal force (Eq. 23 with Eq. 24)::

    f_n = k p + Step(p, 0, 0, p_max, c) dp/dt      for p > 0, else 0

The force on the servicer's tip is ``+f_n n``; the sensor wrench (servicer ON
target, :mod:`spacehil.dynamics`) is ``F_s = -f_n n`` and its moment about the sensor origin is
``M_s = x_tip x F_s`` (the tip is the contact point; Eq. 14 uses the same arm).

The virtual wall of the paper's Section 4.1 is two parallel faces facing each
other (front and rear, default 50 mm apart). The docking mechanism of Section
4.2 is the rod tip between the front and rear inner faces of the collision
frame (gap default 40 mm), whose wedge-shaped faces may tilt their normals by
a configurable angle about the sensor z axis; its stiffness and damping are
unknown to every controller.

The kernels are real-time safe (no allocation) and are the one implementation
of the contact law: the facility model, the ground truth and the tests all call
them.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import kernel
from ..math3d import cross, dot, sub

__all__ = [
    "FACE_SIZE",
    "step_damping",
    "normal_force",
    "contact_wrench",
    "penetration",
    "two_faces",
]

FACE_SIZE = 10


@kernel
def step_damping(p, p_max, c):
    """Step damping law of Eq. 24 [N s/m].

    ``0`` for ``p <= 0``; ``c (p/p_max)^2 (3 - 2 p/p_max)`` for
    ``0 < p < p_max``; ``c`` for ``p >= p_max``. ``p_max = 0`` means a constant
    dashpot ``c`` for every ``p > 0``.
    """
    if p <= 0.0:
        return 0.0
    if p >= p_max:
        return c
    s = p / p_max
    return c * s * s * (3.0 - 2.0 * s)


@kernel
def normal_force(p, p_dot, k, c, p_max, unilateral):
    """Normal contact force of Eq. 23 [N] at penetration ``p`` [m], rate ``p_dot`` [m/s].

    Zero out of contact (``p <= 0``). With ``unilateral`` the force is clamped at
    zero (a contact pushes, never pulls).
    """
    if p <= 0.0:
        return 0.0
    f = k * p + step_damping(p, p_max, c) * p_dot
    if unilateral and f < 0.0:
        return 0.0
    return f


@kernel
def penetration(faces, x_S):
    """Largest penetration [m] over the faces and its face index (-1 if no face).

    Negative values are the distance to the nearest face (free flight).
    """
    best = -math.inf
    idx = -1
    for f in range(faces.shape[0]):
        n = (faces[f, 3], faces[f, 4], faces[f, 5])
        p = -dot(sub(x_S, (faces[f, 0], faces[f, 1], faces[f, 2])), n)
        if p > best:
            best = p
            idx = f
    return best, idx


@kernel
def contact_wrench(faces, x_S, v_S):
    """Sensor wrench of the contact for a tip at ``x_S`` moving at ``v_S``.

    Parameters
    ----------
    faces : (n, FACE_SIZE) float64 array
        Contact faces (module docstring).
    x_S, v_S : 3-tuples
        Tip (contact point) position [m] and velocity [m/s] relative to the
        target, sensor frame.

    Returns
    -------
    F_S, M_S : 3-tuples
        Wrench of the servicer ON the target [N], [N m], about the sensor
        origin, sensor axes.
    p_max : float
        Largest penetration over the faces [m] (negative: free distance).
    """
    Fx = Fy = Fz = 0.0
    pen = -math.inf
    for f in range(faces.shape[0]):
        n = (faces[f, 3], faces[f, 4], faces[f, 5])
        p = -dot(sub(x_S, (faces[f, 0], faces[f, 1], faces[f, 2])), n)
        if p > pen:
            pen = p
        if p > 0.0:
            p_dot = -dot(v_S, n)
            fn = normal_force(p, p_dot, faces[f, 6], faces[f, 7], faces[f, 8], faces[f, 9] > 0.5)
            Fx -= fn * n[0]
            Fy -= fn * n[1]
            Fz -= fn * n[2]
    F = (Fx, Fy, Fz)
    return F, cross(x_S, F), pen


def two_faces(
    center_S,
    gap_m: float,
    stiffness_N_per_m: float,
    damping_Ns_per_m: float,
    p_max_m: float,
    tilt_rad: float = 0.0,
    unilateral: bool = True,
) -> np.ndarray:
    """Front and rear faces facing each other across a gap (set-up, not real-time).

    The approach direction is sensor +x: the front face lies at
    ``center + gap/2 x`` with outward normal ``-x``, the rear face at
    ``center - gap/2 x`` with normal ``+x``. ``tilt_rad`` rotates both normals
    about sensor z (wedge-shaped faces), giving a lateral force component.
    """
    c = np.asarray(center_S, dtype=np.float64)
    ct, st = math.cos(tilt_rad), math.sin(tilt_rad)
    faces = np.zeros((2, FACE_SIZE))
    faces[0, 0:3] = c + np.array([0.5 * gap_m, 0.0, 0.0])
    faces[0, 3:6] = [-ct, st, 0.0]
    faces[1, 0:3] = c - np.array([0.5 * gap_m, 0.0, 0.0])
    faces[1, 3:6] = [ct, st, 0.0]
    faces[:, 6] = stiffness_N_per_m
    faces[:, 7] = damping_Ns_per_m
    faces[:, 8] = p_max_m
    faces[:, 9] = 1.0 if unilateral else 0.0
    return faces
