"""The algorithm's settings in one place: their allowed values, where the flat names of a configuration go, the checks.

The constructor of :class:`~sb3_xdomain.CrossDomainPGELLA` takes the lifelong loop's own settings; the knowledge
base's (``mu1``, ``update_rule``, ``damping``, …) go in ``knowledge_base_kwargs`` and the base learner's
(``gamma``, ``hessian_weighting``, ARS's ``noise``, …) in ``base_learner_kwargs``, as SB3 passes ``policy_kwargs``.
Configuration files that list every hyperparameter flat (``hyperparams/reproduce.yml``, the Optuna spaces) are
turned into constructor arguments by :func:`split_hyperparameters`, which reads the names from the two classes'
signatures, so no table of names is typed out twice.
"""

from __future__ import annotations

import inspect
import math
import numbers
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from sb3_xdomain.common.signatures import constructor_arguments
from sb3_xdomain.knowledge import SHARING_MODES, KnowledgeBase
from sb3_xdomain.knowledge.knowledge_base import PARAM_NAMES
from sb3_xdomain.learners import BASE_LEARNERS

#: Exploration parameters of a revisited task: its transferred θ_t, or its previous α_t (PG-ELLA's habit).
ROLLOUT_FROM = ("theta", "alpha")
#: Where a task met for the first time starts exploring: its group's prior, the prior or its tasks' cautious gains
#: (whichever served the group's tasks better), the LQR of its own reward-free model under its group's cost, or
#: θ = 0 (standard PG, the paper).
NEW_TASK_STARTS = ("prior", "cautious", "model", "zero")
#: Where the first task of a group with no task yet starts: θ = 0 with Ψ_g fitted to its first α_t (the paper), or
#: a known domain's prior mapped through an unsupervised state alignment (``docs/alignment.md``).
NOVEL_DOMAIN_STARTS = ("paper", "aligned")
#: What the aligned start carries from its source: the source's prior policy mapped through the alignment, or the
#: source's cost mapped through it and solved (LQR) on the new task's own reward-free model (``docs/alignment.md``).
NOVEL_DOMAIN_TRANSFERS = ("policy", "cost")
#: The settings of ``novel_domain_start="aligned"`` (``novel_domain_kwargs`` overrides them): random-policy
#: trajectories per task, their length and action noise (a share of the action bound), the largest alignment error
#: that picks a source (``None``: :data:`MAX_ALIGNMENT_ERROR` of the transfer), the factor within which sources tie
#: (the one with fewest states wins), the fit's ridge, what crosses (:data:`NOVEL_DOMAIN_TRANSFERS`) and, with the
#: cost, the share of an even cost in the new task's own units (``cost_prior``). Chosen on held-apart suite seeds
#: (``docs/alignment.md``).
DEFAULT_NOVEL_DOMAIN_KWARGS: dict[str, Any] = {"n_trajectories": 50, "horizon": 5, "action_noise": 0.25,
                                               "max_error": None, "tie_factor": 2.0, "ridge": 1e-3,
                                               "transfer": "cost", "cost_prior": 0.1}
#: The default ``max_error`` of each transfer. A mapped policy acts through the map's error, so only a close
#: alignment may lend one; a mapped cost is solved on the task's own model, and the best-aligned source always lends
#: it (1: every alignment qualifies).
MAX_ALIGNMENT_ERROR: dict[str, float] = {"policy": 0.01, "cost": 1.0}
#: What the algorithm gives every base learner unless ``base_learner_kwargs`` says otherwise: Γ_t as the Fisher
#: information (w(τ) = 1: reward-free, so no domain outweighs another by its cost scale; docs/design.md §1) and a
#: normalised gradient step (one η for every domain). Measured best on held-apart suite seeds (docs/base_learners.md).
DEFAULT_BASE_LEARNER_KWARGS: dict[str, Any] = {"hessian_weighting": "fisher", "normalize_step": True}
#: The constructor arguments of release 0.1 that live in ``knowledge_base_kwargs`` or ``base_learner_kwargs`` since
#: 0.2: a file of 0.1 holds them flat, and loading it sorts them into the two dicts
#: (``persistence.model.convert_release_01_settings``, called by ``load``).
FLAT_SETTINGS_OF_RELEASE_01 = ("n_components", "latent_dim", "mu1", "mu2", "mu3", "update_rule", "learning_rate_L",
                               "learning_rate_psi", "n_gradient_steps", "damping", "psi_init", "gamma",
                               "hessian_weighting", "hessian_ridge", "normalize_step")
