"""Compiled (numba) kernels of the controller tick, and the switch between kernels.

The numpy code of :class:`~fj_control.core.joint_controller.JointController` is the
reference; :func:`controller_tick` is the same arithmetic, written per joint as scalar
operations in the same order (the same products, sums in the order of numpy's loops;
numba compiles without ``fastmath``, so no reassociation and no fused multiply-add), so
the results agree to the last bit (the tests hold them to 1e-9 rad on the sec. 4.1 grid).

Which kernel runs: the ``kernel`` argument of the classes that offer one (``'numba'`` or
``'numpy'``), else the environment variable ``FJ_KERNEL``, else ``'numba'`` when numba
imports and ``'numpy'`` otherwise. Compiled code is cached on disk (``cache=True``), so
only the first process after an edit pays the compile time.
"""
from __future__ import annotations

import importlib.util
import os

import numpy as np

KERNELS = ('numba', 'numpy')

#: numba is a pinned dependency; without it everything runs on the numpy path. It is
#: imported only when a compiled kernel is first used (its import costs ~0.5 s).
HAVE_NUMBA = importlib.util.find_spec('numba') is not None


def choose_kernel(kernel: str | None = None) -> str:
    """The kernel to use: ``kernel`` if given, else ``$FJ_KERNEL``, else the fastest present.

    Raises ValueError for an unknown name, and for ``'numba'`` when numba is missing.
    """
    name = kernel if kernel is not None else os.environ.get('FJ_KERNEL', '').strip().lower()
    if not name:
        return 'numba' if HAVE_NUMBA else 'numpy'
    if name not in KERNELS:
        raise ValueError(f'kernel must be one of {KERNELS}, got {name!r}')
    if name == 'numba' and not HAVE_NUMBA:
        raise ValueError("kernel 'numba' asked for, but numba is not installed")
    return name


# Column offsets of the design buffer of ``joint_controller._Derived`` (DESIGN_FIELDS
# order: phi 25, gamma 5, obs_gain 5, k 5, then one column each); checked by the tests.
PHI, GAMMA, OBS_GAIN, K = 0, 25, 30, 35
R, STIFFNESS, INERTIA, DAMPING, MOTOR_INERTIA, MOTOR_DAMPING, SPRING_DAMPING = range(40, 47)
FEEDFORWARD, DISTURBANCE, SLOPE, MODIFICATION, ROBUST_GAIN, LIMIT = range(47, 53)
DESIGN_WIDTH = 53


_tick = None


def controller_tick_function():
    """``_numba_kernels.controller_tick``, imported on first use."""
    global _tick
    if _tick is None:
        from ._numba_kernels import controller_tick
        _tick = controller_tick
    return _tick


_warm = False


def warm_up() -> None:
    """Load (or compile) the controller tick for the argument types a tick usually has, so
    that the first real tick does not pay it (once per process; a no-op without numba)."""
    global _warm
    if _warm or not HAVE_NUMBA:
        return
    controller_tick = controller_tick_function()
    n = 1
    buf = np.zeros((n, DESIGN_WIDTH))
    buf[:, [R, STIFFNESS]] = 1.0
    arrays = lambda: (np.zeros((n, 5)), np.zeros(n), np.zeros(n), np.zeros(n))   # noqa: E731
    z = np.zeros(n)
    for jerk, offset in ((0.0, 0.0), (z, 0.0), (z, z)):
        x_hat, torque, pending, iota = arrays()
        controller_tick(buf, 1e-3, 0, x_hat, torque, pending, iota, z, np.zeros(n),
                        np.zeros(n), np.zeros(n, dtype=bool), z, z, z, z, jerk, offset,
                        np.empty(n))
    _warm = True


def kernel_argument(value):
    """``value`` as the compiled kernels take it (a float or a 1-D float64 array), or None
    when it is neither scalar nor 1-D (the caller then takes the numpy path)."""
    kind = type(value)
    if kind is float or kind is int or kind is np.float64:
        return value
    if kind is np.ndarray and value.dtype == np.float64:
        if value.ndim == 1:
            return value
        return float(value) if value.ndim == 0 else None
    value = np.asarray(value, dtype=float)
    if value.ndim == 0:
        return float(value)
    return value if value.ndim == 1 else None
