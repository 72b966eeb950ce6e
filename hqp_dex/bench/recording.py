"""Recording the hierarchies a control loop solves, and reading them back.

A :class:`HierarchyRecorder` attached to a two-stage controller whose resolver is the HQP
stage (:class:`hqp_dex.control.HQPStage`) receives every hierarchy the stage solves: the
tick's own and, during a transition, the one without the entering rows (``x^`` of the
intermediate desired values). It writes them as a Parquet dataset (pyarrow), one row per
solve:

======================  ==========================  ==========================================
column                  type                        meaning
======================  ==========================  ==========================================
``tick``                int64                       control tick (``round(t / period)``)
``t``                   float64                     time [s]
``phase``               string                      the controller's phase
``transition``          bool                        a transition runs at this tick
``solve``               string                      ``"tick"`` or ``"transition x^"``
``n``                   int32                       variables (``y = W^1/2 q~_dot``)
``levels``              list<struct>                per level, highest priority first: ``name``,
                                                    ``m``, ``p``, ``A`` (``m n``, row-major),
                                                    ``b``, ``C`` (``p n``), ``lower``, ``upper``
``x``                   list<float64> (nullable)    the solution (null: the solve failed)
``status``              string                      ``satisfied``, ``least_violation`` or
                                                    ``failed``
``path``                string                      the solver's path (``stacked-active-set``,
                                                    ``cascade``, ...) or the error
``time_us``             float64                     wall time of the solve [us]
======================  ==========================  ==========================================

The file's metadata (key ``hqp_dex.recording``, JSON) holds the format version, the scenario,
the controller, the scenario's parameters, the period and the software versions.
:func:`read_recording` yields one :class:`RecordedHierarchy` per row, its levels rebuilt
bit for bit as :class:`hqp_dex.hqp.Level`.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import HqpDexError
from hqp_dex.hqp import HierarchySolution, Level

FloatArray = NDArray[np.float64]

__all__ = [
    "FORMAT_VERSION",
    "HierarchyRecorder",
    "RecordedHierarchy",
    "RecordingError",
    "read_recording",
    "recording_metadata",
]

#: Version of the recording's format, written in the file's metadata (its ``"format"``).
FORMAT_VERSION = 1
METADATA_KEY = b"hqp_dex.recording"
COLUMNS = (
    "tick",
    "t",
    "phase",
    "transition",
    "solve",
    "n",
    "levels",
    "x",
    "status",
    "path",
    "time_us",
)
_BATCH = 256  # rows per record batch written


class RecordingError(HqpDexError, ValueError):
    """A file that is not a recording of hierarchies, or one missing what a reader needs."""


def _pa() -> Any:
    import pyarrow as pa

    return pa


def _schema(metadata: Mapping[str, Any]) -> Any:
    pa = _pa()
    level = pa.struct(
        [
            ("name", pa.string()),
            ("m", pa.int32()),
            ("p", pa.int32()),
            ("A", pa.list_(pa.float64())),
            ("b", pa.list_(pa.float64())),
            ("C", pa.list_(pa.float64())),
            ("lower", pa.list_(pa.float64())),
            ("upper", pa.list_(pa.float64())),
        ]
    )
    fields = [
        ("tick", pa.int64()),
        ("t", pa.float64()),
        ("phase", pa.string()),
        ("transition", pa.bool_()),
        ("solve", pa.string()),
        ("n", pa.int32()),
        ("levels", pa.list_(level)),
        ("x", pa.list_(pa.float64())),
        ("status", pa.string()),
        ("path", pa.string()),
        ("time_us", pa.float64()),
    ]
    return pa.schema(fields, metadata={METADATA_KEY: json.dumps(metadata).encode()})


def _versions() -> dict[str, str]:
    out = {}
    for pkg in ("hqp_dex", "numpy", "scipy", "proxsuite", "qpsolvers", "daqp", "pin", "casadi"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def recording_metadata(
    *, scenario: str, controller: str, period: float, parameters: Mapping[str, Any]
) -> dict[str, Any]:
    """The metadata of a recording: format, scenario, controller, period [s], the scenario's
    parameters (strict JSON) and the software versions."""
    from hqp_dex.sim.record import strict_json

    return {
        "format": FORMAT_VERSION,
        "scenario": scenario,
        "controller": controller,
        "period": float(period),
        "parameters": strict_json(dict(parameters)),
        "software": _versions(),
    }


def _met(lv: Level, x: FloatArray, tol: float) -> bool:
    """Whether ``x`` meets the level within ``tol`` (every residual and violation)."""
    if lv.m and float(np.max(np.abs(lv.A @ x - lv.b))) > tol:
        return False
    if lv.p:
        cx = lv.C @ x
        w = np.maximum(lv.lower - cx, 0.0) + np.maximum(cx - lv.upper, 0.0)
        if float(np.max(w)) > tol:
            return False
    return True


def _level_row(lv: Level) -> dict[str, Any]:
    return {
        "name": lv.name,
        "m": lv.m,
        "p": lv.p,
        "A": np.ascontiguousarray(lv.A, dtype=np.float64).ravel().tolist(),
        "b": np.asarray(lv.b, dtype=np.float64).tolist(),
        "C": np.ascontiguousarray(lv.C, dtype=np.float64).ravel().tolist(),
        "lower": np.asarray(lv.lower, dtype=np.float64).tolist(),
        "upper": np.asarray(lv.upper, dtype=np.float64).tolist(),
    }


class HierarchyRecorder:
    """Writes every hierarchy an HQP stage solves to a Parquet file.

    Use :meth:`attach` on the controller before the run and :meth:`close` after it (or the
    recorder as a context manager). Recording copies the levels and the solution; it does
    not change the run.

    Args:
        path: The Parquet file to write (its directory must exist).
        metadata: The file's metadata (:func:`recording_metadata`).

    Raises:
        RecordingError: ``path`` is a directory.
    """

    def __init__(self, path: str | Path, metadata: Mapping[str, Any]) -> None:
        import pyarrow.parquet as pq

        self.path = Path(path)
        if self.path.is_dir():
            raise RecordingError(f"a recording should be a file but {self.path} is a directory")
        self.metadata = dict(metadata)
        period = float(self.metadata.get("period", math.nan))
        if not (math.isfinite(period) and period > 0.0):
            raise RecordingError(
                f"a recording's metadata needs the control period [s] but got {period!r} "
                "(use recording_metadata)"
            )
        self.period = period
        self._schema = _schema(self.metadata)
        self._writer: Any = pq.ParquetWriter(self.path, self._schema, compression="zstd")
        self._kept: list[tuple[Any, ...]] = []
        self._controller: Any = None
        self.solves = 0
        self.record_time = 0.0  # wall time spent recording within the ticks [s]
        self.write_time = 0.0  # wall time spent writing the file at close [s]

    def attach(self, controller: Any) -> None:
        """Record the solves of ``controller.resolver`` (an HQP stage).

        Raises:
            RecordingError: the controller's resolver solves no hierarchy.
        """
        resolver = getattr(controller, "resolver", None)
        if resolver is None or not hasattr(resolver, "recorder"):
            name = getattr(resolver, "name", None)
            raise RecordingError(
                "a recording needs a controller whose first stage solves hierarchies of QPs "
                f"(the HQP stage) but its resolver is {name!r}"
            )
        resolver.recorder = self.record
        self._controller = controller

    def record(
        self,
        t: float,
        levels: Sequence[Level],
        solution: HierarchySolution | None,
        time_us: float,
        *,
        transition: bool,
        solve: str,
        error: str = "",
    ) -> None:
        """One solve: the hierarchy ``levels``, its ``solution`` (``None``: failed, with
        ``error``), its wall time [us]. Called inside the control tick, it only keeps
        references (the stage builds new arrays every tick) and a copy of ``x``; the rows are
        made and written by :meth:`close`."""
        c0 = time.perf_counter()
        phase = str(getattr(self._controller, "phase", ""))
        # tuples of arrays and scalars only: the garbage collector stops tracking them, so
        # thousands of kept solves do not slow its collections down during the run
        rows = tuple((lv.name, lv.n, lv.A, lv.b, lv.C, lv.lower, lv.upper) for lv in levels)
        kept: tuple[Any, ...]
        if solution is None:
            kept = (t, phase, transition, solve, rows, None, 0.0, error, time_us)
        else:
            x = np.array(solution.x, dtype=np.float64)
            kept = (
                t,
                phase,
                transition,
                solve,
                rows,
                x,
                solution.satisfied_tol,
                str(solution.path),
                time_us,
            )
        self._kept.append(kept)
        self.solves += 1
        self.record_time += time.perf_counter() - c0

    def _row(self, kept: tuple[Any, ...]) -> dict[str, Any]:
        t, phase, transition, solve, rows, x, tol, path, time_us = kept
        levels = [
            Level.unchecked(n, A=A, b=b, C=C, lower=lo, upper=up, name=name)
            for name, n, A, b, C, lo, up in rows
        ]
        n = int(levels[0].n) if levels else 0
        if x is None:
            status = "failed"
        else:
            status = "satisfied" if all(_met(lv, x, tol) for lv in levels) else "least_violation"
        return {
            "tick": round(t / self.period),
            "t": float(t),
            "phase": phase,
            "transition": bool(transition),
            "solve": solve,
            "n": n,
            "levels": [_level_row(lv) for lv in levels],
            "x": None if x is None else x.tolist(),
            "status": status,
            "path": path,
            "time_us": float(time_us),
        }

    def close(self) -> None:
        """Write every recorded solve and close the file (detaches from the controller)."""
        if self._writer is None:
            return
        c0 = time.perf_counter()
        pa = _pa()
        for start in range(0, len(self._kept), _BATCH):
            rows = [self._row(k) for k in self._kept[start : start + _BATCH]]
            self._writer.write_table(pa.Table.from_pylist(rows, schema=self._schema))
        self._kept = []
        self._writer.close()
        self._writer = None
        self.write_time = time.perf_counter() - c0
        resolver = getattr(self._controller, "resolver", None)
        if resolver is not None and getattr(resolver, "recorder", None) == self.record:
            resolver.recorder = None

    def __enter__(self) -> HierarchyRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class RecordedHierarchy:
    """One recorded solve.

    Attributes:
        tick: Control tick.
        t: Time [s].
        phase: The controller's phase.
        transition: A transition ran at this tick.
        solve: ``"tick"`` or ``"transition x^"``.
        n: Variables.
        levels: The hierarchy, highest priority first.
        x: The recorded solution ``(n,)`` (``None``: the solve failed).
        status: ``satisfied``, ``least_violation`` or ``failed``.
        path: The solver's path.
        time_us: Wall time of the solve [us].
    """

    tick: int
    t: float
    phase: str
    transition: bool
    solve: str
    n: int
    levels: list[Level]
    x: FloatArray | None
    status: str
    path: str
    time_us: float


def _open(path: str | Path) -> Any:
    import pyarrow.parquet as pq

    p = Path(path)
    if not p.is_file():
        raise RecordingError(
            f"no recording at {p}: expected a Parquet file of 'hqp-dex run --record-qps'"
        )
    try:
        f = pq.ParquetFile(p)
    except Exception as exc:  # pyarrow raises its own error kinds for a non-Parquet file
        raise RecordingError(f"{p} is not a recording: not a Parquet file ({exc})") from None
    meta = f.schema_arrow.metadata or {}
    if METADATA_KEY not in meta:
        raise RecordingError(f"{p} is not a recording: no '{METADATA_KEY.decode()}' metadata")
    missing = [c for c in COLUMNS if c not in f.schema_arrow.names]
    if missing:
        raise RecordingError(f"{p} is not a complete recording: missing column(s) {missing}")
    return f


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The metadata of a recording.

    Raises:
        RecordingError: not a recording.
    """
    meta = _open(path).schema_arrow.metadata
    out: dict[str, Any] = json.loads(meta[METADATA_KEY])
    return out


