"""The plant: planar grippers and a rigid object with soft-pad contacts, integrated by RK4.

State ``x = (q, p_o, phi_o, q_dot, v_o, w_o)``: the robot joints (Pinocchio forward dynamics,
ABA), the object's planar pose and twist. The object is a rigid body of mass ``m`` and inertia
``I`` about its frame origin (its centre of mass) under gravity in the plane. Contact forces
(see :mod:`hqp_dex.sim.contact`) act on the fingers at the contact point through the point Jacobian,
and on the object (opposite). Joint torques are held constant over a step (zero-order hold).
Integration: classical fourth-order Runge-Kutta with the step of section 5.2 (2 ms); the
friction anchors, a discrete state, are updated after each step.

The plant simulates planar systems (the case study); a spatial robot is refused.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from hqp_dex._validation import as_array
from hqp_dex.codegen.backend import LOOP_BACKENDS, check_backend
from hqp_dex.exceptions import ModelError
from hqp_dex.robots.robot import RobotModel
from hqp_dex.sim.contact import ForceSensor, TipContact, warm_closest_point
from hqp_dex.surfaces.surface import Surface
from hqp_dex.symbolic import BufferedFunction

FloatArray = NDArray[np.float64]

__all__ = ["PLANT_BACKENDS", "ContactState", "Plant", "RigidObject"]

PLANT_BACKENDS = LOOP_BACKENDS
"""How :meth:`Plant.step` may be evaluated, by ``"python"`` (Pinocchio and numpy, the
reference), ``"vm"`` or ``"c"`` (the fused step of :mod:`hqp_dex.sim.fused` through CasADi's virtual
machine or compiled C, :mod:`hqp_dex.codegen.backend`)."""

RESIDUAL_TOL = 1e-10
"""Largest closest-point residual [m] the fused step accepts; above it the step is redone by
the Python path, whose robust search handles a warm start that was not close enough."""

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class RigidObject:
    """The manipulated object.

    Attributes:
        surface: Its surface (planar closed curve), in the object frame.
        mass: [kg].
        inertia: Moment of inertia about the object-frame origin (its centre of mass) [kg m^2].
    """

    surface: Surface
    mass: float
    inertia: float

    def __post_init__(self) -> None:
        if not self.surface.space.is_planar:
            raise ModelError("the plant simulates planar objects; got a spatial surface")
        for key in ("mass", "inertia"):
            val = getattr(self, key)
            if not (math.isfinite(val) and val > 0):
                raise ModelError(f"object {key} should be positive but got {val}")


@dataclass
class ContactState:
    """Contact quantities of every tip at the current plant state.

    Attributes:
        in_contact: Whether the pad is compressed, ``(N,)``.
        force_normal: True normal force ``f_n`` [N], ``(N,)``.
        force_tangential: Tangential (friction) force on the finger [N], ``(N,)``.
        delta_l: Pad compression ``l - s`` [m] (negative out of contact), ``(N,)``.
        xi: Closest-point chart coordinates, ``(N, 1)``.
        points: Closest points (contact points) in the world [m], ``(N, 2)``.
        normals: Outward normals at those points, ``(N, 2)``.
        slipping: Whether a frictional tip is at the friction-cone limit, ``(N,)``.
    """

    in_contact: NDArray[np.bool_]
    force_normal: FloatArray
    force_tangential: FloatArray
    delta_l: FloatArray
    xi: FloatArray
    points: FloatArray
    normals: FloatArray
    slipping: NDArray[np.bool_]


class Plant:
    """Planar multibody plant with soft-pad fingertip contacts.

    Args:
        robot: The robot (planar), or ``None`` for an object alone.
        obj: The object, or ``None`` for a robot alone.
        tips: Contact parameters of the fingertips that touch the object.
        sensor: Normal-force sensor model (noise and bias) of every tip.
        seed: Seed of the sensor noise.
        gravity: Gravity in the plane [m/s^2]; default: the robot model's, else ``(0, -9.81)``.
        backend: One of :data:`PLANT_BACKENDS`. With ``"vm"`` or ``"c"`` (a plant with a
            robot, an object and tips) each step is one call of the fused step function; a
            step whose warm-started closest points did not converge is redone by the Python
            path (counted in ``fallback_steps``).

    Attributes:
        backend: The backend that evaluates the steps.
        fallback_steps: Steps of a fused backend that the Python path redid.

    Raises:
        ModelError: a spatial robot or surface, tips without an object, unknown tip frames.
        UnknownNameError: an unknown backend.
        CompileError: the ``"c"`` backend without a working C compiler.
    """

    def __init__(
        self,
        robot: RobotModel | None,
        obj: RigidObject | None,
        tips: Sequence[TipContact] = (),
        *,
        sensor: ForceSensor | None = None,
        seed: int = 0,
        gravity: ArrayLike | None = None,
        backend: str = "python",
    ) -> None:
        if robot is not None and not robot.space.is_planar:
            raise ModelError("the plant simulates planar systems; got a spatial robot")
        if tips and (robot is None or obj is None):
            raise ModelError("fingertip contacts need both a robot and an object")
        self.robot = robot
        self.obj = obj
        self._tips = tuple(tips)
        self.sensor = sensor or ForceSensor()
        self.rng = np.random.default_rng(seed)
        self.nq = robot.nq if robot is not None else 0
        self.N = len(self.tips)
        if gravity is not None:
            self.gravity = as_array("gravity", gravity, (2,)).copy()
        elif robot is not None:
            self.gravity = np.array(robot.model.gravity.linear[:2])
        else:
            self.gravity = np.array([0.0, -9.81])
        if obj is not None:
            self._projector = obj.surface.projector()
        if robot is not None:
            self._model = robot.model
            self._data = robot.model.createData()
            self._fids = [robot.frame_id(t.frame) for t in self.tips]
        n = self.nq
        self._i_po = slice(n, n + 2)
        self._i_phi = n + 2
        self._i_v = slice(n + 3, 2 * n + 3)
        self._i_vo = slice(2 * n + 3, 2 * n + 5)
        self._i_w = 2 * n + 5
        self._tau = np.zeros(n)
        self._zero_tau = np.zeros(n)
        # the sensors' last delay + 1 true normal forces (a ring; slot _slot is the newest)
        self._history = np.zeros((self.sensor.delay + 1, self.N))
        self._slot = 0
        self.backend = "python"
        self.fallback_steps = 0
        self._fused: BufferedFunction | None = None
        self._bind_state()
        self.t = 0.0
        self._dt = math.nan
        if backend != "python":
            self.use_backend(backend)

    def use_backend(self, backend: str) -> None:
        """Evaluate the steps with ``backend`` (one of :data:`PLANT_BACKENDS`) from now on;
        the state is kept. A plant without robot, object or tips has nothing to fuse and
        stays on ``"python"``. The fused step reads the physical parameters (object mass and
        inertia, gravity, pads, friction) here and when :attr:`tips` is replaced: call it again
        after changing ``gravity`` or ``obj`` in place.

        Raises:
            UnknownNameError: an unknown backend.
            CompileError: ``"c"`` without a working C compiler (the plant is unchanged).
        """
        check_backend(backend, "plant backend")
        fused: BufferedFunction | None = None
        if backend != "python" and self.robot is not None and self.obj is not None and self.N:
            from hqp_dex.codegen.backend import buffered
            from hqp_dex.sim.fused import plant_step_function, step_parameters

            fused = buffered(plant_step_function(self), backend)  # type: ignore[arg-type]
            fused.inputs[3][:] = step_parameters(self)
        else:
            backend = "python"
        state, cs = self._s.copy(), self._contact
        self._fused = fused
        self._bind_state()
        self._s[:] = state
        new = self._contact
        for key in ("force_normal", "force_tangential", "delta_l", "xi", "points", "normals"):
            getattr(new, key)[...] = getattr(cs, key)
        new.in_contact[:] = cs.in_contact
        new.slipping[:] = cs.slipping
        self.backend = backend
        self._dt = math.nan

    def _bind_state(self) -> None:
        """The state lives in one packed vector (the fused step's input buffer, so that a
        step copies nothing in); ``x``, the warm starts and the anchors are views of it, and
        the contact record views the fused step's outputs."""
        from hqp_dex.sim.fused import state_layout

        n, N = self.nq, self.N
        lay = state_layout(n, N)
        f = self._fused
        self._s = f.inputs[0] if f is not None else np.zeros(2 * n + 6 + 4 * N)
        self.x = self._s[lay["x"]]
        self._xi = self._s[lay["xi"]].reshape(N, 1)
        self._anchor = self._s[lay["anchor"]].reshape(N, 2)  # object-frame material points
        self._anchored = self._s[lay["anchored"]]  # 1.0: the tip has its anchor
        if f is not None:
            o = f.outputs
            self._s_next, self._status = o[0], o[1]
            self._in_contact_out, self._slipping_out = o[5], o[8]
            self._contact = ContactState(
                in_contact=np.zeros(N, dtype=bool),
                force_normal=o[6],
                force_tangential=o[7],
                delta_l=o[2],
                xi=self._xi,
                points=o[3],
                normals=o[4],
                slipping=np.zeros(N, dtype=bool),
            )
            self._contact.delta_l[:] = -np.inf
        else:
            self._contact = self._empty_contact()

    # ------------------------------------------------------------------ state

    @property
    def tips(self) -> tuple[TipContact, ...]:
        """The tips' contact parameters; replacing them (same frames, e.g. a friction fault)
        takes effect at the next step with every backend."""
        return self._tips

    @tips.setter
    def tips(self, tips: Sequence[TipContact]) -> None:
        new = tuple(tips)
        if [t.frame for t in new] != [t.frame for t in self._tips]:
            raise ModelError(
                f"the tips can change their parameters but not their frames: expected "
                f"{[t.frame for t in self._tips]}, got {[t.frame for t in new]}"
            )
        self._tips = new
        if self._fused is not None:
            from hqp_dex.sim.fused import step_parameters

            self._fused.inputs[3][:] = step_parameters(self)

    @property
    def packed_state(self) -> FloatArray:
        """The whole state in the layout of :func:`hqp_dex.sim.fused.state_layout`, that is
        ``x``, the closest points' warm starts, the friction anchors and their flags (a read-only
        view; the input of the fused step)."""
        view = self._s.view()
        view.flags.writeable = False
        return view

    @property
    def q(self) -> FloatArray:
        return self.x[: self.nq]

    @property
    def v(self) -> FloatArray:
        return self.x[self._i_v]

    @property
    def object_pose(self) -> FloatArray:
        """``(x, y, phi)`` [m, m, rad]."""
        return np.array([*self.x[self._i_po], self.x[self._i_phi]])

    @property
    def object_pose_row(self) -> FloatArray:
        """The pose as recorded (:func:`~hqp_dex.sim.record.pose_row`), ``(x, y, phi)``."""
        return self.object_pose

    @property
    def object_twist(self) -> FloatArray:
        """``(v_x, v_y, w)`` [m/s, m/s, rad/s]."""
        return np.array([*self.x[self._i_vo], self.x[self._i_w]])

    def reset(
        self,
        q: ArrayLike | None = None,
        v: ArrayLike | None = None,
        object_pose: ArrayLike = (0.0, 0.0, 0.0),
        object_twist: ArrayLike = (0.0, 0.0, 0.0),
        *,
        t: float = 0.0,
    ) -> None:
        """Set the state; contacts found from scratch, friction anchors at the contact points."""
        n = self.nq
        self.x[:n] = as_array("q", q if q is not None else np.zeros(n), (n,))
        self.x[self._i_v] = as_array("v", v if v is not None else np.zeros(n), (n,))
        pose = as_array("object_pose", object_pose, (3,))
        twist = as_array("object_twist", object_twist, (3,))
        self.x[self._i_po] = pose[:2]
        self.x[self._i_phi] = pose[2]
        self.x[self._i_vo] = twist[:2]
        self.x[self._i_w] = twist[2]
        self.t = float(t)
        self._anchor[:] = 0.0
        self._anchored[:] = 0.0
        if self.N:
            self._locate(self.x, robust=True)
        self._post_step()
        self._history[:] = self._contact.force_normal  # no earlier force: the current one

    # ------------------------------------------------------------------ integration

    def step(self, tau: ArrayLike, dt: float) -> None:
        """Advance by ``dt`` [s] with joint torques ``tau`` [N m] held constant (RK4)."""
        f = self._fused
        if f is None:
            tau_a = as_array("tau", tau, (self.nq,))
        else:
            # the hot path: one call; the slow checks only when the status says so
            if not (type(tau) is np.ndarray and tau.shape == self._tau.shape):
                tau = as_array("tau", tau, (self.nq,), finite=False)
            i = f.inputs
            i[1][:] = tau
            if dt != self._dt:
                i[2][0] = self._dt = dt
            f.eval()
            if self._status[0] <= RESIDUAL_TOL:
                self._accept(dt)
                return
            # the step is refused or redone: the evaluation overwrote the contact record
            # (views of its outputs), so restore it at the unchanged state first
            self._deriv(self.x, self._zero_tau, record=True)
            tau_a = as_array("tau", tau, (self.nq,))
            if not np.isfinite(self._s_next).all():
                raise ModelError(f"the plant state became non-finite at t = {self.t + dt:.4f} s")
            self.fallback_steps += 1  # a closest point did not converge: the Python step
        x = self.x
        k1 = self._deriv(x, tau_a)
        k2 = self._deriv(x + 0.5 * dt * k1, tau_a)
        k3 = self._deriv(x + 0.5 * dt * k2, tau_a)
        k4 = self._deriv(x + dt * k3, tau_a)
        self.x[:] = x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not np.all(np.isfinite(self.x)):
            raise ModelError(f"the plant state became non-finite at t = {self.t + dt:.4f} s")
        self.t += dt
        self._post_step()
        if self.sensor.delay:
            self._slot = (self._slot + 1) % self._history.shape[0]
            self._history[self._slot] = self._contact.force_normal

    def _accept(self, dt: float) -> None:
        """Take the fused step's result as the new state."""
        self._s[:] = self._s_next
        self.t += dt
        cs = self._contact
        np.greater(self._in_contact_out, 0.5, out=cs.in_contact)
        np.greater(self._slipping_out, 0.5, out=cs.slipping)
        if self.sensor.delay:
            self._slot = (self._slot + 1) % self._history.shape[0]
            self._history[self._slot] = cs.force_normal

    def contacts(self) -> ContactState:
        """Contact quantities at the current state (after the last :meth:`step`/:meth:`reset`)."""
        return self._contact

    def measure_normal_forces(self) -> FloatArray:
        """Fingertip sensor readings ``f_n + bias + noise`` [N], ``(N,)`` (``f_n`` of
        ``sensor.delay`` steps before)."""
        s = self.sensor
        if s.delay:
            f = self._history[(self._slot + 1) % self._history.shape[0]] + s.bias
        else:
            f = self._contact.force_normal + s.bias
        if s.noise_std > 0:
            f = f + s.noise_std * self.rng.standard_normal(self.N)
        return f

    def energy(self) -> float:
        """Kinetic plus gravitational potential energy of robot and object [J] (contacts'
        elastic energy not included)."""
        E = 0.0
        if self.robot is not None:
            q, v = self.q, self.v
            E += float(pin.computeKineticEnergy(self._model, self._data, q, v))
            E += float(pin.computePotentialEnergy(self._model, self._data, q))
        if self.obj is not None:
            m = self.obj.mass
            vo = self.x[self._i_vo]
            E += 0.5 * m * float(vo @ vo) + 0.5 * self.obj.inertia * self.x[self._i_w] ** 2
            E -= m * float(self.gravity @ self.x[self._i_po])
        return E

    # ------------------------------------------------------------------ internals

    def _empty_contact(self) -> ContactState:
        N = self.N
        return ContactState(
            in_contact=np.zeros(N, dtype=bool),
            force_normal=np.zeros(N),
            force_tangential=np.zeros(N),
            delta_l=np.full(N, -np.inf),
            xi=np.zeros((N, 1)),
            points=np.zeros((N, 2)),
            normals=np.zeros((N, 2)),
            slipping=np.zeros(N, dtype=bool),
        )

    def _locate(self, x: FloatArray, *, robust: bool = False) -> None:
        """Closest points of every finger-frame origin (warm-started from the last ones)."""
        if self.robot is None or self.obj is None:
            return
        q = x[: self.nq]
        pin.framesForwardKinematics(self._model, self._data, q)
        c, s = math.cos(x[self._i_phi]), math.sin(x[self._i_phi])
        R = np.array([[c, -s], [s, c]])
        p_o = x[self._i_po]
        for i, fid in enumerate(self._fids):
            o_f = self._data.oMf[fid].translation[:2]
            p_loc = R.T @ (o_f - p_o)
            self._xi[i] = self._project(p_loc, i, robust)[0]

    def _project(
        self, p_loc: FloatArray, i: int, robust: bool = False
    ) -> tuple[FloatArray, FloatArray, FloatArray, float, FloatArray]:
        """Closest point of the object-frame point ``p_loc`` for tip ``i``: chart coordinates,
        point, normal, signed distance and unit tangent (all in the object frame)."""
        xi, c, n, s = warm_closest_point(
            self.obj.surface,  # type: ignore[union-attr]
            self._projector,
            self._xi[i],
            p_loc,
            robust=robust,
            accept=RESIDUAL_TOL,
        )
        # planar Gauss frame [n, t]: t is n rotated by +90 deg
        return xi, c, n, s, np.array([-n[1], n[0]])

    def _deriv(self, x: FloatArray, tau: FloatArray, record: bool = False) -> FloatArray:
        """State derivative; with ``record`` also store the contact quantities (and skip the
        robot's forward dynamics, which the record does not need)."""
        n = self.nq
        dx = np.zeros_like(x)
        q, v = x[:n], x[self._i_v]
        dx[:n] = v
        dx[self._i_po] = x[self._i_vo]
        dx[self._i_phi] = x[self._i_w]
        tau_ext = np.zeros(n)
        F_obj = np.zeros(2)
        M_obj = 0.0
        if self.robot is not None and self.N:
            model, data = self._model, self._data
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            phi = x[self._i_phi]
            c, s = math.cos(phi), math.sin(phi)
            R = np.array([[c, -s], [s, c]])
            p_o = x[self._i_po]
            v_o = x[self._i_vo]
            w = x[self._i_w]
            for i, (tip, fid) in enumerate(zip(self.tips, self._fids, strict=True)):
                o_f = data.oMf[fid].translation[:2]
                xi, c_loc, n_loc, dist, t_loc = self._project(R.T @ (o_f - p_o), i)
                pad = tip.pad
                if record:
                    self._xi[i] = xi
                    cs = self._contact
                    cs.xi[i] = xi
                    cs.delta_l[i] = pad.rest_length - dist
                    cs.points[i] = p_o + R @ c_loc
                    cs.normals[i] = R @ n_loc
                    cs.in_contact[i] = False
                    cs.force_normal[i] = 0.0
                    cs.force_tangential[i] = 0.0
                    cs.slipping[i] = False
                if dist >= pad.rest_length:
                    continue
                J6 = pin.getFrameJacobian(model, data, fid, _LWA)
                nrm = R @ n_loc
                c_w = p_o + R @ c_loc
                r_of = o_f - p_o
                v_f = J6[:2] @ v
                v_rel = v_f - (v_o + w * np.array([-r_of[1], r_of[0]]))
                f_n = pad.stiffness * (pad.rest_length - dist) - pad.damping * float(nrm @ v_rel)
                if f_n <= 0.0:
                    continue  # the pad never pulls
                F = f_n * nrm
                f_t = 0.0
                slipping = False
                if tip.frictional and self._anchored[i]:
                    tang = R @ t_loc
                    a_w = p_o + R @ self._anchor[i]
                    delta_t = float(tang @ (c_w - a_w))
                    f_t = -tip.tangential_stiffness * delta_t - tip.tangential_damping * float(
                        tang @ v_rel
                    )
                    lim = tip.friction * f_n
                    if abs(f_t) > lim:
                        f_t = math.copysign(lim, f_t)
                        slipping = True
                    F = F + f_t * tang
                r = c_w - o_f
                Jp = J6[:2] + np.outer([-r[1], r[0]], J6[5])
                tau_ext += Jp.T @ F
                F_obj -= F
                rc = c_w - p_o
                M_obj -= rc[0] * F[1] - rc[1] * F[0]
                if record:
                    cs.in_contact[i] = True
                    cs.force_normal[i] = f_n
                    cs.force_tangential[i] = f_t
                    cs.slipping[i] = slipping
        if self.robot is not None and not record:
            dx[self._i_v] = pin.aba(self._model, self._data, q, v, tau + tau_ext)
        if self.obj is not None:
            dx[self._i_vo] = self.gravity + F_obj / self.obj.mass
            dx[self._i_w] = M_obj / self.obj.inertia
        return dx

    def _post_step(self) -> None:
        """Record the contacts at the new state and update the friction anchors."""
        if not self.N:
            return
        self._deriv(self.x, self._zero_tau, record=True)
        cs = self._contact
        phi = self.x[self._i_phi]
        c, s = math.cos(phi), math.sin(phi)
        R = np.array([[c, -s], [s, c]])
        p_o = self.x[self._i_po]
        for i, tip in enumerate(self.tips):
            if not tip.frictional:
                continue
            if not cs.in_contact[i]:
                self._anchor[i] = 0.0
                self._anchored[i] = 0.0
                continue
            c_loc = R.T @ (cs.points[i] - p_o)
            if not self._anchored[i]:
                self._anchor[i] = c_loc  # contact begins: stick where it touched
                self._anchored[i] = 1.0
                continue
            if cs.slipping[i]:
                # slide the anchor so that the stick spring holds exactly mu f_n
                n_loc = R.T @ cs.normals[i]
                t_loc = np.array([-n_loc[1], n_loc[0]])
                lim = tip.friction * cs.force_normal[i] / tip.tangential_stiffness
                delta = float(t_loc @ (c_loc - self._anchor[i]))
                self._anchor[i] = c_loc - math.copysign(min(abs(delta), lim), delta) * t_loc
