"""Controller factories of the baseline techniques for ``testbed.sim.CONTROLLERS``.

Each factory is ``(vehicle, mask, x_ref, options) -> controller`` with
``controller.step(k, t, x) -> per-thruster forces [N]`` (sim.py's contract).
"""

from __future__ import annotations

from satellite_fw.gnc.allocation import (
    TUNED_WEIGHTS_6DOF,
    ActiveSetAllocator,
    RedistributedPinvAllocator,
)
from satellite_fw.gnc.pd import PDController


def tuned_weights(vehicle) -> tuple[float, ...]:
    """Thesis 6.1.2 weighting, 0.95 per torque row and 0.05 per force row, for either vehicle."""
    return TUNED_WEIGHTS_6DOF if vehicle.dof == 6 else (0.05, 0.05, 0.95)


def pd_pinv(vehicle, mask, x_ref, opts):
    """PD + redistributed pseudoinverse (thesis 6.1.2, Fig. 6-4)."""
    return PDController(vehicle, RedistributedPinvAllocator(vehicle, mask), x_ref, name="pd-pinv")


def pd_active_set(vehicle, mask, x_ref, opts):
    """PD + active-set allocation with W = I (thesis 6.1.2, Figs 6-5, 6-6)."""
    return PDController(vehicle, ActiveSetAllocator(vehicle, mask), x_ref, name="pd-active-set")


def pd_active_set_weighted(vehicle, mask, x_ref, opts):
    """PD + active-set allocation with 0.95 torque / 0.05 force weights (thesis Fig. 6-7)."""
    return PDController(vehicle, ActiveSetAllocator(vehicle, mask, weights=tuned_weights(vehicle)), x_ref,
                        name="pd-active-set-weighted")


def piecewise(vehicle, mask, x_ref, opts):
    """Piecewise trajectory planner + PD + active set (thesis 6.1.3); ValueError if the failure
    set leaves fewer than two torques and one force. Plans from the maneuver's start state."""
    from satellite_fw.gnc.piecewise import PiecewiseController
    from sim_plant.maneuvers import maneuver

    x0, goal = maneuver(vehicle.dof, opts.maneuver)
    return PiecewiseController(vehicle, mask, x0, goal if x_ref is None else x_ref)
