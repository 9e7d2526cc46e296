"""A stream of interleaved control tasks from several domains, presented as one Gymnasium environment."""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces

TaskLike = str | tuple[str, dict[str, Any]] | gym.Env | Callable[[], gym.Env] | Any
"""What :class:`MultiDomainTaskStream` accepts as a task: an env id, an ``(env_id, kwargs)`` pair, a
``gym.Env`` object, a callable returning one, or a ``TaskSpec`` of :mod:`sb3_xdomain.envs`."""


class TaskSpaceError(ValueError):
    """A task's observation or action space cannot be learned by a linear-Gaussian policy, or does not fit its group."""


#: What to say of a space that is not a Box, and of a Box that is not one-dimensional, by the space's role.
_SPACE_ADVICE = {
    "action": (
        "CrossDomainPGELLA, PGELLA and PG learn linear-Gaussian policies and need a continuous `gymnasium.spaces.Box` "
        "action space with finite bounds. For discrete actions use an algorithm such as PPO or DQN.",
        "; flatten it to one dimension.",
    ),
    "observation": (
        "a linear policy needs a flat `gymnasium.spaces.Box` of state features (no Dict, Discrete or Tuple spaces). "
        "Use `gymnasium.wrappers.FlattenObservation` to flatten a Dict of Boxes.",
        " (an image?): a linear policy needs a one-dimensional vector of state features. Extract features first "
        "(e.g. `gymnasium.wrappers.FlattenObservation`).",
    ),
}


def _check_flat_box(space: spaces.Space, role: str, name: str) -> None:
    """Raise a :class:`TaskSpaceError` unless ``space`` (the task's ``role`` space) is a one-dimensional Box."""
    not_a_box, not_flat = _SPACE_ADVICE[role]
    if not isinstance(space, spaces.Box):
        raise TaskSpaceError(f"Task {name!r} has the {role} space {space}: {not_a_box}")
    if len(space.shape) != 1:
        raise TaskSpaceError(f"Task {name!r} has a {space.shape}-shaped {role} Box{not_flat}")


def check_task_spaces(observation_space: spaces.Space, action_space: spaces.Space, name: str) -> None:
    """
    Check that a task can be learned with a linear-Gaussian policy.

    :param observation_space: The task's observation space.
    :param action_space: The task's action space.
    :param name: The task's name, for the error message.
    :raises TaskSpaceError: If the action space is not a bounded continuous ``Box`` or the observation space
        is not a flat ``Box`` (no images, dicts or discrete observations).
    """
    _check_flat_box(action_space, "action", name)
    if not (np.all(np.isfinite(action_space.low)) and np.all(np.isfinite(action_space.high))):
        raise TaskSpaceError(
            f"Task {name!r} has an unbounded action space {action_space}: give the Box finite `low` and `high` "
            "(e.g. with `gymnasium.wrappers.ClipAction` over a bounded Box)."
        )
    _check_flat_box(observation_space, "observation", name)


@dataclass
class Task:
    """
    One task of a :class:`MultiDomainTaskStream`.

    :param name: A stable, unique name (e.g. ``"SM-0"``).
    :param group: The task group (domain) it belongs to; all tasks of a group share their spaces.
    :param env: The task's own Gymnasium environment.
    :param index: Its position in the stream.
    :param make_env: A factory of fresh copies of its environment, if known.
    :param descriptor: Its descriptor (a vector of the parameters that set it apart from its group's other tasks,
        e.g. a suite task's physical parameters), or ``None``; read by a knowledge base with descriptors
        (``descriptor_mode`` other than ``"off"``, ``docs/prior.md``).
    """

    name: str
    group: str
    env: gym.Env
    index: int
    make_env: Callable[[], gym.Env] | None = field(default=None, repr=False)
    descriptor: np.ndarray | None = field(default=None, repr=False)

    @property
    def observation_space(self) -> spaces.Box:
        return self.env.observation_space  # type: ignore[return-value]

    @property
    def action_space(self) -> spaces.Box:
        return self.env.action_space  # type: ignore[return-value]

    @property
    def observation_dim(self) -> int:
        return int(self.observation_space.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.action_space.shape[0])


