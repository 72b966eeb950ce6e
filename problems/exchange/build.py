"""The exchange's system built from its validated parameters (section 5): the Pinocchio model
of the two grippers, the object surface, the four extended fingers with their contact types,
the grasp with all four tips in contact and the initial state."""

from __future__ import annotations

from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact import GraspSystem, SoftPad
from hqp_dex.contact.equilibrium import antipodal_pair
from hqp_dex.exceptions import HqpDexError, ScenarioError
from hqp_dex.robots import FingerSpec, GripperSpec, RobotModel, build_planar_grippers
from hqp_dex.scenario import ScenarioData
from hqp_dex.scenario.grasp import (
    GraspScene,
    check_safe,
    extended_fingers,
    holding_tips,
    initial_state,
    place_grasp,
)
from hqp_dex.spaces import PLANAR
from hqp_dex.surfaces import Ellipse, FourierStarCurve, Surface

FloatArray = NDArray[np.float64]

__all__ = ["ExchangeSystem", "build_exchange", "manipulability_thresholds", "safe_joint_ranges"]


class ExchangeSystem(GraspScene):
    """The built case study (a :class:`~hqp_dex.scenario.grasp.GraspScene`): the two grippers
    (14 joints, finger frames ``f1..f4``), the irregular object, the four extended fingers,
    the grasp with every tip in contact and the initial state (tips 1-2 holding)."""


S = TypeVar("S", bound=ExchangeSystem)


def build_exchange(data: ScenarioData, cls: type[S]) -> S:
    """Build the system described by validated scenario data (cross-field checks here).

    Raises:
        ScenarioError: inconsistent fields (e.g. a finger numbered twice, a posture of the
            wrong length, an object that does not fit its definition, a grasp that cannot be
            reached or leaves the safe joint range).
    """
    src = data.source
    robot = _build_robot(data)
    surface = _build_surface(data)
    v = data.values
    pad = SoftPad(v["pads"]["rest_length"], v["pads"]["stiffness"], v["pads"]["damping"])
    n_tips = len(robot.finger_frames)
    fingers = extended_fingers(data, surface, pad, n_tips)
    system = GraspSystem(robot, fingers)
    g = v["grasp"]
    for key, size in (("xi", n_tips), ("force", n_tips), ("posture", robot.nq)):
        if g[key].shape != (size,):
            raise ScenarioError(
                f"grasp.{key}", f"expected {size} values but got {g[key].size}", src
            )
    xi = g["xi"].reshape(n_tips, 1).copy()
    pair = [int(k) for k in np.asarray(g["antipodal"]).ravel()]
    if pair:
        if len(pair) != 2 or any(k < 1 or k > n_tips for k in pair):
            raise ScenarioError("grasp.antipodal", f"expected two tip numbers but got {pair}", src)
        idx = [k - 1 for k in pair]
        try:
            xi[idx] = antipodal_pair(surface, xi[idx])
        except HqpDexError as exc:
            raise ScenarioError(
                "grasp.antipodal", f"no antipodal pair near grasp.xi: {exc}", src
            ) from None
    forces = g["force"]
    p_o = v["object"]["position"]
    R_o = PLANAR.rotation(np.array([v["object"]["angle"]]))
    grasp = place_grasp(system, p_o, R_o, xi, forces, g["posture"], src)
    lo, hi = safe_joint_ranges(data, robot)
    manipulability_thresholds(data, n_tips)
    check_safe(grasp, robot, lo, hi, "grasp.posture", src)
    # initial state: holding tips in contact with planned forces, the others at a distance
    holding = holding_tips(data, fingers)
    takers = [int(k) - 1 for k in np.asarray(v["handover"]["takers"]).ravel()]
    if not takers or any(k < 0 or k >= n_tips or k in holding for k in takers):
        raise ScenarioError(
            "handover.takers",
            f"expected tips among 1..{n_tips} that do not hold at the start, "
            f"got {[k + 1 for k in takers]}",
            src,
        )
    ho = v["handover"]
    if not ho["end"] > ho["start"] + ho["transfer_time"]:
        raise ScenarioError("handover.end", "expected the end after start + transfer_time", src)
    mass = float(v["object"]["mass"])
    gravity = np.asarray(v["robot"]["gravity"], dtype=np.float64)
    initial, initial_forces = initial_state(
        data, system, grasp, p_o, R_o, xi, forces, holding, mass, gravity
    )
    check_safe(initial, robot, lo, hi, "initial", src)
    return cls(
        data=data,
        robot=robot,
        surface=surface,
        pad=pad,
        fingers=fingers,
        system=system,
        object_position=np.asarray(p_o, dtype=np.float64),
        object_rotation=R_o,
        grasp=grasp,
        desired_forces=np.asarray(forces, dtype=np.float64),
        holding=holding,
        initial=initial,
        initial_forces=initial_forces,
        object_mass=mass,
        object_inertia=float(v["object"]["inertia"]),
        gravity=gravity,
    )


