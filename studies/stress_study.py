"""The comparison where constraints bind: the nominal exchange and its stress variants, for the
paper's law with its supervisor and the HQP first stage.

Each scenario file (default: ``problems/exchange.toml`` and every
``problems/exchange-stress-*.toml``) runs for each first stage (``projection``: eq. 17 with the
supervisor of eqs. 20-24; ``hqp``; ``hqp-rho``) on the same plant with the same seed, in one
process. For every run the study measures, per constraint (joint limits of eq. 33, fingertip
distances of eqs. 34-35, the palm surface of eq. 32, the manipulability of eqs. 29-30):

* the largest violation and its time integral, on the references ``q_d`` and on the plant;
* the time it binds (margin below ``BINDING_BANDS`` of ``problems/exchange/summary.py``);

and the success verdict, contacts lost, the largest object and force errors, the largest
commanded-velocity jump at a switch, the time tasks spent out of the stack (the supervisor's
removals, eq. 21, until their re-insertion, eq. 24), the residuals reached and the first-stage
time (median, p99) of the ticks where a constraint binds.

Outputs (in ``--out``, default ``studies/results/stress``):

* ``summary.md``/``summary.csv``: one row per (scenario, controller);
* ``<scenario>/table.md``: one table per scenario (metrics x controllers);
* ``<scenario>/margins.png``: each constraint's margin over time with its bound (0) and the
  supervisor's removals and re-insertions; ``<scenario>/qdot.png``: commanded-velocity jumps;
  ``<scenario>/errors.png``: object and force errors, contacts; ``<scenario>/residuals.png``:
  ``eps_f``, ``eps_m``.

Usage::

    python studies/stress_study.py
    python studies/stress_study.py --jobs 2   # runs in parallel (timings then shared)
    python studies/stress_study.py --controllers projection hqp \\
        --scenarios problems/exchange-stress-joints.toml
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from concurrent.futures import ProcessPoolExecutor, as_completed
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
from hqp_dex.problems.exchange.summary import (  # noqa: E402
    BINDING_BANDS,
    constraint_margins,
)
from hqp_dex.sim.record import RunRecord, load_run  # noqa: E402

if str(ROOT / "studies") not in sys.path:
    sys.path.insert(0, str(ROOT / "studies"))
from compare_controllers import COLORS, finish, line_style  # noqa: E402

CONTROLLERS = ("projection", "hqp", "hqp-rho")
RELEASE_FORCE = 1.0  # [N] below this desired force a tip is being released (sim/metrics.py)
HARD = ("joint_limits", "collision", "palm_surface")  # the HQP stage's hard rows (joints in
# rad, distances in m, the palm surface in F); the manipulability is a level below the
# equilibrium tasks (eqs. 29-30: a task of the paper, not a constraint)
UNITS = {
    "joint_limits": ("deg", math.degrees(1.0)),
    "collision": ("mm", 1e3),
    "palm_surface": ("-F", 1.0),
    "manipulability": ("w - w_bar", 1.0),
}
EQUATIONS = {
    "joint_limits": "eq. 33",
    "collision": "eqs. 34-35",
    "palm_surface": "eq. 32",
    "manipulability": "eqs. 29-30",
}


def default_scenarios() -> list[Path]:
    """The nominal exchange, then its stress variants."""
    problems = ROOT / "problems"
    return [problems / "exchange.toml", *sorted(problems.glob("exchange-stress-*.toml"))]


def label(path: Path) -> str:
    """A scenario's short name: ``nominal`` or the variant's suffix."""
    stem = path.stem
    return "nominal" if stem == "exchange" else stem.removeprefix("exchange-stress-")


def time_out_of_stack(
    summary: dict[str, Any], t: np.ndarray, applicable: dict[str, np.ndarray] | None = None
) -> dict[str, float]:
    """Per task, the time [s] it spent out of the stack after a removal by the supervisor
    (eq. 21) until its re-insertion (eq. 24) or the end of the run, counting only the ticks
    ``t`` where the task is applicable (``applicable``: task -> mask; default: always; the
    equilibrium tasks, for instance, no longer exist after the transfer)."""
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    intervals: dict[str, list[tuple[float, float]]] = {}
    start: dict[str, float] = {}
    for e in summary.get("task_events", []):
        reason = str(e.get("reason", ""))
        if e.get("kind") == "removed" and reason.startswith("eq. (21)"):
            start[e["task"]] = float(e["t"])
        elif e.get("kind") == "inserted" and e.get("task") in start:
            intervals.setdefault(e["task"], []).append((start.pop(e["task"]), float(e["t"])))
    for task, t0 in start.items():
        intervals.setdefault(task, []).append((t0, math.inf))
    out = {}
    for task, spans in intervals.items():
        mask = np.zeros(t.size, dtype=bool)
        for a, b in spans:
            mask |= (t >= a) & (t < b)
        if applicable is not None and task in applicable:
            mask &= applicable[task]
        out[task] = float(np.count_nonzero(mask) * dt)
    return out


def applicable_masks(record: RunRecord) -> dict[str, np.ndarray]:
    """Per task, the ticks where it exists (its recorded value is not NaN)."""
    if "task_names" not in record:
        return {}
    sig = np.asarray(record["task_sigma"])
    return {str(n): ~np.isnan(sig[:, k]) for k, n in enumerate(record["task_names"])}


def removal_events(summary: dict[str, Any]) -> list[tuple[float, str, str]]:
    """The supervisor's removals (eq. 21) and re-insertions (eq. 24): ``(t, kind, task)``."""
    return [
        (float(e["t"]), str(e["kind"]), str(e["task"]))
        for e in summary.get("task_events", [])
        if str(e.get("reason", "")).startswith(("eq. (21)", "eq. (24)"))
    ]


