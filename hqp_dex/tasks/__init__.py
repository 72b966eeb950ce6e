"""Secondary tasks of the first stage (section 3.1, case study section 5.1), one per file."""

from hqp_dex.tasks.equilibrium import FrictionlessForceResidual, FrictionlessMomentResidual
from hqp_dex.tasks.joint_position import JointPosition
from hqp_dex.tasks.manipulability import Manipulability, manipulability
from hqp_dex.tasks.palm_distance import PalmDistance
from hqp_dex.tasks.task import Task, TaskContext, TaskValue

__all__ = [
    "FrictionlessForceResidual",
    "FrictionlessMomentResidual",
    "JointPosition",
    "Manipulability",
    "PalmDistance",
    "Task",
    "TaskContext",
    "TaskValue",
    "manipulability",
]
