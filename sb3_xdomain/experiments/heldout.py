"""
Held-out tasks: what the tasks a learner has met in a domain are worth on a *new* task of that domain.

    python -m sb3_xdomain.experiments.heldout --seeds 30 --jobs 2 --out results/heldout
    python -m sb3_xdomain.experiments.reproduce --figure heldout --seeds 30 --jobs 2 --out results   # the same

For each seed s and suite size T (``--suite-sizes``, default 3 — the paper's suite — and 10 tasks per domain):

1. Lifelong learning of the suite ``make_suite_stream(suite_seed=s, tasks_per_domain=T, order_seed=s)`` until every
   task was seen, by ``CrossDomainPGELLA`` and ``PGELLA`` started with ``new_task_start="prior"`` (a new task of a
   known domain starts from its domain's prior and is encoded towards it, ``docs/prior.md``), and by ``PG`` (no
   knowledge base), with the hyperparameters of ``hyperparams/reproduce.yml``.
2. ``--heldout-per-domain`` new tasks of each domain, drawn from the same parameter ranges (the tasks that follow
   the suite's in the domain's own random stream: never seen in the lifelong phase). For every
   n ∈ ``--n-values`` (default 0, 5, 10, 20, 50, 100) each method sees n trajectories of the new task and acts
   with the policy it then has:

   - ``CrossDomainPGELLA``, ``PGELLA``: one lifelong round of n trajectories from the prior
     (``model.adapt``: base-learner step, L/Ψ update, Lasso re-encoding); n = 0 is the prior itself (zero-shot);
   - ``PG``: one base-learner step from θ = 0 on n trajectories; n = 0 is the zero policy;
   - ``DomainMean``: the mean α_t of the domain's tasks learned by PG, no basis (the same at every n);
   - ``DomainMean-step``: one base-learner step from that mean on n trajectories (the configured learner's);
   - ``CrossDomainPGELLA-descriptor``: ``CrossDomainPGELLA`` whose knowledge base uses the tasks' descriptors
     (``descriptor_mode``, ``--descriptor-mode``; ``docs/prior.md``): n = 0 is the zero-shot policy of the new
     task's descriptor;
   - ``DomainMean-descriptor``: the ridge regression of the domain's α_t (learned by PG) on their descriptors, at
     the new task's (the control without a basis; the same at every n);
   - ``Own``: PG's base learner alone on the new task from θ = 0 for the lifelong phase's per-task budget (its
     rounds per task, rounded);
   - ``Reference``, ``Reference-mean``, ``Reference-descriptor``: the new task's LQR gain on its linearisation, the
     mean of the domain's suite tasks' LQR gains, and their descriptor regression (what descriptors are worth when
     the gains are exact).

   The n trajectories of a new task are drawn from one seed for every method (the same start states and noise,
   each around its own policy), and every policy is scored on the same 100 start states with its mean action.
3. The learning curves (``--curve-iterations`` base-learner iterations of N trajectories, stochastic returns as in
   Figure 2) of every new task from each start: the prior of ``CrossDomainPGELLA`` and ``PGELLA``, θ = 0
   (``PG``) and ``DomainMean``, on common random numbers.

Outputs (``OUT``): ``heldout.csv`` (suite size 3, or the first of ``--suite-sizes``) and ``heldout_T<T>.csv`` for
every suite size, columns ``domain,method,n_trajectories,return_mean,ci_low,ci_high,n_seeds``, the mean over seeds
of each seed's average over the domain's new tasks, 95 % Student-t interval over seeds; ``heldout_paired.csv``
(each method minus ``PG`` on the same seed and n, with its interval); ``heldout_descriptors.csv`` (at n = 0, how
much of the gap from ``DomainMean`` to ``Own`` each descriptor method closes, and ``Reference-descriptor`` of the
gap from ``Reference-mean`` to ``Reference``); ``heldout_catastrophes.csv`` (per method, the new tasks whose
zero-shot start scores below the zero policy by more than 10 % of its |return|); ``heldout_curves.csv``;
``heldout.png``; ``heldout.md``; ``run.json``. Each finished seed is cached in ``OUT/seeds/heldout_<s>.npz`` with
a fingerprint of its settings, so an interrupted run continues where it stopped.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.cdpgella import CrossDomainPGELLA
from sb3_xdomain.common.sampling import make_sampler
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task
from sb3_xdomain.envs import heldout_specs
from sb3_xdomain.experiments import cli
from sb3_xdomain.experiments.config import (
    check_n_values,
    hyperparams_of,
    make_protocol,
)
from sb3_xdomain.experiments.heldout_controls import descriptor_mean, own_policy, reference_policies
from sb3_xdomain.experiments.protocol import Protocol, learn_until_all_seen, make_model, policy_gradient_curves
from sb3_xdomain.experiments.results import (
    atomic_path,
    relative_gain,
    t_interval,
    write_csv_atomic,
    write_text_atomic,
)

#: The methods of ``heldout.csv``, in plotting order.
HELDOUT_METHODS: tuple[str, ...] = ("CrossDomainPGELLA", "PGELLA", "PG", "DomainMean", "DomainMean-step",
                                    "CrossDomainPGELLA-descriptor", "DomainMean-descriptor", "Own", "Reference",
                                    "Reference-mean", "Reference-descriptor")
#: The lifelong learners of each seed: method, ``new_task_start``, whether descriptors are used.
LIFELONG_METHODS: tuple[tuple[str, str, bool], ...] = (
    ("CrossDomainPGELLA", "prior", False), ("PGELLA", "prior", False), ("PG", "zero", False),
    ("CrossDomainPGELLA-descriptor", "prior", True),
)
#: ``descriptor_mode`` of ``CrossDomainPGELLA-descriptor`` (``"coupled"`` is measured in ``docs/prior.md``).
DESCRIPTOR_MODE = "zero_shot"
#: A new task's zero-shot start counts as a catastrophe below its zero policy's return by this share of |R_zero|.
CATASTROPHE_MARGIN = 0.1
#: The starts of the learning curves.
CURVE_STARTS: tuple[str, ...] = ("CrossDomainPGELLA", "PGELLA", "PG", "DomainMean")
N_VALUES: tuple[int, ...] = (0, 5, 10, 20, 50, 100)
HELDOUT_HEADER = ("domain", "method", "n_trajectories", "return_mean", "ci_low", "ci_high", "n_seeds")
PAIRED_HEADER = ("tasks_per_domain", "domain", "method", "baseline", "n_trajectories", "difference_mean", "ci_low",
                 "ci_high", "n_seeds")
DESCRIPTOR_HEADER = ("tasks_per_domain", "domain", "method", "gap_mean", "closed_mean", "ci_low", "ci_high",
                     "fraction_closed", "n_seeds")
CATASTROPHE_HEADER = ("tasks_per_domain", "domain", "method", "n_trajectories", "n_catastrophes", "n_tasks",
                      "worst_shortfall")
#: The zero-shot starts whose catastrophes are counted.
ZERO_SHOT_METHODS = ("CrossDomainPGELLA", "CrossDomainPGELLA-descriptor", "PGELLA", "DomainMean",
                     "DomainMean-descriptor", "Reference-mean", "Reference-descriptor")
CURVES_HEADER = ("tasks_per_domain", "domain", "method", "iteration", "mean", "ci_low", "ci_high", "n_seeds")
#: Start states every policy is scored on (mean action).
N_EVALUATION_STARTS = 100


@dataclass
class HeldoutSeedResult:
    """
    One seed's numbers.

    :param returns: ``(n_suite_sizes, n_methods, n_tasks, n_values)`` mean-action return after n trajectories.
    :param curves: ``(n_suite_sizes, n_starts, n_tasks, curve_iterations + 1)`` the learning curves.
    :param domains: The domain of each new task.
    :param wall_time: Seconds.
    """

    returns: np.ndarray
    curves: np.ndarray
    domains: list[str]
    wall_time: float


def mean_action_return(model: CrossDomainPGELLA, task: Task, weights: np.ndarray, seed: int) -> float:
    """The mean return of the mean action ``Θ x`` on ``N_EVALUATION_STARTS`` start states drawn from ``seed``."""
    sampler = make_sampler(task.env, model.horizon, model.policy.use_bias, task.name)
    batch = sampler.sample(weights, 0.0, N_EVALUATION_STARTS, np.random.default_rng(seed))
    return float(np.mean(batch.returns))


def _lifelong_models(seed: int, hyperparams: dict[str, dict[str, Any]], protocol: Protocol,
                     tasks_per_domain: int, descriptor_mode: str = DESCRIPTOR_MODE) -> dict[str, CrossDomainPGELLA]:
    models = {}
    for method, start, descriptors in LIFELONG_METHODS:
        algorithm = method.removesuffix("-descriptor")
        config = {section: dict(values) for section, values in hyperparams.items()}
        if not (start == "prior" and config[algorithm].get("new_task_start") in ("cautious", "model")):
            config[algorithm]["new_task_start"] = start  # a configured cautious or model start stands in for the prior
        config[algorithm]["descriptor_mode"] = descriptor_mode if descriptors else "off"
        stream = _suite(seed, protocol, tasks_per_domain)
        models[method] = make_model(algorithm, stream, config, protocol, seed)
        learn_until_all_seen(models[method], protocol)
        unseen = sorted(set(protocol.domains) - set(models[method].knowledge.groups))
        if unseen:  # the domain means (and every prior) of those domains would not exist
            raise RuntimeError(f"seed {seed}: the lifelong phase ({protocol.max_rounds} rounds at most) ended before "
                             f"{method} met a task of {unseen}; raise --rounds-cap or leave it out.")
    return models


def _suite(seed: int, protocol: Protocol, tasks_per_domain: int) -> MultiDomainTaskStream:
    from sb3_xdomain.common.suites import make_suite_stream

    return make_suite_stream(suite_seed=seed, tasks_per_domain=tasks_per_domain, domains=protocol.domains,
                             order="random", order_seed=seed, horizon=protocol.horizon)


def _policies_after(models: dict[str, CrossDomainPGELLA], task: Task, n: int, rng_seed: int) -> dict[str, np.ndarray]:
    """Each method's policy on ``task`` after ``n`` trajectories of it, all drawn from ``rng_seed`` (``Own`` and
    the two domain means do not depend on ``n``; ``run_heldout_seed`` adds ``Own``)."""
    pg = models["PG"]
    policies = {method: models[method].adapt(task, n, rng=rng_seed) for method, _, _ in LIFELONG_METHODS}
    policies["DomainMean-descriptor"] = descriptor_mean(pg, task)
    prior = pg.knowledge.prior_theta(task.group)
    policies["DomainMean"] = prior
    # The same PG learner, started from the domain mean instead of θ = 0.
    pg.new_task_start = "prior"
    try:
        policies["DomainMean-step"] = pg.adapt(task, n, rng=rng_seed)
    finally:
        pg.new_task_start = "zero"
    return policies


def run_heldout_seed(
    seed: int,
    hyperparams: dict[str, dict[str, Any]],
    protocol: Protocol,
    suite_sizes: Sequence[int] = (3, 10),
    heldout_per_domain: int = 3,
    n_values: Sequence[int] = N_VALUES,
    curve_iterations: int = 30,
    descriptor_mode: str = DESCRIPTOR_MODE,
) -> HeldoutSeedResult:
    """The held-out figure for one seed (see the module docstring)."""
    start_time = time.perf_counter()
    returns, curves, domains = [], [], []
    for tasks_per_domain in suite_sizes:
        models = _lifelong_models(seed, hyperparams, protocol, tasks_per_domain, descriptor_mode)
        specs = heldout_specs(seed, tasks_per_domain, heldout_per_domain, protocol.domains, protocol.horizon)
        tasks = list(MultiDomainTaskStream(specs, seed=seed).tasks)
        domains = [task.group for task in tasks]
        owner = models["CrossDomainPGELLA"]
        visits = models["PG"].knowledge.visits
        own_iterations = max(1, round(sum(visits.values()) / len(visits)))  # the lifelong phase's per-task budget
        size_returns = np.empty((len(HELDOUT_METHODS), len(tasks), len(n_values)))
        starts, samplers, seeds = [], [], []
        for j, task in enumerate(tasks):
            evaluation_seed = int(np.random.SeedSequence([seed, tasks_per_domain, j, 11]).generate_state(1)[0])
            own_seed = int(np.random.SeedSequence([seed, tasks_per_domain, j, 19]).generate_state(1)[0])
            own = {"Own": own_policy(models["PG"], task, own_iterations, own_seed),
                   **reference_policies(models["PG"], task)}
            for position, n in enumerate(n_values):
                rng_seed = int(np.random.SeedSequence([seed, tasks_per_domain, j, n, 13]).generate_state(1)[0])
                policies = {**_policies_after(models, task, n, rng_seed), **own}
                for m, method in enumerate(HELDOUT_METHODS):
                    size_returns[m, j, position] = mean_action_return(owner, task, policies[method], evaluation_seed)
            sampler = make_sampler(task.env, owner.horizon, owner.policy.use_bias, task.name)
            curve_seed = int(np.random.SeedSequence([seed, tasks_per_domain, j, 17]).generate_state(1)[0])
            for method in CURVE_STARTS:
                source = "PG" if method == "DomainMean" else method
                start = models[source].knowledge.prior_theta(task.group) if method == "DomainMean" else None
                starts.append(models[source].adapt(task, 0) if start is None else start)
                samplers.append(sampler)
                seeds.append(curve_seed)
        size_curves = policy_gradient_curves(samplers, owner.base_learner, starts, owner.policy.current_sigma,
                                             curve_iterations, protocol.n_trajectories, seeds)
        returns.append(size_returns)
        curves.append(size_curves.reshape(len(tasks), len(CURVE_STARTS), -1).transpose(1, 0, 2))
    return HeldoutSeedResult(returns=np.stack(returns), curves=np.stack(curves), domains=domains,
                             wall_time=time.perf_counter() - start_time)


# ---------------------------------------------------------------------------------------------------- cache
def _seed_path(out: pathlib.Path, seed: int) -> pathlib.Path:
    return out / "seeds" / f"heldout_{seed}.npz"


def _save_seed(path: pathlib.Path, result: HeldoutSeedResult, key: str) -> None:
    meta = {"domains": result.domains, "wall_time": result.wall_time, "fingerprint": key}
    with atomic_path(path) as temporary:
        np.savez(temporary, returns=result.returns, curves=result.curves, meta=np.array(json.dumps(meta)))


def _load_seed(path: pathlib.Path, key: str) -> HeldoutSeedResult | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            returns, curves = data["returns"], data["curves"]
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    if meta.get("fingerprint") != key:
        return None
    return HeldoutSeedResult(returns=returns, curves=curves, domains=meta["domains"], wall_time=meta["wall_time"])


def _run_and_cache(seed: int, settings: dict[str, Any], path: str, key: str) -> float:
    protocol = Protocol(**{**settings["protocol"], "domains": tuple(settings["protocol"]["domains"])})
    result = run_heldout_seed(seed, settings["hyperparams"], protocol, settings["suite_sizes"],
                              settings["heldout_per_domain"], settings["n_values"], settings["curve_iterations"],
                              settings["descriptor_mode"])
    _save_seed(pathlib.Path(path), result, key)
    return result.wall_time


# ---------------------------------------------------------------------------------------------------- tables
def _per_domain(results: Sequence[HeldoutSeedResult], array: str) -> dict[str, np.ndarray]:
    """``{domain: (n_seeds, n_suite_sizes, n_methods, ...)}``: each seed's mean over the domain's new tasks."""
    domains = results[0].domains
    out = {}
    for domain in dict.fromkeys(domains):
        columns = [j for j, d in enumerate(domains) if d == domain]
        out[domain] = np.stack([getattr(r, array)[:, :, columns].mean(axis=2) for r in results])
    return out


def heldout_rows(returns: dict[str, np.ndarray], size_index: int, n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, values in returns.items():
        mean, low, high = t_interval(values[:, size_index])
        for m, method in enumerate(HELDOUT_METHODS):
            for position, n in enumerate(n_values):
                rows.append((domain, method, n, mean[m, position], low[m, position], high[m, position],
                             values.shape[0]))
    return rows


def paired_rows(returns: dict[str, np.ndarray], suite_sizes: Sequence[int],
                n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    baseline = HELDOUT_METHODS.index("PG")
    rows = []
    for s, size in enumerate(suite_sizes):
        for domain, values in returns.items():
            difference = values[:, s] - values[:, s, baseline : baseline + 1]
            mean, low, high = t_interval(difference)
            for m, method in enumerate(HELDOUT_METHODS):
                if m == baseline:
                    continue
                for position, n in enumerate(n_values):
                    rows.append((size, domain, method, "PG", n, mean[m, position], low[m, position],
                                 high[m, position], values.shape[0]))
    return rows


def descriptor_rows(returns: dict[str, np.ndarray], suite_sizes: Sequence[int],
                    n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    """Zero-shot (n = 0): how much of the gap from ``DomainMean`` to ``Own`` each descriptor method closes (for
    ``Reference-descriptor``: from ``Reference-mean`` to ``Reference``); ``closed_mean`` with its paired interval
    over seeds, ``fraction_closed = closed_mean / gap_mean``."""
    if 0 not in n_values:
        return []
    position = list(n_values).index(0)
    learned = ("DomainMean", "Own", ("CrossDomainPGELLA-descriptor", "DomainMean-descriptor", "CrossDomainPGELLA"))
    exact = ("Reference-mean", "Reference", ("Reference-descriptor",))
    rows = []
    for s, size in enumerate(suite_sizes):
        for domain, values in returns.items():
            for start, target, methods in (learned, exact):
                base = values[:, s, HELDOUT_METHODS.index(start), position]
                gap = float(np.mean(values[:, s, HELDOUT_METHODS.index(target), position] - base))
                rows.extend(_closed_rows(values[:, s, :, position], base, gap, methods, size, domain))
    return rows


def _closed_rows(values: np.ndarray, base: np.ndarray, gap: float, methods: Sequence[str], size: int,
                 domain: str) -> list[tuple[Any, ...]]:
    rows = []
    for method in methods:
        closed = values[:, HELDOUT_METHODS.index(method)] - base
        mean, low, high = (float(v) for v in t_interval(closed))
        rows.append((size, domain, method, gap, mean, low, high, mean / gap if gap else float("nan"), values.shape[0]))
    return rows


def catastrophe_rows(results: Sequence[HeldoutSeedResult], suite_sizes: Sequence[int],
                     n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    """New tasks whose policy, zero-shot (n = 0) and after the first round (the smallest n > 0), scores below the
    zero policy's return by more than :data:`CATASTROPHE_MARGIN` of its magnitude, per method; ``worst_shortfall``
    in units of |R_zero|."""
    if 0 not in n_values:
        return []
    zero_position = list(n_values).index(0)
    positive = [n for n in n_values if n > 0]
    positions = [zero_position] + ([list(n_values).index(min(positive))] if positive else [])
    zero_index = HELDOUT_METHODS.index("PG")
    domains = results[0].domains
    rows = []
    for s, size in enumerate(suite_sizes):
        for domain in dict.fromkeys(domains):
            columns = [j for j, d in enumerate(domains) if d == domain]
            zero = np.concatenate([r.returns[s, zero_index, columns, zero_position] for r in results])
            for position in dict.fromkeys(positions):
                for method in ZERO_SHOT_METHODS:
                    start = np.concatenate([r.returns[s, HELDOUT_METHODS.index(method), columns, position]
                                            for r in results])
                    shortfall = -relative_gain(start, zero)
                    rows.append((size, domain, method, n_values[position], int(np.sum(shortfall > CATASTROPHE_MARGIN)),
                                 shortfall.size, float(shortfall.max())))
    return rows


def curve_rows(curves: dict[str, np.ndarray], suite_sizes: Sequence[int]) -> list[tuple[Any, ...]]:
    rows = []
    for s, size in enumerate(suite_sizes):
        for domain, values in curves.items():
            mean, low, high = t_interval(values[:, s])
            for m, method in enumerate(CURVE_STARTS):
                for iteration in range(mean.shape[1]):
                    rows.append((size, domain, method, iteration, mean[m, iteration], low[m, iteration],
                                 high[m, iteration], values.shape[0]))
    return rows


def summary_markdown(returns: dict[str, np.ndarray], suite_sizes: Sequence[int], n_values: Sequence[int]) -> str:
    """Per suite size: mean-action return of each method after n = 0 and n = 10 trajectories, and CD − PG."""
    lines = []
    pg = HELDOUT_METHODS.index("PG")
    shown = [n for n in (0, 10) if n in n_values]
    for s, size in enumerate(suite_sizes):
        lines.append(f"### {size} tasks per domain in the lifelong phase (mean-action return on new tasks)\n")
        header = ["domain"] + [f"{method} n={n}" for n in shown for method in HELDOUT_METHODS]
        lines.append("| " + " | ".join(header) + " |")
        lines.append("|" + "---|" * len(header))
        for domain, values in returns.items():
            mean = t_interval(values[:, s])[0]
            difference = t_interval(values[:, s] - values[:, s, pg : pg + 1])
            cells = [domain]
            for n in shown:
                position = list(n_values).index(n)
                for m in range(len(HELDOUT_METHODS)):
                    cell = f"{mean[m, position]:.0f}"
                    if m != pg:
                        cell += f" ({difference[0][m, position]:+.0f} [{difference[1][m, position]:+.0f}, " \
                                f"{difference[2][m, position]:+.0f}])"
                    cells.append(cell)
            lines.append("| " + " | ".join(cells) + " |")
        lines.append("")
    lines.append("In brackets: the paired difference to PG after the same n trajectories, 95 % t-interval over seeds.")
    return "\n".join(lines) + "\n"


def plot_heldout(returns: dict[str, np.ndarray], n_values: Sequence[int], n_seeds: int,
                 path: str | pathlib.Path) -> None:
    """One panel per domain: mean-action return after n trajectories of the new task, per method (suite size 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    domains = list(returns)
    fig, axes = plt.subplots(1, len(domains), figsize=(3.2 * len(domains), 3.2), squeeze=False)
    positions = np.arange(len(n_values))
    handles = {}
    for ax, domain in zip(axes[0], domains, strict=True):
        mean, low, high = t_interval(returns[domain][:, 0])
        for m, method in enumerate(HELDOUT_METHODS):
            (line,) = ax.plot(positions, mean[m], marker="o", ms=3, label=method)
            ax.fill_between(positions, low[m], high[m], alpha=0.15, color=line.get_color())
            handles[method] = line
        ax.set_title(domain)
        ax.set_xticks(positions, [str(n) for n in n_values])
        ax.set_xlabel("trajectories of the new task")
    axes[0][0].set_ylabel("mean-action return (higher is better)")
    note = f"bands: 95 % t-interval over {n_seeds} seeds" + (" — too few seeds to trust" if n_seeds < 10 else "")
    fig.legend(list(handles.values()), list(handles), loc="upper center", ncol=len(handles), fontsize=8)
    fig.text(0.5, 0.01, note, ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 0.9))
    with atomic_path(path) as temporary:
        fig.savefig(temporary, dpi=110, format="png")
    plt.close(fig)


