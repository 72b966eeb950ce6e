"""Building blocks of grasp scenarios: what every scenario of a hand holding an object with
extended fingers (sections 2-5) needs, so that a new one writes only what is its own.

- schema tables of its parameter file: :data:`PADS` (section 5.2), :data:`FINGERS` (contact
  types, section 2.2), :data:`INITIAL`, :data:`PLANT`, :data:`CONTROLLER`;
- :class:`GraspScene`: the built system (robot, surface, pads, extended fingers, grasp system of
  eq. 14, the grasp and the initial state);
- :func:`extended_fingers`, :func:`place_grasp`, :func:`holding_tips`, :func:`initial_state`,
  :func:`check_safe`: the build, with errors that name the parameter file's field;
- :func:`controller_config`, :func:`build_plant`: the two-stage controller's parameters and
  the plant;
- :func:`contact_failures`: the success criteria every grasp scenario shares;
- :class:`GraspScenario`: a scenario on a scene, with its step, seed and plant.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints import ChartDomains, FingerCollision, JointLimits, Limit, VelocityLimits
from hqp_dex.contact import ContactType, ExtendedFinger, GraspState, GraspSystem, SoftPad
from hqp_dex.control.force_planner import plan_holding_forces
from hqp_dex.control.force_position import ForcePositionGains
from hqp_dex.control.resolver import Resolver
from hqp_dex.control.schedule import ObjectTrajectory, Phase, PhaseKind, PhaseSchedule
from hqp_dex.control.supervisor import SupervisorConfig
from hqp_dex.control.two_stage import ControllerConfig, TwoStageController
from hqp_dex.exceptions import HqpDexError, ScenarioError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.scenario.base import Scenario
from hqp_dex.scenario.schema import (
    Choice,
    Flag,
    Quantity,
    ScenarioData,
    Table,
    TableList,
    Text,
)
from hqp_dex.sim.contact import ForceSensor, TipContact
from hqp_dex.sim.plant import Plant, RigidObject
from hqp_dex.sim.record import RunRecord
from hqp_dex.sim.runner import ScenarioPlant
from hqp_dex.surfaces import Surface

FloatArray = NDArray[np.float64]

__all__ = [
    "CONTROLLER",
    "FINGERS",
    "HANDOVER",
    "INITIAL",
    "LIMIT_COSTS",
    "LIMIT_DAMPERS",
    "PADS",
    "PLANT",
    "SCENARIO",
    "SUPERVISOR",
    "GraspScenario",
    "GraspScene",
    "build_plant",
    "check_safe",
    "contact_failures",
    "controller_config",
    "damper_gain",
    "extended_fingers",
    "grasp_controller",
    "grasp_limits",
    "handover_phases",
    "holding_tips",
    "initial_state",
    "place_grasp",
    "positive",
    "supervisor_config",
]


def positive(dimension: str = "dimensionless", **kwargs: Any) -> Quantity:
    """A quantity that must be > 0."""
    return Quantity(dimension, minimum=0.0, exclusive=True, **kwargs)


SCENARIO = Table(
    {
        "name": Text(),
        "space": Choice(("planar",), doc="the two-stage controller's force plan is planar"),
        "description": Text(default=""),
    }
)
"""The ``[scenario]`` table, with its name, its space (planar) and a one-line description."""

PADS = Table(
    {
        "rest_length": positive("length"),
        "stiffness": positive("stiffness"),
        "damping": Quantity("damping", minimum=0.0),
    }
)
"""The ``[pads]`` table, with the soft pad of every tip (``l``, ``k``, ``d`` of section 5.2)."""

FINGERS = TableList(
    Table(
        {
            "number": Quantity(integer=True, minimum=1),
            "contact": Choice(tuple(c.value for c in ContactType)),
        }
    ),
    min_items=1,
)
"""The ``[[fingers]]`` tables, with the contact type of every tip (section 2.2)."""

INITIAL = Table(
    {
        "holding": Quantity(shape=(None,), integer=True, minimum=1),
        "approach_distance": Quantity("length", minimum=0.0),
    }
)
"""The ``[initial]`` table, with the tips that hold at the start and how far the others start
from the object."""

PLANT = Table(
    {
        "friction": Quantity(shape=(None,), minimum=0.0),
        "tangential_stiffness": positive("stiffness"),
        "tangential_damping": Quantity("damping", minimum=0.0),
        "sensor_noise": Quantity("force", minimum=0.0),
        "sensor_bias": Quantity("force"),
        "sensor_delay": Quantity(integer=True, minimum=0, default=0),
        "seed": Quantity(integer=True, minimum=0),
    }
)
"""The ``[plant]`` table, with Coulomb friction per tip, the stick spring, the force sensors
(noise, bias, delay in steps)."""

CONTROLLER = Table(
    {
        "clik_gain": positive("rate"),
        "weight_finger": positive(),
        "weight_trunk": positive(),
        "weight_passive": positive(),
        "approach_gain": positive("rate"),
        "approach_speed": positive("velocity"),
        "contact_threshold": positive("force"),
        "contact_ticks": Quantity(integer=True, minimum=1),
        "settle_time": Quantity("time", minimum=0.0),
        "velocity_feedforward": Flag(default=False),
        "acceleration_feedforward": Flag(default=False),
        "approach_depth": Quantity("length", minimum=0.0),
        "register_contacts": Flag(default=False),
        "plan_filter_time": Quantity("time", minimum=0.0, default=0.0),
        "contact_speed": positive("velocity"),
        "guard_distance": Quantity("length", minimum=0.0),
        "min_force": Quantity("force", minimum=0.0),
        "k_P": Quantity("stiffness", minimum=0.0),
        "k_F": Quantity(minimum=0.0),
        "k_I": Quantity("rate", minimum=0.0),
        "k_d": Quantity("joint_damping", minimum=0.0),
        "trunk_kp": Quantity("joint_stiffness", minimum=0.0),
        "trunk_kd": Quantity("joint_damping", minimum=0.0),
    }
)
"""The ``[controller]`` table, with the two-stage controller's parameters
(:class:`~hqp_dex.control.ControllerConfig`)."""


SUPERVISOR = Table(
    {
        "C_bar": positive(),
        "C_under": Quantity(minimum=0.0),
        "mu": positive("rate"),
        "k_grad": Quantity(minimum=0.0),
        "gradient_max_rate": positive("angular_rate", default=None),
        "min_dwell": Quantity("time", minimum=0.0),
    }
)
"""The ``[supervisor]`` table, with the thresholds and gains of section 4
(:class:`~hqp_dex.control.supervisor.SupervisorConfig`)."""


def supervisor_config(values: dict[str, Any], period: float) -> SupervisorConfig:
    """The supervisor's parameters from the ``[supervisor]`` table's values and the control
    period [s] (``T`` of eq. 20)."""
    return SupervisorConfig(
        C_bar=values["C_bar"],
        C_under=values["C_under"],
        mu=values["mu"],
        k_grad=values["k_grad"],
        gradient_max_rate=values["gradient_max_rate"],
        period=float(period),
        min_dwell=values["min_dwell"],
    )


def _damper_field(**kwargs: Any) -> Quantity:
    """A velocity damper's gain, in (0, 1) (1 would close the gap in one tick)."""
    return Quantity(minimum=0.0, maximum=1.0, exclusive=True, **kwargs)


