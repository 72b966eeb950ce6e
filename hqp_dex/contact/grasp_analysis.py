"""Kinematic classification of a grasp (section 2.3).

With the pad compressions held at their desired values (eq. 13), the grasp of ``N`` extended
fingers is described by the ``N t`` equations (``t`` = twist size)

    J q_dot + J_eta eta_dot - W^T v_o = 0,          W = [G_1 ... G_N]            (eq. 14)

in the ``n_q + n_eta + t`` unknowns ``(q_dot, eta_dot, v_o)``. From the null spaces of its
blocks (section 2.3):

- **redundant**: ``null([J_{f_i}  J_{eta_i}]) != {0}`` for some finger ``i`` (``J_{f_i}`` over the
  joints ``q_i`` of its own chain): the extended finger can move while the object is locked.
- **indeterminate**: ``null([-J_eta  W^T]) != {0}``: the object (and the passive joints) can move
  while every active joint is locked; the motion is then decided by dynamics, not kinematics.
  Since each ``J_{eta_i}`` has full column rank for point contacts, such a motion always moves
  the object.
- **determinate** otherwise: the object pose follows from the active joints alone.

Counting the degrees of freedom (the paper's "20 DOFs, 9 closed-chain constraints, 11 DOFs
left" for the case study) is made as follows:

- ``n_dof = n_q + n_eta`` (active + passive joints);
- the ``N t`` rows of eq. (14) also determine the object twist, whose ``t`` components are
  not joints: eliminating ``v_o`` (``W^T`` has full column rank ``t``) leaves
  ``n_constraints = rank([J~  -W^T]) - rank(W^T)`` independent closed-chain constraints on
  ``(q_dot, eta_dot)``;
- ``n_free = n_dof - n_constraints`` joint velocities remain (the dimension of the space of
  joint motions compatible with the closed chain; the object twist follows from them).

Ranks are numerical: singular values below ``rank_tol * sigma_max`` count as zero.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hqp_dex.contact.grasp_system import GraspState, GraspSystem

FloatArray = NDArray[np.float64]

__all__ = ["GraspAnalysis", "analyse_grasp", "analyse_matrices", "null_space", "rank"]


@dataclass(frozen=True)
class GraspAnalysis:
    """Degree-of-freedom counts and classification of a grasp (section 2.3).

    Attributes:
        n_active: Active joints ``n_q``.
        n_passive: Passive joints ``n_eta``.
        n_dof: ``n_q + n_eta``.
        n_rows: Rows of eq. (14), ``N t``.
        object_dof: ``rank(W^T)`` (the twist size ``t`` for a valid grasp).
        n_constraints: Independent closed-chain constraints on the joint velocities.
        n_free: ``n_dof - n_constraints``.
        finger_redundancy: Per finger, ``dim null([J_{f_i}  J_{eta_i}])``.
        finger_chain_redundancy: Per finger, ``dim null(J_{f_i})`` (the arm/finger chain alone).
        passive_null: Per finger, ``dim null(J_{eta_i})`` (0 for point contacts).
        indeterminacy: ``dim null([-J_eta  W^T])``.
        indeterminate_twists: Orthonormal basis of the object twists of those motions,
            ``(indeterminacy, t)``.
    """

    n_active: int
    n_passive: int
    n_dof: int
    n_rows: int
    object_dof: int
    n_constraints: int
    n_free: int
    finger_redundancy: tuple[int, ...]
    finger_chain_redundancy: tuple[int, ...]
    passive_null: tuple[int, ...]
    indeterminacy: int
    indeterminate_twists: FloatArray

    @property
    def redundant(self) -> bool:
        return any(r > 0 for r in self.finger_redundancy)

    @property
    def indeterminate(self) -> bool:
        return self.indeterminacy > 0

    @property
    def determinate(self) -> bool:
        return not self.indeterminate

    @property
    def classification(self) -> str:
        """``"determinate"`` or ``"indeterminate"``, with ``", redundant"`` when it is."""
        kind = "indeterminate" if self.indeterminate else "determinate"
        return f"{kind}, redundant" if self.redundant else kind

    def report(self) -> str:
        """A few lines stating the counts and how they are made."""
        lines = [
            f"active joints n_q = {self.n_active}, passive joints n_eta = {self.n_passive}: "
            f"{self.n_dof} DOF",
            f"eq. (14): {self.n_rows} rows, which also fix the object twist "
            f"(rank W^T = {self.object_dof})",
            f"closed-chain constraints = rank([J~ -W^T]) - rank(W^T) = {self.n_constraints}",
            f"DOF left = {self.n_dof} - {self.n_constraints} = {self.n_free}",
            f"per finger dim null([J_f J_eta]) = {list(self.finger_redundancy)} -> "
            f"{'redundant' if self.redundant else 'not redundant'}",
            f"dim null([-J_eta W^T]) = {self.indeterminacy} -> "
            f"{'indeterminate' if self.indeterminate else 'determinate'}",
        ]
        return "\n".join(lines)


def rank(M: FloatArray, rank_tol: float = 1e-9) -> int:
    """Numerical rank: singular values above ``rank_tol * sigma_max``."""
    if M.size == 0:
        return 0
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > rank_tol * max(float(s[0]), 1e-300)))


def null_space(M: FloatArray, rank_tol: float = 1e-9) -> FloatArray:
    """Orthonormal basis of ``null(M)`` as columns, ``(cols, dim null)``."""
    if M.shape[0] == 0:
        return np.eye(M.shape[1])
    _, s, Vt = np.linalg.svd(M)
    r = int(np.sum(s > rank_tol * max(float(s[0]), 1e-300))) if s.size else 0
    return np.array(Vt[r:].T)


def analyse_matrices(
    J: FloatArray,
    J_eta_blocks: Sequence[FloatArray],
    G_blocks: Sequence[FloatArray],
    chains: Sequence[NDArray[np.int64]],
    *,
    rank_tol: float = 1e-9,
) -> GraspAnalysis:
    """Classify a grasp from its matrices.

    Args:
        J: Stacked finger Jacobians, ``(N t, n_q)``.
        J_eta_blocks: Per finger ``J_{eta_i}``, ``(t, n_{c_i})``.
        G_blocks: Per finger ``G_i``, ``(t, t)``.
        chains: Per finger, indices of the joints of its chain (columns of ``J``).
        rank_tol: Relative tolerance of the numerical ranks.
    """
    N = len(G_blocks)
    t = G_blocks[0].shape[0]
    nq = J.shape[1]
    n_eta = sum(b.shape[1] for b in J_eta_blocks)
    J_eta = np.zeros((N * t, n_eta))
    col = 0
    for i, b in enumerate(J_eta_blocks):
        J_eta[i * t : (i + 1) * t, col : col + b.shape[1]] = b
        col += b.shape[1]
    Wt = np.vstack([G.T for G in G_blocks])  # (N t, t)
    A = np.hstack([J, J_eta, -Wt])
    r_w = rank(Wt, rank_tol)
    n_constraints = rank(A, rank_tol) - r_w
    red, chain_red, pnull = [], [], []
    for i in range(N):
        Jf = J[i * t : (i + 1) * t][:, chains[i]]
        Je = J_eta_blocks[i]
        red.append(Jf.shape[1] + Je.shape[1] - rank(np.hstack([Jf, Je]), rank_tol))
        chain_red.append(Jf.shape[1] - rank(Jf, rank_tol))
        pnull.append(Je.shape[1] - rank(Je, rank_tol))
    ns = null_space(np.hstack([-J_eta, Wt]), rank_tol)
    twists = ns[n_eta:, :].T
    if twists.size:
        # orthonormal basis of the object-twist parts
        u, s, _ = np.linalg.svd(twists.T, full_matrices=False)
        twists = u[:, s > rank_tol * max(float(s[0]), 1e-300)].T
    return GraspAnalysis(
        n_active=nq,
        n_passive=n_eta,
        n_dof=nq + n_eta,
        n_rows=N * t,
        object_dof=r_w,
        n_constraints=n_constraints,
        n_free=nq + n_eta - n_constraints,
        finger_redundancy=tuple(int(v) for v in red),
        finger_chain_redundancy=tuple(int(v) for v in chain_red),
        passive_null=tuple(int(v) for v in pnull),
        indeterminacy=int(ns.shape[1]),
        indeterminate_twists=np.asarray(twists).reshape(-1, t),
    )


def analyse_grasp(
    system: GraspSystem, state: GraspState, *, rank_tol: float = 1e-9
) -> GraspAnalysis:
    """Classify the grasp of ``system`` at ``state`` (see :func:`analyse_matrices`)."""
    system.check_state(state)
    k = system.evaluate(state)
    t = system.dim_twist
    blocks_eta = [k.J_eta[i * t : (i + 1) * t, s] for i, s in enumerate(system.eta_slices)]
    blocks_G = [k.G[i * t : (i + 1) * t, i * t : (i + 1) * t] for i in range(system.N)]
    chains = [system.robot.chain(f.frame) for f in system.fingers]
    return analyse_matrices(k.J.copy(), blocks_eta, blocks_G, chains, rank_tol=rank_tol)
