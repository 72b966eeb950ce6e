"""Faults and what the loop does about them: the sensors' delay, a non-finite reading held
over, a resolver failure answered by eq. (15) alone, a non-finite torque never applied, and
every fault kind of a study injected, recorded as an event and survived without an error."""

from __future__ import annotations

import numpy as np
import pytest

from hqp_dex.exceptions import ModelError, SolverError, UnknownNameError
from hqp_dex.problems.exchange import build_controller
from hqp_dex.scenario import run_scenario
from hqp_dex.sim.contact import ForceSensor
from hqp_dex.sim.runner import RunSettings, run_closed_loop
from hqp_dex.study import FAULT_KINDS, Fault, FaultInjector, PerturbationModel, StudySpec
from hqp_dex.study.sample import run_sample


def test_a_delayed_sensor_reads_the_force_of_the_step_before(exchange) -> None:  # type: ignore[no-untyped-def]
    late = type(exchange).load(None, overrides={"plant.sensor_delay": 1})
    p0, p1 = exchange.build_plant(), late.build_plant()
    np.testing.assert_array_equal(p0.measure_normal_forces(), p1.measure_normal_forces())
    tau = np.full(p0.nq, 0.5)  # pushes the fingers: the forces change every step
    before = []
    for _ in range(5):
        before.append(p0.measure_normal_forces())
        p0.step(tau, 2e-3)
        p1.step(tau, 2e-3)
        np.testing.assert_array_equal(p1.measure_normal_forces(), before[-1])
    assert not np.array_equal(before[0], before[-1])


@pytest.mark.parametrize("delay", [-1, 1.5, True])
def test_a_bad_delay_is_refused(delay: object) -> None:
    with pytest.raises(ModelError, match="delay should be a non-negative integer"):
        ForceSensor(delay=delay)  # type: ignore[arg-type]


def test_a_non_finite_reading_is_replaced_by_the_last_valid_one(exchange) -> None:  # type: ignore[no-untyped-def]
    plant = exchange.build_plant()
    a, b = build_controller(exchange), build_controller(exchange)
    q, v, dt = plant.q.copy(), plant.v.copy(), exchange.step
    f1 = plant.measure_normal_forces()
    a.tick(q, v, f1, dt)
    b.tick(q, v, f1, dt)
    f2 = f1 + 0.3
    bad, held = f2.copy(), f2.copy()
    bad[0], held[0] = np.nan, f1[0]
    tau_a, _ = a.tick(q, v, bad, dt)
    tau_b, _ = b.tick(q, v, held, dt)
    np.testing.assert_array_equal(tau_a, tau_b)
    assert np.isfinite(tau_a).all()
    faults = [e for e in a.events if e.kind == "fault"]
    assert len(faults) == 1 and "f1" in faults[0].reason
    assert not [e for e in b.events if e.kind == "fault"]


@pytest.mark.parametrize("resolver", ["projection", "hqp"])
def test_a_resolver_failure_falls_back_on_eq_15(exchange, resolver: str) -> None:  # type: ignore[no-untyped-def]
    plant = exchange.build_plant()
    ctrl = build_controller(exchange, resolver=resolver)
    # eq. (15) alone, and no inertial feedforward of the command's step on that tick
    no_ff = type(exchange).load(None, overrides={"controller.acceleration_feedforward": False})
    main = build_controller(no_ff, secondary=False, handover=False)

    def fail(*args: object, **kwargs: object) -> None:
        raise SolverError("test", "injected")

    ctrl.resolver.step = fail  # type: ignore[method-assign,union-attr]
    q, v, f = plant.q.copy(), plant.v.copy(), plant.measure_normal_forces()
    tau, info = ctrl.tick(q, v, f, exchange.step)
    tau_m, info_m = main.tick(q, v, f, exchange.step)
    assert info.resolver is None
    np.testing.assert_allclose(info.qtilde_dot, info_m.qtilde_dot, atol=1e-12)
    np.testing.assert_allclose(tau, tau_m, atol=1e-9)
    ev = [e for e in ctrl.events if e.kind == "failure"]
    assert len(ev) == 1 and "eq. (15) command used" in ev[0].reason


