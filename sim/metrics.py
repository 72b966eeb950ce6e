"""The generic metrics of a run (any scenario): timings, object pose errors, force errors,
contacts established and lost, the manipulability of every finger, the hard level's violation,
the commanded-velocity jumps at every switch, the resolver's statistics and the event log.

A scenario adds its own (:meth:`hqp_dex.scenario.Scenario.metrics`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.sim.record import RunRecord, pose_errors

FloatArray = NDArray[np.float64]

__all__ = ["qdot_jumps", "summarise"]


def _stats_us(x: FloatArray) -> dict[str, float]:
    return {
        "median": float(np.median(x) * 1e6),
        "p99": float(np.percentile(x, 99) * 1e6),
        "max": float(np.max(x) * 1e6),
    }


def summarise(
    record: RunRecord,
    *,
    controller: str,
    scenario: str,
    dt: float,
    holding: tuple[int, ...],
    settle_time: float = 0.5,
    drop_distance: float = 0.05,
    release_force: float = 1.0,
) -> dict[str, Any]:
    """The summary of a run (written as ``summary.json``).

    Args:
        record: The run.
        controller, scenario: Names.
        dt: Control period [s].
        holding: Indices of the holding tips (for the settled force errors).
        settle_time: Time after which force errors count as settled [s].
        drop_distance: Object position error beyond which the object counts as dropped [m].
        release_force: Desired force below which a tip is being released [N].

    Force errors count only while the tip is in the grasp (``in_grasp``); a contact counts as
    lost when a tip in the grasp, with a desired force above ``release_force``, has no pad
    compression in the plant at a later tick.
    """
    t = record["t"]
    pose, pose_d = record["object_pose"], record["object_pose_desired"]
    pos_err, ang_err = pose_errors(pose, pose_d)
    f, fd = record["force_normal"], record["force_desired"]
    grasp = record["in_grasp"]
    contact = record["in_contact"]
    ferr = np.where(grasp, np.abs(f - fd), 0.0)
    N = f.shape[1]
    established = [
        float(t[np.argmax(grasp[:, i])]) if grasp[:, i].any() else None for i in range(N)
    ]
    lost = []
    for i in range(N):
        if established[i] is None:
            continue
        # a contact in the grasp that should press (not one being released) and does not
        after = grasp[:, i] & ~contact[:, i] & (fd[:, i] > release_force)
        if after.any():
            lost.append({"tip": i + 1, "t": float(t[np.argmax(after)])})
    late = t >= t[-1] - settle_time
    settled = {}
    for i in holding:
        rel = np.abs(f[late, i] - fd[late, i]) / np.maximum(fd[late, i], 1e-12)
        settled[str(i + 1)] = float(rel.max()) if rel.size else math.nan
    out_tasks = _generic_task_metrics(record)
    eo = record["e_o"]
    d = 2 if eo.shape[2] == 3 else 3  # (position, orientation) rows of eq. (15)
    eo_pos = np.nan_to_num(np.linalg.norm(eo[:, :, :d], axis=2))
    eo_ang = np.nan_to_num(np.linalg.norm(eo[:, :, d:], axis=2))
    return {
        "controller": controller,
        "scenario": scenario,
        "duration_s": float(t[-1] + dt),
        "dt_s": dt,
        "steps": int(t.size),
        "wall_time_s": float(record.summary.get("wall_time_s", math.nan)),
        "tick_time_us": _stats_us(record["tick_time"]),
        "first_stage_time_us": _stats_us(record["first_stage_time"]),
        "plant_step_time_us": _stats_us(record["plant_time"]),
        "object_position_error_max_m": float(pos_err.max()),
        "object_orientation_error_max_rad": float(ang_err.max()),
        "object_position_error_final_m": float(pos_err[-1]),
        "force_error_max_N": float(ferr.max()),
        "force_error_settled_rel": settled,
        "settle_window_s": settle_time,
        "contacts_established_s": {str(i + 1): established[i] for i in range(N)},
        "contacts_lost": len(lost),
        "contact_losses": lost,
        "object_dropped": bool(pos_err.max() > drop_distance),
        "closure_error_max_m": [float(v) for v in eo_pos.max(axis=0)],
        "closure_error_max_rad": [float(v) for v in eo_ang.max(axis=0)],
        "friction_demand_max": float(record["friction_demand"].max()),
        "slip_ticks": [int(v) for v in record["slipping"].sum(axis=0)],
        "partial": bool(record.summary.get("partial", False)),
        "stopped": record.summary.get("stopped"),
    } | out_tasks


def _generic_task_metrics(record: RunRecord) -> dict[str, Any]:
    """Manipulability minima, the hard level's violation, the commanded-velocity jumps, the
    resolver's statistics and the events."""
    out: dict[str, Any] = {}
    w = record["manipulability"]
    if w.size:
        out["manipulability_min"] = [float(v) for v in w.min(axis=0)]
    if "task_names" in record:
        out["tasks"] = [str(n) for n in record["task_names"]]
    if "qdot_command" in record and record["t"].size > 1:
        out.update(qdot_jumps(record))
    if "hard_violation" in record:
        hv = record["hard_violation"]
        out["hard_violation_max"] = float(np.nanmax(hv)) if np.isfinite(hv).any() else math.nan
    name = record.summary.get("resolver")
    if name is not None:
        out["resolver"] = name
        out[name] = record.summary.get(name, {})
    out["task_events"] = record.summary.get("task_events", [])
    return out


def qdot_jumps(record: RunRecord, window: int = 3) -> dict[str, Any]:
    """The largest change of the commanded active-joint velocity at each switch.

    A switch is a tick with an event after the first tick (a task inserted or removed, a
    contact, the transfer, the release); its jump is ``max ||q_dot(k+1) - q_dot(k)||``
    [rad/s] over the ``window`` ticks from the switch (an event's effect may show one tick
    later). Events of the same tick form one switch."""
    qd = record["qdot_command"]
    t = record["t"]
    dt = float(t[1] - t[0]) if t.size > 1 else 1.0
    diff = np.linalg.norm(np.diff(qd, axis=0), axis=1)  # diff[k-1] = ||qd[k] - qd[k-1]||
    ticks: dict[int, list[str]] = {}
    for te, kind, task in zip(
        record["event_t"], record["event_kind"], record["event_task"], strict=True
    ):
        k = round((float(te) - float(t[0])) / dt)
        if k >= 1:
            ticks.setdefault(k, []).append(f"{task} {kind}")
    jumps: list[dict[str, Any]] = []
    best = 0.0
    for k, what in sorted(ticks.items()):
        seg = diff[k - 1 : k - 1 + window]
        if seg.size:
            jumps.append({"t": float(k * dt), "events": what, "jump": float(seg.max())})
            best = max(best, float(seg.max()))
    return {
        "qdot_jump_max": best,
        "qdot_jumps": jumps,
    }
