"""The report of a study: success rates with Wilson intervals, per controller and against
each perturbation factor, the distributions of the object error and the residuals, and the
failure reasons; a Markdown file and PNG figures in the study's folder.

The 95 % interval of a success rate is Wilson's score interval
(``scipy.stats.binomtest(...).proportion_ci(method="wilson")``): unlike the normal
approximation it stays inside [0, 1] and is honest at rates near 1 with a few hundred runs.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hqp_dex.study.perturbation import CATALOGUE
from hqp_dex.study.store import StudyStore, StudyStoreError

__all__ = ["BINS", "StudyReport", "binned_rates", "success_table", "wilson", "write_report"]

BINS = 4  # bins of each factor's drawn values (equal counts)
_SPECS = {f.name: f for f in CATALOGUE}
_DISPLAY = {"length": (1e3, "mm"), "angle": (math.degrees(1.0), "deg"), "force": (1.0, "N")}


def _axis(name: str) -> tuple[float, str]:
    """Display scale and axis label of a factor's values."""
    spec = _SPECS[name]
    if spec.kind == "scale":
        return 1.0, "x nominal"
    k, unit = _DISPLAY.get(spec.dimension, (1.0, ""))
    return k, unit


def wilson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson's score interval of a success rate ``successes / n`` (``(nan, nan)`` for 0)."""
    if n <= 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(int(successes), int(n)).proportion_ci(confidence, method="wilson")
    return float(ci.low), float(ci.high)


