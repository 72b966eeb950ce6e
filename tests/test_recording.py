"""Recordings of the hierarchies the HQP first stage solves (hqp_dex.bench): the round trip
is bit for bit, recording does not change the run, a replay reproduces every solution, and
bad files and arguments are clear errors."""

from __future__ import annotations

import copy
import shutil

import numpy as np
import pytest
from conftest import REPO

from hqp_dex.bench import HierarchyRecorder, RecordingError, read_recording, recording_metadata
from hqp_dex.cli import main
from hqp_dex.hqp import HierarchicalSolver
from hqp_dex.scenario import run_scenario

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("recording")

DURATION = 0.3  # the free tips' approach enters: transitions, two hierarchies a tick


@pytest.fixture(scope="module")
def recorded(exchange):  # type: ignore[no-untyped-def]
    """A short HQP run recorded, with a deep copy of every hierarchy handed to the recorder
    (the file in the repository's git-ignored scratch directory, removed afterwards)."""
    directory = REPO / ".pytest_tmp" / "recording"
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "run.parquet"
    seen = []
    meta = recording_metadata(
        scenario="exchange", controller="hqp", period=exchange.step, parameters={"a": 1}
    )
    recorder = HierarchyRecorder(path, meta)

    def spy(t, levels, solution, time_us, **kw):  # type: ignore[no-untyped-def]
        seen.append((t, copy.deepcopy(list(levels)), np.array(solution.x), kw))
        recorder.record(t, levels, solution, time_us, **kw)

    def prepare(ctrl):  # type: ignore[no-untyped-def]
        recorder.attach(ctrl)
        ctrl.resolver.recorder = spy

    rec = run_scenario(
        exchange, controller="hqp", duration=DURATION, progress=False, prepare=prepare
    )
    recorder.close()
    yield path, seen, rec
    shutil.rmtree(directory, ignore_errors=True)


def test_the_reader_gives_back_every_level_and_solution_bit_for_bit(recorded):
    path, seen, _ = recorded
    back = list(read_recording(path))
    assert len(back) == len(seen) > round(DURATION / 0.002)  # transitions: more than a tick
    for r, (t, levels, x, kw) in zip(back, seen, strict=True):
        assert r.t == t and r.solve == kw["solve"] and r.transition == kw["transition"]
        assert r.tick == round(t / 0.002) and r.phase == "phase 1"
        assert r.n == levels[0].n and len(r.levels) == len(levels)
        for a, b in zip(r.levels, levels, strict=True):
            assert a.name == b.name
            for key in ("A", "b", "C", "lower", "upper"):
                assert np.array_equal(getattr(a, key), getattr(b, key)), key
        assert np.array_equal(r.x, x)
        assert r.status in ("satisfied", "least_violation") and r.time_us > 0.0
    assert {r.solve for r in back} == {"tick", "transition x^"}


def test_recording_does_not_change_the_run(recorded, exchange):
    _, _, rec = recorded
    plain = run_scenario(exchange, controller="hqp", duration=DURATION, progress=False)
    for ch in ("q", "q_d", "eta_d", "qdot_command", "force_normal", "object_pose"):
        assert np.array_equal(rec[ch], plain[ch]), ch


def test_a_replay_along_the_recorded_sequence_reproduces_every_solution(recorded):
    path, _, _ = recorded
    solvers: dict[tuple[int, str], HierarchicalSolver] = {}
    for r in read_recording(path):
        sv = solvers.setdefault((r.n, r.solve), HierarchicalSolver(r.n, solver="daqp"))
        assert r.x is not None
        np.testing.assert_allclose(sv.solve(r.levels).x, r.x, rtol=0.0, atol=1e-9)


def test_a_file_that_is_no_recording_is_a_clear_error(repo_tmp):
    import pyarrow as pa
    import pyarrow.parquet as pq

    with pytest.raises(RecordingError, match="no recording at"):
        read_recording(repo_tmp / "absent.parquet")
    text = repo_tmp / "notes.parquet"
    text.write_text("not parquet")
    with pytest.raises(RecordingError, match="not a Parquet file"):
        read_recording(text)
    other = repo_tmp / "other.parquet"
    pq.write_table(pa.table({"a": [1, 2]}), other)
    with pytest.raises(RecordingError, match=r"no 'hqp_dex\.recording' metadata"):
        read_recording(other)


def test_a_recording_missing_a_column_is_named(recorded, repo_tmp):
    import pyarrow.parquet as pq

    path, _, _ = recorded
    table = pq.read_table(path).drop_columns(["x"])
    cut = repo_tmp / "cut.parquet"
    pq.write_table(table, cut)
    with pytest.raises(RecordingError, match=r"missing column\(s\) \['x'\]"):
        read_recording(cut)


def test_record_qps_needs_an_hqp_controller_and_a_file(repo_tmp, capsys, monkeypatch):
    monkeypatch.chdir(repo_tmp)
    out, file = repo_tmp / "out", repo_tmp / "r.parquet"
    args = ["run", "exchange", "--out", str(out), "--no-progress", "--duration", "0.01"]
    assert main([*args, "--record-qps", str(file)]) == 2  # the default: the projection law
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "--record-qps" in err[0] and "solves no hierarchy" in err[0]
    assert main([*args, "--controller", "hqp", "--record-qps", str(repo_tmp)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "is a directory" in err[0]
    assert not out.exists() and not file.exists()
    # and an HQP run records
    assert main([*args, "--controller", "hqp", "--record-qps", str(file)]) in (0, 1)
    n = len(list(read_recording(file)))
    assert n >= 5 and f"recorded {n} hierarchies to {file}" in capsys.readouterr().out


SHIPPED = REPO / "studies" / "data" / "exchange-hqp.parquet"


def test_the_shipped_recording_of_the_exchange_replays_to_its_solutions():
    """The recording shipped with the project (regenerate it with the README's command): the
    whole HQP exchange, 5323 hierarchies of real control ticks. A replay along the sequence
    with warm solvers, as in the loop, reproduces every recorded solution."""
    from hqp_dex.bench.recording import read_metadata

    meta = read_metadata(SHIPPED)
    assert meta["scenario"] == "exchange" and meta["controller"] == "hqp"
    solver = meta["parameters"]["hqp"]["solver"]
    solvers: dict[tuple[int, str], HierarchicalSolver] = {}
    count, worst = 0, 0.0
    for r in read_recording(SHIPPED):
        sv = solvers.setdefault((r.n, r.solve), HierarchicalSolver(r.n, solver=solver))
        assert r.x is not None
        worst = max(worst, float(np.max(np.abs(sv.solve(r.levels).x - r.x))))
        count += 1
    assert count == 5323
    assert worst <= 1e-9