#: The fields of the limits' cost forms (eqs. 18-19), the joint limits' ``k_j``, ``delta``
#: (eq. 33) and weight in ``C_Sigma``, the finger collisions' ``k_ii'``, ``d_s`` [m] (eqs.
#: 34-35) and weight. A scenario puts them in one of its tables (:func:`grasp_limits`).
LIMIT_COSTS: dict[str, Quantity] = {
    "joint_limit_gain": positive(),
    "joint_limit_delta": positive(),
    "joint_limit_weight": positive(),
    "collision_gain": positive(),
    "collision_distance": positive("length"),
    "collision_weight": positive(),
}

#: The fields of the limits' rows in a hierarchy (the HQP stage's hard level), velocity bounds
#: [rad/s], the velocity dampers' gains in (0, 1) (``limit_gain`` for the joint limits and the
#: chart domains, ``distance_gain`` for the collisions; a constraint's own ``*_damper``
#: instead when given), the distance within which a couple of fingertips gets a row [m], the
#: chart domains' margin and the optional bound on a sliding contact point's rate [rad/s].
LIMIT_DAMPERS: dict[str, Quantity] = {
    "joint_velocity_limit": positive("angular_rate"),
    "passive_velocity_limit": positive("angular_rate"),
    "limit_gain": _damper_field(),
    "distance_gain": _damper_field(),
    "joint_limit_damper": _damper_field(default=None),
    "collision_damper": _damper_field(default=None),
    "domain_damper": _damper_field(default=None),
    "collision_margin": Quantity("length", minimum=0.0),
    "domain_margin": Quantity(minimum=0.0, default=1e-3),
    "slide_rate_limit": positive("angular_rate", default=None),
}


