"""The linear-Gaussian policy whose mean weights come from the shared factorisation θ_t = Ψ_g L s_t."""

from __future__ import annotations

import inspect
from collections import OrderedDict
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.common.utils import FloatSchedule

from sb3_xdomain.cdpgella.persistence.state_dicts import check_keys, escape_key, unescape_key
from sb3_xdomain.common.sampling import policy_features


@dataclass(frozen=True)
class TaskPolicy:
    """What the policy needs to act in one task: its weights Θ_t (n_a × n_x), action bounds and action dtype."""

    name: str
    index: int
    weights: np.ndarray
    observation_dim: int
    action_low: np.ndarray
    action_high: np.ndarray
    action_dtype: np.dtype = field(default=np.dtype(np.float64))


class UnknownTaskError(KeyError):
    """``predict`` was asked about a task the model has not learned."""

    def __str__(self) -> str:  # KeyError would print the repr of the message
        return str(self.args[0]) if self.args else ""


#: The entries of a task in the policy's state dict (``"<task name>.<field>"``, the name escaped).
TASK_FIELDS = ("weights", "action_low", "action_high", "index")
#: The key of the exploration σ in the policy's state dict.
SIGMA_KEY = "current_sigma"
#: What the algorithm passes to the policy itself (not through ``policy_kwargs``).
_SET_BY_ALGORITHM = ("observation_space", "action_space", "lr_schedule", "sigma", "task")


class IncompatibleKeys(NamedTuple):
    """What ``load_state_dict`` returns, as ``torch.nn.Module.load_state_dict`` does."""

    missing_keys: list[str]
    unexpected_keys: list[str]


def noise_seed_for(seed: int | None) -> int | None:
    """The seed of a model's ``predict`` noise, derived from its ``seed`` (a stream apart from the training one)."""
    return None if seed is None else int(np.random.SeedSequence([seed, 1]).generate_state(1)[0])


def check_policy_kwargs(policy_class: type, policy_kwargs: Mapping[str, Any], algorithm: str) -> None:
    """
    Refuse ``policy_kwargs`` the policy does not take, with what to do instead (SB3's network settings, say).

    :raises ValueError: Naming the unknown arguments and the accepted ones.
    """
    parameters = inspect.signature(policy_class.__init__).parameters
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return
    accepted = [name for name in parameters if name != "self" and name not in _SET_BY_ALGORITHM]
    given = set(policy_kwargs)
    if "sigma" in given:
        raise ValueError(f"sigma is an argument of {algorithm}, not of policy_kwargs: use {algorithm}(sigma=...).")
    unknown = sorted(given - set(accepted))
    if unknown:
        raise ValueError(
            f"policy_kwargs {unknown} are not arguments of {policy_class.__name__}: it is a linear policy "
            "a ~ N(Θ_t x, σ² I) without a network (Θ_t comes from the knowledge base), so SB3's network settings "
            f"(net_arch, activation_fn, ...) do not apply. Its arguments: {', '.join(accepted)}; the exploration "
            f"noise is {algorithm}(sigma=...)."
        )


def task_state(policy: TaskPolicy) -> dict[str, th.Tensor]:
    """A task's entries of the policy's state dict (the action bounds in the task's action dtype)."""
    prefix = escape_key(policy.name)
    return {
        f"{prefix}.weights": th.from_numpy(np.array(policy.weights, dtype=np.float64)),
        f"{prefix}.action_low": th.from_numpy(np.asarray(policy.action_low).astype(policy.action_dtype)),
        f"{prefix}.action_high": th.from_numpy(np.asarray(policy.action_high).astype(policy.action_dtype)),
        f"{prefix}.index": th.tensor(int(policy.index), dtype=th.int64),
    }