def safe_joint_ranges(data: ScenarioData, robot: RobotModel) -> tuple[FloatArray, FloatArray]:
    """The safe range of eq. (33) of every joint [rad], ``(nq,)`` each: ``tasks.safe_joint_range``,
    except for the joints named in ``tasks.joint_ranges``.

    Raises:
        ScenarioError: an unknown joint, a joint named twice, or a range with lower >= upper.
    """
    v = data.values["tasks"]
    lo0, hi0 = (float(x) for x in v["safe_joint_range"])
    if not lo0 < hi0:
        raise ScenarioError("tasks.safe_joint_range", "expected lower < upper", data.source)
    lo, hi = np.full(robot.nq, lo0), np.full(robot.nq, hi0)
    seen: set[str] = set()
    for k, entry in enumerate(v["joint_ranges"]):
        name = entry["joint"]
        field = f"tasks.joint_ranges[{k}]"
        if name not in robot.joint_names:
            raise ScenarioError(
                f"{field}.joint",
                f"unknown joint {name!r}; expected one of {list(robot.joint_names)}",
                data.source,
            )
        if name in seen:
            raise ScenarioError(f"{field}.joint", f"joint {name!r} is given twice", data.source)
        seen.add(name)
        a, b = (float(x) for x in entry["range"])
        if not a < b:
            raise ScenarioError(
                f"{field}.range", f"expected lower < upper, got {a!r}, {b!r}", data.source
            )
        j = robot.joint_names.index(name)
        lo[j], hi[j] = a, b
    return lo, hi


def manipulability_thresholds(data: ScenarioData, n_fingers: int) -> FloatArray:
    """``w_bar`` of every finger (eqs. 29-30), ``(N,)``: ``tasks.manipulability_thresholds``
    if given, else ``tasks.manipulability_threshold`` for all.

    Raises:
        ScenarioError: not one threshold per finger.
    """
    v = data.values["tasks"]
    per = v["manipulability_thresholds"]
    if per is None:
        return np.full(n_fingers, float(v["manipulability_threshold"]))
    w = np.asarray(per, dtype=np.float64)
    if w.shape != (n_fingers,):
        raise ScenarioError(
            "tasks.manipulability_thresholds",
            f"expected one value per finger ({n_fingers}) but got {w.size}",
            data.source,
        )
    return w


def _build_robot(data: ScenarioData) -> RobotModel:
    r = data.values["robot"]
    src = data.source
    L, m = r["link_length"], r["link_mass"]
    specs = []
    seen: list[int] = []
    for k, g in enumerate(r["grippers"]):
        tips = [int(t) for t in g["fingers"]]
        angles = g["finger_base_angles"]
        if len(angles) != len(tips):
            raise ScenarioError(
                f"robot.grippers[{k}].finger_base_angles",
                f"expected one angle per finger ({len(tips)}) but got {len(angles)}",
                src,
            )
        seen += tips
        fingers = tuple(
            FingerSpec(
                f"f{t}",
                (L,) * int(g["finger_joints"]),
                (m,) * int(g["finger_joints"]),
                float(a),
                rotor_inertia=float(r["finger_rotor_inertia"]),
            )
            for t, a in zip(tips, angles, strict=True)
        )
        specs.append(
            GripperSpec(
                name=g["name"],
                base_position=(float(g["base_position"][0]), float(g["base_position"][1])),
                base_angle=float(g["base_angle"]),
                trunk_lengths=(L,) * int(g["trunk_joints"]),
                trunk_masses=(m,) * int(g["trunk_joints"]),
                fingers=fingers,
                joint_limit=float(r["joint_limit"]),
                link_radius=float(r["link_radius"]),
                rotor_inertia=float(r["trunk_rotor_inertia"]),
            )
        )
    if sorted(seen) != list(range(1, len(seen) + 1)):
        raise ScenarioError(
            "robot.grippers",
            f"tips should be numbered 1..{len(seen)} once each but got {seen}",
            src,
        )
    robot = build_planar_grippers(specs, gravity=tuple(r["gravity"]), name="exchange_grippers")
    # finger frames in tip order (f1, f2, ...), whatever the gripper order
    order = sorted(robot.finger_frames, key=lambda n: int(n[1:]))
    return RobotModel(robot.model, PLANAR, order, robot.palm_frames, name=robot.name)


def _build_surface(data: ScenarioData) -> Surface:
    o = data.values["object"]
    src = data.source
    try:
        if o["shape"] == "fourier_star":
            if o["a0"] is None:
                raise ScenarioError("object.a0", "required for shape 'fourier_star'", src)
            return FourierStarCurve(o["a0"], o["a"], o["b"], name="irregular_object")
        if o["semi_axes"] is None:
            raise ScenarioError("object.semi_axes", "required for shape 'ellipse'", src)
        return Ellipse(*o["semi_axes"], name="ellipse_object")
    except ScenarioError:
        raise
    except HqpDexError as exc:
        raise ScenarioError("object", str(exc), src) from None
