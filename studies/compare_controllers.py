"""The paper's analytical first stage against the hierarchy of QPs, on the same exchange
(or, with ``--scenario bimanual``, the same 3D handover).

Both controllers (and, as a baseline, the HQP first stage with the paper's ``rho(t)`` blending
instead of intermediate desired values) run the whole exchange of ``problems/exchange.toml``
(phase 1 as in the paper, then the handover), on the same plant with the same sensor-noise
seed, in one process. Each run is repeated ``--repeats`` times in alternating order (A B C,
C B A, ...) so that the noise of a shared machine falls alike on every controller; the control
outcome of a repeat is identical (same seed), only the timings differ, and the timing figures
are medians and 99th percentiles over the ticks of all repeats.

Outputs (in ``--out``, default ``studies/results/compare``):

* ``comparison.csv`` and ``comparison.md``: one row per metric, one column per controller;
* ``compare_residuals.png``, ``compare_manipulability.png``, ``compare_margins.png``,
  ``compare_errors.png``, ``compare_qdot.png``: overlays of the runs;
* ``<controller>/run.npz`` and ``summary.json`` of the first repeat of each controller.

With ``--scenario bimanual`` the two controllers (``projection``, ``hqp``) run the 3D handover
of ``problems/bimanual.toml`` instead, and the table has its metrics (:func:`bimanual_metrics`).

Usage::

    python studies/compare_controllers.py
    python studies/compare_controllers.py --scenario bimanual --repeats 1
    python studies/compare_controllers.py --repeats 1 --controllers projection hqp --out cmp
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from tqdm import tqdm

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from hqp_dex.problems.exchange import load_exchange, run_exchange  # noqa: E402
from hqp_dex.problems.exchange.summary import clearance_series, joint_margins  # noqa: E402
from hqp_dex.scenario import load_scenario, run_scenario  # noqa: E402
from hqp_dex.sim.record import RunRecord, pose_errors  # noqa: E402

LABELS = {
    "projection": "projection (eq. 17 + supervisor, rho)",
    "hqp": "HQP (intermediate values)",
    "hqp-rho": "HQP (rho blending)",
}
COLORS = {"projection": "tab:blue", "hqp": "tab:red", "hqp-rho": "tab:green"}
STYLES = {"hqp-rho": "--"}  # the two HQP runs may coincide (see the README): dashed on top


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    return format(v, spec)


def metrics(summary: dict[str, Any], times: dict[str, np.ndarray]) -> list[tuple[str, Any, str]]:
    """The table's rows for one controller: ``(metric, value, format)``."""
    s = summary
    ratio_f = s.get("eps_f_final", math.nan) / s.get("eps_f_initial", math.nan)
    ratio_m = s.get("eps_m_final", math.nan) / s.get("eps_m_initial", math.nan)
    fs, tk = times["first_stage_time"] * 1e6, times["tick_time"] * 1e6
    return [
        ("eps_f: time to 1e-3 of initial [s]", s.get("eps_f_time_1e-3_s"), ".3f"),
        ("eps_m: time to 1e-3 of initial [s]", s.get("eps_m_time_1e-3_s"), ".3f"),
        ("eps_f final (end of phase 1)", s.get("eps_f_final"), ".2e"),
        ("eps_m final (end of phase 1)", s.get("eps_m_final"), ".2e"),
        ("eps_f final / initial", ratio_f, ".2e"),
        ("eps_m final / initial", ratio_m, ".2e"),
        ("manipulability min (all fingers)", min(s["manipulability_min"]), ".3f"),
        ("joint-limit margin min, plant [rad]", s["joint_limit_margin_min_rad"], ".4f"),
        (
            "joint-limit margin min, references [rad]",
            s["reference_joint_limit_margin_min_rad"],
            ".4f",
        ),
        ("fingertip distance min, plant [m]", s["finger_distance_min_m"], ".4f"),
        ("fingertip distance min, references [m]", s["reference_finger_distance_min_m"], ".4f"),
        (
            "palm surface F max, references (<= 0: outside S)",
            s["reference_palm_surface_F_max"],
            ".3f",
        ),
        ("object position error max [mm]", 1e3 * s["object_position_error_max_m"], ".3f"),
        (
            "object orientation error max [deg]",
            math.degrees(s["object_orientation_error_max_rad"]),
            ".3f",
        ),
        ("force error max [N]", s["force_error_max_N"], ".2f"),
        ("contacts lost", s["contacts_lost"], "d"),
        ("object dropped", s["object_dropped"], ""),
        ("largest q_dot jump at a switch [rad/s]", s["qdot_jump_max"], ".4f"),
        ("hard-level violation max (HQP)", s.get("hard_violation_max"), ".1e"),
        ("first-stage time median [us]", float(np.median(fs)), ".0f"),
        ("first-stage time p99 [us]", float(np.percentile(fs, 99)), ".0f"),
        ("controller tick median [us]", float(np.median(tk)), ".0f"),
    ]


