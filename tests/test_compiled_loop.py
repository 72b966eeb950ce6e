"""The compiled loop: the fused plant step and second stage against their Python references,
the backends (cache, corrupt cache, compiler failure, no compiler) and the parity of runs.

The Python step (Pinocchio and numpy) and :meth:`ParallelForcePosition.torques` with Pinocchio
are the references; the fused functions must reproduce them to rounding at every step, and
runs with the ``c`` and ``vm`` backends must agree to 1e-9 (both evaluate the same
expressions). ``tests/test_exchange_pinned.py`` checks the default (``c``) runs against the
trajectories pinned with the Python plant.
"""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from test_exchange_pinned import CHANNELS as PINNED_CHANNELS

from hqp_dex.cli import main
from hqp_dex.codegen.backend import compiled, find_compiler, resolve_backend
from hqp_dex.exceptions import CompileError, ModelError, NonFiniteError, UnknownNameError
from hqp_dex.sim.plant import Plant

# the parity runs compare with the exchange's shared runs (conftest.exchange_runs)
pytestmark = [
    pytest.mark.xdist_group("exchange_runs"),
    pytest.mark.skipif(find_compiler() is None, reason="no C compiler"),
]

#: Per-step agreement of the fused step with the Python step, relative to each quantity's
#: scale (states of order 1, forces of tens of newtons through 5e4 N/m pads).
STEP_TOL = 1e-10
#: Agreement of whole runs between the c and vm backends (the issue's bound).
PARITY_TOL = 1e-9


def _compare(fused: Plant, ref: Plant) -> float:
    """Largest relative deviation of state, anchors and contact record."""
    cf, cr = fused.contacts(), ref.contacts()
    worst = 0.0
    for a, b in (
        (fused._s, ref._s),
        (cf.force_normal, cr.force_normal),
        (cf.force_tangential, cr.force_tangential),
        (cf.points, cr.points),
        (cf.normals, cr.normals),
        (cf.delta_l, cr.delta_l),
    ):
        worst = max(worst, float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b)))))
    assert np.array_equal(cf.in_contact, cr.in_contact)
    assert np.array_equal(cf.slipping, cr.slipping)
    return worst


@pytest.mark.parametrize("backend", ["vm", "c"])
def test_fused_step_is_the_python_step(exchange, backend):
    """From the initial grasp (tips 1 and 2 hold the object, anchored) under random torques
    strong enough to make them slip: each step of the fused function equals the Python
    step's, contacts, friction anchors and slip flags included."""
    rng = np.random.default_rng(7)
    ref = exchange.build_plant()
    fused = exchange.build_plant()
    fused.use_backend(backend)
    assert fused.backend == backend
    g = exchange.robot.gravity(ref.q)
    slipped = touched = 0
    worst = 0.0
    for _ in range(120):
        tau = g + rng.normal(scale=15.0, size=ref.nq)
        fused._s[:] = ref._s  # the same state before each step
        ref.step(tau, exchange.step)
        fused.step(tau, exchange.step)
        worst = max(worst, _compare(fused, ref))
        slipped += int(ref.contacts().slipping.any())
        touched += int(ref.contacts().in_contact.sum())
    assert fused.fallback_steps == 0
    assert slipped > 0 and touched > 0, "the steps did not exercise contact and slip"
    assert worst <= STEP_TOL, f"largest relative deviation {worst:.2e}"


def test_unconverged_closest_point_falls_back_to_the_python_step(exchange):
    """A warm start far from the closest point: the fused step reports its residual and the
    Python path (with its robust search) redoes the step, so the result is the reference's."""
    ref = exchange.build_plant()
    fused = exchange.build_plant()
    fused.use_backend("vm")
    tau = exchange.robot.gravity(ref.q)
    for p in (ref, fused):
        p._xi[0] += 2.5  # the warm start of tip 1 on the far side of the object
    ref.step(tau, exchange.step)
    fused.step(tau, exchange.step)
    assert fused.fallback_steps == 1
    assert _compare(fused, ref) <= STEP_TOL


