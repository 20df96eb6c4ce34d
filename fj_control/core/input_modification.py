"""The input modification ``theta_f = theta_fm + r theta_fr`` (Eqs. 5-8, 14, 19).

With the observer's link estimates ``th_L``, ``w_L`` and the link reference
``(th_d, w_d, a_d)``::

    e        = th_L - th_d
    w_r      = w_d - lambda e                       (7)
    a_r      = a_d - lambda (w_L - w_d)
    s        = w_L - w_r                            (6)
    th_fm    = (r/K^) (J^_L a_r + B^_L w_r) + r th_L (8)   (estimates, as in (8); (19) drops a hat)
    th_fr    = -k s,   k = (D^T D)^{-1} B2^T P      (14)
    th_f     = th_fm + r th_fr                      (5)  [motor rad]

All inputs are arrays of shape (N,) (one entry per joint); so are the outputs.
"""
from __future__ import annotations


def modified_reference(link_angle, link_velocity, ref_position, ref_velocity, ref_acceleration,
                       gear_ratio, stiffness, link_inertia, link_damping, slope, robust_gain):
    """Return ``(theta_f, s)``: the modified motor reference [motor rad] and the sliding state s."""
    error = link_angle - ref_position
    w_r = ref_velocity - slope * error
    a_r = ref_acceleration - slope * (link_velocity - ref_velocity)
    s = link_velocity - w_r
    theta_fm = gear_ratio * ((link_inertia * a_r + link_damping * w_r) / stiffness + link_angle)
    theta_f = theta_fm - gear_ratio * robust_gain * s
    return theta_f, s
