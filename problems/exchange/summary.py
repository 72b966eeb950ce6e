"""The exchange's own summary: the quantities of section 5.1 (residuals, joint-limit
margins, fingertip distances, the palm surface), the named channels of its tasks, and its
success criteria. The generic metrics of any run are :mod:`hqp_dex.sim.metrics`."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.constraints import FingerCollision
from hqp_dex.problems.exchange.build import ExchangeSystem, safe_joint_ranges
from hqp_dex.problems.exchange.controllers import PHASES
from hqp_dex.scenario import Verdict
from hqp_dex.scenario.grasp import contact_failures
from hqp_dex.sim.record import RunRecord
from hqp_dex.tasks import PalmDistance

FloatArray = NDArray[np.float64]

__all__ = [
    "BINDING_BANDS",
    "clearance_series",
    "constraint_margins",
    "constraint_metrics",
    "derived_channels",
    "joint_margins",
    "metrics",
    "verdict",
]

RESIDUALS = ("eps_f", "eps_m")
FINAL_ERROR_MAX = 5e-3  # [m] object position error at the end of a successful exchange
RESIDUAL_RATIO_MAX = 1e-2  # eps at the end of phase 1 over eps at insertion


def derived_channels(record: RunRecord) -> dict[str, FloatArray]:
    """The residuals and palm distances out of ``task_sigma`` under their own names:
    ``eps_f``, ``eps_m`` ``(n,)`` and ``sigma_P`` ``(n, n_palms)`` (NaN where the task does not
    exist)."""
    if "task_names" not in record:
        return {}
    names = [str(x) for x in record["task_names"]]
    sig = record["task_sigma"]
    n = sig.shape[0]
    out = {
        key: sig[:, names.index(key)].copy() if key in names else np.full(n, np.nan)
        for key in RESIDUALS
    }
    palms = [i for i, name in enumerate(names) if name.startswith("palm_distance")]
    out["sigma_P"] = sig[:, palms].copy()
    return out


def _palm_tasks(sc: ExchangeSystem) -> list[PalmDistance]:
    a, b = sc.data.values["tasks"]["palm_surface"]
    return [PalmDistance(p, (float(a), float(b))) for p in sc.robot.palm_frames]


def clearance_series(
    sc: ExchangeSystem, q: FloatArray, pose_d: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Per row of ``q`` ``(n, nq)``: the smallest fingertip distance [m] (eqs. 34-35) and the
    largest palm-surface ``F`` (eq. 32 around the pose ``pose_d`` ``(n, 3)``; ``F <= 0``
    outside ``S``), ``(n,)`` each, by the formulas of the limit and the task themselves (their
    symbolic forms, :meth:`~hqp_dex.constraints.FingerCollision.pair_expressions` and
    :meth:`~hqp_dex.tasks.PalmDistance.symbolic`, mapped over the rows in one evaluation)."""
    import casadi as ca

    from hqp_dex.robots.symbolic import SymbolicKinematics

    robot = sc.robot
    n = q.shape[0]
    kin = SymbolicKinematics(robot)
    pose = ca.SX.sym("pose", 3)
    c, s = ca.cos(pose[2]), ca.sin(pose[2])
    R_o = ca.vertcat(ca.horzcat(c, -s), ca.horzcat(s, c))
    dist, _ = FingerCollision(robot.finger_frames).pair_expressions(kin)
    palm = [t.symbolic(robot)(kin.q, pose[:2], R_o)[0] for t in _palm_tasks(sc)]
    outs = [ca.mmin(ca.vertcat(*dist)) if dist else ca.SX(math.inf)]
    outs.append(ca.mmax(ca.vertcat(*palm)) if palm else ca.SX(-math.inf))
    f = ca.Function("clearance", [kin.q, pose], outs)
    d_min, F_max = f.map(n)(np.asarray(q, dtype=np.float64).T, np.asarray(pose_d).T)
    return np.asarray(d_min).ravel(), np.asarray(F_max).ravel()


BINDING_BANDS = {
    "joint_limits": math.radians(0.5),
    "collision": 5e-3,
    "palm_surface": 0.02,
    "manipulability": 0.02,
}
"""A constraint *binds* while its margin is below this band (joint limits [rad], fingertip
distance [m], palm surface ``-F``, manipulability ``w - w_bar``)."""


def joint_margins(sc: ExchangeSystem, q: FloatArray) -> FloatArray:
    """Distance of each joint to its safe range of eq. (33) [rad] (negative beyond it) per row
    of ``q``, ``(n, nq)``."""
    lo, hi = safe_joint_ranges(sc.data, sc.robot)
    return np.minimum(q - lo, hi - q)


def constraint_margins(
    sc: ExchangeSystem, q: FloatArray, pose_d: FloatArray, w: FloatArray | None = None
) -> dict[str, FloatArray]:
    """Per row of ``q`` ``(n, nq)``, the margin of each constraint (negative: violated):
    ``joint_limits`` the smallest distance of a joint to its safe range of eq. (33) [rad],
    ``collision`` the smallest fingertip distance minus ``d_s`` (eqs. 34-35) [m],
    ``palm_surface`` ``-F`` of the palm deepest into ``S`` (eq. 32), and, given the
    manipulabilities ``w`` ``(n, N)``, ``manipulability`` the smallest ``w_i - w_bar_i``
    (eqs. 29-30)."""
    from hqp_dex.problems.exchange.build import manipulability_thresholds

    dist, palm = clearance_series(sc, q, pose_d)
    out = {
        "joint_limits": joint_margins(sc, q).min(axis=1),
        "collision": dist - float(sc.data.values["tasks"]["collision_distance"]),
        "palm_surface": -palm,
    }
    if w is not None:
        w_bar = manipulability_thresholds(sc.data, w.shape[1])
        out["manipulability"] = (w - w_bar).min(axis=1)
    return out


