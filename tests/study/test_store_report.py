"""The study's dataset and report: rows written atomically and found again, another study's
folder refused, Wilson intervals against the closed formula, binned rates against a count by
hand, and the report's tables and figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from hqp_dex.study import StudyStore, StudyStoreError, failure_kind, wilson, write_report
from hqp_dex.study.report import StudyReport, binned_rates, failure_counts, success_table

SPEC = {"scenario": "exchange", "runs": 3, "seed": 0, "faults": False, "duration": None,
        "overrides": {}, "controllers": ["a", "b"]}  # fmt: skip


def _row(c: str, k: int, ok: bool, x: float, reason: str = "") -> dict[str, object]:
    return {
        "run_id": f"{c}/{k:06d}",
        "controller": c,
        "sample_id": k,
        "p_object_mass": x,
        "p_sensor_delay": float(k % 2),
        "success": ok,
        "failures": reason,
        "failure_kinds": failure_kind(reason) if reason else "",
        "error": None,
        "object_position_error_max_m": 1e-3 * (k + 1),
        "object_orientation_error_max_rad": 1e-3,
        "eps_f_initial": 0.3,
        "eps_f_final": 3e-4,
        "eps_m_initial": 2e-3,
        "eps_m_final": 2e-6,
        "loop_time_s": 20.0,
    }


def test_rows_are_written_atomically_and_found_again(repo_tmp: Path) -> None:
    store = StudyStore(repo_tmp / "s")
    store.open(SPEC, "0.1.0")
    assert store.finished() == set()
    store.append(_row("a", 0, True, 1.0))
    store.append(_row("b", 2, False, 1.2, "tip 3 lost its contact at t = 1.862 s"))
    store.append(_row("a", 0, True, 1.0))  # the same run again: still one row
    assert store.finished() == {("a", 0), ("b", 2)}
    rows = store.read()
    assert [r["run_id"] for r in rows] == ["a/000000", "b/000002"]
    assert not list((repo_tmp / "s" / "results").glob(".*"))  # no temporary file left
    assert json.loads((repo_tmp / "s" / "study.json").read_text())["spec"] == SPEC
    store.open(SPEC, "0.1.0")  # the same study: resumed
    with pytest.raises(StudyStoreError, match=r"holds another study \(differs in \['runs'\]\)"):
        StudyStore(repo_tmp / "s").open({**SPEC, "runs": 4}, "0.1.0")


def test_a_folder_without_a_study_is_named(repo_tmp: Path) -> None:
    with pytest.raises(StudyStoreError, match="holds no study"):
        StudyStore(repo_tmp / "none").spec()
    (repo_tmp / "empty").mkdir()
    StudyStore(repo_tmp / "empty").open(SPEC, "0.1.0")
    with pytest.raises(StudyStoreError, match="has no finished run yet"):
        StudyReport(repo_tmp / "empty")


@pytest.mark.parametrize(("k", "n"), [(0, 10), (9, 10), (10, 10), (190, 200), (57, 83)])
def test_wilson_matches_the_closed_formula(k: int, n: int) -> None:
    z = 1.959963984540054
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    lo, hi = wilson(k, n)
    assert lo == pytest.approx(max(0.0, centre - half), abs=1e-12)
    assert hi == pytest.approx(min(1.0, centre + half), abs=1e-12)
    assert math.isnan(wilson(0, 0)[0])


def test_failure_kinds_drop_times_and_values_but_keep_tips() -> None:
    assert failure_kind("tip 3 lost its contact at t = 1.862 s") == "tip 3 lost its contact"
    assert (
        failure_kind("the object ends 6.75 mm from its desired position (at most 5 mm)")
        == "the object ends # mm from its desired position (at most 5 mm)"
    )
    assert failure_kind("eps_f fell only to 3.2e-02 of its initial value") == (
        "eps_f fell only to # of its initial value"
    )


def _study(folder: Path) -> StudyStore:
    store = StudyStore(folder)
    store.open(SPEC, "0.1.0")
    rng = np.random.default_rng(4)
    for c in ("a", "b"):
        for k in range(40):
            x = float(rng.uniform(0.7, 1.5))
            ok = x < 1.2 if c == "a" else True
            store.append(_row(c, k, ok, x, "" if ok else "tip 3 lost its contact at t = 2 s"))
    return store


def test_tables_count_what_the_rows_say(repo_tmp: Path) -> None:
    rows = _study(repo_tmp / "s").read()
    table = {e["controller"]: e for e in success_table(rows)}
    ok_a = sum(1 for r in rows if r["controller"] == "a" and r["success"])
    assert table["a"]["successes"] == ok_a and table["a"]["runs"] == 40
    assert table["b"]["rate"] == 1.0
    assert (table["a"]["wilson_low"], table["a"]["wilson_high"]) == wilson(ok_a, 40)
    assert table["a"]["eps_f_ratio_median"] == pytest.approx(1e-3)
    bins = [e for e in binned_rates(rows, "object_mass") if e["controller"] == "a"]
    assert sum(e["runs"] for e in bins) == 40 and len(bins) == 4
    for e in bins:  # by hand
        inside = [
            r for r in rows
            if r["controller"] == "a" and e["low"] <= r["p_object_mass"]
            and (r["p_object_mass"] < e["high"] or e["bin"] == 3)
        ]  # fmt: skip
        assert e["runs"] == len(inside)
        assert e["rate"] == pytest.approx(np.mean([r["success"] for r in inside]))
    assert bins[0]["rate"] == 1.0 and bins[-1]["rate"] == 0.0  # heavy objects fail here
    delay = binned_rates(rows, "p_sensor_delay"[2:])
    assert [e["runs"] for e in delay if e["controller"] == "b"] == [20, 20]
    counts = failure_counts(rows)
    assert counts["a"]["tip 3 lost its contact"] == 40 - ok_a and not counts["b"]


def test_the_report_has_its_tables_and_figures(repo_tmp: Path) -> None:
    _study(repo_tmp / "s")
    path = write_report(repo_tmp / "s")
    text = path.read_text()
    assert "| a | 40 |" in text and "95 % Wilson" in text
    assert "| tip 3 lost its contact | " in text
    assert "| object_mass | [" in text and "x nominal |" in text
    for name in ("study_factors.png", "study_distributions.png", "study_failures.png"):
        assert (repo_tmp / "s" / name).stat().st_size > 5_000
        assert f"![{name}]({name})" in text
