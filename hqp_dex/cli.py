"""Command-line interface: ``hqp-dex list``, ``hqp-dex describe NAME``, ``hqp-dex run NAME``.

Every command finds its scenario in the registry (:mod:`hqp_dex.scenario.registry`): the
shipped ones and those a user's package registers under the entry-point group
``hqp_dex.scenarios``.

- ``list`` prints the registered scenarios, one line each.
- ``describe`` builds a scenario and prints its model (joints, fingers, contact types, the
  degree-of-freedom counts of section 2.3, the grasp classification, the parameters).
- ``study`` runs a Monte Carlo study of a scenario over a perturbation model on Dask
  (:mod:`hqp_dex.study`): resumable, one Parquet row per run, ``--report`` for the report.
- ``codegen`` writes a scenario's symbolic per-tick functions as a self-contained C library
  (:mod:`hqp_dex.codegen`): sources, ``Makefile``, ``CMakeLists.txt``, a check program with
  the Python values of one recorded tick (``make -C DIR check``) and a ``README.md``.
- ``run`` simulates a scenario in closed loop (plant and two-stage controller, with a progress
  bar), writes ``run.npz``, ``summary.json`` and the figures, and prints the figures of merit
  and a one-line verdict against the scenario's success criteria.

Exit status: 0 for a run that met its success criteria (and for ``list``/``describe``), 1
for a run that did not, 2 for a bad argument or scenario file (one line naming it on
standard error, nothing written), 130 for a run stopped by Ctrl-C (what was recorded so far
is written, marked ``partial``).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from hqp_dex.exceptions import CompileError, HqpDexError

if TYPE_CHECKING:
    from hqp_dex.bench import HierarchyRecorder
    from hqp_dex.scenario import Scenario

__all__ = ["ArgumentError", "main"]

MAX_DURATION = 1e5  # [s] of simulated time; beyond it, no run is sane
RECORDING_BYTES_PER_TICK = 16e3  # what --record-qps keeps per tick until the run ends (~10 KB
# measured on the exchange: two hierarchies of ~20 variables on transition ticks)
MAX_TASKS = 32  # secondary tasks assumed by the memory estimate (3 channels of a float each)
MEMORY_FRACTION = 0.5  # a run may record at most this fraction of the machine's memory
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130
NOTHING_WRITTEN = "(nothing written)"


class ArgumentError(HqpDexError, ValueError):
    """A command-line argument that cannot be used (the message names it)."""

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(f"{argument}: {message}")
        self.argument = argument


SET_HELP = (
    "set a parameter of the scenario file by its dotted path, the value as in the file "
    "(TOML; a bare word or a quantity with its unit is read as a string), e.g. "
    "--set tasks.collision_distance='40 cm' (repeatable)"
)


def _overrides(items: Sequence[str]) -> dict[str, object]:
    """``--set KEY=VALUE`` arguments as overrides of the scenario file."""
    import tomllib

    out: dict[str, object] = {}
    for item in items:
        key, eq, text = item.partition("=")
        key = key.strip()
        if not eq or not key:
            raise ArgumentError("--set", f"expected KEY=VALUE but got {item!r}")
        try:
            value: object = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            value = text.strip()  # '40 cm', a word: the string the file would hold
        out[key] = value
    return out


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="hqp-dex",
        description="Dual-arm/hand dexterous manipulation posed as optimisation (DEXMART D4.2).",
    )
    sub = p.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the registered scenarios")
    d = sub.add_parser("describe", help="print the model of a scenario")
    d.add_argument("scenario", help="scenario name (see 'hqp-dex list')")
    d.add_argument("--scenario-file", default=None, help="a parameter file of that scenario")
    d.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    r = sub.add_parser("run", help="simulate a scenario in closed loop and write its outputs")
    r.add_argument("scenario", help="scenario name (see 'hqp-dex list')")
    r.add_argument(
        "--controller",
        default=None,
        help="first-stage controller (default: the scenario's; 'hqp-dex list' shows them)",
    )
    r.add_argument(
        "--out", default=None, help="output directory (default runs/<scenario>-<controller>)"
    )
    r.add_argument(
        "--scenario-file", default=None, help="a parameter file of that scenario to use instead"
    )
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    r.add_argument("--duration", default=None, help="simulated time [s] (default: the run's)")
    r.add_argument("--seed", default=None, help="sensor-noise seed (default: the scenario's)")
    r.add_argument(
        "--record-qps",
        default=None,
        metavar="FILE",
        help="record every hierarchy the HQP first stage solves to FILE (Parquet; an HQP "
        "controller only)",
    )
    r.add_argument(
        "--backend",
        default=None,
        help="how the loop's fused parts (the plant's step, the second stage, the closure and "
        "the tasks of the first stage) are evaluated: c (generated C, compiled once into a "
        "cache), vm (CasADi's virtual machine) or python (the Pinocchio reference); default c "
        "where a C compiler is found, else vm (the spatial plant of a 3D scenario has no fused "
        "step and always runs on python)",
    )
    r.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    r.add_argument("--no-figures", action="store_true", help="do not write the PNG figures")
    r.add_argument(
        "--animate",
        nargs="?",
        const="gif",
        default=None,
        choices=("gif", "mp4"),
        help="also write an animation of the run, run.gif (default) or run.mp4 (ffmpeg), "
        "for a scenario that draws one",
    )
    st = sub.add_parser(
        "study",
        help="Monte Carlo study of a scenario over a perturbation model, on Dask (resumable)",
    )
    st.add_argument("scenario", help="scenario name (see 'hqp-dex list')")
    st.add_argument(
        "--controllers",
        default="projection,hqp",
        help="comma-separated controllers to compare (default projection,hqp)",
    )
    st.add_argument("--runs", default="200", help="samples per controller (default 200)")
    st.add_argument("--seed", default="0", help="seed of the draws (default 0)")
    st.add_argument(
        "--perturbations",
        default=None,
        metavar="FILE",
        help="perturbation model (TOML, one table per factor) over the defaults",
    )
    st.add_argument(
        "--no-defaults",
        action="store_true",
        help="draw only the factors of --perturbations (no default factor)",
    )
    st.add_argument(
        "--faults", action="store_true", help="inject one fault per sample (kinds in turn)"
    )
    st.add_argument("--duration", default=None, help="simulated time of each run [s]")
    st.add_argument("--scenario-file", default=None, help="a parameter file of that scenario")
    st.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    st.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help="submit to the Dask scheduler at ADDRESS (default: a LocalCluster on this machine)",
    )
    st.add_argument(
        "--workers", default=None, help="worker processes of the LocalCluster (default: cores)"
    )
    st.add_argument(
        "--out", default=None, help="the study's folder (default runs/study-<scenario>)"
    )
    st.add_argument(
        "--report",
        action="store_true",
        help="write report.md and the figures once the runs are done",
    )
    st.add_argument(
        "--report-only",
        action="store_true",
        help="write the report of the runs finished so far in --out, without running any",
    )
    st.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    cg = sub.add_parser(
        "codegen",
        help="write a scenario's symbolic functions as a C library (make check compares "
        "it with Python)",
    )
    cg.add_argument("scenario", help="scenario name (see 'hqp-dex list')")
    cg.add_argument(
        "--out", default=None, help="the library's folder (default runs/codegen-<scenario>)"
    )
    cg.add_argument(
        "--prefix", default=None, help="C prefix of the symbols and files (default: the name)"
    )
    cg.add_argument(
        "--controller",
        default=None,
        help="controller of the Python run that records the check's tick (default: the scenario's)",
    )
    cg.add_argument(
        "--time",
        default="0.1",
        help="simulated time of the recorded tick [s] (default 0.1)",
    )
    cg.add_argument("--scenario-file", default=None, help="a parameter file of that scenario")
    cg.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help=SET_HELP)
    cg.add_argument(
        "--check",
        action="store_true",
        help="then build the library and run its check with make (needs a C compiler)",
    )
    b = sub.add_parser(
        "bench", help="replay a recording (--record-qps) with every QP method and report"
    )
    b.add_argument("recording", help="a recording of 'hqp-dex run ... --record-qps'")
    b.add_argument("--methods", nargs="+", default=None, help="methods (default: all installed)")
    b.add_argument("--out", default=None, help="output directory (default runs/bench-<file>)")
    b.add_argument(
        "--every", default="1", help="replay the hierarchies of every K-th tick (default 1)"
    )
    b.add_argument("--limit", default=None, help="at most N hierarchies")
    b.add_argument(
        "--export-qpbenchmark",
        default=None,
        metavar="DIR",
        help="instead of replaying, write the level QPs as a qpbenchmark test set into DIR "
        "(run it with 'qpbenchmark studies/exchange_qps.py run'; needs the bench extra)",
    )
    b.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


# ---------------------------------------------------------------------- argument checks


def _duration(text: str | None) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        raise ArgumentError(
            "--duration", f"expected a number of seconds but got {text!r}"
        ) from None
    if not (math.isfinite(value) and value > 0.0):
        raise ArgumentError("--duration", f"expected a positive finite time [s] but got {text!r}")
    if value > MAX_DURATION:
        raise ArgumentError("--duration", f"expected at most {MAX_DURATION:g} s but got {text!r}")
    return value


def _seed(text: str | None) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ArgumentError("--seed", f"expected a non-negative integer but got {text!r}") from None
    if value < 0:
        raise ArgumentError("--seed", f"expected a non-negative integer but got {text!r}")
    return value


def _can_create_in(directory: Path) -> bool:
    """Whether a file can be created in ``directory``: a probe file, created and removed at
    once (``os.access`` answers yes to root even on a read-only or virtual file system)."""
    try:
        fd, name = tempfile.mkstemp(prefix=".hqp-dex-probe-", dir=directory)
    except OSError:
        return False
    try:
        os.close(fd)
    finally:
        os.unlink(name)
    return True


def _out(text: str | None, default: Path) -> Path:
    """The output directory, checked writable (by a probe file in it, or in its nearest
    existing parent when it does not exist yet, removed at once): nothing is left behind."""
    path = default if text is None else Path(text)
    if path.is_symlink() and not path.exists():
        raise ArgumentError("--out", f"{str(path)!r} is a broken link")
    if path.exists():
        if not path.is_dir():
            raise ArgumentError("--out", f"{str(path)!r} is an existing file, not a directory")
        if not _can_create_in(path):
            raise ArgumentError("--out", f"the directory {str(path)!r} is not writable")
        return path
    parent = path.absolute().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise ArgumentError("--out", f"{str(parent)!r} is a file: {str(path)!r} cannot be made")
    if not _can_create_in(parent):
        raise ArgumentError("--out", f"{str(path)!r} cannot be made: {str(parent)!r} is read-only")
    return path


def _memory_bytes() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not a POSIX system
        return math.inf


def _check_memory(
    duration: float, step: float, bytes_per_tick: float, *, default: bool = False
) -> None:
    """``--duration`` (or the run's ``default`` duration) against the memory its record would
    need."""
    ticks = duration / step
    need = ticks * bytes_per_tick
    have = MEMORY_FRACTION * _memory_bytes()
    if need > have:
        most = have / bytes_per_tick * step
        raise ArgumentError(
            "--duration",
            f"{duration:g} s{' (the default of this run)' if default else ''} would record "
            f"{ticks:.3g} ticks (~{need / 2**30:.3g} GiB), more than "
            f"{MEMORY_FRACTION:.0%} of this machine's memory; at most {most:.4g} s",
        )


def _dim_eta(sc: object) -> int:
    """The passive joints per finger of a scenario's robot (6 when it does not say)."""
    robot = getattr(sc, "robot", None)
    space = getattr(robot, "space", None)
    return int(getattr(space, "dim_eta", 6))


def _bytes_per_tick(nq: int, n_tips: int, dim_eta: int, n_tasks: int) -> float:
    """An upper estimate of the record's size per tick [bytes] (the channels of
    :mod:`hqp_dex.sim.record`, 8-byte floats)."""
    floats = 8 * nq + n_tips * (8 + dim_eta + 3) + 3 * n_tasks + 16
    return 8.0 * floats + 64.0


# ---------------------------------------------------------------------- commands


def _positive_int(flag: str, text: str | None) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise ArgumentError(flag, f"expected a positive integer but got {text!r}") from None
    if value < 1:
        raise ArgumentError(flag, f"expected a positive integer but got {text!r}")
    return value


def _bench(args: argparse.Namespace, stage: list[str]) -> str:
    from tqdm import tqdm

    from hqp_dex.bench.recording import RecordingError, read_metadata
    from hqp_dex.bench.replay import method_names, replay, write_report

    every = _positive_int("--every", args.every) or 1
    limit = _positive_int("--limit", args.limit)
    known = method_names()
    for m in args.methods or ():
        if m not in known:
            raise ArgumentError("--methods", f"unknown method {m!r}; expected one of {known}")
    try:
        read_metadata(args.recording)
    except RecordingError as exc:
        raise ArgumentError("recording", str(exc)) from None
    if args.export_qpbenchmark is not None:
        from hqp_dex.bench.qpbenchmark_export import export_qpbenchmark

        for flag, value in (("--out", args.out), ("--methods", args.methods)):
            if value is not None:
                raise ArgumentError(flag, "has no effect with --export-qpbenchmark")
        try:
            target = _out(args.export_qpbenchmark, Path())
        except ArgumentError as exc:
            raise ArgumentError("--export-qpbenchmark", str(exc).split(": ", 1)[1]) from None
        path = export_qpbenchmark(args.recording, target, every=every, limit=limit)
        return f"wrote the level QPs of {args.recording} as a qpbenchmark test set: {path}"
    out = _out(args.out, Path("runs") / f"bench-{Path(args.recording).stem}")

    def bar(items: object, total: int) -> object:
        return tqdm(items, total=total, desc="replay", unit="pass", disable=args.no_progress)

    stage[0] = "during the replay (nothing written)"
    result = replay(args.recording, args.methods, every=every, limit=limit, progress=bar)  # type: ignore[arg-type]
    write_report(result, out)
    lines = [
        f"replayed {len({r['index'] for r in result.rows})} hierarchies with "
        f"{len(result.methods)} methods, cold and warm; report in {out / 'report.md'}"
    ]
    for e in result.summary():
        if e["group"] == "all" and e["mode"] == "warm" and e["shgeom_ratio"] == 1.0:
            lines.append(
                f"  fastest warm: {e['method']} ({e['shgeom_us']:.1f} us shifted geometric mean)"
            )
    return "\n".join(lines)


def _controller(sc: Scenario, name: str | None) -> str:
    """``--controller``: ``name`` (default: the scenario's) checked against its controllers."""
    choices = sc.controllers()
    controller = sc.default_controller if name is None else name
    if controller not in choices:
        raise ArgumentError(
            "--controller",
            f"unknown controller {controller!r} of scenario {sc.name!r}; expected one of "
            f"{sorted(choices)}",
        )
    return controller


def _backend(name: str | None) -> str:
    """``--backend``: ``c``, ``vm``, ``python`` or the default (``c`` where a C compiler is
    found, else ``vm`` with a one-line notice on stderr)."""
    from hqp_dex.codegen.backend import LOOP_BACKENDS, resolve_backend

    if name is not None and name not in LOOP_BACKENDS:
        raise ArgumentError("--backend", f"expected one of {list(LOOP_BACKENDS)} but got {name!r}")
    try:
        backend, notice = resolve_backend(name)
    except CompileError as exc:
        raise ArgumentError("--backend", str(exc)) from None
    if notice is not None:
        print(notice, file=sys.stderr)
    return backend


def _codegen(args: argparse.Namespace, stage: list[str]) -> tuple[str, int]:
    import re
    import shutil
    import subprocess

    from hqp_dex.codegen import (
        library_functions,
        record_tick,
        require_grasp_scene,
        tick_inputs,
        write_library,
    )
    from hqp_dex.scenario import get

    cls = get(args.scenario)
    prefix = args.prefix if args.prefix is not None else args.scenario.replace("-", "_")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise ArgumentError("--prefix", f"expected a C identifier but got {prefix!r}")
    time = _duration(args.time) or 0.1
    if args.out is not None:
        _out(args.out, Path())
    make = shutil.which("make")
    if args.check and make is None:
        raise ArgumentError("--check", "needs 'make' and a C compiler, but 'make' is not found")
    sc = cls.load(_scenario_file(args.scenario_file), overrides=_overrides(args.set))
    require_grasp_scene(sc)  # before the run: a scenario without the functions fails now
    controller = _controller(sc, args.controller)
    if time < sc.step:
        raise ArgumentError(
            "--time", f"expected at least one control step ({sc.step:g} s) but got {args.time!r}"
        )
    out = _out(args.out, Path("runs") / f"codegen-{sc.name}")
    stage[0] = "during the Python run (nothing written)"
    state, parts = record_tick(sc, controller, time)
    functions = library_functions(sc, prefix, **parts)
    inputs = tick_inputs(sc, functions, state)
    stage[0] = f"while writing {out}"
    source = args.scenario_file or f"the shipped {sc.name} parameters"
    write_library(out, prefix, functions, inputs, state, source=source)
    lines = [
        f"wrote the C library {prefix!r} of {sc.name} ({len(functions)} functions) to {out}",
        *(f"  {lf.name}" for lf in functions),
        f"build and check it with: make -C {out} check",
    ]
    if not args.check:
        return "\n".join(lines), EXIT_OK
    stage[0] = f"while building {out} (the library is written)"
    proc = subprocess.run(
        [str(make), "-C", str(out), "check"], capture_output=True, text=True, check=False
    )
    lines.append(proc.stdout.strip())
    if proc.returncode != 0:
        lines.append(proc.stderr.strip())
        lines.append(f"make check failed (exit {proc.returncode})")
        return "\n".join(lines), EXIT_FAILED
    return "\n".join(lines), EXIT_OK


def _list() -> str:
    from hqp_dex.scenario import scenarios

    known = scenarios()
    w = max(len(n) for n in known)
    return "\n".join(f"{name:<{w}}  {cls.title}" for name, cls in known.items())


def _describe(args: argparse.Namespace) -> str:
    from hqp_dex.scenario import load_scenario

    file = _scenario_file(args.scenario_file)
    return load_scenario(args.scenario, file, overrides=_overrides(args.set)).describe()


def _scenario_file(text: str | None) -> Path | None:
    if text is None:
        return None
    path = Path(text)
    if not path.is_file():
        raise ArgumentError("--scenario-file", f"no such file: {text!r}")
    return path


def _record_file(text: str | None) -> Path | None:
    """The recording's file, checked writable without creating anything."""
    if text is None:
        return None
    path = Path(text)
    if path.is_dir():
        raise ArgumentError("--record-qps", f"{text!r} is a directory, expected a file")
    parent = path.absolute().parent
    if not parent.is_dir():
        raise ArgumentError("--record-qps", f"the directory of {text!r} does not exist")
    if not _can_create_in(parent):
        raise ArgumentError(
            "--record-qps", f"{text!r} cannot be written: its directory is read-only"
        )
    return path


def _run(args: argparse.Namespace, stage: list[str]) -> tuple[str, int]:
    from hqp_dex.scenario import get

    duration = _duration(args.duration)
    seed = _seed(args.seed)
    record_file = _record_file(args.record_qps)
    cls = get(args.scenario)  # an unknown name fails here, before anything is built
    if args.out is not None:
        _out(args.out, Path())
    overrides = _overrides(args.set)
    sc = cls.load(_scenario_file(args.scenario_file), overrides=overrides)
    controller = _controller(sc, args.controller)
    backend = _backend(args.backend)
    out = _out(args.out, Path("runs") / f"{sc.name}-{controller}")
    if args.animate is not None and not sc.animates:
        raise ArgumentError(
            "--animate", f"scenario {sc.name!r} draws no animation (its figures are 2D plots)"
        )
    if duration is not None and round(duration / sc.step) < 1:
        raise ArgumentError(
            "--duration",
            f"expected at least one control step ({sc.step:g} s) but got {args.duration!r}",
        )
    plant = sc.build_plant()
    _check_memory(
        sc.controllers()[controller].duration if duration is None else duration,
        sc.step,
        _bytes_per_tick(plant.nq, plant.N, _dim_eta(sc), MAX_TASKS)
        + (RECORDING_BYTES_PER_TICK if record_file is not None else 0.0),
        default=duration is None,
    )
    from hqp_dex.scenario import run_scenario

    recorders: list[HierarchyRecorder] = []

    def prepare(ctrl: object) -> None:
        if record_file is None:
            return
        from hqp_dex.bench import HierarchyRecorder, recording_metadata

        if not hasattr(getattr(ctrl, "resolver", None), "recorder"):
            raise ArgumentError(
                "--record-qps",
                f"the controller {controller!r} of scenario {sc.name!r} solves no hierarchy of "
                "QPs; use an HQP controller",
            )
        meta = recording_metadata(
            scenario=sc.name, controller=controller, period=sc.step, parameters=sc.data.values
        )
        recorders.append(HierarchyRecorder(record_file, meta))
        recorders[0].attach(ctrl)
        stage[0] = f"after the simulation started; outputs in {out} may be partial or missing"

    if record_file is None:
        stage[0] = f"after the simulation started; outputs in {out} may be partial or missing"
    try:
        rec = run_scenario(
            sc,
            controller=controller,
            out=out,
            duration=duration,
            seed=seed,
            progress=not args.no_progress,
            figures=not args.no_figures,
            prepare=prepare,
            backend=backend,
        )
    finally:
        for r in recorders:
            r.close()
    s = rec.summary
    lines = [
        f"{s['scenario']} with the {s['controller']} controller: {s['duration_s']:.3f} s simulated "
        f"in {s['wall_time_s']:.2f} s wall time",
        f"  controller tick: median {s['tick_time_us']['median']:.0f} us, "
        f"p99 {s['tick_time_us']['p99']:.0f} us "
        f"(first stage: median {s['first_stage_time_us']['median']:.0f} us)",
        f"  plant step:      median {s['plant_step_time_us']['median']:.0f} us, "
        f"p99 {s['plant_step_time_us']['p99']:.0f} us ({s['backend']} backend)",
        f"  object error max: {s['object_position_error_max_m'] * 1e3:.3f} mm, "
        f"{math.degrees(s['object_orientation_error_max_rad']):.3f} deg",
        f"  force error max {s['force_error_max_N']:.3f} N; contacts lost {s['contacts_lost']}; "
        f"object dropped: {s['object_dropped']}",
    ]
    if "qdot_jump_max" in s:
        lines.append(
            f"  largest commanded-velocity jump at a switch: {s['qdot_jump_max']:.4f} rad/s"
        )
    if "hard_violation_max" in s and "hqp" in s:
        h = s["hqp"]
        lines.append(
            f"  HQP: hard-level violation max {s['hard_violation_max']:.1e}; "
            f"least-violation ticks {h.get('least_violation_ticks')}, "
            f"solver failures {h.get('failures')}"
        )
    if recorders:
        r = recorders[0]
        ticks = max(int(s["steps"]), 1)
        lines.append(
            f"  recorded {r.solves} hierarchies to {record_file} (recording: "
            f"{1e6 * r.record_time / ticks:.1f} us per tick within the tick, "
            f"{r.write_time:.2f} s to write the file after the run)"
        )
    if s.get("partial"):
        lines.append(f"  interrupted: partial outputs in {out}")
        lines.append(s["verdict"])
        return "\n".join(lines), EXIT_INTERRUPTED
    if args.animate is not None and rec["t"].size > 1:
        path = sc.animate(rec, out / f"run.{args.animate}")
        lines.append(f"  animation: {path}")
    lines.append(f"  outputs in {out}")
    lines.append(s["verdict"])
    return "\n".join(lines), EXIT_OK if s["success"] else EXIT_FAILED


def _study(args: argparse.Namespace, stage: list[str]) -> tuple[str, int]:
    from hqp_dex.scenario import get
    from hqp_dex.study import PerturbationModel, StudySpec, StudyStore, check_scheduler

    runs = _positive_int("--runs", args.runs)
    assert runs is not None
    seed = _seed(args.seed)
    duration = _duration(args.duration)
    workers = _positive_int("--workers", args.workers)
    if args.scheduler is not None and workers is not None:
        raise ArgumentError("--workers", "has no effect with --scheduler (the cluster's own)")
    cls = get(args.scenario)
    overrides = _overrides(args.set)
    file = _scenario_file(args.scenario_file)
    sc = cls.load(file, overrides=overrides)  # a bad scenario fails here, nothing written
    choices = sc.controllers()
    names = tuple(c.strip() for c in args.controllers.split(",") if c.strip())
    if not names or len(set(names)) != len(names):
        raise ArgumentError(
            "--controllers",
            f"expected distinct names separated by commas, got {args.controllers!r}",
        )
    for c in names:
        if c not in choices:
            raise ArgumentError(
                "--controllers",
                f"unknown controller {c!r} of scenario {sc.name!r}; expected some of "
                f"{sorted(choices)}",
            )
    model = PerturbationModel.load(args.perturbations, defaults=not args.no_defaults)
    try:  # the model applies to this scenario: its fields exist, a draw validates
        draw = model.overrides(model.draw(0, 0), sc.data.values) if model.names else {}
        cls.load(file, overrides={**overrides, **draw})
    except KeyError as exc:
        raise ArgumentError(
            "--perturbations",
            f"the scenario {sc.name!r} has no field {exc} that the model perturbs; "
            "leave that factor out (--no-defaults and a model file)",
        ) from None
    if duration is not None and round(duration / sc.step) < 1:
        raise ArgumentError("--duration", f"expected at least one step ({sc.step:g} s)")
    out = _out(args.out, Path("runs") / f"study-{sc.name}")
    if args.report_only:  # the study in the folder, whatever its specification
        if not (out / "study.json").exists():
            raise ArgumentError("--report-only", f"{str(out)!r} holds no study to report on")
        return _study_report(out, f"report of the runs finished so far in {out}"), EXIT_OK
    spec = StudySpec(
        scenario=sc.name,
        scenario_file=None if file is None else str(file.resolve()),
        overrides=overrides,
        controllers=names,
        runs=runs,
        seed=int(seed or 0),
        model=model.as_dict(),
        faults=bool(args.faults),
        duration=duration,
    )
    store = StudyStore(out)
    if (out / "study.json").exists() and store.spec() != spec.as_dict():
        store.open(spec.as_dict(), "")  # raises: another study, named differences
    if args.scheduler is not None:
        check_scheduler(args.scheduler)
    from hqp_dex.study import run_study

    stage[0] = f"after the study started; finished runs are kept in {out / 'results'}"
    try:
        stats = run_study(
            spec, out, scheduler=args.scheduler, workers=workers, progress=not args.no_progress
        )
    except KeyboardInterrupt:
        kept = len(store.finished())
        print(
            f"hqp-dex: study interrupted: {kept} runs kept in {out / 'results'}; run the same "
            "command again to resume",
            file=sys.stderr,
        )
        return "", EXIT_INTERRUPTED
    lines = [
        f"study of {sc.name}: {stats.total} runs ({runs} samples x {len(names)} controllers); "
        f"{stats.skipped} already done, {stats.done} run now ({stats.failed} failed, "
        f"{stats.errors} errors); results in {out / 'results'}"
    ]
    if args.report:
        lines.append(_study_report(out, ""))
    return "\n".join(line for line in lines if line), EXIT_OK


def _study_report(out: Path, title: str) -> str:
    """Write the study's report; its per-controller lines."""
    from hqp_dex.study.report import StudyReport, success_table, write_report

    path = write_report(out)
    lines = [title]
    for e in success_table(StudyReport(out).rows):
        lines.append(
            f"  {e['controller']}: {e['successes']}/{e['runs']} succeeded "
            f"({100 * e['rate']:.1f} %, 95 % Wilson [{100 * e['wilson_low']:.1f}, "
            f"{100 * e['wilson_high']:.1f}] %)"
        )
    lines.append(f"  report in {path}")
    return "\n".join(line for line in lines if line)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hqp-dex`` console script; returns the exit status."""
    args = _parser().parse_args(argv)
    stage = [NOTHING_WRITTEN]
    try:
        if args.command == "list":
            print(_list())
        elif args.command == "describe":
            print(_describe(args))
        elif args.command == "run":
            text, code = _run(args, stage)
            print(text)
            return code
        elif args.command == "study":
            text, code = _study(args, stage)
            if text:
                print(text)
            return code
        elif args.command == "codegen":
            text, code = _codegen(args, stage)
            print(text)
            return code
        elif args.command == "bench":
            print(_bench(args, stage))
    except HqpDexError as exc:
        if stage[0] != NOTHING_WRITTEN:  # the work had started: not a bad argument
            print(f"hqp-dex: error {stage[0]}: {exc}", file=sys.stderr)
            return EXIT_FAILED
        print(f"hqp-dex: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"hqp-dex: interrupted {stage[0]}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