def grasp_limits(
    costs: dict[str, Any],
    dampers: dict[str, Any],
    lower: Any,
    upper: Any,
    finger_frames: Sequence[str],
) -> list[Limit]:
    """The limits of a grasp scenario, used alike by both first stages: velocity bounds,
    joint limits (eq. 33), finger collisions (eqs. 34-35) and the chart domains.

    Args:
        costs: Values of the :data:`LIMIT_COSTS` fields.
        dampers: Values of the :data:`LIMIT_DAMPERS` fields (the same table as ``costs`` in a
            scenario that keeps them together).
        lower, upper: The safe joint range [rad], scalars or ``(nq,)``.
        finger_frames: The fingertip frames whose couples must stay ``d_s`` apart.
    """
    d = dampers
    return [
        VelocityLimits(
            d["joint_velocity_limit"], d["passive_velocity_limit"], slide=d["slide_rate_limit"]
        ),
        JointLimits(
            lower,
            upper,
            k_j=costs["joint_limit_gain"],
            delta=costs["joint_limit_delta"],
            weight=costs["joint_limit_weight"],
            damper_gain=damper_gain(d, "joint_limit_damper", "limit_gain"),
        ),
        FingerCollision(
            finger_frames,
            d_s=costs["collision_distance"],
            k=costs["collision_gain"],
            weight=costs["collision_weight"],
            damper_gain=damper_gain(d, "collision_damper", "distance_gain"),
            margin=d["collision_margin"],
        ),
        ChartDomains(
            damper_gain=damper_gain(d, "domain_damper", "limit_gain"), margin=d["domain_margin"]
        ),
    ]


def damper_gain(values: dict[str, Any], key: str, shared: str) -> float:
    """A constraint's own damper gain, or the shared one it defaults to."""
    own = values[key]
    return float(values[shared] if own is None else own)


@dataclass
class GraspScene:
    """A built grasp scenario: what its parameters describe.

    Attributes:
        data: The validated parameters (SI values and provenance).
        robot: The robot (finger frames ``f1..fN`` in tip order).
        surface: The object surface.
        pad: The soft pad of every tip.
        fingers: The extended fingers, in tip order.
        system: Their grasp system (eq. 14).
        object_position, object_rotation: The object pose of the grasp.
        grasp: The configuration with every tip in contact.
        desired_forces: Nominal normal forces [N], ``(N,)``.
        holding: Indices (0-based) of the tips holding the object at the start.
        initial: The initial configuration of the simulation: the holding tips in contact with
            the planned forces, the others at the approach distance.
        initial_forces: Normal forces of the initial configuration [N], ``(N,)`` (planned for
            the holding tips, nominal for the others).
        object_mass, object_inertia: [kg], [kg m^2]: a scalar in the plane, about the
            centre in the object frame ``(3, 3)`` in space.
        gravity: [m/s^2], ``(d,)``.
    """

    data: ScenarioData
    robot: RobotModel
    surface: Surface
    pad: SoftPad
    fingers: tuple[ExtendedFinger, ...]
    system: GraspSystem
    object_position: FloatArray
    object_rotation: FloatArray
    grasp: GraspState
    desired_forces: FloatArray
    holding: tuple[int, ...]
    initial: GraspState
    initial_forces: FloatArray
    object_mass: float
    object_inertia: float | FloatArray
    gravity: FloatArray