#: The most memory one setting may make a model need (a round's trajectories, the knowledge base's exact solve):
#: a larger value is refused at construction and at load, with what it would need, not met by a MemoryError.
MAX_SETTING_BYTES = 16 * 2**30
#: Seeds go to ``random.seed``, ``np.random.seed`` and ``torch.manual_seed`` (SB3's ``set_random_seed``).
MAX_SEED = 2**32 - 1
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


def refuse_flat_settings(flat: dict[str, Any], base_learner: str) -> None:
    """
    Refuse keyword arguments the algorithm's constructor does not take, naming where each belongs: a knowledge-base
    setting (``mu1=…``) goes in ``knowledge_base_kwargs``, a base-learner setting (``noise=…``) in
    ``base_learner_kwargs``. (Release 0.1 took them flat; that was removed in 0.2.)

    :param flat: The keyword arguments the constructor does not know.
    :param base_learner: The algorithm's base learner, whose settings are looked up.
    :raises TypeError: Unless ``flat`` is empty.
    """
    if not flat:
        return
    nested = split_hyperparameters({**flat, "base_learner": base_learner})
    nested.pop("base_learner")
    unknown = sorted(set(nested) - {"knowledge_base_kwargs", "base_learner_kwargs"})
    places = [f"{key}={nested[key]!r}" for key in ("knowledge_base_kwargs", "base_learner_kwargs") if key in nested]
    if places:
        raise TypeError(
            f"The setting(s) {sorted(set(flat) - set(unknown))} are not constructor arguments of the algorithm: they "
            f"belong in {' and '.join(places)}." + (f" Unknown argument(s): {unknown}." if unknown else "")
        )
    raise TypeError(
        f"Unknown argument(s) {unknown} of the algorithm's constructor. The knowledge base's settings "
        f"({', '.join(knowledge_base_settings())}) go in knowledge_base_kwargs, the base learner's "
        f"({', '.join(base_learner_settings(base_learner))}) in base_learner_kwargs."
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


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:,.1f} GiB"


def check_memory(name: str, value: Any, n_bytes: float, what: str) -> None:
    """Refuse a setting whose memory need ``n_bytes`` (of ``what``) exceeds :data:`MAX_SETTING_BYTES`, saying so."""
    if n_bytes > MAX_SETTING_BYTES:
        raise ValueError(
            f"{name}={value!r} would need {_gib(n_bytes)} for {what}, more than the {_gib(MAX_SETTING_BYTES)} a "
            "setting may take (sb3_xdomain.cdpgella.hyperparameters.MAX_SETTING_BYTES): choose a smaller value."
        )


def _annotation(cls: type, name: str) -> str | None:
    # The annotation of a constructor argument, up the classes whose __init__ hands **kwargs on.
    for klass in cls.__mro__:
        parameter = inspect.signature(klass.__init__).parameters.get(name) if "__init__" in vars(klass) else None
        if parameter is not None:
            return parameter.annotation if isinstance(parameter.annotation, str) else None
    return None


def _fits(value: Any, kinds: set[str]) -> bool:
    if value is None:
        return "None" in kinds
    if isinstance(value, bool | np.bool_):
        return "bool" in kinds
    if isinstance(value, numbers.Integral):
        return bool(kinds & {"int", "float"})
    if isinstance(value, numbers.Real):
        return "float" in kinds
    return "str" in kinds and isinstance(value, str)


