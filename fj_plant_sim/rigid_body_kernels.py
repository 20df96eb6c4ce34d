"""Compiled (numba) rigid-body dynamics of a chain of revolute joints, and the coupled
plant's whole period and closed loop on it.

pinocchio is the reference; these kernels run the same algorithms (R. Featherstone, *Rigid
Body Dynamics Algorithms*, 2008, ch. 5 and 7) over arrays taken once from the
``pinocchio.Model`` (:func:`chain_arrays`), in the joint (local) frames, spatial vectors
angular first ``(w, v)``:

* ``X_i(q_i) = rot(E_J) X_T,i``: the motion transform parent -> body ``i``, the joint's
  rotation ``E_J = R(a_i, q_i)^T`` after its fixed placement ``X_T,i`` (pinocchio's
  ``jointPlacements``); ``S_i = (a_i, 0)``; ``I_i`` the body's spatial inertia about its
  joint origin; ``a_0 = -g`` the base's fictitious acceleration.
* :func:`gravity_torque`: RNEA at ``q' = q'' = 0``: ``a_i = X_i a_parent``,
  ``f_i = I_i a_i``, backwards ``tau_i = S_i^T f_i``, ``f_parent += X_i^T f_i``
  (``pinocchio.computeGeneralizedGravity``).
* :func:`aba`: the articulated-body algorithm, ``q'' = M(q)^-1 (tau - C(q, q') q' - g(q))``
  in three O(n) passes (``pinocchio.aba``): velocities and bias accelerations
  ``c_i = v_i x S_i q'_i``; backwards the articulated inertias
  ``I^A_parent += X^T (I^A - U U^T / D) X`` with ``U = I^A S``, ``D = S^T U + armature``,
  ``u = tau - S^T p^A``, and bias forces ``p^A_parent += X^T (p^A + I^a c + U u / D)``;
  forwards ``q''_i = (u_i - U_i^T (X_i a_parent + c_i)) / D_i``.

They agree with pinocchio to rounding (``test/test_rigid_body_kernels.py``: 1e-12 relative
at random states), not to the last bit: the sums run in another order. Everything else of
the plant step (RK4 stages, implicit friction, torque clip) is ``coupled_kernels``, so a
period here is ``CoupledRobotPlant.step`` with ``aba`` compiled (:func:`coupled_step`,
16 ``aba`` at the default 4 substeps, one compiled call per period). :func:`robot_loop`
adds the gravity feedforward (``core.gravity.GravityFeedforward.reference``, the same
formulas) and the controller tick (``_numba_kernels.controller_tick``) for many ticks.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio
from numba import njit

from fj_control.core._numba_kernels import controller_tick
from .coupled_kernels import clip_torque, coupled_finish, coupled_stage

_AXES = {'JointModelRX': (1.0, 0.0, 0.0), 'JointModelRY': (0.0, 1.0, 0.0),
         'JointModelRZ': (0.0, 0.0, 1.0)}


class RigidBodyChain(NamedTuple):
    """The arrays the kernels take (``n`` joints; spatial vectors angular first)."""

    parent: np.ndarray     # (n,) int64: index of the parent body, -1 for the base
    rotation: np.ndarray   # (n, 3, 3): E_T, parent coordinates -> joint frame at q = 0
    translation: np.ndarray  # (n, 3): joint origin in the parent frame
    axis: np.ndarray       # (n, 3): joint axis (unit) in the joint frame
    inertia: np.ndarray    # (n, 6, 6): spatial inertia of body i about its joint origin
    armature: np.ndarray   # (n,): rotor inertia added to D_i (pinocchio's armature)
    base_acceleration: np.ndarray   # (6,): a_0 = -g, (angular, linear)
    planar: np.ndarray     # (n,) int64: k if the axis is e_k and E_T = I (then E is a
    #                        plane rotation, cheaper to apply), else -1


def _skew(p) -> np.ndarray:
    x, y, z = p
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def chain_arrays(model: pinocchio.Model) -> RigidBodyChain:
    """:class:`RigidBodyChain` of ``model``: revolute joints (RX, RY, RZ or unaligned), one
    degree of freedom each, every parent before its child. Raises ValueError otherwise."""
    n = model.njoints - 1
    if model.nq != n or model.nv != n:
        raise ValueError(f'expected {n} one-dof joints, got nq={model.nq}, nv={model.nv}')
    parent = np.empty(n, dtype=np.int64)
    rotation, translation = np.empty((n, 3, 3)), np.empty((n, 3))
    inertia = np.zeros((n, 6, 6))
    axis = np.empty((n, 3))
    for i in range(n):
        joint = model.joints[i + 1]
        kind = joint.shortname()
        if kind in _AXES:
            axis[i] = _AXES[kind]
        elif kind == 'JointModelRevoluteUnaligned':
            axis[i] = np.asarray(joint.extract().axis, dtype=float)
        else:
            raise ValueError(f'joint {model.names[i + 1]!r} is {kind}, not revolute')
        parent[i] = model.parents[i + 1] - 1
        if parent[i] >= i:
            raise ValueError('joints must come after their parents')
        m = model.jointPlacements[i + 1]
        rotation[i] = m.rotation.T
        translation[i] = m.translation
        body = model.inertias[i + 1]
        cx = _skew(body.lever)
        inertia[i, :3, :3] = body.inertia - body.mass * cx @ cx
        inertia[i, :3, 3:] = body.mass * cx
        inertia[i, 3:, :3] = -body.mass * cx
        inertia[i, 3:, 3:] = body.mass * np.eye(3)
    base = np.zeros(6)
    base[:3] = -np.asarray(model.gravity.angular, dtype=float)
    base[3:] = -np.asarray(model.gravity.linear, dtype=float)
    planar = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        unit = np.flatnonzero(axis[i] == 1.0)
        if (np.count_nonzero(axis[i]) == 1 and unit.size == 1
                and np.array_equal(rotation[i], np.eye(3))):
            planar[i] = unit[0]
    return RigidBodyChain(parent, rotation, translation, axis, inertia,
                          np.asarray(model.armature, dtype=float).copy(), base, planar)


# The kernels index whole arrays (``a[i, k]``) rather than taking row views (``a[i]``), and
# the small helpers are inlined into ``aba`` and ``gravity_torque`` (``inline='always'``):
# a view or a call costs reference counts on its arrays, more than the arithmetic here
# (``aba`` 1.7 us -> 1.25 us). Work arrays have a row per body, ``i + 1`` for joint ``i``;
# row 0 is the base.

@njit(cache=True, inline='always')
def _rotation(rotation, axis, i, q, k, es):
    """``es[i+1] = E_J E_T,i``, ``E_J = R(a, q)^T = c I - s [a]x + (1 - c) a a^T``: body
    ``i``'s rotation, parent coordinates -> body coordinates. ``k >= 0`` (``a = e_k``,
    ``E_T = I``): the plane rotation itself, its zeros and one exact."""
    c, s = math.cos(q), math.sin(q)
    b = i + 1
    if k >= 0:
        i1, i2 = (k + 1) % 3, (k + 2) % 3
        for r in range(3):
            for col in range(3):
                es[b, r, col] = 0.0
        es[b, k, k] = 1.0
        es[b, i1, i1] = c
        es[b, i2, i2] = c
        es[b, i1, i2] = s
        es[b, i2, i1] = -s
        return
    ax, ay, az = axis[i, 0], axis[i, 1], axis[i, 2]
    t = 1.0 - c
    e00, e01, e02 = c + t * ax * ax, s * az + t * ax * ay, -s * ay + t * ax * az
    e10, e11, e12 = -s * az + t * ay * ax, c + t * ay * ay, s * ax + t * ay * az
    e20, e21, e22 = s * ay + t * az * ax, -s * ax + t * az * ay, c + t * az * az
    for col in range(3):
        p0, p1, p2 = rotation[i, 0, col], rotation[i, 1, col], rotation[i, 2, col]
        es[b, 0, col] = e00 * p0 + e01 * p1 + e02 * p2
        es[b, 1, col] = e10 * p0 + e11 * p1 + e12 * p2
        es[b, 2, col] = e20 * p0 + e21 * p1 + e22 * p2


@njit(cache=True, inline='always')
def _motion(es, translation, i, m, src, out):
    """``out[i+1] = X_i m[src]``, ``X = rot(E) xlt(r)``: ``(E w, E (v - r x w))``."""
    b = i + 1
    r0, r1, r2 = translation[i, 0], translation[i, 1], translation[i, 2]
    w0, w1, w2 = m[src, 0], m[src, 1], m[src, 2]
    t0 = m[src, 3] - (r1 * w2 - r2 * w1)
    t1 = m[src, 4] - (r2 * w0 - r0 * w2)
    t2 = m[src, 5] - (r0 * w1 - r1 * w0)
    for k in range(3):
        e0, e1, e2 = es[b, k, 0], es[b, k, 1], es[b, k, 2]
        out[b, k] = e0 * w0 + e1 * w1 + e2 * w2
        out[b, 3 + k] = e0 * t0 + e1 * t1 + e2 * t2


@njit(cache=True, inline='always')
def _force_back(es, translation, i, f, out, dst):
    """``out[dst] += X_i^T f[i+1]``: ``(E^T n + r x E^T f_l, E^T f_l)``."""
    b = i + 1
    n0 = es[b, 0, 0] * f[b, 0] + es[b, 1, 0] * f[b, 1] + es[b, 2, 0] * f[b, 2]
    n1 = es[b, 0, 1] * f[b, 0] + es[b, 1, 1] * f[b, 1] + es[b, 2, 1] * f[b, 2]
    n2 = es[b, 0, 2] * f[b, 0] + es[b, 1, 2] * f[b, 1] + es[b, 2, 2] * f[b, 2]
    l0 = es[b, 0, 0] * f[b, 3] + es[b, 1, 0] * f[b, 4] + es[b, 2, 0] * f[b, 5]
    l1 = es[b, 0, 1] * f[b, 3] + es[b, 1, 1] * f[b, 4] + es[b, 2, 1] * f[b, 5]
    l2 = es[b, 0, 2] * f[b, 3] + es[b, 1, 2] * f[b, 4] + es[b, 2, 2] * f[b, 5]
    r0, r1, r2 = translation[i, 0], translation[i, 1], translation[i, 2]
    out[dst, 0] += n0 + (r1 * l2 - r2 * l1)
    out[dst, 1] += n1 + (r2 * l0 - r0 * l2)
    out[dst, 2] += n2 + (r0 * l1 - r1 * l0)
    out[dst, 3] += l0
    out[dst, 4] += l1
    out[dst, 5] += l2


@njit(cache=True, inline='always')
def _congruence(ia, b, o1, o2, es, t):
    """``t[3 + o1 + a, o2 + c] = (E^T B E)[a, c]`` for the block ``B`` of ``ia[b]`` at
    ``(o1, o2)`` (``E = es[b]``); ``t[0:3, 0:3]`` is scratch."""
    for a in range(3):
        b0, b1, b2 = ia[b, o1 + a, o2], ia[b, o1 + a, o2 + 1], ia[b, o1 + a, o2 + 2]
        t[a, 0] = b0 * es[b, 0, 0] + b1 * es[b, 1, 0] + b2 * es[b, 2, 0]
        t[a, 1] = b0 * es[b, 0, 1] + b1 * es[b, 1, 1] + b2 * es[b, 2, 1]
        t[a, 2] = b0 * es[b, 0, 2] + b1 * es[b, 1, 2] + b2 * es[b, 2, 2]
    for c in range(3):
        c0, c1, c2 = t[0, c], t[1, c], t[2, c]
        t[3 + o1, o2 + c] = es[b, 0, 0] * c0 + es[b, 1, 0] * c1 + es[b, 2, 0] * c2
        t[4 + o1, o2 + c] = es[b, 0, 1] * c0 + es[b, 1, 1] * c1 + es[b, 2, 1] * c2
        t[5 + o1, o2 + c] = es[b, 0, 2] * c0 + es[b, 1, 2] * c1 + es[b, 2, 2] * c2


@njit(cache=True, inline='always')
def _plane_congruence(ia, b, o1, o2, k, es, t):
    """:func:`_congruence` for ``E`` a rotation in the plane ``(i1, i2) = (k+1, k+2) mod 3``
    (``E[i1, i1] = E[i2, i2] = c``, ``E[i1, i2] = -E[i2, i1] = s``, ``E[k, k] = 1``):
    columns ``(c x - s y, s x + c y)`` of ``B E``, then the same on the rows."""
    i1, i2 = (k + 1) % 3, (k + 2) % 3
    c, s = es[b, i1, i1], es[b, i1, i2]
    for a in range(3):
        for col in range(3):
            t[a, col] = ia[b, o1 + a, o2 + col]
        x, y = t[a, i1], t[a, i2]
        t[a, i1] = c * x - s * y
        t[a, i2] = s * x + c * y
    for col in range(3):
        x, y = t[i1, col], t[i2, col]
        t[3 + o1 + k, o2 + col] = t[k, col]
        t[3 + o1 + i1, o2 + col] = c * x - s * y
        t[3 + o1 + i2, o2 + col] = s * x + c * y


@njit(cache=True, inline='always')
def _inertia_back(es, translation, i, ia, dst, t, k=-1):
    """``ia[dst] += X_i^T ia[i+1] X_i`` for a symmetric ``[[A, H], [H^T, M]]``: rotated,
    ``rot(E)^T ia rot(E)`` (blockwise ``E^T B E``), then shifted by ``r``
    (``R = [r]x``): ``A' = A - H R - (H R)^T - R M R``, ``H' = H - (M R)^T``, ``M' = M``.
    Work ``t`` (9, 6): rows 3-5 the rotated ``A, H``, rows 6-8 cols 3-5 the rotated
    ``M``, rows 0-2 scratch. ``k >= 0``: ``E`` is a plane rotation about ``e_k``."""
    b = i + 1
    if k >= 0:
        _plane_congruence(ia, b, 0, 0, k, es, t)
        _plane_congruence(ia, b, 0, 3, k, es, t)
        _plane_congruence(ia, b, 3, 3, k, es, t)
    else:
        _congruence(ia, b, 0, 0, es, t)
        _congruence(ia, b, 0, 3, es, t)
        _congruence(ia, b, 3, 3, es, t)
    x, y, z = translation[i, 0], translation[i, 1], translation[i, 2]
    # M R; columns of R: (0, z, -y), (-z, 0, x), (y, -x, 0)
    for a in range(3):
        m0, m1, m2 = t[6 + a, 3], t[6 + a, 4], t[6 + a, 5]
        t[a, 0] = m1 * z - m2 * y
        t[a, 1] = m2 * x - m0 * z
        t[a, 2] = m0 * y - m1 * x
    for a in range(3):
        for c in range(3):
            ia[dst, 3 + a, 3 + c] += t[6 + a, 3 + c]
            h = t[3 + a, 3 + c] - t[c, a]               # H' = H - (M R)^T
            ia[dst, a, 3 + c] += h
            ia[dst, 3 + c, a] += h
    # R M R = R (M R), rows of R: (0, -z, y), (z, 0, -x), (-y, x, 0); then H R
    for c in range(3):
        m0, m1, m2 = t[0, c], t[1, c], t[2, c]
        t[0, 3 + c] = -z * m1 + y * m2
        t[1, 3 + c] = z * m0 - x * m2
        t[2, 3 + c] = -y * m0 + x * m1
    for a in range(3):
        h0, h1, h2 = t[3 + a, 3], t[3 + a, 4], t[3 + a, 5]
        t[a, 0] = h1 * z - h2 * y
        t[a, 1] = h2 * x - h0 * z
        t[a, 2] = h0 * y - h1 * x
    for a in range(3):
        for c in range(3):
            ia[dst, a, c] += t[3 + a, c] - t[a, c] - t[c, a] - t[a, 3 + c]


@njit(cache=True, inline='always')
def _inertia_times(inertia, i, m, src, out, dst):
    """``out[dst] = inertia[i] m[src]`` (6x6 times 6)."""
    for r in range(6):
        s = 0.0
        for k in range(6):
            s += inertia[i, r, k] * m[src, k]
        out[dst, r] = s


@njit(cache=True)
def gravity_torque(parent, rotation, translation, axis, inertia, armature, base_acceleration,
                   planar, q, out, es, acc, force):
    """``out = g(q)``, RNEA at zero velocity and acceleration. Work arrays: ``es``
    (n + 1, 3, 3), ``acc`` and ``force`` (n + 1, 6)."""
    n = q.shape[0]
    for k in range(6):
        acc[0, k] = base_acceleration[k]
    for i in range(n):
        _rotation(rotation, axis, i, q[i], planar[i], es)
        _motion(es, translation, i, acc, parent[i] + 1, acc)
        _inertia_times(inertia, i, acc, i + 1, force, i + 1)
    for i in range(n - 1, -1, -1):
        b = i + 1
        out[i] = axis[i, 0] * force[b, 0] + axis[i, 1] * force[b, 1] + axis[i, 2] * force[b, 2]
        if parent[i] >= 0:
            _force_back(es, translation, i, force, force, parent[i] + 1)


@njit(cache=True)
def make_work(n):
    """The work arrays of :func:`aba` for ``n`` joints (row 0 the base, ``i + 1`` joint
    ``i``): ``es`` (n + 1, 3, 3), ``vel``, ``bias`` (n + 1, 6), ``ia`` (n + 1, 6, 6),
    ``pa``, ``u_vec`` (n + 1, 6), ``d``, ``u`` (n,), ``acc`` (n + 1, 6), ``tmp`` (9, 6)."""
    m = n + 1
    return (np.empty((m, 3, 3)), np.zeros((m, 6)), np.empty((m, 6)), np.empty((m, 6, 6)),
            np.empty((m, 6)), np.empty((m, 6)), np.empty(n), np.empty(n), np.empty((m, 6)),
            np.empty((9, 6)))


@njit(cache=True)
def aba(parent, rotation, translation, axis, inertia, armature, base_acceleration, planar,
        q, qd, tau, qdd, es, vel, bias, ia, pa, u_vec, d, u, acc, tmp):
    """``qdd = M(q)^-1 (tau - C(q, qd) qd - g(q))``, the articulated-body algorithm (module
    docstring). Work arrays as :func:`make_work`."""
    n = q.shape[0]
    for k in range(6):
        vel[0, k] = 0.0
        acc[0, k] = base_acceleration[k]
    # pass 1: rotations, velocities, bias accelerations c = v x S qd, bias forces v x* I v
    for i in range(n):
        b = i + 1
        _rotation(rotation, axis, i, q[i], planar[i], es)
        _motion(es, translation, i, vel, parent[i] + 1, vel)
        w0, w1, w2 = axis[i, 0] * qd[i], axis[i, 1] * qd[i], axis[i, 2] * qd[i]
        vel[b, 0] += w0
        vel[b, 1] += w1
        vel[b, 2] += w2
        v0, v1, v2 = vel[b, 0], vel[b, 1], vel[b, 2]
        v3, v4, v5 = vel[b, 3], vel[b, 4], vel[b, 5]
        bias[b, 0] = v1 * w2 - v2 * w1           # (w x wJ, vl x wJ)
        bias[b, 1] = v2 * w0 - v0 * w2
        bias[b, 2] = v0 * w1 - v1 * w0
        bias[b, 3] = v4 * w2 - v5 * w1
        bias[b, 4] = v5 * w0 - v3 * w2
        bias[b, 5] = v3 * w1 - v4 * w0
        for k in range(6):
            for m in range(6):
                ia[b, k, m] = inertia[i, k, m]
        _inertia_times(inertia, i, vel, b, u_vec, b)    # momentum h, in u_vec for now
        h0, h1, h2 = u_vec[b, 0], u_vec[b, 1], u_vec[b, 2]
        h3, h4, h5 = u_vec[b, 3], u_vec[b, 4], u_vec[b, 5]
        pa[b, 0] = v1 * h2 - v2 * h1 + v4 * h5 - v5 * h4    # v x* h = (w x hn + vl x hf,
        pa[b, 1] = v2 * h0 - v0 * h2 + v5 * h3 - v3 * h5    #           w x hf)
        pa[b, 2] = v0 * h1 - v1 * h0 + v3 * h4 - v4 * h3
        pa[b, 3] = v1 * h5 - v2 * h4
        pa[b, 4] = v2 * h3 - v0 * h5
        pa[b, 5] = v0 * h4 - v1 * h3
    # pass 2: articulated inertias and bias forces, leaves to root
    for i in range(n - 1, -1, -1):
        b = i + 1
        ax0, ax1, ax2 = axis[i, 0], axis[i, 1], axis[i, 2]
        for k in range(6):
            u_vec[b, k] = ia[b, k, 0] * ax0 + ia[b, k, 1] * ax1 + ia[b, k, 2] * ax2
        d[i] = ax0 * u_vec[b, 0] + ax1 * u_vec[b, 1] + ax2 * u_vec[b, 2] + armature[i]
        u[i] = tau[i] - (ax0 * pa[b, 0] + ax1 * pa[b, 1] + ax2 * pa[b, 2])
        if parent[i] < 0:
            continue
        inv_d = 1.0 / d[i]
        ud = u[i] * inv_d
        for k in range(6):
            for m in range(k, 6):
                value = ia[b, k, m] - u_vec[b, k] * u_vec[b, m] * inv_d
                ia[b, k, m] = value
                ia[b, m, k] = value
        for k in range(6):
            s = 0.0
            for m in range(6):
                s += ia[b, k, m] * bias[b, m]
            pa[b, k] += s + u_vec[b, k] * ud
        _inertia_back(es, translation, i, ia, parent[i] + 1, tmp, planar[i])
        _force_back(es, translation, i, pa, pa, parent[i] + 1)
    # pass 3: accelerations, root to leaves
    for i in range(n):
        b = i + 1
        _motion(es, translation, i, acc, parent[i] + 1, acc)
        s = 0.0
        for k in range(6):
            acc[b, k] += bias[b, k]
            s += u_vec[b, k] * acc[b, k]
        qdd[i] = (u[i] - s) / d[i]
        acc[b, 0] += axis[i, 0] * qdd[i]
        acc[b, 1] += axis[i, 1] * qdd[i]
        acc[b, 2] += axis[i, 2] * qdd[i]


@njit(cache=True)
def coupled_step(state, torque, applied, period, substeps, coupling, limit, k, r, ds, bl, bm,
                 jm, jl, friction, parent, rotation, translation, axis, inertia, armature,
                 base_acceleration, planar, deriv, stage_state, link_torque, work):
    """One period of ``CoupledRobotPlant.step`` in place on ``state`` (4, N): torque clip
    into ``applied``, ``substeps`` RK4 steps (``coupled_stage``, then :func:`aba`, or
    ``link_torque / jl`` without coupling, per stage; ``coupled_finish``). ``work`` is
    :func:`make_work`'s tuple; ``deriv`` (4, 4, N), ``stage_state`` (4, N),
    ``link_torque`` (N,) are work arrays too."""
    es, vel, bias, ia, pa, u_vec, d, u, acc, tmp = work
    clip_torque(torque, limit, applied)
    h = period / substeps
    n = state.shape[1]
    for _ in range(substeps):
        for stage in range(4):
            c = 0.0 if stage == 0 else (h if stage == 3 else 0.5 * h)
            coupled_stage(state, deriv, stage, c, applied, k, r, ds, bl, bm, jm, stage_state,
                          link_torque)
            if coupling:
                aba(parent, rotation, translation, axis, inertia, armature, base_acceleration,
                    planar, stage_state[2], stage_state[3], link_torque, deriv[stage, 3],
                    es, vel, bias, ia, pa, u_vec, d, u, acc, tmp)
            else:
                for i in range(n):
                    deriv[stage, 3, i] = link_torque[i] / jl[i]
        coupled_finish(state, deriv, h, jm, friction)


@njit(cache=True)
def gravity_reference(parent, rotation, translation, axis, inertia, armature,
                      base_acceleration, planar, per_r, per_k, taus, two_h, h_sq, two_h3,
                      q, v, a, j, torque, position, velocity, acceleration, jerk, g, w, qs,
                      es, acc, force):
    """``GravityFeedforward.reference(q, v, a, j)`` into ``torque, position, velocity,
    acceleration, jerk`` (N,): ``g = g(q)``, ``w_0 = g per_k``; at rest the shift ``w_0``
    alone, else ``w(tau) = g(q + v tau + a tau^2/2 + j tau^3/6) per_k`` at the four
    ``taus`` rows ``(tau, tau^2/2, tau^3/6)`` for ``h, -h, 2h, -2h`` and the central
    differences ``v + (w_1 - w_-1)/2h``, ``a + (w_1 - 2 w_0 + w_-1)/h^2``,
    ``j + (w_2 - 2 w_1 + 2 w_-1 - w_-2)/2h^3`` (``two_h``, ``h_sq``, ``two_h3``).
    Work: ``g`` (N,), ``w`` (4, N), ``qs`` (N,), and :func:`gravity_torque`'s."""
    n = q.shape[0]
    gravity_torque(parent, rotation, translation, axis, inertia, armature, base_acceleration,
                   planar, q, g, es, acc, force)
    moving = False
    for i in range(n):
        if v[i] != 0.0 or a[i] != 0.0 or j[i] != 0.0:
            moving = True
    for i in range(n):
        torque[i] = g[i] * per_r[i]
        position[i] = q[i] + g[i] * per_k[i]
    if not moving:
        for i in range(n):
            velocity[i] = v[i]
            acceleration[i] = 0.0
            jerk[i] = 0.0
        return
    for m in range(4):
        t1, t2, t3 = taus[m, 0], taus[m, 1], taus[m, 2]
        for i in range(n):
            qs[i] = q[i] + v[i] * t1 + a[i] * t2 + j[i] * t3
        gravity_torque(parent, rotation, translation, axis, inertia, armature,
                       base_acceleration, planar, qs, w[m], es, acc, force)
        for i in range(n):
            w[m, i] = w[m, i] * per_k[i]
    for i in range(n):
        w0 = g[i] * per_k[i]
        wp1, wm1, wp2, wm2 = w[0, i], w[1, i], w[2, i], w[3, i]
        velocity[i] = v[i] + (wp1 - wm1) / two_h
        acceleration[i] = a[i] + (wp1 - 2.0 * w0 + wm1) / h_sq
        jerk[i] = j[i] + (wp2 - 2.0 * wp1 + 2.0 * wm1 - wm2) / two_h3


