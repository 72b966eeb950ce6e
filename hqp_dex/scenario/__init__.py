"""Scenario files: TOML with physical units, validated against declarative schemas on load."""

from __future__ import annotations

import tomllib
from pathlib import Path

from hqp_dex.exceptions import ScenarioError
from hqp_dex.scenario.schema import (
    REQUIRED,
    Choice,
    Flag,
    Quantity,
    ScenarioData,
    Table,
    TableList,
    Text,
    validate,
)
from hqp_dex.scenario.units import DIMENSIONS, UnitError, parse_quantity

__all__ = [
    "DIMENSIONS",
    "REQUIRED",
    "Choice",
    "Flag",
    "Quantity",
    "ScenarioData",
    "Table",
    "TableList",
    "Text",
    "UnitError",
    "load_toml",
    "parse_quantity",
    "validate",
]


def load_toml(path: str | Path, schema: Table) -> ScenarioData:
    """Read and validate a scenario file.

    Raises:
        ScenarioError: the file cannot be read or parsed (field ``"<file>"``), or a field is
            invalid (named by its dotted path).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError("<file>", f"cannot read {p}: {exc.strerror}", str(p)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("<file>", f"invalid TOML: {exc}", str(p)) from None
    return validate(data, schema, source=p.name)