def _controllers(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    out: list[str] = []
    for r in rows:
        if r["controller"] not in out:
            out.append(str(r["controller"]))
    return out


def success_table(rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per controller: runs, successes, rate, its 95 % Wilson interval, errors, median
    object errors and residual ratios."""
    out = []
    for c in _controllers(rows):
        rs = [r for r in rows if r["controller"] == c]
        k = sum(bool(r["success"]) for r in rs)
        lo, hi = wilson(k, len(rs))
        pos = [_f(r, "object_position_error_max_m") for r in rs]
        ang = [_f(r, "object_orientation_error_max_rad") for r in rs]
        out.append(
            {
                "controller": c,
                "runs": len(rs),
                "successes": k,
                "rate": k / len(rs),
                "wilson_low": lo,
                "wilson_high": hi,
                "errors": sum(bool(r.get("error")) for r in rs),
                "object_error_median_mm": 1e3 * _nanmedian(pos),
                "object_angle_median_deg": math.degrees(_nanmedian(ang)),
                "eps_f_ratio_median": _nanmedian([_ratio(r, "eps_f") for r in rs]),
                "eps_m_ratio_median": _nanmedian([_ratio(r, "eps_m") for r in rs]),
                "loop_time_median_s": _nanmedian([_f(r, "loop_time_s") for r in rs]),
            }
        )
    return out


def _f(r: Mapping[str, Any], key: str) -> float:
    v = r.get(key)
    return math.nan if v is None else float(v)


def _ratio(r: Mapping[str, Any], key: str) -> float:
    a, b = _f(r, f"{key}_final"), _f(r, f"{key}_initial")
    return a / b if b > 0 else math.nan


def _nanmedian(x: Sequence[float]) -> float:
    a = np.asarray(x, dtype=float)
    return float(np.nanmedian(a)) if np.isfinite(a).any() else math.nan


def factors(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The factors drawn in the study (columns ``p_<name>``), in catalogue order."""
    present = {k[2:] for r in rows for k in r if k.startswith("p_")}
    return [f.name for f in CATALOGUE if f.name in present]


def binned_rates(
    rows: Sequence[Mapping[str, Any]], factor: str, bins: int = BINS
) -> list[dict[str, Any]]:
    """The success rate of every controller in ``bins`` bins of equal counts of a factor's
    drawn values (two bins, 0 and 1, for a probability factor)."""
    x_all = np.array([_f(r, f"p_{factor}") for r in rows])
    x_all = x_all[np.isfinite(x_all)]  # rows without the factor (an error row) are not binned
    if _SPECS[factor].kind == "probability":
        edges = np.array([-0.5, 0.5, 1.5])
    elif not x_all.size:
        return []
    else:
        edges = np.unique(np.quantile(x_all, np.linspace(0, 1, bins + 1)))
        if edges.size < 2:  # a factor held constant: one bin
            edges = np.array([x_all[0], x_all[0] + 1e-12])
    out = []
    for c in _controllers(rows):
        rs = [r for r in rows if r["controller"] == c]
        x = np.array([_f(r, f"p_{factor}") for r in rs])
        ok = np.array([bool(r["success"]) for r in rs])
        keep = np.isfinite(x)
        x, ok = x[keep], ok[keep]
        idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, edges.size - 2)
        for b in range(edges.size - 1):
            m = idx == b
            n, k = int(m.sum()), int(ok[m].sum())
            lo, hi = wilson(k, n)
            out.append(
                {
                    "controller": c,
                    "bin": b,
                    "low": float(edges[b]),
                    "high": float(edges[b + 1]),
                    "runs": n,
                    "rate": k / n if n else math.nan,
                    "wilson_low": lo,
                    "wilson_high": hi,
                }
            )
    return out


def failure_counts(rows: Sequence[Mapping[str, Any]]) -> dict[str, Counter[str]]:
    """Per controller, how many runs had each failure kind (a run counts once per kind)."""
    out: dict[str, Counter[str]] = {}
    for c in _controllers(rows):
        cnt: Counter[str] = Counter()
        for r in rows:
            if r["controller"] == c and r.get("failure_kinds"):
                cnt.update(str(r["failure_kinds"]).split("; "))
        out[c] = cnt
    return out


class StudyReport:
    """The report of the study in a folder (rows read once)."""

    def __init__(self, folder: str | Path) -> None:
        self.store = StudyStore(folder)
        self.spec = self.store.spec()
        self.rows = self.store.read()
        if not self.rows:
            raise StudyStoreError(f"{str(self.store.folder)!r} has no finished run yet")

    def markdown(self, figures: Sequence[str] = ()) -> str:
        rows, spec = self.rows, self.spec
        lines = [
            f"# Study of `{spec['scenario']}`",
            "",
            f"{len(rows)} runs finished: {spec.get('runs')} samples per controller, seed "
            f"{spec.get('seed', 0)}, faults {'on' if spec.get('faults') else 'off'}, "
            f"duration {spec.get('duration') or 'each controller’s own'}"
            f"{', overrides ' + str(spec['overrides']) if spec.get('overrides') else ''}.",
            "",
            "## Success",
            "",
            "| controller | runs | successes | rate | 95 % Wilson | errors | object error "
            "(median of max) | eps_f final/initial (median) | eps_m final/initial (median) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for e in success_table(rows):
            lines.append(
                f"| {e['controller']} | {e['runs']} | {e['successes']} | {100 * e['rate']:.1f} % "
                f"| [{100 * e['wilson_low']:.1f}, {100 * e['wilson_high']:.1f}] % | {e['errors']} "
                f"| {e['object_error_median_mm']:.3f} mm, {e['object_angle_median_deg']:.3f} deg "
                f"| {e['eps_f_ratio_median']:.2g} | {e['eps_m_ratio_median']:.2g} |"
            )
        lines += ["", "## Failure reasons (runs per reason)", ""]
        counts = failure_counts(rows)
        kinds = sorted({k for c in counts.values() for k in c})
        if kinds:
            cs = list(counts)
            lines += ["| reason | " + " | ".join(cs) + " |", "|---" * (len(cs) + 1) + "|"]
            for k in kinds:
                lines.append(f"| {k} | " + " | ".join(str(counts[c][k]) for c in cs) + " |")
        else:
            lines.append("None: every run succeeded.")
        if spec.get("faults"):
            lines += ["", "## Success per fault", "", "| fault | " + " | ".join(counts) + " |"]
            lines.append("|---" * (len(counts) + 1) + "|")
            for kind in sorted({str(r["fault_kind"]) for r in rows if r.get("fault_kind")}):
                cells = []
                for c in counts:
                    rs = [r for r in rows if r["controller"] == c and r.get("fault_kind") == kind]
                    ok = sum(bool(r["success"]) for r in rs)
                    cells.append(f"{ok}/{len(rs)}")
                lines.append(f"| {kind} | " + " | ".join(cells) + " |")
        lines += ["", "## Success against each factor (bins of equal counts)", ""]
        cs = _controllers(rows)
        lines += ["| factor | bin | " + " | ".join(cs) + " |", "|---" * (len(cs) + 2) + "|"]
        for name in factors(rows):
            b = binned_rates(rows, name)
            for i in sorted({e["bin"] for e in b}):
                cells = []
                lo = hi = 0.0
                for c in cs:
                    e = next(x for x in b if x["bin"] == i and x["controller"] == c)
                    lo, hi = e["low"], e["high"]
                    rate = "-" if not e["runs"] else f"{100 * e['rate']:.0f} % of {e['runs']}"
                    cells.append(rate)
                scale, unit = _axis(name)
                if _SPECS[name].kind == "probability":
                    where = "one tick" if i else "none"
                else:
                    where = f"[{scale * lo:.4g}, {scale * hi:.4g}] {unit}"
                lines.append(f"| {name} | {where} | " + " | ".join(cells) + " |")
        if figures:
            lines += ["", "## Figures", ""] + [f"![{f}]({f})" for f in figures]
        return "\n".join(lines) + "\n"

    # ------------------------------------------------------------------ figures

    def figures(self, folder: Path) -> list[str]:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        rows = self.rows
        cs = _controllers(rows)
        colors = {c: f"C{i}" for i, c in enumerate(cs)}
        names: list[str] = []
        # success against each factor
        fs = factors(rows)
        if fs:
            ncol = 4
            nrow = math.ceil(len(fs) / ncol)
            fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.5 * nrow), squeeze=False)
            for ax, name in zip(axes.flat, fs, strict=False):
                b = binned_rates(rows, name)
                scale, unit = _axis(name)
                for j, c in enumerate(cs):
                    es = [e for e in b if e["controller"] == c and e["runs"]]
                    x = scale * np.array([0.5 * (e["low"] + e["high"]) for e in es])
                    if _SPECS[name].kind == "probability":
                        x = np.array([e["bin"] for e in es], dtype=float) + 0.05 * j
                    y = np.array([e["rate"] for e in es])
                    err = np.array(
                        [
                            [e["rate"] - e["wilson_low"] for e in es],
                            [e["wilson_high"] - e["rate"] for e in es],
                        ]
                    )
                    ax.errorbar(x, 100 * y, yerr=100 * err, marker="o", ms=3, capsize=2,
                                color=colors[c], label=c)  # fmt: skip
                ax.set_title(name, fontsize=9)
                ax.set_ylim(-5, 105)
                ax.tick_params(labelsize=7)
                ax.ticklabel_format(axis="x", useOffset=False, style="plain")
                if _SPECS[name].kind == "probability":
                    ax.set_xticks([0, 1], ["none", "one tick"])
                    ax.set_xlim(-0.5, 1.5)
                else:
                    ax.set_xlabel(unit, fontsize=7)
            for ax in axes.flat[len(fs) :]:
                ax.axis("off")
            axes.flat[0].set_ylabel("success [%]")
            axes.flat[0].legend(fontsize=7)
            fig.suptitle("Success rate against each factor (95 % Wilson intervals)", fontsize=10)
            fig.tight_layout()
            names.append("study_factors.png")
            fig.savefig(folder / names[-1], dpi=110)
            plt.close(fig)
        # distributions
        panels = [
            ("object_position_error_max_m", 1e3, "object position error, max [mm]"),
            (
                "object_orientation_error_max_rad",
                math.degrees(1.0),
                "object angle error, max [deg]",
            ),
            ("eps_f", 1.0, "eps_f final / initial"),
            ("eps_m", 1.0, "eps_m final / initial"),
        ]
        fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels), 2.8))
        for ax, (key, scale, label) in zip(axes, panels, strict=True):
            for c in cs:
                rs = [r for r in rows if r["controller"] == c]
                v = np.array(
                    [_ratio(r, key) if key.startswith("eps") else _f(r, key) * scale for r in rs]
                )
                v = v[np.isfinite(v) & (v > 0)]
                if v.size:
                    bins = np.logspace(np.log10(v.min()) - 0.05, np.log10(v.max()) + 0.05, 25)
                    ax.hist(v, bins=bins, histtype="step", color=colors[c], label=c)
            ax.set_xscale("log")
            ax.set_xlabel(label, fontsize=8)
            ax.tick_params(labelsize=7)
        axes[0].set_ylabel("runs")
        if axes[0].get_legend_handles_labels()[0]:  # no finite value at all: nothing drawn
            axes[0].legend(fontsize=7)
        fig.tight_layout()
        names.append("study_distributions.png")
        fig.savefig(folder / names[-1], dpi=110)
        plt.close(fig)
        # failure reasons
        counts = failure_counts(rows)
        kinds = sorted({k for c in counts.values() for k in c})
        if kinds:
            fig, ax = plt.subplots(figsize=(8, 0.35 * len(kinds) * len(cs) + 1.2))
            y = np.arange(len(kinds))
            h = 0.8 / len(cs)
            for j, c in enumerate(cs):
                ax.barh(y + j * h, [counts[c][k] for k in kinds], h, color=colors[c], label=c)
            ax.set_yticks(y + 0.4 - h / 2, [k[:70] for k in kinds], fontsize=7)
            ax.set_xlabel("runs")
            ax.legend(fontsize=7)
            ax.invert_yaxis()
            fig.tight_layout()
            names.append("study_failures.png")
            fig.savefig(folder / names[-1], dpi=110)
            plt.close(fig)
        return names


def write_report(folder: str | Path, *, figures: bool = True) -> Path:
    """Write ``report.md`` (and the figures) of the study in ``folder``; returns its path.

    Raises:
        StudyStoreError: no study or no finished run in ``folder``.
    """
    rep = StudyReport(folder)
    path = Path(folder)
    names = rep.figures(path) if figures else []
    out = path / "report.md"
    out.write_text(rep.markdown(names))
    return out
