"""
The algorithms of sb3-xdomain as rl-zoo3 runs them (``--algo cdpgella|pgella|pg``), their Optuna samplers and
converter, and :func:`register_algorithms`, which adds them to rl-zoo3's tables; :mod:`sb3_xdomain.zoo.cli` hands
them to rl-zoo3's ``train`` and ``enjoy``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
from typing import Any, ClassVar

import optuna
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, CheckpointCallback, EvalCallback
from stable_baselines3.common.type_aliases import MaybeCallback

from sb3_xdomain.cdpgella.cdpgella import PG, PGELLA, CrossDomainPGELLA
from sb3_xdomain.cdpgella.hyperparameters import split_hyperparameters
from sb3_xdomain.zoo.search_space import space, suggest


# ---------------------------------------------------------------------------------------------------- algorithms
def _flatten_callbacks(callbacks: Iterable[BaseCallback]) -> Iterator[BaseCallback]:
    for callback in callbacks:
        if isinstance(callback, CallbackList):
            yield from _flatten_callbacks(callback.callbacks)
        else:
            yield callback


def steps_to_calls(n_steps: int, n_trajectories: int) -> int:
    """
    A frequency in environment steps as a number of ``on_step`` calls (at least one): each call is one step of the
    round's ``n_trajectories`` trajectories, as rl-zoo3 divides a frequency by ``n_envs``.

    :param n_steps: The frequency in environment steps.
    :param n_trajectories: The trajectories of a round (SB3's ``n_envs``).
    :return: The frequency in calls.
    """
    return max(1, round(n_steps / max(n_trajectories, 1)))


class ZooCrossDomainPGELLA(CrossDomainPGELLA):
    """
    :class:`~sb3_xdomain.CrossDomainPGELLA` as rl-zoo3 runs it (``--algo cdpgella``); see :mod:`sb3_xdomain.zoo`.

    It differs from its parent in two things: rl-zoo3 gives the frequencies of ``EvalCallback``, its
    ``TrialEvalCallback`` and ``CheckpointCallback`` in environment steps for its one env, and divides them by
    ``n_envs`` itself only for its own VecEnvs; here they are divided by ``n_trajectories`` (the N trajectories of
    a round step in lockstep, as N envs) when ``learn`` starts. And ``load`` ignores the placeholders that rl-zoo3's
    ``enjoy`` passes as ``custom_objects``, and tells the env that ``enjoy`` plays which tasks the model learned
    (:attr:`played_envs`). The constructor arguments are those of the parent.
    """

    #: The envs the zoo's ``enjoy`` plays while it runs (``TaskReturnsVecEnv``): ``load`` tells them the tasks the
    #: loaded model has learned.
    played_envs: ClassVar[list[Any]] = []

    @classmethod
    def load(cls, path: Any, env: Any = None, device: Any = "auto", custom_objects: dict | None = None, **kwargs: Any):
        # enjoy's learning_rate=0.0 and lr_schedule/clip_range lambdas get SB3 past pickled schedules of old files;
        # these files hold the schedules as data, and a learning rate of 0 would fail the settings' checks at load.
        placeholder = {"learning_rate": lambda value: value == 0.0, "lr_schedule": callable, "clip_range": callable}
        custom = {key: value for key, value in (custom_objects or {}).items()
                  if not placeholder.get(key, lambda _: False)(value)}
        model = super().load(path, env=env, device=device, custom_objects=custom or None, **kwargs)
        for played in cls.played_envs:  # enjoy builds its env first, then loads the model it plays
            played.learned_tasks = list(model.tasks)
        return model

    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        combined = super()._init_callback(callback, progress_bar)
        for item in _flatten_callbacks([combined]):
            # A callback given to several learn() calls is converted once.
            if getattr(item, "_xdomain_frequency_in_rounds", False):
                continue
            if isinstance(item, EvalCallback) and item.eval_freq > 0:
                item.eval_freq = steps_to_calls(item.eval_freq, self.n_trajectories)
            elif isinstance(item, CheckpointCallback) and item.save_freq > 0:
                item.save_freq = steps_to_calls(item.save_freq, self.n_trajectories)
            item._xdomain_frequency_in_rounds = True  # type: ignore[attr-defined]
        return combined


class ZooPGELLA(ZooCrossDomainPGELLA, PGELLA):
    """:class:`~sb3_xdomain.PGELLA` as rl-zoo3 runs it (``--algo pgella``); see :class:`ZooCrossDomainPGELLA`."""


class ZooPG(ZooCrossDomainPGELLA, PG):
    """:class:`~sb3_xdomain.PG` as rl-zoo3 runs it (``--algo pg``); see :class:`ZooCrossDomainPGELLA`."""


ZOO_ALGOS: dict[str, type[CrossDomainPGELLA]] = {"cdpgella": ZooCrossDomainPGELLA, "pgella": ZooPGELLA, "pg": ZooPG}


# ---------------------------------------------------------------------------------------------------- optuna
def _sample(algorithm: str, trial: optuna.Trial) -> dict[str, Any]:
    # Constructor arguments of a point of the package's one search space (the default learner's, ARS).
    return split_hyperparameters(suggest(trial, space(algorithm)))


def sample_pg_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Sampler for PG (rl-zoo3's signature; only ``trial`` is used): the base learner's step and own settings and
    the exploration noise (:func:`sb3_xdomain.zoo.search_space.learner_dimensions`), as constructor arguments."""
    return _sample("pg", trial)


def sample_pgella_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Sampler for PG-ELLA: those of :func:`sample_pg_params` and the knowledge base's (k, μ1, the update rule, the
    weighting of Γ_t and the parameters a revisited task is explored from)."""
    return _sample("pgella", trial)


def sample_cdpgella_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """Sampler for Cross-Domain PG-ELLA: those of :func:`sample_pgella_params`, the number d of rows of the shared
    repository L and how a new domain's Ψ_g starts."""
    return _sample("cdpgella", trial)


def convert_xdomain_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """A trial's flat parameters as constructor arguments (rl-zoo3's ``--trial-id``)."""
    return split_hyperparameters(sampled_params)


ZOO_SAMPLERS: dict[str, Callable[..., dict[str, Any]]] = {
    "cdpgella": sample_cdpgella_params,
    "pgella": sample_pgella_params,
    "pg": sample_pg_params,
}


def register_algorithms() -> None:
    """
    Add ``cdpgella``, ``pgella`` and ``pg`` to rl-zoo3 (idempotent).

    rl-zoo3's modules (``train``, ``enjoy``, ``exp_manager``, ``rl_zoo3.ALGOS``, ...) all import the same dict
    objects from ``rl_zoo3.utils`` and ``rl_zoo3.hyperparams_opt``, so updating them in place reaches every lookup;
    ``train`` builds its ``--algo`` choices from ``ALGOS`` when it is called.
    """
    ALGOS.update(ZOO_ALGOS)
    HYPERPARAMS_SAMPLER.update(ZOO_SAMPLERS)
    HYPERPARAMS_CONVERTER.update(dict.fromkeys(ZOO_ALGOS, convert_xdomain_params))
