"""Saving and loading the lifelong learners as data: no pickled object in the file, nothing run at load.

SB3's ``save`` stores every attribute it cannot write as JSON as a cloudpickle (``":serialized:"``) in the zip's
``data`` entry, and its ``load`` unpickles them: a model file can run code. Here every saved attribute is JSON, a
numpy array, an RNG state, a space or a schedule by value (:mod:`~sb3_xdomain.cdpgella.persistence.serialization`),
and the tensors are read with ``torch.load(weights_only=True)``. ``load`` refuses a file whose data holds a
pickled entry (files of release 0.1, or of another SB3 algorithm) unless the caller passes
``allow_pickle_code_execution=True``; such a file, loaded once that way and saved again, is converted (the flat
settings of 0.1 sorted into ``knowledge_base_kwargs`` and ``base_learner_kwargs``, :func:`convert_release_01_settings`).

The loaded model is checked like a new one (every setting, then the knowledge against its statistics): an edited
or damaged file raises a ``ValueError`` that says what is wrong, never SB3's ``KeyError: 'policy.optimizer'``.

:class:`ModelPersistence`, mixed into :class:`~sb3_xdomain.CrossDomainPGELLA` before SB3's
``BaseAlgorithm``, holds the four methods that carry a model's state, as SB3's ``BaseAlgorithm`` holds them:
``save``, ``load``, and ``get_parameters``/``set_parameters``, which map each object to a state dict of tensors:

- ``"policy"``: the :class:`~sb3_xdomain.cdpgella.policies.LinearGaussianPolicy`'s table of every learned task's Θ_t,
  action bounds and index, and the current σ — what acts, derived from the knowledge;
- ``"knowledge"``: everything learned (L, every Ψ_g, α_t, Γ_t, s_t, the statistics, the generator state), flattened
  by :func:`~sb3_xdomain.cdpgella.persistence.state_dicts.flatten_state`.

``set_parameters`` checks as SB3 does: an unknown object name is a ``ValueError``; with ``exact_match`` a missing
object is a ``ValueError`` and a missing or unexpected key inside an object a ``RuntimeError``
(:class:`~sb3_xdomain.cdpgella.persistence.state_dicts.StateDictKeyError`). Two things differ, as the knowledge is
not a network of fixed shape: the knowledge is replaced whole (its keys are those its own ``"meta"`` entry lists: a
missing one raises even without ``exact_match``, which only lets unknown keys through), and the policy's table is
checked against the knowledge, not loaded (the knowledge is what acts). A learned task the model has no record of
(parameters of another model) gets its record — index and action bounds — from the policy's table. Either everything
is loaded or nothing changes.
"""

from __future__ import annotations

import copy
import io
import math
import pathlib
import zipfile
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.utils import check_for_correct_spaces, get_device
from stable_baselines3.common.vec_env.patch_gym import _convert_space

from sb3_xdomain.cdpgella.hyperparameters import (
    FLAT_SETTINGS_OF_RELEASE_01,
    check_settings,
    split_hyperparameters,
)
from sb3_xdomain.cdpgella.persistence.serialization import (
    MAX_DATA_BYTES,
    CorruptModelFileError,
    UnsafeModelFileError,
    parse_json,
    read_bounded,
    read_model_zip,
    write_model_zip,
)
from sb3_xdomain.cdpgella.persistence.state_dicts import META_KEY, flatten_state, unflatten_state
from sb3_xdomain.cdpgella.policies import read_task_table
from sb3_xdomain.cdpgella.task_records import new_record
from sb3_xdomain.learners import BASE_LEARNERS, check_state_moments

SelfModelPersistence = TypeVar("SelfModelPersistence", bound="ModelPersistence")

#: Marks a zip written by this package, so that ``load`` can tell a foreign file apart (bump on format changes).
SAVE_FORMAT_VERSION = 2

#: The objects of ``get_parameters`` (as SB3's ``_get_torch_save_params``).
OBJECTS = ("policy", "knowledge")