# ---------------------------------------------------------------------------------------------------- main
def _write_run_info(path: pathlib.Path, run_info: dict[str, Any]) -> None:
    """``run.json``: this run's record, kept under ``"heldout"`` beside what ``reproduce`` wrote in the same folder."""
    record: dict[str, Any] = {}
    if path.exists():
        try:
            record = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            record = {}
    record["heldout"] = run_info
    record.setdefault("wall_time_s", run_info["wall_time_s"])
    write_text_atomic(path, json.dumps(record, indent=2, default=str))


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.heldout", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_seed_arguments(parser, seeds=30)
    parser.add_argument("--suite-sizes", type=int, nargs="+", default=[3, 10],
                        help="Tasks per domain in the lifelong phase.")
    parser.add_argument("--heldout-per-domain", type=int, default=3, help="New tasks per domain.")
    parser.add_argument("--n-values", type=int, nargs="+", default=list(N_VALUES),
                        help="Trajectories of the new task each method sees (0: zero-shot).")
    parser.add_argument("--curve-iterations", type=int, default=30, help="Iterations of the curves from each start.")
    parser.add_argument("--descriptor-mode", choices=("zero_shot", "coupled"), default=DESCRIPTOR_MODE,
                        help="descriptor_mode of CrossDomainPGELLA-descriptor (docs/prior.md).")
    parser.add_argument("--rounds-cap", type=int, default=None, help="At most this many lifelong rounds.")
    cli.add_protocol_arguments(parser)
    parser.add_argument("--no-plots", action="store_true", help="Skip heldout.png.")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.heldout`` (and ``reproduce --figure heldout``)."""
    from sb3_xdomain.experiments.provenance import git_revision, package_versions

    args = make_parser().parse_args(argv)
    run = cli.start_command(args, argv)
    out, config = run.out, run.config
    protocol = make_protocol(config, max_rounds=args.rounds_cap, n_trajectories=args.n_trajectories,
                             domains=args.domains)
    check_n_values(args.n_values)
    settings = {"hyperparams": hyperparams_of(config), "protocol": protocol.as_dict(),
                "suite_sizes": list(args.suite_sizes), "heldout_per_domain": args.heldout_per_domain,
                "n_values": list(args.n_values), "curve_iterations": args.curve_iterations,
                "methods": list(HELDOUT_METHODS), "descriptor_mode": args.descriptor_mode}
    results, todo = cli.run_cached_seeds(run, args, "heldout", settings, _seed_path, _load_seed, _run_and_cache,
                                     "held-out seeds")
    seeds = run.seeds
    returns = _per_domain(results, "returns")  # type: ignore[arg-type]
    curves = _per_domain(results, "curves")  # type: ignore[arg-type]
    for s, size in enumerate(args.suite_sizes):
        rows = heldout_rows(returns, s, args.n_values)
        write_csv_atomic(out / f"heldout_T{size}.csv", HELDOUT_HEADER, rows)
        if s == 0:
            write_csv_atomic(out / "heldout.csv", HELDOUT_HEADER, rows)
    write_csv_atomic(out / "heldout_paired.csv", PAIRED_HEADER, paired_rows(returns, args.suite_sizes, args.n_values))
    write_csv_atomic(out / "heldout_curves.csv", CURVES_HEADER, curve_rows(curves, args.suite_sizes))
    write_csv_atomic(out / "heldout_descriptors.csv", DESCRIPTOR_HEADER,
                     descriptor_rows(returns, args.suite_sizes, args.n_values))
    write_csv_atomic(out / "heldout_catastrophes.csv", CATASTROPHE_HEADER,
                     catastrophe_rows(results, args.suite_sizes, args.n_values))  # type: ignore[arg-type]
    summary = summary_markdown(returns, args.suite_sizes, args.n_values)
    write_text_atomic(out / "heldout.md", summary)
    if not args.no_plots:
        plot_heldout(returns, args.n_values, len(seeds), out / "heldout.png")
    wall_time = run.wall_time()
    run_info = {"command": run.command, "seeds": seeds,
                "jobs": args.jobs, "settings": settings, "seeds_computed": todo, "versions": package_versions(),
                "git": git_revision(), "wall_time_s": wall_time,
                "seed_wall_time_s": {str(s): r.wall_time for s, r in zip(seeds, results, strict=True)},  # type: ignore[union-attr]
                "returns": "mean-action return on 100 fixed start states of each new task"}
    _write_run_info(out / "run.json", run_info)
    cli.report(summary, out, wall_time, args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
