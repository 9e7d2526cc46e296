"""
The hyperparameter entries of rl-zoo3's yml files (``hyperparams/<algo>.yml``, ``-conf``) for this package's
algorithms: :func:`check_hyperparams` checks one before rl-zoo3 reads it (and turns the strings rl-zoo3 would
``eval`` into data, :func:`literal_data`), and :func:`best_hyperparameters` writes a study's best trial as one.
"""

from __future__ import annotations

import ast
import difflib
from typing import Any

import yaml

from sb3_xdomain.cdpgella.hyperparameters import base_learner_settings, knowledge_base_settings
from sb3_xdomain.common.signatures import constructor_arguments
from sb3_xdomain.learners import BASE_LEARNERS
from sb3_xdomain.zoo.algorithms import ZOO_ALGOS, ZooCrossDomainPGELLA, convert_xdomain_params

#: What rl-zoo3 passes to eval() when it is a string (policy_kwargs: ``dict(use_bias=True)``, as its yml files write).
EVALUATED_KEYS = ("policy_kwargs", "monitor_kwargs")


class ZooConfigError(ValueError):
    """A hyperparameter file or a command line that the zoo cannot run (reported without a traceback)."""


# ---------------------------------------------------------------------------------------------------- hyperparameters
# Keys of a hyperparameter entry that rl-zoo3 reads itself (they are not constructor arguments).
ZOO_KEYS = ("n_timesteps", "env_kwargs", "callback", "n_envs", "monitor_kwargs")
# Keys rl-zoo3 understands but that would have no effect on what these algorithms learn: they sample every task's
# own environment, not the stream's Gymnasium view, which these keys would wrap.
UNSUPPORTED_KEYS = {
    "normalize": "VecNormalize would only change the evaluation env",
    "frame_stack": "frame stacking would only change the evaluation env",
    "env_wrapper": "wrappers of the stream would only change the evaluation env; wrap the tasks instead",
    "vec_env_wrapper": "wrappers of the stream would only change the evaluation env; wrap the tasks instead",
    "noise_type": "action noise is for off-policy algorithms; the exploration noise is `sigma`",
    "noise_std": "action noise is for off-policy algorithms; the exploration noise is `sigma`",
}
# Constructor arguments that rl-zoo3 passes itself, from its command line.
ZOO_SUPPLIED = {"env": "--env", "seed": "--seed", "verbose": "--verbose", "device": "--device",
                "tensorboard_log": "-tb/--tensorboard-log"}


def nested_place(name: str, base_learner: str = "ars") -> str | None:
    """
    Where a flat hyperparameter name goes in a constructor call: ``"knowledge_base_kwargs"`` for a setting of the
    knowledge base, ``"base_learner_kwargs"`` for one of the base learner (``base_learner``'s, else any registered
    learner's), ``None`` for any other name (:func:`~sb3_xdomain.cdpgella.hyperparameters.split_hyperparameters`
    sorts the names the same way).

    :param name: The flat name (``"n_components"``, ``"noise"``).
    :param base_learner: The entry's base learner.
    :return: The name of the nested dict, or ``None``.
    """
    if name in knowledge_base_settings():
        return "knowledge_base_kwargs"
    learners = [base_learner, *BASE_LEARNERS] if base_learner in BASE_LEARNERS else list(BASE_LEARNERS)
    if any(name in base_learner_settings(learner) for learner in learners):
        return "base_learner_kwargs"
    return None


def _yaml_value(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True).strip().removesuffix("...").strip()


def _public_name(algorithm: type) -> str:
    # The package's class that a zoo class wraps (ZooPGELLA -> PGELLA).
    return next(klass.__name__ for klass in algorithm.__mro__ if klass.__module__ != ZooCrossDomainPGELLA.__module__)


def literal_data(text: str) -> Any:
    """
    What a string that rl-zoo3 would ``eval`` means as data only: a Python literal or ``dict(key=literal, ...)``.

    :raises ValueError: For anything else (a name, a call, an attribute: code that ``eval`` would run).
    """
    try:
        tree = ast.parse(text, mode="eval").body
        call = isinstance(tree, ast.Call) and isinstance(tree.func, ast.Name) and tree.func.id == "dict"
        if call and (tree.args or any(keyword.arg is None for keyword in tree.keywords)):
            raise ValueError("dict() takes only key=literal arguments here")
        if call:
            return {keyword.arg: ast.literal_eval(keyword.value) for keyword in tree.keywords}
        return ast.literal_eval(tree)
    except (SyntaxError, ValueError, TypeError, MemoryError, RecursionError) as error:
        raise ValueError(f"{text!r} is not a literal or dict(key=literal, ...): {error}") from error


