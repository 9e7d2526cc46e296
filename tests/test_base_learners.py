"""The base learners: score function and Γ against finite differences, eNAC on a linear-quadratic task, the step,
the weightings of Γ and the input checks."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain.learners import ENAC, HESSIAN_WEIGHTINGS, Reinforce, Trajectories

N_A, N_X = 2, 3


def random_batch(rng: np.random.Generator, theta: np.ndarray, sigma: float, n: int = 6, m: int = 5) -> Trajectories:
    """Random features, actions sampled from N(Θ x, σ²), negative rewards, and an early end for two trajectories."""
    obs = rng.standard_normal((n, m, N_X))
    actions = obs @ theta.T + sigma * rng.standard_normal((n, m, N_A))
    rewards = -rng.uniform(0.5, 2.0, size=(n, m))
    mask = np.ones((n, m), dtype=bool)
    mask[0, 3:] = False
    mask[2, 1:] = False
    obs[~mask] = np.nan  # padding after the end must be ignored
    return Trajectories(obs, actions, rewards, mask)


def log_likelihood(theta_flat: np.ndarray, sigma: float, batch: Trajectories, weights: np.ndarray) -> float:
    """Σ_i w_i Σ_m log N(a_m; Θ x_m, σ² I), Θ = θ.reshape(n_a, n_x) (row-major)."""
    theta = theta_flat.reshape(N_A, N_X)
    total = 0.0
    for i in range(batch.n_trajectories):
        for m in range(batch.rewards.shape[1]):
            if batch.valid[i, m]:
                residual = batch.actions[i, m] - theta @ batch.observations[i, m]
                total += weights[i] * (-0.5 * residual @ residual / sigma**2 - N_A * np.log(sigma))
    return total


def lq_batch(theta: float, sigma: float, rng: np.random.Generator, n: int = 50, m: int = 20) -> Trajectories:
    """x' = x + 0.1 a, r = −x² − 0.1 a², a ~ N(θ x, σ²), x_0 ~ N(1, 0.1²)."""
    x = rng.normal(1.0, 0.1, size=n)
    obs, act, rew = np.zeros((n, m, 1)), np.zeros((n, m, 1)), np.zeros((n, m))
    for step in range(m):
        a = theta * x + sigma * rng.standard_normal(n)
        obs[:, step, 0], act[:, step, 0], rew[:, step] = x, a, -(x**2) - 0.1 * a**2
        x = x + 0.1 * a
    return Trajectories(obs, act, rew)