def binding_mask(sc: Any, record: RunRecord) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Per constraint its margins on the references, and the ticks where any binds."""
    m = constraint_margins(
        sc, record["q_d"], record["object_pose_desired"], record["manipulability"]
    )
    binds = np.zeros(record["t"].size, dtype=bool)
    for name, v in m.items():
        binds |= v < BINDING_BANDS[name]
    return m, binds


RES = ("eps_f", "eps_m")


def _num(v: Any) -> float:
    """A summary value as a float (``null`` in a record read back, ``None``: NaN)."""
    return math.nan if v is None else float(v)


def run_metrics(sc: Any, record: RunRecord) -> dict[str, Any]:
    """The study's figures of merit of one run."""
    s = record.summary
    cons = s["constraints"]
    _, binds = binding_mask(sc, record)
    fs = np.asarray(record["first_stage_time"]) * 1e6
    fs_b = fs[binds] if binds.any() else np.array([math.nan])
    bound = {k: v for k, v in cons.items() if v["binding_time_s"] > 0.0}
    out = time_out_of_stack(s, np.asarray(record["t"]), applicable_masks(record))
    ratio = {key: _num(s.get(f"{key}_final")) / _num(s.get(f"{key}_initial")) for key in RES}
    return {
        "success": bool(s["success"]),
        "verdict": s["verdict"],
        "binding": ", ".join(f"{k} {v['binding_time_s']:.2f} s" for k, v in bound.items())
        or "none",
        "violation_ref": max(cons[k]["violation_max_reference"] for k in HARD),
        "violation_ref_integral": sum(cons[k]["violation_integral_reference"] for k in HARD),
        "manipulability_shortfall": cons["manipulability"]["violation_max_reference"],
        "joint_violation_plant_deg": math.degrees(cons["joint_limits"]["violation_max_plant"]),
        "joint_violation_ref_deg": math.degrees(cons["joint_limits"]["violation_max_reference"]),
        "distance_min_plant_m": s["finger_distance_min_m"],
        "palm_F_max_ref": s["reference_palm_surface_F_max"],
        "contacts_lost": int(s["contacts_lost"]),
        "object_error_max_mm": 1e3 * s["object_position_error_max_m"],
        "force_error_max_N": s["force_error_max_N"],
        "qdot_jump_max": s["qdot_jump_max"],
        "hard_violation_max": s.get("hard_violation_max"),
        "out_of_stack_s": sum(out.values()),
        "out_of_stack": ", ".join(f"{k} {v:.2f} s" for k, v in out.items() if v > 0) or "none",
        "eps_f_ratio": ratio["eps_f"],
        "eps_m_ratio": ratio["eps_m"],
        "first_stage_median_us": float(np.median(fs)),
        "first_stage_binding_median_us": float(np.median(fs_b)),
        "first_stage_binding_p99_us": float(np.percentile(fs_b, 99)),
        "constraints": cons,
    }


ROWS: list[tuple[str, str, str]] = [
    ("success", "success", ""),
    ("binding (time on the references)", "binding", "s"),
    ("largest violation of a hard constraint, references", "violation_ref", ".1e"),
    ("its time integral, references", "violation_ref_integral", ".1e"),
    ("manipulability below w_bar max, references", "manipulability_shortfall", ".3f"),
    ("joints beyond the safe range, plant [deg]", "joint_violation_plant_deg", ".3f"),
    ("joints beyond the safe range, references [deg]", "joint_violation_ref_deg", ".3f"),
    ("fingertip distance min, plant [m]", "distance_min_plant_m", ".4f"),
    ("palm surface F max, references (<= 0 outside S)", "palm_F_max_ref", ".3f"),
    ("contacts lost", "contacts_lost", "d"),
    ("object position error max [mm]", "object_error_max_mm", ".2f"),
    ("force error max [N]", "force_error_max_N", ".1f"),
    ("largest q_dot jump at a switch [rad/s]", "qdot_jump_max", ".4f"),
    ("hard-level violation max (HQP)", "hard_violation_max", ".1e"),
    ("time out of the stack after a removal (eq. 21), while applicable", "out_of_stack", "s"),
    ("eps_f end of phase 1 / first", "eps_f_ratio", ".1e"),
    ("eps_m end of phase 1 / first", "eps_m_ratio", ".1e"),
    ("first-stage median, all ticks [us]", "first_stage_median_us", ".0f"),
    ("first-stage median, binding ticks [us]", "first_stage_binding_median_us", ".0f"),
    ("first-stage p99, binding ticks [us]", "first_stage_binding_p99_us", ".0f"),
]


def fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, str):
        return v
    return format(v, spec) if spec not in ("", "s") else str(v)


def scenario_table(results: dict[str, dict[str, Any]]) -> str:
    names = list(results)
    lines = ["| metric | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    for title, key, spec in ROWS:
        lines.append(f"| {title} | " + " | ".join(fmt(results[n][key], spec) for n in names) + " |")
    lines.append("| verdict | " + " | ".join(results[n]["verdict"] for n in names) + " |")
    return "\n".join(lines) + "\n"


SUMMARY_COLUMNS: list[tuple[str, str, str]] = [
    ("success", "success", ""),
    ("binds [s]", "binding", "s"),
    ("hard violation, refs", "violation_ref", ".0e"),
    ("joints beyond, plant [deg]", "joint_violation_plant_deg", ".2f"),
    ("tip distance min, plant [m]", "distance_min_plant_m", ".3f"),
    ("contacts lost", "contacts_lost", "d"),
    ("object err max [mm]", "object_error_max_mm", ".1f"),
    ("q_dot jump max [rad/s]", "qdot_jump_max", ".3f"),
    ("tasks out, sum [s]", "out_of_stack_s", ".2f"),
    ("1st stage binding median/p99 [us]", "", ""),
]


def summary_table(all_results: dict[str, dict[str, dict[str, Any]]]) -> str:
    head = ["scenario", "controller", *(c for c, _, _ in SUMMARY_COLUMNS)]
    lines = ["| " + " | ".join(head) + " |", "|---|" + "---|" * (len(head) - 1)]
    for scen, res in all_results.items():
        for ctrl, r in res.items():
            cells = []
            for _, key, spec in SUMMARY_COLUMNS:
                if not key:
                    a, b = r["first_stage_binding_median_us"], r["first_stage_binding_p99_us"]
                    cells.append(f"{fmt(a, '.0f')} / {fmt(b, '.0f')}")
                else:
                    cells.append(fmt(r[key], spec))
            lines.append(f"| {scen} | {ctrl} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def plot_margins(sc: Any, runs: dict[str, RunRecord], path: Path) -> None:
    """Each binding constraint's margin on the references (solid) and the plant (dotted, where
    the plant has it) with the bound at 0, and the supervisor's removals (v) and re-insertions
    (^); with nothing binding, the two margins the supervisor watches, unzoomed."""
    ref = {ctrl: binding_mask(sc, r)[0] for ctrl, r in runs.items()}
    plant = {
        ctrl: constraint_margins(sc, r["q"], r["object_pose_desired"]) for ctrl, r in runs.items()
    }
    binding = [c for c in UNITS if any(bool(np.any(m[c] < BINDING_BANDS[c])) for m in ref.values())]
    names = binding or ["joint_limits", "collision"]
    fig, axes = plt.subplots(
        1, len(names), figsize=(4.4 * len(names), 3.6), sharex=True, squeeze=False
    )
    for ax, cname in zip(axes[0], names, strict=True):
        unit, scale = UNITS[cname]
        for ctrl, r in runs.items():
            ax.plot(r["t"], scale * ref[ctrl][cname], **line_style(ctrl, lw=1.0))
            if cname in plant[ctrl]:
                ax.plot(
                    r["t"],
                    scale * plant[ctrl][cname],
                    **line_style(ctrl, ls=":", lw=0.8, label=None),
                )
            if ctrl == "projection":
                for t, kind, _task in removal_events(r.summary):
                    ax.axvline(t, color=COLORS[ctrl], lw=0.4, alpha=0.5)
                    ax.plot(t, 0.0, "v" if kind == "removed" else "^", color=COLORS[ctrl], ms=4)
        ax.axhline(0.0, color="k", ls="--", lw=0.8)
        ax.axhspan(0.0, scale * BINDING_BANDS[cname], color="0.85", zorder=0)
        ax.set_title(f"{cname} ({EQUATIONS[cname]}) margin [{unit}]", fontsize=9)
        if binding:  # zoom on the bound
            lo, hi = ax.get_ylim()
            span = 8.0 * scale * BINDING_BANDS[cname]
            ax.set_ylim(max(lo, -span), min(hi, 4 * span))
    fig.suptitle("margins (references solid, plant dotted; grey: binding band)", fontsize=9)
    finish(fig, axes[0], path)


def plot_residuals(runs: dict[str, RunRecord], path: Path) -> None:
    """The unit residuals ``eps_f``, ``eps_m`` (eqs. 25-28) of every run."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharex=True)
    for ax, key in zip(axes, RES, strict=True):
        for ctrl, r in runs.items():
            if key in r:
                ax.semilogy(r["t"], r[key], **line_style(ctrl, lw=0.9))
        ax.set_title(f"{key} (eqs. 25-28)", fontsize=9)
    finish(fig, axes, path, log=True)


def plot_qdot(runs: dict[str, RunRecord], path: Path) -> None:
    """The commanded joint velocity's norm and its change from tick to tick."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), sharex=True)
    for ctrl, r in runs.items():
        qd = np.asarray(r["qdot_command"])
        jump = np.r_[0.0, np.linalg.norm(np.diff(qd, axis=0), axis=1)]
        axes[0].plot(r["t"], np.linalg.norm(qd, axis=1), **line_style(ctrl, lw=0.8))
        axes[1].semilogy(r["t"], np.maximum(jump, 1e-9), **line_style(ctrl, lw=0.6))
    axes[0].set_title("||q_dot|| commanded [rad/s]", fontsize=9)
    axes[1].set_title("||q_dot(k+1) - q_dot(k)|| [rad/s]", fontsize=9)
    finish(fig, axes, path)


def plot_errors(runs: dict[str, RunRecord], path: Path) -> None:
    """Object position error, the largest force error in the grasp, and lost contacts."""
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.6), sharex=True)
    for ctrl, r in runs.items():
        pose, pose_d = np.asarray(r["object_pose"]), np.asarray(r["object_pose_desired"])
        e = 1e3 * np.linalg.norm(pose[:, :2] - pose_d[:, :2], axis=1)
        axes[0].plot(r["t"], e, **line_style(ctrl))
        f_d = np.asarray(r["force_desired"])
        f = np.where(np.asarray(r["in_grasp"]), np.abs(np.asarray(r["force_normal"]) - f_d), 0.0)
        axes[1].plot(r["t"], f.max(axis=1), **line_style(ctrl, lw=0.7))
        # a lost contact as the summary counts it (sim/metrics.py): in the grasp, asked to
        # press (not being released), and out of contact in the plant
        lost = np.asarray(r["in_grasp"]) & ~np.asarray(r["in_contact"]) & (f_d > RELEASE_FORCE)
        axes[2].plot(r["t"], lost.sum(axis=1), **line_style(ctrl, lw=0.9))
    axes[0].set_title("object position error [mm]", fontsize=9)
    axes[1].set_title("largest normal-force error in the grasp [N]", fontsize=9)
    axes[2].set_title("tips in the grasp out of contact (lost contacts)", fontsize=9)
    finish(fig, axes, path)


def run_one(job: tuple[Path, str, int | None, Path]) -> tuple[str, str, dict[str, Any]]:
    """One run of the study (in a worker process or in this one): the record is saved in
    ``out/<scenario>/<controller>``; returns the scenario's label, the controller and the
    run's metrics."""
    path, ctrl, seed, out = job
    sc = load_exchange(path)
    rec = run_exchange(sc, controller=ctrl, seed=seed, progress=False, figures=False)
    rec.save(out / label(path) / ctrl)
    return label(path), ctrl, run_metrics(sc, rec)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", nargs="+", type=Path, default=None)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS), choices=CONTROLLERS)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--out", type=Path, default=ROOT / "studies" / "results" / "stress")
    ap.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="runs in parallel (worker processes); 1 for the timing figures (default)",
    )
    ap.add_argument(
        "--from-records",
        action="store_true",
        help="no runs: rebuild the tables and figures from the records already in --out",
    )
    args = ap.parse_args(argv)
    if args.jobs < 1:
        ap.error(f"--jobs should be >= 1 but got {args.jobs}")
    files = default_scenarios() if args.scenarios is None else list(args.scenarios)
    for f in files:
        if not f.is_file():
            ap.error(f"--scenarios: no such file: {f}")
    args.out.mkdir(parents=True, exist_ok=True)
    # filled in the study's order whatever the order runs finish in
    all_results: dict[str, dict[str, dict[str, Any]]] = {
        label(f): {c: {} for c in args.controllers} for f in files
    }
    jobs = [(f, c, args.seed, args.out) for f in files for c in args.controllers]
    bar = tqdm(total=len(jobs), desc="runs", unit="run")
    if args.from_records:
        for f, ctrl, _, out in jobs:
            rec = load_run(out / label(f) / ctrl)
            all_results[label(f)][ctrl] = run_metrics(load_exchange(f), rec)
            bar.update()
    elif args.jobs == 1:
        for job in jobs:
            scen, ctrl, res = run_one(job)
            all_results[scen][ctrl] = res
            bar.update()
    else:
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            for fut in as_completed([pool.submit(run_one, job) for job in jobs]):
                scen, ctrl, res = fut.result()
                all_results[scen][ctrl] = res
                bar.update()
    bar.close()
    scenes = {f: load_exchange(f) for f in files}
    runs = {f: {c: load_run(args.out / label(f) / c) for c in args.controllers} for f in files}
    for f in files:
        d = args.out / label(f)
        (d / "table.md").write_text(scenario_table(all_results[label(f)]))
        plot_margins(scenes[f], runs[f], d / "margins.png")
        plot_qdot(runs[f], d / "qdot.png")
        plot_residuals(runs[f], d / "residuals.png")
        plot_errors(runs[f], d / "errors.png")
    md = summary_table(all_results)
    (args.out / "summary.md").write_text(md)
    with open(args.out / "summary.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        keys = [k for _, k, _ in ROWS]
        w.writerow(["scenario", "controller", *keys])
        for scen, res in all_results.items():
            for ctrl, r in res.items():
                w.writerow([scen, ctrl, *(r[k] for k in keys)])
    print(md)
    print(f"outputs in {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
