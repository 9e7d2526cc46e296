"""What a round changes in a lifelong learner, and how to put it back.

:class:`RoundRollback` is mixed into :class:`~sb3_xdomain.CrossDomainPGELLA`. ``learn`` takes a
:meth:`~RoundRollback._round_snapshot` before each round and restores it if anything of the round raises (the round,
R0, the logging, the callbacks and their saves), so that a round completes or leaves nothing; ``adapt`` (the
what-if round of :class:`~sb3_xdomain.CrossDomainPGELLA`) restores it after every round it runs.

The snapshot costs what the round changes, not what the model has learned: a round changes, adds or drops only its
own task's record and R0, and the knowledge replaces its arrays instead of changing them in place
(:meth:`~sb3_xdomain.knowledge.LifelongKnowledge.snapshot`), so only the round's record is copied and the
containers are kept by reference.
"""

from __future__ import annotations

import copy
from typing import Any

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
                    "num_timesteps", "_n_updates", "_last_round", "_last_sample", "_novel_starts", "_state_moments")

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
