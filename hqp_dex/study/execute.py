"""Running a study on Dask distributed.

:func:`run_study` submits every run of a :class:`~hqp_dex.study.sample.StudySpec` that is not
yet in the study's folder to a Dask cluster: by default a ``LocalCluster`` of worker processes
on this machine (one thread each: a run is single-threaded), or an existing cluster given by
its scheduler's address. The driver writes each run's row as it finishes
(:class:`~hqp_dex.study.store.StudyStore`), so that:

- a re-run of the same study resumes (finished runs skipped, none twice);
- killing the study loses at most the runs in flight;
- a worker that dies has its runs resubmitted by the scheduler (Dask's
  ``distributed.scheduler.allowed-failures``), and a run that kills its workers that many
  times is a row with its error rather than the end of the study.

Starting a cluster by hand (any machines that reach each other)::

    dask scheduler                      # prints its address, tcp://HOST:8786
    dask worker tcp://HOST:8786 --nworkers 2 --nthreads 1
    hqp-dex study exchange --scheduler tcp://HOST:8786

Every worker needs hqp_dex installed (the same version: it is in every row).
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hqp_dex.exceptions import HqpDexError
from hqp_dex.study.sample import StudySpec, run_sample
from hqp_dex.study.store import StudyStore

__all__ = ["SchedulerError", "StudyProgress", "connect", "run_study"]

CONNECT_TIMEOUT = 5.0  # [s] to reach a scheduler


class SchedulerError(HqpDexError, ConnectionError):
    """A Dask scheduler that cannot be reached (the message names its address)."""


@dataclass
class StudyProgress:
    """Counts of a study's runs (what the progress bar shows).

    Attributes:
        total: Runs of the study.
        skipped: Already in the folder at the start (resumed).
        done: Finished in this session (rows written).
        failed: Of those, runs that did not succeed (verdict false or an error).
        errors: Of those, runs that raised.
        in_flight: Submitted and not finished.
    """

    total: int = 0
    skipped: int = 0
    done: int = 0
    failed: int = 0
    errors: int = 0
    in_flight: int = 0


def _scheduler_client(address: str, timeout: float, *, default: bool) -> Any:
    """A client of the scheduler at ``address``, or :class:`SchedulerError`."""
    from distributed import Client

    try:
        return Client(address, timeout=timeout, set_as_default=default)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(
            f"--scheduler: cannot reach a Dask scheduler at {address!r} within {timeout:g} s "
            f"({type(exc).__name__}); start one with 'dask scheduler'"
        ) from None


def check_scheduler(address: str, timeout: float = CONNECT_TIMEOUT) -> None:
    """Raise :class:`SchedulerError` unless a Dask scheduler answers at ``address``."""
    _scheduler_client(address, timeout, default=False).close()


@contextmanager
def connect(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A Dask client: of the scheduler at ``scheduler``, or of a new ``LocalCluster`` of
    ``workers`` processes (default: one per core), closed on exit."""
    from distributed import Client, LocalCluster

    if scheduler is not None:
        client = _scheduler_client(scheduler, CONNECT_TIMEOUT, default=True)
        try:
            yield client
        finally:
            client.close()
        return
    n = workers or os.cpu_count() or 1
    cluster = LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=None,
        silence_logs=40,  # logging.ERROR
    )
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_study(
    spec: StudySpec,
    out: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
    on_row: Callable[[dict[str, Any]], None] | None = None,
) -> StudyProgress:
    """Run the study's missing runs and write their rows to ``out``.

    Args:
        spec: The study.
        out: Its folder (created; a folder of the same study is resumed).
        scheduler: Address of an existing Dask scheduler (default: a ``LocalCluster``).
        workers: Worker processes of the ``LocalCluster``.
        progress: Show a progress bar (runs done, failed, in flight).
        on_row: Called with each row once written (tests, custom monitors).

    Returns:
        The counts; a ``KeyboardInterrupt`` is raised again after the rows already finished
        are written (re-run the same command to resume).

    Raises:
        StudyStoreError: ``out`` holds another study.
        SchedulerError: ``scheduler`` cannot be reached.
    """
    from distributed import KilledWorker, as_completed
    from tqdm import tqdm

    from hqp_dex import __version__

    store = StudyStore(out)
    store.open(spec.as_dict(), __version__)
    done = store.finished()
    todo = [(c, k) for k in range(spec.runs) for c in spec.controllers if (c, k) not in done]
    skipped = sum(1 for c, k in done if c in spec.controllers)
    stats = StudyProgress(total=spec.runs * len(spec.controllers), skipped=skipped)
    bar = tqdm(
        total=stats.total,
        initial=stats.skipped,
        desc=f"study {spec.scenario}",
        unit="run",
        disable=not progress,
        smoothing=0.0,
    )
    if not todo:
        bar.close()
        return stats
    spec_dict = spec.as_dict()
    with connect(scheduler, workers) as client:
        tag = hashlib.sha1(spec.key().encode()).hexdigest()[:10]
        runs: dict[str, tuple[str, int]] = {}
        futures = []
        for c, k in todo:
            fut = client.submit(run_sample, spec_dict, c, k, key=f"hqp-dex-{tag}-{c}-{k:06d}")
            runs[fut.key] = (c, k)
            futures.append(fut)
        stats.in_flight = len(futures)
        try:
            for fut in as_completed(futures):
                try:
                    row = fut.result()
                except KilledWorker as exc:  # the scheduler gave up: it killed every worker
                    c, k = runs[fut.key]  # it ran on (other errors propagate: resume retries)
                    sample = spec.perturbations().draw(spec.seed, k)
                    row = {
                        "run_id": f"{c}/{k:06d}",
                        "controller": c,
                        "sample_id": k,
                        "seed": spec.seed,
                        **{f"p_{n}": x for n, x in sample.values.items()},
                        "success": False,
                        "failures": "error: KilledWorker",
                        "failure_kinds": "error: KilledWorker",
                        "error": f"KilledWorker: {exc}",
                        "version": __version__,
                    }
                store.append(row)
                stats.done += 1
                stats.in_flight -= 1
                if not row.get("success"):
                    stats.failed += 1
                if row.get("error"):
                    stats.errors += 1
                bar.update(1)
                bar.set_postfix(failed=stats.failed, in_flight=stats.in_flight, refresh=False)
                if on_row is not None:
                    on_row(row)
        except KeyboardInterrupt:
            client.cancel(futures)
            raise
        finally:
            bar.close()
    return stats
