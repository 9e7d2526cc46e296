"""Base learners: one policy-improvement step on a batch of a task's trajectories, giving α_t and Γ_t (paper §5.2).

A learner is looked up by name in :data:`BASE_LEARNERS` (the algorithm's ``base_learner`` argument); a user's own
learner, a subclass of :class:`BaseLearner`, joins the registry with :func:`register_base_learner`. The learners
are compared in ``docs/base_learners.md``.
"""

from __future__ import annotations

from typing import Any

from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import HESSIAN_WEIGHTINGS, BaseLearner, PolicyGradientResult
from sb3_xdomain.learners.gradient import ENAC, Reinforce
from sb3_xdomain.learners.model_based import ModelBasedLearner
from sb3_xdomain.learners.natural_gradient import TrustRegionNAC, sampling_sigma
from sb3_xdomain.learners.random_search import (
    PerturbedTrajectories,
    RandomSearchLearner,
    accumulate_squares,
    check_state_moments,
    root_mean_squares,
)

#: Learner name (the algorithm's ``base_learner``) → class.
BASE_LEARNERS: dict[str, type[BaseLearner]] = {
    "enac": ENAC,
    "reinforce": Reinforce,
    "trnac": TrustRegionNAC,
    "ars": RandomSearchLearner,
    "model": ModelBasedLearner,
}


def register_base_learner(name: str, learner_class: type[BaseLearner]) -> None:
    """
    Make a learner available as ``base_learner=name``.

    :param name: The name to register (must not be taken).
    :param learner_class: A subclass of :class:`BaseLearner`.
    :raises ValueError: If the name is taken or the class is not a :class:`BaseLearner`.
    """
    if not (isinstance(learner_class, type) and issubclass(learner_class, BaseLearner)):
        raise ValueError(f"A base learner must be a subclass of BaseLearner, not {learner_class!r}.")
    if name in BASE_LEARNERS and BASE_LEARNERS[name] is not learner_class:
        raise ValueError(f"The base learner name {name!r} is taken by {BASE_LEARNERS[name].__name__}.")
    BASE_LEARNERS[name] = learner_class


def make_base_learner(name: str, **kwargs: Any) -> BaseLearner:
    """
    The registered learner ``name`` built with ``kwargs``.

    :param name: A key of :data:`BASE_LEARNERS`.
    :param kwargs: The learner's constructor arguments.
    :raises ValueError: For an unknown name or an argument the learner does not take.
    """
    if name not in BASE_LEARNERS:
        raise ValueError(f"base_learner must be one of {sorted(BASE_LEARNERS)}, not {name!r}.")
    try:
        learner = BASE_LEARNERS[name](**kwargs)
        learner._check_params()  # settings are checked when the learner is made, not in its first round
    except (TypeError, ValueError) as error:
        raise ValueError(f"Invalid base_learner_kwargs for {name!r}: {error}.") from error
    return learner


__all__ = [
    "BASE_LEARNERS",
    "ENAC",
    "HESSIAN_WEIGHTINGS",
    "BaseLearner",
    "ModelBasedLearner",
    "PerturbedTrajectories",
    "PolicyGradientResult",
    "RandomSearchLearner",
    "Reinforce",
    "Trajectories",
    "TrustRegionNAC",
    "accumulate_squares",
    "check_state_moments",
    "make_base_learner",
    "register_base_learner",
    "root_mean_squares",
    "sampling_sigma",
]
