"""The model-based base learner (certainty-equivalent control of a fitted linear model): the model and the LQR gain
of a known linear-quadratic system, Γ_t against finite differences of the model's cost, the bias feature, the
fallback, bad input, and learning inside CrossDomainPGELLA."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.experiments.compare import batch_return
from sb3_xdomain.experiments.learners import first_tasks
from sb3_xdomain.learners import BASE_LEARNERS, ModelBasedLearner, Trajectories, make_base_learner
from sb3_xdomain.learners.model_based import secant_hessian

A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, -0.1, 0.98]])  # unstable open loop
B = np.array([[0.0, 0.0], [0.1, 0.0], [0.02, 0.1]])
Q, R = np.diag([1.0, 0.5, 0.2]), np.diag([0.1, 0.3])


def linear_quadratic_batch(theta: np.ndarray, n: int = 60, m: int = 20, bias: bool = False, seed: int = 0,
                           offset: np.ndarray | None = None) -> Trajectories:
    """Rollouts of x' = A x + B a (+ offset) with a ~ N(Θ x, 1) and the exactly quadratic reward −(xᵀQx + aᵀRa)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, 3))
    observations, actions, rewards = [], [], []
    for _ in range(m):
        features = np.hstack([x, np.ones((n, 1))]) if bias else x
        a = features @ theta.T + rng.standard_normal((n, 2))
        observations.append(features)
        actions.append(a)
        rewards.append(-np.einsum("ni,ij,nj->n", x, Q, x) - np.einsum("ni,ij,nj->n", a, R, a))
        x = x @ A.T + a @ B.T + (0.0 if offset is None else offset)
    return Trajectories(np.stack(observations, 1), np.stack(actions, 1), np.stack(rewards, 1))


def true_lqr_gain() -> np.ndarray:
    p = scipy.linalg.solve_discrete_are(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ p @ B, B.T @ p @ A)


def test_registered_and_accepts_the_algorithm_settings():
    assert BASE_LEARNERS["model"] is ModelBasedLearner and not ModelBasedLearner.steps_along_gradient
    learner = make_base_learner("model", learning_rate=0.3, gamma=1.0, hessian_weighting="fisher", hessian_ridge=1e-6,
                                normalize_step=True, step_fraction=0.5)
    assert learner.step_fraction == 0.5
    for bad in (dict(step_fraction=0.0), dict(step_fraction=1.5), dict(locality=-1.0), dict(hessian_scale="x"),
                dict(refine_iterations=-1)):
        with pytest.raises(ValueError):
            make_base_learner("model", **bad)


def test_fits_the_true_model_and_recovers_its_lqr_gain():
    batch = linear_quadratic_batch(np.zeros((2, 3)))
    # The exact fit: no locality weights, the full quadratic with its linear terms, no prior toward an isotropic cost.
    learner = ModelBasedLearner(locality=None, refine_iterations=0, model_ridge=1e-12, cost_linear=True, cost_prior=0.0)
    model = learner.fit(batch)
    np.testing.assert_allclose(model.a_matrix, A, atol=1e-8)
    np.testing.assert_allclose(model.b_matrix, B, atol=1e-8)
    np.testing.assert_allclose(model.offset, 0.0, atol=1e-8)
    np.testing.assert_allclose(model.cost_hessian, scipy.linalg.block_diag(Q, R), atol=1e-7)
    np.testing.assert_allclose(model.cost_linear, 0.0, atol=1e-7)
    result = learner.step(np.zeros((2, 3)), 1.0, batch)
    np.testing.assert_allclose(result.alpha.reshape(2, 3), true_lqr_gain(), rtol=1e-5, atol=1e-6)
    # The defaults (prior toward an isotropic cost, no linear terms) stay close on this well-excited batch.
    default = ModelBasedLearner(locality=None, refine_iterations=0).step(np.zeros((2, 3)), 1.0, batch)
    np.testing.assert_allclose(default.alpha.reshape(2, 3), true_lqr_gain(), rtol=0.05, atol=0.02)