@dataclass
class GraspScenario(GraspScene, Scenario):
    """A :class:`~hqp_dex.scenario.Scenario` built on a :class:`GraspScene`: its control
    period is ``simulation.step``, its seed ``plant.seed`` and its plant
    :func:`build_plant`. A subclass still gives its schema, build, controllers, verdict and
    description."""

    @property
    def step(self) -> float:
        return float(self.data.values["simulation"]["step"])

    @property
    def seed(self) -> int:
        return int(self.data.values["plant"]["seed"])

    def build_plant(self, *, seed: int | None = None) -> ScenarioPlant:
        return build_plant(self, seed=seed)


def extended_fingers(
    data: ScenarioData, surface: Surface, pad: SoftPad, n_tips: int
) -> tuple[ExtendedFinger, ...]:
    """The extended fingers ``f1..fN`` on ``surface`` with the contact types of
    ``[[fingers]]``.

    Raises:
        ScenarioError: not one entry for each tip 1..N.
    """
    numbers = [int(f["number"]) for f in data.values["fingers"]]
    if sorted(numbers) != list(range(1, n_tips + 1)):
        raise ScenarioError(
            "fingers",
            f"expected one entry for each tip 1..{n_tips} but got numbers {numbers}",
            data.source,
        )
    contact = {int(f["number"]): f["contact"] for f in data.values["fingers"]}
    return tuple(
        ExtendedFinger(f"f{i}", surface, contact[i], pad, name=f"f{i}")
        for i in range(1, n_tips + 1)
    )


def check_safe(
    state: GraspState,
    robot: RobotModel,
    lo: float | FloatArray,
    hi: float | FloatArray,
    field: str,
    src: str,
) -> None:
    """Every joint of ``state`` within the safe range ``[lo, hi]`` (scalars or per joint).

    Raises:
        ScenarioError: the first joint outside it (field ``field``).
    """
    out = np.flatnonzero((state.q < lo) | (state.q > hi))
    if out.size:
        j = int(out[0])
        lo_j, hi_j = (
            float(np.broadcast_to(lo, state.q.shape)[j]),
            float(np.broadcast_to(hi, state.q.shape)[j]),
        )
        raise ScenarioError(
            field,
            f"the placed configuration has joint {robot.joint_names[j]} at "
            f"{math.degrees(state.q[j]):.1f} deg, outside the safe range "
            f"[{math.degrees(lo_j):g}, {math.degrees(hi_j):g}] deg",
            src,
        )


def place_grasp(
    system: GraspSystem,
    p_o: FloatArray,
    R_o: FloatArray,
    xi: FloatArray,
    forces: FloatArray,
    posture: FloatArray,
    src: str,
) -> GraspState:
    """The grasp with every tip in contact at ``xi`` pressing with ``forces`` [N]
    (``delta_l = f / k``), from the posture guess ``posture``.

    Raises:
        ScenarioError: a force the pad cannot take (``grasp.force``), or no such grasp
            (``grasp``).
    """
    pads = [f.pad for f in system.fingers]
    try:
        delta_l = np.array(
            [p.compression_for_force(float(f)) for p, f in zip(pads, forces, strict=True)]
        )
    except HqpDexError as exc:
        raise ScenarioError("grasp.force", str(exc), src) from None
    try:
        return system.solve_grasp(p_o, R_o, xi, delta_l, posture)
    except HqpDexError as exc:
        raise ScenarioError("grasp", f"the grasp cannot be placed: {exc}", src) from None


def holding_tips(data: ScenarioData, fingers: Sequence[ExtendedFinger]) -> tuple[int, ...]:
    """The tips (0-based) of ``initial.holding``, distinct, with friction.

    Raises:
        ScenarioError: a tip out of range, twice, or frictionless.
    """
    n_tips = len(fingers)
    src = data.source
    holding = tuple(int(k) - 1 for k in np.asarray(data.values["initial"]["holding"]).ravel())
    if (
        not holding
        or any(k < 0 or k >= n_tips for k in holding)
        or len(set(holding)) != len(holding)
    ):
        raise ScenarioError(
            "initial.holding",
            f"expected distinct tip numbers 1..{n_tips} but got {[k + 1 for k in holding]}",
            src,
        )
    for k in holding:
        if not fingers[k].contact_type.has_friction:
            raise ScenarioError(
                "initial.holding", f"tip {k + 1} is frictionless and cannot hold the object", src
            )
    if data.values["plant"]["friction"].shape != (n_tips,):
        raise ScenarioError(
            "plant.friction",
            f"expected {n_tips} values but got {data.values['plant']['friction'].size}",
            src,
        )
    return holding


