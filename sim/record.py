"""Run records: time histories with named channels, saved as ``run.npz`` + ``summary.json``.

A :class:`RunRecord` holds one array per channel, first axis the sample index (one sample
per control tick, taken at the tick's time, before its torques act). :func:`load_run` reads a
run directory back as named arrays.

Channels written by :func:`hqp_dex.sim.runner.run_closed_loop`:

==========================  ===================  ==============================================
channel                     shape                meaning
==========================  ===================  ==============================================
``t``                       (n,)                 time [s]
``q``, ``q_dot``            (n, nq)              plant joints [rad], [rad/s]
``tau``                     (n, nq)              commanded torques [N m]
``q_d``                     (n, nq)              first-stage joint references [rad]
``eta_d``                   (n, N, dim_eta)      first-stage contact variables (all of them)
``object_pose``             (n, 3) or (n, 7)     plant object pose: planar ``(x, y, phi)``;
                                                 spatial ``(x, y, z, q_w, q_x, q_y, q_z)``
                                                 (position, unit quaternion; :func:`pose_row`)
``object_pose_desired``     (n, 3) or (n, 7)     desired object pose
``force_normal``            (n, N)               measured normal forces [N]
``force_true``              (n, N)               true normal forces [N]
``force_desired``           (n, N)               desired normal forces [N]
``in_contact``              (n, N)               plant: pad compressed
``in_grasp``                (n, N)               controller: finger in the grasp (eq. 15)
``slipping``                (n, N)               plant: frictional tip at the cone limit
``e_o``                     (n, N, t)            per-finger object pose errors of eq. (15)
                                                 (``t`` = 3 planar, 6 spatial)
``friction_demand``         (n,)                 tangential/normal ratio the holders need
``tick_time``               (n,)                 controller time per tick [s] (wall clock)
``first_stage_time``        (n,)                 its first stage (tasks, Jacobians, law or
                                                 hierarchy solve) [s] (wall clock)
``plant_time``              (n,)                 plant time per step [s] (wall clock)
``qdot_command``            (n, nq)              first-stage joint velocity ``q_dot_d`` [rad/s]
``manipulability``          (n, N)               ``w_i`` of each finger (eq. 29)
``phase``                   (n,)                 the phase's name (the scenario's schedule)
``event_t``                 (m,)                 time of each task/contact/phase event [s]
``event_kind``              (m,)                 ``inserted``/``removed``/``contact``/...
``event_task``              (m,)                 the task or finger concerned
``event_reason``            (m,)                 why (e.g. ``"eq. (21): ..."``)
==========================  ===================  ==============================================

With secondary tasks (the projection and HQP controllers) also:

==========================  ===================  ==============================================
``task_names``              (h,)                 the supervised tasks, in priority order
``task_sigma``              (n, h)               task value (first component for vectors)
``task_rho``                (n, h)               transition weight ``rho_h(t)`` (section 4.2)
``task_in_stack``           (n, h)               the active-task matrix (lower layer)
``C_Sigma``                 (n,)                 constraint cost (eq. 19)
``C_Sigma_predicted``       (n,)                 its prediction at the next tick (eq. 20;
                                                 NaN for the HQP controller, which has no
                                                 supervisor)
``hard_violation``          (n,)                 HQP only: violation of the hard level
==========================  ===================  ==============================================

For the HQP controller ``task_rho`` holds the activations of the transitions and
``task_in_stack`` whether a task is in the hierarchy. A scenario may add channels of its own
(:meth:`hqp_dex.scenario.Scenario.derived_channels`): the exchange adds ``eps_f``, ``eps_m``
``(n,)`` (eqs. 25-28) and ``sigma_P`` ``(n, n_palms)`` (eq. 32) out of ``task_sigma``. The
three timing channels are wall-clock measurements and differ between runs; every other channel
is reproducible exactly for the same scenario and seed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hqp_dex.exceptions import HqpDexError

__all__ = ["TIMING_CHANNELS", "RunRecord", "load_run", "pose_errors", "pose_row", "strict_json"]

TIMING_CHANNELS = ("tick_time", "first_stage_time", "plant_time")


@dataclass
class RunRecord(Mapping[str, NDArray[Any]]):
    """Named time histories of a run plus its summary.

    Access channels as ``record["q"]`` or ``record.q``.
    """

    channels: dict[str, NDArray[Any]]
    summary: dict[str, Any] = field(default_factory=dict)

    def __getitem__(self, key: str) -> NDArray[Any]:
        return self.channels[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.channels)

    def __len__(self) -> int:
        return len(self.channels)

    def __getattr__(self, key: str) -> NDArray[Any]:
        channels = self.__dict__.get("channels", {})
        if key in channels:
            return channels[key]
        raise AttributeError(key)

    def save(self, directory: str | Path) -> Path:
        """Write ``run.npz`` and ``summary.json`` (strict JSON: a NaN or infinite value is
        written as ``null``) into ``directory`` (created if needed)."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(d / "run.npz", **self.channels)  # type: ignore[arg-type]
        text = json.dumps(strict_json(self.summary), indent=2, sort_keys=True, allow_nan=False)
        (d / "summary.json").write_text(text + "\n")
        return d


