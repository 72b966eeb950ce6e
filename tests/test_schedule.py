"""Phase schedules of the two-stage controller beyond the exchange's: a transfer that starts
late (its takers not yet in the grasp) ramps from when it starts, a transfer waits for its
takers, and a second transfer ramps the forces of its own givers."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_dex.control.schedule import Phase, PhaseKind, PhaseSchedule
from hqp_dex.exceptions import ModelError
from hqp_dex.problems.exchange import build_controller, build_plant
from hqp_dex.problems.exchange.controllers import build_schedule
from hqp_dex.sim.runner import RunSettings, run_closed_loop

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("schedule")


def _frictional(exchange, tips):  # type: ignore[no-untyped-def]
    full = build_schedule(exchange)
    fingers = dict(zip(full.phases[1].takers, full.phases[1].taker_fingers, strict=True))
    src = {f.frame: f for f in exchange.fingers}
    out = []
    for i in tips:
        out.append(fingers.get(i, src[f"f{i + 1}"]))
    return tuple(out)


def _run(exchange, schedule, T):  # type: ignore[no-untyped-def]
    ctrl = build_controller(exchange, secondary=False, handover=False)
    ctrl.schedule = schedule
    return ctrl, run_closed_loop(build_plant(exchange), ctrl, RunSettings(T, 0.002, progress=False))


@pytest.fixture(scope="module")
def late_and_back(exchange):  # type: ignore[no-untyped-def]
    """A transfer to tips 3-4 due at 0.5 s (before they touch, about 1.2-1.4 s), then one
    back to tips 1-2 at 2.4 s."""
    hold = Phase("hold", PhaseKind.HOLD)
    to34 = Phase(
        "to 3-4",
        PhaseKind.TRANSFER,
        start=0.5,
        takers=(2, 3),
        taker_fingers=_frictional(exchange, (2, 3)),
        duration=0.4,
        taker_force=20.0,
    )
    back = Phase(
        "back to 1-2",
        PhaseKind.TRANSFER,
        start=2.4,
        takers=(0, 1),
        taker_fingers=tuple(exchange.fingers[:2]),
        duration=0.4,
        taker_force=20.0,
    )
    return _run(exchange, PhaseSchedule((hold, to34, back)), 3.0)


def test_a_transfer_waits_for_its_takers_and_ramps_from_when_it_starts(late_and_back):
    _, rec = late_and_back
    t, phase = rec["t"], rec["phase"]
    started = t[np.argmax(phase == "to 3-4")]
    joined = max(rec.summary["task_events"][k]["t"] for k in range(2))  # tips 3 and 4 join
    assert started >= joined > 1.0  # it waited for both takers, long after its 0.5 s
    fd = rec["force_desired"]
    window = (t >= started - 0.01) & (t <= started + 0.5)
    jumps = np.abs(np.diff(fd[window][:, :2], axis=0)).max()
    assert jumps < 0.5  # the givers' forces ramp down; no step at the (late) start


def test_a_second_transfer_ramps_its_own_givers(late_and_back):
    ctrl, rec = late_and_back
    t, phase, fd = rec["t"], rec["phase"], rec["force_desired"]
    k = int(np.argmax(phase == "back to 1-2"))
    assert t[k] == pytest.approx(2.4, abs=0.0021)
    # tips 3-4 (now the givers) ramp from their planned forces to zero; no step to their
    # nominal 3 N
    assert fd[k - 1, 2] > 6.0 and fd[k - 1, 3] > 6.0
    assert np.abs(np.diff(fd[k - 2 : k + 250, 2:], axis=0)).max() < 0.5
    assert fd[-1, 2] < 0.5 and fd[-1, 3] < 0.5
    assert ctrl.holders == (0, 1)


def test_schedules_are_checked():
    hold = Phase("hold", PhaseKind.HOLD)
    with pytest.raises(ModelError, match="should start with a HOLD"):
        PhaseSchedule((Phase("go", PhaseKind.RELEASE),))
    with pytest.raises(ModelError, match="RELEASE needs a TRANSFER"):
        PhaseSchedule((hold, Phase("go", PhaseKind.RELEASE)))
    with pytest.raises(ModelError, match="takers"):
        Phase("t", PhaseKind.TRANSFER, start=1.0, duration=1.0)
    with pytest.raises(ModelError, match="unique"):
        PhaseSchedule((hold, hold))
