"""The two-stage controller of section 3: first stage eq. (15), second stage eq. (16).

Every control tick (period ``dt``, zero-order hold on the torques):

1. *Contact detection.* A free fingertip whose measured normal force exceeds the threshold
   joins the grasp as an extended finger; its contact variables are those of its reference
   configuration against the desired object pose (closest point), its pad compression
   ``delta_l_d = f_d / k``.
2. *Force planning.* The desired normal forces of the holding tips balance the object's weight
   and the measured forces of the other tips in contact (:mod:`hqp_dex.control.force_planner`);
   the other tips in contact keep their small nominal force.
3. *First stage* (eq. 15): ``q~_dot = J~^+ G^T (v~_od + K_o e~_o) + N_o sigma`` over the fingers in
   the grasp, where ``sigma`` moves the free fingertips towards their contact points (speed
   limited), and the references ``(q_d, eta_d)`` are integrated.
4. *Second stage* (eq. 16) on the finger joints, joint PD on the others, from the references,
   the measured joints and the measured forces.

The integral of the force errors of the holding tips acts only on their *internal* (squeezing)
component: the projection onto the null space of the map from their normal forces to the
object wrench. Two tips that squeeze the object between them leave the object's position along
their common line undetermined by the forces alone; integrating the whole force error would make
the position loops of eq. (16) give way to the integrators and let the object drift with the
fingers. With the projection, the planned (feedforward) forces carry the load and the position
loops keep the object where the first stage puts it, while the squeeze converges to its plan.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.contact import ExtendedFinger, GraspKinematics, GraspState
from hqp_dex.control.clik import ClosedLoopIK
from hqp_dex.control.force_planner import plan_holding_forces
from hqp_dex.control.force_position import ForcePositionGains, ParallelForcePosition
from hqp_dex.robots.robot import RobotModel

FloatArray = NDArray[np.float64]

__all__ = ["ControllerConfig", "TickInfo", "TwoStageController"]


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of the two-stage controller.

    Attributes:
        clik_gain: ``K_o`` of eq. (15) [1/s].
        weight_active, weight_passive: Diagonal of ``W`` of the weighted pseudo-inverse.
        approach_gain: Gain of the approach of free tips [1/s]: their speed is this gain times
            their distance to the contact point ...
        approach_speed: ... at most this [m/s] ...
        contact_speed: ... and at least this [m/s], so that the tips touch gently but surely.
        contact_threshold: Measured force at which a free tip joins the grasp [N].
        approach_depth: How far beyond the surface (pad compression) the approach aims, so
            that the tips touch while still moving [m].
        min_force: Lower bound of the planned forces of the holding tips [N].
        gains: Gains of eq. (16) and of the joint PD.
    """

    clik_gain: float = 50.0
    weight_active: float = 1.0
    weight_passive: float = 1.0
    approach_gain: float = 5.0
    approach_speed: float = 0.1
    contact_speed: float = 2e-3
    contact_threshold: float = 0.2
    approach_depth: float = 2e-3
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
    """

    q_d: FloatArray
    eta_d: FloatArray
    force_desired: FloatArray
    in_grasp: NDArray[np.bool_]
    e_o: FloatArray
    qtilde_dot: FloatArray
    friction_demand: float


class TwoStageController:
    """Eqs. (15)-(16) on a robot holding an object with some tips while others approach.

    Args:
        robot: The robot.
        fingers: All extended fingers, in tip order.
        holding: Indices of the tips that hold the object with friction (their forces are
            planned online).
        object_mass: Mass of the object [kg] (its weight enters the force plan).
        gravity: Gravity [m/s^2], ``(d,)``.
        nominal_forces: Nominal normal force of every tip [N], ``(N,)``: the grip level of the
            holding tips, the contact force of the others.
        approach_xi: Chart coordinates of the contact points the free tips approach,
            ``(N, dim_xi)`` (rows of holding tips unused).
        config: Gains and thresholds.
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
        self.clik = ClosedLoopIK(
            robot,
            self.fingers,
            gain=config.clik_gain,
            weight_active=config.weight_active,
            weight_passive=config.weight_passive,
        )
        # every finger set the task can reach: the holders plus any subset of the others
        sets = []
        for mask in range(2 ** len(self.others)):
            extra = [o for k, o in enumerate(self.others) if mask >> k & 1]
            sets.append([*self.holding, *extra])
        self.clik.prepare(sets)
        self.second = ParallelForcePosition(robot, [f.frame for f in self.fingers], config.gains)
        self.p_d = np.zeros(self.space.dim_p)
        self.R_d = np.eye(self.space.dim_p)
        self.v_od = np.zeros(self.space.dim_twist)
        self.force_desired = self.nominal.copy()
        self.tangential_desired = np.zeros(self.N)
        self.in_grasp = np.zeros(self.N, dtype=bool)
        self._normals = np.zeros((self.N, self.space.dim_p))
        self._points = np.zeros((self.N, self.space.dim_p))
        self._targets = np.zeros((self.N, self.space.dim_p))
        self._touch = np.zeros((self.N, self.space.dim_p))
        self._demand = 0.0
        self._qtd = np.zeros(0)
        self._P = np.eye(self.N)
        self._dt = 1e-3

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
        self.force_desired[:] = self.nominal
        self.force_desired[list(self.holding)] = f[list(self.holding)]
        dl = np.array(
            [
                fi.pad.compression_for_force(float(self.force_desired[i]))
                for i, fi in enumerate(self.fingers)
            ]
        )
        self.clik.reset(reference.q, reference.eta, dl, self.holding)
        self.in_grasp[:] = False
        self.in_grasp[list(self.holding)] = True
        self.second.reset()
        for i in self.others:
            fi = self.fingers[i]
            depth = min(self.config.approach_depth, fi.pad.rest_length)
            xi = self.approach_xi[i]
            self._targets[i] = fi.finger_frame_position(self.p_d, self.R_d, xi, depth)
            self._touch[i] = fi.finger_frame_position(self.p_d, self.R_d, xi, 0.0)
        self._update_geometry()

    # ------------------------------------------------------------------ per tick

    def tick(
        self, q: FloatArray, q_dot: FloatArray, f_measured: FloatArray, dt: float
    ) -> tuple[FloatArray, TickInfo]:
        """One control tick: torques [N m] ``(nq,)`` and what the tick computed."""
        cfg = self.config
        self._dt = dt
        # 1. free tips that touched join the grasp
        for i in self.others:
            if not self.in_grasp[i] and f_measured[i] > cfg.contact_threshold:
                self._activate(i)
        # 2. desired forces
        self._plan_forces(f_measured)
        for i in np.flatnonzero(self.in_grasp).tolist():
            self.clik.state.delta_l[i] = self.force_desired[i] / self.fingers[i].pad.stiffness
        # 3. first stage
        terms = self.clik.terms(self.p_d, self.R_d, self.v_od)
        self._update_geometry(terms.kinematics)
        qtd = terms.main + self._approach(terms.main, terms.N_o)
        self.clik.integrate(qtd, dt)
        self._qtd = qtd
        # 4. second stage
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
        )
        info = TickInfo(
            q_d=self.clik.state.q,
            eta_d=self.clik.state.eta,
            force_desired=self.force_desired,
            in_grasp=self.in_grasp,
            e_o=self.clik.e_o,
            qtilde_dot=qtd,
            friction_demand=self._demand,
        )
        return tau, info

    # ------------------------------------------------------------------ internals

    def _activate(self, i: int) -> None:
        fi = self.fingers[i]
        self.robot.update(self.clik.state.q)
        p_f, R_f = self.robot.frame_pose(fi.frame)
        eta, _ = fi.contact_variables(p_f, R_f, self.p_d, self.R_d, self.approach_xi[i])
        self.clik.activate(i, eta, fi.pad.compression_for_force(float(self.nominal[i])))
        self.in_grasp[i] = True

    def _update_geometry(self, k: GraspKinematics | None = None) -> None:
        """Contact points and normals of the fingers in the grasp from the references."""
        if k is None:
            k = self.clik.grasp_kinematics()
        if k is None:
            return
        for a, i in enumerate(self.clik.active):
            self._points[i] = k.contact_points[a]
            self._normals[i] = k.normals[a]

    def _plan_forces(self, f_measured: FloatArray) -> None:
        F = self.object_mass * self.gravity
        M = 0.0
        for i in self.others:
            if self.in_grasp[i]:
                f = -max(float(f_measured[i]), 0.0) * self._normals[i]
                r = self._points[i] - self.p_d
                F = F + f
                M += r[0] * f[1] - r[1] * f[0]
        h = list(self.holding)
        plan = plan_holding_forces(
            self._points[h],
            self._normals[h],
            self.p_d,
            self.nominal[h],
            F,
            M,
            f_min=self.config.min_force,
        )
        self.force_desired[h] = plan.normal
        self.tangential_desired[h] = plan.tangential
        self._demand = plan.friction_demand

    def _integral_projector(self) -> FloatArray:
        """Identity, but on the holding tips: the projector onto their internal forces."""
        P = self._P
        P[:] = np.eye(self.N)
        h = list(self.holding)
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

    def _approach(self, main: FloatArray, N_o: FloatArray) -> FloatArray:
        """``N_o sigma`` moving the free tips' references towards their contact points.

        The approach is a task of lower priority than the grasp closure: with ``J_a`` the
        free tips' position Jacobians and ``v_a`` their (speed-limited) approach velocities,
        ``N_o sigma = N_o (J_a N_o)^+ (v_a - J_a main)`` (damped), the velocity of the null
        space of eq. (15) that best realises the approach.
        """
        n = N_o.shape[0]
        free = [i for i in self.others if not self.in_grasp[i]]
        if not free:
            return np.zeros(n)
        cfg = self.config
        d = self.space.dim_p
        dt_guard = self._dt
        self.robot.update(self.clik.state.q)
        rows, vel = [], []
        for i in free:
            p, _ = self.robot.frame_pose(self.fingers[i].frame)
            to_target = self._targets[i] - p
            dist = float(np.linalg.norm(to_target))
            speed = cfg.approach_gain * float(np.linalg.norm(self._touch[i] - p))
            speed = min(
                max(speed, cfg.contact_speed), cfg.approach_speed, dist / max(dt_guard, 1e-9)
            )
            v = to_target * (speed / max(dist, 1e-12))
            rows.append(self.robot.frame_jacobian(self.fingers[i].frame)[:d])
            vel.append(v)
        J = np.zeros((len(rows) * d, n))
        J[:, : self.robot.nq] = np.vstack(rows)
        JN = J @ N_o
        lam2 = 1e-6
        rhs = np.concatenate(vel) - J @ main
        return N_o @ (JN.T @ np.linalg.solve(JN @ JN.T + lam2 * np.eye(JN.shape[0]), rhs))

    @property
    def qtilde_dot(self) -> FloatArray:
        return self._qtd

    def approach_targets(self) -> FloatArray:
        """Finger-frame targets of the free tips [m], ``(N, d)``."""
        return self._targets
