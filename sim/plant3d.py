"""The spatial plant: a spatial robot and a 6-DOF rigid object with soft-pad contacts (RK4).

State ``x = (q, p_o, quat_o, q_dot, v_o, w_o)``: the robot joints (Pinocchio's forward
dynamics, ABA), the object's position [m], its orientation as a unit quaternion
``(w, x, y, z)``, and its twist (linear velocity of the frame origin, angular velocity, both in
the world frame). The object frame's origin is its centre of mass; ``I`` is its inertia tensor
in the object frame, so that ``m v_o_dot = m g + F`` and ``I_w w_o_dot = M - w_o x (I_w w_o)``
with ``I_w = R I R^T`` (Newton-Euler). The quaternion follows ``quat_dot = 1/2 (0, w_o) quat``
and is renormalised after every step, so the orientation never drifts from a rotation.

Contacts are those of the planar plant (:mod:`hqp_dex.sim.contact`) in 3D, at the closest point
of the object surface to each finger-frame origin (warm-started by the last step's):

- **pad** (eq. 4, section 5.2): ``f_n = max(0, k delta_l + d delta_l_dot)`` along the outward
  normal, ``delta_l = l - s``;
- **Coulomb friction with stick and slip** (hard and soft fingers, ``mu > 0``): an anchor, a
  material point of the object, holds the contact point by a tangential spring-damper,
  ``f_t = -k_t P (c - a) - d_t P v_rel`` (``P = I - n n^T``), limited to the cone
  ``|f_t| <= mu f_n``; at the limit the tip slips and after the step the anchor is moved so
  that the spring holds ``mu f_n`` exactly;
- **torsional friction** (soft fingers, ``torsion_friction = mu_r > 0`` [m]): the twist about
  the normal between the finger frame and the object since the contact began, ``phi``, is held
  by a rotational spring-damper, ``m_n = -k_r phi - d_r w_n``, limited to ``|m_n| <= mu_r f_n``
  (the soft finger's torsion of section 2.2), re-anchored the same way when it slips.

The force acts on the finger at the contact point (through the point Jacobian of the finger
link) and the torsion through its angular Jacobian; the object receives the opposite wrench
about its centre. Joint torques are held over a step. Evaluation: Pinocchio and numpy (the
compiled loop's fused step exists for the planar plant only).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.exceptions import ChartDomainError, ModelError, NonFiniteError, UnknownNameError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.sim.contact import ForceSensor, TipContact, warm_closest_point
from hqp_dex.sim.plant import RESIDUAL_TOL
from hqp_dex.spaces import rotation_matrix, rotation_vector
from hqp_dex.surfaces.surface import Surface

FloatArray = NDArray[np.float64]

__all__ = [
    "SpatialContactState",
    "SpatialObject",
    "SpatialPlant",
    "SpatialTip",
    "quaternion_matrix",
]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


FREE_MARGIN = 1e-3
"""[m] A tip whose pad is this far or more from the surface is free: its closest point is
accepted with the residual :data:`FREE_RESIDUAL` (it sets no force, only the next warm
start)."""
FREE_RESIDUAL = 1e-6
"""[m] The closest point's tangential residual accepted for a free tip."""
POLE_MARGIN = 1e-3
"""[rad] How far inside a pole of the chart a free tip's closest point is searched from."""


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` of two 3-vectors (``np.cross`` costs ~10 us of argument handling)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def quaternion_matrix(quat: ArrayLike) -> FloatArray:
    """Rotation matrix ``(3, 3)`` of a unit quaternion ``(w, x, y, z)`` (Pinocchio's)."""
    w, x, y, z = (float(c) for c in np.asarray(quat, dtype=np.float64))
    return np.array(pin.Quaternion(w, x, y, z).toRotationMatrix())


def _quaternion_of(R: FloatArray) -> FloatArray:
    """Unit quaternion ``(w, x, y, z)`` of a rotation matrix (Pinocchio's, ``w >= 0``)."""
    qt = pin.Quaternion(np.asarray(R, dtype=np.float64))
    out = np.array([qt.w, qt.x, qt.y, qt.z])
    return -out if out[0] < 0 else out


@dataclass(frozen=True)
class SpatialObject:
    """The manipulated object in 3D.

    Attributes:
        surface: Its surface (spatial), in the object frame.
        mass: [kg].
        inertia: Inertia tensor about the object-frame origin (its centre of mass), in the
            object frame [kg m^2], ``(3, 3)`` symmetric positive definite.
    """

    surface: Surface
    mass: float
    inertia: FloatArray

    def __post_init__(self) -> None:
        if self.surface.space.is_planar:
            raise ModelError("the spatial plant simulates spatial objects; got a planar surface")
        if not (math.isfinite(self.mass) and self.mass > 0):
            raise ModelError(f"object mass should be positive but got {self.mass}")
        inertia = np.asarray(self.inertia, dtype=np.float64)
        ok = (
            inertia.shape == (3, 3)
            and bool(np.all(np.isfinite(inertia)))
            and np.allclose(inertia, inertia.T, atol=1e-12)
        )
        if not ok or np.linalg.eigvalsh(inertia).min() <= 0.0:
            raise ModelError(
                f"object inertia should be a symmetric positive definite (3, 3) tensor but got "
                f"{np.asarray(self.inertia).tolist()}"
            )
        object.__setattr__(self, "inertia", inertia.copy())


@dataclass(frozen=True)
class SpatialTip(TipContact):
    """Contact parameters of a spatial fingertip: those of :class:`TipContact` and the soft
    finger's torsional friction.

    Attributes:
        torsion_friction: ``mu_r`` [m], the torsion limit ``|m_n| <= mu_r f_n`` (0: no torsion
            transmitted, a hard finger).
        torsion_stiffness: ``k_r`` of the twist spring [N m/rad].
        torsion_damping: ``d_r`` [N m s/rad].
    """

    torsion_friction: float = 0.0
    torsion_stiffness: float = 5.0
    torsion_damping: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        if not (math.isfinite(self.torsion_friction) and self.torsion_friction >= 0):
            raise ModelError(
                f"tip {self.frame}: torsion_friction should be >= 0 but got {self.torsion_friction}"
            )
        if self.torsion_friction > 0 and not self.torsion_stiffness > 0:
            raise ModelError(
                f"tip {self.frame}: a soft tip needs torsion_stiffness > 0, got "
                f"{self.torsion_stiffness}"
            )

    @property
    def torsional(self) -> bool:
        return self.torsion_friction > 0


@dataclass
class SpatialContactState:
    """Contact quantities of every tip at the current state (world frame).

    Attributes:
        in_contact: Whether the pad pushes, ``(N,)``.
        force_normal: ``f_n`` [N], ``(N,)``.
        force_tangential: Friction force on the finger [N], ``(N, 3)``.
        torsion: Moment about the normal on the finger [N m], ``(N,)``.
        delta_l: Pad compression [m] (negative out of contact), ``(N,)``.
        xi: Closest points' chart coordinates, ``(N, 2)``.
        points: Contact points [m], ``(N, 3)``.
        normals: Outward normals, ``(N, 3)``.
        slipping: A frictional tip at its cone's limit, ``(N,)``.
        twisting: A soft tip at its torsion limit, ``(N,)``.
    """

    in_contact: NDArray[np.bool_]
    force_normal: FloatArray
    force_tangential: FloatArray
    torsion: FloatArray
    delta_l: FloatArray
    xi: FloatArray
    points: FloatArray
    normals: FloatArray
    slipping: NDArray[np.bool_]
    twisting: NDArray[np.bool_]

    @classmethod
    def empty(cls, n: int) -> SpatialContactState:
        return cls(
            np.zeros(n, dtype=bool),
            np.zeros(n),
            np.zeros((n, 3)),
            np.zeros(n),
            np.full(n, -np.inf),
            np.zeros((n, 2)),
            np.zeros((n, 3)),
            np.zeros((n, 3)),
            np.zeros(n, dtype=bool),
            np.zeros(n, dtype=bool),
        )


class SpatialPlant:
    """Spatial multibody plant with soft-pad contacts, friction cones and torsional friction.

    Args:
        robot: A spatial robot.
        obj: The object.
        tips: Contact parameters of the fingertips that touch the object.
        sensor: Normal-force sensor model (noise, bias, delay) of every tip.
        seed: Seed of the sensor noise.
        gravity: Gravity on the object [m/s^2] ``(3,)`` (default: the robot model's).

    Attributes:
        t: Simulated time since the last :meth:`reset` [s].
        backend: ``"python"`` (see :meth:`use_backend`).
        fallback_steps: Always 0 (no fused step to fall back from).

    Raises:
        ModelError: a planar robot, unknown tip frames.
    """

    def __init__(
        self,
        robot: RobotModel,
        obj: SpatialObject,
        tips: Sequence[SpatialTip],
        *,
        sensor: ForceSensor | None = None,
        seed: int = 0,
        gravity: ArrayLike | None = None,
    ) -> None:
        if robot.space.is_planar:
            raise ModelError(f"the spatial plant needs a spatial robot; {robot.name!r} is planar")
        self.robot, self.obj, self.tips = robot, obj, tuple(tips)
        self._model = robot.model
        self._data = robot.model.createData()
        self._fids = [robot.frame_id(t.frame) for t in self.tips]
        self.nq = robot.nq
        self.N = len(self.tips)
        g = (
            np.array(robot.model.gravity.linear)
            if gravity is None
            else as_array("gravity", gravity, (3,))
        )
        self.gravity = g
        self.sensor = sensor or ForceSensor()
        self._rng = np.random.default_rng(seed)
        n = self.nq
        self._iv = slice(n + 7, 2 * n + 7)
        self.x = np.zeros(2 * n + 13)
        self.x[n + 3] = 1.0
        self._xi = np.zeros((self.N, 2))
        self._anchor = np.zeros((self.N, 3))  # material point of the object (object frame)
        self._anchored = np.zeros(self.N, dtype=bool)
        self._twist_anchor = np.tile(np.eye(3), (self.N, 1, 1))  # R_o^T R_f at the anchor
        self._contact = SpatialContactState.empty(self.N)
        self._history: list[FloatArray] = []
        # Gauss-Newton converges linearly on a surface (rate ~ distance x curvature): 8
        # steps from the last point reach the acceptance where 4 left 1e-9 m on the pads
        self._projector = obj.surface.projector(iterations=8)
        self._free_margin = np.array([t.pad.rest_length + FREE_MARGIN for t in self.tips])
        self.t = 0.0
        self.backend = "python"
        self.fallback_steps = 0

    def use_backend(self, backend: str) -> None:
        """Accept the loop's backend choice. The spatial plant has only its Pinocchio/numpy
        step (no fused step yet): every backend name of
        :data:`~hqp_dex.sim.plant.PLANT_BACKENDS` is accepted and ``backend`` stays
        ``"python"``, which is what a run's summary reports.

        Raises:
            UnknownNameError: an unknown backend.
        """
        from hqp_dex.sim.plant import PLANT_BACKENDS

        if backend not in PLANT_BACKENDS:
            raise UnknownNameError("backend", backend, PLANT_BACKENDS)

    # ------------------------------------------------------------------ state

    @property
    def q(self) -> FloatArray:
        return self.x[: self.nq]

    @property
    def v(self) -> FloatArray:
        return self.x[self._iv]

    @property
    def object_pose(self) -> tuple[FloatArray, FloatArray]:
        """Object position [m] ``(3,)`` and rotation ``(3, 3)``."""
        n = self.nq
        return self.x[n : n + 3].copy(), quaternion_matrix(self.x[n + 3 : n + 7])

    @property
    def object_pose_row(self) -> FloatArray:
        """The pose as recorded (:func:`~hqp_dex.sim.record.pose_row`), position [m] and unit
        quaternion ``(x, y, z, q_w, q_x, q_y, q_z)``."""
        n = self.nq
        return self.x[n : n + 7].copy()

    @property
    def object_twist(self) -> FloatArray:
        """Object linear and angular velocity (world) ``(6,)``."""
        return self.x[2 * self.nq + 7 :].copy()

    def reset(
        self,
        q: ArrayLike,
        p_o: ArrayLike,
        R_o: ArrayLike,
        *,
        v: ArrayLike | None = None,
        twist: ArrayLike | None = None,
    ) -> None:
        """Set the state (contacts start without anchors: they stick where they touch)."""
        n = self.nq
        self.x[:n] = as_array("q", q, (n,))
        self.x[n : n + 3] = as_array("p_o", p_o, (3,))
        R = as_array("R_o", R_o, (3, 3))
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-9) or np.linalg.det(R) <= 0:
            raise ModelError("R_o should be a rotation matrix")
        self.x[n + 3 : n + 7] = _quaternion_of(R)
        self.x[self._iv] = 0.0 if v is None else as_array("v", v, (n,))
        self.x[2 * n + 7 :] = 0.0 if twist is None else as_array("twist", twist, (6,))
        self._anchored[:] = False
        self._history.clear()
        self.t = 0.0
        self._locate(robust=True)
        self._deriv(self.x, np.zeros(n), record=True)
        self._post_step()

    # ------------------------------------------------------------------ stepping

    def step(self, tau: ArrayLike, dt: float) -> None:
        """Advance by ``dt`` [s] with the joint torques ``tau`` [N m] ``(nq,)`` held (RK4).

        Raises:
            NonFiniteError: non-finite torques or a state that became non-finite (the state
                is left unchanged).
        """
        t = as_array("tau", tau, (self.nq,))
        x0 = self.x.copy()
        k1 = self._deriv(x0, t)
        k2 = self._deriv(x0 + 0.5 * dt * k1, t)
        k3 = self._deriv(x0 + 0.5 * dt * k2, t)
        k4 = self._deriv(x0 + dt * k3, t)
        x1 = x0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(x1)):
            bad = np.flatnonzero(~np.isfinite(x1))[:10].tolist()
            raise NonFiniteError("plant state after the step", bad, "the state is kept")
        n = self.nq
        x1[n + 3 : n + 7] /= np.linalg.norm(x1[n + 3 : n + 7])
        self.x[:] = x1
        self.t += dt
        self._deriv(self.x, t, record=True)
        self._post_step()

    def contacts(self) -> SpatialContactState:
        """The contacts at the current state."""
        return self._contact

    def measure_normal_forces(self) -> FloatArray:
        """The sensors' readings of the normal forces [N] ``(N,)`` (delay, bias, noise)."""
        s = self.sensor
        f = self._history[-1 - min(s.delay, len(self._history) - 1)]
        return f + s.bias + s.noise_std * self._rng.standard_normal(self.N)

    def energy(self) -> float:
        """Kinetic energy of the object and the robot plus the object's potential energy [J]
        (pads and gravity on the robot excluded)."""
        n = self.nq
        _, R = self.object_pose
        vo, wo = self.x[2 * n + 7 : 2 * n + 10], self.x[2 * n + 10 :]
        I_w = R @ self.obj.inertia @ R.T
        e = 0.5 * self.obj.mass * vo @ vo + 0.5 * wo @ I_w @ wo
        e -= self.obj.mass * float(self.gravity @ self.x[n : n + 3])
        M = pin.crba(self._model, self._data, self.q)
        v = self.v
        return float(e + 0.5 * v @ M @ v)

    # ------------------------------------------------------------------ internals

    def _locate(self, robust: bool = False) -> None:
        pin.framesForwardKinematics(self._model, self._data, self.q)
        p_o, R = self.object_pose
        for i, fid in enumerate(self._fids):
            o_f = self._data.oMf[fid].translation
            self._xi[i] = self._project(R.T @ (o_f - p_o), i, robust)[0]

    def _project(
        self, p_loc: FloatArray, i: int, robust: bool = False
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """Closest point of the object-frame point ``p_loc`` for tip ``i``
        (:func:`~hqp_dex.sim.contact.warm_closest_point`: a free tip's point accepted at
        :data:`FREE_RESIDUAL`; the robust search to the same tolerance as the warm start's
        acceptance; a point at a pole of the chart by ``_at_pole``)."""
        try:
            return warm_closest_point(
                self.obj.surface,
                self._projector,
                self._xi[i],
                p_loc,
                robust=robust,
                accept=RESIDUAL_TOL,
                tol=RESIDUAL_TOL,
                free_distance=self._free_margin[i],
                free_accept=FREE_RESIDUAL,
            )
        except ChartDomainError:  # the closest point is at a pole of the chart
            return self._at_pole(p_loc, i)

    def _at_pole(
        self, p_loc: FloatArray, i: int
    ) -> tuple[FloatArray, FloatArray, FloatArray, float]:
        """The closest point of a tip whose search reached a pole of the chart (``v = +-pi/2``,
        where the chart is singular): the point just inside the pole on the tip's side (off the
        hot path: a rare case). A free tip (pad off the surface by ``FREE_MARGIN`` or more)
        takes it, as it sets no force; a tip in contact there cannot be placed on the chart.

        Raises:
            ModelError: tip ``i`` touches the object at a pole of its chart.
        """
        v = math.copysign(0.5 * math.pi - POLE_MARGIN, float(p_loc[2]))
        xi = np.array([float(self._xi[i, 0]), v])
        g = self.obj.surface.geometry(xi)
        sd = float(g.n @ (p_loc - g.c))
        if sd > self._free_margin[i]:
            return xi, g.c, g.n, sd
        raise ModelError(
            f"tip {self.tips[i].frame}: its closest point on the object is at a pole of the "
            f"chart (v = +-pi/2), where the contact cannot be placed; expected the contacts "
            f"away from the poles (the tip is {sd * 1e3:.1f} mm from the surface)"
        )

    def _deriv(self, x: FloatArray, tau: FloatArray, record: bool = False) -> FloatArray:
        n = self.nq
        model, data = self._model, self._data
        q, v = x[:n], x[self._iv]
        p_o, quat = x[n : n + 3], x[n + 3 : n + 7]
        vo, wo = x[2 * n + 7 : 2 * n + 10], x[2 * n + 10 :]
        R = quaternion_matrix(quat / np.linalg.norm(quat))
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        tau_ext = np.zeros(n)
        F_obj = np.zeros(3)
        M_obj = np.zeros(3)
        cs = self._contact
        for i, (tip, fid) in enumerate(zip(self.tips, self._fids, strict=True)):
            o_f = data.oMf[fid].translation
            R_f = data.oMf[fid].rotation
            xi, c_loc, n_loc, dist = self._project(R.T @ (o_f - p_o), i)
            nrm, c_w = R @ n_loc, p_o + R @ c_loc
            pad = tip.pad
            if record:
                self._xi[i] = xi
                cs.xi[i], cs.points[i], cs.normals[i] = xi, c_w, nrm
                cs.delta_l[i] = pad.rest_length - dist
                cs.in_contact[i] = cs.slipping[i] = cs.twisting[i] = False
                cs.force_normal[i] = cs.torsion[i] = 0.0
                cs.force_tangential[i] = 0.0
            if dist >= pad.rest_length:
                continue
            J6 = pin.getFrameJacobian(model, data, fid, _LWA)
            r_of = o_f - p_o
            v_rel = J6[:3] @ v - (vo + _cross(wo, r_of))
            f_n = pad.stiffness * (pad.rest_length - dist) - pad.damping * float(nrm @ v_rel)
            if f_n <= 0.0:
                continue  # the pad never pulls
            F = f_n * nrm
            f_t = np.zeros(3)
            slipping = twisting = False
            if tip.frictional and self._anchored[i]:
                P = np.eye(3) - np.outer(nrm, nrm)
                a_w = p_o + R @ self._anchor[i]
                f_t = -tip.tangential_stiffness * (P @ (c_w - a_w)) - tip.tangential_damping * (
                    P @ v_rel
                )
                lim, mag = tip.friction * f_n, float(np.linalg.norm(f_t))
                if mag > lim:
                    f_t *= lim / mag
                    slipping = True
                F = F + f_t
            m_n = 0.0
            if isinstance(tip, SpatialTip) and tip.torsional and self._anchored[i]:
                phi = float(rotation_vector(R.T @ R_f @ self._twist_anchor[i].T) @ n_loc)
                w_n = float(nrm @ (J6[3:] @ v - wo))
                m_n = -tip.torsion_stiffness * phi - tip.torsion_damping * w_n
                lim_r = tip.torsion_friction * f_n
                if abs(m_n) > lim_r:
                    m_n = math.copysign(lim_r, m_n)
                    twisting = True
            # the point Jacobian J_v - [c - o_f]x J_w, applied to F: J_v^T F + J_w^T ((c - o_f) x F)
            tau_ext += J6[:3].T @ F + J6[3:].T @ (_cross(c_w - o_f, F) + m_n * nrm)
            F_obj -= F
            M_obj -= _cross(c_w - p_o, F) + m_n * nrm
            if record:
                cs.in_contact[i], cs.slipping[i], cs.twisting[i] = True, slipping, twisting
                cs.force_normal[i], cs.force_tangential[i], cs.torsion[i] = f_n, f_t, m_n
        dx = np.zeros_like(x)
        if record:
            return dx
        dx[:n] = v
        dx[n : n + 3] = vo
        w, xq, y, z = quat
        # quat_dot = 1/2 (0, w_o) quat (world angular velocity)
        a, b, c = wo
        dx[n + 3 : n + 7] = 0.5 * np.array(
            [
                -a * xq - b * y - c * z,
                a * w + b * z - c * y,
                b * w + c * xq - a * z,
                c * w + a * y - b * xq,
            ]
        )
        dx[self._iv] = pin.aba(model, data, q, v, tau + tau_ext)
        dx[2 * n + 7 : 2 * n + 10] = self.gravity + F_obj / self.obj.mass
        I_w = R @ self.obj.inertia @ R.T
        dx[2 * n + 10 :] = np.linalg.solve(I_w, M_obj - _cross(wo, I_w @ wo))
        return dx

    def _post_step(self) -> None:
        """Store the normal forces for the sensors and update the anchors (onset, release,
        slip, twist)."""
        cs = self._contact
        self._history.append(cs.force_normal.copy())
        del self._history[: max(0, len(self._history) - self.sensor.delay - 1)]
        p_o, R = self.object_pose  # the record pass placed the frames at this state
        for i, (tip, fid) in enumerate(zip(self.tips, self._fids, strict=True)):
            if not tip.frictional:
                continue
            if not cs.in_contact[i]:
                self._anchored[i] = False
                continue
            c_loc = R.T @ (cs.points[i] - p_o)
            R_rel = R.T @ self._data.oMf[fid].rotation
            if not self._anchored[i]:  # contact begins: stick where it touched
                self._anchor[i], self._twist_anchor[i] = c_loc, R_rel
                self._anchored[i] = True
                continue
            n_loc = R.T @ cs.normals[i]
            if cs.slipping[i]:  # slide the anchor: the spring holds mu f_n exactly
                d = c_loc - self._anchor[i]
                d_t = d - (d @ n_loc) * n_loc
                lim = tip.friction * cs.force_normal[i] / tip.tangential_stiffness
                norm = float(np.linalg.norm(d_t))
                if norm > lim:
                    self._anchor[i] = c_loc - d_t * (lim / norm)
            if isinstance(tip, SpatialTip) and cs.twisting[i]:
                phi = float(rotation_vector(R_rel @ self._twist_anchor[i].T) @ n_loc)
                held = math.copysign(
                    min(
                        abs(phi), tip.torsion_friction * cs.force_normal[i] / tip.torsion_stiffness
                    ),
                    phi,
                )
                self._twist_anchor[i] = rotation_matrix(-held * n_loc) @ R_rel
