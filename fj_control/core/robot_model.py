"""Rigid-body model of the reference robot (``urdf/fj165.urdf``) on pinocchio.

The elastic-joint controllers treat each axis as a two-inertia system whose link-side
inertia ``J_L`` depends on the pose and the payload. This module supplies that inertia,
``J_L,i(q) = M_ii(q)`` (the diagonal of the joint-space mass matrix: the inertia axis ``i``
drives with every other joint held), and the ratio to its value at the nominal pose iii,
which is what ``JointParams.link_inertia`` and ``inertia_range`` describe. It also gives the
gravity and Coriolis terms, the tool position and Jacobian, and a position-only inverse
kinematics for Cartesian paths.

Tool point: the payload centre of mass (frame ``payload``, 0.20 m beyond the flange along
its normal). Poses: ``flange_down`` builds the orientation used for the inertia ranges and
Cartesian paths (flange normal straight down, payload hanging under the wrist).

Reference: R. Featherstone, *Rigid Body Dynamics Algorithms*, Springer 2008 (CRBA, RNEA);
J. Carpentier et al., "The Pinocchio C++ library", SII 2019. Dimensions and masses:
``docs/robot_model.md``.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio

from .params import share_path

URDF_PATH = share_path('urdf', 'fj165.urdf')
JOINTS = ('axis1', 'axis2', 'axis3', 'axis4', 'axis5', 'axis6')
TOOL_FRAME = 'payload'        # the payload link: its origin is the payload centre of mass
FLANGE_FRAME = 'link6'        # the link6 frame sits on the flange face, x = flange normal
PAYLOAD_LINK = 'payload'


class RobotModelError(ValueError):
    """A URDF, pose or target the robot model cannot work with."""


def flange_down(q2: float, q3: float, q1: float = 0.0, q6: float = 0.0) -> np.ndarray:
    """Joint vector [rad] with the flange normal pointing straight down.

    With ``q4 = 0`` axes 2, 3 and 5 are parallel, so the flange pitch is ``q2 + q3 + q5``;
    it points down (-z) for ``q5 = pi/2 - q2 - q3``. No limit check here.
    """
    return np.array([q1, q2, q3, 0.0, 0.5 * math.pi - q2 - q3, q6])


# The five poses of the axis-1 inertia figure (in the spirit of Fig. 5 of the paper), all
# flange down with axis 1 at zero: (axis2, axis3) in degrees and a short description.
POSE_ANGLES = {
    'i': (-45.0, 10.0, 'folded: upper arm back, payload over the column'),
    'ii': (-10.0, 10.0, 'retracted'),
    'iii': (30.0, 20.0, 'nominal: mid-workspace, reaching down'),
    'iv': (50.0, -20.0, 'extended'),
    'v': (76.0, -65.0, 'full horizontal reach (axis 2 on its limit)'),
}
POSES = {name: flange_down(math.radians(a2), math.radians(a3))
         for name, (a2, a3, _) in POSE_ANGLES.items()}
NOMINAL_POSE = 'iii'


def _payload_inertia(urdf_path: Path, link: str) -> pinocchio.Inertia:
    """Spatial inertia of ``link`` from its URDF ``<inertial>``, in the link frame."""
    root = ET.parse(urdf_path).getroot()
    node = root.find(f"link[@name='{link}']/inertial")
    if node is None:
        raise RobotModelError(f'{urdf_path}: link {link!r} has no <inertial>')
    origin = node.find('origin')
    xyz = np.zeros(3)
    rpy = np.zeros(3)
    if origin is not None:
        xyz = np.array([float(v) for v in origin.get('xyz', '0 0 0').split()])
        rpy = np.array([float(v) for v in origin.get('rpy', '0 0 0').split()])
    mass = float(node.find('mass').get('value'))
    i = {k: float(v) for k, v in node.find('inertia').attrib.items()}
    inertia = np.array([[i['ixx'], i['ixy'], i['ixz']],
                        [i['ixy'], i['iyy'], i['iyz']],
                        [i['ixz'], i['iyz'], i['izz']]])
    rotation = pinocchio.rpy.rpyToMatrix(*rpy)
    return pinocchio.Inertia(mass, xyz, rotation @ inertia @ rotation.T)


class RobotModel:
    """Joint-space dynamics and kinematics of the 6-axis robot with its payload.

    Parameters
    ----------
    urdf_path : path, optional
        The URDF; default ``urdf/fj165.urdf``. It must have revolute joints
        ``axis1..axis6`` in that order and a ``payload`` link fixed to the flange.
    payload_mass : float, optional
        Payload mass [kg]; default the URDF's (165 kg). The payload block keeps its size
        and centre of mass; its inertia scales with the mass. 0 gives the empty robot.
    nominal_pose : array (6,), optional
        Pose at which ``inertia_ratio`` is 1; default pose iii. The nominal inertia is
        always that of the URDF payload, so a lighter payload shows as a ratio below 1.

    All angles in rad, lengths in m, SI otherwise; arrays are in joint order axis1..6.
    """

    def __init__(self, urdf_path: str | Path | None = None, payload_mass: float | None = None,
                 nominal_pose: np.ndarray | None = None) -> None:
        path = Path(urdf_path) if urdf_path else URDF_PATH
        self.model = pinocchio.buildModelFromUrdf(str(path))
        names = tuple(self.model.names[1:])
        if names != JOINTS or self.model.nq != 6 or self.model.nv != 6:
            raise RobotModelError(f'{path}: expected revolute joints {JOINTS}, got {names}')
        for frame in (TOOL_FRAME, FLANGE_FRAME):
            if not self.model.existFrame(frame):
                raise RobotModelError(f'{path}: no frame {frame!r}')
        self._data = self.model.createData()
        self._tool = self.model.getFrameId(TOOL_FRAME)
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self.velocity_limit = self.model.velocityLimit.copy()
        self.effort_limit = self.model.effortLimit.copy()
        self.nominal_pose = self._q(POSES[NOMINAL_POSE] if nominal_pose is None
                                    else nominal_pose)
        self.nominal_inertia = self.load_inertia(self.nominal_pose)
        payload = _payload_inertia(path, PAYLOAD_LINK)
        self.payload_mass = payload.mass
        if payload_mass is not None:
            self._set_payload(payload, float(payload_mass))

    def _set_payload(self, payload: pinocchio.Inertia, mass: float) -> None:
        if not (math.isfinite(mass) and mass >= 0):
            raise RobotModelError(f'payload_mass must be >= 0, got {mass!r}')
        if payload.mass <= 0:
            raise RobotModelError('the URDF payload has no mass to scale')
        frame = self.model.frames[self.model.getFrameId(PAYLOAD_LINK)]
        scale = mass / payload.mass
        scaled = pinocchio.Inertia(mass, payload.lever, payload.inertia * scale)
        # pinocchio merged the fixed payload link into the body of axis 6: swap it there.
        body = self.model.inertias[frame.parentJoint]
        self.model.inertias[frame.parentJoint] = (body - frame.placement.act(payload)
                                                  + frame.placement.act(scaled))
        self.payload_mass = mass

    @staticmethod
    def _q(q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise RobotModelError(f'expected 6 finite joint values, got shape {q.shape}')
        return q

    # --- dynamics ------------------------------------------------------------------------

    def mass_matrix(self, q) -> np.ndarray:
        """Joint-space inertia ``M(q)`` (6, 6) [kg m^2], symmetric (CRBA)."""
        upper = np.triu(pinocchio.crba(self.model, self._data, self._q(q)))
        return upper + np.triu(upper, 1).T

    def gravity(self, q) -> np.ndarray:
        """Joint torques ``g(q)`` (6,) [N m] that hold the robot still against gravity."""
        return pinocchio.computeGeneralizedGravity(self.model, self._data, self._q(q)).copy()

    def coriolis(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix ``C(q, qd)`` (6, 6), ``dM/dt - 2C`` skew-symmetric."""
        return pinocchio.computeCoriolisMatrix(self.model, self._data, self._q(q),
                                               self._q(qd)).copy()

    def nonlinear_effects(self, q, qd) -> np.ndarray:
        """``C(q, qd) qd + g(q)`` (6,) [N m]: inverse dynamics at zero acceleration."""
        return pinocchio.nonLinearEffects(self.model, self._data, self._q(q),
                                          self._q(qd)).copy()

    def load_inertia(self, q) -> np.ndarray:
        """Link-side load inertia of each axis ``M_ii(q)`` (6,) [kg m^2], payload included.

        This is the inertia about joint axis ``i`` of everything beyond it with the other
        joints locked. Not included: the axis's own motor ``r^2 J_m`` (the motor side of
        the two-inertia model) and the coupling terms ``M_ij``.
        """
        return np.diag(self.mass_matrix(q)).copy()

    def inertia_ratio(self, q) -> np.ndarray:
        """``M_ii(q) / M_ii(nominal pose)`` (6,), the ratio ``JointParams.at_inertia`` takes."""
        return self.load_inertia(q) / self.nominal_inertia

    # --- kinematics ----------------------------------------------------------------------

    def tool_pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Rotation (3, 3) and position (3,) of the tool frame (payload centre) in the base."""
        pinocchio.forwardKinematics(self.model, self._data, self._q(q))
        pose = pinocchio.updateFramePlacement(self.model, self._data, self._tool)
        return pose.rotation.copy(), pose.translation.copy()

    def forward_kinematics(self, q) -> np.ndarray:
        """Tool point (payload centre of mass) in the base frame (3,) [m]."""
        return self.tool_pose(q)[1]

    def wrist_centre(self, q) -> np.ndarray:
        """Intersection of axes 4, 5 and 6 in the base frame (3,) [m]."""
        pinocchio.forwardKinematics(self.model, self._data, self._q(q))
        return self._data.oMi[5].translation.copy()

    def joint_positions(self, q) -> np.ndarray:
        """Base, joint origins axis1..axis6 and tool point (8, 3) [m], for stick drawings."""
        pinocchio.forwardKinematics(self.model, self._data, self._q(q))
        tool = pinocchio.updateFramePlacement(self.model, self._data, self._tool)
        points = [np.zeros(3)] + [self._data.oMi[j].translation for j in range(1, 7)]
        return np.array(points + [tool.translation])

    def jacobian(self, q) -> np.ndarray:
        """Tool Jacobian (6, 6): rows 0-2 the tool-point velocity, 3-5 the angular velocity,
        both in base-frame axes (pinocchio LOCAL_WORLD_ALIGNED)."""
        return pinocchio.computeFrameJacobian(self.model, self._data, self._q(q), self._tool,
                                              pinocchio.LOCAL_WORLD_ALIGNED).copy()

    def inverse_kinematics(self, position, q0, wrist: str = 'hold', tol: float = 1e-6,
                           max_iter: int = 200, damping: float = 1e-2) -> np.ndarray:
        """Joint vector that puts the tool point at ``position``, solving axes 1-3.

        Damped least squares on the tool-point position,
        ``dq = J^T (J J^T + damping^2 I)^-1 (x_target - x(q))``, with ``J`` the (3, 3)
        position Jacobian of axes 1-3, started from ``q0`` (pick the elbow-up branch
        with it). ``wrist='hold'`` keeps axes 4-6 at ``q0``; ``wrist='down'`` keeps the
        flange pointing down (``q4 = 0``, ``q5 = pi/2 - q2 - q3``, ``q6`` from ``q0``),
        the orientation of the Cartesian path experiments.

        Raises ``RobotModelError`` if it does not converge to ``tol`` [m] or the answer
        leaves the joint limits.
        """
        if wrist not in ('hold', 'down'):
            raise RobotModelError(f"wrist must be 'hold' or 'down', got {wrist!r}")
        target = np.asarray(position, dtype=float)
        if target.shape != (3,):
            raise RobotModelError(f'position must have 3 elements, got shape {target.shape}')
        q = self._q(q0).copy()
        if wrist == 'down':
            q = flange_down(q[1], q[2], q[0], q[5])
        for _ in range(max_iter):
            error = target - self.forward_kinematics(q)
            if np.linalg.norm(error) < tol:
                break
            full = self.jacobian(q)[:3]
            jac = full[:, :3].copy()
            if wrist == 'down':     # q5 follows -(q2 + q3)
                jac[:, 1:3] -= full[:, 4:5]
            step = jac.T @ np.linalg.solve(jac @ jac.T + damping ** 2 * np.eye(3), error)
            q[:3] = np.clip(q[:3] + step, self.lower[:3], self.upper[:3])
            if wrist == 'down':
                q = flange_down(q[1], q[2], q[0], q[5])
        else:
            raise RobotModelError(f'no solution for {target.tolist()} from {q0!r} in '
                                  f'{max_iter} iterations (|error| {np.linalg.norm(error):.3g} m)')
        if np.any(q < self.lower - 1e-9) or np.any(q > self.upper + 1e-9):
            raise RobotModelError(f'solution {q.tolist()} for {target.tolist()} is outside '
                                  'the joint limits')
        return q

    # --- pose sets -----------------------------------------------------------------------

    def workspace_grid(self, n: int = 41) -> np.ndarray:
        """Flange-down poses (k, 6) over the axis-2 x axis-3 range, ``q5`` within limits.

        ``n`` values of axis 2 between its limits; for each, ``n`` values of axis 3 over
        the interval where ``q5 = pi/2 - q2 - q3`` is reachable (ends included, so the
        extremes on the axis-5 limit are on the grid). Axes 1, 4 and 6 at zero: they do
        not change ``M_11``.
        """
        poses = []
        for q2 in np.linspace(self.lower[1], self.upper[1], n):
            low = max(self.lower[2], 0.5 * math.pi - q2 - self.upper[4])
            high = min(self.upper[2], 0.5 * math.pi - q2 - self.lower[4])
            if low <= high:
                poses.extend(flange_down(q2, q3) for q3 in np.linspace(low, high, n))
        return np.array(poses)

    def load_inertia_range(self, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest ``M_ii`` [kg m^2] (each (6,)) over ``poses`` (default the
        flange-down ``workspace_grid``): what a joint's ``inertia_range`` times its
        ``link_inertia`` must contain."""
        poses = self.workspace_grid() if poses is None else np.asarray(poses, dtype=float)
        inertia = np.array([self.load_inertia(q) for q in poses])
        return inertia.min(axis=0), inertia.max(axis=0)

    def inertia_ratio_range(self, poses=None) -> tuple[np.ndarray, np.ndarray]:
        """Smallest and largest ``inertia_ratio`` (each (6,)) over ``poses`` (default the
        flange-down ``workspace_grid``)."""
        low, high = self.load_inertia_range(poses)
        return low / self.nominal_inertia, high / self.nominal_inertia


