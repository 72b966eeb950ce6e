"""Differential IK of a 7-joint arm (Franka Panda) with this package's hierarchical solver and
with Pink, interleaved tick by tick in one process on the same targets.

The robot is the Panda URDF shipped by the pip package ``example-robot-data`` (located through
the package's installed files, ``.../robots/panda_description/urdf/panda.urdf``), loaded with
pinocchio, the two finger joints locked (:func:`load_panda`): 7 revolute joints, frame
``panda_hand_tcp``. Every method runs its own copy of the robot state (``q``, its pinocchio
data), from the same start, with the same target at every tick; per tick the methods take
turns in a new shuffled order.

One differential-IK tick (``dt``, 1 ms by default), in the variables ``Δq = v dt`` of Pink or
``v`` [rad/s] of the hierarchy:

* **limits**: joint positions as bounds on the step, as Pink's ``ConfigurationLimit``
  (``Δq <= g (q_max - q)``, ``Δq >= g (q_min - q)``, ``g = 0.5``), and velocities as Pink's
  ``VelocityLimit`` (``|Δq| <= v_max dt``);
* **end effector**: the 6D error ``e = log6(T_b^-1 T_target)`` (a body twist, LOCAL frame)
  with the Jacobian ``J_e = -Jlog6(T_target^-1 T_b) J_b`` (``J_b``: pinocchio's LOCAL frame
  Jacobian), exactly the error and Jacobian of Pink's ``FrameTask`` (unit position and
  orientation costs): the task ``J_e Δq = -α e`` (``α``: the task gain, 1 = dead-beat);
* **posture**: ``Δq = α_p (q_0 - q)`` (Pink's ``PostureTask``).

Methods:

* ``hqp``: ``HierarchicalSolver(7)`` on three levels, strictly prioritised: the limits as one
  box ``max(-v_max, g (q_min - q) / dt) <= v <= min(v_max, g (q_max - q) / dt)``, the end
  effector ``-J_e v = α e / dt``, the posture ``v = α_p (q_0 - q) / dt``;
* ``hqp-damped``: the same, the end-effector level damped (``Level(damping=λ)``) with
  ``λ = sqrt(lm) α |e|``, which is Pink's ``lm_damping = lm`` (Pink adds ``lm |α e|^2 ||Δq||^2``
  to the task's cost; ``lm = 1``: ``λ = |e|`` with ``α = 1``);
* ``pink``: Pink's weighted formulation, ``FrameTask`` (costs 1) + ``PostureTask`` (cost
  ``1e-3``) under ``ConfigurationLimit`` and ``VelocityLimit``, solved with
  ``solver="daqp"`` and ``damping=1e-12`` (Pink's default Tikhonov term), frame task
  undamped;
* ``pink-damped``: the same with the frame task's ``lm_damping = lm``.

Pink's tick is what ``pink.solve_ik`` does (``check_limits``, ``build_ik``,
``qpsolvers.solve_problem``, ``/ dt``; written out so that its solve can be timed alone); both
integrate with ``pinocchio.integrate`` and recompute the kinematics once per tick.

Timed per tick: the *solve* (``HierarchicalSolver.solve``; Pink's ``qpsolvers.solve_problem``)
and the *iteration* (kinematics, error and Jacobian, building the levels or Pink's QP, the
solve, the integration). Scenarios:

* ``tracking``: the target moves on a circle of radius 0.1 m (period 2 s) with a rotation of up
  to 0.3 rad about the tool axis for ``--ticks`` ticks, then holds still for ``--hold`` ticks;
  reported: the final end-effector error ``|e|`` (6D) and its position part, the largest
  overshoot of the joint position limits [rad] and of the velocity limits [rad/s];
* ``out-of-reach``: the target 2 m from the start pose (same orientation), ``--reach-ticks``
  ticks (3000 by default); reported: the speed ``|v|`` over time (at a few ticks, and the first
  tick from which it stays below ``1e-6`` rad/s), and the distance to the best reachable pose:
  the minimiser of the end-effector cost ``1/2 |e(q)|^2`` within the joint limits, found
  independently by L-BFGS-B (scipy, exact gradient ``J_e^T e``) from several starts
  (:func:`best_reachable`); reported as the cost gap and the pose distance ``|log6|``.

Usage::

    python studies/bench_ik.py                       # both scenarios, default lengths
    python studies/bench_ik.py --quick               # short runs
    python studies/bench_ik.py --ticks 1000 --reach-ticks 5000 --lm 1.0 --posture-gain 0.001

Writes ``bench_ik.md`` and ``bench_ik_speed.csv`` (speed of every method at every tick of the
out-of-reach run) to ``--out-dir`` (``studies/results/``, git-ignored).
"""

