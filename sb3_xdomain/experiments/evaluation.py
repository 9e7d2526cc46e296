"""
The comparison's one evaluator: a policy's return on a task's fixed start states, with its mean action and with
the policy it explores with.

Every method ``compare`` reports (the lifelong learners' θ_t, each single-task baseline, the zero policy and the
limit of :mod:`~sb3_xdomain.experiments.ceiling`) is scored here, on the same
:data:`~sb3_xdomain.experiments.compare_tables.N_EVAL` start states of seed
:data:`~sb3_xdomain.experiments.compare_tables.EVAL_SEED`, with the raw rewards.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_xdomain.common.sampling import policy_features
from sb3_xdomain.experiments.compare_tables import EVAL_SEED, N_EVAL, NOISE_SEED

#: ``act(observations, rng)``: the mean actions with ``rng=None``, else a draw of the stochastic policy.
Actor = Callable[[np.ndarray, "np.random.Generator | None"], np.ndarray]


def batch_return(env: Any, act: Callable[[np.ndarray], np.ndarray], n: int = N_EVAL, seed: int = EVAL_SEED) -> float:
    """Mean return of ``act(observations) -> actions`` over ``n`` fixed start states (batched simulator)."""
    system = env.unwrapped
    observation = system.batch_reset(n, np.random.default_rng(seed))
    total = np.zeros(n)
    for _ in range(system.horizon):
        observation, reward, _ = system.batch_step(observation, act(observation))
        total += reward
    return float(total.mean())


def evaluate(env: Any, act: Actor) -> tuple[float, float]:
    """
    The return of a policy on the :data:`N_EVAL` fixed start states, with its mean action and stochastically.

    :param env: The task's env (its batched simulator is used; its state is not touched).
    :param act: The policy (see :data:`Actor`). The stochastic rollout gets a generator seeded with
        :data:`NOISE_SEED`, and torch's generator is seeded alike (and restored afterwards).
    :return: ``(mean-action return, stochastic return)``.
    """
    import torch as th

    mean_action = batch_return(env, lambda x: act(x, None))
    rng = np.random.default_rng(NOISE_SEED)
    with th.random.fork_rng(devices=[]):
        th.manual_seed(NOISE_SEED)
        stochastic = batch_return(env, lambda x: act(x, rng))
    return mean_action, stochastic


def linear_actor(theta: np.ndarray, sigma: float, use_bias: bool = False) -> Actor:
    """The linear Gaussian policy ``a ~ N(Θ x, σ² I)`` of the lifelong learner."""

    def act(observation: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        mean = policy_features(observation, use_bias) @ theta.T
        return mean if rng is None else mean + sigma * rng.standard_normal(mean.shape)

    return act