def bimanual_metrics(
    summary: dict[str, Any], times: dict[str, np.ndarray]
) -> list[tuple[str, Any, str]]:
    """The table's rows for one controller on the 3D handover."""
    s = summary
    fs, tk = times["first_stage_time"] * 1e6, times["tick_time"] * 1e6
    ps = times["plant_time"] * 1e6
    return [
        ("success", s["success"], ""),
        ("phases reached", len(s["phases_reached"]), "d"),
        ("eps_f at the transfer / first value", s.get("eps_f_ratio"), ".2e"),
        ("eps_m at the transfer / first value", s.get("eps_m_ratio"), ".2e"),
        ("held object position error max [mm]", 1e3 * s["held_position_error_max_m"], ".3f"),
        (
            "held object orientation error max [deg]",
            math.degrees(s["held_orientation_error_max_rad"]),
            ".3f",
        ),
        ("contacts lost", s["contacts_lost"], "d"),
        ("joint beyond its safe range, plant [deg]",
         math.degrees(s["joint_limit_excess_max_rad"]), ".3f"),
        ("joint beyond its safe range, references [rad]",
         s["reference_joint_limit_excess_max_rad"], ".1e"),
        ("fingertip distance min, plant [m]", s["finger_distance_min_m"], ".4f"),
        ("manipulability min (all fingers)", min(s["manipulability_min"]), ".3f"),
        ("hard-level violation max (HQP)", s.get("hard_violation_max"), ".1e"),
        ("first-stage time median [us]", float(np.median(fs)), ".0f"),
        ("controller tick median [us]", float(np.median(tk)), ".0f"),
        ("plant step median [us]", float(np.median(ps)), ".0f"),
        ("wall time / simulated time", s["wall_time_s"] / s["duration_s"], ".1f"),
    ]  # fmt: skip


def line_style(name: str, **kw: Any) -> dict[str, Any]:
    """Line style of a controller's curves (``label`` included unless given)."""
    return {
        "color": COLORS.get(name),
        "ls": STYLES.get(name, "-"),
        "label": LABELS.get(name, name),
    } | kw