from __future__ import annotations

import argparse
import csv
import importlib.metadata
import os
import random
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.optimize import minimize
from tqdm import tqdm

from hqp_dex.hqp import HierarchicalSolver, Level

FloatArray = NDArray[np.float64]

METHODS = ("hqp", "hqp-damped", "pink", "pink-damped")
RESULTS = Path(__file__).resolve().parent / "results"
#: The Panda's "ready" configuration: the start and the posture target.
Q_READY = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
PANDA_URDF = "robots/panda_description/urdf/panda.urdf"
SPEED_TOL = 1e-6


@dataclass(frozen=True)
class IkSettings:
    """Parameters of the IK tick, the same for every method.

    Attributes:
        dt: Tick [s].
        gain: End-effector task gain ``α`` (Pink's ``FrameTask.gain``; 1 = dead-beat).
        posture_gain: Posture gain ``α_p`` (``α_p / dt`` [1/s] in the hierarchy).
        posture_cost: Weight of Pink's ``PostureTask`` (the frame task's costs are 1).
        limit_gain: Gain of the position limits (Pink's ``config_limit_gain``).
        lm: Levenberg–Marquardt scale of the damped methods (Pink's ``lm_damping``;
            ``λ = sqrt(lm) α |e|`` in the hierarchy).
        pink_damping: Pink's Tikhonov ``damping`` of ``solve_ik``.
        pink_solver: The QP solver of Pink (a qpsolvers name).
        unchecked: Build the hierarchy's levels with ``Level.unchecked`` instead of ``Level()``.
    """

    dt: float = 1e-3
    gain: float = 1.0
    posture_gain: float = 0.1
    posture_cost: float = 1e-3
    limit_gain: float = 0.5
    lm: float = 1.0
    pink_damping: float = 1e-12
    pink_solver: str = "daqp"
    unchecked: bool = False


@dataclass
class Robot:
    """The arm: pinocchio model (7 joints), end-effector frame and limits."""

    model: Any
    frame: str
    frame_id: int
    q_min: FloatArray
    q_max: FloatArray
    v_max: FloatArray


def panda_urdf() -> Path:
    """Path of the Panda URDF installed by the pip package ``example-robot-data``.

    Raises:
        FileNotFoundError: the package (or the URDF in it) is not installed.
    """
    try:
        files = importlib.metadata.files("example-robot-data") or []
    except importlib.metadata.PackageNotFoundError as exc:
        raise FileNotFoundError(
            "the Panda URDF comes from the pip package example-robot-data: "
            'pip install -e ".[bench]"'
        ) from exc
    for f in files:
        if str(f).endswith(PANDA_URDF):
            return Path(str(f.locate()))
    raise FileNotFoundError(f"example-robot-data has no {PANDA_URDF}")


def load_panda() -> Robot:
    """The Panda arm from :func:`panda_urdf`, finger joints locked (7 revolute joints)."""
    full = pin.buildModelFromUrdf(str(panda_urdf()))
    fingers = [
        full.getJointId(name)
        for name in ("panda_finger_joint1", "panda_finger_joint2")
        if full.existJointName(name)
    ]
    model = pin.buildReducedModel(full, fingers, pin.neutral(full)) if fingers else full
    frame = "panda_hand_tcp" if model.existFrame("panda_hand_tcp") else "panda_hand"
    return Robot(
        model=model,
        frame=frame,
        frame_id=int(model.getFrameId(frame)),
        q_min=np.array(model.lowerPositionLimit, dtype=float),
        q_max=np.array(model.upperPositionLimit, dtype=float),
        v_max=np.array(model.velocityLimit, dtype=float),
    )


