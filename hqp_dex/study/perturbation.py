"""The perturbation model of a study: which parameters of a scenario are drawn, in what
ranges, and how a draw becomes the plant's scenario (the truth) and the controller's (its
model).

A study runs every sample twice over: the **plant** is built from the scenario with the drawn
values (object mass and inertia, friction, pads, link lengths and masses, the object's
initial pose, the force sensors), the **controller** from the nominal scenario, so that it
acts on its own model and not on the plant's (a model error is a difference between the two).

A model is a TOML file, one table per factor, e.g.::

    [object_mass]            # a factor of the catalogue below
    range = [0.8, 1.2]       # drawn uniformly in [low, high]: here a scale of the nominal
    [sensor_noise]
    range = ["0 N", "0.1 N"] # a value with its unit
    [sensor_delay]
    probability = 0.5        # a one-tick delay in half of the samples

A factor absent from the file keeps its default (:data:`DEFAULT_MODEL`); ``range = [1, 1]``
(a scale) or ``[0, 0]`` (an offset or value) turns one off, and ``--no-defaults`` starts from
no factor at all. Sample ``k`` of seed ``s`` draws each factor from its own stream
``SeedSequence([s, k, index of the factor])``: a sample's draw is reproducible from
``(seed, k)`` alone and a factor's value does not depend on which other factors the model has.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hqp_dex.exceptions import HqpDexError
from hqp_dex.scenario.units import DIMENSIONS, UnitError, parse_quantity

__all__ = [
    "CATALOGUE",
    "DEFAULT_MODEL",
    "FactorSpec",
    "PerturbationError",
    "PerturbationModel",
    "Sample",
]

Kind = Literal["scale", "offset", "value", "probability"]


class PerturbationError(HqpDexError, ValueError):
    """A perturbation model that cannot be used (the message names the factor and the file)."""


@dataclass(frozen=True)
class FactorSpec:
    """A factor of the catalogue.

    Attributes:
        name: Its key in a model file.
        kind: ``"scale"`` (the nominal value times the draw), ``"offset"`` (the nominal plus
            the draw, in the factor's unit), ``"value"`` (the draw replaces the nominal) or
            ``"probability"`` (a Bernoulli draw).
        field: The scenario field it sets (dotted path).
        dimension: Dimension of its values (:data:`hqp_dex.scenario.units.DIMENSIONS`).
        unit: SI unit in which its values are written into the scenario.
        side: ``"plant"`` (the truth only; the controller keeps the nominal value) or
            ``"sensor"`` (the plant's force sensors).
        description: One line for the report.
    """

    name: str
    kind: Kind
    field: str
    dimension: str
    unit: str
    side: Literal["plant", "sensor"]
    description: str


CATALOGUE: tuple[FactorSpec, ...] = (
    FactorSpec("sensor_noise", "value", "plant.sensor_noise", "force", "N", "sensor",
               "std of the force sensors' Gaussian noise [N]"),
    FactorSpec("sensor_bias", "value", "plant.sensor_bias", "force", "N", "sensor",
               "offset of the force sensors [N]"),
    FactorSpec("sensor_delay", "probability", "plant.sensor_delay", "dimensionless", "", "sensor",
               "a delay of one tick in the force sensors"),
    FactorSpec("object_mass", "scale", "object.mass", "dimensionless", "kg", "plant",
               "object mass, times the nominal"),
    FactorSpec("object_inertia", "scale", "object.inertia", "dimensionless", "kg m^2", "plant",
               "object inertia, times the nominal"),
    FactorSpec("friction", "scale", "plant.friction", "dimensionless", "", "plant",
               "Coulomb coefficients of every tip, times the nominal"),
    FactorSpec("pad_stiffness", "scale", "pads.stiffness", "dimensionless", "N/m", "plant",
               "pad stiffness k, times the nominal (the controller plans with the nominal)"),
    FactorSpec("pad_damping", "scale", "pads.damping", "dimensionless", "N s/m", "plant",
               "pad damping d, times the nominal"),
    FactorSpec("link_length", "scale", "robot.link_length", "dimensionless", "m", "plant",
               "link lengths of the plant's robot, times the controller's"),
    FactorSpec("link_mass", "scale", "robot.link_mass", "dimensionless", "kg", "plant",
               "link masses of the plant's robot, times the controller's"),
    FactorSpec("object_x", "offset", "object.position", "length", "m", "plant",
               "initial object position offset along x [m]"),
    FactorSpec("object_y", "offset", "object.position", "length", "m", "plant",
               "initial object position offset along y [m]"),
    FactorSpec("object_angle", "offset", "object.angle", "angle", "rad", "plant",
               "initial object orientation offset [rad]"),
)  # fmt: skip
"""Every factor a model may draw (its index in this tuple seeds its stream; append only)."""

_BY_NAME = {f.name: f for f in CATALOGUE}
_NOISE_STREAM = 1013  # the sensor noise's stream (fixed: the catalogue may grow)

DEFAULT_MODEL: dict[str, dict[str, Any]] = {
    # force sensors: a noisy, slightly biased sensor, one tick late in half of the samples
    "sensor_noise": {"range": ["0 N", "0.1 N"]},
    "sensor_bias": {"range": ["-0.05 N", "0.05 N"]},
    "sensor_delay": {"probability": 0.5},
    # the object as weighed and modelled: mass within 10 %, inertia within 20 %
    "object_mass": {"range": [0.9, 1.1]},
    "object_inertia": {"range": [0.8, 1.2]},
    # contact physics the controller can only assume: friction and pads within 30 %, the
    # pads' damping from half to twice the paper's
    "friction": {"range": [0.7, 1.3]},
    "pad_stiffness": {"range": [0.7, 1.3]},
    "pad_damping": {"range": [0.5, 2.0]},
    # the robot's model: calibrated link lengths (0.02 %: 0.16 mm per 0.8 m link), link
    # masses within 20 %
    "link_length": {"range": [0.9998, 1.0002]},
    "link_mass": {"range": [0.8, 1.2]},
    # where the object sits in the grasp at the start
    "object_x": {"range": ["-0.5 mm", "0.5 mm"]},
    "object_y": {"range": ["-0.5 mm", "0.5 mm"]},
    "object_angle": {"range": ["-0.2 deg", "0.2 deg"]},
}
"""The default perturbation model of ``hqp-dex study`` (the README says what each range covers)."""


@dataclass(frozen=True)
class Sample:
    """One draw of a model.

    Attributes:
        sample_id: Its index in the study.
        values: The drawn value of every factor of the model (SI; a scale is a ratio; a
            probability factor 0 or 1).
        noise_seed: Seed of the plant's sensor noise.
    """

    sample_id: int
    values: dict[str, float]
    noise_seed: int


@dataclass(frozen=True)
class _Factor:
    spec: FactorSpec
    low: float
    high: float  # a probability factor: low = high = p


class PerturbationModel:
    """The factors a study draws and their ranges.

    Args:
        factors: Factor name -> its table (``range = [low, high]``, or ``probability = p``
            for ``sensor_delay``); values with a unit where the factor has a dimension.
        source: Where the factors come from (for messages).

    Raises:
        PerturbationError: an unknown factor or key, a range that is not two finite values
            with low <= high, a negative scale or noise, a probability outside [0, 1].
    """

    def __init__(self, factors: Mapping[str, Mapping[str, Any]], source: str = "") -> None:
        self.source = source
        self._factors: list[_Factor] = []
        for name, table in factors.items():
            self._factors.append(self._read(name, table))
        order = {f.name: k for k, f in enumerate(CATALOGUE)}
        self._factors.sort(key=lambda f: order[f.spec.name])

    @classmethod
    def default(cls) -> PerturbationModel:
        """The default model (:data:`DEFAULT_MODEL`)."""
        return cls(DEFAULT_MODEL, "the default perturbation model")

    @classmethod
    def load(cls, path: str | Path | None, *, defaults: bool = True) -> PerturbationModel:
        """A model file's factors over the defaults (``defaults=False``: the file's alone).

        Raises:
            PerturbationError: a missing or unreadable file, or an invalid factor.
        """
        if path is None:
            return cls.default() if defaults else cls({}, "no factors")
        p = Path(path)
        try:
            raw = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise PerturbationError(f"perturbation model: no such file {str(p)!r}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise PerturbationError(f"perturbation model {str(p)!r}: {exc}") from None
        except tomllib.TOMLDecodeError as exc:
            raise PerturbationError(
                f"perturbation model {str(p)!r}: invalid TOML ({exc})"
            ) from None
        for name, table in raw.items():
            if not isinstance(table, dict):
                raise PerturbationError(
                    f"perturbation model {str(p)!r}: {name!r} should be a table "
                    f"([{name}] with range = ...) but got {table!r}"
                )
        merged = {**DEFAULT_MODEL, **raw} if defaults else raw
        return cls(merged, str(p))

    # ------------------------------------------------------------------ reading

    def _where(self, name: str) -> str:
        return f"perturbation factor {name!r}" + (f" in {self.source}" if self.source else "")

    def _read(self, name: str, table: Mapping[str, Any]) -> _Factor:
        spec = _BY_NAME.get(name)
        if spec is None:
            raise PerturbationError(
                f"{self._where(name)}: unknown factor; expected one of {sorted(_BY_NAME)}"
            )
        key = "probability" if spec.kind == "probability" else "range"
        extra = sorted(set(table) - {key})
        if extra or key not in table:
            raise PerturbationError(
                f"{self._where(name)}: expected exactly the key {key!r} but got {sorted(table)}"
            )
        if spec.kind == "probability":
            p = table[key]
            if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
                raise PerturbationError(
                    f"{self._where(name)}: expected a probability in [0, 1] but got {p!r}"
                )
            return _Factor(spec, float(p), float(p))
        r = table[key]
        if not isinstance(r, list) or len(r) != 2:
            raise PerturbationError(
                f"{self._where(name)}: expected range = [low, high] but got {r!r}"
            )
        try:
            low, high = (float(parse_quantity(v, spec.dimension)) for v in r)
        except (UnitError, TypeError, ValueError) as exc:
            unit = next(iter(DIMENSIONS[spec.dimension]))
            hint = f"values with a unit such as {unit!r}" if unit else "plain numbers (a scale)"
            raise PerturbationError(f"{self._where(name)}: {exc}; expected {hint}") from None
        if not (math.isfinite(low) and math.isfinite(high)) or low > high:
            raise PerturbationError(
                f"{self._where(name)}: expected finite low <= high but got {r!r}"
            )
        negative = (spec.kind == "scale" or name == "sensor_noise") and low < 0.0
        if negative:
            what = "a scale" if spec.kind == "scale" else "a noise std"
            raise PerturbationError(
                f"{self._where(name)}: {what} cannot be negative, got the range {r!r}"
            )
        if spec.kind == "scale" and low == 0.0 and name in ("object_mass", "pad_stiffness"):
            raise PerturbationError(f"{self._where(name)}: expected a positive scale, got {r!r}")
        return _Factor(spec, low, high)

    # ------------------------------------------------------------------ use

    @property
    def names(self) -> tuple[str, ...]:
        """The model's factors, in catalogue order."""
        return tuple(f.spec.name for f in self._factors)

    def spec(self, name: str) -> FactorSpec:
        """The catalogue entry of a factor."""
        return _BY_NAME[name]

    def ranges(self) -> dict[str, tuple[float, float]]:
        """``name -> (low, high)`` in SI (a probability factor: ``(p, p)``)."""
        return {f.spec.name: (f.low, f.high) for f in self._factors}

    def as_dict(self) -> dict[str, dict[str, Any]]:
        """The model as a TOML-able mapping in SI (the study's ``study.json``)."""
        out: dict[str, dict[str, Any]] = {}
        for f in self._factors:
            unit = f.spec.unit if f.spec.kind != "scale" else ""
            if f.spec.kind == "probability":
                out[f.spec.name] = {"probability": f.low}
            elif unit:
                out[f.spec.name] = {"range": [f"{f.low!r} {unit}", f"{f.high!r} {unit}"]}
            else:
                out[f.spec.name] = {"range": [f.low, f.high]}
        return out

    def draw(self, seed: int, sample_id: int) -> Sample:
        """Sample ``sample_id`` of the study seeded ``seed`` (reproducible from both)."""
        values: dict[str, float] = {}
        index = {f.name: k for k, f in enumerate(CATALOGUE)}
        for f in self._factors:
            rng = np.random.default_rng(
                np.random.SeedSequence([seed, sample_id, index[f.spec.name]])
            )
            if f.spec.kind == "probability":
                values[f.spec.name] = float(rng.random() < f.low)
            else:
                values[f.spec.name] = float(rng.uniform(f.low, f.high))
        noise = np.random.SeedSequence([seed, sample_id, _NOISE_STREAM])
        return Sample(sample_id, values, int(noise.generate_state(1)[0]))

    def overrides(self, sample: Sample, nominal: Mapping[str, Any]) -> dict[str, Any]:
        """The plant's scenario overrides of a sample (dotted path -> value as in a file).

        Args:
            sample: The draw.
            nominal: The nominal scenario's validated values (SI), ``ScenarioData.values``.
        """
        out: dict[str, Any] = {}
        pos_offset = np.zeros(2)
        for name, x in sample.values.items():
            spec = _BY_NAME[name]
            table, key = spec.field.split(".")
            base = nominal[table][key]
            if name in ("object_x", "object_y"):
                pos_offset[0 if name == "object_x" else 1] = x
                continue
            if spec.kind == "probability":
                out[spec.field] = int(x)
            elif spec.kind == "value":
                out[spec.field] = f"{x!r} {spec.unit}"
            elif spec.kind == "offset":
                out[spec.field] = f"{float(base) + x!r} {spec.unit}"
            elif name == "friction":
                out[spec.field] = [float(v) * x for v in np.asarray(base).ravel()]
            else:
                out[spec.field] = f"{float(base) * x!r} {spec.unit}"
        if "object_x" in sample.values or "object_y" in sample.values:
            p = np.asarray(nominal["object"]["position"], dtype=float) + pos_offset
            out["object.position"] = f"[{float(p[0])!r}, {float(p[1])!r}] m"
        return out
