"""Figures written by :func:`hqp_dex.sim.render.render_figures`: in worker processes and in
the calling process alike, the errors of a bad spec and of a plotting function."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_dex.exceptions import InvalidArgumentError
from hqp_dex.sim import render

HERE = "test_render"


def line(values: np.ndarray, title: str):  # a plotting function of the test
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot(values)
    ax.set_title(title)
    return fig


def broken(values: np.ndarray):
    raise ValueError(f"cannot plot {values.size} values")


def _specs(rng):
    return [(f"fig{k}.png", f"{HERE}:line", (rng.normal(size=50), f"figure {k}")) for k in range(3)]


@pytest.mark.skipif(render.default_workers(2) < 2, reason="the platform does not fork")
def test_workers_write_what_the_calling_process_writes(repo_tmp):
    """The same figures, in the order of the specs, from two workers and from one process;
    the arguments reach the forked workers without pickling (an unpicklable one among them)."""
    rng = np.random.default_rng(3)
    specs = _specs(rng)

    class Unpicklable(np.ndarray):
        def __reduce__(self):
            raise TypeError("not picklable")

    values = np.arange(5.0).view(Unpicklable)
    specs.append(("inherited.png", f"{HERE}:line", (values, "inherited")))
    serial = render.render_figures(specs, repo_tmp / "serial", workers=1)
    parallel = render.render_figures(specs, repo_tmp / "parallel", workers=2)
    assert [p.name for p in serial] == [p.name for p in parallel] == [s[0] for s in specs]
    for a, b in zip(serial, parallel, strict=True):
        assert a.read_bytes() == b.read_bytes()  # Agg is deterministic
    assert render._JOB is None  # nothing of the job is kept


@pytest.mark.parametrize("workers", [1, 2])
def test_a_failing_plot_is_raised_and_bad_specs_are_errors(repo_tmp, workers):
    good = ("ok.png", f"{HERE}:line", (np.ones(3), "ok"))
    with pytest.raises(ValueError, match="cannot plot 4 values"):
        render.render_figures(
            [good, ("bad.png", f"{HERE}:broken", (np.ones(4),))], repo_tmp, workers=workers
        )
    assert render._JOB is None
    with pytest.raises(InvalidArgumentError, match="module:function"):
        render.render_figures([("x.png", "no_colon", ())], repo_tmp)
    with pytest.raises(InvalidArgumentError, match="workers"):
        render.render_figures([good], repo_tmp, workers=0)