def strict_json(value: Any) -> Any:
    """``value`` with every NaN or infinite float replaced by ``None`` and numpy scalars and
    arrays made plain Python (what strict JSON can hold)."""
    if isinstance(value, dict):
        return {str(k): strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def pose_row(p: NDArray[np.float64], R: NDArray[np.float64]) -> NDArray[np.float64]:
    """An object pose as a row of the ``object_pose`` channels: ``(x, y, phi)`` for a planar
    pose (``p`` ``(2,)``, ``R`` ``(2, 2)``), ``(x, y, z, q_w, q_x, q_y, q_z)`` for a spatial
    one (``p`` ``(3,)``, ``R`` ``(3, 3)``; the unit quaternion with ``q_w >= 0``)."""
    p = np.asarray(p, dtype=np.float64)
    R = np.asarray(R, dtype=np.float64)
    if p.shape == (2,):
        return np.array([p[0], p[1], math.atan2(R[1, 0], R[0, 0])])
    import pinocchio as pin  # spatial poses only

    qt = pin.Quaternion(R)
    quat = np.array([qt.w, qt.x, qt.y, qt.z])
    return np.concatenate([p, -quat if quat[0] < 0 else quat])


def pose_errors(
    pose: NDArray[np.float64], pose_d: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position error [m] and orientation error [rad] ``(n,)`` between two ``object_pose``
    channels ``(n, 3)`` (planar: the wrapped angle difference) or ``(n, 7)`` (spatial: the
    angle of ``R_d R^T``, ``2 acos |<q_d, q>|``)."""
    pose = np.atleast_2d(pose)
    pose_d = np.atleast_2d(pose_d)
    if pose.shape[1] == 3:
        d = pose[:, 2] - pose_d[:, 2]
        return (
            np.linalg.norm(pose[:, :2] - pose_d[:, :2], axis=1),
            np.abs(np.arctan2(np.sin(d), np.cos(d))),
        )
    if pose.shape[1] != 7:
        raise RunLoadError(
            f"expected object poses of 3 (planar) or 7 (spatial) columns but got {pose.shape[1]}"
        )
    dot = np.abs(np.sum(pose[:, 3:] * pose_d[:, 3:], axis=1))
    return (
        np.linalg.norm(pose[:, :3] - pose_d[:, :3], axis=1),
        2.0 * np.arccos(np.clip(dot, 0.0, 1.0)),
    )


class RunLoadError(HqpDexError, OSError):
    """A run directory without a readable ``run.npz``."""


def load_run(directory: str | Path) -> RunRecord:
    """Read a run directory written by :meth:`RunRecord.save`.

    Raises:
        RunLoadError: no ``run.npz`` in ``directory``.
    """
    d = Path(directory)
    path = d / "run.npz"
    if not path.is_file():
        raise RunLoadError(f"no run.npz in {d}; expected the output directory of 'hqp-dex run'")
    with np.load(path) as data:
        channels = {k: data[k] for k in data.files}
    summary_path = d / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    return RunRecord(channels, summary)
