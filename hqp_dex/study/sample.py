"""One run of a study: a sample of the perturbation model with one controller, as one row.

:func:`run_sample` is what a Dask worker executes. It builds the nominal scenario once per
worker process (cached by the study's specification), the plant's scenario of the sample
(the nominal one with the drawn values, :meth:`PerturbationModel.overrides`), the plant from
the latter and the controller from the former, runs the loop without figures or files, and
returns the row: the sample's parameters, the verdict, the failure reasons, the errors,
residuals, margins and timings, the software version. A run that raises is a row too (its
``error``), so that one bad sample never stops a study.
"""

from __future__ import annotations

import json
import math
import os
import re
import socket
import time
import traceback
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from hqp_dex.study.faults import Fault, FaultInjector, draw_fault
from hqp_dex.study.perturbation import PerturbationModel, Sample

__all__ = ["FAULT_WINDOW", "StudySpec", "failure_kind", "run_sample"]

FAULT_WINDOW = (0.5, 6.0)  # [s] faults start in this window of the run (clipped to its end)
STUDY_PLANT_BACKEND = "vm"
"""The backend of a study's plants (their robots are perturbed per sample: one compile each
would cost more than the VM's slower steps; see :mod:`hqp_dex.sim.plant`)."""


@dataclass(frozen=True)
class StudySpec:
    """What identifies a study: a run is ``(controller, sample_id)`` of a spec.

    Attributes:
        scenario: Registered scenario name.
        scenario_file: Its parameter file (``None``: the shipped one).
        overrides: ``--set`` overrides of the nominal scenario.
        controllers: The controllers compared.
        runs: Samples per controller.
        seed: Seed of the draws.
        model: The perturbation model (:meth:`PerturbationModel.as_dict`, SI).
        faults: Whether every sample also gets a fault (:mod:`hqp_dex.study.faults`).
        duration: Simulated time of a run [s] (``None``: the controller's own).
    """

    scenario: str
    scenario_file: str | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    controllers: tuple[str, ...] = ("projection", "hqp")
    runs: int = 200
    seed: int = 0
    model: dict[str, dict[str, Any]] = field(default_factory=dict)
    faults: bool = False
    duration: float | None = None

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["controllers"] = list(self.controllers)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> StudySpec:
        return cls(**{**d, "controllers": tuple(d["controllers"])})

    def key(self) -> str:
        """A stable text of the spec (its cache key and the check that a resumed study is the
        same one)."""
        return json.dumps(self.as_dict(), sort_keys=True)

    def perturbations(self) -> PerturbationModel:
        return PerturbationModel(self.model, "the study's perturbation model")


_NOMINAL: dict[str, Any] = {}  # per worker process: spec key -> the nominal scenario


def _nominal(spec: StudySpec) -> Any:
    from hqp_dex.scenario import get

    key = spec.key()
    sc = _NOMINAL.get(key)
    if sc is None:
        cls = get(spec.scenario)
        sc = cls.load(spec.scenario_file, overrides=spec.overrides or None)
        _NOMINAL.clear()
        _NOMINAL[key] = sc
    return sc


_NUMBER = re.compile(r"[-+]?\d*\.\d+(?:e[-+]?\d+)?|\d+e[-+]?\d+")


def failure_kind(reason: str) -> str:
    """A failure reason without its numbers (times, values): what the report counts."""
    text = re.sub(r" at t = \S+ s", "", reason)
    return _NUMBER.sub("#", text)


def _get(d: Mapping[str, Any], *path: str) -> float:
    x: Any = d
    for p in path:
        if not isinstance(x, Mapping) or p not in x:
            return math.nan
        x = x[p]
    try:
        return float(x)
    except (TypeError, ValueError):
        return math.nan


def _row_base(spec: StudySpec, controller: str, sample: Sample) -> dict[str, Any]:
    from hqp_dex import __version__

    row: dict[str, Any] = {
        "run_id": f"{controller}/{sample.sample_id:06d}",
        "controller": controller,
        "sample_id": sample.sample_id,
        "seed": spec.seed,
        "noise_seed": sample.noise_seed,
    }
    for name, x in sample.values.items():
        row[f"p_{name}"] = x
    row |= {
        "fault_kind": None,
        "fault_t": math.nan,
        "fault_tip": -1,
        "fault_fired": False,
        "success": False,
        "failures": "",
        "failure_kinds": "",
        "error": None,
        "version": __version__,
        "host": socket.gethostname(),
        "pid": os.getpid(),
    }
    return row