def test_refined_gain_is_the_optimal_stationary_gain_of_the_finite_horizon():
    batch = linear_quadratic_batch(np.zeros((2, 3)), m=15)
    learner = ModelBasedLearner(locality=None, model_ridge=1e-12, cost_prior=0.0)
    model = learner.fit(batch)
    result = learner.step(np.zeros((2, 3)), 1.0, batch)
    # A stationary point of the model's (= the true) finite-horizon cost, and better than the infinite-horizon LQR.
    gradient = learner._model_gradient(model, result.alpha.reshape(2, 3))
    assert np.linalg.norm(gradient) < 1e-6 * np.linalg.norm(learner._model_gradient(model, np.zeros((2, 3))))
    assert learner.model_cost(model, result.alpha) <= learner.model_cost(model, true_lqr_gain()) + 1e-9
    # The true cost of the gain: simulate the true system from the batch's start states, mean action.
    x, cost = batch.observations[:, 0].copy(), 0.0
    gain = result.alpha.reshape(2, 3)
    for _ in range(batch.observations.shape[1]):
        a = x @ gain.T
        cost += np.mean(np.einsum("ni,ij,nj->n", x, Q, x) + np.einsum("ni,ij,nj->n", a, R, a))
        x = x @ A.T + a @ B.T
    np.testing.assert_allclose(learner.model_cost(model, result.alpha), cost, rtol=1e-6)


def test_hessian_matches_finite_differences_of_the_model_cost():
    theta = 0.1 * np.ones((2, 3))
    batch = linear_quadratic_batch(theta, m=10)
    learner = ModelBasedLearner(locality=None, step_fraction=0.5, hessian_ridge=1e-12, hessian_ridge_floor=1e-12,
                                hessian_scale="model", hessian_radius=0.0)  # the local Hessian
    result = learner.step(theta, 1.0, batch)
    model = learner.fit(batch)
    alpha, eps, d = result.alpha, 1e-4, result.alpha.size
    numeric = np.zeros((d, d))
    for i in range(d):
        for j in range(d):
            ei, ej = eps * np.eye(d)[i], eps * np.eye(d)[j]
            numeric[i, j] = (learner.model_cost(model, alpha + ei + ej) - learner.model_cost(model, alpha + ei - ej)
                             - learner.model_cost(model, alpha - ei + ej)
                             + learner.model_cost(model, alpha - ei - ej)) / (4 * eps**2)
    np.testing.assert_allclose(result.hessian, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())
    assert np.all(np.linalg.eigvalsh(result.hessian) > 0)
    # The default scale: the same matrix, scaled to the trace of the batch's Fisher Γ (mean Σ_m I ⊗ x xᵀ / σ²).
    learner.hessian_scale = "fisher"
    scaled = learner.step(theta, 1.0, batch).hessian
    x = batch.observations.reshape(-1, 3)
    np.testing.assert_allclose(np.trace(scaled), 2 * np.trace(x.T @ x) / batch.n_trajectories, rtol=1e-6)
    np.testing.assert_allclose(scaled / np.trace(scaled), numeric / np.trace(numeric), rtol=1e-4, atol=1e-8)
    # step_fraction = 0.5: half way from θ to the certainty-equivalent gain.
    full = ModelBasedLearner(locality=None, hessian_radius=0.0).step(theta, 1.0, batch).alpha
    np.testing.assert_allclose(result.alpha, 0.5 * (theta.reshape(-1) + full), rtol=1e-10)


def test_bias_feature_is_a_constant_not_a_state():
    theta = np.zeros((2, 4))
    learner = ModelBasedLearner(locality=None, refine_iterations=0, model_ridge=1e-12, cost_prior=0.0)
    model = learner.fit(linear_quadratic_batch(theta, bias=True))
    np.testing.assert_array_equal(model.states, [0, 1, 2])
    np.testing.assert_array_equal(model.constants, [0, 0, 0, 1])
    # No offset in the system: the LQR gain on the states, θ's (zero) gain on the bias; with L-BFGS the bias gain
    # stays small (the cost is symmetric in x).
    alpha = learner.step(theta, 1.0, linear_quadratic_batch(theta, bias=True)).alpha.reshape(2, 4)
    np.testing.assert_allclose(alpha[:, :3], true_lqr_gain(), rtol=1e-5, atol=1e-6)
    refined = ModelBasedLearner(locality=None).step(theta, 1.0, linear_quadratic_batch(theta, bias=True))
    assert np.abs(refined.alpha.reshape(2, 4)[:, 3]).max() < 0.05  # the start states' sample mean is not 0
    # A constant drift: the bias gain pushes against it, lowering the model's cost below the feedback-only gain.
    drifting = linear_quadratic_batch(theta, bias=True, offset=np.array([0.0, 0.05, 0.0]))
    learner = ModelBasedLearner(locality=None)
    model = learner.fit(drifting)
    np.testing.assert_allclose(model.offset, [0.0, 0.05, 0.0], atol=1e-8)
    alpha = learner.step(theta, 1.0, drifting).alpha.reshape(2, 4)
    no_bias = alpha.copy()
    no_bias[:, 3] = 0.0
    assert np.abs(alpha[:, 3]).max() > 1e-3
    assert learner.model_cost(model, alpha) < learner.model_cost(model, no_bias)