def read_task_table(state: Mapping[str, Any], use_bias: bool) -> tuple[dict[str, TaskPolicy], list[str], list[str]]:
    """
    The tasks of a policy state dict.

    :return: The complete tasks by name, the keys of incomplete tasks' missing fields, and the unknown keys.
    :raises ValueError: For an entry that is not a tensor of the right shape.
    """
    fields: dict[str, dict[str, th.Tensor]] = {}
    unexpected = []
    for key, value in state.items():
        prefix, _, name = key.rpartition(".")
        if key == SIGMA_KEY:
            continue
        if not prefix or name not in TASK_FIELDS:
            unexpected.append(key)
            continue
        if not isinstance(value, th.Tensor):
            raise ValueError(f"{key!r} of the policy's state dict is not a tensor.")
        fields.setdefault(prefix, {})[name] = value
    missing = [f"{prefix}.{name}" for prefix, found in fields.items() for name in TASK_FIELDS if name not in found]
    table = {}
    for prefix, found in fields.items():
        if len(found) != len(TASK_FIELDS):
            continue
        weights = found["weights"].detach().cpu().numpy().astype(np.float64)
        low, high = (found[name].detach().cpu().numpy() for name in ("action_low", "action_high"))
        if weights.ndim != 2 or low.shape != (weights.shape[0],) or high.shape != low.shape:
            raise ValueError(f"The policy's state dict has weights of shape {weights.shape} and action bounds of "
                             f"shape {low.shape} for task {unescape_key(prefix)!r}: expected (n_a, n_x) and (n_a,).")
        name = unescape_key(prefix)
        table[name] = TaskPolicy(name=name, index=int(found["index"]), weights=weights,
                                 observation_dim=weights.shape[1] - int(use_bias), action_low=low.astype(np.float64),
                                 action_high=high.astype(np.float64), action_dtype=low.dtype)
    return table, missing, unexpected


