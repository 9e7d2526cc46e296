"""Task descriptors: a coupled dictionary in the manner of TaDeLL (Isele, Rostami, Eaton, IJCAI 2016; Rostami,
Isele, Eaton, JAIR 2020), on top of the cross-domain factorisation (``docs/prior.md``, "Descriptors").

A task ``t`` of group ``g`` may come with a descriptor ``φ_t ∈ R^{m_g}`` (its physical parameters, say). The code
``s_t`` that rebuilds its policy, ``θ_t = B_g s_t``, also rebuilds its standardised descriptor through a descriptor
basis ``D_g ∈ R^{m_g×k}``:

    φ̃_t = (φ_t − φ̄_g) / σ_g ≈ D_g (s_t − s̄_g),

so the encoding of a task with a descriptor minimises

    ||α_t − B_g s||²_{Γ_t} + w_g ||φ̃_t − D_g (s − s̄_g)||² + μ1 ||s − c||₁,

a Lasso with the descriptor's rows stacked under the policy's. ``w_g = descriptor_weight · mean_t tr(Γ_t)/d_g``
makes ``descriptor_weight`` free of the units of Γ: at 1 a standardised descriptor entry weighs what an average
policy entry weighs. ``D_g`` (with ``φ̄_g, σ_g, s̄_g``) is the ridge regression of the group's standardised
descriptors on its centred codes, refitted from the current codes whenever it is needed (TaDeLL's alternating
step in ``D`` for fixed codes, in closed form); the basis update of ``L`` and ``Ψ_g`` is unchanged, since the
descriptor term does not depend on them.

**Zero-shot code.** TaDeLL encodes a new task's descriptor alone, ``argmin_s ||φ̃ − D_g (s − s̄_g)||² + μ1 ||s||₁``.
With fewer descriptor entries than components, or a badly conditioned ``D_g``, that problem has many near-exact
solutions and the Lasso picks one whose policy is far from every task's (on a descriptor-linear family with
``m_g = 3 < k = 4``: 22 times the policy's norm, ``tests/test_descriptors.py``). Here the code is instead the
conditional mean under the joint Gaussian of (code, descriptor) that the same regression assumes,
``E[s | φ] = s̄_g + C_{sφ} C_{φφ}⁻¹ φ̃`` (ridge-regularised): the regression of the codes on the descriptors,
which never leaves the span of the group's codes; it is what ``descriptor_mode="coupled"`` fits ``D_g`` with.

**The zero-shot start** is not ``B_g E[s | φ]``, though: the ``k`` components the basis shares among all domains
carry too little of one domain's variation across tasks, and on held-apart seeds that start was the worst of three
on every domain (``docs/prior.md``). A new task starts from the regression of its group's α_t on the descriptors
(:func:`zero_shot_theta`): the plain ridge regression, or :func:`metric_regression`, in which each task's miss counts
in its own Γ_t (eq. 5's second-order loss of its return, so that an entry of α_t its return leaves free is not taken
for a relation), whichever predicts the group's own tasks better, each left out in turn.

**How far to trust the descriptors.** Every regression here has a ridge weight, chosen among
:data:`RIDGE_GRID` (times the number of tasks) by leave-one-out error over the group's tasks (scikit-learn's
``RidgeCV``, efficient LOO). A group of a dozen tasks with eight descriptor entries and noisy α_t overfits any
fixed small ridge (on held-apart suite seeds the bicycle's zero-shot policy then scored −28 000 against −10 for
its mean); when the descriptors predict nothing the largest weight wins and the start is the group's mean. A
prediction that lies beyond the most unusual known task (in the Mahalanobis distance of the known codes, or α_t
for the control) is shrunk back onto it (:func:`within_spread`): on held-apart seeds a lone cart-pole task's
zero-shot start extrapolated to 2.7 times the zero policy's cost. A predicted α goes no farther from the group's
mean, in its own direction, than the farthest known α_t does (:func:`within_reach`), since the ellipsoid lets a
prediction go as far past the mean on the side no task lies on as the most unusual task lies on the other. With
``descriptor_mode="coupled"`` the weight ``w_g`` is multiplied by the leave-one-out R² of ``D_g`` (at least 0): a
fixed weight with descriptors that say nothing about the policies pulls the codes towards them, the next ``D_g``
fits the pull, and the two feed each other. The R² damps that but does not stop it (``tests/test_descriptors.py``),
which is why ``"zero_shot"`` is the mode the experiments use. Fewer than :data:`MIN_TASKS` described tasks give no
dictionary.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sklearn.linear_model import RidgeCV

from sb3_xdomain.knowledge.statistics import KnowledgeState

#: Candidate ridge weights (times the number of tasks) of both regressions, chosen by leave-one-out error; the
#: largest makes the regression the group's mean.
RIDGE_GRID: tuple[float, ...] = tuple(float(v) for v in np.logspace(-3, 5, 17))
#: Described tasks a group needs before its descriptors are used (leave-one-out needs a few).
MIN_TASKS = 3


@dataclass(frozen=True)
class DescriptorDictionary:
    """
    A group's descriptor basis: ``(φ − mean) / scale ≈ basis (s − code_mean)``.

    :param basis: ``D_g``, ``(m_g, k)``
    :param code_mean: ``s̄_g`` of the tasks it was fitted on, ``(k,)``
    :param mean: ``φ̄_g``, ``(m_g,)``
    :param scale: ``σ_g`` (entries that do not vary count as 1), ``(m_g,)``
    :param weight: ``w_g``, the weight of the descriptor rows in the Lasso
    :param code_map: ``C_{sφ} C_{φφ}⁻¹``, ``(k, m_g)``: the zero-shot code is ``code_mean + code_map φ̃``
    :param ridges: the ridge weights leave-one-out chose for ``basis`` and ``code_map``
    :param explained: the leave-one-out R² of ``basis`` (``weight`` is ``descriptor_weight · unit`` times it, at
        least 0)
    :param spread: the pseudo-inverse covariance of the fitted tasks' centred codes and their largest squared
        Mahalanobis radius (:func:`within_spread`)
    """

    basis: np.ndarray
    code_map: np.ndarray
    code_mean: np.ndarray
    mean: np.ndarray
    scale: np.ndarray
    weight: float
    ridges: tuple[float, float] = (0.0, 0.0)
    explained: float = 0.0
    spread: tuple[np.ndarray, float] | None = None

    def lasso_rows(self, descriptor: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows ``(X, y)`` a descriptor adds to the Lasso's ``||y − X s||²``:
        ``√w D_g`` and ``√w (φ̃ + D_g s̄_g)``."""
        root = np.sqrt(self.weight)
        standardised = (np.asarray(descriptor, dtype=np.float64) - self.mean) / self.scale
        return root * self.basis, root * (standardised + self.basis @ self.code_mean)

    def zero_shot_code(self, descriptor: np.ndarray) -> np.ndarray:
        """``E[s | φ] = s̄_g + C_{sφ} C_{φφ}⁻¹ φ̃``, a new task's code from its descriptor alone."""
        standardised = (np.asarray(descriptor, dtype=np.float64) - self.mean) / self.scale
        deviation = self.code_map @ standardised
        return self.code_mean + (deviation if self.spread is None else _shrunk(deviation, *self.spread))


