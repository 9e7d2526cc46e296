"""Where a lifelong learner meets SB3's users' habits: callbacks, ``predict``, ``set_env``, policy names, seeding.

:class:`SB3Interface` is mixed into :class:`~sb3_xdomain.CrossDomainPGELLA` before SB3's ``BaseAlgorithm``, whose
methods of the same names it replaces or extends (``get_parameters``/``set_parameters`` live with ``save``/``load``
in :class:`~sb3_xdomain.cdpgella.persistence.model.ModelPersistence`; the round itself, ``learn``, in the algorithm):

- ``_init_callback`` and ``_step_callbacks``: the knowledge-base callbacks added to the user's, and a round's N
  trajectories shown to the callbacks as N environments stepping in lockstep, as an on-policy algorithm steps its
  VecEnv;
- ``predict`` on a task's own or the stream's padded observation, ``evaluate_tasks`` and ``set_env``;
- ``sampler``, ``policy_shape``, ``transferred_weights``, ``n_rounds``, ``last_round``: a task's sampler, the shape
  and value of its Θ_t, and what ``learn`` has done;
- ``_get_policy_from_name``: an unknown policy name (``"MlpPolicy"``) says which policy to use;
- ``set_random_seed``: also seeds the noise of ``predict(deterministic=False)``;
- ``_make_policy``: the :class:`~sb3_xdomain.cdpgella.policies.LinearGaussianPolicy` over the model's spaces (a
  single env's own, or a stream's padded view), its ``policy_kwargs`` checked, bound to the knowledge.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback

from sb3_xdomain.cdpgella.callbacks import BasisUpdateCallback, ReencodeCallback, RoundProgressBarCallback
from sb3_xdomain.cdpgella.environments import resolve_task_stream
from sb3_xdomain.cdpgella.policies import LinearGaussianPolicy, check_policy_kwargs, noise_seed_for
from sb3_xdomain.cdpgella.task_records import bind_to_stream
from sb3_xdomain.common.sampling import TrajectorySampler, make_sampler
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task


class SB3Interface:
    """SB3's interface of a lifelong learner (see the module docstring); not used on its own."""

    policy_aliases: dict[str, type[BasePolicy]]
    policy: Any
    knowledge: Any
    task_stream: MultiDomainTaskStream | None
    _samplers: dict[str, TrajectorySampler]

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        if policy_name in self.policy_aliases:
            return self.policy_aliases[policy_name]
        raise ValueError(
            f"Policy {policy_name} unknown: {type(self).__name__} learns linear-Gaussian policies whose weights come "
            f"from its knowledge base, so SB3's network policies do not apply. Use "
            f"{' or '.join(repr(name) for name in self.policy_aliases)} (policy_kwargs=dict(use_bias=True) for an "
            "affine one)."
        )

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's seeding (Python, numpy, torch, the action space, the env) and the policy's ``predict`` noise."""
        super().set_random_seed(seed)
        if seed is not None and getattr(self, "policy", None) is not None:
            self.policy.seed_noise(noise_seed_for(seed))

    def _make_policy(self) -> LinearGaussianPolicy:
        """The policy over the model's spaces, bound to the knowledge, its ``predict`` noise seeded from ``seed``."""
        check_policy_kwargs(self.policy_class, self.policy_kwargs, type(self).__name__)
        kwargs = {"noise_seed": noise_seed_for(self.seed), **self.policy_kwargs}
        if self._own_task_spaces:  # a single env's own spaces: the policy acts on the stream's only task
            kwargs["task"] = 0
        policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, sigma=self.sigma,
                                   **kwargs).to(self.device)
        if not isinstance(policy, LinearGaussianPolicy):
            raise TypeError(f"{type(self).__name__} needs a LinearGaussianPolicy, not {type(policy).__name__}.")
        policy.bind(self._resolve_task_policy, self._learned_task_policies)
        return policy

    @property
    def n_rounds(self) -> int:
        """Rounds of lifelong learning done so far."""
        return self._n_updates

    @property
    def last_round(self) -> dict[str, Any]:
        """What the latest round of :meth:`learn` did (task, group, mean return, steps, gradient norm)."""
        return dict(self._last_round)

    def transferred_weights(self, task: int | str) -> np.ndarray:
        """θ_t as a matrix Θ_t (n_a × n_x): Ψ_g L s_t (PG-ELLA: L_g s_t; PG: α_t)."""
        return self.knowledge.theta(self._task_name(task))

    def sampler(self, task: Task) -> TrajectorySampler:
        """The sampler of a task's trajectories (compiled where the domain allows; kept per task)."""
        if task.name not in self._samplers:
            self._samplers[task.name] = make_sampler(task.env, self.horizon, self.policy.use_bias, task.name)
        return self._samplers[task.name]

    def policy_shape(self, task: Task) -> tuple[int, int]:
        """The shape (n_a, n_x) of the task's gain matrix Θ_t (n_x counts the bias feature if the policy has one)."""
        return task.action_dim, task.observation_dim + int(self.policy.use_bias)

    def _restore_stream_state(self) -> None:
        assert self.task_stream is not None and self._stream_state is not None
        try:
            self.task_stream.set_state(self._stream_state)
        except ValueError as error:
            warnings.warn(f"The stream's saved position was not restored: {error}", stacklevel=3)

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        # The knowledge-base update and the re-encoding are callbacks (schedulable, replaceable); add the default
        # ones unless the user passed their own, and put them first so user callbacks see the updated knowledge.
        user: list[BaseCallback] = []
        if callback is not None:
            items = callback if isinstance(callback, list) else [callback]
            user = [item if isinstance(item, BaseCallback) else ConvertCallback(item) for item in items]

        def flatten(callbacks: Iterable[BaseCallback]) -> list[BaseCallback]:
            out: list[BaseCallback] = []
            for item in callbacks:
                out.extend(flatten(item.callbacks) if isinstance(item, CallbackList) else [item])
            return out

        present = flatten(user)
        defaults: list[BaseCallback] = []
        if not any(isinstance(item, BasisUpdateCallback) for item in present):
            defaults.append(BasisUpdateCallback(every=self.update_every))
        if not any(isinstance(item, ReencodeCallback) for item in present):
            defaults.append(ReencodeCallback(every=self.reencode_every))
        callbacks = defaults + user
        if progress_bar:
            callbacks.append(RoundProgressBarCallback())
        combined = CallbackList(callbacks)
        combined.init_callback(self)
        return combined

    def _step_callbacks(self, callback: BaseCallback, task: Task) -> bool:
        """
        The round's N trajectories as N environments stepping in lockstep, as an SB3 on-policy algorithm with
        ``n_envs = N`` steps its VecEnv: each step adds the trajectories still running to ``num_timesteps`` and calls
        ``on_step`` once, with SB3's locals (``new_obs``, ``rewards``, ``dones``, ``infos``: the task's own
        observations and rewards; ``dones`` and an ``infos[i]["episode"]`` record at each trajectory's end, with the
        episode's final ``is_success`` where the env gave one, which also goes to ``ep_success_buffer``).
        The round's data are already recorded; the L/Ψ update and the re-encoding follow at ``on_rollout_end``.
        :return: Whether every ``on_step`` asked to go on (a ``False`` ends the round's steps and ``learn``).
        """
        trajectories = self._last_sample.trajectories
        valid = trajectories.valid
        lengths = valid.sum(axis=1)
        returns = trajectories.returns  # a property that sums the rewards: once, not once per trajectory
        successes = self._take_successes(task)
        if len(successes) != len(lengths):  # a sampler that records none (the batched domains give none)
            successes = [None] * len(lengths)
        n_obs = task.observation_dim
        elapsed = round(time.time() - self.start_time / 1e9, 6)
        for step in range(valid.shape[1]):
            running = valid[:, step]
            if not running.any():
                break
            self.num_timesteps += int(running.sum())
            # In the dtype of the env's observations, as a VecEnv would give them (the samplers work in float64).
            new_obs = trajectories.observations[:, step, :n_obs].astype(self.observation_space.dtype, copy=False)
            rewards = np.where(running, trajectories.rewards[:, step], 0.0)
            dones = running & (lengths == step + 1)
            infos: list[dict[str, Any]] = [{} for _ in range(len(dones))]
            for i in np.flatnonzero(dones):
                infos[i] = {"episode": {"r": float(returns[i]), "l": int(lengths[i]), "t": elapsed},
                            "task": task.name, "TimeLimit.truncated": bool(lengths[i] == valid.shape[1])}
                if successes[i] is not None:
                    infos[i]["is_success"] = successes[i]
                    self.ep_success_buffer.append(successes[i])
            callback.update_locals({"new_obs": new_obs, "rewards": rewards, "dones": dones, "infos": infos,
                                    "n_steps": step, "task": task, "env": self.env})
            if not callback.on_step():
                return False
        return True

    def _take_successes(self, task: Task) -> list[Any]:
        """The final ``info["is_success"]`` of the episodes the task's sampler ran since the last call, in order."""
        take = getattr(self.sampler(task), "take_successes", None)
        return [] if take is None else list(take())

    def evaluate_tasks(
        self,
        tasks: Iterable[int | str] | None = None,
        n_trajectories: int = 20,
        deterministic: bool = True,
        rng: np.random.Generator | None = None,
    ) -> dict[str, float]:
        """
        Mean return of the transferred policy θ_t on each task (default: every task learned so far, in the stream's
        order).

        :param tasks: Task indices or names.
        :param n_trajectories: Trajectories per task.
        :param deterministic: Roll out the mean action (σ = 0) rather than the exploration policy.
        :param rng: Generator for start states and noise (default: a fresh one seeded 0; never the training one).
        :return: Task name → mean return.
        """
        if self.task_stream is None:
            raise RuntimeError("Evaluating needs the task stream: pass one with set_env().")
        rng = rng if rng is not None else np.random.default_rng(0)
        if tasks is None:  # the learned tasks, in the stream's order (not the order they were first met)
            names = sorted(self._task_info, key=lambda name: self.task_stream.task(name).index)
        else:
            names = [self._task_name(task) for task in tasks]
        sigma = 0.0 if deterministic else self.policy.current_sigma
        returns = {}
        for name in names:
            task = self.task_stream.task(name)
            batch = self.sampler(task).sample(self.knowledge.theta(name), sigma, n_trajectories, rng)
            returns[name] = float(np.mean(batch.returns))
        return returns

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        task: int | str | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        The action of the transferred policy θ_t for an observation, in the action space's dtype: a task's own
        observation with ``task`` (its index in the stream or its name), else an observation of the model's
        observation space: the single env's own, or the stream's padded one, whose last entry names the task (as
        SB3's evaluation helpers and rl-zoo3 pass it). See :meth:`LinearGaussianPolicy.predict
        <sb3_xdomain.cdpgella.policies.LinearGaussianPolicy.predict>` for the details and the errors.
        """
        if isinstance(observation, tuple) and len(observation) == 2 and isinstance(observation[1], dict):
            raise ValueError(
                "You have passed a tuple to the predict() function instead of a Numpy array or a Dict. You are "
                "probably mixing Gym API with SB3 VecEnv API: `obs, info = env.reset()` (Gym) vs `obs = "
                "vec_env.reset()` (SB3 VecEnv). See https://github.com/DLR-RM/stable-baselines3/issues/1694 and "
                "https://stable-baselines3.readthedocs.io/en/master/guide/vec_envs.html#vecenv-api-vs-gym-api"
            )
        return self.policy.predict(observation, state, episode_start, deterministic, task=task)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """
        Hand the model another task stream, or a single env (bare or in a one-env DummyVecEnv; see
        :mod:`sb3_xdomain.cdpgella.environments`). Unlike other SB3 algorithms, the new stream may hold other tasks
        and domains, in any order (its padded spaces may differ): knowledge is kept per task name, a task index is
        read in the new stream, and a learned task must come with the same environment (id, arguments, spaces) and
        group.

        :raises ValueError: If a task of the stream has a learned task's name but not its environment or group, or
            for an env the model cannot learn from (several envs, VecNormalize, ...).
        """
        stream, own = resolve_task_stream(env, self.seed, type(self).__name__)
        if stream is None:
            raise TypeError("set_env needs a MultiDomainTaskStream, a single-task env, or a one-env DummyVecEnv.")
        for task in stream.tasks:
            if self.knowledge.has_task(task.name):
                self.knowledge.check_task(task.name, task.group, self.policy_shape(task))
        bind_to_stream(self._task_info, stream)  # checks every fingerprint before it records a position
        wrapped = self._wrap_env(env, self.verbose)
        if (wrapped.observation_space != self.observation_space or wrapped.action_space != self.action_space
                or own != self._own_task_spaces):
            self.observation_space, self.action_space = wrapped.observation_space, wrapped.action_space
            self._own_task_spaces = own
            self.policy = self._make_policy()
        super().set_env(wrapped, force_reset=force_reset)
        self.task_stream = stream
        self._samplers = {}
