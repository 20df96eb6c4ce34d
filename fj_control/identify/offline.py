"""The run against a simulated plant directly (no ROS): fast tests and the reference answer."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from fj_control.core.params import JointParams
from fj_control.progress import progress
from fj_plant_sim.joint_plant import JointPlant

from .experiment import Run, Settings


def run_offline(true_joints: Sequence[JointParams], config_joints: Sequence[JointParams],
                settings: Settings, period: float = 1e-3, quantise: bool = True,
                plant=None, fault=None) -> Run:
    """Run the experiment designed on ``config_joints`` on a plant of ``true_joints``.

    ``fault(tick, angles)`` may alter the encoder angles (tests of the aborts).
    """
    plant = plant or JointPlant(true_joints, period, quantise=quantise)
    run = Run(config_joints, settings)
    run.prepare(period)
    with progress(total=run.length, desc=f'identify {run.joint.name}', unit='tick') as bar:
        while not run.done:
            angles = plant.measured_motor_angle
            if fault is not None:
                angles = fault(run.tick, np.array(angles))
            plant.step(run.step(angles))
            if run.tick % 500 == 0:
                bar.update(run.tick - bar.n)
    return run


def run_offline_robot(true_robot, config, settings: Settings, plant_model: str = 'decoupled',
                      pose=None, offset=None, period: float = 1e-3) -> Run:
    """As the plant node would: ``JointPlant`` of the true robot, or the coupled plant."""
    if plant_model == 'coupled':
        from fj_control.identify.pose import _model
        from fj_plant_sim.coupled_plant import CoupledRobotPlant
        plant = CoupledRobotPlant(true_robot.joints, _model(), period, 4, True, gravity=True)
        plant.reset(np.zeros(6) if pose is None else np.asarray(pose, float), preload=True)
    else:
        plant = JointPlant(true_robot.joints, period, quantise=True)
        if pose is not None:
            plant.reset(np.asarray(pose, float))
    run = Run(config.joints, settings, offset=offset)
    run.prepare(period)
    with progress(total=run.length, desc=f'identify {run.joint.name}', unit='tick') as bar:
        while not run.done:
            plant.step(run.step(plant.measured_motor_angle))
            if run.tick % 500 == 0:
                bar.update(run.tick - bar.n)
    return run