def fit_dictionary(codes: np.ndarray, descriptors: np.ndarray, weight: float) -> DescriptorDictionary | None:
    """
    The ridge regressions of standardised descriptors on centred codes (``D_g``, TaDeLL's closed-form step in
    ``D``) and of centred codes on standardised descriptors (the zero-shot map), their ridge weights by LOO.

    :param codes: ``(n, k)`` the codes of the group's tasks with a descriptor
    :param descriptors: ``(n, m_g)`` their descriptors
    :param weight: ``w_g``
    :return: the dictionary, or ``None`` with fewer than :data:`MIN_TASKS` tasks
    """
    if codes.shape[0] < MIN_TASKS:
        return None
    mean, scale, standardised = _standardised(descriptors)
    code_mean = codes.mean(axis=0)
    centred = codes - code_mean
    basis, basis_ridge, explained = _ridge(centred, standardised)
    code_map, code_map_ridge, _ = _ridge(standardised, centred)
    # The coupling is trusted as far as the codes predict held-out descriptors: with descriptors that carry nothing
    # about the policies, a fixed weight pulls the codes towards them, the next D fits that pull, and so on.
    return DescriptorDictionary(basis=basis, code_map=code_map, code_mean=code_mean, mean=mean, scale=scale,
                                weight=float(weight) * max(explained, 0.0), ridges=(basis_ridge, code_map_ridge),
                                explained=explained, spread=spread_of(centred))


