"""``hqp-dex codegen``: the exchange's symbolic functions as a C library built with the
system C compiler (make, and CMake where it is installed); its check program reproduces the
Python values of a recorded tick to 1e-12 and fails on a wrong one; bad arguments write
nothing."""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from hqp_dex.cli import main
from hqp_dex.codegen import CHECK_TOLERANCE, read_check_data
from hqp_dex.symbolic import BufferedFunction

# one worker runs this module's tests: its shared runs are simulated once
# (pytest -n 2 --dist loadgroup)
pytestmark = pytest.mark.xdist_group("codegen")

HAVE_CC = shutil.which("make") is not None and shutil.which("cc") is not None
needs_cc = pytest.mark.skipif(not HAVE_CC, reason="no C compiler and make on this machine")
# the tests build without optimisation (a few seconds instead of ~15 s); the values are the
# same to the tolerance, the benchmark (studies/bench_codegen.py) builds with -O2
FAST = "CFLAGS=-O0"


@pytest.fixture(scope="module")
def library() -> Iterator[Path]:
    out = REPO / ".pytest_tmp" / "codegen_library"
    if out.exists():
        shutil.rmtree(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    code = main(["codegen", "exchange", "--out", str(out), "--time", "0.02"])
    assert code == 0
    yield out
    shutil.rmtree(out, ignore_errors=True)


def _largest_deviation(stdout: str) -> float:
    line = [ln for ln in stdout.splitlines() if ln.startswith("largest deviation")][-1]
    return float(line.split()[2])


def test_the_library_has_its_sources_build_files_data_and_readme(library):
    names = {p.name for p in library.iterdir()}
    assert {"exchange.c", "exchange.h", "check.c", "Makefile", "CMakeLists.txt"} <= names
    assert {"README.md", "check_data.txt"} <= names
    readme = (library / "README.md").read_text()
    for fn in ("exchange_grasp_kinematics", "exchange_robot_kinematics", "exchange_project"):
        assert f"### `{fn}`" in readme
        assert f"{fn}(" in (library / "exchange.h").read_text()
    assert "F_checkout" in readme and "| in 0 | `q` | 14 x 1 | rad | dense |" in readme


def test_the_check_data_are_the_python_values_of_the_functions(library, exchange):
    """Parsed back, the inputs give the stored outputs through CasADi's VM (so the C check
    compares with what Python computes)."""
    from hqp_dex.codegen import library_functions

    data = read_check_data(library / "check_data.txt")
    fns = {lf.name: lf.function for lf in library_functions(exchange, "exchange")}
    assert set(fns) <= set(data)
    for name, f in fns.items():
        bf = BufferedFunction(f)
        outs = bf(*[data[name]["in"][f.name_in(i)] for i in range(f.n_in())])
        for i, o in enumerate(outs):
            expected = data[name]["out"][f.name_out(i)]
            np.testing.assert_array_equal(np.asarray(o).reshape(expected.shape), expected)


@needs_cc
def test_make_check_builds_the_libraries_and_matches_python(library):
    proc = subprocess.run(
        ["make", "-C", str(library), FAST, "check"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert _largest_deviation(proc.stdout) <= CHECK_TOLERANCE
    assert (library / "libexchange.a").is_file() and (library / "libexchange.so").is_file()
    for fn in (
        "exchange_grasp_kinematics",
        "exchange_eps_force",
        "exchange_eps_moment",
        "exchange_manipulability_f1",
        "exchange_palm_distance_palm_right",
        "exchange_constraint_cost",
    ):
        assert any(ln.startswith(fn) and ln.endswith("ok") for ln in proc.stdout.splitlines())


@needs_cc
def test_the_check_fails_on_a_wrong_value(library, repo_tmp):
    """One output of the data file moved by 1e-9: the check exits 1 and names it."""
    subprocess.run(
        ["make", "-C", str(library), FAST, "check_exchange"], check=True, capture_output=True
    )
    lines = (library / "check_data.txt").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("out J_tilde "))
    values = lines[k + 1].split()
    values[5] = repr(float(values[5]) + 1e-9)
    lines[k + 1] = " ".join(values)
    bad = repo_tmp / "bad_data.txt"
    bad.write_text("\n".join(lines) + "\n")
    proc = subprocess.run(
        [str(library / "check_exchange"), str(bad)], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 1, proc.stdout
    assert "exchange_grasp_kinematics output J_tilde entry 5" in proc.stdout
    assert 5e-10 < _largest_deviation(proc.stdout) < 2e-9
    # and a file that is no check data is refused (exit 2)
    (repo_tmp / "junk.txt").write_text("not a data file\n")
    proc = subprocess.run(
        [str(library / "check_exchange"), str(repo_tmp / "junk.txt")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "not a check-data file" in proc.stderr


@needs_cc
@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed")
def test_cmake_builds_the_libraries_and_ctest_runs_the_check(library, repo_tmp):
    build = repo_tmp / "build"
    for cmd in (
        ["cmake", "-S", str(library), "-B", str(build), "-DCMAKE_BUILD_TYPE=Debug"],
        ["cmake", "--build", str(build)],
        ["ctest", "--test-dir", str(build), "--output-on-failure"],
    ):
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (build / "libexchange.a").is_file() and (build / "libexchange.so").is_file()


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["--prefix", "1abc"], "--prefix: expected a C identifier"),
        (["--time", "0.0001"], "--time: expected at least one control step"),
        (["--time", "abc"], "expected a number of seconds"),
        (["--controller", "nope"], "unknown controller 'nope'"),
    ],
)
def test_bad_arguments_write_nothing(args, says, repo_tmp, capsys):
    out = repo_tmp / "lib"
    assert main(["codegen", "exchange", "--out", str(out), *args]) == 2
    assert says in capsys.readouterr().err
    assert not out.exists()


def test_an_unknown_scenario_is_refused(repo_tmp, capsys):
    assert main(["codegen", "no_such_scenario", "--out", str(repo_tmp / "lib")]) == 2
    assert "no_such_scenario" in capsys.readouterr().err


def test_a_scenario_without_a_grasp_system_is_refused_naming_what_it_lacks(exchange):
    from hqp_dex.codegen import require_grasp_scene
    from hqp_dex.exceptions import ScenarioError

    class Bare:
        name = "bare"
        robot = exchange.robot

    with pytest.raises(ScenarioError, match="'bare' has no system, surface"):
        require_grasp_scene(Bare())
    require_grasp_scene(exchange)  # the exchange has all three


def test_the_exported_task_and_limit_functions_are_the_python_ones(library, exchange):
    """The check data of the first stage's fused functions (computed through CasADi) against
    the Python evaluation of the tasks and limits (Pinocchio and numpy): manipulability of
    eq. (29), the palm distance of eq. (32) and C_Sigma of eq. (19) with its gradient."""
    from hqp_dex.constraints.cost import CostValue
    from hqp_dex.tasks.manipulability import manipulability

    data = read_check_data(library / "check_data.txt")
    robot = exchange.robot
    ctrl = exchange.controllers()["projection"].build()
    q = data["exchange_manipulability_f1"]["in"]["q"].ravel()
    robot.update(q)
    w, dw = manipulability(robot, "f1", gradient=True)
    out = data["exchange_manipulability_f1"]["out"]
    assert abs(out["w"].item() - w) <= 1e-12
    np.testing.assert_allclose(out["dw"].ravel(), dw, rtol=0, atol=1e-11)
    palm = next(t for t in ctrl.resolver.tasks if t.name == "palm_distance_palm_right")
    d = data["exchange_palm_distance_palm_right"]
    p_o, R_o = d["in"]["p_o"].ravel(), d["in"]["R_o"]
    robot.update(d["in"]["q"].ravel())
    p, _ = robot.frame_pose(palm.palm)
    assert abs(d["out"]["F"].item() - palm.value_at(p, p_o, R_o)) <= 1e-12
    cost = ctrl.resolver.cost
    d = data["exchange_constraint_cost"]
    q = d["in"]["q"].ravel()
    C, grad = cost.value_and_gradient(robot, q)  # the Python costs (no backend chosen)
    assert abs(d["out"]["C"].item() - C) <= 1e-12 * max(1.0, abs(C))
    g = d["out"]["grad"].ravel().copy()
    D, gpsi = d["out"]["dpsi_finger_collision"], d["out"]["grad_psi_finger_collision"].ravel()
    k = next(i for i, lim in enumerate(cost.costs) if lim.name == "finger_collision")
    g += cost.weights[k] * CostValue(0.0, gpsi, D, gpsi).gradient()
    np.testing.assert_allclose(g, grad, rtol=0, atol=1e-11 * max(1.0, np.abs(grad).max()))
