"""The paper's evaluation: policy-gradient learning curves started from the transferred policy or from scratch."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from sb3_xdomain.learners.curves import learning_curves

if TYPE_CHECKING:
    from sb3_xdomain.cdpgella.cdpgella import CrossDomainPGELLA


def policy_gradient_curve(
    model: CrossDomainPGELLA,
    task: int | str,
    n_iterations: int = 200,
    start: str = "transfer",
    n_trajectories: int | None = None,
    seed: int | None = 0,
) -> np.ndarray:
    """
    Run the model's base learner on one task and return the mean return of each iteration's
    batch (paper Fig. 2; PG-ELLA §7.1). The model's knowledge is not changed.

    :param model: A trained CrossDomainPGELLA, PGELLA or PG.
    :param task: The task's index or name in the model's stream.
    :param n_iterations: Policy-gradient iterations (paper: 200).
    :param start: ``"transfer"`` starts from θ_t = Ψ_g L s_t (L_g s_t for PG-ELLA, α_t for PG), ``"scratch"`` from
        the default initial policy (zeros) as "standard PG" does.
    :param n_trajectories: Trajectories per iteration (default: the model's ``n_trajectories``).
    :param seed: Seed of the curve's own generator (the training generator is not touched).
    :return: Array of shape (n_iterations + 1,): the return at iteration 0 (the jumpstart), then after each step.
    """
    if start not in ("transfer", "scratch"):
        raise ValueError(f"start must be 'transfer' or 'scratch', not {start!r}.")
    if model.task_stream is None:
        raise RuntimeError("The model needs its task stream (set_env) to run a learning curve.")
    stream_task = model.task_stream.task(task)
    if start == "transfer":
        weights = model.transferred_weights(stream_task.name)
    else:
        weights = np.zeros(model.policy_shape(stream_task))
    curves, _ = learning_curves(
        model.sampler(stream_task), model.base_learner, [weights], model.policy.current_sigma, n_iterations,
        n_trajectories or model.n_trajectories,
        int(np.random.SeedSequence().generate_state(1)[0]) if seed is None else seed,
    )
    return curves[0]


def jumpstart(method_start: float | np.ndarray, baseline_start: float | np.ndarray) -> float | np.ndarray:
    """Jumpstart over a baseline as a fraction, (R_method(0) − R_PG(0)) / |R_PG(0)| (paper Fig. 2d)."""
    return (np.asarray(method_start) - np.asarray(baseline_start)) / np.abs(np.asarray(baseline_start))
