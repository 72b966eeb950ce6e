"""Joint-position (posture) task: ``sigma = q_S`` for a set ``S`` of active joints.

Not one of the paper's tasks; a plain posture task for tests and studies (e.g. to drive a joint
towards its limit and watch the supervisor of section 4 act). ``desired`` may be changed
between ticks to follow a trajectory.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from hqp_dex.tasks.task import Task, TaskContext, TaskValue

__all__ = ["JointPosition"]


class JointPosition(Task):
    """``sigma = q[joints]`` with desired joint values [rad]."""

    equation = "posture (not in the paper)"

    def __init__(
        self,
        joints: Sequence[int],
        desired: Sequence[float],
        *,
        name: str = "posture",
        gain: float = 1.0,
        max_rate: float | None = None,
    ) -> None:
        super().__init__(
            name,
            len(joints),
            gain=gain,
            desired=np.asarray(desired, dtype=np.float64),
            max_rate=max_rate,
        )
        self.joints = np.asarray(joints, dtype=np.int64)

    def compute(self, ctx: TaskContext) -> TaskValue:
        J = np.zeros((self.dim, ctx.n))
        J[np.arange(self.dim), self.joints] = 1.0
        return TaskValue(ctx.q[self.joints].copy(), J)
