import gymnasium as gym
import numpy as np
import pytest

from sb3_xdomain.common.sampling import BatchedSampler, EpisodeSampler, NonFiniteRolloutError, make_sampler


@pytest.mark.parametrize("env_id", ["xdomain/CartPole-v0", "xdomain/Helicopter-v0"])
def test_stacked_policies_act_on_their_own_rows(env_id):
    env = gym.make(env_id)
    sampler = make_sampler(env, None, use_bias=False, name=env_id)
    assert isinstance(sampler, BatchedSampler) and sampler.horizon == 50
    n_a, n_x = env.action_space.shape[0], env.observation_space.shape[0]
    weights = np.random.default_rng(0).normal(scale=0.1, size=(3, n_a, n_x))
    batches = sampler.sample_stacked(weights, 0.0, 7, np.random.default_rng(1))
    for k, batch in enumerate(batches):
        assert batch.observations.shape == (7, 50, n_x)
        np.testing.assert_allclose(batch.actions, batch.observations @ weights[k].T, atol=1e-12)
    # One policy alone is the plain sampler, and the same generator state gives the same batch.
    single = sampler.sample(weights[0], 0.5, 7, np.random.default_rng(2))
    again = sampler.sample_stacked(weights[:1], 0.5, 7, np.random.default_rng(2))[0]
    np.testing.assert_array_equal(single.rewards, again.rewards)


def test_episode_sampler_matches_batched_sampler_statistics():
    # The generic fallback (episode by episode through the Gymnasium API) and the batched path simulate the same
    # system: with the same policy their mean returns agree within sampling error.
    env = gym.make("xdomain/SimpleMass-v0")
    batched, generic = BatchedSampler(env, None, False, "SM"), EpisodeSampler(env, None, False, "SM")
    theta = np.array([[-1.0, -1.0]])
    a = batched.sample(theta, 0.5, 200, np.random.default_rng(0)).returns
    b = generic.sample(theta, 0.5, 200, np.random.default_rng(1)).returns
    assert abs(a.mean() - b.mean()) < 4 * np.hypot(a.std() / np.sqrt(200), b.std() / np.sqrt(200))


def test_non_finite_rollouts_raise():
    env = gym.make("xdomain/SimpleMass-v0")
    sampler = EpisodeSampler(env, None, False, "SM")
    with pytest.raises(NonFiniteRolloutError, match="NaN or inf"):
        sampler.sample(np.array([[np.nan, 0.0]]), 0.5, 2, np.random.default_rng(0))


def test_a_users_wrapper_is_not_skipped_by_the_batched_simulator():


    plain = gym.make("xdomain/SimpleMass-v0")
    assert isinstance(make_sampler(plain, None, False, "sm"), BatchedSampler)  # gym.make's wrappers are transparent
    scaled = gym.wrappers.TransformObservation(gym.make("xdomain/SimpleMass-v0"), lambda obs: 10.0 * obs,
                                               plain.observation_space)
    sampler = make_sampler(scaled, None, False, "sm-scaled")
    assert isinstance(sampler, EpisodeSampler)
    batch = sampler.sample(np.zeros((1, 2)), 0.0, 2, np.random.default_rng(0))
    reference = make_sampler(plain, None, False, "sm").sample(np.zeros((1, 2)), 0.0, 1, np.random.default_rng(0))
    assert np.max(np.abs(batch.observations)) > 5 * np.max(np.abs(reference.observations))  # the wrapper acted
