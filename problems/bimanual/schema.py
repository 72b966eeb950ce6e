"""The schema of the bimanual handover's parameter file, ``problems/bimanual.toml``
(validated on load: an unknown key, a wrong unit or shape, an impossible value is an error
naming the field)."""

from __future__ import annotations

from pathlib import Path

from hqp_dex.control.hqp_stage import TRANSITIONS
from hqp_dex.scenario import Choice, Quantity, Table, Text
from hqp_dex.scenario.grasp import (
    CONTROLLER,
    FINGERS,
    HANDOVER,
    LIMIT_COSTS,
    LIMIT_DAMPERS,
    PADS,
    SUPERVISOR,
    positive,
)

__all__ = ["BIMANUAL_FILE", "SCHEMA"]

BIMANUAL_FILE = Path(__file__).resolve().parent.parent / "bimanual.toml"
"""The shipped parameter file."""

#: The schema of the parameter file ``problems/bimanual.toml``, validated on load.
SCHEMA = Table(
    {
        "scenario": Table(
            {
                "name": Text(),
                "space": Choice(("spatial",), doc="the dual-arm/hand system is spatial"),
                "description": Text(default=""),
            }
        ),
        "robot": Table(
            {
                "rotor_inertia": Quantity("inertia", minimum=0.0, default=0.0),
                "gravity": Quantity("acceleration", shape=(3,)),
                "arm_posture": Quantity("angle", shape=(7,), doc="guess of each arm's joints"),
                "finger_posture": Quantity("angle", shape=(4,), doc="guess of each finger's"),
            }
        ),
        "object": Table(
            {
                "shape": Choice(("uneven_superquadric",)),
                "semi_axes": positive("length", shape=(3,)),
                "exponents": positive(shape=(2,), doc="eps1, eps2 of the superquadric"),
                "modulation": Quantity(
                    shape=(None, 4), default=None, doc="rows (alpha, i, j, l) of m(d)"
                ),
                "mass": positive("mass"),
                "inertia": positive("inertia", shape=(3,), doc="principal moments, object frame"),
                "position": Quantity("length", shape=(3,)),
                "rotation": Quantity("angle", shape=(3,), doc="rotation vector of R_o"),
            }
        ),
        "pads": PADS,
        "fingers": FINGERS,
        "grasp": Table(
            {
                "xi": Quantity("angle", shape=(None, 2), doc="(u, v) of every contact point"),
                "force": Quantity("force", shape=(None,), minimum=0.0),
            }
        ),
        "initial": Table(
            {
                "holding": Quantity(shape=(None,), integer=True, minimum=1),
                "approach_distance": Quantity("length", minimum=0.0),
            }
        ),
        "motion": Table(
            {
                "start": Quantity("time", minimum=0.0),
                "end": positive("time"),
                "translation": Quantity("length", shape=(3,)),
                "axis": Quantity(shape=(3,), doc="axis of the rotation (world)"),
                "angle": Quantity("angle"),
            }
        ),
        "plant": Table(
            {
                "friction": Quantity(shape=(None,), minimum=0.0),
                "torsion_friction": Quantity("length", shape=(None,), minimum=0.0),
                "torsion_stiffness": positive("joint_stiffness"),
                "torsion_damping": Quantity("joint_damping", minimum=0.0),
                "tangential_stiffness": positive("stiffness"),
                "tangential_damping": Quantity("damping", minimum=0.0),
                "sensor_noise": Quantity("force", minimum=0.0),
                "sensor_bias": Quantity("force"),
                "seed": Quantity(integer=True, minimum=0),
            }
        ),
        "controller": CONTROLLER,
        "tasks": Table(
            {
                "residual_fingers": Quantity(shape=(None,), integer=True, minimum=1),
                "force_residual_gain": positive("rate"),
                "moment_residual_gain": positive("rate"),
                "equilibrium_max_rate": positive("angular_rate"),
                "manipulability_threshold": positive(),
                "manipulability_gain": positive("rate"),
                "manipulability_max_rate": positive("angular_rate", default=None),
                "palm_gain": positive("rate"),
                "palm_surface": positive("length", shape=(3,)),
                "safe_joint_range": Quantity("angle", shape=(2,)),
                "mechanical_margin": Quantity("angle", minimum=0.0, default=0.0),
                **LIMIT_COSTS,
            }
        ),
        "supervisor": SUPERVISOR,
        "hqp": Table(
            {
                **LIMIT_DAMPERS,
                "manipulability_margin": Quantity(minimum=0.0),
                "manipulability_damping": Quantity(minimum=0.0, default=0.0),
                "palm_margin": Quantity(minimum=0.0),
                "transition": Choice(TRANSITIONS),
                "solver": Text(default="daqp"),
                "strategy": Choice(("auto", "cascade", "qp"), default="auto"),
            }
        ),
        "handover": Table(HANDOVER),
        "success": Table(
            {
                "position_error": positive("length", doc="object error bound while held"),
                "orientation_error": positive("angle"),
                "residual_ratio": positive(doc="eps_f, eps_m at the transfer / first values"),
                "joint_margin": Quantity("angle", minimum=0.0, doc="plant beyond the safe range"),
            }
        ),
        "simulation": Table({"duration": positive("time"), "step": positive("time")}),
    }
)
