"""
A novel domain starts from what other domains learned (``novel_domain_start="aligned"``, ``docs/alignment.md``).

When the first task of a group with no task yet is met, :func:`align_novel_task` draws reward-free random-policy
trajectories of it and of the learned tasks of every known group, fits each task's linear model, aligns the new
domain's states with each known task's (:mod:`sb3_xdomain.knowledge.alignment`; a known domain's alignment is that
of its task nearest in dynamics) and keeps the best-aligned source,
or none if no alignment error is at most ``max_error``. The source's projection, mapped into the new task's spaces, is
the new group's first Ψ_g. The task's start is, with ``transfer="cost"`` (the default), the LQR gain of its own
reward-free model under the source's cost read through the map (:func:`cost_start`), or, with ``transfer="policy"``,
the source's prior policy mapped the same way.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.hyperparameters import DEFAULT_NOVEL_DOMAIN_KWARGS, MAX_ALIGNMENT_ERROR
from sb3_xdomain.common.sampling import make_sampler
from sb3_xdomain.common.task_stream import Task
from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.knowledge.alignment import (
    WHITENING_RIDGE,
    LinearDynamics,
    StateAlignment,
    align_domains,
    fit_linear_dynamics,
    map_cost,
    map_policy,
    policy_map,
    transitions,
)
from sb3_xdomain.learners.model_based import ModelBasedLearner, lqr_gain
from sb3_xdomain.learners.system_id import (
    ModelFitError,
    TaskModel,
    constant_features,
    fit_cost,
    fit_model,
    floored_cost,
)

#: The fits of ``transfer="cost"`` (:func:`source_cost`, :func:`cost_start`): the model-based learner's defaults
#: (``model_ridge``, ``cost_floor``, ``cost_prior``, ``locality``), read from its signature so the two cannot drift.
_LEARNER_DEFAULTS = {name: parameter.default for name, parameter in
                     inspect.signature(ModelBasedLearner.__init__).parameters.items()}
COST_RIDGE, COST_FLOOR, COST_PRIOR, COST_LOCALITY = (float(_LEARNER_DEFAULTS[name]) for name in
                                                     ("model_ridge", "cost_floor", "cost_prior", "locality"))


@dataclass
class NovelDomainStart:
    """
    What the alignment gave a new group.

    :param source: the known group the start was mapped from, ``None`` for none (the paper's start).
    :param error: the chosen alignment's error (``nan`` without a candidate).
    :param weights: the first task's start Θ ``(n_a, n_x)``, ``None`` without a source.
    :param psi: the new group's first Ψ_g ``(d_g, d)`` (cross-domain sharing only), else ``None``.
    :param n_steps: environment steps the alignment's trajectories took.
    :param errors: every candidate's alignment error, by group.
    """

    source: str | None
    error: float
    weights: np.ndarray | None
    psi: np.ndarray | None
    n_steps: int
    errors: dict[str, float] = field(default_factory=dict)


def novel_domain_settings(model: Any) -> dict[str, Any]:
    """The model's ``novel_domain_kwargs`` over :data:`~sb3_xdomain.cdpgella.hyperparameters.
    DEFAULT_NOVEL_DOMAIN_KWARGS`, ``max_error`` resolved (``None``: the transfer's
    :data:`~sb3_xdomain.cdpgella.hyperparameters.MAX_ALIGNMENT_ERROR`)."""
    settings = {**DEFAULT_NOVEL_DOMAIN_KWARGS, **model.novel_domain_kwargs}
    if settings["max_error"] is None:
        settings["max_error"] = MAX_ALIGNMENT_ERROR[settings["transfer"]]
    return settings


def exploration_noise(model: Any, task: Task, action_noise: float) -> float:
    """The random policy's σ on ``task``: ``action_noise`` times the smallest half-range of its action space (the
    same share of every domain's actions, whatever their units), or times the model's σ if unbounded."""
    space = task.env.action_space
    half_range = (np.asarray(space.high, dtype=np.float64) - np.asarray(space.low, dtype=np.float64)) / 2
    if half_range.size and np.all(np.isfinite(half_range)):
        return float(action_noise * half_range.min())
    return float(action_noise * model.policy.current_sigma)


def random_policy_batch(model: Any, task: Task, rng: np.random.Generator) -> Trajectories:
    """Random-policy trajectories of ``task``: θ = 0, actions ~ N(0, σ²) (:func:`exploration_noise`)."""
    settings = novel_domain_settings(model)
    sampler = make_sampler(task.env, settings["horizon"], model.policy.use_bias, task.name)
    sigma = exploration_noise(model, task, settings["action_noise"])
    return sampler.sample(np.zeros(model.policy_shape(task)), sigma, settings["n_trajectories"], rng)


def random_policy_dynamics(model: Any, tasks: list[Task], rng: np.random.Generator,
                           batches: list[Trajectories] | None = None) -> tuple[LinearDynamics, int]:
    """The linear model of a domain fitted to the pooled random-policy trajectories of ``tasks`` (its tasks,
    :func:`random_policy_batch`; rewards unread), and the steps they took. ``batches``, if given, receives the
    trajectories."""
    triples, n_steps = [], 0
    for task in tasks:
        batch = random_policy_batch(model, task, rng)
        if batches is not None:
            batches.append(batch)
        triples.append(transitions(batch.observations, batch.actions, batch.mask, task.observation_dim))
        n_steps += int(batch.valid.sum())
    states, actions, next_states = (np.concatenate(parts) for parts in zip(*triples, strict=True))
    return fit_linear_dynamics(states, actions, next_states), n_steps


def source_cost(task: Task | list[Task], batch: Trajectories | list[Trajectories]) -> np.ndarray:
    """The quadratic cost ``H_s`` of *known* tasks' states and actions (their rewards read: the source's knowledge
    of what its domain asks), fitted to their random-policy batches, pooled, as the model-based learner fits a round's
    (:func:`~sb3_xdomain.learners.system_id.fit_cost`: no linear term, the isotropic prior, actions as the
    environment applied them). The tasks share their spaces (one group).

    :raises ModelFitError: the rewards do not penalise the states.
    """
    tasks = task if isinstance(task, list) else [task]
    batches = batch if isinstance(batch, list) else [batch]
    parts, costs = [], []
    for member, trajectories in zip(tasks, batches, strict=True):
        valid = trajectories.valid
        space = member.env.action_space
        actions = np.clip(trajectories.actions[valid], space.low, space.high)
        parts.append(np.hstack([trajectories.observations[valid][:, :member.observation_dim], actions]))
        costs.append(-trajectories.rewards[valid])
    z = np.concatenate(parts)
    n_a = tasks[0].env.action_space.shape[0]
    hessian, _ = fit_cost(z, np.concatenate(costs), n_a, np.ones(z.shape[0]), COST_RIDGE, COST_FLOOR, linear=False,
                          prior_strength=COST_PRIOR)
    return hessian


def own_model_start(model: Any, task: Task, rng: np.random.Generator, weights: np.ndarray,
                    max_members: int = 3) -> tuple[np.ndarray | None, int]:
    """
    ``new_task_start="model"``: the start of a new task of a *known* group, the LQR gain of the task's own
    reward-free model under its group's cost (:func:`cost_start` with the identity map: the same domain), the cost
    fitted to random-policy trajectories of up to ``max_members`` of the group's learned tasks in the model's stream
    (:func:`source_cost`). It does not rest on the group's learned gains, whose mean can be too stiff for a task
    unlike every known one (``docs/prior.md``, "A start from the task's own model"). ``weights`` (the prior) gives the
    constant features' entries. Samples only with ``rng``; changes nothing in ``model``.

    :return: the start (``None``: no learned task of the group in the stream, or no model or gain) and the steps
        its trajectories took.
    """
    stream = model.task_stream
    members = [] if stream is None else [member for member in stream.tasks if member.group == task.group
                                         and member.name != task.name and model.knowledge.has_task(member.name)]
    if not members:
        return None, 0
    members = members[:max_members]
    batches = [random_policy_batch(model, member, rng) for member in members]
    target = random_policy_batch(model, task, rng)
    n_steps = int(sum(int(batch.valid.sum()) for batch in [*batches, target]))
    try:
        hessian = source_cost(members, batches)
    except ModelFitError:
        return None, n_steps
    n_x, n_a = task.observation_dim, task.env.action_space.shape[0]
    identity = StateAlignment(projection=np.eye(n_x), action_map=np.eye(n_a), error=0.0)
    start = cost_start(task, target, identity, hessian, weights, novel_domain_settings(model)["cost_prior"])
    return (start if start is not None and np.all(np.isfinite(start)) else None), n_steps


def cost_model(task: Task, batch: Trajectories, alignment: StateAlignment, hessian: np.ndarray,
               cost_prior: float = 0.0) -> TaskModel | None:
    """
    The new ``task``'s own linear model, fitted to its random-policy ``batch`` as the model-based learner fits a
    round (locality-weighted, the saturation estimated; its rewards are not read), under the source's cost
    ``hessian`` read through the alignment (:func:`~sb3_xdomain.knowledge.alignment.map_cost`, floored). The source
    says what to regulate, the task's own reward-free model how (``docs/alignment.md``, "Transferring the cost").
    ``None`` if the model cannot be fitted.

    A source with fewer states or actions than the task says nothing about the directions its map leaves out (an
    action it does not have costs nothing). ``cost_prior`` ε adds, in the random policy's own units (``z = [x; a]``
    whitened by its covariance Σ_z on the batch), an even curvature of ε times the mapped cost's mean one:
    ``H + ε tr(H Σ_z)/d · Σ_z⁻¹``.
    """
    n_x, n_a = task.observation_dim, alignment.action_map.shape[1]
    states = np.flatnonzero(~constant_features(batch.observations[batch.valid]))
    states = states[states < n_x]
    keep = np.concatenate([states, n_x + np.arange(n_a)])
    mapped = map_cost(hessian, alignment)[np.ix_(keep, keep)]
    if cost_prior > 0:
        space = task.env.action_space
        z = np.hstack([batch.observations[batch.valid][:, states],
                       np.clip(batch.actions[batch.valid], space.low, space.high)])
        spread = np.atleast_2d(np.cov(z, rowvar=False))
        spread += WHITENING_RIDGE * max(np.trace(spread) / keep.size, 1e-300) * np.eye(keep.size)
        mapped = mapped + cost_prior * np.trace(mapped @ spread) / keep.size * np.linalg.inv(spread)
    try:
        model = fit_model(batch, 1.0, COST_RIDGE, COST_FLOOR, COST_LOCALITY,
                          cost=(floored_cost(mapped, n_a, COST_FLOOR), np.zeros(keep.size)))
    except ValueError:  # ModelFitError included: too few or too similar transitions near the start states
        return None
    return model if np.array_equal(model.states, states) else None


def gain_start(model: TaskModel, weights: np.ndarray) -> np.ndarray | None:
    """The LQR gain of ``model`` as a full gain: the constant features' entries are those of ``weights`` (the
    mapped prior). ``None`` if its Riccati equation has no answer."""
    gain = lqr_gain(model)
    if gain is None:
        return None
    full = np.array(weights, dtype=np.float64, copy=True)
    full[:, model.states] = gain
    return full


def cost_start(task: Task, batch: Trajectories, alignment: StateAlignment, hessian: np.ndarray,
               weights: np.ndarray, cost_prior: float = 0.0) -> np.ndarray | None:
    """
    The new ``task``'s start from its source's cost: the LQR gain (:func:`gain_start`) of its own reward-free model
    under that cost (:func:`cost_model`). ``None`` if the model or its Riccati equation has no answer.
    """
    model = cost_model(task, batch, alignment, hessian, cost_prior)
    return None if model is None else gain_start(model, weights)


def source_tasks(model: Any, group: str) -> dict[str, list[Task]]:
    """The learned tasks of every known group but ``group`` in the model's stream, by group."""
    stream = model.task_stream
    if stream is None:
        return {}
    sources: dict[str, list[Task]] = {}
    for task in stream.tasks:
        if task.group != group and model.knowledge.has_task(task.name):
            sources.setdefault(task.group, []).append(task)
    return sources


def _candidates(model: Any, task: Task, target: LinearDynamics, rng: np.random.Generator,
                settings: dict[str, Any]) -> tuple[dict[str, _Candidate], dict[str, float], int]:
    """Every known group's alignment with ``task`` (that of its learned task nearest in dynamics) and its prior mapped
    through it into the task's spaces (only those whose error is at most ``max_error`` and whose mapped prior is
    finite), every group's error, and the steps taken."""
    candidates, errors, n_steps = {}, {}, 0
    for group, members in source_tasks(model, task.group).items():
        alignments, batches = [], []
        for member in members:
            source, steps = random_policy_dynamics(model, [member], rng, batches)
            n_steps += steps
            alignments.append(align_domains(source, target, settings["ridge"]))
        nearest = min(range(len(members)), key=lambda i: alignments[i].error)
        alignment = alignments[nearest]
        errors[group] = alignment.error
        prior = model.knowledge.prior_theta(group)
        if prior is None or alignment.error > settings["max_error"]:
            continue
        weights = map_policy(prior, alignment, model.policy.use_bias)
        if weights.shape == model.policy_shape(task) and np.all(np.isfinite(weights)):
            candidates[group] = _Candidate(alignment, weights, members[nearest], batches[nearest])
    return candidates, errors, n_steps


@dataclass
class _Candidate:
    """A source group's alignment, its prior mapped through it, and the member task (with its random-policy batch)
    the alignment is that of."""

    alignment: StateAlignment
    weights: np.ndarray
    member: Task
    batch: Trajectories


def _parsimonious(candidates: dict[str, Any], errors: dict[str, float], factor: float) -> str | None:
    """The source among ``candidates``: of those within ``factor`` times the smallest error, the one with
    the fewest parameters (then the smaller error). A richer domain can explain a target as well as the right one
    by matching its extra modes to features no action moves; the simpler explanation is kept."""
    if not candidates:
        return None
    smallest = min(errors[group] for group in candidates)
    close = [group for group in candidates if errors[group] <= factor * smallest]
    sizes = {group: candidates[group].alignment.projection.shape[0] for group in close}
    return min(close, key=lambda group: (sizes[group], errors[group]))


def align_novel_task(model: Any, task: Task, rng: np.random.Generator) -> NovelDomainStart:
    """
    The start of ``task``, the first of its group (module docstring): the prior of the known group best aligned with
    it (:func:`_parsimonious` among those whose alignment error is at most ``max_error``), mapped into its spaces;
    no reward is read. Samples
    only with ``rng``; changes nothing in ``model``.
    """
    settings = novel_domain_settings(model)
    target_batch: list[Trajectories] = []
    target, n_steps = random_policy_dynamics(model, [task], rng, target_batch)
    candidates, errors, steps = _candidates(model, task, target, rng, settings)
    n_steps += steps
    best = _parsimonious(candidates, errors, settings["tie_factor"])
    if best is None:
        return NovelDomainStart(None, min(errors.values(), default=float("nan")), None, None, n_steps, errors)
    alignment, weights = candidates[best].alignment, candidates[best].weights
    if settings["transfer"] == "cost":
        try:
            lqr = cost_start(task, target_batch[0], alignment,
                             source_cost(candidates[best].member, candidates[best].batch), weights,
                             settings["cost_prior"])
        except ModelFitError:
            lqr = None
        if lqr is not None and np.all(np.isfinite(lqr)):
            weights = lqr
    psi = None
    base = model.knowledge.base_for(best)
    if model.knowledge.sharing == "cross_domain" and base is not None:
        psi = policy_map(alignment, model.policy.use_bias) @ base.psi_[best]
    return NovelDomainStart(best, errors[best], weights, psi, n_steps, errors)
