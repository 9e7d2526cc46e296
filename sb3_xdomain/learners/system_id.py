"""System identification for the model-based learner: a linear model of a task's dynamics and a local quadratic
model of its cost, fitted to one batch of trajectories (:class:`~sb3_xdomain.common.trajectories.Trajectories`).

    x_{m+1} ≈ A x_m + B clip(a_m, −b, b) + c      (least squares, a small ridge, the saturation b estimated)
    −r_m   ≈ k + lᵀ z_m + z_mᵀ H z_m,  z = [x; clip(a, −b, b)]   (H made positive semi-definite)

Both fits weigh the steps near the region a linear policy works in (:func:`locality_weights`). The features that
are constant over the batch (the policy's bias feature) are not states: :func:`fit_model` folds them into ``c``.
Used by :mod:`sb3_xdomain.learners.model_based`; the derivation is in ``docs/base_learners.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from sb3_xdomain.common.trajectories import Trajectories


class ModelFitError(ValueError):
    """The batch cannot identify a model (too few transitions, a singular design)."""


@dataclass
class TaskModel:
    """The fitted model of one batch: the linear dynamics, the quadratic cost and the start states.

    :param a_matrix: ``(n_s, n_s)`` ``A`` on the state features (the non-constant columns)
    :param b_matrix: ``(n_s, n_a)`` ``B``
    :param offset: ``(n_s,)`` ``c``, with the constant features' part of the dynamics folded in
    :param cost_hessian: ``(n_s + n_a, n_s + n_a)`` ``H`` of the cost, positive semi-definite (``R`` block definite)
    :param cost_linear: ``(n_s + n_a,)`` ``l`` of the cost
    :param states: indices of the state features among the policy features
    :param constants: ``(n_x,)`` the value of each constant feature (0 where the feature is a state)
    :param start_mean: ``(n_s,)`` the mean of the batch's start states
    :param start_moment: ``(n_s, n_s)`` their second moment ``mean x_0 x_0ᵀ``
    :param starts: ``(n_starts, n_s)`` the start states themselves (the cost of a saturating gain needs them)
    :param action_bound: ``(n_a,)`` the estimated symmetric saturation of each action (``inf``: none seen)
    :param horizon: M, the steps of the model's cost
    :param gamma: the discount of the model's cost
    :param fit_error: the relative residual ``||x' − x̂'|| / ||x' − x̄'||`` of the dynamics fit
    """

    a_matrix: np.ndarray
    b_matrix: np.ndarray
    offset: np.ndarray
    cost_hessian: np.ndarray
    cost_linear: np.ndarray
    states: np.ndarray
    constants: np.ndarray
    start_mean: np.ndarray
    start_moment: np.ndarray
    starts: np.ndarray
    action_bound: np.ndarray
    horizon: int
    gamma: float
    fit_error: float


def _ridge_lstsq(
    design: np.ndarray, targets: np.ndarray, ridge: float, max_condition: float, weights: np.ndarray,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """Weighted least squares with a ridge relative to the columns' scale, toward ``prior`` (default 0).

    :raises ModelFitError: a design whose (scaled, weighted) Gram matrix has a condition number above ``max_condition``
        (``inf``: no check, the ridge alone keeps the system solvable)
    """
    root = np.sqrt(weights / weights.sum())[:, None]
    scale = np.sqrt(np.sum((root * design) ** 2, axis=0))
    scale[scale == 0] = 1.0
    scaled = root * design / scale
    gram = scaled.T @ scaled
    eigenvalues = np.linalg.eigvalsh(gram) if np.isfinite(max_condition) else None
    if eigenvalues is not None and not eigenvalues[0] > eigenvalues[-1] / max_condition:
        raise ModelFitError(
            f"the batch does not excite every feature (condition number of the design "
            f"{eigenvalues[-1] / max(eigenvalues[0], 1e-300):.1e} > {max_condition:.0e}): too few or too similar "
            "transitions to fit a model"
        )
    gram[np.diag_indices_from(gram)] += ridge
    rhs = scaled.T @ (root * targets if targets.ndim == 2 else root[:, 0] * targets)
    if prior is not None:
        rhs = rhs + ridge * prior * scale
    solution = np.linalg.solve(gram, rhs)
    return solution / scale[:, None] if solution.ndim == 2 else solution / scale


def constant_features(observations: np.ndarray) -> np.ndarray:
    """``(n_x,)`` boolean: the features with one value on every row (the policy's bias feature), of ``(rows, n_x)``."""
    spread = observations.max(axis=0) - observations.min(axis=0)
    size = np.abs(observations).max(axis=0)
    return spread <= 1e-12 * np.maximum(size, 1.0)


def quadratic_features(z: np.ndarray, linear: bool = True) -> np.ndarray:
    """``[1, z, z_i z_j (i ≤ j)]`` of ``(rows, d)`` (without ``z`` if not ``linear``): the cost fit's design."""
    rows, cols = np.triu_indices(z.shape[1])
    return np.hstack([np.ones((z.shape[0], 1)), *([z] if linear else []), z[:, rows] * z[:, cols]])


def _feature_scale(scale: np.ndarray, linear: bool) -> np.ndarray:
    """How each coefficient of :func:`quadratic_features` changes when ``z`` is divided by ``scale``."""
    rows, cols = np.triu_indices(scale.size)
    return np.concatenate([[1.0], *([scale] if linear else []), scale[rows] * scale[cols]])


def isotropic_cost(z: np.ndarray, cost: np.ndarray, n_a: int, weights: np.ndarray, linear: bool) -> np.ndarray:
    """The coefficients (in :func:`quadratic_features`' order) of ``k (+ lᵀz) + τ ||x||² + Σ_i τ_i a_i²``.

    The prior of :func:`fit_cost`: the states a batch visits lie near a few trajectories, so the full quadratic is
    identified only along them; in the other directions this fit's isotropic state curvature stands in.
    """
    d = z.shape[1]
    n_s = d - n_a
    design = np.hstack([np.ones((z.shape[0], 1)), *([z] if linear else []),
                        np.sum(z[:, :n_s] ** 2, axis=1, keepdims=True), z[:, n_s:] ** 2])
    small = _ridge_lstsq(design, cost, 1e-10, np.inf, weights)
    head = 1 + (d if linear else 0)
    rows, cols = np.triu_indices(d)
    quadratic = np.zeros(rows.size)
    diagonal = rows == cols
    quadratic[diagonal] = np.concatenate([np.full(n_s, small[head]), small[head + 1:]])
    return np.concatenate([small[:head], quadratic])


def fit_cost(
    z: np.ndarray, cost: np.ndarray, n_a: int, weights: np.ndarray, ridge: float, floor: float, linear: bool = True,
    prior_strength: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The local quadratic ``cost ≈ k + lᵀ z + zᵀ H z`` of ``(rows, d)`` ``z = [x; a]``, ``H`` projected to PSD.

    The negative eigenvalues of ``H`` are raised to ``floor · λ_max(H)`` (a cost bounded below, the condition of
    the LQR), and so is the action block's smallest eigenvalue (an action that costs nothing makes the gain
    unbounded). The quadratic features of states that barely vary are nearly collinear: the ridge, not a refusal,
    settles them (their curvature then comes out near zero and is floored).

    :return: ``H`` ``(d, d)`` and ``l`` ``(d,)`` (the constant ``k`` does not change the gain)
    """
    d = z.shape[1]
    scale = np.sqrt(np.average(z**2, axis=0, weights=weights))
    scale[scale == 0] = 1.0
    design = quadratic_features(z / scale, linear)
    if prior_strength > 0:
        prior = isotropic_cost(z, cost, n_a, weights, linear) * _feature_scale(scale, linear)
        coef = _ridge_lstsq(design, cost, prior_strength, np.inf, weights, prior)
    else:
        coef = _ridge_lstsq(design, cost, max(ridge, 1e-10), np.inf, weights)
    if not linear:
        coef = np.concatenate([coef[:1], np.zeros(d), coef[1:]])
    rows, cols = np.triu_indices(d)
    hessian = np.zeros((d, d))
    hessian[rows, cols] = coef[1 + d:]
    hessian = 0.5 * (hessian + hessian.T)  # the off-diagonal products appear once in the design, z_i z_j for i < j
    hessian = hessian / np.outer(scale, scale)
    linear = coef[1:1 + d] / scale
    return floored_cost(hessian, n_a, floor), linear


def floored_cost(hessian: np.ndarray, n_a: int, floor: float) -> np.ndarray:
    """A symmetric cost ``H`` of ``z = [x; a]`` (``n_a`` actions last) with its eigenvalues raised to ``floor ·
    λ_max(H)`` and so its action block's smallest one (:func:`fit_cost`): a cost bounded below, in which no action is
    free, as the LQR needs.

    :raises ModelFitError: ``H`` has no positive curvature.
    """
    d = hessian.shape[0]
    eigenvalues, vectors = np.linalg.eigh(0.5 * (hessian + hessian.T))
    top = max(float(eigenvalues[-1]), 0.0)
    if not top > 0:
        raise ModelFitError("the fitted cost has no positive curvature: the rewards do not penalise the states")
    hessian = (vectors * np.maximum(eigenvalues, floor * top)) @ vectors.T
    action_block = hessian[d - n_a:, d - n_a:]
    lowest = float(np.linalg.eigvalsh(action_block)[0])
    if lowest < floor * top:
        hessian[d - n_a:, d - n_a:] += (floor * top - lowest) * np.eye(n_a)
    return 0.5 * (hessian + hessian.T)


def locality_weights(x: np.ndarray, starts: np.ndarray, locality: float | None) -> np.ndarray:
    """``exp(−½ ||x||² / ρ²)`` with ``ρ = locality · RMS ||x_0||``: the region between the start states and the goal.

    A linear policy regulates to the origin of the features, so the model matters where the closed loop goes, from
    the start states to 0; a task that is nonlinear further out (a pole that fell) is fitted where it is nearly
    linear. ``None``: every step weighs the same.
    """
    if locality is None:
        return np.ones(x.shape[0])
    radius = locality * np.sqrt(np.mean(np.sum(starts**2, axis=1)))
    if not radius > 0:
        return np.ones(x.shape[0])
    return np.exp(-0.5 * np.sum(x**2, axis=1) / radius**2)


#: The start states the cost of a saturating gain is simulated from (a subset, evenly spaced, of the batch's).
MAX_ROLLOUT_STARTS = 25
#: The quantiles of ``|a_i|`` the saturation search of :func:`estimate_action_bound` starts from: down to the
#: smallest action, so that a bound below the 5 % quantile (a gain that saturates 95 % of the steps) is found.
BOUND_QUANTILES = np.concatenate([[0.0, 0.01, 0.025], np.linspace(0.05, 0.995, 12)])


def _dynamics_residual(x: np.ndarray, u: np.ndarray, x_next: np.ndarray, weights: np.ndarray, ridge: float,
                       bound: np.ndarray) -> float:
    design = np.hstack([x, np.clip(u, -bound, bound), np.ones((x.shape[0], 1))])
    try:
        coef = _ridge_lstsq(design, x_next, ridge, 1e12, weights)
    except ModelFitError:
        return np.inf
    return float(np.sum(weights[:, None] * (x_next - design @ coef) ** 2))


def estimate_action_bound(x: np.ndarray, u: np.ndarray, x_next: np.ndarray, weights: np.ndarray, ridge: float,
                          improvement: float = 0.8) -> np.ndarray:
    """The symmetric saturation ``|a_i| ≤ b_i`` of each action that best explains the transitions, or ``inf``.

    The batch holds the actions as sampled; an environment that clips them acts with ``clip(a, −b, b)``, and a
    linear fit on the unclipped actions is biased (a high gain looks like a weak ``B``). For each action in turn,
    ``b_i`` is searched over the quantiles :data:`BOUND_QUANTILES` of ``|a_i|`` and then refined between the
    neighbouring quantiles; it is kept only if it cuts the weighted residual of the dynamics fit below
    ``improvement`` times that without it. With several actions the search goes over them twice.

    The search reaches down to the smallest ``|a_i|``: under a high gain nearly every action saturates, and only
    ``B b`` is identified from the saturated steps. A bound estimated too high (above the few unsaturated actions)
    then shrinks the fitted ``B`` by the same factor, the certainty-equivalent gain grows by it, and the next batch
    saturates more: the feedback that made gains run away inside the lifelong learner (``docs/base_learners.md``).

    :return: ``(n_a,)``
    """
    bound = np.full(u.shape[1], np.inf)
    base = _dynamics_residual(x, u, x_next, weights, ridge, bound)
    # Two passes when there are several actions: an action whose saturation shows only once another's is modelled
    # (the residual of the other's clipping hides it) is missed by one greedy pass.
    passes = 2 if u.shape[1] > 1 else 1
    for i in [action for _ in range(passes) for action in range(u.shape[1])]:
        levels = np.unique(np.quantile(np.abs(u[:, i]), BOUND_QUANTILES))
        trial = bound.copy()

        def residual(b: float, trial: np.ndarray = trial, i: int = i) -> float:
            trial[i] = b
            return _dynamics_residual(x, u, x_next, weights, ridge, trial)

        values = [residual(b) for b in levels]
        best = int(np.argmin(values))
        low, high = levels[max(best - 1, 0)], levels[min(best + 1, levels.size - 1)]
        found, value = levels[best], values[best]
        if high > low:
            refined = scipy.optimize.minimize_scalar(residual, bounds=(low, high), method="bounded",
                                                     options={"xatol": 1e-5 * high})
            if refined.fun < value:
                found, value = float(refined.x), float(refined.fun)
        if value < improvement * base:
            bound[i], base = found, value
    return bound


def fit_model(
    trajectories: Trajectories, gamma: float, ridge: float, cost_floor: float, locality: float | None = None,
    cost_linear: bool = True, cost_prior: float = 0.0, cost: tuple[np.ndarray, np.ndarray] | None = None,
) -> TaskModel:
    """The linear dynamics, the quadratic cost and the start-state moments of a batch (module docstring).

    :param cost: a known cost ``(H, l)`` over ``z = [x; ā]`` (the batch's state features, then its actions) to use
        instead of the one the rewards say: the rewards are then not read (a reward-free batch, a cost from elsewhere)
    :raises ValueError: too few transitions, or a ``cost`` of the wrong shape
    :raises ModelFitError: a design that does not identify the model
    """
    obs, act, valid = trajectories.observations, trajectories.actions, trajectories.valid
    n_a = act.shape[2]
    constant = constant_features(obs[valid])
    states = np.flatnonzero(~constant)
    n_s = states.size
    pairs = valid[:, :-1] & valid[:, 1:]
    needed = 2 * (n_s + n_a + 1)
    starts = obs[:, 0][valid[:, 0]][:, states]
    x, u, x_next = obs[:, :-1][pairs][:, states], act[:, :-1][pairs], obs[:, 1:][pairs][:, states]
    weights = locality_weights(x, starts, locality)
    n_effective = weights.sum() ** 2 / max(np.sum(weights**2), 1e-300) if weights.size else 0.0
    if x.shape[0] < needed or starts.shape[0] == 0:
        raise ValueError(  # not a ModelFitError: this batch is unusable, not merely ill-conditioned
            f"the model needs at least {needed} transitions (pairs of consecutive valid steps) for {n_s} states "
            f"and {n_a} actions, and a valid first step, the batch has {x.shape[0]}: sample more or longer trajectories"
        )
    if n_effective < needed:
        raise ModelFitError(f"only {n_effective:.0f} transitions near the start states and the goal (< {needed})")
    bound = estimate_action_bound(x, u, x_next, weights, ridge)
    design = np.hstack([x, np.clip(u, -bound, bound), np.ones((x.shape[0], 1))])
    coef = _ridge_lstsq(design, x_next, ridge, 1e12, weights)  # (n_s + n_a + 1, n_s)
    residual = np.sqrt(weights)[:, None] * (x_next - design @ coef)
    spread = np.linalg.norm(np.sqrt(weights)[:, None] * (x_next - np.average(x_next, axis=0, weights=weights)))
    if cost is not None:
        cost_hessian, cost_linear = (np.asarray(part, dtype=np.float64) for part in cost)
        if cost_hessian.shape != (n_s + n_a, n_s + n_a) or cost_linear.shape != (n_s + n_a,):
            raise ValueError(f"the cost must be an ({n_s + n_a}, {n_s + n_a}) matrix and an ({n_s + n_a},) vector "
                             f"over the {n_s} states and {n_a} actions, got {cost_hessian.shape} and "
                             f"{cost_linear.shape}")
    else:
        z = np.hstack([obs[valid][:, states], np.clip(act[valid], -bound, bound)])
        cost_hessian, cost_linear = fit_cost(z, -trajectories.rewards[valid], n_a,
                                             locality_weights(z[:, :n_s], starts, locality), ridge, cost_floor,
                                             cost_linear, cost_prior)
    return TaskModel(
        a_matrix=coef[:n_s].T, b_matrix=coef[n_s:n_s + n_a].T, offset=coef[-1], cost_hessian=cost_hessian,
        cost_linear=cost_linear, states=states, constants=np.where(constant, obs[valid][0], 0.0),
        start_mean=starts.mean(axis=0), start_moment=starts.T @ starts / starts.shape[0],
        starts=starts[np.linspace(0, starts.shape[0] - 1, min(starts.shape[0], MAX_ROLLOUT_STARTS)).astype(int)],
        action_bound=bound, horizon=obs.shape[1],
        gamma=gamma, fit_error=float(np.linalg.norm(residual) / spread) if spread > 0 else 0.0,
    )
