"""Learning curves of a base learner: the return of every iteration's batch from given start policies (paper Fig. 2).

:func:`learning_curves` is the one curve loop of the package: the paper's evaluation
(:func:`sb3_xdomain.cdpgella.evaluation.policy_gradient_curve`), the reproduction's figures, θ* pre-training and the
benchmarks all call it. It follows the learner's own :meth:`~sb3_xdomain.learners.BaseLearner.sample` and
:meth:`~sb3_xdomain.learners.BaseLearner.step_weights`, whatever the learner.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_xdomain.common.sampling import CannotStackError, TrajectorySampler, sample_stacked_tasks, stack_samplers
from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import BaseLearner


def _is_plain(learner: BaseLearner) -> bool:
    """Whether the learner samples N trajectories around θ with the given σ and keeps σ (eNAC, REINFORCE)."""
    return type(learner).sample is BaseLearner.sample and learner.steps_along_gradient


def learning_curves(
    sampler: TrajectorySampler | Sequence[TrajectorySampler],
    learner: BaseLearner,
    starts: Sequence[np.ndarray],
    sigma: float,
    n_iterations: int,
    n_trajectories: int,
    seed: int | Sequence[int],
) -> tuple[np.ndarray, list[np.ndarray]]:
    """
    Learning curves of ``learner`` from several start policies, on one task or on several tasks of one domain.

    Every curve has its own generator, so curves with one seed start from the same start states and noise (common
    random numbers), and curve ``i`` is the same whether it runs alone or with others. Learners that sample N
    trajectories around θ and keep σ (eNAC, REINFORCE) have the curves' batches sampled together, in one simulator
    call per step (tasks of one domain share a simulator through :func:`sb3_xdomain.envs.stack_tasks`); the others
    (ARS, TrustRegionNAC) go through their own ``sample`` and step curve by curve.

    :param sampler: The task's sampler (``model.sampler(task)``), or one per start.
    :param learner: The base learner whose steps the curves follow.
    :param starts: Start weights, each ``(n_a, n_x)``.
    :param sigma: Exploration noise σ.
    :param n_iterations: Policy-improvement iterations.
    :param n_trajectories: Trajectories per iteration.
    :param seed: Seed of every curve's generator, or one per start.
    :return: The curves ``(len(starts), n_iterations + 1)`` (the return at iteration 0 first) and the weights each
        curve ended at (those of its last return).
    """
    samplers = [sampler] * len(starts) if isinstance(sampler, TrajectorySampler) else list(sampler)
    seeds = [seed] * len(starts) if isinstance(seed, int | np.integer) else list(seed)
    if not len(samplers) == len(seeds) == len(starts):
        raise ValueError(f"got {len(starts)} starts, {len(samplers)} samplers and {len(seeds)} seeds")
    weights = [np.array(start, dtype=np.float64, copy=True) for start in starts]
    rngs = [np.random.default_rng(int(s)) for s in seeds]
    curves = np.empty((len(weights), n_iterations + 1))
    sigmas: list[Any] = [sigma] * len(weights)
    try:
        system = stack_samplers(samplers, n_trajectories)
        stackable = _is_plain(learner) and len({w.shape for w in weights}) == 1
    except CannotStackError:
        system, stackable = None, False
    for iteration in range(n_iterations + 1):
        batches: list[Trajectories] | None = None
        if stackable:
            states = [rng.bit_generator.state for rng in rngs]
            try:
                batches = sample_stacked_tasks(system, samplers, weights, sigma, n_trajectories, rngs)
            except CannotStackError:
                for rng, state in zip(rngs, states):
                    rng.bit_generator.state = state
                stackable, batches = False, None
        if batches is None:
            batches = [learner.sample(s, w, sig, n_trajectories, rng)
                       for s, w, sig, rng in zip(samplers, weights, sigmas, rngs, strict=True)]
        for i, batch in enumerate(batches):
            curves[i, iteration] = float(np.mean(batch.returns))
            if iteration == n_iterations:
                continue
            alpha, learned_sigma = learner.step_weights(weights[i], sigmas[i], batch)
            weights[i] = alpha.reshape(weights[i].shape)
            if learned_sigma is not None:  # a learner that adapts its exploration (TrustRegionNAC)
                sigmas[i] = learned_sigma
    return curves, weights
