"""Callbacks that run after each lifelong round: the knowledge-base update, the Lasso re-encoding, evaluation and
the progress bar; the per-task and per-domain table of returns (:func:`format_task_returns`); and the zero-policy
return that the normalised returns are relative to (:func:`zero_policy_return`, :func:`normalized_return`). The
callbacks that only rl-zoo3's runs use are in :mod:`sb3_xdomain.zoo.callbacks`."""

from __future__ import annotations

import csv
import os
import warnings
import zlib
from collections.abc import Collection, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback

from sb3_xdomain.common.sampling import BatchedSampler, make_sampler
from sb3_xdomain.common.task_stream import MultiDomainTaskStream


class LifelongModel(Protocol):
    """What these callbacks use of :class:`~sb3_xdomain.CrossDomainPGELLA` (and PGELLA, PG): public methods only,
    so that the algorithm imports its callbacks and not the other way round."""

    task_stream: MultiDomainTaskStream
    num_timesteps: int
    horizon: int | None

    @property
    def n_rounds(self) -> int: ...

    def update_knowledge_basis(self) -> dict[str, float]: ...

    def reencode_pending_tasks(self) -> int: ...

    def evaluate_tasks(self, n_trajectories: int = 20, deterministic: bool = True,
                       rng: np.random.Generator | None = None) -> dict[str, float]: ...

    def task_group(self, task: str) -> str: ...


#: Trajectories of the zero policy that a task's zero-policy return R0 is the mean of (as ``evaluate_tasks``).
ZERO_POLICY_TRAJECTORIES = 20


def zero_policy_return(model: LifelongModel, task: str, n_trajectories: int = ZERO_POLICY_TRAJECTORIES) -> float | None:
    """
    R0, the mean return of the zero policy (θ = 0 and σ = 0: the zero action) on a task: the scale that makes returns
    of domains whose costs differ by 100× comparable (:func:`normalized_return`), as the "gain" of
    ``docs/experiments.md`` is (:func:`task_zero_return` of the stream's task).

    :param model: The model whose stream holds the task (and whose ``horizon`` the rollouts have).
    :param task: The task's name.
    :param n_trajectories: Trajectories to average.
    :return: R0, or ``None`` if the zero policy's rollouts fail the sampler's checks (an unstable system left
        uncontrolled can leave the supported scale); a warning says so.
    """
    return task_zero_return(model.task_stream.task(task), model.horizon, n_trajectories)[0]


def task_zero_return(task: Any, horizon: int | None, n_trajectories: int, weights: np.ndarray | None = None,
                     use_bias: bool = False) -> tuple[float | None, int]:
    """
    The zero policy's mean return on a :class:`~sb3_xdomain.common.task_stream.Task` (of any stream), or that of
    the mean action of ``weights`` (``(n_a, n_x)``, ``use_bias``: with the bias feature) on the same start states,
    and the steps its rollouts took.

    The start states are drawn from a generator of its own, seeded by the task's name, so that R0 is the same in
    every run and model and the training generator is never touched (nothing learned changes); and the rollouts go
    through a sampler of their own, so that the model's samplers keep only the training's episodes (their
    ``is_success``). ``(None, 0)`` where the zero policy's rollouts fail the sampler's checks (a warning says so),
    or the task's env is stepped episode by episode and has no factory (stepping the user's own object would run
    episodes outside the timestep count and into its Monitor).
    """
    rng = np.random.default_rng(zlib.crc32(task.name.encode()))
    # The zero action does not depend on the bias feature: the policy goes without it.
    theta = np.zeros((task.action_dim, task.observation_dim)) if weights is None else weights
    use_bias = use_bias and weights is not None
    env = task.env
    if not isinstance(make_sampler(env, horizon, use_bias, task.name), BatchedSampler):
        if task.make_env is None:
            return None, 0
        env = task.make_env()
    try:
        sampler = make_sampler(env, horizon, use_bias, task.name)
        batch = sampler.sample(theta, 0.0, n_trajectories, rng)
    except ValueError as error:
        what = "zero-policy return" if weights is None else "mean-action return of the policy checked"
        warnings.warn(f"No {what} for task {task.name!r}: {error}", stacklevel=2)
        return None, 0
    value = float(np.mean(batch.returns))
    return (value if np.isfinite(value) else None), int(batch.valid.sum())


