"""Robot models on Pinocchio (section 2.1): placements, Jacobians (eqs. 2-3), kinematic
Hessians and gravity torques, in the planar or the spatial space."""

from hqp_dex.robots.builders import (
    FingerSpec,
    GripperSpec,
    build_planar_grippers,
    build_spatial_arm_finger,
    rod_inertia,
)
from hqp_dex.robots.robot import RobotModel

__all__ = [
    "FingerSpec",
    "GripperSpec",
    "RobotModel",
    "build_planar_grippers",
    "build_spatial_arm_finger",
    "rod_inertia",
]
