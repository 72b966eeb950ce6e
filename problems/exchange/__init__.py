"""The object-exchange case study of section 5: two planar grippers, an irregular object,
the paper's phase 1 (tips 1-2 hold, tips 3-4 approach and slide to a unit frictionless
equilibrium) and, beyond the paper, the handover to tips 3-4.

Modules: :mod:`.schema` (the parameter file's schema), :mod:`.build` (the system),
:mod:`.controllers` (tasks, limits, resolvers, phases, the controller and the plant),
:mod:`.summary` (metrics and success criteria), :mod:`.figures`, :mod:`.describe`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from hqp_dex.problems.exchange import summary as _summary
from hqp_dex.problems.exchange.build import (
    ExchangeSystem,
    build_exchange,
    manipulability_thresholds,
)
from hqp_dex.problems.exchange.controllers import (
    PHASES,
    build_controller,
    build_cost,
    build_hqp_stage,
    build_limits,
    build_plant,
    build_schedule,
    build_supervisor,
    build_tasks,
    controller_config,
    run_duration,
)
from hqp_dex.problems.exchange.describe import describe as _describe
from hqp_dex.problems.exchange.schema import EXCHANGE_FILE, SCHEMA
from hqp_dex.scenario import ControllerChoice, ScenarioData, Table, Verdict, run_scenario
from hqp_dex.scenario.grasp import GraspScenario
from hqp_dex.sim.record import RunRecord

__all__ = [
    "EXCHANGE_FILE",
    "PHASES",
    "SCHEMA",
    "ExchangeScenario",
    "ExchangeSystem",
    "build_controller",
    "build_cost",
    "build_hqp_stage",
    "build_limits",
    "build_plant",
    "build_schedule",
    "build_supervisor",
    "build_tasks",
    "controller_config",
    "load_exchange",
    "run_exchange",
]


@dataclass
class ExchangeScenario(ExchangeSystem, GraspScenario):
    """The exchange as a :class:`~hqp_dex.scenario.Scenario` (registered as ``exchange``)."""

    name: ClassVar[str] = "exchange"
    title: ClassVar[str] = (
        "section 5: two planar grippers exchange an irregular object (tips 1-2 hold, tips 3-4 "
        "slide to equilibrium, then take it over)"
    )
    schema: ClassVar[Table] = SCHEMA
    default_file: ClassVar[Path] = EXCHANGE_FILE

    @classmethod
    def from_data(cls, data: ScenarioData) -> ExchangeScenario:
        return build_exchange(data, cls)

    def controllers(self) -> Mapping[str, ControllerChoice]:
        both = run_duration(self)
        return {
            "projection": ControllerChoice(
                lambda: build_controller(self),
                "the paper's analytical law: eq. (15), the stack of eq. (17), the supervisor "
                "of section 4; both phases of the exchange",
                both,
            ),
            "hqp": ControllerChoice(
                lambda: build_controller(self, resolver="hqp"),
                "the hierarchy of QPs every tick: hard limits, eq. (15), the secondary tasks in "
                "the paper's order, intermediate-value transitions; both phases",
                both,
            ),
            "hqp-rho": ControllerChoice(
                lambda: build_controller(self, resolver="hqp-rho"),
                "the hierarchy of QPs with the paper's rho(t) blending of entering tasks "
                "(baseline)",
                both,
            ),
            "main-task": ControllerChoice(
                lambda: build_controller(self, secondary=False, handover=False),
                "eq. (15) alone (no secondary tasks, no handover): tips 1-2 hold, tips 3-4 come "
                "into contact",
                run_duration(self, handover=False),
            ),
        }

    def derived_channels(self, record: RunRecord) -> dict[str, Any]:
        return _summary.derived_channels(record)

    def metrics(self, record: RunRecord) -> dict[str, Any]:
        return _summary.metrics(self, record)

    def verdict(self, record: RunRecord) -> Verdict:
        handover = record.summary.get("controller") != "main-task"
        return _summary.verdict(self, record, handover=handover)

    def figures(self, record: RunRecord, directory: Path) -> list[Path]:
        from hqp_dex.sim.render import FigureSpec, save_figures

        w_bar = manipulability_thresholds(self.data, len(self.fingers))
        own = "hqp_dex.problems.exchange.figures"  # matplotlib: only where they are drawn
        extra: list[FigureSpec] = [
            ("manipulability.png", f"{own}:plot_manipulability", (record, w_bar))
        ]
        if "task_names" in record:
            extra.append(("residuals.png", f"{own}:plot_residuals", (record,)))
        return save_figures(record, self.robot, self.surface, directory, extra)

    def describe(self) -> str:
        return _describe(self, self.name)


def load_exchange(
    path: str | Path | None = None, *, overrides: Mapping[str, Any] | None = None
) -> ExchangeScenario:
    """Read, validate and build the exchange (default: the shipped file; a variant such as
    ``problems/exchange-stress-joints.toml`` extends it), with ``overrides`` (dotted path ->
    value as written in the file).

    Raises:
        ScenarioError: an invalid field (named in the message).
    """
    sc = ExchangeScenario.load(path, overrides=overrides)
    assert isinstance(sc, ExchangeScenario)
    return sc


def run_exchange(
    sc: ExchangeScenario | None = None,
    *,
    controller: str = "projection",
    out: str | Path | None = None,
    duration: float | None = None,
    seed: int | None = None,
    progress: bool = True,
    figures: bool = True,
    backend: str | None = None,
) -> RunRecord:
    """Simulate the exchange in closed loop (:func:`hqp_dex.scenario.run_scenario`; ``backend``
    as there: ``c``, ``vm``, ``python`` or the default)."""
    return run_scenario(
        load_exchange() if sc is None else sc,
        controller=controller,
        out=out,
        duration=duration,
        seed=seed,
        progress=progress,
        figures=figures,
        backend=backend,
    )
