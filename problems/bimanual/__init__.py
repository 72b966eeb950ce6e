"""The paper's bimanual system in 3D (Fig. 1, sections 2-4): a torso, two 7-joint arms and two
three-fingered hands (41 active joints) hand over an uneven superquadric. Hand 1 holds it with
soft fingers and carries it along a 3D path while hand 2's frictionless tips approach, touch and
slide to a unit frictionless equilibrium (eqs. 25-28); hand 2's tips then become soft fingers
and take the load, and hand 1 releases and retreats. Both first stages run it: the paper's law
with its supervisor, and the HQP stage.

Modules: :mod:`.schema`, :mod:`.build`, :mod:`.controllers`, :mod:`.summary`, :mod:`.figures`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from hqp_dex.contact import ExtendedFinger, GraspState, GraspSystem
from hqp_dex.contact.grasp_analysis import analyse_grasp
from hqp_dex.problems.bimanual import summary as _summary
from hqp_dex.problems.bimanual.build import BimanualSystem, build_bimanual
from hqp_dex.problems.bimanual.controllers import (
    PHASES,
    build_controller,
    build_plant,
)
from hqp_dex.problems.bimanual.schema import BIMANUAL_FILE, SCHEMA
from hqp_dex.scenario import ControllerChoice, ScenarioData, Table, Verdict
from hqp_dex.scenario.grasp import GraspScenario
from hqp_dex.sim.plant3d import SpatialPlant
from hqp_dex.sim.record import RunRecord

__all__ = ["BIMANUAL_FILE", "PHASES", "SCHEMA", "BimanualScenario", "BimanualSystem"]


@dataclass
class BimanualScenario(BimanualSystem, GraspScenario):
    """The 3D handover as a :class:`~hqp_dex.scenario.grasp.GraspScenario` (registered as
    ``bimanual``), with the spatial plant."""

    name: ClassVar[str] = "bimanual"
    title: ClassVar[str] = (
        "Fig. 1 in 3D: two arms with three-fingered hands (41 joints) hand over an uneven "
        "object; hand 2's frictionless tips slide to equilibrium, then take it"
    )
    schema: ClassVar[Table] = SCHEMA
    default_file: ClassVar[Path] = BIMANUAL_FILE
    animates: ClassVar[bool] = True

    @classmethod
    def from_data(cls, data: ScenarioData) -> BimanualScenario:
        return build_bimanual(data, cls)

    def controllers(self) -> Mapping[str, ControllerChoice]:
        T = float(self.data.values["simulation"]["duration"])
        return {
            "projection": ControllerChoice(
                lambda: build_controller(self, "projection"),
                "the paper's law (eqs. 15, 17) and supervisor over the residual, manipulability "
                "and palm tasks",
                T,
            ),
            "hqp": ControllerChoice(
                lambda: build_controller(self, "hqp"),
                "the hierarchy of QPs every tick: limits, eq. (15), the same tasks",
                T,
            ),
        }

    def build_plant(self, *, seed: int | None = None) -> SpatialPlant:
        return build_plant(self, seed=seed)

    def derived_channels(self, record: RunRecord) -> dict[str, Any]:
        return _summary.derived_channels(record)

    def metrics(self, record: RunRecord) -> dict[str, Any]:
        return _summary.metrics(self, record)

    def verdict(self, record: RunRecord) -> Verdict:
        return _summary.verdict(self, record)

    def figures(self, record: RunRecord, directory: Path) -> list[Path]:
        from hqp_dex.sim.render import render_figures

        here = "hqp_dex.problems.bimanual.figures"
        generic = "hqp_dex.sim.figures"
        specs = [
            ("snapshots_3d.png", f"{here}:plot_snapshots_3d", (record, self.robot, self.surface)),
            ("pose_errors.png", f"{generic}:plot_pose_errors", (record,)),
            ("forces.png", f"{here}:plot_forces", (record,)),
            ("residuals.png", f"{here}:plot_residuals", (record,)),
        ]
        if "task_names" in record:
            specs.append(("task_stack.png", f"{generic}:plot_task_stack", (record,)))
        return render_figures(specs, directory)

    def animate(self, record: RunRecord, path: Path) -> Path:
        from hqp_dex.problems.bimanual.figures import animate

        return animate(record, self.robot, self.surface, path)

    def phase_grasps(self) -> dict[str, tuple[list[ExtendedFinger], GraspState]]:
        """The fingers in the grasp and their configuration in each phase of the handover
        (at the grasp of ``grasp.xi``): hand 1 alone; hand 2's frictionless tips joined; all
        six soft (the transfer); hand 2 alone (released)."""
        takers = [int(k) - 1 for k in np.asarray(self.data.values["handover"]["takers"])]
        soft = {
            i: ExtendedFinger(f.frame, self.surface, "soft_finger", self.pad, name=f.name)
            for i, f in enumerate(self.fingers)
        }
        N = len(self.fingers)
        phases = {
            "hold (hand 1)": [(i, self.fingers[i]) for i in self.holding],
            "hold (hand 2 joined)": [(i, self.fingers[i]) for i in range(N)],
            "transfer": [(i, self.fingers[i] if i in self.holding else soft[i]) for i in range(N)],
            "released (hand 2)": [(i, soft[i]) for i in takers],
        }
        out = {}
        for name, pairs in phases.items():
            idx = [i for i, _ in pairs]
            g = self.grasp
            out[name] = (
                [f for _, f in pairs],
                GraspState(g.q.copy(), g.eta[idx].copy(), g.delta_l[idx].copy()),
            )
        return out

    def describe(self) -> str:
        v = self.data.values
        r = self.robot
        o = v["object"]
        lines = [
            f"scenario {self.name!r}: {self.data.get('scenario.description')}",
            f"robot {r.name!r}: {r.nq} active joints (torso 3, two arms of 7, six fingers of "
            f"4), fingers {', '.join(r.finger_frames)}, palms {', '.join(r.palm_frames)}",
            f"object: {self.surface!r}, semi-axes {np.round(o['semi_axes'], 3).tolist()} m, "
            f"mass {self.object_mass:g} kg",
            "fingers (extended fingers, eqs. 4-13) at the grasp:",
        ]
        for i, f in enumerate(self.fingers):
            u, w = np.degrees(self.grasp.eta[i, :2])
            lines.append(
                f"  tip {i + 1} ({f.frame}): {f.contact_type.value:<18} passive joints "
                f"{f.n_eta}, xi = ({u:7.2f}, {w:6.2f}) deg, f_d {self.desired_forces[i]:.1f} N"
                + ("  (holds)" if i in self.holding else "")
            )
        lines.append("grasp analysis (section 2.3) of each phase:")
        for name, (fingers, state) in self.phase_grasps().items():
            a = analyse_grasp(GraspSystem(r, fingers), state)
            kinds = ", ".join(f"{f.name} {f.contact_type.value}" for f in fingers)
            lines.append(f"  {name}: {kinds}")
            lines.append(
                f"    active {a.n_active}, passive {a.n_passive}, closure constraints "
                f"{a.n_constraints}, free {a.n_free}; class: {a.classification}"
            )
        m = v["motion"]
        d = np.asarray(m["translation"])
        lines.append(
            f"carry: {np.linalg.norm(d) * 100:.1f} cm and {math.degrees(m['angle']):g} deg from "
            f"{m['start']:g} s to {m['end']:g} s; handover at {v['handover']['start']:g} s "
            f"(transfer {v['handover']['transfer_time']:g} s); "
            f"run {v['simulation']['duration']:g} s"
        )
        return "\n".join(lines)
