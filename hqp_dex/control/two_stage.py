"""The two-stage controller of sections 3-4: first stage eq. (15)/(17) with the supervisor of
section 4, second stage eq. (16), and the phases of a manipulation (a scenario's schedule).

Every control tick (period ``dt``, zero-order hold on the torques):

1. *Contact detection.* An approaching fingertip whose measured normal force exceeds the
   threshold joins the grasp as an extended finger; its contact variables are those of its
   reference configuration against the desired object pose (closest point), its pad
   compression ``delta_l_d = f_d / k``.
2. *Phases*, from the scenario's :class:`~hqp_dex.control.schedule.PhaseSchedule`: hold, and
   optionally a transfer (the takers switch to frictional contacts, their contact points then
   constant, and the load is ramped from the givers to them) and a release (the givers leave
   the grasp and retreat along their contact normals). The desired object pose and twist
   ``v~_od`` follow the scenario's :class:`~hqp_dex.control.schedule.ObjectTrajectory`
   (default: held still).
3. *Force planning.* The desired normal (and tangential) forces of the holding tips balance the
   object's weight and the measured forces of the other tips in contact
   (:mod:`hqp_dex.control.force_planner`); the other tips in contact keep their nominal force.
4. *First stage.* ``J~^+ G^T (v~_od + K_o e~_o)`` (eq. 15), the motion of the free tips (approach
   or retreat) in its null space, then the secondary tasks, by one of two resolvers
   (:class:`~hqp_dex.control.resolver.Resolver`): the complete law of section 4.2 under the
   three-layer supervisor (eqs. 17-24, :mod:`hqp_dex.control.supervisor`), or the hierarchy of
   QPs of :mod:`hqp_dex.control.hqp_stage`, which takes the main task and the free tips' motion
   as its own levels. The references ``(q_d, eta_d)`` are integrated.
5. *Second stage* (eq. 16) on the finger joints, joint PD on the others.

The integral of the force errors of the holding tips acts only on their *internal* (squeezing)
component: the projection onto the null space of the map from their normal forces to the
object wrench. Two tips that squeeze the object between them leave the object's position along
their common line undetermined by the forces alone; integrating the whole force error would make
the position loops of eq. (16) give way to the integrators and let the object drift with the
fingers. With the projection, the planned (feedforward) forces carry the load and the position
loops keep the object where the first stage puts it, while the squeeze converges to its plan.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.contact import ContactType, ExtendedFinger, GraspKinematics, GraspState
from hqp_dex.control.clik import ClosedLoopIK
from hqp_dex.control.force_planner import plan_holding_forces, plan_holding_forces_spatial
from hqp_dex.control.force_position import ForcePositionGains, ParallelForcePosition
from hqp_dex.control.resolver import MainTask, Resolver, ResolverTick, TaskEvent
from hqp_dex.control.schedule import ObjectTrajectory, Phase, PhaseKind, PhaseSchedule, TipMode
from hqp_dex.exceptions import SolverError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.tasks.manipulability import (
    FusedManipulability,
    fused_manipulability,
    manipulability,
)
from hqp_dex.tasks.task import TaskContext

FloatArray = NDArray[np.float64]

__all__ = ["ControllerConfig", "TickInfo", "TwoStageController"]


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the two-stage controller.

    Attributes:
        clik_gain: ``K_o`` of eq. (15) [1/s].
        weight_finger, weight_trunk, weight_passive: Diagonal of ``W`` of the weighted
            pseudo-inverse for the finger joints, the other active joints (trunks) and the
            passive joints.
        approach_gain: Gain of the approach of free tips [1/s]: their speed is this gain times
            their distance to the guard zone of the contact point ...
        approach_speed: ... at most this [m/s] ...
        contact_speed: ... and at least this [m/s], so that the tips touch gently but surely.
        guard_distance: Width of the guard zone before the contact point, crossed at
            ``contact_speed`` [m] (a guarded move).
        contact_threshold: Measured force at which a free tip joins the grasp [N] ...
        contact_ticks: ... when it has exceeded it for this many consecutive ticks (a bounce
            at the first touch does not make a contact).
        settle_time: Time after joining before a contact counts as settled [s]; tasks that
            slide contact points wait for it.
        velocity_feedforward: Whether the second stage damps the velocity error
            ``q_dot_d - q_dot`` rather than ``q_dot`` alone (see ``ParallelForcePosition``).
        acceleration_feedforward: Whether the second stage adds the inertial torques
            ``M(q) q_ddot_d`` of the first stage's commanded acceleration (the change of its
            command over the tick, ``(q_dot_d(k) - q_dot_d(k-1)) / dt``; eq. 16 has none), so
            that the joints follow the references when the command changes (a constraint that
            starts to bind, a task that enters) instead of lagging by ``M q_ddot / K``.
        approach_depth: How far beyond the surface (pad compression) the approach aims, so
            that the tips touch while still moving [m].
        register_contacts: Whether a joining tip keeps its reference where it found the
            surface: its compression reference is offset by the model compression of its
            reference at the join minus the force's (``f / k``). Without it, a tip that
            touched a surface the model misplaced by more than ``f / k`` is pulled off it
            by the closure of eq. (15) the moment it joins.
        plan_filter_time: Time constant of the first-order low-pass filter of the other
            tips' measured forces that the holders' force plan balances [s] (0: the raw
            readings). Raw, the plan closes a loop of one tick through the object: a
            takers' reading moves the holders' forces, which move the object, which moves
            the takers' forces; a sensor one tick late makes it oscillate and grow
            (tips 3-4 lost their contacts within 0.15 s of their joins).
        min_force: Lower bound of the planned forces of the holding tips [N].
        gains: Gains of eq. (16) and of the joint PD.
    """

    clik_gain: float = 50.0
    weight_finger: float = 1.0
    weight_trunk: float = 1.0
    weight_passive: float = 1.0
    approach_gain: float = 5.0
    approach_speed: float = 0.1
    contact_speed: float = 2e-3
    guard_distance: float = 0.0
    contact_threshold: float = 0.2
    contact_ticks: int = 3
    settle_time: float = 0.0
    velocity_feedforward: bool = False
    acceleration_feedforward: bool = False
    approach_depth: float = 2e-3
    register_contacts: bool = False
    plan_filter_time: float = 0.0
    min_force: float = 2.0
    gains: ForcePositionGains = field(default_factory=ForcePositionGains)