Path = str | pathlib.Path | io.BufferedIOBase
_INT = (int, np.integer)
_REAL = (int, float, np.integer, np.floating)
_NONE = (type(None),)
_SCHEDULE = (*_REAL, Callable)  # a number or a schedule (SB3's classes from a file; any callable with the opt-in)
#: Every attribute a model file may set, with the kinds its value may have: ``load`` sets these and no other (an
#: entry named ``save`` or ``predict`` would shadow the method: a ``save`` that writes nothing). An attribute added to
#: the algorithms that ``save`` should keep must be added here (tests/test_saved_attributes.py checks that the lists
#: agree). The spaces and ``n_envs`` come from an env, ``lr_schedule`` from the setup, R0 from its first use.
SAVED_ATTRIBUTES: dict[str, tuple[type, ...]] = {
    "_current_progress_remaining": _REAL, "_episode_num": _INT, "_last_episode_starts": (np.ndarray, *_NONE),
    "_last_obs": (np.ndarray, dict, *_NONE), "_last_original_obs": (np.ndarray, dict, *_NONE),
    "_last_round": (dict, *_NONE), "_n_updates": _INT, "_num_timesteps_at_start": _INT, "_own_task_spaces": (bool,),
    "_pending_basis_groups": (list,), "_pending_reencode": (list,), "_rng": (np.random.Generator, *_NONE),
    "_save_format_version": _INT, "_stats_window_size": _INT, "_stream_state": (dict, *_NONE), "_task_info": (dict,),
    "_state_moments": (dict,),
    "_total_timesteps": _INT, "_zero_policy_returns": (dict,), "action_noise": _NONE, "action_space": (spaces.Space,),
    "base_learner_kwargs": (dict,), "base_learner_name": (str,), "ep_info_buffer": (deque, *_NONE),
    "ep_success_buffer": (deque, *_NONE), "horizon": (*_INT, *_NONE), "initial_weights": (dict,),
    "knowledge_base_kwargs": (dict,), "knowledge_sharing": (str,), "learning_rate": _SCHEDULE,
    "lr_schedule": (Callable,), "n_envs": _INT, "n_trajectories": _INT, "new_task_start": (str,),
    "novel_domain_kwargs": (dict,), "novel_domain_start": (str,), "num_timesteps": _INT,
    "observation_space": (spaces.Space,), "policy_class": (type,), "policy_kwargs": (dict,), "reencode_every": _INT,
    "rollout_from": (str,), "sde_sample_freq": _INT, "seed": (*_INT, *_NONE), "sigma": _SCHEDULE,
    "start_check": (*_SCHEDULE, *_NONE), "start_time": _REAL, "tensorboard_log": (str, *_NONE),
    "update_every": _INT, "use_sde": (bool,), "verbose": _INT,
}

def _plain_data(path: Path) -> dict[str, Any]:
    """The ``data`` entry's top-level JSON, unpickled entries left as they are (to tell whose file it is)."""
    if isinstance(path, io.BufferedIOBase):
        path.seek(0)
    elif isinstance(path, str | pathlib.Path) and not pathlib.Path(path).exists():
        path = pathlib.Path(str(path) + ".zip")  # as the reading did: "run" may be "run.zip" (SB3)
    with zipfile.ZipFile(path) as archive:  # type: ignore[arg-type]
        # read_model_zip has read this entry within the same bounds before it found the pickles
        data = parse_json(read_bounded(archive, "data", _label(path), MAX_DATA_BYTES), "its 'data' entry")
    if isinstance(path, io.BufferedIOBase):
        path.seek(0)
    return data if isinstance(data, dict) else {}


def _label(path: Path) -> str:
    return str(getattr(path, "name", f"<{type(path).__name__}>")) if isinstance(path, io.IOBase) else str(path)


def _check_kind(cls: type, data: dict[str, Any], path: Path) -> None:
    if not data or data.get("_save_format_version") is None or "knowledge_sharing" not in data:
        raise ValueError(
            f"{path!r} is not a model saved by sb3-xdomain: load it with the class that saved it (e.g. "
            "stable_baselines3.PPO.load)."
        )
    expected = cls.default_knowledge_sharing  # type: ignore[attr-defined]
    if data["knowledge_sharing"] != expected and expected != "cross_domain":
        raise ValueError(
            f"{path!r} holds a model with knowledge_sharing={data['knowledge_sharing']!r}; {cls.__name__} "
            f"expects {expected!r}. Load it with CrossDomainPGELLA.load (or the class that saved it)."
        )


