"""The first stage as a hierarchy of QPs solved every tick (hqp_dex's reformulation of
sections 3.1-4).

The analytical law (:func:`hqp_dex.control.redundancy.complete_law`) stacks the main task of
eq. (15), the secondary tasks by the augmented projections of eq. (17) and the constraints as
the gradient of a cost (eqs. 18-19, 33-35), with the supervisor of section 4 removing the task
in conflict. Here the same task and constraint objects build, every tick, a hierarchy over
``q~_dot`` solved exactly by :class:`hqp_dex.hqp.HierarchicalSolver` (highest priority first):

1. **hard**: inequalities, as one-tick predictions (velocity dampers: a quantity ``g`` that
   must stay ``>= g_min`` obeys ``g_dot >= gain (g_min - g) / T``, so that, to first order,
   ``g(k+1) - g_min >= (1 - gain) (g(k) - g_min) >= 0``; ``0 < gain <= 1``):

   - joint limits (the safe range of eq. 33, ``q_d`` itself: exact, the references are
     integrated linearly) and the velocity limits of the active and passive joints, merged as
     bounds of ``q~_dot``; where a limit cannot be reached within the velocity bound (a
     reference beyond it, pushed there from outside) the velocity bound stays and the limit
     row goes to a level of its own just below (``"hard: limits beyond reach"``), so that the
     least-violation command brings the joint back as fast as the velocity bound allows;
   - finger collisions, ``d_ii' >= d_s`` (the distance of eqs. 34-35) for the couples closer
     than ``d_s + collision_margin``;
   - palm-object distance, ``F(p_c^o) <= 0`` (the surface ``S`` of eq. 32: the palm stays
     outside it), for palms within ``palm_margin`` of it;
   - the chart domains of the passive joints (finite bounds of ``xi``, with a margin).
2. **main**: the grasp closure of eq. (15), ``J~ q~_dot = J~ (J~^+ G^T (v~_od + K_o e~_o))``
   (the analytical main-task velocity gives the targets, so both controllers pursue the same
   task), then, one level lower, the free tips' approach or retreat motion
   ``J_a q~_dot = v_a``.
3. **secondary**, in the paper's order: ``eps_f``, ``eps_m`` (eqs. 25-28) as equalities
   ``J_t q~_dot = K_t e_t`` (the target scaled so that the velocity that meets it in what
   the levels above leave free stays below the task's ``max_rate``, a smooth saturation
   where the analytical law clips its command); manipulability
   as the inequality ``dw_i/dq q_dot >= K_w (w_bar - w_i)`` (``w_i >= w_bar``, eqs. 29-30; rows
   only within ``manipulability_margin`` of the threshold, where a one-tick step can reach
   it). The palm task of eq. (32) is a hard row of level 1.
4. **regularisation**: among the lexicographic optima, the one of least weighted norm
   ``q~_dot^T W q~_dot`` (the ``W`` of eq. 15's weighted pseudo-inverse) — the solver's own
   final minimal-norm stage, in the variables ``y = W^(1/2) q~_dot``. No constraint cost and no
   supervisor: the constraints are hard rows and hold by construction.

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
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints.collision import FingerCollision
from hqp_dex.constraints.cost import WeightedCostSum
from hqp_dex.constraints.joint_limits import JointLimits
from hqp_dex.control.redundancy import null_projector
from hqp_dex.control.supervisor import MainTask, SupervisorTick, TaskEvent, unique_tasks
from hqp_dex.exceptions import SolverError
from hqp_dex.hqp import HierarchicalSolver, HierarchySolution, Level
from hqp_dex.hqp.laws import pinv
from hqp_dex.robots.robot import RobotModel
from hqp_dex.tasks.manipulability import Manipulability
from hqp_dex.tasks.palm_distance import PalmDistance
from hqp_dex.tasks.task import Task, TaskContext

FloatArray = NDArray[np.float64]

__all__ = ["TRANSITIONS", "HQPStage", "HQPStageConfig"]

TRANSITIONS = ("intermediate", "rho")
"""Transition methods of tasks entering the stack."""

HARD = "hard"
BEYOND = "hard: limits beyond reach"
CLOSURE = "closure"
FREE = "free tips"
MANIPULABILITY = "manipulability"
RANK_TOL = 1e-10  # relative: rows below it count as dependent on the rows above
_ACTIVE = 1.0 - 1e-3  # activation at which a transition ends (the rest, 1e-3 of it, at once)


@dataclass(frozen=True)
class HQPStageConfig:
    """Parameters of the HQP first stage.

    Attributes:
        period: Control period ``T`` [s] of the one-tick predictions.
        joint_velocity_limit: Bound on ``|q_dot_j|`` of the active joints [rad/s].
        passive_velocity_limit: Bound on ``|eta_dot_j|`` of the passive joints [rad/s].
        slide_rate_limit: Bound on the rates of the chart coordinates ``xi`` (how fast a
            contact point slides) [unit of xi / s], tighter than ``passive_velocity_limit``
            (``None``: that one).
        limit_gain: Damper gain of joint limits and chart domains, in ``(0, 1]``.
        distance_gain: Damper gain of finger distances and the palm surface, in ``(0, 1]``.
        collision_margin: Couples of fingers closer than ``d_s`` plus this get a row [m].
        manipulability_margin: Fingers with ``w < w_bar`` plus this get a row.
        palm_margin: Palms with ``F > -palm_margin`` (``F`` of eq. 32, 0 on ``S``) get a row.
        domain_margin: Margin inside finite chart bounds [unit of xi].
        transition: ``"intermediate"`` or ``"rho"`` (see the module docstring).
        mu: ``mu`` of the activations [1/s] (the paper's transition rate).
        solver: Backend of :class:`~hqp_dex.hqp.HierarchicalSolver`.
        strategy: Its strategy (``"auto"``, ``"cascade"`` or ``"qp"``).
    """

    period: float
    joint_velocity_limit: float = 2.0
    passive_velocity_limit: float = 2.0
    slide_rate_limit: float | None = None
    limit_gain: float = 0.5
    distance_gain: float = 0.5
    collision_margin: float = 0.1
    manipulability_margin: float = 0.5
    palm_margin: float = 0.5
    domain_margin: float = 1e-3
    transition: str = "intermediate"
    mu: float = 5.0
    solver: str = "proxsuite"
    strategy: str = "auto"

    def __post_init__(self) -> None:
        if self.transition not in TRANSITIONS:
            raise ValueError(
                f"transition should be one of {list(TRANSITIONS)} but got {self.transition!r}"
            )
        for name in ("limit_gain", "distance_gain"):
            g = getattr(self, name)
            if not 0.0 < g <= 1.0:
                raise ValueError(f"{name} should be in (0, 1] but got {g!r}")
        for name in ("period", "joint_velocity_limit", "passive_velocity_limit", "mu"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} should be finite and > 0 but got {v!r}")
        for name in ("collision_margin", "manipulability_margin", "palm_margin", "domain_margin"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} should be finite and >= 0 but got {v!r}")


@dataclass
class LevelStats:
    """Per-level solve statistics over a run.

    Attributes:
        solves: Solves that held the level. iterations: Their iterations (QP iterations
        plus equality-constrained solves). fallbacks: Solves where the primary backend
        failed on the level. unsatisfied: Solves that left the level unmet (least
        violation).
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
    """One group of rows of a level (its activation key decides its transition)."""

    key: str
    A: FloatArray
    b: FloatArray


class _Hard(NamedTuple):
    """The hard level of a tick (in ``y``) and what was evaluated on the way."""

    C: FloatArray
    lower: FloatArray
    upper: FloatArray
    beyond: tuple[FloatArray, FloatArray, FloatArray] | None  # its own level, just below
    cost: float  # C_Sigma of eq. (19), logged for comparison (never in the command)
    palm_F: FloatArray  # F of eq. (32) per task index (NaN for the other tasks)


@dataclass
class _Stats:
    levels: dict[str, LevelStats] = field(default_factory=dict)
    failures: int = 0
    least_violation_ticks: int = 0
    transition_ticks: int = 0


class HQPStage:
    """The HQP first stage, a drop-in for :class:`~hqp_dex.control.supervisor.Supervisor`
    in :class:`~hqp_dex.control.two_stage.TwoStageController`.

    Args:
        tasks: The secondary tasks in the paper's priority order (the same objects as the
            supervisor's): equality tasks become levels, :class:`Manipulability` tasks
            inequalities of one level, :class:`PalmDistance` tasks hard rows.
        cost: ``C_Sigma`` of eq. (19); its :class:`JointLimits` and :class:`FingerCollision`
            give the hard rows (their safe range and ``d_s``), and its value is logged for
            comparison with the analytical law (it does not enter the command).
        config: Parameters.
        robot: The robot.
        sizes: Sizes of ``q~`` for which solvers are made at construction (others when first
            met); default ``nq .. nq + N dim_eta`` for ``N`` finger frames.
    """

    def __init__(
        self,
        tasks: Sequence[Task],
        cost: WeightedCostSum,
        config: HQPStageConfig,
        robot: RobotModel,
        *,
        sizes: Sequence[int] | None = None,
    ) -> None:
        self.tasks = unique_tasks(tasks)
        self.cost = cost
        self.config = config
        self.robot = robot
        limits = [c for c in cost.costs if isinstance(c, JointLimits)]
        collisions = [c for c in cost.costs if isinstance(c, FingerCollision)]
        self.joint_limits = limits[0] if limits else None
        self.collision = collisions[0] if collisions else None
        self._equality = [
            k for k, t in enumerate(self.tasks) if not isinstance(t, Manipulability | PalmDistance)
        ]
        self._manip = [k for k, t in enumerate(self.tasks) if isinstance(t, Manipulability)]
        self._palms = [k for k, t in enumerate(self.tasks) if isinstance(t, PalmDistance)]
        self._bound_rates = any(self.tasks[k].max_rate is not None for k in self._equality)
        if sizes is None:
            nmax = robot.nq + len(robot.finger_frames) * robot.space.dim_eta
            sizes = range(robot.nq, nmax + 1)
        self._solvers: dict[tuple[int, bool], HierarchicalSolver] = {}
        for n in sizes:
            self._solver(int(n))
            self._solver(int(n), hat=True)
        self._eye: dict[int, FloatArray] = {}
        self._v_lo: dict[int, FloatArray] = {}
        self._bounded_cache: dict[int, bool] = {}
        jl_w = [w for c, w in zip(cost.costs, cost.weights, strict=True) if c is self.joint_limits]
        ca_w = [w for c, w in zip(cost.costs, cost.weights, strict=True) if c is self.collision]
        self._w_jl = float(jl_w[0]) if jl_w else 0.0
        self._w_ca = float(ca_w[0]) if ca_w else 0.0
        self._since: dict[str, float] = {}
        self._stats = _Stats()
        self._infeasible = False
        self.events: list[TaskEvent] = []
        self.last_solution: HierarchySolution | None = None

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

    def reset(self) -> None:
        """Forget the transitions, the warm starts, the statistics and the event log (a new
        run)."""
        self._since.clear()
        self._stats = _Stats()
        self._infeasible = False
        self.events = []
        self.last_solution = None
        for sv in self._solvers.values():
            sv.reset()

    def step(self, t: float, ctx: TaskContext, main: MainTask) -> SupervisorTick:
        """One tick: build the hierarchy at ``ctx`` and solve it.

        Args:
            t: Time [s].
            ctx: The references ``(q_d, eta_d)`` of the grasp (``ctx.robot`` updated there).
            main: The main task: the image of its velocity under its rows gives the targets
                of the closure and free-tip levels; its ``N`` (computed here otherwise, when
                a task needs it) and velocity start the rate bounds of the tasks below.

        Returns:
            The tick, as the supervisor's: ``qdot`` ``(n,)``, per task its activation
            (``rho``), whether it is in the hierarchy, its value; ``C`` is ``C_Sigma`` at
            ``ctx.q`` (logged only), ``extras["hard_violation"]`` the hard level's violation.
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

        # ---- 1. hard level (in y = W^(1/2) q~_dot: q~_dot = s * y)
        hard = self._hard_rows(ctx, s)
        # ---- 2. main task
        closure = _Rows(CLOSURE, J_main[:cr] * s, J_main[:cr] @ velocity)
        free: list[_Rows] = []
        for k, i in enumerate(main.free_tips):
            rows = slice(cr + k * d, cr + (k + 1) * d)
            key = f"free f{i + 1}"
            present.add(key)
            free.append(_Rows(key, J_main[rows] * s, J_main[rows] @ velocity))
        # ---- 3. secondary tasks
        sigma = np.full(len(self.tasks), np.nan)
        rho = np.zeros(len(self.tasks))
        in_stack = np.zeros(len(self.tasks), dtype=bool)
        secondary: list[_Rows] = []  # one level each, in the paper's order
        P: FloatArray | None = None  # projector onto what the levels above leave free (y)
        y_acc = velocity / s  # what they command (y): eq. (15) and the free tips, least W-norm
        for k in self._equality:
            task = self.tasks[k]
            if not task.applicable(ctx):
                continue
            v = task.compute(ctx)
            sigma[k] = v.sigma[0]
            present.add(task.name)
            in_stack[k] = True
            A_y = v.J * s
            b = task.gain * task.error(v)
            if self._bound_rates:
                if P is None:
                    N = null_projector(J_main, n, w_inv) if main.N is None else main.N
                    P = N * (s[None, :] / s[:, None])  # S^-1 N_W S, S = W^(-1/2)
                b, P, y_acc = self._bounded_target(task, A_y, b, P, y_acc, s)
            secondary.append(_Rows(task.name, A_y, b))
        C_m, lo_m = [], []
        for k in self._manip:
            task = self.tasks[k]
            assert isinstance(task, Manipulability)
            in_stack[k] = True
            rho[k] = 1.0
            w, dw = task.inequality_row(ctx, cfg.manipulability_margin)
            sigma[k] = task.sigma_of(w)
            if dw is not None:
                C_m.append(dw * s)
                lo_m.append(task.gain * (task.threshold - w))
        for k in self._palms:
            in_stack[k] = True
            rho[k] = 1.0
            sigma[k] = max(hard.palm_F[k], 0.0)
        # ---- activations
        for key in list(self._since):
            if key not in present:
                del self._since[key]
                if any(key == tk.name for tk in self.tasks):
                    events.append(TaskEvent(t, key, "removed", "no longer applicable"))
        groups = [*free, *secondary]
        h = {g.key: self._activation(g.key, t) for g in groups}
        for k in self._equality:
            if in_stack[k]:
                rho[k] = h[self.tasks[k].name]
                if self._since[self.tasks[k].name] == t:
                    events.append(TaskEvent(t, self.tasks[k].name, "inserted", "applicable"))
        moving = [g for g in groups if h[g.key] < _ACTIVE]

        def levels(skip: bool) -> list[Level]:
            out = []
            out.append(Level.unchecked(n, C=hard.C, lower=hard.lower, upper=hard.upper, name=HARD))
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
            for g in secondary:
                if not (skip and h[g.key] < _ACTIVE):
                    out.append(Level.unchecked(n, A=g.A, b=g.b, name=g.key))
            if C_m:
                out.append(
                    Level.unchecked(n, C=np.vstack(C_m), lower=np.array(lo_m), name=MANIPULABILITY)
                )
            return out

        sol: HierarchySolution | None = None
        try:
            if moving:
                self._stats.transition_ticks += 1
                x_hat = None
                if cfg.transition == "intermediate":
                    try:
                        x_hat = self._solver(n, hat=True).solve(levels(True)).x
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
            sol = self._solver(n).solve(levels(False))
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
        self.last_solution = sol
        self.events += events
        return SupervisorTick(
            qdot=qdot,
            rho=rho,
            in_stack=in_stack,
            sigma=[sigma[k : k + 1] for k in range(len(self.tasks))],
            C=hard.cost,
            C_predicted=math.nan,
            events=events,
            extras={"hard_violation": violation},
        )

    # ------------------------------------------------------------------ internals

    @staticmethod
    def _bounded_target(
        task: Task,
        A_y: FloatArray,
        b: FloatArray,
        P: FloatArray,
        y_acc: FloatArray,
        s: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The target of an equality task, scaled so that the velocity the level adds stays
        below the task's ``max_rate``; the projector and the accumulated command for the
        levels below.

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
        Inequality rows are not counted (none binds in the exchange's tasks)."""
        R = A_y @ P
        RRt = R @ R.T
        scale = float(np.trace(RRt))
        done = A_y @ y_acc
        if scale <= RANK_TOL**2 * max(float(np.sum(A_y * A_y)), 1e-300):
            return done, P, y_acc
        R_pinv = R.T / float(RRt[0, 0]) if R.shape[0] == 1 else pinv(R, RANK_TOL * math.sqrt(scale))
        du = R_pinv @ (b - done)
        alpha = 1.0
        if task.max_rate is not None:
            norm = float(np.linalg.norm(s * du))
            alpha = 1.0 / math.sqrt(1.0 + (norm / task.max_rate) ** 2) if task.max_rate > 0 else 0.0
        return done + alpha * (b - done), P - R_pinv @ R, y_acc + alpha * du

    def _hard_rows(self, ctx: TaskContext, s: FloatArray) -> _Hard:
        """The hard level in ``y``, the limits beyond reach, ``C_Sigma`` and the palms'
        ``F``."""
        cfg = self.config
        robot = ctx.robot
        n, nq = ctx.n, robot.nq
        T = cfg.period
        # velocity bounds of q~_dot merged with the limit and domain dampers
        v_lo = self._v_lo.get(n)
        if v_lo is None:
            v_lo = self._v_lo[n] = np.empty(n)
            v_lo[:nq] = -cfg.joint_velocity_limit
            v_lo[nq:] = -cfg.passive_velocity_limit
        if cfg.slide_rate_limit is not None:
            v_lo = v_lo.copy()
        v_up = -v_lo
        l_lo = np.full(n, -np.inf)
        l_up = np.full(n, np.inf)
        jl = self.joint_limits
        if jl is not None:
            if jl.joints is None:
                qq = ctx.q
                l_lo[:nq] = (cfg.limit_gain / T) * (jl.lower - qq)
                l_up[:nq] = (cfg.limit_gain / T) * (jl.upper - qq)
            else:
                qq = ctx.q[jl.joints]
                l_lo[jl.joints] = (cfg.limit_gain / T) * (jl.lower - qq)
                l_up[jl.joints] = (cfg.limit_gain / T) * (jl.upper - qq)
        for i in ctx.active:
            surface = ctx.fingers[i].surface
            if cfg.slide_rate_limit is None and not self._bounded(surface):
                continue
            for k, col in enumerate(ctx.xi_columns(i)):
                if col < 0:
                    continue
                if cfg.slide_rate_limit is not None:
                    v_lo[col], v_up[col] = -cfg.slide_rate_limit, cfg.slide_rate_limit
                xi = ctx.eta[i, k]
                lo, up = surface.lower[k] + cfg.domain_margin, surface.upper[k] - cfg.domain_margin
                if math.isfinite(lo):
                    l_lo[col] = cfg.limit_gain * (lo - xi) / T
                if math.isfinite(up):
                    l_up[col] = cfg.limit_gain * (up - xi) / T
        lo_b = np.maximum(v_lo, l_lo)
        up_b = np.minimum(v_up, l_up)
        eye = self._eye.get(n)
        if eye is None:
            eye = self._eye[n] = np.eye(n)
        rows = [eye]
        lows = [lo_b / s]
        ups = [up_b / s]
        bad = np.flatnonzero(lo_b > up_b)
        beyond = None
        if bad.size:  # a limit beyond reach within the velocity bound: a level of its own
            lows[0][bad], ups[0][bad] = v_lo[bad] / s[bad], v_up[bad] / s[bad]
            beyond = (eye[bad], l_lo[bad] / s[bad], l_up[bad] / s[bad])
        # C_Sigma of eq. (19), logged for comparison (never used in the command)
        C = 0.0
        if jl is not None and (float(qq.min()) <= jl.lower or float(qq.max()) > jl.upper):
            C += self._w_jl * float(jl.terms(ctx.q)[0].sum())
        # finger collisions: d + T d_dot >= d_s, damped
        if self.collision is not None:
            col = self.collision
            dist, G = col.distance_rows(robot, col.d_s + cfg.collision_margin)
            if dist.size:
                R = np.zeros((dist.size, n))
                R[:, :nq] = G
                rows.append(R * s)
                lows.append(cfg.distance_gain * (col.d_s - dist) / T)
                ups.append(np.full(dist.size, np.inf))
                near = dist[dist <= col.d_s]
                C += self._w_ca * float(np.sum(col.k * (col.d_s - near) / near**2))
        # palms outside the surface S of eq. (32): F + T F_dot <= 0, damped
        # (rows only within palm_margin of S: farther, no tick can reach it)
        palm_F = np.full(len(self.tasks), np.nan)
        for k in self._palms:
            task = self.tasks[k]
            assert isinstance(task, PalmDistance)
            F = task.value(ctx)
            palm_F[k] = F
            if F + cfg.palm_margin > 0.0:
                F, row = task.implicit_row(ctx)
                rows.append((row * s)[None, :])
                lows.append(np.array([-np.inf]))
                ups.append(np.array([-cfg.distance_gain * F / T]))
        return _Hard(np.vstack(rows), np.concatenate(lows), np.concatenate(ups), beyond, C, palm_F)

    def _bounded(self, surface: object) -> bool:
        """Whether a surface's chart has a finite bound (cached per surface)."""
        key = id(surface)
        b = self._bounded_cache.get(key)
        if b is None:
            lo = np.asarray(getattr(surface, "lower", ()), dtype=float)
            up = np.asarray(getattr(surface, "upper", ()), dtype=float)
            b = self._bounded_cache[key] = bool(np.isfinite(lo).any() or np.isfinite(up).any())
        return b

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
