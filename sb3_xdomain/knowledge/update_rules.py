"""The update rules of ``L`` and ``Ψ_g`` (paper §5.2, "Learning the Policy"), from the group statistics.

``"gradient"``: the paper's eq. 6 and 7, derived again from eq. 5 (the printed versions are half the gradient and
written as increments to subtract; docs/design.md §2),

    ∂ê/∂L   = Σ_g (1/|G_g|) Σ_t −2 Ψ_gᵀ Γ_t (α_t − Ψ_g L s_t) s_tᵀ + 2 μ3 L
    ∂ê/∂Ψ_g = (1/|G_g|) Σ_t −2 Γ_t (α_t − Ψ_g L s_t)(L s_t)ᵀ + 2 μ2 Ψ_g;

a step is ``L ← L − η_L ∂ê/∂L``, then ``Ψ_g ← Ψ_g − η_Ψ ∂ê/∂Ψ_g`` at the new ``L``, with ``η = 1/λ_max`` of the
block's Hessian unless given. ``"exact"``: ê is quadratic in ``L`` for fixed ``Ψ, s`` and in ``Ψ_g`` for fixed
``L, s``; the block minimisers solve

    [Σ_g (1/|G_g|) (I_k ⊗ Ψ_g)ᵀ A_g (I_k ⊗ Ψ_g) + μ3 I] vec(L) = Σ_g (1/|G_g|) (I_k ⊗ Ψ_g)ᵀ b_g
    [(L ⊗ I) A_g (Lᵀ ⊗ I) / |G_g| + μ2 I] vec(Ψ_g)       = (L ⊗ I) b_g / |G_g|,

each as a proximal step ``argmin ê + ρ ||X − X_prev||²_F`` with ``ρ = damping`` (docs/design.md §2 explains why
the undamped solve collapses the basis).

A rule is a function ``(kb, group, L, psis, update_L, update_psi) -> (L, Ψ_g)`` doing one (L, then Ψ_g) step on
temporaries (``psis``: every group's current Ψ, the L step uses them all); a new rule is added to
:data:`UPDATE_RULES`. After a step of ``L``, :func:`basis_steps` also solves the Ψ of every other group again at the
new ``L`` (a shared ``L`` moves every group's basis; docs/prior.md).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable

import numpy as np
import scipy.linalg

from sb3_xdomain.knowledge.guards import all_finite, library_error, too_large
from sb3_xdomain.knowledge.statistics import KnowledgeState, mat, vec


def basis_gradient(kb: KnowledgeState, group: str, L: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """``∂/∂B_g`` of the group's data term: ``(2/|G_g|)(mat(A_g vec B) − mat(b_g))``, ``(d_g, k)``."""
    stats = kb.statistics_[group]
    d_g, k = psi.shape[0], kb.n_components
    if stats.n == 0:
        return np.zeros((d_g, k))
    # Σ_t Γ_t B s_t s_tᵀ = mat(A_g vec(B)),  Σ_t Γ_t α_t s_tᵀ = mat(b_g)   (docs/design.md §2)
    return 2.0 * (mat(stats.A @ vec(psi @ L), d_g, k) - mat(stats.b, d_g, k)) / stats.n


def gradient_L(kb: KnowledgeState, L: np.ndarray, psis: dict[str, np.ndarray]) -> np.ndarray:
    """∂ê/∂L (eq. 6, re-derived), ``(d, k)``."""
    grad = 2.0 * kb.mu3 * L
    for group, psi in psis.items():
        grad = grad + psi.T @ basis_gradient(kb, group, L, psi)
    return grad


