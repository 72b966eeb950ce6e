"""studies/stress_study.py on short runs: its bookkeeping of the supervisor's removals, and its
tables and figures rebuilt from records (``--from-records``). No timing is asserted."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from hqp_dex.problems.exchange import EXCHANGE_FILE, load_exchange, run_exchange

STUDIES = Path(__file__).resolve().parents[1] / "studies"


def _study() -> ModuleType:
    spec = importlib.util.spec_from_file_location("stress_study", STUDIES / "stress_study.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["stress_study"] = module
    spec.loader.exec_module(module)
    return module


def test_time_out_of_stack_counts_supervisor_removals_until_reinsertion():
    study = _study()
    ev = [
        {"t": 1.0, "task": "a", "kind": "removed", "reason": "eq. (21): predicted ..."},
        {"t": 1.5, "task": "b", "kind": "removed", "reason": "no longer applicable"},
        {"t": 2.0, "task": "c", "kind": "removed", "reason": "eq. (21): predicted ..."},
        {"t": 2.5, "task": "a", "kind": "inserted", "reason": "eq. (24): predicted ..."},
        {"t": 3.0, "task": "b", "kind": "inserted", "reason": "applicable"},
    ]
    t = np.arange(0.0, 4.0, 0.002)
    # a: 1.5 s out; b: not the supervisor's; c: out from 2 s to the end (4 s), or only until
    # it stops being applicable at 3 s
    out = study.time_out_of_stack({"task_events": ev}, t)
    assert out == pytest.approx({"a": 1.5, "c": 2.0})
    out = study.time_out_of_stack({"task_events": ev}, t, {"c": t < 3.0})
    assert out == pytest.approx({"a": 1.5, "c": 1.0})
    assert [(t, k) for t, k, _ in study.removal_events({"task_events": ev})] == [
        (1.0, "removed"),
        (2.0, "removed"),
        (2.5, "inserted"),
    ]
    assert study.label(EXCHANGE_FILE) == "nominal"
    assert study.label(Path("problems/exchange-stress-palm.toml")) == "palm"


def test_tables_and_figures_from_records(repo_tmp):
    study = _study()
    sc = load_exchange()
    for ctrl in ("projection", "hqp"):
        rec = run_exchange(sc, controller=ctrl, duration=0.1, progress=False, figures=False)
        rec.save(repo_tmp / "nominal" / ctrl)
    args = ["--scenarios", str(EXCHANGE_FILE), "--controllers", "projection", "hqp"]
    assert study.main([*args, "--from-records", "--out", str(repo_tmp)]) == 0
    table = (repo_tmp / "nominal" / "table.md").read_text()
    assert "| metric | projection | hqp |" in table and "| contacts lost | 0 | 0 |" in table
    summary = (repo_tmp / "summary.md").read_text()
    assert "| nominal | projection |" in summary and "| nominal | hqp |" in summary
    for name in ("margins.png", "qdot.png", "errors.png", "residuals.png"):
        assert (repo_tmp / "nominal" / name).stat().st_size > 1000
    assert (repo_tmp / "summary.csv").read_text().startswith("scenario,controller,success")


def test_bad_arguments_are_refused(repo_tmp, capsys):
    study = _study()
    with pytest.raises(SystemExit):
        study.main(["--scenarios", str(repo_tmp / "absent.toml"), "--out", str(repo_tmp)])
    assert "no such file" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        study.main(["--jobs", "0", "--out", str(repo_tmp)])
    assert "--jobs should be >= 1" in capsys.readouterr().err
