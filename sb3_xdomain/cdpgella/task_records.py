"""The algorithm's record of the tasks it has learned, how a task named at ``predict`` is found, and what it acts with.

A learned task is known by its name; what the knowledge holds of it (its group, the shape of its policy, α_t, s_t)
is in :class:`~sb3_xdomain.knowledge.LifelongKnowledge`. The record here keeps what the knowledge does not: its
fingerprint (environment id, arguments and spaces), its action bounds and, for a learner that learns it, its σ.
A task index is always read in the *current* stream (the stream's task at that position, then its name), so a
model handed the same tasks in another order acts on each with its own policy. :class:`TaskRecords` holds the
methods that read the records of a model: what a learned task acts with, and what a task not learned yet starts from.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.policies import TaskPolicy, UnknownTaskError
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task

#: What a record holds (a plain dict, so that it is saved as JSON).
RECORD_KEYS = ("index", "fingerprint", "action_low", "action_high", "action_dtype", "sigma")


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(key): _jsonable(item) for key, item in sorted(value.items(), key=lambda kv: str(kv[0]))}
    if isinstance(value, list | tuple):
        return [_jsonable(item) for item in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bool | int | float | str) or value is None:
        return value
    return repr(value)


def task_fingerprint(task: Task) -> str:
    """
    A digest of what makes a task the task it is: its environment's id and keyword arguments (its physics, for the
    package's domains) or its class, and its observation and action spaces.
    """
    env = task.env
    spec = getattr(env, "spec", None)
    identity = {
        "id": spec.id if spec is not None else type(env.unwrapped).__qualname__,
        "kwargs": _jsonable(dict(spec.kwargs)) if spec is not None else {},
        "observation_space": repr(task.observation_space),
        "action_space": repr(task.action_space),
    }
    return hashlib.sha256(json.dumps(identity, sort_keys=True).encode()).hexdigest()[:16]


def new_record(task: Task) -> dict[str, Any]:
    """The record of a task met for the first time."""
    return {
        "index": task.index,
        "fingerprint": task_fingerprint(task),
        "action_low": [float(v) for v in np.asarray(task.action_space.low, dtype=np.float64)],
        "action_high": [float(v) for v in np.asarray(task.action_space.high, dtype=np.float64)],
        "action_dtype": np.dtype(task.action_space.dtype).str,
    }


def check_same_task(records: dict[str, dict[str, Any]], task: Task) -> None:
    """
    Raise a ``ValueError`` if a learned task of this name had other physics or spaces (another fingerprint): its
    knowledge would act on a different system. Records of release 0.1 have no fingerprint and are not checked.
    """
    record = records.get(task.name)
    known = None if record is None else record.get("fingerprint")
    if known is not None and known != task_fingerprint(task):
        raise ValueError(
            f"Task {task.name!r} of the stream is not the task of that name the model learned: its environment "
            "(id, arguments or spaces) differs. Give a changed task a new name in the stream."
        )


def bind_to_stream(records: dict[str, dict[str, Any]], stream: MultiDomainTaskStream) -> None:
    """Check every learned task the stream holds and record its position in it (a task not in it keeps its own)."""
    for task in stream.tasks:
        if task.name in records:
            check_same_task(records, task)
    for task in stream.tasks:
        if task.name in records:
            records[task.name]["index"] = task.index


def resolve_name(records: dict[str, dict[str, Any]], key: int | str, stream: MultiDomainTaskStream | None) -> str:
    """
    The name of the learned task ``key`` names: a name, or an index into the current stream (into the positions
    recorded at the last training, without a stream).

    :raises UnknownTaskError: For a task that has not been learned (saying whether the stream holds it).
    :raises TypeError: For a key that is neither an int nor a str.
    """
    if isinstance(key, bool) or not isinstance(key, int | np.integer | str):
        raise TypeError(f"task must be a task index (int) or name (str), not {type(key).__name__}: {key!r}.")
    name: str | None = key if isinstance(key, str) else None
    in_stream = False
    if stream is not None:
        try:
            name, in_stream = stream.task(key).name, True
        except KeyError:
            name = name if isinstance(key, str) else None
    elif not isinstance(key, str):
        name = next((n for n, record in records.items() if record["index"] == int(key)), None)
    if name is not None and name in records:
        return name
    known = ", ".join(f"{record['index']}: {n}" for n, record in list(records.items())[:20])
    if in_stream:
        raise UnknownTaskError(
            f"Task {key!r} ({name}) is in the stream but has not been learned yet (learned: {known or 'none'}). "
            "Call learn() until the stream has handed it out, or ask about a learned task."
        )
    raise UnknownTaskError(
        f"Unknown task {key!r}: this model has learned {len(records)} tasks ({known or 'none'}). Pass one of "
        "their indices or names."
    )


class TaskRecords:
    """
    The learned tasks of a lifelong learner, as methods over its records (``_task_info``) and its knowledge: their
    names, groups and σ, and the :class:`~sb3_xdomain.cdpgella.policies.TaskPolicy` each acts with. Mixed into
    :class:`~sb3_xdomain.CrossDomainPGELLA`; not used on its own.
    """

    _task_info: dict[str, dict[str, Any]]
    knowledge: Any
    policy: Any
    task_stream: MultiDomainTaskStream | None
    action_space: Any
    observation_space: Any
    start_weights: Callable[[Task], np.ndarray]  # the weights a task not learned yet starts from (TaskStarts)

    @property
    def tasks(self) -> list[str]:
        """The tasks learned so far, in the order they were first met."""
        return self.knowledge.tasks

    def task_group(self, task: int | str) -> str:
        """The group (domain) of a learned task."""
        return self.knowledge.task_groups[self._task_name(task)]

    def learned_sigma(self, task: int | str) -> list[float] | None:
        """The σ a learner that learns it (``"trnac"``) keeps for a task; ``None``: the model's ``sigma``."""
        sigma = self._task_info[self._task_name(task)].get("sigma")
        return None if sigma is None else list(sigma)

    def _task_name(self, key: int | str) -> str:
        """Resolve a task index (of the current stream) or name to a learned task's name."""
        return resolve_name(self._task_info, key, self.task_stream)

    def _register_task(self, task: Task) -> None:
        self._task_info.setdefault(task.name, new_record(task))["index"] = task.index

    def _resolve_task_policy(self, key: int | str, start_unlearned: bool = False) -> TaskPolicy:
        # What the policy acts with for ``key`` (it is bound to this method): a learned task's θ_t, or with
        # ``start_unlearned`` (the padded view) the start of a task of the stream not learned yet.
        if start_unlearned:
            starting = self._starting_policy(key)
            if starting is not None:
                return starting
        return self._learned_policy(self._task_name(key))

    def _learned_policy(self, name: str) -> TaskPolicy:
        """What a learned task acts with: its θ_t, its action bounds and dtype (float64 for records of release 0.1)."""
        record, (_, n_features) = self._task_info[name], self.knowledge.task_shapes[name]
        return TaskPolicy(
            name=name,
            index=int(record["index"]),
            weights=self.knowledge.theta(name),
            observation_dim=n_features - int(self.policy.use_bias),
            action_low=np.asarray(record["action_low"], dtype=np.float64),
            action_high=np.asarray(record["action_high"], dtype=np.float64),
            action_dtype=np.dtype(record.get("action_dtype", "<f8")),
        )

    def _learned_task_policies(self) -> list[TaskPolicy]:
        """The policies of every learned task, in the order they were first met (the policy's state dict)."""
        return [self._learned_policy(name) for name in self._task_info if self.knowledge.has_task(name)]

    def _starting_policy(self, key: int | str) -> TaskPolicy | None:
        """
        What a task not learned yet acts with on the padded view (SB3's evaluate_policy, EvalCallback and rl-zoo3's
        enjoy play every task of the stream): the policy it would start from, θ = 0 or its group's prior. Without a
        stream (rl-zoo3's enjoy loads the model without its env) the task's own spaces are unknown: the zero policy
        on the padded view. ``None`` for a learned task.
        """
        if self.task_stream is not None:
            try:
                task = self.task_stream.task(key)
            except KeyError:
                return None
            if task.name in self._task_info:
                return None
            return TaskPolicy(name=task.name, index=task.index, weights=self.start_weights(task),
                              observation_dim=task.observation_dim,
                              action_low=np.asarray(task.action_space.low, dtype=np.float64),
                              action_high=np.asarray(task.action_space.high, dtype=np.float64),
                              action_dtype=np.dtype(task.action_space.dtype))
        if isinstance(key, str) and key in self._task_info:
            return None
        if not isinstance(key, str) and any(r["index"] == int(key) for r in self._task_info.values()):
            return None
        # The model's spaces: a single task's own, or the padded view (the state, then the task index).
        own = bool(getattr(self, "_own_task_spaces", False))
        n_actions = self.action_space.shape[0]
        n_features = self.observation_space.shape[0] - (0 if own else 1)
        return TaskPolicy(name=str(key), index=int(key) if not isinstance(key, str) else -1,
                          weights=np.zeros((n_actions, n_features + int(self.policy.use_bias))),
                          observation_dim=n_features,
                          action_low=np.asarray(self.action_space.low, dtype=np.float64),
                          action_high=np.asarray(self.action_space.high, dtype=np.float64),
                          action_dtype=np.dtype(self.action_space.dtype))
