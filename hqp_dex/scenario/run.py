"""Run a scenario in closed loop: the one path of ``hqp-dex run`` and of the studies.

:func:`run_scenario` builds the scenario's plant and the chosen controller, runs the loop
(:func:`hqp_dex.sim.runner.run_closed_loop`), adds the scenario's derived channels, the
generic metrics (:mod:`hqp_dex.sim.metrics`), the scenario's metrics and its verdict
(``success``, ``failures``) to the summary, and writes the outputs.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from hqp_dex.exceptions import UnknownNameError
from hqp_dex.scenario.base import Scenario
from hqp_dex.sim.record import RunRecord

if TYPE_CHECKING:
    from hqp_dex.control.two_stage import TwoStageController
    from hqp_dex.sim.runner import ScenarioPlant

__all__ = ["run_scenario"]


def run_scenario(
    scenario: Scenario,
    *,
    controller: str | None = None,
    out: str | Path | None = None,
    duration: float | None = None,
    seed: int | None = None,
    progress: bool = True,
    figures: bool = True,
    prepare: Callable[[TwoStageController], None] | None = None,
    plant: ScenarioPlant | None = None,
    backend: str | None = None,
) -> RunRecord:
    """Simulate ``scenario`` with ``controller`` and (optionally) write its outputs.

    Args:
        scenario: The scenario.
        controller: One of ``scenario.controllers()`` (default: the scenario's default).
        out: Output directory for ``run.npz``, ``summary.json`` (strict JSON) and the figures.
        duration: Simulated time [s] (default: the controller's).
        seed: Sensor-noise seed (default: the scenario's).
        progress: Show a progress bar.
        figures: Write the figures (with ``out``).
        prepare: Called with the controller once it is built, before the first tick (e.g. to
            attach a :class:`hqp_dex.bench.HierarchyRecorder`).
        plant: The plant to control instead of ``scenario.build_plant(seed)`` (a study's
            plant built from the perturbed scenario while the controller keeps the nominal
            model: :mod:`hqp_dex.study`), with the backend its caller chose
            (:meth:`~hqp_dex.sim.plant.Plant.use_backend`; ``backend`` is then the controller's).
        backend: How the plant's steps and the second stage are evaluated: ``"c"``
            (compiled, cached), ``"vm"`` (CasADi's virtual machine), ``"python"`` (the
            Pinocchio/numpy reference), or ``None`` for ``"c"`` where a C compiler is found,
            else ``"vm"`` (the summary's ``backend_notice`` says so). ``summary["backend"]``
            (the plant's) and ``summary["controller_backend"]`` are the ones that ran.

    Returns:
        The record; ``record.summary`` has the metrics, ``success`` and ``failures``, and
        ``partial`` (the run was interrupted by Ctrl-C: what was recorded so far).

    Raises:
        UnknownNameError: an unknown controller or backend name.
        CompileError: ``backend="c"`` without a working C compiler.
    """
    from hqp_dex.codegen.backend import resolve_backend
    from hqp_dex.sim.metrics import summarise
    from hqp_dex.sim.runner import RunSettings, run_closed_loop

    name = scenario.default_controller if controller is None else controller
    choices = scenario.controllers()
    if name not in choices:
        raise UnknownNameError("controller", name, choices)
    choice = choices[name]
    T = choice.duration if duration is None else float(duration)
    backend, notice = resolve_backend(backend)
    if plant is None:
        plant = scenario.build_plant(seed=seed)
        plant.use_backend(backend)
    ctrl = choice.build()
    if hasattr(ctrl, "use_backend"):
        ctrl.use_backend(backend)
    if prepare is not None:
        prepare(ctrl)
    record = run_closed_loop(
        plant,
        ctrl,
        RunSettings(T, scenario.step, progress=progress, description=f"{scenario.name} ({name})"),
    )
    record.channels.update(scenario.derived_channels(record))
    record.summary = summarise(
        record, controller=name, scenario=scenario.name, dt=scenario.step, holding=ctrl.holding
    )
    record.summary["seed"] = int(scenario.seed if seed is None else seed)
    record.summary["backend"] = plant.backend
    record.summary["controller_backend"] = getattr(ctrl, "backend", "python")
    record.summary["plant_fallback_steps"] = plant.fallback_steps
    if notice is not None:
        record.summary["backend_notice"] = notice
    record.summary.update(scenario.metrics(record))
    verdict = scenario.verdict(record)
    record.summary["success"] = verdict.success
    record.summary["failures"] = list(verdict.failures)
    record.summary["verdict"] = verdict.line()
    if out is not None:
        record.save(out)
        if figures and record["t"].size > 1:
            scenario.figures(record, Path(out))
    return record
