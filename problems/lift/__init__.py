"""The lift: one planar gripper with three fingers lifts an ellipse by 10 cm and turns it by
45 degrees (a desired object motion, ``v~_od`` of eq. 15) while its frictionless third
fingertip joins the grasp and slides along the surface to a better contact point (its chart
coordinate, a passive joint of the extended finger, as a task).

It differs from the exchange in structure: one gripper, three fingers, an ellipse, a moving
object, no handover, and a task of its own (:mod:`.tasks`) that neither resolver knows.
Modules: :mod:`.schema`, :mod:`.build`, :mod:`.tasks`, :mod:`.controllers`, :mod:`.summary`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from hqp_dex.contact import analyse_grasp
from hqp_dex.problems.lift import summary as _summary
from hqp_dex.problems.lift.build import LiftSystem, build_lift
from hqp_dex.problems.lift.controllers import build_controller
from hqp_dex.problems.lift.schema import LIFT_FILE, SCHEMA
from hqp_dex.scenario import ControllerChoice, ScenarioData, Table, Verdict
from hqp_dex.scenario.grasp import GraspScenario
from hqp_dex.sim.record import RunRecord

__all__ = ["LIFT_FILE", "SCHEMA", "LiftScenario", "LiftSystem"]


@dataclass
class LiftScenario(LiftSystem, GraspScenario):
    """The lift as a :class:`~hqp_dex.scenario.Scenario` (registered as ``lift``)."""

    name: ClassVar[str] = "lift"
    title: ClassVar[str] = (
        "one planar gripper lifts an ellipse and turns it 45 deg while tip 3 slides to a "
        "better contact point"
    )
    schema: ClassVar[Table] = SCHEMA
    default_file: ClassVar[Path] = LIFT_FILE

    @classmethod
    def from_data(cls, data: ScenarioData) -> LiftScenario:
        return build_lift(data, cls)

    def controllers(self) -> Mapping[str, ControllerChoice]:
        T = float(self.data.values["simulation"]["duration"])
        return {
            "projection": ControllerChoice(
                lambda: build_controller(self, "projection"),
                "the paper's analytical law (eqs. 15, 17) and supervisor over the slide task",
                T,
            ),
            "hqp": ControllerChoice(
                lambda: build_controller(self, "hqp"),
                "the hierarchy of QPs every tick: limits, eq. (15), the slide task",
                T,
            ),
        }

    def metrics(self, record: RunRecord) -> dict[str, Any]:
        return _summary.metrics(self, record)

    def verdict(self, record: RunRecord) -> Verdict:
        return _summary.verdict(self, record)

    def figures(self, record: RunRecord, directory: Path) -> list[Path]:
        from hqp_dex.sim.render import save_figures  # matplotlib: only where they are drawn

        extra = [("lift.png", "hqp_dex.problems.lift.figures:plot_lift", (self, record))]
        return save_figures(record, self.robot, self.surface, directory, extra)

    def describe(self) -> str:
        v = self.data.values
        r = self.robot
        lines = [
            f"scenario {self.name!r}: {self.data.get('scenario.description')}",
            f"robot {r.name!r}: {r.nq} active joints ({', '.join(r.joint_names)}), "
            f"fingers {', '.join(r.finger_frames)}, palm {', '.join(r.palm_frames)}",
            f"object: {self.surface!r}, mass {v['object']['mass']:g} kg",
            "fingers (extended fingers, eqs. 4-13):",
        ]
        for i, f in enumerate(self.fingers):
            lines.append(
                f"  tip {i + 1}: {f.contact_type.value:<18} passive joints {f.n_eta}, "
                f"xi {math.degrees(self.grasp.eta[i, 0]):7.2f} deg, "
                f"f_d {self.desired_forces[i]:.1f} N" + ("  (holds)" if i in self.holding else "")
            )
        a = analyse_grasp(self.system, self.grasp)
        lines.append("grasp analysis (section 2.3), all tips in contact:")
        lines += ["  " + ln for ln in a.report().splitlines()]
        lines.append(f"  classification: {a.classification}")
        m, s = v["motion"], v["slide"]
        lines.append(
            f"motion: lift {m['lift'][1] * 100:g} cm and turn {math.degrees(m['rotation']):g} deg "
            f"from {m['start']:g} s to {m['end']:g} s; tip {int(s['finger'])} slides to "
            f"xi = {math.degrees(s['target']):g} deg"
        )
        return "\n".join(lines)