def test_bad_torques_and_a_diverging_state_are_errors(exchange):
    plant = exchange.build_plant()
    plant.use_backend("vm")
    bad = np.zeros(plant.nq)
    bad[3] = np.nan
    before = plant._s.copy()
    cs = plant.contacts()
    record = [cs.force_normal.copy(), cs.in_contact.copy(), cs.points.copy(), cs.delta_l.copy()]
    for tau, error, match in (
        (bad, NonFiniteError, "tau"),
        (np.full(plant.nq, 1e300), ModelError, "non-finite"),
    ):
        with pytest.raises(error, match=match):
            plant.step(tau, exchange.step)
        assert np.array_equal(plant._s, before), "a refused step changed the state"
        cs = plant.contacts()  # the record of the unchanged state, not the refused step's
        np.testing.assert_allclose(cs.force_normal, record[0], rtol=0, atol=1e-9)
        assert np.array_equal(cs.in_contact, record[1])
        np.testing.assert_allclose(cs.points, record[2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(cs.delta_l, record[3], rtol=0, atol=1e-12)
    # the plant is not stuck, and a list of torques takes the fused path
    plant.step(list(exchange.robot.gravity(plant.q)), exchange.step)
    assert plant.fallback_steps == 0 and np.isfinite(plant._s).all()
    with pytest.raises(UnknownNameError, match="plant backend"):
        plant.use_backend("fortran")


def test_replaced_tips_take_effect_with_the_fused_step(exchange):
    """A friction fault replaces ``plant.tips``: the fused step's parameters follow."""
    import dataclasses

    ref, fused = exchange.build_plant(), exchange.build_plant()
    fused.use_backend("vm")
    for p in (ref, fused):
        p.tips = tuple(dataclasses.replace(t, friction=0.05) for t in p.tips)
    tau = exchange.robot.gravity(ref.q) + 3.0
    slipped = False
    for _ in range(20):
        ref.step(tau, exchange.step)
        fused.step(tau, exchange.step)
        slipped |= bool(ref.contacts().slipping.any())
        assert _compare(fused, ref) <= STEP_TOL
    assert slipped, "the low friction did not make a tip slip"
    with pytest.raises(ModelError, match="frames"):
        fused.tips = fused.tips[:1]


def test_use_backend_keeps_the_state(exchange):
    plant = exchange.build_plant()
    before = plant._s.copy()
    cs = plant.contacts()
    kept = {k: np.array(getattr(cs, k)) for k in cs.__dataclass_fields__}
    for backend in ("vm", "python", "vm"):
        plant.use_backend(backend)
        assert np.array_equal(plant._s, before) and plant.backend == backend
        for k, v in kept.items():
            assert np.array_equal(getattr(plant.contacts(), k), v), (backend, k)


@pytest.mark.parametrize("controller", ["projection", "hqp"])
def test_fused_second_stage_is_eq16_with_pinocchio(exchange, controller):
    """Eq. (16) and the joint PD as one fused function against the Pinocchio evaluation, on
    random inputs, with and without the optional terms (velocity and inertial feedforward,
    integral projector, planned tangential forces)."""
    rng = np.random.default_rng(3)
    sec = exchange.controllers()[controller].build().second
    fused = type(sec)(sec.robot, sec.tips, sec.gains)
    fused.use_backend("c")
    n, N = sec.robot.nq, len(sec.tips)
    for trial in range(6):
        args = {
            "q": rng.uniform(-1.5, 1.5, n),
            "q_dot": rng.normal(size=n),
            "q_d": rng.uniform(-1.5, 1.5, n),
            "f_measured": rng.uniform(0.0, 3.0, N),
            "f_desired": rng.uniform(0.0, 3.0, N),
            "normals": rng.normal(size=(N, 2)),
            "force_controlled": rng.random(N) > 0.4,
            "dt": 0.002,
        }
        if trial % 2:
            args |= {
                "integral_projector": rng.normal(size=(N, N)),
                "tangential_desired": rng.normal(size=N),
                "q_dot_d": rng.normal(size=n),
                "q_ddot_d": rng.normal(size=n),
            }
        start = rng.normal(size=N)
        sec.integral[:] = fused.integral[:] = start
        want = sec.torques(**args)
        got = fused.torques(**args)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
        np.testing.assert_allclose(fused.integral, sec.integral, rtol=0, atol=1e-14)


# ---------------------------------------------------------------------- backends


def test_default_backend_and_its_fallback(monkeypatch):
    assert resolve_backend(None) == ("c", None)
    assert resolve_backend("vm") == ("vm", None)
    monkeypatch.setenv("CC", "/nonexistent/cc")
    backend, notice = resolve_backend(None)
    assert backend == "vm" and notice is not None and "no C compiler" in notice
    with pytest.raises(CompileError, match="no C compiler"):
        resolve_backend("c")
    with pytest.raises(UnknownNameError, match="backend"):
        resolve_backend("cuda")


def _square() -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function("hqp_dex_test_square", [x], [x * x])


def test_compiled_function_is_cached_and_a_corrupt_library_rebuilt(repo_tmp):
    f = _square()
    g = compiled(f, cache=repo_tmp / "a")
    (lib,) = (repo_tmp / "a").glob("hqp_dex_test_square-*.so")
    assert np.array_equal(np.asarray(g([1.0, 2.0, 3.0])).ravel(), [1.0, 4.0, 9.0])
    stamp = lib.stat().st_mtime_ns
    compiled(f, cache=repo_tmp / "a")
    assert lib.stat().st_mtime_ns == stamp, "a cached library was rebuilt"
    # a corrupt file under the same key (in another folder: the loaded library of this
    # process must not be overwritten in place) is rebuilt
    (repo_tmp / "b").mkdir()
    corrupt = repo_tmp / "b" / lib.name
    corrupt.write_bytes(b"not a shared library")
    g = compiled(f, cache=repo_tmp / "b")
    assert np.array_equal(np.asarray(g([2.0, 0.0, -1.0])).ravel(), [4.0, 0.0, 1.0])
    assert corrupt.stat().st_size > 1000
    # other flags are another key, next to the first
    compiled(f, cache=repo_tmp / "a", flags=("-O1", "-fPIC", "-shared"))
    assert len(list((repo_tmp / "a").glob("hqp_dex_test_square-*.so"))) == 2


def test_compiler_failure_names_the_function(repo_tmp, monkeypatch):
    broken = repo_tmp / "broken-cc"
    broken.write_text("#!/bin/sh\necho 'fatal: this compiler is broken' >&2\nexit 1\n")
    broken.chmod(broken.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CC", str(broken))
    with pytest.raises(CompileError, match="hqp_dex_test_square") as info:
        compiled(_square(), cache=repo_tmp / "cache")
    assert "this compiler is broken" in str(info.value)
    assert not list((repo_tmp / "cache").glob("*.so"))


# ---------------------------------------------------------------------- parity of runs


PARITY_CHANNELS = (*PINNED_CHANNELS, "tau", "in_contact", "in_grasp", "slipping")


@pytest.mark.parametrize("controller", ["projection", "hqp"])
def test_c_and_vm_runs_agree(exchange, exchange_runs, controller):
    """The whole run with the vm backend equals the shared c-backend run to 1e-9 of each
    channel's scale (every phase: approach, contacts, sliding, handover, release)."""
    from hqp_dex.scenario import run_scenario

    full = exchange_runs[controller]
    assert full.summary["backend"] == "c" and full.summary["controller_backend"] == "c"
    vm = run_scenario(exchange, controller=controller, progress=False, backend="vm")
    assert vm.summary["backend"] == "vm"
    assert vm["t"].size == full["t"].size
    assert vm.summary["success"] and full.summary["success"]
    n = vm["t"].size
    for ch in PARITY_CHANNELS:
        a, b = vm[ch].astype(float), full[ch][:n].astype(float)
        err = float(np.max(np.abs(a - b))) / max(1.0, float(np.max(np.abs(b))))
        assert err <= PARITY_TOL, f"{controller} {ch}: {err:.2e}"


def test_run_without_a_compiler_falls_back_to_vm(exchange_runs, repo_tmp, monkeypatch, capsys):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    out = repo_tmp / "run"
    argv = ["run", "exchange", "--out", str(out), "--duration", "0.3", "--no-progress"]
    main([*argv, "--no-figures"])
    captured = capsys.readouterr()
    assert "no C compiler found" in captured.err and "'vm' backend" in captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["backend"] == "vm" and summary["controller_backend"] == "vm"
    run = np.load(out / "run.npz")
    ref = exchange_runs["projection"]
    n = run["t"].size
    for ch in ("q", "object_pose", "force_true", "tau"):
        scale = max(1.0, float(np.max(np.abs(ref[ch][:n]))))
        assert float(np.max(np.abs(run[ch] - ref[ch][:n]))) <= PARITY_TOL * scale, ch
    assert main([*argv, "--backend", "c"]) == 2  # asked for explicitly: an error
    assert "--backend" in capsys.readouterr().err


def test_unknown_backend_is_an_argument_error(capsys):
    assert main(["run", "exchange", "--backend", "gpu", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--backend" in err and "'gpu'" in err and "vm" in err


def test_the_cache_of_the_test_session_is_inside_the_repository():
    cache = Path(os.environ["HQP_DEX_CACHE"])
    assert Path(__file__).resolve().parents[1] in cache.resolve().parents


def test_fused_closure_is_the_per_finger_evaluation(exchange, rng):
    """``GraspSystem.evaluate`` with the fused closure function equals the per-finger
    evaluation (a grasp of all four fingers at perturbed references)."""
    from hqp_dex.contact.grasp_system import GraspState, GraspSystem

    system = exchange.system
    fused = GraspSystem(system.robot, system.fingers)
    fused.use_backend("vm")
    for _ in range(5):
        q = exchange.initial.q + rng.normal(scale=0.05, size=system.nq)
        eta = exchange.initial.eta + rng.normal(scale=0.05, size=exchange.initial.eta.shape)
        state = GraspState(q, eta, exchange.initial.delta_l.copy())
        want = system.evaluate(state).copy()
        got = fused.evaluate(state)
        for name in want.__dataclass_fields__:
            np.testing.assert_allclose(
                getattr(got, name), getattr(want, name), rtol=0, atol=1e-12, err_msg=name
            )
    with pytest.raises(UnknownNameError, match="backend"):
        fused.use_backend("gpu")


@pytest.mark.parametrize("backend", ["vm", "c"])
def test_fused_manipulability_is_eq29_and_its_gradient(exchange, rng, backend):
    """``w`` and ``dw/dq`` of the fused function against :func:`manipulability` (the
    kinematic-Hessian formula) and against central differences of ``w``."""
    from hqp_dex.tasks.manipulability import FusedManipulability, manipulability

    robot = exchange.robot
    for frame in robot.finger_frames:
        fused = FusedManipulability(robot, frame, backend)
        for _ in range(4):
            q = rng.uniform(-1.5, 1.5, robot.nq)
            robot.update(q, hessians=True)
            w, dw = fused()
            w_ref, dw_ref = manipulability(robot, frame, gradient=True)
            assert abs(w - w_ref) <= 1e-12 * max(1.0, w_ref)
            assert dw_ref is not None
            np.testing.assert_allclose(dw, dw_ref, rtol=0, atol=1e-11 * max(1.0, w_ref))
            h = 1e-6
            fd = np.zeros(robot.nq)
            for k in range(robot.nq):
                e = np.zeros(robot.nq)
                e[k] = h
                robot.update(q + e)
                wp = fused()[0]
                robot.update(q - e)
                fd[k] = (wp - fused()[0]) / (2 * h)
            np.testing.assert_allclose(dw, fd, rtol=0, atol=1e-6 * max(1.0, w_ref))


def _limit_set(robot):
    from hqp_dex.constraints import FingerCollision, JointLimits
    from hqp_dex.constraints.cost import CostValue, Limit
    from hqp_dex.rows import LimitRows

    class Quadratic(Limit):  # no cost_expression: evaluated in Python beside the fused ones
        def evaluate(self, robot, q):
            return CostValue(float(q @ q), q.copy(), np.eye(q.size), 2.0 * q)

        def rows(self, ctx, period):
            return LimitRows()

    return [
        JointLimits(-0.6, np.linspace(0.3, 0.9, robot.nq), weight=2.0),
        JointLimits(-0.2, 0.2, joints=[0, 3], k_j=3.0, delta=1.5, name="narrow"),
        FingerCollision(robot.finger_frames, d_s=1.0, k=0.7, weight=0.5),
        Quadratic("quadratic", weight=0.1),
    ]


@pytest.mark.parametrize("backend", ["vm", "c"])
def test_fused_cost_sum_is_eqs_18_19(exchange, rng, backend):
    """``C_Sigma`` and its gradient from one fused function (joint limits of eq. 33 with
    per-joint and narrowed ranges, finger distances of eqs. 34-35 with a ``d_s`` that puts most
    couples within it, and a Python-only limit summed in) against the per-limit Python
    evaluation; the joint-limit gradient also against central differences."""
    from hqp_dex.constraints.cost import WeightedCostSum
    from hqp_dex.exceptions import ShapeError
    from hqp_dex.robots.robot import RobotModel

    robot = exchange.robot
    limits = _limit_set(robot)
    ref, fused = WeightedCostSum(limits), WeightedCostSum(limits)
    fused.use_backend(robot, backend)
    other = RobotModel(robot.model, robot.space, robot.finger_frames, robot.palm_frames)
    near = beyond = 0
    for _ in range(40):
        q = rng.uniform(-1.2, 1.2, robot.nq)
        c_ref, g_ref = ref.value_and_gradient(robot, q)
        c, g = fused.value_and_gradient(other, q)  # another robot of the same model
        assert abs(c - c_ref) <= 1e-12 * max(1.0, abs(c_ref))
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-11 * max(1.0, np.abs(g_ref).max()))
        assert fused.value(other, q) == pytest.approx(c, rel=1e-15, abs=1e-15)
        robot.update(q)
        near += limits[2].evaluate(robot, q).psi.size > 0
        beyond += limits[0].evaluate(robot, q).C != 0.0
    q = np.full(robot.nq, 0.1)  # inside every safe range: no joint-limit cost
    c0 = WeightedCostSum(limits[:2])
    c0.use_backend(robot, backend)
    C_in, g_in = c0.value_and_gradient(robot, q)
    assert C_in == 0.0 and not g_in.any()
    assert near >= 10 and beyond >= 20  # both branches of eqs. (33)-(35) exercised
    # joint limits (psi = q): the gradient is the derivative of the cost
    jl = WeightedCostSum(limits[:2])
    jl.use_backend(robot, backend)
    q = rng.uniform(-1.2, 1.2, robot.nq)
    _, g = jl.value_and_gradient(robot, q)
    h = 1e-7
    fd = [
        (jl.value(robot, q + h * e) - jl.value(robot, q - h * e)) / (2 * h)
        for e in np.eye(robot.nq)
    ]
    np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-6)
    with pytest.raises(ShapeError, match="q"):
        fused.value_and_gradient(robot, np.zeros(robot.nq + 1))
    with pytest.raises(UnknownNameError, match="backend"):
        fused.use_backend(robot, "gpu")
    fused.use_backend(robot, "python")
    assert fused.value_and_gradient(robot, q)[0] == ref.value_and_gradient(robot, q)[0]


@pytest.mark.parametrize("backend", ["vm", "c"])
def test_fused_finger_distances_are_the_hqp_rows(exchange, rng, backend):
    """The damper rows of :meth:`FingerCollision.rows` and the distances of
    :meth:`FingerCollision.distance_rows` from the fused function equal Pinocchio's."""
    from hqp_dex.constraints import FingerCollision
    from hqp_dex.tasks.task import TaskContext

    robot = exchange.robot
    ref = FingerCollision(robot.finger_frames, d_s=0.8, margin=0.3)
    fused = FingerCollision(robot.finger_frames, d_s=0.8, margin=0.3)
    fused.use_backend(robot, backend)
    rows_seen = 0
    for _ in range(30):
        q = rng.uniform(-1.2, 1.2, robot.nq)
        robot.update(q)
        ctx = TaskContext.build(
            robot, q, exchange.initial.eta, exchange.system.fingers, (), np.zeros(2), np.eye(2)
        )
        a, b = fused.rows(ctx, 0.002), ref.rows(ctx, 0.002)
        assert a.cost == pytest.approx(b.cost, rel=1e-12, abs=1e-12)
        if b.rows is None:
            assert a.rows is None
            continue
        rows_seen += 1
        assert a.rows is not None and a.rows.keys == b.rows.keys
        np.testing.assert_allclose(a.rows.C, b.rows.C, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.rows.lower, b.rows.lower, rtol=1e-12, atol=1e-9)
        for within in (0.6, 0.8):
            da, Da = fused.distance_rows(robot, within, inclusive=True)
            db, Db = ref.distance_rows(robot, within, inclusive=True)
            np.testing.assert_allclose(da, db, rtol=0, atol=1e-13)
            np.testing.assert_allclose(Da, Db, rtol=0, atol=1e-12)
    assert rows_seen >= 10


@pytest.mark.parametrize("backend", ["vm", "c"])
def test_fused_palm_distance_is_eq32(exchange, rng, backend):
    """``F`` and ``dF/dq~`` of the fused palm distance equal the Pinocchio evaluation at
    perturbed references and object poses, inside and outside ``S``: the value, the
    Jacobian of eq. (32) and the hard row of the HQP stage."""
    from hqp_dex.tasks import PalmDistance
    from hqp_dex.tasks.task import TaskContext

    robot = exchange.robot
    ref = PalmDistance("palm_right", (0.9, 0.6))
    fused = PalmDistance("palm_right", (0.9, 0.6))
    fused.use_backend(robot, backend)
    inside = 0
    for _ in range(20):
        q = exchange.grasp.q + rng.normal(scale=0.3, size=robot.nq)
        robot.update(q)
        phi = rng.uniform(-1.0, 1.0)
        R_o = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
        p_o = robot.frame_pose("palm_right")[0] + rng.normal(scale=0.6, size=2)
        ctx = TaskContext.build(
            robot, q, exchange.grasp.eta, exchange.fingers, (0, 1, 2, 3), p_o, R_o
        )
        a, b = fused.compute(ctx), ref.compute(ctx)
        np.testing.assert_allclose(a.sigma, b.sigma, rtol=0, atol=1e-12)
        np.testing.assert_allclose(a.J, b.J, rtol=0, atol=1e-12)
        Fa, ra = fused.implicit_row(ctx)
        Fb, rb = ref.implicit_row(ctx)
        assert Fa == pytest.approx(Fb, abs=1e-12)
        np.testing.assert_allclose(ra, rb, rtol=0, atol=1e-12)
        ha, hb = fused.rows(ctx, 0.002), ref.rows(ctx, 0.002)
        assert (ha.inequality is None) == (hb.inequality is None)
        if hb.inequality is not None:
            np.testing.assert_allclose(ha.inequality.C, hb.inequality.C, rtol=0, atol=1e-12)
            np.testing.assert_allclose(ha.inequality.upper, hb.inequality.upper, atol=1e-9)
        inside += b.sigma[0] > 0
    assert 3 <= inside <= 17  # both sides of S exercised
    with pytest.raises(ModelError, match="semi-axes"):
        PalmDistance("palm_right", (0.9, 0.6, 0.5)).use_backend(robot, backend)
