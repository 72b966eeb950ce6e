"""The symbolic functions of a grasp scenario that the C library exports, and a tick's inputs.

:func:`library_functions` collects, for a built grasp scenario, the CasADi functions of its
per-tick quantities, each renamed with the library's prefix and documented (units of every
input and output, the equations it implements):

- ``<prefix>_grasp_kinematics(q, eta, delta_l)``: the matrices of eqs. (14)-(15) for every
  finger (:meth:`~hqp_dex.contact.GraspSystem.closure_function`);
- ``<prefix>_robot_kinematics(q)``: the finger and palm frames' placements, eq. (2)
  Jacobians, kinematic Hessians (eq. 31's gradient), the eq. (16) gravity torques and inertia
  (:class:`~hqp_dex.robots.SymbolicKinematics`, from the Pinocchio model);
- ``<prefix>_project(xi0, p)``: the plant's warm-started closest point on the object
  surface (:meth:`~hqp_dex.surfaces.Surface.projector`);
- every symbolic task of the scenario's controllers (``<prefix>_eps_force``,
  ``<prefix>_eps_moment``: the residuals of eqs. 25-28 and their gradients);
- ``<prefix>_second_stage(...)``: the second stage, eq. (16) for every finger and the joint PD
  (:meth:`~hqp_dex.control.ParallelForcePosition.symbolic`), given a controller;
- ``<prefix>_plant_step(s, tau, dt, params)``: one RK4 step of the plant with its contacts
  and the record after it (:func:`hqp_dex.sim.fused.plant_step_function`).

:func:`record_tick` runs the scenario in Python up to a time and keeps the state of that tick
(references, plant state); :func:`tick_inputs` turns it into the inputs of every function,
the values the library's check program is given.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import InvalidArgumentError, ScenarioError
from hqp_dex.symbolic import c_identifier, dense_function

FloatArray = NDArray[np.float64]

__all__ = [
    "LibraryFunction",
    "TickState",
    "library_functions",
    "record_tick",
    "require_grasp_scene",
    "tick_inputs",
]


@dataclass(frozen=True)
class LibraryFunction:
    """One exported function with its documentation.

    Attributes:
        function: The CasADi function (dense inputs and outputs); its name is the C symbol.
        summary: What it computes, with the paper's equation numbers.
        units: Unit of each input and output by name (``"-"``: dimensionless).
        notes: Layout notes by input/output name (stacking, column-major blocks).
        role: Which part of the tick it serves (``"controller"``, ``"plant"``).
    """

    function: ca.Function
    summary: str
    units: Mapping[str, str] = field(default_factory=dict)
    notes: Mapping[str, str] = field(default_factory=dict)
    role: str = "controller"

    @property
    def name(self) -> str:
        return str(self.function.name())


def _renamed(f: ca.Function, name: str) -> ca.Function:
    """``f`` under another name (its expression graph inlined: SX functions only)."""
    args = [ca.SX.sym(f.name_in(i), f.sparsity_in(i)) for i in range(f.n_in())]
    outs = f.call(args)
    names_in = [f.name_in(i) for i in range(f.n_in())]
    names_out = [f.name_out(i) for i in range(f.n_out())]
    return dense_function(name, args, outs, names_in, names_out)


def require_grasp_scene(scene: Any) -> None:
    """Check that ``scene`` is a grasp scenario (robot, grasp system, object surface): what
    :func:`library_functions` generates code from.

    Raises:
        ScenarioError: naming what the scenario lacks.
    """
    missing = [a for a in ("robot", "system", "surface") if not hasattr(scene, a)]
    if missing:
        raise ScenarioError(
            "scenario",
            "code generation needs a grasp scenario (robot, grasp system, object surface); "
            f"{getattr(scene, 'name', type(scene).__name__)!r} has no {', '.join(missing)}",
        )


#: Units and layout notes of the inputs and outputs of the tasks' functions, by name.
_TASK_UNITS = {
    "zeta": "rad",
    "q": "rad",
    "p_o": "m",
    "R_o": "-",
    "eps": "-",
    "grad": "per rad",
    "w": "-",
    "dw": "per rad",
    "F": "-",
    "dF_dq": "per rad",
}
_TASK_NOTES = {
    "zeta": "the chart coordinates of the fingers, stacked",
    "p_o": "the object pose the task is evaluated at (the desired one)",
}


def library_functions(
    scene: Any,
    prefix: str,
    tasks: Sequence[Any] = (),
    *,
    second_stage: Any = None,
    plant: Any = None,
    limits: Any = (),
) -> list[LibraryFunction]:
    """The functions the C library of a grasp scenario exports.

    Args:
        scene: A built grasp scenario (:class:`~hqp_dex.scenario.grasp.GraspScene`: ``robot``,
            ``system``, ``surface``).
        prefix: The C prefix of every symbol (a valid identifier).
        tasks: The controllers' tasks; those with a symbolic form
            (:meth:`~hqp_dex.tasks.Task.symbolic`) are exported.
        second_stage: The controller's :class:`~hqp_dex.control.ParallelForcePosition`
            (its gains are constants of the generated code), or ``None``.
        plant: The scenario's :class:`~hqp_dex.sim.plant.Plant` (its robot and surface are
            constants, the physical parameters an input), or ``None``.
        limits: The controller's limits (or their
            :class:`~hqp_dex.constraints.WeightedCostSum`): their cost and gradient are
            exported as one function, ``<prefix>_constraint_cost``.

    Raises:
        ScenarioError: a scenario that is not a grasp scenario.
    """
    from hqp_dex.robots.symbolic import SymbolicKinematics

    require_grasp_scene(scene)
    sp = scene.robot.space
    sys_ = scene.system
    N, t, d = sys_.N, sp.dim_twist, sp.dim_p
    lin_ang = "m/s per rad/s (rows v, w)"
    out: list[LibraryFunction] = []
    out.append(
        LibraryFunction(
            sys_.closure_function(name=f"{prefix}_grasp_kinematics"),
            f"The closure of the {N} extended fingers, eqs. (14)-(15): stacked finger "
            "Jacobians J (eq. 3), passive-joint Jacobian J_eta, pad Jacobian J_delta_l, grasp "
            "matrix G = diag(G_i) and W = [G_1 ... G_N], J~ = [J J_eta], and per finger the "
            "object pose it implies (its direct kinematics), the contact point and the normal.",
            units={
                "q": "rad",
                "eta": "rad (chart coordinate, contact angle)",
                "delta_l": "m",
                "J": lin_ang,
                "J_eta": lin_ang,
                "J_delta_l": "-",
                "G": "- and m (moment arms)",
                "W": "- and m",
                "J_tilde": lin_ang,
                "p_o": "m",
                "R_o": "-",
                "contact_points": "m",
                "normals": "-",
            },
            notes={
                "eta": f"row i: (xi_i, theta_i) of finger i, all {sp.dim_eta} contact "
                "variables (constant ones too)",
                "J": f"finger i in rows {t}i..{t}i+{t - 1}",
                "J_eta": "columns: the varying contact variables of the fingers, in order",
                "R_o": f"finger i's {d}x{d} block in rows {d}i..{d}i+{d - 1}",
            },
        )
    )
    frames = (*scene.robot.finger_frames, *scene.robot.palm_frames)
    kin = SymbolicKinematics(scene.robot, frames)
    units: dict[str, str] = {"q": "rad", "g": "N m", "M": "kg m^2"}
    notes: dict[str, str] = {}
    for f in frames:
        units |= {f"p_{f}": "m", f"R_{f}": "-", f"J_{f}": lin_ang, f"H_{f}": "per rad"}
        notes[f"H_{f}"] = f"row i + {t} j, column k: d J_{f}[i, j] / d q_k"
    out.append(
        LibraryFunction(
            kin.function(hessians=True, gravity=True, mass=True, name=f"{prefix}_robot_kinematics"),
            "Placement, Jacobian (eq. 2, base-frame twist (v, w)) and kinematic Hessian of "
            f"every finger and palm frame ({', '.join(frames)}), and the gravity torques g(q) "
            "and joint-space inertia M(q) of eq. (16), derived from the robot's Pinocchio "
            "model.",
            units=units,
            notes=notes,
        )
    )
    projector = scene.surface.projector().function
    out.append(
        LibraryFunction(
            _renamed(projector, f"{prefix}_project"),
            "The plant's closest point on the object surface (object frame): four unrolled "
            "Newton steps from the warm start xi0 towards the point p, the surface point c, "
            "its outward normal n, the signed distance s and the tangential residual r "
            "(the plant falls back to a robust search when r > 1e-10 m).",
            units={"xi0": "rad", "p": "m", "xi": "rad", "c": "m", "n": "-", "s": "m", "r": "m"},
            role="plant",
        )
    )
    seen: set[str] = set()
    robot_id = f"{c_identifier(scene.robot.name)}_"  # the prefix names the library already
    for task in tasks:
        fn = task.symbolic(scene.robot) if hasattr(task, "symbolic") else None
        if not isinstance(fn, ca.Function) or fn.name() in seen:
            continue
        seen.add(fn.name())
        doc = (type(task).__doc__ or "").strip().splitlines()
        names_out = [fn.name_out(i) for i in range(fn.n_out())]
        names = (*names_out, *fn.name_in())
        out.append(
            LibraryFunction(
                _renamed(fn, f"{prefix}_{c_identifier(fn.name()).replace(robot_id, '')}"),
                f"The task {task.name!r}: {doc[0] if doc else type(task).__name__} Outputs "
                f"{', '.join(names_out)}: the quantity the task is built on and its gradient.",
                units={k: v for k, v in _TASK_UNITS.items() if k in names},
                notes={k: v for k, v in _TASK_NOTES.items() if k in names},
            )
        )
    if limits:
        from hqp_dex.constraints.cost import WeightedCostSum

        total = limits if isinstance(limits, WeightedCostSum) else WeightedCostSum(limits)
        fn = total.function(scene.robot)
        units = {"q": "rad", "C": "-", "grad": "per rad"}
        notes = {}
        for i in range(2, fn.n_out()):
            nm = fn.name_out(i)
            units[nm] = "psi per rad" if nm.startswith("dpsi_") else "per unit of psi"
            notes[nm] = (
                "rows of the entries that do not contribute are 0"
                if nm.startswith("dpsi_")
                else "0 for the entries that do not contribute"
            )
        out.append(
            LibraryFunction(
                _renamed(fn, f"{prefix}_constraint_cost"),
                "The constraints' cost C_Sigma = sum gamma C of eq. (19) (joint limits of "
                "eq. 33, finger distances of eqs. 34-35, with their weights) and its gradient "
                "(eq. 18): grad holds the terms whose parametrisation is q itself; add "
                "gamma pinv(dpsi) grad_psi of each other limit where its grad_psi is not 0.",
                units=units,
                notes=notes,
            )
        )
    if second_stage is not None:
        out.append(
            LibraryFunction(
                second_stage.symbolic(name=f"{prefix}_second_stage"),
                "The second stage: eq. (16) for every finger (position error relative to the "
                "palm, desired force along the inward normal, proportional and integral force "
                "error) and the joint PD of the other joints, with gravity compensation, the "
                "optional velocity and inertial feedforward M(q) q_ddot_d, and the force "
                "integrals after the tick.",
                units={
                    "q": "rad",
                    "q_dot": "rad/s",
                    "q_d": "rad",
                    "q_dot_d": "rad/s",
                    "q_ddot_d": "rad/s^2",
                    "f_measured": "N",
                    "f_desired": "N",
                    "normals": "-",
                    "force_controlled": "- (0/1)",
                    "integral": "N s",
                    "integral_projector": "-",
                    "tangential_desired": "N",
                    "dt": "s",
                    "tau": "N m",
                    "integral_next": "N s",
                },
                notes={"normals": "row i: the outward contact normal of finger i"},
            )
        )
    if plant is not None:
        from hqp_dex.sim.fused import plant_step_function, state_layout
        from hqp_dex.sim.plant import RESIDUAL_TOL

        lay = state_layout(plant.nq, plant.N)

        def span(key: str) -> str:
            return f"{lay[key].start}..{lay[key].stop - 1}"

        out.append(
            LibraryFunction(
                plant_step_function(plant, name=f"{prefix}_plant_step"),
                "One step of the plant (section 5.2): RK4 with the torques held, soft-pad "
                "contacts at the closest points (four warm-started Newton steps), stick-slip "
                "friction, the robot's forward dynamics M(q)^-1 (tau + J^T F - C v - g) and "
                "the object's Newton-Euler equations; then the contact record at the new "
                "state and the friction anchors' update.",
                units={
                    "s": "m, rad, m/s, rad/s (see the layout)",
                    "tau": "N m",
                    "dt": "s",
                    "params": "kg, kg m^2, m/s^2, then per tip m, N/m, N s/m, -, N/m, N s/m",
                    "s_next": "as s",
                    "status": "m",
                    "delta_l": "m",
                    "points": "m",
                    "normals": "-",
                    "in_contact": "- (0/1)",
                    "force_normal": "N",
                    "force_tangential": "N",
                    "slipping": "- (0/1)",
                },
                notes={
                    "s": f"x = (q, p_o, phi_o, q_dot, v_o, w_o) in {span('x')}, the warm starts "
                    f"xi in {span('xi')}, the anchors (row-major ({plant.N}, 2)) in "
                    f"{span('anchor')}, their 0/1 flags in {span('anchored')}",
                    "params": "(m, I, g_x, g_y), then (l, k, d, mu, k_t, d_t) per tip",
                    "status": f"the largest closest-point residual; above {RESIDUAL_TOL:g} m "
                    "redo the step with a robust search (NaN: the torques, the state or the "
                    "forces not finite)",
                },
                role="plant",
            )
        )
    return out


@dataclass
class TickState:
    """The state of one control tick of a Python run (the check program's inputs).

    Attributes:
        scenario: The scenario's name.
        controller: The controller that ran.
        time: The tick's time [s].
        q_ref: The first stage's joint references ``q_d``, ``(nq,)`` [rad].
        eta: The references of every contact variable, ``(N, dim_eta)``.
        delta_l: The pad compressions of the references, ``(N,)`` [m].
        q: The plant's joints, ``(nq,)`` [rad].
        object_pose: The plant's object pose ``(p_o, angle(s))``, ``(dim_p + dim_w,)``.
        second_stage: The second stage's inputs at the tick, by name (``None``: not kept).
        plant_step: The plant step's inputs at the tick, by name (``None``: not kept).
    """

    scenario: str
    controller: str
    time: float
    q_ref: FloatArray
    eta: FloatArray
    delta_l: FloatArray
    q: FloatArray
    object_pose: FloatArray
    second_stage: dict[str, FloatArray] | None = None
    plant_step: dict[str, FloatArray] | None = None


def record_tick(
    scene: Any, controller: str | None, time: float
) -> tuple[TickState, dict[str, Any]]:
    """Run ``scene`` in Python up to ``time`` [s] and keep its last tick's state.

    Returns:
        The state, and the parts :func:`library_functions` generates code from as its
        keyword arguments: the controller's ``tasks`` and ``limits``, its ``second_stage`` and
        the ``plant``.

    Raises:
        InvalidArgumentError: a time shorter than one step.
    """
    from hqp_dex.scenario.run import run_scenario

    if not time >= scene.step:
        raise InvalidArgumentError(
            "tick time", f"at least one step ({scene.step:g} s)", f"{time!r} s"
        )
    name = scene.default_controller if controller is None else controller
    plant = scene.build_plant()
    held: list[Any] = []
    record = run_scenario(
        scene,
        controller=name,
        duration=time,
        progress=False,
        figures=False,
        prepare=held.append,
        plant=plant,
    )
    ctrl = held[0]
    st = ctrl.clik.state
    second = ctrl.second
    n_tips = len(second.tips)
    cs = plant.contacts()
    second_in = {
        "q": plant.q.copy(),
        "q_dot": plant.v.copy(),
        "q_d": np.array(st.q, dtype=np.float64),
        "q_dot_d": np.array(record["qdot_command"][-1], dtype=np.float64),
        "q_ddot_d": np.zeros(plant.nq),
        "f_measured": np.array(record["force_normal"][-1], dtype=np.float64),
        "f_desired": np.array(record["force_desired"][-1], dtype=np.float64),
        "normals": np.array(cs.normals, dtype=np.float64),
        "force_controlled": np.array(record["in_grasp"][-1], dtype=np.float64),
        "integral": np.array(second.integral, dtype=np.float64),
        "integral_projector": np.eye(n_tips),
        "tangential_desired": np.zeros(n_tips),
        "dt": np.array([scene.step]),
    }
    from hqp_dex.sim.fused import step_parameters

    plant_in = {
        "s": plant.packed_state.copy(),
        "tau": np.array(record["tau"][-1], dtype=np.float64),
        "dt": np.array([scene.step]),
        "params": step_parameters(plant),
    }
    tasks = list(getattr(ctrl.resolver, "tasks", ()))
    limits = tuple(getattr(ctrl.resolver, "limits", ()))
    state = TickState(
        scenario=scene.name,
        controller=name,
        time=float(record["t"][-1]),
        q_ref=np.array(st.q, dtype=np.float64),
        eta=np.array(st.eta, dtype=np.float64),
        delta_l=np.array(st.delta_l, dtype=np.float64),
        q=np.array(plant.q, dtype=np.float64),
        object_pose=np.array(plant.object_pose, dtype=np.float64),
        second_stage=second_in,
        plant_step=plant_in,
    )
    parts = {"tasks": tasks, "limits": limits, "second_stage": second, "plant": plant}
    return state, parts


def tick_inputs(
    scene: Any, functions: Sequence[LibraryFunction], state: TickState
) -> dict[str, list[FloatArray]]:
    """The inputs of every function at ``state``: the references for the controller's
    functions, the plant's state for the plant's (the first tip's point in the object frame
    for the projector).

    Returns:
        Function name -> its inputs, in order, each of the input's shape.
    """
    sp = scene.robot.space
    d = sp.dim_p
    robot = scene.robot
    robot.update(state.q)
    p_o = state.object_pose[:d]
    R_o = sp.rotation(state.object_pose[d:])
    tip, _ = robot.frame_pose(robot.finger_frames[0])
    p_local = R_o.T @ (tip - p_o)
    out: dict[str, list[FloatArray]] = {}
    for lf in functions:
        f = lf.function
        names = [f.name_in(i) for i in range(f.n_in())]
        by_name = {
            "q": state.q_ref
            if lf.role == "controller" and not lf.name.endswith("_robot_kinematics")
            else state.q,
            "eta": state.eta,
            "delta_l": state.delta_l,
            "xi0": state.eta[0, : sp.dim_xi],
            "p": p_local,
            "p_o": p_o,
            "R_o": R_o,
        }
        if lf.name.endswith("_second_stage") and state.second_stage is not None:
            by_name = dict(state.second_stage)
        elif lf.name.endswith("_plant_step") and state.plant_step is not None:
            by_name = dict(state.plant_step)
        if "zeta" in names:  # the chart coordinates of the task's fingers (the first ones)
            k = int(f.size_in(names.index("zeta"))[0]) // sp.dim_xi
            by_name["zeta"] = state.eta[:k, : sp.dim_xi].ravel()
        try:
            out[lf.name] = [np.asarray(by_name[n], dtype=np.float64) for n in names]
        except KeyError as exc:
            raise InvalidArgumentError(
                f"inputs of {lf.name}", f"inputs among {sorted(by_name)}", names
            ) from exc
    return out
