"""Constraints of the first stage as cost functions (section 3.1, eqs. 18-19; case study
section 5.1, eqs. 33-35), one per file."""

from hqp_dex.constraints.collision import FingerCollision, finger_distances
from hqp_dex.constraints.cost import ConstraintCost, CostValue, WeightedCostSum
from hqp_dex.constraints.joint_limits import JointLimits

__all__ = [
    "ConstraintCost",
    "CostValue",
    "FingerCollision",
    "JointLimits",
    "WeightedCostSum",
    "finger_distances",
]
