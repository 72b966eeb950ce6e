"""Sphinx configuration of the hqp_dex documentation.

Build it as the README's test command does (warnings are errors, every cross-reference is
checked)::

    python3 -m sphinx -W --keep-going -n -b html docs docs/_build/html

The build is offline (no intersphinx): references to other libraries' names are left as text
(``nitpick_ignore_regex`` below lists them); a reference to a name of hqp_dex that does not
exist fails the build. The extension ``api_coverage`` (at the end of this file) fails it too
when a name of ``hqp_dex.__all__`` or of a subpackage's ``__all__`` has no entry in the API
reference.
"""

from __future__ import annotations

import importlib
import pkgutil
import re
import types
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

import hqp_dex

project = "hqp_dex"
author = "hqp_dex developers"
copyright = "2026, hqp_dex developers"  # Sphinx's name (shadows the builtin)
release = hqp_dex.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.viewcode",
    "myst_parser",
]

source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "tutorials/*.py", "figures/README*"]
# the images of the README live in docs/figures and are shown by the pages too
suppress_warnings: list[str] = []

myst_enable_extensions = ["colon_fence", "dollarmath"]
myst_heading_anchors = 3

# --- API reference ---------------------------------------------------------------------------
autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_typehints_description_target = "documented_params"
autodoc_typehints_format = "short"
autodoc_default_options = {"show-inheritance": True, "undoc-members": True}
autodoc_preserve_defaults = True
autoclass_content = "both"
napoleon_google_docstring = True
napoleon_numpy_docstring = False
napoleon_use_rtype = False
napoleon_attr_annotations = True
napoleon_use_ivar = True
python_use_unqualified_type_names = True

# --- every cross-reference is checked ----------------------------------------------------------
nitpicky = True
# Names of Python itself and of the libraries hqp_dex builds on: without network access there
# are no inventories to link them to, so they are printed as text. Names of hqp_dex are not in
# this list: a reference to one that does not exist is an error.
_EXTERNAL_ROOTS = (
    "numpy",
    "np",
    "NDArray",
    "npt",
    "casadi",
    "ca",
    "pinocchio",
    "pin",
    "scipy",
    "pyarrow",
    "pa",
    "pandas",
    "pd",
    "matplotlib",
    "plt",
    "mpl_toolkits",
    "distributed",
    "dask",
    "proxsuite",
    "qpsolvers",
    "osqp",
    "daqp",
    "tqdm",
    "numba",
    "pink",
    "qpbenchmark",
    "concurrent",
    "collections",
    "typing",
    "typing_extensions",
    "types",
    "enum",
    "pathlib",
    "os",
    "io",
    "argparse",
    "threading",
    "multiprocessing",
    "subprocess",
    "dataclasses",
    "abc",
    "tomllib",
    "importlib",
    "logging",
    "functools",
    "contextlib",
    "signal",
    "random",
    "datetime",
    "json",
    "builtins",
)
_BUILTINS = (
    "int|float|str|bool|bytes|complex|object|type|list|dict|tuple|set|frozenset|slice|range"
    "|None|Ellipsis|callable|Exception|BaseException|ValueError|TypeError|KeyError|IndexError"
    "|RuntimeError|OSError|FileNotFoundError|KeyboardInterrupt|ArithmeticError|LookupError"
    "|NotImplementedError|AttributeError|StopIteration|Warning|UserWarning|RuntimeWarning"
    "|TimeoutError|ImportError|ModuleNotFoundError|PermissionError|FloatingPointError"
    "|ZeroDivisionError|OverflowError|MemoryError|AssertionError|SystemExit"
    "|Any|Callable|Iterable|Iterator|Sequence|Mapping|MutableMapping|Hashable|Generator"
    "|Literal|Optional|Union|Protocol|TypeVar|Self|ClassVar|Final|NamedTuple|TypeAlias"
    "|Path|Enum|IntEnum|Future|Executor|Namespace|ArgumentParser|Event|Lock|Process"
    "|dtype|ndarray|floating|float64|int64|bool_|integer|ArrayLike|Function|SX|MX|DM"
    "|Model|Data|SE3|Figure|Axes|Axes3D|Line2D|Client|LocalCluster|Table|DataFrame|Problem"
    "|Solution|csc_matrix|spmatrix|sparray|Generator|SeedSequence|BitGenerator|TextIO|IO"
)
nitpick_ignore_regex = [
    (r"py:.*", rf"({'|'.join(_EXTERNAL_ROOTS)})(\..*)?"),
    (r"py:.*", rf"({_BUILTINS})"),
    # shapes and units written in docstrings' type fields, e.g. "array of shape (n,)"
    (r"py:class", r"(array|shape|optional|of|or|callable|default|.*\(.*|.*\).*|\d+|sequence)"),
]

# --- HTML --------------------------------------------------------------------------------------
html_theme = "furo"
html_title = f"hqp_dex {release}"
html_static_path: list[str] = []
html_show_sourcelink = False
html_theme_options = {
    "navigation_with_keys": True,
}


