"""Declarative schemas for scenario files, validated on load.

A scenario file is TOML. Its schema is a tree of :class:`Table` objects whose leaves are
:class:`Quantity` (a number or array with a physical dimension, converted to SI), :class:`Text`
and :class:`Choice` fields, and :class:`TableList` (arrays of tables). Validation reports the
first problem as a :class:`~hqp_dex.exceptions.ScenarioError` naming the field by its dotted
path (``robot.grippers[1].base_position``): an unknown key, a missing field, a wrong unit, a
wrong shape or an impossible value.

Any value (quantity, text or choice) may also be written as a table
``{ value = "5e4 N/m", source = "paper, 5.2" }``; the ``source`` is kept as the provenance
of the value (values taken from the paper say so).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hqp_dex.exceptions import ScenarioError
from hqp_dex.scenario.units import DIMENSIONS, UnitError, parse_quantity

__all__ = [
    "REQUIRED",
    "Choice",
    "Quantity",
    "ScenarioData",
    "Table",
    "TableList",
    "Text",
    "validate",
]


class _Required:
    def __repr__(self) -> str:
        return "REQUIRED"


#: The ``default`` of a field that has none (the field must be given in the file).
REQUIRED: Any = _Required()


@dataclass(frozen=True)
class Quantity:
    """A physical quantity: scalar (``shape=()``) or array, converted to SI on load.

    Attributes:
        dimension: Key of :data:`hqp_dex.scenario.units.DIMENSIONS`.
        shape: Expected shape; ``None`` marks a free dimension.
        minimum, maximum: Admissible range in SI (inclusive unless ``exclusive``).
        exclusive: Whether the bounds are strict.
        integer: Whether the values must be integers (dimensionless only).
        default: Value in SI when the field is absent (``REQUIRED`` if it must be given).
        doc: What the field is, for messages and documentation.
    """

    dimension: str = "dimensionless"
    shape: tuple[int | None, ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    exclusive: bool = False
    integer: bool = False
    default: Any = REQUIRED
    doc: str = ""

    def __post_init__(self) -> None:
        if self.dimension not in DIMENSIONS:
            raise ValueError(f"unknown dimension {self.dimension!r}")


@dataclass(frozen=True)
class Text:
    """A free text field."""

    default: Any = REQUIRED
    doc: str = ""


@dataclass(frozen=True)
class Choice:
    """A string among fixed choices."""

    choices: tuple[str, ...]
    default: Any = REQUIRED
    doc: str = ""


@dataclass(frozen=True)
class Flag:
    """A boolean (TOML ``true`` / ``false``)."""

    default: Any = REQUIRED
    doc: str = ""


@dataclass(frozen=True)
class Table:
    """A TOML table with known keys (unknown keys are errors)."""

    fields: Mapping[str, Quantity | Text | Choice | Flag | Table | TableList]
    doc: str = ""
    optional: bool = False

    def __repr__(self) -> str:
        """The keys, not every field's spec (a scenario's schema has a hundred)."""
        return f"Table({', '.join(self.fields)})"


@dataclass(frozen=True)
class TableList:
    """An array of tables of the same schema."""

    item: Table
    min_items: int = 1
    max_items: int | None = None
    doc: str = ""
    default: Any = REQUIRED  # () for an optional list (absent: no entries)


Spec = Quantity | Text | Choice | Flag | Table | TableList


@dataclass
class ScenarioData:
    """A validated scenario: nested dicts of SI values, with provenance.

    Attributes:
        values: Nested ``dict``/``list`` of floats, arrays and strings.
        provenance: Dotted field path -> source note (e.g. ``"paper, section 5.2"``).
        source: Where the scenario was read from.
    """

    values: dict[str, Any]
    provenance: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def get(self, path: str) -> Any:
        """The value at a dotted path such as ``"pads.stiffness"`` or ``"robot.grippers[0]"``."""
        node: Any = self.values
        for part in path.split("."):
            name, _, rest = part.partition("[")
            node = node[name]
            if rest:
                node = node[int(rest.rstrip("]"))]
        return node


def validate(data: Mapping[str, Any], schema: Table, *, source: str = "") -> ScenarioData:
    """Validate ``data`` (parsed TOML) against ``schema``.

    Raises:
        ScenarioError: the first problem found, naming the field.
    """
    prov: dict[str, str] = {}
    values = _table(data, schema, "", source, prov)
    return ScenarioData(values=values, provenance=prov, source=source)


def _join(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if prefix else key


def _table(data: Any, spec: Table, path: str, source: str, prov: dict[str, str]) -> dict[str, Any]:
    if not isinstance(data, Mapping):
        raise ScenarioError(path or "<root>", f"expected a table but got {data!r}", source)
    unknown = sorted(set(data) - set(spec.fields))
    if unknown:
        raise ScenarioError(
            _join(path, unknown[0]),
            f"unknown key; expected one of {sorted(spec.fields)}",
            source,
        )
    out: dict[str, Any] = {}
    for key, sub in spec.fields.items():
        p = _join(path, key)
        if key not in data:
            if isinstance(sub, Table) and sub.optional:
                out[key] = _table({}, sub, p, source, prov)
                continue
            default = getattr(sub, "default", REQUIRED)
            if default is REQUIRED:
                doc = f" ({sub.doc})" if getattr(sub, "doc", "") else ""
                raise ScenarioError(p, f"missing required field{doc}", source)
            if isinstance(sub, TableList):
                out[key] = list(default)
            elif isinstance(default, list | tuple):
                out[key] = np.array(default)
            else:
                out[key] = default
            continue
        out[key] = _value(data[key], sub, p, source, prov)
    return out


def _value(value: Any, spec: Spec, path: str, source: str, prov: dict[str, str]) -> Any:
    if isinstance(spec, Table):
        return _table(value, spec, path, source, prov)
    if isinstance(spec, TableList):
        if not isinstance(value, list):
            raise ScenarioError(path, f"expected an array of tables but got {value!r}", source)
        n = len(value)
        if n < spec.min_items or (spec.max_items is not None and n > spec.max_items):
            hi = "" if spec.max_items is None else f" and at most {spec.max_items}"
            raise ScenarioError(
                path, f"expected at least {spec.min_items}{hi} entries but got {n}", source
            )
        return [_table(v, spec.item, f"{path}[{i}]", source, prov) for i, v in enumerate(value)]
    value = _unwrap_source(value, path, source, prov)
    if isinstance(spec, Text):
        if not isinstance(value, str):
            raise ScenarioError(path, f"expected a string but got {value!r}", source)
        return value
    if isinstance(spec, Flag):
        if not isinstance(value, bool):
            raise ScenarioError(path, f"expected true or false but got {value!r}", source)
        return value
    if isinstance(spec, Choice):
        if value not in spec.choices:
            raise ScenarioError(
                path, f"expected one of {list(spec.choices)} but got {value!r}", source
            )
        return value
    return _quantity(value, spec, path, source, prov)


def _unwrap_source(value: Any, path: str, source: str, prov: dict[str, str]) -> Any:
    """A leaf written as ``{ value = ..., source = "..." }``: record the source, return value."""
    if not isinstance(value, Mapping):
        return value
    extra = sorted(set(value) - {"value", "source"})
    if extra or "value" not in value:
        raise ScenarioError(
            path,
            "a value table should have the keys 'value' and optionally 'source', "
            f"but has {sorted(value)}",
            source,
        )
    if "source" in value:
        if not isinstance(value["source"], str):
            raise ScenarioError(path, "'source' should be a string", source)
        prov[path] = value["source"]
    return value["value"]


def _quantity(value: Any, spec: Quantity, path: str, source: str, prov: dict[str, str]) -> Any:
    try:
        q = parse_quantity(value, spec.dimension)
    except UnitError as exc:
        raise ScenarioError(path, str(exc), source) from None
    arr = np.asarray(q, dtype=np.float64)
    if arr.ndim != len(spec.shape) or any(
        e is not None and e != a for e, a in zip(spec.shape, arr.shape, strict=False)
    ):
        exp = (
            "a scalar"
            if not spec.shape
            else f"shape {tuple('n' if s is None else s for s in spec.shape)}"
        )
        raise ScenarioError(path, f"expected {exp} but got shape {arr.shape}", source)
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(path, f"expected finite values but got {value!r}", source)
    if spec.integer and not np.all(arr == np.round(arr)):
        raise ScenarioError(path, f"expected integer values but got {value!r}", source)
    lo, hi = spec.minimum, spec.maximum
    if lo is not None and (np.any(arr <= lo) if spec.exclusive else np.any(arr < lo)):
        op = ">" if spec.exclusive else ">="
        raise ScenarioError(
            path, f"expected values {op} {_fmt(lo, spec)} but got {value!r}", source
        )
    if hi is not None and (np.any(arr >= hi) if spec.exclusive else np.any(arr > hi)):
        op = "<" if spec.exclusive else "<="
        raise ScenarioError(
            path, f"expected values {op} {_fmt(hi, spec)} but got {value!r}", source
        )
    if arr.ndim == 0:
        return int(arr) if spec.integer else float(arr)
    return arr


def _fmt(v: float, spec: Quantity) -> str:
    unit = next(iter(DIMENSIONS[spec.dimension]))
    if spec.dimension == "angle":
        return f"{math.degrees(v):g} deg"
    return f"{v:g} {unit}".strip()