def convert_release_01_settings(data: dict[str, Any]) -> None:
    """
    Sort the flat settings of a file of release 0.1 (``mu1``, ``hessian_weighting``, …; ``None`` for "the class's
    default") into ``knowledge_base_kwargs`` and ``base_learner_kwargs``, as 0.2 holds them. Such a file is SB3's
    cloudpickled data, so it reaches this point only with ``allow_pickle_code_execution=True``; a file that has
    ``knowledge_base_kwargs`` is left as it is (a flat entry in it is then refused as undeclared).

    :param data: The file's ``data`` entry, changed in place.
    """
    if "knowledge_base_kwargs" in data:
        return
    flat = {name: data.pop(name) for name in FLAT_SETTINGS_OF_RELEASE_01 if name in data}
    base_learner = data.get("base_learner_name", "ars")
    nested = split_hyperparameters({name: value for name, value in flat.items() if value is not None},
                                   base_learner if base_learner in BASE_LEARNERS else "ars")
    data["knowledge_base_kwargs"] = nested.get("knowledge_base_kwargs", {})
    data["base_learner_kwargs"] = {**nested.get("base_learner_kwargs", {}), **(data.get("base_learner_kwargs") or {})}


def check_saved_attributes(cls: type, data: dict[str, Any], label: str, ignored: Any = ()) -> None:
    """
    Refuse ``data`` entries that are not in :data:`SAVED_ATTRIBUTES` (``ignored`` ones aside: runtime state that
    ``load`` drops unread), or whose value is not of a kind listed there.

    :raises CorruptModelFileError: Naming the entries and what to do.
    """
    unknown = sorted(key for key in data if key not in SAVED_ATTRIBUTES and key not in ignored)
    if unknown:
        shadowed = [key for key in unknown if hasattr(cls, key)]
        detail = (f"its data has entries {unknown} that are not attributes of {cls.__name__} that a file may set "
                  "(sb3_xdomain.cdpgella.persistence.SAVED_ATTRIBUTES lists them)")
        if shadowed:
            detail += f"; {shadowed} would replace the class's own methods or properties"
        raise CorruptModelFileError(label, detail)
    for key, value in data.items():
        kinds = SAVED_ATTRIBUTES.get(key)
        # bool is an int to isinstance: a count or a number must not be True
        if kinds is not None and (not isinstance(value, kinds) or (type(value) is bool and bool not in kinds)):
            allowed = " or ".join(getattr(kind, "__name__", str(kind)) for kind in kinds)
            raise CorruptModelFileError(label, f"its data entry {key!r} is {value!r:.80} ({type(value).__name__}), "
                                        f"where {cls.__name__} keeps {allowed}")


def _is_nested_knowledge(state: Any) -> bool:
    # Files of release 0.1 and of save format 2 hold the knowledge's nested state itself (and an empty policy).
    return isinstance(state, Mapping) and META_KEY not in state and "sharing" in state


