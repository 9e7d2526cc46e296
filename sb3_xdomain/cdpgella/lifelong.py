"""What every lifelong learner of the package does as an SB3 algorithm, around its own rounds.

:class:`LifelongAlgorithm` is to :class:`~sb3_xdomain.CrossDomainPGELLA` what SB3's ``OnPolicyAlgorithm`` is to
``PPO``: the learning loop (rounds of a :class:`~sb3_xdomain.MultiDomainTaskStream`, counted as SB3 counts an
on-policy algorithm with ``n_envs = n_trajectories``), the callbacks, logging, ``predict`` on a task's own or the
stream's padded observation, ``evaluate_tasks`` and ``set_env``. Its other concerns are mixins, each in its own
module:

- :class:`~sb3_xdomain.cdpgella.rollback.RoundRollback`: the round's snapshot and restore;
- :class:`~sb3_xdomain.cdpgella.tasks.TaskRecords`: the learned tasks' records and the policies they act with;
- :class:`~sb3_xdomain.cdpgella.persistence.ModelPersistence`: ``get_parameters``/``set_parameters`` and the
  pickle-free ``save``/``load``;
- :class:`~sb3_xdomain.cdpgella.sb3_interface.SB3Interface`: SB3's policy construction, policy names and seeding.

A subclass provides the round (:meth:`collect_round`), the knowledge (``knowledge``: a
:class:`~sb3_xdomain.knowledge.LifelongKnowledge`) and its updates (``update_knowledge_basis``,
``reencode_pending_tasks``, triggered by the default callbacks).
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable
from typing import Any, TypeVar

import numpy as np
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import safe_mean

from sb3_xdomain.cdpgella.callbacks import (
    BasisUpdateCallback,
    ReencodeCallback,
    RoundProgressBarCallback,
    normalized_return,
    zero_policy_return,
)
from sb3_xdomain.cdpgella.environments import resolve_task_stream
from sb3_xdomain.cdpgella.persistence import ModelPersistence
from sb3_xdomain.cdpgella.rollback import RoundRollback
from sb3_xdomain.cdpgella.sb3_interface import SB3Interface
from sb3_xdomain.cdpgella.tasks import TaskRecords, bind_to_stream
from sb3_xdomain.common.sampling import TrajectorySampler, make_sampler
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task

SelfLifelongAlgorithm = TypeVar("SelfLifelongAlgorithm", bound="LifelongAlgorithm")


class LifelongAlgorithm(RoundRollback, TaskRecords, ModelPersistence, SB3Interface, BaseAlgorithm):
    """
    The SB3 side of a lifelong learner over a task stream (see the module docstring). Not used on its own.

    A subclass sets, before :meth:`_setup_model`: ``knowledge``, ``task_stream``, ``n_trajectories``, ``horizon``,
    ``update_every``, ``reencode_every``, ``base_learner``, ``_rng``, ``_task_info`` (the task records of
    :mod:`sb3_xdomain.cdpgella.tasks`), ``_samplers``, ``_stream_state``, ``_last_round``, ``_last_sample``,
    ``_quiet_rounds`` and ``_own_task_spaces`` (whether the model's spaces are its single env's own:
    :func:`~sb3_xdomain.cdpgella.environments.resolve_task_stream`); and it implements :meth:`collect_round`,
    ``start_weights``, ``update_knowledge_basis`` and ``reencode_pending_tasks``. The mixins it inherits are listed
    in the module docstring.
    """

    task_stream: MultiDomainTaskStream | None

    def collect_round(self, task: Task) -> dict[str, Any]:
        """One round on ``task`` (sampling, the base learner, the record in the knowledge)."""
        raise NotImplementedError

    def _restore_stream_state(self) -> None:
        assert self.task_stream is not None and self._stream_state is not None
        try:
            self.task_stream.set_state(self._stream_state)
        except ValueError as error:
            warnings.warn(f"The stream's saved position was not restored: {error}", stacklevel=3)

    # ------------------------------------------------------------------ tasks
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

    def _record(self, key: str, value: float) -> None:
        # The knowledge-base diagnostics are logged from within learn(); adapt() runs the same code quietly, also
        # on a model that never learned (and so has no logger).
        if not self._quiet_rounds and getattr(self, "_logger", None) is not None:
            self.logger.record(key, value)

    # ------------------------------------------------------------------ learn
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

    def learn(
        self: SelfLifelongAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfLifelongAlgorithm:
        """
        Run lifelong rounds until ``total_timesteps`` environment steps have been taken. A round is
        ``n_trajectories`` × horizon steps, counted as SB3 counts an on-policy algorithm with ``n_envs =
        n_trajectories``: callbacks' ``on_step`` is called once per step of the N trajectories (so SB3's
        ``EvalCallback(eval_freq=...)`` and ``CheckpointCallback(save_freq=...)`` count as with N envs), and the
        knowledge-base callbacks act at the end of each round. A budget that is not a whole number of rounds is
        rounded up (with a warning). A round completes or leaves nothing: if any of it raises (the environment, the
        base learner, the knowledge base, R0, the logging, a callback or its save), the model and the stream's
        position are as before the round, so that calling ``learn`` again after a transient failure continues as
        the uninterrupted run would have.

        :param total_timesteps: The total number of environment steps to learn from.
        :param callback: Callback(s) called every round (after the knowledge-base callbacks).
        :param log_interval: Rounds between two logger dumps.
        :param tb_log_name: The name of the run for TensorBoard logging (default: the class name).
        :param reset_num_timesteps: Whether to reset the current timestep number (used in logging).
        :param progress_bar: Display a progress bar using tqdm and rich.
        :return: The trained model.
        """
        if self.task_stream is None:
            raise RuntimeError("This model has no task stream: pass one with set_env() (or at load) before learn().")
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        self._warn_partial_round(total_timesteps)
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            # A round completes or leaves nothing: the window covers all of it, from the progress and the stream's
            # draw (the stream's position is saved with the model, and a learn called again after a transient
            # failure then continues as the uninterrupted run) to R0, the logging, the callbacks and their saves.
            progress, stream_state = self._current_progress_remaining, self.task_stream.get_state()
            before = None
            try:
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                callback.on_rollout_start()
                task = self.task_stream.next_task()
                self._take_successes(task)  # episodes run between rounds (evaluations) are not the round's
                before = self._round_snapshot(task, progress)
                self._deferred_saves = []  # what callbacks save during the round, written once it is complete
                keep_going = self._collect_round(task, callback)
                # The L/Ψ update and the Lasso re-encoding (BasisUpdateCallback, ReencodeCallback), here in learn
                # itself so that the update's solve is few frames below learn (docs/design.md, "One round").
                callback.on_rollout_end()
                self._log_round(self._last_round, log_interval)
                saves, self._deferred_saves = self._deferred_saves, None
                for arguments in saves:
                    self.save(*arguments)
            except BaseException:
                self._deferred_saves = None
                if before is not None:
                    self._restore_round(before)
                self._current_progress_remaining = progress
                self.task_stream.set_state(stream_state)
                raise
            if not keep_going:
                break
        callback.on_training_end()
        return self

    def _collect_round(self, task: Task, callback: BaseCallback) -> bool:
        """
        The first part of a round of :meth:`learn` on ``task``: sample and record it, then its ``on_step`` calls.

        :return: Whether the callbacks asked to go on.
        """
        self._last_round = self.collect_round(task)
        self._n_updates += 1
        return self._step_callbacks(callback, task)

    def _log_round(self, round_info: dict[str, Any], log_interval: int | None) -> None:
        """The last part of a round of :meth:`learn`: its log (R0 measured for it) and the logger's dump."""
        self._record_round(round_info)
        if log_interval is not None and self._n_updates % log_interval == 0:
            if self.ep_success_buffer:  # as SB3's on-policy algorithms log it
                self.logger.record("rollout/success_rate", safe_mean(list(self.ep_success_buffer)))
            self.dump_logs()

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

    def trajectories_per_round(self) -> int:
        """The trajectories a round draws (and so counts in ``num_timesteps``): ``n_trajectories`` by default."""
        return self.n_trajectories

    def _warn_partial_round(self, total_timesteps: int) -> None:
        assert self.task_stream is not None
        # What a round takes, not what n_trajectories says: ARS draws pairs, so an odd N takes N - 1 trajectories.
        round_steps = self.trajectories_per_round() * self.sampler(self.task_stream.tasks[0]).horizon
        remaining = total_timesteps - self.num_timesteps
        if remaining > 0 and remaining % round_steps:
            rounds = -(-remaining // round_steps)
            warnings.warn(
                f"learn() runs whole rounds of {self.trajectories_per_round()} trajectories x horizon = {round_steps} "
                f"steps: {remaining} steps make {rounds} round(s), {rounds * round_steps} steps.", stacklevel=3
            )

    def _record_round(self, info: dict[str, Any]) -> None:
        """
        Log what a completed round did: ``rollout/round_return``, ``rollout/return/<task>`` and
        ``rollout/group_return/<group>`` (the round's mean return, on its task's own scale), the tasks and groups seen,
        and the base learner's step. The round's trajectories in ``ep_info_buffer`` are tagged with their task, group
        and normalised return for :meth:`dump_logs` (:meth:`_tag_round_episodes`).

        :param info: The round's record (:meth:`collect_round`).
        """
        self.logger.record("rollout/round_return", info["mean_return"])
        self.logger.record(f"rollout/return/{info['task']}", info["mean_return"], exclude="stdout")
        self.logger.record(f"rollout/group_return/{info['group']}", info["mean_return"], exclude="stdout")
        self.logger.record("rollout/n_tasks_seen", len(self._task_info))
        self.logger.record("rollout/n_groups_seen", len(self.knowledge.groups))
        self.logger.record("train/gradient_norm", info["gradient_norm"])
        self.logger.record("train/sigma", self.policy.current_sigma)
        self.logger.record("train/learning_rate", self.base_learner.learning_rate)
        self._tag_round_episodes(info)

    def _tag_round_episodes(self, info: dict[str, Any]) -> None:
        """
        Add ``task``, ``group`` and ``normalized`` ((R − R0)/|R0|,
        :func:`~sb3_xdomain.cdpgella.callbacks.normalized_return`) to the round's entries of ``ep_info_buffer``, so
        that :meth:`dump_logs` can average them over SB3's window of episodes, as it averages ``r`` into
        ``ep_rew_mean``. R0 is measured once per task with a generator of its own: the training generator and
        everything learned are untouched.
        """
        if not self.ep_info_buffer or self._last_sample is None:
            return
        zero = self._zero_policy_return(info["task"])
        # record_round appended one entry per trajectory of the round: they are the buffer's last ones.
        count = min(len(self._last_sample.trajectories.returns), len(self.ep_info_buffer))
        for entry in list(self.ep_info_buffer)[-count:]:
            entry.update(task=info["task"], group=info["group"], normalized=normalized_return(entry["r"], zero))

    def _zero_policy_return(self, task: str) -> float | None:
        """
        A task's zero-policy return R0 (:func:`~sb3_xdomain.cdpgella.callbacks.zero_policy_return`), measured on first
        use and kept in ``_zero_policy_returns`` (a dict of floats, saved with the model: a task's name stands for its
        physics, which ``set_env`` and ``load`` check).
        """
        if getattr(self, "_zero_policy_returns", None) is None:
            self._zero_policy_returns: dict[str, float | None] = {}
        if task not in self._zero_policy_returns:
            self._zero_policy_returns[task] = zero_policy_return(self, task)
        return self._zero_policy_returns[task]

    def dump_logs(self) -> None:
        """
        Write the logger's record for this round. Over SB3's window of the last ``stats_window_size`` trajectories
        (``ep_info_buffer``; with the paper's 100 trajectories per round, the latest round):

        - ``rollout/ep_rew_mean`` and ``rollout/ep_len_mean``, as every SB3 algorithm logs them. The returns are on
          their tasks' own scales, which differ by 100× between domains: across a stream of several domains this
          mean jumps with the domain of the latest rounds and says little about progress.
        - ``rollout/normalized_return``: the mean of each trajectory's (R − R0)/|R0|, R0 the zero-policy return of
          its task (0: the zero policy; higher is better; for costs, 1 is a return of 0): comparable across domains.
        - ``rollout/group_ep_rew_mean/<group>`` and ``rollout/group_normalized_return/<group>``: the same means over
          the window's trajectories of each domain (TensorBoard and csv only).
        """
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer]))
            self._record_window_by_group()
        self.logger.record("time/rounds", self._n_updates)
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    def _record_window_by_group(self) -> None:
        """``rollout/normalized_return`` and the per-domain means of the episode window (see :meth:`dump_logs`)."""
        normalized = [info["normalized"] for info in self.ep_info_buffer if info.get("normalized") is not None]
        if normalized:
            self.logger.record("rollout/normalized_return", float(np.mean(normalized)))
        groups: dict[str, list[dict[str, Any]]] = {}
        for info in self.ep_info_buffer:
            if "group" in info:
                groups.setdefault(info["group"], []).append(info)
        for group, infos in groups.items():
            self.logger.record(f"rollout/group_ep_rew_mean/{group}", safe_mean([info["r"] for info in infos]),
                               exclude="stdout")
            values = [info["normalized"] for info in infos if info["normalized"] is not None]
            if values:
                self.logger.record(f"rollout/group_normalized_return/{group}", float(np.mean(values)),
                                   exclude="stdout")

    # ------------------------------------------------------------------ evaluation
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

    # ------------------------------------------------------------------ environments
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