class _NaNAfter:
    """A controller whose torques become NaN from tick ``k``."""

    def __init__(self, ctrl, k: int) -> None:  # type: ignore[no-untyped-def]
        self.ctrl, self.k, self.n = ctrl, k, 0

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self.ctrl, name)

    def tick(self, *args):  # type: ignore[no-untyped-def]
        tau, info = self.ctrl.tick(*args)
        self.n += 1
        if self.n > self.k:
            tau = tau.copy()
            tau[2] = np.nan
        return tau, info


def test_a_non_finite_torque_is_never_applied(exchange) -> None:  # type: ignore[no-untyped-def]
    plant = exchange.build_plant()
    applied: list[np.ndarray] = []
    step = plant.step

    def spy(tau: np.ndarray, dt: float) -> None:
        applied.append(np.array(tau))
        step(tau, dt)

    plant.step = spy  # type: ignore[method-assign]
    ctrl = _NaNAfter(build_controller(exchange), 4)
    rec = run_closed_loop(plant, ctrl, RunSettings(0.1, exchange.step, progress=False))  # type: ignore[arg-type]
    assert len(applied) == 4 and all(np.isfinite(t).all() for t in applied)
    assert rec["t"].size == 4
    assert "non-finite torques (joints 2)" in rec.summary["stopped"]
    assert rec.summary["partial"] is False


def test_a_run_stopped_safely_fails_its_verdict(exchange, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    import hqp_dex.problems.exchange as ex

    real = ex.build_controller

    def nan_controller(*args, **kwargs):  # type: ignore[no-untyped-def]
        return _NaNAfter(real(*args, **kwargs), 3)

    monkeypatch.setattr(ex, "build_controller", nan_controller)
    rec = run_scenario(exchange, controller="projection", duration=0.1, progress=False)
    assert rec.summary["success"] is False
    assert any("the run stopped safely: non-finite torques" in f for f in rec.summary["failures"])


def test_an_unknown_fault_is_refused() -> None:
    with pytest.raises(UnknownNameError):
        FaultInjector(Fault("sensor_melts", 0.1, 0))


@pytest.mark.parametrize("kind", ["sensor_nan", "solver_failure", "sensor_zero", "bias_step"])
def test_an_injected_fault_is_an_event_and_the_torques_stay_finite(exchange, kind: str) -> None:  # type: ignore[no-untyped-def]
    injector = FaultInjector(Fault(kind, 0.05, 0))
    plant = exchange.build_plant()

    def prepare(ctrl) -> None:  # type: ignore[no-untyped-def]
        injector.attach(plant, ctrl)

    rec = run_scenario(
        exchange, controller="hqp", duration=0.12, progress=False, prepare=prepare, plant=plant
    )
    assert injector.fired
    assert rec["t"].size == 60 and rec.summary["stopped"] is None
    assert np.isfinite(rec["tau"]).all()
    kinds = list(rec["event_kind"])
    assert "fault" in kinds
    t_fault = rec["event_t"][kinds.index("fault")]
    assert t_fault == pytest.approx(0.05, abs=1e-9)
    if kind == "sensor_nan":  # the controller reported the reading it did not use
        assert any("non-finite reading of f1" in r for r in rec["event_reason"])
    if kind == "solver_failure":
        assert any("eq. (15) command used" in r for r in rec["event_reason"])
    if kind == "bias_step":
        k = round(0.05 / exchange.step)
        np.testing.assert_allclose(
            rec["force_normal"][k + 2, 0] - rec["force_true"][k + 2, 0], 0.5, atol=1e-9
        )


def test_every_fault_kind_runs_in_a_study_sample() -> None:
    spec = StudySpec(
        "exchange",
        controllers=("projection",),
        runs=len(FAULT_KINDS),
        model=PerturbationModel({}).as_dict(),
        faults=True,
        duration=0.2,
    )
    seen = []
    for k in range(len(FAULT_KINDS)):
        row = run_sample(spec.as_dict(), "projection", k)
        assert row["error"] is None, row["error"]
        assert row["fault_kind"] == FAULT_KINDS[k]
        assert 0.1 <= row["fault_t"] <= 0.18
        assert row["fault_fired"], row
        seen.append(row["fault_kind"])
    assert seen == list(FAULT_KINDS)
