"""Per-group sufficient statistics of the knowledge base's objective (paper eq. 5; docs/design.md §2).

With the *column-major* vec of the ``(d_g, k)`` basis ``B_g = Ψ_g L`` (``B.reshape(-1, order="F")``) and
``vec(Γ M s sᵀ) = (s sᵀ ⊗ Γ) vec(M)``, each group keeps

    A_g = Σ_t (s_t s_tᵀ) ⊗ Γ_t,   b_g = Σ_t vec(Γ_t α_t s_tᵀ) = Σ_t s_t ⊗ (Γ_t α_t),
    c_g = Σ_t α_tᵀ Γ_t α_t,       l_g = Σ_t ||s_t||₁,        s_g = Σ_t s_t,        |G_g|

so that ``Σ_t ||α_t − B s_t||²_{Γ_t} = c_g − 2 vec(B)ᵀ b_g + vec(B)ᵀ A_g vec(B)``: the objective, both gradients and
both exact solves need no sum over tasks, and a round costs the same at T = 10 or T = 10 000 tasks. When a task is
observed again or re-encoded its old contribution is subtracted before the new one is added (as ELLA does).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

#: The statistics whose accumulated magnitude :attr:`GroupStatistics.bound` keeps, in its order.
BOUND_NAMES = ("A", "b", "c", "l1", "s")


def contribution_bound(
    bound: np.ndarray, alpha: np.ndarray, hessian: np.ndarray, code: np.ndarray, hessian_alpha: np.ndarray
) -> np.ndarray:
    """``bound`` plus the largest |entry| of one task's contribution to A, b, c, l1, s (capped at the largest float, so
    that it stays finite); the contribution itself is not formed."""
    with np.errstate(over="ignore", invalid="ignore"):
        code_max = float(np.abs(code).max(initial=0.0))
        increment = np.array([
            code_max * code_max * float(np.abs(hessian).max(initial=0.0)),
            code_max * float(np.abs(hessian_alpha).max(initial=0.0)),
            abs(float(alpha @ hessian_alpha)),
            float(np.abs(code).sum()),
            code_max,
        ])
        total = bound + increment
    return np.where(np.isfinite(total), total, np.finfo(np.float64).max)


def vec(matrix: np.ndarray) -> np.ndarray:
    """Column-major vec (docs/design.md §2)."""
    return matrix.reshape(-1, order="F")


def mat(vector: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """The inverse of :func:`vec`."""
    return vector.reshape((rows, cols), order="F")


@dataclass
class GroupStatistics:
    """The sufficient statistics of one group (see the module docstring)."""

    A: np.ndarray  # (k d_g, k d_g)  Σ (s sᵀ) ⊗ Γ
    b: np.ndarray  # (k d_g,)        Σ s ⊗ (Γ α)
    c: float  # Σ αᵀ Γ α
    l1: float  # Σ ||s||₁
    n: int  # |G_g|
    s: np.ndarray  # (k,)  Σ s_t, the group's code sum (its prior code s̄_g = s / n)
    # (5,) for A, b, c, l1, s: the sum over every add and removal of the largest |entry| of the contribution. It
    # bounds the rounding error that subtracting old contributions leaves (a state is checked against it at load);
    # never reset, as the knowledge base's code sum over all groups keeps the residue of the same codes.
    bound: np.ndarray = field(default_factory=lambda: np.zeros(len(BOUND_NAMES)))

    @classmethod
    def zeros(cls, n_components: int, param_dim: int) -> GroupStatistics:
        size = n_components * param_dim
        return cls(A=np.zeros((size, size)), b=np.zeros(size), c=0.0, l1=0.0, n=0, s=np.zeros(n_components))

    def copy(self) -> GroupStatistics:
        return GroupStatistics(A=self.A.copy(), b=self.b.copy(), c=self.c, l1=self.l1, n=self.n, s=self.s.copy(),
                               bound=self.bound.copy())

    def add(self, alpha: np.ndarray, hessian: np.ndarray, code: np.ndarray, sign: float) -> None:
        """Add (``sign=+1``) or remove (``-1``) one task's contribution, in place."""
        hessian_alpha = hessian @ alpha
        if np.any(code):
            self.A += sign * np.kron(np.outer(code, code), hessian)
            self.b += sign * np.kron(code, hessian_alpha)
        self.c += sign * float(alpha @ hessian_alpha)
        self.l1 += sign * float(np.abs(code).sum())
        self.s = self.s + sign * code
        self.n += int(sign)
        self.bound = contribution_bound(self.bound, alpha, hessian, code, hessian_alpha)
        if self.n == 0:  # no task left: drop the rounding residue of the subtractions
            self.A[:] = 0.0
            self.b[:] = 0.0
            self.c = 0.0
            self.l1 = 0.0
            self.s[:] = 0.0
        self.l1 = max(self.l1, 0.0)

    def is_finite(self) -> bool:
        """Whether every statistic is finite (an overflow shows here first)."""
        return bool(
            np.all(np.isfinite(self.A)) and np.all(np.isfinite(self.b)) and np.isfinite(self.c)
            and np.isfinite(self.l1) and np.all(np.isfinite(self.s))
        )