# ------------------------------------------------------------------------------------------------ derivatives
def test_scores_are_the_gradient_of_the_log_likelihood():
    rng = np.random.default_rng(0)
    theta, sigma = rng.standard_normal((N_A, N_X)), 0.7
    batch = random_batch(rng, theta, sigma)
    scores = ENAC().scores(theta, sigma, batch)
    assert scores.shape == (batch.n_trajectories, N_A * N_X)
    eps = 1e-6
    for i in range(batch.n_trajectories):
        weights = np.eye(batch.n_trajectories)[i]
        fd = np.array(
            [
                (
                    log_likelihood(theta.reshape(-1) + eps * e, sigma, batch, weights)
                    - log_likelihood(theta.reshape(-1) - eps * e, sigma, batch, weights)
                )
                / (2 * eps)
                for e in np.eye(N_A * N_X)
            ]
        )
        np.testing.assert_allclose(scores[i], fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("weighting", HESSIAN_WEIGHTINGS)
@pytest.mark.parametrize("normalize_weights", [False, True])
def test_hessian_is_the_weighted_log_likelihood_curvature(weighting, normalize_weights):
    rng = np.random.default_rng(1)
    theta, sigma = rng.standard_normal((N_A, N_X)), 0.5
    batch = random_batch(rng, theta, sigma)
    floor = 1e-9
    learner = ENAC(
        hessian_weighting=weighting, normalize_weights=normalize_weights, hessian_ridge=0.0, hessian_ridge_floor=floor
    )
    gamma_t = learner.hessian(sigma, batch)
    weights = learner.trajectory_weights(batch)
    if weighting == "cost":
        raw = -batch.returns
    elif weighting == "shifted":
        raw = batch.returns - batch.returns.min()
    else:
        raw = np.ones(batch.n_trajectories)
    np.testing.assert_allclose(weights, raw / raw.mean() if normalize_weights else raw, rtol=1e-12)

    def objective(flat):  # −(1/N) Σ_i w_i log p(τ_i): its Hessian is Γ (paper §5.2)
        return -log_likelihood(flat, sigma, batch, weights) / batch.n_trajectories

    eps, dim, center = 1e-3, N_A * N_X, theta.reshape(-1)
    fd = np.zeros((dim, dim))
    for a in range(dim):
        for b in range(dim):
            ea, eb = eps * np.eye(dim)[a], eps * np.eye(dim)[b]
            fd[a, b] = (
                objective(center + ea + eb)
                - objective(center + ea - eb)
                - objective(center - ea + eb)
                + objective(center - ea - eb)
            ) / (4 * eps**2)
    np.testing.assert_allclose(gamma_t - floor * np.eye(dim), fd, rtol=1e-5, atol=1e-6)
    # the row-major structure: I_{n_a} ⊗ (Σ w x xᵀ) / σ²
    block = gamma_t[:N_X, :N_X]
    np.testing.assert_allclose(gamma_t, np.kron(np.eye(N_A), block), atol=1e-12)


@pytest.mark.parametrize("weighting", HESSIAN_WEIGHTINGS)
def test_hessian_is_symmetric_positive_definite(weighting):
    rng = np.random.default_rng(2)
    sigma = 1.0
    obs = rng.standard_normal((2, 1, N_X))  # two steps in all: Σ x xᵀ has rank <= 2 < n_x, the ridge makes Γ PD
    batch = Trajectories(obs, rng.standard_normal((2, 1, N_A)), -rng.uniform(1.0, 2.0, size=(2, 1)))
    for learner in (ENAC(hessian_weighting=weighting), Reinforce(hessian_weighting=weighting)):
        gamma_t = learner.hessian(sigma, batch)
        np.testing.assert_array_equal(gamma_t, gamma_t.T)
        eigenvalues = np.linalg.eigvalsh(gamma_t)
        assert eigenvalues[0] > 0
        ridge = learner.hessian_ridge * np.trace(gamma_t) / gamma_t.shape[0]
        assert eigenvalues[0] == pytest.approx(ridge + learner.hessian_ridge_floor, rel=1e-3)


def test_cost_weighting_of_positive_rewards_falls_back_to_fisher():
    rng = np.random.default_rng(3)
    theta, sigma = np.zeros((N_A, N_X)), 1.0
    batch = random_batch(rng, theta, sigma)
    positive = Trajectories(batch.observations, batch.actions, -batch.rewards, batch.mask)
    with pytest.warns(RuntimeWarning, match="falling back"):
        gamma_cost = ENAC(hessian_weighting="cost").hessian(sigma, positive)
    np.testing.assert_allclose(gamma_cost, ENAC(hessian_weighting="fisher").hessian(sigma, positive))


# ------------------------------------------------------------------------------------------------ learning
def test_enac_improves_a_linear_quadratic_task():
    rng = np.random.default_rng(4)
    learner = ENAC(learning_rate=0.5)
    theta, sigma = np.zeros((1, 1)), 0.5
    returns = []
    for _ in range(20):
        result = learner.step(theta, sigma, lq_batch(theta[0, 0], sigma, rng))
        returns.append(result.mean_return)
        theta = result.alpha.reshape(1, 1)
    assert returns[0] == pytest.approx(-21.0, abs=1.0)
    assert np.mean(returns[-5:]) > returns[0] + 10.0  # −21 → about −5
    assert -3.0 < theta[0, 0] < -1.0  # the optimal gain is negative


def test_enac_recovers_an_exact_linear_return():
    """If R_i = ψ_iᵀ w + J exactly, the regression (Peters & Schaal 2008) returns w."""
    rng = np.random.default_rng(5)
    theta, sigma = rng.standard_normal((N_A, N_X)), 0.8
    batch = random_batch(rng, theta, sigma, n=40)
    learner = ENAC()
    w = rng.standard_normal(N_A * N_X)
    rewards = np.zeros_like(batch.rewards)
    rewards[:, 0] = learner.scores(theta, sigma, batch) @ w + 3.0
    exact = Trajectories(batch.observations, batch.actions, rewards, batch.mask)
    np.testing.assert_allclose(learner.gradient(theta, sigma, exact), w, rtol=1e-8, atol=1e-8)


def test_enac_rank_deficient_regression_is_finite():
    rng = np.random.default_rng(6)
    theta, sigma = np.zeros((N_A, N_X)), 1.0
    batch = random_batch(rng, theta, sigma, n=3)  # 3 trajectories, 7 unknowns
    result = ENAC().step(theta, sigma, batch)
    assert np.all(np.isfinite(result.alpha)) and np.all(np.isfinite(result.gradient))


@pytest.mark.parametrize("learner_class", [ENAC, Reinforce])
@pytest.mark.parametrize("normalize_step", [False, True])
def test_step_is_learning_rate_times_gradient(learner_class, normalize_step):
    rng = np.random.default_rng(7)
    theta, sigma = rng.standard_normal((N_A, N_X)), 0.5
    batch = random_batch(rng, theta, sigma, n=20)
    learner = learner_class(learning_rate=0.3, normalize_step=normalize_step)
    result = learner.step(theta, sigma, batch)
    direction = result.gradient / np.linalg.norm(result.gradient) if normalize_step else result.gradient
    np.testing.assert_allclose(result.alpha - theta.reshape(-1), 0.3 * direction, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.gradient, learner.gradient(theta, sigma, batch))
    assert result.mean_return == pytest.approx(float(np.where(batch.valid, batch.rewards, 0).sum(1).mean()))
    # a flat θ is read row-major
    np.testing.assert_allclose(learner.step(theta.reshape(-1), sigma, batch).alpha, result.alpha)


def test_reinforce_uses_the_optimal_baseline():
    rng = np.random.default_rng(8)
    theta, sigma = rng.standard_normal((N_A, N_X)), 0.5
    batch = random_batch(rng, theta, sigma, n=10)
    learner = Reinforce()
    psi = learner.scores(theta, sigma, batch)
    returns = batch.returns
    expected = [
        np.mean(psi[:, h] * (returns - np.sum(psi[:, h] ** 2 * returns) / np.sum(psi[:, h] ** 2)))
        for h in range(psi.shape[1])
    ]
    np.testing.assert_allclose(learner.gradient(theta, sigma, batch), expected, rtol=1e-12)


def test_discounted_returns():
    batch = Trajectories(np.zeros((1, 3, 1)), np.zeros((1, 3, 1)), np.array([[1.0, 2.0, 4.0]]))
    assert batch.discounted_returns(0.5)[0] == pytest.approx(1.0 + 1.0 + 1.0)
    assert batch.returns[0] == 7.0


# ------------------------------------------------------------------------------------------------ bad inputs
def test_nan_rewards_raise():
    rng = np.random.default_rng(9)
    theta, sigma = np.zeros((N_A, N_X)), 1.0
    batch = random_batch(rng, theta, sigma)
    batch.rewards[1, 2] = np.nan
    with pytest.raises(ValueError, match=r"rewards contains 1 non-finite value.*\(1, 2\)"):
        ENAC().step(theta, sigma, batch)
    batch.rewards[1, 2] = -1.0
    batch.rewards[0, 4] = np.nan  # after the end of trajectory 0: ignored
    assert np.isfinite(ENAC().step(theta, sigma, batch).alpha).all()


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda b: setattr(b, "actions", b.actions[:, :-1]), "actions must have shape"),
        (lambda b: setattr(b, "observations", b.observations[..., 0]), "observations must have shape"),
        (lambda b: setattr(b, "mask", b.mask[:, :2]), "mask must have shape"),
        (lambda b: setattr(b, "mask", np.zeros_like(b.mask)), "no step as valid"),
        (lambda b: b.actions.__setitem__((1, 0, 0), np.inf), "actions contains"),
    ],
)
def test_malformed_trajectories_raise(edit, message):
    rng = np.random.default_rng(10)
    theta, sigma = np.zeros((N_A, N_X)), 1.0
    batch = random_batch(rng, theta, sigma)
    edit(batch)
    with pytest.raises(ValueError, match=message):
        ENAC().step(theta, sigma, batch)


def test_bad_parameters_raise():
    rng = np.random.default_rng(11)
    theta, sigma = np.zeros((N_A, N_X)), 1.0
    batch = random_batch(rng, theta, sigma)
    with pytest.raises(ValueError, match="theta must have shape"):
        ENAC().step(np.zeros((N_X, N_A)), sigma, batch)
    with pytest.raises(ValueError, match="sigma"):
        ENAC().step(theta, 0.0, batch)
    with pytest.raises(ValueError, match="hessian_weighting"):
        ENAC(hessian_weighting="reward").step(theta, sigma, batch)
    with pytest.raises(ValueError, match="theta contains"):
        ENAC().step(np.full((N_A, N_X), np.nan), sigma, batch)
