"""ARS with state normalisation (V2's search in the coordinates z = D⁻¹ x): the search is V1's in those coordinates,
the algorithm keeps each group's state moments, puts them back with a failed round, and saves and checks them."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners import RandomSearchLearner, accumulate_squares, check_state_moments, root_mean_squares

N_A, N_X, M = 2, 3, 4
SCALE = np.array([0.5, 20.0, 3.0])  # a feature 40 times another's
TARGET = np.array([[1.0, -0.05, 0.3], [-0.4, 0.02, 0.1]])  # the gain the reward pulls the actions towards


class LinearRewardSampler:
    """Fixed features ``x`` (the same for every policy and start), reward ``−||Θ x − Θ* x||²`` per step."""

    def __init__(self, features: np.ndarray, target: np.ndarray) -> None:
        self.features, self.target = features, target
        self.horizon = features.shape[0]

    def sample(self, weights: np.ndarray, sigma: float, n: int, rng: np.random.Generator) -> Trajectories:
        actions = np.broadcast_to(self.features @ weights.T, (n, *self.features.shape[:1], weights.shape[0]))
        rewards = -((actions - self.features @ self.target.T) ** 2).sum(axis=-1)
        observations = np.broadcast_to(self.features, (n, *self.features.shape))
        return Trajectories(observations.copy(), actions.copy(), rewards.copy(), None)


def test_the_normalised_search_is_v1_in_the_scaled_coordinates():
    # The same returns (the actions Θ x = M z agree) and the same draws: Θ_V2 = M_V1 D⁻¹ for every perturbation and
    # for the update, while the two steps differ in raw coordinates.
    rng = np.random.default_rng(0)
    x = rng.standard_normal((M, N_X)) * SCALE
    z = x / SCALE
    v2 = RandomSearchLearner(learning_rate=0.5, noise=0.2, normalize_states=True)
    v2.state_scale = SCALE
    v1 = RandomSearchLearner(learning_rate=0.5, noise=0.2)
    theta = rng.standard_normal((N_A, N_X)) / SCALE
    batch_v2 = v2.sample(LinearRewardSampler(x, TARGET), theta, 1.0, 8, np.random.default_rng(5))
    batch_v1 = v1.sample(LinearRewardSampler(z, TARGET * SCALE), theta * SCALE, 1.0, 8, np.random.default_rng(5))
    np.testing.assert_allclose(batch_v2.returns, batch_v1.returns, rtol=1e-12)
    np.testing.assert_allclose(batch_v2.directions, batch_v1.directions / SCALE, rtol=1e-12)
    alpha_v2 = v2.step(theta, 1.0, batch_v2).alpha.reshape(N_A, N_X)
    alpha_v1 = v1.step(theta * SCALE, 1.0, batch_v1).alpha.reshape(N_A, N_X)
    np.testing.assert_allclose(alpha_v2, alpha_v1 / SCALE, rtol=1e-12)
    plain = RandomSearchLearner(learning_rate=0.5, noise=0.2)  # unnormalised on the raw features: another step
    raw = plain.step(theta, 1.0, plain.sample(LinearRewardSampler(x, TARGET), theta, 1.0, 8,
                                              np.random.default_rng(5))).alpha.reshape(N_A, N_X)
    assert not np.allclose(raw, alpha_v2)


def test_without_scales_or_below_the_floor_the_search_is_v1():
    rng = np.random.default_rng(1)
    x = rng.standard_normal((M, N_X))
    theta = np.zeros((N_A, N_X))
    v1 = RandomSearchLearner().sample(LinearRewardSampler(x, TARGET), theta, 1.0, 6, np.random.default_rng(2))
    v2 = RandomSearchLearner(normalize_states=True)  # no state_scale yet
    same = v2.sample(LinearRewardSampler(x, TARGET), theta, 1.0, 6, np.random.default_rng(2))
    np.testing.assert_array_equal(same.directions, v1.directions)
    v2.state_scale = np.array([0.0, 1e-12, np.nan])  # unusable scales: left at 1
    same = v2.sample(LinearRewardSampler(x, TARGET), theta, 1.0, 6, np.random.default_rng(2))
    np.testing.assert_array_equal(same.directions, v1.directions)
    v2.state_scale = np.ones(N_X + 1)
    with pytest.raises(ValueError, match="state_scale has 4 entries; the policy has 3 features"):
        v2.sample(LinearRewardSampler(x, TARGET), theta, 1.0, 6, np.random.default_rng(2))


def test_the_moments_count_the_valid_steps_only():
    observations = np.arange(2 * 3 * 2, dtype=float).reshape(2, 3, 2)
    mask = np.array([[True, True, False], [True, False, False]])
    batch = Trajectories(observations, np.zeros((2, 3, 1)), np.zeros((2, 3)), mask)
    moments = accumulate_squares(None, batch)
    valid = observations[mask]
    assert moments["count"] == 3
    np.testing.assert_allclose(moments["sum_squares"], (valid**2).sum(axis=0))
    twice = accumulate_squares(moments, batch)
    assert twice["count"] == 6 and moments["count"] == 3  # a new dict; the old one unchanged
    np.testing.assert_allclose(root_mean_squares(twice), np.sqrt((valid**2).mean(axis=0)))
    assert root_mean_squares(None) is None


def make_model(**kwargs) -> CrossDomainPGELLA:
    stream = make_suite_stream(tasks_per_domain=1, domains=["SM", "CP"], horizon=10)
    return CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=6, seed=0,
                             base_learner_kwargs=dict(normalize_states=True), **kwargs)


def test_the_algorithm_keeps_each_groups_moments_and_saves_them(tmp_path):
    model = make_model()
    model.learn(4 * 6 * 10)
    assert set(model._state_moments) == set(model.knowledge.groups)
    assert sum(moments["count"] for moments in model._state_moments.values()) == model.num_timesteps
    # The learner searches with the scales of the group's states so far.
    cp = model.task_stream.task("CP-0")
    model.sample_round(cp)
    np.testing.assert_allclose(model.base_learner.state_scale, root_mean_squares(model._state_moments["CP"]))
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.task_stream)
    assert loaded._state_moments == model._state_moments
    # Off (the default), no moments are kept and nothing changes.
    plain = CrossDomainPGELLA("LinearGaussianPolicy", make_suite_stream(tasks_per_domain=1, domains=["SM", "CP"],
                                                                          horizon=10), n_trajectories=6, seed=0)
    plain.learn(4 * 6 * 10)
    assert plain._state_moments == {}


def test_a_failed_round_leaves_the_moments_as_they_were(monkeypatch):
    model = make_model()
    model.learn(2 * 6 * 10)
    before = {group: dict(moments) for group, moments in model._state_moments.items()}

    def failing(*args, **kwargs):
        raise RuntimeError("injected")

    # Registering the task comes after the moments are updated: the round's own rollback must put them back.
    monkeypatch.setattr(model, "_register_task", failing)
    with pytest.raises(RuntimeError, match="injected"):
        model.learn(6 * 10, reset_num_timesteps=False)
    assert model._state_moments == before


@pytest.mark.parametrize("bad, message", [
    ([], "must be a dict of groups"),
    ({"SM": {"count": 3}}, "must be a dict with 'count' and 'sum_squares'"),
    ({"SM": {"count": -1, "sum_squares": [1.0]}}, "whole number >= 0"),
    ({"SM": {"count": True, "sum_squares": [1.0]}}, "whole number >= 0"),
    ({"SM": {"count": 3, "sum_squares": [1.0, float("nan")]}}, "finite numbers >= 0"),
    ({"SM": {"count": 3, "sum_squares": [-1.0]}}, "finite numbers >= 0"),
    ({"SM": {"count": 3, "sum_squares": [10**400]}}, "finite numbers >= 0"),
    ({"SM": {"count": 3, "sum_squares": "1.0"}}, "finite numbers >= 0"),
])
def test_bad_moments_from_a_file_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        check_state_moments(bad)
    check_state_moments({"SM": {"count": 3, "sum_squares": [1.0, 2]}})  # a good one passes