def test_bad_input_raises_a_clear_value_error():
    learner = ModelBasedLearner()
    batch = linear_quadratic_batch(np.zeros((2, 3)))
    batch.rewards[3, 4] = np.nan
    with pytest.raises(ValueError, match="rewards contains 1 non-finite"):
        learner.step(np.zeros((2, 3)), 1.0, batch)
    short = linear_quadratic_batch(np.zeros((2, 3)), n=2, m=3)
    with pytest.raises(ValueError, match="at least 12 transitions"):
        learner.step(np.zeros((2, 3)), 1.0, short)
    with pytest.raises(ValueError, match="theta must have shape"):
        learner.step(np.zeros((3, 3)), 1.0, linear_quadratic_batch(np.zeros((2, 3))))


def test_unidentifiable_model_falls_back_to_theta():
    batch = linear_quadratic_batch(np.zeros((2, 3)))
    batch.actions[..., 1] = 0.0  # the second action never varies: B's second column is not identified
    theta = 0.2 * np.ones((2, 3))
    with pytest.warns(RuntimeWarning, match="stays at θ"):
        result = ModelBasedLearner().step(theta, 1.0, batch)
    np.testing.assert_array_equal(result.alpha, theta.reshape(-1))
    assert np.all(np.isfinite(result.hessian)) and np.all(np.linalg.eigvalsh(result.hessian) > 0)
    assert result.excess_loss is None  # no model, no estimate of the loss beyond Γ


def test_learns_inside_cdpgella(tmp_path):
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM", "CP"))
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, base_learner="model", n_trajectories=30, seed=0,
                              base_learner_kwargs=dict(step_fraction=0.9))
    assert isinstance(model.base_learner, ModelBasedLearner) and model.base_learner.step_fraction == 0.9
    model.learn(4 * 30 * 50)
    assert model.n_rounds == 4
    for spec in first_tasks(0)[:3:2]:  # SM-0 and CP-0
        theta = model.transferred_weights(spec.name)
        assert np.all(np.isfinite(theta))
        env = spec.make()
        learned = batch_return(env, lambda x, theta=theta: x @ theta.T)
        zero = batch_return(env, lambda x, theta=theta: x @ np.zeros_like(theta).T)
        assert learned > zero, (spec.name, learned, zero)
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.env)
    assert isinstance(loaded.base_learner, ModelBasedLearner) and loaded.base_learner.step_fraction == 0.9
    np.testing.assert_array_equal(loaded.transferred_weights("SM-0"), model.transferred_weights("SM-0"))


def test_saturated_actions_are_detected_and_the_model_stays_exact():
    """The environment clips the actions, the batch holds them unclipped: the bound is estimated from the fit."""
    rng = np.random.default_rng(1)
    n, m, bound = 60, 20, 1.5
    x = rng.standard_normal((n, 3))
    observations, actions, rewards = [], [], []
    for _ in range(m):
        a = 2.0 * rng.standard_normal((n, 2))
        acted = np.clip(a, -bound, bound)
        observations.append(x)
        actions.append(a)
        rewards.append(-np.einsum("ni,ij,nj->n", x, Q, x) - np.einsum("ni,ij,nj->n", acted, R, acted))
        x = x @ A.T + acted @ B.T
    batch = Trajectories(np.stack(observations, 1), np.stack(actions, 1), np.stack(rewards, 1))
    learner = ModelBasedLearner(locality=None, model_ridge=1e-12, cost_prior=0.0)
    model = learner.fit(batch)
    np.testing.assert_allclose(model.action_bound, bound, rtol=1e-3)
    np.testing.assert_allclose(model.b_matrix, B, atol=1e-3)
    assert np.isinf(ModelBasedLearner(locality=None).fit(linear_quadratic_batch(np.zeros((2, 3)))).action_bound).all()
    result = learner.step(np.zeros((2, 3)), 1.0, batch)
    assert np.all(np.isfinite(result.alpha)) and np.all(np.linalg.eigvalsh(result.hessian) > 0)


