"""The handover's controllers: the secondary tasks (eps_f, eps_m of hand 2's contacts, the
manipulability of every finger, the palm distance of both palms) and the limits (joint
limits, fingertip collisions across both hands, chart domains), resolved by the paper's law
and supervisor (sections 3-4) or the HQP first stage; the desired object motion (hand 1's
carry); the phases (hold, transfer to hand 2, release of hand 1); the spatial plant."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints import (
    Limit,
)
from hqp_dex.control import TwoStageController
from hqp_dex.control.hqp_stage import HQPStage, HQPStageConfig
from hqp_dex.control.resolver import Resolver
from hqp_dex.control.schedule import Phase, PhaseKind, PhaseSchedule
from hqp_dex.control.supervisor import Supervisor
from hqp_dex.exceptions import UnknownNameError
from hqp_dex.problems.bimanual.build import BimanualSystem
from hqp_dex.scenario.grasp import (
    controller_config,
    grasp_controller,
    grasp_limits,
    handover_phases,
    supervisor_config,
)
from hqp_dex.sim.contact import ForceSensor
from hqp_dex.sim.plant3d import SpatialObject, SpatialPlant, SpatialTip
from hqp_dex.spaces import rotation_matrix
from hqp_dex.tasks import (
    FrictionlessForceResidual,
    FrictionlessMomentResidual,
    Manipulability,
    PalmDistance,
    Task,
)

FloatArray = NDArray[np.float64]

__all__ = [
    "PHASES",
    "CarryTrajectory",
    "build_controller",
    "build_hqp_stage",
    "build_limits",
    "build_plant",
    "build_schedule",
    "build_supervisor",
    "build_tasks",
    "safe_joint_ranges",
]

PHASES = ("hold", "transfer", "released")
"""The phases, in order. Hand 1 holds and carries while hand 2 joins and slides; hand 2 takes
the load; hand 1 has let go."""


class CarryTrajectory:
    """Hand 1's carry (``[motion]``): from the initial pose, a translation ``d`` and a
    rotation by ``angle`` about the world ``axis`` between ``start`` and ``end``, both on the
    quintic profile ``s(tau)`` (zero velocity and acceleration at its ends); held still
    before and after. ``v~_od`` of eq. (15) is its twist ``(s_dot d, s_dot angle axis)``."""

    def __init__(self, sc: BimanualSystem) -> None:
        m = sc.data.values["motion"]
        self.p0 = sc.object_position.copy()
        self.R0 = sc.object_rotation.copy()
        self.d = np.asarray(m["translation"], dtype=np.float64)
        axis = np.asarray(m["axis"], dtype=np.float64)
        self.w = float(m["angle"]) * axis / np.linalg.norm(axis)
        self.start, self.end = float(m["start"]), float(m["end"])

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        T = self.end - self.start
        s = min(max((t - self.start) / T, 0.0), 1.0)
        pos = 10 * s**3 - 15 * s**4 + 6 * s**5
        vel = (30 * s**2 - 60 * s**3 + 30 * s**4) / T
        return (
            self.p0 + pos * self.d,
            rotation_matrix(pos * self.w) @ self.R0,
            np.concatenate([vel * self.d, vel * self.w]),
        )


def build_tasks(sc: BimanualSystem) -> list[Task]:
    """The secondary tasks in priority order: eps_f, eps_m over hand 2's contacts (eqs.
    25-28), the manipulability of every finger (eqs. 29-31), the palm-object distance of both
    palms (eq. 32, an ellipsoid ``S``)."""
    v = sc.data.values["tasks"]
    h = sc.data.values["hqp"]
    idx = tuple(int(k) - 1 for k in np.asarray(v["residual_fingers"]).ravel())
    rate = v["equilibrium_max_rate"]
    tasks: list[Task] = [
        FrictionlessForceResidual(
            sc.surface, len(idx), gain=v["force_residual_gain"], max_rate=rate, fingers=idx
        ),
        FrictionlessMomentResidual(
            sc.surface, len(idx), gain=v["moment_residual_gain"], max_rate=rate, fingers=idx
        ),
    ]
    tasks += [
        Manipulability(
            f.frame,
            float(v["manipulability_threshold"]),
            gain=v["manipulability_gain"],
            max_rate=v["manipulability_max_rate"],
            margin=h["manipulability_margin"],
            damping=h["manipulability_damping"],
        )
        for f in sc.fingers
    ]
    axes = tuple(float(a) for a in v["palm_surface"])
    tasks += [
        PalmDistance(
            p,
            (axes[0], axes[1], axes[2]),  # type: ignore[arg-type]
            gain=v["palm_gain"],
            damper_gain=h["distance_gain"],
            margin=h["palm_margin"],
        )
        for p in sc.robot.palm_frames
    ]
    return tasks


def safe_joint_ranges(sc: BimanualSystem) -> tuple[FloatArray, FloatArray]:
    """The safe range of every joint: the common ``tasks.safe_joint_range`` within the
    robot's mechanical limits narrowed by ``tasks.mechanical_margin`` (the fingers' flexion and
    abduction ranges are narrower than the common one)."""
    v = sc.data.values["tasks"]
    lo, hi = (float(x) for x in v["safe_joint_range"])
    margin = float(v["mechanical_margin"])
    model = sc.robot.model
    return (
        np.maximum(lo, np.asarray(model.lowerPositionLimit, dtype=np.float64) + margin),
        np.minimum(hi, np.asarray(model.upperPositionLimit, dtype=np.float64) - margin),
    )


def build_limits(sc: BimanualSystem) -> list[Limit]:
    """Velocity bounds (HQP), joint limits (eq. 33), fingertip collisions of all six tips
    (eqs. 34-35) and the chart domains (HQP): :func:`~hqp_dex.scenario.grasp.grasp_limits`,
    their costs' parameters in ``[tasks]``, their dampers' in ``[hqp]``."""
    lo, hi = safe_joint_ranges(sc)
    v = sc.data.values
    return grasp_limits(v["tasks"], v["hqp"], lo, hi, sc.robot.finger_frames)


def build_supervisor(sc: BimanualSystem) -> Supervisor:
    """The three-layer supervisor of section 4 over the tasks and the limits' costs."""
    cfg = supervisor_config(sc.data.values["supervisor"], sc.data.values["simulation"]["step"])
    return Supervisor(build_tasks(sc), build_limits(sc), cfg, sc.robot)