def check_typed_kwargs(what: str, kwargs: dict[str, Any], cls: type) -> None:
    """
    Check each value of ``kwargs`` (constructor arguments of ``cls``) against the type its annotation names (int,
    float, bool, str, None; other annotations are left to ``cls``), so that a wrong type is a ``ValueError`` naming
    the argument and its value, not a ``TypeError`` from deep inside. The ranges are ``cls``'s own checks.
    """
    simple = {"int", "float", "bool", "str", "None"}
    for name, value in kwargs.items():
        annotation = _annotation(cls, name)
        kinds = {part.strip() for part in annotation.split("|")} if annotation else set()
        if not kinds or not kinds <= simple or _fits(value, kinds):
            continue
        allowed = " or ".join(sorted(kinds - {"None"}) + ["None"] * ("None" in kinds))
        raise ValueError(f"{what}[{name!r}] must be {allowed}, not {value!r} ({type(value).__name__}).")


def _stream_dims(model: Any) -> tuple[int, int, int]:
    """The largest horizon, row width (state, action, reward, mask) and gain size n_a·n_x of the model's tasks."""
    stream = getattr(model, "task_stream", None)
    tasks = [] if stream is None else stream.tasks
    horizons = [getattr(getattr(task.env, "spec", None), "max_episode_steps", None) or 1 for task in tasks]
    widths = [task.observation_dim + task.action_dim + 2 for task in tasks]
    gains = [task.action_dim * (task.observation_dim + 1) for task in tasks]
    return max(horizons, default=1), max(widths, default=2), max(gains, default=1)


def check_sizes(model: Any) -> None:
    """The memory that ``n_trajectories``, ``horizon`` and ``n_components`` imply, bounded (:func:`check_memory`)."""
    horizon, width, gain = _stream_dims(model)
    horizon = model.horizon if model.horizon is not None else horizon
    round_bytes = 8.0 * model.n_trajectories * horizon * width
    what = "one round's trajectories (n_trajectories x horizon steps of float64 states, actions and rewards)"
    if model.horizon is not None:  # named first: a horizon of 10**12 is the setting to blame, not N = 100
        check_memory("horizon", model.horizon, round_bytes, what)
    check_memory("n_trajectories", model.n_trajectories, round_bytes, what)
    novel = {**DEFAULT_NOVEL_DOMAIN_KWARGS, **(model.novel_domain_kwargs or {})}
    sizes = [novel["n_trajectories"], novel["horizon"]]
    if all(isinstance(n, numbers.Integral) and not isinstance(n, bool) for n in sizes):  # types: checked below
        check_memory("novel_domain_kwargs", model.novel_domain_kwargs, 8.0 * sizes[0] * sizes[1] * width,
                     "the random-policy trajectories of an alignment (n_trajectories x horizon steps)")
    k = model.knowledge_base_kwargs.get("n_components", 2)
    if model.knowledge_sharing != "none" and isinstance(k, numbers.Integral) and not isinstance(k, bool):
        latent = model.knowledge_base_kwargs.get("latent_dim", 4) if model.knowledge_sharing == "cross_domain" else gain
        d = latent if isinstance(latent, numbers.Integral) and not isinstance(latent, bool) else gain
        exact = model.knowledge_base_kwargs.get("update_rule", "exact") == "exact"
        n_bytes = 8.0 * (d * int(k)) ** 2 if exact else 8.0 * d * int(k)
        check_memory("knowledge_base_kwargs['n_components']", k, n_bytes,
                     "the exact L-solve's (d k) x (d k) system" if exact else "the repository L (d x k)")


