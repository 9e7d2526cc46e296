"""Saving and loading the lifelong learners as data: no pickled object in the file, nothing run at load.

SB3's ``save`` stores every attribute it cannot write as JSON as a cloudpickle (``":serialized:"``) in the zip's
``data`` entry, and its ``load`` unpickles them: a model file can run code. Here every saved attribute is JSON, a
numpy array, an RNG state, a space or a schedule by value (:mod:`sb3_xdomain.common.serialization`), and the
tensors are read with ``torch.load(weights_only=True)``. :func:`load_model` refuses a file whose data holds a
pickled entry (files of release 0.1, or of another SB3 algorithm) unless the caller passes
``allow_pickle_code_execution=True``; such a file, loaded once that way and saved again, is converted (the flat
settings of 0.1 sorted into ``knowledge_base_kwargs`` and ``base_learner_kwargs``, :func:`convert_release_01_settings`).

The loaded model is checked like a new one (every setting, then the knowledge against its statistics): an edited
or damaged file raises a ``ValueError`` that says what is wrong, never SB3's ``KeyError: 'policy.optimizer'``.
"""

from __future__ import annotations

import io
import pathlib
import zipfile
from collections import deque
from collections.abc import Callable
from typing import Any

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
from sb3_xdomain.common.serialization import (
    MAX_DATA_BYTES,
    CorruptModelFileError,
    UnsafeModelFileError,
    parse_json,
    read_bounded,
    read_model_zip,
    write_model_zip,
)
from sb3_xdomain.learners import BASE_LEARNERS

#: Marks a zip written by this package, so that ``load`` can tell a foreign file apart (bump on format changes).
SAVE_FORMAT_VERSION = 2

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

def save_model(model: Any, path: Path, exclude: Any = None, include: Any = None) -> None:
    """
    Write ``model`` as SB3's zip layout with a pickle-free ``data`` entry, atomically (a temporary file beside the
    destination, then ``os.replace``; stale temporaries of interrupted saves are removed).

    :raises SerializationError: For an attribute that cannot be saved as data (a lambda as ``sigma``, say), naming
        it; nothing is written.
    """
    data = model.__dict__.copy()
    excluded = set(exclude or []).union(model._excluded_save_params())
    if include is not None:
        excluded = excluded.difference(include)
    state_dicts_names, torch_variable_names = model._get_torch_save_params()
    excluded.update(name.split(".")[0] for name in state_dicts_names + torch_variable_names)
    for name in excluded:
        data.pop(name, None)
    if isinstance(path, str | pathlib.Path) and pathlib.Path(path).suffix == "":
        path = pathlib.Path(str(path) + ".zip")
    write_model_zip(path, data, model.get_parameters(), None, classes=model.policy_aliases)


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


def load_model(
    cls: type,
    path: Path,
    env: GymEnv | None = None,
    device: th.device | str = "auto",
    custom_objects: dict[str, Any] | None = None,
    force_reset: bool = True,
    allow_pickle_code_execution: bool = False,
    **kwargs: Any,
) -> Any:
    """
    A model of ``cls`` from a file of :func:`save_model`, given its stream (``env``) or none (to predict).

    :raises FileNotFoundError: For a missing file.
    :raises ValueError: For a file that is not such a model, is truncated or corrupt, holds pickled objects
        (without the opt-in), or whose settings or knowledge fail the checks.
    """
    try:
        data, params, _ = read_model_zip(path, device="cpu", custom_objects=custom_objects,
                                         classes=cls.policy_aliases,  # type: ignore[attr-defined]
                                         allow_pickle_code_execution=allow_pickle_code_execution)
    except UnsafeModelFileError as error:
        _check_kind(cls, _plain_data(path), path)  # a foreign file is named as such first
        raise error
    _check_kind(cls, data, path)
    if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
        raise ValueError(f"policy_kwargs={kwargs['policy_kwargs']} differs from the saved {data.get('policy_kwargs')}.")
    for key in ("observation_space", "action_space"):
        if key not in data:
            raise ValueError(f"{path!r} lacks the model's {key}: the file is truncated or corrupt.")
    convert_release_01_settings(data)
    # What the model is built from, checked before it is (the rest once the model says what it never reads).
    check_saved_attributes(cls, {key: data[key] for key in SAVED_ATTRIBUTES if key in data}, _label(path))
    for key in ("observation_space", "action_space"):
        data[key] = _convert_space(data[key])
    if env is not None:
        env = cls._wrap_env(env, data.get("verbose", 0))  # type: ignore[attr-defined]
        check_for_correct_spaces(env, data["observation_space"], data["action_space"])
        if force_reset:
            data["_last_obs"] = None
        data["n_envs"] = env.num_envs
    model = cls(policy=data["policy_class"], env=env, device=device, _init_setup_model=False)
    # What save never writes (the env, the logger, a round's pending saves, ...) is rebuilt, never read from a file.
    excluded = set(model._excluded_save_params())
    check_saved_attributes(cls, data, _label(path), ignored=excluded)
    data = {key: value for key, value in data.items() if key not in excluded}
    unknown = sorted(set(kwargs) - set(SAVED_ATTRIBUTES))
    if unknown:  # what load sets from its keyword arguments, as SB3 does: attributes of the file only
        raise ValueError(f"load() got {unknown}, which are not saved attributes of {cls.__name__} (sb3_xdomain."
                         "cdpgella.persistence.SAVED_ATTRIBUTES lists those it may set).")
    model.__dict__.update(data)
    model.__dict__.update(kwargs)
    try:
        check_settings(model)
        model._setup_model()
        model.set_parameters(params, exact_match=True, device=get_device(device))
    except (ValueError, KeyError, TypeError, RecursionError) as error:  # RecursionError: a state nested too deep
        raise ValueError(
            f"{path!r} holds a {cls.__name__} whose settings or knowledge fail the checks: {error}"
        ) from error
    return model
