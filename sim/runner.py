"""Closing the loop: plant and controller stepped together, with the run recorded.

At each control tick ``k`` (time ``t_k = k dt``) the controller reads the plant's joints and
force sensors and computes torques, which the plant then holds over ``[t_k, t_k + dt]`` while it
integrates by RK4 (zero-order hold, controller and plant at the same rate, section 5.2).

The loop knows no scenario: metrics are :mod:`hqp_dex.sim.metrics` (generic) and the
scenario's own (:meth:`hqp_dex.scenario.Scenario.metrics`). A run interrupted by Ctrl-C
(``KeyboardInterrupt``) returns what was recorded so far, marked ``partial`` in its summary.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hqp_dex.control.resolver import Resolver, TaskEvent
from hqp_dex.control.two_stage import TickInfo
from hqp_dex.exceptions import ModelError, NonFiniteError
from hqp_dex.sim.record import RunRecord, pose_row

FloatArray = NDArray[np.float64]

__all__ = ["Controller", "LoopPlant", "RunSettings", "ScenarioPlant", "run_closed_loop"]


class ContactReadings(Protocol):
    """What the loop records of a plant's contacts (``(N,)`` each)."""

    force_normal: FloatArray
    in_contact: NDArray[np.bool_]
    slipping: NDArray[np.bool_]


class LoopPlant(Protocol):
    """What the loop needs of a plant: :class:`~hqp_dex.sim.plant.Plant` (planar) or
    :class:`~hqp_dex.sim.plant3d.SpatialPlant`."""

    nq: int
    N: int
    t: float

    @property
    def q(self) -> FloatArray: ...

    @property
    def v(self) -> FloatArray: ...

    @property
    def object_pose_row(self) -> FloatArray:
        """The object pose as a row of the ``object_pose`` channel
        (:func:`~hqp_dex.sim.record.pose_row`)."""
        ...

    def contacts(self) -> ContactReadings: ...

    def measure_normal_forces(self) -> FloatArray: ...

    def step(self, tau: FloatArray, dt: float) -> None: ...


class ScenarioPlant(LoopPlant, Protocol):
    """What a scenario's :meth:`~hqp_dex.scenario.base.Scenario.build_plant` returns: a
    :class:`LoopPlant` whose steps can switch backend (``use_backend``; a plant without a
    fused step stays on ``"python"``) and that counts the steps its fused backend left to
    the Python path."""

    backend: str
    fallback_steps: int

    def use_backend(self, backend: str) -> None: ...


class Controller(Protocol):
    """What the loop needs of a controller (:class:`~hqp_dex.control.TwoStageController`)."""

    p_d: FloatArray
    R_d: FloatArray
    resolver: Resolver | None
    events: list[TaskEvent]

    def tick(
        self, q: FloatArray, q_dot: FloatArray, f_measured: FloatArray, dt: float
    ) -> tuple[FloatArray, TickInfo]: ...


@dataclass(frozen=True)
class RunSettings:
    """Duration [s], step [s] and whether to show a progress bar."""

    duration: float
    dt: float
    progress: bool = True
    description: str = "simulating"


