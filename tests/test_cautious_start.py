"""``new_task_start="cautious"``: the model-based learner's expensive-control gain, and the start that chooses between
the group's mean α_t and its tasks' cautious gains by how each would have served the group's own tasks
(docs/prior.md, "A cautious start")."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.learners import ModelBasedLearner, Trajectories
from sb3_xdomain.learners.model_based import cautious_gain, lqr_gain

N, HORIZON = 10, 50
# An inverted pendulum, discretised (x = angle, rate; a = torque): one unstable pole, as in the cart-poles.
A = np.array([[1.0, 0.05], [0.6, 1.0]])
B = np.array([[0.0], [0.05]])


def pendulum_batch(n: int = 60, m: int = 20, seed: int = 0) -> Trajectories:
    """Rollouts of x' = A x + B a with a ~ N(0, 1) and the quadratic reward −(xᵀx + 0.1 a²)."""
    rng = np.random.default_rng(seed)
    x = 0.1 * rng.standard_normal((n, 2))
    observations, actions, rewards = [], [], []
    for _ in range(m):
        a = rng.standard_normal((n, 1))
        observations.append(x)
        actions.append(a)
        rewards.append(-np.sum(x**2, axis=1) - 0.1 * a[:, 0] ** 2)
        x = x @ A.T + a @ B.T
    return Trajectories(np.stack(observations, 1), np.stack(actions, 1), np.stack(rewards, 1))


def spectral_radius(gain: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A + B @ gain))))


def test_a_costlier_action_gives_a_gentler_gain_that_still_stabilises_the_system():
    learner = ModelBasedLearner(locality=None, refine_iterations=0, model_ridge=1e-12, cost_linear=True,
                                cost_prior=0.0)
    model = learner.fit(pendulum_batch())
    np.testing.assert_allclose(cautious_gain(model, np.zeros((1, 2)), 1.0), lqr_gain(model), atol=1e-12)
    assert max(abs(np.linalg.eigvals(A))) > 1  # the open loop is unstable: the zero gain does not do
    norms = []
    for factor in (1.0, 16.0, 256.0, 4096.0):
        gain = cautious_gain(model, np.zeros((1, 2)), factor)
        assert spectral_radius(gain) < 1
        norms.append(np.linalg.norm(gain))
    assert all(later < earlier for earlier, later in itertools.pairwise(norms))
    # The step returns it with α_t, and the model's relative cost, zero at α_t and positive away from it.
    result = ModelBasedLearner(locality=None).step(np.zeros((1, 2)), 1.0, pendulum_batch())
    assert result.cautious_alpha is not None and result.cautious_alpha.shape == (2,)
    assert result.relative_cost is not None
    assert result.relative_cost(result.alpha) == pytest.approx(0.0, abs=1e-12)
    assert result.relative_cost(result.cautious_alpha) > 0
    assert result.relative_cost(100.0 * np.ones(2)) > 10  # a destabilising gain: e¹⁰ times α_t's cost and more
    too_cheap = ModelBasedLearner(cautious_cost_factor=0.5)
    with pytest.raises(ValueError, match="cautious_cost_factor"):
        too_cheap.step(np.zeros((1, 2)), 1.0, pendulum_batch())


def cart_pole_model(start: str, learner: str = "model") -> CrossDomainPGELLA:
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=4, domains=("CP",), order="cycle")
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=N, seed=0, base_learner=learner,
                              new_task_start=start)
    model.learn(7 * N * HORIZON)  # CP-0..3, then CP-0..2 again: every task is scored against the others
    return model


def test_the_start_is_the_mean_cautious_gain_exactly_when_the_tasks_scores_favour_it(tmp_path):
    model = cart_pole_model("cautious")
    records = {name: model._task_info[name] for name in model.tasks}
    assert all("cautious_weights" in record for record in records.values())
    scored = [record["start_scores"] for record in records.values() if "start_scores" in record]
    assert len(scored) == 4  # CP-3 was scored against CP-0..2 and the others against the other three
    new_task = make_suite_stream(suite_seed=1, tasks_per_domain=1, domains=("CP",)).tasks[0]
    start = model.start_weights(new_task)
    cautious = np.mean([np.reshape(record["cautious_weights"], (1, 4)) for record in records.values()], axis=0)
    prior = model.knowledge.prior_theta("CP")
    favoured = np.mean([s["cautious"] for s in scored]) < np.mean([s["prior"] for s in scored])
    # The cautious gains are the gentler ones: smaller than the learned gains, in the mean.
    alphas = np.mean([model.knowledge.alpha(name) for name in model.tasks], axis=0)
    assert np.linalg.norm(cautious) < np.linalg.norm(alphas)
    np.testing.assert_allclose(start, cautious if favoured else prior)
    # A saved model gives the same start; a learner without cautious gains gives the prior.
    model.save(tmp_path / "cautious.zip")
    np.testing.assert_allclose(CrossDomainPGELLA.load(tmp_path / "cautious.zip").start_weights(new_task), start)
    # A corrupt record is refused with a message that says so, and the knowledge is left as it was.
    model._task_info["CP-0"]["cautious_weights"] = [float("nan")] * 4
    knowledge_before = model.knowledge.prior_theta("CP").copy()
    with pytest.raises(ValueError, match="corrupt"):
        model.start_weights(new_task)
    np.testing.assert_array_equal(model.knowledge.prior_theta("CP"), knowledge_before)
    ars = cart_pole_model("cautious", learner="ars")
    np.testing.assert_array_equal(ars.start_weights(new_task), ars.knowledge.prior_theta("CP"))


def test_an_unknown_start_is_refused():
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("CP",))
    with pytest.raises(ValueError, match="new_task_start"):
        CrossDomainPGELLA("LinearGaussianPolicy", stream, new_task_start="careful").learn(N * HORIZON)
