"""Where a task's round starts from: a new task's start (its group's prior, its tasks' cautious gains, its
descriptor, its own reward-free model under its group's cost, an aligned novel domain, or zeros), checked against
the zero policy before its first round with ``start_check``; a learned task's weights.

:class:`TaskStarts` is mixed into :class:`~sb3_xdomain.CrossDomainPGELLA`. A task of a known group starts from what
its group knows (``new_task_start="prior"``, descriptors; ``docs/prior.md``), the first task of a new group from
the alignment with the known groups (``novel_domain_start="aligned"``; ``docs/alignment.md``).

**The start check.** Where the group's knowledge is poor, the start can be far worse than no control at all (the
double cart-pole's mean policy is, for one new task in five on the reported seeds; ``docs/results.md``), and the
knowledge base, which never sees a return, cannot tell. With ``start_check = m``, before the first round of a task
whose start is not zero, the learner plays the start's mean action and the zero action from the same
:data:`START_CHECK_TRAJECTORIES` start states (a generator of their own, seeded by the task's name, so the
training's random numbers are untouched) and starts from zero instead if the start's return is below the zero
policy's by more than ``m · |R0|``. Those rollouts are real interaction: their steps count in ``num_timesteps``.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.callbacks import task_zero_return
from sb3_xdomain.cdpgella.novel_domains import NovelDomainStart, align_novel_task, own_model_start
from sb3_xdomain.common.task_stream import Task

#: Trajectories of each of the two policies the start check plays.
START_CHECK_TRAJECTORIES = 10
#: The cap on a start's score ``log(J(θ)/J(α_t))`` (a start that fails a task scores ``inf``), so means stay finite.
MAX_START_SCORE = 50.0


class TaskStarts:
    """The weights a task's round starts from (see the module docstring); not used on its own."""

    knowledge: Any
    policy: Any
    horizon: int | None
    initial_weights: dict[str, np.ndarray]
    new_task_start: str
    novel_domain_start: str
    rollout_from: str
    start_check: float | None
    num_timesteps: int
    _rng: np.random.Generator | None
    _novel_starts: dict[str, NovelDomainStart]
    _model_starts: dict[str, np.ndarray | None]
    _task_info: dict[str, dict[str, Any]]
    policy_shape: Callable[[Task], tuple[int, int]]

    def start_weights(self, task: Task) -> np.ndarray:
        """
        The weights a task not learned yet starts from: its ``initial_weights`` if given; else, with
        ``new_task_start="model"``, its own-model start (:meth:`prepare_new_task`) if it has one; else, with
        ``new_task_start`` ``"prior"``, ``"cautious"`` or ``"model"`` and once its group has a task, the cautious
        start where it applies or the group's prior (the mean θ_t of the group's tasks, through the basis; with a
        knowledge base's ``descriptor_mode``, the zero-shot policy of the task's descriptor, ``docs/prior.md``);
        else a novel group's aligned start, or zeros (the default initial policy of standard PG).
        """
        shape = self.policy_shape(task)
        given = self.initial_weights.get(task.name)
        if given is not None:
            if given.shape != shape:
                raise ValueError(
                    f"initial_weights[{task.name!r}] has shape {given.shape}; the task's policy has shape {shape} "
                    "(n_actions, n_features)."
                )
            return given.copy()
        if self.new_task_start in ("prior", "cautious", "model"):
            own = self._model_starts.get(task.name) if self.new_task_start == "model" else None
            if own is not None and own.shape == shape:
                return own.copy()
            if self.new_task_start == "cautious" and not self._descriptor_start(task):
                cautious = self.cautious_start(task.group, shape)
                if cautious is not None:
                    return cautious
            prior = self.knowledge.prior_theta(task.group, task.descriptor)
            if prior is not None and prior.shape == shape:
                return prior
        novel = self._novel_starts.get(task.group)
        if novel is not None and novel.weights is not None and novel.weights.shape == shape:
            return novel.weights.copy()
        return np.zeros(shape)

    def _descriptor_start(self, task: Task) -> bool:
        """Whether the group's knowledge base gives this task a start from its descriptor (which then wins)."""
        base = self.knowledge.base_for(task.group)
        return task.descriptor is not None and getattr(base, "descriptor_mode", "off") != "off"

    def _cautious_members(self, group: str, shape: tuple[int, int], exclude: str | None = None) -> list[str]:
        return [name for name, member_group in self.knowledge.task_groups.items()
                if member_group == group and name != exclude and "cautious_weights" in self._task_info.get(name, {})
                and self.knowledge.task_shapes[name] == shape]

    def group_starts(self, group: str, shape: tuple[int, int],
                     exclude: str | None = None) -> tuple[np.ndarray, np.ndarray] | None:
        """
        The two starts ``new_task_start="cautious"`` chooses between, from the group's learned tasks that have a
        cautious gain (but ``exclude``): the mean of their α_t (what the prior stands for) and the mean of their
        cautious gains, each ``shape``; ``None`` if there is no such task.
        """
        members = self._cautious_members(group, shape, exclude)
        if not members:
            return None
        gains = []
        for name in members:
            gain = np.asarray(self._task_info[name]["cautious_weights"], dtype=np.float64)
            if gain.size != shape[0] * shape[1] or not np.all(np.isfinite(gain)):
                raise ValueError(
                    f"Task {name!r}'s record holds a cautious gain of {gain.size} values (finite: "
                    f"{bool(np.all(np.isfinite(gain)))}) for a policy of {shape[0] * shape[1]}: the model's records "
                    "are corrupt. Load an intact save file, or set new_task_start='prior'."
                )
            gains.append(gain.reshape(shape))
        prior = np.mean([self.knowledge.alpha(name) for name in members], axis=0)
        return prior, np.mean(gains, axis=0)

    def cautious_start(self, group: str, shape: tuple[int, int]) -> np.ndarray | None:
        """
        ``new_task_start="cautious"``: the mean cautious gain of the group's tasks if, on the tasks' own scores
        (:meth:`record_start_scores`), it would have served them better than the mean α_t; else ``None`` (the prior).
        """
        members = self._cautious_members(group, shape)
        scores = [self._task_info[name]["start_scores"] for name in members if "start_scores" in self._task_info[name]]
        if not scores:
            return None
        if np.mean([score["cautious"] for score in scores]) >= np.mean([score["prior"] for score in scores]):
            return None
        starts = self.group_starts(group, shape)
        return None if starts is None else starts[1]

    def record_start_scores(self, task: Task, cautious_alpha: np.ndarray | None,
                            relative_cost: Callable[[np.ndarray], float] | None) -> None:
        """
        Keep a learned task's cautious gain and, with the learner's ``relative_cost``, how much more than its own α_t
        each of the two starts its group's *other* tasks give (:meth:`group_starts`) would cost it: a prequential check
        of which start serves a task the group did not know, capped at :data:`MAX_START_SCORE`.
        """
        record = self._task_info[task.name]
        record.pop("cautious_weights", None)
        record.pop("start_scores", None)
        if cautious_alpha is None:
            return
        shape = self.policy_shape(task)
        record["cautious_weights"] = [float(value) for value in np.reshape(cautious_alpha, -1)]
        if relative_cost is None:
            return
        starts = self.group_starts(task.group, shape, exclude=task.name)
        if starts is None:
            return
        record["start_scores"] = {
            key: float(min(relative_cost(start.reshape(-1)), MAX_START_SCORE))
            for key, start in zip(("prior", "cautious"), starts, strict=True)
        }

    def prepare_novel_group(self, task: Task) -> NovelDomainStart | None:
        """
        With ``novel_domain_start="aligned"``, for a task whose group has no task yet: align the group with the
        known ones (random-policy trajectories of each, drawn from a generator jumped ahead of the model's, so the
        round's own samples stay what they would be) and keep the result for :meth:`start_weights` and the group's
        first Ψ_g. The steps count in ``num_timesteps``. :meth:`sample_round` calls it; ``None`` if nothing to do.
        """
        if (self.novel_domain_start != "aligned" or task.group in self.knowledge.groups
                or task.group in self._novel_starts or task.name in self.initial_weights):
            return None
        assert self._rng is not None
        novel = align_novel_task(self, task, np.random.Generator(self._rng.bit_generator.jumped()))
        self._novel_starts[task.group] = novel
        self.num_timesteps += novel.n_steps
        return novel

    def prepare_new_task(self, task: Task) -> bool:
        """
        With ``new_task_start="model"``, for a new task of a known group: its start from its own reward-free model
        under its group's cost (:func:`~sb3_xdomain.cdpgella.novel_domains.own_model_start`; random-policy
        trajectories drawn from a generator jumped ahead of the model's, so the round's own samples stay what they
        would be), kept for :meth:`start_weights` until the task's first round. The steps count in
        ``num_timesteps``. :meth:`sample_round` calls it; whether it computed a start.
        """
        if (self.new_task_start != "model" or task.group not in self.knowledge.groups
                or self.knowledge.has_task(task.name) or task.name in self._model_starts
                or task.name in self.initial_weights):
            return False
        assert self._rng is not None
        prior = self.knowledge.prior_theta(task.group, task.descriptor)
        shape = self.policy_shape(task)
        weights = prior if prior is not None and prior.shape == shape else np.zeros(shape)
        start, n_steps = own_model_start(self, task, np.random.Generator(self._rng.bit_generator.jumped()), weights)
        self._model_starts[task.name] = start
        self.num_timesteps += n_steps
        return True

    def exploration_weights(self, task: Task) -> np.ndarray:
        """
        The weights the round's trajectories are sampled with: :meth:`start_weights` for a new task, then the
        task's previous α_t (``rollout_from="alpha"``) or its transferred θ_t.
        """
        if not self.knowledge.has_task(task.name):
            return self.start_weights(task)
        if self.rollout_from == "theta":
            return self.knowledge.theta(task.name)
        return self.knowledge.alpha(task.name)

    def _checked_start(self, task: Task, weights: np.ndarray) -> tuple[np.ndarray, int, bool]:
        """
        ``weights`` for a new task's first round, or zeros if they fail the check (module docstring).

        :param model: the algorithm (its ``start_check``, ``horizon`` and policy's ``use_bias`` are read)
        :param task: the task, not learned yet
        :param weights: its start, ``(n_a, n_x)``
        :return: the weights to start from, the steps the check took, and whether the start was refused
        """
        if self.start_check is None or not np.any(weights):
            return weights, 0, False
        zero, zero_steps = task_zero_return(task, self.horizon, START_CHECK_TRAJECTORIES)
        start, start_steps = task_zero_return(task, self.horizon, START_CHECK_TRAJECTORIES, weights,
                                              self.policy.use_bias)
        steps = zero_steps + start_steps
        if zero is None:
            return weights, steps, False  # no reference to check against (the sampler said why)
        if start is None or start < zero - self.start_check * abs(zero):
            return np.zeros_like(weights), steps, True
        return weights, steps, False

    def _excluded_save_params(self) -> list[str]:
        # An aligned start lives from a new group's alignment to its first round; a loaded model aligns again.
        return [*super()._excluded_save_params(), "_novel_starts", "_model_starts"]
