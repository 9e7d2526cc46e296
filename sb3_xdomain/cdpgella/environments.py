"""What a lifelong learner learns from, given what an SB3 user passes as ``env``.

A lifelong learner never steps a VecEnv: each round it samples ``n_trajectories`` episodes of one task's own
environment (:mod:`sb3_xdomain.common.sampling`). What it needs from ``env`` is therefore the
:class:`~sb3_xdomain.MultiDomainTaskStream` of its tasks, found or built by :func:`resolve_task_stream`:

- a stream (or a Gymnasium wrapper of one, or a one-env ``DummyVecEnv`` of one): that stream; the model's spaces are
  its padded Gymnasium view (state, zero padding, task index), as the user's env has them;
- a single task's env, bare or in a one-env ``DummyVecEnv``: a one-task stream around that very env object; the
  model's spaces are the env's own (``predict(env_obs)``, ``evaluate_policy(model, env)`` and ``EvalCallback(env)``
  work as with PPO).

What cannot work is refused with a ``ValueError`` that says what to do: a VecEnv of several envs (the learner's
``n_trajectories`` plays the part of SB3's ``n_envs``), a ``SubprocVecEnv`` (the learner must reach the env object),
and VecEnv wrappers that transform observations or rewards, ``VecNormalize`` first: training would bypass them while
``predict`` would see their output.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecCheckNan, VecEnv, VecEnvWrapper, VecMonitor, VecNormalize

from sb3_xdomain.common.task_stream import MultiDomainTaskStream

#: VecEnv wrappers that only watch the episodes (nothing the policy sees or learns from changes).
WATCHING_VEC_WRAPPERS: tuple[type[VecEnvWrapper], ...] = (VecMonitor, VecCheckNan)


def _stream_in(env: Any) -> MultiDomainTaskStream | None:
    """The stream under a chain of Gymnasium wrappers, if it ends in one."""
    unwrapped = getattr(env, "unwrapped", env)
    return unwrapped if isinstance(unwrapped, MultiDomainTaskStream) else None


def _only_env(venv: VecEnv, algorithm: str) -> gym.Env:
    """The one Gymnasium env of a VecEnv, after checking its wrappers and its number of envs."""
    while isinstance(venv, VecEnvWrapper):
        if isinstance(venv, VecNormalize):
            raise ValueError(
                f"{algorithm} does not support VecNormalize: each round samples the task's own env directly, so its "
                "statistics would never be updated in training while predict() would see normalised observations. "
                "Pass the env without VecNormalize (the package's domains need no normalisation), or, for another "
                "env, normalise inside it (gymnasium.wrappers.NormalizeObservation / TransformObservation), which "
                "training then steps through."
            )
        if not isinstance(venv, WATCHING_VEC_WRAPPERS):
            raise ValueError(
                f"{algorithm} does not support the VecEnv wrapper {type(venv).__name__}: each round samples the "
                "task's own env directly, so the wrapper would be bypassed in training. Apply the transformation "
                "as a gymnasium.Wrapper around the env instead."
            )
        venv = venv.venv
    if venv.num_envs != 1:
        raise ValueError(
            f"{algorithm} learns from one env (or one task stream), not a VecEnv of {venv.num_envs} envs: each round "
            "samples n_trajectories episodes of a task itself, so n_trajectories plays the part of SB3's n_envs. "
            "Pass a single env and set n_trajectories=..."
        )
    if not isinstance(venv, DummyVecEnv):
        raise ValueError(
            f"{algorithm} cannot reach the env inside a {type(venv).__name__}: it samples the env object itself. "
            "Pass the env, or a one-env DummyVecEnv of it."
        )
    return venv.envs[0]


def find_task_stream(env: GymEnv | VecEnv | None) -> MultiDomainTaskStream | None:
    """The :class:`MultiDomainTaskStream` inside ``env`` (a stream, a wrapper of one, or a one-env DummyVecEnv)."""
    if env is None:
        return None
    if isinstance(env, VecEnv):
        while isinstance(env, VecEnvWrapper):
            env = env.venv
        if not isinstance(env, DummyVecEnv) or len(env.envs) != 1:
            return None
        env = env.envs[0]
    return _stream_in(env)


def resolve_task_stream(
    env: GymEnv | VecEnv | None, seed: int | None, algorithm: str
) -> tuple[MultiDomainTaskStream | None, bool]:
    """
    The stream a model learns from, and whether the model's spaces are its single task's own.

    :param env: What the user passed (see the module docstring).
    :param seed: Seed of a one-task stream built around a single env (its task order has one choice anyway).
    :param algorithm: The algorithm's name, for the error messages.
    :return: ``(stream, own_spaces)``: ``own_spaces`` is ``True`` when ``env`` is a single task's env, so that the
        model's observation and action spaces are that env's; ``(None, False)`` for ``env=None``.
    :raises ValueError: For a VecEnv the learner cannot learn from (see the module docstring), or a task whose
        spaces a linear-Gaussian policy cannot learn (:class:`~sb3_xdomain.TaskSpaceError`).
    :raises TypeError: For something that is neither a Gymnasium env nor a VecEnv.
    """
    if env is None:
        return None, False
    inner = _only_env(env, algorithm) if isinstance(env, VecEnv) else env
    if not isinstance(inner, gym.Env):
        raise TypeError(
            f"{algorithm} learns from a MultiDomainTaskStream, a registered env id, a gymnasium.Env or a one-env "
            f"DummyVecEnv, not {type(env).__name__}."
        )
    stream = _stream_in(inner)
    if stream is not None:
        return stream, False
    # A single task: a one-task stream around the env object itself (this also checks its spaces).
    return MultiDomainTaskStream([inner], seed=seed), True
