"""The controller (sections 3-4): first stage eq. (15) (closed-loop inverse kinematics),
second stage eq. (16) (parallel force/position control), online force planning, and the
two-stage controller that combines them."""

from hqp_dex.control.clik import ClikTerms, ClosedLoopIK, pose_error
from hqp_dex.control.force_planner import HoldingForcePlan, plan_holding_forces
from hqp_dex.control.force_position import ForcePositionGains, ParallelForcePosition
from hqp_dex.control.two_stage import ControllerConfig, TickInfo, TwoStageController

__all__ = [
    "ClikTerms",
    "ClosedLoopIK",
    "ControllerConfig",
    "ForcePositionGains",
    "HoldingForcePlan",
    "ParallelForcePosition",
    "TickInfo",
    "TwoStageController",
    "plan_holding_forces",
    "pose_error",
]
