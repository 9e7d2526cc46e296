"""
The single-task learners of ``compare``: each baseline learns one task alone, scored after every update.

Two kinds (:data:`~sb3_xdomain.experiments.compare_tables.BASELINES` and
:data:`~sb3_xdomain.experiments.compare_tables.TUNED`):

- **defaults**: SB3's ``PPO`` (``"PPO-MLP"``, ``"PPO-linear"``) on a ``VecNormalize`` env and sb3-contrib's
  ``ARS("LinearPolicy")`` (``"ARS"``), as a user gets them without tuning;
- **tuned**: ``"ARS-tuned"``, ``"PPO-tuned"``, ``"TRPO-tuned"``, ``"SAC-tuned"``, ``"TD3-tuned"``, built by
  :func:`sb3_xdomain.experiments.baselines.make_tuned_model` from the packaged rl-zoo3 files
  ``hyperparams/<algo>.yml`` (tuned per domain with rl-zoo3's optimizer; each file says how), exactly as
  ``python -m sb3_xdomain.zoo train --algo <algo> -conf hyperparams/<algo>.yml`` builds them.

Every model learns in one ``learn`` call for the whole budget (so that rl-zoo3's schedules, e.g. ``"lin_0.02"``, run
over the budget they were tuned for), and a callback scores its policy at the start of each rollout once
``EVAL_INTERVAL`` steps have passed since the last score: after every update of PPO, TRPO and ARS, every
``EVAL_INTERVAL`` steps of SAC and TD3. Scoring (:func:`~sb3_xdomain.experiments.evaluation.evaluate`) steps its own
batched simulator with its own generators, so it does not change the learning.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_xdomain.experiments.compare_tables import BASELINES, TUNED
from sb3_xdomain.experiments.evaluation import Actor, evaluate
from sb3_xdomain.experiments.protocol import Protocol
from sb3_xdomain.experiments.runner import limit_threads

#: Least steps between two scores of an off-policy learner (on-policy ones are scored after every update).
EVAL_INTERVAL = 1000


class _Scores(BaseCallback):
    """Scores the policy at a rollout's start once ``interval`` steps passed since the last score."""

    def __init__(self, score: Any, interval: int, history: list[list[float]]) -> None:
        super().__init__()
        self.score, self.interval, self.history = score, interval, history

    def _on_rollout_start(self) -> None:
        if self.num_timesteps - self.history[-1][0] >= self.interval:
            self.history.append([int(self.num_timesteps), *self.score()])

    def _on_step(self) -> bool:
        return True


