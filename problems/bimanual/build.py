"""The bimanual handover's system built from its validated parameters: the dual-arm/hand
robot of the paper's Fig. 1 (:func:`~hqp_dex.robots.build_dual_arm_hands`), the uneven
superquadric, six extended fingers (eqs. 4-13), the grasp with every tip in contact and the
initial state (hand 1's soft fingers holding with planned forces, hand 2's tips short of the
surface)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact import ExtendedFinger, GraspState, GraspSystem, SoftPad
from hqp_dex.control.force_planner import plan_holding_forces_spatial
from hqp_dex.exceptions import HqpDexError, ScenarioError
from hqp_dex.robots import RobotModel, build_dual_arm_hands
from hqp_dex.scenario import ScenarioData
from hqp_dex.scenario.grasp import GraspScene
from hqp_dex.spaces import rotation_matrix
from hqp_dex.surfaces import UnevenSuperquadric

FloatArray = NDArray[np.float64]

__all__ = ["BimanualSystem", "build_bimanual"]


@dataclass
class BimanualSystem(GraspScene):
    """The built handover: a :class:`~hqp_dex.scenario.grasp.GraspScene` whose object is
    spatial (an uneven superquadric, its inertia a ``(3, 3)`` matrix).

    Attributes:
        data: The validated parameters (SI values and provenance).
        robot: The 41-joint robot (finger frames ``r_f1..r_f3, l_f1..l_f3``).
        surface: The object surface.
        pad: The soft pad of every tip.
        fingers: The extended fingers ``f1..f6`` (contact types of ``[[fingers]]``).
        system: Their grasp system (eq. 14).
        object_position, object_rotation: The initial object pose, ``(3,)``, ``(3, 3)``.
        grasp: The configuration with every tip in contact (``grasp.xi``, 1 mm pads).
        desired_forces: Nominal normal forces [N], ``(6,)``.
        holding: Indices (0-based) of the tips holding the object at the start.
        initial: The initial state: the holders in contact with the planned forces (so the
            start is at rest), the others ``approach_distance`` short of their contact points.
        initial_forces: Normal forces of the initial state [N], ``(6,)``.
        object_mass: [kg].
        object_inertia: About its centre, object frame [kg m^2], ``(3, 3)``.
        gravity: [m/s^2], ``(3,)``.
    """

    surface: UnevenSuperquadric
    object_inertia: FloatArray


S = TypeVar("S", bound=BimanualSystem)


def _posture(data: ScenarioData, robot: RobotModel) -> FloatArray:
    """The initial guess of the grasp solver: every arm and every finger alike."""
    r = data.values["robot"]
    q = np.zeros(robot.nq)
    for j, name in enumerate(robot.joint_names):
        parts = name.split("_")
        k = int(parts[-1][1:]) - 1
        if len(parts) == 3 and parts[1] == "arm":
            q[j] = r["arm_posture"][k]
        elif len(parts) == 3 and parts[1].startswith("f"):
            q[j] = r["finger_posture"][k]
    return q


def _surface(data: ScenarioData) -> UnevenSuperquadric:
    o = data.values["object"]
    rows: FloatArray = np.zeros((0, 4)) if o["modulation"] is None else o["modulation"]
    terms: list[tuple[float, tuple[int, int, int]]] = []
    for row in rows:
        powers = tuple(int(x) for x in row[1:])
        if any(p != x or p < 0 for p, x in zip(powers, row[1:], strict=True)):
            raise ScenarioError(
                "object.modulation",
                f"expected non-negative integer exponents but got {list(row[1:])}",
                data.source,
            )
        terms.append((float(row[0]), (powers[0], powers[1], powers[2])))
    a, b, c = (float(x) for x in o["semi_axes"])
    e1, e2 = (float(x) for x in o["exponents"])
    try:
        return UnevenSuperquadric(a, b, c, e1, e2, terms, name="bimanual_object")
    except HqpDexError as exc:
        raise ScenarioError("object", str(exc), data.source) from None


def _check_lengths(data: ScenarioData, n: int) -> None:
    v = data.values
    for key, arr in (
        ("grasp.xi", v["grasp"]["xi"]),
        ("grasp.force", v["grasp"]["force"]),
        ("plant.friction", v["plant"]["friction"]),
        ("plant.torsion_friction", v["plant"]["torsion_friction"]),
    ):
        if np.asarray(arr).shape[0] != n:
            raise ScenarioError(
                key, f"expected one entry per tip ({n}) but got {np.asarray(arr).shape[0]}",
                data.source,
            )  # fmt: skip


def _tips(data: ScenarioData, key: str, n: int) -> tuple[int, ...]:
    """0-based tips of a list of tip numbers, checked."""
    tips = tuple(int(k) - 1 for k in np.asarray(data.get(key)).ravel())
    if not tips or len(set(tips)) != len(tips) or not all(0 <= i < n for i in tips):
        raise ScenarioError(
            key, f"expected distinct tips among 1..{n} but got {[i + 1 for i in tips]}",
            data.source,
        )  # fmt: skip
    return tips


def build_bimanual(data: ScenarioData, cls: type[S]) -> S:
    """Build the system (cross-field checks here).

    Raises:
        ScenarioError: inconsistent fields (named in the message): arrays without one entry
            per tip, holders that are not frictional, residual tips that are not
            frictionless, a motion that ends after the handover starts, a grasp the solver
            cannot close.
    """
    v = data.values
    src = data.source
    try:
        robot = build_dual_arm_hands(rotor_inertia=float(v["robot"]["rotor_inertia"]))
    except HqpDexError as exc:  # pragma: no cover - the builder's own checks
        raise ScenarioError("robot", str(exc), src) from None
    n = len(robot.finger_frames)
    surface = _surface(data)
    pad = SoftPad(v["pads"]["rest_length"], v["pads"]["stiffness"], v["pads"]["damping"])
    numbers = sorted(int(f["number"]) for f in v["fingers"])
    if numbers != list(range(1, n + 1)):
        raise ScenarioError(
            "fingers", f"expected one entry for each tip 1..{n} but got {numbers}", src
        )
    _check_lengths(data, n)
    contact = {int(f["number"]): f["contact"] for f in v["fingers"]}
    fingers = tuple(
        ExtendedFinger(frame, surface, contact[i + 1], pad, name=f"f{i + 1}")
        for i, frame in enumerate(robot.finger_frames)
    )
    holding = _tips(data, "initial.holding", n)
    for i in holding:
        if not fingers[i].contact_type.has_friction:
            raise ScenarioError(
                "initial.holding", f"tip {i + 1} is frictionless: it cannot hold the object", src
            )
    for i in _tips(data, "tasks.residual_fingers", n):
        if fingers[i].contact_type.has_friction:
            raise ScenarioError(
                "tasks.residual_fingers",
                f"tip {i + 1} has friction: its contact point cannot slide to an equilibrium",
                src,
            )
    m = v["motion"]
    if not m["end"] > m["start"]:
        raise ScenarioError(
            "motion.end", f"expected the end after the start ({m['start']:g} s) but got "
            f"{m['end']:g} s", src,
        )  # fmt: skip
    if m["end"] > v["handover"]["start"]:
        raise ScenarioError(
            "motion.end",
            f"expected the carry to end before the handover ({v['handover']['start']:g} s) but "
            f"got {m['end']:g} s",
            src,
        )
    if np.linalg.norm(m["axis"]) == 0.0:
        raise ScenarioError("motion.axis", "expected a non-zero axis", src)
    _tips(data, "handover.takers", n)
    p_o = np.asarray(v["object"]["position"], dtype=np.float64)
    R_o = rotation_matrix(np.asarray(v["object"]["rotation"], dtype=np.float64))
    xi = np.asarray(v["grasp"]["xi"], dtype=np.float64)
    forces = np.asarray(v["grasp"]["force"], dtype=np.float64)
    mass = float(v["object"]["mass"])
    gravity = np.asarray(v["robot"]["gravity"], dtype=np.float64)
    guess = _posture(data, robot)
    try:
        initial, initial_forces = _initial(
            robot, fingers, holding, p_o, R_o, xi, forces, mass, gravity, guess,
            float(v["initial"]["approach_distance"]), float(v["controller"]["min_force"]),
        )  # fmt: skip
        system = GraspSystem(robot, fingers)
        grasp = system.solve_grasp(p_o, R_o, xi, np.full(n, 1e-3), initial.q, q_ref=initial.q)
    except HqpDexError as exc:
        raise ScenarioError("grasp.xi", f"the grasp cannot be placed: {exc}", src) from None
    return cls(
        data=data,
        robot=robot,
        surface=surface,
        pad=pad,
        fingers=fingers,
        system=system,
        object_position=p_o,
        object_rotation=R_o,
        grasp=grasp,
        desired_forces=forces,
        holding=holding,
        initial=initial,
        initial_forces=initial_forces,
        object_mass=mass,
        object_inertia=np.diag(np.asarray(v["object"]["inertia"], dtype=np.float64)),
        gravity=gravity,
    )


def _initial(
    robot: RobotModel,
    fingers: tuple[ExtendedFinger, ...],
    holding: tuple[int, ...],
    p_o: FloatArray,
    R_o: FloatArray,
    xi: FloatArray,
    forces: FloatArray,
    mass: float,
    gravity: FloatArray,
    guess: FloatArray,
    gap: float,
    f_min: float,
) -> tuple[GraspState, FloatArray]:
    """The holders at rest, their pads compressed for the normal forces the 3D plan gives
    for the weight at their contact points, and the others ``gap`` short of theirs: one
    solve of all the fingers' closure (eq. 14), so that every chain shares the torso."""
    surface = fingers[0].surface
    pad = fingers[0].pad
    hold = list(holding)
    points = np.array([p_o + R_o @ surface.chart(xi[i]) for i in hold])
    normals = np.array([R_o @ surface.normal(xi[i]) for i in hold])
    soft = np.array([fingers[i].contact_type.value == "soft_finger" for i in hold])
    weight = np.concatenate([mass * gravity, np.zeros(3)])
    plan = plan_holding_forces_spatial(
        points, normals, p_o, forces[hold], weight, soft=soft, f_min=f_min
    )
    N = len(fingers)
    f0 = np.zeros(N)
    f0[hold] = plan.normal
    delta_l = np.full(N, -gap)
    delta_l[hold] = [pad.compression_for_force(f) for f in plan.normal]
    state = GraspSystem(robot, fingers).solve_grasp(p_o, R_o, xi, delta_l, guess)
    return state, f0
