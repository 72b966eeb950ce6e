"""The exchange's controllers: the secondary tasks and limits of section 5.1, the supervisor
(section 4) or the HQP first stage, the phases (the paper's phase 1, then the handover), the
two-stage controller and the plant."""

from __future__ import annotations

from hqp_dex.constraints import (
    Limit,
    WeightedCostSum,
)
from hqp_dex.control import ControllerConfig, TwoStageController
from hqp_dex.control.hqp_stage import HQPStage, HQPStageConfig
from hqp_dex.control.resolver import Resolver
from hqp_dex.control.schedule import Phase, PhaseKind, PhaseSchedule
from hqp_dex.control.supervisor import Supervisor
from hqp_dex.exceptions import UnknownNameError
from hqp_dex.problems.exchange.build import (
    ExchangeSystem,
    manipulability_thresholds,
    safe_joint_ranges,
)
from hqp_dex.scenario.grasp import build_plant as _build_plant
from hqp_dex.scenario.grasp import controller_config as _controller_config
from hqp_dex.scenario.grasp import (
    damper_gain,
    grasp_controller,
    grasp_limits,
    handover_phases,
    supervisor_config,
)
from hqp_dex.sim.plant import Plant
from hqp_dex.tasks import (
    FrictionlessForceResidual,
    FrictionlessMomentResidual,
    Manipulability,
    PalmDistance,
    Task,
)

__all__ = [
    "PHASES",
    "build_controller",
    "build_cost",
    "build_hqp_stage",
    "build_limits",
    "build_plant",
    "build_schedule",
    "build_supervisor",
    "build_tasks",
    "controller_config",
]


def controller_config(sc: ExchangeSystem) -> ControllerConfig:
    """The two-stage controller's parameters of the scenario (``[controller]``)."""
    return _controller_config(sc.data.values["controller"], sc.data.source)


def build_tasks(sc: ExchangeSystem) -> list[Task]:
    """The secondary tasks of section 5.1 in priority order (``[tasks]``, with their
    hierarchy parameters from ``[hqp]``)."""
    v = sc.data.values["tasks"]
    h = sc.data.values["hqp"]
    N = len(sc.fingers)
    rate = v["equilibrium_max_rate"]
    tasks: list[Task] = [
        FrictionlessForceResidual(sc.surface, N, gain=v["force_residual_gain"], max_rate=rate),
        FrictionlessMomentResidual(sc.surface, N, gain=v["moment_residual_gain"], max_rate=rate),
    ]
    w_bar = manipulability_thresholds(sc.data, N)
    tasks += [
        Manipulability(
            f.frame,
            float(w_bar[i]),
            gain=v["manipulability_gain"],
            max_rate=v["manipulability_max_rate"],
            margin=h["manipulability_margin"],
            damping=h["manipulability_damping"],
        )
        for i, f in enumerate(sc.fingers)
    ]
    axes = (float(v["palm_surface"][0]), float(v["palm_surface"][1]))
    tasks += [
        PalmDistance(
            p,
            axes,
            gain=v["palm_gain"],
            damper_gain=damper_gain(h, "palm_damper", "distance_gain"),
            margin=h["palm_margin"],
        )
        for p in sc.robot.palm_frames
    ]
    return tasks


def build_limits(sc: ExchangeSystem) -> list[Limit]:
    """The limits of the scenario (:func:`~hqp_dex.scenario.grasp.grasp_limits`): their costs'
    parameters in ``[tasks]``, their dampers' in ``[hqp]``."""
    lo, hi = safe_joint_ranges(sc.data, sc.robot)
    v = sc.data.values
    return grasp_limits(v["tasks"], v["hqp"], lo, hi, sc.robot.finger_frames)


def build_cost(sc: ExchangeSystem) -> WeightedCostSum:
    """``C_Sigma`` of the scenario (eq. 19): the cost forms of its limits."""
    return WeightedCostSum(build_limits(sc))


def build_supervisor(sc: ExchangeSystem) -> Supervisor:
    """The three-layer supervisor of section 4 over the scenario's tasks and costs."""
    cfg = supervisor_config(sc.data.values["supervisor"], sc.data.values["simulation"]["step"])
    return Supervisor(build_tasks(sc), build_limits(sc), cfg, sc.robot)


def build_hqp_stage(sc: ExchangeSystem, *, transition: str | None = None) -> HQPStage:
    """The HQP first stage (``[hqp]``) over the same tasks and constraint objects as the
    supervisor's; ``transition`` overrides ``hqp.transition``. Transitions run at the
    supervisor's ``mu`` (the paper's rate)."""
    h = sc.data.values["hqp"]
    cfg = HQPStageConfig(
        period=float(sc.data.values["simulation"]["step"]),
        transition=h["transition"] if transition is None else transition,
        mu=float(sc.data.values["supervisor"]["mu"]),
        solver=h["solver"],
        strategy=h["strategy"],
    )
    return HQPStage(build_tasks(sc), build_limits(sc), cfg, sc.robot)


PHASES = ("phase 1", "transfer", "released")
"""The exchange's phases, in order. The paper's phase 1 (hold, tips 3-4 approach and slide),
then the handover (beyond the paper)."""


def build_schedule(sc: ExchangeSystem, *, handover: bool = True) -> PhaseSchedule:
    """The phases of the exchange (``[handover]``): phase 1, then the transfer to the takers
    with frictional contacts, then the release of the givers."""
    hold = Phase(PHASES[0], PhaseKind.HOLD)
    if not handover:
        return PhaseSchedule((hold,))
    phases = handover_phases(sc, sc.data.values["handover"], "hard_friction", PHASES[1:])
    return PhaseSchedule((hold, *phases))


def build_controller(
    sc: ExchangeSystem,
    *,
    secondary: bool = True,
    handover: bool = True,
    resolver: str = "projection",
) -> TwoStageController:
    """The two-stage controller for the scenario, reset to its initial state.

    Args:
        sc: The scenario.
        secondary: With the secondary tasks (otherwise the main task of eq. 15 alone).
        handover: With phase 2 (the takers take the load, the givers release).
        resolver: How the secondary tasks are resolved: ``"projection"`` (the paper's law and
            supervisor, sections 3.1-4), ``"hqp"`` (the hierarchy of QPs,
            :mod:`hqp_dex.control.hqp_stage`, transitions of ``hqp.transition``) or
            ``"hqp-rho"`` (the same with the paper's ``rho`` blending).
    """
    sup: Resolver | None = None
    if secondary:
        if resolver == "projection":
            sup = build_supervisor(sc)
        elif resolver == "hqp":
            sup = build_hqp_stage(sc)
        elif resolver == "hqp-rho":
            sup = build_hqp_stage(sc, transition="rho")
        else:
            raise UnknownNameError("resolver", resolver, ("projection", "hqp", "hqp-rho"))
    return grasp_controller(
        sc, controller_config(sc), sup, schedule=build_schedule(sc, handover=handover)
    )


def run_duration(sc: ExchangeSystem, *, handover: bool = True) -> float:
    """Simulated time of a run [s]: phase 1 (the paper's 4 s), plus phase 2 with the handover."""
    return float(
        sc.data.values["handover"]["end"] if handover else sc.data.values["simulation"]["duration"]
    )


def build_plant(sc: ExchangeSystem, *, seed: int | None = None) -> Plant:
    """The plant of the scenario (``[plant]``), reset to the initial state."""
    return _build_plant(sc, seed=seed)
