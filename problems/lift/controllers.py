"""The lift scenario's controllers: the desired object motion (lift and turn), the slide of
one contact point (its only secondary task), the limits, the paper's supervisor or the HQP
first stage, the two-stage controller and the plant."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints import Limit
from hqp_dex.control import TwoStageController
from hqp_dex.control.hqp_stage import HQPStage, HQPStageConfig
from hqp_dex.control.resolver import Resolver
from hqp_dex.control.schedule import PhaseSchedule
from hqp_dex.control.supervisor import Supervisor
from hqp_dex.exceptions import UnknownNameError
from hqp_dex.problems.lift.build import LiftSystem
from hqp_dex.problems.lift.tasks import SlideTo
from hqp_dex.scenario.grasp import (
    controller_config,
    grasp_controller,
    grasp_limits,
    supervisor_config,
)
from hqp_dex.spaces import PLANAR
from hqp_dex.tasks import Task

FloatArray = NDArray[np.float64]

__all__ = [
    "LiftAndTurn",
    "build_controller",
    "build_limits",
    "build_tasks",
    "phase_name",
]


def phase_name() -> str:
    """The lift's one phase (the controller's HOLD: the holders carry the object along the
    motion while the third tip joins and slides)."""
    return "lift"


class LiftAndTurn:
    """The desired object motion: from the initial pose, a translation ``lift`` and a
    rotation ``rotation`` between ``start`` and ``end`` along a quintic profile (zero velocity
    and acceleration at both ends), an :class:`~hqp_dex.control.schedule.ObjectTrajectory`.

    Args:
        p0: Initial position [m] ``(2,)``.
        phi0: Initial angle [rad].
        lift: Translation [m] ``(2,)``.
        rotation: Rotation [rad].
        start, end: The motion's time span [s].
    """

    def __init__(
        self,
        p0: FloatArray,
        phi0: float,
        lift: FloatArray,
        rotation: float,
        start: float,
        end: float,
    ) -> None:
        self.p0 = np.asarray(p0, dtype=np.float64).copy()
        self.phi0 = float(phi0)
        self.lift = np.asarray(lift, dtype=np.float64).copy()
        self.rotation = float(rotation)
        self.start, self.end = float(start), float(end)

    def profile(self, t: float) -> tuple[float, float]:
        """``s(t)`` in ``[0, 1]`` and ``ds/dt`` [1/s]."""
        T = self.end - self.start
        x = min(max((t - self.start) / T, 0.0), 1.0)
        s = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
        ds = 30.0 * x * x * (1.0 - x) ** 2 / T
        return s, ds

    def __call__(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        s, ds = self.profile(t)
        p = self.p0 + s * self.lift
        R = PLANAR.rotation(np.array([self.phi0 + s * self.rotation]))
        v = np.array([ds * self.lift[0], ds * self.lift[1], ds * self.rotation])
        return p, R, v

    def final_pose(self) -> tuple[float, float, float]:
        """``(x, y, phi)`` at the end of the motion."""
        p = self.p0 + self.lift
        return float(p[0]), float(p[1]), self.phi0 + self.rotation


def trajectory(sc: LiftSystem) -> LiftAndTurn:
    """The scenario's object motion (``[motion]``)."""
    m = sc.data.values["motion"]
    phi0 = math.atan2(sc.object_rotation[1, 0], sc.object_rotation[0, 0])
    return LiftAndTurn(
        sc.object_position, phi0, m["lift"], float(m["rotation"]), m["start"], m["end"]
    )


def build_tasks(sc: LiftSystem) -> list[Task]:
    """The secondary tasks: the slide of one contact point (``[slide]``)."""
    s = sc.data.values["slide"]
    return [
        SlideTo(int(s["finger"]) - 1, float(s["target"]), gain=s["gain"], max_rate=s["max_rate"])
    ]


def build_limits(sc: LiftSystem) -> list[Limit]:
    """Velocity bounds, the safe joint range (eq. 33), finger distances (eqs. 34-35) and the
    chart domains (:func:`~hqp_dex.scenario.grasp.grasp_limits` over ``[limits]``)."""
    v = sc.data.values["limits"]
    lo, hi = v["safe_joint_range"]
    return grasp_limits(v, v, lo, hi, sc.robot.finger_frames)


def _resolver(sc: LiftSystem, kind: str) -> Resolver:
    step = float(sc.data.values["simulation"]["step"])
    s = sc.data.values["supervisor"]
    if kind == "projection":
        cfg = supervisor_config(s, step)
        return Supervisor(build_tasks(sc), build_limits(sc), cfg, sc.robot)
    if kind == "hqp":
        h = sc.data.values["hqp"]
        hcfg = HQPStageConfig(
            period=step,
            transition=h["transition"],
            mu=float(s["mu"]),
            solver=h["solver"],
            strategy=h["strategy"],
        )
        return HQPStage(build_tasks(sc), build_limits(sc), hcfg, sc.robot)
    raise UnknownNameError("resolver", kind, ("projection", "hqp"))


def build_controller(sc: LiftSystem, resolver: str = "projection") -> TwoStageController:
    """The two-stage controller with the ``resolver`` of its secondary task (``"projection"``:
    the paper's law and supervisor; ``"hqp"``: the hierarchy of QPs), reset to the initial
    state."""
    return grasp_controller(
        sc,
        controller_config(sc.data.values["controller"], sc.data.source),
        _resolver(sc, resolver),
        schedule=PhaseSchedule.hold(phase_name()),
        trajectory=trajectory(sc),
    )
