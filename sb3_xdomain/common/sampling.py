"""Sampling batches of trajectories of a linear-Gaussian policy from one task."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.monitor import Monitor

from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.envs import stack_tasks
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


class RolloutScaleError(ValueError):
    """A task's observations or rewards are too large for the knowledge base's statistics."""


#: The largest observation and per-step reward magnitudes a task may produce. Γ_t and the group statistics are
#: sums of products x xᵀ and of returns times scores: an environment whose states reach 1e100 overflows them or,
#: short of that, makes the shared solve of L ill-conditioned for every other task. The benchmark's largest are
#: about 5e3 (the bicycle's states) and 1e4 (its per-step cost), far inside these limits.
MAX_OBSERVATION = 1e6
MAX_REWARD = 1e8


def _check_scale(name: str, what: str, values: np.ndarray, valid: np.ndarray, limit: float) -> None:
    magnitude = np.abs(values) if values.ndim == valid.ndim else np.abs(values).max(axis=-1)
    big = (magnitude > limit) & valid
    if big.any():
        trajectory, step = (int(i) for i in np.argwhere(big)[0])
        raise RolloutScaleError(
            f"Task {name!r} returned {what} of magnitude {float(magnitude[trajectory, step]):.3g} (trajectory "
            f"{trajectory}, step {step}); the knowledge base supports |{what}| up to {limit:.0e}. Rescale the "
            "environment (e.g. gymnasium.wrappers.TransformObservation / TransformReward with a fixed factor, or "
            "units that keep states and costs near 1). Nothing was learned from this batch."
        )


def _check_finite(name: str, observations: np.ndarray, rewards: np.ndarray, mask: np.ndarray | None) -> None:
    # Fast path (the full check costs more than a compiled rollout): a sum is finite only if all its terms are; a
    # NaN or inf term, masked-out padding or a sum that overflowed takes the full check below.
    with np.errstate(all="ignore"):
        if (np.isfinite(np.sum(observations)) and np.isfinite(np.sum(rewards))
                and np.max(np.abs(observations), initial=0.0) <= MAX_OBSERVATION
                and np.max(np.abs(rewards), initial=0.0) <= MAX_REWARD):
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
    with np.errstate(all="ignore"):
        _check_scale(name, "observations", np.where(valid[..., None], observations, 0.0), valid, MAX_OBSERVATION)
        _check_scale(name, "rewards", np.where(valid, rewards, 0.0), valid, MAX_REWARD)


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
    shorter (terminated) episodes with a mask. It keeps each episode's final ``info["is_success"]`` (``None`` where
    the env gives none) until :meth:`take_successes`, for SB3's ``rollout/success_rate``.
    """

    #: The most ``is_success`` values kept between two :meth:`take_successes` (a sampler used without one).
    MAX_KEPT_SUCCESSES = 100_000

    def __init__(self, env: gym.Env, horizon: int | None, use_bias: bool, name: str) -> None:
        super().__init__(env, horizon, use_bias, name)
        self._successes: deque[Any] = deque(maxlen=self.MAX_KEPT_SUCCESSES)

    def take_successes(self) -> list[Any]:
        """The final ``info["is_success"]`` of every episode sampled since the last call, in order (then forgotten)."""
        successes = list(self._successes)
        self._successes.clear()
        return successes

    def sample(self, theta: np.ndarray, sigma: float, n_trajectories: int, rng: np.random.Generator) -> Trajectories:
        n_x, n_a, horizon = theta.shape[1], theta.shape[0], self.horizon
        features = np.zeros((n_trajectories, horizon, n_x))
        actions = np.zeros((n_trajectories, horizon, n_a))
        rewards = np.zeros((n_trajectories, horizon))
        mask = np.zeros((n_trajectories, horizon), dtype=bool)
        for i in range(n_trajectories):
            observation, info = self.env.reset(seed=int(rng.integers(2**31 - 1)))
            for step in range(horizon):
                x = policy_features(np.asarray(observation, dtype=np.float64), self.use_bias)
                if not np.all(np.isfinite(x)):
                    features[i, step], mask[i, step] = x, True
                    break
                action = theta @ x + sigma * rng.standard_normal(n_a)
                features[i, step], actions[i, step], mask[i, step] = x, action, True
                observation, reward, terminated, truncated, info = self.env.step(
                    np.clip(action, self.action_low, self.action_high)
                )
                rewards[i, step] = float(reward)
                if terminated or truncated:
                    break
            self._successes.append(info.get("is_success"))
        trajectories = Trajectories(features, actions, rewards, None if mask.all() else mask)
        _check_finite(self.name, features, rewards, trajectories.mask)
        return trajectories


class CannotStackError(Exception):
    """The samplers cannot be stepped together (not batched, different lengths or features, an early termination
    or a non-finite value): sample each policy with its own sampler instead."""


