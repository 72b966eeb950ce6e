"""Seeded generators of hierarchies (lists of :class:`~hqp_dex.hqp.Level`) for benchmarks and
tests.

Each *kind* of hierarchy (:data:`KINDS`, by name) is a recipe: raw data drawn from a
:class:`numpy.random.Generator` (:func:`hierarchy_data`) and a function building the levels
from that data (:meth:`HierarchyData.levels`), which imposes the kind's structure (a copied
row, equal bounds, a target beyond a bound, ...) every time it builds. Two ways to use a kind:

* :func:`independent_hierarchies`: independent draws;
* :func:`tick_sequence`: a sequence of slowly varying hierarchies, as a control loop produces
  them: a random walk on the raw data (:func:`walk`: every non-zero entry moves by ``step``
  times the mean magnitude of its array per tick, zeros stay zero), built after every step, so
  that the structure of the kind holds at every tick.

Kinds (``n`` variables; "box" is a first level ``-xmax <= x <= xmax`` on every variable, then
``L`` equality levels, 2 to 8 of them unless said otherwise, of about ``0.7 n`` rows in all):

* the case study of ``studies/bench_hqp.py`` (:func:`case_study_hierarchy`): ``loose``,
  ``active``, ``tight`` (limits far from binding, a few binding, many binding) and ``eq`` (the
  five equality tasks alone);
* degenerate (issue 15), ``n = 8`` to ``50``:

  - ``eq-bounds``: every task row written as an inequality row with ``lower == upper``;
  - ``repeated-across``: every task level after the first repeats one row of a level above
    with a different target (``ints["copies"]``: task level, row, task level above, its
    row, task levels counted from 0 after the box);
  - ``beyond-box``: the first task level pushes a set ``S`` of variables beyond the box
    (rows ``x_i = +-f_i xmax_i``, ``f_i >= 1.2``, and one row summing several of them): the
    box rows of ``S`` are held at their bounds and the level's rows on ``S`` are dependent on
    them, so the level is left unmet; its other rows (on the variables outside ``S``) are met;
    then regular levels of ``0.5 n`` rows in all (the structural integers ``ints["S"]``);
  - ``repeated-within``: every level (two rows at least) has a row repeated (scaled by 1, -1,
    2 or 0.5) with a conflicting target (``ints["dup"]``: the two rows of each level);

* regular: ``regular`` (default ``n = 50``, 8 levels), ``scaled`` (every row and its target
  scaled by ``10^u``, ``u`` uniform in ``[-3, 3]``), ``tight-box`` (box a quarter as wide);
* damped (Levenberg–Marquardt, ``Level(damping=lambda_k)`` with ``lambda_k = ||b_k||``, as
  Pink's ``lm_damping`` of a task with error ``b_k``): ``damped`` (regular levels, each
  damped) and ``damped-singular`` (the same, with a near-singular first task: its last row is
  a combination of its other rows plus ``1e-6`` of a random row);
* ``whole-body``: ``n = 100`` to ``200`` variables of a humanoid with two arms and hands
  (floating base 6, arms 7 + 7, two hands of ``0.2 n`` joints each, the rest passive finger
  joints and contact variables), 6 to 10 levels: the box and ``n / 20`` one-sided rows
  (collision distances) first, then equality tasks with the sparsity of their kinematic
  chains (rolling-contact closures, hand poses, fingertips, object, centre of mass, gaze) and
  a posture task on the active joints last (more rows than the directions left: the posture
  is met only where it can be).

Everything is drawn from the generator passed in: the same seed gives the same hierarchies.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from hqp_dex.hqp import Level

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

__all__ = [
    "CASE_STUDY_REGIMES",
    "CASE_STUDY_SCALE",
    "KINDS",
    "HierarchyData",
    "HierarchyKind",
    "case_study_hierarchy",
    "case_study_levels",
    "hierarchy",
    "hierarchy_data",
    "independent_hierarchies",
    "tick_sequence",
    "walk",
]

#: Regimes of the case study (``studies/bench_hqp.py``).
CASE_STUDY_REGIMES = ("loose", "active", "tight", "eq")
#: Scale of the limits of each case-study regime (``ticks`` is the random walk of ``active``).
CASE_STUDY_SCALE: dict[str, float] = {
    "loose": 100.0,
    "active": 0.8,
    "tight": 0.25,
    "eq": 1.0,
    "ticks": 0.8,
}


@dataclass
class HierarchyData:
    """The raw data of one hierarchy of a kind; :meth:`levels` builds the hierarchy.

    Attributes:
        kind: Name of the kind (a key of :data:`KINDS`).
        n: Number of variables.
        arrays: Float data, moved by :func:`walk` (zeros stay zero).
        ints: Structural integers (row indices, signs), never moved.
        positive: Keys of ``arrays`` kept positive by the walk (box widths, distances).
    """

    kind: str
    n: int
    arrays: dict[str, FloatArray]
    ints: dict[str, IntArray] = field(default_factory=dict)
    positive: tuple[str, ...] = ()

    def levels(self) -> list[Level]:
        """The hierarchy, highest priority first."""
        return KINDS[self.kind].build(self)


@dataclass(frozen=True)
class HierarchyKind:
    """A recipe of hierarchies.

    Attributes:
        name: Its key in :data:`KINDS`.
        summary: One line saying what it is.
        init: ``init(rng, n, levels)``: the raw data; ``levels`` is the number of equality
            levels after the first (``None``: drawn, or fixed by the kind).
        build: The levels from the raw data.
        cases: The ``(n, levels)`` the benchmark runs by default (``levels`` as for
            ``init``).
        degenerate: Whether the kind is one of the degenerate kinds of issue 15.
        damped: Whether its levels carry a damping.
    """

    name: str
    summary: str
    init: Callable[[np.random.Generator, int, int | None], HierarchyData]
    build: Callable[[HierarchyData], list[Level]]
    cases: tuple[tuple[int, int | None], ...]
    degenerate: bool = False
    damped: bool = False


def hierarchy_data(
    kind: str, rng: np.random.Generator, n: int, levels: int | None = None
) -> HierarchyData:
    """Raw data of a hierarchy of ``kind`` with ``n`` variables.

    ``levels`` is the number of equality levels, after the first level (the box, or the
    limits), for the kinds that let it be chosen (not the case study's); ``None``: drawn (2 to
    8; 5 to 9 for ``whole-body``).
    """
    if kind not in KINDS:
        raise KeyError(f"unknown kind of hierarchy {kind!r}; known: {sorted(KINDS)}")
    return KINDS[kind].init(rng, n, levels)


def hierarchy(
    kind: str, rng: np.random.Generator, n: int, levels: int | None = None
) -> list[Level]:
    """One hierarchy of ``kind`` (see :func:`hierarchy_data`)."""
    return hierarchy_data(kind, rng, n, levels).levels()


def independent_hierarchies(
    kind: str, rng: np.random.Generator, n: int, count: int, levels: int | None = None
) -> list[list[Level]]:
    """``count`` independent hierarchies of ``kind`` (the same number of levels when
    ``levels`` is given, else each draws its own)."""
    return [hierarchy(kind, rng, n, levels) for _ in range(count)]


def walk(data: HierarchyData, rng: np.random.Generator, step: float = 0.01) -> HierarchyData:
    """One step of the random walk: ``v + step * mean|v| * N(0, 1)`` on every non-zero entry
    of every array (zeros stay zero, so sparsity patterns hold), the ``positive`` arrays kept
    positive. Returns new data (the input is not modified)."""
    arrays: dict[str, FloatArray] = {}
    for key, v in data.arrays.items():
        if not v.size:
            arrays[key] = v
            continue
        noise = rng.standard_normal(v.shape)
        moved = v + step * float(np.abs(v).mean()) * noise * (v != 0.0)
        arrays[key] = np.abs(moved) if key in data.positive else moved
    return replace(data, arrays=arrays)


def tick_sequence(
    kind: str,
    rng: np.random.Generator,
    n: int,
    ticks: int,
    levels: int | None = None,
    step: float = 0.01,
) -> list[list[Level]]:
    """``ticks`` slowly varying hierarchies of ``kind``: one draw, then the random walk of
    :func:`walk` (``step`` relative to each array's mean magnitude per tick), as the successive
    ticks of a control loop."""
    data = hierarchy_data(kind, rng, n, levels)
    out = [data.levels()]
    for _ in range(ticks - 1):
        data = walk(data, rng, step)
        out.append(data.levels())
    return out


# ---------------------------------------------------------------------------- case study


def case_study_hierarchy(
    rng: np.random.Generator, n: int, regime: str
) -> tuple[list[Level], dict[str, FloatArray]]:
    """A random hierarchy of the case-study structure of ``studies/bench_hqp.py`` and its raw
    data (for a random walk).

    ``n`` variables, a top level of bounds ``|x_i| <= xdot_max_i`` plus ``n / 5`` one-sided
    general rows, then five equality tasks of ``3n/10, 3n/10, n/5, n/5, 3n/20`` rows; the
    limits are scaled by :data:`CASE_STUDY_SCALE` of ``regime`` (``eq``: no limit level).
    """
    sizes = [3 * n // 10, 3 * n // 10, n // 5, n // 5, max(1, 3 * n // 20)]
    data: dict[str, FloatArray] = {}
    for k, m in enumerate(sizes):
        data[f"A{k}"] = rng.standard_normal((m, n))
        data[f"b{k}"] = 0.3 * rng.standard_normal(m)
    q = n // 5
    data["G"] = rng.standard_normal((q, n))
    data["xdot_max"] = rng.uniform(0.5, 1.5, n) * CASE_STUDY_SCALE[regime]
    data["g_max"] = rng.uniform(0.5, 2.0, q) * 3.0 * CASE_STUDY_SCALE[regime]
    return case_study_levels(data, n, with_limits=regime != "eq"), data


def case_study_levels(data: Mapping[str, FloatArray], n: int, *, with_limits: bool) -> list[Level]:
    """Levels from the raw data of :func:`case_study_hierarchy`."""
    levels = []
    if with_limits:
        C = np.vstack((np.eye(n), data["G"]))
        lower = np.concatenate((-data["xdot_max"], np.full(data["G"].shape[0], -np.inf)))
        upper = np.concatenate((data["xdot_max"], data["g_max"]))
        levels.append(Level(C=C, lower=lower, upper=upper, name="limits"))
    k = 0
    while f"A{k}" in data:
        levels.append(Level(A=data[f"A{k}"], b=data[f"b{k}"], name=f"task{k + 1}"))
        k += 1
    return levels


def _case_study_kind(regime: str) -> HierarchyKind:
    def init(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
        _, data = case_study_hierarchy(rng, n, regime)
        return HierarchyData(regime, n, data, positive=("xdot_max", "g_max"))

    def build(data: HierarchyData) -> list[Level]:
        return case_study_levels(data.arrays, data.n, with_limits=regime != "eq")

    what = {
        "loose": "limits far from binding",
        "active": "a few limits binding",
        "tight": "many limits binding",
        "eq": "the five equality tasks alone",
    }[regime]
    return HierarchyKind(
        regime,
        f"case study of bench_hqp.py: limits and n/5 one-sided rows, five tasks; {what}",
        init,
        build,
        ((20, None), (40, None), (80, None)),
    )


# ---------------------------------------------------------------------------- shared pieces


def _n_levels(rng: np.random.Generator, levels: int | None, lo: int = 2, hi: int = 8) -> int:
    return int(rng.integers(lo, hi + 1)) if levels is None else int(levels)


def _split(rng: np.random.Generator, total: int, parts: int, least: int = 1) -> list[int]:
    """``parts`` positive row counts (each at least ``least``) adding up to ``total``."""
    total = max(total, parts * least)
    extra = rng.multinomial(total - parts * least, np.full(parts, 1.0 / parts))
    return [least + int(e) for e in extra]


def _tasks(
    rng: np.random.Generator,
    sizes: list[int],
    n: int,
    arrays: dict[str, FloatArray],
    first: int = 0,
) -> None:
    """Random task rows ``A{k} ~ N(0, 1)`` and targets ``b{k} ~ 0.3 N(0, 1)``, ``k`` from
    ``first``."""
    for k, m in enumerate(sizes, start=first):
        arrays[f"A{k}"] = rng.standard_normal((m, n))
        arrays[f"b{k}"] = 0.3 * rng.standard_normal(m)


def _task_pairs(data: HierarchyData) -> list[tuple[FloatArray, FloatArray]]:
    out = []
    k = 0
    while f"A{k}" in data.arrays:
        out.append((data.arrays[f"A{k}"].copy(), data.arrays[f"b{k}"].copy()))
        k += 1
    return out


def _box(data: HierarchyData) -> Level:
    xmax = data.arrays["xmax"]
    return Level(C=np.eye(data.n), lower=-xmax, upper=xmax, name="box")


def _box_widths(rng: np.random.Generator, n: int, scale: float) -> FloatArray:
    return rng.uniform(0.5, 1.5, n) * scale


def _equality_levels(pairs: list[tuple[FloatArray, FloatArray]], first: int = 1) -> list[Level]:
    return [Level(A=A, b=b, name=f"task{k}") for k, (A, b) in enumerate(pairs, start=first)]


# ---------------------------------------------------------------------------- degenerate kinds


def _init_regular_like(
    kind: str,
    rng: np.random.Generator,
    n: int,
    levels: int | None,
    *,
    box_scale: float = 1.0,
    least: int = 1,
) -> tuple[HierarchyData, list[int]]:
    L = _n_levels(rng, levels)
    L = max(2, min(L, max(2, round(0.7 * n) // least)))
    sizes = _split(rng, round(0.7 * n), L, least)
    arrays: dict[str, FloatArray] = {"xmax": _box_widths(rng, n, box_scale)}
    _tasks(rng, sizes, n, arrays)
    return HierarchyData(kind, n, arrays, positive=("xmax",)), sizes


def _init_eq_bounds(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    return _init_regular_like("eq-bounds", rng, n, levels)[0]


def _build_eq_bounds(data: HierarchyData) -> list[Level]:
    out = [_box(data)]
    for k, (A, b) in enumerate(_task_pairs(data), start=1):
        out.append(Level(C=A, lower=b, upper=b, name=f"task{k}"))
    return out


def _init_repeated_across(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    data, sizes = _init_regular_like("repeated-across", rng, n, levels)
    L = len(sizes)
    copies = np.zeros((L - 1, 4), dtype=np.int64)  # (level k, its row, level j < k, its row)
    for k in range(1, L):
        j = int(rng.integers(0, k))
        copies[k - 1] = (k, rng.integers(sizes[k]), j, rng.integers(sizes[j]))
    data.ints["copies"] = copies
    data.ints["sign"] = rng.choice(np.array([-1, 1], dtype=np.int64), size=L - 1)
    data.arrays["offset"] = rng.uniform(0.2, 1.0, L - 1)
    data.positive = ("xmax", "offset")
    return data


def _build_repeated_across(data: HierarchyData) -> list[Level]:
    pairs = _task_pairs(data)
    offset = data.arrays["offset"]
    for c, (k, r, j, i) in enumerate(data.ints["copies"]):
        pairs[k][0][r] = pairs[j][0][i]
        pairs[k][1][r] = pairs[j][1][i] + data.ints["sign"][c] * max(float(offset[c]), 0.1)
    return [_box(data), *_equality_levels(pairs)]


def _init_beyond_box(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    L = max(2, min(_n_levels(rng, levels), max(2, round(0.5 * n))))
    s = max(2, n // 5)
    S = np.sort(rng.choice(n, size=s, replace=False)).astype(np.int64)
    others = np.setdiff1d(np.arange(n), S)
    g = max(1, len(others) // 5)
    G = np.zeros((g, n))
    G[:, others] = rng.standard_normal((g, len(others)))
    arrays: dict[str, FloatArray] = {
        "xmax": _box_widths(rng, n, 1.0),
        "push": rng.uniform(1.5, 3.0, s),  # the push: |target| = push * xmax
        "G": G,
        "g": 0.1 * rng.standard_normal(g),
    }
    sizes = _split(rng, max(L - 1, round(0.5 * n)), L - 1)
    _tasks(rng, sizes, n, arrays)
    ints = {
        "S": S,
        "sign": rng.choice(np.array([-1, 1], dtype=np.int64), size=s),
        "sum": np.arange(max(2, s // 2), dtype=np.int64),  # positions in S of the summed row
    }
    return HierarchyData("beyond-box", n, arrays, ints, positive=("xmax", "push"))


def _build_beyond_box(data: HierarchyData) -> list[Level]:
    n = data.n
    S, sign, summed = data.ints["S"], data.ints["sign"], data.ints["sum"]
    xmax = data.arrays["xmax"]
    push = np.maximum(data.arrays["push"], 1.2)
    rows = np.zeros((len(S) + 1, n))
    rows[np.arange(len(S)), S] = 1.0
    rows[len(S), S[summed]] = sign[summed]
    targets = np.concatenate(
        (sign * push * xmax[S], [float(np.sum(push[summed] * xmax[S[summed]]))])
    )
    A = np.vstack((rows, data.arrays["G"]))
    b = np.concatenate((targets, data.arrays["g"]))
    push_level = Level(A=A, b=b, name="push")
    return [_box(data), push_level, *_equality_levels(_task_pairs(data), first=2)]


def _init_repeated_within(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    data, sizes = _init_regular_like("repeated-within", rng, n, levels, least=2)
    L = len(sizes)
    dup = np.zeros((L, 2), dtype=np.int64)
    for k, m in enumerate(sizes):
        dup[k] = rng.choice(m, size=2, replace=False)
    data.ints["dup"] = dup
    data.ints["factor"] = rng.integers(0, 4, size=L)  # index into (1, -1, 2, 0.5)
    data.ints["sign"] = rng.choice(np.array([-1, 1], dtype=np.int64), size=L)
    data.arrays["offset"] = rng.uniform(0.2, 1.0, L)
    data.positive = ("xmax", "offset")
    return data


_FACTORS = (1.0, -1.0, 2.0, 0.5)


def _build_repeated_within(data: HierarchyData) -> list[Level]:
    pairs = _task_pairs(data)
    offset = data.arrays["offset"]
    for k, (A, b) in enumerate(pairs):
        i, j = data.ints["dup"][k]
        c = _FACTORS[int(data.ints["factor"][k])]
        A[j] = c * A[i]
        b[j] = c * b[i] + data.ints["sign"][k] * max(float(offset[k]), 0.1)
    return [_box(data), *_equality_levels(pairs)]


# ---------------------------------------------------------------------------- regular kinds


def _init_regular(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    return _init_regular_like("regular", rng, n, levels)[0]


def _build_regular(data: HierarchyData) -> list[Level]:
    return [_box(data), *_equality_levels(_task_pairs(data))]


def _init_scaled(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    data, sizes = _init_regular_like("scaled", rng, n, levels)
    for k, m in enumerate(sizes):
        data.arrays[f"e{k}"] = rng.uniform(-3.0, 3.0, m)  # log10 of the row scales
    return data


def _build_scaled(data: HierarchyData) -> list[Level]:
    pairs = []
    for k, (A, b) in enumerate(_task_pairs(data)):
        s = 10.0 ** np.clip(data.arrays[f"e{k}"], -3.0, 3.0)
        pairs.append((s[:, None] * A, s * b))
    return [_box(data), *_equality_levels(pairs)]


def _init_tight_box(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    return _init_regular_like("tight-box", rng, n, levels, box_scale=0.25)[0]


# ---------------------------------------------------------------------------- damped kinds


def _init_damped(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    return _init_regular_like("damped", rng, n, levels)[0]


def _damped_levels(pairs: list[tuple[FloatArray, FloatArray]]) -> list[Level]:
    return [
        Level(A=A, b=b, name=f"task{k}", damping=float(np.linalg.norm(b)))
        for k, (A, b) in enumerate(pairs, start=1)
    ]


def _build_damped(data: HierarchyData) -> list[Level]:
    return [_box(data), *_damped_levels(_task_pairs(data))]


#: Relative size of the independent part of the near-singular row of ``damped-singular``.
NEAR_SINGULAR = 1e-6


def _init_damped_singular(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    data, sizes = _init_regular_like("damped-singular", rng, n, levels, least=1)
    if sizes[0] < 3:  # the first task gets at least three rows
        extra = 3 - sizes[0]
        data.arrays["A0"] = np.vstack((data.arrays["A0"], rng.standard_normal((extra, n))))
        data.arrays["b0"] = np.concatenate((data.arrays["b0"], 0.3 * rng.standard_normal(extra)))
        sizes[0] = 3
    data.arrays["w"] = rng.standard_normal(sizes[0] - 1)  # the combination of the other rows
    data.arrays["r"] = rng.standard_normal(n)
    return data


def _build_damped_singular(data: HierarchyData) -> list[Level]:
    pairs = _task_pairs(data)
    A = pairs[0][0]
    w, r = data.arrays["w"], data.arrays["r"]
    combo = w @ A[:-1]
    A[-1] = combo + NEAR_SINGULAR * np.linalg.norm(combo) / np.linalg.norm(r) * r
    return [_box(data), *_damped_levels(pairs)]


# ---------------------------------------------------------------------------- whole body

#: The equality tasks of ``whole-body`` in priority order (before the final posture): name,
#: rows (``"contacts"``: half the passive variables), chains touched.
WHOLE_BODY_TASKS: tuple[tuple[str, int, tuple[str, ...]], ...] = (
    ("contacts", -1, ()),  # rolling-contact closures, per side: hand and passive joints
    ("left_hand", 6, ("base", "left_arm")),
    ("right_hand", 6, ("base", "right_arm")),
    ("left_tips", 15, ("left_arm", "left_hand", "left_passive")),
    ("right_tips", 15, ("right_arm", "right_hand", "right_passive")),
    ("object", 6, ("left_arm", "right_arm", "left_hand", "right_hand")),
    ("com", 3, ("base", "left_arm", "right_arm")),
    ("gaze", 2, ("base",)),
)


def whole_body_chains(n: int) -> dict[str, NDArray[np.int64]]:
    """Columns of each chain of the ``whole-body`` kind: floating base (6), two arms (7 each),
    two hands (``round(0.2 n)`` each), the rest passive (finger joints and contact variables,
    half per side)."""
    h = round(0.2 * n)
    p = n - 20 - 2 * h
    if p < 2:
        raise ValueError(f"whole-body hierarchies need n >= 40 but got {n}")
    bounds = {
        "base": 6,
        "left_arm": 7,
        "right_arm": 7,
        "left_hand": h,
        "right_hand": h,
        "left_passive": p // 2,
        "right_passive": p - p // 2,
    }
    out: dict[str, NDArray[np.int64]] = {}
    start = 0
    for name, size in bounds.items():
        out[name] = np.arange(start, start + size, dtype=np.int64)
        start += size
    return out


def _init_whole_body(rng: np.random.Generator, n: int, levels: int | None) -> HierarchyData:
    L = _n_levels(rng, levels, 5, 9)  # equality levels, the posture last
    L = max(2, min(L, len(WHOLE_BODY_TASKS) + 1))
    ch = whole_body_chains(n)
    arrays: dict[str, FloatArray] = {"xmax": _box_widths(rng, n, 1.0)}
    q = max(1, n // 20)
    G = np.zeros((q, n))
    for i in range(q):  # a distance between two chains: both arms, or an arm and its hand
        pair = [("left_arm", "right_arm"), ("left_arm", "left_hand"), ("right_arm", "right_hand")]
        cols = np.concatenate([ch[c] for c in pair[i % 3]])
        G[i, cols] = rng.standard_normal(len(cols))
    arrays["G"] = G
    arrays["g_max"] = rng.uniform(0.5, 2.0, q) * 3.0
    for k, (_, rows, chains) in enumerate(WHOLE_BODY_TASKS[: L - 1]):
        if rows < 0:  # contacts: block-diagonal, per side
            blocks = []
            for side in ("left", "right"):
                passive = ch[f"{side}_passive"]
                m = max(1, len(passive) // 2)
                B = np.zeros((m, n))
                cols = np.concatenate((ch[f"{side}_hand"], passive))
                B[:, cols] = rng.standard_normal((m, len(cols)))
                blocks.append(B)
            A = np.vstack(blocks)
        else:
            A = np.zeros((rows, n))
            cols = np.concatenate([ch[c] for c in chains])
            A[:, cols] = rng.standard_normal((rows, len(cols)))
        arrays[f"A{k}"] = A
        arrays[f"b{k}"] = 0.3 * rng.standard_normal(int(A.shape[0]))
    active = np.concatenate([ch[c] for c in ("base", "left_arm", "right_arm")])
    active = np.concatenate((active, ch["left_hand"], ch["right_hand"]))
    arrays["posture"] = 0.3 * rng.standard_normal(len(active))
    ints = {"active": active.astype(np.int64), "tasks": np.arange(L - 1, dtype=np.int64)}
    return HierarchyData("whole-body", n, arrays, ints, positive=("xmax", "g_max"))


def _build_whole_body(data: HierarchyData) -> list[Level]:
    n = data.n
    a = data.arrays
    C = np.vstack((np.eye(n), a["G"]))
    lower = np.concatenate((-a["xmax"], np.full(a["G"].shape[0], -np.inf)))
    upper = np.concatenate((a["xmax"], a["g_max"]))
    out = [Level(C=C, lower=lower, upper=upper, name="limits")]
    for k in data.ints["tasks"]:
        out.append(Level(A=a[f"A{k}"], b=a[f"b{k}"], name=WHOLE_BODY_TASKS[int(k)][0]))
    active = data.ints["active"]
    P = np.zeros((len(active), n))
    P[np.arange(len(active)), active] = 1.0
    out.append(Level(A=P, b=a["posture"], name="posture"))
    return out


# ---------------------------------------------------------------------------- registry

_DEGENERATE_CASES: tuple[tuple[int, int | None], ...] = ((8, None), (20, None), (50, None))

#: Every kind of hierarchy, by name (the kinds of the module's docstring, in that order).
KINDS: dict[str, HierarchyKind] = {
    **{r: _case_study_kind(r) for r in CASE_STUDY_REGIMES},
    "eq-bounds": HierarchyKind(
        "eq-bounds",
        "box, then task rows written as inequalities with lower == upper",
        _init_eq_bounds,
        _build_eq_bounds,
        _DEGENERATE_CASES,
        degenerate=True,
    ),
    "repeated-across": HierarchyKind(
        "repeated-across",
        "box, then tasks each repeating a row of a level above with a different target",
        _init_repeated_across,
        _build_repeated_across,
        _DEGENERATE_CASES,
        degenerate=True,
    ),
    "beyond-box": HierarchyKind(
        "beyond-box",
        "box, then a task pushing n/5 variables beyond it (rows dependent on held box rows)",
        _init_beyond_box,
        _build_beyond_box,
        _DEGENERATE_CASES,
        degenerate=True,
    ),
    "repeated-within": HierarchyKind(
        "repeated-within",
        "box, then tasks each with a row repeated (scaled) with a conflicting target",
        _init_repeated_within,
        _build_repeated_within,
        _DEGENERATE_CASES,
        degenerate=True,
    ),
    "regular": HierarchyKind(
        "regular",
        "box, then independent random tasks (0.7 n rows in all)",
        _init_regular,
        _build_regular,
        ((50, 8),),
    ),
    "scaled": HierarchyKind(
        "scaled",
        "regular, every row and its target scaled by 10^u, u in [-3, 3]",
        _init_scaled,
        _build_scaled,
        _DEGENERATE_CASES,
    ),
    "tight-box": HierarchyKind(
        "tight-box",
        "regular, box a quarter as wide (many bounds held)",
        _init_tight_box,
        _build_regular,
        _DEGENERATE_CASES,
    ),
    "damped": HierarchyKind(
        "damped",
        "regular, every task damped with lambda = ||b_k|| (Levenberg-Marquardt)",
        _init_damped,
        _build_damped,
        _DEGENERATE_CASES,
        damped=True,
    ),
    "damped-singular": HierarchyKind(
        "damped-singular",
        "damped, the first task near-singular (a row dependent on the others to 1e-6)",
        _init_damped_singular,
        _build_damped_singular,
        _DEGENERATE_CASES,
        damped=True,
    ),
    "whole-body": HierarchyKind(
        "whole-body",
        "humanoid, two arms and hands: limits + collision rows, chain-sparse tasks, posture",
        _init_whole_body,
        _build_whole_body,
        ((100, 5), (150, 9), (200, 7)),
    ),
}