class ModelPersistence:
    """
    ``get_parameters``/``set_parameters`` and the pickle-free ``save``/``load`` of a lifelong learner (see the module
    docstring), with the two lists SB3's ``save`` reads (``_excluded_save_params``, ``_get_torch_save_params``).
    Mixed into :class:`~sb3_xdomain.CrossDomainPGELLA`; not used on its own.
    """

    policy: Any
    knowledge: Any
    task_stream: Any
    policy_aliases: dict[str, type]
    _task_info: dict[str, dict[str, Any]]
    _pending_reencode: list[str]
    _pending_basis_groups: list[str]
    _stream_state: dict[str, Any] | None
    _stats_window_size: int

    def _excluded_save_params(self) -> list[str]:
        # What is rebuilt rather than saved: the stream (handed to load), its samplers, the base learner and σ
        # schedule (from the settings), and a round's runtime state.
        return [*super()._excluded_save_params(), "task_stream", "_samplers", "base_learner",  # type: ignore[misc]
                "sigma_schedule", "_quiet_rounds", "_last_sample", "_deferred_saves"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The knowledge (L, every Ψ_g, s_t, α_t, Γ_t, the statistics) is stored as state dicts of tensors, so that
        # get_parameters/set_parameters carry it and `torch.load(weights_only=True)` can read it back.
        return list(OBJECTS), []

    # ------------------------------------------------------------------ parameters
    def get_parameters(self) -> dict[str, dict[str, th.Tensor]]:
        """
        The parameters as SB3 gives them: per object (``"policy"``, ``"knowledge"``), a state dict of tensors
        (see the module docstring).
        """
        return {"policy": self.policy.state_dict(), "knowledge": flatten_state(self.knowledge.state_dict())}

    def set_parameters(
        self,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, Any],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """
        Load parameters from :meth:`get_parameters` or a saved model, with SB3's checks: an unknown object is a
        ``ValueError``; with ``exact_match``, so is a missing object, and a missing or unexpected key is a
        ``RuntimeError``. The knowledge is replaced whole, and the policy's table is checked against it (see the
        module docstring); on an error nothing changes.

        :param load_path_or_dict: The parameters (a dict of :meth:`get_parameters`) or a saved model's file.
        :param exact_match: Whether every object and key must be given.
        :param device: The device the file's tensors are read onto.
        :raises ValueError: For an unknown object name, a missing object (with ``exact_match``), or a state that does
            not fit the model (another ``knowledge_sharing``, inconsistent knowledge, a policy table that is not the
            knowledge's).
        :raises StateDictKeyError: For missing or (with ``exact_match``) unexpected keys.
        """
        if isinstance(load_path_or_dict, dict):
            params = load_path_or_dict
        else:
            _, params, _ = read_model_zip(load_path_or_dict, load_data=False, device=device)
        # A policy wrapped by th.compile saves its keys under "_orig_mod." (as SB3 strips it, GH#2137).
        params = {name: {key.removeprefix("_orig_mod."): value for key, value in state.items()}
                  if isinstance(state, dict) else state for name, state in params.items()}
        for name in params:
            if name not in OBJECTS:
                raise ValueError(f"Key {name} is an invalid object name: {type(self).__name__}'s parameters are "
                                 f"{list(OBJECTS)} (see get_parameters()).")
        if exact_match and set(params) != set(OBJECTS):
            raise ValueError(
                f"Names of parameters do not match agents' parameters: expected {set(OBJECTS)}, got {set(params)}. "
                "Pass both (from get_parameters()), or exact_match=False to load one."
            )
        saved = (self.knowledge.snapshot(), copy.deepcopy(self._task_info), list(self._pending_reencode),
                 list(self._pending_basis_groups), self.policy.current_sigma)
        try:
            self._load_parameters(params, exact_match)
        except BaseException:
            self.knowledge.restore(saved[0])
            self._task_info, self._pending_reencode, self._pending_basis_groups = saved[1], saved[2], saved[3]
            self.policy.current_sigma = saved[4]
            raise

    def _load_parameters(self, params: dict[str, Any], exact_match: bool) -> None:
        """The loading of :meth:`set_parameters`, once its objects are checked (it puts everything back on error)."""
        nested = False
        if "knowledge" in params:
            state = params["knowledge"]
            nested = _is_nested_knowledge(state)
            knowledge_state = state if nested else unflatten_state(state, exact_match, "the knowledge")
            self.knowledge.load_state_dict(knowledge_state, strict=exact_match)
            self._keep_learned_records()
        policy_state = params.get("policy")
        if policy_state is not None and not (nested and not policy_state):  # format 2 saved an empty policy
            self._add_missing_records(policy_state)
            self.policy.load_state_dict(policy_state, strict=exact_match)
            sigma = self.policy.current_sigma
            if not (math.isfinite(sigma) and sigma >= 0):  # what predict's noise is scaled by
                raise ValueError(f"The policy's current_sigma must be a finite number >= 0, not {sigma!r}.")

    def _keep_learned_records(self) -> None:
        # Records and pending updates of tasks the new knowledge does not hold would name tasks it cannot act on.
        knowledge = self.knowledge
        self._task_info = {name: record for name, record in self._task_info.items() if knowledge.has_task(name)}
        self._pending_reencode = [name for name in self._pending_reencode if knowledge.has_task(name)]
        self._pending_basis_groups = [group for group in self._pending_basis_groups if group in knowledge.groups]

    def _add_missing_records(self, policy_state: Mapping[str, Any]) -> None:
        """Records (index, action bounds) of learned tasks the model has none of, from the policy's table."""
        table, _, _ = read_task_table(policy_state, self.policy.use_bias)
        stream = self.task_stream
        for name, policy in table.items():
            if name in self._task_info or not self.knowledge.has_task(name):
                continue
            in_stream = stream is not None and any(task.name == name for task in stream.tasks)
            if in_stream:
                self._task_info[name] = new_record(stream.task(name))
            else:  # known by its table only: no fingerprint to check it by
                self._task_info[name] = {
                    "index": policy.index, "fingerprint": None,
                    "action_low": [float(v) for v in policy.action_low],
                    "action_high": [float(v) for v in policy.action_high],
                    "action_dtype": policy.action_dtype.str,
                }

    # ------------------------------------------------------------------ files
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """
        Save everything (L, every Ψ_g, s_t, α_t, Γ_t, the statistics, the stream's position, the random state) as
        data, in SB3's zip layout: the file holds no pickled object (see the module docstring). It is written beside
        its destination and moved into place (``os.replace``) only once complete, so a save that fails half-way
        leaves a previous file whole (stale temporaries of interrupted saves are removed).

        Called during a round of :meth:`learn` (by SB3's ``CheckpointCallback`` or ``EvalCallback`` in ``on_step``,
        before the round's L/Ψ update), it writes the file once the round is complete: a file always holds a state
        between rounds, from which a resumed run continues exactly as the uninterrupted one. (A checkpoint's name
        counts the steps at the call; the file holds the round's end.)

        :param path: The file (``.zip`` is added to a name without a suffix) or a binary buffer.
        :param exclude: Attributes not to save, beyond those never saved.
        :param include: Attributes to save although they are excluded by default.
        :raises SerializationError: For a setting that cannot be saved as data (e.g. ``sigma`` given as a lambda:
            use a float or an SB3 schedule), naming it; nothing is written.
        """
        deferred = getattr(self, "_deferred_saves", None)
        if deferred is not None:
            deferred.append((path, exclude, include))
            return
        self._stream_state = None if self.task_stream is None else self.task_stream.get_state()
        data = self.__dict__.copy()
        excluded = set(exclude or []).union(self._excluded_save_params())
        if include is not None:
            excluded = excluded.difference(include)
        state_dicts_names, torch_variable_names = self._get_torch_save_params()
        excluded.update(name.split(".")[0] for name in state_dicts_names + torch_variable_names)
        for name in excluded:
            data.pop(name, None)
        if isinstance(path, str | pathlib.Path) and pathlib.Path(path).suffix == "":
            path = pathlib.Path(str(path) + ".zip")
        write_model_zip(path, data, self.get_parameters(), None, classes=self.policy_aliases)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfModelPersistence],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        allow_pickle_code_execution: bool = False,
        **kwargs: Any,
    ) -> SelfModelPersistence:
        """
        Load a model saved by :meth:`save`. Given the same stream (its tasks in any order), the model continues
        where it stopped (the stream's position and every random state are restored). Given none, it can predict.

        Safe by default: nothing in the file is unpickled or run, and the model is checked like a new one.

        :param path: The file (``"run"`` may name ``"run.zip"``, as with SB3) or a binary buffer.
        :param env: The task stream (or single env) to go on learning from; ``None`` to predict only.
        :param device: Torch device.
        :param custom_objects: Replacements for entries of the file's data, as SB3's ``load`` takes them.
        :param print_system_info: Unused (the file stores no system info); kept for SB3's signature.
        :param force_reset: Whether to reset the env at the next ``learn`` (SB3's ``_last_obs = None``).
        :param allow_pickle_code_execution: Also accept a file whose data holds pickled Python objects (a model of
            release 0.1): **unpickling runs code from the file**, so pass it only for a file you trust. Save the
            loaded model again to convert it.
        :param kwargs: Saved attributes to set instead of the file's.
        :raises FileNotFoundError: If the file is missing.
        :raises ValueError: If the file is truncated or corrupt, not a model of this package, holds pickled objects
            (without ``allow_pickle_code_execution``), or fails the checks (each error says which).
        """
        data, params = cls._read_saved(path, custom_objects, allow_pickle_code_execution, kwargs)
        if env is not None:
            env = cls._wrap_env(env, data.get("verbose", 0))  # type: ignore[attr-defined]
            check_for_correct_spaces(env, data["observation_space"], data["action_space"])
            if force_reset:
                data["_last_obs"] = None
            data["n_envs"] = env.num_envs
        model = cls(policy=data["policy_class"], env=env, device=device, _init_setup_model=False)  # type: ignore[call-arg]
        model._restore_saved(data, params, path, device, kwargs)
        return model

    @classmethod
    def _read_saved(cls, path: Path, custom_objects: dict[str, Any] | None, allow_pickle_code_execution: bool,
                    kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """The file's data (release 0.1's settings converted, what the model is built from checked) and tensors."""
        try:
            data, params, _ = read_model_zip(path, device="cpu", custom_objects=custom_objects,
                                             classes=cls.policy_aliases,
                                             allow_pickle_code_execution=allow_pickle_code_execution)
        except UnsafeModelFileError as error:
            _check_kind(cls, _plain_data(path), path)  # a foreign file is named as such first
            raise error
        _check_kind(cls, data, path)
        if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
            raise ValueError(
                f"policy_kwargs={kwargs['policy_kwargs']} differs from the saved {data.get('policy_kwargs')}.")
        for key in ("observation_space", "action_space"):
            if key not in data:
                raise ValueError(f"{path!r} lacks the model's {key}: the file is truncated or corrupt.")
        convert_release_01_settings(data)
        # What the model is built from, checked before it is (the rest once the model says what it never reads).
        check_saved_attributes(cls, {key: data[key] for key in SAVED_ATTRIBUTES if key in data}, _label(path))
        for key in ("observation_space", "action_space"):
            data[key] = _convert_space(data[key])
        return data, params

    def _restore_saved(self, data: dict[str, Any], params: dict[str, Any], path: Path, device: th.device | str,
                       kwargs: dict[str, Any]) -> None:
        """
        Set a model built with ``_init_setup_model=False`` from a file's data and tensors, as SB3's ``load`` does:
        ``__dict__``, the setup, then :meth:`set_parameters`; checked like a new model.

        :raises ValueError: For data that are not attributes a file may set, or settings or knowledge that fail the
            checks.
        """
        cls = type(self)
        # What save never writes (the env, the logger, a round's pending saves, ...) is rebuilt, never read from a file.
        excluded = set(self._excluded_save_params())
        check_saved_attributes(cls, data, _label(path), ignored=excluded)
        data = {key: value for key, value in data.items() if key not in excluded}
        unknown = sorted(set(kwargs) - set(SAVED_ATTRIBUTES))
        if unknown:  # what load sets from its keyword arguments, as SB3 does: attributes of the file only
            raise ValueError(f"load() got {unknown}, which are not saved attributes of {cls.__name__} (sb3_xdomain."
                             "cdpgella.persistence.SAVED_ATTRIBUTES lists those it may set).")
        self.__dict__.update(data)
        self.__dict__.update(kwargs)
        try:
            check_settings(self, self._stats_window_size)
            check_state_moments(self._state_moments)
            self._setup_model()  # type: ignore[attr-defined]
            self.set_parameters(params, exact_match=True, device=get_device(device))
        except (ValueError, KeyError, TypeError, RecursionError) as error:  # RecursionError: a state nested too deep
            raise ValueError(
                f"{path!r} holds a {cls.__name__} whose settings or knowledge fail the checks: {error}"
            ) from error