def spread_of(centred: np.ndarray) -> tuple[np.ndarray, float]:
    """The pseudo-inverse covariance of centred rows and the largest squared Mahalanobis radius among them."""
    inverse = np.linalg.pinv(centred.T @ centred / centred.shape[0], rcond=1e-10, hermitian=True)
    return inverse, float(np.max(np.einsum("ij,jk,ik->i", centred, inverse, centred)))


def _shrunk(deviation: np.ndarray, inverse: np.ndarray, radius: float) -> np.ndarray:
    """``deviation`` scaled back onto the known tasks' largest Mahalanobis radius if it lies beyond it."""
    squared = float(deviation @ inverse @ deviation)
    return deviation * np.sqrt(radius / squared) if squared > radius > 0 else deviation


def within_spread(deviation: np.ndarray, centred: np.ndarray) -> np.ndarray:
    """A predicted deviation from the group's mean, shrunk (along itself) onto the ellipsoid of the known tasks'
    largest Mahalanobis radius when it lies outside: a regression from a dozen tasks is trusted to interpolate
    between them, not to extrapolate beyond the most unusual of them."""
    return _shrunk(deviation, *spread_of(centred))


def within_reach(deviation: np.ndarray, centred: np.ndarray) -> np.ndarray:
    """A predicted deviation from the group's mean, shortened (along itself) so that it goes no farther in its own
    direction than the farthest known task does: ``t ≤ max_i ⟨c_i, u⟩`` for ``deviation = t u``, ``||u|| = 1``, the
    ``c_i`` the known tasks' centred parameters (Euclidean, in θ's own coordinates). The Mahalanobis ellipsoid of
    :func:`within_spread` is symmetric: a group whose gains spread far on one side of their mean (one stiff task)
    lets a prediction go as far on the other side, beyond every known gain, where a cart-pole gain too small to
    hold the pole is a catastrophe (``docs/prior.md``). A direction no known task moves in gives the mean."""
    squared = float(deviation @ deviation)
    if squared <= 0.0:
        return deviation
    reach = max(float(np.max(centred @ deviation)), 0.0) / squared
    return deviation * min(1.0, reach)


