"""Control methods as per-joint numbers of the batched controller (shared by experiments and nodes).

``modification`` 0/1 selects ``th_mr = r th_d`` or the modified ``th_f``; ``feedforward`` 1
selects robust_ff's tracking form and design (``ControllerParams.tracking``); ``gain`` says
where the robust gain k comes from: none (0), the exact LMI at the pose, or a schedule;
``adaptive`` runs the joint under :class:`~fj_control.core.inertia_estimator.AdaptiveInertia`
(the online load-inertia estimate steers feedforward, observer, gains and k).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from .params import ControllerParams

#: The paper-like tuning lambda = 40, D = 40 (k lambda = 2 at the nominal pose): the
#: largest delay reduction, bought with overshoot, torque saturation and zeta_min 0.08 in
#: the sec. 4.1 grid (``robust_aggressive``; ``fj-experiment tune-robust`` shows the sweep).
AGGRESSIVE_TUNING = (('slope', 40.0), ('robust_weight_d', 40.0))


@dataclass(frozen=True)
class MethodSetup:
    """How a method maps onto the batched controller's per-joint numbers."""

    modification: float
    feedforward: float        # 1: robust_ff's tracking form and design (ControllerParams.tracking)
    gain: str                 # 'none', 'exact', 'scheduled', 'scheduled_ff'
    design: tuple[tuple[str, float], ...] = ()   # ControllerParams fields this method replaces
    adaptive: bool = False    # online inertia estimate (robust_ff form only)

    @property
    def slope_field(self) -> str:
        """The ControllerParams field holding this method's lambda."""
        return 'ff_slope' if self.feedforward else 'slope'

    def controller(self, base: ControllerParams) -> ControllerParams:
        """The design this method runs: robust_ff's tracking design, or ``base`` with the
        method's own fields (``design``) replaced."""
        if self.feedforward:
            return base.tracking()
        return dataclasses.replace(base, **dict(self.design)) if self.design else base


SETUPS = {
    'conventional': MethodSetup(0.0, 0.0, 'none'),
    'modified': MethodSetup(1.0, 0.0, 'none'),
    'robust': MethodSetup(1.0, 0.0, 'exact'),
    'robust_aggressive': MethodSetup(1.0, 0.0, 'exact', AGGRESSIVE_TUNING),
    'robust_scheduled': MethodSetup(1.0, 0.0, 'scheduled'),
    'robust_ff': MethodSetup(1.0, 1.0, 'scheduled_ff'),
    'robust_ff_adaptive': MethodSetup(1.0, 1.0, 'scheduled_ff', adaptive=True),
    # peers in front of / instead of the conventional loop (fj_control/core/peers.py)
    'shaper_zv': MethodSetup(0.0, 0.0, 'none'),
    'shaper_zvd': MethodSetup(0.0, 0.0, 'none'),
}
