"""The exchange with one parameter changed for controller and plant alike, as a user who
copies ``problems/exchange.toml`` and edits one value would run it: sensor noise (six noise
seeds each), a lighter and a heavier object, softer pads, less friction on the holding tips.

Each row is a small study (:mod:`hqp_dex.study`, no perturbation factor: the change is a
``--set`` override of the nominal scenario, so the controller knows it), run on a Dask
``LocalCluster``; the table goes to ``studies/results/changed/table.md``::

    python3 studies/changed_parameters.py [--workers 2] [--out DIR]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hqp_dex.study import PerturbationModel, StudySpec, StudyStore, run_study

ROWS: tuple[tuple[str, dict[str, object], int], ...] = (
    ("sensor noise 0.05 N", {"plant.sensor_noise": "0.05 N"}, 6),
    ("sensor noise 0.1 N", {"plant.sensor_noise": "0.1 N"}, 6),
    ("sensor noise 0.2 N", {"plant.sensor_noise": "0.2 N"}, 6),
    ("object mass x0.5", {"object.mass": "0.5 kg"}, 1),
    ("object mass x1.5", {"object.mass": "1.5 kg"}, 1),
    ("pad stiffness x0.5", {"pads.stiffness": "2.5e4 N/m"}, 1),
    ("friction of tips 1-2 at 0.3", {"plant.friction": [0.3, 0.3, 0.2, 0.2]}, 1),
)
CONTROLLERS = ("projection", "hqp")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", type=Path, default=Path("studies/results/changed"))
    args = ap.parse_args()
    none = PerturbationModel({}).as_dict()
    lines = [
        "| change | " + " | ".join(CONTROLLERS) + " | failures |",
        "|---|" + "---|" * len(CONTROLLERS) + "---|",
    ]
    for k, (label, overrides, runs) in enumerate(ROWS):
        spec = StudySpec("exchange", overrides=overrides, controllers=CONTROLLERS, runs=runs,
                         seed=0, model=none)  # fmt: skip
        folder = args.out / f"row{k}"
        run_study(spec, folder, workers=args.workers)
        rows = StudyStore(folder).read()
        cells, reasons = [], []
        for c in CONTROLLERS:
            rs = [r for r in rows if r["controller"] == c]
            cells.append(f"{sum(bool(r['success']) for r in rs)}/{len(rs)}")
            reasons += [f"{c}: {r['failures']}" for r in rs if not r["success"]]
        lines.append(f"| {label} | " + " | ".join(cells) + f" | {'; '.join(reasons) or '-'} |")
        print(lines[-1], flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
