"""The exchange's closed-loop trajectories, pinned.

``tests/data/exchange_pinned.npz`` holds, for the projection and the HQP controllers, the
trajectories of the default exchange run (joints, references, object pose, forces, commanded
velocity), written by this module's ``__main__`` before the scenario/task refactor of the
toolkit. Refactors that do not mean to change the behaviour must reproduce them to 1e-8 of
each channel's scale (its largest magnitude, at least 1): the last digits differ from one CPU
to another (the SIMD paths of BLAS and of the compiled kernels: forces of tens of newtons
differ by a few 1e-9 N between an Intel and an AMD machine), while a change of behaviour moves
them by far more. A change that does mean to regenerates the file
(``python3 tests/test_exchange_pinned.py``) and says so in its commit.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

# the modules that read the exchange's shared runs (conftest.exchange_runs) run on one
# worker, so each run is simulated once (--dist loadgroup)
pytestmark = pytest.mark.xdist_group("exchange_runs")

PINNED = Path(__file__).with_name("data") / "exchange_pinned.npz"
CONTROLLERS = ("projection", "hqp")
CHANNELS = (
    "q",
    "q_dot",
    "q_d",
    "eta_d",
    "object_pose",
    "force_normal",
    "force_true",
    "force_desired",
    "qdot_command",
)
#: Tolerance relative to a channel's scale (its largest magnitude, at least 1).
TOL = 1e-8


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("channel", CHANNELS)
def test_trajectory_matches_the_pinned_one(exchange_runs, controller, channel):  # type: ignore[no-untyped-def]
    with np.load(PINNED) as ref:
        want = ref[f"{controller}/{channel}"]
    got = exchange_runs[controller][channel]
    assert got.shape == want.shape
    err = float(np.max(np.abs(got - want)))
    scale = max(1.0, float(np.max(np.abs(want))))
    msg = f"{controller} {channel}: max deviation {err:.3g} (scale {scale:.3g})"
    assert err <= TOL * scale, msg


def _write() -> None:  # pragma: no cover - regeneration by hand
    from hqp_dex.problems.exchange import run_exchange

    out = {}
    for c in CONTROLLERS:
        rec = run_exchange(controller=c, progress=True, figures=False)
        for ch in CHANNELS:
            out[f"{c}/{ch}"] = np.asarray(rec[ch], dtype=np.float64)
    PINNED.parent.mkdir(exist_ok=True)
    np.savez_compressed(PINNED, **out)  # type: ignore[arg-type]
    print(f"wrote {PINNED} ({PINNED.stat().st_size / 1e6:.1f} MB)", file=sys.stderr)


if __name__ == "__main__":  # pragma: no cover
    _write()
