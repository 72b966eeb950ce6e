"""The exchange's own figures: the unit equilibrium residuals (like Fig. 5) and the
manipulability and palm-distance tasks (like Fig. 6); the generic ones are
:mod:`hqp_dex.sim.figures`."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray

from hqp_dex.sim.figures import COLOURS
from hqp_dex.sim.record import RunRecord

FloatArray = NDArray[np.float64]

__all__ = ["plot_manipulability", "plot_residuals"]


def _task(record: RunRecord, name: str) -> FloatArray | None:
    if "task_names" not in record:
        return None
    names = [str(n) for n in record["task_names"]]
    return record["task_sigma"][:, names.index(name)] if name in names else None


def plot_residuals(record: RunRecord) -> plt.Figure:
    """Frictionless force and moment residuals ``eps_f``, ``eps_m`` (eqs. 25-26, like Fig. 5)."""
    t = record["t"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    titles = (("eps_f", "force residual"), ("eps_m", "moment residual"))
    for ax, (name, label) in zip(axes, titles, strict=True):
        v = _task(record, name)
        if v is not None:
            ax.semilogy(t, np.where(v > 0, v, np.nan), color="tab:blue")
        ax.set(xlabel="t [s]", ylabel=name, title=f"{label} ({name})")
        ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    return fig


def plot_manipulability(
    record: RunRecord, threshold: float | np.ndarray | None = None
) -> plt.Figure:
    """Manipulability of each finger (eq. 29) with its threshold ``w_bar`` (one for all, or
    one per finger, dashed in its colour) and the palm-distance tasks ``sigma_P`` (eq. 32),
    like Fig. 6."""
    t = record["t"]
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    w = record["manipulability"]
    for i in range(w.shape[1]):
        a1.plot(t, w[:, i], color=COLOURS[i % len(COLOURS)], label=f"finger {i + 1}")
    if threshold is not None:
        w_bar = np.broadcast_to(np.asarray(threshold, dtype=np.float64), (w.shape[1],))
        if np.all(w_bar == w_bar[0]):
            a1.axhline(float(w_bar[0]), color="k", ls="--", lw=1, label="w_bar")
        else:
            for i, wb in enumerate(w_bar):
                a1.axhline(float(wb), color=COLOURS[i % len(COLOURS)], ls="--", lw=1)
    a1.set(xlabel="t [s]", ylabel="w", title="manipulability")
    a1.legend(fontsize=8)
    if "task_names" in record:
        for k, name in enumerate(str(n) for n in record["task_names"]):
            if name.startswith("palm_distance"):
                label = name.replace("palm_distance_", "")
                a2.plot(t, record["task_sigma"][:, k], color=COLOURS[k % len(COLOURS)], label=label)
        a2.legend(fontsize=8)
    a2.set(xlabel="t [s]", ylabel="sigma_P", title="palm-object distance task")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig
