"""``hqp-dex run``: every bad argument is refused before any work, with exit status 2, one line
on standard error that names it, and nothing written (no output directory, no ``runs/``).

The simulation must never start: :func:`hqp_dex.scenario.run_scenario` (which ``_run`` imports
at call time) and the loop itself are replaced by a function that fails the test."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path

import pytest

from hqp_dex import cli
from hqp_dex.cli import MAX_DURATION, main


class _Started(Exception):  # noqa: N818 - not an error: the checks passed
    """Raised by the stand-in of the simulation: every check had passed (not an
    :class:`~hqp_dex.exceptions.HqpDexError`, so that ``main`` lets it through)."""


@pytest.fixture
def no_simulation(monkeypatch: pytest.MonkeyPatch) -> list[object]:
    """Replace the run path by a recorder that raises :class:`_Started`; the calls made."""
    calls: list[object] = []

    def started(*args: object, **kwargs: object) -> None:
        calls.append(args)
        raise _Started("the simulation started")

    monkeypatch.setattr("hqp_dex.scenario.run_scenario", started)
    monkeypatch.setattr("hqp_dex.sim.runner.run_closed_loop", started)
    return calls


def _tree(root: Path) -> list[tuple[str, int]]:
    """Every path under ``root`` with its size (directories: -1)."""
    return sorted(
        (str(p.relative_to(root)), -1 if p.is_dir() else p.lstat().st_size) for p in root.rglob("*")
    )


def _refused(
    args: list[str], repo_tmp: Path, capsys: pytest.CaptureFixture[str], calls: list[object]
) -> str:
    """Run ``hqp-dex run exchange ARGS`` in ``repo_tmp`` (the default ``runs/`` would land
    there); check status 2, one line on stderr, nothing on stdout, nothing written and no
    simulation; return the line."""
    before = _tree(repo_tmp)
    code = main(["run", "exchange", *args, "--no-progress", "--no-figures"])
    captured = capsys.readouterr()
    assert code == 2, captured
    lines = captured.err.splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("hqp-dex: error: ")
    assert "Traceback" not in captured.err
    assert captured.out == ""
    assert calls == []
    assert _tree(repo_tmp) == before
    assert not (repo_tmp / "runs").exists()
    return lines[0]


@pytest.fixture
def workdir(repo_tmp: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(repo_tmp)
    return repo_tmp


# ------------------------------------------------------------------ --duration, --seed


@pytest.mark.parametrize(
    ("flag", "value", "says"),
    [
        ("--duration", "0", "positive finite"),
        ("--duration", "-1", "positive finite"),
        ("--duration", "nan", "positive finite"),
        ("--duration", "inf", "positive finite"),
        ("--duration=", "-inf", "positive finite"),  # argparse takes "-inf" for a flag
        ("--duration", "abc", "a number of seconds"),
        ("--duration", "1e7", f"at most {MAX_DURATION:g} s"),
        ("--seed", "-1", "non-negative integer"),
        ("--seed", "1.5", "non-negative integer"),
        ("--seed", "x", "non-negative integer"),
    ],
)
def test_a_bad_number_is_refused(flag, value, says, workdir, capsys, no_simulation):
    assert float("1e7") > MAX_DURATION
    out = workdir / "out"
    given = [flag + value] if flag.endswith("=") else [flag, value]
    line = _refused([*given, "--out", str(out)], workdir, capsys, no_simulation)
    assert line.startswith(f"hqp-dex: error: {flag.rstrip('=')}: ")
    assert says in line and repr(value) in line
    assert not out.exists()


def test_a_duration_whose_record_would_not_fit_in_memory(
    workdir, capsys, no_simulation, monkeypatch
):
    """Below MAX_DURATION but more than the (pretended) memory: the message gives the size in
    GiB and proposes a maximum, which passes every check."""
    monkeypatch.setattr(cli, "_memory_bytes", lambda: float(2**20))  # a 1 MiB machine
    out = workdir / "out"
    line = _refused(["--duration", "10", "--out", str(out)], workdir, capsys, no_simulation)
    assert line.startswith("hqp-dex: error: --duration: 10 s would record 5e+03 ticks")
    assert "GiB" in line and "memory" in line
    m = re.search(r"at most (\S+) s$", line)
    assert m, line
    most = float(m.group(1))
    assert 0.0 < most < 10.0
    # the proposed maximum is accepted: the checks pass and the simulation would start
    with pytest.raises(_Started):
        main(["run", "exchange", "--duration", f"{most * 0.999:.6g}", "--out", str(out)])
    assert len(no_simulation) == 1
    assert not out.exists()


# ------------------------------------------------------------------ --out


def _existing_file(tmp: Path) -> str:
    f = tmp / "file"
    f.write_text("not a directory")
    return str(f)


def _below_a_file(tmp: Path) -> str:
    f = tmp / "file"
    f.write_text("not a directory")
    return str(f / "sub")


def _deep_below_a_file(tmp: Path) -> str:
    f = tmp / "file"
    f.write_text("not a directory")
    return str(f / "sub" / "deeper")


@pytest.mark.parametrize(
    ("make", "says"),
    [
        (_existing_file, "is an existing file, not a directory"),
        (_below_a_file, "is a file"),
        (_deep_below_a_file, "is a file"),
    ],
)
def test_out_that_cannot_be_a_directory_is_refused(make, says, workdir, capsys, no_simulation):
    out = make(workdir)
    line = _refused(["--out", out], workdir, capsys, no_simulation)
    assert line.startswith("hqp-dex: error: --out: ") and says in line
    assert (workdir / "file").read_text() == "not a directory"


def _probe_succeeds(directory: Path) -> bool:
    try:
        fd, name = tempfile.mkstemp(dir=directory)
    except OSError:
        return False
    os.close(fd)
    os.unlink(name)
    return True


def test_out_in_a_place_nobody_can_write_is_refused(workdir, capsys, no_simulation):
    """``/proc`` takes no new file, not even from root (for whom ``os.access`` says yes)."""
    if not Path("/proc").is_dir() or _probe_succeeds(Path("/proc")):
        pytest.skip("no /proc, or /proc takes new files here")
    line = _refused(["--out", "/proc/hqp_dex_test/out"], workdir, capsys, no_simulation)
    assert line.startswith("hqp-dex: error: --out: ")
    assert "'/proc/hqp_dex_test/out' cannot be made" in line and "read-only" in line
    assert not Path("/proc/hqp_dex_test").exists()


@pytest.mark.parametrize("below", [False, True])
def test_out_in_a_read_only_directory_is_refused(below, workdir, capsys, no_simulation):
    """A directory without write permission (root may write there anyway: then skipped)."""
    ro = workdir / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        if _probe_succeeds(ro):
            pytest.skip("this user may write in a read-only directory (root)")
        out = ro / "out" if below else ro
        line = _refused(["--out", str(out)], workdir, capsys, no_simulation)
        assert line.startswith("hqp-dex: error: --out: ")
        assert ("read-only" if below else "is not writable") in line
    finally:
        ro.chmod(0o755)


def test_the_out_probe_leaves_nothing_behind(repo_tmp):
    existing = cli._out(str(repo_tmp), Path())
    assert existing == repo_tmp and list(repo_tmp.iterdir()) == []
    new = repo_tmp / "a" / "b"
    assert cli._out(str(new), Path()) == new
    assert list(repo_tmp.iterdir()) == []  # neither the directory nor a probe file


def test_a_failed_out_probe_is_an_argument_error(repo_tmp, monkeypatch):
    """The probe, not the permission bits, decides (what matters to root)."""

    def refuse(*args: object, **kwargs: object) -> tuple[int, str]:
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(cli.ArgumentError, match=r"^--out: the directory .* is not writable$"):
        cli._out(str(repo_tmp), Path())
    with pytest.raises(cli.ArgumentError, match=r"^--out: .* cannot be made: .* is read-only$"):
        cli._out(str(repo_tmp / "new"), Path())
    assert list(repo_tmp.iterdir()) == []


# ------------------------------------------------------------------ --controller, --scenario-file


def test_an_unknown_controller_is_refused_listing_the_known_ones(workdir, capsys, no_simulation):
    from hqp_dex.scenario import load_scenario

    known = list(load_scenario("exchange").controllers())
    out = workdir / "out"
    line = _refused(["--controller", "magic", "--out", str(out)], workdir, capsys, no_simulation)
    assert "--controller" in line and "unknown controller 'magic'" in line
    assert all(repr(name) in line for name in known)
    assert not out.exists()


def test_a_missing_scenario_file_is_refused(workdir, capsys, no_simulation):
    missing = workdir / "missing.toml"
    out = workdir / "out"
    args = ["--scenario-file", str(missing), "--out", str(out)]
    line = _refused(args, workdir, capsys, no_simulation)
    # the message names the argument, the file and why it cannot be used
    assert "--scenario-file" in line and str(missing) in line and "no such file" in line
    assert not out.exists()


# ------------------------------------------------------------------ the checks pass


def test_good_arguments_reach_the_simulation(workdir, capsys, no_simulation):
    """The stand-in is reached with sound arguments (the refusals above are the checks')."""
    args = ["run", "exchange", "--duration", "0.1", "--seed", "3", "--out", str(workdir / "o")]
    with pytest.raises(_Started):
        main(args)
    assert len(no_simulation) == 1
    assert not (workdir / "o").exists()


def test_a_duration_shorter_than_one_step_is_refused(workdir, capsys, no_simulation):
    line = _refused(["--duration", "0.0009"], workdir, capsys, no_simulation)
    assert "--duration" in line and "at least one control step (0.002 s)" in line


def test_out_through_a_broken_link_is_refused(workdir, capsys, no_simulation):
    link = workdir / "dangling"
    link.symlink_to(workdir / "nowhere" / "at_all")
    line = _refused(["--out", str(link)], workdir, capsys, no_simulation)
    assert "--out" in line and "broken link" in line


def test_an_error_during_the_run_is_a_failed_run_not_a_bad_argument(workdir, capsys, monkeypatch):
    """A library error after the simulation started (here: the plant diverging) is reported
    as such, with status 1, not as a bad argument."""
    from hqp_dex.exceptions import ConvergenceError

    def diverging(*args: object, **kwargs: object) -> None:
        raise ConvergenceError("the plant step", 10, 1.0)

    monkeypatch.setattr("hqp_dex.scenario.run_scenario", diverging)
    code = main(["run", "exchange", "--out", str(workdir / "o"), "--no-progress"])
    err = capsys.readouterr().err.splitlines()
    assert code == 1 and len(err) == 1
    assert err[0].startswith("hqp-dex: error after the simulation started")


# ------------------------------------------------------------------ --set


@pytest.mark.parametrize(
    ("value", "says"),
    [
        ("tasks", "--set: expected KEY=VALUE"),
        ("=3", "--set: expected KEY=VALUE"),
        ("tasks.colision_distance=0.4", "'tasks.colision_distance'"),
        ("tasks.collision_distance=40 kg", "'tasks.collision_distance'"),
        ("tasks.joint_limit_weight.x=1", "is a value, not a table"),
    ],
)
def test_a_bad_set_is_refused(value, says, workdir, capsys, no_simulation):
    line = _refused(["--set", value], workdir, capsys, no_simulation)
    assert says in line


def test_set_changes_the_scenario_of_run_and_describe(workdir, capsys, no_simulation):
    assert main(["describe", "exchange", "--set", "tasks.collision_distance=40 cm"]) == 0
    text = capsys.readouterr().out
    assert re.search(r"collision_distance\s+0\.4 m", text)
    # a quoted TOML string, an array, a number: each as it would be written in the file
    with pytest.raises(_Started):
        main(
            [
                "run",
                "exchange",
                "--set",
                'tasks.palm_surface="[3.0, 0.64] m"',
                "--set",
                "tasks.manipulability_thresholds=[2.55, 2.55, 2.55, 3.86]",
                "--set",
                "hqp.manipulability_damping=0.2",
            ]
        )
    sc = no_simulation[0][0]
    assert sc.data.get("tasks.palm_surface") == pytest.approx([3.0, 0.64])
    assert sc.data.get("hqp.manipulability_damping") == 0.2