def run_closed_loop(plant: LoopPlant, controller: Controller, settings: RunSettings) -> RunRecord:
    """Run the loop and record every tick (channels of :mod:`hqp_dex.sim.record`).

    Ctrl-C (``KeyboardInterrupt``) ends the loop: the record then holds the ticks completed
    so far (the interrupted one is dropped, with its events) and its summary has
    ``partial: true``; an interrupt before the first tick completed is raised again (nothing
    was recorded).

    A tick whose torques are not finite is never applied: the loop stops there, safely, and
    the summary's ``stopped`` says why (so does a plant state that became non-finite); it is
    ``None`` for a run that went to its end.

    Raises:
        ModelError: a duration shorter than one step; a run stopped at its first tick.
    """
    dt = settings.dt
    n = round(settings.duration / dt)
    if n < 1:
        raise ModelError(
            f"the run should last at least one step ({dt:g} s) but got {settings.duration:g} s"
        )
    nq, N = plant.nq, plant.N
    width_pose = plant.object_pose_row.size
    ch: dict[str, NDArray[Any]] = {
        "t": np.zeros(n),
        "q": np.zeros((n, nq)),
        "q_dot": np.zeros((n, nq)),
        "tau": np.zeros((n, nq)),
        "q_d": np.zeros((n, nq)),
        "object_pose": np.zeros((n, width_pose)),
        "object_pose_desired": np.zeros((n, width_pose)),
        "force_normal": np.zeros((n, N)),
        "force_true": np.zeros((n, N)),
        "force_desired": np.zeros((n, N)),
        "in_contact": np.zeros((n, N), dtype=bool),
        "in_grasp": np.zeros((n, N), dtype=bool),
        "slipping": np.zeros((n, N), dtype=bool),
        "friction_demand": np.zeros(n),
        "tick_time": np.zeros(n),
        "first_stage_time": np.zeros(n),
        "plant_time": np.zeros(n),
        "qdot_command": np.zeros((n, nq)),
    }
    resolver = controller.resolver
    schedule = getattr(controller, "schedule", None)
    width = max([16, *(len(x) for x in schedule.names())] if schedule is not None else [16])
    clock = time.perf_counter
    wall0 = clock()
    bar = tqdm(
        total=n, desc=settings.description, unit="tick", disable=not settings.progress, leave=False
    )
    done = 0
    stopped: str | None = None
    try:
        for k in range(n):
            cs = plant.contacts()
            f_meas = plant.measure_normal_forces()
            q, v = plant.q.copy(), plant.v.copy()
            a = clock()
            tau, info = controller.tick(q, v, f_meas, dt)
            b = clock()
            if not np.isfinite(tau).all():  # never applied: the run stops safely here
                bad = ", ".join(str(j) for j in np.flatnonzero(~np.isfinite(tau)))
                stopped = f"non-finite torques (joints {bad}) at t = {plant.t:.4f} s"
                break
            if k == 0:  # shapes of the controller's outputs
                ch["eta_d"] = np.zeros((n, *info.eta_d.shape))
                ch["e_o"] = np.zeros((n, *info.e_o.shape))
                ch["manipulability"] = np.zeros((n, info.manipulability.size))
                ch["phase"] = np.empty(n, dtype=f"<U{width}")
                sup = info.resolver
                if sup is not None and resolver is not None:
                    names = [t.name for t in resolver.tasks]
                    ch["task_names"] = np.array(names)
                    ch["task_sigma"] = np.zeros((n, len(names)))
                    ch["task_rho"] = np.zeros((n, len(names)))
                    ch["task_in_stack"] = np.zeros((n, len(names)), dtype=bool)
                    ch["C_Sigma"] = np.zeros(n)
                    ch["C_Sigma_predicted"] = np.zeros(n)
                    for key in sup.extras:
                        ch[key] = np.full(n, np.nan)
            ch["t"][k] = plant.t
            ch["q"][k] = q
            ch["q_dot"][k] = v
            ch["tau"][k] = tau
            ch["q_d"][k] = info.q_d
            ch["eta_d"][k] = info.eta_d
            ch["object_pose"][k] = plant.object_pose_row
            ch["object_pose_desired"][k] = pose_row(controller.p_d, controller.R_d)
            ch["force_normal"][k] = f_meas
            ch["force_true"][k] = cs.force_normal
            ch["force_desired"][k] = info.force_desired
            ch["in_contact"][k] = cs.in_contact
            ch["in_grasp"][k] = info.in_grasp
            ch["slipping"][k] = cs.slipping
            ch["e_o"][k] = info.e_o
            ch["friction_demand"][k] = info.friction_demand
            ch["manipulability"][k] = info.manipulability
            ch["phase"][k] = info.phase
            ch["qdot_command"][k] = info.qtilde_dot[:nq]
            ch["first_stage_time"][k] = info.first_stage_time
            if info.resolver is not None and "task_sigma" in ch:
                s = info.resolver
                ch["task_sigma"][k] = [float(v[0]) for v in s.sigma]
                ch["task_rho"][k] = s.rho
                ch["task_in_stack"][k] = s.in_stack
                ch["C_Sigma"][k] = s.C
                ch["C_Sigma_predicted"][k] = s.C_predicted
                for key, val in s.extras.items():
                    ch[key][k] = val
            c = clock()
            try:
                plant.step(tau, dt)
            except (
                ModelError,
                NonFiniteError,
            ) as exc:  # the plant state became non-finite: this tick is kept
                stopped = str(exc)
                done = k + 1
                break
            ch["plant_time"][k] = clock() - c
            ch["tick_time"][k] = b - a
            done = k + 1
            bar.update(1)
    except KeyboardInterrupt:
        pass
    finally:
        bar.close()
    wall = clock() - wall0
    partial = done < n and stopped is None
    if done < n:  # keep the completed ticks
        if done == 0:
            if stopped is not None:
                raise ModelError(f"the run stopped at its first tick: {stopped}")
            raise KeyboardInterrupt
        ch = {k_: v_ if k_ == "task_names" else v_[:done] for k_, v_ in ch.items()}
    t_last = float(ch["t"][done - 1]) + 0.5 * dt
    events = [e.as_dict() for e in controller.events if e.t <= t_last]
    ch["event_t"] = np.array([e["t"] for e in events], dtype=float)
    ch["event_kind"] = np.array([e["kind"] for e in events], dtype=str)
    ch["event_task"] = np.array([e["task"] for e in events], dtype=str)
    ch["event_reason"] = np.array([e["reason"] for e in events], dtype=str)
    summary: dict[str, Any] = {
        "wall_time_s": wall,
        "task_events": events,
        "partial": partial,
        "stopped": stopped,
    }
    if resolver is not None:
        summary["resolver"] = resolver.name
        summary[resolver.name] = resolver.statistics()
    return RunRecord(ch, summary)