def stack_samplers(samplers: Sequence[TrajectorySampler], n_trajectories: int) -> Any:
    """
    The simulator that steps ``n_trajectories`` rows for each of ``samplers`` (one per policy) in one call: the
    task's own env when all policies are on one task, else :func:`sb3_xdomain.envs.stack_tasks` of their envs.

    :raises CannotStackError: When the policies cannot be stepped together (not batched samplers, different
        trajectory lengths or features, or envs :func:`~sb3_xdomain.envs.stack_tasks` refuses).
    """
    if not all(isinstance(sampler, BatchedSampler) for sampler in samplers):
        raise CannotStackError
    first = samplers[0]
    if any(s.horizon != first.horizon or s.use_bias != first.use_bias for s in samplers):
        raise CannotStackError
    systems = [sampler.env.unwrapped for sampler in samplers]
    if all(system is systems[0] for system in systems):
        return systems[0]
    try:
        return stack_tasks(systems, [n_trajectories] * len(systems))
    except (ValueError, AttributeError):
        raise CannotStackError from None


def sample_stacked_tasks(
    system: Any,
    samplers: Sequence[TrajectorySampler],
    weights: Sequence[np.ndarray],
    sigma: float,
    n_trajectories: int,
    rngs: Sequence[np.random.Generator],
) -> list[Trajectories]:
    """
    :meth:`BatchedSampler.sample` for several policies (on one task or on several tasks of one domain), in one
    simulator call per step, or in one compiled call for the whole rollout.

    Each policy draws its start states (from its own task) and noise from its own generator exactly as
    ``BatchedSampler.sample`` does, and the simulator is row-wise (bit-identical whatever the batch size and
    whichever tasks share it, see ``sb3_xdomain.envs.core``), so every batch equals the one
    ``samplers[i].sample(weights[i], sigma, n_trajectories, rngs[i])`` would give.

    :param system: :func:`stack_samplers` of ``samplers``.
    :raises CannotStackError: On an early termination or a non-finite value (the per-policy sampler then raises
        its own, explanatory error); the generators have advanced.
    """
    n_policies, n, horizon = len(weights), n_trajectories, samplers[0].horizon
    n_a, n_x = weights[0].shape
    starts, noises = [], []
    for policy_sampler, rng in zip(samplers, rngs):
        starts.append(policy_sampler.env.unwrapped.batch_reset(n, rng))
        noises.append(rng.standard_normal((horizon, n, n_a)))
    observation = np.concatenate(starts)
    noise = np.concatenate(noises, axis=1)  # (horizon, n_policies * n, n_a)
    stacked = np.stack(weights)  # (n_policies, n_a, n_x)
    use_bias = samplers[0].use_bias
    compiled = compiled_rollout(system, observation, noise, stacked, sigma, use_bias)
    if compiled is None:
        features, actions, rewards, mask = numpy_rollout(system, observation, noise, stacked, sigma, use_bias)
        if not mask.all():  # the benchmark never terminates early; other envs take the per-policy path
            raise CannotStackError
    else:  # the kernels' domains never terminate early
        features, actions, rewards = compiled
    features = features.reshape(n_policies, n, horizon, n_x)
    actions = actions.reshape(n_policies, n, horizon, n_a)
    rewards_split = rewards.reshape(n_policies, n, horizon)
    batches = []
    for i in range(n_policies):
        if not (np.all(np.isfinite(features[i])) and np.all(np.isfinite(rewards_split[i]))):
            raise CannotStackError
        batches.append(Trajectories(features[i], actions[i], rewards_split[i], None))
    return batches


#: Wrappers that do not change what the policy sees or the rewards it gets: the batched simulator may stand in for
#: an env wrapped only in these (``gym.make`` adds them).
TRANSPARENT_WRAPPERS: tuple[type, ...] = (gym.wrappers.TimeLimit, gym.wrappers.OrderEnforcing,
                                          gym.wrappers.PassiveEnvChecker, Monitor)


def make_sampler(env: gym.Env, horizon: int | None, use_bias: bool, name: str) -> TrajectorySampler:
    """
    The batched sampler where the environment supports it, the episode-by-episode one otherwise. A user's wrapper
    (one that transforms observations, actions or rewards) makes the env episode-by-episode: the batched simulator
    would step the unwrapped system and silently skip the wrapper.
    """
    system, layer = env.unwrapped, env
    while isinstance(layer, gym.Wrapper):
        if not isinstance(layer, TRANSPARENT_WRAPPERS):
            return EpisodeSampler(env, horizon, use_bias, name)
        layer = layer.env
    if hasattr(system, "batch_reset") and hasattr(system, "batch_step"):
        return BatchedSampler(env, horizon, use_bias, name)
    return EpisodeSampler(env, horizon, use_bias, name)
