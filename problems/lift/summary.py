"""The lift scenario's summary: the slide of tip 3, the object's final pose against the end of
the motion, the joint-limit margins and fingertip distances, its success criteria and its
figure."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hqp_dex.constraints import finger_distances
from hqp_dex.problems.lift.build import LiftSystem
from hqp_dex.problems.lift.controllers import trajectory
from hqp_dex.robots.robot import RobotModel
from hqp_dex.scenario import Verdict
from hqp_dex.scenario.grasp import contact_failures
from hqp_dex.sim.record import RunRecord

__all__ = ["metrics", "verdict"]

FINAL_POSITION_MAX = 3e-3  # [m] object position error at the end, against the motion's end
FINAL_ANGLE_MAX = math.radians(1.0)
TRACKING_MAX = 1e-2  # [m] object position error along the motion


def _slider(sc: LiftSystem) -> int:
    return int(sc.data.values["slide"]["finger"]) - 1


def _slide_error(sc: LiftSystem, xi: np.ndarray) -> np.ndarray:
    target = float(sc.data.values["slide"]["target"])
    return np.remainder(xi - target + math.pi, 2.0 * math.pi) - math.pi


def metrics(sc: LiftSystem, record: RunRecord) -> dict[str, Any]:
    """The lift's quantities: the slide (final chart coordinate of the sliding tip's reference
    contact point and its error to the target, when it first came within the tolerance), the
    object's final pose against the end of the motion, joint-limit margins of the plant and
    of the references, and the smallest fingertip distance."""
    t = record["t"]
    out: dict[str, Any] = {}
    i = _slider(sc)
    xi = record["eta_d"][:, i, 0]
    err = _slide_error(sc, xi)
    tol = float(sc.data.values["slide"]["tolerance"])
    out["slide_xi_final_rad"] = float(xi[-1])
    out["slide_error_final_rad"] = float(err[-1])
    joined = record["in_grasp"][:, i]
    inside = np.flatnonzero(joined & (np.abs(err) <= tol))
    out["slide_reached_s"] = float(t[inside[0]]) if inside.size else None
    x, y, phi = trajectory(sc).final_pose()
    pose = record["object_pose"][-1]
    out["final_pose_target"] = [x, y, phi]
    out["final_position_error_m"] = float(math.hypot(pose[0] - x, pose[1] - y))
    out["final_angle_error_rad"] = float(abs(math.remainder(pose[2] - phi, 2.0 * math.pi)))
    out["rotation_final_rad"] = float(pose[2] - record["object_pose"][0, 2])
    lo, hi = sc.data.values["limits"]["safe_joint_range"]
    model = RobotModel(sc.robot.model, sc.robot.space, sc.robot.finger_frames, sc.robot.palm_frames)
    for prefix, key in (("", "q"), ("reference_", "q_d")):
        q = record[key]
        out[f"{prefix}joint_limit_margin_min_rad"] = float(np.minimum(q - lo, hi - q).min())
        dmin = math.inf
        for qk in q[:: max(1, q.shape[0] // 500)]:  # every few ticks: a slowly varying distance
            model.update(qk)
            dmin = min(dmin, float(finger_distances(model, model.finger_frames).min()))
        out[f"{prefix}finger_distance_min_m"] = dmin
    return out


def verdict(sc: LiftSystem, record: RunRecord) -> Verdict:
    """The lift's success criteria: every tip joins, no contact is lost, the object is not
    dropped, it follows the motion within 1 cm and ends within 3 mm and 1 deg of the motion's
    end, and the sliding tip's contact point ends within the tolerance of its target. A run
    interrupted, or shorter than the motion, fails."""
    s = record.summary
    failures = contact_failures(record)
    t = record["t"]
    end = float(sc.data.values["motion"]["end"])
    if not t.size or t[-1] < end:
        failures.append(f"the run ended before the motion (at {end:g} s)")
    if s["object_position_error_max_m"] > TRACKING_MAX:
        failures.append(
            f"the object strayed {s['object_position_error_max_m'] * 1e3:.1f} mm from its "
            f"desired motion (at most {TRACKING_MAX * 1e3:g} mm)"
        )
    if s["final_position_error_m"] > FINAL_POSITION_MAX:
        failures.append(
            f"the object ends {s['final_position_error_m'] * 1e3:.2f} mm from the end of the "
            f"motion (at most {FINAL_POSITION_MAX * 1e3:g} mm)"
        )
    if s["final_angle_error_rad"] > FINAL_ANGLE_MAX:
        failures.append(
            f"the object ends {math.degrees(s['final_angle_error_rad']):.2f} deg from the end "
            f"of the motion (at most {math.degrees(FINAL_ANGLE_MAX):g} deg)"
        )
    tol = float(sc.data.values["slide"]["tolerance"])
    if abs(s["slide_error_final_rad"]) > tol:
        failures.append(
            f"tip {_slider(sc) + 1}'s contact point ends "
            f"{math.degrees(abs(s['slide_error_final_rad'])):.2f} deg of chart from its target "
            f"(at most {math.degrees(tol):g} deg)"
        )
    return Verdict.of(failures)
