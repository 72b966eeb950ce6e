"""The benchmark generators of hqp_dex.bench.hierarchies make the structure each kind claims,
and the benchmark scripts (studies/bench_hqp_kinds.py, studies/bench_ik.py,
studies/bench_hqp_api.py) run on short settings. No timing is asserted."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from hqp_dex.bench.hierarchies import (
    KINDS,
    NEAR_SINGULAR,
    HierarchyData,
    hierarchy,
    hierarchy_data,
    tick_sequence,
    walk,
    whole_body_chains,
)
from hqp_dex.bench.level_qps import reference_solve
from hqp_dex.hqp import HierarchicalSolver, Level

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _datas(kind: str, n: int, ticks: int = 3, seed: int = 7) -> list[HierarchyData]:
    """The raw data of a short walk (the structure must hold at every tick)."""
    rng = np.random.default_rng(seed)
    data = hierarchy_data(kind, rng, n)
    out = [data]
    for _ in range(ticks - 1):
        data = walk(data, rng, 0.05)
        out.append(data)
    return out


def _is_box(lv: Level, n: int) -> bool:
    return lv.p >= n and np.array_equal(lv.C[:n], np.eye(n)) and lv.m == 0


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_kind_is_seeded_and_well_formed(kind: str) -> None:
    n = 100 if kind == "whole-body" else 20
    a = hierarchy(kind, np.random.default_rng(3), n)
    b = hierarchy(kind, np.random.default_rng(3), n)
    assert len(a) == len(b) >= 2
    for x, y in zip(a, b, strict=True):
        assert isinstance(x, Level) and x.n == n
        for f in ("A", "b", "C", "lower", "upper"):
            assert np.array_equal(getattr(x, f), getattr(y, f))
    if kind != "eq":
        assert _is_box(a[0], n)
    seq = tick_sequence(kind, np.random.default_rng(3), n, 4)
    assert len(seq) == 4 and all(len(h) == len(a) for h in seq)
    moved = [
        not np.array_equal(getattr(x, f), getattr(y, f))
        for x, y in zip(seq[0], seq[-1], strict=True)
        for f in ("A", "b", "lower", "upper")
    ]
    assert any(moved)  # the walk moves the data


def test_the_walk_keeps_zeros_and_positive_arrays() -> None:
    data = hierarchy_data("whole-body", np.random.default_rng(0), 100)
    moved = walk(data, np.random.default_rng(1), 0.5)
    for key, v in data.arrays.items():
        assert np.array_equal(v == 0.0, moved.arrays[key] == 0.0), key
    assert (moved.arrays["xmax"] > 0).all()
    assert moved.ints is data.ints


@pytest.mark.parametrize("n", [8, 20, 50])
def test_eq_bounds_rows_are_inequalities_with_equal_bounds(n: int) -> None:
    for data in _datas("eq-bounds", n):
        levels = data.levels()
        assert 3 <= len(levels) <= 9
        for lv in levels[1:]:
            assert lv.m == 0 and lv.p >= 1
            assert np.array_equal(lv.lower, lv.upper)


@pytest.mark.parametrize("n", [8, 20, 50])
def test_repeated_across_repeats_a_row_of_a_level_above_with_another_target(n: int) -> None:
    for data in _datas("repeated-across", n):
        levels = data.levels()
        copies = data.ints["copies"]
        assert len(copies) == len(levels) - 2 >= 1
        for k, r, j, i in copies:
            lower, upper = levels[k + 1], levels[j + 1]
            assert j < k
            assert np.array_equal(lower.A[r], upper.A[i])
            assert abs(lower.b[r] - upper.b[i]) >= 0.1


@pytest.mark.parametrize("n", [8, 20])
def test_beyond_box_level_is_limited_by_the_held_box(n: int) -> None:
    for data in _datas("beyond-box", n):
        levels = data.levels()
        S, xmax = data.ints["S"], data.arrays["xmax"]
        push = levels[1]
        # the rows on S are box rows (dependent on the held bounds), with targets beyond them
        assert np.array_equal(push.A[: len(S)], np.eye(n)[S])
        assert (np.abs(push.b[: len(S)]) > xmax[S]).all()
        for x in (
            reference_solve(levels, n).x,
            HierarchicalSolver(n, strategy="qp").solve(levels).x,
        ):
            assert np.allclose(np.abs(x[S]), xmax[S], atol=1e-7)  # the box is active on S
            assert np.linalg.norm(push.residual(x)) > 0.1  # the level is left unmet
            # ... only in the rows the box holds: its other rows are met
            assert np.abs(push.residual(x)[len(S) + 1 :]).max() < 1e-7


@pytest.mark.parametrize("n", [8, 20, 50])
def test_repeated_within_has_a_repeated_row_with_a_conflicting_target(n: int) -> None:
    for data in _datas("repeated-within", n):
        levels = data.levels()
        for k, lv in enumerate(levels[1:]):
            i, j = data.ints["dup"][k]
            c = lv.A[j] @ lv.A[i] / (lv.A[i] @ lv.A[i])
            assert c in (1.0, -1.0, 2.0, 0.5)
            assert np.allclose(lv.A[j], c * lv.A[i], rtol=0, atol=1e-14)
            assert abs(lv.b[j] - c * lv.b[i]) >= 0.1 - 1e-12


def test_regular_kinds() -> None:
    levels = hierarchy("regular", np.random.default_rng(0), 50, 8)
    assert len(levels) == 9
    A = np.vstack([lv.A for lv in levels[1:]])
    assert np.linalg.matrix_rank(A) == A.shape[0] < 50  # independent rows
    scaled = hierarchy("scaled", np.random.default_rng(0), 50)
    norms = np.concatenate([np.linalg.norm(lv.A, axis=1) for lv in scaled[1:]])
    assert norms.max() / norms.min() > 1e3
    tight = hierarchy("tight-box", np.random.default_rng(0), 20)
    assert tight[0].upper.max() <= 0.375


@pytest.mark.parametrize("kind", ["damped", "damped-singular"])
def test_damped_levels_carry_lambda_equal_to_the_target_norm(kind: str) -> None:
    for data in _datas(kind, 20):
        levels = data.levels()
        assert levels[0].damping is None
        for lv in levels[1:]:
            assert lv.damping == pytest.approx(np.linalg.norm(lv.b))
        if kind == "damped-singular":
            s = np.linalg.svd(levels[1].A, compute_uv=False)
            assert levels[1].m >= 3
            assert s[-1] / s[0] < 10 * NEAR_SINGULAR


def test_whole_body_sizes_and_sparsity() -> None:
    n = 150
    levels = hierarchy("whole-body", np.random.default_rng(0), n, 9)
    assert len(levels) == 10
    assert levels[0].p == n + n // 20 and levels[-1].name == "posture"
    ch = whole_body_chains(n)
    assert sum(len(c) for c in ch.values()) == n
    by_name = {lv.name: lv for lv in levels}
    touched = np.flatnonzero(np.abs(by_name["left_hand"].A).sum(axis=0))
    assert set(touched) <= set(ch["base"]) | set(ch["left_arm"])
    for n_wb, levels_wb in ((100, None), (200, None)):
        hs = hierarchy("whole-body", np.random.default_rng(1), n_wb, levels_wb)
        assert 6 <= len(hs) <= 10


def _load(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(name, STUDIES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def test_bench_hqp_kinds_runs_short(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = _load("bench_hqp_kinds")
    argv = ["--kinds", "beyond-box", "--sizes", "8", "--ticks", "3", "--rounds", "1"]
    argv += ["--ref-samples", "1", "--methods", "auto", "daqp", "--out-dir", str(tmp_path)]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    assert "| beyond-box | 8 |" in out
    assert (tmp_path / "bench_hqp_kinds.csv").read_text().count("\n") == 3


def test_bench_ik_runs_short() -> None:
    pytest.importorskip("pink")
    try:
        importlib.metadata.version("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        pytest.skip("example-robot-data (the Panda URDF) is not installed")
    import pink

    ik = _load("bench_ik")
    robot = ik.load_panda()
    assert robot.model.nv == 7
    settings = ik.IkSettings()
    traces, table = ik.run_tracking(robot, settings, 15, 5)
    assert set(traces) == set(ik.METHODS) and "pink-damped" in table
    for tr in traces.values():
        assert len(tr.solve) == 20
        assert (tr.q_final >= robot.q_min - 1e-9).all() and (tr.q_final <= robot.q_max + 1e-9).all()
    traces, table, q_best = ik.run_out_of_reach(robot, settings, 10, random_starts=0)
    assert "cost gap" in table and q_best.shape == (7,)
    # the written-out Pink tick is pink.solve_ik
    p = ik.PinkIk(robot, settings, damped=True, q0=ik.Q_READY)
    target = ik.out_of_reach_target(robot)
    p.frame_task.set_target(target)
    v_ref = pink.solve_ik(
        p.configuration, p.tasks, settings.dt, solver="daqp", damping=1e-12, limits=p.limits
    )
    assert np.allclose(p.step(target).v, v_ref, rtol=0, atol=1e-12)


def test_bench_hqp_api_runs_short(capsys: pytest.CaptureFixture[str]) -> None:
    """The one-call / levels / diagnostics benchmark prints its three tables; a bad
    ``--rounds`` is refused."""
    bench = _load("bench_hqp_api")
    assert bench.main(["--rounds", "1"]) == 0
    out = capsys.readouterr().out
    for row in ("| solve_hierarchy |", "| Level() x 3 |", "| .summary() |"):
        assert row in out
    with pytest.raises(SystemExit) as err:
        bench.main(["--rounds", "0"])
    assert err.value.code == 2