def initial_state(
    data: ScenarioData,
    system: GraspSystem,
    grasp: GraspState,
    p_o: FloatArray,
    R_o: FloatArray,
    xi: FloatArray,
    forces: FloatArray,
    holding: tuple[int, ...],
    mass: float,
    gravity: FloatArray,
) -> tuple[GraspState, FloatArray]:
    """The initial state: the holding tips in contact with the forces planned to carry the
    object's weight (:func:`~hqp_dex.control.plan_holding_forces`, at least
    ``controller.min_force``), the others ``initial.approach_distance`` away; and its forces.

    Raises:
        ScenarioError: it cannot be placed (field ``initial``).
    """
    v = data.values
    kin = system.evaluate(grasp)
    h = list(holding)
    plan = plan_holding_forces(
        kin.contact_points[h],
        kin.normals[h],
        p_o,
        forces[h],
        mass * gravity,
        0.0,
        f_min=float(v["controller"]["min_force"]),
    )
    initial_forces = np.asarray(forces, dtype=np.float64).copy()
    initial_forces[h] = plan.normal
    dl0 = np.full(len(system.fingers), -float(v["initial"]["approach_distance"]))
    try:
        dl0[h] = [
            system.fingers[k].pad.compression_for_force(float(f))
            for k, f in zip(h, plan.normal, strict=True)
        ]
        initial = system.solve_grasp(p_o, R_o, xi, dl0, grasp.q)
    except HqpDexError as exc:
        raise ScenarioError(
            "initial", f"the initial state cannot be placed: {exc}", data.source
        ) from None
    return initial, initial_forces


def controller_config(values: dict[str, Any], src: str = "") -> ControllerConfig:
    """The two-stage controller's parameters from the ``[controller]`` table's values.

    Raises:
        ScenarioError: a value that is no parameter of the controller.
    """
    gains = {
        f.name: values[f.name] for f in dataclasses.fields(ForcePositionGains) if f.name in values
    }
    top = {f.name: values[f.name] for f in dataclasses.fields(ControllerConfig) if f.name in values}
    unused = sorted(set(values) - set(gains) - set(top))
    if unused:  # a schema field the controller does not know: a bug, not a user error
        raise ScenarioError(f"controller.{unused[0]}", "not a controller parameter", src)
    return ControllerConfig(**top, gains=ForcePositionGains(**gains))


#: The fields of a handover (``[handover]``): its start [s], the transfer's duration [s], the
#: takers' final normal force [N], the givers' retreat [m] and the takers (1-based tips).
HANDOVER: dict[str, Quantity] = {
    "start": Quantity("time", minimum=0.0),
    "transfer_time": positive("time"),
    "taker_force": positive("force"),
    "retreat_distance": Quantity("length", minimum=0.0),
    "takers": Quantity(shape=(None,), integer=True, minimum=1),
}


