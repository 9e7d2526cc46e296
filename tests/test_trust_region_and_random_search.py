"""The trust-region natural gradient (TrustRegionNAC) and random search (ARS) base learners: the KL of the step,
the σ score against finite differences, a hand-computed ARS update, learning on small tasks, and the algorithm's
plumbing (the learner's own rollouts, the task's learned σ)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.common.sampling import make_sampler
from sb3_xdomain.experiments.learners import first_tasks, run_learner
from sb3_xdomain.learners import ENAC, Trajectories
from sb3_xdomain.learners.natural_gradient import TrustRegionNAC, sampling_sigma
from sb3_xdomain.learners.random_search import PerturbedTrajectories, RandomSearchLearner

N_A, N_X = 2, 3


def random_batch(rng: np.random.Generator, theta: np.ndarray, sigma: np.ndarray, n: int = 30, m: int = 5):
    """Random features, actions from N(Θ x, diag σ²), negative rewards, an early end for one trajectory."""
    obs = rng.standard_normal((n, m, N_X))
    actions = obs @ theta.T + sigma * rng.standard_normal((n, m, N_A))
    rewards = -rng.uniform(0.5, 2.0, size=(n, m)) - (actions**2).sum(axis=2)
    mask = np.ones((n, m), dtype=bool)
    mask[0, 2:] = False
    obs[~mask] = np.nan  # padding after the end must be ignored
    return Trajectories(obs, actions, rewards, mask)


def per_step_fisher(sigma: np.ndarray, batch: Trajectories) -> np.ndarray:
    """(diag σ⁻² ⊗ E[x xᵀ]) over the valid steps, computed here independently of the learner."""
    x = batch.observations[batch.valid]
    return np.kron(np.diag(1.0 / sigma**2), np.einsum("sx,sy->xy", x, x) / len(x))


# ------------------------------------------------------------------------------------------------ trust region
@pytest.mark.parametrize("estimator", ["enac", "fisher"])
@pytest.mark.parametrize("learn_sigma, per_action", [(False, False), (True, False), (True, True)])
def test_trust_region_step_has_the_kl_max_kl(estimator, learn_sigma, per_action):
    rng = np.random.default_rng(3)
    theta, sigma = rng.standard_normal((N_A, N_X)), np.array([0.7, 1.3])
    batch = random_batch(rng, theta, sigma)
    learner = TrustRegionNAC(max_kl=0.03, estimator=estimator, learn_sigma=learn_sigma, sigma_per_action=per_action,
                             sigma_range=(1e-6, 1e6))
    result = learner.step(theta, sigma if per_action or not learn_sigma else 0.9, batch)
    used = sigma if per_action or not learn_sigma else np.full(N_A, 0.9)
    delta = result.alpha - theta.reshape(-1)
    kl = 0.5 * delta @ per_step_fisher(used, batch) @ delta
    if learn_sigma:  # ½ · 2 (Δ log σ_i)² per action that σ_i scales
        log_ratio = np.log(result.sigma / (used if per_action else used[:1]))
        kl += (log_ratio**2).sum() * (1 if per_action else N_A)
        assert result.sigma.shape == ((N_A,) if per_action else (1,))
    else:
        assert result.sigma is None
    np.testing.assert_allclose(kl, 0.03, rtol=1e-10)
    # Γ_t is the Hessian of the σ the batch was sampled with.
    np.testing.assert_allclose(result.hessian, ENAC().hessian(used if per_action or not learn_sigma else 0.9, batch))


def test_trust_region_fisher_estimator_is_the_exact_solve():
    rng = np.random.default_rng(4)
    theta, sigma = rng.standard_normal((N_A, N_X)), np.array([0.8, 0.8])
    batch = random_batch(rng, theta, sigma)
    learner = TrustRegionNAC(estimator="fisher", learn_sigma=False)
    w = learner.natural_gradient(theta, sigma, batch)
    from sb3_xdomain.learners import Reinforce

    g = Reinforce().gradient(theta, 0.8, batch)  # the same baseline REINFORCE gradient for a shared σ
    np.testing.assert_allclose(per_step_fisher(sigma, batch) @ w, g, rtol=1e-8, atol=1e-10)


def log_likelihood(theta: np.ndarray, log_sigma: np.ndarray, batch: Trajectories, i: int) -> float:
    """Σ_m log N(a_m; Θ x_m, diag σ²) of trajectory i."""
    total = 0.0
    for m in range(batch.rewards.shape[1]):
        if batch.valid[i, m]:
            r = (batch.actions[i, m] - theta @ batch.observations[i, m]) / np.exp(log_sigma)
            total += -0.5 * r @ r - log_sigma.sum() - 0.5 * N_A * np.log(2 * np.pi)
    return total


@pytest.mark.parametrize("per_action", [True, False])
def test_sigma_score_is_the_log_likelihood_derivative(per_action):
    rng = np.random.default_rng(5)
    theta, sigma = rng.standard_normal((N_A, N_X)), np.array([0.6, 1.4]) if per_action else np.array([0.9, 0.9])
    batch = random_batch(rng, theta, sigma, n=4)
    scores = TrustRegionNAC(sigma_per_action=per_action).full_scores(theta, sigma, batch)
    eps = 1e-6
    directions = np.eye(N_A) if per_action else np.ones((1, N_A))
    for i in range(batch.n_trajectories):
        fd = [
            (log_likelihood(theta, np.log(sigma) + eps * e, batch, i)
             - log_likelihood(theta, np.log(sigma) - eps * e, batch, i)) / (2 * eps)
            for e in directions
        ]
        np.testing.assert_allclose(scores[i, N_A * N_X:], fd, rtol=1e-6, atol=1e-6)


def test_sigma_is_bounded_relative_to_the_reference():
    rng = np.random.default_rng(6)
    theta = rng.standard_normal((N_A, N_X))
    batch = random_batch(rng, theta, np.array([1.0, 1.0]))
    learner = TrustRegionNAC(max_kl=50.0, sigma_range=(0.9, 1.1))
    learner.sigma_reference = 1.0
    result = learner.step(theta, 1.0, batch)
    assert 0.9 - 1e-12 <= result.sigma[0] <= 1.1 + 1e-12


def test_sampling_sigma():
    assert sampling_sigma([0.5]) == 0.5 and isinstance(sampling_sigma(np.array([0.5])), float)
    np.testing.assert_array_equal(sampling_sigma([0.5, 2.0]), [0.5, 2.0])


# ------------------------------------------------------------------------------------------------ ARS
def test_ars_update_equals_a_hand_computed_one():
    k, m = 3, 2
    directions = np.arange(k * N_A * N_X, dtype=float).reshape(k, N_A, N_X) / 10
    # Returns r⁺ = (−1, −5, −2), r⁻ = (−3, −4, −9); top 2 by max(r⁺, r⁻): directions 0 (−1) and 2 (−2).
    returns = np.array([-1.0, -5.0, -2.0, -3.0, -4.0, -9.0])
    rewards = np.repeat(returns[:, None] / m, m, axis=1)
    obs = np.ones((2 * k, m, N_X))
    batch = PerturbedTrajectories(obs, np.zeros((2 * k, m, N_A)), rewards, directions=directions, noise=0.1)
    learner = RandomSearchLearner(learning_rate=0.5, noise=0.1, top_fraction=0.5)  # b = ceil(1.5) = 2
    theta = np.full((N_A, N_X), 0.25)
    result = learner.step(theta, 1.0, batch)
    spread = np.std([-1.0, -2.0, -3.0, -9.0])
    expected = theta + 0.5 / (2 * spread) * ((-1.0 + 3.0) * directions[0] + (-2.0 + 9.0) * directions[2])
    np.testing.assert_allclose(result.alpha, expected.reshape(-1), rtol=1e-12)
    # Γ_t: the linear-Gaussian Hessian of the visited states with the σ passed to step.
    np.testing.assert_allclose(result.hessian, ENAC().hessian(1.0, batch))


def test_ars_rejects_gaussian_trajectories():
    rng = np.random.default_rng(7)
    theta = rng.standard_normal((N_A, N_X))
    with pytest.raises(ValueError, match="PerturbedTrajectories"):
        RandomSearchLearner().step(theta, 1.0, random_batch(rng, theta, np.ones(N_A)))


@pytest.mark.parametrize("paired", [True, False])
def test_ars_samples_deterministic_perturbations(paired):
    spec = first_tasks(0)[1]  # DM
    env = spec.make()
    sampler = make_sampler(env, None, False, spec.name)
    theta = np.zeros((1, env.observation_space.shape[0]))
    learner = RandomSearchLearner(noise=0.1, paired_starts=paired)
    batch = learner.sample(sampler, theta, 1.0, 10, np.random.default_rng(0))
    assert isinstance(batch, PerturbedTrajectories) and batch.n_trajectories == 10 and batch.n_directions == 5
    x = batch.observations
    # The actions are the deterministic ones of Θ ± ν δ_k.
    for k in range(5):
        for sign, row in ((1, k), (-1, 5 + k)):
            np.testing.assert_allclose(batch.actions[row], x[row] @ (theta + sign * 0.1 * batch.directions[k]).T)
    same_start = np.allclose(x[:5, 0], x[5:, 0])
    assert same_start == paired


# ------------------------------------------------------------------------------------------------ learning
@pytest.mark.parametrize(
    "learner",
    [TrustRegionNAC(max_kl=0.05), TrustRegionNAC(max_kl=0.05, estimator="fisher"),
     RandomSearchLearner(learning_rate=0.1, noise=0.1)],
    ids=["trnac-enac", "trnac-fisher", "ars"],
)
def test_trust_region_and_random_search_improve_small_tasks(learner):
    # SM and DM tasks of suite seed 0, 3 rounds of 40 trajectories from θ = 0, three sampling seeds each.
    for spec in first_tasks(0)[:2]:
        for seed in range(3):
            outcome = run_learner(spec, learner, rounds=3, n_trajectories=40, seed=seed)
            assert outcome["final"] > outcome["zero"] + 0.05 * abs(outcome["zero"]), (spec.name, seed, outcome)


# ------------------------------------------------------------------------------------------------ the algorithm
def small_model(base_learner: str, **kwargs) -> CrossDomainPGELLA:
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM", "HC"), order=["SM-0", "HC-0"] * 3)
    return CrossDomainPGELLA("LinearGaussianPolicy", stream, base_learner=base_learner, n_trajectories=10, seed=0,
                             **kwargs)


def test_algorithm_keeps_each_task_sigma():
    model = small_model("trnac", base_learner_kwargs=dict(max_kl=0.5, sigma_range=(0.5, 2.0)), sigma=0.8)
    assert isinstance(model.base_learner, TrustRegionNAC) and model.base_learner.max_kl == 0.5
    seen = []
    step = model.base_learner.step

    def spy(theta, sigma, trajectories):
        seen.append(sigma)
        return step(theta, sigma, trajectories)

    model.base_learner.step = spy  # type: ignore[method-assign]
    model.learn(4 * 10 * 50)
    assert seen[0] == 0.8 and seen[1] == 0.8  # new tasks start from the model's σ
    sm_sigma = model._task_info["SM-0"]["sigma"]
    assert len(sm_sigma) == 1 and 0.4 <= sm_sigma[0] <= 1.6 and sm_sigma[0] != 0.8
    assert seen[2] != 0.8  # the second visit samples with the learned σ


def test_algorithm_samples_through_the_learner():
    model = small_model("ars", base_learner_kwargs=dict(learning_rate=0.05, noise=0.05))
    model.learn(2 * 10 * 50)
    assert model.n_rounds == 2 and model.num_timesteps == 2 * 10 * 50
    for name in ("SM-0", "HC-0"):
        assert np.all(np.isfinite(model.transferred_weights(name)))
        assert "sigma" not in model._task_info[name]


def test_learned_sigma_and_learner_settings_survive_save_and_load(tmp_path):
    model = small_model("trnac", base_learner_kwargs=dict(max_kl=0.5))
    model.learn(2 * 10 * 50)
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.env)
    assert isinstance(loaded.base_learner, TrustRegionNAC) and loaded.base_learner.max_kl == 0.5
    for name in ("SM-0", "HC-0"):
        assert loaded._task_info[name]["sigma"] == model._task_info[name]["sigma"]