def normalized_return(value: float, zero_return: float | None) -> float | None:
    """
    A return relative to its task's zero-policy return R0: (R − R0) / |R0|; 0 is the zero policy, +0.5 recovers
    half of R0's cost (for negative returns, 1 is a return of 0). ``None`` where R0 is unknown or 0.

    :param value: The return R.
    :param zero_return: R0 (:func:`zero_policy_return`).
    """
    if zero_return is None or zero_return == 0:
        return None
    return (float(value) - zero_return) / abs(zero_return)


def in_stream_order(model: LifelongModel, returns: Mapping[str, float]) -> dict[str, float]:
    """``returns`` (task name → value) in the order of the model's stream, not in the order the tasks were met."""
    return {name: returns[name] for name in sorted(returns, key=lambda name: model.task_stream.task(name).index)}


#: How a task that the model never learned is marked in :func:`format_task_returns`.
NOT_LEARNED_MARK = "*"


def format_task_returns(
    returns: Mapping[str, Sequence[float]],
    groups: Mapping[str, str],
    zero_returns: Mapping[str, float | None] | None = None,
    learned: Collection[str] | None = None,
) -> list[str]:
    """
    The lines of a per-task and per-domain table of returns: each task's mean (± std over its values, if several),
    with ``zero_returns`` its normalised return; then each domain's mean over its tasks (each task weighs the same)
    and, with ``zero_returns``, the mean normalised return over the domains (each domain weighs the same).

    With ``learned``, a task not in it (played with the policy a new task starts from, not with a learned θ_t) is
    marked :data:`NOT_LEARNED_MARK` and left out of the domain means and the normalised mean; when there is such a
    task, a last column gives each domain's mean over all its tasks, labelled so.

    :param returns: Task name → its returns (episodes, or one evaluated mean).
    :param groups: Task name → its domain.
    :param zero_returns: Task name → R0, for the normalised column.
    :param learned: The tasks the model has learned (``None``: every task counts as learned).
    """
    is_learned = {task: learned is None or task in learned for task in returns}
    lines = [f"  {'task':<12} {'domain':<10} {'return':>18}" + ("  normalised" if zero_returns is not None else "")]
    by_group: dict[str, list[tuple[float, float | None, bool]]] = {}
    for task, values in returns.items():
        mean = float(np.mean(values))
        spread = f"{mean:.2f} +/- {np.std(values):.2f}" if len(values) > 1 else f"{mean:.2f}"
        norm = None if zero_returns is None else normalized_return(mean, zero_returns.get(task))
        cell = "" if zero_returns is None else f"  {'n/a' if norm is None else f'{norm:+.3f}':>10}"
        name = task if is_learned[task] else f"{task} {NOT_LEARNED_MARK}"
        lines.append(f"  {name:<12} {groups.get(task, '?'):<10} {spread:>18}{cell}")
        by_group.setdefault(groups.get(task, "?"), []).append((mean, norm, is_learned[task]))
    unlearned = [task for task, flag in is_learned.items() if not flag]
    if unlearned:
        lines.append(f"  {NOT_LEARNED_MARK} never learned ({len(unlearned)} of {len(returns)} tasks): played with the "
                     "policy a new task starts from, left out of the domain means.")
        lines.append("Per domain (mean over its learned tasks; last column: over all its tasks):")
    else:
        lines.append("Per domain (mean over its tasks):")
    domain_norms = []
    for group, items in by_group.items():
        kept = [(mean, norm) for mean, norm, flag in items if flag]
        norms = [norm for _, norm in kept if norm is not None]
        cell = ""
        if zero_returns is not None:
            if norms:
                domain_norms.append(float(np.mean(norms)))
            cell = f"  {domain_norms[-1]:+10.3f}" if norms else f"  {'n/a':>10}" if unlearned else ""
        mean = f"{np.mean([value for value, _ in kept]):.2f}" if kept else "none learned"
        every = f"  all tasks {np.mean([value for value, _, _ in items]):.2f}" if unlearned else ""
        lines.append(f"  {group:<23} {mean:>18}{cell}{every}")
    if domain_norms:
        lines.append(f"Mean normalised return over {len(domain_norms)} domain(s)"
                     f"{' with a learned task' if unlearned else ''}: {np.mean(domain_norms):+.3f}")
    return lines


