"""Sampling batches of trajectories of a linear-Gaussian policy from one task."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np

from sb3_xdomain.common.base_learners import Trajectories
from sb3_xdomain.envs.compiled import rollout as compiled_rollout


def policy_features(observations: np.ndarray, use_bias: bool) -> np.ndarray:
    """
    The features x the linear policy acts on: the observation, with a constant 1 appended if ``use_bias``.

    :param observations: Array of shape (..., n_obs).
    :param use_bias: Whether to append the bias feature.
    :return: Array of shape (..., n_obs + use_bias).
    """
    if not use_bias:
        return observations
    ones = np.ones((*observations.shape[:-1], 1), dtype=observations.dtype)
    return np.concatenate([observations, ones], axis=-1)


def _episode_limit(env: gym.Env) -> int | None:
    """The episode length of an env: its ``TimeLimit``, its spec's ``max_episode_steps``, or its ``horizon``."""
    layer: gym.Env | None = env
    while layer is not None:
        if isinstance(layer, gym.wrappers.TimeLimit):
            return int(layer._max_episode_steps)
        layer = getattr(layer, "env", None)
    if env.spec is not None and env.spec.max_episode_steps is not None:
        return int(env.spec.max_episode_steps)
    return getattr(env.unwrapped, "horizon", None)


class NonFiniteRolloutError(ValueError):
    """A task produced NaN or inf in its observations or rewards."""


def _check_finite(name: str, observations: np.ndarray, rewards: np.ndarray, mask: np.ndarray | None) -> None:
    # Fast path (the full check costs more than a compiled rollout): a sum is finite only if all its terms are; a
    # NaN or inf term, masked-out padding or a sum that overflowed takes the full check below.
    with np.errstate(all="ignore"):
        if np.isfinite(np.sum(observations)) and np.isfinite(np.sum(rewards)):
            return
    valid = np.ones(rewards.shape, dtype=bool) if mask is None else mask
    bad_obs = ~np.all(np.isfinite(observations), axis=-1) & valid
    bad_rew = ~np.isfinite(rewards) & valid
    for what, bad in (("observations", bad_obs), ("rewards", bad_rew)):
        if bad.any():
            trajectory, step = (int(i) for i in np.argwhere(bad)[0])
            raise NonFiniteRolloutError(
                f"Task {name!r} returned NaN or inf {what} (first at trajectory {trajectory}, step {step}). "
                "Check the environment's parameters and dynamics (an exploding state, a division by zero), or lower "
                "the exploration noise sigma. Nothing was learned from this batch; the knowledge base is unchanged."
            )


class TrajectorySampler(ABC):
    """
    Draws N trajectories of the policy a ~ N(Θ x, σ² I) from one task.

    :param env: The task's environment.
    :param horizon: Trajectory length M (default: the environment's ``max_episode_steps``).
    :param use_bias: Whether the policy features carry a bias term.
    :param name: The task's name, for error messages.
    """

    def __init__(self, env: gym.Env, horizon: int | None, use_bias: bool, name: str) -> None:
        self.env = env
        self.use_bias = use_bias
        self.name = name
        if horizon is None:
            horizon = _episode_limit(env)
        if horizon is None or int(horizon) <= 0:
            raise ValueError(
                f"Task {name!r} has no episode length: register it with max_episode_steps, or pass horizon=... "
                "to the algorithm."
            )
        self.horizon = int(horizon)
        self.action_low = np.asarray(env.action_space.low, dtype=np.float64)
        self.action_high = np.asarray(env.action_space.high, dtype=np.float64)

    @abstractmethod
    def sample(self, theta: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator) -> Trajectories:
        """
        :param theta: The policy's mean weights Θ, shape (n_a, n_x) with n_x counting the bias feature.
        :param sigma: The exploration noise's standard deviation.
        :param n_trajectories: N.
        :param rng: The generator for start states and exploration noise.
        :return: The batch; its actions are the sampled (unclipped) ones the likelihood needs.
        """