def finish(fig: Any, axes: Any, path: Path, *, log: bool = False) -> None:
    """Common axes dressing, the legend on the first axes, and the file."""
    for ax in np.atleast_1d(axes):
        ax.set_xlabel("t [s]")
        ax.grid(True, which="both" if log else "major", alpha=0.3)
    np.atleast_1d(axes)[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_residuals(runs: dict[str, RunRecord], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    for ax, key in zip(axes, ("eps_f", "eps_m"), strict=True):
        for name, r in runs.items():
            ax.semilogy(r["t"], r[key], **line_style(name))
        ax.set_title(f"{key} (eqs. 25-28)")
    finish(fig, axes, path, log=True)


def plot_manipulability(runs: dict[str, RunRecord], w_bar: float, path: Path) -> None:
    N = next(iter(runs.values()))["manipulability"].shape[1]
    fig, axes = plt.subplots(1, N, figsize=(3.2 * N, 3.4), sharey=True, squeeze=False)
    for i, ax in enumerate(axes[0]):
        for name, r in runs.items():
            ax.plot(r["t"], r["manipulability"][:, i], **line_style(name, label=name))
        ax.axhline(w_bar, color="k", ls="--", lw=0.8)
        ax.set_title(f"w_{i + 1} (eq. 29)")
    finish(fig, axes[0], path)


def plot_margins(runs: dict[str, RunRecord], sc: Any, path: Path) -> None:
    d_s = float(sc.data.values["tasks"]["collision_distance"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    for name, r in runs.items():
        q = np.asarray(r["q_d"])
        dist, _ = clearance_series(sc, q, np.asarray(r["object_pose_desired"]))
        margin = joint_margins(sc, q).min(axis=1)
        axes[0].plot(r["t"], np.degrees(margin), **line_style(name))
        axes[1].plot(r["t"], dist, **line_style(name))
    axes[0].axhline(0.0, color="k", ls="--", lw=0.8)
    axes[0].set_title("joint-limit margin min of q_d [deg] (safe range of eq. 33)")
    axes[1].axhline(d_s, color="k", ls="--", lw=0.8)
    axes[1].set_title("fingertip distance min of q_d [m] (d_s dashed)")
    finish(fig, axes, path)


def plot_errors(runs: dict[str, RunRecord], path: Path) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharex=True)
    for name, r in runs.items():
        e, _ = pose_errors(np.asarray(r["object_pose"]), np.asarray(r["object_pose_desired"]))
        axes[0].plot(r["t"], 1e3 * e, **line_style(name))
        f = np.abs(np.asarray(r["force_normal"]) - np.asarray(r["force_desired"]))
        f = np.where(np.asarray(r["in_grasp"]), f, 0.0).max(axis=1)
        axes[1].plot(r["t"], f, **line_style(name, lw=0.8))
    axes[0].set_title("object position error [mm]")
    axes[1].set_title("largest normal-force error of the tips in the grasp [N]")
    finish(fig, axes, path)


def plot_qdot(runs: dict[str, RunRecord], summaries: dict[str, Any], path: Path) -> None:
    fig, ax = plt.subplots(figsize=(11, 3.8))
    for name, r in runs.items():
        qd = np.asarray(r["qdot_command"])
        jump = np.r_[0.0, np.linalg.norm(np.diff(qd, axis=0), axis=1)]
        ax.semilogy(r["t"], np.maximum(jump, 1e-9), **line_style(name, lw=0.7))
        for j in summaries[name]["qdot_jumps"]:
            ax.plot(j["t"], j["jump"], "o", color=COLORS.get(name), ms=5)
    ax.set_title(
        "||q_dot(k+1) - q_dot(k)|| of the commanded joint velocity [rad/s]; dots: switches"
    )
    finish(fig, ax, path, log=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="exchange", choices=["exchange", "bimanual"])
    ap.add_argument(
        "--controllers",
        nargs="+",
        default=None,
        choices=["projection", "hqp", "hqp-rho", "main-task"],
        help="default: projection hqp hqp-rho (exchange), projection hqp (bimanual)",
    )
    ap.add_argument("--repeats", type=int, default=2, help="runs per controller (timing)")
    ap.add_argument(
        "--seed", type=int, default=None, help="sensor-noise seed (default: scenario's)"
    )
    ap.add_argument("--out", type=Path, default=None, help="default studies/results/compare[-3d]")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats should be >= 1 but got {args.repeats}")
    spatial = args.scenario == "bimanual"
    if args.out is None:
        args.out = ROOT / "studies" / "results" / ("compare-3d" if spatial else "compare")
    if args.controllers is None:
        args.controllers = ["projection", "hqp"] if spatial else ["projection", "hqp", "hqp-rho"]
    if spatial and not set(args.controllers) <= {"projection", "hqp"}:
        ap.error(f"the bimanual scenario offers projection and hqp, not {args.controllers}")
    sc = load_scenario("bimanual") if spatial else load_exchange()
    args.out.mkdir(parents=True, exist_ok=True)
    names = list(args.controllers)
    runs: dict[str, RunRecord] = {}
    summaries: dict[str, Any] = {}
    times: dict[str, dict[str, list[np.ndarray]]] = {
        n: {"first_stage_time": [], "tick_time": [], "plant_time": []} for n in names
    }
    order = []
    for k in range(args.repeats):
        order += names if k % 2 == 0 else names[::-1]
    for name in tqdm(order, desc="runs", unit="run"):
        if spatial:
            rec = run_scenario(sc, controller=name, seed=args.seed, progress=False)
        else:
            rec = run_exchange(
                sc,  # type: ignore[arg-type]
                controller=name,
                seed=args.seed,
                progress=False,
                figures=False,
            )
        for key in times[name]:
            times[name][key].append(np.asarray(rec[key]))
        if name not in runs:
            runs[name] = rec
            summaries[name] = rec.summary
            rec.save(args.out / name)
    joined = {n: {k: np.concatenate(v) for k, v in times[n].items()} for n in names}
    rows_of = bimanual_metrics if spatial else metrics
    table = {n: rows_of(summaries[n], joined[n]) for n in names}
    rows = [m for m, _, _ in table[names[0]]]
    with open(args.out / "comparison.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["metric", *names])
        for i, m in enumerate(rows):
            w.writerow([m, *(table[n][i][1] for n in names)])
    lines = [
        "| metric | " + " | ".join(LABELS.get(n, n) for n in names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for i, m in enumerate(rows):
        lines.append(
            f"| {m} | " + " | ".join(_fmt(table[n][i][1], table[n][i][2]) for n in names) + " |"
        )
    md = "\n".join(lines) + "\n"
    (args.out / "comparison.md").write_text(md)
    (args.out / "switches.json").write_text(
        json.dumps({n: summaries[n]["qdot_jumps"] for n in names}, indent=2)
    )
    w_bar = float(sc.data.values["tasks"]["manipulability_threshold"])
    plot_residuals(runs, args.out / "compare_residuals.png")
    plot_manipulability(runs, w_bar, args.out / "compare_manipulability.png")
    if not spatial:  # the exchange's clearances (planar palm surface)
        plot_margins(runs, sc, args.out / "compare_margins.png")
    plot_errors(runs, args.out / "compare_errors.png")
    plot_qdot(runs, summaries, args.out / "compare_qdot.png")
    print(md)
    print(
        f"seed {summaries[names[0]].get('seed')}, {args.repeats} repeat(s); outputs in {args.out}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