def run_sample(spec_dict: Mapping[str, Any], controller: str, sample_id: int) -> dict[str, Any]:
    """Run ``(controller, sample_id)`` of a study and return its row (never raises for a
    failing run: its ``error`` says what went wrong)."""
    from hqp_dex.scenario import run_scenario

    spec = StudySpec.from_dict(spec_dict)
    model = spec.perturbations()
    sample = model.draw(spec.seed, sample_id)
    row = _row_base(spec, controller, sample)
    t0 = time.perf_counter()
    injector: FaultInjector | None = None
    try:
        nominal = _nominal(spec)
        fault: Fault | None = None
        if spec.faults:
            T = spec.duration or nominal.controllers()[controller].duration
            lo, hi = FAULT_WINDOW
            window = (min(lo, 0.5 * T), min(hi, 0.9 * T))
            fault = draw_fault(spec.seed, sample_id, len(nominal.fingers), window)
            row |= {"fault_kind": fault.kind, "fault_t": fault.t, "fault_tip": fault.tip}
        overrides = {**spec.overrides, **model.overrides(sample, nominal.data.values)}
        truth = type(nominal).load(spec.scenario_file, overrides=overrides)
        build_time = time.perf_counter() - t0

        plant = truth.build_plant(seed=sample.noise_seed)
        # the perturbed robot is a new expression graph per sample: compiling it would cost
        # more than the VM's slower steps save in one run; the nominal controller is compiled
        plant.use_backend(STUDY_PLANT_BACKEND)

        def prepare(ctrl: Any) -> None:
            nonlocal injector
            if fault is not None:
                injector = FaultInjector(fault)
                injector.attach(plant, ctrl)

        rec = run_scenario(
            nominal,
            controller=controller,
            duration=spec.duration,
            seed=sample.noise_seed,
            progress=False,
            figures=False,
            prepare=prepare,
            plant=plant,
        )
        s = rec.summary
        failures = [str(f) for f in s.get("failures", [])]
        row |= {
            "success": bool(s.get("success", False)),
            "failures": "; ".join(failures),
            "failure_kinds": "; ".join(sorted({failure_kind(f) for f in failures})),
            "fault_fired": bool(injector.fired) if injector is not None else False,
            "duration_s": _get(s, "duration_s"),
            "stopped": s.get("stopped"),
            "object_position_error_max_m": _get(s, "object_position_error_max_m"),
            "object_orientation_error_max_rad": _get(s, "object_orientation_error_max_rad"),
            "object_position_error_final_m": _get(s, "object_position_error_final_m"),
            "force_error_max_N": _get(s, "force_error_max_N"),
            "contacts_lost": int(s.get("contacts_lost", 0)),
            "object_dropped": bool(s.get("object_dropped", False)),
            "eps_f_initial": _get(s, "eps_f_initial"),
            "eps_f_final": _get(s, "eps_f_final"),
            "eps_m_initial": _get(s, "eps_m_initial"),
            "eps_m_final": _get(s, "eps_m_final"),
            "joint_limit_margin_min_rad": _get(s, "joint_limit_margin_min_rad"),
            "finger_distance_min_m": _get(s, "finger_distance_min_m"),
            "hard_violation_max": _get(s, "hard_violation_max"),
            "qdot_jump_max": _get(s, "qdot_jump_max"),
            "friction_demand_max": _get(s, "friction_demand_max"),
            "solver_failures": sum(
                1 for e in s.get("task_events", []) if e.get("kind") == "failure"
            ),
            "tick_time_median_us": _get(s, "tick_time_us", "median"),
            "first_stage_time_median_us": _get(s, "first_stage_time_us", "median"),
            "plant_step_time_median_us": _get(s, "plant_step_time_us", "median"),
            "loop_time_s": _get(s, "wall_time_s"),
            "build_time_s": build_time,
        }
    except Exception as exc:  # a failing sample is a row, not the end of the study
        last = traceback.extract_tb(exc.__traceback__)[-1]
        row |= {
            "error": f"{type(exc).__name__}: {exc} "
            f"({os.path.basename(last.filename)}:{last.lineno})",
            "failures": f"error: {type(exc).__name__}",
            "failure_kinds": f"error: {type(exc).__name__}",
        }
    row["wall_time_s"] = time.perf_counter() - t0
    return row