def check_initial_weights(model: Any) -> None:
    """Each ``initial_weights`` entry as a finite float64 matrix, of its task's policy shape if the stream has it."""
    weights = model.initial_weights
    if not isinstance(weights, dict) or not all(isinstance(name, str) for name in weights):
        raise ValueError(f"initial_weights must be a dict of task name -> matrix (n_a x n_x), not {weights!r}.")
    stream = getattr(model, "task_stream", None)
    use_bias = bool(model.policy_kwargs.get("use_bias", False))
    checked = {}
    for name, value in weights.items():
        try:
            matrix = np.array(value, dtype=np.float64)
        except (TypeError, ValueError) as error:
            raise ValueError(f"initial_weights[{name!r}] is not a matrix of numbers: {error}.") from error
        if matrix.ndim != 2 or not np.all(np.isfinite(matrix)):
            raise ValueError(f"initial_weights[{name!r}] must be a finite matrix (n_a x n_x), not {value!r}.")
        task = next((task for task in (stream.tasks if stream is not None else []) if task.name == name), None)
        shape = None if task is None else (task.action_dim, task.observation_dim + int(use_bias))
        if shape is not None and matrix.shape != shape:
            raise ValueError(f"initial_weights[{name!r}] has shape {matrix.shape}; the task's policy has shape "
                             f"{shape} (n_actions, n_features).")
        checked[name] = matrix
    model.initial_weights = checked


def check_novel_domain_settings(model: Any) -> None:
    """``novel_domain_start`` (one of :data:`NOVEL_DOMAIN_STARTS`) and ``novel_domain_kwargs`` (keys of
    :data:`DEFAULT_NOVEL_DOMAIN_KWARGS`: two integers >= 2, ``max_error`` in [0, 1], ``tie_factor`` >= 1,
    ``ridge``, ``action_noise`` > 0).
    """
    _check_choice("novel_domain_start", model.novel_domain_start, NOVEL_DOMAIN_STARTS)
    kwargs = model.novel_domain_kwargs
    if not isinstance(kwargs, dict):
        raise ValueError(f"novel_domain_kwargs must be a dict, not {kwargs!r}.")
    unknown = set(kwargs) - set(DEFAULT_NOVEL_DOMAIN_KWARGS)
    if unknown:
        raise ValueError(f"novel_domain_kwargs has unknown key(s) {sorted(unknown)}; allowed: "
                         f"{list(DEFAULT_NOVEL_DOMAIN_KWARGS)}.")
    for name in ("n_trajectories", "horizon"):
        if name in kwargs:
            kwargs[name] = check_integer(f"novel_domain_kwargs[{name!r}]", kwargs[name], 2)
    if "tie_factor" in kwargs:
        check_positive("novel_domain_kwargs['tie_factor']", kwargs["tie_factor"])
        if kwargs["tie_factor"] < 1:
            raise ValueError(f"novel_domain_kwargs['tie_factor'] must be >= 1, not {kwargs['tie_factor']!r}.")
    if kwargs.get("max_error") is not None:
        check_positive("novel_domain_kwargs['max_error']", kwargs["max_error"], allow_zero=True)
        if kwargs["max_error"] > 1:
            raise ValueError(f"novel_domain_kwargs['max_error'] must lie in [0, 1], not {kwargs['max_error']!r}.")
    for name in ("ridge", "action_noise"):
        if name in kwargs:
            check_positive(f"novel_domain_kwargs[{name!r}]", kwargs[name])
    if "cost_prior" in kwargs:
        check_positive("novel_domain_kwargs['cost_prior']", kwargs["cost_prior"], allow_zero=True)
    if "transfer" in kwargs:
        _check_choice("novel_domain_kwargs['transfer']", kwargs["transfer"], NOVEL_DOMAIN_TRANSFERS)


def check_seed_and_verbose(seed: Any, verbose: Any) -> tuple[int | None, int]:
    """
    ``seed`` (None or an integer in [0, :data:`MAX_SEED`]) and ``verbose`` (an integer >= 0) as ints: checked before
    SB3's constructor, which compares ``verbose`` and seeds the stream's environments with ``seed``.
    """
    if seed is not None:
        seed = check_integer("seed", seed, 0)
        if seed > MAX_SEED:
            raise ValueError(f"seed must be an integer in [0, {MAX_SEED}] (numpy's global seed), not {seed}.")
    return seed, check_integer("verbose", verbose, 0)


