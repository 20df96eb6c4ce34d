"""``fj-experiment path``: six-axis path following on the coupled robot (paper sec. 4.2, Figs 9-10).

The path is a rectangle with rounded corners in a horizontal plane near full reach,
followed by the tool point (payload centre) with the flange pointing down. Pipeline:

1. **Geometry** (:class:`RoundedRectangle`): straight sides joined by 90-degree turns whose
   curvature rises and falls smoothly (heading ``phi = phi0 + (pi/2) S(sigma/l)``, ``S`` the
   quintic smooth step), between the same tangent points as a circular arc of the corner
   radius. A circular arc would step the curvature, hence the joint acceleration at
   constant speed; this turn keeps acceleration and jerk of the reference continuous, which
   ``robust_ff``'s feedforward uses. Its peak curvature is 1.73 / radius (58 mm at 0.1 m).
2. **Joint path** ``q(s)``: position IK with the flange down (``RobotModel.inverse_kinematics``,
   ``wrist='down'``, tolerance 1e-11 m) every 1 mm of arc length, warm-started along the
   path; a quintic interpolating spline gives ``q'(s)``, ``q''(s)``, ``q'''(s)``.
3. **Time scaling** (:func:`time_optimal_scaling`): near-time-optimal ``s(t)`` under every
   joint's velocity and acceleration limit by a forward-backward pass on ``x = s'^2`` over
   the 1-mm grid (the classic phase-plane method: maximum acceleration forward, maximum
   deceleration backward, clipped by the maximum-velocity curve), then made jerk-limited by
   two causal moving averages of ``s(t)`` (25 ms and 10 ms; the jerk is then at most about
   (peak s'') / 10 ms), interpolated by one quintic spline on the 0.1 ms grid (so ``s'``,
   ``s''``, ``s'''`` and the joint reference's derivatives are the exact derivatives of one
   smooth function: a JointTrajectory of its (p, v, a) samples every 1 ms gives back its
   jerk within 0.7 % of the peak through the quintic segments of ``core.trajectory``; with
   separately interpolated ``s``, ``s'``, ``s''`` the mismatch, weighted 1/dt^3 by a
   segment's jerk, was 60 %), and finally stretched uniformly in time if the filtered
   motion exceeds a limit anywhere (so the limits hold exactly on the sampled reference).
4. **Control**: each method decentralised per axis (one batch of six joints), designed at
   the model's load inertia at the start pose, ``joint.at_inertia(M_ii(q_0) / link_inertia)``
   -- ``config/robot.yaml``'s ``link_inertia`` is the model's ``M_ii`` at pose iii
   (``docs/robot_model.md``), so these ratios are near 1 (1.05, 1.04, 0.99, 1.07, 1.00, 1.00
   at the start pose), and the plant is the model. Methods
   (:data:`PATH_METHODS`): the paper's four and ``robust_ff`` (``JointController``, gains as
   in the sec. 4.1 experiment, ``SETUPS``/``GainBook``, at that ratio); the peers
   (``core.peers``): ``ppi_ff``, the P-PI cascade with rigid-body feedforward tuned per axis
   at its ratio, and ``shaper_zv`` / ``shaper_zvd``, the conventional loop fed each axis's
   joint reference shaped on the dominant mode of that axis's loop (:func:`shape_path`;
   the axes get different delays, so the command itself leaves the path); and the
   pose-scheduled variants below. The coupling the decentralised design ignores
   (off-diagonal ``M_ij`` up to ``M_35 = 90`` against ``M_55 = 34``) costs damping:
   :func:`coupled_loop_damping` reports the least-damped mode of the linearised coupled
   loop (conventional: 0.17 at 35 Hz, against the 0.70 placed).
   **Scheduling by the pose** (axes 1, 2, 4 reach 1.4-1.6 x their start inertia at the far
   side): with ``pose_gain`` (default) robust_scheduled and robust_ff look up their robust
   gain k at ``M_ii(q_d(t))`` every tick (:class:`PoseSchedule`) -- which changes nothing
   (< 0.001 mm), since this model's k is inertia-independent (``P ~ J_L``, see
   ``schedule``). ``conventional_posesched`` and ``robust_ff_posesched`` in addition switch
   observer and feedback every 20 ms to the nearest of 12 designs per axis built up front
   over the inertia the path visits (:class:`DesignGrid`; one design costs ~16 ms, too
   much to redesign online every tick), carrying the state over (for the conventional
   form, whose integrator holds the whole command, with a bumpless integrator re-set).
5. **Gravity** (:func:`simulate_path`): ``g(q_d)/r`` on every axis (the model's gravity
   at the reference pose through the gear; along the flange-down path only axes 2 and 3
   carry any), by default added at the drive with the link
   reference shifted by the spring twist ``g(q_d)/K`` (deflection compensation), so that
   the observers, which know no gravity, see their own model; the same for every method
   (the shapers: at the shaped pose). ``gravity='offset'`` passes it as the controller's
   ``torque_offset`` instead, which differs only by the missing deflection compensation
   (the controller feeds its observer the torque net of the offset). The plant starts in
   static equilibrium.
6. **Metric**: the distance of the tool point at the *true* link angles (forward
   kinematics) to the nearest point of the *reference* path, max and RMS [mm] over the
   method's record (motion and 0.3 s hold; the shapers' motion is longer by their delay).

Modules, one per concern: ``geometry`` (1), ``reference`` (2-3), ``control`` (4: designs, pose
scheduling), ``simulation`` (4-5), ``run`` (6: metrics, CSV, tables, command line), ``figures``;
``coupled``: ``robust_ff_coupled``, the coupling fed forward through the rigid-body and
elastic-joint inverse model on a C^4 reference (``docs/coupled_feedforward.md``).
This package re-exports their public names.
"""

from .geometry import (CENTRE, CORNER_RADIUS, PATH_STEP, PathDistance, PathError, RoundedRectangle,
                       SIZE)
from .reference import (FILTERS, FINE, HOLD, joint_path, maximum_velocity_curve, path_trajectory,
                        PathSample, PathTrajectory, time_optimal_scaling)
from .control import (build_path_controller, DESIGN_ARRAYS, design_ratios, DesignGrid, GRID_POINTS,
                      inertia_grid, method_design, method_setup, PATH_METHODS, POSE_GAIN_KINDS,
                      pose_ratios, POSE_SCHEDULED, PoseSchedule, REDESIGN_PERIOD)
from .simulation import (coupled_loop_damping, GRAVITY_MODES, method_reference, shape_path,
                         simulate_path, SimulationLog, tool_points)
from .run import (CSV_COLUMNS, main_path, markdown_table, PathRun, run_path, write_csv)
from .figures import path_figures
from .coupled import (C4_FILTERS, COUPLED_DESIGN, COUPLED_METHOD, coupled_damping, simulate_coupled,
                      smooth_path_trajectory, SmoothPathTrajectory)