def numpy_rollout(
    system: Any, observations: np.ndarray, noise: np.ndarray, weights: np.ndarray, sigma: float, use_bias: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """
    K linear-Gaussian policies rolled out on a batched simulator, one ``batch_step`` over all rows per step (what
    :func:`sb3_xdomain.envs.compiled.rollout` computes in one compiled call, for the systems it knows).

    :param system: The simulator: ``batch_step(observations, actions) -> (observations, rewards, terminated)``.
    :param observations: ``(K·N, n_obs)`` start observations; rows ``k N … (k + 1) N - 1`` follow policy ``k``.
    :param noise: ``(horizon, K·N, n_a)`` standard-normal exploration noise.
    :param weights: ``(K, n_a, n_x)`` the policies' weights.
    :param sigma: The exploration noise's standard deviation: ``a = Θ x + σ ε``.
    :param use_bias: Whether the features carry a bias term.
    :return: Features ``(K·N, horizon, n_x)``, sampled (unclipped) actions ``(K·N, horizon, n_a)``, rewards
        ``(K·N, horizon)`` and the mask of valid steps ``(K·N, horizon)`` (False after a termination).
    """
    n_policies, n_a, n_x = weights.shape
    rows, horizon = observations.shape[0], noise.shape[0]
    features = np.empty((rows, horizon, n_x))
    actions = np.empty((rows, horizon, n_a))
    rewards = np.empty((rows, horizon))
    mask = np.ones((rows, horizon), dtype=bool)
    alive = np.ones(rows, dtype=bool)
    observation = observations
    for step in range(horizon):
        x = policy_features(observation, use_bias)
        mean = np.einsum("kni,kai->kna", x.reshape(n_policies, rows // n_policies, n_x), weights)
        action = mean.reshape(rows, n_a) + sigma * noise[step]
        features[:, step] = x
        actions[:, step] = action
        observation, reward, terminated = system.batch_step(observation, action)
        rewards[:, step] = reward
        mask[:, step] = alive
        alive &= ~np.asarray(terminated, dtype=bool)
    return features, actions, rewards, mask


class BatchedSampler(TrajectorySampler):
    """
    Steps all N trajectories in one numpy operation through the environment's ``batch_reset``/``batch_step``
    (every :mod:`sb3_xdomain.envs` domain has them), or, for the benchmark domains, rolls them out in one compiled
    call (:func:`sb3_xdomain.envs.compiled.rollout`: the same start states, noise and trajectories, to rounding;
    ``SB3_XDOMAIN_COMPILED=0`` turns it off).
    """

    def sample(self, theta: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator) -> Trajectories:
        return self.sample_stacked(theta[None], sigma, n_trajectories, rng)[0]

    def sample_stacked(
        self, weights: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator
    ) -> list[Trajectories]:
        """
        N trajectories for each of K policies of this task, stepped together as one batch of K·N rows (the cost of
        a step barely grows with the number of rows, so evaluating several methods' policies at once is cheap).

        :param weights: Array (K, n_a, n_x) of the K policies' weights.
        :return: The K batches, in the order of ``weights``. With K = 1 this is :meth:`sample`.
        """
        features, actions, rewards, mask = self._rollout_rows(weights, sigma, n_trajectories, rng)
        batches = []
        for k in range(weights.shape[0]):
            part = slice(k * n_trajectories, (k + 1) * n_trajectories)
            part_mask = mask[part]
            batch = Trajectories(features[part], actions[part], rewards[part], None if part_mask.all() else part_mask)
            _check_finite(self.name, batch.observations, batch.rewards, batch.mask)
            batches.append(batch)
        return batches

    def sample_policies(self, weights: np.ndarray, sigma: float, rng: np.random.Generator) -> Trajectories:
        """
        One trajectory of each of K policies, as one batch: row k was sampled with ``weights[k]`` (what random search
        rolls out: K perturbed policies, one episode each). The same rows as ``sample_stacked(weights, sigma, 1,
        rng)``, without K batch objects.

        :param weights: Array (K, n_a, n_x) of the K policies' weights.
        :return: The batch of K trajectories.
        """
        features, actions, rewards, mask = self._rollout_rows(weights, sigma, 1, rng)
        batch = Trajectories(features, actions, rewards, None if mask.all() else mask)
        _check_finite(self.name, batch.observations, batch.rewards, batch.mask)
        return batch

    def _rollout_rows(
        self, weights: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Features, actions, rewards and mask of the K·N rows (policy k owns rows k·N … k·N + N − 1)."""
        n_policies, n_a = weights.shape[:2]
        rows, horizon = n_policies * n_trajectories, self.horizon
        system = self.env.unwrapped
        observations = system.batch_reset(rows, rng)
        noise = rng.standard_normal((horizon, rows, n_a))
        compiled = compiled_rollout(system, observations, noise, weights, sigma, self.use_bias)
        if compiled is None:
            return numpy_rollout(system, observations, noise, weights, sigma, self.use_bias)
        # The kernels simulate only domains that never terminate: every step is valid.
        features, actions, rewards = compiled
        return features, actions, rewards, np.ones((rows, horizon), dtype=bool)


class EpisodeSampler(TrajectorySampler):
    """
    The fallback for any Gymnasium environment: runs the N episodes one after another on the task's env, padding
    shorter (terminated) episodes with a mask.
    """

    def sample(self, theta: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator) -> Trajectories:
        n_x, n_a, horizon = theta.shape[1], theta.shape[0], self.horizon
        features = np.zeros((n_trajectories, horizon, n_x))
        actions = np.zeros((n_trajectories, horizon, n_a))
        rewards = np.zeros((n_trajectories, horizon))
        mask = np.zeros((n_trajectories, horizon), dtype=bool)
        for i in range(n_trajectories):
            observation, _ = self.env.reset(seed=int(rng.integers(2**31 - 1)))
            for step in range(horizon):
                x = policy_features(np.asarray(observation, dtype=np.float64), self.use_bias)
                if not np.all(np.isfinite(x)):
                    features[i, step], mask[i, step] = x, True
                    break
                action = theta @ x + sigma * rng.standard_normal(n_a)
                features[i, step], actions[i, step], mask[i, step] = x, action, True
                observation, reward, terminated, truncated, _ = self.env.step(
                    np.clip(action, self.action_low, self.action_high)
                )
                rewards[i, step] = float(reward)
                if terminated or truncated:
                    break
        trajectories = Trajectories(features, actions, rewards, None if mask.all() else mask)
        _check_finite(self.name, features, rewards, trajectories.mask)
        return trajectories


def make_sampler(env: gym.Env, horizon: int | None, use_bias: bool, name: str) -> TrajectorySampler:
    """The batched sampler where the environment supports it, the episode-by-episode one otherwise."""
    system = env.unwrapped
    if hasattr(system, "batch_reset") and hasattr(system, "batch_step"):
        return BatchedSampler(env, horizon, use_bias, name)
    return EpisodeSampler(env, horizon, use_bias, name)