class LinearGaussianPolicy(BasePolicy):
    """
    Linear-Gaussian policy a ~ N(Θ_t x, σ² I) of the task in hand (paper §2 and §5).

    In its algorithm, the policy holds no weights of its own: Θ_t is looked up, task by task, from the learner's
    knowledge (Ψ_g L s_t for CrossDomainPGELLA, L_g s_t for PG-ELLA, α_t for PG), so that what is predicted is always
    what the knowledge base encodes. Its ``state_dict`` is the table of every learned task's Θ_t, action bounds and
    index (``"<task>.weights"``, …) and the current σ: ``policy.save(path)`` and ``LinearGaussianPolicy.load(path)``
    give a policy of its own that acts as the algorithm's did when saved (it learns nothing: the knowledge is the
    algorithm's, saved with ``model.save``). Loading a state dict into a policy bound to its algorithm only checks
    it against the knowledge: to change the weights, set the knowledge (``model.set_parameters``).

    Its spaces are the padded ones of :class:`~sb3_xdomain.MultiDomainTaskStream` (state, zero padding, task index),
    or, with ``task``, the spaces of that one task (a model of a single env). With ``predict(obs, task=...)`` it also
    takes a task's own unpadded observations.

    :param observation_space: The stream's padded observation space, or the single task's own.
    :param action_space: The stream's padded action space, or the single task's own.
    :param lr_schedule: Unused (the knowledge base has its own update rules); kept for SB3's signature.
    :param sigma: Standard deviation σ of the exploration noise (float or schedule of the remaining progress).
    :param use_bias: Whether to append a constant feature 1 to the state (an affine policy).
    :param noise_seed: Seed of the noise of non-deterministic ``predict`` calls (training has its own generator; the
        algorithm seeds this one from its ``seed`` unless ``policy_kwargs`` sets it).
    :param task: The task (index or name) whose own spaces these are; ``None``: the padded view of a stream.
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule | None = None,
        sigma: float | Schedule = 1.0,
        use_bias: bool = False,
        noise_seed: int | None = None,
        task: int | str | None = None,
    ) -> None:
        super().__init__(observation_space, action_space, squash_output=False)
        self.sigma = sigma
        self.sigma_schedule = FloatSchedule(sigma)
        self.use_bias = use_bias
        self.noise_seed = noise_seed
        self.task = task
        self.current_sigma = float(self.sigma_schedule(1.0))
        self._noise_rng = np.random.default_rng(noise_seed)
        self._resolve_task: Callable[..., TaskPolicy] | None = None
        self._learned_tasks: Callable[[], list[TaskPolicy]] | None = None
        self._table: dict[str, TaskPolicy] = {}

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.pop("normalize_images", None)  # no images, no features extractor
        data.update(sigma=self.sigma, use_bias=self.use_bias, noise_seed=self.noise_seed, task=self.task)
        return data

    def bind(
        self, resolve_task: Callable[..., TaskPolicy], learned_tasks: Callable[[], list[TaskPolicy]] | None = None
    ) -> None:
        """
        Connect the policy to the learner's knowledge (the algorithm does this in ``_setup_model``).

        :param resolve_task: ``(task, start_unlearned) -> TaskPolicy`` (see :meth:`task_policy`).
        :param learned_tasks: Every learned task's policy (what :meth:`state_dict` holds).
        """
        self._resolve_task = resolve_task
        self._learned_tasks = learned_tasks

    def seed_noise(self, seed: int | None) -> None:
        """Reseed the noise of non-deterministic ``predict`` calls."""
        self._noise_rng = np.random.default_rng(seed)

    def task_policy(self, task: int | str, start_unlearned: bool = False) -> TaskPolicy:
        """
        The weights and bounds of a task.

        :param task: The task's index in the stream or its name.
        :param start_unlearned: For a task of the stream not learned yet, return its initial policy (θ = 0)
            instead of raising :class:`UnknownTaskError`.
        """
        if self._resolve_task is not None:
            return self._resolve_task(task, start_unlearned)
        if not self._table:
            raise RuntimeError("This LinearGaussianPolicy is not bound to a learner and holds no task weights: use it "
                               "through its algorithm, or load a saved one (LinearGaussianPolicy.load).")
        found = self._table.get(task) if isinstance(task, str) else next(
            (policy for policy in self._table.values() if policy.index == int(task)), None)
        if found is None:
            known = ", ".join(f"{policy.index}: {name}" for name, policy in list(self._table.items())[:20])
            raise UnknownTaskError(f"Unknown task {task!r}: this policy holds {len(self._table)} tasks ({known}).")
        return found

    def task_actions(self, task: TaskPolicy, observations: np.ndarray, deterministic: bool) -> np.ndarray:
        """Actions for a batch (n, observation_dim) of one task's own observations, clipped to its bounds."""
        mean = policy_features(observations, self.use_bias) @ task.weights.T
        if not deterministic and self.current_sigma > 0:
            mean = mean + self.current_sigma * self._noise_rng.standard_normal(mean.shape)
        return np.clip(mean, task.action_low, task.action_high)

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        obs = observation.detach().cpu().numpy().astype(np.float64)  # type: ignore[union-attr]
        if not np.all(np.isfinite(obs)):
            raise ValueError(f"The observation contains NaN or inf: {obs}.")
        if self.task is not None:  # the single task's own spaces
            task = self.task_policy(self.task, start_unlearned=True)
            return th.as_tensor(self.task_actions(task, obs, deterministic), device=self.device)
        # The padded view: the last entry of each observation is the task's index in the stream.
        padded = np.zeros((obs.shape[0], self.action_space.shape[0]))  # type: ignore[index]
        task_indices = np.rint(obs[:, -1]).astype(int)
        if np.any(np.abs(obs[:, -1] - task_indices) > 1e-6) or np.any(task_indices < 0):
            raise ValueError(
                f"The last entry of a padded observation is the task's index in the stream, a whole number >= 0; got "
                f"{obs[:, -1]}. To pass a task's own observation, give predict(obs, task=...)."
            )
        for index in np.unique(task_indices):
            rows = task_indices == index
            task = self.task_policy(int(index), start_unlearned=True)
            actions = self.task_actions(task, obs[rows, : task.observation_dim], deterministic)
            padded[rows, : actions.shape[1]] = actions
        return th.as_tensor(padded, device=self.device)

    def _check_view_shape(self, observation: Any) -> None:
        # SB3's own shape error ("please use (5,)") does not say that the padded view is not a task's observation.
        shape = np.shape(observation)
        expected = self.observation_space.shape
        if self.task is None and expected is not None and shape[-1:] != tuple(expected[-1:]):
            raise ValueError(
                f"Unexpected observation shape {shape}: this model's observations are the padded view of a task "
                f"stream, of shape {tuple(expected)} or (n_env, {expected[0]}) (the state padded with zeros, then the "
                "task's index). For a task's own observation, pass predict(obs, task=<its index or name>); or pad it "
                "with stream.pad_observation(task, obs)."
            )

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        task: int | str | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        The action(s) for an observation, in the action space's dtype.

        :param observation: With ``task``: the task's own observation (shape (n_x,) or (n, n_x)). Without: an
            observation of the policy's observation space (the stream's padded one, whose last entry names the task,
            or the single task's own).
        :param state: Unused (no recurrent state).
        :param episode_start: Unused.
        :param deterministic: Whether to return the mean action Θ_t x instead of a sample.
        :param task: A task's index in the stream, or its name.
        :return: The action(s) and ``None``.
        :raises ValueError: For an observation of the wrong shape (saying which to pass) or with NaN or inf.
        """
        if task is None:
            self._check_view_shape(observation)
            actions, _ = super().predict(observation, state, episode_start, deterministic)
            return actions.astype(self.action_space.dtype, copy=False), None  # type: ignore[union-attr]
        task_policy = self.task_policy(task)
        obs = np.asarray(observation, dtype=np.float64)
        vectorized = obs.ndim == 2
        if obs.shape[-1:] != (task_policy.observation_dim,) or obs.ndim not in (1, 2):
            raise ValueError(
                f"Task {task_policy.name!r} has {task_policy.observation_dim} state features, so its observation "
                f"must have shape ({task_policy.observation_dim},) or (n, {task_policy.observation_dim}); got "
                f"{obs.shape}. To pass the stream's padded observation, leave task=None."
            )
        if not np.all(np.isfinite(obs)):
            raise ValueError(f"The observation for task {task_policy.name!r} contains NaN or inf: {obs}.")
        actions = self.task_actions(task_policy, obs.reshape(-1, task_policy.observation_dim), deterministic)
        actions = actions.astype(task_policy.action_dtype, copy=False)
        return (actions if vectorized else actions[0]), None

    # ------------------------------------------------------------------ state dict
    def _current_table(self) -> list[TaskPolicy]:
        if self._resolve_task is None:
            return list(self._table.values())
        return [] if self._learned_tasks is None else self._learned_tasks()

    def state_dict(  # type: ignore[override]
        self, *args: Any, destination: dict[str, Any] | None = None, prefix: str = "", keep_vars: bool = False
    ) -> dict[str, th.Tensor]:
        """
        The table of the learned tasks' policies (``"<task>.weights"``, ``".action_low"``, ``".action_high"``,
        ``".index"``; the task names escaped by
        :func:`~sb3_xdomain.cdpgella.persistence.state_dicts.escape_key`) and the current σ (``"current_sigma"``).
        """
        out: dict[str, Any] = OrderedDict() if destination is None else destination
        for policy in self._current_table():
            for key, value in task_state(policy).items():
                out[prefix + key] = value
        out[prefix + SIGMA_KEY] = th.tensor(float(self.current_sigma), dtype=th.float64)
        return out

    def load_state_dict(  # type: ignore[override]
        self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False
    ) -> IncompatibleKeys:
        """
        Load a :meth:`state_dict`. A policy of its own takes the table (and σ) as its weights. A policy bound to
        its algorithm has no weights of its own: the table is checked against the knowledge, and σ taken.

        :param strict: Refuse missing and unexpected keys (``StateDictKeyError``, a ``RuntimeError`` as PyTorch's).
        :raises ValueError: For a bound policy, if the table's weights or bounds differ from the knowledge's.
        """
        table, missing, unexpected = read_task_table(state_dict, self.use_bias)
        if self._resolve_task is None:
            well_formed = [key for key in state_dict if key not in set(unexpected) and key != SIGMA_KEY]
            check_keys(list(state_dict), [*well_formed, *missing, SIGMA_KEY], strict, type(self).__name__)
            self._table = table
        else:
            expected = self.state_dict()
            check_keys(list(state_dict), list(expected), strict, f"{type(self).__name__} (bound to its algorithm)")
            for key, value in state_dict.items():
                if key == SIGMA_KEY or key.endswith(".index") or key not in expected:
                    continue  # the index is the task's position in the stream the policy was saved with
                if not np.array_equal(th.as_tensor(value).detach().cpu().numpy().astype(np.float64),
                                      expected[key].numpy().astype(np.float64)):
                    raise ValueError(
                        f"{key!r} differs from this model's: the policy of an algorithm acts with the knowledge's "
                        "Θ_t and holds no weights of its own. To change them, set the knowledge: "
                        "model.set_parameters(params) with params from get_parameters()."
                    )
        if SIGMA_KEY in state_dict:
            self.current_sigma = float(state_dict[SIGMA_KEY])
        return IncompatibleKeys(missing, unexpected)
