"""What a round changes in a lifelong learner, how to put it back, and the what-if round that always does.

:class:`RoundRollback` is mixed into :class:`~sb3_xdomain.CrossDomainPGELLA`. ``learn`` takes a
:meth:`~RoundRollback._round_snapshot` before each round and restores it if anything of the round raises (the round,
R0, the logging, the callbacks and their saves), so that a round completes or leaves nothing;
:meth:`~RoundRollback.adapt` (the what-if round: what one more round would learn) runs the round's own code and
always restores it.

The snapshot costs what the round changes, not what the model has learned: a round changes, adds or drops only its
own task's record and R0, and the knowledge replaces its arrays instead of changing them in place
(:meth:`~sb3_xdomain.knowledge.LifelongKnowledge.snapshot`), so only the round's record is copied and the
containers are kept by reference.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.task_records import check_same_task
from sb3_xdomain.common.task_stream import Task


class RoundRollback:
    """The snapshot and the restore of a lifelong round (see the module docstring); not used on its own."""

    policy: Any
    base_learner: Any
    knowledge: Any
    _rng: Any
    _task_info: dict[str, dict[str, Any]]
    _current_progress_remaining: float

    #: What a round changes besides the knowledge, the round's task record, R0, σ and the generators (each put back
    #: by :meth:`_restore_round`). Each is small: counters, the pending lists (a group or task once), SB3's bounded
    #: episode buffers (a round only appends to them), the last round and the per-group state moments (replaced, not
    #: changed).
    _ROUND_STATE = ("_pending_basis_groups", "_pending_reencode", "ep_info_buffer", "ep_success_buffer",
                    "num_timesteps", "_n_updates", "_last_round", "_last_sample", "_novel_starts", "_model_starts",
                    "_state_moments")

    def _round_snapshot(self, task: Task, progress: float) -> dict[str, Any]:
        """
        What :meth:`_restore_round` needs to undo a round on ``task``, at a cost that does not grow with the tasks
        learned: only the round's own task record and R0 are copied, and the dicts holding them are kept by reference
        (a callback that replaces one, as ``set_parameters`` does, is undone by putting the old one back).

        :param task: The round's task.
        :param progress: ``_current_progress_remaining`` before the round.
        """
        state = {name: copy.copy(getattr(self, name)) for name in self._ROUND_STATE}
        records = self._task_info
        state["task_records"] = (records, task.name, copy.deepcopy(records.get(task.name)))
        present = "_zero_policy_returns" in self.__dict__
        zero_returns = self.__dict__.get("_zero_policy_returns")
        had_zero = zero_returns is not None and task.name in zero_returns
        state["zero_returns"] = (present, zero_returns, had_zero, zero_returns[task.name] if had_zero else None)
        state["progress"] = progress
        state["sigma"] = self.policy.current_sigma
        state["learner"] = {name: getattr(self.base_learner, name) for name in ("learning_rate", "sigma_reference")
                            if hasattr(self.base_learner, name)}
        logger = getattr(self, "_logger", None)
        state["logger"] = None if logger is None else (
            logger, dict(logger.name_to_value), dict(logger.name_to_count), dict(logger.name_to_excluded))
        # The generator object as well as its state: adapt() replaces it for its round (and may be handed the
        # caller's own generator, which must not get the model's state written into it).
        state["rng"] = (self._rng, copy.deepcopy(self._rng.bit_generator.state))
        state["knowledge"] = self.knowledge.snapshot()
        return state

    def _restore_round(self, state: dict[str, Any]) -> None:
        """Put back a :meth:`_round_snapshot`: the model is as it was when the snapshot was taken."""
        for name in self._ROUND_STATE:
            setattr(self, name, state[name])
        records, name, record = state["task_records"]
        self._task_info = records
        if record is None:
            records.pop(name, None)
        else:
            records[name] = record
        present, zero_returns, had_zero, zero = state["zero_returns"]
        if not present:
            self.__dict__.pop("_zero_policy_returns", None)
        else:
            self._zero_policy_returns = zero_returns
        if zero_returns is not None and had_zero:
            zero_returns[name] = zero
        elif zero_returns is not None:
            zero_returns.pop(name, None)
        self._current_progress_remaining = state["progress"]
        self.policy.current_sigma = state["sigma"]
        for attribute, value in state["learner"].items():
            setattr(self.base_learner, attribute, value)
        if state["logger"] is not None:
            logger, values, counts, excluded = state["logger"]
            self._logger = logger
            for target, saved in ((logger.name_to_value, values), (logger.name_to_count, counts),
                                  (logger.name_to_excluded, excluded)):
                target.clear()
                target.update(saved)
        self._rng, rng_state = state["rng"]
        self._rng.bit_generator.state = rng_state
        self.knowledge.restore(state["knowledge"])

    def adapt(
        self, task: Task, n_trajectories: int | None = None, rng: np.random.Generator | int | None = None
    ) -> np.ndarray:
        """
        The policy Θ_t (n_a × n_x) the model would act with on ``task`` after one more lifelong round on it, of
        ``n_trajectories`` trajectories: sampling from the task's exploration weights, the base-learner step,
        the L/Ψ update and the re-encoding — the code of :meth:`learn` — without changing the model. A task need
        not be in the model's stream (a held-out task of a known domain, say).

        :param task: The task (a :class:`~sb3_xdomain.common.task_stream.Task` of any stream).
        :param n_trajectories: Trajectories of the round (default: the model's); 0: no round, the policy the model
            acts with now (θ_t of a learned task, :meth:`start_weights` of a new one; for the first task of a new
            group with ``novel_domain_start="aligned"``, its aligned start, from the alignment's trajectories).
        :param rng: Generator or seed of the round's start states and noise (default: a fresh one seeded 0).
        :return: Θ_t after the round.
        :raises ValueError: For a task named like a learned one whose environment differs (it would get that task's
            policy).
        """
        n = self.n_trajectories if n_trajectories is None else n_trajectories
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0 or n == 1:
            raise ValueError(f"n_trajectories must be 0 or an integer >= 2, not {n_trajectories!r}.")
        check_same_task(self._task_info, task)  # a task is known by its name: another system must not get its θ_t
        if n == 0 and self.knowledge.has_task(task.name):
            return self.knowledge.theta(task.name).copy()
        novel_group = self.novel_domain_start == "aligned" and task.group not in self.knowledge.groups
        own_model = self.new_task_start == "model" and task.group in self.knowledge.groups
        if n == 0 and not (novel_group or own_model):
            return self.start_weights(task)
        self._warn_odd_pairs(n, "in the what-if round")
        # The rollback of learn's rounds (it copies what the round changes, not every task's record and the whole
        # knowledge), taken around the what-if round and always put back.
        saved = self._round_snapshot(task, self._current_progress_remaining)
        saved_n = self.n_trajectories
        try:
            self._quiet_rounds = True
            self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng or 0)
            if n == 0:  # a start that samples reward-free trajectories first (an aligned or own-model start)
                self.policy.current_sigma = float(self.sigma_schedule(self._current_progress_remaining))
                self.prepare_novel_group(task)
                self.prepare_new_task(task)
                return self.start_weights(task)
            self.n_trajectories = int(n)
            self.collect_round(task)
            self.update_knowledge_basis()
            self.reencode_pending_tasks()
            return self.knowledge.theta(task.name).copy()
        finally:
            self._restore_round(saved)
            self.n_trajectories = saved_n
            if task.name not in self._task_info:
                self._samplers.pop(task.name, None)  # a task met only here keeps no sampler
            self._quiet_rounds = False
