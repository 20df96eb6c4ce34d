"""The controller node's ``coupled_feedforward`` option (``robust_ff_coupled``, issue 15).

:func:`make_servo` declares the read-only parameter and builds the node's servo: the plain
:class:`~fj_control.core.servo.Servo`, or with ``coupled_feedforward: true`` the
:class:`~fj_control.core.coupled_servo.CoupledServo`, which runs robust_ff's tracking loop on
the six-axis coupled inverse model (RNEA + elastic-joint flat output) of the reference, with
jerk and snap from the trajectory's quintic segments (``docs/coupled_feedforward.md``). Kept
out of ``controller_node.py`` so that file only calls it.
"""
from __future__ import annotations

from fj_control.core.servo import Servo, ServoSettings
from fj_control.nodes import descriptor

PARAMETER = 'coupled_feedforward'


def make_servo(node, settings: ServoSettings, gravity, transport_delay: int, build_model):
    """The servo of ``node`` (a ControllerNode being built) for ``settings``.

    With ``coupled_feedforward`` the mode must be ``robust_ff``, ``gravity_axes`` every joint
    (or ``gravity_feedforward: false``), the joints those of the robot model
    (``urdf_file``, ``payload_mass``) in its order and ``transport_delay_periods`` 0; else
    the node does not start (ValueError naming what is wrong).
    """
    coupled = node.declare_parameter(PARAMETER, False, descriptor(
        'robust_ff_coupled: in mode robust_ff, motor reference and torque feedforward from '
        'the coupled six-axis inverse model of the reference (RNEA + elastic-joint flat '
        'output; jerk and snap of the trajectory\'s quintic segments); needs gravity_axes = '
        'every joint (or gravity_feedforward false) and no transport delay',
        read_only=True)).value
    if not coupled:
        return Servo(node.robot, settings, gravity=gravity, transport_delay=transport_delay)
    from fj_control.core.coupled_servo import CoupledServo
    try:
        servo = CoupledServo(node.robot, build_model(), settings, gravity=gravity,
                             transport_delay=transport_delay)
    except ValueError as exc:
        raise ValueError(f"parameter '{PARAMETER}': {exc}") from exc
    node.get_logger().info('coupled feedforward on (robust_ff_coupled): the six-axis inverse '
                           'model per tick, jerk and snap from the quintic segments')
    return servo
