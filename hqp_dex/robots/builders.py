"""Builders of the robots used by hqp_dex (Pinocchio models).

- :func:`build_planar_grippers`: the case study's system (section 5, Fig. 3): identical planar
  grippers, each a trunk of revolute joints that branches at the palm into fingers. With the
  defaults of the exchange scenario: two grippers of 3 trunk + 2 x 2 finger joints, 14 active
  joints and 4 fingertips.
- :func:`build_spatial_arm_finger`: one spatial finger chain (a 4-joint finger on a 7-joint
  arm) that exercises the spatial code path.
- :func:`build_dual_arm_hands`: the bimanual system of the paper's Fig. 1 (section 2.1): a
  3-joint torso carrying two 7-joint arms (``z y z y z y z``, DLR/KUKA-like), each ending in a
  hand of three 4-joint fingers (abduction, three flexions), 41 active joints and six
  fingertips.

Links are uniform slender rods along their local ``x`` axis (spatial: along the joint-to-joint
offset); the inertia of a rod of mass ``m`` and length ``L`` about its centre is ``m L^2/12``
about the two axes normal to it and ``m r^2/2`` about its axis (radius ``r``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.spaces import PLANAR, SPATIAL

__all__ = [
    "FingerSpec",
    "GripperSpec",
    "build_dual_arm_hands",
    "build_planar_grippers",
    "build_spatial_arm_finger",
    "rod_inertia",
]


def rod_inertia(
    mass: float, length: float, axis: Sequence[float], radius: float = 0.01
) -> pin.Inertia:
    """Inertia of a uniform rod from the origin to ``length * axis`` (unit ``axis``).

    Args:
        mass: [kg].
        length: [m].
        axis: direction of the rod in the body frame.
        radius: [m].
    """
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    I_axis = 0.5 * mass * radius**2
    I_normal = mass * length**2 / 12.0 + 0.25 * mass * radius**2
    I_com = I_normal * np.eye(3) + (I_axis - I_normal) * np.outer(a, a)
    return pin.Inertia(mass, 0.5 * length * a, I_com)


@dataclass(frozen=True)
class FingerSpec:
    """One planar finger: a chain of revolute joints attached at the palm.

    Attributes:
        name: Name of the finger frame ``Sigma_f`` at its distal end (e.g. ``"f1"``).
        link_lengths: Length of each phalanx [m] (one joint per phalanx).
        link_masses: Mass of each phalanx [kg].
        base_angle: Angle of the finger's first joint frame with respect to the palm frame
            [rad] (so that ``q = 0`` spreads the fingers).
        rotor_inertia: Reflected inertia of each joint's motor (Pinocchio's ``armature``)
            [kg m^2].
    """

    name: str
    link_lengths: tuple[float, ...]
    link_masses: tuple[float, ...]
    base_angle: float = 0.0
    rotor_inertia: float = 0.0


@dataclass(frozen=True)
class GripperSpec:
    """One planar gripper: a trunk that branches at the palm into fingers.

    Attributes:
        name: Gripper name (prefix of its joint names; the palm frame is ``palm_<name>``).
        base_position: Position of the first trunk joint in the world [m], ``(2,)``.
        base_angle: Orientation of the first trunk joint frame in the world [rad].
        trunk_lengths: Length of each trunk link [m].
        trunk_masses: Mass of each trunk link [kg].
        fingers: The fingers attached at the palm.
        joint_limit: Mechanical joint limit, symmetric, for every joint [rad].
        link_radius: Radius of the rods (only for the inertia) [m].
        rotor_inertia: Reflected motor inertia of each trunk joint (``armature``) [kg m^2].
    """

    name: str
    base_position: tuple[float, float]
    base_angle: float
    trunk_lengths: tuple[float, ...]
    trunk_masses: tuple[float, ...]
    fingers: tuple[FingerSpec, ...]
    joint_limit: float = math.radians(150.0)
    link_radius: float = 0.02
    rotor_inertia: float = 0.0


def _se2(x: float, y: float, angle: float) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", angle), np.array([x, y, 0.0]))


def build_planar_grippers(
    grippers: Sequence[GripperSpec], *, gravity: Sequence[float] = (0.0, -9.81), name: str = ""
) -> RobotModel:
    """Build planar grippers as one Pinocchio model in the ``x-y`` plane.

    Joint order in ``q``: gripper by gripper, trunk joints then each finger's joints.
    Joint names: ``<gripper>_trunk<k>`` and ``<finger>_j<k>`` (``k`` from 1). Frames: the finger
    frames ``<finger>`` at the distal end of each finger, the palm frames ``palm_<gripper>`` at
    the branching point, and ``base_<gripper>``.

    Args:
        grippers: The gripper specifications.
        gravity: Gravity in the plane [m/s^2], ``(g_x, g_y)``.
        name: Model name.

    Raises:
        ModelError: inconsistent specification (lengths and masses of different sizes,
            non-positive lengths or masses, duplicated names).
    """
    model = pin.Model()
    model.name = name or "planar_grippers"
    finger_frames: list[str] = []
    palm_frames: list[str] = []
    armature: list[float] = []
    seen: set[str] = set()
    for g in grippers:
        _check_links(g.name, g.trunk_lengths, g.trunk_masses)
        if g.name in seen:
            raise ModelError(f"duplicated gripper name {g.name!r}")
        seen.add(g.name)
        placement = _se2(g.base_position[0], g.base_position[1], g.base_angle)
        model.addFrame(pin.Frame(f"base_{g.name}", 0, placement, pin.FrameType.OP_FRAME))
        parent = 0
        for k, (L, m) in enumerate(zip(g.trunk_lengths, g.trunk_masses, strict=True), start=1):
            parent = _add_rz(model, parent, placement, f"{g.name}_trunk{k}", g.joint_limit)
            armature.append(g.rotor_inertia)
            model.appendBodyToJoint(
                parent, rod_inertia(m, L, (1, 0, 0), g.link_radius), pin.SE3.Identity()
            )
            placement = _se2(L, 0.0, 0.0)
        palm = f"palm_{g.name}"
        model.addFrame(pin.Frame(palm, parent, placement, pin.FrameType.OP_FRAME))
        palm_frames.append(palm)
        palm_joint, palm_placement = parent, placement
        for f in g.fingers:
            _check_links(f.name, f.link_lengths, f.link_masses)
            if f.name in seen:
                raise ModelError(f"duplicated finger name {f.name!r}")
            seen.add(f.name)
            parent = palm_joint
            placement = palm_placement * _se2(0.0, 0.0, f.base_angle)
            for k, (L, m) in enumerate(zip(f.link_lengths, f.link_masses, strict=True), start=1):
                parent = _add_rz(model, parent, placement, f"{f.name}_j{k}", g.joint_limit)
                armature.append(f.rotor_inertia)
                model.appendBodyToJoint(
                    parent, rod_inertia(m, L, (1, 0, 0), g.link_radius), pin.SE3.Identity()
                )
                placement = _se2(L, 0.0, 0.0)
            model.addFrame(pin.Frame(f.name, parent, placement, pin.FrameType.OP_FRAME))
            finger_frames.append(f.name)
    model.gravity = pin.Motion(np.array([gravity[0], gravity[1], 0.0, 0.0, 0.0, 0.0]))
    model.armature = np.array(armature)
    return RobotModel(model, PLANAR, finger_frames, palm_frames, name=model.name)


def _add_rz(model: pin.Model, parent: int, placement: pin.SE3, name: str, limit: float) -> int:
    return _add_revolute(model, parent, placement, name, "z", (-limit, limit))


def _check_links(name: str, lengths: Sequence[float], masses: Sequence[float]) -> None:
    if len(lengths) != len(masses) or len(lengths) == 0:
        raise ModelError(
            f"{name}: expected as many link masses as link lengths (at least one), but got "
            f"{len(lengths)} lengths and {len(masses)} masses"
        )
    for v in (*lengths, *masses):
        if not (math.isfinite(v) and v > 0):
            raise ModelError(f"{name}: link lengths and masses should be positive, got {v}")


def build_spatial_arm_finger(
    *,
    arm_offsets: Sequence[float] = (0.31, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078),
    finger_lengths: Sequence[float] = (0.05, 0.045, 0.035, 0.025),
    arm_mass: float = 2.0,
    finger_mass: float = 0.05,
    joint_limit: float = math.radians(170.0),
    finger_frame: str = "tip",
) -> RobotModel:
    """A 7-joint arm (axes ``z y z y z y z``, a DLR/KUKA-like layout) ending in a palm with one
    4-joint finger (abduction about ``z``, three flexions about ``y``).

    Args:
        arm_offsets: Offset along ``z`` from each arm joint to the next (and to the palm) [m].
        finger_lengths: Offset along ``x`` of each finger joint to the next (and to the tip)
            [m]; the first is the palm-to-finger-base offset.
        arm_mass, finger_mass: Mass of each arm link / phalanx [kg].
        joint_limit: Symmetric joint limit [rad].
        finger_frame: Name of the fingertip frame.
    """
    model = pin.Model()
    model.name = "spatial_arm_finger"
    parent, placement = 0, pin.SE3.Identity()
    for k, ax in enumerate(_ARM_AXES, start=1):
        parent, placement = _add_link(
            model, parent, placement, f"arm_j{k}", ax, (-joint_limit, joint_limit),
            arm_mass, arm_offsets[k - 1], (0, 0, 1), 0.05,
        )  # fmt: skip
    model.addFrame(pin.Frame("palm", parent, placement, pin.FrameType.OP_FRAME))
    placement = placement * pin.SE3(np.eye(3), np.array([finger_lengths[0], 0.0, 0.0]))
    for k, ax in enumerate(_FINGER_AXES, start=1):
        L = finger_lengths[k] if k < len(finger_lengths) else finger_lengths[-1]
        parent, placement = _add_link(
            model, parent, placement, f"finger_j{k}", ax, (-joint_limit, joint_limit),
            finger_mass, L, (1, 0, 0), 0.008,
        )  # fmt: skip
    model.addFrame(pin.Frame(finger_frame, parent, placement, pin.FrameType.OP_FRAME))
    return RobotModel(model, SPATIAL, [finger_frame], ["palm"], name=model.name)


def _add_revolute(
    model: pin.Model,
    parent: int,
    placement: pin.SE3,
    name: str,
    axis: str,
    limits: tuple[float, float],
) -> int:
    """A revolute joint about the local ``axis`` with position ``limits`` [rad]."""
    joint = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}[axis]()
    jid = model.addJoint(
        parent,
        joint,
        placement,
        name,
        np.array([1e3]),
        np.array([1e3]),
        np.array([limits[0]]),
        np.array([limits[1]]),
    )
    return int(jid)


_ARM_AXES = ("z", "y", "z", "y", "z", "y", "z")  # a DLR/KUKA-like 7-joint arm
_FINGER_AXES = ("z", "y", "y", "y")  # abduction, three flexions


def _add_link(
    model: pin.Model,
    parent: int,
    placement: pin.SE3,
    name: str,
    axis: str,
    limits: tuple[float, float],
    mass: float,
    offset: float,
    direction: tuple[float, float, float],
    radius: float,
) -> tuple[int, pin.SE3]:
    """A revolute joint about the local ``axis`` with ``limits`` [rad] at ``placement``, its
    link a rod of ``mass`` [kg] along ``direction`` of length ``offset`` [m] (at least 1 mm
    for the inertia), and the placement of the next joint (``offset`` along ``direction``)."""
    jid = _add_revolute(model, parent, placement, name, axis, limits)
    L = max(offset, 1e-3)
    model.appendBodyToJoint(jid, rod_inertia(mass, L, direction, radius), pin.SE3.Identity())
    return jid, pin.SE3(np.eye(3), offset * np.asarray(direction, dtype=np.float64))


#: The three fingers of a hand of :func:`build_dual_arm_hands`: name suffix, base position in
#: the palm frame [m] and rotation of the base about the palm's ``z`` [rad]. Two fingers side
#: by side along the palm's ``x``, and a thumb facing them; all curl towards the palm's ``+z``.
HAND_FINGERS: tuple[tuple[str, tuple[float, float, float], float], ...] = (
    ("f1", (0.04, 0.025, 0.0), 0.0),
    ("f2", (0.04, -0.025, 0.0), 0.0),
    ("f3", (-0.04, 0.0, 0.0), math.pi),
)


def build_dual_arm_hands(
    *,
    torso_offsets: Sequence[float] = (0.15, 0.0, 0.45),
    shoulder_width: float = 0.5,
    arm_offsets: Sequence[float] = (0.31, 0.0, 0.4, 0.0, 0.39, 0.0, 0.078),
    phalanx_lengths: Sequence[float] = (0.01, 0.045, 0.035, 0.025),
    torso_mass: float = 8.0,
    arm_mass: float = 2.0,
    finger_mass: float = 0.05,
    arm_limit: float = math.radians(170.0),
    torso_limit: float = math.radians(90.0),
    abduction_limit: float = math.radians(30.0),
    flexion_range: tuple[float, float] = (math.radians(-20.0), math.radians(110.0)),
    rotor_inertia: float = 0.0,
) -> RobotModel:
    """The bimanual system of Fig. 1 (section 2.1): a torso, two arms, two three-fingered hands.

    The torso has three joints (``z``, then two about ``y``) with the given offsets along its
    ``z``; at its top a shoulder frame carries the right arm (at ``-shoulder_width/2`` along
    ``y``) and the left arm (at ``+shoulder_width/2``), each mounted with its first axis
    pointing sideways, away from the torso. Each arm has seven joints (axes
    ``z y z y z y z`` with the offsets ``arm_offsets`` along its ``z``, a DLR/KUKA-like
    layout) and ends in a palm frame (``r_palm``, ``l_palm``). Each hand has the three fingers
    of ``HAND_FINGERS``, each of four joints: an abduction about its base ``z`` and three
    flexions about ``y``, phalanges along ``x``. The finger frames ``Sigma_f`` (where the pads
    are attached) are the distal ends: ``r_f1, r_f2, r_f3, l_f1, l_f2, l_f3``, in that order.
    Joint names: ``torso_j1..3``, ``r_arm_j1..7``, ``r_f1_j1..4``, ..., ``l_f3_j1..4``.

    With the defaults, 41 active joints (3 + 2 x (7 + 3 x 4)), six fingers, and every finger's
    chain (eq. 1) is torso, arm and finger: 14 joints.

    Args:
        torso_offsets: Offset along ``z`` from each torso joint to the next (and to the
            shoulders) [m].
        shoulder_width: Distance between the two arms' bases [m].
        arm_offsets: Offset along ``z`` from each arm joint to the next (and to the palm) [m].
        phalanx_lengths: Offset along ``x`` from the finger's base (abduction) joint to the
            first flexion, and the length of each phalanx [m] (four values).
        torso_mass, arm_mass, finger_mass: Mass of each torso link, arm link, phalanx [kg].
        arm_limit, torso_limit: Symmetric joint limits [rad].
        abduction_limit: Symmetric limit of the fingers' abduction [rad].
        flexion_range: Limits of the fingers' flexions [rad].
        rotor_inertia: Reflected motor inertia of every joint (``armature``) [kg m^2].

    Raises:
        ModelError: non-positive lengths or masses, or wrong numbers of offsets.
    """
    if len(torso_offsets) != 3 or len(arm_offsets) != 7 or len(phalanx_lengths) != 4:
        raise ModelError(
            "dual arm/hands: expected 3 torso offsets, 7 arm offsets and 4 phalanx lengths but "
            f"got {len(torso_offsets)}, {len(arm_offsets)} and {len(phalanx_lengths)}"
        )
    _check_links("dual arm/hands phalanges", phalanx_lengths, [finger_mass] * 4)
    _check_links("dual arm/hands torso", [max(t, 1e-3) for t in torso_offsets], [torso_mass] * 3)
    if not (shoulder_width > 0 and arm_mass > 0 and math.isfinite(arm_mass)):
        raise ModelError(
            f"dual arm/hands: expected a positive shoulder width and arm mass but got "
            f"{shoulder_width!r} and {arm_mass!r}"
        )
    lo, hi = flexion_range
    if not lo < hi:
        raise ModelError(
            f"dual arm/hands: expected flexion_range low < high but got {flexion_range}"
        )
    model = pin.Model()
    model.name = "dual_arm_hands"
    parent, placement = 0, pin.SE3.Identity()
    for k, ax in enumerate(("z", "y", "y"), start=1):
        parent, placement = _add_link(
            model, parent, placement, f"torso_j{k}", ax, (-torso_limit, torso_limit),
            torso_mass, torso_offsets[k - 1], (0, 0, 1), 0.1,
        )  # fmt: skip
    torso, shoulders = parent, placement
    model.addFrame(pin.Frame("shoulders", torso, shoulders, pin.FrameType.OP_FRAME))
    fingers: list[str] = []
    palms: list[str] = []
    # flexions curl the finger towards the palm's +z: negative angles about y
    finger_limits = [(-abduction_limit, abduction_limit)] + [(-hi, -lo)] * 3
    for side, sign in (("r", -1.0), ("l", 1.0)):
        # the arm's base z points sideways, away from the torso (along sign * y)
        placement = shoulders * pin.SE3(
            pin.utils.rotate("x", -sign * math.pi / 2),
            np.array([0.0, sign * shoulder_width / 2, 0.0]),
        )
        parent = torso
        for k, ax in enumerate(_ARM_AXES, start=1):
            parent, placement = _add_link(
                model, parent, placement, f"{side}_arm_j{k}", ax, (-arm_limit, arm_limit),
                arm_mass, arm_offsets[k - 1], (0, 0, 1), 0.05,
            )  # fmt: skip
        wrist, palm = parent, placement
        model.addFrame(pin.Frame(f"{side}_palm", wrist, palm, pin.FrameType.OP_FRAME))
        palms.append(f"{side}_palm")
        for fname, base, yaw in HAND_FINGERS:
            parent = wrist
            placement = palm * pin.SE3(pin.utils.rotate("z", yaw), np.array(base))
            for k, ax in enumerate(_FINGER_AXES, start=1):
                parent, placement = _add_link(
                    model, parent, placement, f"{side}_{fname}_j{k}", ax, finger_limits[k - 1],
                    finger_mass, phalanx_lengths[k - 1], (1, 0, 0), 0.008,
                )  # fmt: skip
            model.addFrame(pin.Frame(f"{side}_{fname}", parent, placement, pin.FrameType.OP_FRAME))
            fingers.append(f"{side}_{fname}")
    if rotor_inertia:
        model.armature = np.full(model.nv, float(rotor_inertia))
    return RobotModel(model, SPATIAL, fingers, palms, name=model.name)
