"""The text of ``hqp-dex describe exchange``: the joints with their limits, the fingers with
their contact types and passive joints, the soft pads, the grasp configuration, the
degree-of-freedom counts of section 2.3 and the grasp classification, the parameters with
their sources."""

from __future__ import annotations

import math

from hqp_dex.contact import analyse_grasp
from hqp_dex.problems.exchange.build import ExchangeSystem, safe_joint_ranges

__all__ = ["describe"]


def describe(sc: ExchangeSystem, name: str) -> str:
    """The text printed by ``hqp-dex describe exchange``."""
    data = sc.data
    prov = data.provenance
    robot = sc.robot
    sp = robot.space
    lines: list[str] = []
    desc = data.get("scenario.description")
    lines += [
        f"scenario {name!r}: {desc}",
        f"space: {sp.name} (twists of {sp.dim_twist} components)",
        "",
    ]

    lo_safe, hi_safe = safe_joint_ranges(data, robot)
    lines.append(f"robot {robot.name!r}: {robot.nq} active joints (revolute about z)")
    lines.append(
        f"  {'joint':<14} {'limits [deg]':>16} {'safe range [deg]':>18} {'grasp q [deg]':>14}"
    )
    for j, jn in enumerate(robot.joint_names):
        lines.append(
            f"  {jn:<14} {_deg_range(robot.lower[j], robot.upper[j]):>16} "
            f"{_deg_range(lo_safe[j], hi_safe[j]):>18} {math.degrees(sc.grasp.q[j]):>14.1f}"
        )
    lines.append(f"  palms: {', '.join(robot.palm_frames)}")
    lines.append("")

    pad = sc.pad
    lines.append(
        f"soft pads: rest length l = {pad.rest_length * 1e3:g} mm, k = {pad.stiffness:g} N/m, "
        f"d = {pad.damping:g} N s/m{_src(prov, 'pads.stiffness')}"
    )
    lines.append(f"object: {sc.surface!r}, mass {data.get('object.mass'):g} kg")
    lines.append("")
    lines.append("fingers (extended fingers, eqs. 4-13):")
    chains = [", ".join(robot.joint_names[j] for j in robot.chain(f.frame)) for f in sc.fingers]
    w = max(len("chain joints (eq. 2)"), *(len(c) for c in chains))
    lines.append(
        f"  {'tip':<4} {'frame':<6} {'chain joints (eq. 2)':<{w}} {'contact type':<18} "
        f"{'passive joints':<16} {'xi [deg]':>9} {'f_d [N]':>8}"
    )
    names_eta = ["u", "theta"] if sp.is_planar else ["u", "v", "theta1", "theta2", "theta3"]
    for i, f in enumerate(sc.fingers):
        chain = chains[i]
        passive = ", ".join(names_eta[k] for k in f.varying)
        lines.append(
            f"  {i + 1:<4} {f.frame:<6} {chain:<{w}} {f.contact_type.value:<18} "
            f"{passive + f' ({f.n_eta})':<16} {math.degrees(sc.grasp.eta[i, 0]):>9.2f} "
            f"{sc.desired_forces[i]:>8.2f}"
        )
    lines.append("")
    a = analyse_grasp(sc.system, sc.grasp)
    lines.append("grasp analysis (section 2.3), all tips in contact:")
    lines += ["  " + ln for ln in a.report().splitlines()]
    lines.append(f"  classification: {a.classification}")
    lines.append("")
    lines.append("task and constraint parameters:")
    for key, unit in (
        ("manipulability_threshold", ""),
        ("joint_limit_gain", ""),
        ("joint_limit_delta", ""),
        ("collision_gain", ""),
        ("collision_distance", " m"),
    ):
        val = data.get("tasks." + key)
        lines.append(f"  {key:<26} {val:g}{unit}{_src(prov, 'tasks.' + key)}")
    lines.append(
        f"  {'simulation':<26} {data.get('simulation.duration'):g} s, step "
        f"{data.get('simulation.step') * 1e3:g} ms{_src(prov, 'simulation.step')}"
    )
    return "\n".join(lines)


def _deg_range(lo: float, hi: float) -> str:
    return f"[{math.degrees(lo):.0f}, {math.degrees(hi):.0f}]"


def _src(prov: dict[str, str], key: str) -> str:
    return f"  [{prov[key]}]" if key in prov else ""
