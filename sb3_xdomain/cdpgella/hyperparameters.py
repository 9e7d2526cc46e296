"""The algorithm's settings in one place: their allowed values, the flat names of earlier releases, the checks.

The constructor of :class:`~sb3_xdomain.CrossDomainPGELLA` takes the lifelong loop's own settings; the knowledge
base's (``mu1``, ``update_rule``, ``damping``, …) go in ``knowledge_base_kwargs`` and the base learner's
(``gamma``, ``hessian_weighting``, ARS's ``noise``, …) in ``base_learner_kwargs``, as SB3 passes ``policy_kwargs``.
Configuration files that list every hyperparameter flat (``hyperparams/reproduce.yml``, the Optuna spaces) are
turned into constructor arguments by :func:`split_hyperparameters`, which reads the names from the two classes'
signatures, so no table of names is typed out twice.
"""

from __future__ import annotations

import math
import numbers
import warnings
from typing import Any

from sb3_xdomain.common.signatures import constructor_arguments
from sb3_xdomain.knowledge import SHARING_MODES, KnowledgeBase
from sb3_xdomain.knowledge.base import PARAM_NAMES
from sb3_xdomain.learners import BASE_LEARNERS

#: Exploration parameters of a revisited task: its transferred θ_t, or its previous α_t (PG-ELLA's habit).
ROLLOUT_FROM = ("theta", "alpha")
#: Where a task met for the first time starts exploring: its group's prior, or θ = 0 (standard PG, the paper).
NEW_TASK_STARTS = ("prior", "zero")
#: What the algorithm gives every base learner unless ``base_learner_kwargs`` says otherwise: Γ_t as the Fisher
#: information (w(τ) = 1: reward-free, so no domain outweighs another by its cost scale; docs/design.md §1) and a
#: normalised gradient step (one η for every domain). Measured best on held-apart suite seeds (docs/base_learners.md).
DEFAULT_BASE_LEARNER_KWARGS: dict[str, Any] = {"hessian_weighting": "fisher", "normalize_step": True}
#: The constructor arguments of release 0.1 that now live in ``knowledge_base_kwargs`` or ``base_learner_kwargs``.
FLAT_SETTINGS_OF_RELEASE_01 = ("n_components", "latent_dim", "mu1", "mu2", "mu3", "update_rule", "learning_rate_L",
                               "learning_rate_psi", "n_gradient_steps", "damping", "psi_init", "gamma",
                               "hessian_weighting", "hessian_ridge", "normalize_step")
#: Knowledge-base settings the algorithm sets itself (from ``knowledge_sharing``, ``new_task_start`` and ``seed``).
DERIVED_KNOWLEDGE_BASE_SETTINGS = ("fixed_projection", "seed", "code_prior")


def knowledge_base_settings() -> tuple[str, ...]:
    """The :class:`~sb3_xdomain.knowledge.KnowledgeBase` parameters a user may set in ``knowledge_base_kwargs``."""
    return tuple(name for name in PARAM_NAMES if name not in DERIVED_KNOWLEDGE_BASE_SETTINGS)


def base_learner_settings(base_learner: str) -> tuple[str, ...]:
    """The constructor parameters of a registered base learner (``learning_rate`` comes from the algorithm)."""
    if base_learner not in BASE_LEARNERS:
        raise ValueError(f"base_learner must be one of {sorted(BASE_LEARNERS)}, not {base_learner!r}.")
    return tuple(name for name in constructor_arguments(BASE_LEARNERS[base_learner]) if name != "learning_rate")


def split_hyperparameters(flat: dict[str, Any], base_learner: str = "ars") -> dict[str, Any]:
    """
    Constructor arguments from a flat dict of hyperparameters (a configuration file's section): the knowledge base's
    names go into ``knowledge_base_kwargs``, the base learner's into ``base_learner_kwargs``, the rest stay.

    :param flat: Hyperparameters by name (may already hold ``knowledge_base_kwargs``/``base_learner_kwargs``).
    :param base_learner: The learner used when ``flat`` names none.
    :return: Keyword arguments of :class:`~sb3_xdomain.CrossDomainPGELLA`.
    """
    kwargs = dict(flat)
    learner = kwargs.get("base_learner", base_learner)
    knowledge = dict(kwargs.pop("knowledge_base_kwargs", None) or {})
    learner_kwargs = dict(kwargs.pop("base_learner_kwargs", None) or {})
    for name in knowledge_base_settings():
        if name in kwargs:
            knowledge.setdefault(name, kwargs.pop(name))
    for name in base_learner_settings(learner):
        if name in kwargs:
            learner_kwargs.setdefault(name, kwargs.pop(name))
    if knowledge:
        kwargs["knowledge_base_kwargs"] = knowledge
    if learner_kwargs:
        kwargs["base_learner_kwargs"] = learner_kwargs
    return kwargs