def handover_phases(
    scene: GraspScene, values: dict[str, Any], contact: str, names: tuple[str, str]
) -> tuple[Phase, Phase]:
    """The transfer and the release of a handover (the values of :data:`HANDOVER`).

    The transfer starts at ``start`` once the takers are in the grasp: their contacts become
    ``contact`` (e.g. ``"soft_finger"``) and their forces rise to ``taker_force`` while the
    givers' fall to zero over ``transfer_time``; the release follows, the givers retreating
    ``retreat_distance``.

    Args:
        scene: The scene whose fingers take the object.
        values: The ``[handover]`` table's values.
        contact: The takers' contact type during and after the transfer.
        names: The names of the two phases.
    """
    takers = tuple(int(k) - 1 for k in np.asarray(values["takers"]).ravel())
    fingers = tuple(
        ExtendedFinger(
            scene.fingers[i].frame, scene.surface, contact, scene.pad, name=scene.fingers[i].name
        )
        for i in takers
    )
    start, duration = float(values["start"]), float(values["transfer_time"])
    transfer = Phase(
        names[0],
        PhaseKind.TRANSFER,
        start=start,
        requires=takers,
        takers=takers,
        taker_fingers=fingers,
        duration=duration,
        taker_force=float(values["taker_force"]),
    )
    release = Phase(
        names[1],
        PhaseKind.RELEASE,
        start=start + duration,
        retreat_distance=float(values["retreat_distance"]),
    )
    return transfer, release


def grasp_controller(
    scene: GraspScene,
    config: ControllerConfig,
    resolver: Resolver | None,
    schedule: PhaseSchedule | None = None,
    trajectory: ObjectTrajectory | None = None,
) -> TwoStageController:
    """The two-stage controller of a scene (its robot, fingers, holding tips, object and
    nominal forces; the approach towards the grasp's contact points), reset to the scene's
    initial state.

    Args:
        scene: The scene.
        config: The controller's parameters (:func:`controller_config`).
        resolver: The first stage's secondary tasks and limits (the supervisor or the HQP
            stage); ``None`` for eq. (15) alone.
        schedule: The phases (default: hold throughout).
        trajectory: The desired object motion (default: the object held still).
    """
    ctrl = TwoStageController(
        scene.robot,
        scene.fingers,
        holding=scene.holding,
        object_mass=scene.object_mass,
        gravity=scene.gravity,
        nominal_forces=scene.desired_forces,
        approach_xi=scene.grasp.eta[:, : scene.robot.space.dim_xi],
        config=config,
        resolver=resolver,
        schedule=schedule,
        trajectory=trajectory,
    )
    ctrl.reset(scene.initial, scene.object_position, scene.object_rotation, scene.initial_forces)
    return ctrl


def build_plant(scene: GraspScene, *, seed: int | None = None) -> Plant:
    """The plant of a scene (``[plant]``: friction per tip, sensors, seed), reset to its
    initial state."""
    p = scene.data.values["plant"]
    tips = [
        TipContact(
            f.frame,
            f.pad,
            friction=float(p["friction"][i]),
            tangential_stiffness=p["tangential_stiffness"],
            tangential_damping=p["tangential_damping"],
        )
        for i, f in enumerate(scene.fingers)
    ]
    plant = Plant(
        scene.robot,
        RigidObject(scene.surface, scene.object_mass, float(scene.object_inertia)),
        tips,
        sensor=ForceSensor(
            noise_std=p["sensor_noise"], bias=p["sensor_bias"], delay=int(p["sensor_delay"])
        ),
        seed=int(p["seed"]) if seed is None else seed,
        gravity=scene.gravity,
    )
    R = scene.object_rotation
    phi = math.atan2(R[1, 0], R[0, 0])
    plant.reset(scene.initial.q, np.zeros(scene.robot.nq), [*scene.object_position, phi])
    return plant


def contact_failures(record: RunRecord) -> list[str]:
    """The criteria every grasp scenario shares, one sentence per one not met: the run was
    not interrupted, every tip joined the grasp, no contact was lost, the object was not
    dropped (``record.summary`` has the generic metrics of :mod:`hqp_dex.sim.metrics`)."""
    s = record.summary
    failures: list[str] = []
    if s.get("partial"):
        t_end = float(record["t"][-1]) if record["t"].size else 0.0
        failures.append(f"the run was interrupted at t = {t_end:.3f} s")
    if s.get("stopped"):
        failures.append(f"the run stopped safely: {s['stopped']}")
    for tip, t_c in s["contacts_established_s"].items():
        if t_c is None:
            failures.append(f"tip {tip} never joined the grasp")
    for loss in s["contact_losses"]:
        failures.append(f"tip {loss['tip']} lost its contact at t = {loss['t']:.3f} s")
    if s["object_dropped"]:
        failures.append("the object was dropped")
    return failures