def nearly_always_saturated_batch(bounds: np.ndarray, scale: float = 20.0, seed: int = 2) -> Trajectories:
    """The linear system driven by actions so large that 94–97 % of them saturate (as under a high gain): the
    environment acts with ``clip(a, −b, b)``, the batch holds ``a``."""
    rng = np.random.default_rng(seed)
    n, m = 100, 10
    x = rng.standard_normal((n, 3))
    observations, actions, rewards = [], [], []
    for _ in range(m):
        a = scale * rng.standard_normal((n, 2))
        acted = np.clip(a, -bounds, bounds)
        observations.append(x)
        actions.append(a)
        rewards.append(-np.einsum("ni,ij,nj->n", x, Q, x) - np.einsum("ni,ij,nj->n", acted, R, acted))
        x = 0.5 * (x @ A.T + acted @ B.T)  # contracted, so that the states stay of order one over the steps
    return Trajectories(np.stack(observations, 1), np.stack(actions, 1), np.stack(rewards, 1))


@pytest.mark.parametrize("seed", [2, 3, 4])
def test_bound_found_when_nearly_every_action_saturates(seed):
    """Below the 5 % quantile of |a| and for both actions: a bound estimated too high shrinks the fitted B by the same
    factor and inflates the certainty-equivalent gain (the runaway of ``docs/base_learners.md``)."""
    bounds = np.array([1.5, 0.7])
    batch = nearly_always_saturated_batch(bounds, seed=seed)
    assert np.mean(np.abs(batch.actions) > bounds) > 0.94
    model = ModelBasedLearner(locality=None, model_ridge=1e-12, cost_prior=0.0).fit(batch)
    np.testing.assert_allclose(model.action_bound, bounds, rtol=0.02)
    np.testing.assert_allclose(model.b_matrix, 0.5 * B, atol=1e-3)


def test_unchecked_ridge_fit_solves_a_singular_design():
    """``max_condition=inf`` (the cost fits) means no check: the ridge keeps a singular Gram matrix solvable."""
    from sb3_xdomain.learners.system_id import ModelFitError, _ridge_lstsq

    design = np.hstack([np.ones((50, 1)), np.ones((50, 1)), np.arange(50.0)[:, None]])  # two equal columns
    solution = _ridge_lstsq(design, np.arange(50.0), 1e-6, np.inf, np.ones(50))
    np.testing.assert_allclose(design @ solution, np.arange(50.0), atol=1e-4)
    with pytest.raises(ModelFitError, match="condition number"):
        _ridge_lstsq(design, np.arange(50.0), 1e-6, 1e12, np.ones(50))


@pytest.mark.parametrize("saturation", [None, 0.5])
def test_adjoint_gradient_matches_finite_differences_and_torch_autograd(saturation):
    # The numpy adjoint of J against central differences of J itself, and against the torch autograd graph of
    # the same J (the benchmark's baseline), on the models of real batches of every domain, with and without an
    # action saturation.
    import dataclasses

    from sb3_xdomain.benchmarks.model_cost_benchmark import suite_models, torch_cost_and_gradient
    from sb3_xdomain.learners.model_cost import cost_and_gradient

    for _, fitted, gain in suite_models(seed=3):
        bound = np.inf if saturation is None else saturation
        model = dataclasses.replace(fitted, action_bound=np.full_like(fitted.action_bound, bound))
        value, gradient = cost_and_gradient(model, gain)
        torch_value, torch_gradient = torch_cost_and_gradient(model, gain)
        assert value == pytest.approx(torch_value, rel=1e-12)
        np.testing.assert_allclose(gradient, torch_gradient, rtol=1e-9, atol=1e-12 * np.abs(torch_gradient).max())
        eps = 1e-6
        numeric = [(cost_and_gradient(model, gain + eps * e, gradient=False)[0]
                    - cost_and_gradient(model, gain - eps * e, gradient=False)[0]) / (2 * eps)
                   for e in np.eye(gain.size)]
        np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-6 * np.abs(gradient).max())


