"""Encoding a task in a basis: the Lasso of paper §5.2, the fitted projection of a new group, revived columns.

**Lasso** (§5.2). With ``Γ_t = U Uᵀ`` (Cholesky), ``s_t = argmin ||Uᵀ α_t − Uᵀ B_g s||² + μ1 ||s||₁``; scikit-learn
minimises ``(1/(2n)) ||y − X w||² + a ||w||₁``, hence ``a = μ1 / (2 d_g)``, ``fit_intercept=False``. ``Lasso``
(coordinate descent) first; should it not converge (nearly collinear columns), ``LassoLars`` (the exact homotopy,
same objective) and the code with the lower objective is kept.

**Prior-centred encoding** (``docs/prior.md``). With a centre ``c`` (the group's mean code ``s̄_g``) the penalty
is ``μ1 ||s − c||₁``; substituting ``s = c + u`` gives an ordinary Lasso in ``u`` of the residual ``α − B c``.

**Γ_t is local** (``docs/prior.md``). ``||α_t − θ||²_Γ`` is the second-order expansion of the task's loss at α_t; a
code whose ``θ = B_g s`` lies far along a direction in which the loss is flat *at α_t* may lose the task (a gain
shrunk until it no longer stabilises). :func:`secant_correction` raises Γ_t along ``θ − α_t`` when the base
learner's own estimate of the loss at θ (``PolicyGradientResult.excess_loss``) says the quadratic underestimates it.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import Lasso, LassoLars

from sb3_xdomain.knowledge.guards import LIBRARY_ERRORS, all_finite, library_error, too_large
from sb3_xdomain.knowledge.statistics import sqrt_factor


def _lars_code(X: np.ndarray, y: np.ndarray, penalty: float) -> np.ndarray:
    # Coordinate descent crawls when the columns of Uᵀ B_g are nearly collinear (cond ~ 10², seen with real Γ_t).
    # scikit-learn's LARS solves the same Lasso exactly along its homotopy path in about k steps.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        lars = LassoLars(alpha=penalty, fit_intercept=False, fit_path=False, max_iter=max(500, 10 * X.shape[1]))
        lars.fit(X, y)
    return np.asarray(lars.coef_, dtype=np.float64).reshape(-1)


def lasso_code(
    alpha: np.ndarray,
    hessian: np.ndarray,
    basis: np.ndarray,
    mu1: float,
    centre: np.ndarray | None = None,
    max_iter: int = 10_000,
    tol: float = 1e-10,
    extra_rows: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """
    ``argmin_s ||Uᵀ α − Uᵀ B s||² + ||y_D − X_D s||² + μ1 ||s − c||₁`` with ``Γ = U Uᵀ`` (paper §5.2; the second
    term only with ``extra_rows``, a descriptor's rows of :mod:`~sb3_xdomain.knowledge.descriptors`).

    :param alpha: ``(d_g,)`` the task's α_t
    :param hessian: ``(d_g, d_g)`` its Γ_t
    :param basis: ``(d_g, k)`` the basis ``B_g = Ψ_g L``
    :param mu1: the weight μ1 of the ℓ1 penalty
    :param centre: the centre ``c`` of the penalty (``None``: 0, the paper)
    :param max_iter: ``max_iter`` of scikit-learn's ``Lasso``
    :param tol: ``tol`` of scikit-learn's ``Lasso``
    :param extra_rows: ``(X_D, y_D)`` rows stacked under the policy's (``None``: none)
    :return: the code ``s``, ``(k,)``
    :raises ValueError: if the Lasso returns a non-finite code, or its numbers overflow (a library's error included)
    """
    if centre is not None:
        with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
            shifted = None if extra_rows is None else (extra_rows[0], extra_rows[1] - extra_rows[0] @ centre)
            code = centre + lasso_code(alpha - basis @ centre, hessian, basis, mu1, None, max_iter, tol, shifted)
        if not all_finite(code):
            raise too_large("the prior-centred Lasso code")
        return code
    n_components = basis.shape[1]
    try:
        factor = sqrt_factor(hessian)
    except LIBRARY_ERRORS as error:
        raise library_error("the square root U of Γ (Γ = U Uᵀ) for the Lasso", error) from error
    with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
        X = factor.T @ basis
        y = factor.T @ alpha
        if extra_rows is not None:
            X, y = np.vstack([X, extra_rows[0]]), np.concatenate([y, extra_rows[1]])
    if not all_finite(X, y):
        raise too_large("the Lasso's design Uᵀ B_g or target Uᵀ α")
    if not np.any(X) or not np.any(y):
        return np.zeros(n_components)
    # scikit-learn minimises (1/(2n))||y − Xw||² + a||w||₁: dividing our objective by 2n gives a = μ1/(2n).
    penalty = mu1 / (2 * X.shape[0])
    lasso = Lasso(alpha=penalty, fit_intercept=False, max_iter=max_iter, tol=tol)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        try:
            lasso.fit(X, y)
        except LIBRARY_ERRORS as error:
            raise library_error("scikit-learn's Lasso", error) from error
    for other in caught:
        if not issubclass(other.category, ConvergenceWarning):
            warnings.warn(other.message, other.category, stacklevel=2)
    code = np.asarray(lasso.coef_, dtype=np.float64).reshape(-1).copy()
    if any(issubclass(w.category, ConvergenceWarning) for w in caught):
        code = _refined_code(X, y, mu1, penalty, code)
    if not np.all(np.isfinite(code)):
        raise ValueError("the Lasso returned a non-finite code; Γ or α is badly scaled")
    return code


def _refined_code(X: np.ndarray, y: np.ndarray, mu1: float, penalty: float, code: np.ndarray) -> np.ndarray:
    """
    Coordinate descent's ``code`` of ``||y − X s||² + μ1 ||s||₁``, or LARS's where coordinate descent did not
    converge and LARS's is at least as good on that objective.
    """
    try:
        candidate = _lars_code(X, y, penalty)
    except Exception:  # LARS only refines coordinate descent's code: it overflows on huge columns, and
        # LAPACK's own error (scipy's _flapack.error, no ValueError) comes out of its Cholesky updates
        return code

    def lasso_objective(w: np.ndarray) -> float:
        with np.errstate(over="ignore", invalid="ignore"):  # inf loses the comparison below
            return float(np.sum((y - X @ w) ** 2) + mu1 * np.abs(w).sum())

    if np.all(np.isfinite(candidate)) and lasso_objective(candidate) <= lasso_objective(code):
        return candidate.copy()
    return code


#: The encoding is checked when the base learner's loss at θ exceeds the quadratic ``||θ − α||²_Γ`` this many times.
LOSS_CHECK_FACTOR = 2.0


def secant_correction(hessian: np.ndarray, step: np.ndarray, loss: float,
                      factor: float = LOSS_CHECK_FACTOR) -> np.ndarray | None:
    """
    Γ raised along ``step = θ − α`` so that the quadratic ``stepᵀ Γ' step`` meets ``loss``, the base learner's own
    estimate of what acting with θ instead of α costs (a secant condition, as quasi-Newton updates impose one); the
    curvature along ``step`` is raised at most to Γ's largest eigenvalue, so that one bad point cannot make the task
    outweigh the rest of its group in the basis update. Only ``u uᵀ`` (``u = step/||step||``) is added: Γ stays
    symmetric positive definite and unchanged in every direction orthogonal to ``step``.

    :param hessian: ``(d_g, d_g)`` Γ_t
    :param step: ``(d_g,)`` ``θ − α_t`` for the encoded θ
    :param loss: the learner's loss at θ in Γ's units (``inf``: θ fails in the learner's model)
    :param factor: correct only when ``loss > factor · stepᵀ Γ step``
    :return: the corrected Γ, or ``None`` when the quadratic is close enough (or the step is zero, or the loss NaN)
    """
    squared_norm = float(step @ step)
    quadratic = float(step @ hessian @ step)
    if squared_norm == 0.0 or not loss > factor * quadratic:
        return None
    curvature = quadratic / squared_norm
    target = min(loss / squared_norm, float(np.linalg.eigvalsh(hessian)[-1]))
    if target <= curvature:
        return None
    direction = step / math.sqrt(squared_norm)
    corrected = hessian + (target - curvature) * np.outer(direction, direction)
    return 0.5 * (corrected + corrected.T)


def fit_projection(psi: np.ndarray, L: np.ndarray, alpha: np.ndarray, candidates: list[np.ndarray]) -> np.ndarray:
    """
    ``psi_init="fit"``: the minimum-norm correction ``Ψ ← Ψ + (α − Ψ v) vᵀ / vᵀv``, ``v = L s``, that makes
    ``Ψ L s = α`` exact, with ``s`` the first candidate code whose ``L s`` is not zero (``Ψ`` unchanged if none).

    :param psi: ``(d_g, d)`` the group's projection
    :param L: ``(d, k)`` the repository
    :param alpha: ``(d_g,)`` the group's first α_t
    :param candidates: codes to try, best first
    :return: the corrected projection
    """
    tiny = 1e-12 * max(1.0, float(np.linalg.norm(L)))
    for code in candidates:
        v = L @ code
        vv = float(v @ v)
        if math.sqrt(vv) > tiny:
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
                fitted = psi + np.outer(alpha - psi @ v, v) / vv
            if not all_finite(fitted):
                raise too_large("the fitted projection Ψ_g of a new group (psi_init='fit')")
            return fitted
    return psi


def revive_columns(L: np.ndarray, dead: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, int]:
    """
    ``L`` with its ``dead`` columns drawn again (ELLA, Ruvolo & Eaton 2013): unit-norm random directions scaled to
    the mean norm of the live columns.

    :param L: ``(d, k)`` the repository (not changed)
    :param dead: ``(k,)`` boolean, the columns no task uses
    :param rng: the generator to draw from
    :return: the new ``L`` (``L`` itself if no column is dead) and the number of columns drawn
    """
    n_dead = int(dead.sum())
    if n_dead == 0:
        return L, 0
    norms = np.linalg.norm(L, axis=0)
    alive = ~dead & (norms > 0)
    scale = float(norms[alive].mean()) if np.any(alive) else 1.0
    fresh = rng.standard_normal((L.shape[0], n_dead))
    fresh_norm = np.linalg.norm(fresh, axis=0, keepdims=True)
    fresh_norm[fresh_norm == 0] = 1.0
    L = L.copy()
    L[:, dead] = scale * fresh / fresh_norm
    return L, n_dead