def _standardised(descriptors: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, scale (1 where an entry does not vary) and the standardised descriptors."""
    mean = descriptors.mean(axis=0)
    scale = descriptors.std(axis=0)
    scale = np.where(scale > 1e-12 * (1.0 + np.abs(mean)), scale, 1.0)
    return mean, scale, (descriptors - mean) / scale


def _ridge(inputs: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, float, float]:
    """``W`` of ``targets ≈ inputs Wᵀ`` (both centred), its ridge weight chosen by leave-one-out over the rows, and
    its leave-one-out R² (the share of the targets' sum of squares the held-out predictions explain)."""
    coef, ridge, residuals = _ridge_fit(inputs, targets)
    if not np.any(targets):
        return coef, ridge, 0.0
    return coef, ridge, 1.0 - float(np.sum(residuals**2)) / float(np.sum(targets**2))


def _ridge_fit(inputs: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """``W``, its ridge weight (scikit-learn's ``RidgeCV``, efficient leave-one-out) and the leave-one-out residuals
    of each row at that weight."""
    grid = np.array(RIDGE_GRID) * inputs.shape[0]
    if not np.any(inputs) or not np.any(targets):
        return np.zeros((targets.shape[1], inputs.shape[1])), float(grid[-1]), targets.copy()
    model = RidgeCV(alphas=grid, fit_intercept=False).fit(inputs, targets)
    coef = np.asarray(model.coef_, dtype=np.float64).reshape(targets.shape[1], inputs.shape[1])
    ridge = float(model.alpha_)
    # Leave-one-out residuals of a ridge fit from its hat matrix H: e_i / (1 − H_ii).
    hat = inputs @ np.linalg.solve(inputs.T @ inputs + ridge * np.eye(inputs.shape[1]), inputs.T)
    return coef, ridge, (targets - hat @ targets) / np.maximum(1.0 - np.diag(hat), 1e-12)[:, None]


def descriptor_regression(alphas: np.ndarray, descriptors: np.ndarray, descriptor: np.ndarray,
                          hessians: np.ndarray | None = None) -> np.ndarray:
    """
    The regression of the group's α_t on their standardised descriptors, evaluated at a new task's ``descriptor``,
    its prediction shrunk onto the known tasks' spread and reach (:func:`within_spread`, :func:`within_reach`); the
    group's mean α with fewer than :data:`MIN_TASKS` tasks.

    Without ``hessians``: the ridge regression in which every entry of α counts alike (ridge weight by leave-one-out,
    as in :func:`fit_dictionary`), the control without a basis. With the tasks' Γ_t: that one or
    :func:`metric_regression`, which measures each task's miss in its own Γ_t, whichever predicts the group's own
    tasks better, each left out in turn and its miss measured in its Γ̂_t (its Γ_t scaled to a mean eigenvalue of
    one); a tie, and groups of :data:`MIN_TASKS` or fewer, keep the plain one.
    The metric ignores what a task's return leaves free; where the α_t vary with the descriptors in the directions
    the returns hardly see, it finds no relation and the plain one does (``docs/prior.md``).

    :param alphas: ``(n, d_g)`` the tasks' α_t
    :param descriptors: ``(n, m_g)`` their descriptors
    :param descriptor: ``(m_g,)`` the new task's
    :param hessians: ``(n, d_g, d_g)`` the tasks' Γ_t, or ``None``
    :return: the predicted ``(d_g,)`` parameters
    """
    if hessians is None or alphas.shape[0] <= MIN_TASKS:
        return _regression(alphas, descriptors, descriptor, None)
    metrics = unit_metrics(hessians)
    misses = np.zeros(2)  # plain, metric
    for i in range(alphas.shape[0]):
        keep = np.arange(alphas.shape[0]) != i
        for route, weights in enumerate((None, hessians[keep])):
            miss = _regression(alphas[keep], descriptors[keep], descriptors[i], weights) - alphas[i]
            misses[route] += _summed_norms(miss[None], metrics[i][None])
    return _regression(alphas, descriptors, descriptor, hessians if misses[1] < misses[0] else None)


def _regression(alphas: np.ndarray, descriptors: np.ndarray, descriptor: np.ndarray,
                hessians: np.ndarray | None) -> np.ndarray:
    """One route of :func:`descriptor_regression`: the plain ridge regression (``hessians`` ``None``) or
    :func:`metric_regression`, at ``descriptor``, shrunk onto the known tasks' spread and reach."""
    mean_alpha = alphas.mean(axis=0)
    if alphas.shape[0] < MIN_TASKS:
        return mean_alpha
    mean, scale, standardised = _standardised(descriptors)
    new = (np.asarray(descriptor, dtype=np.float64) - mean) / scale
    if hessians is None:
        weights, _, _ = _ridge_fit(standardised, alphas - mean_alpha)
        deviation = weights @ new
    else:
        coefficients, _, _ = metric_regression(standardised, alphas, hessians)
        deviation = coefficients @ np.concatenate([[1.0], new]) - mean_alpha
    centred = alphas - mean_alpha
    return mean_alpha + within_reach(within_spread(deviation, centred), centred)


def unit_metrics(hessians: np.ndarray) -> np.ndarray:
    """``Γ̂_t = d_g Γ_t / tr Γ_t``: each task's metric scaled to a mean eigenvalue of one."""
    return np.array([h.shape[0] * h / np.trace(h) for h in hessians])


def _summed_norms(vectors: np.ndarray, metrics: np.ndarray) -> float:
    """``Σ_i v_iᵀ M_i v_i`` (``inf`` if not finite)."""
    total = float(np.einsum("ij,ijk,ik->", vectors, metrics, vectors))
    return total if np.isfinite(total) else float("inf")


def metric_regression(standardised: np.ndarray, alphas: np.ndarray,
                      hessians: np.ndarray) -> tuple[np.ndarray, float, np.ndarray]:
    """
    The affine map ``θ(φ̃) = W [1; φ̃]`` that minimises the tasks' second-order losses,

        Σ_t ||W [1; φ̃_t] − α_t||²_{Γ̂_t} + λ ||W_φ||²_F,   Γ̂_t = d_g Γ_t / tr Γ_t,

    (the intercept is not penalised), with λ chosen among :data:`RIDGE_GRID` (times the number of tasks) by the
    leave-one-out error measured the same way. Each Γ_t is scaled to a mean eigenvalue of one, so that every task
    counts alike and only the *shape* of its metric says which directions of its α_t are pinned down by its return
    and which are nearly free: an α_t entry that a task's return hardly depends on is noise for the regression.

    The leave-one-out residual of task i is exact, from the full fit: with ``U_i = I ⊗ [1; φ̃_i]ᵀ`` and ``A_λ`` the
    normal matrix, ``α_i − θ_{−i}(φ̃_i) = (I − U_i A_λ⁻¹ U_iᵀ Γ̂_i)⁻¹ (α_i − θ(φ̃_i))`` (Woodbury). The intercept is
    profiled out (a Schur complement ``S``) and ``S`` eigendecomposed once, so every λ of the grid costs only
    products with its eigenvalues: the helicopter's 48 gains on 17 descriptor entries take one 816 × 816
    eigendecomposition, not seventeen inverses.

    :param standardised: ``(n, m_g)`` standardised descriptors
    :param alphas: ``(n, d_g)`` the tasks' α_t
    :param hessians: ``(n, d_g, d_g)`` their Γ_t, positive definite
    :return: ``W`` ``(d_g, m_g + 1)`` (the intercept first), the chosen λ and the leave-one-out residuals
        ``(n, d_g)`` at that λ
    """
    n, d = alphas.shape
    m = standardised.shape[1]
    metrics = unit_metrics(hessians)
    weighted = np.einsum("ijk,ik->ij", metrics, alphas)  # Γ̂_t α_t
    # Normal equations of vec(W) = [b; vec(W_φ)] (row-major W_φ, (d, m)): blocks of Σ_t Γ̂_t ⊗ f_t f_tᵀ, f = [1; φ̃].
    n_bb = metrics.sum(axis=0)
    n_bw = np.einsum("ijk,ib->jkb", metrics, standardised).reshape(d, d * m)
    n_ww = np.einsum("ijk,iab->jakb", metrics, np.einsum("ia,ib->iab", standardised, standardised)).reshape(
        d * m, d * m)
    m_b = weighted.sum(axis=0)
    m_w = np.einsum("ij,ia->ja", weighted, standardised).reshape(d * m)
    inverse_bb = np.linalg.inv(n_bb)
    schur = n_ww - n_bw.T @ inverse_bb @ n_bw
    eigenvalues, vectors = np.linalg.eigh(0.5 * (schur + schur.T))
    eigenvalues = np.maximum(eigenvalues, 0.0)
    projected = vectors.T @ (m_w - n_bw.T @ inverse_bb @ m_b)
    # U_i A⁻¹ U_iᵀ = N_bb⁻¹ + G_i (S + λ)⁻¹ G_iᵀ with G_i = (I ⊗ φ̃_iᵀ) − N_bb⁻¹ N_bw.
    rows = np.einsum("jk,ia->ijka", np.eye(d), standardised).reshape(n, d, d * m) - (inverse_bb @ n_bw)[None]
    rotated = rows @ vectors
    best: tuple[float, np.ndarray, float, np.ndarray] | None = None
    for ridge in np.array(RIDGE_GRID) * n:
        shrink = 1.0 / (eigenvalues + ridge)
        slopes = vectors @ (shrink * projected)
        intercept = inverse_bb @ (m_b - n_bw @ slopes)
        coefficients = np.hstack([intercept[:, None], slopes.reshape(d, m)])
        residuals = alphas - intercept - standardised @ slopes.reshape(d, m).T
        blocks = inverse_bb[None] + (rotated * shrink) @ rotated.transpose(0, 2, 1)
        left_out = np.linalg.solve(np.eye(d)[None] - blocks @ metrics, residuals[:, :, None])[:, :, 0]
        error = _summed_norms(left_out, metrics)
        if best is None or error < best[0]:
            best = (error, coefficients, float(ridge), left_out)
    assert best is not None
    if not np.isfinite(best[0]):  # no grid point gave a finite fit: the group's mean, which misses everything
        return np.hstack([alphas.mean(axis=0)[:, None], np.zeros((d, m))]), float("inf"), np.full((n, d), np.inf)
    return best[1], best[2], best[3]


def checked_descriptor(descriptor: object, task: str, expected_size: int | None) -> np.ndarray:
    """A descriptor as a float vector after checking it; ``ValueError`` naming the task and what is wrong."""
    try:
        vector = np.array(descriptor, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"the descriptor of task {task!r} must be a vector of numbers ({error})") from error
    if vector.ndim != 1 or vector.size == 0:
        raise ValueError(f"the descriptor of task {task!r} must be a non-empty vector, got shape {vector.shape}")
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"the descriptor of task {task!r} contains NaN or inf")
    if expected_size is not None and vector.size != expected_size:
        raise ValueError(f"the descriptor of task {task!r} has {vector.size} entries; the other descriptors of its "
                         f"group have {expected_size}")
    return vector


def group_dictionary(kb: KnowledgeState, group: str, exclude: str | None = None) -> DescriptorDictionary | None:
    """:meth:`KnowledgeBase.descriptor_dictionary`: fitted to the current codes of the group's described tasks."""
    if kb.descriptor_mode == "off" or not kb.is_initialised:
        return None
    members = [t for t, g in kb.task_groups_.items() if g == group and t != exclude and t in kb.descriptors_]
    if len(members) < MIN_TASKS:
        return None
    unit = np.mean([np.trace(kb.hessians_[t]) for t in members]) / kb.param_dims_[group]
    return fit_dictionary(np.array([kb.codes_[t] for t in members]), np.array([kb.descriptors_[t] for t in members]),
                          kb.descriptor_weight * unit)


def coupling_rows(kb: KnowledgeState, group: str, task: str,
                  descriptor: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | None:
    """The rows a task's descriptor adds to its Lasso with ``descriptor_mode="coupled"`` (the dictionary leaves the
    task out, as its prior-centred encoding's centre does), else ``None``."""
    if descriptor is None or kb.descriptor_mode != "coupled":
        return None
    dictionary = group_dictionary(kb, group, exclude=task)
    return None if dictionary is None else dictionary.lasso_rows(descriptor)


def task_descriptor(kb: KnowledgeState, task: str, group: str, descriptor: Any) -> np.ndarray | None:
    """A task's descriptor for :meth:`KnowledgeBase.observe_task`: the given one checked against the group's other
    descriptors, else the one stored at an earlier visit (or ``None``)."""
    if not kb.is_initialised:
        return None if descriptor is None else checked_descriptor(descriptor, task, None)
    if descriptor is None:
        return kb.descriptors_.get(task)
    # Every described task of a group has the same size (checked as each came), so the first other one tells it.
    size = next((v.size for t, v in kb.descriptors_.items() if kb.task_groups_[t] == group and t != task), None)
    return checked_descriptor(descriptor, task, size)


def zero_shot_theta(kb: KnowledgeState, group: str, descriptor: object) -> np.ndarray | None:
    """
    A new task's zero-shot parameters from its descriptor: the regression of the group's α_t on their descriptors,
    each task's miss weighed by its Γ_t or not, whichever predicts the group's own tasks better
    (:func:`descriptor_regression` with the tasks' Γ_t). Not through the basis: ``B_g E[s | φ]`` was the worst of the
    three starts on every domain of the held-apart seeds, and choosing it by leave-one-out lost more than it won
    (``docs/prior.md``). ``None`` with ``descriptor_mode="off"`` or fewer than :data:`MIN_TASKS` described tasks.

    :raises ValueError: a descriptor that is not a finite vector of the group's descriptor size
    """
    if kb.descriptor_mode == "off" or not kb.is_initialised:
        return None
    members = [t for t, g in kb.task_groups_.items() if g == group and t in kb.descriptors_]
    if len(members) < MIN_TASKS:
        return None
    descriptor = checked_descriptor(descriptor, "the new task", kb.descriptors_[members[0]].size)
    return descriptor_regression(np.array([kb.alphas_[t] for t in members]),
                                 np.array([kb.descriptors_[t] for t in members]), descriptor,
                                 np.array([kb.hessians_[t] for t in members]))
