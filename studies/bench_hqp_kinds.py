"""Benchmark of the hierarchical solver on the kinds of hierarchies of issue 15 (degenerate,
damped, whole-body sizes), side by side with DAQP's hierarchical mode.

Every kind of :mod:`hqp_dex.bench.hierarchies` (``--kinds``; by default the degenerate kinds,
the regular ones, the damped ones, ``whole-body`` and the case study's ``tight``) is run at its
default sizes (or ``--sizes``) as a control loop runs it: a sequence of ``--ticks`` slowly
varying hierarchies (a random walk on the data, :func:`~hqp_dex.bench.hierarchies.tick_sequence`;
``--independent`` for independent draws instead), solved in order by one reused, warm-started
solver per method:

* ``auto``, ``cascade``, ``qp``: ``HierarchicalSolver(n, strategy=...)`` of this package
  (``qp`` with ``--qp-solver``, proxsuite by default);
* ``daqp-h``: ``HierarchicalSolver(n, solver="daqp-hierarchical")``, the package's DAQP
  backend (with its checks, its stacking and its fallback on a DAQP failure);
* ``daqp``: DAQP's own hierarchical call (``daqp.solve(None, None, A, bu, bl, sense,
  break_points=bp)``, the levels stacked as ``hqp_dex/hqp/daqp_backend.py`` stacks them,
  stacking included in the time). DAQP ignores damping and weighs rows normalised (see
  ``hqp_dex.hqp.daqp_backend``), so its ``x`` differs where those matter;
* ``daqp-solve``: the same call on data stacked beforehand (untimed): DAQP's compiled solve
  alone, the bound no method taking levels can beat.

Interleaving: in every round (``--rounds``) each method gets a fresh solver, then at every tick
the methods solve that tick's hierarchy in a new shuffled order, one after the other, so that
the noise of a shared machine affects every method alike, and each solver is warm-started
from its own previous tick. Each fresh solver first solves the first tick once, untimed (JIT
compilation, imports, workspaces: the steady state of a loop is measured). Times are
wall-clock (``perf_counter_ns``) around the solve call only.

Reported per kind and size (Markdown on stdout and in ``--out-dir``, with a CSV): median and
99th percentile [µs] per method, the ratio of each median to DAQP's own call (``daqp``), the
path the ``auto`` solver took (``sol.path``, fraction of the timed solves per path: whatever
the package does at run time), DAQP failures (exit flag < 0), and the largest ``|x - x_ref|``
of ``auto`` (and, in the CSV, of every method) against the independent per-level reference
:func:`hqp_dex.bench.level_qps.reference_solve` on ``--ref-samples`` ticks evenly spread over
the sequence (the reference applies the levels' damping when its version takes ``damping``).

Usage::

    python studies/bench_hqp_kinds.py                      # all default kinds and sizes
    python studies/bench_hqp_kinds.py --quick              # 40 ticks, 1 round, 2 references
    python studies/bench_hqp_kinds.py --kinds beyond-box whole-body --sizes 20 150 --ticks 100
"""

from __future__ import annotations

import argparse
import csv
import os
import random
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hqp_dex.bench.hierarchies import KINDS, independent_hierarchies, tick_sequence
from hqp_dex.bench.level_qps import reference_solve
from hqp_dex.hqp import HierarchicalSolver, Level
from hqp_dex.hqp.daqp_backend import stack_levels

FloatArray = NDArray[np.float64]

METHODS = ("auto", "cascade", "qp", "daqp-h", "daqp", "daqp-solve")
#: The kinds run by default: degenerate, regular, damped, whole-body, and the case study's tight.
DEFAULT_KINDS = (
    "eq-bounds",
    "repeated-across",
    "beyond-box",
    "repeated-within",
    "scaled",
    "tight-box",
    "regular",
    "damped",
    "damped-singular",
    "whole-body",
    "tight",
)
DAQP_INF = 1e30
RESULTS = Path(__file__).resolve().parent / "results"


@dataclass
class Outcome:
    """One solve: ``x`` (``None`` on failure) and the path taken."""

    x: FloatArray | None
    path: str


Solve = Callable[[Sequence[Level]], Any]
Read = Callable[[Any], Outcome]


@dataclass
class Method:
    """A method: ``make()`` gives a fresh ``solve(levels)`` (timed) and ``read`` turns its
    return value into an :class:`Outcome` (untimed)."""

    make: Callable[[], Solve]
    read: Read


def daqp_stack(
    levels: Sequence[Level], n: int
) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.intc]]:
    """DAQP's hierarchical data ``(A, bupper, blower, break_points)``, as the package stacks it
    for DAQP (:func:`hqp_dex.hqp.daqp_backend.stack_levels`)."""
    return stack_levels(levels, n)


