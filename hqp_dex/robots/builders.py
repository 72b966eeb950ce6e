"""Builders of the robots used by hqp_dex (Pinocchio models).

- :func:`build_planar_grippers`: the case study's system (section 5, Fig. 3): identical planar
  grippers, each a trunk of revolute joints that branches at the palm into fingers. With the
  defaults of the exchange scenario: two grippers of 3 trunk + 2 x 2 finger joints, 14 active
  joints and 4 fingertips.
- :func:`build_spatial_arm_finger`: one spatial finger chain (a 4-joint finger on a 7-joint
  arm) that exercises the spatial code path.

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
    "build_planar_grippers",
    "build_spatial_arm_finger",
    "rod_inertia",
]


def rod_inertia(
    mass: float, length: float, axis: Sequence[float], radius: float = 0.01
) -> pin.Inertia:
    """Inertia of a uniform rod from the origin to ``length * axis`` (unit ``axis``).

    Args:
        mass: [kg]. length: [m]. axis: direction of the rod in the body frame. radius: [m].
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
    return _add_revolute(model, parent, placement, name, "z", limit)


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
    axes = ["z", "y", "z", "y", "z", "y", "z"]
    parent = 0
    placement = pin.SE3.Identity()
    for k, ax in enumerate(axes, start=1):
        parent = _add_revolute(model, parent, placement, f"arm_j{k}", ax, joint_limit)
        L = max(arm_offsets[k - 1], 1e-3)
        model.appendBodyToJoint(
            parent, rod_inertia(arm_mass, L, (0, 0, 1), 0.05), pin.SE3.Identity()
        )
        placement = pin.SE3(np.eye(3), np.array([0.0, 0.0, arm_offsets[k - 1]]))
    model.addFrame(pin.Frame("palm", parent, placement, pin.FrameType.OP_FRAME))
    finger_axes = ["z", "y", "y", "y"]
    placement = placement * pin.SE3(np.eye(3), np.array([finger_lengths[0], 0.0, 0.0]))
    for k, ax in enumerate(finger_axes, start=1):
        parent = _add_revolute(model, parent, placement, f"finger_j{k}", ax, joint_limit)
        L = finger_lengths[k] if k < len(finger_lengths) else finger_lengths[-1]
        model.appendBodyToJoint(
            parent, rod_inertia(finger_mass, L, (1, 0, 0), 0.008), pin.SE3.Identity()
        )
        placement = pin.SE3(np.eye(3), np.array([L, 0.0, 0.0]))
    model.addFrame(pin.Frame(finger_frame, parent, placement, pin.FrameType.OP_FRAME))
    return RobotModel(model, SPATIAL, [finger_frame], ["palm"], name=model.name)


def _add_revolute(
    model: pin.Model, parent: int, placement: pin.SE3, name: str, axis: str, limit: float
) -> int:
    joint = {"x": pin.JointModelRX, "y": pin.JointModelRY, "z": pin.JointModelRZ}[axis]()
    jid = model.addJoint(
        parent,
        joint,
        placement,
        name,
        np.array([1e3]),
        np.array([1e3]),
        np.array([-limit]),
        np.array([limit]),
    )
    return int(jid)
