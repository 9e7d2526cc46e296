"""The hyperparameter search space, one for rl-zoo3's ``-optimize`` and for ``sb3_xdomain.experiments.tune``.

A space is a tuple of :class:`Dimension`; :func:`suggest` draws a point from an Optuna trial (or holds some
dimensions fixed) and returns flat hyperparameters, which :func:`~sb3_xdomain.cdpgella.hyperparameters.
split_hyperparameters` turns into constructor arguments. The option lists come from the code they choose between
(:data:`~sb3_xdomain.learners.HESSIAN_WEIGHTINGS`, :data:`~sb3_xdomain.knowledge.UPDATE_RULES`, …).

- :func:`learner_dimensions`: the base learner's step, its own settings (ARS's ν and the fraction of directions
  kept, eNAC's step normalisation, the trust region's KL bound) and the exploration σ;
- :data:`KNOWLEDGE_DIMENSIONS`: the knowledge base of PG-ELLA (``"pgella"``) and of the cross-domain method
  (``"cdpgella"``, which adds d and how a new domain's Ψ_g starts).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sb3_xdomain.cdpgella.hyperparameters import ROLLOUT_FROM
from sb3_xdomain.knowledge import PSI_INITS, UPDATE_RULES
from sb3_xdomain.learners import BASE_LEARNERS, HESSIAN_WEIGHTINGS


@dataclass(frozen=True)
class Dimension:
    """One searched hyperparameter: ``kind`` is Optuna's ``float``, ``int`` or ``categorical``."""

    name: str
    kind: str
    low: float = 0.0
    high: float = 0.0
    log: bool = False
    choices: tuple[Any, ...] = ()

    def suggest(self, trial: Any) -> Any:
        """The trial's value for this dimension."""
        if self.kind == "categorical":
            return trial.suggest_categorical(self.name, list(self.choices))
        if self.kind == "int":
            return trial.suggest_int(self.name, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.name, self.low, self.high, log=self.log)


_COMMON = (
    Dimension("learning_rate", "float", 1e-3, 1.0, log=True),
    Dimension("sigma", "float", 0.1, 3.0, log=True),
)
_LEARNER_OWN: dict[str, tuple[Dimension, ...]] = {
    "ars": (Dimension("noise", "float", 0.05, 1.0, log=True), Dimension("top_fraction", "categorical",
                                                                       choices=(0.25, 0.5, 1.0))),
    "enac": (Dimension("normalize_step", "categorical", choices=(False, True)),),
    "reinforce": (Dimension("normalize_step", "categorical", choices=(False, True)),),
    "trnac": (Dimension("max_kl", "float", 1e-3, 0.5, log=True),),
    "model": (Dimension("step_fraction", "float", 0.2, 1.0), Dimension("locality", "float", 0.25, 4.0, log=True)),
}
_PGELLA = (
    Dimension("n_components", "int", 1, 8),
    Dimension("mu1", "float", 1e-4, 1e-1, log=True),
    Dimension("update_rule", "categorical", choices=tuple(UPDATE_RULES)),
    Dimension("hessian_weighting", "categorical", choices=HESSIAN_WEIGHTINGS),
    Dimension("rollout_from", "categorical", choices=ROLLOUT_FROM),
)
#: The knowledge-base dimensions of each lifelong method.
KNOWLEDGE_DIMENSIONS: dict[str, tuple[Dimension, ...]] = {
    "pg": (),
    "pgella": _PGELLA,
    "cdpgella": (*_PGELLA, Dimension("latent_dim", "int", 2, 12),
                 Dimension("psi_init", "categorical", choices=PSI_INITS)),
}


def learner_dimensions(base_learner: str = "ars") -> tuple[Dimension, ...]:
    """The step, exploration σ and own settings of a registered base learner (none of its own for a user's)."""
    if base_learner not in BASE_LEARNERS:
        raise ValueError(f"base_learner must be one of {sorted(BASE_LEARNERS)}, not {base_learner!r}.")
    return (*_COMMON, *_LEARNER_OWN.get(base_learner, ()))


def space(algorithm: str, base_learner: str = "ars") -> tuple[Dimension, ...]:
    """The whole space of ``"pg"``, ``"pgella"`` or ``"cdpgella"``: its learner's and its knowledge base's."""
    if algorithm not in KNOWLEDGE_DIMENSIONS:
        raise ValueError(f"algorithm must be one of {sorted(KNOWLEDGE_DIMENSIONS)}, not {algorithm!r}.")
    return (*learner_dimensions(base_learner), *KNOWLEDGE_DIMENSIONS[algorithm])


def suggest(trial: Any, dimensions: tuple[Dimension, ...], fixed: dict[str, Any] | None = None) -> dict[str, Any]:
    """
    A point of ``dimensions``: each drawn from ``trial`` unless ``fixed`` holds its value.

    :param trial: An Optuna trial (or ``optuna.trial.FixedTrial`` to rebuild a trial's point).
    :param dimensions: The space.
    :param fixed: Values held instead of searched.
    :return: Flat hyperparameters by name.
    """
    fixed = fixed or {}
    return {dim.name: fixed[dim.name] if dim.name in fixed else dim.suggest(trial) for dim in dimensions}
