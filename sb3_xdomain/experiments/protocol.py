"""
The paper's experimental protocol (Bou Ammar et al., IJCAI 2015, §7), one seed at a time.

Figure 2 (:func:`run_lifelong_seed`): CrossDomainPGELLA and PGELLA learn the 18-task suite
``make_suite_stream(suite_seed=seed, order_seed=seed)`` (tasks drawn uniformly with replacement, N trajectories
of M steps a round, until every task was seen); then, for every task, episodic Natural Actor-Critic (eNAC) runs
for ``n_iterations`` iterations from the transferred policy θ_t (CrossDomainPGELLA: Ψ_g L s_t; PGELLA: L_g s_t)
and "standard PG" runs it from the default initial policy (zeros).

Figure 3 (:func:`run_novel_domain_seed`): CrossDomainPGELLA learns the suite without the novel domain (the
helicopter), then the novel domain's tasks join the stream as a new group (a new Ψ_g, the shared L kept) and each
gets ``novel_rounds`` lifelong rounds, in turn, so that Ψ_g and the codes are fitted; PGELLA learns the same tasks
with the same rounds from a fresh knowledge base (its other domains' bases cannot help it), PG from scratch.

All curves of a domain's tasks are sampled together (:func:`policy_gradient_curves`): the same numbers as
:func:`sb3_xdomain.cdpgella.evaluation.policy_gradient_curve` with the same seed, one simulator call for all of them.
Every curve of a task starts from the same seed, so the methods are compared on the same start states and noise
(common random numbers).

Two protocols (``Protocol.name``, ``docs/protocols.md``): ``"paper"`` is §7 as written (above). ``"authors"`` is what
the authors' MATLAB releases run: every task is first trained to θ* by ``theta_star_iterations`` eNAC iterations
from zeros (:func:`theta_star_pretraining`, their ``calcThetaStar.m``), each task's first lifelong round explores
from and steps at its θ* (:func:`start_new_tasks_from`, their ``learningTheta.m``), and standard PG starts from
θ ~ U[0, 1) (:func:`authors_pg_starts`, their ``constructPolicies.m``). Its controls: ``"PG-lifelong"`` (PG through
the same lifelong rounds, also from θ*) and ``"ThetaStar"`` (the curve from θ* alone, no lifelong phase).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.callbacks import StopTrainingWhenAllTasksSeen
from sb3_xdomain.cdpgella.cdpgella import PG, PGELLA, CrossDomainPGELLA
from sb3_xdomain.cdpgella.hyperparameters import split_hyperparameters
from sb3_xdomain.common.suites import make_suite_stream
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task
from sb3_xdomain.learners.curves import learning_curves

#: The methods of Figure 2 and 3, in plotting order, and the class that learns each.
METHODS: tuple[str, ...] = ("CrossDomainPGELLA", "PGELLA", "PG")
METHOD_CLASSES: dict[str, type[CrossDomainPGELLA]] = {
    "CrossDomainPGELLA": CrossDomainPGELLA,
    "PGELLA": PGELLA,
    "PG": PG,
}

#: The protocols of :class:`Protocol` (``name``): the paper's §7 as written, and the authors' MATLAB code's.
PROTOCOLS: tuple[str, ...] = ("paper", "authors")
#: Where the ``"authors"`` protocol's θ* pre-training starts (``Protocol.theta_star_start``).
THETA_STAR_STARTS: tuple[str, ...] = ("zeros", "uniform")

#: A curve's start for :func:`_evaluate_tasks`: a trained model (its θ_t), fixed weights per task, or zeros (``None``).
Start = CrossDomainPGELLA | Mapping[str, np.ndarray] | None


@dataclass
class Protocol:
    """
    The protocol's sizes (the paper's values by default).

    :param n_trajectories: Trajectories N per lifelong round and per evaluation iteration (paper: 100).
    :param horizon: Trajectory length M (paper: 50).
    :param tasks_per_domain: Tasks per domain (paper: 3).
    :param domains: The domains of the suite (default: all six).
    :param max_rounds: Safety cap on the lifelong rounds; the run stops earlier once every task was seen.
    :param eval_iterations: eNAC iterations of each learning curve (paper: 200).
    :param novel_domain: The domain of Figure 3, learned after the others (paper: the helicopter).
    :param novel_rounds: Lifelong rounds on each task of the novel domain before its curves (see the module).
    :param name: ``"paper"`` (§7 as written) or ``"authors"`` (θ* pre-training, PG from U[0, 1); see the module).
    :param theta_star_iterations: ``"authors"``: eNAC iterations of the θ* pre-training of every task (theirs: 200).
    :param theta_star_start: ``"authors"``: where the θ* pre-training starts, ``"zeros"`` (standard PG's default
        initial policy) or ``"uniform"`` (θ ~ U[0, 1) per entry, as the authors' ``main.m`` does: their
        ``calcThetaStar`` starts from ``constructPolicies``; a draw apart from standard PG's).
    """

    n_trajectories: int = 100
    horizon: int = 50
    tasks_per_domain: int = 3
    domains: tuple[str, ...] = ("SM", "DM", "CP", "DCP", "Bike", "HC")
    max_rounds: int = 1000
    eval_iterations: int = 200
    novel_domain: str = "HC"
    novel_rounds: int = 1
    name: str = "paper"
    theta_star_iterations: int = 200
    theta_star_start: str = "zeros"

    def __post_init__(self) -> None:
        if self.name not in PROTOCOLS:
            raise ValueError(f"Unknown protocol {self.name!r}; expected one of {list(PROTOCOLS)}.")
        if self.theta_star_start not in THETA_STAR_STARTS:
            raise ValueError(f"Unknown theta_star_start {self.theta_star_start!r}; expected one of "
                             f"{list(THETA_STAR_STARTS)}.")

    def as_dict(self) -> dict[str, Any]:
        values = {
            "n_trajectories": self.n_trajectories,
            "horizon": self.horizon,
            "tasks_per_domain": self.tasks_per_domain,
            "domains": list(self.domains),
            "max_rounds": self.max_rounds,
            "eval_iterations": self.eval_iterations,
            "novel_domain": self.novel_domain,
            "novel_rounds": self.novel_rounds,
        }
        # The paper protocol's dict (and so its cache fingerprints) stays what it was before protocols existed.
        if self.name != "paper":
            values["name"] = self.name
            values["theta_star_iterations"] = self.theta_star_iterations
            values["theta_star_start"] = self.theta_star_start
        return values


@dataclass
class SeedResult:
    """
    What one seed of one figure produced.

    :param curves: ``(n_methods, n_tasks, eval_iterations + 1)`` mean return of every eNAC iteration.
    :param methods: The methods, in the order of ``curves``' first axis.
    :param tasks: Task names, in the order of the second axis.
    :param domains: Each task's domain.
    :param rounds: Lifelong rounds each method took (``-1``: not trained).
    :param wall_time: Seconds spent on the seed.
    :param extras: JSON-serialisable details of the protocol (``"authors"``: every task's θ*, its pre-training curve,
        standard PG's start θ and the σ drawn with it), ``{}`` for the paper's.
    """

    curves: np.ndarray
    methods: list[str]
    tasks: list[str]
    domains: list[str]
    rounds: dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0
    extras: dict[str, Any] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------------- curves
def policy_gradient_curves(*args: Any, **kwargs: Any) -> np.ndarray:
    """The curves of :func:`sb3_xdomain.learners.curves.learning_curves` (same arguments), without the final
    weights."""
    return learning_curves(*args, **kwargs)[0]


# ---------------------------------------------------------------------------------------------------- models
def make_model(
    method: str,
    stream: MultiDomainTaskStream,
    hyperparams: dict[str, dict[str, Any]],
    protocol: Protocol,
    seed: int,
) -> CrossDomainPGELLA:
    """
    One of the three methods on ``stream``, configured from the ``common`` and the method's section of
    ``hyperparams`` (see ``hyperparams/reproduce.yml``).
    """
    # The sections list hyperparameters flat (mu1, hessian_weighting, ...): sort them into the constructor's dicts.
    kwargs = split_hyperparameters({**hyperparams.get("common", {}), **hyperparams.get(method, {})})
    kwargs.setdefault("policy", "LinearGaussianPolicy")
    policy = kwargs.pop("policy")
    return METHOD_CLASSES[method](
        policy, stream, n_trajectories=protocol.n_trajectories, horizon=protocol.horizon, seed=seed, **kwargs
    )


def learn_until_all_seen(model: CrossDomainPGELLA, protocol: Protocol) -> int:
    """Lifelong rounds until every task of the model's stream was seen (at most ``protocol.max_rounds``)."""
    round_steps = protocol.n_trajectories * protocol.horizon
    start = model.n_rounds
    model.learn(
        total_timesteps=protocol.max_rounds * round_steps,
        callback=StopTrainingWhenAllTasksSeen(),
        reset_num_timesteps=False,
    )
    return model.n_rounds - start


def learn_tasks_in_turn(model: CrossDomainPGELLA, tasks: Sequence[Task], rounds_per_task: int) -> int:
    """
    ``rounds_per_task`` lifelong rounds on each of ``tasks``, in turn (the stream is told the order: the model's
    learning loop, callbacks and knowledge-base updates are the usual ones).
    """
    stream = model.task_stream
    assert stream is not None
    order = [task.name for _ in range(rounds_per_task) for task in tasks]
    if not order:
        return 0
    # The stream's explicit order is indexed by its round counter; the rounds already played are not read again.
    stream.order = [order[0]] * stream.round + order
    round_steps = model.n_trajectories * model.sampler(tasks[0]).horizon
    start = model.n_rounds
    model.learn(total_timesteps=len(order) * round_steps, reset_num_timesteps=False)
    stream.order = "random"
    return model.n_rounds - start


def curve_seed(seed: int, position: int) -> int:
    """The seed of every evaluation curve of the task at ``position`` in the suite (all methods share it)."""
    return int(np.random.SeedSequence([seed, position, 7]).generate_state(1)[0])


def _evaluate_tasks(
    models: Mapping[str, Start],
    owner: CrossDomainPGELLA,
    tasks: Sequence[Task],
    protocol: Protocol,
    seed: int,
    on_task: Callable[[], None] | None = None,
    unmet_starts: Mapping[str, np.ndarray] | None = None,
) -> np.ndarray:
    """
    Curves ``(n_methods, n_tasks, n_iterations + 1)``: a method whose start is a model starts from its θ_t, one whose
    start is a mapping from the task's weights in it, one whose start is ``None`` from zeros.

    The curves of all tasks of a group (a domain) are sampled together; each task's curves use the seed of its
    position ``j`` in ``tasks``, so the numbers do not depend on the grouping.

    :param unmet_starts: Where a model's curve starts on a task its lifelong run never met (only with a rounds cap):
        the task's weights in it (``"authors"``: θ*, where its first round would have started), else zeros.
    """
    sigma = owner.policy.current_sigma
    learner = owner.base_learner
    out = np.empty((len(models), len(tasks), protocol.eval_iterations + 1))
    groups: dict[str, list[int]] = {}
    for j, task in enumerate(tasks):
        groups.setdefault(task.group, []).append(j)
    for indices in groups.values():
        samplers, starts, seeds = [], [], []
        for j in indices:
            task = tasks[j]
            for start in models.values():
                if isinstance(start, CrossDomainPGELLA) and start.knowledge.has_task(task.name):
                    starts.append(start.transferred_weights(task.name))
                elif isinstance(start, Mapping):
                    starts.append(np.asarray(start[task.name], dtype=np.float64))
                elif start is not None and unmet_starts is not None:
                    starts.append(np.asarray(unmet_starts[task.name], dtype=np.float64))
                else:
                    # Standard PG, or a task the lifelong run never met (only with a rounds cap): the default start.
                    starts.append(np.zeros(owner.policy_shape(task)))
                samplers.append(owner.sampler(task))
                seeds.append(curve_seed(seed, j))
        curves = policy_gradient_curves(
            samplers, learner, starts, sigma, protocol.eval_iterations, protocol.n_trajectories, seeds
        )
        for position, j in enumerate(indices):
            out[:, j] = curves[position * len(models) : (position + 1) * len(models)]
            if on_task is not None:
                on_task()
    return out


# ---------------------------------------------------------------------------------------------------- authors
def theta_star_seed(seed: int, position: int) -> int:
    """The seed of the θ* pre-training of the task at ``position`` (apart from its evaluation curves' seed)."""
    return int(np.random.SeedSequence([seed, position, 11]).generate_state(1)[0])


def theta_star_pretraining(
    owner: CrossDomainPGELLA,
    tasks: Sequence[Task],
    protocol: Protocol,
    seed: int,
    on_task: Callable[[], None] | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """
    θ* of every task: ``protocol.theta_star_iterations`` iterations of the curves' base learner (same step, same
    σ, ``protocol.n_trajectories`` trajectories each) from zeros (or from U[0, 1), ``protocol.theta_star_start``),
    as the authors' ``calcThetaStar.m`` trains every task before the lifelong phase. A domain's tasks are stepped
    together, as the curves are.

    :param owner: The model whose samplers, base learner and σ the curves use.
    :return: ``({task: θ*}, curves (n_tasks, theta_star_iterations + 1))``; θ* is the weights of each curve's last
        return.
    """
    n_iterations = protocol.theta_star_iterations
    weights: dict[str, np.ndarray] = {}
    curves = np.empty((len(tasks), n_iterations + 1))
    groups: dict[str, list[int]] = {}
    for j, task in enumerate(tasks):
        groups.setdefault(task.group, []).append(j)
    if protocol.theta_star_start == "uniform":
        starts = _uniform_starts(owner, tasks, seed, 17)[0]
    else:
        starts = {task.name: np.zeros(owner.policy_shape(task)) for task in tasks}
    for indices in groups.values():
        group_curves, ends = learning_curves(
            [owner.sampler(tasks[j]) for j in indices], owner.base_learner,
            [starts[tasks[j].name] for j in indices], owner.policy.current_sigma, n_iterations,
            protocol.n_trajectories, [theta_star_seed(seed, j) for j in indices],
        )
        for position, j in enumerate(indices):
            curves[j] = group_curves[position]
            weights[tasks[j].name] = ends[position]
            if on_task is not None:
                on_task()
    return weights, curves


def authors_pg_starts(
    owner: CrossDomainPGELLA, tasks: Sequence[Task], seed: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """
    Standard PG's start in the authors' code (``constructPolicies.m``): θ ~ U[0, 1) for every entry, then
    σ ~ U[0, 1) for every action, from a generator of the seed and the task's position.

    The σ is only recorded: every curve follows the one base learner with the shared scalar σ (``common.sigma``),
    as in the authors' ``testPGELLA.m`` all curves of a task explore with the same σ (see ``docs/protocols.md``).

    :return: ``({task: θ}, {task: σ})``.
    """
    return _uniform_starts(owner, tasks, seed, 13)


def _uniform_starts(
    owner: CrossDomainPGELLA, tasks: Sequence[Task], seed: int, stream: int
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """``constructPolicies.m``'s θ ~ U[0, 1) per entry, then σ ~ U[0, 1) per action, for each task (``stream``
    keeps the draws of standard PG and of the θ* start apart)."""
    thetas, sigmas = {}, {}
    for j, task in enumerate(tasks):
        rng = np.random.default_rng(np.random.SeedSequence([seed, j, stream]))
        thetas[task.name] = rng.random(owner.policy_shape(task))
        sigmas[task.name] = rng.random(task.action_dim)
    return thetas, sigmas


def start_new_tasks_from(model: CrossDomainPGELLA, starts: Mapping[str, np.ndarray]) -> None:
    """
    Make the model's first round on each task of ``starts`` sample around and step at ``starts[task]`` instead of
    zeros (the authors' ``learningTheta.m`` takes the lifelong step from θ*); later rounds on the task follow the
    model's own ``rollout_from``. Through the model's ``initial_weights``.
    """
    model.initial_weights.update({name: np.array(w, dtype=np.float64) for name, w in starts.items()})


def _jsonable(arrays: Mapping[str, np.ndarray]) -> dict[str, Any]:
    """Arrays as nested lists (floats round-trip exactly through JSON)."""
    return {name: np.asarray(value).tolist() for name, value in arrays.items()}


def _check_shared_learner(models: Sequence[CrossDomainPGELLA]) -> None:
    """All curves follow one base learner: the methods must agree on its step and on σ."""
    reference = models[0]
    for model in models[1:]:
        same = (
            model.base_learner.learning_rate == reference.base_learner.learning_rate
            and model.base_learner.normalize_step == reference.base_learner.normalize_step
            and model.base_learner.gamma == reference.base_learner.gamma
            and model.policy.current_sigma == reference.policy.current_sigma
            and type(model.base_learner) is type(reference.base_learner)
        )
        if not same:
            raise ValueError(
                "The methods' evaluation curves must follow the same base learner: put learning_rate, sigma, "
                "gamma, normalize_step and base_learner in the 'common' section of the hyperparameters."
            )


# ---------------------------------------------------------------------------------------------------- figure 2
def scratch_owner(seed: int, hyperparams: dict[str, dict[str, Any]], protocol: Protocol) -> CrossDomainPGELLA:
    """The untrained PG model whose tasks, samplers, base learner and σ the curves use."""
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain, domains=protocol.domains,
                               horizon=protocol.horizon)
    return make_model("PG", stream, hyperparams, protocol, seed)


def _seed_result(curves: np.ndarray, models: Mapping[str, Any], tasks: Sequence[Task], rounds: dict[str, int],
                 start_time: float, extras: dict[str, Any] | None = None) -> SeedResult:
    return SeedResult(curves=curves, methods=list(models), tasks=[task.name for task in tasks],
                      domains=[task.group for task in tasks], rounds=rounds,
                      wall_time=time.perf_counter() - start_time, extras=extras or {})


def run_lifelong_seed(
    seed: int,
    hyperparams: dict[str, dict[str, Any]],
    protocol: Protocol,
    methods: Sequence[str] = ("CrossDomainPGELLA", "PGELLA"),
    extra_pg_lifelong: bool = False,
    on_task: Callable[[], None] | None = None,
) -> SeedResult:
    """
    Figure 2 for one seed: lifelong learning of the suite by each method of ``methods``, then the curves of
    every task from each method's θ_t and from standard PG's start ("PG", always last).

    ``protocol.name == "paper"``: the lifelong rounds start from zeros, and so does PG. ``"authors"``: first θ* of
    every task (:func:`theta_star_pretraining`), the lifelong rounds start from it, PG starts from U[0, 1)
    (:func:`authors_pg_starts`), and the controls ``"PG-lifelong"`` and ``"ThetaStar"`` (the curve from θ*) are
    always added.

    :param seed: Suite seed, order seed and the models' seed.
    :param hyperparams: Sections ``common``, ``CrossDomainPGELLA``, ``PGELLA``, ``PG``.
    :param protocol: The protocol and its sizes.
    :param methods: The lifelong methods (the PG curve is always added).
    :param extra_pg_lifelong: Also train PG through the lifelong rounds and add a curve from its α_t
        (``"PG-lifelong"``: the same data as the lifelong methods, no transfer; always with ``"authors"``).
    :param on_task: Called after each task's curves, and after each task's θ* (progress).
    :return: The curves, the rounds each method took, and (``"authors"``) the starts in ``extras``.
    """
    start_time = time.perf_counter()
    authors = protocol.name == "authors"
    models: dict[str, Start] = {}
    rounds: dict[str, int] = {}
    extras: dict[str, Any] = {}
    theta_star: dict[str, np.ndarray] = {}
    owner: CrossDomainPGELLA | None = None
    if authors:  # θ* comes first: the lifelong rounds start from it
        owner = scratch_owner(seed, hyperparams, protocol)
        assert owner.task_stream is not None
        theta_star, pretraining = theta_star_pretraining(owner, list(owner.task_stream.tasks), protocol, seed, on_task)
        extras["theta_star"] = _jsonable(theta_star)
        extras["theta_star_curves"] = {name: row.tolist() for name, row in zip(theta_star, pretraining)}
    trained = list(methods) + (["PG"] if extra_pg_lifelong or authors else [])
    for method in trained:
        stream = make_suite_stream(
            suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain, domains=protocol.domains,
            order="random", order_seed=seed, horizon=protocol.horizon,
        )
        model = make_model(method, stream, hyperparams, protocol, seed)
        if authors:
            start_new_tasks_from(model, theta_star)
        rounds[method] = learn_until_all_seen(model, protocol)
        models["PG-lifelong" if method == "PG" else method] = model
    if owner is None:
        owner = scratch_owner(seed, hyperparams, protocol)
    assert owner.task_stream is not None
    tasks = list(owner.task_stream.tasks)
    if authors:
        pg_starts, pg_sigmas = authors_pg_starts(owner, tasks, seed)
        models["ThetaStar"] = theta_star
        models["PG"] = pg_starts
        extras["pg_start"] = _jsonable(pg_starts)
        extras["pg_sigma_drawn"] = _jsonable(pg_sigmas)
    else:
        models["PG"] = None
    _check_shared_learner([m for m in models.values() if isinstance(m, CrossDomainPGELLA)] + [owner])
    curves = _evaluate_tasks(models, owner, tasks, protocol, seed, on_task,
                             unmet_starts=theta_star if authors else None)
    return _seed_result(curves, models, tasks, rounds, start_time, extras)


# ---------------------------------------------------------------------------------------------------- figure 3
def run_novel_domain_seed(
    seed: int,
    hyperparams: dict[str, dict[str, Any]],
    protocol: Protocol,
    on_task: Callable[[], None] | None = None,
) -> SeedResult:
    """
    Figure 3 for one seed: the novel domain (``protocol.novel_domain``) after lifelong learning of the others.

    CrossDomainPGELLA learns the other domains until all their tasks were seen; then the novel domain's tasks
    are added to its stream (a new group: a new Ψ_g on the shared L) and each gets ``protocol.novel_rounds``
    rounds in turn. PGELLA learns only the novel tasks with the same rounds (a fresh knowledge base for the
    group: PG-ELLA's bases of the other domains never touch it). PG starts from scratch.
    The novel tasks are the same as in Figure 2 (a domain's tasks depend only on the suite seed).
    """
    from sb3_xdomain.envs import make_paper_suite

    if protocol.name != "paper":
        raise NotImplementedError(f"Figure 3 runs only the paper's protocol, not {protocol.name!r}.")
    start_time = time.perf_counter()
    others = tuple(d for d in protocol.domains if d != protocol.novel_domain)
    novel_specs = make_paper_suite(seed=seed, tasks_per_domain=protocol.tasks_per_domain,
                                   domains=(protocol.novel_domain,))
    if protocol.horizon is not None:
        novel_specs = [type(s)(s.name, s.domain, s.env_id, {**s.kwargs, "horizon": protocol.horizon})
                       for s in novel_specs]
    rounds: dict[str, int] = {}

    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain, domains=others,
                               order="random", order_seed=seed, horizon=protocol.horizon)
    cross = make_model("CrossDomainPGELLA", stream, hyperparams, protocol, seed)
    rounds["CrossDomainPGELLA"] = learn_until_all_seen(cross, protocol)
    novel_tasks = [stream.add_task(spec) for spec in novel_specs]
    rounds["CrossDomainPGELLA"] += learn_tasks_in_turn(cross, novel_tasks, protocol.novel_rounds)

    novel_stream = MultiDomainTaskStream(novel_specs, seed=seed, order="cycle")
    pgella = make_model("PGELLA", novel_stream, hyperparams, protocol, seed)
    rounds["PGELLA"] = learn_tasks_in_turn(pgella, list(novel_stream.tasks), protocol.novel_rounds)

    owner = make_model("PG", MultiDomainTaskStream(novel_specs, seed=seed), hyperparams, protocol, seed)
    _check_shared_learner([cross, pgella, owner])
    assert owner.task_stream is not None
    tasks = list(owner.task_stream.tasks)
    models: dict[str, CrossDomainPGELLA | None] = {"CrossDomainPGELLA": cross, "PGELLA": pgella, "PG": None}
    curves = _evaluate_tasks(models, owner, tasks, protocol, seed, on_task)
    return _seed_result(curves, models, tasks, rounds, start_time)