# --- api_coverage: every public name has an entry in the reference ------------------------------
def public_packages() -> list[Any]:
    """``hqp_dex`` and every subpackage of it that declares ``__all__``."""
    found = [hqp_dex]
    for info in pkgutil.walk_packages(hqp_dex.__path__, "hqp_dex."):
        if not info.ispkg:
            continue
        module = importlib.import_module(info.name)
        if getattr(module, "__all__", None) is not None:
            found.append(module)
    return found


def missing_api_entries(documented: set[str]) -> list[str]:
    """The names of the packages' ``__all__`` that none of ``documented``'s entries covers.

    A name ``N`` of package ``P`` is covered by an entry ``P.N`` or by the entry of the object
    where it is defined (``obj.__module__ + "." + obj.__qualname__``, or ``M.N`` for a module
    ``M`` of ``P`` whose ``__all__`` has it).
    """
    missing = []
    for package in public_packages():
        submodules = [
            importlib.import_module(info.name)
            for info in pkgutil.walk_packages(
                getattr(package, "__path__", []), package.__name__ + "."
            )
        ]
        for name in package.__all__:
            obj = getattr(package, name)
            candidates = {f"{package.__name__}.{name}"}
            module_name = getattr(obj, "__module__", None)
            qualname = getattr(obj, "__qualname__", None)
            if isinstance(module_name, str) and isinstance(qualname, str):
                candidates.add(f"{module_name}.{qualname}")
            if getattr(obj, "__name__", None) == f"{package.__name__}.{name}":
                candidates.add(obj.__name__)  # a module re-exported by name
            candidates.update(
                f"{sub.__name__}.{name}"
                for sub in submodules
                if name in getattr(sub, "__all__", ())
            )
            if not candidates & documented:
                missing.append(f"{package.__name__}.{name}")
    return missing


def _check_api_coverage(app: Any, env: Any) -> None:
    from sphinx.util import logging

    if not app.config.hqp_dex_api_coverage:
        return

    documented = set(env.get_domain("py").objects) | set(env.get_domain("py").modules)
    for name in missing_api_entries(documented):
        logging.getLogger("hqp_dex.api_coverage").warning(
            "%s is in an __all__ but has no entry in the API reference (docs/api/)",
            name,
            type="hqp_dex",
            subtype="api_coverage",
        )


# --- reexports: a name re-exported by a package resolves to where it is defined --------------
def canonical_name(target: str) -> str | None:
    """The name under which the object ``target`` names is documented, or None.

    ``hqp_dex.hqp.HierarchicalSolver.solve`` -> ``hqp_dex.hqp.solver.HierarchicalSolver.solve``:
    the longest importable module prefix of ``target`` is imported, the rest is looked up as
    attributes, and the first class or function on the way is renamed after its ``__module__``
    and ``__qualname__``.
    """
    parts = target.split(".")
    found = _import_longest(parts)
    if found is None:
        return None
    obj, cut = found
    rest = parts[cut:]
    for i, attr in enumerate(rest):
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            return None
        module_name = getattr(obj, "__module__", None)
        qualname = getattr(obj, "__qualname__", None)
        if (
            isinstance(module_name, str)
            and isinstance(qualname, str)
            and module_name.startswith("hqp_dex")
        ):
            return ".".join([f"{module_name}.{qualname}", *rest[i + 1 :]])
    return None


def documented_data_name(target: str, documented: Mapping[str, Any]) -> str | None:
    """The entry of the module-level data that ``target`` names, documented elsewhere, or None.

    ``hqp_dex.codegen.CHECK_TOLERANCE`` -> ``hqp_dex.codegen.library.CHECK_TOLERANCE``: data (a
    number, a tuple, a dict) has no ``__module__`` to follow, so the entry is the documented
    data of the same name whose value is the very object ``target`` names (one entry only).
    """
    found, obj = _lookup(target)
    if not found or isinstance(obj, types.ModuleType):
        return None
    last = target.rsplit(".", 1)[-1]
    matches = [
        name
        for name, entry in documented.items()
        if entry.objtype in ("data", "attribute")
        and name != target
        and name.rsplit(".", 1)[-1] == last
        and _names_object(name, obj)
    ]
    return matches[0] if len(matches) == 1 else None


def _names_object(name: str, obj: Any) -> bool:
    """Whether the dotted name ``name`` of hqp_dex is importable and names ``obj`` itself."""
    found, other = _lookup(name)
    return found and other is obj


