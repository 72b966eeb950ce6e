"""The registry of scenarios: every command finds a scenario here by name.

Scenarios register themselves with :func:`register` (a class decorator) or, from a user's own
package, with an entry point of the group ``hqp_dex.scenarios`` in its ``pyproject.toml``::

    [project.entry-points."hqp_dex.scenarios"]
    my_scenario = "my_package.my_module:MyScenario"

Entry points are read once, on the first look-up.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from hqp_dex.exceptions import ScenarioError, UnknownNameError
from hqp_dex.scenario.base import Scenario

__all__ = ["ENTRY_POINT_GROUP", "get", "load_scenario", "register", "scenarios"]

ENTRY_POINT_GROUP = "hqp_dex.scenarios"

_REGISTRY: dict[str, type[Scenario]] = {}
_LOADED = False


def register(cls: type[Scenario]) -> type[Scenario]:
    """Register a scenario class under its ``name`` (usable as a class decorator).

    Raises:
        ScenarioError: a different class is registered under that name already.
    """
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ScenarioError("name", f"a scenario class needs a name but {cls!r} has {name!r}")
    known = _REGISTRY.get(name)
    if known is not None and known is not cls:
        raise ScenarioError(
            "name", f"scenario {name!r} is registered already (by {known.__module__})"
        )
    _REGISTRY[name] = cls
    return cls


def _load_entry_points() -> None:
    """Register every scenario of the entry-point group; a broken one is skipped with a
    warning that names it (the others stay usable)."""
    global _LOADED
    if _LOADED:
        return
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            cls = ep.load()
            if not (isinstance(cls, type) and issubclass(cls, Scenario)):
                raise ScenarioError(
                    "entry point", f"{ep.name} = {ep.value!r} is not a Scenario subclass"
                )
            if ep.name != cls.name:
                raise ScenarioError(
                    "entry point",
                    f"{ep.name} = {ep.value!r} names a scenario called {cls.name!r}",
                )
            register(cls)
        except Exception as exc:  # a user's broken plug-in must not break the others
            warnings.warn(
                f"hqp_dex: scenario entry point {ep.name} = {ep.value!r} skipped: "
                f"{type(exc).__name__}: {exc}",
                RuntimeWarning,
                stacklevel=2,
            )
    _LOADED = True


def scenarios() -> dict[str, type[Scenario]]:
    """The registered scenarios by name (sorted)."""
    _load_entry_points()
    return dict(sorted(_REGISTRY.items()))


def get(name: str) -> type[Scenario]:
    """The scenario class called ``name``.

    Raises:
        UnknownNameError: no such scenario (the message lists the known ones).
    """
    known = scenarios()
    try:
        return known[name]
    except KeyError:
        raise UnknownNameError("scenario", name, known) from None


def load_scenario(
    name: str, path: str | Path | None = None, *, overrides: Mapping[str, Any] | None = None
) -> Scenario:
    """Build the scenario ``name`` from ``path`` (a parameter file of that scenario, or a
    variant of one; default: its shipped file) with ``overrides`` (dotted path -> value as
    written in the file).

    Raises:
        UnknownNameError: no such scenario.
        ScenarioError: an invalid parameter file.
    """
    return get(name).load(path, overrides=overrides)
