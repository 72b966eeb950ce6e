"""What a user pays around a solve: one-shot calls, building levels, reading diagnostics.

Three measurements, each interleaved call by call in a shuffled order in one process (the
noise of a shared machine affects every variant alike), medians in microseconds:

* **one call**: :func:`hqp_dex.hqp.solve_hierarchy` against a reused, warm
  :class:`~hqp_dex.hqp.HierarchicalSolver` and against a new solver per call, on case-size
  hierarchies (``n = 20``, a box on every variable, then 3 to 5 equality tasks of 4 rows);
* **levels**: the three levels of a 7-joint IK tick (joint limits as a box, a 6-row task, a
  posture task), built with the checked ``Level(...)`` and with ``Level.unchecked``;
* **diagnostics**: reading ``sol.status``, ``sol.unmet`` and ``sol.summary()`` on a new
  solution, against building the per-level reports (``sol.levels``).

Usage::

    python studies/bench_hqp_api.py                 # 100 rounds
    python studies/bench_hqp_api.py --rounds 20     # quicker
"""

from __future__ import annotations

import argparse
import os
import random
import statistics
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from hqp_dex.hqp import HierarchicalSolver, HierarchySolution, Level, solve_hierarchy

_ns = time.perf_counter_ns


def case_hierarchy(seed: int, n: int = 20) -> list[Level]:
    """A box on every variable, then 3 to 5 equality tasks of 4 rows (seeded)."""
    rng = np.random.default_rng(seed)
    box = Level(C=np.eye(n), lower=-np.ones(n), upper=np.ones(n), name="box")
    tasks = [
        Level(A=rng.standard_normal((4, n)), b=0.3 * rng.standard_normal(4), name=f"task{k}")
        for k in range(3 + seed % 3)
    ]
    return [box, *tasks]


def interleaved(methods: dict[str, Callable[[int], object]], items: int, rounds: int) -> dict:
    """Median time [us] of each method over ``rounds x items`` calls, shuffled per item."""
    times: dict[str, list[float]] = {k: [] for k in methods}
    names = list(methods)
    for _ in range(rounds):
        for i in range(items):
            random.shuffle(names)
            for k in names:
                t0 = _ns()
                methods[k](i)
                times[k].append((_ns() - t0) / 1e3)
    return {k: statistics.median(v) for k, v in times.items()}


def one_call(rounds: int) -> dict[str, float]:
    """``solve_hierarchy`` against a reused solver and a new one, per call."""
    hs = [case_hierarchy(s) for s in range(20)]
    reused = [HierarchicalSolver(20) for _ in hs]
    for h, sv in zip(hs, reused, strict=True):
        sv.solve(h)
    return interleaved(
        {
            "reused solver": lambda i: reused[i].solve(hs[i]),
            "solve_hierarchy": lambda i: solve_hierarchy(hs[i], 20),
            "new solver per call": lambda i: HierarchicalSolver(20).solve(hs[i]),
        },
        len(hs),
        rounds,
    )


def levels(rounds: int) -> dict[str, float]:
    """The three levels of a 7-joint IK tick, checked and unchecked."""
    rng = np.random.default_rng(0)
    data = [
        (
            -rng.uniform(1, 2, 7),
            rng.uniform(1, 2, 7),
            rng.standard_normal((6, 7)),
            rng.standard_normal(6),
            rng.standard_normal(7),
        )
        for _ in range(20)
    ]
    eye = np.eye(7)

    def checked(i: int) -> list[Level]:
        lo, up, J, e, p = data[i]
        return [
            Level(C=eye, lower=lo, upper=up, name="limits"),
            Level(A=J, b=e, name="ee"),
            Level(A=eye, b=p, name="posture"),
        ]

    def unchecked(i: int) -> list[Level]:
        lo, up, J, e, p = data[i]
        return [
            Level.unchecked(7, None, None, eye, lo, up, "limits"),
            Level.unchecked(7, J, e, None, None, None, "ee"),
            Level.unchecked(7, eye, p, None, None, None, "posture"),
        ]

    return interleaved(
        {"Level() x 3": checked, "Level.unchecked x 3": unchecked}, len(data), rounds
    )


def diagnostics(rounds: int) -> dict[str, float]:
    """Reading a new solution's status and unmet levels against its per-level reports."""
    hs = [case_hierarchy(s) for s in range(20)]
    sols = [HierarchicalSolver(20).solve(h) for h in hs]

    def fresh(i: int) -> HierarchySolution:  # a new solution object: nothing computed yet
        s = sols[i]
        return HierarchySolution(s.x, s.hierarchy, s.records, path=s.path, solve_time=s.solve_time)

    return interleaved(
        {
            "new solution only": lambda i: fresh(i),
            ".status": lambda i: fresh(i).status,
            ".unmet": lambda i: fresh(i).unmet,
            ".summary()": lambda i: fresh(i).summary(),
            ".levels (per-level reports)": lambda i: fresh(i).levels,
        },
        len(hs),
        rounds,
    )


def print_block(title: str, med: dict[str, float], ref: str) -> None:
    print(f"\n{title}\n")
    print("| variant | median [us] | ratio |\n|---|---|---|")
    for k, v in med.items():
        print(f"| {k} | {v:.1f} | {v / med[ref]:.2f} |")


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=100, help="rounds over the 20 items")
    args = parser.parse_args(argv)
    if args.rounds < 1:
        parser.error(f"--rounds should be >= 1 but got {args.rounds}")
    load = os.getloadavg()[0]
    print_block("one call (n = 20)", one_call(args.rounds), "reused solver")
    print_block("levels of a 7-joint IK tick", levels(args.rounds), "Level.unchecked x 3")
    print_block("diagnostics (n = 20)", diagnostics(args.rounds), "new solution only")
    print(f"\nload average (1 min) {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