def frame_pose(robot: Robot, q: FloatArray) -> Any:
    """The end-effector pose ``T_b`` (``pin.SE3``) at ``q``."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.frame_id].copy()


def ee_error(robot: Robot, data: Any, target: Any) -> tuple[FloatArray, FloatArray]:
    """The error ``e = log6(T_b^-1 T_target)`` and its Jacobian ``J_e`` (``(6, 7)``) from the
    kinematics already in ``data`` (``computeJointJacobians`` + ``updateFramePlacements``)."""
    oMf = data.oMf[robot.frame_id]
    e = pin.log6(oMf.actInv(target)).vector
    Jb = pin.getFrameJacobian(robot.model, data, robot.frame_id, pin.ReferenceFrame.LOCAL)
    return e, -pin.Jlog6(target.actInv(oMf)) @ Jb


@dataclass
class Tick:
    """One tick of one method: the velocity [rad/s], times [s], and the path of the solve."""

    v: FloatArray
    solve: float
    iteration: float
    path: str


class HqpIk:
    """The hierarchy (limits, end effector, posture) with :class:`HierarchicalSolver`.

    Args:
        robot: The arm.
        settings: The tick's parameters.
        damped: Damp the end-effector level with ``λ = sqrt(lm) α |e|``.
        q0: Start configuration, also the posture target.
    """

    def __init__(self, robot: Robot, settings: IkSettings, *, damped: bool, q0: FloatArray):
        self.robot = robot
        self.s = settings
        self.damped = damped
        self.q = q0.copy()
        self.q_posture = q0.copy()
        self.data = robot.model.createData()
        self.solver = HierarchicalSolver(robot.model.nv)
        self._eye = np.eye(robot.model.nv)

    def _level(
        self,
        name: str,
        *,
        A: FloatArray | None = None,
        b: FloatArray | None = None,
        C: FloatArray | None = None,
        lower: FloatArray | None = None,
        upper: FloatArray | None = None,
        damping: float | None = None,
    ) -> Level:
        if not self.s.unchecked:
            return Level(A=A, b=b, C=C, lower=lower, upper=upper, name=name, damping=damping)
        lv = Level.unchecked(self._eye.shape[0], A, b, C, lower, upper, name)
        if damping is not None:
            lv.damping = damping
        return lv

    def step(self, target: Any) -> Tick:
        """One tick towards ``target`` (``pin.SE3``); updates ``q``."""
        s, r = self.s, self.robot
        t0 = time.perf_counter()
        pin.computeJointJacobians(r.model, self.data, self.q)
        pin.updateFramePlacements(r.model, self.data)
        e, Je = ee_error(r, self.data, target)
        g = s.limit_gain / s.dt
        limits = self._level(
            "limits",
            C=self._eye,
            lower=np.maximum(-r.v_max, g * (r.q_min - self.q)),
            upper=np.minimum(r.v_max, g * (r.q_max - self.q)),
        )
        lam = float(np.sqrt(s.lm) * s.gain * np.linalg.norm(e)) if self.damped else None
        ee = self._level("ee", A=-Je, b=(s.gain / s.dt) * e, damping=lam)
        posture = self._level(
            "posture", A=self._eye, b=(s.posture_gain / s.dt) * (self.q_posture - self.q)
        )
        t1 = time.perf_counter()
        sol = self.solver.solve([limits, ee, posture])
        t2 = time.perf_counter()
        v = sol.x
        self.q = pin.integrate(r.model, self.q, v * s.dt)
        t3 = time.perf_counter()
        return Tick(v, t2 - t1, t3 - t0, sol.path)


class PinkIk:
    """Pink's weighted formulation (see the module docstring).

    Args:
        robot: The arm.
        settings: The tick's parameters.
        damped: Give the frame task ``lm_damping = lm``.
        q0: Start configuration, also the posture target.
    """

    def __init__(self, robot: Robot, settings: IkSettings, *, damped: bool, q0: FloatArray):
        import pink
        import qpsolvers
        from pink.limits import ConfigurationLimit, VelocityLimit

        self._pink = pink
        self._solve_problem = qpsolvers.solve_problem
        self.robot = robot
        self.s = settings
        self.configuration = pink.Configuration(robot.model, robot.model.createData(), q0)
        self.frame_task = pink.FrameTask(
            robot.frame,
            position_cost=1.0,
            orientation_cost=1.0,
            lm_damping=settings.lm if damped else 0.0,
            gain=settings.gain,
        )
        self.posture_task = pink.PostureTask(cost=settings.posture_cost, gain=settings.posture_gain)
        self.posture_task.set_target(q0)
        self.tasks = [self.frame_task, self.posture_task]
        self.limits = [
            ConfigurationLimit(robot.model, config_limit_gain=settings.limit_gain),
            VelocityLimit(robot.model),
        ]

    @property
    def q(self) -> FloatArray:
        """The current configuration."""
        return np.asarray(self.configuration.q, dtype=float)

    def step(self, target: Any) -> Tick:
        """One tick towards ``target``: ``pink.solve_ik`` written out (its solve timed
        alone), then ``Configuration.integrate_inplace`` (which recomputes the kinematics)."""
        s = self.s
        t0 = time.perf_counter()
        self.frame_task.set_target(target)
        self.configuration.check_limits(safety_break=False)
        problem = self._pink.build_ik(
            self.configuration, self.tasks, s.dt, damping=s.pink_damping, limits=self.limits
        )
        t1 = time.perf_counter()
        result = self._solve_problem(problem, solver=s.pink_solver)
        t2 = time.perf_counter()
        if not result.found or result.x is None:
            raise RuntimeError(f"Pink's QP ({s.pink_solver}) found no solution")
        v = result.x / s.dt
        self.configuration.integrate_inplace(v, s.dt)
        t3 = time.perf_counter()
        return Tick(v, t2 - t1, t3 - t0, s.pink_solver)


Stepper = HqpIk | PinkIk


def make_methods(
    robot: Robot, settings: IkSettings, methods: Sequence[str], q0: FloatArray
) -> dict[str, Stepper]:
    """The IK loops named in ``methods`` (of :data:`METHODS`), all from ``q0``."""
    out: dict[str, Stepper] = {}
    for name in methods:
        damped = name.endswith("-damped")
        if name.startswith("hqp"):
            out[name] = HqpIk(robot, settings, damped=damped, q0=q0)
        elif name.startswith("pink"):
            out[name] = PinkIk(robot, settings, damped=damped, q0=q0)
        else:
            raise ValueError(f"unknown method {name!r}; known: {METHODS}")
    return out


@dataclass
class Trace:
    """What one method did over a run."""

    solve: list[float] = field(default_factory=list)
    iteration: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)
    paths: dict[str, int] = field(default_factory=dict)
    q_overshoot: float = 0.0
    v_overshoot: float = 0.0
    q_final: FloatArray = field(default_factory=lambda: np.zeros(0))


def run(
    robot: Robot,
    settings: IkSettings,
    targets: Callable[[int], Any],
    ticks: int,
    methods: Sequence[str] = METHODS,
    *,
    q0: FloatArray = Q_READY,
    seed: int = 0,
    progress: tqdm | None = None,
) -> dict[str, Trace]:
    """Run ``methods`` for ``ticks`` ticks, interleaved (a new shuffled order every tick),
    ``targets(i)`` the target pose of tick ``i``; returns each method's :class:`Trace`."""
    steppers = make_methods(robot, settings, methods, q0)
    traces = {k: Trace() for k in steppers}
    for st in make_methods(robot, settings, methods, q0).values():  # untimed warm-up
        st.step(targets(0))
    order = list(steppers)
    shuffle = random.Random(seed)
    for i in range(ticks):
        target = targets(i)
        shuffle.shuffle(order)
        for k in order:
            tick = steppers[k].step(target)
            tr = traces[k]
            tr.solve.append(tick.solve)
            tr.iteration.append(tick.iteration)
            tr.speed.append(float(np.linalg.norm(tick.v)))
            tr.paths[tick.path] = tr.paths.get(tick.path, 0) + 1
            q = steppers[k].q
            over_q = max(float(np.max(q - robot.q_max)), float(np.max(robot.q_min - q)), 0.0)
            over_v = max(float(np.max(np.abs(tick.v) - robot.v_max)), 0.0)
            tr.q_overshoot = max(tr.q_overshoot, over_q)
            tr.v_overshoot = max(tr.v_overshoot, over_v)
        if progress is not None:
            progress.update(1)
    for k, st in steppers.items():
        traces[k].q_final = st.q.copy()
    return traces


