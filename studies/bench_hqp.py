"""Benchmark of the hierarchical QP layer (hqp_dex.hqp) on random hierarchies.

Problems have the structure of the case study of section 5 (a dual-arm/hand stack solved at
every control tick): ``n`` variables (joint and contact velocities), a top level of bounds
``|x_i| <= xdot_max_i`` plus ``n / 5`` general inequality rows (one-sided, e.g. distances to
obstacles), then five equality tasks of ``3n/10, 3n/10, n/5, n/5, 3n/20`` rows (23 rows for
``n = 20``: more rows than variables, so the priorities matter). Regimes:

* ``loose``: limits far from binding (the usual tick: the equality tasks decide);
* ``active``: limits scaled so that a few bounds are active at the solution;
* ``tight``: limits scaled so that many are;
* ``eq``: the five equality tasks alone (the equality fast path against the analytical law).

(The generator is :func:`hqp_dex.bench.hierarchies.case_study_hierarchy`, shared with
``studies/bench_hqp_kinds.py``, which times the degenerate, damped and whole-body kinds of
hierarchies of that module over tick sequences.)

Every method solves the same problems, side by side in one run: in every round each hierarchy
is visited in turn and, for each, the methods take turns in a shuffled order, each solving it
``--block`` times in a row (so that one method's cache footprint does not land on the next
one's first solve only), so that the noise of a shared machine affects every method alike.
Medians and 99th percentiles are reported, in microseconds per hierarchy, with the ratio of
each median to the fastest one of its group. ``max |dx|`` is
the largest deviation of a method's ``x`` from the default solver's (a correctness sanity
check: DAQP's hierarchical mode weighs rows differently, see hqp_dex.hqp.daqp_backend).

Solvers are cold (``warm_start=False``) in the random regimes: each hierarchy is independent.
The ``ticks`` regime is a sequence of ``problems * block`` slowly varying hierarchies (a random
walk on the data, limits as in ``active``), solved in order by one warm-started solver per
method, as in the control loop; the methods take turns running the whole sequence.

Usage::

    python studies/bench_hqp.py                      # n = 20, 40, 80; writes studies/results/
    python studies/bench_hqp.py --sizes 20 --problems 30 --rounds 5 --block 5 --out bench.csv
"""

from __future__ import annotations

import argparse
import csv
import random
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from hqp_dex.bench.hierarchies import case_study_hierarchy
from hqp_dex.bench.hierarchies import case_study_levels as build_levels
from hqp_dex.hqp import HierarchicalSolver, Level, available_solvers, recursive_nullspace_law

FloatArray = NDArray[np.float64]
Solve = Callable[[Sequence[Level]], FloatArray]

REGIMES = ("loose", "active", "tight", "eq", "ticks")
QP_BACKENDS = ("proxsuite", "clarabel", "daqp", "osqp", "piqp", "proxqp", "quadprog")


@dataclass(frozen=True)
class Result:
    """Timings of one method on one (size, regime) group."""

    n: int
    regime: str
    method: str
    samples: int
    median_us: float
    p99_us: float
    ratio: float
    max_dx: float
    paths: str


def methods_for(n: int, regime: str, installed: Sequence[str]) -> dict[str, Callable[[], Solve]]:
    """Method name -> factory of a solve function (one fresh solver per problem)."""
    warm = regime == "ticks"

    def solver(**kw: object) -> Callable[[], Solve]:
        def make() -> Solve:
            s = HierarchicalSolver(n, warm_start=warm, **kw)  # type: ignore[arg-type]
            return lambda levels: s.solve(levels).x

        return make

    out: dict[str, Callable[[], Solve]] = {
        "auto": solver(),
        "cascade/proxsuite": solver(strategy="cascade"),
    }
    if regime == "eq":
        out["numpy-law"] = lambda: (
            lambda levels: recursive_nullspace_law([(lv.A, lv.b) for lv in levels], n)
        )
    else:
        for b in QP_BACKENDS:
            if b in installed:
                out[f"qp/{b}"] = solver(strategy="qp", solver=b)
    if "daqp-hierarchical" in installed:
        out["daqp-hierarchical"] = solver(solver="daqp-hierarchical")
        if regime != "eq":
            out["auto+daqp-guess"] = solver(daqp_guess=True)
    return out


def paths_of(n: int, levels: Sequence[Level], **kw: object) -> str:
    return HierarchicalSolver(n, **kw).solve(levels).path  # type: ignore[arg-type]


