"""The perturbation model: defaults, files, draws reproducible from (seed, sample id), the
plant's scenario of a draw, and every bad model refused with a message that names it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from hqp_dex.study import CATALOGUE, DEFAULT_MODEL, PerturbationError, PerturbationModel


def test_default_model_has_every_factor_of_the_catalogue() -> None:
    m = PerturbationModel.default()
    assert m.names == tuple(f.name for f in CATALOGUE)
    assert set(DEFAULT_MODEL) == set(m.names)
    lo, hi = m.ranges()["sensor_noise"]
    assert (lo, hi) == (0.0, 0.1)
    lo, hi = m.ranges()["object_x"]
    assert lo == pytest.approx(-0.5e-3) and hi == pytest.approx(0.5e-3)
    lo, hi = m.ranges()["object_angle"]
    assert hi == pytest.approx(math.radians(0.2))


def test_a_draw_is_reproducible_from_seed_and_sample_id_alone() -> None:
    m = PerturbationModel.default()
    a, b = m.draw(3, 17), m.draw(3, 17)
    assert a == b
    assert m.draw(3, 18).values != a.values
    assert m.draw(4, 17).values != a.values
    # a factor's value does not depend on the other factors of the model
    alone = PerturbationModel({"object_mass": DEFAULT_MODEL["object_mass"]})
    assert alone.draw(3, 17).values == {"object_mass": a.values["object_mass"]}
    # values inside their ranges; the delay is 0 or 1
    for k in range(50):
        s = m.draw(0, k)
        for name, (lo, hi) in m.ranges().items():
            if name == "sensor_delay":
                assert s.values[name] in (0.0, 1.0)
            else:
                assert lo <= s.values[name] <= hi


def test_sensor_delay_probability_is_respected() -> None:
    m = PerturbationModel({"sensor_delay": {"probability": 0.3}})
    share = np.mean([m.draw(1, k).values["sensor_delay"] for k in range(2000)])
    assert share == pytest.approx(0.3, abs=0.03)


def test_overrides_scale_and_offset_the_nominal_values(exchange) -> None:  # type: ignore[no-untyped-def]
    m = PerturbationModel.default()
    s = m.draw(0, 5)
    v = exchange.data.values
    o = m.overrides(s, v)
    truth = type(exchange).load(None, overrides=o)
    t = truth.data.values
    x = s.values
    assert t["object"]["mass"] == pytest.approx(v["object"]["mass"] * x["object_mass"])
    assert t["pads"]["stiffness"] == pytest.approx(v["pads"]["stiffness"] * x["pad_stiffness"])
    assert t["robot"]["link_length"] == pytest.approx(v["robot"]["link_length"] * x["link_length"])
    np.testing.assert_allclose(t["plant"]["friction"], v["plant"]["friction"] * x["friction"])
    np.testing.assert_allclose(
        t["object"]["position"], v["object"]["position"] + [x["object_x"], x["object_y"]]
    )
    assert t["object"]["angle"] == pytest.approx(v["object"]["angle"] + x["object_angle"])
    assert t["plant"]["sensor_noise"] == pytest.approx(x["sensor_noise"])
    assert t["plant"]["sensor_delay"] == int(x["sensor_delay"])
    # the plant's robot is the perturbed one, the nominal scenario is untouched
    assert exchange.data.values["object"]["mass"] == v["object"]["mass"]
    assert not np.allclose(truth.initial.q, exchange.initial.q)


def test_as_dict_round_trips() -> None:
    m = PerturbationModel.default()
    again = PerturbationModel(m.as_dict())
    a, b = again.ranges(), m.ranges()
    assert a.keys() == b.keys()
    for name in a:
        assert a[name] == pytest.approx(b[name])
    assert again.draw(2, 9) == m.draw(2, 9)


def test_file_overrides_the_defaults_and_no_defaults_keeps_only_the_file(repo_tmp: Path) -> None:
    f = repo_tmp / "m.toml"
    f.write_text('[sensor_noise]\nrange = ["0 N", "0.2 N"]\n[object_mass]\nrange = [1, 1]\n')
    m = PerturbationModel.load(f)
    assert m.ranges()["sensor_noise"] == (0.0, 0.2)
    assert m.ranges()["object_mass"] == (1.0, 1.0)
    assert "friction" in m.names
    only = PerturbationModel.load(f, defaults=False)
    assert only.names == ("sensor_noise", "object_mass")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[sensor_nois]\nrange = [0, 1]\n", "unknown factor; expected one of"),
        ('[sensor_noise]\nrange = ["0.1 N", "0 N"]\n', "expected finite low <= high"),
        ('[sensor_noise]\nrange = ["-0.1 N", "0.1 N"]\n', "a noise std cannot be negative"),
        ("[object_mass]\nrange = [-0.5, 1.5]\n", "a scale cannot be negative"),
        ("[object_mass]\nrange = [0, 1.5]\n", "expected a positive scale"),
        ("[object_mass]\nrange = [1.5]\n", "expected range = [low, high]"),
        ("[object_mass]\nlow = 1.5\n", "expected exactly the key 'range'"),
        ('[object_x]\nrange = ["1 kg", "2 kg"]\n', "expected values with a unit such as 'm'"),
        ("[object_x]\nrange = [0.1, 0.2]\n", "bare value"),
        ("[sensor_delay]\nprobability = 1.5\n", "expected a probability in [0, 1]"),
        ("[sensor_delay]\nrange = [0, 1]\n", "expected exactly the key 'probability'"),
        ("sensor_noise = 0.1\n", "should be a table"),
        ("[sensor_noise\n", "invalid TOML"),
    ],
)
def test_bad_models_are_refused_naming_the_factor(repo_tmp: Path, text: str, message: str) -> None:
    f = repo_tmp / "bad.toml"
    f.write_text(text)
    with pytest.raises(PerturbationError) as info:
        PerturbationModel.load(f)
    assert message in str(info.value)
    assert "bad.toml" in str(info.value)


def test_missing_file_is_named(repo_tmp: Path) -> None:
    with pytest.raises(PerturbationError, match="no such file"):
        PerturbationModel.load(repo_tmp / "nope.toml")
