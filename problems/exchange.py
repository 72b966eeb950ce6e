"""The object-exchange case study (section 5): schema of ``exchange.toml`` and its builder.

:func:`load_exchange` reads and validates the scenario file, then builds the system it
describes: the Pinocchio model of the two grippers, the object surface, the four extended
fingers with their contact types, and the grasp with all four tips in contact (section 5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact import ContactType, ExtendedFinger, GraspState, GraspSystem, SoftPad
from hqp_dex.contact.equilibrium import antipodal_pair
from hqp_dex.exceptions import HqpDexError, ScenarioError
from hqp_dex.robots import FingerSpec, GripperSpec, RobotModel, build_planar_grippers
from hqp_dex.scenario import Choice, Quantity, ScenarioData, Table, TableList, Text, load_toml
from hqp_dex.spaces import PLANAR
from hqp_dex.surfaces import Ellipse, FourierStarCurve, Surface

FloatArray = NDArray[np.float64]

__all__ = ["EXCHANGE_FILE", "SCHEMA", "ExchangeScenario", "build_exchange", "load_exchange"]

EXCHANGE_FILE = Path(__file__).with_name("exchange.toml")


def _positive(dimension: str = "dimensionless", **kwargs: Any) -> Quantity:
    """A quantity that must be > 0."""
    return Quantity(dimension, minimum=0.0, exclusive=True, **kwargs)


SCHEMA = Table(
    {
        "scenario": Table(
            {
                "name": Text(),
                "space": Choice(("planar",), doc="the exchange is planar"),
                "description": Text(default=""),
            }
        ),
        "robot": Table(
            {
                "link_length": _positive("length", doc="length of every link"),
                "link_mass": _positive("mass", doc="mass of every link"),
                "link_radius": _positive("length", default=0.02),
                "joint_limit": Quantity("angle", minimum=0.0, maximum=math.pi, exclusive=True),
                "gravity": Quantity("acceleration", shape=(2,)),
                "grippers": TableList(
                    Table(
                        {
                            "name": Text(),
                            "base_position": Quantity("length", shape=(2,)),
                            "base_angle": Quantity("angle"),
                            "trunk_joints": Quantity(integer=True, minimum=1, maximum=10),
                            "finger_joints": Quantity(integer=True, minimum=1, maximum=10),
                            "fingers": Quantity(shape=(None,), integer=True, minimum=1),
                            "finger_base_angles": Quantity("angle", shape=(None,)),
                        }
                    ),
                    min_items=1,
                    max_items=2,
                ),
            }
        ),
        "object": Table(
            {
                "shape": Choice(("fourier_star", "ellipse")),
                "a0": _positive("length", default=None, doc="fourier_star mean radius"),
                "a": Quantity("length", shape=(None,), default=[]),
                "b": Quantity("length", shape=(None,), default=[]),
                "semi_axes": _positive("length", shape=(2,), default=None),
                "mass": _positive("mass"),
                "inertia": _positive("inertia"),
                "position": Quantity("length", shape=(2,)),
                "angle": Quantity("angle"),
            }
        ),
        "pads": Table(
            {
                "rest_length": _positive("length"),
                "stiffness": _positive("stiffness"),
                "damping": Quantity("damping", minimum=0.0),
            }
        ),
        "fingers": TableList(
            Table(
                {
                    "number": Quantity(integer=True, minimum=1),
                    "contact": Choice(tuple(c.value for c in ContactType)),
                }
            ),
            min_items=1,
        ),
        "grasp": Table(
            {
                "xi": Quantity("angle", shape=(None,)),
                "antipodal": Quantity(shape=(None,), integer=True, minimum=1, default=[]),
                "force": Quantity("force", shape=(None,), minimum=0.0),
                "posture": Quantity("angle", shape=(None,)),
            }
        ),
        "tasks": Table(
            {
                "manipulability_threshold": _positive(),
                "safe_joint_range": Quantity("angle", shape=(2,)),
                "joint_limit_gain": _positive(),
                "joint_limit_delta": _positive(),
                "collision_gain": _positive(),
                "collision_distance": _positive("length"),
            }
        ),
        "simulation": Table(
            {
                "duration": _positive("time"),
                "step": _positive("time"),
            }
        ),
    }
)


@dataclass
class ExchangeScenario:
    """The built case study.

    Attributes:
        data: The validated scenario (SI values and provenance).
        robot: The two grippers (14 joints, finger frames ``f1..f4``).
        surface: The object surface.
        pad: The soft pad of every tip.
        fingers: The four extended fingers, in tip order.
        system: The grasp system of all four fingers (eq. 14).
        object_position, object_rotation: Object pose of the grasp configuration.
        grasp: The configuration with all four tips in contact.
        desired_forces: Desired normal forces of the grasp configuration [N], ``(4,)``.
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

    @property
    def name(self) -> str:
        return str(self.data.get("scenario.name"))


def load_exchange(path: str | Path = EXCHANGE_FILE) -> ExchangeScenario:
    """Read, validate and build the exchange scenario (default: the shipped file).

    Raises:
        ScenarioError: an invalid field (named in the message).
    """
    return build_exchange(load_toml(path, SCHEMA))


def build_exchange(data: ScenarioData) -> ExchangeScenario:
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
    numbers = [int(f["number"]) for f in v["fingers"]]
    n_tips = len(robot.finger_frames)
    if sorted(numbers) != list(range(1, n_tips + 1)):
        raise ScenarioError(
            "fingers", f"expected one entry for each tip 1..{n_tips} but got numbers {numbers}", src
        )
    contact = {int(f["number"]): f["contact"] for f in v["fingers"]}
    fingers = tuple(
        ExtendedFinger(f"f{i}", surface, contact[i], pad, name=f"f{i}")
        for i in range(1, n_tips + 1)
    )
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
    try:
        delta_l = np.array([pad.compression_for_force(float(f)) for f in forces])
    except HqpDexError as exc:
        raise ScenarioError("grasp.force", str(exc), src) from None
    p_o = v["object"]["position"]
    R_o = PLANAR.rotation(np.array([v["object"]["angle"]]))
    try:
        grasp = system.solve_grasp(p_o, R_o, xi, delta_l, g["posture"])
    except HqpDexError as exc:
        raise ScenarioError("grasp", f"the grasp cannot be placed: {exc}", src) from None
    lo, hi = v["tasks"]["safe_joint_range"]
    out = np.flatnonzero((grasp.q < lo) | (grasp.q > hi))
    if out.size:
        j = int(out[0])
        raise ScenarioError(
            "grasp.posture",
            f"the placed grasp has joint {robot.joint_names[j]} at "
            f"{math.degrees(grasp.q[j]):.1f} deg, "
            f"outside the safe range [{math.degrees(lo):g}, {math.degrees(hi):g}] deg",
            src,
        )
    return ExchangeScenario(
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
    )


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
                f"f{t}", (L,) * int(g["finger_joints"]), (m,) * int(g["finger_joints"]), float(a)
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