def build_hqp_stage(sc: BimanualSystem) -> HQPStage:
    """The HQP first stage over the same tasks and limits (``[hqp]``)."""
    h = sc.data.values["hqp"]
    cfg = HQPStageConfig(
        period=float(sc.data.values["simulation"]["step"]),
        transition=h["transition"],
        mu=float(sc.data.values["supervisor"]["mu"]),
        solver=h["solver"],
        strategy=h["strategy"],
    )
    return HQPStage(build_tasks(sc), build_limits(sc), cfg, sc.robot)


def build_schedule(sc: BimanualSystem) -> PhaseSchedule:
    """Hold (hand 1 carries; hand 2 joins and slides), transfer (hand 2's tips become soft
    fingers and take the load while hand 1's forces ramp to zero), release (hand 1 retreats)."""
    phases = handover_phases(sc, sc.data.values["handover"], "soft_finger", PHASES[1:])
    return PhaseSchedule((Phase(PHASES[0], PhaseKind.HOLD), *phases))


def build_controller(sc: BimanualSystem, resolver: str = "projection") -> TwoStageController:
    """The two-stage controller, reset to the initial state.

    Args:
        sc: The scenario.
        resolver: ``"projection"`` (the paper's law and supervisor) or ``"hqp"``.

    Raises:
        UnknownNameError: another resolver.
    """
    res: Resolver
    if resolver == "projection":
        res = build_supervisor(sc)
    elif resolver == "hqp":
        res = build_hqp_stage(sc)
    else:
        raise UnknownNameError("resolver", resolver, ("projection", "hqp"))
    return grasp_controller(
        sc,
        controller_config(sc.data.values["controller"], sc.data.source),
        res,
        schedule=build_schedule(sc),
        trajectory=CarryTrajectory(sc),
    )


def build_plant(sc: BimanualSystem, *, seed: int | None = None) -> SpatialPlant:
    """The spatial plant (``[plant]``), reset to the initial state."""
    p = sc.data.values["plant"]
    tips = [
        SpatialTip(
            f.frame,
            f.pad,
            friction=float(p["friction"][i]),
            tangential_stiffness=p["tangential_stiffness"],
            tangential_damping=p["tangential_damping"],
            torsion_friction=float(p["torsion_friction"][i]),
            torsion_stiffness=p["torsion_stiffness"],
            torsion_damping=p["torsion_damping"],
        )
        for i, f in enumerate(sc.fingers)
    ]
    plant = SpatialPlant(
        sc.robot,
        SpatialObject(sc.surface, sc.object_mass, sc.object_inertia),
        tips,
        sensor=ForceSensor(noise_std=p["sensor_noise"], bias=p["sensor_bias"]),
        seed=int(p["seed"]) if seed is None else seed,
        gravity=sc.gravity,
    )
    plant.reset(sc.initial.q, sc.object_position, sc.object_rotation)
    return plant
