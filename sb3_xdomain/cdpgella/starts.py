"""Where a task's round starts from: a new task's start (its group's prior, its descriptor, an aligned novel domain,
or zeros), checked against the zero policy before its first round with ``start_check``; a learned task's weights.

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

from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.callbacks import task_zero_return
from sb3_xdomain.cdpgella.novel_domains import NovelDomainStart, align_novel_task
from sb3_xdomain.common.task_stream import Task

#: Trajectories of each of the two policies the start check plays.
START_CHECK_TRAJECTORIES = 10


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

    def start_weights(self, task: Task) -> np.ndarray:
        """
        The weights a task not learned yet starts from: its ``initial_weights`` if given; else, with
        ``new_task_start="prior"`` and once its group has a task, the group's prior (the mean θ_t of the group's
        tasks, through the basis; with a knowledge base's ``descriptor_mode``, the zero-shot policy of the task's
        descriptor, ``docs/prior.md``); else zeros (the default initial policy of standard PG).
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
        if self.new_task_start == "prior":
            prior = self.knowledge.prior_theta(task.group, task.descriptor)
            if prior is not None and prior.shape == shape:
                return prior
        novel = self._novel_starts.get(task.group)
        if novel is not None and novel.weights is not None and novel.weights.shape == shape:
            return novel.weights.copy()
        return np.zeros(shape)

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
        return [*super()._excluded_save_params(), "_novel_starts"]