def plot_axis1_inertia(path: str | Path, model: RobotModel | None = None,
                       inertia_range: tuple[float, float] | None = None) -> Path:
    """Write a PNG of the axis-1 load-inertia ratio against the pose (cf. Fig. 5).

    Left: side view of poses i-v. Right: the ratio over the flange-down workspace grid
    against the horizontal distance of the payload from axis 1, poses i-v marked, and the
    configured ``inertia_range`` of axis 1 (default from ``config/robot.yaml``).
    """
    from matplotlib import colormaps
    from matplotlib.figure import Figure
    from matplotlib.patches import Rectangle

    model = model or RobotModel()
    if inertia_range is None:
        from fj_control.core.params import load_robot
        inertia_range = load_robot().joints[0].inertia_range
    fig = Figure(figsize=(13, 6.0), layout='constrained')
    ax_pose, ax_ratio = fig.subplots(1, 2, gridspec_kw={'width_ratios': [1.1, 1]})
    colours = colormaps['viridis'](np.linspace(0.0, 0.9, len(POSES)))
    half = 0.215  # half the payload block's side, for the drawing
    for (name, q), colour in zip(POSES.items(), colours):
        points = model.joint_positions(q)
        ratio = model.inertia_ratio(q)[0]
        ax_pose.plot(points[:, 0], points[:, 2], '-o', color=colour, lw=2.5, ms=4,
                     label=f'{name}: {ratio:.2f}x  ({POSE_ANGLES[name][2]})')
        tool = points[-1]
        ax_pose.add_patch(Rectangle((tool[0] - half, tool[2] - 0.2), 2 * half, 0.4,
                                        color=colour, alpha=0.35))
        ax_pose.annotate(name, tool[[0, 2]] + [0.0, -0.42], ha='center', color=colour,
                         fontweight='bold')
    ax_pose.axhline(0.0, color='k', lw=1)
    ax_pose.axvline(0.0, color='grey', lw=0.8, ls=':')
    ax_pose.set(xlabel='x [m] (distance from axis 1)', ylabel='z [m]', aspect='equal',
                title='Poses i-v (side view, flange down, 165 kg payload)')
    ax_pose.legend(fontsize=7.5, loc='upper center', bbox_to_anchor=(0.5, -0.13), ncol=2)

    grid = model.workspace_grid(31)
    radius = [np.hypot(*model.forward_kinematics(q)[:2]) for q in grid]
    ratio = [model.inertia_ratio(q)[0] for q in grid]
    ax_ratio.scatter(radius, ratio, s=4, color='0.7', label='flange-down workspace grid')
    for (name, q), colour in zip(POSES.items(), colours):
        r = np.hypot(*model.forward_kinematics(q)[:2])
        ax_ratio.plot(r, model.inertia_ratio(q)[0], 'o', color=colour, ms=9)
        ax_ratio.annotate(name, (r, model.inertia_ratio(q)[0]), xytext=(6, -12),
                          textcoords='offset points', fontweight='bold')
    for bound in inertia_range:
        ax_ratio.axhline(bound, color='tab:red', ls='--', lw=1)
    ax_ratio.axhline(1.0, color='k', ls=':', lw=1)
    ax_ratio.set(xlabel='horizontal distance of the payload centre from axis 1 [m]',
                 ylabel=r'$J_{L,1}\,/\,J_{L,1}(\mathrm{iii})$,   '
                        f'$J_{{L,1}}(\\mathrm{{iii}})$ = {model.nominal_inertia[0]:.0f} kg m²',
                 title=f'Axis-1 load inertia; configured range {inertia_range[0]:g}-'
                       f'{inertia_range[1]:g}x (red)')
    ax_ratio.legend(fontsize=8, loc='upper left')
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path
