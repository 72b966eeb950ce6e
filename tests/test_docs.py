"""The documentation's build checks: broken references fail it, the API reference must cover
every ``__all__``, and re-exported names resolve to where they are documented.

The whole site is built by the README's test command (``python3 -m sphinx -W -n ...``); these
tests build small projects with the same ``docs/conf.py`` so that a failure is shown on
purpose.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("myst_parser")

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "docs" / "conf.py"


def _conf() -> ModuleType:
    spec = importlib.util.spec_from_file_location("hqp_dex_docs_conf", CONF)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _build(tmp_path: Path, page: str) -> subprocess.CompletedProcess[str]:
    """Build one page with the project's conf (its own checks, warnings as errors)."""
    source = tmp_path / "src"
    source.mkdir()
    (source / "conf.py").write_text(
        f"exec(compile(open({str(CONF)!r}).read(), {str(CONF)!r}, 'exec'))\n"
        "hqp_dex_api_coverage = False  # one page, not the whole reference\n"
    )
    (source / "index.rst").write_text(page)
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "sphinx",
            "-W",
            "--keep-going",
            "-n",
            "-q",
            "-b",
            "html",
            str(source),
            str(tmp_path / "html"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


PAGE = """Test
====

.. py:class:: hqp_dex.hqp.solver.HierarchicalSolver

   A documented object (written by hand: the page stands alone).

{reference}
"""


def test_a_broken_reference_fails_the_build(tmp_path: Path):
    done = _build(tmp_path, PAGE.format(reference="See :class:`hqp_dex.hqp.NoSuchSolver`."))
    assert done.returncode != 0
    assert "reference target not found: hqp_dex.hqp.NoSuchSolver" in done.stderr


def test_references_that_exist_build_cleanly_including_reexports(tmp_path: Path):
    """A reference by the package that re-exports a name resolves to the module that defines
    it (``canonical_name``); names of Python and of other libraries are printed as text."""
    page = PAGE.format(
        reference="See :class:`hqp_dex.hqp.HierarchicalSolver`, "
        ":class:`hqp_dex.hqp.solver.HierarchicalSolver`, :class:`int` and "
        ":class:`numpy.ndarray`."
    )
    done = _build(tmp_path, page)
    assert done.returncode == 0, done.stderr
    html = (tmp_path / "html" / "index.html").read_text()
    link = (
        'href="#hqp_dex.hqp.solver.HierarchicalSolver" '
        'title="hqp_dex.hqp.solver.HierarchicalSolver"><code class="xref py py-class'
    )
    assert html.count(link) == 2  # both references are links to the documented class


def test_canonical_name_maps_reexports_to_their_module():
    conf = _conf()
    assert conf.canonical_name("hqp_dex.hqp.HierarchicalSolver") == (
        "hqp_dex.hqp.solver.HierarchicalSolver"
    )
    assert conf.canonical_name("hqp_dex.hqp.HierarchicalSolver.solve") == (
        "hqp_dex.hqp.solver.HierarchicalSolver.solve"
    )
    assert conf.canonical_name("hqp_dex.hqp.NoSuchThing") is None
    assert conf.canonical_name("numpy.ndarray") is None


def test_api_coverage_names_what_is_missing():
    conf = _conf()
    packages = conf.public_packages()
    assert {p.__name__ for p in packages} >= {"hqp_dex", "hqp_dex.hqp", "hqp_dex.scenario"}
    everything = set()
    for package in packages:
        for name in package.__all__:
            obj = getattr(package, name)
            module, qualname = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
            if isinstance(module, str) and isinstance(qualname, str):
                everything.add(f"{module}.{qualname}")
            everything.add(f"{package.__name__}.{name}")
    assert conf.missing_api_entries(everything) == []
    missing = conf.missing_api_entries(
        everything - {"hqp_dex.hqp.solver.HierarchicalSolver", "hqp_dex.hqp.HierarchicalSolver"}
    )
    assert missing == ["hqp_dex.hqp.HierarchicalSolver"]


def test_every_api_page_is_in_the_reference_index():
    index = (ROOT / "docs" / "api" / "index.rst").read_text()
    for page in (ROOT / "docs" / "api").glob("*.rst"):
        if page.stem != "index":
            assert f"\n   {page.stem}\n" in index, f"{page.name} is not in docs/api/index.rst"
