"""Faults injected into a closed-loop run (``hqp-dex study ... --faults``).

Each sample of a study with faults gets one fault, its kind in turn over :data:`FAULT_KINDS`
(sample ``k`` has kind ``k mod 6``), its time and tip drawn from the sample's own stream:

- ``sensor_stuck``: a tip's force sensor repeats its last reading for 50 ms;
- ``sensor_zero``: it reads 0 N for 50 ms;
- ``bias_step``: its bias steps by +0.5 N for the rest of the run;
- ``friction_drop``: the Coulomb coefficient of one holding tip halves for the rest of the run;
- ``solver_failure``: the first stage's resolver fails on one tick (the controller then uses
  eq. 15 alone on that tick);
- ``sensor_nan``: a tip's reading is NaN on one tick (the controller holds the last valid one).

The injector wraps the plant's sensor and the controller's resolver of one run (instance
attributes, nothing global); each fault is an event of the run (kind ``"fault"``, in the
record's events). What the controller does about it is its own: it never lets a non-finite
reading through, falls back on eq. (15) when a resolver fails, and the loop never applies a
non-finite torque (:func:`hqp_dex.sim.runner.run_closed_loop`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np

from hqp_dex.control.resolver import TaskEvent
from hqp_dex.exceptions import SolverError, UnknownNameError

__all__ = ["FAULT_KINDS", "Fault", "FaultInjector", "draw_fault"]

#: The kinds of fault a study draws from, in turn (see :func:`draw_fault`).
FAULT_KINDS = (
    "sensor_stuck",
    "sensor_zero",
    "bias_step",
    "friction_drop",
    "solver_failure",
    "sensor_nan",
)
SENSOR_FAULT_TIME = 0.05  # [s] a stuck or zero sensor lasts this long
BIAS_STEP = 0.5  # [N]
FRICTION_DROP = 0.5  # the remaining fraction of the Coulomb coefficient


@dataclass(frozen=True)
class Fault:
    """One fault of a run.

    Attributes:
        kind: One of :data:`FAULT_KINDS`.
        t: When it starts [s].
        tip: Which tip (index; for ``friction_drop`` an index into the tips holding at ``t``).
    """

    kind: str
    t: float
    tip: int

    def describe(self, tip: int | None = None) -> str:
        """One line for the run's events."""
        n = f"f{(self.tip if tip is None else tip) + 1}"
        return {
            "sensor_stuck": f"{n} force sensor stuck for {SENSOR_FAULT_TIME * 1e3:.0f} ms",
            "sensor_zero": f"{n} force sensor reads 0 N for {SENSOR_FAULT_TIME * 1e3:.0f} ms",
            "bias_step": f"{n} force sensor bias steps by {BIAS_STEP:+g} N",
            "friction_drop": f"{n} friction coefficient drops to {FRICTION_DROP:g}x",
            "solver_failure": "the first stage's resolver fails on this tick",
            "sensor_nan": f"{n} force sensor reads NaN on this tick",
        }[self.kind]


def draw_fault(seed: int, sample_id: int, n_tips: int, window: tuple[float, float]) -> Fault:
    """The fault of sample ``sample_id`` (kind by turn, time in ``window`` [s], a tip)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, sample_id, 7919]))
    kind = FAULT_KINDS[sample_id % len(FAULT_KINDS)]
    t = float(rng.uniform(*window))
    return Fault(kind, t, int(rng.integers(n_tips)))


class FaultInjector:
    """Injects one :class:`Fault` into a plant and a controller (call :meth:`attach` once,
    before the first tick).

    Attributes:
        fired: Whether the fault has started.
    """

    def __init__(self, fault: Fault) -> None:
        if fault.kind not in FAULT_KINDS:
            raise UnknownNameError("fault", fault.kind, FAULT_KINDS)
        self.fault = fault
        self.fired = False
        self._held: np.ndarray | None = None

    def attach(self, plant: Any, controller: Any) -> None:
        """Wrap ``plant.measure_normal_forces`` and ``controller.resolver.step``."""
        f = self.fault
        measure = plant.measure_normal_forces
        end = f.t + SENSOR_FAULT_TIME
        eps = 1e-9

        def event(t: float, tip: int | None = None) -> None:
            controller.events.append(TaskEvent(t, "fault", "fault", f.describe(tip)))
            self.fired = True

        def faulty_measure() -> np.ndarray:
            y = measure()
            t = plant.t
            if t < f.t - eps:
                self._held = y
                return y
            first = not self.fired
            if f.kind == "sensor_stuck" and t < end - eps:
                if first:
                    event(t)
                y = y.copy()
                if self._held is not None:  # the last reading before the fault
                    y[f.tip] = self._held[f.tip]
            elif f.kind == "sensor_zero" and t < end - eps:
                if first:
                    event(t)
                y = y.copy()
                y[f.tip] = 0.0
            elif f.kind == "bias_step":
                if first:
                    event(t)
                y = y.copy()
                y[f.tip] += BIAS_STEP
            elif f.kind == "sensor_nan" and first:
                event(t)
                y = y.copy()
                y[f.tip] = np.nan
            elif f.kind == "friction_drop" and first:
                holders = [i for i in controller.holders if plant.tips[i].frictional]
                if holders:
                    i = holders[f.tip % len(holders)]
                    tips = list(plant.tips)
                    tips[i] = dataclasses.replace(
                        tips[i], friction=FRICTION_DROP * tips[i].friction
                    )
                    plant.tips = tuple(tips)
                    event(t, i)
            return y

        plant.measure_normal_forces = faulty_measure
        resolver = getattr(controller, "resolver", None)
        if f.kind == "solver_failure" and resolver is not None:
            step = resolver.step

            def faulty_step(t: float, *args: Any, **kwargs: Any) -> Any:
                if not self.fired and t >= f.t - eps:
                    event(t)
                    raise SolverError("fault injection", "the resolver failed on this tick")
                return step(t, *args, **kwargs)

            resolver.step = faulty_step
