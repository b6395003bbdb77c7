"""The compensation chain, compiled once for every strategy (the paper's Fig. 9).

::

    F_mea --(Eq. 10 lead)--> F_s --(Eq. 16-22 identification)--> c_d
          --(Eq. 8-9, 11-13 observer/controller)--> F_a
          --(Eq. 14-15)--> F_comp = F_s + F_a,  M_comp = M_s + r x F_a

The active blocks are chosen by flags of the strategy (``Model.comp_*``), so
all strategies share one compiled tick. Real-time safe, called every tick.
"""

from __future__ import annotations

from .._jit import kernel
from ..math3d import cross
from .identification import identify_step
from .lead import lead_compensate
from .passivity import passivity_step

__all__ = ["compensate"]


@kernel
def compensate(m, d, p_act, v_act, p_des, v_des, in_contact, contact_started):
    """Run the strategy's blocks on this tick's measured wrench ``d.w_valid``.

    Writes the lead-compensated wrench ``d.w_lead`` and the compensated wrench
    ``d.w_comp`` (the dynamics' input); returns the damping handed to the
    controller (projected ``>= 0``, 0 without identification).
    """
    if m.comp_lead:
        lead_compensate(d.w_valid, d.lead_prev, d.lead_lp, m.lead_gain, m.lead_beta, d.w_lead)
    else:
        for j in range(6):
            d.w_lead[j] = d.w_valid[j]
    F_s = (d.w_lead[0], d.w_lead[1], d.w_lead[2])
    c_used = 0.0
    if m.comp_ident:
        # the identifier lags the kinematics like the sensor lags the force,
        # so it takes the measured force itself (no lead, no amplified noise)
        identify_step(
            (d.w_valid[0], d.w_valid[1], d.w_valid[2]),
            p_act,
            v_act,
            in_contact,
            contact_started,
            d.id_X,
            d.id_P,
            d.id_s,
            d.id_zi,
            d.id_buf,
            m.id_lag,
            m.id_ip,
            m.id_X0,
            m.id_P0,
            m.id_Q,
            m.id_len,
            d.id_dbuf,
            m.id_delay_len,
        )
        c = d.id_X[1]
        if c > m.id_c_max:
            c = m.id_c_max
        if not c > 0.0:  # negative (or NaN) damping never reaches the controller
            c = 0.0
        c_used = c
    Fa = (0.0, 0.0, 0.0)
    if m.comp_po:
        Fa = passivity_step(
            F_s,
            v_des,
            c_used,
            in_contact,
            contact_started,
            m.po_split,
            m.po_interval,
            m.dt,
            m.pc_v_eps,
            m.pc_share_min,
            m.pc_F_max,
            m.pc_ratio,
            d.po,
        )
    Ma = cross(p_des, Fa)
    if m.comp_gate and not in_contact:
        # out of contact the dynamics gets no wrench: sensor noise and bias
        # must not push the free-floating satellites between collisions
        for j in range(6):
            d.w_comp[j] = 0.0
        return c_used
    for j in range(3):
        d.w_comp[j] = d.w_lead[j] + Fa[j]
        d.w_comp[3 + j] = d.w_lead[3 + j] + Ma[j]
    return c_used
