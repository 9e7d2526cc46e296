"""What a lifelong learner logs of its rounds, as SB3's on-policy algorithms log theirs.

:class:`RoundLogs` is mixed into :class:`~sb3_xdomain.CrossDomainPGELLA`. After each round ``learn`` records the
round (its mean return per task and per group, the tasks and groups seen, the base learner's step) and, every
``log_interval`` rounds, dumps the logger with SB3's keys (``rollout/ep_rew_mean``, ``time/fps``, ...) and the ones a
stream of several domains needs: ``rollout/normalized_return``, the return relative to each task's zero policy,
comparable across domains whose returns differ 100-fold.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from stable_baselines3.common.utils import safe_mean

from sb3_xdomain.cdpgella.callbacks import normalized_return, zero_policy_return


class RoundLogs:
    """The logging of a lifelong learner's rounds (see the module docstring); not used on its own."""

    knowledge: Any
    policy: Any
    base_learner: Any
    logger: Any
    ep_info_buffer: Any
    ep_success_buffer: Any
    num_timesteps: int
    start_time: float
    _n_updates: int
    _num_timesteps_at_start: int
    _task_info: dict[str, dict[str, Any]]
    _last_sample: Any
    _quiet_rounds: bool

    def _record(self, key: str, value: float) -> None:
        # The knowledge-base diagnostics are logged from within learn(); adapt() runs the same code quietly, also
        # on a model that never learned (and so has no logger).
        if not self._quiet_rounds and getattr(self, "_logger", None) is not None:
            self.logger.record(key, value)

    def _log_round(self, round_info: dict[str, Any], log_interval: int | None) -> None:
        """The last part of a round of :meth:`learn`: its log (R0 measured for it) and the logger's dump."""
        self._record_round(round_info)
        if log_interval is not None and self._n_updates % log_interval == 0:
            if self.ep_success_buffer:  # as SB3's on-policy algorithms log it
                self.logger.record("rollout/success_rate", safe_mean(list(self.ep_success_buffer)))
            self.dump_logs()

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