def tracking_targets(robot: Robot, ticks: int, dt: float, q0: FloatArray = Q_READY) -> Any:
    """Targets of the ``tracking`` scenario: a circle of radius 0.1 m (period 2 s) in the
    start pose's y-z plane and a rotation about the tool axis of up to 0.3 rad, held still
    after ``ticks``."""
    T0 = frame_pose(robot, q0)

    def target(i: int) -> Any:
        t = min(i, ticks) * dt
        w = 2.0 * np.pi / 2.0
        offset = 0.1 * np.array([0.0, np.sin(w * t), 1.0 - np.cos(w * t)])
        R = T0.rotation @ pin.exp3(np.array([0.0, 0.0, 0.3 * np.sin(0.5 * w * t)]))
        return pin.SE3(R, T0.translation + offset)

    return target


def out_of_reach_target(robot: Robot, distance: float = 2.0, q0: FloatArray = Q_READY) -> Any:
    """The ``out-of-reach`` target: ``distance`` [m] from the start pose along ``(1, 0.3,
    0.5)`` (normalised), same orientation."""
    T0 = frame_pose(robot, q0)
    d = np.array([1.0, 0.3, 0.5])
    return pin.SE3(T0.rotation, T0.translation + distance * d / np.linalg.norm(d))


def ee_cost(robot: Robot, q: FloatArray, target: Any) -> tuple[float, FloatArray]:
    """``1/2 |e(q)|^2`` and its gradient ``J_e^T e``."""
    data = robot.model.createData()
    pin.computeJointJacobians(robot.model, data, q)
    pin.updateFramePlacements(robot.model, data)
    e, Je = ee_error(robot, data, target)
    return 0.5 * float(e @ e), Je.T @ e