def take_deprecated_flat_names(
    deprecated: dict[str, Any], base_learner: str, knowledge: dict[str, Any], learner: dict[str, Any]
) -> None:
    """
    Move the flat knowledge-base and learner arguments of release 0.1 (``mu1=…``, ``hessian_weighting=…``) into
    the two dicts, with a ``DeprecationWarning``; raise a ``TypeError`` for a name the algorithm does not know.
    """
    if not deprecated:
        return
    moved = split_hyperparameters({**deprecated, "base_learner": base_learner})
    moved.pop("base_learner")
    unknown = set(moved) - {"knowledge_base_kwargs", "base_learner_kwargs"}
    if unknown:
        knowledge_names = ", ".join(knowledge_base_settings())
        learner_names = ", ".join(base_learner_settings(base_learner))
        raise TypeError(
            f"Unknown argument(s) {sorted(unknown)}. The knowledge base's settings ({knowledge_names}) go in "
            f"knowledge_base_kwargs, the base learner's ({learner_names}) in base_learner_kwargs."
        )
    for target, key in ((knowledge, "knowledge_base_kwargs"), (learner, "base_learner_kwargs")):
        for name, value in moved.get(key, {}).items():
            target.setdefault(name, value)
    warnings.warn(
        f"Passing {sorted(deprecated)} directly is deprecated: put them in knowledge_base_kwargs / "
        "base_learner_kwargs (the flat names are removed in the next release).",
        DeprecationWarning,
        stacklevel=3,
    )


def _check_choice(name: str, value: Any, allowed: tuple[Any, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {allowed}, not {value!r}.")


def check_integer(name: str, value: Any, minimum: int) -> int:
    """``value`` as an int, if it is a whole number ``>= minimum`` (not a bool, not 10.7)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, not {value!r}.")
    return int(value)


def check_positive(name: str, value: Any, allow_zero: bool = False) -> None:
    """Raise unless ``value`` (a number, or a schedule's value at the start) is finite and positive."""
    start = value(1.0) if callable(value) else value
    ok = isinstance(start, numbers.Real) and not isinstance(start, bool) and math.isfinite(start)
    if not ok or start < 0 or (start == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound} (or a schedule of such), not {value!r}.")


def check_settings(model: Any) -> None:
    """
    Check every setting of an algorithm object at construction and at load, before anything is learned; each
    error names the argument, its value and what is allowed.
    """
    _check_choice("base_learner", model.base_learner_name, tuple(sorted(BASE_LEARNERS)))
    _check_choice("rollout_from", model.rollout_from, ROLLOUT_FROM)
    _check_choice("new_task_start", model.new_task_start, NEW_TASK_STARTS)
    _check_choice("knowledge_sharing", model.knowledge_sharing, SHARING_MODES)
    model.n_trajectories = check_integer("n_trajectories", model.n_trajectories, 2)
    if model.horizon is not None:
        model.horizon = check_integer("horizon", model.horizon, 1)
    model.update_every = check_integer("update_every", model.update_every, 1)
    model.reencode_every = check_integer("reencode_every", model.reencode_every, 1)
    check_positive("learning_rate", model.learning_rate)
    if not callable(model.sigma) and not isinstance(model.sigma, numbers.Real):
        raise ValueError(f"sigma must be one number (or a schedule), not {model.sigma!r}.")
    check_positive("sigma", model.sigma, allow_zero=True)
    unknown = set(model.knowledge_base_kwargs) - set(knowledge_base_settings())
    if unknown:
        raise ValueError(
            f"knowledge_base_kwargs has unknown key(s) {sorted(unknown)}; allowed: {list(knowledge_base_settings())}."
        )
    # The knowledge base checks its own parameters; build a throwaway one so that they fail now, not in a round.
    KnowledgeBase(**model.knowledge_base_kwargs).set_params()
