"""How the loop evaluates its symbolic functions: compiled C or CasADi's virtual machine.

Two backends evaluate a ``casadi.Function`` on the per-tick path, both through preallocated
buffers (:class:`~hqp_dex.symbolic.BufferedFunction`):

- ``"c"``: CasADi generates the function's C source, the system C compiler builds it into a
  shared library, and ``casadi.external`` loads it. The library is kept in a cache folder
  (:func:`cache_dir`) under a name keyed by a hash of the source, the compiler, its flags and
  the CasADi version, so that a second run loads it at once and a changed function is never
  served a stale build. A cached library that fails to load (a corrupt or truncated file) is
  rebuilt. A compiler failure raises :class:`~hqp_dex.exceptions.CompileError` naming the
  function; the ``"vm"`` backend stays available.
- ``"vm"``: the function is evaluated by CasADi's virtual machine (no compiler needed).

:func:`resolve_backend` picks the default: ``"c"`` where a C compiler is found (``$CC``, else
``cc``, ``gcc`` or ``clang`` on ``PATH``), else ``"vm"`` with a one-line notice.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Literal

import casadi as ca
import numpy as np

from hqp_dex.exceptions import CompileError, UnknownNameError
from hqp_dex.symbolic import BufferedFunction

__all__ = [
    "BACKENDS",
    "COMPILE_FLAGS",
    "LOOP_BACKENDS",
    "Backend",
    "buffered",
    "cache_dir",
    "check_backend",
    "compiled",
    "find_compiler",
    "fused_buffers",
    "resolve_backend",
]

Backend = Literal["c", "vm"]
BACKENDS: tuple[Backend, ...] = ("c", "vm")
"""The evaluation backends of a fused function (see the module's docstring)."""

LOOP_BACKENDS = ("python", "vm", "c")
"""The backends the loop's parts accept, ``"python"`` (their Pinocchio/numpy reference) or one
of :data:`BACKENDS` (their fused functions)."""

COMPILE_FLAGS: tuple[str, ...] = ("-O2", "-fPIC", "-shared")
"""Flags of the compiled backend's build (part of the cache key)."""

COMPILE_TIMEOUT = 600.0
"""Longest wait for the compiler [s] (a larger function is split, not waited for)."""

CACHE_ENV = "HQP_DEX_CACHE"
"""Environment variable naming the cache folder of compiled functions."""


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC`` when set (``None`` if it is not an executable), else the
    first of ``cc``, ``gcc``, ``clang`` on ``PATH``; ``None`` when there is none."""
    cc = os.environ.get("CC")
    if cc:
        return shutil.which(cc)
    for name in ("cc", "gcc", "clang"):
        found = shutil.which(name)
        if found:
            return found
    return None


def check_backend(backend: str, what: str = "backend") -> str:
    """``backend`` if it is one of :data:`LOOP_BACKENDS`.

    Raises:
        UnknownNameError: naming ``what`` and the valid backends.
    """
    if backend not in LOOP_BACKENDS:
        raise UnknownNameError(what, str(backend), list(LOOP_BACKENDS))
    return backend


def resolve_backend(requested: str | None = None) -> tuple[str, str | None]:
    """The backend to run with, and a one-line notice when the default had to fall back.

    Args:
        requested: One of :data:`LOOP_BACKENDS`, or ``None`` for the default (``"c"`` where a
            C compiler is found, else ``"vm"``).

    Returns:
        The backend and ``None``, or ``("vm", notice)`` when no compiler was found for the
        default.

    Raises:
        UnknownNameError: a name that is no backend.
        CompileError: ``"c"`` asked for explicitly without a C compiler.
    """
    if requested is not None:
        check_backend(requested)
    if requested in ("python", "vm"):
        return requested, None
    cc = find_compiler()
    if cc is None:
        why = (
            f"$CC={os.environ['CC']!r} is not an executable"
            if os.environ.get("CC")
            else ("no cc, gcc or clang on PATH")
        )
        if requested == "c":
            raise CompileError("(any)", "no C compiler", f"the 'c' backend needs one: {why}")
        return "vm", f"notice: no C compiler found ({why}); using the 'vm' backend"
    return "c", None


def cache_dir() -> Path:
    """The folder of compiled functions: ``$HQP_DEX_CACHE``, else ``$XDG_CACHE_HOME/hqp_dex``,
    else ``~/.cache/hqp_dex`` (created on first use)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME")
    return (Path(base) if base else Path.home() / ".cache") / "hqp_dex"


def _source(function: ca.Function) -> str:
    gen = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    gen.add(function)
    return str(gen.dump())


def compiled(
    function: ca.Function, *, flags: tuple[str, ...] = COMPILE_FLAGS, cache: Path | None = None
) -> ca.Function:
    """``function`` as compiled C, loaded by ``casadi.external``; built once per cache key.

    Args:
        function: The function to compile (its name is the C symbol).
        flags: Compiler flags.
        cache: Cache folder (default :func:`cache_dir`).

    Raises:
        CompileError: no C compiler, or the compiler failed (its output is in the error).
    """
    cc = find_compiler()
    name = function.name()
    if cc is None:
        raise CompileError(name, "no C compiler", "set $CC or install cc, gcc or clang")
    src = _source(function)
    h = hashlib.sha256()
    for part in (src, cc, " ".join(flags), str(ca.__version__)):  # type: ignore[attr-defined]
        h.update(part.encode())
        h.update(b"\0")
    folder = cache if cache is not None else cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    lib = folder / f"{name}-{h.hexdigest()[:20]}.so"
    if lib.exists():
        try:
            return ca.external(name, str(lib))
        except RuntimeError:
            lib.unlink(missing_ok=True)  # corrupt: rebuilt below
    with tempfile.TemporaryDirectory(dir=folder, prefix=f".{name}-") as tmp:
        c_file = Path(tmp) / f"{name}.c"
        c_file.write_text(src)
        out = Path(tmp) / lib.name
        cmd = [cc, *flags, str(c_file), "-o", str(out), "-lm"]
        label = " ".join([Path(cc).name, *flags])
        try:
            proc = subprocess.run(
                cmd, capture_output=True, text=True, check=False, timeout=COMPILE_TIMEOUT
            )
        except subprocess.TimeoutExpired:
            raise CompileError(name, label, f"no result after {COMPILE_TIMEOUT:g} s") from None
        if proc.returncode != 0 or not out.exists():
            tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-15:])
            raise CompileError(name, label, tail)
        os.replace(out, lib)  # atomic: a concurrent run sees the whole file or none
    try:
        return ca.external(name, str(lib))
    except RuntimeError as exc:  # built but not loadable (e.g. a cache folder mounted noexec)
        raise CompileError(name, label, f"the built library {lib} does not load: {exc}") from None


def buffered(function: ca.Function, backend: Backend) -> BufferedFunction:
    """``function`` evaluated by ``backend`` through preallocated buffers."""
    if backend not in BACKENDS:
        raise UnknownNameError("backend", str(backend), list(BACKENDS))
    return BufferedFunction(compiled(function) if backend == "c" else function)


def fused_buffers(build: Callable[[], ca.Function], backend: str) -> BufferedFunction | None:
    """The loop's form of a part with a fused function: ``None`` for ``"python"`` (the part
    evaluates its Pinocchio/numpy reference), else ``build()`` evaluated by ``backend``
    through preallocated buffers whose inputs are NaN until first written (so that a cache
    keyed on the inputs never mistakes them for an evaluated point).

    Raises:
        UnknownNameError: an unknown backend.
        CompileError: ``"c"`` without a working C compiler.
    """
    check_backend(backend)
    if backend == "python":
        return None
    f = buffered(build(), backend)  # type: ignore[arg-type]
    for x in f.inputs:
        x[...] = np.nan
    return f