def run_group(
    n: int,
    regime: str,
    *,
    problems: int,
    rounds: int,
    block: int,
    seed: int,
    skip: Sequence[str],
    progress: tqdm,
) -> list[Result]:
    """Time every method on ``problems`` hierarchies, interleaved (see the module docstring):
    ``rounds * block`` samples per hierarchy and method (``rounds`` for the ticks)."""
    rng = np.random.default_rng([seed, n, REGIMES.index(regime)])
    shuffle = random.Random(seed)
    installed = available_solvers()
    if regime == "ticks":
        _, data = case_study_hierarchy(rng, n, regime)
        hierarchies = []
        for _ in range(problems * block):  # as many samples per round as the other regimes
            for key, value in data.items():
                data[key] = value + 0.01 * np.abs(value).mean() * rng.standard_normal(value.shape)
            data["xdot_max"] = np.abs(data["xdot_max"])
            data["g_max"] = np.abs(data["g_max"])
            hierarchies.append(build_levels(data, n, with_limits=True))
    else:
        hierarchies = [case_study_hierarchy(rng, n, regime)[0] for _ in range(problems)]
    factories = {k: v for k, v in methods_for(n, regime, installed).items() if k not in skip}
    reference = [HierarchicalSolver(n).solve(levels).x for levels in hierarchies]
    samples: dict[str, list[float]] = {k: [] for k in factories}
    max_dx = dict.fromkeys(factories, 0.0)
    paths: dict[str, dict[str, int]] = {k: {} for k in factories}
    names = list(factories)

    def timed(k: str, solve: Solve, i: int) -> None:
        t0 = time.perf_counter_ns()
        x = solve(hierarchies[i])
        samples[k].append((time.perf_counter_ns() - t0) * 1e-3)
        max_dx[k] = max(max_dx[k], float(np.max(np.abs(x - reference[i]))))

    for _ in range(rounds):
        shuffle.shuffle(names)
        if regime == "ticks":
            # the control loop: one warm solver per method runs the whole sequence of ticks;
            # the methods take turns, in a new order every round
            for k in names:
                solve = factories[k]()
                for i in range(len(hierarchies)):
                    timed(k, solve, i)
        else:
            # cold solvers; each method solves each hierarchy `block` times in a row, the
            # methods taking turns on every hierarchy, in a new order every hierarchy
            for i in range(len(hierarchies)):
                shuffle.shuffle(names)
                for k in names:
                    solve = factories[k]()
                    for _ in range(block):
                        timed(k, solve, i)
        progress.update(1)
    for k in ("auto", "cascade/proxsuite"):
        if k in paths:
            strategy = "auto" if k == "auto" else "cascade"
            for levels in hierarchies:
                p = paths_of(n, levels, strategy=strategy)
                paths[k][p] = paths[k].get(p, 0) + 1
    medians = {k: float(np.median(v)) for k, v in samples.items()}
    fastest = min(medians.values())
    return [
        Result(
            n=n,
            regime=regime,
            method=k,
            samples=len(samples[k]),
            median_us=medians[k],
            p99_us=float(np.percentile(samples[k], 99)),
            ratio=medians[k] / fastest,
            max_dx=max_dx[k],
            paths=" ".join(f"{p}:{c}" for p, c in sorted(paths[k].items())),
        )
        for k in sorted(samples, key=lambda name: medians[name])
    ]


def print_table(results: Sequence[Result]) -> None:
    head = f"{'n':>3} {'regime':7} {'method':22} {'median us':>10} {'p99 us':>10} {'ratio':>7} "
    head += f"{'max |dx|':>9}  paths"
    print(head)
    print("-" * len(head))
    last = None
    for r in results:
        if last is not None and (r.n, r.regime) != last:
            print()
        last = (r.n, r.regime)
        print(
            f"{r.n:>3} {r.regime:7} {r.method:22} {r.median_us:10.1f} {r.p99_us:10.1f} "
            f"{r.ratio:7.2f} {r.max_dx:9.1e}  {r.paths}"
        )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 40, 80])
    parser.add_argument("--regimes", nargs="+", default=list(REGIMES), choices=REGIMES)
    parser.add_argument("--problems", type=int, default=20, help="hierarchies per group")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds")
    parser.add_argument(
        "--block", type=int, default=3, help="consecutive timed solves per method and hierarchy"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip", nargs="*", default=[], help="methods to leave out (e.g. qp/osqp)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path(__file__).resolve().parent / "results" / "bench_hqp.csv",
        help="CSV file to write",
    )
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore")  # backends' conversion warnings are not the point here
    groups = [(n, reg) for n in args.sizes for reg in args.regimes]
    results: list[Result] = []
    with tqdm(total=len(groups) * args.rounds, desc="groups x rounds", unit="round") as bar:
        for n, regime in groups:
            bar.set_postfix_str(f"n={n} {regime}")
            results += run_group(
                n,
                regime,
                problems=args.problems,
                rounds=args.rounds,
                block=args.block,
                seed=args.seed,
                skip=args.skip,
                progress=bar,
            )
    print_table(results)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(Result.__dataclass_fields__)
        for r in results:
            writer.writerow([getattr(r, f) for f in Result.__dataclass_fields__])
    print(f"\nwrote {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
