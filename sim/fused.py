"""The plant's step as one symbolic function: the compiled loop's plant (section 5.2).

:func:`plant_step_function` builds, for a :class:`~hqp_dex.sim.plant.Plant`, one CasADi
function that advances the state by one RK4 step with the joint torques held, and evaluates
the contacts at the new state, exactly as :meth:`~hqp_dex.sim.plant.Plant.step` does with
Pinocchio and numpy:

- the finger frames' placements and Jacobians (:class:`~hqp_dex.robots.SymbolicKinematics`,
  from the Pinocchio model);
- the closest point of each finger-frame origin on the object, by the surface's fixed number of
  warm-started Newton steps (:meth:`~hqp_dex.surfaces.Surface.projector`), and their largest
  tangential residual, so that the caller can fall back to the robust search when a warm
  start was not close enough (as the Python step does per tip);
- the pad forces and the stick-slip friction of :mod:`hqp_dex.sim.contact` (branches as
  ``if_else``);
- the robot's forward dynamics ``M(q)^-1 (tau + J^T F - C v - g)`` of eq. (16) (symbolic RNEA
  and an ``L D L^T`` solve per robot, equal to Pinocchio's ABA), and the object's
  Newton-Euler equations;
- after the step, the contact record and the friction anchors' update (stick where a contact
  begins, slide the anchor of a slipping tip).

Inputs in :data:`STEP_INPUTS`, outputs in :data:`STEP_OUTPUTS`. The function
is evaluated through the CasADi virtual machine or as compiled C
(:mod:`hqp_dex.codegen.backend`); it is checked against the Python step in
``tests/test_compiled_loop.py``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hqp_dex.robots.symbolic import SymbolicKinematics
from hqp_dex.spaces import PLANAR

if TYPE_CHECKING:
    from hqp_dex.sim.plant import Plant

FloatArray = NDArray[np.float64]

__all__ = [
    "STEP_INPUTS",
    "STEP_OUTPUTS",
    "plant_step_function",
    "state_layout",
    "step_parameters",
]

STEP_INPUTS = ("s", "tau", "dt", "params")
"""The inputs, in order. The plant's state ``s`` ``(2 nq + 6 + 4 N,)`` in the layout of
:func:`state_layout` (robot and object state, closest-point warm starts, friction anchors and
their flags), the torques ``(nq,)`` [N m], the step ``(1,)`` [s], and the physical parameters
``(4 + 6 N,)`` of :func:`step_parameters` (so that one compiled function serves every sample of
a study that keeps the robot's geometry)."""

STEP_OUTPUTS = (
    "s_next",
    "status",
    "delta_l",
    "points",
    "normals",
    "in_contact",
    "force_normal",
    "force_tangential",
    "slipping",
)
"""The outputs, in order. The state after the step ``(2 nq + 6 + 4 N,)``; the status ``(1,)``,
the largest closest-point residual of the step [m], NaN when the torques, the new state or the
contact forces are not finite; at the new state, the pad compressions ``(N,)`` [m], the
contact points and normals in the world ``(N, 2)``, the contact flags ``(N,)`` (0/1), the
normal and tangential forces ``(N,)`` [N] and the slip flags ``(N,)`` (0/1)."""


def state_layout(nq: int, N: int) -> dict[str, slice]:
    """Slices of the packed state ``s``: ``x`` (``q, p_o, phi_o, q_dot, v_o, w_o``, ``2 nq +
    6``), ``xi`` (``N``), ``anchor`` (``2 N``, row-major ``(N, 2)``) and ``anchored``
    (``N``, 0/1)."""
    nx = 2 * nq + 6
    return {
        "x": slice(0, nx),
        "xi": slice(nx, nx + N),
        "anchor": slice(nx + N, nx + 3 * N),
        "anchored": slice(nx + 3 * N, nx + 4 * N),
    }


def step_parameters(plant: Plant) -> FloatArray:
    """The ``params`` input of the step function: ``(m, I, g_x, g_y)`` of the object [kg,
    kg m^2, m/s^2] then, per tip, ``(l, k, d, mu, k_t, d_t)`` [m, N/m, N s/m, -, N/m, N s/m],
    ``(4 + 6 N,)``."""
    obj = plant.obj
    if obj is None:
        from hqp_dex.exceptions import ModelError

        raise ModelError("the fused plant step needs an object")
    vals = [obj.mass, obj.inertia, float(plant.gravity[0]), float(plant.gravity[1])]
    for t in plant.tips:
        p = t.pad
        vals += [p.rest_length, p.stiffness, p.damping, t.friction]
        vals += [t.tangential_stiffness, t.tangential_damping]
    return np.array(vals, dtype=np.float64)


def _perp(u: Any) -> Any:
    """``u`` rotated by +90 deg in the plane: ``w x u = X(u)^T w`` for a unit ``w``."""
    return PLANAR.cross_matrix(u).T


def plant_step_function(plant: Plant, name: str = "plant_step") -> ca.Function:
    """The RK4 step of ``plant`` with the contact record after it, as one SX function.

    Args:
        plant: A plant with a robot, an object and at least one tip.
        name: The function's name (its C symbol).

    Raises:
        ModelError: a plant without robot, object or tips (nothing to fuse).
    """
    from hqp_dex.exceptions import ModelError

    if plant.robot is None or plant.obj is None or not plant.N:
        raise ModelError("the fused plant step needs a robot, an object and fingertip contacts")
    robot, obj, tips = plant.robot, plant.obj, plant.tips
    n, N = plant.nq, plant.N
    kin = SymbolicKinematics(robot, [t.frame for t in tips])
    proj = obj.surface.projector().function
    q_s = kin.q
    v_s = ca.SX.sym("v", n)
    tau_s = ca.SX.sym("tau_total", n)
    frames = ca.Function(
        "frames",
        [q_s],
        [ca.horzcat(*[kin.placement(t.frame)[0] for t in tips])]
        + [kin.jacobian(t.frame) for t in tips],
    )
    fd = ca.Function("fd", [q_s, v_s, tau_s], [kin.forward_dynamics(v_s, tau_s)])

    lay = state_layout(n, N)
    s_in = ca.SX.sym("s", 2 * n + 6 + 4 * N)
    xi0 = s_in[lay["xi"]]
    anchor = ca.reshape(s_in[lay["anchor"]], 2, N).T  # row-major (N, 2)
    anchored = s_in[lay["anchored"]]
    tau = ca.SX.sym("tau", n)
    params = ca.SX.sym("params", 4 + 6 * N)
    mass, inertia, grav = params[0], params[1], params[2:4]
    tip_p = [params[4 + 6 * i : 10 + 6 * i] for i in range(N)]

    def contacts(xs: Any) -> dict[str, Any]:
        """Contact forces at state ``xs`` (the body of ``Plant._deriv``)."""
        q, v = xs[:n], xs[n + 3 : 2 * n + 3]
        p_o, phi = xs[n : n + 2], xs[n + 2]
        v_o, w = xs[2 * n + 3 : 2 * n + 5], xs[2 * n + 5]
        c, s = ca.cos(phi), ca.sin(phi)
        R = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
        out = frames(q)
        P, Js = out[0], out[1:]
        tau_ext = ca.SX.zeros(n)
        F_obj = ca.SX.zeros(2)
        M_obj = ca.SX(0.0)
        rec: dict[str, list[Any]] = {k: [] for k in ("xi_next", *STEP_OUTPUTS[2:])}
        res = ca.SX(0.0)
        for i in range(N):
            rest, k_p, d_p, mu, k_t, d_t = (tip_p[i][j] for j in range(6))
            o_f = P[:, i]
            J6 = Js[i]
            xi, c_loc, n_loc, dist, r = proj(xi0[i], ca.mtimes(R.T, o_f - p_o))
            res = ca.fmax(res, r)
            nrm = ca.mtimes(R, n_loc)
            c_w = p_o + ca.mtimes(R, c_loc)
            r_of = o_f - p_o
            v_f = ca.mtimes(J6[:2, :], v)
            v_rel = v_f - (v_o + w * _perp(r_of))
            touching = dist < rest
            f_n_raw = k_p * (rest - dist) - d_p * ca.dot(nrm, v_rel)
            active = ca.logic_and(touching, f_n_raw > 0.0)
            f_n = ca.if_else(active, f_n_raw, 0.0)
            # friction (a tip with mu = 0 is frictionless: no anchor, no tangential force)
            tang = ca.mtimes(R, _perp(n_loc))
            a_w = p_o + ca.mtimes(R, anchor[i, :].T)
            delta_t = ca.dot(tang, c_w - a_w)
            f_t_raw = -k_t * delta_t - d_t * ca.dot(tang, v_rel)
            lim = mu * f_n
            over = ca.fabs(f_t_raw) > lim
            f_t_c = ca.if_else(over, ca.sign(f_t_raw) * lim, f_t_raw)
            on = ca.logic_and(ca.logic_and(active, anchored[i] > 0.5), mu > 0.0)
            f_t = ca.if_else(on, f_t_c, 0.0)
            slipping = ca.if_else(ca.logic_and(on, over), 1.0, 0.0)
            F = f_n * nrm + f_t * tang
            rr = c_w - o_f
            Jp = J6[:2, :] + ca.mtimes(_perp(rr), J6[2, :])
            tau_ext = tau_ext + ca.mtimes(Jp.T, F)
            F_obj = F_obj - F
            M_obj = M_obj - ca.mtimes(PLANAR.cross_matrix(c_w - p_o), F)
            rec["xi_next"].append(xi)
            rec["delta_l"].append(rest - dist)
            rec["points"].append(c_w.T)
            rec["normals"].append(nrm.T)
            rec["in_contact"].append(ca.if_else(active, 1.0, 0.0))
            rec["force_normal"].append(f_n)
            rec["force_tangential"].append(f_t)
            rec["slipping"].append(slipping)
        return {"tau_ext": tau_ext, "F": F_obj, "M": M_obj, "res": res, "rec": rec, "R": R}

    def deriv(xs: Any) -> tuple[Any, Any]:
        q, v = xs[:n], xs[n + 3 : 2 * n + 3]
        cs = contacts(xs)
        qdd = fd(q, v, tau + cs["tau_ext"])
        dx = ca.vertcat(
            v,
            xs[2 * n + 3 : 2 * n + 5],
            xs[2 * n + 5],
            qdd,
            grav + cs["F"] / mass,
            cs["M"] / inertia,
        )
        return dx, cs["res"]

    # the derivative and the record after the step are SX functions of their own, called
    # from an MX step: their code is generated once (the compiled step stays small enough to
    # stay in the instruction cache between ticks) and the VM evaluates the same operations
    xs = ca.SX.sym("xs", 2 * n + 6)
    deriv_f = ca.Function(f"{name}_deriv", [xs, s_in, tau, params], list(deriv(xs)), {"cse": True})
    x_next = ca.SX.sym("x_next", 2 * n + 6)
    r_stages = ca.SX.sym("r_stages")
    post = contacts(x_next)
    rec = post["rec"]
    res = ca.fmax(r_stages, post["res"])
    # the anchors' update of Plant._post_step
    R = post["R"]
    p_o = x_next[n : n + 2]
    new_anchor: list[Any] = []
    new_flag: list[Any] = []
    zero2 = ca.SX.zeros(2)
    for i in range(N):
        mu, k_t = tip_p[i][3], tip_p[i][4]
        a_i = anchor[i, :].T
        inside = ca.logic_and(rec["in_contact"][i] > 0.5, mu > 0.0)
        c_loc = ca.mtimes(R.T, rec["points"][i].T - p_o)
        n_loc = ca.mtimes(R.T, rec["normals"][i].T)
        t_loc = _perp(n_loc)
        lim = mu * rec["force_normal"][i] / ca.if_else(k_t > 0.0, k_t, 1.0)
        delta = ca.dot(t_loc, c_loc - a_i)
        slid = c_loc - ca.sign(delta) * ca.fmin(ca.fabs(delta), lim) * t_loc
        kept = ca.if_else(rec["slipping"][i] > 0.5, slid, a_i)
        a_new = ca.if_else(anchored[i] < 0.5, c_loc, kept)
        # a frictionless tip keeps its anchor as it is (the Python step skips it)
        new_anchor.append(ca.if_else(mu > 0.0, ca.if_else(inside, a_new, zero2), a_i).T)
        new_flag.append(ca.if_else(mu > 0.0, ca.if_else(inside, 1.0, 0.0), anchored[i]))
    # NaN or inf when the torques or the new state are not (a product that CasADi does not
    # simplify away, and that adds nothing to a finite residual: 1e-300 |s| < eps res)
    forces = ca.vertcat(*rec["force_normal"], *rec["force_tangential"])
    finite = 1e-300 * (ca.sum1(x_next) + ca.sum1(tau) + ca.sum1(forces))
    s_next = ca.vertcat(
        x_next,
        ca.vertcat(*rec["xi_next"]),
        ca.reshape(ca.vertcat(*new_anchor).T, 2 * N, 1),
        ca.vertcat(*new_flag),
    )
    outputs = [
        s_next,
        res + finite,
        ca.vertcat(*rec["delta_l"]),
        ca.vertcat(*rec["points"]),
        ca.vertcat(*rec["normals"]),
        ca.vertcat(*rec["in_contact"]),
        ca.vertcat(*rec["force_normal"]),
        ca.vertcat(*rec["force_tangential"]),
        ca.vertcat(*rec["slipping"]),
    ]
    outputs = [ca.densify(o) for o in outputs]
    post_f = ca.Function(
        f"{name}_post", [x_next, r_stages, s_in, tau, params], outputs, {"cse": True}
    )
    S = ca.MX.sym("s", s_in.shape[0])
    TAU = ca.MX.sym("tau", n)
    DT = ca.MX.sym("dt")
    PAR = ca.MX.sym("params", params.shape[0])
    X = S[lay["x"]]
    k1, r1 = deriv_f(X, S, TAU, PAR)
    k2, r2 = deriv_f(X + 0.5 * DT * k1, S, TAU, PAR)
    k3, r3 = deriv_f(X + 0.5 * DT * k2, S, TAU, PAR)
    k4, r4 = deriv_f(X + DT * k3, S, TAU, PAR)
    X_next = X + (DT / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    R_st = ca.fmax(ca.fmax(r1, r2), ca.fmax(r3, r4))
    return ca.Function(
        name,
        [S, TAU, DT, PAR],
        list(post_f(X_next, R_st, S, TAU, PAR)),
        list(STEP_INPUTS),
        list(STEP_OUTPUTS),
    )
