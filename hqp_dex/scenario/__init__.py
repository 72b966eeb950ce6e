"""Scenarios: the plug-in protocol (:class:`Scenario`), the registry every command uses
(:mod:`hqp_dex.scenario.registry`), the one way to run one (:func:`run_scenario`), and their
parameter files: TOML with physical units, validated against declarative schemas on load."""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hqp_dex.exceptions import ScenarioError
from hqp_dex.scenario.base import ControllerChoice, Scenario, Verdict
from hqp_dex.scenario.registry import get, load_scenario, register, scenarios
from hqp_dex.scenario.run import run_scenario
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
    "EXTENDS",
    "REQUIRED",
    "Choice",
    "ControllerChoice",
    "Flag",
    "Quantity",
    "Scenario",
    "ScenarioData",
    "Table",
    "TableList",
    "Text",
    "UnitError",
    "Verdict",
    "get",
    "load_scenario",
    "load_toml",
    "parse_quantity",
    "register",
    "run_scenario",
    "scenarios",
    "validate",
]


EXTENDS = "extends"
"""Top-level key of a variant file, naming the file it modifies (a path relative to the
variant)."""


def load_toml(
    path: str | Path, schema: Table, *, overrides: Mapping[str, Any] | None = None
) -> ScenarioData:
    """Read and validate a scenario file.

    A file may be a *variant* of another: a top-level ``extends = "other.toml"`` (relative to
    the file) reads that file first, and the variant's tables are merged into it key by key
    (a value, an array or an array of tables replaces the base's whole). Variants may extend
    variants. ``overrides`` then sets values by dotted path (``{"tasks.collision_distance":
    "40 cm"}``, as in the file), before validation: an override of a key the schema does not
    know is an error like an unknown key in the file.

    Raises:
        ScenarioError: the file (or a file it extends) cannot be read or parsed, extends
            itself (field ``"<file>"``, ``"extends"``), or a field is invalid (named by its
            dotted path).
    """
    p = Path(path)
    data = _read_raw(p, ())
    for key, value in (overrides or {}).items():
        _set_dotted(data, key, value, p.name)
    return validate(data, schema, source=p.name)


def _read_raw(p: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The parsed TOML of ``p`` with the files it extends merged under it."""
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        where = f" (extended by {chain[-1].name})" if chain else ""
        raise ScenarioError("<file>", f"cannot read {p}{where}: {exc.strerror}", str(p)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError("<file>", f"invalid TOML: {exc}", str(p)) from None
    base = data.pop(EXTENDS, None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ScenarioError(
            EXTENDS, f"expected the path of a scenario file but got {base!r}", p.name
        )
    target = (p.parent / base).resolve()
    here = p.resolve()
    if target == here or target in chain:
        names = " -> ".join(c.name for c in (*chain, here, target))
        raise ScenarioError(EXTENDS, f"files extend each other in a cycle: {names}", p.name)
    merged = _read_raw(target, (*chain, here))
    _merge(merged, data)
    return merged


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> None:
    """Merge ``over`` into ``base`` in place: tables key by key, anything else replaced."""
    for key, value in over.items():
        old = base.get(key)
        if isinstance(old, dict) and isinstance(value, dict):
            _merge(old, value)
        else:
            base[key] = value


def _set_dotted(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    """``data[a][b][c] = value`` for ``key = "a.b.c"`` (tables created as needed)."""
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError(
            key, "expected a dotted path such as 'tasks.collision_distance'", source
        )
    node = data
    for k, part in enumerate(parts[:-1]):
        nxt = node.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise ScenarioError(
                ".".join(parts[: k + 1]), f"is a value, not a table: cannot set {key!r}", source
            )
        node = nxt
    node[parts[-1]] = value
