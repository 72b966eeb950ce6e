"""Physical quantities with units in scenario files.

A quantity is written as a string ``"<value> <unit>"`` where ``<value>`` is a number or a list
of numbers: ``"0.8 m"``, ``"[-3.2, 0.0] m"``, ``"5e4 N/m"``, ``"110 deg"``. It is converted to
SI (radians for angles) on load. Dimensionless quantities are plain TOML numbers or arrays.
"""

from __future__ import annotations

import json
import math
import re
from typing import Any

import numpy as np

from hqp_dex.exceptions import HqpDexError

__all__ = ["DIMENSIONS", "UnitError", "parse_quantity"]

#: The units a scenario value of each dimension may be written in, with their factor to SI
#: (dimension -> unit -> factor to SI; the first unit of each dimension is the SI one).
DIMENSIONS: dict[str, dict[str, float]] = {
    "dimensionless": {"": 1.0},
    "length": {"m": 1.0, "cm": 1e-2, "mm": 1e-3},
    "angle": {"rad": 1.0, "deg": math.pi / 180.0},
    "mass": {"kg": 1.0, "g": 1e-3},
    "inertia": {"kg m^2": 1.0},
    "stiffness": {"N/m": 1.0},
    "damping": {"N s/m": 1.0},
    "force": {"N": 1.0},
    "time": {"s": 1.0, "ms": 1e-3},
    "acceleration": {"m/s^2": 1.0},
    "rate": {"1/s": 1.0},
    "angular_rate": {"rad/s": 1.0, "deg/s": math.pi / 180.0},
    "velocity": {"m/s": 1.0, "mm/s": 1e-3},
    "joint_stiffness": {"N m/rad": 1.0},
    "joint_damping": {"N m s/rad": 1.0},
}

_QUANTITY = re.compile(r"^\s*(\[.*\]|[-+0-9.eEinfa]+)\s*(.*?)\s*$")


class UnitError(HqpDexError, ValueError):
    """A quantity string that cannot be read, or whose unit has the wrong dimension."""


def parse_quantity(value: Any, dimension: str) -> float | np.ndarray:
    """Convert a scenario value of the given dimension to SI.

    Args:
        value: A string ``"<number or list> <unit>"``, or (dimensionless only) a number or a
            list of numbers.
        dimension: A key of :data:`DIMENSIONS`.

    Returns:
        A float, or a float64 array for list values.

    Raises:
        UnitError: unreadable value, missing or unknown unit, unit of another dimension.
    """
    units = DIMENSIONS[dimension]
    if not isinstance(value, str):
        if dimension != "dimensionless":
            raise UnitError(
                f"expected {_article(dimension)} with a unit ({_units_text(units)}), e.g. "
                f'"1.0 {next(iter(units))}", but got the bare value {value!r}'
            )
        return _to_numbers(value)
    m = _QUANTITY.match(value)
    if m is None:
        raise UnitError(f'cannot read the quantity {value!r}; expected "<value> <unit>"')
    number_text, unit = m.group(1), " ".join(m.group(2).split())
    if unit not in units:
        other = [d for d, us in DIMENSIONS.items() if unit in us and d != dimension]
        hint = f" (that is a unit of {other[0]})" if other and unit else ""
        raise UnitError(
            f"expected {_article(dimension)} in {_units_text(units)} but got the unit "
            f"{unit!r}{hint}"
        )
    try:
        number = json.loads(number_text.replace("inf", "Infinity"))
    except ValueError as exc:
        raise UnitError(f"cannot read the number(s) {number_text!r} in {value!r}") from exc
    return _to_numbers(number) * units[unit]


def _to_numbers(value: Any) -> Any:
    if isinstance(value, bool):
        raise UnitError(f"expected a number but got {value!r}")
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, list):
        try:
            return np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise UnitError(f"expected a list of numbers but got {value!r}") from exc
    raise UnitError(f"expected a number or a list of numbers but got {value!r}")


def _units_text(units: dict[str, float]) -> str:
    names = [u for u in units if u]
    return ", ".join(names) if names else "no unit"


def _article(dimension: str) -> str:
    name = dimension.replace("_", " ")
    return f"an {name}" if name[0] in "aeiou" else f"a {name}"