def test_model_cost_benchmark_runs_and_the_two_agree():
    from sb3_xdomain.benchmarks import model_cost_benchmark

    rows = model_cost_benchmark.run(seed=0, repeats=1)
    assert {row["cost"] for row in rows} == {"moments", "saturated"} and len(rows) == 12
    assert max(row["gradient_difference"] for row in rows) < 1e-9
    assert max(row["hessian_difference"] for row in rows) < 1e-5
    assert all(row["grad_numpy_s"] > 0 and row["grad_torch_s"] > 0 for row in rows)


def test_excess_loss_is_what_the_hessian_approximates_near_alpha_and_not_far():
    """``excess_loss(θ) = 2κ (J(θ) − J(α))``: near the CE gain it is ``||θ − α||²_Γ`` (both scales); far along a
    direction it is whatever the model says, here more than the quadratic along the gain itself."""
    theta = 0.1 * np.ones((2, 3))
    batch = linear_quadratic_batch(theta, m=10)
    for scale in ("model", "fisher"):
        learner = ModelBasedLearner(locality=None, hessian_ridge=1e-12, hessian_ridge_floor=1e-12, hessian_scale=scale,
                                    hessian_radius=0.0)
        result = learner.step(theta, 1.0, batch)
        assert result.excess_loss is not None
        assert result.excess_loss(result.alpha) == pytest.approx(0.0, abs=1e-9)
        for seed in range(3):
            direction = np.random.default_rng(seed).standard_normal(result.alpha.size)
            step = 1e-3 * direction / np.linalg.norm(direction)
            quadratic = step @ result.hessian @ step
            assert result.excess_loss(result.alpha + step) == pytest.approx(quadratic, rel=1e-3)
    # Far away the two part: the zero gain costs the model more (or less) than the quadratic says, not the same.
    far = result.excess_loss(np.zeros_like(result.alpha))
    assert far > 0 and abs(far - result.alpha @ result.hessian @ result.alpha) > 1e-3 * far


def test_secant_hessian_raises_each_flat_direction_to_the_models_curvature_over_the_radius():
    """``hessian_radius``: each eigenvalue of ∇²J(α) raised to ``(J(α + r v) + J(α − r v) − 2 J(α)) / r²`` along its
    eigenvector (r = hessian_radius · ||α||), never lowered, never above the largest; r → 0 gives ∇²J back."""
    theta = 0.1 * np.ones((2, 3))
    batch = linear_quadratic_batch(theta, m=10)
    local = ModelBasedLearner(locality=None, hessian_scale="model", hessian_radius=0.0, hessian_ridge=1e-12,
                              hessian_ridge_floor=1e-12)
    alpha = local.step(theta, 1.0, batch).alpha.reshape(2, 3)
    model = local.fit(batch)
    hessian = local.model_hessian(model, alpha)
    eigenvalues, vectors = np.linalg.eigh(hessian)
    radius = float(np.linalg.norm(alpha))
    raised = secant_hessian(model, alpha, hessian, radius)
    new_values = np.array([v @ raised @ v for v in vectors.T])
    assert np.all(new_values >= eigenvalues - 1e-12) and np.all(new_values <= eigenvalues[-1] * (1 + 1e-12))
    for i, v in enumerate(vectors.T):
        step = radius * v.reshape(alpha.shape)
        secant = (local.model_cost(model, alpha + step) + local.model_cost(model, alpha - step)
                  - 2 * local.model_cost(model, alpha)) / radius**2
        assert new_values[i] == pytest.approx(min(max(eigenvalues[i], secant), eigenvalues[-1]), rel=1e-9)
    assert np.any(new_values > eigenvalues * 1.01)  # the LQ cost is not quadratic in the gain: something is raised
    np.testing.assert_allclose(secant_hessian(model, alpha, hessian, 1e-4 * radius), hessian,
                               rtol=1e-3, atol=1e-6 * eigenvalues[-1])
    # The learner with hessian_radius=1 returns the raised Γ (same scale "model", no floor to speak of).
    wide = ModelBasedLearner(locality=None, hessian_scale="model", hessian_ridge=1e-12, hessian_ridge_floor=1e-12,
                             hessian_radius=1.0)
    np.testing.assert_allclose(wide.step(theta, 1.0, batch).hessian, raised, rtol=1e-8, atol=1e-10)
    with pytest.raises(ValueError, match="hessian_radius"):
        ModelBasedLearner(hessian_radius=-1.0).step(theta, 1.0, batch)
