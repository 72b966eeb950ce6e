"""The exchange's generated C library against the same functions through CasADi's VM.

Writes the library with ``hqp-dex codegen exchange`` (into ``--out``, default
``studies/results/codegen``), builds it with ``make`` and ``CFLAGS=-O2`` and reports the
compile time (wall, the whole library), then, side by side in one run on this machine:

- each function called from C: the check program's ``--bench`` (median over 15 batches);
- the same function evaluated from Python through CasADi's VM with preallocated buffers
  (:class:`hqp_dex.symbolic.BufferedFunction`, ``eval()``: the per-tick path of today), and
  through the ordinary call ``f(*args)``; medians over 15 batches as well.

Printed and written to ``OUT/bench.md`` (Markdown). Usage::

    python studies/bench_codegen.py
    python studies/bench_codegen.py --out /tmp/lib --repeats 3
"""

from __future__ import annotations

import argparse
import re
import subprocess
import time
from pathlib import Path

import numpy as np

from hqp_dex.cli import main as hqp_dex
from hqp_dex.codegen import read_check_data
from hqp_dex.symbolic import BufferedFunction

HERE = Path(__file__).resolve().parent


def _median_per_call(fn, batches: int = 15, budget: float = 0.02) -> float:  # type: ignore[no-untyped-def]
    calls = 1
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < budget:
        for _ in range(calls):
            fn()
        calls *= 2
    per = []
    for _ in range(batches):
        s = time.perf_counter()
        for _ in range(calls):
            fn()
        per.append((time.perf_counter() - s) / calls)
    return float(np.median(per))


def _c_times(out: Path, prefix: str) -> dict[str, float]:
    proc = subprocess.run(
        [str(out / f"check_{prefix}"), str(out / "check_data.txt"), "--bench"],
        capture_output=True,
        text=True,
        check=True,
    )
    times = {}
    for line in proc.stdout.splitlines():
        m = re.match(r"(\S+)\s+largest deviation \S+ ok\s+([0-9.]+) us per call", line)
        if m:
            times[m.group(1)] = float(m.group(2))
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(HERE / "results" / "codegen"))
    ap.add_argument("--repeats", type=int, default=3, help="C and VM timings alternated")
    args = ap.parse_args()
    out = Path(args.out)
    prefix = "exchange"
    if hqp_dex(["codegen", "exchange", "--out", str(out), "--time", "0.1"]) != 0:
        raise SystemExit("hqp-dex codegen failed")
    subprocess.run(["make", "-C", str(out), "clean"], check=True, capture_output=True)
    t0 = time.perf_counter()
    subprocess.run(
        ["make", "-C", str(out), "CFLAGS=-O2", "all", f"check_{prefix}"],
        check=True,
        capture_output=True,
    )
    compile_s = time.perf_counter() - t0
    subprocess.run([str(out / f"check_{prefix}"), str(out / "check_data.txt")], check=True)

    from hqp_dex.codegen import library_functions, record_tick
    from hqp_dex.scenario import load_scenario

    sc = load_scenario("exchange")
    data = read_check_data(out / "check_data.txt")
    _, parts = record_tick(sc, None, sc.step)  # the task functions come from a controller
    fns = {lf.name: lf.function for lf in library_functions(sc, prefix, **parts)}
    c_runs: dict[str, list[float]] = {n: [] for n in fns}
    vm_runs: dict[str, list[float]] = {n: [] for n in fns}
    call_runs: dict[str, list[float]] = {n: [] for n in fns}
    for _ in range(args.repeats):
        for n, t in _c_times(out, prefix).items():
            c_runs[n].append(t)
        for n, f in fns.items():
            args_in = [data[n]["in"][f.name_in(i)] for i in range(f.n_in())]
            bf = BufferedFunction(f)
            bf(*args_in)
            vm_runs[n].append(1e6 * _median_per_call(bf.eval))
            call_runs[n].append(1e6 * _median_per_call(lambda f=f, a=args_in: f(*a)))
    # today's per-tick path for the closure (robot.update, per finger frame_pose,
    # frame_jacobian and the extended finger's buffered function, then the scatter)
    from hqp_dex.contact import GraspState

    g = data[f"{prefix}_grasp_kinematics"]["in"]
    state = GraspState(q=g["q"].ravel(), eta=g["eta"], delta_l=g["delta_l"].ravel())
    sys_ = sc.system  # type: ignore[attr-defined]

    def per_finger() -> None:
        sys_.robot._q[:] = np.nan  # force the kinematics pass, as a new q each tick does
        sys_.evaluate(state)

    today = [1e6 * _median_per_call(per_finger) for _ in range(args.repeats)]
    lines = [
        f"Library of the exchange: {len(fns)} functions, compiled with -O2 in {compile_s:.1f} s "
        f"(wall, make, the whole library). Medians over {args.repeats} alternated repeats of "
        "the median of 15 batches [us per call].",
        "",
        "| function | C (from C) | VM, buffers (Python) | VM, ordinary call | VM buffers / C |",
        "|---|---|---|---|---|",
    ]
    tot_c = tot_vm = 0.0
    for n in fns:
        c, vm, call = (float(np.median(r[n])) for r in (c_runs, vm_runs, call_runs))
        tot_c += c
        tot_vm += vm
        lines.append(f"| `{n}` | {c:.2f} | {vm:.2f} | {call:.2f} | {vm / c:.1f} |")
    lines.append(f"| all | {tot_c:.2f} | {tot_vm:.2f} | | {tot_vm / tot_c:.1f} |")
    lines += [
        "",
        "The closure of eqs. (14)-(15) by the python backend (`GraspSystem.evaluate` per finger: "
        "Pinocchio's kinematics, then per finger its placement, Jacobian and buffered "
        f"extended-finger function): {float(np.median(today)):.1f} us per call, "
        f"{float(np.median(today)) / float(np.median(c_runs[f'{prefix}_grasp_kinematics'])):.0f}x "
        "the generated C of the same matrices.",
    ]
    text = "\n".join(lines)
    print(text)
    (out / "bench.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
