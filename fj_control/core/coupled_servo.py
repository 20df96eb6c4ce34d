"""``robust_ff_coupled`` in the controller node: a :class:`~fj_control.core.servo.Servo` whose
tick runs the coupled (six-axis) inverse model.

The node controls all joints in one process, so each tick can evaluate the rigid-body and
elastic-joint inverse model of the whole arm (``core.flat_feedforward``) on the reference
and hand the result to robust_ff's tracking loop (``core.coupled_tracking``), exactly as
``experiments.path.coupled.simulate_coupled`` does offline.

Where the derivatives come from: the flat output needs the link reference to the fourth
derivative; a JointTrajectory point carries position, velocity and acceleration. The
servo's trajectory handler joins the points with quintic segments (p, v, a matched at both
ends, as joint_trajectory_controller), and this servo takes the jerk and the snap of the
segment in force at the tick (``TrajectorySampler.jerk``, ``.snap``: ``6 c3 + 24 c4 tau +
60 c5 tau^2``, ``24 c4 + 120 c5 tau``). Nothing is carried beyond what the points allow.
For dense (1 ms) points of the C^4 path reference the jerk is the reference's within
0.19 % of its peak and the snap within 13.6 % (median 0.18 %: the snap changes by up to
65 % of its peak within one period at the path's turn ends), ``docs/coupled_feedforward.md``.

Per tick (:meth:`CoupledServo._control_step`): the reference ``(q, q', q'', q''', q'''')``
from the handler, :meth:`FlatFeedforward.controller_reference` (five RNEA and five gravity
evaluations), :meth:`CoupledTrackingController.track`. Gravity is part of the inverse
model: with a ``GravityFeedforward`` (which must cover every joint) ``g(q_d)/r`` is the
torque offset and the torsion is in gravity-deviation variables, and the hold position is
the gravity one's (``link_from_motor``); without, the model has no gravity.

Scope: the designs at the gain server's inertia ratios (redesigned as for robust_ff); the
coupled design has no robust gain (``CoupledDesign.robust_gain`` 0, no link loop), so no
gain schedule is built or used; mode fixed to ``robust_ff``; no transport delay (a drive
applying the torque one period late, CiA 402 CST, is not supported yet: refused).
"""
from __future__ import annotations

import numpy as np

from .coupled_tracking import CoupledDesign, CoupledTrackingController
from .flat_feedforward import FlatFeedforward, _pinocchio_model
from .params import RobotConfig
from .servo import Servo, ServoSettings
from .trajectory_handler import ReferenceSample

#: The mode the coupled servo runs (its tracking design and disturbance observer).
COUPLED_MODE = 'robust_ff'


class CoupledServo(Servo):
    """:class:`Servo` running ``robust_ff_coupled`` (module docstring).

    Parameters
    ----------
    robot : the six joints of ``model``, in its order, and the controller design.
    model : ``RobotModel`` (or a pinocchio model) of the arm.
    settings : as :class:`Servo`; ``mode`` must be ``robust_ff``.
    gravity : optional ``GravityFeedforward`` on every joint (see the module docstring).
    design : the coupled design (default: ``CoupledDesign()``, what ``fj-experiment path``
        runs as ``robust_ff_coupled``).
    transport_delay : must be 0.

    Raises ValueError on any of those not holding (nothing is built then).
    """

    def __init__(self, robot: RobotConfig, model, settings: ServoSettings | None = None,
                 gravity=None, design: CoupledDesign | None = None, transport_delay: int = 0):
        settings = settings or ServoSettings.from_controller(robot.controller, mode=COUPLED_MODE)
        if settings.mode != COUPLED_MODE:
            raise ValueError(f'the coupled feedforward runs in mode {COUPLED_MODE!r}, got mode '
                             f'{settings.mode!r}')
        if transport_delay:
            raise ValueError('the coupled feedforward supports no transport delay (got '
                             f'{transport_delay!r} periods)')
        joints = robot.joints
        model_joints = tuple(_pinocchio_model(model).names)[1:]     # names[0] is 'universe'
        if model_joints != tuple(robot.names):
            raise ValueError(f'the coupled feedforward needs the joints {list(model_joints)} of '
                             f'the robot model in that order, got {list(robot.names)}')
        if gravity is not None and set(gravity.axes) != set(robot.names):
            missing = [n for n in robot.names if n not in gravity.axes]
            raise ValueError(f'the coupled feedforward includes gravity on every joint: '
                             f'gravity_axes lacks {missing} (give all joints, or none for a '
                             f'plant without gravity)')
        self.coupled_design = design if design is not None else CoupledDesign()
        self.flat = FlatFeedforward(model, joints, gravity=gravity is not None)
        super().__init__(robot, settings, gravity=gravity, transport_delay=0)

    # --- what differs from the Servo ----------------------------------------------------

    def _new_controller(self, ratio, mode: str) -> CoupledTrackingController:
        """robust_ff's designs (tracking design, disturbance observer) at ``ratio``, in the
        coupled tracking controller."""
        designs = [self._design(j, rho, True) for j, rho in zip(self.joints, ratio)]
        return CoupledTrackingController(designs, self.coupled_design)

    def _needs_schedule(self, settings: ServoSettings) -> str | None:
        return None                     # the coupled design's robust gain is its own

    def robust_gains(self) -> np.ndarray:
        """The coupled design's robust gain on every joint (0 as shipped: no link loop)."""
        self.gain_source = 'coupled_design'
        return np.full(self.n, float(self.coupled_design.robust_gain))

    def _apply_mode(self) -> None:
        super()._apply_mode()
        self.controller.slope = np.full(self.n, float(self.coupled_design.slope))

    def _prepare(self, changes) -> tuple[ServoSettings | None, str]:
        if changes.get('mode', COUPLED_MODE) != COUPLED_MODE:
            return None, (f'mode is {COUPLED_MODE!r} while the coupled feedforward is on '
                          f'(coupled_feedforward is read-only), got {changes["mode"]!r}')
        return super()._prepare(changes)

    def _control_step(self, angle: np.ndarray, ref: ReferenceSample, ref_ns: int) -> np.ndarray:
        """Coupled inverse model of the reference (jerk and snap of its quintic segment),
        then the tracking loop; gravity as the torque offset inside it."""
        target = self.flat.controller_reference(ref.position, ref.velocity, ref.acceleration,
                                                ref.jerk, self.reference.snap(ref_ns))
        return self.controller.track(angle, target)