def _actor(model: Any, venv: Any) -> Actor:
    """The model's policy on raw observations (normalised first when it learns on a ``VecNormalize``)."""
    normalize = getattr(venv, "normalize_obs", None)

    def act(observation: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        obs = normalize(observation) if normalize is not None else observation
        action, _ = model.predict(np.asarray(obs, dtype=np.float32), deterministic=rng is None)
        return np.asarray(action, dtype=np.float64)

    return act


def _default_model(method: str, spec: Any, seed: int) -> tuple[Any, Any]:
    """An untuned baseline: SB3's PPO on ``VecNormalize``, or sb3-contrib's ARS, with their defaults."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    if method == "ARS":
        from sb3_contrib import ARS

        venv = DummyVecEnv([spec.make])
        venv.seed(seed)
        return ARS("LinearPolicy", venv, seed=seed, device="cpu", verbose=0), venv
    from stable_baselines3 import PPO

    venv = VecNormalize(DummyVecEnv([spec.make]), norm_obs=True, norm_reward=True)
    venv.seed(seed)
    return PPO("MlpPolicy", venv, policy_kwargs=dict(BASELINES[method]), seed=seed, device="cpu", verbose=0), venv


def learn_alone(method: str, spec: Any, total: int, seed: int) -> list[list[float]]:
    """
    One baseline learning one task alone for ``total`` steps, scored after every update.

    :param method: A key of :data:`BASELINES` or :data:`TUNED`.
    :param spec: The task (:class:`~sb3_xdomain.envs.TaskSpec`; ``spec.make()`` builds a fresh env of it).
    :param total: Environment steps to learn for (the last update may pass them).
    :param seed: The model's and the envs' seed.
    :return: ``[[steps, mean-action return, stochastic return], ...]``, from the untrained policy at 0 steps.
    """
    if method in TUNED:
        from sb3_xdomain.experiments.baselines import make_tuned_model

        model, venv = make_tuned_model(TUNED[method], spec.make, seed, env_id=spec.env_id, device="cpu")
    else:
        model, venv = _default_model(method, spec, seed)
    eval_env = spec.make()
    act = _actor(model, venv)
    history = [[0, *evaluate(eval_env, act)]]
    interval = EVAL_INTERVAL if getattr(model, "replay_buffer", None) is not None else 1
    model.learn(total, callback=_Scores(lambda: evaluate(eval_env, act), interval, history))
    if model.num_timesteps > history[-1][0]:
        history.append([int(model.num_timesteps), *evaluate(eval_env, act)])
    eval_env.close()
    venv.close()
    return history


def run_baseline(method: str, seed: int, protocol: dict[str, Any], task_steps: dict[str, int]) -> dict[str, Any]:
    """
    One baseline on each compared task of the seed's suite, alone, evaluated after every update.

    :param method: A key of :data:`BASELINES` or :data:`TUNED`.
    :param seed: The suite's seed and the method's.
    :param protocol: :meth:`Protocol.as_dict` (the suite: domains, tasks per domain, horizon).
    :param task_steps: Steps to learn each task for (its history ends at the first update at or past them).
    :return: JSON-serialisable: per task its history ``[[steps, mean-action return, stochastic return], ...]``.
    """
    limit_threads()
    start = time.perf_counter()
    specs = {spec.name: spec for spec in suite_specs(seed, Protocol(**{**protocol,
                                                                       "domains": tuple(protocol["domains"])}))}
    tasks = []
    for name, total in task_steps.items():
        tic = time.perf_counter()
        history = learn_alone(method, specs[name], total, seed)
        wall = time.perf_counter() - tic
        print(f"seed {seed} {name} {method}: {history[-1][0]} steps in {wall:.0f} s", file=sys.stderr, flush=True)
        tasks.append({"task": name, "domain": specs[name].domain, "history": history, "wall_time": wall})
    return {"seed": seed, "method": method, "tasks": tasks, "wall_time": time.perf_counter() - start}


def run_ceiling(seed: int, protocol: dict[str, Any], tasks: list[str]) -> dict[str, Any]:
    """
    The limit of a linear policy (:func:`~sb3_xdomain.experiments.ceiling.task_ceiling`) on each compared task, as
    a history of one score at 0 steps (the limit needs no samples of the task: it uses its true model).

    :param seed: The suite's seed.
    :param protocol: :meth:`Protocol.as_dict`.
    :param tasks: The compared tasks' names.
    :return: Like :func:`run_baseline`'s.
    """
    from sb3_xdomain.experiments.ceiling import task_ceiling

    limit_threads()
    start = time.perf_counter()
    specs = {spec.name: spec for spec in suite_specs(seed, Protocol(**{**protocol,
                                                                       "domains": tuple(protocol["domains"])}))}
    rows = []
    for name in tasks:
        env = specs[name].make()
        found = task_ceiling(env)
        env.close()
        # The limit is a deterministic linear policy: its stochastic score is its mean-action score.
        rows.append({"task": name, "domain": specs[name].domain, "history": [[0, found.ceiling, found.ceiling]],
                     "theta": found.theta.tolist()})
    return {"seed": seed, "method": "Ceiling", "tasks": rows, "wall_time": time.perf_counter() - start}


def suite_specs(seed: int, protocol: Protocol) -> list[Any]:
    """The seed's task specs with the protocol's horizon (each builds a fresh env of its task)."""
    from sb3_xdomain.envs import make_paper_suite

    specs = make_paper_suite(seed=seed, tasks_per_domain=protocol.tasks_per_domain, domains=protocol.domains)
    return [type(s)(s.name, s.domain, s.env_id, {**s.kwargs, "horizon": protocol.horizon}) for s in specs]
