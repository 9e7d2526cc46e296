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
from typing import Any

import torch as th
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
#: Attributes a saved model holds that a model built with ``_init_setup_model=False`` and no env lacks: the spaces and
#: ``n_envs`` (set from an env), ``lr_schedule`` (set by the setup) and R0 (measured on first use).
SAVED_LATE_ATTRIBUTES = ("observation_space", "action_space", "n_envs", "lr_schedule", "_zero_policy_returns")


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


def check_declared_attributes(model: Any, data: dict[str, Any], label: str) -> None:
    """
    Refuse ``data`` entries that are not attributes of the model's class: ``load`` sets each entry as an instance
    attribute, so an entry named ``save`` or ``predict`` would shadow the method (a ``save`` that writes nothing).
    The declared attributes are those of a freshly built ``model`` and :data:`SAVED_LATE_ATTRIBUTES`.

    :raises CorruptModelFileError: Naming the entries that are not declared.
    """
    declared = set(model.__dict__).union(SAVED_LATE_ATTRIBUTES)
    unknown = sorted(key for key in data if key not in declared)
    if unknown:
        shadowed = [key for key in unknown if hasattr(type(model), key)]
        detail = f"its data has entries {unknown} that are not attributes of {type(model).__name__}"
        if shadowed:
            detail += f" ({shadowed} would replace the class's own methods or properties)"
        raise CorruptModelFileError(label, detail)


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
        data[key] = _convert_space(data[key])
    if env is not None:
        env = cls._wrap_env(env, data.get("verbose", 0))  # type: ignore[attr-defined]
        check_for_correct_spaces(env, data["observation_space"], data["action_space"])
        if force_reset:
            data["_last_obs"] = None
        data["n_envs"] = env.num_envs
    convert_release_01_settings(data)
    model = cls(policy=data["policy_class"], env=env, device=device, _init_setup_model=False)
    # What save never writes (the env, the logger, a round's pending saves, ...) is rebuilt, never read from a file.
    excluded = set(model._excluded_save_params())
    data = {key: value for key, value in data.items() if key not in excluded}
    check_declared_attributes(model, data, _label(path))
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