class KnowledgeState(Protocol):
    """What the update rules, the checks and the persistence functions read of a knowledge base (its parameters
    and learned attributes, see :class:`~sb3_xdomain.knowledge.knowledge_base.KnowledgeBase`)."""

    n_components: int
    latent_dim: int | None
    mu1: float
    mu2: float
    mu3: float
    update_rule: str
    learning_rate_L: float | None
    learning_rate_psi: float | None
    n_gradient_steps: int
    damping: float
    psi_init: str
    fixed_projection: bool
    lasso_max_iter: int
    lasso_tol: float
    code_prior: str
    descriptor_mode: str
    descriptor_weight: float
    loss_checks: int
    L_: np.ndarray
    latent_dim_: int
    psi_: dict[str, np.ndarray]
    param_dims_: dict[str, int]
    statistics_: dict[str, GroupStatistics]
    task_groups_: dict[str, str]
    alphas_: dict[str, np.ndarray]
    hessians_: dict[str, np.ndarray]
    codes_: dict[str, np.ndarray]
    nnz_counts_: np.ndarray
    code_sum_: np.ndarray
    descriptors_: dict[str, np.ndarray]
    rng_: np.random.Generator

    @property
    def is_initialised(self) -> bool: ...

    def has_group(self, group: str) -> bool: ...

    def has_task(self, task: str) -> bool: ...

    def get_params(self) -> dict[str, Any]: ...


def explicit_statistics(
    n_components: int,
    param_dims: dict[str, int],
    task_groups: dict[str, str],
    alphas: dict[str, np.ndarray],
    hessians: dict[str, np.ndarray],
    codes: dict[str, np.ndarray],
) -> tuple[dict[str, GroupStatistics], np.ndarray, np.ndarray]:
    """
    The statistics rebuilt by summing over the tasks (cost grows with the number of tasks).

    :return: the statistics of every group, the per-column count of non-zero codes, and Σ_t s_t over all tasks
    """
    statistics = {g: GroupStatistics.zeros(n_components, d) for g, d in param_dims.items()}
    nnz_counts = np.zeros(n_components, dtype=np.int64)
    code_sum = np.zeros(n_components)
    for task, group in task_groups.items():
        code = codes[task]
        statistics[group].add(alphas[task], hessians[task], code, +1.0)
        nnz_counts += code != 0
        code_sum += code
    return statistics, nnz_counts, code_sum


def sqrt_factor(hessian: np.ndarray) -> np.ndarray:
    """``U`` with ``Γ = U Uᵀ``: the Cholesky factor, or ``V √λ`` for a PSD Γ that is numerically singular."""
    try:
        return np.linalg.cholesky(hessian)
    except np.linalg.LinAlgError:
        eigenvalues, eigenvectors = np.linalg.eigh(hessian)
        # Clipping the tiny negative eigenvalues of a PSD Γ avoids the complex square roots of a naive sqrtm
        # (a pitfall of public implementations, docs/design.md §2); a clearly indefinite Γ was refused by validation.
        return eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


def explicit_objective(kb: KnowledgeState, regularisation: float) -> float:
    """ê of eq. 5 summed task by task (the statistics' shortcut checked against it in the tests)."""
    if not kb.is_initialised:
        return 0.0
    value = regularisation
    for group, psi in kb.psi_.items():
        members = [t for t, g in kb.task_groups_.items() if g == group]
        if not members:
            continue
        basis = psi @ kb.L_
        total = 0.0
        for task in members:
            residual = kb.alphas_[task] - basis @ kb.codes_[task]
            total += float(residual @ kb.hessians_[task] @ residual) + kb.mu1 * float(np.abs(kb.codes_[task]).sum())
        value += total / len(members)
    return float(value)


def regularisation(kb: KnowledgeState) -> float:
    """``μ3 ||L||²_F + μ2 Σ_g ||Ψ_g||²_F`` of eq. 5 (without the constant ``μ2 ||I||²`` of PG-ELLA's fixed Ψ)."""
    value = kb.mu3 * float(np.sum(kb.L_**2))
    if not kb.fixed_projection:
        value += kb.mu2 * sum(float(np.sum(p**2)) for p in kb.psi_.values())
    return value


def statistics_objective(kb: KnowledgeState) -> float:
    """ê of eq. 5 from the per-group statistics (:meth:`KnowledgeBase.objective`); 0 before the first group."""
    if not kb.is_initialised:
        return 0.0
    value = regularisation(kb)
    for group, stats in kb.statistics_.items():
        if stats.n == 0:
            continue
        vb = vec(kb.psi_[group] @ kb.L_)
        data = stats.c - 2.0 * float(vb @ stats.b) + float(vb @ stats.A @ vb)
        value += (max(data, 0.0) + kb.mu1 * stats.l1) / stats.n
    return float(value)