def constraint_metrics(
    ref: dict[str, FloatArray], plant: dict[str, FloatArray], dt: float
) -> dict[str, dict[str, float]]:
    """Per constraint, from its margins (:func:`constraint_margins`) on the references
    (``ref``) and on the plant (``plant``) over ticks of ``dt`` [s]: the largest violation and
    its time integral on each, the smallest margin on the references and the time the
    constraint binds there (margin below :data:`BINDING_BANDS`) [s]. Units: those of the
    margins (the integrals times seconds)."""
    out: dict[str, dict[str, float]] = {}
    for name, m in ref.items():
        viol = np.maximum(-m, 0.0)
        entry = {
            "violation_max_reference": float(viol.max()),
            "violation_integral_reference": float(viol.sum() * dt),
            "binding_time_s": float(np.count_nonzero(m < BINDING_BANDS[name]) * dt),
            "margin_min_reference": float(m.min()),
        }
        if name in plant:
            vp = np.maximum(-plant[name], 0.0)
            entry["violation_max_plant"] = float(vp.max())
            entry["violation_integral_plant"] = float(vp.sum() * dt)
        out[name] = entry
    return out


def metrics(sc: ExchangeSystem, record: RunRecord) -> dict[str, Any]:
    """The section 5.1 quantities of a run.

    ``eps_f_initial``/``eps_m_initial`` are the residuals when the tasks first apply (every tip
    in contact); ``..._final`` their values at the end of phase 1 (``handover.start``), after
    which the contact points are fixed and the residuals no longer tasks;
    ``eps_*_time_1e-3_s`` the time after the first value when a residual first falls to
    ``1e-3`` of it (NaN: never in phase 1). Joint-limit margins, fingertip distances and the
    palm surface are given for the plant (``q``) and, with the prefix ``reference_``, for the
    first stage's references (``q_d``), which the hard level of the HQP first stage
    constrains."""
    t = record["t"]
    out: dict[str, Any] = {}
    phase1_end = float(sc.data.values["handover"]["start"])
    before = t < phase1_end
    for key in RESIDUALS:
        if key not in record:
            continue
        col = record[key]
        ok = np.flatnonzero(~np.isnan(col) & before)
        if not ok.size and "task_names" not in record:
            continue
        out[f"{key}_initial"] = float(col[ok[0]]) if ok.size else math.nan
        out[f"{key}_final"] = float(col[ok[-1]]) if ok.size else math.nan
        out[f"{key}_initial_t"] = float(t[ok[0]]) if ok.size else math.nan
        val = math.nan
        if ok.size:
            below = ok[col[ok] <= 1e-3 * col[ok[0]]]
            if below.size:
                val = float(t[below[0]] - t[ok[0]])
        out[f"{key}_time_1e-3_s"] = val
    d_s = float(sc.data.values["tasks"]["collision_distance"])
    pose_d = record["object_pose_desired"]
    margins = {}
    for prefix, key in (("", "q"), ("reference_", "q_d")):
        q = record[key]
        w = record["manipulability"] if key == "q_d" else None  # computed at the references
        m = margins[key] = constraint_margins(sc, q, pose_d, w)
        out[f"{prefix}joint_limit_margin_min_rad"] = float(m["joint_limits"].min())
        out[f"{prefix}joint_limit_margin_min_joint"] = sc.robot.joint_names[
            int(np.argmin(joint_margins(sc, q).min(axis=0)))
        ]
        out[f"{prefix}finger_distance_min_m"] = float(m["collision"].min()) + d_s
        out[f"{prefix}palm_surface_F_max"] = -float(m["palm_surface"].min())
    dt = float(t[1] - t[0]) if t.size > 1 else float(sc.data.values["simulation"]["step"])
    out["constraints"] = constraint_metrics(margins["q_d"], margins["q"], dt)
    return out


def verdict(sc: ExchangeSystem, record: RunRecord, *, handover: bool) -> Verdict:
    """The exchange's success criteria: every tip joins the grasp, no contact is lost, the
    object is not dropped and ends within 5 mm of its desired pose; with secondary tasks the
    residuals fall below 1 % of their value at insertion by the end of phase 1; with the
    handover, the transfer and the release happen. A partial (interrupted) run fails."""
    s = record.summary
    failures = contact_failures(record)
    if s["object_position_error_final_m"] > FINAL_ERROR_MAX:
        failures.append(
            f"the object ends {s['object_position_error_final_m'] * 1e3:.2f} mm from its "
            f"desired position (at most {FINAL_ERROR_MAX * 1e3:g} mm)"
        )
    need_residuals = bool(sc.data.values["success"]["residuals"])
    for key in RESIDUALS:
        if f"{key}_initial" not in s:
            continue
        e0, e1 = s[f"{key}_initial"], s[f"{key}_final"]
        if not (math.isfinite(e0) and math.isfinite(e1)):
            failures.append(f"{key} never applied (the sliding tips never settled)")
        elif need_residuals and e1 > RESIDUAL_RATIO_MAX * e0:
            failures.append(
                f"{key} fell only to {e1 / e0:.2g} of its initial value "
                f"(at most {RESIDUAL_RATIO_MAX:g})"
            )
    if handover:
        phases = {str(p) for p in np.unique(record["phase"])} if record["phase"].size else set()
        for phase in PHASES[1:]:
            if phase not in phases:
                failures.append(f"phase {phase!r} never started")
    return Verdict.of(failures)
