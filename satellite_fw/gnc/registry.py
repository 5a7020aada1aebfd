"""Controller factories of the baseline techniques for ``testbed.sim.CONTROLLERS``, and the
on-board controllers the satellite flies when the ground selects one (``ONBOARD``).

Each factory is ``(vehicle, mask, x_ref, options) -> controller`` with
``controller.step(k, t, x) -> per-thruster forces [N]`` (sim.py's contract).
``onboard(name, vehicle, mask, x_start, x_goal)`` builds the on-board one by its dialect name
(TFR_CONTROLLER, protocol/tfr.xml; the C port is satellite_fw/src/onboard.c): the piecewise
planner plans from ``x_start``, the PD laws hold ``x_goal``.
"""

from __future__ import annotations

from types import SimpleNamespace

from satellite_fw.gnc.allocation import (
    TUNED_WEIGHTS_6DOF,
    ActiveSetAllocator,
    MixingAllocator,
    RedistributedPinvAllocator,
)
from satellite_fw.gnc.pd import PDController


def tuned_weights(vehicle) -> tuple[float, ...]:
    """Thesis 6.1.2 weighting, 0.95 per torque row and 0.05 per force row, for either vehicle."""
    return TUNED_WEIGHTS_6DOF if vehicle.dof == 6 else (0.05, 0.05, 0.95)


def pd_mix(vehicle, mask, x_ref, opts):
    """PD + precomputed mixing matrix, failure-unaware (the SPHERES baseline, Figs 6-3, 6-11, 6-12)."""
    return PDController(vehicle, MixingAllocator(vehicle, mask), x_ref, name="pd-mix")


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


def __getattr__(name: str):
    """``ONBOARD``: dialect numbers of the controllers by CLI name (TFR_CONTROLLER in
    protocol/tfr.xml; 0 = the ground MPC). Built on first use: it needs the generated MAVLink
    bindings (protocol.messages, ~0.45 s to import), which the offline ``tfr-hil sim``
    (that imports this module for the factories) never uses."""
    if name == "ONBOARD":
        from protocol.messages import Controller, controller_name

        value = globals()["ONBOARD"] = {controller_name(c): int(c) for c in Controller}
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


_FACTORIES = {"pd-mix": pd_mix, "pd-pinv": pd_pinv, "pd-active-set": pd_active_set,
              "pd-active-set-weighted": pd_active_set_weighted}


def onboard(name: str, vehicle, mask, x_start, x_goal):
    """The on-board controller ``name`` (an ONBOARD key other than "mpc"); ValueError if unknown or if
    the piecewise planner cannot plan for the mask."""
    if name == "piecewise":
        from satellite_fw.gnc.piecewise import PiecewiseController

        return PiecewiseController(vehicle, mask, x_start, x_goal)
    if name not in _FACTORIES:
        raise ValueError(f"unknown on-board controller {name!r}: choose one of {sorted(_FACTORIES) + ['piecewise']}")
    return _FACTORIES[name](vehicle, mask, x_goal, SimpleNamespace())
