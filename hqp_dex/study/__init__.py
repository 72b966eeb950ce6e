"""Studies at scale: Monte Carlo runs of a scenario over a perturbation model, on Dask.

- :mod:`.perturbation`: the factors drawn and how a draw becomes the plant's scenario (the
  controller keeps the nominal model);
- :mod:`.faults`: faults injected into a run (``--faults``);
- :mod:`.sample`: one run, as one row (what a worker executes);
- :mod:`.store`: the Parquet dataset of finished runs (resume, no duplicates);
- :mod:`.execute`: the Dask driver (a ``LocalCluster`` or an existing scheduler);
- :mod:`.report`: success rates with Wilson intervals, factor bins, distributions, failures.

The command is ``hqp-dex study SCENARIO``.
"""

from hqp_dex.study.execute import SchedulerError, StudyProgress, check_scheduler, run_study
from hqp_dex.study.faults import FAULT_KINDS, Fault, FaultInjector, draw_fault
from hqp_dex.study.perturbation import (
    CATALOGUE,
    DEFAULT_MODEL,
    FactorSpec,
    PerturbationError,
    PerturbationModel,
    Sample,
)
from hqp_dex.study.report import StudyReport, wilson, write_report
from hqp_dex.study.sample import StudySpec, failure_kind, run_sample
from hqp_dex.study.store import StudyStore, StudyStoreError

__all__ = [
    "CATALOGUE",
    "DEFAULT_MODEL",
    "FAULT_KINDS",
    "FactorSpec",
    "Fault",
    "FaultInjector",
    "PerturbationError",
    "PerturbationModel",
    "Sample",
    "SchedulerError",
    "StudyProgress",
    "StudyReport",
    "StudySpec",
    "StudyStore",
    "StudyStoreError",
    "check_scheduler",
    "draw_fault",
    "failure_kind",
    "run_sample",
    "run_study",
    "wilson",
    "write_report",
]