def check_hyperparams(algo: str, hyperparams: dict[str, Any], source: str = "the hyperparameters") -> None:
    """
    Check a hyperparameter entry of one of this package's algorithms before rl-zoo3 uses it.

    :param algo: The rl-zoo3 name of the algorithm (``"cdpgella"``, ``"pgella"`` or ``"pg"``).
    :param hyperparams: The entry (yaml values merged with ``--hyperparams``).
    :param source: Where it comes from, for the message.
    :raises ZooConfigError: For a key that is not a constructor argument nor one rl-zoo3 reads, a key rl-zoo3
        sets itself, a key without effect on these algorithms, ``n_envs`` other than 1, or a string of
        :data:`EVALUATED_KEYS` that is not literal data (rl-zoo3 would ``eval`` it); a literal one is replaced, in
        ``hyperparams``, by the data it stands for, so that rl-zoo3 has nothing left to ``eval``.
    """
    for key in EVALUATED_KEYS:
        if isinstance(hyperparams.get(key), str):
            try:
                value = literal_data(hyperparams[key])
            except ValueError as error:
                raise ZooConfigError(f"{key} in {source}: {error}. rl-zoo3 would run it as Python code; write it as "
                                     "YAML data (a mapping) instead.") from error
            if not isinstance(value, dict):
                raise ZooConfigError(f"{key} in {source} must be a mapping, not {value!r}.")
            hyperparams[key] = value
    algorithm = ZOO_ALGOS[algo]
    arguments = [name for name in constructor_arguments(algorithm) if name not in ZOO_SUPPLIED]
    valid = [*arguments, *ZOO_KEYS]
    for key in hyperparams:
        if key in valid:
            continue
        if key in ZOO_SUPPLIED:
            problem = f"is set by rl-zoo3 from its {ZOO_SUPPLIED[key]} flag: remove it from the hyperparameters."
        elif key in UNSUPPORTED_KEYS:
            problem = f"is not supported by {algo}: {UNSUPPORTED_KEYS[key]}."
        elif nested_place(key, hyperparams.get("base_learner", "ars")) is not None:
            place = nested_place(key, hyperparams.get("base_learner", "ars"))
            problem = (f"belongs in {place}, not at the top level: write `{place}: {{{key}: "
                       f"{_yaml_value(hyperparams[key])}}}`.")
        else:
            close = difflib.get_close_matches(key, valid, n=1)
            hint = f" Did you mean {close[0]!r}?" if close else ""
            problem = f"is not a constructor argument of {_public_name(algorithm)}.{hint}"
        raise ZooConfigError(
            f"Hyperparameter {key!r} in {source} {problem} Valid keys for {algo}: the constructor arguments "
            f"{', '.join(arguments)}; and, read by rl-zoo3, {', '.join(ZOO_KEYS)}."
        )
    if int(hyperparams.get("n_envs", 1)) != 1:
        raise ZooConfigError(
            f"n_envs={hyperparams['n_envs']} in {source}: {algo} samples its own trajectories from every task "
            "(n_trajectories per round) and takes one task stream; set n_envs to 1 or leave it out."
        )


# ---------------------------------------------------------------------------------------------------- the best trial
def _plain(value: Any) -> Any:
    # Plain YAML data of a yml entry or a trial's parameter (an OrderedDict, a tuple, a numpy scalar).
    if isinstance(value, dict):
        return {str(key): _plain(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(item) for item in value]
    return value.item() if hasattr(value, "item") and not isinstance(value, str | bytes) else value


def best_hyperparameters(algo: str, entry: dict[str, Any], params: dict[str, Any]) -> dict[str, Any]:
    """
    A hyperparameter entry with a trial's parameters, as ``train --conf-file`` reads it: ``entry``'s keys, those of
    the trial replacing them as rl-zoo3's objective does (``kwargs.update(sampled)``), the flat names of the trial
    sorted into ``knowledge_base_kwargs`` and ``base_learner_kwargs``
    (:func:`~sb3_xdomain.zoo.algorithms.convert_xdomain_params`).

    :param algo: The rl-zoo3 name of the algorithm.
    :param entry: The yml's entry for the env id (``n_timesteps``, ``env_kwargs``, ``policy``, ...).
    :param params: The trial's parameters under their flat names (``optuna.Trial.params``).
    :return: The entry, plain YAML data, checked by :func:`check_hyperparams`.
    """
    best = _plain({**entry, **convert_xdomain_params(params)})
    check_hyperparams(algo, best, "the best trial's hyperparameters")
    return best