def _checked_descriptor(descriptor: Any, name: str) -> np.ndarray:
    """A task descriptor as a read-only float vector; a clear error for anything else."""
    try:
        vector = np.array(descriptor, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"The descriptor of task {name!r} is not a vector of numbers: {descriptor!r}.") from error
    if vector.ndim != 1 or vector.size == 0:
        raise ValueError(
            f"The descriptor of task {name!r} must be a non-empty one-dimensional vector, got shape {vector.shape}."
        )
    if not np.all(np.isfinite(vector)):
        raise ValueError(f"The descriptor of task {name!r} holds NaN or inf: {vector}. Give finite numbers.")
    vector.setflags(write=False)
    return vector


def _resolve_task(task: TaskLike, index: int) -> tuple[str, str | None, gym.Env, Callable[[], gym.Env] | None]:
    """Turn anything :data:`TaskLike` into ``(name, group or None, env, factory or None)``."""
    # A TaskSpec of sb3_xdomain.envs (duck-typed so this module does not depend on the envs package).
    if hasattr(task, "env_id") and hasattr(task, "kwargs") and hasattr(task, "name") and hasattr(task, "make"):
        factory = task.make
        return str(task.name), getattr(task, "domain", None), factory(), factory
    if isinstance(task, str):
        env_id = task

        def factory() -> gym.Env:
            return gym.make(env_id)

        return f"{env_id}#{index}", None, factory(), factory
    if isinstance(task, tuple) and len(task) == 2 and isinstance(task[0], str) and isinstance(task[1], dict):
        env_id, kwargs = task[0], dict(task[1])

        def factory() -> gym.Env:
            return gym.make(env_id, **kwargs)

        return f"{env_id}#{index}", None, factory(), factory
    if isinstance(task, gym.Env):
        spec_id = task.spec.id if task.spec is not None else type(task.unwrapped).__name__
        return f"{spec_id}#{index}", None, task, None
    if callable(task):
        env = task()
        if not isinstance(env, gym.Env):
            raise TypeError(f"The task factory {task!r} returned {type(env).__name__}, not a gymnasium.Env.")
        spec_id = env.spec.id if env.spec is not None else type(env.unwrapped).__name__
        return f"{spec_id}#{index}", None, env, task
    raise TypeError(
        f"Cannot make a task from {task!r}: pass an env id, an (env_id, kwargs) pair, a gymnasium.Env, "
        "a callable returning one, or a TaskSpec from sb3_xdomain.envs."
    )