def read_recording(path: str | Path) -> Iterator[RecordedHierarchy]:
    """The solves of a recording, in order, one :class:`RecordedHierarchy` each.

    Raises:
        RecordingError: not a recording, or a column missing (checked before the first one
            is yielded).
    """
    f = _open(path)
    return _rows(f)


def _rows(f: Any) -> Iterator[RecordedHierarchy]:
    for batch in f.iter_batches(batch_size=_BATCH, columns=list(COLUMNS)):
        for row in batch.to_pylist():
            n = int(row["n"])
            levels = []
            for lv in row["levels"]:
                m, p = int(lv["m"]), int(lv["p"])
                levels.append(
                    Level.unchecked(
                        n,
                        A=np.array(lv["A"], dtype=np.float64).reshape(m, n),
                        b=np.array(lv["b"], dtype=np.float64),
                        C=np.array(lv["C"], dtype=np.float64).reshape(p, n),
                        lower=np.array(lv["lower"], dtype=np.float64),
                        upper=np.array(lv["upper"], dtype=np.float64),
                        name=lv["name"],
                    )
                )
            x = None if row["x"] is None else np.array(row["x"], dtype=np.float64)
            yield RecordedHierarchy(
                tick=int(row["tick"]),
                t=float(row["t"]),
                phase=str(row["phase"]),
                transition=bool(row["transition"]),
                solve=str(row["solve"]),
                n=n,
                levels=levels,
                x=x,
                status=str(row["status"]),
                path=str(row["path"]),
                time_us=float(row["time_us"]) if row["time_us"] is not None else math.nan,
            )
