"""Controller tick of the exchange scenario, side by side for two checkouts of the project.

Shows whether a refactor makes the controller tick slower: the current tree (the checkout this
script lies in) and, with ``--baseline DIR``, an older checkout (e.g. a ``git worktree`` of the
commit before the refactor) run the same closed-loop exchange, in one invocation, on the same
machine, in an interleaved order.

Every measurement is one fresh subprocess (``sys.executable -c SNIPPET``, working directory the
checkout, the checkout first on ``sys.path``) that imports ``run_exchange`` from
``hqp_dex.problems.exchange`` (the current layout) or, when that module does not exist, from
``problems.exchange`` (the layout before the ``hqp_dex.problems`` namespace), runs one exchange
(the scenario's full default duration unless ``--duration``) and prints, as JSON, the median and
99th percentile [us] of the three wall-clock channels of the run record (``tick_time``: the
controller's tick; ``first_stage_time``: its first stage; ``plant_time``: one plant step), the
number of ticks and the final joint vector ``q``. The subprocess reports where ``hqp_dex`` and
the scenario module were imported from and the parent checks that both lie inside the checkout
(an editable install of the other tree must not be measured instead).

Runs alternate between the trees as current, baseline, baseline, current, ... over the
controllers and repeats (an ABBA order), so that a slow drift of the shared machine affects both
trees alike. Nothing is dropped: every run is listed, a failing run stops the benchmark with its
output, anything a run writes besides its JSON is printed, and warm-up runs (``--warmup``, none by
default) are listed as such and left out of the medians.

Printed (Markdown): every run; per (controller, tree) the median over the repeats of the per-run
medians (and of the per-run 99th percentiles of the tick) with the ratio current / baseline of
the tick, first-stage and plant-step medians, and the paired tick ratios of each repeat; and the
trajectory check: the largest ``|q_final - q_final'|`` between the trees (and between the repeats
of one tree), which is 0 for a pure refactor (every channel but the timings is reproducible
exactly for one scenario and seed), plus whether the whole ``q`` histories are bit-identical.

With ``--backends c vm python`` the same runs compare the loop's backends of the current
checkout instead (``run_exchange(backend=...)``: the plant step and the second stage compiled,
through CasADi's VM, or in Pinocchio/numpy); the ratios are against the first backend named.
``--command-repeats K`` also times the whole ``hqp-dex run exchange`` command, figures
included, K times per backend and controller (fresh processes, alternating order), and
``--compile-time`` the generation and compilation of the loop's functions into an empty cache.

Usage::

    python studies/bench_tick.py --backends python vm c --command-repeats 3 --compile-time
    python studies/bench_tick.py                                  # the current tree alone
    python studies/bench_tick.py --baseline /tmp/baseline --repeats 3
    python studies/bench_tick.py --baseline ../old --controllers hqp --duration 2 --out tick.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tqdm import tqdm

CURRENT = "current"
BASELINE = "baseline"
CONTROLLERS = ("projection", "hqp", "main-task")
CHANNELS = ("tick_time", "first_stage_time", "plant_time")
MARKER = "BENCH_TICK_JSON "

# Run in a fresh interpreter: argv[1] is a JSON object {checkout, controller, duration}.
SNIPPET = """
import json, sys
spec = json.loads(sys.argv[1])
sys.path.insert(0, spec["checkout"])
# An editable install of the project maps hqp_dex.* onto its own tree for whatever the
# checkout lacks (hqp_dex.problems in an old checkout): without its finder, only the checkout.
editable = [f for f in sys.meta_path if getattr(f, "__module__", "").startswith("__editable__")]
sys.meta_path[:] = [f for f in sys.meta_path if f not in editable]
import hashlib, os, time
import numpy as np
import hqp_dex
try:
    from hqp_dex.problems.exchange import run_exchange
    api = "hqp_dex.problems.exchange"
except ModuleNotFoundError as exc:
    if exc.name not in ("hqp_dex.problems", "hqp_dex.problems.exchange"):
        raise
    from problems.exchange import run_exchange
    api = "problems.exchange"
