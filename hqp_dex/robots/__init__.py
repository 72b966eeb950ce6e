"""Robot models on Pinocchio (section 2.1): placements, Jacobians (eqs. 2-3), kinematic
Hessians and gravity torques, in the planar or the spatial space; and the same quantities as
CasADi expressions derived from the Pinocchio model (:class:`SymbolicKinematics`)."""

from hqp_dex.robots.builders import (
    FingerSpec,
    GripperSpec,
    build_dual_arm_hands,
    build_planar_grippers,
    build_spatial_arm_finger,
    rod_inertia,
)
from hqp_dex.robots.robot import RobotModel
from hqp_dex.robots.symbolic import SUPPORTED_JOINTS, SymbolicKinematics

__all__ = [
    "SUPPORTED_JOINTS",
    "FingerSpec",
    "GripperSpec",
    "RobotModel",
    "SymbolicKinematics",
    "build_dual_arm_hands",
    "build_planar_grippers",
    "build_spatial_arm_finger",
    "rod_inertia",
]