@dataclass
class TickInfo:
    """What a tick computed (views of the controller's buffers; copy to keep).

    Attributes:
        q_d: Active-joint references [rad], ``(nq,)``.
        eta_d: All contact variables of the references, ``(N, dim_eta)``.
        force_desired: Desired normal forces [N], ``(N,)``.
        in_grasp: Which fingers are in the grasp (extended fingers of eq. 15), ``(N,)``.
        e_o: Per-finger object pose errors of eq. (15) (NaN out of the grasp), ``(N, t)``.
        qtilde_dot: First-stage velocity over ``(q, eta)`` of the grasp.
        friction_demand: Tangential-to-normal force ratio the holding tips need.
        phase: The name of the current phase (the scenario's).
        manipulability: ``w_i`` of every finger at the references (eq. 29), ``(N,)``.
        resolver: The resolver's tick (``None`` without secondary tasks).
        events: Task and phase events of this tick.
        first_stage_time: Wall time of the first stage [s] (eq. 15 terms, tasks, their
            Jacobians and the resolution: the analytical law or the hierarchy solve).
    """

    q_d: FloatArray
    eta_d: FloatArray
    force_desired: FloatArray
    in_grasp: NDArray[np.bool_]
    e_o: FloatArray
    qtilde_dot: FloatArray
    friction_demand: float
    phase: str = "hold"
    manipulability: FloatArray = field(default_factory=lambda: np.zeros(0))
    resolver: ResolverTick | None = None
    events: list[TaskEvent] = field(default_factory=list)
    first_stage_time: float = 0.0


