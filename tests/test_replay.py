"""The replay benchmark (hqp-dex bench): a recording replayed by every method, cold and warm;
``auto`` reproduces every recorded solution; the report's figures of merit are what they say;
bad input is one line, exit 2, nothing written."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import REPO

from hqp_dex.bench.replay import ACCURACIES, SHIFT_US, method_names, replay, write_report
from hqp_dex.cli import main
from hqp_dex.exceptions import UnknownNameError

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("replay")

SHIPPED = REPO / "studies" / "data" / "exchange-hqp.parquet"


@pytest.fixture(scope="module")
def small():  # type: ignore[no-untyped-def]
    return replay(SHIPPED, ["auto", "qp/daqp", "daqp-hierarchical"], every=40)


def test_auto_reproduces_every_recorded_solution_cold_and_warm():
    result = replay(SHIPPED, ["auto"])
    assert len(result.rows) == 2 * 5323
    assert all(r["ok"] for r in result.rows)
    assert max(r["dx"] for r in result.rows) <= 1e-9
    assert all(r["high_accuracy"] for r in result.rows)


def test_the_summary_is_what_it_says(small):
    groups = small.groups()
    assert groups[0] == "all" and {"phase 1", "transfer", "released"} <= set(groups)
    summary = small.summary()
    e = next(x for x in summary if x["group"] == "all" and x["mode"] == "warm")
    rows = [r for r in small.rows if r["method"] == e["method"] and r["mode"] == "warm"]
    t = np.array([r["time_us"] for r in rows])
    ticks = {r["tick"] for r in rows}
    assert e["solves"] == len(rows) > len(ticks) and all(k % 40 == 0 for k in ticks)
    assert e["shgeom_us"] == pytest.approx(math.exp(np.mean(np.log(t + SHIFT_US))) - SHIFT_US)
    assert e["p50_us"] == pytest.approx(np.median(t))
    assert e["miss_200us"] == pytest.approx(np.mean(t > 200.0))
    for name in ACCURACIES:
        assert e[f"success_{name}"] == pytest.approx(np.mean([r[name] for r in rows]))
    ratios = [x["shgeom_ratio"] for x in summary if x["group"] == "all" and x["mode"] == "warm"]
    assert min(ratios) == pytest.approx(1.0)
    # the methods that solve this package's problem meet the high accuracy; DAQP's
    # hierarchical mode, which weights rows differently, does not always
    by = {x["method"]: x for x in summary if x["group"] == "all" and x["mode"] == "cold"}
    assert by["auto"]["success_high_accuracy"] == 1.0
    assert by["qp/daqp"]["success_mid_accuracy"] == 1.0
    assert by["daqp-hierarchical"]["success_high_accuracy"] < 1.0


def test_the_report_files_are_written(small, repo_tmp):
    paths = write_report(small, repo_tmp / "bench")
    names = {p.name for p in paths}
    assert names == {
        "replay.csv",
        "replay.parquet",
        "summary.csv",
        "report.md",
        "performance_profile.png",
        "time_cdf.png",
    }
    text = (repo_tmp / "bench" / "report.md").read_text()
    assert "## all, warm" in text and "| auto |" in text
    assert (repo_tmp / "bench" / "performance_profile.png").stat().st_size > 10_000


def test_unknown_methods_and_bad_arguments_are_errors(repo_tmp, capsys):
    with pytest.raises(UnknownNameError, match="unknown method 'magic'"):
        replay(SHIPPED, ["magic"])
    assert "auto" in method_names() and "daqp-hierarchical" in method_names()
    out = repo_tmp / "out"
    cases = [
        ([str(SHIPPED), "--methods", "auto", "magic"], "--methods: unknown method 'magic'"),
        ([str(SHIPPED), "--every", "0"], "--every: expected a positive integer"),
        ([str(SHIPPED), "--limit", "x"], "--limit: expected a positive integer"),
        ([str(repo_tmp / "none.parquet")], "no recording at"),
    ]
    for args, says in cases:
        assert main(["bench", *args, "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err.splitlines()
        assert len(err) == 1 and says in err[0], err
        assert not out.exists()


def test_a_file_that_is_not_a_recording_is_refused_in_one_line(repo_tmp, capsys):
    import pyarrow.parquet as pq

    cut = repo_tmp / "cut.parquet"
    pq.write_table(pq.read_table(SHIPPED).drop_columns(["levels"]), cut)
    out = repo_tmp / "out"
    assert main(["bench", str(cut), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and "missing column(s) ['levels']" in err[0]
    assert not out.exists()


def test_the_stress_recording_has_binding_ticks_and_auto_reproduces_them():
    """The shipped stress variant (safe range +-80 deg, w_bar 3.7, d_s 40 cm): hard rows bind
    on many ticks; ``auto`` still reproduces the recorded solutions and meets every level QP's
    KKT conditions at high accuracy there."""
    stress = REPO / "studies" / "data" / "exchange-stress-hqp.parquet"
    result = replay(stress, ["auto"], every=10)
    binding = [r for r in result.rows if r["binding"]]
    assert len(binding) > 0.1 * len(result.rows)
    assert max(r["dx"] for r in result.rows) <= 1e-9
    assert all(r["high_accuracy"] for r in binding)