def objective_gradients(kb: KnowledgeState) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``∂ê/∂L`` and ``{group: ∂ê/∂Ψ_g}`` at the current state (zero ``Ψ`` gradients for ``fixed_projection``)."""
    grad_psi = {g: np.zeros_like(p) if kb.fixed_projection else gradient_psi(kb, g, kb.L_, p)
                for g, p in kb.psi_.items()}
    return gradient_L(kb, kb.L_, kb.psi_), grad_psi


def gradient_psi(kb: KnowledgeState, group: str, L: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """∂ê/∂Ψ_g (eq. 7, re-derived), ``(d_g, d)``."""
    return basis_gradient(kb, group, L, psi) @ L.T + 2.0 * kb.mu2 * psi


def system_L(kb: KnowledgeState, psis: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``M, r`` of ``M vec(L) = r``, the exact L-solve: ê = vec(L)ᵀ M vec(L) − 2 rᵀ vec(L) + const."""
    d, k = kb.latent_dim_, kb.n_components
    M = kb.mu3 * np.eye(d * k)
    r = np.zeros(d * k)
    for group, psi in psis.items():
        stats = kb.statistics_[group]
        if stats.n == 0:
            continue
        d_g = psi.shape[0]
        A4 = stats.A.reshape(k, d_g, k, d_g)
        # (I_k ⊗ Ψ)ᵀ A_g (I_k ⊗ Ψ): block (i, j) is Ψᵀ A_g[i, j] Ψ
        M += np.einsum("pa,ipjq,qb->iajb", psi, A4, psi, optimize=True).reshape(d * k, d * k) / stats.n
        # (I_k ⊗ Ψ)ᵀ b_g = vec(Ψᵀ mat(b_g))
        r += vec(psi.T @ mat(stats.b, d_g, k)) / stats.n
    return M, r


