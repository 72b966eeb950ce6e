"""Exceptions of hqp_dex.

Every error the package raises on purpose derives from :class:`HqpDexError`, so that
``except HqpDexError`` catches the package's own failures and nothing else. Each subclass
names one kind of misuse or failure; messages say what was expected and what was given, and
the exceptions carry that data as attributes so that callers can react programmatically.

Input-validation errors also derive from :class:`ValueError` (or :class:`KeyError` for
look-ups), so that code written against the standard library conventions keeps working.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any


class HqpDexError(Exception):
    """Root of every exception raised by hqp_dex."""


# --------------------------------------------------------------------------------------
# Input validation
# --------------------------------------------------------------------------------------


class ShapeError(HqpDexError, ValueError):
    """An array does not have the expected shape.

    Attributes:
        name: Name of the offending argument.
        expected: Expected shape; ``None`` entries are free dimensions.
        actual: Shape that was given.
    """

    def __init__(
        self,
        name: str,
        expected: Sequence[int | None] | str,
        actual: tuple[int, ...],
        detail: str = "",
    ) -> None:
        self.name = name
        self.expected = expected
        self.actual = tuple(actual)
        exp = expected if isinstance(expected, str) else _fmt_shape(expected)
        msg = f"{name} should have shape {exp} but got {_fmt_shape(self.actual)}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class InvalidArgumentError(HqpDexError, ValueError):
    """An argument has a value outside its domain (``n=0``, a negative damping, an unknown
    strategy, a non-positive tolerance).

    Attributes:
        name: Name of the offending argument (``"n"``, ``"damping"``, ``"levels[2]"``,
            ``"posture.damping"``).
        expected: What was expected, in words (``"a positive integer"``).
        actual: The value that was given.
    """

    def __init__(self, name: str, expected: str, actual: object, detail: str = "") -> None:
        self.name = name
        self.expected = expected
        self.actual = actual
        msg = f"{name} should be {expected} but got {_describe(actual)}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class InvalidArgumentTypeError(InvalidArgumentError, TypeError):
    """An argument has the wrong type (``n=2.5``, ``n=True``, an element of ``levels`` that
    is not a ``Level``, something that is not an iterable where one is expected).

    Derives from :class:`InvalidArgumentError` (so that ``except InvalidArgumentError``
    catches every bad argument) and from :class:`TypeError` (the standard library's
    convention for a wrong type). Same attributes as :class:`InvalidArgumentError`.
    """


class NonFiniteError(HqpDexError, ValueError):
    """An array holds NaN or infinite entries where only finite values are allowed.

    Attributes:
        name: Name of the offending argument.
        indices: Flat indices of the first offending entries (at most ten).
    """

    def __init__(self, name: str, indices: Sequence[int], detail: str = "") -> None:
        self.name = name
        self.indices = tuple(int(i) for i in indices)
        msg = f"{name} should be finite but has NaN or inf at flat indices {list(self.indices)}"
        if detail:
            msg += f" ({detail})"
        super().__init__(msg)


class ChartDomainError(HqpDexError, ValueError):
    """Surface coordinates lie outside the domain of the chart (or on a singular point).

    Attributes:
        surface: Name of the surface.
        xi: The coordinates that were given.
        domain: Human-readable description of the valid domain.
    """

    def __init__(self, surface: str, xi: Sequence[float], domain: str) -> None:
        self.surface = surface
        self.xi = tuple(float(v) for v in xi)
        self.domain = domain
        super().__init__(
            f"chart coordinates xi={list(self.xi)} are outside the domain of {surface}: "
            f"expected {domain}"
        )


class SurfaceDefinitionError(HqpDexError, ValueError):
    """The parameters of a surface do not define a valid surface (e.g. a radius that
    vanishes, so that the curve is not star-shaped)."""


class UnknownNameError(HqpDexError, KeyError):
    """A name (contact type, frame, finger, solver, scenario) is not among the valid ones.

    Attributes:
        kind: What was looked up (``"contact type"``, ``"frame"``, ...).
        given: The name that was given.
        valid: The valid names.
    """

    def __init__(self, kind: str, given: object, valid: Iterable[str]) -> None:
        self.kind = kind
        self.given = given
        self.valid = tuple(sorted(str(v) for v in valid))
        super().__init__(f"unknown {kind} {given!r}; expected one of {list(self.valid)}")

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0])


class UnknownContactTypeError(UnknownNameError):
    """The contact type is not one of the three of section 2.2."""

    def __init__(self, given: object, valid: Iterable[str]) -> None:
        super().__init__("contact type", given, valid)


class InvalidFrameError(UnknownNameError):
    """A frame name is not defined in the robot model."""

    def __init__(self, given: object, valid: Iterable[str]) -> None:
        super().__init__("frame", given, valid)


class UnknownSolverError(UnknownNameError):
    """The requested QP solver is unknown or not installed; lists the installed ones."""

    def __init__(self, given: object, valid: Iterable[str]) -> None:
        super().__init__("solver", given, valid)


class ModelError(HqpDexError, ValueError):
    """A robot or grasp model is inconsistent (e.g. a planar model with a joint whose axis
    is not normal to the plane, or a finger whose chain does not reach its frame)."""


class ScenarioError(HqpDexError, ValueError):
    """A scenario file has an unknown, missing or invalid field.

    Attributes:
        field: Dotted path of the offending field (``"object.mass_kg"``).
        source: The file or mapping the scenario was read from.
    """

    def __init__(self, field: str, message: str, source: str = "") -> None:
        self.field = field
        self.source = source
        where = f" in {source}" if source else ""
        super().__init__(f"scenario field {field!r}{where}: {message}")


# --------------------------------------------------------------------------------------
# Numerical failures
# --------------------------------------------------------------------------------------


class ConvergenceError(HqpDexError, RuntimeError):
    """An iterative method (closest point, inverse kinematics) did not converge.

    Attributes:
        iterations: Iterations performed.
        residual: Final residual norm.
        data: Method-specific data (the last iterate, ...).
    """

    def __init__(
        self, what: str, iterations: int, residual: float, data: dict[str, Any] | None = None
    ) -> None:
        self.iterations = iterations
        self.residual = residual
        self.data = dict(data or {})
        super().__init__(
            f"{what} did not converge: residual {residual:.3e} after {iterations} iterations"
        )


class SolverError(HqpDexError, RuntimeError):
    """A QP solver failed on a problem that was well posed.

    Attributes:
        solver: Name of the backend.
        problem: The problem data (backend-specific), kept for inspection.
        result: What the backend returned.
    """

    def __init__(self, solver: str, message: str, problem: Any = None, result: Any = None) -> None:
        self.solver = solver
        self.problem = problem
        self.result = result
        super().__init__(f"solver {solver!r} failed: {message}")


class CompileError(HqpDexError, RuntimeError):
    """The C compiler failed on a generated function (the compiled backend).

    Attributes:
        function: Name of the generated function.
        compiler: The compiler command.
        output: What the compiler printed (its last lines).
    """

    def __init__(self, function: str, compiler: str, output: str) -> None:
        self.function = function
        self.compiler = compiler
        self.output = output
        super().__init__(
            f"compiling the generated function {function!r} with {compiler!r} failed "
            f"(the 'vm' backend needs no compiler):\n{output}"
        )


def _describe(value: object) -> str:
    """``value`` for an error message: its repr and type when short, else its type only."""
    kind = type(value).__name__
    text = repr(value)
    if len(text) > 60 or "\n" in text:
        return f"an object of type {kind}"
    return f"{text} ({kind})"


def _fmt_shape(shape: Sequence[int | None]) -> str:
    inner = ", ".join("n" if s is None else str(s) for s in shape)
    if len(shape) == 1:
        inner += ","
    return f"({inner})"


# --- hierarchical QP ---


class BoundsOrderError(HqpDexError, ValueError):
    """The bounds of an inequality row are empty or meaningless: ``lower > upper``,
    ``lower = +inf`` or ``upper = -inf``.

    Such a row cannot be satisfied by any slack (``lower <= C x - w <= upper`` has no solution
    in ``w``), so it is misuse rather than a conflict between tasks.

    Attributes:
        name: Name of the level (or argument) holding the rows.
        indices: Indices of the first offending rows (at most ten).
    """

    def __init__(self, name: str, indices: Sequence[int]) -> None:
        self.name = name
        self.indices = tuple(int(i) for i in indices)
        super().__init__(
            f"{name}: inequality rows {list(self.indices)} have lower > upper, lower = +inf "
            "or upper = -inf; expected lower <= upper with lower < +inf and upper > -inf"
        )
