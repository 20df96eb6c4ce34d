"""The sec. 4.2 controllers per method: designs at the start pose, the pose-scheduled robust gain
and the grid of designs the ``*_posesched`` methods switch between (step 4 of
``fj_control.experiments.path``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ...core import peers
from ...core.joint_controller import JointController, JointDesign, design_joint
from ...core.methods import SETUPS, MethodSetup
from ...core.params import JointParams, RobotConfig
from ...core.robot_model import RobotModel
from ...core.schedule import GainSchedule
from ..grid import GainBook

PATH_METHODS = ('conventional', 'modified', 'robust', 'robust_scheduled', 'robust_aggressive',
                'robust_ff', 'ppi_ff',
                'shaper_zv', 'shaper_zvd', 'conventional_posesched', 'robust_ff_posesched',
                'robust_ff_coupled')


# --- controllers and simulation --------------------------------------------------------------

POSE_SCHEDULED = {'conventional_posesched': 'conventional', 'robust_ff_posesched': 'robust_ff'}
POSE_GAIN_KINDS = ('scheduled', 'scheduled_ff')   # the gains pose_gain schedules by the pose
REDESIGN_PERIOD = 0.02        # s: how often the *_posesched methods pick the nearest design
GRID_POINTS = 12              # designs per axis over the inertia the path visits
DESIGN_ARRAYS = ('phi', 'gamma', 'obs_gain', 'k', 'r', 'stiffness', 'inertia', 'damping',
                 'limit', 'motor_inertia', 'motor_damping', 'spring_damping', 'disturbance',
                 'slope')         # the per-joint numbers of JointController that a design sets


def design_ratios(model: RobotModel, joints: Sequence[JointParams], q) -> np.ndarray:
    """``M_ii(q) / link_inertia`` per axis: the ``at_inertia`` ratio that puts the design on
    the model's inertia at ``q``."""
    return model.load_inertia(q) / np.array([j.link_inertia for j in joints])


def pose_ratios(model: RobotModel, joints: Sequence[JointParams], q) -> np.ndarray:
    """:func:`design_ratios` at every row of ``q`` (n, 6): the inertia ratios along a path."""
    return np.array([design_ratios(model, joints, row) for row in np.atleast_2d(q)])


def method_setup(method: str) -> MethodSetup:
    """The ``experiment.SETUPS`` entry a path method runs with (``*_posesched``: their base
    method's; the shapers: the conventional loop's). ``ppi_ff`` has none."""
    name = POSE_SCHEDULED.get(method, method)
    if name not in SETUPS:
        raise ValueError(f'unknown path method {method!r}; choose from {PATH_METHODS}')
    return SETUPS[name]


def method_design(method: str, joint: JointParams, robot: RobotConfig, ratio: float) -> JointDesign:
    """Observer and feedback of ``method`` for ``joint`` at inertia ``ratio`` (robust_ff and
    its variant: ``ControllerParams.tracking`` with the disturbance observer)."""
    setup = method_setup(method)
    return design_joint(joint.at_inertia(float(ratio)), setup.controller(robot.controller),
                        disturbance=bool(setup.feedforward))


def build_path_controller(method: str, joints: Sequence[JointParams], robot: RobotConfig,
                          ratios, books: Sequence[GainBook]):
    """One decentralised controller for all axes with ``method``, each axis designed at its
    ratio (as ``experiment.build_controller``: robust_ff uses ``ControllerParams.tracking``).

    ``ppi_ff``: the P-PI cascade, each axis tuned at its ratio (``peers.build_ppi_axes``).
    The shapers run the conventional loop (their reference is shaped: :func:`method_reference`).
    """
    if method == 'ppi_ff':
        return peers.build_ppi_axes([j.at_inertia(float(r)) for j, r in zip(joints, ratios)],
                                    robot.controller.period)
    setup = method_setup(method)
    designs = [method_design(method, j, robot, r) for j, r in zip(joints, ratios)]
    design = setup.controller(robot.controller)
    gains = [book.gain(setup.gain, float(r), design) for book, r in zip(books, ratios)]
    n = len(designs)
    return JointController(designs, [setup.modification] * n, gains, [setup.feedforward] * n)


# --- gain scheduling by the pose --------------------------------------------------------------

class PoseSchedule:
    """Robust gain of each axis from the load inertia at the reference pose (issue item 3).

    Per call: ``M_ii(q_d)`` of the model (payload included; one CRBA, ~15 us), the ratio
    to the configured ``link_inertia``, and the axis's :class:`GainSchedule` lookup at it
    (a Horner step). ``schedules`` is one schedule per axis, or None for a method whose
    robust gain is not scheduled (then :meth:`gains` is None).
    """

    def __init__(self, model: RobotModel, joints: Sequence[JointParams],
                 schedules: Sequence[GainSchedule] | None = None):
        self.model = model
        self.link_inertia = np.array([j.link_inertia for j in joints])
        self.schedules = None if schedules is None else tuple(schedules)

    @classmethod
    def for_method(cls, method: str, model: RobotModel, joints: Sequence[JointParams],
                   books: Sequence[GainBook], pose_gain: bool = True) -> 'PoseSchedule':
        """The schedule of ``method``: the gain follows the pose when ``pose_gain`` and the
        method's gain is one of :data:`POSE_GAIN_KINDS` (robust_scheduled, robust_ff and
        robust_ff_posesched); 'robust' keeps its exact LMI gain of the start pose."""
        kind = None if method == 'ppi_ff' else method_setup(method).gain
        if not (pose_gain and kind in POSE_GAIN_KINDS):
            return cls(model, joints, None)
        return cls(model, joints, [b.schedule if kind == 'scheduled' else b.ff_schedule
                                   for b in books])

    def ratios(self, q) -> np.ndarray:
        """``M_ii(q) / link_inertia`` (6,)."""
        return self.model.load_inertia(q) / self.link_inertia

    def gains(self, q) -> np.ndarray | None:
        """Scheduled robust gains k (6,) at the pose ``q``, or None (not scheduled)."""
        if self.schedules is None:
            return None
        return np.array([s.gain(float(r)) for s, r in zip(self.schedules, self.ratios(q))])


