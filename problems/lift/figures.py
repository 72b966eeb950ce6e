"""The lift's own figure (matplotlib only here, imported where the figure is drawn)."""

from __future__ import annotations

import math

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np

from hqp_dex.problems.lift.build import LiftSystem
from hqp_dex.problems.lift.summary import _slider
from hqp_dex.sim.record import RunRecord

__all__ = ["plot_lift"]


def plot_lift(sc: LiftSystem, record: RunRecord) -> plt.Figure:
    """The object's pose against the desired motion, and the sliding contact point's chart
    coordinate against its target."""
    t = record["t"]
    pose, pose_d = record["object_pose"], record["object_pose_desired"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(t, 1e3 * (pose[:, 1] - pose[0, 1]), label="plant")
    axes[0].plot(t, 1e3 * (pose_d[:, 1] - pose_d[0, 1]), "--", label="desired")
    axes[0].set(xlabel="t [s]", ylabel="[mm]", title="object lift (y)")
    axes[1].plot(t, np.degrees(pose[:, 2] - pose[0, 2]), label="plant")
    axes[1].plot(t, np.degrees(pose_d[:, 2] - pose_d[0, 2]), "--", label="desired")
    axes[1].set(xlabel="t [s]", ylabel="[deg]", title="object rotation")
    i = _slider(sc)
    xi = np.where(record["in_grasp"][:, i], record["eta_d"][:, i, 0], np.nan)
    axes[2].plot(t, np.degrees(xi), label=f"xi of tip {i + 1} (reference)")
    axes[2].axhline(
        math.degrees(float(sc.data.values["slide"]["target"])),
        color="k",
        ls="--",
        lw=1,
        label="target",
    )
    axes[2].set(xlabel="t [s]", ylabel="[deg]", title=f"contact point of tip {i + 1}")
    for a in axes:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig
