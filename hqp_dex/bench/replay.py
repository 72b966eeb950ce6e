"""Replaying a recording: every recorded hierarchy solved again by every method, cold and
warm-started along the recorded sequence as in the loop (``hqp-dex bench FILE``).

Methods (:func:`method_names`): ``auto`` (the package's default), ``cascade/<backend>`` (the
cascade of QPs with its shortcuts, on each installed backend), ``qp/<backend>`` (one QP per
level on each backend) and ``daqp-hierarchical`` (DAQP's own hierarchical mode, different
semantics: see the README). *Cold*: a solver without warm start (``warm_start=False``: it
keeps nothing from one solve to the next, so a backend's QP objects are set up in every
timed solve); *warm*: one solver per size and kind of solve, along the recorded sequence.
Each method and mode is timed in a pass of its own over the sequence, with the garbage
collector off; the measures below are computed afterwards from the stored solutions.

For each solve: the wall time [us], whether it raised, ``max |x - x_recorded|``, and two
accuracy measures at qpbenchmark's settings (``high_accuracy`` 1e-9, ``mid_accuracy`` 1e-6,
``low_accuracy`` 1e-3):

- *KKT*: the primal residual, dual residual and duality gap, as qpbenchmark defines them, of
  every level QP of the hierarchy (:func:`hqp_dex.bench.level_qps.level_problems`, the levels
  above kept at the recorded, KKT-verified optimum), at ``y = (x, w_k(x))`` with the best
  multipliers for ``y`` (a hierarchy method returns none: non-negative least squares on the
  stationarity condition); a solve succeeds when all three are within ``tau`` on every
  level;
- *lexicographic*: every level's optimum ``sqrt(||A x - b||^2 + ||w||^2)`` within
  ``tau * max(1, reference)`` of an independent high-accuracy reference: one QP per level on
  clarabel called directly, then a crossover to its active set's exact vertex
  (:func:`hqp_dex.bench.level_qps.reference_solve`, the tests' independent formulation).

Aggregates per method, mode and group (``all``, each phase, ticks with free tips moving
(approach, retreat), ticks with secondary equality tasks (a slide), ``transition`` ticks and
``binding`` ticks: a hard-level inequality row at its bound in the recorded solution): success
rates, the shifted geometric mean of the solve times (shift 10 us, relative to the fastest
method of the group; and, as qpbenchmark counts them, with the solves that miss an accuracy at
a time limit of 1 s), p50, p99 and max [us], the rates of solves longer than 1 ms and 0.2 ms,
the largest ``|dx|``, and how often a QP backend was called at all (the cascade often closes
every level by least squares and active-set refinement, so its backends then run the same
code).
"""

from __future__ import annotations

import csv
import gc
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.bench.level_qps import level_problems, reference_solve
from hqp_dex.bench.recording import RecordedHierarchy, read_metadata, read_recording
from hqp_dex.exceptions import HqpDexError, UnknownNameError
from hqp_dex.hqp import HierarchicalSolver, Level, available_solvers

FloatArray = NDArray[np.float64]

__all__ = ["ACCURACIES", "DEADLINES_US", "ReplayResult", "method_names", "replay", "write_report"]

ACCURACIES = {"high_accuracy": 1e-9, "mid_accuracy": 1e-6, "low_accuracy": 1e-3}
"""qpbenchmark's tolerance settings."""
DEADLINES_US = (1000.0, 200.0)
SHIFT_US = 10.0
REFERENCE = "the per-level QPs of hqp_dex.bench.level_qps.reference_solve (clarabel)"
TIME_LIMIT_US = 1e6  # a solve that fails an accuracy counts at this time [us] (qpbenchmark's)
_MAIN_LEVELS = ("hard", "hard: limits beyond reach", "closure")
MODES = ("cold", "warm")


def method_names() -> list[str]:
    """Every method on this machine's backends."""
    backends = [s for s in available_solvers() if s != "daqp-hierarchical"]
    out = ["auto"]
    out += [f"cascade/{b}" for b in backends]
    out += [f"qp/{b}" for b in backends]
    if "daqp-hierarchical" in available_solvers():
        out.append("daqp-hierarchical")
    return out


def _solver(method: str, n: int, *, warm: bool) -> HierarchicalSolver:
    if method == "auto":
        return HierarchicalSolver(n, warm_start=warm)
    if method == "daqp-hierarchical":
        return HierarchicalSolver(n, solver="daqp-hierarchical", warm_start=warm)
    strategy, backend = method.split("/", 1)
    return HierarchicalSolver(n, solver=backend, strategy=strategy, warm_start=warm)


def _residuals(levels: Sequence[Level], x: FloatArray) -> FloatArray:
    """Per level ``sqrt(||A x - b||^2 + ||w||^2)`` with ``w`` the inequality violations."""
    out = np.empty(len(levels))
    for k, lv in enumerate(levels):
        r2 = 0.0
        if lv.m:
            r = lv.A @ x - lv.b
            r2 = float(r @ r)
        if lv.p:
            cx = lv.C @ x
            w = np.maximum(lv.lower - cx, 0.0) + np.maximum(cx - lv.upper, 0.0)
            r2 += float(w @ w)
        out[k] = math.sqrt(r2)
    return out


def _level_kkt(
    problems: Sequence[Any], levels: Sequence[Level], x: FloatArray, tols: Sequence[float]
) -> FloatArray:
    """The largest primal residual, dual residual and duality gap of ``x`` over the level QPs
    of a hierarchy (:func:`hqp_dex.bench.level_qps.level_problems`, the levels above at the
    optima of the recorded, KKT-verified solution), as qpbenchmark measures a QP solver's
    solution, for each tolerance of ``tols``: ``(len(tols), 3)``.

    ``y = (x, w_k(x))`` with the level's slacks. The multipliers, which a hierarchy method
    does not return, are the best ones for ``y`` at each tolerance ``tau``: non-negative ones
    on the inequality rows within ``tau`` of their bound and free ones on the equality rows,
    fitted by non-negative least squares to the stationarity condition
    ``P y + q + G^T z + A^T lam = 0``."""
    from scipy.optimize import nnls

    worst = np.zeros((len(tols), 3))
    for (_, prob), lv in zip(problems, levels, strict=True):
        cx = lv.C @ x
        y = np.concatenate((x, cx - np.clip(cx, lv.lower, lv.upper)))
        r = prob.P @ y + prob.q
        primal = 0.0
        gy = np.zeros(0)
        if prob.G is not None:
            gy = prob.G @ y - prob.h
            primal = max(primal, float(np.max(gy, initial=0.0)))
        if prob.A is not None:
            primal = max(primal, float(np.max(np.abs(prob.A @ y - prob.b))))
        objective = float(y @ prob.P @ y + prob.q @ y)
        for j, tau in enumerate(tols):
            cols = []
            hz = np.zeros(0)
            if prob.G is not None:
                act = gy >= -tau
                cols.append(prob.G[act].T)
                hz = prob.h[act]
            n_act = hz.size
            if prob.A is not None:
                cols += [prob.A.T, -prob.A.T]
            M = np.hstack(cols) if cols else np.zeros((y.size, 0))
            gap_terms = 0.0
            if M.shape[1]:
                try:
                    mult, _ = nnls(
                        np.ascontiguousarray(M), np.ascontiguousarray(-r), maxiter=50 * M.shape[1]
                    )
                except RuntimeError:  # no convergence: no multipliers
                    mult = np.zeros(M.shape[1])
                dual = float(np.max(np.abs(r + M @ mult)))
                gap_terms = float(hz @ mult[:n_act])
                if prob.A is not None:
                    m_eq = prob.A.shape[0]
                    lam = mult[n_act : n_act + m_eq] - mult[n_act + m_eq :]
                    gap_terms += float(prob.b @ lam)
            else:
                dual = float(np.max(np.abs(r)))
            gap = abs(objective + gap_terms)
            worst[j] = np.maximum(worst[j], (primal, dual, gap))
    return worst


def _binding(rec: RecordedHierarchy, tol: float = 1e-9) -> bool:
    """Whether a row of the hard (first) level is at its bound in the recorded solution."""
    if rec.x is None or not rec.levels or not rec.levels[0].p:
        return False
    lv = rec.levels[0]
    cx = lv.C @ rec.x
    return bool(np.any((np.abs(cx - lv.lower) <= tol) | (np.abs(cx - lv.upper) <= tol)))


@dataclass
class ReplayResult:
    """Per-solve results of a replay (one entry per hierarchy, method and mode).

    Attributes:
        rows: One dict per solve: index, tick, t, phase, transition, binding, solve, n, method,
            mode, ok, error, time_us, dx, lex_gap, and ``<accuracy>`` success flags.
        methods: The methods, in order.
        metadata: The recording's metadata.
    """

    rows: list[dict[str, Any]]
    methods: list[str]
    metadata: dict[str, Any]

    def groups(self) -> list[str]:
        """``all``, each phase in order of appearance, ``free tips moving`` (approach or
        retreat rows in the hierarchy), ``secondary equality tasks`` (e.g. the exchange's
        slide under ``eps_f``, ``eps_m``), ``transition``, ``binding``."""
        phases: list[str] = []
        for r in self.rows:
            if r["phase"] not in phases:
                phases.append(r["phase"])
        return [
            "all",
            *phases,
            "free tips moving",
            "secondary equality tasks",
            "transition",
            "binding",
        ]

    def summary(self) -> list[dict[str, Any]]:
        """Per group, mode and method: count, success rates, shifted geometric mean (and its
        ratio to the group's fastest), p50/p99/max [us], deadline-miss rates, largest dx."""
        out: list[dict[str, Any]] = []
        for group in self.groups():
            for mode in MODES:
                block = []
                for m in self.methods:
                    sel = [r for r in self.rows if r["method"] == m and r["mode"] == mode]
                    sel = [r for r in sel if _in_group(r, group)]
                    if not sel:
                        continue
                    t = np.array([r["time_us"] for r in sel])
                    ok = np.array([r["ok"] for r in sel])
                    entry: dict[str, Any] = {
                        "group": group,
                        "mode": mode,
                        "method": m,
                        "solves": len(sel),
                        "failed": int((~ok).sum()),
                    }
                    for name in ACCURACIES:
                        entry[f"success_{name}"] = float(np.mean([r[name] for r in sel]))
                    for name in ACCURACIES:
                        entry[f"lex_{name}"] = float(np.mean([r[f"lex_{name}"] for r in sel]))
                    for key in ("primal", "dual", "duality_gap"):
                        v = [r[key] for r in sel if math.isfinite(r[key])]
                        entry[f"{key}_max"] = float(max(v)) if v else math.nan
                    entry["shgeom_us"] = _shgeom(t)
                    for name in ACCURACIES:  # failures at the time limit, as qpbenchmark does
                        good = np.array([r[name] for r in sel])
                        entry[f"shgeom_{name}_us"] = _shgeom(np.where(good, t, TIME_LIMIT_US))
                    entry["backend_called"] = float(np.mean([r["backend_called"] for r in sel]))
                    entry["p50_us"] = float(np.median(t))
                    entry["p99_us"] = float(np.percentile(t, 99))
                    entry["max_us"] = float(t.max())
                    for d in DEADLINES_US:
                        entry[f"miss_{d:g}us"] = float(np.mean(t > d))
                    dx = [r["dx"] for r in sel if math.isfinite(r["dx"])]
                    entry["dx_max"] = float(max(dx)) if dx else math.nan
                    block.append(entry)
                if block:
                    best = min(e["shgeom_us"] for e in block)
                    for e in block:
                        e["shgeom_ratio"] = e["shgeom_us"] / best if best > 0 else math.nan
                    out += block
                    best_mid = min(e["shgeom_mid_accuracy_us"] for e in block)
                    for e in block:
                        e["shgeom_mid_ratio"] = e["shgeom_mid_accuracy_us"] / best_mid
        return out


def _shgeom(t: FloatArray) -> float:
    """Shifted geometric mean [us] (shift :data:`SHIFT_US`)."""
    return float(np.exp(np.mean(np.log(t + SHIFT_US))) - SHIFT_US)


def _in_group(row: dict[str, Any], group: str) -> bool:
    if group == "all":
        return True
    if group == "free tips moving":
        return bool(row["free_tips"])
    if group == "secondary equality tasks":
        return bool(row["secondary"])
    if group == "transition":
        return bool(row["transition"])
    if group == "binding":
        return bool(row["binding"])
    return bool(row["phase"] == group)


def replay(
    path: str | Path,
    methods: Sequence[str] | None = None,
    *,
    every: int = 1,
    limit: int | None = None,
    kkt: bool = True,
    progress: Callable[[Iterable[Any], int], Iterable[Any]] | None = None,
) -> ReplayResult:
    """Replay a recording with ``methods`` (default: :func:`method_names`).

    Each method and mode is timed in a pass of its own over the sequence, with the garbage
    collector off, so that no other method's work or the measurements below sit between two
    of its solves; the accuracy measures are computed afterwards from the stored solutions.

    Args:
        path: The recording.
        methods: The methods.
        every: Replay the hierarchies of every ``every``-th tick only (both solves of a tick
            with a transition); the warm solvers then start each solve from the previous
            selected tick's.
        limit: At most this many hierarchies.
        kkt: Measure the level QPs' primal and dual residuals and duality gaps (without it the
            KKT flags are all false and only the lexicographic ones are measured).
        progress: Wraps the passes (e.g. a tqdm bar): ``progress(items, total)``.

    Raises:
        RecordingError: not a recording.
        UnknownNameError: an unknown method (the message lists the known ones).
    """
    known = method_names()
    chosen = list(known if methods is None else methods)
    for m in chosen:
        if m not in known:
            raise UnknownNameError("method", m, known)
    if every < 1:
        raise HqpDexError(f"every should be >= 1 but got {every}")
    meta = read_metadata(path)
    records = [r for r in read_recording(path) if r.tick % every == 0 and r.x is not None]
    if limit is not None:
        records = records[: max(int(limit), 0)]
    passes = [(m, mode) for m in chosen for mode in MODES]
    solutions: dict[tuple[str, str], list[tuple[FloatArray | None, float, str, bool]]] = {}
    items: Iterable[Any] = passes
    if progress is not None:
        items = progress(passes, len(passes))
    clock = time.perf_counter
    for method, mode in items:
        out: list[tuple[FloatArray | None, float, str, bool]] = []
        solvers: dict[tuple[int, str], HierarchicalSolver] = {}
        was_enabled = gc.isenabled()
        gc.disable()
        try:
            for rec in records:
                key = (rec.n, rec.solve if mode == "warm" else "")
                sv = solvers.get(key)
                if sv is None:
                    sv = solvers[key] = _solver(method, rec.n, warm=mode == "warm")
                c0 = clock()
                try:
                    sol = sv.solve(rec.levels)
                    us = 1e6 * (clock() - c0)
                    out.append((np.array(sol.x), us, "", _used_backend(sol)))
                except HqpDexError as exc:
                    us = 1e6 * (clock() - c0)
                    out.append((None, us, f"{type(exc).__name__}: {exc}", False))
        finally:
            if was_enabled:
                gc.enable()
        solutions[(method, mode)] = out
    rows: list[dict[str, Any]] = []
    for index, rec in enumerate(records):
        assert rec.x is not None
        try:
            ref = _residuals(rec.levels, reference_solve(rec.levels, rec.n).x)
        except (RuntimeError, HqpDexError):  # the independent reference failed: the recorded
            ref = _residuals(rec.levels, rec.x)  # (KKT-verified) solution stands in
        scale = np.maximum(1.0, ref)
        binding = _binding(rec)
        names = [lv.name for lv in rec.levels]
        free = "free tips" in names  # the HQP stage's level of the approaching/retreating tips
        secondary = any(
            lv.m and lv.name not in _MAIN_LEVELS and lv.name != "free tips" for lv in rec.levels
        )
        problems = level_problems(rec.levels, rec.n, name="h", optimum=rec.x) if kkt else None
        for method, mode in passes:
            x, us, error, backend = solutions[(method, mode)][index]
            row: dict[str, Any] = {
                "index": index,
                "tick": rec.tick,
                "t": rec.t,
                "phase": rec.phase,
                "transition": rec.transition,
                "binding": binding,
                "free_tips": free,
                "secondary": secondary,
                "solve": rec.solve,
                "n": rec.n,
                "method": method,
                "mode": mode,
                "ok": x is not None,
                "error": error,
                "backend_called": backend,
                "time_us": us,
            }
            if x is None:
                row |= {"dx": math.nan, "lex_gap": math.nan}
                row |= {"primal": math.nan, "dual": math.nan, "duality_gap": math.nan}
                row |= dict.fromkeys(ACCURACIES, False)
                row |= {f"lex_{a}": False for a in ACCURACIES}
            else:
                gap = (_residuals(rec.levels, x) - ref) / scale
                row["dx"] = float(np.max(np.abs(x - rec.x)))
                row["lex_gap"] = float(max(gap.max(), 0.0))
                tols = list(ACCURACIES.values())
                kkt_v = _level_kkt(problems, rec.levels, x, tols) if problems else None
                if kkt_v is None:
                    row |= {"primal": math.nan, "dual": math.nan, "duality_gap": math.nan}
                else:  # reported at the high accuracy's active set
                    primal, dual, dgap = (float(v) for v in kkt_v[0])
                    row |= {"primal": primal, "dual": dual, "duality_gap": dgap}
                for j, (name, tau) in enumerate(ACCURACIES.items()):
                    row[f"lex_{name}"] = bool(gap.max() <= tau)
                    row[name] = bool(kkt_v is not None and np.all(kkt_v[j] <= tau))
            rows.append(row)
    return ReplayResult(rows, chosen, meta)


def _used_backend(sol: Any) -> bool:
    """Whether a QP backend solved a level (the cascade often closes its levels by least
    squares and active-set refinement alone)."""
    return any(getattr(r, "backend", "") for r in getattr(sol, "records", ()))


def _style(method: str, k: int) -> dict[str, Any]:
    """Line style of a method: ``auto`` black, the cascade solid, one QP per level dashed,
    DAQP hierarchical dotted; colours by backend."""
    colours = [
        "tab:blue",
        "tab:orange",
        "tab:green",
        "tab:red",
        "tab:purple",
        "tab:brown",
        "tab:pink",
        "tab:gray",
        "tab:olive",
        "tab:cyan",
    ]
    if method == "auto":
        return {"color": "k", "lw": 2.0, "ls": "-"}
    if method == "daqp-hierarchical":
        return {"color": "k", "lw": 1.4, "ls": ":"}
    family, backend = method.split("/", 1)
    backends = [s for s in available_solvers() if s != "daqp-hierarchical"]
    c = colours[backends.index(backend) % len(colours)] if backend in backends else colours[k % 10]
    return {"color": c, "lw": 1.2, "ls": "-" if family == "cascade" else "--"}


def _fmt(v: float, digits: int = 1) -> str:
    return "n/a" if not math.isfinite(v) else f"{v:.{digits}f}"


def write_report(result: ReplayResult, out: str | Path) -> list[Path]:
    """Write ``replay.csv`` and ``replay.parquet`` (every solve), ``summary.csv``,
    ``report.md``, ``performance_profile.png`` and ``time_cdf.png`` into ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow as pa
    import pyarrow.parquet as pq

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    paths = []
    keys = list(result.rows[0]) if result.rows else []
    with (d / "replay.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(result.rows)
    paths.append(d / "replay.csv")
    pq.write_table(pa.Table.from_pylist(result.rows), d / "replay.parquet")
    paths.append(d / "replay.parquet")
    summary = result.summary()
    with (d / "summary.csv").open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(summary[0]) if summary else ["group"])
        w.writeheader()
        w.writerows(summary)
    paths.append(d / "summary.csv")
    meta = result.metadata
    lines = [
        f"# Replay of a recording: {meta.get('scenario')} with the {meta.get('controller')} "
        "controller",
        "",
        f"{len({r['index'] for r in result.rows})} hierarchies, methods: "
        f"{', '.join(result.methods)}. KKT: success rate at qpbenchmark's high, mid and low "
        "accuracy (1e-9, 1e-6, 1e-3) on the primal and dual residuals and the duality gap of "
        "every level QP (the levels above at the recorded optimum). Lex.: every level optimum "
        f"within tau x max(1, reference) of the reference ({REFERENCE}). Shifted geometric "
        f"mean with shift {SHIFT_US:g} us, ratio to the fastest of the group.",
        "",
    ]
    for group in result.groups():
        for mode in MODES:
            block = [e for e in summary if e["group"] == group and e["mode"] == mode]
            if not block:
                continue
            lines += [
                f"## {group}, {mode} ({block[0]['solves']} solves)",
                "",
                "| method | KKT high / mid / low | lex. high / mid / low | max primal, dual, gap "
                "| shgeom [us] (ratio) | shgeom, mid, fail = 1 s (ratio) | p50 | p99 | max "
                "| > 1 ms | > 0.2 ms | max abs dx | QP backend called |",
                "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
            ]
            for e in sorted(block, key=lambda e: e["shgeom_us"]):
                kkt = " / ".join(f"{e[f'success_{a}']:.3f}" for a in ACCURACIES)
                lex = " / ".join(f"{e[f'lex_{a}']:.3f}" for a in ACCURACIES)
                res = ", ".join(f"{e[f'{k}_max']:.0e}" for k in ("primal", "dual", "duality_gap"))
                lines.append(
                    f"| {e['method']} | {kkt} | {lex} | {res} | "
                    f"{_fmt(e['shgeom_us'])} ({e['shgeom_ratio']:.2f}) | "
                    f"{_fmt(e['shgeom_mid_accuracy_us'])} ({e['shgeom_mid_ratio']:.2f}) | "
                    f"{_fmt(e['p50_us'])} | {_fmt(e['p99_us'])} | {_fmt(e['max_us'])} | "
                    f"{e['miss_1000us']:.3f} | {e['miss_200us']:.3f} | {e['dx_max']:.1e} | "
                    f"{e['backend_called']:.3f} |"
                )
            lines.append("")
    (d / "report.md").write_text("\n".join(lines) + "\n")
    paths.append(d / "report.md")
    # performance profile (all, each mode): fraction solved within a factor of the best time
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, mode in zip(axes, MODES, strict=True):
        times: dict[str, dict[int, float]] = {}
        for r in result.rows:
            if r["mode"] == mode:
                ok = r["ok"] and r["mid_accuracy"]
                times.setdefault(r["method"], {})[r["index"]] = r["time_us"] if ok else math.inf
        idx = sorted({i for v in times.values() for i in v})
        if idx:
            T = np.array([[times[m].get(i, math.inf) for i in idx] for m in result.methods])
            best = np.min(T, axis=0)
            ratio = T / best[None, :]
            taus = np.logspace(0, 3, 200)
            for k, m in enumerate(result.methods):
                frac = [np.mean(ratio[k] <= tau) for tau in taus]
                ax.semilogx(taus, frac, label=m, **_style(m, k))
        ax.set(
            xlabel="within this factor of the fastest",
            title=f"performance profile, {mode} (mid accuracy)",
        )
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("fraction of hierarchies")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(d / "performance_profile.png", dpi=110)
    plt.close(fig)
    paths.append(d / "performance_profile.png")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    for ax, mode in zip(axes, MODES, strict=True):
        for k, m in enumerate(result.methods):
            t = np.sort(
                [r["time_us"] for r in result.rows if r["mode"] == mode and r["method"] == m]
            )
            if t.size:
                ax.semilogx(t, np.arange(1, t.size + 1) / t.size, label=m, **_style(m, k))
        for dl in DEADLINES_US:
            ax.axvline(dl, color="k", ls="--", lw=0.8)
        ax.set(xlabel="solve time [us]", title=f"solve-time CDF, {mode} (dashed: 0.2, 1 ms)")
        ax.grid(alpha=0.3, which="both")
    axes[0].set_ylabel("fraction of solves")
    axes[1].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(d / "time_cdf.png", dpi=110)
    plt.close(fig)
    paths.append(d / "time_cdf.png")
    return paths