kw = {"backend": spec["backend"]} if spec.get("backend") else {}
t0 = time.perf_counter()
rec = run_exchange(
    controller=spec["controller"], duration=spec["duration"], progress=False, figures=False,
    **kw,
)
wall = time.perf_counter() - t0
out = {
    "api": api,
    "hqp_dex_file": hqp_dex.__file__,
    "scenario_file": sys.modules[run_exchange.__module__].__file__,
    "editable_finders_removed": [repr(f) for f in editable],
    "project_modules": {
        name: os.path.realpath(m.__file__)
        for name, m in list(sys.modules.items())
        if name.split(".")[0] in ("hqp_dex", "problems", "sim")
        and getattr(m, "__file__", None)
    },
    "ticks": int(rec["tick_time"].size),
    "backend": rec.summary.get("backend", "python"),
    "loop_s": float(rec.summary["wall_time_s"]),
    "partial": bool(rec.summary.get("partial", False)),
    "wall_s": wall,
    "q_final": [float(x) for x in rec["q"][-1]],
    "q_sha256": hashlib.sha256(np.ascontiguousarray(rec["q"]).tobytes()).hexdigest(),
}
for name in CHANNELS_PLACEHOLDER:
    x = np.asarray(rec[name], dtype=float) * 1e6
    out[name] = {
        "median_us": float(np.median(x)),
        "p99_us": float(np.percentile(x, 99)),
        "nonfinite": int(np.count_nonzero(~np.isfinite(x))),
    }