class MultiDomainTaskStream(gym.Env[np.ndarray, np.ndarray]):
    """
    Interleaved tasks from several domains, as the lifelong learner meets them (paper §4 and §7).

    The learner asks :meth:`next_task` for the task of each round; the stream decides (uniformly at random with
    replacement from a seeded generator, or in a given order) and the learner controls nothing of it. Tasks are
    grouped by domain: a task's group is given explicitly (a ``TaskSpec``'s domain, or the ``groups`` argument) or
    derived from its environment class and spaces (tasks of the same environment class whose spaces are equal share
    a group). Tasks, and whole new domains, may be added at any time with :meth:`add_task`; the learner never needs
    the final number of tasks or groups.

    As a Gymnasium environment (what ``gym.make("xdomain/PaperSuite-v0")``, rl-zoo3 and SB3's evaluation helpers
    see), each episode is one episode of one task. Episodes cycle through the tasks in order (``reset(options=
    {"task": i})`` picks one); this cursor is separate from the lifelong order of :meth:`next_task`. Since a
    Gymnasium space is fixed, observations are the task's state padded with zeros to the largest state dimension,
    followed by the task's index; actions are padded likewise, and only the task's first ``action_dim`` entries
    are used. Learning never uses the padding: each task keeps its own spaces.

    Seeding the Gymnasium view: ``reset(seed=s)`` rewinds the episode cycle to the first task and reseeds the
    stream's ``np_random``, which draws the seed of every episode's reset of the task's own environment. A seeded
    reset is therefore a function of the seed alone — the same task, the same observation and, for the same
    actions, the same steps — and the unseeded resets after it continue the cycle deterministically, as Gymnasium's
    ``check_env`` requires. The generator behind :meth:`next_task` (the ``seed`` argument) is a different one,
    which ``reset`` never touches: the lifelong order, and all a learner learns from it, do not depend on how (or
    whether) the Gymnasium view was reset.

    :param tasks: The initial tasks (see :data:`TaskLike`); an iterable of ``TaskSpec`` (e.g.
        ``sb3_xdomain.envs.make_paper_suite(seed=0)``) gives each task its suite name and domain.
    :param seed: Seed of the generator that draws the lifelong task order.
    :param order: ``"random"`` (uniform with replacement, the paper's protocol), ``"cycle"`` (round-robin), or an
        explicit sequence of task indices or names (after it is exhausted the stream continues at random).
    :param groups: Optional explicit group of each initial task (same length as ``tasks``).
    :param max_observation_dim: Size of the padded Gymnasium observation (default: the largest state dimension of
        the initial tasks). Reserve room here if tasks with larger states will be added and the stream is used as
        a Gymnasium environment.
    :param max_action_dim: Likewise for the padded action.
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012

    def __init__(
        self,
        tasks: Iterable[TaskLike] = (),
        seed: int | None = None,
        order: str | Sequence[int | str] = "random",
        groups: Sequence[str] | None = None,
        max_observation_dim: int | None = None,
        max_action_dim: int | None = None,
    ) -> None:
        super().__init__()
        self.tasks: list[Task] = []
        self._by_name: dict[str, Task] = {}
        self._group_spaces: dict[str, tuple[spaces.Box, spaces.Box, type]] = {}
        if isinstance(order, str) and order not in ("random", "cycle"):
            raise ValueError(f"order must be 'random', 'cycle' or a sequence of task indices/names, not {order!r}.")
        self.order = order if isinstance(order, str) else list(order)
        self._order_rng = np.random.default_rng(seed)
        self._round = 0
        self._current: Task | None = None
        self.seen_tasks: list[str] = []
        self._episode_cursor = 0
        self._episode_task: Task | None = None

        task_list = list(tasks)
        if groups is not None and len(groups) != len(task_list):
            raise ValueError(f"groups has {len(groups)} entries but there are {len(task_list)} tasks.")
        for i, task in enumerate(task_list):
            self.add_task(task, group=None if groups is None else groups[i])

        obs_dims = [t.observation_dim for t in self.tasks] or [1]
        act_dims = [t.action_dim for t in self.tasks] or [1]
        self.max_observation_dim = int(max_observation_dim or max(obs_dims))
        self.max_action_dim = int(max_action_dim or max(act_dims))
        if self.max_observation_dim < max(obs_dims) or self.max_action_dim < max(act_dims):
            raise ValueError(
                f"max_observation_dim={self.max_observation_dim} / max_action_dim={self.max_action_dim} are smaller "
                f"than the largest task ({max(obs_dims)} / {max(act_dims)})."
            )
        # The padded Gymnasium view: state features, then the task index.
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.max_observation_dim + 1,), np.float64)
        low = -np.ones(self.max_action_dim)
        high = np.ones(self.max_action_dim)
        for task in self.tasks:
            low[: task.action_dim] = np.minimum(low[: task.action_dim], task.action_space.low)
            high[: task.action_dim] = np.maximum(high[: task.action_dim], task.action_space.high)
        self.action_space = spaces.Box(low, high, dtype=np.float64)

    # ------------------------------------------------------------------ tasks and groups
    def add_task(
        self, task: TaskLike, group: str | None = None, name: str | None = None, descriptor: Any = None
    ) -> Task:
        """
        Add a task (possibly of a new domain) to the stream; it may be drawn from the next round on.

        :param task: See :data:`TaskLike`.
        :param group: Its group; by default the ``TaskSpec``'s domain, or derived from the spaces.
        :param name: Its name; by default the ``TaskSpec``'s name or ``"<env id>#<index>"``.
        :param descriptor: Its descriptor, a vector of finite numbers of the same length for every task of the
            group (TaDeLL's task descriptor: e.g. the task's physical parameters); by default a ``TaskSpec``'s
            own (:func:`sb3_xdomain.envs.task_descriptor`), else none.
        :return: The new :class:`Task`.
        :raises TaskSpaceError: If its spaces cannot be learned, or do not match the given group.
        :raises ValueError: If the descriptor is not a finite vector, or its length differs from the group's.
        """
        index = len(self.tasks)
        if descriptor is None:
            descriptor = getattr(task, "descriptor", None) if hasattr(task, "env_id") else None
        descriptor = None if descriptor is None else _checked_descriptor(descriptor, name or str(task))
        default_name, spec_group, env, factory = _resolve_task(task, index)
        name = name or default_name
        if name in self._by_name:
            raise ValueError(f"A task named {name!r} is already in the stream; give the new one another name.")
        check_task_spaces(env.observation_space, env.action_space, name)
        group = group or spec_group
        env_class = type(env.unwrapped)
        if group is None:
            group = self._derive_group(env, env_class)
        elif group in self._group_spaces:
            obs_space, act_space, _ = self._group_spaces[group]
            if env.observation_space != obs_space or env.action_space != act_space:
                raise TaskSpaceError(
                    f"Task {name!r} does not match group {group!r}: the group's tasks have observation space "
                    f"{obs_space} and action space {act_space}, this task has {env.observation_space} and "
                    f"{env.action_space}. Put it in a group of its own (group=...) or fix its spaces."
                )
        self._check_descriptor_length(name, group, descriptor)
        if group not in self._group_spaces:
            self._group_spaces[group] = (env.observation_space, env.action_space, env_class)  # type: ignore[assignment]
        new_task = Task(name=name, group=group, env=env, index=index, make_env=factory, descriptor=descriptor)
        self.tasks.append(new_task)
        self._by_name[name] = new_task
        return new_task

    def _check_descriptor_length(self, name: str, group: str, descriptor: np.ndarray | None) -> None:
        if descriptor is None:
            return
        for other in self.tasks:
            if other.group == group and other.descriptor is not None and other.descriptor.size != descriptor.size:
                raise ValueError(
                    f"Task {name!r} has a descriptor of length {descriptor.size}, but task {other.name!r} of its "
                    f"group {group!r} has one of length {other.descriptor.size}: every task of a group describes "
                    "itself by the same parameters, in the same order."
                )

    def _derive_group(self, env: gym.Env, env_class: type) -> str:
        for group, (obs_space, act_space, cls) in self._group_spaces.items():
            if cls is env_class and env.observation_space == obs_space and env.action_space == act_space:
                return group
        base = env.spec.id if env.spec is not None else env_class.__name__
        base = base.split("/")[-1].rsplit("-v", 1)[0]
        group, suffix = base, 1
        while group in self._group_spaces:
            suffix += 1
            group = f"{base}_{suffix}"
        return group

    @property
    def groups(self) -> list[str]:
        """The groups (domains) of the stream, in order of first appearance."""
        return list(self._group_spaces)

    @property
    def n_tasks(self) -> int:
        return len(self.tasks)

    def task(self, key: int | str) -> Task:
        """
        Look a task up by index or name.

        :raises KeyError: With the known names, if there is no such task.
        """
        if isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            if 0 <= int(key) < len(self.tasks):
                return self.tasks[int(key)]
        elif isinstance(key, str) and key in self._by_name:
            return self._by_name[key]
        known = ", ".join(t.name for t in self.tasks[:20]) + (" ..." if len(self.tasks) > 20 else "")
        raise KeyError(f"Unknown task {key!r}: the stream has {len(self.tasks)} tasks ({known}).")

    def tasks_of_group(self, group: str) -> list[Task]:
        return [t for t in self.tasks if t.group == group]

    # ------------------------------------------------------------------ the lifelong order
    @property
    def current_task(self) -> Task | None:
        """The task of the current round (``None`` before the first :meth:`next_task`)."""
        return self._current

    @property
    def round(self) -> int:
        """How many tasks :meth:`next_task` has handed out."""
        return self._round

    @property
    def all_seen(self) -> bool:
        """Whether every task of the stream has been handed out at least once."""
        return len(self.seen_tasks) == len(self.tasks) and len(self.tasks) > 0

    def next_task(self) -> Task:
        """
        Hand out the task of the next round (the learner has no say in it).

        :return: The task.
        """
        if not self.tasks:
            raise RuntimeError("The stream has no tasks: add some with add_task() first.")
        if isinstance(self.order, list) and self._round < len(self.order):
            task = self.task(self.order[self._round])
        elif self.order == "cycle":
            task = self.tasks[self._round % len(self.tasks)]
        else:
            task = self.tasks[int(self._order_rng.integers(len(self.tasks)))]
        self._round += 1
        self._current = task
        if task.name not in self.seen_tasks:
            self.seen_tasks.append(task.name)
        return task

    def get_state(self) -> dict[str, Any]:
        """The stream's position and random state (what a saved model needs to continue where it stopped)."""
        return {
            "round": self._round,
            "current": None if self._current is None else self._current.name,
            "seen_tasks": list(self.seen_tasks),
            "rng_state": copy.deepcopy(self._order_rng.bit_generator.state),
            "task_names": [t.name for t in self.tasks],
            "task_groups": [t.group for t in self.tasks],
            "episode_cursor": self._episode_cursor,
        }

    def set_state(self, state: dict[str, Any]) -> None:
        """
        Restore a state from :meth:`get_state`.

        :raises ValueError: If this stream does not hold the tasks (names and groups) the state refers to.
        """
        names, groups = list(state["task_names"]), list(state["task_groups"])
        ours = [(t.name, t.group) for t in self.tasks[: len(names)]]
        if ours != list(zip(names, groups, strict=True)):
            raise ValueError(
                "This stream does not hold the tasks the saved state refers to: expected (name, group) pairs "
                f"{list(zip(names, groups, strict=True))[:6]}..., got {ours[:6]}.... Build the stream from the "
                "same tasks, in the same order, as the one the model was trained on."
            )
        self._round = int(state["round"])
        self._current = None if state["current"] is None else self._by_name[state["current"]]
        self.seen_tasks = list(state["seen_tasks"])
        self._order_rng.bit_generator.state = copy.deepcopy(state["rng_state"])
        self._episode_cursor = int(state.get("episode_cursor", 0))

    # ------------------------------------------------------------------ the padded Gymnasium view
    def pad_observation(self, task: Task, observation: np.ndarray) -> np.ndarray:
        """The padded Gymnasium observation of a task's state: zero padding, then the task index."""
        padded = np.zeros(self.max_observation_dim + 1, dtype=np.float64)
        padded[: task.observation_dim] = observation
        padded[-1] = task.index
        return padded

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """
        Start an episode of the next task of the episode cycle (or of ``options["task"]``) on the padded view.

        :param seed: Rewinds the episode cycle to the first task and reseeds ``np_random`` (the task envs' reset
            seeds), so that the episode depends on the seed alone; the lifelong order of :meth:`next_task` is a
            separate generator and does not change.
        :param options: ``{"task": index or name}`` picks the episode's task (the cycle does not advance).
        :return: The padded observation and the info (with the task's ``"task"`` name, ``"task_index"``, ``"group"``).
        """
        super().reset(seed=seed)
        if not self.tasks:
            raise RuntimeError("The stream has no tasks: add some with add_task() first.")
        if seed is not None:
            # Where the cycle stood depends on earlier episodes; a seeded reset must not.
            self._episode_cursor = 0
        if options and "task" in options:
            task = self.task(options["task"])
        else:
            task = self.tasks[self._episode_cursor % len(self.tasks)]
            self._episode_cursor += 1
        if task.observation_dim > self.max_observation_dim or task.action_dim > self.max_action_dim:
            raise ValueError(
                f"Task {task.name!r} ({task.observation_dim} states, {task.action_dim} actions) does not fit the "
                f"padded Gymnasium view built for {self.max_observation_dim} / {self.max_action_dim}: create the "
                "stream with larger max_observation_dim / max_action_dim."
            )
        self._episode_task = task
        # Draw the task env's seed from our own generator so that seeding the stream seeds every task.
        task_seed = int(self.np_random.integers(2**31 - 1))
        observation, info = task.env.reset(seed=task_seed)
        info = {**info, "task": task.name, "task_index": task.index, "group": task.group}
        return self.pad_observation(task, np.asarray(observation, dtype=np.float64)), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        task = self._episode_task
        if task is None:
            raise RuntimeError("Call reset() before step().")
        task_action = np.asarray(action, dtype=np.float64).reshape(-1)[: task.action_dim]
        observation, reward, terminated, truncated, info = task.env.step(task_action)
        info = {**info, "task": task.name, "task_index": task.index, "group": task.group}
        padded = self.pad_observation(task, np.asarray(observation, dtype=np.float64))
        return padded, float(reward), bool(terminated), bool(truncated), info

    def close(self) -> None:
        for task in self.tasks:
            task.env.close()

    def __repr__(self) -> str:
        return f"MultiDomainTaskStream({len(self.tasks)} tasks in groups {self.groups}, order={self.order!r})"