class TwoStageController:
    """Eqs. (15)-(17) and (16) on a robot holding an object, with the supervisor of section 4.

    Args:
        robot: The robot.
        fingers: All extended fingers, in tip order (their contact types at the start).
        holding: Indices of the tips that hold the object with friction at the start (their
            forces are planned online).
        object_mass: Mass of the object [kg] (its weight enters the force plan).
        gravity: Gravity [m/s^2], ``(d,)``.
        nominal_forces: Nominal normal force of every tip [N], ``(N,)``: the grip level of the
            holding tips, the contact force of the others.
        approach_xi: Chart coordinates of the contact points the free tips approach,
            ``(N, dim_xi)`` (rows of holding tips unused).
        config: Gains and thresholds.
        resolver: The secondary tasks and their resolver
            (:class:`~hqp_dex.control.resolver.Resolver`: the supervisor of section 4 or the
            HQP first stage; ``None``: eq. 15 alone).
        schedule: The phases (default: hold).
        trajectory: The desired object motion (default: held still at the pose of
            :meth:`reset`).

    In space the holders' forces are planned by
    :func:`~hqp_dex.control.force_planner.plan_holding_forces_spatial` (soft fingers transmit
    a moment about their normal) and their tangential parts are fed forward as world vectors
    (``tangential_desired`` ``(N, 3)``); the givers of a transfer ramp their normal
    forces only.
    """

    def __init__(
        self,
        robot: RobotModel,
        fingers: Sequence[ExtendedFinger],
        *,
        holding: Sequence[int],
        object_mass: float,
        gravity: ArrayLike,
        nominal_forces: ArrayLike,
        approach_xi: ArrayLike,
        config: ControllerConfig,
        resolver: Resolver | None = None,
        schedule: PhaseSchedule | None = None,
        trajectory: ObjectTrajectory | None = None,
    ) -> None:
        self.robot = robot
        self.fingers = tuple(fingers)
        self.N = len(self.fingers)
        self.space = robot.space
        self.holding = tuple(int(i) for i in holding)
        self.others = tuple(i for i in range(self.N) if i not in self.holding)
        self.object_mass = float(object_mass)
        self.gravity = as_array("gravity", gravity, (self.space.dim_p,)).copy()
        self.nominal = as_array("nominal_forces", nominal_forces, (self.N,)).copy()
        self.approach_xi = as_array("approach_xi", approach_xi, (self.N, self.space.dim_xi)).copy()
        self.config = config
        self.resolver = resolver
        self.schedule = PhaseSchedule() if schedule is None else schedule
        self.trajectory = trajectory
        self.clik = ClosedLoopIK(
            robot,
            self.fingers,
            gain=config.clik_gain,
            weight_active=self._joint_weights(robot, config),
            weight_passive=config.weight_passive,
        )
        # every finger set before a transfer: the holders plus any subset of the others
        sets = []
        for mask in range(2 ** len(self.others)):
            extra = [o for k, o in enumerate(self.others) if mask >> k & 1]
            sets.append([*self.holding, *extra])
        self.clik.prepare(sets)
        self.second = ParallelForcePosition(robot, [f.frame for f in self.fingers], config.gains)
        d = self.space.dim_p
        self.p_d = np.zeros(d)
        self.R_d = np.eye(d)
        self.v_od = np.zeros(self.space.dim_twist)
        self.force_desired = self.nominal.copy()
        # planned tangential forces: along t_i (planar), world vectors (spatial)
        self.tangential_desired = np.zeros(self.N if robot.space.is_planar else (self.N, 3))
        self.in_grasp = np.zeros(self.N, dtype=bool)
        self.mode = self._initial_modes()
        self.holders: tuple[int, ...] = self.holding
        self._phase_index = 0
        self._transfer: Phase | None = None  # the last transfer entered
        self._transfer_t0 = 0.0  # when its ramps start [s]
        self._givers: tuple[int, ...] = ()  # its givers, until they are released
        self.t = 0.0
        self.events: list[TaskEvent] = []
        self._f_min = np.full(self.N, config.min_force)
        self._normals = np.zeros((self.N, d))
        self._points = np.zeros((self.N, d))
        self._targets = np.zeros((self.N, d))
        self._touch = np.zeros((self.N, d))
        self._demand = 0.0
        self._P = np.eye(self.N)
        self._dt = 1e-3
        self._w = np.zeros(self.N)
        self._w_fused: list[FusedManipulability] = []
        self._touching = np.zeros(self.N, dtype=np.int64)
        self._joined = np.full(self.N, -np.inf)
        self._f_transfer_start = self.nominal.copy()
        self._ft_transfer_start = np.zeros_like(self.tangential_desired)
        self._qdot_d_prev = np.zeros(robot.nq)  # the last command (acceleration feedforward)
        self._qddot_d = np.zeros(robot.nq)
        self._f_valid = np.zeros(self.N)  # the last finite force readings [N]
        self._ff_hold = 0  # ticks without the inertial feedforward (a resolver failure)
        self._f_plan = np.zeros(self.N)  # the readings the force plan balances [N]
        self._plan_alpha, self._plan_dt = 1.0, -1.0
        self._dl_offset = np.zeros(self.N)  # compression offsets registered at the joins [m]

    def _initial_modes(self) -> list[TipMode]:
        """The holding tips in the grasp, the others approaching."""
        return [TipMode.GRASP if i in self.holding else TipMode.APPROACH for i in range(self.N)]

    @staticmethod
    def _joint_weights(robot: RobotModel, config: ControllerConfig) -> FloatArray:
        """``weight_finger`` on the joints between a palm and a fingertip, ``weight_trunk``
        on the others."""
        w = np.full(robot.nq, config.weight_trunk)
        palms = [set(robot.chain(p).tolist()) for p in robot.palm_frames]
        for tip in robot.finger_frames:
            chain = set(robot.chain(tip).tolist())
            own = [c for c in palms if c <= chain]
            below = max(own, key=len) if own else set()
            w[sorted(chain - below)] = config.weight_finger
        return w

    # ------------------------------------------------------------------ set-up

    def reset(
        self, reference: GraspState, p_d: ArrayLike, R_d: ArrayLike, forces: ArrayLike
    ) -> None:
        """Start from the reference configuration ``reference`` (the holding tips in contact),
        with the desired object pose ``(p_d, R_d)`` held still and the holding forces
        ``forces`` [N] ``(N,)`` (entries of the other tips unused)."""
        d = self.space.dim_p
        self.p_d = as_array("p_d", p_d, (d,)).copy()
        self.R_d = as_array("R_d", R_d, (d, d)).copy()
        f = as_array("forces", forces, (self.N,))
        h = list(self.holding)
        self.force_desired[:] = self.nominal
        self.force_desired[h] = f[h]
        dl = np.array(
            [
                fi.pad.compression_for_force(float(self.force_desired[i]))
                for i, fi in enumerate(self.fingers)
            ]
        )
        self.clik.reset(reference.q, reference.eta, dl, self.holding)
        self.in_grasp[:] = False
        self.in_grasp[h] = True
        self.mode = self._initial_modes()
        self.holders = self.holding
        self._phase_index = 0
        self._transfer = None
        self._transfer_t0 = 0.0
        self._givers = ()
        self.t = 0.0
        self.events = []
        self._touching[:] = 0
        self._f_valid[:] = np.where(self.in_grasp, self.force_desired, 0.0)
        self._dl_offset[:] = 0.0
        self._ff_hold = 0
        self._f_plan[:] = 0.0
        self._joined[:] = np.where(self.in_grasp, 0.0, -np.inf)
        self._qdot_d_prev[:] = 0.0
        self.second.reset()
        if self.resolver is not None:
            self.resolver.reset()
        for i in self.others:
            self._aim(i)
        self._update_geometry()

    @property
    def phase(self) -> str:
        """The name of the current phase."""
        return self.schedule.phases[self._phase_index].name

    @property
    def phase_kind(self) -> PhaseKind:
        """The kind of the current phase."""
        return self.schedule.phases[self._phase_index].kind

    # ------------------------------------------------------------------ per tick

    def use_backend(self, backend: str) -> None:
        """Evaluate the fused parts of the tick by ``backend``: ``"python"`` (Pinocchio, the
        reference), ``"vm"`` or ``"c"``: the second stage (eq. 16) as one function
        (:meth:`ParallelForcePosition.use_backend`) and the closure matrices of eq. (14) as one
        function per grasp system
        (:meth:`~hqp_dex.contact.grasp_system.GraspSystem.use_backend`, through the VM); of the
        first stage, through the resolver's ``use_backend``, the tasks and limits that have a
        fused form (the manipulability of eq. 29, the palm distance of eq. 32, the finger
        distances of eqs. 34-35) and the supervisor's ``C_Sigma`` with its gradient
        (eqs. 18-19, one function of ``q``,
        :meth:`~hqp_dex.constraints.WeightedCostSum.use_backend`). The rest of the first
        stage (the other tasks, the supervisor's layers, the resolution) stays in Python.

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler.
        """
        previous = self.backend
        try:
            self.second.use_backend(backend)
            self.clik.use_backend(backend)
            switch = getattr(self.resolver, "use_backend", None)
            if switch is not None:  # its tasks, limits and costs (a plug-in may have none)
                switch(self.robot, backend)
            self._w_fused = (
                []
                if backend == "python"
                else [fused_manipulability(self.robot, f.frame, backend) for f in self.fingers]
            )
        except Exception:
            if backend != previous:  # not half on the new backend: all back on the old one
                self.use_backend(previous)
            raise

    @property
    def backend(self) -> str:
        """The backend of :meth:`use_backend`."""
        return self.second.backend

    def tick(
        self, q: FloatArray, q_dot: FloatArray, f_measured: FloatArray, dt: float
    ) -> tuple[FloatArray, TickInfo]:
        """One control tick: torques [N m] ``(nq,)`` and what the tick computed."""
        cfg = self.config
        self._dt = dt
        t = self.t
        events: list[TaskEvent] = []
        # a non-finite sensor reading never enters the controller: the last valid one is held
        if not np.isfinite(f_measured).all():
            bad = ~np.isfinite(f_measured)
            f_measured = np.where(bad, self._f_valid, f_measured)
            tips = ", ".join(f"f{i + 1}" for i in np.flatnonzero(bad))
            events.append(
                TaskEvent(t, "sensors", "fault", f"non-finite reading of {tips}; last valid held")
            )
        self._f_valid[:] = f_measured
        # 0. the desired object motion at t (joining tips meet the object where it should be)
        if self.trajectory is not None:
            self._follow(t)
        # 1. approaching tips that touched join the grasp
        for i in range(self.N):
            if self.mode[i] is not TipMode.APPROACH:
                continue
            touching = f_measured[i] > cfg.contact_threshold
            self._touching[i] = self._touching[i] + 1 if touching else 0
            if self._touching[i] >= cfg.contact_ticks:
                self._activate(i)
                events.append(
                    TaskEvent(t, f"f{i + 1}", "contact", f"measured force {f_measured[i]:.3g} N")
                )
        # 2. phases
        events += self._schedule(t)
        # 3. desired forces
        self._plan_forces(f_measured, t)
        for i in np.flatnonzero(self.in_grasp).tolist():
            self.clik.state.delta_l[i] = (
                self.force_desired[i] / self.fingers[i].pad.stiffness + self._dl_offset[i]
            )
        # 4. first stage
        t0 = time.perf_counter()
        terms = self.clik.terms(self.p_d, self.R_d, self.v_od)
        self._update_geometry(terms.kinematics)
        free = self._free_tips()
        free_term, J_free = self._free_motion(terms.main, terms.N_o, free)
        main = terms.main + free_term
        sup_tick = None
        if self.resolver is not None:
            self.robot.update(self.clik.state.q)
            settled = tuple(i for i in self.clik.active if t - self._joined[i] >= cfg.settle_time)
            ctx = TaskContext.build(
                self.robot,
                self.clik.state.q,
                self.clik.state.eta,
                self.clik.fingers,
                self.clik.active,
                self.p_d,
                self.R_d,
                settled,
            )
            J_main = np.vstack([terms.J_tilde, J_free]) if J_free.shape[0] else terms.J_tilde
            w_inv = self.clik.inverse_weights(ctx.n)
            main_task = MainTask(
                J_main,
                main,
                w_inv,
                closure_rows=terms.J_tilde.shape[0],
                free_tips=tuple(free),
                N=None if free else terms.N_o,
            )
            try:
                sup_tick = self.resolver.step(t, ctx, main_task)
            except SolverError as exc:  # this tick: eq. (15) alone (the main task)
                sup_tick = None
                qtd = main
                self._ff_hold = 2  # no inertial feedforward of the command's two steps
                events.append(
                    TaskEvent(t, self.resolver.name, "failure", f"{exc}; eq. (15) command used")
                )
            else:
                qtd = sup_tick.qdot
                events += sup_tick.events
        else:
            qtd = main
        first_stage_time = time.perf_counter() - t0
        if self._w_fused:
            for i, fw in enumerate(self._w_fused):
                self._w[i] = fw()[0]
        else:
            for i, f in enumerate(self.fingers):
                self._w[i] = manipulability(self.robot, f.frame)[0]
        self.clik.integrate(qtd, dt)
        # 5. second stage
        qddot_d = None
        if self._ff_hold:
            self._ff_hold -= 1
            self._qdot_d_prev[:] = qtd[: self.robot.nq]
        elif cfg.acceleration_feedforward:
            nq = self.robot.nq
            np.subtract(qtd[:nq], self._qdot_d_prev, out=self._qddot_d)
            self._qddot_d /= dt
            self._qdot_d_prev[:] = qtd[:nq]
            qddot_d = self._qddot_d
        tau = self.second.torques(
            q,
            q_dot,
            self.clik.state.q,
            f_measured,
            self.force_desired,
            self._normals,
            self.in_grasp,
            dt,
            integral_projector=self._integral_projector(),
            tangential_desired=self.tangential_desired,
            q_dot_d=qtd[: self.robot.nq] if cfg.velocity_feedforward else None,
            q_ddot_d=qddot_d,
        )
        self.events += events
        self.t = t + dt
        info = TickInfo(
            q_d=self.clik.state.q,
            eta_d=self.clik.state.eta,
            force_desired=self.force_desired,
            in_grasp=self.in_grasp,
            e_o=self.clik.e_o,
            qtilde_dot=qtd,
            friction_demand=self._demand,
            phase=self.phase,
            manipulability=self._w,
            resolver=sup_tick,
            events=events,
            first_stage_time=first_stage_time,
        )
        return tau, info

    # ------------------------------------------------------------------ internals

    def _activate(self, i: int) -> None:
        fi = self.clik.fingers[i]
        self.robot.update(self.clik.state.q)
        p_f, R_f = self.robot.frame_pose(fi.frame)
        eta, dl = fi.contact_variables(p_f, R_f, self.p_d, self.R_d, self.approach_xi[i])
        dl_f = fi.pad.compression_for_force(float(self.nominal[i]))
        # registration by touch: the surface is where the tip found it, not where the model
        # puts it (the reference's model compression at the join, minus the force's)
        self._dl_offset[i] = dl - dl_f if self.config.register_contacts else 0.0
        self.clik.activate(i, eta, dl_f + self._dl_offset[i])
        self.in_grasp[i] = True
        self._f_plan[i] = self._f_valid[i]  # the filter starts at the joining reading
        self.mode[i] = TipMode.GRASP
        self._joined[i] = self.t

    def _schedule(self, t: float) -> list[TaskEvent]:
        """Start the next phase when its time has come and its required tips are in the
        grasp (a transfer also waits for its takers, a release for the end of the transfer's
        ramps): a transfer of the load, or the release of the givers."""
        phases = self.schedule.phases
        if self._phase_index + 1 >= len(phases):
            return []
        nxt = phases[self._phase_index + 1]
        if t < nxt.start:
            return []
        required = [*nxt.requires, *nxt.takers]
        if required and not all(self.in_grasp[required]):
            return []
        tr = self._transfer
        if nxt.kind is PhaseKind.RELEASE and tr is not None and t < self._transfer_t0 + tr.duration:
            return []
        self._phase_index += 1
        if nxt.kind is PhaseKind.TRANSFER:
            for i, f in zip(nxt.takers, nxt.taker_fingers, strict=True):
                self.clik.set_finger(i, f)
            # the takers balance the object; the givers' forces are ramped down from their plan
            self._givers = tuple(i for i in self.holders if i not in nxt.takers)
            self.holders = tuple(nxt.takers)
            self._transfer = nxt
            # the ramps run from the phase's start time, or from now if its takers made it wait
            self._transfer_t0 = nxt.start if t - self._dt < nxt.start else t
            self._f_transfer_start = self.force_desired.copy()
            self._ft_transfer_start = self.tangential_desired.copy()
            return [TaskEvent(t, nxt.name, "transfer", "takers switch to frictional contacts")]
        if nxt.kind is PhaseKind.RELEASE:
            givers = list(self._givers)
            self.robot.update(self.clik.state.q)
            for i in givers:
                self.clik.deactivate(i)
                self.in_grasp[i] = False
                self.mode[i] = TipMode.RETREAT
                p, _ = self.robot.frame_pose(self.fingers[i].frame)
                self._targets[i] = p + nxt.retreat_distance * self._normals[i]
                self._touch[i] = self._targets[i]
                self.force_desired[i] = 0.0
                self.tangential_desired[i] = 0.0
            self._givers = ()
            return [
                TaskEvent(
                    t, nxt.name, "release", f"givers {[g + 1 for g in givers]} leave the grasp"
                )
            ]
        return [TaskEvent(t, nxt.name, "hold", "phase starts")]

    def _follow(self, t: float) -> None:
        """The desired object pose and twist at ``t``; the approaching tips aim at their
        contact points on the object there."""
        assert self.trajectory is not None
        p_d, R_d, v_od = self.trajectory(t)
        self.p_d[:] = p_d
        self.R_d[:] = R_d
        self.v_od[:] = v_od
        for i in range(self.N):
            if self.mode[i] is TipMode.APPROACH:
                self._aim(i)

    def _aim(self, i: int) -> None:
        """The approach target (``approach_depth`` into the pad) and touch point of tip
        ``i`` at its contact point on the object at the desired pose."""
        fi = self.fingers[i]
        depth = min(self.config.approach_depth, fi.pad.rest_length)
        xi = self.approach_xi[i]
        self._targets[i] = fi.finger_frame_position(self.p_d, self.R_d, xi, depth)
        self._touch[i] = fi.finger_frame_position(self.p_d, self.R_d, xi, 0.0)

    def _nominal(self, t: float) -> FloatArray:
        """Nominal forces at ``t``: during a transfer the givers' forces ramp from their
        planned values to zero and the takers' grip from its contact level to
        ``taker_force`` (smoothstep ramps)."""
        tr = self._transfer
        nom = self.nominal.copy()
        if tr is None:
            return nom
        s = self._ramp(t)
        for i in self._givers:  # once released, out of the grasp, their force is not planned
            nom[i] = self._f_transfer_start[i] * (1.0 - s)
        for i in tr.takers:
            nom[i] = self.nominal[i] + (tr.taker_force - self.nominal[i]) * s
        return nom

    def _update_geometry(self, k: GraspKinematics | None = None) -> None:
        """Contact points and normals of the fingers in the grasp from the references."""
        if k is None:
            k = self.clik.grasp_kinematics()
        if k is None:
            return
        for a, i in enumerate(self.clik.active):
            self._points[i] = k.contact_points[a]
            self._normals[i] = k.normals[a]

    def _plan_forces(self, f_measured: FloatArray, t: float) -> None:
        """Desired forces: the holders balance the weight and the other tips' forces (the
        measured normal forces of the tips in contact, the prescribed ramps of the givers
        during the transfer, tangential parts included)."""
        planar = self.space.is_planar
        F = self.object_mass * self.gravity
        M: float | FloatArray = 0.0 if planar else np.zeros(3)
        holders = set(self.holders)
        nominal = self._nominal(t)
        ramp = self._ramp(t)
        if self._dt != self._plan_dt:  # the filter's gain for this step
            tf = self.config.plan_filter_time
            self._plan_alpha = 1.0 if tf <= 0.0 else min(1.0, self._dt / tf)
            self._plan_dt = self._dt
        for i in range(self.N):
            if not self.in_grasp[i] or i in holders:
                continue
            n = self._normals[i]
            if self._is_giver(i):
                self.force_desired[i] = nominal[i]
                f = -self.force_desired[i] * n
                # the givers' tangential forces ramp down with their normal forces: the
                # takers' plan takes over the share of the load they carried by friction
                self.tangential_desired[i] = self._ft_transfer_start[i] * (1.0 - ramp)
                if planar:
                    f = f + self.tangential_desired[i] * np.array([-n[1], n[0]])
                else:  # world vectors on the object (plan_holding_forces_spatial)
                    f = f + self.tangential_desired[i]
            else:
                self.force_desired[i] = nominal[i]
                self._f_plan[i] += self._plan_alpha * (f_measured[i] - self._f_plan[i])
                f = -max(float(self._f_plan[i]), 0.0) * n
            r = self._points[i] - self.p_d
            F = F + f
            M = M + (r[0] * f[1] - r[1] * f[0] if planar else np.cross(r, f))
        h = list(self.holders)
        if planar:
            plan = plan_holding_forces(
                self._points[h], self._normals[h], self.p_d, nominal[h], F, float(M),
                f_min=self._f_min[h],
            )  # fmt: skip
            self.tangential_desired[h] = plan.tangential
        else:
            fingers = self.clik.fingers  # a transfer's takers change their contact type there
            soft = np.array([fingers[i].contact_type is ContactType.SOFT_FINGER for i in h])
            plan = plan_holding_forces_spatial(
                self._points[h], self._normals[h], self.p_d, nominal[h],
                np.concatenate([F, M]), soft=soft, f_min=self._f_min[h],
            )  # fmt: skip
            if plan.tangential_vectors is not None:  # forces on the object, as in the plane
                self.tangential_desired[h] = plan.tangential_vectors
        self.force_desired[h] = plan.normal
        self._demand = plan.friction_demand

    def _ramp(self, t: float) -> float:
        """Transfer progress ``s`` in ``[0, 1]`` (smoothstep; 0 before any transfer)."""
        tr = self._transfer
        if tr is None:
            return 0.0
        x = min(max((t - self._transfer_t0) / tr.duration, 0.0), 1.0)
        return x * x * (3.0 - 2.0 * x)

    def _is_giver(self, i: int) -> bool:
        return self.phase_kind is PhaseKind.TRANSFER and i in self._givers

    def _integral_projector(self) -> FloatArray:
        """Identity, but on the holding tips: the projector onto their internal forces."""
        P = self._P
        P[:] = np.eye(self.N)
        h = list(self.holders)
        d = self.space.dim_p
        A = np.zeros((d + self.space.dim_w, len(h)))
        for k, i in enumerate(h):
            f = -self._normals[i]
            r = self._points[i] - self.p_d
            A[:d, k] = f
            A[d:, k] = r[0] * f[1] - r[1] * f[0] if d == 2 else np.cross(r, f)
        # null space of A from the eigenvectors of A^T A (small, symmetric)
        lam, V = np.linalg.eigh(A.T @ A)
        Z = V[:, lam <= 1e-9 * max(float(lam[-1]), 1e-300)]
        P[np.ix_(h, h)] = Z @ Z.T
        return P

    def _free_tips(self) -> list[int]:
        """Tips moving freely (approach or retreat), in index order."""
        return [i for i in range(self.N) if self.mode[i] is not TipMode.GRASP]

    def _point_velocity(self, p: FloatArray) -> FloatArray:
        """Velocity [m/s] of the point ``p`` fixed to the desired object (its twist
        ``v~_od``): ``v + w x (p - p_d)``."""
        d = self.space.dim_p
        r = p - self.p_d
        v, w = self.v_od[:d], self.v_od[d:]
        if d == 2:
            return v + w[0] * np.array([-r[1], r[0]])
        return v + np.array(
            [w[1] * r[2] - w[2] * r[1], w[2] * r[0] - w[0] * r[2], w[0] * r[1] - w[1] * r[0]]
        )

    def _free_motion(
        self, main: FloatArray, N_o: FloatArray, free: Sequence[int]
    ) -> tuple[FloatArray, FloatArray]:
        """``N_o sigma`` moving the free tips' references towards their targets (approach to
        the contact points, or retreat), and the free tips' position Jacobians ``J_a``.

        An approaching tip's velocity is its speed-limited motion towards the target plus the
        target's own velocity on the moving desired object (``_point_velocity``), so that
        it touches at ``contact_speed`` relative to the object. The motion is a task of lower
        priority than the grasp closure: with ``v_a`` those velocities,
        ``N_o sigma = N_o (J_a N_o)^+ (v_a - J_a main)`` (damped), the velocity of the null space
        of eq. (15) that best realises it.
        """
        n = N_o.shape[0]
        d = self.space.dim_p
        if not free:
            return np.zeros(n), np.zeros((0, n))
        cfg = self.config
        self.robot.update(self.clik.state.q)
        J = np.zeros((len(free) * d, n))
        vel = np.zeros(len(free) * d)
        for k, i in enumerate(free):
            frame = self.fingers[i].frame
            p, _ = self.robot.frame_pose(frame)
            to_target = self._targets[i] - p
            dist = float(np.linalg.norm(to_target))
            to_touch = float(np.linalg.norm(self._touch[i] - p))
            guard = cfg.guard_distance if self.mode[i] is TipMode.APPROACH else 0.0
            speed = cfg.approach_gain * max(to_touch - guard, 0.0)
            speed = min(
                max(speed, cfg.contact_speed), cfg.approach_speed, dist / max(self._dt, 1e-9)
            )
            vel[k * d : (k + 1) * d] = to_target * (speed / max(dist, 1e-12))
            if self.mode[i] is TipMode.APPROACH:  # the target moves with the desired object
                vel[k * d : (k + 1) * d] += self._point_velocity(self._targets[i])
            J[k * d : (k + 1) * d, : self.robot.nq] = self.robot.frame_jacobian(frame)[:d]
        JN = J @ N_o
        rhs = vel - J @ main
        term = N_o @ (JN.T @ np.linalg.solve(JN @ JN.T + 1e-6 * np.eye(JN.shape[0]), rhs))
        return term, J
