"""The generic figures of a run, after the paper's: snapshots of the system (Fig. 4), the
object pose errors of each extended finger (Fig. 7), the fingertip force errors (Fig. 8), and
the stack of tasks over time. A scenario adds its own (the exchange's residuals, Fig. 5, and
manipulability and palm distance, Fig. 6, are in ``problems/exchange/figures.py``)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from hqp_dex.robots.robot import RobotModel
from hqp_dex.sim.record import RunRecord, pose_errors
from hqp_dex.sim.render import save_figures
from hqp_dex.surfaces.surface import Surface

FloatArray = NDArray[np.float64]

__all__ = [
    "COLOURS",
    "chain_polylines",
    "plot_force_errors",
    "plot_pose_errors",
    "plot_snapshots",
    "plot_task_stack",
    "save_figures",
]

COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]


def chain_polylines(robot: RobotModel, q: FloatArray, dim: int = 2) -> list[FloatArray]:
    """Polylines of every finger chain at ``q``: its joint positions from the root, then the
    finger frame, ``(n_i, dim)`` each (``dim`` 2: the plane's coordinates; 3: space)."""
    model = robot.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    lines = []
    for frame in robot.finger_frames:
        fid = robot.frame_id(frame)
        jid = model.frames[fid].parentJoint
        joints = []
        while jid > 0:
            joints.append(jid)
            jid = model.parents[jid]
        pts = [data.oMi[j].translation[:dim] for j in reversed(joints)]
        pts.append(data.oMf[fid].translation[:dim])
        lines.append(np.array(pts))
    return lines


def plot_snapshots(
    record: RunRecord, robot: RobotModel, surface: Surface, *, times: Sequence[float] | None = None
) -> plt.Figure:
    """Snapshots of the grippers and the object at five instants (like Fig. 4), and a close
    view of the object and the fingertips at the last one."""
    t = record["t"]
    instants = np.linspace(t[0], t[-1], 5) if times is None else np.asarray(times, dtype=float)
    outline = surface.samples().points
    outline = np.vstack([outline, outline[:1]])
    fig, axes = plt.subplots(3, 2, figsize=(11, 8.5))
    flat = list(axes.ravel())
    panels = [(ax, float(tk), False) for ax, tk in zip(flat[:5], instants, strict=False)]
    panels.append((flat[5], float(t[-1]), True))
    for ax, tk, zoom in panels:
        k = int(np.argmin(np.abs(t - tk)))
        x, y, phi = record["object_pose"][k]
        for i, line in enumerate(chain_polylines(robot, record["q"][k])):
            colour = COLOURS[i % len(COLOURS)]
            ax.plot(line[:, 0], line[:, 1], "-o", color=colour, lw=1.8, ms=2.5)
            grasp = bool(record["in_grasp"][k, i])
            ax.plot(*line[-1], marker="o", ms=6, mfc=colour if grasp else "white", mec=colour)
            ax.annotate(str(i + 1), line[-1], textcoords="offset points", xytext=(4, 4), fontsize=8)
        R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
        pts = outline @ R.T + [x, y]
        ax.fill(pts[:, 0], pts[:, 1], color="0.85", ec="0.3", lw=1, zorder=0)
        ax.set_title(f"t = {t[k]:.2f} s" + (" (close view)" if zoom else ""), fontsize=9)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("x [m]", fontsize=8)
        ax.set_ylabel("y [m]", fontsize=8)
        if zoom:
            span = 1.6 * float(np.max(np.linalg.norm(outline, axis=1)))
            ax.set_xlim(x - span, x + span)
            ax.set_ylim(y - span, y + span)
    fig.suptitle("Snapshots of the run (filled tips: in the grasp)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_pose_errors(record: RunRecord) -> plt.Figure:
    """Norm of the object position and orientation errors of each extended finger (Fig. 7),
    with the plant's object pose error for reference (planar or spatial runs)."""
    t = record["t"]
    eo = record["e_o"]
    d = 2 if eo.shape[2] == 3 else 3  # position rows of eq. (15), then orientation rows
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for i in range(eo.shape[1]):
        c = COLOURS[i % len(COLOURS)]
        a1.plot(t, np.linalg.norm(eo[:, i, :d], axis=1) * 1e3, color=c, label=f"finger {i + 1}")
        a2.plot(
            t,
            np.linalg.norm(eo[:, i, d:], axis=1) * 180 / math.pi,
            color=c,
            label=f"finger {i + 1}",
        )
    pos, ang = pose_errors(record["object_pose"], record["object_pose_desired"])
    a1.plot(t, pos * 1e3, "k--", lw=1, label="plant")
    a2.plot(t, ang * 180 / math.pi, "k--", lw=1, label="plant")
    a1.set(xlabel="t [s]", ylabel="position error [mm]", title="object position error")
    a2.set(xlabel="t [s]", ylabel="orientation error [deg]", title="object orientation error")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_force_errors(record: RunRecord) -> plt.Figure:
    """Measured minus desired normal force of each finger while in the grasp (Fig. 8)."""
    t = record["t"]
    f, fd, g = record["force_normal"], record["force_desired"], record["in_grasp"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for i in range(f.shape[1]):
        err = np.where(g[:, i], f[:, i] - fd[:, i], np.nan)
        ax.plot(t, err, color=COLOURS[i % len(COLOURS)], label=f"finger {i + 1}")
    ax.set(xlabel="t [s]", ylabel="f - f_d [N]", title="finger force errors")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_task_stack(record: RunRecord) -> plt.Figure:
    """The transition gains ``rho`` of every task over time (the stack of section 4)."""
    t = record["t"]
    names = [str(n) for n in record["task_names"]]
    rho = record["task_rho"]
    fig, ax = plt.subplots(figsize=(10, 0.45 * len(names) + 1.2))
    extent = (float(t[0]), float(t[-1]), len(names) - 0.5, -0.5)
    ax.imshow(
        rho.T, aspect="auto", interpolation="nearest", cmap="Greens", vmin=0, vmax=1, extent=extent
    )
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set(xlabel="t [s]", title="stack of tasks: transition gain rho (white: out of the stack)")
    fig.tight_layout()
    return fig
