"""A surface the model misplaces: the plant's object is 10 % heavier than the controller's
model, so the object held by tips 1-2 sits lower than the model puts it and the takers touch
it elsewhere. With the registration of the contact at the join (``register_contacts``) both
takers join and keep their contacts; without it, the closure of eq. (15) pulls a taker off
the surface it found."""

from __future__ import annotations

from hqp_dex.problems.exchange import build_controller, load_exchange
from hqp_dex.sim.runner import RunSettings, run_closed_loop

HEAVIER = {"object.mass": "1.1 kg"}


def _run(controller_overrides: dict[str, object], duration: float = 2.2):  # type: ignore[no-untyped-def]
    nominal = load_exchange(overrides=controller_overrides)
    truth = load_exchange(overrides={**controller_overrides, **HEAVIER})
    ctrl = build_controller(nominal)
    rec = run_closed_loop(
        truth.build_plant(), ctrl, RunSettings(duration, nominal.step, progress=False)
    )
    return ctrl, rec


def test_takers_keep_the_surface_they_found() -> None:
    ctrl, rec = _run({})
    assert ctrl.config.register_contacts
    grasp, contact = rec["in_grasp"], rec["in_contact"]
    assert grasp[-1, 2] and grasp[-1, 3]
    assert not (grasp & ~contact).any()  # no contact lost once joined


def test_without_registration_a_taker_is_pulled_off() -> None:
    _, rec = _run({"controller.register_contacts": False})
    grasp, contact = rec["in_grasp"], rec["in_contact"]
    assert (grasp & ~contact)[:, 2:].any()