print(MARKER_PLACEHOLDER + json.dumps(out), flush=True)
""".replace("CHANNELS_PLACEHOLDER", repr(CHANNELS)).replace("MARKER_PLACEHOLDER", repr(MARKER))


@dataclass(frozen=True)
class Job:
    """One subprocess run."""

    index: int
    tree: str
    checkout: Path
    controller: str
    repeat: int  # -1 for a warm-up run
    duration: float | None
    backend: str | None = None  # None: the checkout's default


@dataclass
class Run:
    """The JSON one run printed, with its job."""

    job: Job
    data: dict[str, Any]
    dq_other: float | None = None  # max |q_final - q_final| against the other tree's pair run
    dq_same: float | None = None  # ... against the first measured run of the same tree
    notes: list[str] = field(default_factory=list)

    def median(self, channel: str) -> float:
        return float(self.data[channel]["median_us"])

    def p99(self, channel: str) -> float:
        return float(self.data[channel]["p99_us"])

    @property
    def q_final(self) -> list[float]:
        return [float(x) for x in self.data["q_final"]]


class BenchError(RuntimeError):
    """A run failed or measured something other than its checkout."""


def schedule(
    trees: dict[str, Path],
    controllers: Sequence[str],
    repeats: int,
    warmup: int,
    duration: float | None,
    backends: dict[str, str | None] | None = None,
) -> list[Job]:
    """The run order: warm-ups first, then for each repeat and controller a pair of runs whose
    order (current, baseline) or (baseline, current) flips from one pair to the next and from one
    repeat to the next, so that the whole sequence reads C B B C C B ... for every number of
    controllers and each controller sees both orders."""
    names = list(trees)
    plan: list[tuple[str, str, int]] = []
    for w in range(warmup):
        for j, c in enumerate(controllers):
            pair = names if (w + j) % 2 == 0 else names[::-1]
            plan += [(tree, c, -1) for tree in pair]
    for r in range(repeats):
        for j, c in enumerate(controllers):
            pair = names if (r + j) % 2 == 0 else names[::-1]
            plan += [(tree, c, r) for tree in pair]
    backends = backends or {}
    return [
        Job(i, tree, trees[tree], c, r, duration, backends.get(tree))
        for i, (tree, c, r) in enumerate(plan, start=1)
    ]


def run_job(job: Job, timeout: float) -> Run:
    """Run one job in a fresh interpreter and check where it imported the project from."""
    spec = json.dumps(
        {
            "checkout": str(job.checkout),
            "controller": job.controller,
            "duration": job.duration,
            "backend": job.backend,
        }
    )
    try:
        proc = subprocess.run(
            [sys.executable, "-c", SNIPPET, spec],
            cwd=job.checkout,
            capture_output=True,
            text=True,
            timeout=timeout,
            check=False,
        )
    except subprocess.TimeoutExpired as exc:
        raise BenchError(f"run {job.index} ({job.tree}, {job.controller}) timed out") from exc
    lines = proc.stdout.splitlines()
    payload = [ln for ln in lines if ln.startswith(MARKER)]
    if proc.returncode != 0 or len(payload) != 1:
        raise BenchError(
            f"run {job.index} ({job.tree} {job.checkout}, {job.controller}) failed with exit "
            f"code {proc.returncode}\n--- stdout ---\n{proc.stdout}\n--- stderr ---\n{proc.stderr}"
        )
    data: dict[str, Any] = json.loads(payload[0][len(MARKER) :])
    run = Run(job, data)
    root = job.checkout.resolve()
    files = {"hqp_dex": data["hqp_dex_file"], "run_exchange": data["scenario_file"]}
    files |= data["project_modules"]
    for key, file in files.items():
        if not Path(file).resolve().is_relative_to(root):
            raise BenchError(
                f"run {job.index} ({job.tree}): {key} from {file}, not inside {root}; the "
                "subprocess imported another copy of the project"
            )
    other = [ln for ln in lines if not ln.startswith(MARKER)]
    if other:
        run.notes.append("stdout: " + "\n".join(other))
    if proc.stderr.strip():
        run.notes.append("stderr: " + proc.stderr.rstrip())
    if data["partial"]:
        run.notes.append("partial record (the run was interrupted)")
    for name in CHANNELS:
        if data[name]["nonfinite"]:
            run.notes.append(f"{name}: {data[name]['nonfinite']} non-finite samples")
    return run


def max_abs_diff(a: Sequence[float], b: Sequence[float]) -> float:
    """``max |a - b|`` (infinite when the lengths differ)."""
    if len(a) != len(b):
        return float("inf")
    return max((abs(x - y) for x, y in zip(a, b, strict=True)), default=0.0)


def compare_trajectories(runs: list[Run]) -> None:
    """Fill ``dq_other`` (against the other tree's run of the same controller and repeat) and
    ``dq_same`` (against the first measured run of the same tree and controller)."""
    measured = [r for r in runs if r.job.repeat >= 0]
    first: dict[tuple[str, str], Run] = {}
    for r in measured:
        first.setdefault((r.job.tree, r.job.controller), r)
        r.dq_same = max_abs_diff(r.q_final, first[(r.job.tree, r.job.controller)].q_final)
    for r in measured:
        pair = [
            o
            for o in measured
            if o.job.tree != r.job.tree
            and o.job.controller == r.job.controller
            and o.job.repeat == r.job.repeat
        ]
        if pair:
            r.dq_other = max_abs_diff(r.q_final, pair[0].q_final)


def fmt(x: float | None, digits: int = 0) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def fmt_dq(x: float | None) -> str:
    return "-" if x is None else f"{x:.1e}"


def markdown(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table, columns padded to their width."""
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    line = [
        "| " + " | ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)) + " |",
        "|" + "|".join("-" * (w + 2) for w in widths) + "|",
    ]
    line += [
        "| " + " | ".join(c.rjust(w) for c, w in zip(r, widths, strict=True)) + " |" for r in rows
    ]
    return "\n".join(line)


def runs_table(runs: list[Run]) -> str:
    header = [
        "#",
        "tree",
        "controller",
        "repeat",
        "ticks",
        "tick med [us]",
        "tick p99 [us]",
        "first stage med [us]",
        "plant med [us]",
        "run [s]",
        "max|dq| other tree",
        "max|dq| same tree",
    ]
    rows = [
        [
            str(r.job.index),
            r.job.tree,
            r.job.controller,
            "warm-up" if r.job.repeat < 0 else str(r.job.repeat + 1),
            str(r.data["ticks"]),
            fmt(r.median("tick_time")),
            fmt(r.p99("tick_time")),
            fmt(r.median("first_stage_time")),
            fmt(r.median("plant_time")),
            fmt(r.data["wall_s"], 1),
            fmt_dq(r.dq_other),
            fmt_dq(r.dq_same),
        ]
        for r in runs
    ]
    return markdown(header, rows)


def summarise(
    runs: list[Run], trees: Sequence[str], controllers: Sequence[str], reference: str = BASELINE
) -> list[dict[str, Any]]:
    """Per (controller, tree): medians over the measured runs and the ratios tree /
    ``reference`` (the baseline checkout, or one backend)."""
    out: list[dict[str, Any]] = []
    for c in controllers:
        group = {t: [r for r in runs if r.job.controller == c and r.job.tree == t] for t in trees}
        group = {t: [r for r in g if r.job.repeat >= 0] for t, g in group.items()}
        med = {
            t: {ch: statistics.median(r.median(ch) for r in g) for ch in CHANNELS}
            for t, g in group.items()
        }
        for t in trees:
            g = group[t]
            row: dict[str, Any] = {
                "controller": c,
                "tree": t,
                "checkout": str(g[0].job.checkout),
                "runs": len(g),
                "ticks": "/".join(sorted({str(r.data["ticks"]) for r in g})),
                "tick_median_us": med[t]["tick_time"],
                "tick_p99_us": statistics.median(r.p99("tick_time") for r in g),
                "tick_run_min_us": min(r.median("tick_time") for r in g),
                "tick_run_max_us": max(r.median("tick_time") for r in g),
                "first_stage_median_us": med[t]["first_stage_time"],
                "plant_median_us": med[t]["plant_time"],
                "loop_median_s": statistics.median(float(r.data.get("loop_s", "nan")) for r in g),
                "tick_ratio": None,
                "first_stage_ratio": None,
                "plant_ratio": None,
                "paired_tick_ratios": "",
                "max_dq_other_tree": None,
                "max_dq_same_tree": max(r.dq_same or 0.0 for r in g),
            }
            if t != reference and reference in group:
                base = med[reference]
                row["tick_ratio"] = med[t]["tick_time"] / base["tick_time"]
                row["first_stage_ratio"] = med[t]["first_stage_time"] / base["first_stage_time"]
                row["plant_ratio"] = med[t]["plant_time"] / base["plant_time"]
                paired = [
                    r.median("tick_time") / b.median("tick_time")
                    for r in g
                    for b in group[reference]
                    if b.job.repeat == r.job.repeat
                ]
                row["paired_tick_ratios"] = " ".join(f"{p:.3f}" for p in paired)
            if len(group) > 1:
                row["max_dq_other_tree"] = max(
                    (r.dq_other for r in g if r.dq_other is not None), default=None
                )
            out.append(row)
    return out


def summary_table(summary: list[dict[str, Any]]) -> str:
    header = [
        "controller",
        "tree",
        "runs",
        "ticks",
        "tick med [us]",
        "(run min-max)",
        "tick p99 [us]",
        "first stage med [us]",
        "plant med [us]",
        "tick ratio",
        "first stage ratio",
        "plant ratio",
        "paired tick ratios",
        "loop [s]",
    ]
    rows = [
        [
            s["controller"],
            s["tree"],
            str(s["runs"]),
            s["ticks"],
            fmt(s["tick_median_us"]),
            f"{s['tick_run_min_us']:.0f}-{s['tick_run_max_us']:.0f}",
            fmt(s["tick_p99_us"]),
            fmt(s["first_stage_median_us"]),
            fmt(s["plant_median_us"]),
            fmt(s["tick_ratio"], 3),
            fmt(s["first_stage_ratio"], 3),
            fmt(s["plant_ratio"], 3),
            s["paired_tick_ratios"] or "-",
            fmt(s["loop_median_s"], 2),
        ]
        for s in summary
    ]
    return markdown(header, rows)


def trajectory_lines(runs: list[Run], controllers: Sequence[str], two_trees: bool) -> list[str]:
    """Per controller: the largest final-``q`` differences and whether the ``q`` histories of all
    its measured runs are bit-identical."""
    out = []
    for c in controllers:
        g = [r for r in runs if r.job.controller == c and r.job.repeat >= 0]
        same = max(r.dq_same or 0.0 for r in g)
        hashes = {r.data["q_sha256"] for r in g}
        text = f"- {c}: max |q_final diff| between repeats of one tree {same:.1e}"
        if two_trees:
            other = max(r.dq_other for r in g if r.dq_other is not None)
            text += f", between the trees {other:.1e}"
        text += "; q histories of all runs " + (
            "bit-identical" if len(hashes) == 1 else f"differ ({len(hashes)} distinct)"
        )
        out.append(text)
    return out


def git_describe(checkout: Path) -> str:
    """The checkout's commit (``+dirty`` with uncommitted changes); read-only git calls."""
    try:
        head = subprocess.run(
            ["git", "-C", str(checkout), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(checkout), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown commit"
    return head + ("+dirty" if dirty else "")


def machine_facts() -> list[str]:
    model = "unknown"
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                model = ln.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = str(len(os.sched_getaffinity(0)))
    except AttributeError:
        usable = "?"
    threads = {k: v for k, v in os.environ.items() if k.endswith("_NUM_THREADS")}
    return [
        f"- machine: {os.cpu_count()} CPUs ({usable} usable), {model}",
        f"- python {platform.python_version()} ({sys.executable}), {platform.platform()}",
        f"- thread settings: {threads or 'none set'}",
    ]


def load_average() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def run_rows(runs: list[Run]) -> list[dict[str, Any]]:
    rows = []
    for r in runs:
        row: dict[str, Any] = {
            "index": r.job.index,
            "tree": r.job.tree,
            "checkout": str(r.job.checkout),
            "controller": r.job.controller,
            "repeat": r.job.repeat + 1 if r.job.repeat >= 0 else "warm-up",
            "ticks": r.data["ticks"],
            "api": r.data["api"],
        }
        for ch in CHANNELS:
            row[f"{ch}_median_us"] = r.median(ch)
            row[f"{ch}_p99_us"] = r.p99(ch)
        row |= {
            "run_s": r.data["wall_s"],
            "max_dq_other_tree": r.dq_other,
            "max_dq_same_tree": r.dq_same,
            "q_sha256": r.data["q_sha256"],
            "notes": " | ".join(r.notes),
        }
        rows.append(row)
    return rows


COMPILE_SNIPPET = """
import json, os, sys, tempfile, time
spec = json.loads(sys.argv[1])
sys.path.insert(0, spec["checkout"])
with tempfile.TemporaryDirectory() as cache:
    os.environ["HQP_DEX_CACHE"] = cache
    from pathlib import Path
    from hqp_dex.codegen.backend import compiled
    from hqp_dex.problems.exchange import load_exchange
    from hqp_dex.sim.fused import plant_step_function
    sc = load_exchange()
    plant = sc.build_plant()
    funcs = {"plant_step": plant_step_function(plant)}
    for c in spec["controllers"]:
        f = sc.controllers()[c].build().second.symbolic()
        funcs[f"second_stage ({c})"] = f
    out = {}
    for name, f in funcs.items():
        t0 = time.perf_counter()
        compiled(f, cache=Path(cache))
        out[name] = time.perf_counter() - t0
    print(MARKER_PLACEHOLDER + json.dumps(out), flush=True)
""".replace("MARKER_PLACEHOLDER", repr(MARKER))


def run_snippet(
    snippet: str, spec: dict[str, Any], checkout: Path, timeout: float, what: str
) -> dict[str, float]:
    """Run ``snippet`` with the JSON ``spec`` in a fresh interpreter in ``checkout``; the JSON
    object it printed after :data:`MARKER`."""
    proc = subprocess.run(
        [sys.executable, "-c", snippet, json.dumps(spec)],
        cwd=checkout,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    payload = [ln for ln in proc.stdout.splitlines() if ln.startswith(MARKER)]
    if proc.returncode != 0 or len(payload) != 1:
        raise BenchError(f"{what} failed:\n{proc.stdout}\n{proc.stderr}")
    return dict(json.loads(payload[0][len(MARKER) :]))


def compile_times(checkout: Path, controllers: Sequence[str], timeout: float) -> dict[str, float]:
    """Wall time [s] of generating and compiling each function of the compiled loop into a
    fresh, empty cache (a second function with the same source is a cache hit: ~0 s)."""
    spec = {"checkout": str(checkout), "controllers": list(controllers)}
    return run_snippet(COMPILE_SNIPPET, spec, checkout, timeout, "compile timing")


def command_time(checkout: Path, controller: str, backend: str | None, timeout: float) -> float:
    """Wall time [s] of the whole ``hqp-dex run exchange`` command (imports, build, loop,
    outputs and figures), in a fresh process."""
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-c", "from hqp_dex.cli import main; raise SystemExit(main())"]
        cmd += ["run", "exchange", "--controller", controller, "--no-progress", "--out", out]
        if backend is not None:
            cmd += ["--backend", backend]
        t0 = time.perf_counter()
        proc = subprocess.run(
            cmd, cwd=checkout, capture_output=True, text=True, timeout=timeout, check=False
        )
        wall = time.perf_counter() - t0
    if proc.returncode not in (0, 1):  # 1: a failed verdict, still a complete run
        raise BenchError(f"{' '.join(cmd)} failed:\n{proc.stdout}\n{proc.stderr}")
    return wall


PAIRED_SNIPPET = """
import json, sys, time
spec = json.loads(sys.argv[1])
sys.path.insert(0, spec["checkout"])
import numpy as np
from hqp_dex.problems.exchange import load_exchange
sc = load_exchange()
plant = sc.build_plant()
plant.use_backend("c")
backends = spec["backends"]
ctrls = {}
for b in backends:
    ctrls[b] = sc.controllers()[spec["controller"]].build()
    ctrls[b].use_backend(b)
n = round(sc.controllers()[spec["controller"]].duration / sc.step)
times = {b: np.zeros(n) for b in backends}
dev = 0.0
clock = time.perf_counter
for k in range(n):
    q, v, f = plant.q.copy(), plant.v.copy(), plant.measure_normal_forces()
    order = backends if k % 2 == 0 else backends[::-1]
    taus = {}
    for b in order:
        a = clock()
        taus[b], _ = ctrls[b].tick(q, v, f, sc.step)
        times[b][k] = clock() - a
    ref = taus[backends[0]]
    dev = max(dev, max(float(np.abs(t - ref).max()) for t in taus.values()))
    plant.step(ref, sc.step)
out = {b: float(np.median(t) * 1e6) for b, t in times.items()}
out["max_tau_deviation"] = dev
print(MARKER_PLACEHOLDER + json.dumps(out), flush=True)
""".replace("MARKER_PLACEHOLDER", repr(MARKER))


def paired_ticks(
    checkout: Path, controller: str, backends: Sequence[str], timeout: float
) -> dict[str, float]:
    """Median controller tick [us] of each backend, measured in lockstep in one process: one
    controller per backend, each tick fed the same joints and forces (the plant follows the
    first backend's torques), the order alternating tick by tick, so that the machine's drift
    affects every backend alike; and the largest torque deviation between the backends."""
    spec = {"checkout": str(checkout), "controller": controller, "backends": list(backends)}
    return run_snippet(PAIRED_SNIPPET, spec, checkout, timeout, "paired ticks")


def positive(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


def count(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text}")
    return value


def checkout_dir(text: str) -> Path:
    path = Path(text).expanduser().resolve()
    if not path.is_dir():
        raise argparse.ArgumentTypeError(f"not a directory: {text}")
    if not (path / "hqp_dex" / "__init__.py").is_file():
        raise argparse.ArgumentTypeError(f"no hqp_dex package in {path}")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n\n".join(__doc__.split("\n\n")[1:]),
    )
    parser.add_argument(
        "--baseline", type=checkout_dir, help="checkout to compare with (default: none)"
    )
    parser.add_argument(
        "--current",
        type=checkout_dir,
        default=Path(__file__).resolve().parents[1],
        help="the current checkout (default: the one holding this script)",
    )
    parser.add_argument(
        "--controllers", nargs="+", choices=CONTROLLERS, default=["projection", "hqp"]
    )
    parser.add_argument("--repeats", type=int, default=3, help="measured runs per tree/controller")
    parser.add_argument(
        "--warmup",
        type=count,
        default=0,
        help="unmeasured runs per tree and controller first (listed, not in the medians)",
    )
    parser.add_argument(
        "--duration", type=positive, help="simulated time [s] (default: the scenario's)"
    )
    parser.add_argument(
        "--backends",
        nargs="+",
        choices=("python", "vm", "c"),
        help="compare these backends of the current checkout (instead of --baseline); the "
        "ratios are against the first",
    )
    parser.add_argument(
        "--command-repeats",
        type=count,
        default=0,
        help="also time the whole 'hqp-dex run exchange' command (figures included) this many "
        "times per backend and controller",
    )
    parser.add_argument(
        "--compile-time",
        action="store_true",
        help="also time generating and compiling the loop's functions into an empty cache",
    )
    parser.add_argument(
        "--paired",
        type=count,
        default=0,
        help="also time the controller tick of every --backends backend in lockstep in one "
        "process (the same inputs each tick, order alternating), this many times",
    )
    parser.add_argument("--timeout", type=positive, default=900.0, help="per run [s]")
    parser.add_argument("--out", type=Path, help="CSV of the summary table")
    parser.add_argument("--runs-out", type=Path, help="CSV of every run")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if len(set(args.controllers)) != len(args.controllers):
        parser.error("--controllers: a controller is named twice")
    trees: dict[str, Path] = {CURRENT: args.current}
    backends: dict[str, str | None] = {}
    reference = BASELINE
    if args.backends:
        if args.baseline is not None:
            parser.error("--backends compares backends of one checkout: no --baseline")
        if len(set(args.backends)) != len(args.backends):
            parser.error("--backends: a backend is named twice")
        trees = dict.fromkeys(args.backends, args.current)
        backends = {b: b for b in args.backends}
        reference = args.backends[0]
    if args.baseline is not None:
        if args.baseline == args.current:
            parser.error("--baseline is the current checkout")
        trees[BASELINE] = args.baseline

    compile_s: dict[str, float] = {}
    if args.compile_time:
        compile_s = compile_times(args.current, args.controllers, args.timeout)
    jobs = schedule(trees, args.controllers, args.repeats, args.warmup, args.duration, backends)
    load_before = load_average()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    runs: list[Run] = []
    with tqdm(total=len(jobs), desc="runs", unit="run") as bar:
        for job in jobs:
            bar.set_postfix_str(f"{job.tree} {job.controller}")
            try:
                run = run_job(job, args.timeout)
            except BenchError as exc:
                bar.close()
                print(f"error: {exc}", file=sys.stderr)
                return 1
            for note in run.notes:
                tqdm.write(f"run {job.index} ({job.tree}, {job.controller}): {note}")
            runs.append(run)
            bar.update(1)
    compare_trajectories(runs)
    paired: list[tuple[str, dict[str, float]]] = []
    if args.paired and args.backends:
        for _ in range(args.paired):
            for c in args.controllers:
                paired.append((c, paired_ticks(args.current, c, args.backends, args.timeout)))
    commands: list[tuple[str, str, float]] = []
    for rep_ in range(args.command_repeats):
        for c in args.controllers:
            names = list(trees) if rep_ % 2 == 0 else list(trees)[::-1]
            for name in names:
                wall = command_time(trees[name], c, backends.get(name), args.timeout)
                commands.append((name, c, wall))

    print("## Controller tick of the exchange\n")
    print(f"- started {started}; load average before {load_before}, after {load_average()}")
    for name, path in trees.items():
        apis = sorted({r.data["api"] for r in runs if r.job.tree == name})
        print(f"- {name}: {path} ({git_describe(path)}), run_exchange from {', '.join(apis)}")
    print(*machine_facts(), sep="\n")
    duration = "scenario default" if args.duration is None else f"{args.duration:g} s"
    print(
        f"- {args.repeats} repeats x {len(args.controllers)} controllers x {len(trees)} trees, "
        f"{args.warmup} warm-up round(s), duration {duration}; one fresh process per run\n"
    )
    print("### Runs (in the order run)\n")
    print(runs_table(runs) + "\n")
    summary = summarise(runs, list(trees), args.controllers, reference)
    print(f"### Median over repeats of the per-run medians (ratio: against {reference})\n")
    print(summary_table(summary) + "\n")
    if paired:
        print("### Controller tick in lockstep, one process (median [us] per run)\n")
        head = ["controller", *args.backends, *(f"{b} / {reference}" for b in args.backends[1:])]
        rows = []
        for c, r in paired:
            rows.append(
                [c, *(fmt(r[b]) for b in args.backends)]
                + [fmt(r[b] / r[reference], 3) for b in args.backends[1:]]
            )
        print(
            markdown(
                [*head, "max tau dev [N m]"],
                [
                    [*row, f"{r['max_tau_deviation']:.1e}"]
                    for row, (_, r) in zip(rows, paired, strict=True)
                ],
            )
            + "\n"
        )
    if commands:
        print("### The whole 'hqp-dex run exchange' command (figures included), median [s]\n")
        rows = []
        for c in args.controllers:
            for name in trees:
                w = [x for n_, c_, x in commands if n_ == name and c_ == c]
                rows.append([c, name, str(len(w)), fmt(statistics.median(w), 2)])
        print(markdown(["controller", "tree", "runs", "command [s]"], rows) + "\n")
    if compile_s:
        print("### Generating and compiling the loop's functions into an empty cache [s]\n")
        rows = [[name, fmt(t, 2)] for name, t in compile_s.items()]
        print(markdown(["function", "wall [s]"], rows) + "\n")
    print("### Same trajectory\n")
    print(*trajectory_lines(runs, args.controllers, len(trees) > 1), sep="\n")
    noted = [r for r in runs if r.notes]
    if noted:
        print(f"\n{len(noted)} run(s) wrote output besides their JSON (shown above, in --runs-out)")
    if args.out is not None:
        write_csv(args.out, summary)
        print(f"\nsummary written to {args.out}")
    if args.runs_out is not None:
        write_csv(args.runs_out, run_rows(runs))
        print(f"runs written to {args.runs_out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
