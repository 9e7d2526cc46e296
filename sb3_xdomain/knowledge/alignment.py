"""
Unsupervised alignment of two domains' state spaces from reward-free trajectories (``docs/alignment.md``).

Bou Ammar, Eaton, Ruvolo and Taylor (AAAI 2015, "Unsupervised cross-domain transfer in policy gradient
reinforcement learning via manifold alignment") learn an inter-state map between a source and a target task from
the ``(s, a, s')`` triples of random-policy trajectories of both, without reward and without corresponding pairs, and
map the source's policy through it to start the target's. Here the triples of each domain are summarised by a
linear model ``x' ≈ A x + B a + c`` (:func:`fit_linear_dynamics`), and the map ``P`` (target state → source state,
``x ≈ P y``) is the one under which the target's model becomes the source's (:func:`align_dynamics`):

    P A_t = A_s P,   P B_t = B_s Q,

solved by ridge least squares in each domain's own units. ``Q`` maps the target's actions to the source's (the
identity, truncated or padded, where their numbers differ). Directions of ``y`` that no action moves (features that
are not part of the controlled system) get ``P = 0``. The relative residual of the fit is the alignment's ``error``:
0 for two views of the same linear system, near 1 where the source's dynamics are not a part of the target's;
:func:`align_domains` scores both directions. :func:`map_policy` and :func:`policy_map` carry a source policy Θ_s
(and, row-major vectorised, a projection Ψ) into the target's spaces: ``Θ_t = Q⁺ Θ_s E``, ``E = P`` (and 1 for the
bias).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Ridge of the alignment's least squares, relative to the mean diagonal entry of its normal equations.
RIDGE_DEFAULT = 1e-3
#: Ridge of a domain's state covariance, relative to its mean eigenvalue (a state the random policy barely moves).
WHITENING_RIDGE = 1e-3


@dataclass
class LinearDynamics:
    """
    A domain's transitions as a linear model ``x' ≈ A x + B a + c`` fitted to reward-free triples.

    :param A: ``(n, n)`` the state matrix.
    :param B: ``(n, m)`` the input matrix.
    :param c: ``(n,)`` the offset.
    :param residual: the one-step prediction error, relative to the variance of ``x' − x``.
    :param n_samples: the number of triples it was fitted to.
    :param scale: ``(n, n)`` a square root ``S`` of the states' covariance (``S Sᵀ = Σ_x``, plus a small ridge): the
        domain's own units, in which :func:`align_dynamics` compares domains.
    """

    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    residual: float
    n_samples: int
    scale: np.ndarray

    @property
    def state_dim(self) -> int:
        return int(self.A.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.B.shape[1])


@dataclass
class StateAlignment:
    """
    A linear map from a target domain's states to a source domain's, and how well it aligns them.

    :param projection: ``P`` ``(n_source, n_target)``: a target state ``y`` seen as the source state ``P y``.
    :param action_map: ``Q`` ``(m_source, m_target)``: a target action ``a`` acts as the source action ``Q a``.
    :param error: relative residual of the impulse-response fit in ``[0, 1]`` (0: the same linear system).
    """

    projection: np.ndarray
    action_map: np.ndarray
    error: float


def transitions(observations: np.ndarray, actions: np.ndarray, valid: np.ndarray | None,
                state_dim: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    The ``(x_m, a_m, x_{m+1})`` triples of a batch of trajectories (both steps valid), states without the bias.

    :param observations: ``(N, M, n_x)`` the policy features (the first ``state_dim`` are the state).
    :param actions: ``(N, M, m)`` the actions taken.
    :param valid: ``(N, M)`` the valid steps (``None``: all).
    :param state_dim: the number of state features.
    :return: states ``(K, n)``, actions ``(K, m)`` and next states ``(K, n)``.
    """
    states = observations[:, :, :state_dim]
    keep = np.ones(states.shape[:2], dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    pairs = keep[:, :-1] & keep[:, 1:]
    return states[:, :-1][pairs], actions[:, :-1][pairs], states[:, 1:][pairs]


def fit_linear_dynamics(states: np.ndarray, actions: np.ndarray, next_states: np.ndarray,
                        ridge: float = 1e-8) -> LinearDynamics:
    """
    Least squares ``[A, B, c] = argmin Σ ||x' − A x − B a − c||² + ridge·tr(G)/p · ||[A, B]||²`` (G the regressors'
    Gram matrix, p its size): one regression per next-state coordinate.

    :raises ValueError: With fewer triples than unknowns per coordinate, or non-finite data.
    """
    states, actions, next_states = (np.asarray(v, dtype=np.float64) for v in (states, actions, next_states))
    n, m = states.shape[1], actions.shape[1]
    if states.shape[0] < n + m + 1:
        raise ValueError(f"fit_linear_dynamics needs at least {n + m + 1} transitions, got {states.shape[0]}")
    if not all(np.all(np.isfinite(v)) for v in (states, actions, next_states)):
        raise ValueError("fit_linear_dynamics got NaN or inf transitions")
    regressors = np.hstack([states, actions, np.ones((states.shape[0], 1))])
    gram = regressors.T @ regressors
    penalty = ridge * np.trace(gram) / gram.shape[0] * np.eye(gram.shape[0])
    penalty[-1, -1] = 0.0  # the offset is not shrunk
    coefficients = np.linalg.solve(gram + penalty, regressors.T @ next_states).T
    error = next_states - regressors @ coefficients.T
    change = next_states - states
    scale = float(np.sum((change - change.mean(axis=0)) ** 2))
    residual = float(np.sum(error**2) / scale) if scale > 0 else 0.0
    covariance = np.atleast_2d(np.cov(states, rowvar=False))
    covariance += WHITENING_RIDGE * max(np.trace(covariance) / n, 1e-300) * np.eye(n)
    values, vectors = np.linalg.eigh(covariance)
    return LinearDynamics(A=coefficients[:, :n], B=coefficients[:, n : n + m], c=coefficients[:, -1],
                          residual=residual, n_samples=int(states.shape[0]),
                          scale=vectors * np.sqrt(np.maximum(values, 0.0)))


def default_action_map(source_actions: int, target_actions: int) -> np.ndarray:
    """``Q``: target action i acts as source action i (the identity, truncated or padded with zeros)."""
    return np.eye(source_actions, target_actions)


def align_dynamics(source: LinearDynamics, target: LinearDynamics, ridge: float = RIDGE_DEFAULT) -> StateAlignment:
    """
    The map ``P`` (target → source states) under which the target's linear model becomes the source's (module
    docstring). In each domain's own units (states whitened by :attr:`LinearDynamics.scale`) and with the
    generators ``F = A − I`` (one step's change, well scaled however short the time step),

        P = argmin_P ||P F_t − F_s P||²_F / ||F_s||²_F + ||P B_t − B_s Q||²_F / ||B_s Q||²_F + λ ||P||²_F,

    one linear least-squares problem in ``vec(P)`` (``vec_C(P F) = (Fᵀ ⊗ I) vec_C(P)``, ``vec_C(F P) = (I ⊗ F)
    vec_C(P)``). ``P = 0`` scores 1 (the action term alone), so the residual at the minimum is the ``error``.

    :param source: the known domain's model.
    :param target: the new domain's model.
    :param ridge: λ, relative to the mean diagonal entry of the normal equations.
    :return: ``P``, ``Q`` and the residual in ``[0, 1]``.
    """
    action_map = default_action_map(source.action_dim, target.action_dim)
    n_s, n_t = source.state_dim, target.state_dim
    # In each domain's own units (x = S x̃): Ã = S⁻¹ A S, B̃ = S⁻¹ B; then P = S_s P̃ S_t⁻¹.
    (a_s, b_s), (a_t, b_t) = (_whitened(model) for model in (source, target))
    drift_s, drift_t = a_s - np.eye(n_s), a_t - np.eye(n_t)
    input_s = b_s @ action_map
    scale_f, scale_b = float(np.sum(drift_s**2)), float(np.sum(input_s**2))
    if not (np.isfinite(scale_f) and np.isfinite(scale_b)) or scale_b == 0.0:
        return StateAlignment(np.zeros((n_s, n_t)), action_map, 1.0)
    weight_f = 1.0 / np.sqrt(max(scale_f, 1e-300))
    weight_b = 1.0 / np.sqrt(scale_b)
    # Rows: vec_C(P F_t − F_s P) (n_s·n_t rows), then vec_C(P B_t) − vec_C(B_s Q) (n_s·m_t rows).
    sylvester = np.kron(drift_t.T, np.eye(n_s)) - np.kron(np.eye(n_t), drift_s)
    inputs = np.kron(b_t.T, np.eye(n_s))
    design = np.vstack([weight_f * sylvester, weight_b * inputs])
    response = np.concatenate([np.zeros(n_s * n_t), weight_b * input_s.reshape(-1, order="F")])
    normal = design.T @ design
    if not np.all(np.isfinite(normal)):
        return StateAlignment(np.zeros((n_s, n_t)), action_map, 1.0)
    penalty = ridge * max(np.trace(normal) / normal.shape[0], 1e-300)
    solution = np.linalg.solve(normal + penalty * np.eye(normal.shape[0]), design.T @ response)
    error = float(np.sum((design @ solution - response) ** 2))
    projection = source.scale @ solution.reshape(n_s, n_t, order="F") @ np.linalg.inv(target.scale)
    return StateAlignment(projection, action_map, float(np.clip(error, 0.0, 1.0)))


def align_domains(source: LinearDynamics, target: LinearDynamics, ridge: float = RIDGE_DEFAULT) -> StateAlignment:
    """
    :func:`align_dynamics` from the target to the source, scored both ways: the ``error`` is the larger of the two
    directions' residuals. A source of fewer states can nearly always be read off a richer target (a quotient of
    it), so one direction alone favours small sources; two views of one system align both ways.
    """
    forward = align_dynamics(source, target, ridge)
    reverse = align_dynamics(target, source, ridge)
    return StateAlignment(forward.projection, forward.action_map, max(forward.error, reverse.error))


def _whitened(model: LinearDynamics) -> tuple[np.ndarray, np.ndarray]:
    """``(S⁻¹ A S, S⁻¹ B)``: the model in coordinates where the random policy's states have unit covariance."""
    inverse = np.linalg.inv(model.scale)
    return inverse @ model.A @ model.scale, inverse @ model.B


def feature_map(alignment: StateAlignment, use_bias: bool) -> np.ndarray:
    """``E`` ``(n_x source, n_x target)``: the policy features' map, ``P`` (and 1 from bias to bias)."""
    projection = alignment.projection
    if not use_bias:
        return projection.copy()
    n_s, n_t = projection.shape
    out = np.zeros((n_s + 1, n_t + 1))
    out[:n_s, :n_t] = projection
    out[n_s, n_t] = 1.0
    return out


def map_policy(weights: np.ndarray, alignment: StateAlignment, use_bias: bool) -> np.ndarray:
    """A source gain Θ_s ``(m_s, n_x_s)`` as a target gain ``Θ_t = Q⁺ Θ_s E`` ``(m_t, n_x_t)``: in the target, the
    source's action at the aligned state, read back through the action map."""
    return np.linalg.pinv(alignment.action_map) @ weights @ feature_map(alignment, use_bias)


def policy_map(alignment: StateAlignment, use_bias: bool) -> np.ndarray:
    """``T = Q⁺ ⊗ Eᵀ`` ``(d_t, d_s)``: :func:`map_policy` on row-major vectors, ``vec_R(Q⁺ Θ E) = T vec_R(Θ)``."""
    return np.kron(np.linalg.pinv(alignment.action_map), feature_map(alignment, use_bias).T)


def map_cost(cost_hessian: np.ndarray, alignment: StateAlignment) -> np.ndarray:
    """A source's quadratic cost ``[x; u]ᵀ H_s [x; u]`` read in the target: ``H_t = Dᵀ H_s D``, ``D = diag(P, Q)``
    (a target state ``y`` is the source state ``P y``, a target action ``a`` the source action ``Q a``). Directions
    of ``y`` with ``P = 0`` cost nothing: the caller floors ``H_t`` before an LQR."""
    projection, action_map = alignment.projection, alignment.action_map
    n_s, n_t = projection.shape
    m_s, m_t = action_map.shape
    if cost_hessian.shape != (n_s + m_s, n_s + m_s):
        raise ValueError(f"map_cost: a cost of shape {cost_hessian.shape} for a source of {n_s} states and {m_s} "
                         "actions")
    lift = np.zeros((n_s + m_s, n_t + m_t))
    lift[:n_s, :n_t] = projection
    lift[n_s:, n_t:] = action_map
    return lift.T @ cost_hessian @ lift
