"""Building CasADi functions once and evaluating them cheaply.

Every symbolic quantity of hqp_dex (surface charts, contact kinematics, task residuals) is a
``casadi.Function`` built once, at set-up, from SX expressions with common-subexpression
elimination. On the per-tick path such a function is evaluated through :class:`BufferedFunction`:
preallocated numpy arrays bound once to CasADi's low-overhead buffer interface, so that an
evaluation costs well under a microsecond of Python overhead instead of the ~25 us of an
ordinary ``Function.__call__``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike, NDArray

from hqp_dex.exceptions import ShapeError

FloatArray = NDArray[np.float64]

__all__ = ["BufferedFunction", "c_identifier", "dense_function", "generate_c"]


def c_identifier(name: str, prefix: str = "f") -> str:
    """A valid C identifier made of ``name`` (CasADi function names become C symbols)."""
    out = "".join(ch if ch.isalnum() else "_" for ch in name)
    return out if out and not out[0].isdigit() else f"{prefix}_{out}"


def dense_function(
    name: str,
    inputs: Sequence[Any],
    outputs: Sequence[Any],
    names_in: Sequence[str],
    names_out: Sequence[str],
) -> ca.Function:
    """A ``casadi.Function`` with dense outputs and common-subexpression elimination.

    Outputs are densified so that buffered evaluation fills every entry (structural zeros
    included) and numeric results have their full shape.
    """
    outs = [ca.densify(o) for o in outputs]
    return ca.Function(name, list(inputs), outs, list(names_in), list(names_out), {"cse": True})


class BufferedFunction:
    """A ``casadi.Function`` evaluated through preallocated numpy buffers.

    ``inputs[i]`` and ``outputs[i]`` are numpy views of the buffers, with the natural shape of
    the i-th input/output: ``(n,)`` for a column vector, ``(r, c)`` for a matrix. Write the
    inputs in place (``bf.inputs[0][:] = x``), call :meth:`eval` (no argument, no allocation)
    and read the outputs in place. The outputs are overwritten by the next evaluation: copy them
    if they must be kept.

    Args:
        function: A function with dense inputs and outputs (see :func:`dense_function`).
    """

    def __init__(self, function: ca.Function) -> None:
        self.function = function
        self._buffer, self._trigger = function.buffer()
        self.inputs: list[FloatArray] = []
        self.outputs: list[FloatArray] = []
        self._in_index = {function.name_in(i): i for i in range(function.n_in())}
        self._out_index = {function.name_out(i): i for i in range(function.n_out())}
        for i in range(function.n_in()):
            if not function.sparsity_in(i).is_dense():
                raise ShapeError(function.name_in(i), "dense", tuple(function.size_in(i)))
            store, view = _alloc(function.size_in(i))
            self._buffer.set_arg(i, store.data)  # type: ignore[call-arg]
            self.inputs.append(view)
        for i in range(function.n_out()):
            if not function.sparsity_out(i).is_dense():
                raise ShapeError(function.name_out(i), "dense", tuple(function.size_out(i)))
            store, view = _alloc(function.size_out(i))
            self._buffer.set_res(i, store.data)  # type: ignore[call-arg]
            self.outputs.append(view)
        # keep the stores alive: the views reference them, but be explicit
        self._stores = [v.base for v in self.inputs + self.outputs]

    def eval(self) -> None:
        """Evaluate with the current content of ``inputs`` into ``outputs``."""
        self._trigger()

    def __call__(self, *args: ArrayLike) -> list[FloatArray]:
        """Copy ``args`` into the input buffers, evaluate, return the output views.

        Convenient off the hot path; on the hot path write ``inputs`` directly.
        """
        if len(args) != len(self.inputs):
            raise ShapeError(
                f"arguments of {self.function.name()}", (len(self.inputs),), (len(args),)
            )
        for i, (dst, a) in enumerate(zip(self.inputs, args, strict=True)):
            arr = np.asarray(a, dtype=np.float64)
            if arr.size != dst.size:
                raise ShapeError(self.function.name_in(i), dst.shape, arr.shape)
            dst[...] = arr.reshape(dst.shape)
        self._trigger()
        return self.outputs

    def input(self, name: str) -> FloatArray:
        """The input buffer called ``name``."""
        return self.inputs[self._in_index[name]]

    def output(self, name: str) -> FloatArray:
        """The output buffer called ``name``."""
        return self.outputs[self._out_index[name]]


def _alloc(size: tuple[int, int]) -> tuple[FloatArray, FloatArray]:
    """Storage in CasADi's column-major order and a view of natural shape."""
    r, c = int(size[0]), int(size[1])
    if c == 1:
        store = np.zeros(r)
        return store, store
    store = np.zeros((c, r))  # C-order (c, r) == column-major (r, c)
    return store, store.T


def generate_c(
    functions: Sequence[ca.Function], directory: str | Path, name: str = "hqp_dex_gen"
) -> Path:
    """Generate one C source file holding ``functions`` (CasADi code generation).

    Args:
        functions: Functions to export (their names become the C symbols).
        directory: Existing directory to write ``{name}.c`` and ``{name}.h`` into.
        name: Base name of the generated files.

    Returns:
        Path of the generated ``.c`` file. Compile it with, e.g.,
        ``gcc -fPIC -shared -O2 {name}.c -o {name}.so`` and load it back with
        ``casadi.external(fname, "{name}.so")``.
    """
    directory = Path(directory)
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": True})
    for f in functions:
        gen.add(f)
    gen.generate(str(directory) + "/")
    return directory / f"{name}.c"
