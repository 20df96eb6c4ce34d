"""The run against a simulated plant directly (no ROS): fast tests and the reference answer."""
from __future__ import annotations

from typing import Sequence

import numpy as np

from fj_control.core.params import JointParams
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
    while not run.done:
        angles = plant.measured_motor_angle
        if fault is not None:
            angles = fault(run.tick, np.array(angles))
        plant.step(run.step(angles))
    return run