def best_reachable(
    robot: Robot,
    target: Any,
    starts: Sequence[FloatArray],
    *,
    seed: int = 0,
    random_starts: int = 8,
) -> FloatArray:
    """The configuration minimising ``1/2 |e(q)|^2`` within the joint limits: L-BFGS-B (exact
    gradient) from ``starts`` and ``random_starts`` uniform draws in the limits; the best."""
    rng = np.random.default_rng(seed)
    inits = [np.clip(s, robot.q_min, robot.q_max) for s in starts]
    inits += [rng.uniform(robot.q_min, robot.q_max) for _ in range(random_starts)]
    bounds = list(zip(robot.q_min, robot.q_max, strict=True))
    best_q, best_f = inits[0], np.inf
    for q in inits:
        res = minimize(
            lambda x: ee_cost(robot, x, target),
            q,
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": 20000, "ftol": 1e-16, "gtol": 1e-13, "maxcor": 30},
        )
        if res.fun < best_f:
            best_q, best_f = np.asarray(res.x, dtype=float), float(res.fun)
    return best_q


def quantiles_us(samples: Sequence[float]) -> tuple[float, float]:
    """Median and 99th percentile of ``samples`` [s], in µs."""
    a = np.asarray(samples) * 1e6
    return float(np.median(a)), float(np.percentile(a, 99))


def settle_tick(speed: Sequence[float], tol: float = SPEED_TOL) -> int | None:
    """The first tick from which the speed stays below ``tol`` to the end (``None``: never)."""
    above = np.flatnonzero(np.asarray(speed) >= tol)
    if not above.size:
        return 0
    last = int(above[-1]) + 1
    return last if last < len(speed) else None


