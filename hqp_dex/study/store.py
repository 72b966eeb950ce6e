"""A study's results on disk: a Parquet dataset with one file per finished run.

Layout of a study folder::

    study.json                     the specification (StudySpec) and the software version
    results/<controller>-<id>.parquet   one row per finished run, written atomically
    report.md, *.png               the report (hqp_dex.study.report)

A run's file is written to a temporary name and renamed into place, so a killed study leaves
only whole rows; its name is the run's identity, so a resumed study skips what is there and
can never hold a run twice. :meth:`StudyStore.read` reads every row (files may differ in
their columns: a run that raised has no metrics); :meth:`StudyStore.write_table` writes them
as one Parquet file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from hqp_dex.exceptions import HqpDexError

__all__ = ["RESULTS", "SPEC_FILE", "StudyStore", "StudyStoreError"]

RESULTS = "results"
SPEC_FILE = "study.json"


class StudyStoreError(HqpDexError, ValueError):
    """A study folder that holds another study, or unreadable results."""


class StudyStore:
    """The results of the study in ``folder``."""

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.results = self.folder / RESULTS

    # ------------------------------------------------------------------ specification

    def open(self, spec: Mapping[str, Any], version: str) -> None:
        """Create the folder for ``spec``, or check that it already holds the same study.

        Raises:
            StudyStoreError: the folder holds a study of another specification.
        """
        path = self.folder / SPEC_FILE
        self.results.mkdir(parents=True, exist_ok=True)
        if path.exists():
            old = self.spec()
            if old != dict(spec):
                diff = sorted(k for k in set(old) | set(spec) if old.get(k) != spec.get(k))
                raise StudyStoreError(
                    f"{str(self.folder)!r} holds another study (differs in {diff}); "
                    "choose another --out or remove it"
                )
            return
        tmp = path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps({"spec": dict(spec), "version": version}, indent=2))
        os.replace(tmp, path)

    def spec(self) -> dict[str, Any]:
        """The specification of the study in the folder.

        Raises:
            StudyStoreError: no study there, or an unreadable ``study.json``.
        """
        path = self.folder / SPEC_FILE
        try:
            return dict(json.loads(path.read_text())["spec"])
        except FileNotFoundError:
            raise StudyStoreError(f"{str(self.folder)!r} holds no study ({SPEC_FILE})") from None
        except (OSError, ValueError, KeyError) as exc:
            raise StudyStoreError(f"{str(path)!r} cannot be read: {exc}") from None

    # ------------------------------------------------------------------ rows

    @staticmethod
    def file_name(controller: str, sample_id: int) -> str:
        return f"{controller}-{sample_id:06d}.parquet"

    def finished(self) -> set[tuple[str, int]]:
        """``(controller, sample_id)`` of every run on disk."""
        out: set[tuple[str, int]] = set()
        if not self.results.is_dir():
            return out
        for p in self.results.glob("*.parquet"):
            controller, _, k = p.stem.rpartition("-")
            if controller and k.isdigit():
                out.add((controller, int(k)))
        return out

    def append(self, row: Mapping[str, Any]) -> Path:
        """Write one finished run (atomic: a temporary file renamed into place)."""
        path = self.results / self.file_name(str(row["controller"]), int(row["sample_id"]))
        table = pa.Table.from_pylist([dict(row)])
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, path)
        return path

    def read(self) -> list[dict[str, Any]]:
        """Every row, sorted by controller and sample (columns a row lacks are ``None``).

        Raises:
            StudyStoreError: a results file that cannot be read.
        """
        rows: list[dict[str, Any]] = []
        for p in sorted(self.results.glob("*.parquet")) if self.results.is_dir() else ():
            try:
                rows += pq.read_table(p).to_pylist()
            except (OSError, pa.ArrowException) as exc:
                raise StudyStoreError(f"{str(p)!r} cannot be read: {exc}") from None
        keys: list[str] = []
        for r in rows:
            keys += [k for k in r if k not in keys]
        rows = [{k: r.get(k) for k in keys} for r in rows]
        rows.sort(key=lambda r: (str(r["controller"]), int(r["sample_id"])))
        return rows

    def write_table(self, rows: Iterable[Mapping[str, Any]], path: str | Path) -> Path:
        """All rows as one Parquet file (for users who want a single file)."""
        pq.write_table(pa.Table.from_pylist([dict(r) for r in rows]), path)
        return Path(path)
