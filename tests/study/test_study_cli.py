"""``hqp-dex study`` end to end on real Dask clusters: a study submitted to a scheduler with
two worker processes survives one of them killed mid-study (every run exactly once), an
interrupted study resumes with no duplicate and no missing run, and bad input is refused
with one line, exit 2 and nothing written."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from hqp_dex.cli import main
from hqp_dex.study import StudyStore

SHORT = ["--duration", "0.1", "--no-progress"]
ENV = {**os.environ, "PYTHONWARNINGS": "ignore"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _dask(*args: str) -> subprocess.Popen[bytes]:
    """A ``dask`` command-line program in its own process group (killed as a whole)."""
    return subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_" + args[0], *args[1:]],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        env=ENV,
    )


def _kill(p: subprocess.Popen[bytes]) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, signal.SIGKILL)
    p.wait(timeout=30)


def _wait_for_file(folder: Path, stop: threading.Event, timeout: float = 240.0) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout and not stop.is_set():
        if folder.is_dir() and any(folder.glob("*.parquet")):
            return True
        time.sleep(0.05)
    return False


def _exactly_once(out: Path, controllers: list[str], runs: int) -> list[dict[str, object]]:
    rows = StudyStore(out).read()
    ids = [(r["controller"], r["sample_id"]) for r in rows]
    assert sorted(ids) == sorted((c, k) for c in controllers for k in range(runs))
    assert len({r["run_id"] for r in rows}) == len(rows)
    return rows


def test_a_worker_killed_mid_study_loses_no_run(repo_tmp: Path) -> None:
    from distributed import Client

    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = _dask("scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard")
    workers: list[subprocess.Popen[bytes]] = []
    try:
        for _ in range(2):
            workers.append(
                _dask("worker", address, "--nthreads", "1", "--no-dashboard", "--no-nanny")
            )
        with Client(address, timeout=60) as client:
            client.wait_for_workers(2, timeout=120)
            pids = sorted(client.run(os.getpid).values())
        out = repo_tmp / "study"
        stop = threading.Event()
        killed: list[int] = []

        done_at_kill: list[int] = []

        def killer() -> None:
            if _wait_for_file(out / "results", stop):
                done_at_kill.append(len(list((out / "results").glob("*.parquet"))))
                killed.append(workers[0].pid)
                _kill(workers[0])

        th = threading.Thread(target=killer)
        th.start()
        try:
            code = main(
                ["study", "exchange", "--runs", "3", "--scheduler", address,
                 "--out", str(out), *SHORT]
            )  # fmt: skip
        finally:
            stop.set()
            th.join()
        assert code == 0
        assert killed, "the study ended before a worker could be killed"
        assert done_at_kill[0] < 6  # runs were left: the survivor finished them
        rows = _exactly_once(out, ["projection", "hqp"], 3)
        assert all(r["error"] is None for r in rows)
        survivor = next(p for p in pids if p != killed[0])
        assert any(r["pid"] == survivor for r in rows)
    finally:
        for p in [*workers, scheduler]:
            _kill(p)


def test_an_interrupted_study_resumes_without_duplicates(repo_tmp: Path) -> None:
    out = repo_tmp / "study"
    cmd = [sys.executable, "-m", "hqp_dex.cli", "study", "exchange", "--runs", "4",
           "--controllers", "projection", "--workers", "1", "--out", str(out), *SHORT]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV)
    try:
        assert _wait_for_file(out / "results", threading.Event()), "no run finished"
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    kept = StudyStore(out).finished()
    if p.returncode == 130:
        assert "run the same command again to resume" in err.decode()
        assert 1 <= len(kept) <= 4  # an interrupt while the cluster closes keeps all four
    else:  # the interrupt came too late to cut anything: the study had finished
        assert p.returncode == 0 and len(kept) == 4
    again = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(kept)} already done, {4 - len(kept)} run now" in again.stdout
    _exactly_once(out, ["projection"], 4)


def _refused(
    args: list[str], capsys: pytest.CaptureFixture[str], root: Path, scenario: str = "exchange"
) -> str:
    before = sorted(root.rglob("*"))
    assert main(["study", scenario, *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert sorted(root.rglob("*")) == before  # nothing written
    return err[0]


def test_an_unknown_factor_is_refused(repo_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = repo_tmp / "model.toml"
    m.write_text("[pad_stiffnes]\nrange = [0.5, 1.5]\n")
    line = _refused(["--perturbations", str(m), "--out", str(repo_tmp / "o")], capsys, repo_tmp)
    assert "'pad_stiffnes'" in line and "unknown factor" in line


def test_a_negative_range_is_refused(repo_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    m = repo_tmp / "model.toml"
    m.write_text("[friction]\nrange = [-0.2, 1.0]\n")
    line = _refused(["--perturbations", str(m), "--out", str(repo_tmp / "o")], capsys, repo_tmp)
    assert "'friction'" in line and "cannot be negative" in line


def test_an_unreachable_scheduler_is_refused(
    repo_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    address = f"tcp://127.0.0.1:{_free_port()}"
    line = _refused(["--scheduler", address, "--out", str(repo_tmp / "o")], capsys, repo_tmp)
    assert f"cannot reach a Dask scheduler at {address!r}" in line


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--runs", "0"], "--runs: expected a positive integer"),
        (["--controllers", "projection,nope"], "unknown controller 'nope'"),
        (["--controllers", "hqp,hqp"], "expected distinct names"),
        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers: has no effect"),
        (["--perturbations", "missing.toml"], "no such file"),
        (["--seed", "-3"], "--seed: expected a non-negative integer"),
    ],
)
def test_bad_arguments_are_refused(
    repo_tmp: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    line = _refused([*args, "--out", str(repo_tmp / "o")], capsys, repo_tmp)
    assert message in line


def test_a_model_that_does_not_fit_the_scenario_is_refused(
    repo_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the lift scenario has per-link lengths, not the exchange's robot.link_length
    line = _refused(["--out", str(repo_tmp / "o")], capsys, repo_tmp, scenario="lift")
    assert "has no field 'link_length' that the model perturbs" in line


def test_another_study_in_the_folder_is_refused(
    repo_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = repo_tmp / "o"
    StudyStore(out).open({"scenario": "exchange", "runs": 1}, "0.1.0")
    line = _refused(["--out", str(out)], capsys, repo_tmp)
    assert "holds another study" in line


def test_report_only_writes_the_report_of_the_finished_runs(
    repo_tmp: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = repo_tmp / "o"
    store = StudyStore(out)
    store.open({"scenario": "exchange", "runs": 2}, "0.1.0")
    for k, ok in enumerate((True, False)):
        store.append({"run_id": f"hqp/{k:06d}", "controller": "hqp", "sample_id": k,
                      "p_object_mass": 1.0 + 0.1 * k, "success": ok, "error": None,
                      "failures": "" if ok else "tip 3 lost its contact at t = 2 s",
                      "failure_kinds": "" if ok else "tip 3 lost its contact"})  # fmt: skip
    assert main(["study", "exchange", "--out", str(out), "--report-only"]) == 0
    text = capsys.readouterr().out
    assert "hqp: 1/2 succeeded (50.0 %, 95 % Wilson [9.5, 90.5] %)" in text
    assert (out / "report.md").is_file()
    assert sorted(p.name for p in (out / "results").iterdir()) == [
        "hqp-000000.parquet",
        "hqp-000001.parquet",
    ]  # nothing run


def test_report_only_needs_a_study(repo_tmp: Path, capsys: pytest.CaptureFixture[str]) -> None:
    line = _refused(["--report-only", "--out", str(repo_tmp / "o")], capsys, repo_tmp)
    assert "holds no study to report on" in line
