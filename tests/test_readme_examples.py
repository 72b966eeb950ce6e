"""The README's 30-second example (and its copy in the guide to the HQP engine) prints what
the page says it prints. The tutorials' code is run by ``tests/test_tutorials.py``."""

from __future__ import annotations

import doctest
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(
    ("page", "heading"),
    [("README.md", "## In 30 seconds"), ("docs/guide/hqp.md", "# Hierarchical QPs")],
)
def test_the_hierarchical_qp_example_prints_what_the_page_says(page: str, heading: str):
    text = (ROOT / page).read_text()
    start = text.index(heading)
    m = re.search(r"```python\n(>>> .*?)```", text[start:], re.S)
    assert m, f"no doctest block under {heading!r} in {page}"
    test = doctest.DocTestParser().get_doctest(m.group(1), {}, page, page, 0)
    runner = doctest.DocTestRunner(optionflags=doctest.NORMALIZE_WHITESPACE)
    runner.run(test)
    assert runner.failures == 0 and runner.tries >= 10