class _RoundCallback(BaseCallback):
    """A callback of :class:`~sb3_xdomain.CrossDomainPGELLA` acting at the end of every ``every``-th round."""

    model: LifelongModel  # type: ignore[assignment]

    def __init__(self, every: int = 1, verbose: int = 0) -> None:
        super().__init__(verbose)
        if int(every) < 1:
            raise ValueError(f"every must be a positive number of rounds, not {every}.")
        self.every = int(every)

    def _init_callback(self) -> None:
        if not hasattr(self.model, "update_knowledge_basis"):
            raise TypeError(
                f"{type(self).__name__} works with CrossDomainPGELLA, PGELLA and PG, not {type(self.model)}."
            )

    def _on_step(self) -> bool:
        return True

    def _due(self) -> bool:
        # Count the model's rounds (not this callback's calls) so a schedule carries over from one learn() to the
        # next and across save/load.
        return self.model.n_rounds % self.every == 0


class BasisUpdateCallback(_RoundCallback):
    """
    Updates the shared repository L and the projection Ψ_g of the groups met since the last update (paper eq. 6–7,
    or the exact alternating solves, per the model's ``update_rule``), and logs ``train/objective``,
    ``train/delta_L``, ``train/delta_psi`` and ``train/n_nonzero_codes``.

    The model adds one with ``every=update_every`` unless you pass your own to ``learn``.

    :param every: Update every this many rounds (the tasks of the rounds in between are all taken into account:
        their statistics are already in the knowledge base).
    :param verbose: Verbosity level.
    """

    def _on_rollout_end(self) -> None:
        if self._due():
            self.model.update_knowledge_basis()


class ReencodeCallback(_RoundCallback):
    """
    Re-encodes s_t with the Lasso in the current basis Ψ_g L for the tasks met since the last re-encoding (paper
    §5.2; "for computationally demanding domains, we can update s_t less frequently"), after reviving columns of L
    that no task uses.

    The model adds one with ``every=reencode_every`` unless you pass your own to ``learn``.

    :param every: Re-encode every this many rounds.
    :param verbose: Verbosity level.
    """

    def _on_rollout_end(self) -> None:
        if self._due():
            self.model.reencode_pending_tasks()


