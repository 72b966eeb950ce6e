"""The handover's figures: 3D snapshots of the system at its phases (matplotlib 3D), the
normal forces of both hands through the handover, the residuals of hand 2's contacts (eqs.
25-28, like the paper's Figs. 5-6), and an animation of the run (:func:`animate`, GIF with
Pillow or MP4 with ffmpeg)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hqp_dex.robots.robot import RobotModel
from hqp_dex.sim.figures import chain_polylines
from hqp_dex.sim.plant3d import quaternion_matrix
from hqp_dex.sim.record import RunRecord
from hqp_dex.surfaces.surface import Surface

FloatArray = NDArray[np.float64]

__all__ = ["animate", "phase_instants", "plot_forces", "plot_residuals", "plot_snapshots_3d"]

COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
FINGER_POINTS = 5  # the last points of a chain's polyline that are its finger: 4 joints, tip


def _mesh(surface: Surface, n_u: int = 36, n_v: int = 18) -> FloatArray:
    """Points of the chart on a ``(u, v)`` grid, ``(n_v, n_u, 3)`` (object frame)."""
    u = np.linspace(-math.pi, math.pi, n_u)
    v = np.linspace(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3, n_v)
    U, V = np.meshgrid(u, v)
    xi = np.column_stack([U.ravel(), V.ravel()])
    pts = np.asarray(surface.f_chart.map(xi.shape[0])(xi.T)).T
    return pts.reshape(n_v, n_u, 3)


def phase_instants(record: RunRecord) -> list[tuple[float, str]]:
    """The instants of the snapshots: the start, the end of the carry... each phase's start,
    the moment all tips are in the grasp, and the end."""
    t, phase, grasp = record["t"], record["phase"], record["in_grasp"]
    out = [(float(t[0]), "start")]
    full = np.flatnonzero(grasp.all(axis=1))
    if full.size:
        out.append((float(t[full[0]]), "all tips in the grasp"))
    for p in dict.fromkeys(str(x) for x in phase):
        k = int(np.argmax(phase == p))
        if k > 0:
            out.append((float(t[k]), f"{p} starts"))
    out.append((float(t[-1]), "end"))
    return sorted(out)


def _draw(ax: Any, record: RunRecord, robot: RobotModel, mesh: FloatArray, k: int) -> None:
    pose = record["object_pose"][k]
    R = quaternion_matrix(pose[3:])
    world = mesh @ R.T + pose[:3]
    ax.plot_surface(
        world[..., 0], world[..., 1], world[..., 2], color="0.75", alpha=0.35, linewidth=0
    )
    lines = chain_polylines(robot, record["q"][k], dim=3)
    for i, line in enumerate(lines):
        c = COLOURS[i % len(COLOURS)]
        ax.plot(*line[: -FINGER_POINTS + 1].T, "-", color="0.35", lw=1.5)  # torso and arm
        ax.plot(*line[-FINGER_POINTS:].T, "-", color=c, lw=1.5)
        grasp = bool(record["in_grasp"][k, i])
        ax.scatter(*line[-1], s=18, color=c if grasp else "white", edgecolors=c, depthshade=False)
    centre = pose[:3]
    span = 0.15  # [m] half the side of the view cube around the object
    ax.set_xlim(centre[0] - span, centre[0] + span)
    ax.set_ylim(centre[1] - span, centre[1] + span)
    ax.set_zlim(centre[2] - span, centre[2] + span)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=20, azim=-30)
    ax.set_xlabel("x [m]", fontsize=7)
    ax.set_ylabel("y [m]", fontsize=7)
    ax.set_zlabel("z [m]", fontsize=7)
    ax.tick_params(labelsize=6)


def plot_snapshots_3d(record: RunRecord, robot: RobotModel, surface: Surface) -> plt.Figure:
    """The system and the object at the phases' instants (:func:`phase_instants`), close to
    the object (torso and arms grey; fingers coloured, hand 1's tips 1-3, hand 2's 4-6;
    filled tips: in the grasp)."""
    mesh = _mesh(surface)
    instants = phase_instants(record)[:6]
    fig = plt.figure(figsize=(12, 7.5))
    t = record["t"]
    for j, (tk, label) in enumerate(instants):
        ax = fig.add_subplot(2, 3, j + 1, projection="3d")
        k = int(np.argmin(np.abs(t - tk)))
        _draw(ax, record, robot, mesh, k)
        ax.set_title(f"t = {t[k]:.2f} s: {label}", fontsize=9)
    fig.suptitle("The handover (tips 1-3: hand 1, 4-6: hand 2; filled: in the grasp)")
    fig.tight_layout()
    return fig


def _phase_lines(ax: Any, record: RunRecord) -> None:
    t, phase = record["t"], record["phase"]
    for p in dict.fromkeys(str(x) for x in phase):
        k = int(np.argmax(phase == p))
        if k > 0:
            ax.axvline(float(t[k]), color="0.5", lw=0.8, ls=":")
            ax.annotate(p, (float(t[k]), 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                        rotation=90, va="top", ha="right")  # fmt: skip


def plot_forces(record: RunRecord) -> plt.Figure:
    """Measured and desired normal forces of both hands: hand 1 holds, hand 2 joins with
    light forces, the transfer's ramps hand the load over."""
    t = record["t"]
    f, fd = record["force_normal"], record["force_desired"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharey=True)
    for h, ax in enumerate(axes):
        for i in range(3 * h, min(3 * h + 3, f.shape[1])):
            c = COLOURS[i % len(COLOURS)]
            ax.plot(t, f[:, i], color=c, label=f"tip {i + 1}")
            ax.plot(t, np.where(record["in_grasp"][:, i], fd[:, i], np.nan), "--", color=c, lw=1)
        _phase_lines(ax, record)
        ax.set(xlabel="t [s]", title=f"hand {h + 1}: normal forces (dashed: desired)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_ylabel("f_n [N]")
    fig.tight_layout()
    return fig


def plot_residuals(record: RunRecord) -> plt.Figure:
    """eps_f and eps_m of hand 2's contacts (eqs. 25-28) on a log scale, while they are
    tasks."""
    t = record["t"]
    fig, ax = plt.subplots(figsize=(7, 3.6))
    for key, c in (("eps_f", "tab:blue"), ("eps_m", "tab:red")):
        if key in record:
            ax.semilogy(t, record[key], color=c, label=key)
    _phase_lines(ax, record)
    ax.set(xlabel="t [s]", ylabel="residual", title="unit frictionless equilibrium of hand 2")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def animate(
    record: RunRecord,
    robot: RobotModel,
    surface: Surface,
    path: str | Path,
    *,
    fps: int = 20,
    speed: float = 1.0,
    progress: bool = True,
) -> Path:
    """Write an animation of the run: ``.gif`` (Pillow, which matplotlib installs) or
    ``.mp4`` (ffmpeg: from Debian's package or the ``imageio-ffmpeg`` wheel).

    Args:
        record: The run.
        robot, surface: Its robot and object.
        path: The output file; its suffix chooses the writer.
        fps: Frames per second of the file.
        speed: Simulated seconds per second of the file.
        progress: Show a progress bar (a frame takes about 0.7 s: 150 frames for a 7.5 s run).

    Raises:
        ValueError: a suffix other than ``.gif`` or ``.mp4``.
    """
    from matplotlib.animation import FFMpegWriter, FuncAnimation, PillowWriter

    out = Path(path)
    if out.suffix == ".gif":
        writer: Any = PillowWriter(fps=fps)
    elif out.suffix == ".mp4":
        try:
            import imageio_ffmpeg

            matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        except ImportError:  # a system ffmpeg on the PATH then
            pass
        writer = FFMpegWriter(fps=fps)
    else:
        raise ValueError(f"expected an animation file ending in .gif or .mp4 but got {out.name!r}")
    t = record["t"]
    frames = np.searchsorted(t, np.arange(t[0], t[-1], speed / fps))
    mesh = _mesh(surface, 24, 12)
    fig = plt.figure(figsize=(6, 5))
    ax = fig.add_subplot(projection="3d")

    def frame(k: int) -> list[Any]:
        ax.clear()
        _draw(ax, record, robot, mesh, int(k))
        ax.set_title(f"t = {t[int(k)]:.2f} s, phase {record['phase'][int(k)]}", fontsize=9)
        return []

    anim = FuncAnimation(fig, frame, frames=frames, blit=False)
    with tqdm(total=len(frames), desc=f"animation {out.name}", unit="frame", disable=not progress,
              leave=False) as bar:  # fmt: skip
        anim.save(out, writer=writer, progress_callback=lambda i, n: bar.update(1))
    plt.close(fig)
    return out