def _resolve_reexport(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    if node.get("refdomain") != "py":
        return None
    target = node["reftarget"].lstrip("~.")
    module, cls = node.get("py:module"), node.get("py:class")
    candidates = [target]
    if module:
        if cls:
            candidates.append(f"{module}.{cls}.{target}")
        candidates.append(f"{module}.{target}")
    domain = env.get_domain("py")
    for candidate in candidates:
        name = canonical_name(candidate) or documented_data_name(candidate, domain.objects)
        if name is None or name == target:
            continue
        found = domain.resolve_xref(
            env, node["refdoc"], app.builder, node["reftype"], name, node, contnode
        )
        if found is not None:
            return found
    return None


# --- names autodoc writes that have no entry of their own ------------------------------------
def _import_longest(parts: list[str]) -> tuple[Any, int] | None:
    """The module of the longest importable prefix of the dotted name ``parts`` of hqp_dex and
    the prefix's length, or None."""
    if parts[0] != "hqp_dex":
        return None
    for cut in range(len(parts), 0, -1):
        try:
            return importlib.import_module(".".join(parts[:cut])), cut
        except ImportError:
            continue
    return None


def _lookup(target: str) -> tuple[bool, Any]:
    """``(True, object)`` for an importable dotted name of hqp_dex, ``(False, None)`` otherwise."""
    parts = target.split(".")
    found = _import_longest(parts)
    if found is None:
        return False, None
    obj, cut = found
    for attr in parts[cut:]:
        if not hasattr(obj, attr):
            return False, None
        obj = getattr(obj, attr)
    return True, obj


def _is_type_variable_or_alias(obj: Any) -> bool:
    """A ``TypeVar``, or an alias of another library's generic type (``NDArray[np.float64]``)."""
    if isinstance(obj, TypeVar):
        return True
    origin = typing.get_origin(obj)
    return origin is not None and not getattr(origin, "__module__", "").startswith("hqp_dex")


def _type_variable_as_text(app: Any, env: Any, node: Any, contnode: Any) -> Any:
    """Print a module's type variable or type alias as text, where autodoc writes it.

    The signature ``build_bimanual(data, cls: type[S]) -> S`` refers to the module's ``S =
    TypeVar("S", bound=BimanualSystem)``, and a signature autodoc cannot evaluate (a name
    imported under ``TYPE_CHECKING``, a class's ``__init__``) keeps the module's alias
    ``FloatArray = NDArray[np.float64]`` as written. Neither has an entry of its own. Only a
    name that exists in the referring module and is a ``TypeVar`` or an alias of a type of
    another library is accepted: any other missing name still fails the build.
    """
    if node.get("refdomain") != "py" or node.get("reftype") not in ("class", "obj"):
        return None
    target = node["reftarget"].lstrip("~.")
    module = node.get("py:module")
    for candidate in (target, f"{module}.{target}" if module else ""):
        found, obj = _lookup(candidate)
        if found and _is_type_variable_or_alias(obj):
            return contnode
    return None


def _private_bases_as_literals(app: Any, name: str, obj: Any, options: Any, bases: list) -> None:
    """Show a private base class of hqp_dex (``_EquilibriumResidual``) as a literal.

    Private names have no entry in the reference; the base is still named (``show-inheritance``)
    so that the reader sees where the inherited behaviour comes from.
    """
    for i, base in enumerate(bases):
        if (
            isinstance(base, type)
            and base.__module__.startswith("hqp_dex")
            and any(part.startswith("_") for part in base.__qualname__.split("."))
        ):
            bases[i] = f"``{base.__module__}.{base.__qualname__}``"


# --- named tuples: their fields are documented once, in the class's Attributes ---------------
_FIELD_ALIAS = re.compile(r"Alias for field number \d+")
_NEW_INSTANCE = re.compile(r"Create new instance of \w+\(.*\)")


def _skip_field_aliases(
    app: Any, what: str, name: str, obj: Any, skip: bool, options: Any
) -> bool | None:
    """Skip a named tuple's field whose only docstring is Python's "Alias for field number N"
    (the class's ``Attributes:`` section documents it, with its shape and unit)."""
    doc = getattr(obj, "__doc__", None)
    if isinstance(doc, str) and _FIELD_ALIAS.fullmatch(doc.strip()):
        return True
    return None


def _drop_generated_new_docstring(
    app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    """Drop the "Create new instance of X(...)" line that ``autoclass_content = "both"`` takes
    from a named tuple's generated ``__new__``."""
    if what == "class":
        lines[:] = [line for line in lines if not _NEW_INSTANCE.fullmatch(line.strip())]


def setup(app: Any) -> dict[str, Any]:
    # off only for a partial build (tests/test_docs.py builds single pages with this conf)
    app.add_config_value("hqp_dex_api_coverage", True, "env", bool)
    app.connect("env-check-consistency", _check_api_coverage)
    app.connect("missing-reference", _resolve_reexport)
    app.connect("missing-reference", _type_variable_as_text)
    app.connect("autodoc-process-bases", _private_bases_as_literals)
    app.connect("autodoc-skip-member", _skip_field_aliases)
    app.connect("autodoc-process-docstring", _drop_generated_new_docstring)
    return {"parallel_read_safe": True}
