"""Compiled (numba) kernels of the controller tick, and the switch between kernels.

The numpy code of :class:`~fj_control.core.joint_controller.JointController` is the
reference; :func:`controller_tick` is the same arithmetic, written per joint as scalar
operations in the same order (the same products, sums in the order of numpy's loops;
numba compiles without ``fastmath``, so no reassociation and no fused multiply-add), so
the results agree to the last bit (the tests hold them to 1e-9 rad on the sec. 4.1 grid).

Which kernel runs: the ``kernel`` argument of the classes that offer one (``'numba'`` or
``'numpy'``), else the environment variable ``FJ_KERNEL``, else ``'numba'`` when numba
imports and ``'numpy'`` otherwise. Compiled code is cached on disk (``cache=True``), so
only the first process after an edit (or a fresh install) pays the compile time, and it
pays it in a background thread (:class:`BackgroundLoad`): until the kernel is ready the
numpy path runs, with the same numbers.
"""
from __future__ import annotations

import importlib.util
import os
import threading
import warnings

import numpy as np

# Column offsets of the design buffer (re-exported: callers read them as ``kernels.PHI``...).
from .design_columns import (DAMPING, DESIGN_WIDTH, DISTURBANCE, FEEDFORWARD,  # noqa: F401
                             GAMMA, INERTIA, K, LIMIT, MODIFICATION, MOTOR_DAMPING,
                             MOTOR_INERTIA, OBS_GAIN, PHI, R, ROBUST_GAIN, SLOPE,
                             SPRING_DAMPING, STIFFNESS)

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




class BackgroundLoad:
    """Runs ``load()`` (import, compile or read numba's disk cache) once, in a daemon thread.

    ``get()`` is its result, or None while it runs or if it failed (``error``): callers
    take the numpy path until then -- the two give the same numbers, so a run that
    switches in the middle is the same run. ``get(wait=True)`` blocks until done.
    """

    def __init__(self, load, name: str):
        self._load, self._name = load, name
        self._done = threading.Event()
        self._lock = threading.Lock()
        self._thread = None
        self.value, self.error = None, None

    def start(self) -> None:
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
                self._thread.start()

    def _run(self) -> None:
        try:
            self.value = self._load()
        except Exception as exc:  # noqa: BLE001 - the numpy path stays; the cause is kept
            self.error = exc
            warnings.warn(f'{self._name}: compiled kernel unavailable, numpy path used: {exc}',
                          RuntimeWarning, stacklevel=1)
        finally:
            self._done.set()

    def get(self, wait: bool = False):
        if wait:
            self.start()
            self._done.wait()
        return self.value if self._done.is_set() else None


def _load_controller_tick():
    """Import ``_numba_kernels.controller_tick`` and run it once on the one argument
    signature :func:`kernel_argument` gives (compiles it, or loads it from the cache)."""
    from ._numba_kernels import controller_tick
    n = 1
    buf = np.zeros((n, DESIGN_WIDTH))
    buf[:, [R, STIFFNESS]] = 1.0
    z = np.zeros(n)
    controller_tick(buf, 1e-3, 0, np.zeros((n, 5)), np.zeros(n), np.zeros(n), np.zeros(n), z,
                    np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool), z, z, z, z, z, z,
                    np.empty(n))
    return controller_tick


#: The compiled controller tick, loaded in the background (``CONTROLLER_TICK.get()``).
CONTROLLER_TICK = BackgroundLoad(_load_controller_tick, 'fj-kernel-controller')


_ZERO = np.zeros(1)
_ZERO.flags.writeable = False


def kernel_argument(value):
    """``value`` as the compiled kernels take it -- a C-ordered 1-D float64 array ((N,) or
    (1,) for a scalar), so that one compiled signature serves every call -- or None when
    it is not scalar or 1-D (the caller then takes the numpy path)."""
    if type(value) is np.ndarray and value.dtype == np.float64 and value.ndim == 1:
        return value if value.flags.c_contiguous else np.ascontiguousarray(value)
    if value == 0.0 and type(value) in (float, int):
        return _ZERO
    value = np.asarray(value, dtype=float)
    if value.ndim == 0:
        return value.reshape(1)
    return np.ascontiguousarray(value) if value.ndim == 1 else None