def system_psi(kb: KnowledgeState, group: str, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``M, r`` of ``M vec(Ψ_g) = r``, the exact Ψ-solve."""
    stats = kb.statistics_[group]
    d_g, d, k = kb.param_dims_[group], kb.latent_dim_, kb.n_components
    A4 = stats.A.reshape(k, d_g, k, d_g)
    # (L ⊗ I) A_g (Lᵀ ⊗ I): entry ((a, p), (b, q)) is Σ_ij L[a, i] A_g[(i, p), (j, q)] L[b, j]
    M = np.einsum("ai,ipjq,bj->apbq", L, A4, L, optimize=True).reshape(d * d_g, d * d_g) / stats.n
    M += kb.mu2 * np.eye(d * d_g)
    # (L ⊗ I) b_g = vec(mat(b_g) Lᵀ)
    r = vec(mat(stats.b, d_g, k) @ L.T) / stats.n
    return M, r


def auto_step(M: np.ndarray) -> float:
    """1 / Lipschitz constant of a block: ê is vᵀ M v − 2 rᵀ v + const in it, so its Hessian is 2M."""
    symmetric = 0.5 * (M + M.T)
    if not all_finite(symmetric):
        raise too_large("the curvature of ê that sets the automatic gradient step")
    try:
        lam = float(np.linalg.eigvalsh(symmetric)[-1])
    except np.linalg.LinAlgError as error:
        raise library_error("the eigenvalues of the curvature of ê (automatic gradient step)", error) from error
    return 1.0 / (2.0 * lam) if lam > 0 else 0.0


def exact_step(
    kb: KnowledgeState, group: str, L: np.ndarray, psis: dict[str, np.ndarray], update_L: bool, update_psi: bool
) -> tuple[np.ndarray, np.ndarray]:
    """
    One damped exact block solve of ``L`` (at every group's Ψ in ``psis``), then of ``Ψ_g`` at the new ``L``: each
    the proximal ``argmin_v vᵀ M v − 2 rᵀ v + ρ ||v − v_prev||²`` (``ρ`` = ``damping``; 0: the exact block minimum)
    of a symmetric PSD ``M``, by Cholesky, or the minimum-norm least squares if ``M`` is singular.

    The two solves are one loop, not a helper called twice, so that the solve is the second frame below
    :meth:`KnowledgeBase.update_basis` (``docs/design.md``, "One round, top to bottom").
    """
    d, k, d_g = kb.latent_dim_, kb.n_components, kb.param_dims_[group]
    psi = psis[group]
    for what in [name for name, wanted in (("L", update_L), ("Ψ", update_psi)) if wanted]:
        # Ψ's system is built at the L just solved.
        M, r = system_L(kb, psis) if what == "L" else system_psi(kb, group, L)
        if kb.damping != 0.0:
            M, r = M + kb.damping * np.eye(M.shape[0]), r + kb.damping * vec(L if what == "L" else psi)
        M = 0.5 * (M + M.T)
        if not all_finite(M, r):
            raise too_large(f"the system of the exact {what} solve")
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
                x = scipy.linalg.solve(M, r, assume_a="pos", check_finite=False)
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning, ValueError):
            # singular or not numerically PD (μ = 0 and no data in some direction): least squares, min-norm
            try:
                x = scipy.linalg.lstsq(M, r, check_finite=False)[0]
            except (np.linalg.LinAlgError, ValueError, ArithmeticError) as error:
                raise library_error(f"the least-squares {what} solve", error) from error
        if not np.all(np.isfinite(x)):
            raise ValueError(f"the exact {what} solve produced NaN/inf; the statistics are badly scaled")
        if what == "L":
            L = mat(x, d, k)
        else:
            psi = mat(x, d_g, d)
    return L, psi


def gradient_step(
    kb: KnowledgeState, group: str, L: np.ndarray, psis: dict[str, np.ndarray], update_L: bool, update_psi: bool
) -> tuple[np.ndarray, np.ndarray]:
    """One gradient step of ``L`` (eq. 6, at every group's Ψ in ``psis``), then of ``Ψ_g`` (eq. 7) at the new ``L``."""
    psi = psis[group]
    if update_L:
        M, _ = system_L(kb, psis)
        step = kb.learning_rate_L if kb.learning_rate_L is not None else auto_step(M)
        L = L - step * gradient_L(kb, L, psis)
    if update_psi:
        M, _ = system_psi(kb, group, L)
        step = kb.learning_rate_psi if kb.learning_rate_psi is not None else auto_step(M)
        psi = psi - step * gradient_psi(kb, group, L, psi)
    return L, psi


UpdateRule = Callable[[KnowledgeState, str, np.ndarray, dict[str, np.ndarray], bool, bool],
                      tuple[np.ndarray, np.ndarray]]

#: Rule name (the knowledge base's ``update_rule``) → one (L, Ψ_g) step.
UPDATE_RULES: dict[str, UpdateRule] = {"exact": exact_step, "gradient": gradient_step}


def basis_steps(
    kb: KnowledgeState, group: str, L: np.ndarray, psi: np.ndarray, update_L: bool, update_psi: bool,
    refit_others: bool | None = None,
) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """``n_gradient_steps`` steps of the knowledge base's rule on temporaries; raises on NaN/inf.

    Each step updates ``L`` (if ``update_L``), then ``Ψ_g`` at the new ``L`` (if ``update_psi``) and, if ``L`` was
    stepped and ``refit_others`` (default: ``update_psi``), the ``Ψ_h`` of every *other* group that has non-zero
    codes (:func:`refit_groups`): ``L`` is shared, so a step taken for group g changes every ``B_h = Ψ_h L`` too,
    and a group whose ``Ψ_h`` is not solved again keeps a basis its codes no longer fit (docs/prior.md, "Why a
    prior could be catastrophic").

    :return: the new ``L`` and the new projections, ``{group: Ψ}`` (``group`` always; the other groups when
        refitted)
    """
    rule = UPDATE_RULES[kb.update_rule]
    psis = {**kb.psi_, group: psi}
    refit_others = update_psi if refit_others is None else refit_others
    others = refit_groups(kb, group) if update_L and refit_others and not kb.fixed_projection else []
    for _ in range(kb.n_gradient_steps):
        L, psis[group] = rule(kb, group, L, psis, update_L, update_psi)
        for other in others:
            psis[other] = rule(kb, other, L, psis, False, True)[1]
        if not (np.all(np.isfinite(L)) and all(np.all(np.isfinite(psis[g])) for g in (group, *others))):
            if kb.update_rule != "gradient" or (kb.learning_rate_L is None and kb.learning_rate_psi is None):
                raise too_large(f"the {kb.update_rule} update of L/Ψ")
            raise ValueError(
                f"the {kb.update_rule} update of L/Ψ diverged (NaN/inf); lower learning_rate_L / "
                "learning_rate_psi or leave them None (automatic)"
            )
    return L, {g: psis[g] for g in (group, *others)}


def refit_groups(kb: KnowledgeState, group: str) -> list[str]:
    """The groups other than ``group`` whose ``Ψ_h`` follows a step of ``L``: those with a non-zero code (a
    group whose codes are all zero has a data term that does not depend on ``Ψ_h``, as in ``update_basis``)."""
    return [other for other, stats in kb.statistics_.items() if other != group and stats.l1 > 0]
