"""The three-layer task supervisor of section 4 (eqs. 20-24) with smooth transitions (4.2).

- **Lower layer**: the stack of active tasks, resolved by the complete law of section 4.2
  (:func:`hqp_dex.control.redundancy.complete_law`).
- **Intermediate layer** (section 4.1): the configuration at the next tick is predicted,
  ``q^(k+1) = q~(k) + T q~_dot(k)`` (eq. 20); when ``C_Sigma(q^(k+1)) >= C_bar`` (eq. 21) the
  task of the stack with the smallest ``P_h = ||N(J_h) (-grad C_Sigma)||`` (eq. 22) is removed:
  it is the task whose own null space leaves least room to the constraint gradient, the one in
  conflict.

  Three readings the paper leaves implicit: (i) the gradient of eq. (22) is taken at the
  predicted configuration, where the cost is active (inside the safe region it vanishes and
  eq. 22 would not discriminate); (ii) the prediction uses the velocity without the terms of
  tasks already fading out, so that one removal is not followed by others while the first
  fades; (iii) a removal needs the cost to be predicted not to decrease,
  ``C_Sigma(q^(k+1)) >= C_Sigma(q~(k))``: a configuration already beyond the threshold that the
  stack is bringing back does not empty the stack.
- **Upper layer**: a removed task returns when the prediction of its own full step,
  ``q^_h(k+1) = q~(k) + J_h^+ e_h(k)`` (eq. 23), gives ``C_Sigma(q^_h) <= C_underbar`` (eq. 24),
  ``C_underbar < C_bar``.

Transitions (section 4.2): a task's gain is ``rho(t) = 1 - exp(-mu (t - tau))`` after its
insertion at ``tau`` and ``exp(-mu (t - tau'))`` after its removal at ``tau'``. When an event
happens before the previous transition has ended, the transition starts from the current value
(``1 - (1 - rho(tau)) exp(-mu (t - tau))``, ``rho(tau') exp(-mu (t - tau'))``), which is the paper's
formula when ``rho`` was 0 or 1 and keeps ``rho`` continuous otherwise.

Tasks that are not applicable (e.g. the equilibrium residuals before every tip is in contact)
stay out of the stack; when they become applicable they are inserted, with a transition, and
that is logged too. Every event is logged with its time and reason.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.cost import Limit, WeightedCostSum
from hqp_dex.control.redundancy import StackTerm, complete_law, project, weighted_pinv_apply
from hqp_dex.control.resolver import (
    MainTask,
    ResolverTick,
    TaskEvent,
    switch_backend,
    unique_tasks,
)
from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.tasks.task import Task, TaskContext

FloatArray = NDArray[np.float64]

__all__ = ["Supervisor", "SupervisorConfig"]


@dataclass(frozen=True)
class SupervisorConfig:
    """Thresholds and gains of the supervisor.

    Attributes:
        C_bar: Removal threshold ``C_bar`` of eq. (21).
        C_under: Re-insertion threshold ``C_underbar`` of eq. (24) (``< C_bar``).
        mu: ``mu`` of the transitions [1/s] (time constant ``1/mu``).
        k_grad: Gain ``k_grad`` of the constraint gradient in the last null space.
        period: Sampling time ``T`` of eq. (20) [s].
        min_dwell: Minimum time a removed task stays out [s] (0: the paper's rule alone).
        gradient_max_rate: Bound on the norm of the constraint-gradient term [rad/s]
            (``None``: unbounded, the paper's law; see
            :func:`~hqp_dex.control.redundancy.complete_law`).
    """

    C_bar: float
    C_under: float
    mu: float
    k_grad: float
    period: float
    min_dwell: float = 0.0
    gradient_max_rate: float | None = None

    def __post_init__(self) -> None:
        if not self.C_under < self.C_bar:
            raise ModelError(
                f"C_under should be below C_bar but got C_under = {self.C_under!r}, "
                f"C_bar = {self.C_bar!r}"
            )
        for name in ("mu", "period"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ModelError(f"{name} should be finite and positive but got {v!r}")
        if not (math.isfinite(self.k_grad) and self.k_grad >= 0):
            raise ModelError(f"k_grad should be finite and non-negative but got {self.k_grad!r}")
        if not self.min_dwell >= 0:
            raise ModelError(f"min_dwell should be >= 0 but got {self.min_dwell!r}")
        r = self.gradient_max_rate
        if r is not None and not (math.isfinite(r) and r > 0):
            raise ModelError(f"gradient_max_rate should be finite and > 0 but got {r!r}")


@dataclass
class _State:
    in_stack: bool = False
    by_supervisor: bool = False  # removed by the intermediate layer (eligible for eq. 24)
    rho_event: float = 0.0
    t_event: float = -math.inf


class Supervisor:
    """Three-layer supervisor over an ordered list of tasks (highest priority first), a
    :class:`~hqp_dex.control.resolver.Resolver`.

    Args:
        tasks: The secondary tasks in priority order.
        limits: The limits; their cost forms make ``C_Sigma`` (eq. 19, each with its
            ``weight``), or a :class:`~hqp_dex.constraints.WeightedCostSum` made already.
        config: Thresholds and gains.
        robot: The robot; predictions use a copy with its own Pinocchio data.
    """

    name = "supervisor"

    def __init__(
        self,
        tasks: Sequence[Task],
        limits: Sequence[Limit] | WeightedCostSum,
        config: SupervisorConfig,
        robot: RobotModel,
    ) -> None:
        self.tasks = unique_tasks(tasks)
        self.cost = limits if isinstance(limits, WeightedCostSum) else WeightedCostSum(limits)
        self.limits = self.cost.limits
        self.config = config
        self._pred = RobotModel(
            robot.model, robot.space, robot.finger_frames, robot.palm_frames, name=robot.name
        )
        self._state = {t.name: _State() for t in self.tasks}
        self.events: list[TaskEvent] = []

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate the fused forms of the tasks and limits and ``C_Sigma`` with its gradient
        (:meth:`~hqp_dex.constraints.WeightedCostSum.use_backend`) by ``backend``."""
        switch_backend(robot, backend, (*self.tasks, *self.limits))
        self.cost.use_backend(robot, backend)

    def reset(self) -> None:
        """Every task out of the stack and no event (a new run)."""
        self._state = {t.name: _State() for t in self.tasks}
        self.events = []

    def statistics(self) -> dict[str, object]:
        """Insertions and removals so far, by cause."""
        kinds: dict[str, int] = {}
        for e in self.events:
            cause = e.reason.split(":")[0] if e.reason.startswith("eq.") else e.reason
            key = f"{e.kind} ({cause})"
            kinds[key] = kinds.get(key, 0) + 1
        return {"events": kinds, "removals_eq21": kinds.get("removed (eq. (21))", 0)}

    def rho(self, t: float) -> FloatArray:
        """Transition gains of every task at time ``t``."""
        mu = self.config.mu
        out = np.empty(len(self.tasks))
        for k, task in enumerate(self.tasks):
            s = self._state[task.name]
            decay = math.exp(-mu * max(t - s.t_event, 0.0)) if math.isfinite(s.t_event) else 0.0
            out[k] = 1.0 - (1.0 - s.rho_event) * decay if s.in_stack else s.rho_event * decay
        return out

    def _event(
        self, t: float, task: Task, insert: bool, rho_now: float, reason: str, **kw: object
    ) -> TaskEvent:
        s = self._state[task.name]
        s.in_stack = insert
        s.rho_event = rho_now
        s.t_event = t
        ev = TaskEvent(t, task.name, "inserted" if insert else "removed", reason, **kw)  # type: ignore[arg-type]
        self.events.append(ev)
        return ev

    def step(self, t: float, ctx: TaskContext, main: MainTask) -> ResolverTick:
        """One tick: stack resolution, then the removal and insertion layers."""
        J_main, main_velocity, w_inv = main.J, main.velocity, main.w_inv
        cfg = self.config
        n = ctx.n
        nq = ctx.robot.nq
        events: list[TaskEvent] = []
        values = []
        rho = self.rho(t)
        # tasks that became (in)applicable
        for k, task in enumerate(self.tasks):
            ok = task.applicable(ctx)
            s = self._state[task.name]
            if ok and not s.in_stack and not s.by_supervisor and not math.isfinite(s.t_event):
                events.append(self._event(t, task, True, float(rho[k]), "applicable"))
            elif not ok and s.in_stack:
                events.append(self._event(t, task, False, 0.0, "no longer applicable"))
                s.t_event = -math.inf
            values.append(task.compute(ctx) if ok else None)
        rho = self.rho(t)
        C, grad_q = self.cost.value_and_gradient(self._pred, ctx.q)
        grad = np.zeros(n)
        grad[:nq] = grad_q

        def resolve() -> tuple[FloatArray, list[StackTerm], FloatArray]:
            terms = [
                StackTerm(task, v, float(rho[k]), self._state[task.name].in_stack)
                for k, (task, v) in enumerate(zip(self.tasks, values, strict=True))
                if v is not None
            ]
            qdot, contrib, _ = complete_law(
                J_main,
                main_velocity,
                terms,
                grad,
                cfg.k_grad,
                w_inv,
                cfg.gradient_max_rate,
                projector=False,
            )
            fading = sum(
                (c for c, tm in zip(contrib, terms, strict=True) if not tm.in_stack), np.zeros(n)
            )
            return qdot, terms, fading

        qdot, terms, fading = resolve()
        # intermediate layer: eqs. (20)-(22)
        q_hat = ctx.q + cfg.period * (qdot - fading)[:nq]
        C_hat, grad_hat_q = self.cost.value_and_gradient(self._pred, q_hat)
        if C_hat >= cfg.C_bar and C_hat >= C:
            grad_hat = np.zeros(n)
            grad_hat[:nq] = grad_hat_q
            P = {}
            for term in terms:
                if term.in_stack:
                    P[term.task.name] = float(
                        np.linalg.norm(project(term.value.J, -grad_hat, w_inv))
                    )
            if P:
                name = min(P, key=P.__getitem__)
                k = next(i for i, tk in enumerate(self.tasks) if tk.name == name)
                ev = self._event(
                    t,
                    self.tasks[k],
                    False,
                    float(rho[k]),
                    f"eq. (21): predicted C_Sigma {C_hat:.4g} >= C_bar {cfg.C_bar:g}; "
                    "eq. (22): min P_h",
                    C_predicted=C_hat,
                    P=P,
                )
                self._state[name].by_supervisor = True
                events.append(ev)
                qdot, terms, _ = resolve()
        # upper layer: eqs. (23)-(24)
        for k, task in enumerate(self.tasks):
            s = self._state[task.name]
            v = values[k]
            if s.in_stack or not s.by_supervisor or v is None or t - s.t_event < cfg.min_dwell:
                continue
            step = weighted_pinv_apply(v.J, task.error(v), w_inv)
            C_h = self.cost.value(self._pred, ctx.q + step[:nq])
            if C_h <= cfg.C_under:
                s.by_supervisor = False
                events.append(
                    self._event(
                        t,
                        task,
                        True,
                        float(rho[k]),
                        f"eq. (24): predicted C_Sigma {C_h:.4g} <= C_underbar {cfg.C_under:g}",
                        C_predicted=C_h,
                    )
                )
        states = [self._state[tk.name] for tk in self.tasks]
        return ResolverTick(
            qdot=qdot,
            rho=self.rho(t),
            in_stack=np.array([s.in_stack for s in states]),
            sigma=[
                v.sigma if v is not None else np.full(tk.dim, np.nan)
                for tk, v in zip(self.tasks, values, strict=True)
            ],
            C=C,
            C_predicted=C_hat,
            events=events,
        )