def inertia_grid(start: float, low: float, high: float, points: int = GRID_POINTS) -> np.ndarray:
    """Geometric grid of inertia ratios over ``[low, high]`` with ``start`` on it.

    Spacing ``log(high/low)/(points - 1)`` in ``log rho``, anchored at ``start`` (so the
    design at t = 0 is the start-pose design), extended by whole steps to cover both ends:
    ``points`` ratios when ``start`` is an end, one more otherwise; one ratio when the range
    is a point.
    """
    low, high = min(low, start), max(high, start)
    if not (low > 0 and math.isfinite(high)):
        raise ValueError(f'inertia_grid needs 0 < low <= high, got {low!r}, {high!r}')
    if points < 2 or high <= low * (1.0 + 1e-9):
        return np.array([float(start)])
    step = math.log(high / low) / (points - 1)
    first = math.floor(math.log(low / start) / step + 1e-9)
    last = math.ceil(math.log(high / start) / step - 1e-9)
    return float(start) * np.exp(step * np.arange(first, last + 1))


class DesignGrid:
    """A method's designs at a grid of inertia ratios per axis, to switch to along a path.

    ``ratios[i]`` is axis i's grid (:func:`inertia_grid`); each point holds a one-joint
    :class:`JointController` built from :func:`method_design` there, whose
    :data:`DESIGN_ARRAYS` :meth:`install` copies into row i of the running controller. The
    state (``x_hat``, ``torque``, ``iota``) is left as it is: ``x_hat`` and ``torque`` are
    physical quantities of the same plant, and ``iota`` is the integral of the same error.
    """

    def __init__(self, method: str, joints: Sequence[JointParams], robot: RobotConfig,
                 start, low, high, points: int = GRID_POINTS):
        setup = method_setup(method)
        self.ratios = tuple(inertia_grid(float(s), float(lo), float(hi), points)
                            for s, lo, hi in zip(start, low, high))
        self.start = tuple(int(np.argmin(np.abs(np.log(g / s))))
                           for g, s in zip(self.ratios, start))
        self.templates = tuple(
            tuple(JointController([method_design(method, joint, robot, r)], [setup.modification],
                                  [0.0], setup.feedforward) for r in grid)
            for joint, grid in zip(joints, self.ratios))

    @property
    def size(self) -> int:
        """Number of designs over all axes."""
        return sum(len(g) for g in self.ratios)

    def nearest(self, ratios) -> np.ndarray:
        """Index (6,) of each axis's grid point nearest (in log) to ``ratios``."""
        return np.array([int(np.argmin(np.abs(np.log(g / float(r)))))
                         for g, r in zip(self.ratios, ratios)])

    def install(self, ctrl: JointController, axis: int, index: int) -> None:
        """Put design ``index`` of ``axis`` into ``ctrl`` (its state carried over)."""
        template = self.templates[axis][index]
        for name in DESIGN_ARRAYS:
            getattr(ctrl, name)[axis] = getattr(template, name)[0]

    def switch(self, ctrl: JointController, axes, indices, inputs, bumpless: bool = True) -> None:
        """Install design ``indices[j]`` on ``axes[j]`` just before ``ctrl.step(*inputs)``.

        ``inputs`` are that step's arguments (motor angle, the four references, torque
        offset). With ``bumpless`` the integrator of each switched axis is re-set so that
        this step gives the torque the old design would have given (bumpless transfer):
        the torque is affine in ``iota`` with slope ``-k_iota``, so one probe step with each
        design (from the same state, which is then restored) gives the shift.
        """
        if not bumpless:
            for axis, index in zip(axes, indices):
                self.install(ctrl, int(axis), int(index))
            return
        state = ctrl.get_state()
        keep = (ctrl.theta_f.copy(), ctrl.s.copy(), ctrl.fault.copy())
        args, offset = inputs[:5], inputs[5]
        old = ctrl.step(*args, torque_offset=offset)
        ctrl.set_state(state)
        for axis, index in zip(axes, indices):
            self.install(ctrl, int(axis), int(index))
        new = ctrl.step(*args, torque_offset=offset)
        ctrl.set_state(state)
        ctrl.theta_f, ctrl.s, ctrl.fault = keep
        axes = np.asarray(axes, dtype=int)
        ctrl.iota[axes] += (new - old)[axes] / ctrl.k[axes, 0]
