"""The README's runnable examples run, and print what the README says they print."""

from __future__ import annotations

import contextlib
import doctest
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _example(name: str) -> str:
    text = README.read_text()
    m = re.search(
        rf"<!-- example: {re.escape(name)} -->\s*```python\n(.*?)```\s*<!-- /example -->",
        text,
        re.S,
    )
    assert m, f"no example {name!r} in the README"
    return m.group(1)


def test_the_add_a_task_example_runs_with_both_resolvers():
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_example("add-a-task"), "README:add-a-task", "exec"), {})
    lines = out.getvalue().split("\n")
    assert lines[:2] == ["supervisor [ 1.  -0.5]", "hqp [ 1.  -0.5]"]
    assert "prints `supervisor [ 1.  -0.5]` and `hqp [ 1.  -0.5]`" in README.read_text()


def test_the_hierarchical_qp_example_prints_what_the_readme_says():
    """The doctest block of the README's section on ``hqp_dex.hqp``."""
    text = README.read_text()
    start = text.index("## Hierarchical QPs")
    m = re.search(r"```python\n(>>> .*?)```", text[start:], re.S)
    assert m, "no doctest block in the README's section on hqp_dex.hqp"
    test = doctest.DocTestParser().get_doctest(m.group(1), {}, "README:hqp", "README.md", 0)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.failures == 0 and runner.tries >= 10
