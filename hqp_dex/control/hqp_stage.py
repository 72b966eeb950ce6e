"""The first stage as a hierarchy of QPs solved every tick (hqp_dex's reformulation of
sections 3.1-4).

The analytical law (:func:`hqp_dex.control.redundancy.complete_law`) stacks the main task of
eq. (15), the secondary tasks by the augmented projections of eq. (17) and the constraints as
the gradient of a cost (eqs. 18-19, 33-35), with the supervisor of section 4 removing the task
in conflict. Here the same task and constraint objects build, every tick, a hierarchy over
``q~_dot`` solved exactly by :class:`hqp_dex.hqp.HierarchicalSolver` (highest priority first):

1. **hard**: the rows of every limit (:class:`hqp_dex.constraints.Limit`) and of the hard
   tasks, as one-tick predictions (velocity dampers: a quantity ``g`` that must stay
   ``>= g_min`` obeys ``g_dot >= gain (g_min - g) / T``, so that, to first order,
   ``g(k+1) - g_min >= (1 - gain) (g(k) - g_min) >= 0``; ``0 < gain <= 1``; each limit and
   hard task has its own gain: a small one, ``T / gain`` long against the tick, brings a
   quantity to its bound smoothly, so that a row that starts to bind changes the command
   gradually; a row that first appears where it already binds, one whose keys name it
   (:class:`~hqp_dex.rows.Inequality`), is eased in from the previous command over
   ``row_entry_time``). The limits'
   bounds of single columns are merged into one identity block: velocity bounds with the
   dampers of position limits (joint limits of eq. 33 on ``q_d`` itself, exact since the
   references are integrated linearly; chart domains); where a position limit cannot be
   reached within the velocity bound (a reference beyond it, pushed there from outside) the
   velocity bound stays and the limit's row goes to a level of its own just below
   (``"hard: limits beyond reach"``), so that the least-violation command brings the joint
   back as fast as the velocity bound allows. General rows follow: in the exchange, finger
   distances ``d_ii' >= d_s`` (eqs. 34-35) and the palms outside the surface ``S`` of
   eq. (32) (a hard task).
2. **main**: the grasp closure of eq. (15), ``J~ q~_dot = J~ (J~^+ G^T (v~_od + K_o e~_o))``
   (the analytical main-task velocity gives the targets, so both controllers pursue the same
   task), then, one level lower, the free tips' approach or retreat motion
   ``J_a q~_dot = v_a``.
3. **secondary**, the tasks in their order, each read through
   :meth:`~hqp_dex.tasks.Task.rows`: equalities ``J_t q~_dot = K_t e_t`` (``eps_f``,
   ``eps_m`` of eqs. 25-28; the target scaled so that the velocity that meets it in what the
   levels above leave free stays below the task's ``max_rate``, a smooth saturation where the
   analytical law clips its command) or inequalities (manipulability
   ``dw_i/dq q_dot >= K_w (w_bar - w_i)``, ``w_i >= w_bar``, eqs. 29-30, near the threshold);
   consecutive tasks of one ``group`` share a level (the manipulability of every finger). A
   task's inequality rows are rate-bounded like its equalities (``HQPStage._bounded_lower``),
   and a task's ``damping`` damps its level (the largest of a group's).
4. **regularisation**: among the lexicographic optima, the one of least weighted norm
   ``q~_dot^T W q~_dot`` (the ``W`` of eq. 15's weighted pseudo-inverse) — the solver's own
   final minimal-norm stage, in the variables ``y = W^(1/2) q~_dot``. No constraint cost and no
   supervisor: the constraints are hard rows and hold by construction.

The stage knows no task or limit by its type: a new one needs no edit here.

**Transitions** (rows that enter the stack: ``eps_f``/``eps_m`` when every contact has
settled, the free tips' approach at the start and their retreat at the release; the first
command therefore starts from rest, where the analytical law starts the approach at full
speed). ``"intermediate"`` (default): the
intermediate desired values of Lee, Mansard & Park (IEEE T-RO 2012): with the activation
``h(t) = 1 - exp(-mu (t - tau))`` since the entry at ``tau`` (the profile of the paper's
``rho``), the entering level's target is ``b' = h b + (1 - h) A x^``, where ``x^`` solves the
hierarchy without the entering rows. At ``h = 0`` the extra rows are met by ``x^`` itself, so
the solution is ``x^`` (continuous); priorities stay strict at every ``h``; one extra solve per
tick while a transition runs (a transition ends when ``h > 0.999``, the rest applied at
once; if that extra solve fails, the tick blends as ``"rho"`` does). ``"rho"``: the paper's
blending, ``b' = h b`` (the baseline: in a strict hierarchy, a row with target 0 freezes its
task directions at once, a jump). Rows
that leave (closure rows of a releasing tip, the residuals when the contact points stop
sliding) leave at once: their Jacobians no longer exist.

**Failures**. A hard level that cannot be met (conflicting limits) gives the least-violation
command of the solver, an event and a count; a solver failure (every backend failed) gives
the analytical main-task command for that tick, an event and a count; neither stops the run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.cost import Limit, WeightedCostSum
from hqp_dex.control.redundancy import null_projector
from hqp_dex.control.resolver import (
    MainTask,
    ResolverTick,
    TaskEvent,
    switch_backend,
    unique_tasks,
)
from hqp_dex.exceptions import ModelError, SolverError
from hqp_dex.hqp import HierarchicalSolver, HierarchySolution, Level
from hqp_dex.hqp.laws import pinv
from hqp_dex.robots.robot import RobotModel
from hqp_dex.rows import Equality, Inequality
from hqp_dex.tasks.task import Task, TaskContext

FloatArray = NDArray[np.float64]

__all__ = ["TRANSITIONS", "HQPStage", "HQPStageConfig", "Recorder"]

TRANSITIONS = ("intermediate", "rho")
"""Transition methods of tasks entering the stack."""

HARD = "hard"
BEYOND = "hard: limits beyond reach"
CLOSURE = "closure"
FREE = "free tips"
RANK_TOL = 1e-10  # relative: rows below it count as dependent on the rows above
_RESERVED = (HARD, BEYOND, CLOSURE, FREE)
TICK = "tick"  # the tick's hierarchy (recordings)
HAT = "transition x^"  # the one without the entering rows
_ACTIVE = 1.0 - 1e-3  # activation at which a transition ends (the rest, 1e-3 of it, at once)


class Recorder(Protocol):
    """What receives every hierarchy the stage solves (e.g.
    :class:`hqp_dex.bench.HierarchyRecorder`): the time, the levels, the solution (``None``
    when the solve failed, with the error), the solve's wall time [us], whether a transition
    runs, and which solve (``"tick"`` or ``"transition x^"``)."""

    def __call__(
        self,
        t: float,
        levels: Sequence[Level],
        solution: HierarchySolution | None,
        time_us: float,
        *,
        transition: bool,
        solve: str,
        error: str = "",
    ) -> None: ...


@dataclass(frozen=True)
class HQPStageConfig:
    """Parameters of the HQP first stage (the limits and tasks carry their own).

    Attributes:
        period: Control period ``T`` [s] of the one-tick predictions.
        transition: ``"intermediate"`` or ``"rho"`` (see the module docstring).
        mu: ``mu`` of the activations [1/s] (the paper's transition rate).
        solver: Backend of :class:`~hqp_dex.hqp.HierarchicalSolver`.
        strategy: Its strategy (``"auto"``, ``"cascade"`` or ``"qp"``).
        row_entry_time: Time constant [s] with which an inequality row that first appears
            (one with a key, :class:`~hqp_dex.rows.Inequality`) is brought in: its bound starts
            at what the previous command already gives along the row and moves to the row's
            own bound as ``1 - exp(-(t - tau) / row_entry_time)``, so that a row appearing
            where it already binds puts no step into the command (a row the previous command
            meets is taken at once, unchanged). 0: rows are taken as they come.
    """

    period: float
    transition: str = "intermediate"
    mu: float = 5.0
    solver: str = "proxsuite"
    strategy: str = "auto"
    row_entry_time: float = 0.05

    def __post_init__(self) -> None:
        if self.transition not in TRANSITIONS:
            raise ModelError(
                f"transition should be one of {list(TRANSITIONS)} but got {self.transition!r}"
            )
        for name in ("period", "mu"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ModelError(f"{name} should be finite and > 0 but got {v!r}")
        if not (math.isfinite(self.row_entry_time) and self.row_entry_time >= 0.0):
            raise ModelError(
                f"row_entry_time should be finite and >= 0 but got {self.row_entry_time!r}"
            )


@dataclass
class LevelStats:
    """Per-level solve statistics over a run.

    Attributes:
        solves: Solves that held the level.
        iterations: Their iterations (QP iterations plus equality-constrained solves).
        fallbacks: Solves where the primary backend failed on the level.
        unsatisfied: Solves that left the level unmet (least violation).
    """

    solves: int = 0
    iterations: int = 0
    fallbacks: int = 0
    unsatisfied: int = 0

    def as_dict(self) -> dict[str, int]:
        return {
            "solves": self.solves,
            "iterations": self.iterations,
            "fallbacks": self.fallbacks,
            "unsatisfied": self.unsatisfied,
        }


@dataclass
class _Rows:
    """Equality rows of a level in ``y`` (their activation key decides their transition)."""

    key: str
    A: FloatArray
    b: FloatArray


@dataclass
class _LevelSpec:
    """A level of the stack below the main task: the equality rows of its tasks (each with
    its transition) and their inequality rows (in ``y``)."""

    name: str
    group: str | None
    eq: list[_Rows] = field(default_factory=list)
    C: list[FloatArray] = field(default_factory=list)
    lower: list[FloatArray] = field(default_factory=list)
    upper: list[FloatArray] = field(default_factory=list)
    damping: float = 0.0  # the largest of its tasks' ``damping``


class _Hard(NamedTuple):
    """The hard level of a tick (in ``y``) and what was evaluated on the way."""

    A: FloatArray | None
    b: FloatArray | None
    C: FloatArray
    lower: FloatArray
    upper: FloatArray
    beyond: tuple[FloatArray, FloatArray, FloatArray] | None  # its own level, just below
    cost: float  # C_Sigma of eq. (19), logged for comparison (never in the command)


@dataclass
class _Stats:
    levels: dict[str, LevelStats] = field(default_factory=dict)
    failures: int = 0
    least_violation_ticks: int = 0
    transition_ticks: int = 0


class HQPStage:
    """The HQP first stage, a :class:`~hqp_dex.control.resolver.Resolver` like the paper's
    :class:`~hqp_dex.control.supervisor.Supervisor`.

    Args:
        tasks: The secondary tasks in priority order (the same objects as the supervisor's),
            read through :meth:`~hqp_dex.tasks.Task.rows`: a hard task's rows join the hard
            level, the others make levels in their order (consecutive tasks of one ``group``
            share a level).
        limits: The limits, read through :meth:`~hqp_dex.constraints.Limit.rows` (or a
            :class:`~hqp_dex.constraints.WeightedCostSum` of them): their bounds and rows make
            the hard level, and their costs, with their weights, give ``C_Sigma`` of eq. (19),
            logged for comparison with the analytical law (it does not enter the command).
            Include a :class:`~hqp_dex.constraints.VelocityLimits`: without velocity bounds
            nothing limits how fast a damper brings a quantity back (a joint beyond its range
            returns in one tick at whatever velocity that takes), and a limit out of reach
            has no velocity bound to recover at.
        config: Parameters.
        robot: The robot.
        sizes: Sizes of ``q~`` for which solvers are made at construction (others when first
            met); default ``nq .. nq + N dim_eta`` for ``N`` finger frames.
    """

    name = "hqp"

    def __init__(
        self,
        tasks: Sequence[Task],
        limits: Sequence[Limit] | WeightedCostSum,
        config: HQPStageConfig,
        robot: RobotModel,
        *,
        sizes: Sequence[int] | None = None,
    ) -> None:
        self.tasks = unique_tasks(tasks)
        for name in [t.name for t in self.tasks] + [t.group for t in self.tasks if t.group]:
            if name in _RESERVED or name.startswith("free f"):
                raise ModelError(
                    f"HQP stage: a task or group may not be called {name!r} (a level of the "
                    f"stage's own: {sorted(_RESERVED)} or 'free f<i>')"
                )
        self.limits = limits.limits if isinstance(limits, WeightedCostSum) else tuple(limits)
        self.config = config
        self.robot = robot
        self._bound_rates = any(t.max_rate is not None for t in self.tasks if not t.hard)
        self._task_names = frozenset(t.name for t in self.tasks)
        if sizes is None:
            nmax = robot.nq + len(robot.finger_frames) * robot.space.dim_eta
            sizes = range(robot.nq, nmax + 1)
        self._solvers: dict[tuple[int, bool], HierarchicalSolver] = {}
        for n in sizes:
            self._solver(int(n))
            self._solver(int(n), hat=True)
        self._eye: dict[int, FloatArray] = {}
        self._since: dict[str, float] = {}
        self._stats = _Stats()
        self._infeasible = False
        self._y_prev: FloatArray | None = None  # the last solution (in y), for entering rows
        # key of an inequality row -> when it appeared, and the excess of its lower and upper
        # bounds over the command of the tick before
        self._row_since: dict[str, tuple[float, float, float]] = {}
        self._rows_now: set[str] = set()
        self.events: list[TaskEvent] = []
        self.last_solution: HierarchySolution | None = None
        self.recorder: Recorder | None = None

    # ------------------------------------------------------------------ results

    def statistics(self) -> dict[str, object]:
        """Per-level solve statistics, failures and counts of the run so far."""
        s = self._stats
        return {
            "levels": {k: v.as_dict() for k, v in s.levels.items()},
            "failures": s.failures,
            "least_violation_ticks": s.least_violation_ticks,
            "transition_ticks": s.transition_ticks,
        }

    # ------------------------------------------------------------------ per tick

    def _solver(self, n: int, *, hat: bool = False) -> HierarchicalSolver:
        """The solver for ``n`` variables; ``hat``: the one of the transitions' ``x^`` (each
        warm-starts from its own previous hierarchy)."""
        key = (n, hat)
        sv = self._solvers.get(key)
        if sv is None:
            sv = HierarchicalSolver(n, solver=self.config.solver, strategy=self.config.strategy)
            self._solvers[key] = sv
        return sv

    def _activation(self, key: str, t: float) -> float:
        tau = self._since.setdefault(key, t)
        return 1.0 - math.exp(-self.config.mu * max(t - tau, 0.0))

    def use_backend(self, robot: RobotModel, backend: str) -> None:
        """Evaluate the fused forms of the tasks and limits by ``backend``
        (:func:`~hqp_dex.control.resolver.switch_backend`)."""
        switch_backend(robot, backend, (*self.tasks, *self.limits))

    def reset(self) -> None:
        """Forget the transitions, the warm starts, the statistics and the event log (a new
        run)."""
        self._since.clear()
        self._y_prev = None
        self._row_since.clear()
        self._stats = _Stats()
        self._infeasible = False
        self.events = []
        self.last_solution = None
        for sv in self._solvers.values():
            sv.reset()

    def step(self, t: float, ctx: TaskContext, main: MainTask) -> ResolverTick:
        """One tick: build the hierarchy at ``ctx`` and solve it.

        Args:
            t: Time [s].
            ctx: The references ``(q_d, eta_d)`` of the grasp (``ctx.robot`` updated there).
            main: The main task: the image of its velocity under its rows gives the targets
                of the closure and free-tip levels; its ``N`` (computed here otherwise, when
                a task needs it) and velocity start the rate bounds of the tasks below.

        Returns:
            The tick: ``qdot`` ``(n,)``, per task its activation (``rho``), whether it is in
            the hierarchy, its value; ``C`` is ``C_Sigma`` at ``ctx.q`` (logged only),
            ``extras["hard_violation"]`` the hard level's violation.
        """
        cfg = self.config
        robot = ctx.robot
        n = ctx.n
        J_main, velocity, w_inv = main.J, main.velocity, main.w_inv
        s = np.ones(n) if w_inv is None else np.sqrt(w_inv)
        events: list[TaskEvent] = []
        cr = J_main.shape[0] if main.closure_rows is None else int(main.closure_rows)
        d = robot.space.dim_p
        present: set[str] = set()
        K = len(self.tasks)

        # ---- the tasks' rows: the hard ones join level 1, the others make the stack
        sigma = np.full(K, np.nan)
        rho = np.zeros(K)
        in_stack = np.zeros(K, dtype=bool)
        hard_eq: list[Equality] = []
        hard_ineq: list[Inequality] = []
        specs: list[_LevelSpec] = []  # the levels below the main task, in priority order
        pending: list[tuple[Task, FloatArray, FloatArray]] = []  # the open level's equalities
        P: FloatArray | None = None  # projector onto what the levels above leave free (y)
        y_acc = velocity / s  # what they command (y): eq. (15) and the free tips, least W-norm

        def free_projector() -> FloatArray:
            """The projector onto what the levels closed so far leave free (in ``y``)."""
            nonlocal P
            if P is None:
                N = null_projector(J_main, n, w_inv) if main.N is None else main.N
                P = N * (s[None, :] / s[:, None])  # S^-1 N_W S, S = W^(-1/2)
            return P

        def close_level() -> None:
            """The open level's equality rows, their targets rate-bounded together."""
            nonlocal P, y_acc
            if not pending:
                return
            spec = specs[-1]
            if self._bound_rates:
                P = free_projector()
                rates = [t.max_rate for t, _, _ in pending if t.max_rate is not None]
                rate = min(rates) if rates else None
                one = len(pending) == 1  # the usual case: no stacking
                A_all = pending[0][1] if one else np.vstack([A for _, A, _ in pending])
                b_all = pending[0][2] if one else np.concatenate([b for _, _, b in pending])
                b_all, P, y_acc = self._bounded_target(rate, A_all, b_all, P, y_acc, s)
                start = 0
                for j, (task, A_y, b) in enumerate(pending):
                    pending[j] = (task, A_y, b_all[start : start + b.size])
                    start += b.size
            spec.eq.extend(_Rows(task.name, A_y, b) for task, A_y, b in pending)
            pending.clear()

        for k, task in enumerate(self.tasks):
            if not task.applicable(ctx):
                continue
            r = task.rows(ctx, cfg.period)
            sigma[k] = r.sigma
            in_stack[k] = True
            if task.hard:
                rho[k] = 1.0
                if r.equality is not None:
                    hard_eq.append(r.equality)
                if r.inequality is not None:
                    hard_ineq.append(r.inequality)
                continue
            if task.group is None or not specs or specs[-1].group != task.group:
                close_level()
                specs.append(_LevelSpec(task.group or task.name, task.group))
            spec = specs[-1]
            if task.damping:
                spec.damping = max(spec.damping, task.damping)
            if r.inequality is not None:
                C_y = r.inequality.C * s
                lower, upper = self._ease(r.inequality, C_y, t)
                if task.max_rate is not None:
                    lower = self._bounded_lower(
                        task.max_rate, C_y, lower, free_projector(), y_acc, s
                    )
                spec.C.append(C_y)
                spec.lower.append(lower)
                spec.upper.append(upper)
            if r.equality is None:
                rho[k] = 1.0
                continue
            present.add(task.name)
            pending.append((task, r.equality.A * s, r.equality.b))
        close_level()

        # ---- 1. hard level (in y = W^(1/2) q~_dot: q~_dot = s * y)
        hard = self._hard_level(ctx, s, hard_eq, hard_ineq, t)
        for key in [k for k in self._row_since if k not in self._rows_now]:
            del self._row_since[key]  # gone: it eases in again if it comes back
        self._rows_now.clear()
        # ---- 2. main task
        closure = _Rows(CLOSURE, J_main[:cr] * s, J_main[:cr] @ velocity)
        free: list[_Rows] = []
        for k, i in enumerate(main.free_tips):
            rows = slice(cr + k * d, cr + (k + 1) * d)
            key = f"free f{i + 1}"
            present.add(key)
            free.append(_Rows(key, J_main[rows] * s, J_main[rows] @ velocity))
        # ---- activations
        for key in list(self._since):
            if key not in present:
                del self._since[key]
                if key in self._task_names:
                    events.append(TaskEvent(t, key, "removed", "no longer applicable"))
        groups = [*free, *(g for spec in specs for g in spec.eq)]
        h = {g.key: self._activation(g.key, t) for g in groups}
        for k, task in enumerate(self.tasks):
            if in_stack[k] and task.name in h:
                rho[k] = h[task.name]
                if self._since[task.name] == t:
                    events.append(TaskEvent(t, task.name, "inserted", "applicable"))
        moving = [g for g in groups if h[g.key] < _ACTIVE]

        def levels(skip: bool) -> list[Level]:
            out = []
            out.append(
                Level.unchecked(
                    n, A=hard.A, b=hard.b, C=hard.C, lower=hard.lower, upper=hard.upper, name=HARD
                )
            )
            if hard.beyond is not None:
                Cb, lb, ub = hard.beyond
                out.append(Level.unchecked(n, C=Cb, lower=lb, upper=ub, name=BEYOND))
            if closure.A.shape[0]:
                out.append(Level.unchecked(n, A=closure.A, b=closure.b, name=CLOSURE))
            rows = [g for g in free if not (skip and h[g.key] < _ACTIVE)]
            if rows:  # the free tips' rows make one level
                A = np.vstack([g.A for g in rows])
                b = np.concatenate([g.b for g in rows])
                out.append(Level.unchecked(n, A=A, b=b, name=FREE))
            for spec in specs:
                eq = [g for g in spec.eq if not (skip and h[g.key] < _ACTIVE)]
                if not eq and not spec.C:
                    continue
                A_l = b_l = C_l = lo_l = up_l = None
                if len(eq) == 1:
                    A_l, b_l = eq[0].A, eq[0].b
                elif eq:
                    A_l = np.vstack([g.A for g in eq])
                    b_l = np.concatenate([g.b for g in eq])
                if spec.C:
                    C_l = np.vstack(spec.C)
                    lo_l, up_l = np.concatenate(spec.lower), np.concatenate(spec.upper)
                lv = Level.unchecked(n, A=A_l, b=b_l, C=C_l, lower=lo_l, upper=up_l, name=spec.name)
                if spec.damping:
                    lv.damping = spec.damping
                out.append(lv)
            return out

        sol: HierarchySolution | None = None
        try:
            if moving:
                self._stats.transition_ticks += 1
                x_hat = None
                if cfg.transition == "intermediate":
                    try:
                        x_hat = self._solve(self._solver(n, hat=True), levels(True), t, HAT).x
                    except SolverError as exc:  # this tick blends as rho does
                        self._stats.failures += 1
                        events.append(
                            TaskEvent(t, "hqp", "failure", f"x^ of the transition ({exc})")
                        )
                if x_hat is not None:
                    for g in moving:
                        a = h[g.key]
                        g.b = a * g.b + (1.0 - a) * (g.A @ x_hat)
                else:
                    for g in moving:
                        g.b = h[g.key] * g.b
            sol = self._solve(self._solver(n), levels(False), t, TICK, transition=bool(moving))
        except SolverError as exc:
            self._stats.failures += 1
            events.append(
                TaskEvent(t, "hqp", "failure", f"solver failed ({exc}); eq. (15) command used")
            )
        if sol is not None:
            qdot = s * sol.x
            violation = self._record(sol, t, events)
        else:
            qdot = velocity.copy()
            violation = math.nan
        self._y_prev = qdot / s
        self.last_solution = sol
        self.events += events
        return ResolverTick(
            qdot=qdot,
            rho=rho,
            in_stack=in_stack,
            sigma=[sigma[k : k + 1] for k in range(K)],
            C=hard.cost,
            C_predicted=math.nan,
            events=events,
            extras={"hard_violation": violation},
        )

    # ------------------------------------------------------------------ internals

    def _solve(
        self,
        solver: HierarchicalSolver,
        hierarchy: list[Level],
        t: float,
        which: str,
        *,
        transition: bool = True,
    ) -> HierarchySolution:
        """Solve, and hand the hierarchy and its solution to the recorder if there is one."""
        rec = self.recorder
        if rec is None:
            return solver.solve(hierarchy)
        c0 = time.perf_counter()
        try:
            sol = solver.solve(hierarchy)
        except SolverError as exc:
            us = 1e6 * (time.perf_counter() - c0)
            rec(t, hierarchy, None, us, transition=transition, solve=which, error=str(exc))
            raise
        us = 1e6 * (time.perf_counter() - c0)
        rec(t, hierarchy, sol, us, transition=transition, solve=which)
        return sol

    @staticmethod
    def _bounded_target(
        max_rate: float | None,
        A_y: FloatArray,
        b: FloatArray,
        P: FloatArray,
        y_acc: FloatArray,
        s: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The target of a level's equality rows, scaled so that the velocity the level adds
        stays below ``max_rate`` (the smallest of its tasks'); the projector and the
        accumulated command for the levels below.

        With ``P`` the projector onto the directions the levels above leave free and
        ``y_acc`` what they command (both in ``y``), ``R = A_y P`` and ``r = b - A_y y_acc``
        (what is asked beyond what is already done), the level adds ``du = R^+ r`` (least
        norm), ``|s * du|`` in ``q~_dot``. The target becomes ``A_y y_acc + alpha r`` with
        ``alpha = 1 / sqrt(1 + (|s * du| / max_rate)^2)``: a smooth saturation, the full step
        when it is small, ``max_rate`` when it is large. The analytical law
        (:func:`~hqp_dex.control.redundancy.complete_law`) clips its term's norm at
        ``max_rate``; here a clip would put a kink in the commanded velocity (a step of
        acceleration) when the bound is reached, which the hierarchy transmits undiminished
        to the joints (it meets the task exactly, where the analytical law's
        ``N J_t^+ K_t e_t`` does not): in the exchange such a step made a 3 N sliding tip lose
        its contact for 18 ticks; with the smooth saturation it keeps it. Near an algorithmic
        singularity (``R`` small: the task nearly dependent on the rows above) ``alpha``
        shrinks and the velocity stays bounded; a task dependent on the rows above (``R``
        below the rank tolerance relative to ``A_y``) keeps what the levels above do.
        Inequality rows get the same bound on their own (``_bounded_lower``); they do not
        reduce the projector of the levels below."""
        R = A_y @ P
        RRt = R @ R.T
        scale = float(np.trace(RRt))
        done = A_y @ y_acc
        if scale <= RANK_TOL**2 * max(float(np.sum(A_y * A_y)), 1e-300):
            return done, P, y_acc
        R_pinv = R.T / float(RRt[0, 0]) if R.shape[0] == 1 else pinv(R, RANK_TOL * math.sqrt(scale))
        du = R_pinv @ (b - done)
        alpha = 1.0
        if max_rate is not None:
            norm = float(np.linalg.norm(s * du))
            alpha = 1.0 / math.sqrt(1.0 + (norm / max_rate) ** 2) if max_rate > 0 else 0.0
        return done + alpha * (b - done), P - R_pinv @ R, y_acc + alpha * du

    def _ease(self, ineq: Inequality, C_y: FloatArray, t: float) -> tuple[FloatArray, FloatArray]:
        """The bounds of inequality rows (in ``y``), those of rows that appeared less than a
        few ``row_entry_time`` ago eased in (see :class:`HQPStageConfig`): a row that first
        appears asking ``e0`` more than the previous command gives along it
        (``e0 = lower - C y(k-1) > 0``) gets ``lower - (1 - h) e0`` (the same for ``upper``),
        ``h = 1 - exp(-(t - tau) / row_entry_time)``, so that the command moves by at most
        ``e0 T / row_entry_time`` per tick. Rows without keys are taken as they are, and so
        are rows that appear when the previous command has another size (a finger joined or
        left the grasp)."""
        keys = ineq.keys
        if keys is None:
            return ineq.lower, ineq.upper
        self._rows_now.update(keys)
        tau = self.config.row_entry_time
        prev = self._y_prev
        done = None
        if tau > 0.0 and prev is not None and prev.size == C_y.shape[1]:
            done = C_y @ prev
        lower, upper = ineq.lower, ineq.upper
        copied = False
        for j, key in enumerate(keys):
            entry = self._row_since.get(key)
            if entry is None:  # it appears now: how much more than the last command it asks
                e0 = u0 = 0.0
                if done is not None:
                    e0 = max(float(lower[j] - done[j]), 0.0) if math.isfinite(lower[j]) else 0.0
                    u0 = max(float(done[j] - upper[j]), 0.0) if math.isfinite(upper[j]) else 0.0
                entry = self._row_since[key] = (t, e0, u0)
            t0, e0, u0 = entry
            if not (e0 or u0):
                continue
            rest = math.exp(-(t - t0) / tau)  # 1 - h
            if rest < 1.0 - _ACTIVE:
                continue  # the entry is over
            if not copied:
                lower, upper, copied = lower.copy(), upper.copy(), True
            lower[j] -= rest * e0
            upper[j] += rest * u0
        return lower, upper

    @staticmethod
    def _bounded_lower(
        max_rate: float,
        C_y: FloatArray,
        lower: FloatArray,
        P: FloatArray,
        y_acc: FloatArray,
        s: FloatArray,
    ) -> FloatArray:
        """The lower bounds of a task's inequality rows ``C_y y >= lower``, rate-bounded as
        ``_bounded_target`` bounds an equality's target: for the rows that ask more than
        the levels above already do (``r = lower - C_y y_acc > 0``), the least-norm velocity
        that meets them in the directions left free, ``du = (C_y P)^+ r``, sets
        ``alpha = 1 / sqrt(1 + (|s * du| / max_rate)^2)`` and the bounds become
        ``C_y y_acc + alpha r``. Near an algorithmic singularity (the rows nearly dependent on
        the levels above, as the manipulability's gradient becomes when the fingers' motion is
        taken by the tasks above) the bound relaxes instead of asking an unbounded velocity;
        a row dependent on the levels above keeps what they do."""
        need = lower - C_y @ y_acc
        ask = np.flatnonzero(np.isfinite(need) & (need > 0.0))
        if not ask.size:
            return lower
        out = lower.copy()
        out[ask] = HQPStage._bounded_target(max_rate, C_y[ask], lower[ask], P, y_acc, s)[0]
        return out

    def _hard_level(
        self,
        ctx: TaskContext,
        s: FloatArray,
        task_eq: Sequence[Equality],
        task_ineq: Sequence[Inequality],
        t: float,
    ) -> _Hard:
        """The hard level in ``y``: the limits' bounds (merged into one identity block) and
        rows, then the hard tasks' rows; the limits beyond reach; ``C_Sigma``."""
        n = ctx.n
        T = self.config.period
        v_lo = np.full(n, -np.inf)  # velocity bounds
        v_up = np.full(n, np.inf)
        l_lo = np.full(n, -np.inf)  # dampers of position limits
        l_up = np.full(n, np.inf)
        has_bounds = False
        rows: list[FloatArray] = []
        lows: list[FloatArray] = []
        ups: list[FloatArray] = []
        cost = 0.0
        for lim in self.limits:
            r = lim.rows(ctx, T)
            cost += lim.weight * r.cost
            for bd in r.bounds:
                has_bounds = True
                lo, up = (v_lo, v_up) if bd.velocity else (l_lo, l_up)
                c = bd.columns
                lo[c] = np.maximum(lo[c], bd.lower)
                up[c] = np.minimum(up[c], bd.upper)
            if r.rows is not None:
                C_y = r.rows.C * s
                lo_r, up_r = self._ease(r.rows, C_y, t)
                rows.append(C_y)
                lows.append(lo_r)
                ups.append(up_r)
        for ineq in task_ineq:
            C_y = ineq.C * s
            lo_r, up_r = self._ease(ineq, C_y, t)
            rows.append(C_y)
            lows.append(lo_r)
            ups.append(up_r)
        beyond = None
        if has_bounds:
            lo_b = np.maximum(v_lo, l_lo)
            up_b = np.minimum(v_up, l_up)
            eye = self._eye.get(n)
            if eye is None:
                eye = self._eye[n] = np.eye(n)
            rows.insert(0, eye)
            lows.insert(0, lo_b / s)
            ups.insert(0, up_b / s)
            bad = np.flatnonzero(lo_b > up_b)
            if bad.size:  # a limit beyond reach within the velocity bound: a level of its own
                lows[0][bad], ups[0][bad] = v_lo[bad] / s[bad], v_up[bad] / s[bad]
                b_lo, b_up = l_lo[bad], l_up[bad]
                clash = b_lo > b_up  # position limits that contradict each other
                if clash.any():  # their least-violation compromise: the middle
                    mid = 0.5 * (b_lo[clash] + b_up[clash])
                    b_lo, b_up = b_lo.copy(), b_up.copy()
                    b_lo[clash] = b_up[clash] = mid
                beyond = (eye[bad], b_lo / s[bad], b_up / s[bad])
        A = b = None
        if task_eq:
            A = np.vstack([e.A for e in task_eq]) * s
            b = np.concatenate([e.b for e in task_eq])
        if not rows:
            return _Hard(A, b, np.zeros((0, n)), np.zeros(0), np.zeros(0), beyond, cost)
        return _Hard(A, b, np.vstack(rows), np.concatenate(lows), np.concatenate(ups), beyond, cost)

    def _record(self, sol: HierarchySolution, t: float, events: list[TaskEvent]) -> float:
        """Update the statistics; log the onset and the end of least-violation episodes of the
        hard level; return the hard level's violation (0 without a hard level)."""
        stats = self._stats.levels
        violation = 0.0
        tol = sol.satisfied_tol
        for lv, rec in zip(sol.hierarchy, sol.records, strict=True):
            st = stats.get(lv.name)
            if st is None:
                st = stats[lv.name] = LevelStats()
            st.solves += 1
            st.iterations += int(rec.iterations)
            st.fallbacks += int(rec.fallback)
            r2 = 0.0
            if lv.m:
                r = lv.A @ sol.x - lv.b
                r2 = float(r @ r)
            w2 = 0.0
            if lv.p:
                cx = lv.C @ sol.x
                w = np.maximum(lv.lower - cx, 0.0) + np.maximum(cx - lv.upper, 0.0)
                w2 = float(w @ w)
            if r2 + w2 > tol * tol:
                st.unsatisfied += 1
            if lv.name in (HARD, BEYOND):
                violation = math.hypot(violation, math.sqrt(w2))
        infeasible = violation > 1e-9
        if infeasible:
            self._stats.least_violation_ticks += 1
        if infeasible != self._infeasible:
            self._infeasible = infeasible
            events.append(
                TaskEvent(
                    t,
                    HARD,
                    "infeasible" if infeasible else "feasible",
                    f"hard level cannot be met: least violation {violation:.3g} (y = W^1/2 q~_dot)"
                    if infeasible
                    else "hard level met again",
                )
            )
        return violation