@njit(cache=True)
def robot_loop(buf, ctrl_period, delay, x_hat, ctrl_torque, pending, iota, theta_m0, theta_f,
               s, fault, ff_chain, ff_per_r, ff_per_k, taus, two_h, h_sq, two_h3,
               position, velocity, acceleration, jerk, state, period, substeps, coupling,
               limit, k, r, ds, bl, bm, jm, jl, friction, quantise, step_size, chain,
               link, motor, applied):
    """``steps`` ticks of gravity feedforward, controller and coupled plant, as the loop ::

        for t in range(steps):
            g = feedforward.reference(position[t], velocity[t], acceleration[t], jerk[t])
            tau = ctrl.step(plant.measured_motor_angle, g.position, g.velocity,
                            g.acceleration, g.jerk, torque_offset=g.torque)
            plant.step(tau)
            link[t], motor[t] = plant.link_angle, plant.motor_angle
            applied[t] = plant.applied_torque

    ``chain`` and ``ff_chain`` are the plant's and the feedforward's
    :class:`RigidBodyChain` (as tuples); the states are updated in place."""
    n = state.shape[1]
    f_parent, f_rot, f_trans, f_axis, f_inertia, f_arm, f_base, f_planar = ff_chain
    parent, rotation, translation, axis, inertia, armature, base, planar = chain
    y = np.empty(n)
    tau = np.empty(n)
    g_t, g_p, g_v = np.empty(n), np.empty(n), np.empty(n)
    g_a, g_j = np.empty(n), np.empty(n)
    g0, w, qs = np.empty(n), np.empty((4, n)), np.empty(n)
    es, acc, force = np.empty((n + 1, 3, 3)), np.empty((n + 1, 6)), np.empty((n + 1, 6))
    deriv, stage_state, link_torque = np.empty((4, 4, n)), np.empty((4, n)), np.empty(n)
    work = make_work(n)
    for t in range(position.shape[0]):
        gravity_reference(f_parent, f_rot, f_trans, f_axis, f_inertia, f_arm, f_base,
                          f_planar, ff_per_r, ff_per_k, taus, two_h, h_sq, two_h3, position[t],
                          velocity[t], acceleration[t], jerk[t], g_t, g_p, g_v, g_a, g_j,
                          g0, w, qs, es, acc, force)
        for i in range(n):
            y[i] = math.floor(state[0, i] / step_size[i]) * step_size[i] if quantise \
                else state[0, i]
        controller_tick(buf, ctrl_period, delay, x_hat, ctrl_torque, pending, iota, theta_m0,
                        theta_f, s, fault, y, g_p, g_v, g_a, g_j, g_t, tau)
        coupled_step(state, tau, applied[t], period, substeps, coupling, limit, k, r, ds, bl,
                     bm, jm, jl, friction, parent, rotation, translation, axis, inertia,
                     armature, base, planar, deriv, stage_state, link_torque, work)
        for i in range(n):
            link[t, i] = state[2, i]
            motor[t, i] = state[0, i]