def paths_text(paths: dict[str, int]) -> str:
    """``path:fraction`` of the ticks."""
    total = sum(paths.values())
    return " ".join(f"{p}:{c / total:.2f}" for p, c in sorted(paths.items()))


def tracking_report(robot: Robot, traces: dict[str, Trace], target: Any) -> str:
    """The Markdown table of a tracking run."""
    lines = [
        "| method | solve median / p99 [µs] | iteration median / p99 [µs] | final \\|e\\| | "
        "final position error [m] | q overshoot [rad] | v overshoot [rad/s] | paths |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for k, tr in traces.items():
        e, _ = ee_cost(robot, tr.q_final, target)
        T = frame_pose(robot, tr.q_final)
        pos = float(np.linalg.norm(T.translation - target.translation))
        sm, sp = quantiles_us(tr.solve)
        im, ip = quantiles_us(tr.iteration)
        lines.append(
            f"| {k} | {sm:.1f} / {sp:.1f} | {im:.1f} / {ip:.1f} | {np.sqrt(2 * e):.1e} | "
            f"{pos:.1e} | {tr.q_overshoot:.1e} | {tr.v_overshoot:.1e} | {paths_text(tr.paths)} |"
        )
    return "\n".join(lines)


def reach_report(robot: Robot, traces: dict[str, Trace], target: Any, q_best: FloatArray) -> str:
    """The Markdown table of an out-of-reach run."""
    f_best, _ = ee_cost(robot, q_best, target)
    T_best = frame_pose(robot, q_best)
    n = len(next(iter(traces.values())).speed)
    marks = [t for t in (10, 100, 300, 1000, 3000, n) if t <= n]
    marks = sorted(set(marks))
    head = " | ".join(f"\\|v\\| @{t}" for t in marks)
    lines = [
        f"| method | solve median / p99 [µs] | iteration median / p99 [µs] | {head} | "
        f"ticks to \\|v\\| < {SPEED_TOL:g} | cost gap | pose distance to best | "
        "q overshoot [rad] | paths |",
        "|---|---|---|" + "---|" * len(marks) + "---|---|---|---|---|",
    ]
    for k, tr in traces.items():
        f, _ = ee_cost(robot, tr.q_final, target)
        T = frame_pose(robot, tr.q_final)
        dist = float(np.linalg.norm(pin.log6(T.actInv(T_best)).vector))
        sm, sp = quantiles_us(tr.solve)
        im, ip = quantiles_us(tr.iteration)
        speeds = " | ".join(f"{tr.speed[t - 1]:.1e}" for t in marks)
        settled = settle_tick(tr.speed)
        lines.append(
            f"| {k} | {sm:.1f} / {sp:.1f} | {im:.1f} / {ip:.1f} | {speeds} | "
            f"{'never' if settled is None else settled} | {f - f_best:.1e} | {dist:.1e} | "
            f"{tr.q_overshoot:.1e} | {paths_text(tr.paths)} |"
        )
    lines.append("")
    lines.append(
        f"Best reachable pose (L-BFGS-B in the joint limits): cost 1/2|e|^2 = {f_best:.6f}, "
        f"position error {np.linalg.norm(T_best.translation - target.translation):.6f} m."
    )
    return "\n".join(lines)


def run_tracking(
    robot: Robot,
    settings: IkSettings,
    ticks: int,
    hold: int,
    methods: Sequence[str] = METHODS,
    progress: tqdm | None = None,
) -> tuple[dict[str, Trace], str]:
    """The ``tracking`` scenario: traces and the Markdown table."""
    targets = tracking_targets(robot, ticks, settings.dt)
    traces = run(robot, settings, targets, ticks + hold, methods, progress=progress)
    return traces, tracking_report(robot, traces, targets(ticks + hold))


def run_out_of_reach(
    robot: Robot,
    settings: IkSettings,
    ticks: int,
    methods: Sequence[str] = METHODS,
    progress: tqdm | None = None,
    random_starts: int = 8,
) -> tuple[dict[str, Trace], str, FloatArray]:
    """The ``out-of-reach`` scenario: traces, the Markdown table and the best reachable
    configuration."""
    target = out_of_reach_target(robot)
    traces = run(robot, settings, lambda i: target, ticks, methods, progress=progress)
    starts = [Q_READY, *(tr.q_final for tr in traces.values())]
    q_best = best_reachable(robot, target, starts, random_starts=random_starts)
    return traces, reach_report(robot, traces, target, q_best), q_best


def versions() -> str:
    """Versions of the packages involved."""
    names = ("hqp_dex", "pin", "pin-pink", "example-robot-data", "daqp", "qpsolvers", "numpy")
    out = []
    for name in names:
        try:
            out.append(f"{name} {importlib.metadata.version(name)}")
        except importlib.metadata.PackageNotFoundError:
            out.append(f"{name} (not installed)")
    return ", ".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    """Run both scenarios (see the module docstring); returns the exit code."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=2000, help="tracking: moving-target ticks")
    parser.add_argument("--hold", type=int, default=500, help="tracking: then held still")
    parser.add_argument("--reach-ticks", type=int, default=3000, help="out-of-reach ticks")
    parser.add_argument("--quick", action="store_true", help="500 + 200 and 3000 ticks")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--dt", type=float, default=IkSettings.dt)
    parser.add_argument("--gain", type=float, default=IkSettings.gain)
    parser.add_argument("--posture-gain", type=float, default=IkSettings.posture_gain)
    parser.add_argument("--lm", type=float, default=IkSettings.lm, help="lm_damping")
    parser.add_argument("--unchecked", action="store_true", help="Level.unchecked levels")
    parser.add_argument(
        "--scenarios",
        nargs="+",
        default=["tracking", "out-of-reach"],
        choices=["tracking", "out-of-reach"],
    )
    parser.add_argument("--out-dir", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.quick:
        args.ticks, args.hold = 500, 200
    warnings.simplefilter("ignore")
    settings = replace(
        IkSettings(),
        dt=args.dt,
        gain=args.gain,
        posture_gain=args.posture_gain,
        lm=args.lm,
        unchecked=args.unchecked,
    )
    robot = load_panda()
    parts = [
        f"Panda ({robot.model.nv} joints, frame {robot.frame}), dt = {settings.dt:g} s, "
        f"gain {settings.gain:g}, posture gain {settings.posture_gain:g} "
        f"({settings.posture_gain / settings.dt:g}/s), lm = {settings.lm:g}, Pink posture cost "
        f"{settings.posture_cost:g}, Pink solver {settings.pink_solver}, levels "
        f"{'Level.unchecked' if settings.unchecked else 'Level()'}.",
        versions(),
    ]
    total = (args.ticks + args.hold) * ("tracking" in args.scenarios)
    total += args.reach_ticks * ("out-of-reach" in args.scenarios)
    speed_rows: dict[str, list[float]] = {}
    load_start = os.getloadavg()[0]
    with tqdm(total=total, desc="ticks", unit="tick") as bar:
        if "tracking" in args.scenarios:
            bar.set_postfix_str("tracking")
            _, table = run_tracking(robot, settings, args.ticks, args.hold, args.methods, bar)
            parts += [f"### tracking ({args.ticks} + {args.hold} ticks)", table]
        if "out-of-reach" in args.scenarios:
            bar.set_postfix_str("out of reach")
            traces, table, _ = run_out_of_reach(
                robot, settings, args.reach_ticks, args.methods, bar
            )
            parts += [f"### out of reach, 2 m ({args.reach_ticks} ticks)", table]
            speed_rows = {k: tr.speed for k, tr in traces.items()}
    parts.append(
        f"Load average (1 min) {load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
        f"end, {os.cpu_count()} cores."
    )
    text = "\n\n".join(parts)
    print()
    print(text)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    (args.out_dir / "bench_ik.md").write_text(text + "\n")
    if speed_rows:
        with (args.out_dir / "bench_ik_speed.csv").open("w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["tick", *speed_rows])
            for i, row in enumerate(zip(*speed_rows.values(), strict=True)):
                writer.writerow([i + 1, *row])
    print(f"\nwrote {args.out_dir / 'bench_ik.md'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
