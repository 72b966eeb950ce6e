"""Input validation helpers shared by the package (never ``assert``: it vanishes under -O)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex.exceptions import NonFiniteError, ShapeError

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
