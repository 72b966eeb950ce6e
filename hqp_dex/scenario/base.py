"""The scenario protocol: what a scenario gives the toolkit.

A scenario is a plug-in (:class:`Scenario`): its validated TOML schema and shipped parameter
file, the system it builds (robot models, surfaces, the plant), the controllers it offers
(tasks, limits, phase schedule, object trajectory, resolver), its metrics, success criteria
and figures, and the text of ``hqp-dex describe``. The generic parts of the toolkit (the
two-stage controller, the loop, the recorder, the CLI) use nothing else and hold no
scenario's name; :mod:`hqp_dex.scenario.registry` finds scenarios by name.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from hqp_dex.scenario.schema import ScenarioData, Table

if TYPE_CHECKING:  # the plant and the controller are built by the scenarios, not here
    from hqp_dex.control.two_stage import TwoStageController
    from hqp_dex.sim.record import RunRecord
    from hqp_dex.sim.runner import ScenarioPlant

__all__ = ["ControllerChoice", "Scenario", "Verdict"]


@dataclass(frozen=True)
class ControllerChoice:
    """A controller a scenario offers.

    Attributes:
        build: Builds the controller, reset to the scenario's initial state.
        description: One line for the CLI's help and ``hqp-dex list``.
        duration: Default simulated time with this controller [s].
    """

    build: Callable[[], TwoStageController]
    description: str
    duration: float


@dataclass(frozen=True)
class Verdict:
    """Whether a run met its scenario's success criteria.

    Attributes:
        success: All criteria met.
        failures: One sentence per criterion not met (e.g. "tip 4 never joined the grasp").
    """

    success: bool
    failures: tuple[str, ...] = ()

    @classmethod
    def of(cls, failures: list[str]) -> Verdict:
        return cls(not failures, tuple(failures))

    def line(self) -> str:
        """The one-line verdict the CLI prints."""
        if self.success:
            return "verdict: success"
        return "verdict: FAILED: " + "; ".join(self.failures)


@dataclass
class Scenario(ABC):
    """A scenario: the parameters of one kind of manipulation and what they build.

    Subclasses set the class attributes and implement the abstract methods; their
    constructor takes the validated :class:`~hqp_dex.scenario.ScenarioData` (see
    :meth:`load`). Register one with :func:`hqp_dex.scenario.registry.register` or an entry
    point of the group ``hqp_dex.scenarios``.

    Class attributes:
        name: The registry name (``hqp-dex run NAME``).
        title: One line for ``hqp-dex list``.
        schema: The TOML schema of its parameter files.
        default_file: The parameter file shipped with it.
        default_controller: The controller ``hqp-dex run`` uses by default.
    """

    name: ClassVar[str]
    title: ClassVar[str]
    schema: ClassVar[Table]
    default_file: ClassVar[Path]
    default_controller: ClassVar[str] = "projection"

    data: ScenarioData = field(repr=False)

    @classmethod
    def load(
        cls, path: str | Path | None = None, *, overrides: Mapping[str, Any] | None = None
    ) -> Scenario:
        """Read, validate and build the scenario from ``path`` (default: its shipped file),
        with ``overrides`` (dotted path -> value as written in the file) applied before
        validation (:func:`~hqp_dex.scenario.load_toml`).

        Raises:
            ScenarioError: an invalid or inconsistent field (named in the message).
        """
        from hqp_dex.scenario import load_toml

        file = cls.default_file if path is None else path
        return cls.from_data(load_toml(file, cls.schema, overrides=overrides))

    @classmethod
    @abstractmethod
    def from_data(cls, data: ScenarioData) -> Scenario:
        """Build the scenario from validated data (cross-field checks here)."""

    # ------------------------------------------------------------------ running

    @property
    @abstractmethod
    def step(self) -> float:
        """The control period and plant step [s]."""

    @property
    @abstractmethod
    def seed(self) -> int:
        """The default sensor-noise seed."""

    @abstractmethod
    def controllers(self) -> Mapping[str, ControllerChoice]:
        """The controllers the scenario offers, by name."""

    @abstractmethod
    def build_plant(self, *, seed: int | None = None) -> ScenarioPlant:
        """The plant, reset to the initial state (``seed``: the sensor noise's)."""

    # ------------------------------------------------------------------ results

    def derived_channels(self, record: RunRecord) -> dict[str, Any]:
        """Channels of the scenario's own computed from the recorded ones (e.g. a task's
        value under its own name), added to the record (default: none)."""
        return {}

    def metrics(self, record: RunRecord) -> dict[str, Any]:
        """The scenario's own summary keys of a run (default: none)."""
        return {}

    @abstractmethod
    def verdict(self, record: RunRecord) -> Verdict:
        """The run against the scenario's success criteria (``record.summary`` holds the
        generic and the scenario's metrics)."""

    def figures(self, record: RunRecord, directory: Path) -> list[Path]:
        """Write the scenario's figures of a run into ``directory``; their paths (default:
        none)."""
        return []

    #: Whether :meth:`animate` draws an animation (``hqp-dex run --animate``).
    animates: ClassVar[bool] = False

    def animate(self, record: RunRecord, path: Path) -> Path:
        """Write an animation of a run to ``path`` (``.gif`` or ``.mp4``) and return it.

        Raises:
            ModelError: a scenario that draws none (:attr:`animates` false).
        """
        from hqp_dex.exceptions import ModelError

        raise ModelError(f"scenario {self.name!r} draws no animation of its runs")

    @abstractmethod
    def describe(self) -> str:
        """The text of ``hqp-dex describe``: the model, the DOF counts, the parameters."""
