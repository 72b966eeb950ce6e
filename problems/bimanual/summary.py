"""The handover's own summary: the residuals of hand 2's contacts (eqs. 25-28), the object's
error while it is held (carried, then handed over), the joint-limit margins on the plant and on
the references, the fingertip distances, and the success criteria. The generic metrics of any
run are :mod:`hqp_dex.sim.metrics`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints import FingerCollision
from hqp_dex.problems.bimanual.build import BimanualSystem
from hqp_dex.problems.bimanual.controllers import PHASES, safe_joint_ranges
from hqp_dex.scenario import Verdict
from hqp_dex.scenario.grasp import contact_failures
from hqp_dex.sim.record import RunRecord, pose_errors

FloatArray = NDArray[np.float64]

__all__ = ["RESIDUALS", "derived_channels", "finger_distances", "metrics", "verdict"]

RESIDUALS = ("eps_f", "eps_m")
HARD_TOLERANCE = 1e-6  # [rad] the HQP stage's references beyond the safe range


def derived_channels(record: RunRecord) -> dict[str, FloatArray]:
    """``eps_f``, ``eps_m`` ``(n,)`` and ``sigma_P`` ``(n, 2)`` out of ``task_sigma``."""
    if "task_names" not in record:
        return {}
    names = [str(x) for x in record["task_names"]]
    sig = record["task_sigma"]
    out = {
        k: sig[:, names.index(k)].copy() if k in names else np.full(sig.shape[0], np.nan)
        for k in RESIDUALS
    }
    out["sigma_P"] = sig[:, [i for i, n in enumerate(names) if n.startswith("palm_")]].copy()
    return out


def finger_distances(sc: BimanualSystem, q: FloatArray) -> FloatArray:
    """The smallest distance between two fingertips [m] per row of ``q`` ``(n, nq)`` (the
    formula of eqs. 34-35, mapped over the rows in one CasADi evaluation)."""
    import casadi as ca

    from hqp_dex.robots.symbolic import SymbolicKinematics

    kin = SymbolicKinematics(sc.robot)
    dist, _ = FingerCollision(sc.robot.finger_frames).pair_expressions(kin)
    f = ca.Function("d_min", [kin.q], [ca.mmin(ca.vertcat(*dist))])
    return np.asarray(f.map(q.shape[0])(np.asarray(q, dtype=np.float64).T)).ravel()


def metrics(sc: BimanualSystem, record: RunRecord) -> dict[str, Any]:
    """The handover's quantities of a run.

    ``eps_*_initial`` is a residual when its task first applies (hand 2 settled),
    ``eps_*_final`` its value when the transfer starts (the contact points are then fixed);
    ``held_position_error_max_m``/``..._rad`` the object's error from the start to the end of
    the transfer (carried by hand 1, then handed over); ``release_position_error_max_m`` after
    it (hand 2 holds); ``joint_limit_excess_*`` how far joints went beyond their safe ranges
    (0: never), on the plant and on the references."""
    t = record["t"]
    phase = record["phase"]
    out: dict[str, Any] = {"phases_reached": [p for p in PHASES if np.any(phase == p)]}
    starts = {p: float(t[np.argmax(phase == p)]) for p in out["phases_reached"]}
    out["phase_start_s"] = starts
    before = phase == PHASES[0]
    for key in RESIDUALS:
        if key not in record:
            continue
        col = record[key]
        ok = np.flatnonzero(~np.isnan(col) & before)
        out[f"{key}_initial"] = float(col[ok[0]]) if ok.size else math.nan
        out[f"{key}_final"] = float(col[ok[-1]]) if ok.size else math.nan
        out[f"{key}_initial_t"] = float(t[ok[0]]) if ok.size else math.nan
        out[f"{key}_ratio"] = out[f"{key}_final"] / out[f"{key}_initial"] if ok.size else math.nan
    pos, ang = pose_errors(record["object_pose"], record["object_pose_desired"])
    held = phase != PHASES[2]
    out["held_position_error_max_m"] = float(pos[held].max()) if held.any() else math.nan
    out["held_orientation_error_max_rad"] = float(ang[held].max()) if held.any() else math.nan
    out["release_position_error_max_m"] = float(pos[~held].max()) if (~held).any() else math.nan
    lo, hi = safe_joint_ranges(sc)
    for prefix, key in (("", "q"), ("reference_", "q_d")):
        q = record[key]
        excess = np.maximum(np.maximum(q - hi, lo - q), 0.0)
        out[f"{prefix}joint_limit_excess_max_rad"] = float(excess.max())
        margin = np.minimum(q - lo, hi - q)
        out[f"{prefix}joint_limit_margin_min_rad"] = float(margin.min())
        out[f"{prefix}joint_limit_margin_min_joint"] = sc.robot.joint_names[
            int(np.argmin(margin.min(axis=0)))
        ]
    out["finger_distance_min_m"] = float(finger_distances(sc, record["q"]).min())
    if "hard_violation" in record:
        hv = record["hard_violation"]
        out["hard_violation_max"] = float(np.nanmax(hv)) if np.isfinite(hv).any() else 0.0
    return out


def verdict(sc: BimanualSystem, record: RunRecord) -> Verdict:
    """The success criteria (``[success]``): the generic ones (every tip joined, no contact
    lost, nothing dropped), every phase reached, the object within the bounds while held,
    eps_f and eps_m reduced to ``residual_ratio`` of their first values by the transfer, and
    the joint limits kept: the HQP stage's references within ``1e-6`` rad of the safe ranges
    (its hard rows), the projection controller's plant within ``joint_margin``."""
    s = record.summary
    c = sc.data.values["success"]
    failures = contact_failures(record)
    for p in PHASES:
        if p not in s["phases_reached"]:
            failures.append(f"phase {p!r} never started")
    if not s["held_position_error_max_m"] <= c["position_error"]:
        failures.append(
            f"the held object strayed {s['held_position_error_max_m'] * 1e3:.2f} mm from its "
            f"trajectory (at most {c['position_error'] * 1e3:g} mm)"
        )
    if not s["held_orientation_error_max_rad"] <= c["orientation_error"]:
        failures.append(
            f"the held object turned {math.degrees(s['held_orientation_error_max_rad']):.2f} deg "
            f"from its trajectory (at most {math.degrees(c['orientation_error']):g} deg)"
        )
    for key in RESIDUALS:
        r = s.get(f"{key}_ratio", math.nan)
        if not math.isfinite(r):
            failures.append(f"{key} never applied (hand 2 never settled)")
        elif r > c["residual_ratio"]:
            failures.append(
                f"{key} fell only to {r:.2g} of its first value (at most {c['residual_ratio']:g})"
            )
    if s["controller"] == "hqp":
        excess = s["reference_joint_limit_excess_max_rad"]
        if excess > HARD_TOLERANCE:
            failures.append(
                f"a reference left its safe range by {excess:.2g} rad "
                f"({s['reference_joint_limit_margin_min_joint']}; the hard rows allow "
                f"{HARD_TOLERANCE:g})"
            )
    elif s["joint_limit_excess_max_rad"] > c["joint_margin"]:
        failures.append(
            f"a joint left its safe range by {math.degrees(s['joint_limit_excess_max_rad']):.2f} "
            f"deg ({s['joint_limit_margin_min_joint']}; at most "
            f"{math.degrees(c['joint_margin']):g} deg)"
        )
    return Verdict.of(failures)
