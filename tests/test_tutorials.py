"""Every tutorial page runs as its reader would run it (``tests/tutorial_runner.py``)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from tutorial_runner import blocks

ROOT = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((ROOT / "docs" / "tutorials").glob("*.md"))
RUNNER = Path(__file__).with_name("tutorial_runner.py")


def _run(page: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONHASHSEED": "0"}
    return subprocess.run(
        [sys.executable, str(RUNNER), str(page)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )


def test_there_are_tutorials_and_each_has_code():
    assert len(TUTORIALS) >= 7
    for page in TUTORIALS:
        runnable = [b for b in blocks(page.read_text()) if b[1] in ("python", "console")]
        assert runnable, f"{page.name} has no code to run"


@pytest.mark.parametrize("page", TUTORIALS, ids=[p.stem for p in TUTORIALS])
def test_tutorial_runs(page: Path, tmp_path: Path):
    done = _run(page, tmp_path)
    assert done.returncode == 0, f"{page.name}:\n{done.stdout[-3000:]}\n{done.stderr[-5000:]}"


def test_runner_reports_a_failing_block(tmp_path: Path):
    page = tmp_path / "broken.md"
    page.write_text(
        "# broken\n\n```python\nx = 1\n```\n\n```python\n>>> x + 1\n3\n```\n",
        encoding="utf-8",
    )
    done = _run(page, tmp_path)
    assert done.returncode == 1
    assert "broken.md:7: doctest failed" in done.stderr


def test_runner_reports_a_failing_command_and_writes_captioned_files(tmp_path: Path):
    page = tmp_path / "cmd.md"
    page.write_text(
        "```{code-block} text\n:caption: hello.txt\n\nhi\n```\n\n"
        "```console\n$ test -s hello.txt\n$ false\n```\n",
        encoding="utf-8",
    )
    done = _run(page, tmp_path)
    assert (tmp_path / "hello.txt").read_text() == "hi\n"
    assert done.returncode == 1
    assert "cmd.md:9: false exited with status 1" in done.stderr