def methods_for(
    n: int, qp_solver: str, hierarchies: Sequence[Sequence[Level]] = ()
) -> dict[str, Method]:
    """The methods of the benchmark for ``n`` variables (see the module docstring);
    ``daqp-solve`` solves only the ``hierarchies`` given here, stacked beforehand."""

    def solver(**kw: Any) -> Method:
        def make() -> Solve:
            return HierarchicalSolver(n, **kw).solve

        return Method(make, lambda sol: Outcome(sol.x, sol.path))

    def make_daqp() -> Solve:
        import daqp

        def solve(levels: Sequence[Level]) -> Any:
            A, bu, bl, bp = daqp_stack(levels, n)
            sense = np.zeros(bu.shape[0], dtype=np.intc)
            return daqp.solve(None, None, A, bu, bl, sense, break_points=bp)

        return solve

    stacked = {id(h): daqp_stack(h, n) for h in hierarchies}

    def make_daqp_solve() -> Solve:
        import daqp

        def solve(levels: Sequence[Level]) -> Any:
            A, bu, bl, bp = stacked[id(levels)]
            sense = np.zeros(bu.shape[0], dtype=np.intc)
            return daqp.solve(None, None, A, bu, bl, sense, break_points=bp)

        return solve

    def read_daqp(out: Any) -> Outcome:
        x, _, exitflag, _ = out
        x = np.asarray(x, dtype=float)
        ok = exitflag in (1, 2) and bool(np.isfinite(x).all())
        return Outcome(x if ok else None, "daqp" if ok else f"daqp-fail({exitflag})")

    return {
        "auto": solver(strategy="auto"),
        "cascade": solver(strategy="cascade"),
        "qp": solver(strategy="qp", solver=qp_solver),
        "daqp-h": solver(solver="daqp-hierarchical"),
        "daqp": Method(make_daqp, read_daqp),
        "daqp-solve": Method(make_daqp_solve, read_daqp),
    }


@dataclass
class MethodStats:
    """Samples [µs], paths and failures of one method on one case, and its ``x`` on the
    reference ticks."""

    samples: list[float] = field(default_factory=list)
    paths: dict[str, int] = field(default_factory=dict)
    failures: int = 0
    xs: dict[int, FloatArray] = field(default_factory=dict)


@dataclass(frozen=True)
class Row:
    """One line of the CSV: a method on a case."""

    kind: str
    n: int
    levels: int
    method: str
    samples: int
    median_us: float
    p99_us: float
    ratio_to_daqp: float
    failures: int
    paths: str
    max_dx_ref: float


def reference_xs(
    hierarchies: Sequence[Sequence[Level]], n: int, ticks: Sequence[int]
) -> dict[int, FloatArray]:
    """The independent reference's ``x`` on ``ticks`` (those where it fails left out)."""
    out = {}
    for i in ticks:
        try:
            out[i] = reference_solve(hierarchies[i], n).x
        except Exception as exc:  # the reference's failure is reported, not fatal
            print(f"reference failed on tick {i}: {exc}", file=sys.stderr)
    return out


def run_case(
    kind: str,
    n: int,
    levels: int | None,
    *,
    methods: Sequence[str],
    ticks: int,
    rounds: int,
    ref_samples: int,
    seed: int,
    independent: bool,
    step: float,
    qp_solver: str,
    progress: tqdm,
) -> list[Row]:
    """Time ``methods`` on one kind and size (see the module docstring)."""
    rng = np.random.default_rng([seed, list(KINDS).index(kind), n])
    if independent:
        hierarchies = independent_hierarchies(kind, rng, n, ticks, levels)
    else:
        hierarchies = tick_sequence(kind, rng, n, ticks, levels, step)
    ref_ticks = sorted({int(i) for i in np.linspace(0, ticks - 1, ref_samples)})
    all_methods = methods_for(n, qp_solver, hierarchies if "daqp-solve" in methods else ())
    chosen = {k: all_methods[k] for k in methods}
    stats = {k: MethodStats() for k in chosen}
    order = list(chosen)
    shuffle = random.Random(seed)
    for r in range(rounds):
        solvers = {k: m.make() for k, m in chosen.items()}
        for solve in solvers.values():  # untimed warm-up (compilation, imports, workspaces)
            solve(hierarchies[0])
        for i, levels_i in enumerate(hierarchies):
            shuffle.shuffle(order)
            for k in order:
                t0 = time.perf_counter_ns()
                out = solvers[k](levels_i)
                dt = (time.perf_counter_ns() - t0) * 1e-3
                st = stats[k]
                st.samples.append(dt)
                o = chosen[k].read(out)
                st.paths[o.path] = st.paths.get(o.path, 0) + 1
                if o.x is None:
                    st.failures += 1
                elif r == 0 and i in ref_ticks:
                    st.xs[i] = o.x
            progress.update(1)
    progress.set_postfix_str(f"{kind} n={n}: reference")
    ref = reference_xs(hierarchies, n, ref_ticks)
    base = float(np.median(stats["daqp"].samples)) if "daqp" in stats else float("nan")
    rows = []
    for k, st in stats.items():
        dxs = [float(np.max(np.abs(x - ref[i]))) for i, x in st.xs.items() if i in ref]
        median = float(np.median(st.samples))
        rows.append(
            Row(
                kind=kind,
                n=n,
                levels=len(hierarchies[0]),
                method=k,
                samples=len(st.samples),
                median_us=median,
                p99_us=float(np.percentile(st.samples, 99)),
                ratio_to_daqp=median / base,
                failures=st.failures,
                paths=" ".join(
                    f"{p}:{c / len(st.samples):.2f}" for p, c in sorted(st.paths.items())
                ),
                max_dx_ref=max(dxs) if dxs else float("nan"),
            )
        )
    return rows


