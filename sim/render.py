"""Writing a run's figures, in parallel worker processes where the platform forks.

A figure is a :data:`FigureSpec`: its file name, the plotting function as ``"module:function"``
(imported where the figure is drawn, so that the process that ran the loop never imports
matplotlib) and the function's arguments. :func:`render_figures` draws them one per worker
process, forked from the caller, so the arguments (the run record, the robot, the surface) are
inherited, never pickled; only the written paths come back. Figures are independent and
matplotlib's drawing is single-threaded, so on the 2-core reference machine two workers write
the exchange's six figures in about half the serial time. Where ``fork`` is unavailable
(Windows, macOS' default) or with ``workers=1`` they are drawn in the calling process, in
order.
"""

from __future__ import annotations

import importlib
import multiprocessing as mp
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hqp_dex.exceptions import InvalidArgumentError

__all__ = ["FigureSpec", "default_workers", "generic_figures", "render_figures", "save_figures"]

#: The spec of a figure, ``(file name, "module:function", arguments)``; the function returns a
#: matplotlib figure.
FigureSpec = tuple[str, str, tuple[Any, ...]]

#: Resolution of the written PNG files [dots per inch].
DPI = 110

# the specs of the current render_figures call, inherited by the forked workers
_JOB: tuple[list[FigureSpec], Path] | None = None


def generic_figures(record: Any, robot: Any, surface: Any) -> list[FigureSpec]:
    """The generic figures of a run (:mod:`hqp_dex.sim.figures`): ``snapshots.png`` (the
    slowest, first), ``pose_errors.png``, ``force_errors.png`` and, for runs with secondary
    tasks, ``task_stack.png``; a scenario adds its own."""
    here = "hqp_dex.sim.figures"
    specs: list[FigureSpec] = [
        ("snapshots.png", f"{here}:plot_snapshots", (record, robot, surface)),
        ("pose_errors.png", f"{here}:plot_pose_errors", (record,)),
        ("force_errors.png", f"{here}:plot_force_errors", (record,)),
    ]
    if "task_names" in record:
        specs.append(("task_stack.png", f"{here}:plot_task_stack", (record,)))
    return specs


def default_workers(n_figures: int) -> int:
    """Worker processes for ``n_figures`` figures: one per core, at most one per figure, and
    1 (the calling process) where the platform does not fork."""
    if not _can_fork():
        return 1
    return max(1, min(n_figures, os.cpu_count() or 1))


def _can_fork() -> bool:
    return sys.platform.startswith("linux") and "fork" in mp.get_all_start_methods()


def _draw(k: int) -> str:
    """Draw and write figure ``k`` of the current job; its path."""
    if _JOB is None:  # pragma: no cover - only reached through render_figures
        raise RuntimeError("no figure job")
    specs, directory = _JOB
    name, target, args = specs[k]
    module, _, function = target.partition(":")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = getattr(importlib.import_module(module), function)(*args)
    path = directory / name
    try:
        fig.savefig(path, dpi=DPI)
    finally:
        plt.close(fig)
    return str(path)


def render_figures(
    specs: Sequence[FigureSpec], directory: str | Path, *, workers: int | None = None
) -> list[Path]:
    """Draw and write ``specs`` into ``directory`` (created if needed); their paths, in the
    order of ``specs``.

    Args:
        specs: The figures.
        directory: Where to write them.
        workers: Worker processes (default: :func:`default_workers`); 1 draws them in the
            calling process.

    Raises:
        InvalidArgumentError: a spec whose target is not ``"module:function"``, or
            ``workers < 1``.
        Exception: whatever a plotting function raised (from the worker that drew it).
    """
    global _JOB
    specs = list(specs)
    for name, target, _ in specs:
        module, sep, function = target.partition(":")
        if not (sep and module and function):
            raise InvalidArgumentError(f"figure {name!r}: target", "'module:function'", target)
    n = default_workers(len(specs)) if workers is None else int(workers)
    if n < 1:
        raise InvalidArgumentError("workers", "an integer >= 1", workers)
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    _JOB = (specs, d)
    try:
        if n == 1 or len(specs) <= 1 or not _can_fork():
            return [Path(_draw(k)) for k in range(len(specs))]
        with mp.get_context("fork").Pool(min(n, len(specs))) as pool:
            return [Path(p) for p in pool.map(_draw, range(len(specs)), chunksize=1)]
    finally:
        _JOB = None


def save_figures(
    record: Any,
    robot: Any,
    surface: Any,
    directory: str | Path,
    extra: Sequence[FigureSpec] = (),
    *,
    workers: int | None = None,
) -> list[Path]:
    """Write the generic figures of a run (:func:`~hqp_dex.sim.render.generic_figures`), then a
    scenario's ``extra`` ones, by :func:`~hqp_dex.sim.render.render_figures`; their paths."""
    return render_figures(
        [*generic_figures(record, robot, surface), *extra], directory, workers=workers
    )
