"""The compiled coupled-plant step (fj_plant_sim.coupled_kernels) against the numpy one,
the reference: the same states to 1e-9 rad (in fact to the last bit), through motion,
sticking friction, saturation and non-finite torques, coupled and decoupled."""
from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip('numba')

from fj_control.core.robot_model import POSES  # noqa: E402
from fj_plant_sim.coupled_plant import COUPLED_KERNELS, CoupledRobotPlant  # noqa: E402


def _torques(plant, ticks: int, seed: int = 3) -> list[np.ndarray]:
    """Gravity compensation with noise, then held exactly (the motors stick), then
    saturating and non-finite torques."""
    rng = np.random.default_rng(seed)
    hold = plant.gravity_compensation(POSES['iii'])
    out = [hold + rng.normal(0.0, 15.0, plant.n) for _ in range(ticks)]
    out += [hold.copy() for _ in range(ticks // 2)]
    out += [np.array([np.nan, np.inf, -np.inf, 0.0, 1e9, -1e9]), -plant.limit * 3]
    out += [hold + rng.normal(0.0, 5.0, plant.n) for _ in range(ticks // 4)]
    return out


@pytest.mark.parametrize('coupling', [True, False])
def test_compiled_step_equals_the_numpy_step(model, robot, coupling):
    assert COUPLED_KERNELS.get(wait=True) is not None, COUPLED_KERNELS.error
    plants = [CoupledRobotPlant(robot.joints, model, robot.controller.period, kernel=k,
                                coupling=coupling) for k in ('numpy', 'numba')]
    for plant in plants:
        plant.reset(POSES['iii'], preload=True)
    reference, compiled = plants
    stuck = 0
    worst = 0.0
    for tau in _torques(reference, 400):
        reference.step(tau)
        compiled.step(tau)
        worst = max(worst, float(np.max(np.abs(compiled.x - reference.x))))
        np.testing.assert_array_equal(compiled.applied_torque, reference.applied_torque)
        stuck += int(np.sum(reference.x[:, 1] == 0.0))
    assert worst <= 1e-9
    np.testing.assert_array_equal(compiled.x, reference.x)       # bit for bit, in fact
    assert stuck > 0                                               # the stick branch ran
    assert np.all(np.abs(reference.applied_torque) <= reference.limit)
    assert compiled.time == reference.time
    np.testing.assert_array_equal(compiled.measured_motor_angle, reference.measured_motor_angle)


def test_a_torque_of_another_shape_takes_the_numpy_step(model, robot):
    plant = CoupledRobotPlant(robot.joints, model, robot.controller.period, kernel='numba')
    plant.reset(POSES['iii'], preload=True)
    COUPLED_KERNELS.get(wait=True)
    assert not plant._compiled_step(np.zeros(3))
    plant.step(np.zeros(plant.n))
    assert plant.time == pytest.approx(robot.controller.period)