def markdown(rows: Sequence[Row], methods: Sequence[str]) -> str:
    """The Markdown table: one line per kind and size."""
    head = ["kind", "n", "levels", *methods, "auto paths", "auto max \\|dx\\| vs ref"]
    if "daqp" in methods:
        head.insert(3 + len(methods), "daqp fails")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    cases: dict[tuple[str, int], dict[str, Row]] = {}
    for r in rows:
        cases.setdefault((r.kind, r.n), {})[r.method] = r
    for (kind, n), by in cases.items():
        first = next(iter(by.values()))
        cells = [kind, str(n), str(first.levels)]
        for m in methods:
            r = by[m]
            ratio = f" ({r.ratio_to_daqp:.2g}x)" if np.isfinite(r.ratio_to_daqp) else ""
            cells.append(f"{r.median_us:.0f} / {r.p99_us:.0f}{ratio}")
        if "daqp" in methods:
            cells.append(str(by["daqp"].failures))
        auto = by.get("auto")
        cells.append(auto.paths if auto else "")
        cells.append(f"{auto.max_dx_ref:.1e}" if auto else "")
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark (see the module docstring); returns the exit code."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--kinds", nargs="+", default=list(DEFAULT_KINDS), choices=list(KINDS))
    parser.add_argument(
        "--sizes", type=int, nargs="+", help="numbers of variables (default: each kind's own)"
    )
    parser.add_argument("--ticks", type=int, default=200, help="hierarchies per sequence")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved rounds")
    parser.add_argument("--ref-samples", type=int, default=5, help="ticks checked")
    parser.add_argument("--quick", action="store_true", help="40 ticks, 1 round, 2 reference ticks")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=METHODS)
    parser.add_argument("--qp-solver", default="proxsuite", help="backend of strategy='qp'")
    parser.add_argument(
        "--independent", action="store_true", help="independent draws instead of a walk"
    )
    parser.add_argument("--step", type=float, default=0.01, help="relative step of the walk")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", type=Path, default=RESULTS, help="where CSV/Markdown go")
    args = parser.parse_args(argv)
    if args.quick:
        args.ticks, args.rounds, args.ref_samples = 40, 1, 2
    warnings.simplefilter("ignore")  # backends' conversion warnings are not the point here
    cases: list[tuple[str, int, int | None]] = []
    for kind in args.kinds:
        default = dict(KINDS[kind].cases)
        sizes = args.sizes or list(default)
        if kind == "whole-body":
            sizes = [s for s in sizes if s >= 40] or list(default)
        cases += [(kind, n, default.get(n)) for n in sizes]
    rows: list[Row] = []
    load_start = os.getloadavg()[0]
    total = len(cases) * args.rounds * args.ticks
    with tqdm(total=total, desc="ticks", unit="tick") as bar:
        for kind, n, levels in cases:
            bar.set_postfix_str(f"{kind} n={n}")
            rows += run_case(
                kind,
                n,
                levels,
                methods=args.methods,
                ticks=args.ticks,
                rounds=args.rounds,
                ref_samples=args.ref_samples,
                seed=args.seed,
                independent=args.independent,
                step=args.step,
                qp_solver=args.qp_solver,
                progress=bar,
            )
    note = (
        f"Median / p99 [µs] per solve ({args.rounds} round(s) x {args.ticks} ticks, "
        f"{'independent draws' if args.independent else 'random walk'}), in parentheses the "
        "median over DAQP's own hierarchical call (`daqp`); `daqp-h` is the package's "
        "`solver='daqp-hierarchical'`. max |dx|: `auto` against reference_solve "
        f"(with the levels' damping) on {args.ref_samples} ticks. "
        f"Load average (1 min) {load_start:.1f} at the start, {os.getloadavg()[0]:.1f} at the "
        f"end, {os.cpu_count()} cores."
    )
    table = markdown(rows, args.methods)
    print()
    print(table)
    print()
    print(note)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = args.out_dir / "bench_hqp_kinds.csv"
    with csv_path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(Row.__dataclass_fields__)
        for r in rows:
            writer.writerow([getattr(r, f) for f in Row.__dataclass_fields__])
    (args.out_dir / "bench_hqp_kinds.md").write_text(table + "\n\n" + note + "\n")
    print(f"\nwrote {csv_path} and bench_hqp_kinds.md", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