def check_sb3_arguments(model: Any, stats_window_size: Any) -> None:
    """``seed``, ``verbose`` (:func:`check_seed_and_verbose`), ``policy_kwargs`` (a dict; its ``use_bias`` a bool),
    ``tensorboard_log`` (a folder or None) and ``stats_window_size`` (an integer >= 1, its buffers bounded; passed in,
    as SB3 keeps it in the private ``_stats_window_size``)."""
    model.seed, model.verbose = check_seed_and_verbose(model.seed, model.verbose)
    if not isinstance(model.policy_kwargs, dict):
        raise ValueError(f"policy_kwargs must be a dict (e.g. dict(use_bias=True)), not {model.policy_kwargs!r}.")
    if model.tensorboard_log is not None and not isinstance(model.tensorboard_log, str | os.PathLike):
        raise ValueError(f"tensorboard_log must be a folder (str) or None, not {model.tensorboard_log!r}.")
    window = check_integer("stats_window_size", stats_window_size, 1)
    check_memory("stats_window_size", window, 200.0 * window, "the episode buffers (about 200 bytes an episode)")
    use_bias = model.policy_kwargs.get("use_bias", False)
    if not isinstance(use_bias, bool | np.bool_):
        raise ValueError(f"policy_kwargs['use_bias'] must be True or False, not {use_bias!r}.")


def settings_dict(name: str, value: Any) -> dict[str, Any]:
    """A dict argument of the constructor (``base_learner_kwargs``, …) as a new dict: ``None`` is empty, a mapping
    is copied, anything else is a ``TypeError`` naming the argument (before, ``dict("x")`` raised a bare one)."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise TypeError(f"{name} must be a dict (or None), not {value!r} of type {type(value).__name__}.")
    return dict(value)


def check_settings(model: Any, stats_window_size: Any) -> None:
    """
    Check every setting of an algorithm object at construction and at load, before anything is learned; each
    error names the argument, its value and what is allowed (and, for a size, the memory it would need).

    :param model: The algorithm object, its settings set (its public attributes are read and normalised).
    :param stats_window_size: Its ``stats_window_size`` (SB3 keeps it as ``_stats_window_size``).
    """
    _check_choice("base_learner", model.base_learner_name, tuple(sorted(BASE_LEARNERS)))
    _check_choice("rollout_from", model.rollout_from, ROLLOUT_FROM)
    _check_choice("new_task_start", model.new_task_start, NEW_TASK_STARTS)
    if model.start_check is not None:
        check_positive("start_check", model.start_check, allow_zero=True)
    _check_choice("knowledge_sharing", model.knowledge_sharing, SHARING_MODES)
    check_sb3_arguments(model, stats_window_size)
    model.n_trajectories = check_integer("n_trajectories", model.n_trajectories, 2)
    if model.horizon is not None:
        model.horizon = check_integer("horizon", model.horizon, 1)
    model.update_every = check_integer("update_every", model.update_every, 1)
    model.reencode_every = check_integer("reencode_every", model.reencode_every, 1)
    check_positive("learning_rate", model.learning_rate)
    if not callable(model.sigma) and not isinstance(model.sigma, numbers.Real):
        raise ValueError(f"sigma must be one number (or a schedule), not {model.sigma!r}.")
    check_positive("sigma", model.sigma)  # σ = 0 leaves Γ_t and the Gaussian's log-likelihood undefined
    unknown = set(model.knowledge_base_kwargs) - set(knowledge_base_settings())
    if unknown:
        raise ValueError(
            f"knowledge_base_kwargs has unknown key(s) {sorted(unknown)}; allowed: {list(knowledge_base_settings())}."
        )
    check_typed_kwargs("knowledge_base_kwargs", model.knowledge_base_kwargs, KnowledgeBase)
    check_typed_kwargs("base_learner_kwargs", model.base_learner_kwargs, BASE_LEARNERS[model.base_learner_name])
    check_sizes(model)
    check_initial_weights(model)
    check_novel_domain_settings(model)
    # The knowledge base checks its own parameters; build a throwaway one so that they fail now, not in a round.
    KnowledgeBase(**model.knowledge_base_kwargs).set_params()