class StopTrainingWhenAllTasksSeen(BaseCallback):
    """
    Stops ``learn`` once every task of the stream has been met at least once (the paper's protocol, §7).

    :param min_rounds: Do not stop before this many rounds.
    :param verbose: Verbosity level.
    """

    model: LifelongModel  # type: ignore[assignment]

    def __init__(self, min_rounds: int = 0, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.min_rounds = min_rounds

    def _on_step(self) -> bool:
        stream = self.model.task_stream
        done = stream.all_seen and stream.round >= self.min_rounds
        if done and self.verbose >= 1:
            print(f"All {stream.n_tasks} tasks seen after {stream.round} rounds: stopping.")
        return not done


class LifelongEvaluationCallback(BaseCallback):
    """
    Evaluates the transferred policy θ_t of every task seen so far (the lifelong goal: do well on all tasks met,
    paper §4), every ``eval_freq`` rounds.

    Logs ``eval/return/<task>``, ``eval/group_return/<group>`` and ``eval/mean_return``; keeps every evaluation in
    :attr:`history` (a list of dicts, the tasks in the stream's order) and, with ``log_path``, appends it to a CSV
    file. With ``verbose >= 1`` it prints each evaluation: the round, the mean over the tasks, and the return of
    every task and the mean of every domain (:func:`format_task_returns`).

    :param eval_freq: Evaluate every this many rounds.
    :param n_trajectories: Trajectories per task and evaluation.
    :param deterministic: Roll out the mean action Θ_t x (no exploration noise).
    :param seed: Seed of the evaluation's own generator (it never touches the training generator).
    :param log_path: Optional CSV file for the history.
    :param verbose: Verbosity level.
    """

    model: LifelongModel  # type: ignore[assignment]

    def __init__(
        self,
        eval_freq: int = 10,
        n_trajectories: int = 20,
        deterministic: bool = True,
        seed: int | None = 0,
        log_path: str | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        self.eval_freq = int(eval_freq)
        self.n_trajectories = int(n_trajectories)
        self.deterministic = deterministic
        self.seed = seed
        self.log_path = log_path
        self.history: list[dict[str, Any]] = []
        self._rounds = 0
        self._rng = np.random.default_rng(seed)

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._rounds += 1
        if self._rounds % self.eval_freq == 0:
            self.evaluate()

    def evaluate(self) -> dict[str, Any]:
        """Evaluate every task seen so far now; returns the row added to :attr:`history`."""
        evaluated = self.model.evaluate_tasks(
            n_trajectories=self.n_trajectories, deterministic=self.deterministic, rng=self._rng
        )
        returns = in_stream_order(self.model, evaluated)
        row: dict[str, Any] = {"round": self.model.task_stream.round, "timesteps": self.model.num_timesteps}
        by_group: dict[str, list[float]] = {}
        for task, value in returns.items():
            row[task] = value
            self.logger.record(f"eval/return/{task}", value, exclude="stdout")
            by_group.setdefault(self.model.task_group(task), []).append(value)
        for group, values in by_group.items():
            self.logger.record(f"eval/group_return/{group}", float(np.mean(values)), exclude="stdout")
        if returns:
            row["mean_return"] = float(np.mean(list(returns.values())))
            self.logger.record("eval/mean_return", row["mean_return"])
        self.history.append(row)
        if self.log_path is not None:
            self._append_csv(row)
        if self.verbose >= 1:
            mean = f"{row['mean_return']:.2f}" if returns else "n/a"
            print(f"Evaluation after round {row['round']} ({row['timesteps']} steps, {self.n_trajectories} "
                  f"trajectories per task): mean return over {len(returns)} task(s) = {mean}")
            if returns:
                groups = {task: self.model.task_group(task) for task in returns}
                print("\n".join(format_task_returns({task: [value] for task, value in returns.items()}, groups)))
        return row

    def _append_csv(self, row: dict[str, Any]) -> None:
        directory = os.path.dirname(self.log_path or "")
        if directory:
            os.makedirs(directory, exist_ok=True)
        with open(self.log_path, "a", newline="") as handle:  # type: ignore[arg-type]
            writer = csv.writer(handle)
            for key, value in row.items():
                if key not in ("round", "timesteps"):
                    writer.writerow([row["round"], row["timesteps"], key, value])


class RoundProgressBarCallback(ProgressBarCallback):
    """SB3's progress bar, advanced by the environment steps of each round (``on_step`` is called once a round); when
    a callback stops learning before the budget, the bar ends full at the steps taken."""

    def _on_training_start(self) -> None:
        super()._on_training_start()
        self._last_timesteps = self.model.num_timesteps

    def _on_step(self) -> bool:
        self.pbar.update(self.model.num_timesteps - self._last_timesteps)
        self._last_timesteps = self.model.num_timesteps
        return True

    def _on_training_end(self) -> None:
        # A stopping callback (StopTrainingWhenAllTasksSeen) ended learning before the budget: the bar ends at the
        # steps taken, full, instead of stopping at a few per cent as if learning had crashed.
        if self.pbar.n < self.pbar.total:
            self.pbar.total = self.pbar.n
        super()._on_training_end()
