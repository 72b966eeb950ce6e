"""What the two-stage controller needs of a resolver of its secondary tasks.

The first stage of section 3.1 resolves the main task of eq. (15) and the secondary tasks
under the constraints. Two resolvers implement :class:`Resolver`, and the two-stage
controller takes either without knowing which:

- :class:`hqp_dex.control.supervisor.Supervisor`: the complete law of section 4.2 (eq. 17
  with the constraint gradient of eqs. 18-19) under the three-layer supervisor (eqs. 20-24);
- :class:`hqp_dex.control.hqp_stage.HQPStage`: a hierarchy of QPs solved every tick.

Both take a list of tasks (:class:`hqp_dex.tasks.Task`) and a list of limits
(:class:`hqp_dex.constraints.Limit`) and consume them through their protocols only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.tasks.task import Task, TaskContext

FloatArray = NDArray[np.float64]

__all__ = ["MainTask", "Resolver", "ResolverTick", "TaskEvent", "switch_backend", "unique_tasks"]


@dataclass
class TaskEvent:
    """An event of the first stage (an insertion or removal of a task, a contact, a phase,
    a solver failure).

    Attributes:
        t: Time [s].
        task: The task, finger or phase concerned.
        kind: ``"inserted"``, ``"removed"``, ``"contact"``, the phase's name, ``"failure"``, ...
        reason: Why (the equation and the values that decided it).
        C_predicted: The predicted ``C_Sigma`` of eq. (21) or (24), when it decided.
        P: The criteria ``P_h`` of eq. (22) of the candidate tasks (removals).
    """

    t: float
    task: str
    kind: str
    reason: str
    C_predicted: float | None = None
    P: dict[str, float] = field(default_factory=dict)

    def as_dict(self) -> dict[str, object]:
        return {
            "t": self.t,
            "task": self.task,
            "kind": self.kind,
            "reason": self.reason,
            "C_predicted": self.C_predicted,
            "P": self.P,
        }


@dataclass
class ResolverTick:
    """What one tick of a resolver computed.

    Attributes:
        qdot: ``q~_dot`` of the first stage, ``(n,)``.
        rho: Per task, its transition gain.
        in_stack: Per task, whether it is in the stack.
        sigma: Per task, its value (NaN when not applicable).
        C: ``C_Sigma`` at the current configuration.
        C_predicted: ``C_Sigma`` at the prediction of eq. (20) (NaN for a resolver that
            predicts nothing).
        events: Events of this tick.
        extras: Resolver-specific scalars of the tick (recorded as channels of the same name;
            the HQP first stage puts its hard-level violation there).
    """

    qdot: FloatArray
    rho: FloatArray
    in_stack: NDArray[np.bool_]
    sigma: list[FloatArray]
    C: float
    C_predicted: float
    events: list[TaskEvent]
    extras: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class MainTask:
    """The main task of eq. (15) at one tick, as a resolver of the secondary tasks sees it.

    Attributes:
        J: ``[J~; J_a]``: the grasp closure (``closure_rows`` rows), then ``dim_p`` position
            rows per free tip, ``(r, n)`` (``r = 0`` without a grasp).
        velocity: The analytical main-task velocity ``J~^+ G^T (v~_od + K_o e~_o)`` plus the
            free tips' motion in its null space, ``(n,)``.
        w_inv: Diagonal of ``W^-1`` of the weighted pseudo-inverses (``None``: unweighted).
        closure_rows: Rows of ``J`` that are the closure (``None``: all).
        free_tips: Indices of the free tips whose rows follow, in order.
        N: The weighted null-space projector of ``J``, ``(n, n)``, when the caller has it.

    The analytical law keeps ``J`` as one block and needs only ``J``, ``velocity`` and
    ``w_inv``; the hierarchy of :class:`hqp_dex.control.hqp_stage.HQPStage` makes levels of
    the closure and the free tips' rows.
    """

    J: FloatArray
    velocity: FloatArray
    w_inv: FloatArray | None = None
    closure_rows: int | None = None
    free_tips: tuple[int, ...] = ()
    N: FloatArray | None = None


def unique_tasks(tasks: Sequence[Task]) -> tuple[Task, ...]:
    """The tasks as a tuple; a clear error when two share a name (names key the logs)."""
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        raise ModelError(f"task names should be unique but got {names}")
    return tuple(tasks)


class Resolver(Protocol):
    """A resolver of the first stage's secondary tasks.

    Attributes:
        name: Short name, the key of its :meth:`statistics` in a run's summary.
        tasks: The secondary tasks in priority order.
        events: Every event since the last :meth:`reset`.

    A resolver may also have ``limits`` (its limits) and ``use_backend(robot, backend)``
    (evaluate the fused forms of its tasks and limits, :func:`switch_backend`), as both of
    the project's do; the two-stage controller and ``hqp-dex codegen`` use them when present.
    """

    name: str
    tasks: tuple[Task, ...]
    events: list[TaskEvent]

    def step(self, t: float, ctx: TaskContext, main: MainTask) -> ResolverTick:
        """One tick at time ``t`` [s]: the first-stage velocity ``q~_dot`` at ``ctx`` with the
        main task ``main`` on top."""
        ...

    def reset(self) -> None:
        """Forget everything of a previous run (transitions, warm starts, events, counts)."""
        ...

    def statistics(self) -> dict[str, object]:
        """Counts of the run so far (JSON-serialisable)."""
        ...


def switch_backend(robot: RobotModel, backend: str, parts: Sequence[object]) -> None:
    """``part.use_backend(robot, backend)`` for every task or limit of ``parts`` that has a
    fused form (those without one stay in Python): what a resolver's ``use_backend`` does
    (the compiled loop, :mod:`hqp_dex.codegen.backend`).

    Raises:
        UnknownNameError: an unknown backend.
        CompileError: ``"c"`` without a working C compiler.
    """
    for part in parts:
        use = getattr(part, "use_backend", None)
        if use is not None:
            use(robot, backend)
