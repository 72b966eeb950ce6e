"""Input validation helpers shared by the package (never ``assert``: it vanishes under -O)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex.exceptions import (
    InvalidArgumentError,
    InvalidArgumentTypeError,
    NonFiniteError,
    ShapeError,
)

FloatArray = NDArray[np.float64]


def as_array(
    name: str,
    value: ArrayLike,
    shape: Sequence[int | None],
    *,
    finite: bool = True,
    allow_inf: bool = False,
) -> FloatArray:
    """Convert ``value`` to a float64 array of the given shape, or raise a typed error.

    Args:
        name: Argument name used in the error message.
        value: Anything numpy can convert.
        shape: Expected shape; ``None`` marks a free dimension.
        finite: Whether NaN is forbidden (and inf unless ``allow_inf``).
        allow_inf: Whether ``+-inf`` are allowed (bounds of one-sided rows).

    Returns:
        The array (a copy only when a conversion was needed).

    Raises:
        ShapeError: wrong number of dimensions or wrong size.
        NonFiniteError: NaN (or inf when not allowed) entries.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ShapeError(name, shape, np.shape(np.asarray(value, dtype=object)), str(exc)) from exc
    if arr.ndim != len(shape) or any(
        e is not None and e != a for e, a in zip(shape, arr.shape, strict=False)
    ):
        raise ShapeError(name, shape, arr.shape)
    if finite:
        bad = np.isnan(arr) if allow_inf else ~np.isfinite(arr)
        if bad.any():
            raise NonFiniteError(name, np.flatnonzero(bad)[:10].tolist())
    return arr


def as_count(name: str, value: object, *, minimum: int = 1) -> int:
    """``value`` as an ``int >= minimum``, or raise a typed error.

    Args:
        name: Argument name used in the error message.
        value: An ``int`` or a numpy integer (``bool`` is refused: ``True`` is not a count).
        minimum: Smallest accepted value.

    Raises:
        InvalidArgumentTypeError: not an integer (a float such as ``2.0`` or ``2.5``, a bool).
        InvalidArgumentError: an integer below ``minimum``.
    """
    if type(value) is int and value >= minimum:  # the common case, first (a bool is no int)
        return value
    expected = "a positive integer" if minimum == 1 else f"an integer >= {minimum}"
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer):
        raise InvalidArgumentTypeError(name, expected, value)
    count = int(value)
    if count < minimum:
        raise InvalidArgumentError(name, expected, value)
    return count


def as_real(name: str, value: object, *, positive: bool = False) -> float:
    """``value`` as a finite float ``>= 0`` (``> 0`` when ``positive``), or raise a typed error.

    Args:
        name: Argument name used in the error message.
        value: An ``int``, a ``float`` or a numpy number (``bool`` is refused).
        positive: Whether 0 is refused too (tolerances).

    Raises:
        InvalidArgumentTypeError: not a real number (a string, ``None``, a bool, an array).
        InvalidArgumentError: NaN, infinite, negative (or zero when ``positive``).
    """
    if type(value) is float and (0.0 < value < math.inf or (value == 0.0 and not positive)):
        return value  # the common case, first
    expected = "a finite number > 0" if positive else "a finite number >= 0"
    if isinstance(value, bool | np.bool_) or not isinstance(
        value, int | float | np.integer | np.floating
    ):
        raise InvalidArgumentTypeError(name, expected, value)
    real = float(value)
    if not math.isfinite(real) or real < 0.0 or (positive and real == 0.0):
        raise InvalidArgumentError(name, expected, value)
    return real


def as_flag(name: str, value: object) -> bool:
    """``value`` as a bool (``True``/``False`` or a numpy bool), or raise
    :class:`~hqp_dex.exceptions.InvalidArgumentTypeError`."""
    if value is True or value is False:
        return value
    if not isinstance(value, np.bool_):
        raise InvalidArgumentTypeError(name, "True or False", value)
    return bool(value)
