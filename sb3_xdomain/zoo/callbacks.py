"""
The callbacks and the env wrapper that the zoo adds to rl-zoo3's runs of this package's algorithms: the Monitor
file of the training (:class:`MonitorRecordCallback`), the per-task report at the end of ``train``
(:class:`TaskReturnsReportCallback`), and the per-task report of the env ``enjoy`` plays (:class:`TaskReturnsVecEnv`).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import ResultsWriter
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from sb3_xdomain.cdpgella.callbacks import LifelongModel, format_task_returns, in_stream_order, zero_policy_return


class MonitorRecordCallback(BaseCallback):
    """
    SB3's Monitor file of a lifelong learner's training: one row per trajectory, ``r`` (its return), ``l`` (its
    length) and ``t`` (seconds since the file was opened), with the extra columns ``task`` and ``group`` (its domain),
    written with SB3's ``ResultsWriter`` under SB3's header line, so that ``stable_baselines3.common.monitor.
    load_results``, ``results_plotter`` and rl-zoo3's ``plot_train`` read it. (``learn`` samples every task's own
    environment, never the stream's Gymnasium view, so a ``Monitor`` around the stream stays empty.)

    The rows are read from the ``infos`` of each ``on_step``: ``infos[i]["episode"]`` and ``infos[i]["task"]`` at
    each trajectory's end. ``r`` is on its task's own scale: domains differ by 100×, so filter by ``task`` or
    ``group`` (``load_results(folder).groupby("group")``) to compare like with like. A second ``learn`` with the
    same callback appends to the file.

    :param path: The file, named as SB3's ``Monitor`` names its own: a folder gets ``monitor.csv``, a name not ending
        in ``monitor.csv`` gets ``.monitor.csv`` appended (the zoo writes ``<log folder>/0.monitor.csv``).
    :param verbose: Verbosity level.
    """

    model: LifelongModel  # type: ignore[assignment]

    def __init__(self, path: str | os.PathLike[str], verbose: int = 0) -> None:
        super().__init__(verbose)
        self.path = os.fspath(path)
        self._writer: ResultsWriter | None = None
        self._t_start: float | None = None

    def _on_training_start(self) -> None:
        # Opened here, not in __init__: rl-zoo3 builds its callbacks before the env whose Monitor creates the same file.
        if self._t_start is None:
            self._t_start = time.time()
            spec = getattr(self.model.task_stream, "spec", None)
            header = {"t_start": self._t_start, "env_id": str(None if spec is None else spec.id)}
            self._writer = ResultsWriter(self.path, header=header, extra_keys=("task", "group"))
        elif self._writer is None:
            self._writer = ResultsWriter(self.path, extra_keys=("task", "group"), override_existing=False)

    def _on_step(self) -> bool:
        assert self._writer is not None and self._t_start is not None
        for info in self.locals.get("infos", ()):
            episode = info.get("episode")
            if episode is None:
                continue
            task = info.get("task")
            self._writer.write_row({
                "r": round(float(episode["r"]), 6), "l": int(episode["l"]), "t": round(time.time() - self._t_start, 6),
                "task": task, "group": None if task is None else self.model.task_group(task),
            })
        return True

    def _on_training_end(self) -> None:
        self.close()

    def close(self) -> None:
        """Close the file (a later ``learn`` with this callback opens it again and appends)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class TaskReturnsReportCallback(BaseCallback):
    """
    At the end of ``learn``, prints the return of θ_t on every task learned (in the stream's order), its normalised
    return (:func:`~sb3_xdomain.cdpgella.callbacks.normalized_return`) and each domain's mean
    (:func:`~sb3_xdomain.cdpgella.callbacks.format_task_returns`): one mean over all tasks would mix domains whose
    scales differ by 100×. The evaluation uses a generator of its own (``evaluate_tasks``).

    :param n_trajectories: Trajectories per task.
    :param deterministic: Roll out the mean action Θ_t x.
    :param seed: Seed of the evaluation's generator.
    :param verbose: Verbosity level (0: evaluate without printing).
    """

    model: LifelongModel  # type: ignore[assignment]

    def __init__(self, n_trajectories: int = 20, deterministic: bool = True, seed: int = 0, verbose: int = 1) -> None:
        super().__init__(verbose)
        self.n_trajectories = int(n_trajectories)
        self.deterministic = deterministic
        self.seed = seed
        #: The latest report's lines.
        self.lines: list[str] = []
        self._reported_at: int | None = None

    def _on_step(self) -> bool:
        return True

    def _on_training_end(self) -> None:
        # rl-zoo3 calls on_training_end of its first callback once more after learn: report once per training.
        steps = self.model.num_timesteps
        if self._reported_at == steps:
            return
        self._reported_at = steps
        returns = in_stream_order(self.model, self.model.evaluate_tasks(
            n_trajectories=self.n_trajectories, deterministic=self.deterministic, rng=np.random.default_rng(self.seed)
        ))
        groups = {task: self.model.task_group(task) for task in returns}
        zero = {task: zero_policy_return(self.model, task) for task in returns}
        title = (f"Returns of the learned policies θ_t after {steps} steps ({self.n_trajectories} "
                 f"trajectories per task{', mean action' if self.deterministic else ''}; normalised: (R - R0) / |R0|, "
                 "R0 the zero policy's return):")
        self.lines = [title, *format_task_returns({task: [value] for task, value in returns.items()}, groups, zero)]
        if self.verbose >= 1:
            print("\n".join(self.lines))


class TaskReturnsVecEnv(VecEnvWrapper):
    """
    The env that rl-zoo3's ``enjoy`` plays (the zoo wraps it), keeping each finished episode's return by the
    ``task`` (and ``group``) of its last ``info``; when ``enjoy`` closes it, it prints the mean reward per task and per
    domain (:func:`~sb3_xdomain.cdpgella.callbacks.format_task_returns`), which rl-zoo3's one "Mean reward" over all
    episodes does not say.

    Once :attr:`learned_tasks` is set (the zoo sets it to the played model's ``tasks`` when ``enjoy`` loads it), the
    tasks the model never learned are marked and left out of the domain means (``format_task_returns``'s
    ``learned``).

    :param venv: The env rl-zoo3 built.
    """

    def __init__(self, venv: VecEnv) -> None:
        super().__init__(venv)
        self._running = np.zeros(self.num_envs)
        self.episodes: dict[str, list[float]] = {}
        self.groups: dict[str, str] = {}
        #: The tasks of the played model (``None``: unknown, every task counts as learned).
        self.learned_tasks: list[str] | None = None

    def reset(self) -> Any:
        self._running[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> Any:
        observations, rewards, dones, infos = self.venv.step_wait()
        self._running += rewards
        for i in np.flatnonzero(dones):
            if infos[i].get("task") is not None:
                self.episodes.setdefault(infos[i]["task"], []).append(float(self._running[i]))
                self.groups[infos[i]["task"]] = str(infos[i].get("group", "?"))
            self._running[i] = 0.0
        return observations, rewards, dones, infos

    def close(self) -> None:
        if self.episodes:
            print(f"Mean reward per task ({sum(map(len, self.episodes.values()))} episodes; the mean over all tasks "
                  "above mixes domains whose scales differ):")
            print("\n".join(format_task_returns(self.episodes, self.groups, learned=self.learned_tasks)))
        self.venv.close()
