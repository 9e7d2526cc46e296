"""
A novel domain met after the others: what the aligned start (``novel_domain_start="aligned"``) is worth.

    python -m sb3_xdomain.experiments.novel --seeds 30 --jobs 2 --out results/novel

For each seed s:

1. **The six domains as the novel domain.** For every domain D, ``CrossDomainPGELLA`` learns the suite of the
   other five (``make_suite_stream(suite_seed=s, tasks_per_domain=T, order_seed=s)`` without D, until every task was
   seen). Then ``--new-tasks`` tasks of D (the held-out tasks of :func:`~sb3_xdomain.experiments.heldout.
   heldout_specs`) are met, each as the first task of a group the model does not know.
2. **The acid families met first.** ``CrossDomainPGELLA`` learns the suite of all six domains; then new tasks of
   ``CP-acid`` and ``HC-acid`` (the domain seen through other coordinates, :mod:`sb3_xdomain.experiments.acid`) are
   met as a new group.

Every new task is scored after n ∈ ``--n-values`` of its trajectories, as in the held-out figure (one lifelong
round of n trajectories, ``model.adapt``; the same seed for every method; mean action on 100 start states):

- ``CrossDomainPGELLA``: the aligned start (``docs/alignment.md``): reward-free random-policy trajectories of the new
  task and of every learned task of each known domain (``novel_domain_kwargs``: 50 of 5 steps per task by default,
  counted in the model's timesteps, not in n) choose a source; its cost, read through the map, is solved on the
  new task's own reward-free model (``transfer="cost"``, or its prior is mapped, ``transfer="policy"``); n = 0 is
  that start. The model learned the known domains with the paper's start, so both of its starts meet the same
  knowledge;
- ``CrossDomainPGELLA-paper``: the same learned model with the paper's start (θ = 0, Ψ_g fitted to the first α_t);
- ``PG``: one base-learner step from θ = 0 on the same n trajectories;
- ``Oracle`` (acid families): the original domain's prior mapped through the true change of coordinates
  (``Θ' = [Θ M⁻¹, 0]``), then the same round.

Outputs (``OUT``): ``novel.csv`` (``domain,source,method,n_trajectories,return_mean,ci_low,ci_high,n_seeds``: the
mean over seeds of each seed's average over the domain's new tasks, 95 % Student-t interval; ``source`` is the
source the alignment chose most often for ``CrossDomainPGELLA``, the original domain for ``Oracle``, ``none``
otherwise), ``novel_paired.csv`` (method minus baseline, same seed and n), ``novel_sources.csv`` (how often each
source was chosen, with its mean alignment error), ``novel.md`` (the figures of issue 18) and ``run.json``. Each
finished seed is cached in ``OUT/seeds/novel_<s>.npz`` with a fingerprint of its settings.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time
from collections import Counter
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_xdomain.cdpgella.cdpgella import CrossDomainPGELLA
from sb3_xdomain.cdpgella.novel_domains import align_novel_task
from sb3_xdomain.common.suites import make_suite_stream
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task
from sb3_xdomain.envs.transformed import random_coordinates
from sb3_xdomain.experiments import cli
from sb3_xdomain.experiments.acid import family_factory
from sb3_xdomain.experiments.config import (
    check_n_values,
    hyperparams_of,
    make_protocol,
)
from sb3_xdomain.experiments.heldout import heldout_specs, mean_action_return
from sb3_xdomain.experiments.protocol import Protocol, learn_until_all_seen, make_model
from sb3_xdomain.experiments.results import atomic_path, t_interval, write_csv_atomic, write_text_atomic

#: The methods of ``novel.csv``; ``Oracle`` only on the acid families.
NOVEL_METHODS: tuple[str, ...] = ("CrossDomainPGELLA", "CrossDomainPGELLA-paper", "PG", "Oracle")
#: The acid families and the domain each is a view of.
ACID_FAMILIES: dict[str, str] = {"CP-acid": "CP", "HC-acid": "HC"}
N_VALUES: tuple[int, ...] = (0, 10, 20, 50)
HEADER = ("domain", "source", "method", "n_trajectories", "return_mean", "ci_low", "ci_high", "n_seeds")
PAIRED_HEADER = ("domain", "method", "baseline", "n_trajectories", "difference_mean", "ci_low", "ci_high", "n_seeds")
SOURCES_HEADER = ("domain", "source", "n_chosen", "n_tasks", "mean_error")
#: The paired differences written to ``novel_paired.csv``: (method, baseline).
PAIRS: tuple[tuple[str, str], ...] = (("CrossDomainPGELLA", "PG"), ("CrossDomainPGELLA", "CrossDomainPGELLA-paper"),
                                      ("CrossDomainPGELLA-paper", "PG"), ("Oracle", "PG"))
#: Issue 18's bound: the aligned start may trail the paper's by at most this share of the zero policy's |return|.
PAPER_MARGIN = 0.05


def _seed_of(*parts: int) -> int:
    return int(np.random.SeedSequence(list(parts)).generate_state(1)[0])


def _learned_model(seed: int, domains: Sequence[str], settings: dict[str, Any]) -> CrossDomainPGELLA:
    """CrossDomainPGELLA after the suite of ``domains`` (every task seen), learned with the paper's start for every
    group (so that both starts of the novel domain meet the same knowledge), then set to the aligned start."""
    protocol = Protocol(**{**settings["protocol"], "domains": tuple(domains)})
    config = {section: dict(values) for section, values in settings["hyperparams"].items()}
    config["CrossDomainPGELLA"]["new_task_start"] = "prior"
    config["CrossDomainPGELLA"]["novel_domain_start"] = "paper"
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=settings["tasks_per_domain"], domains=tuple(domains),
                               order="random", order_seed=seed, horizon=protocol.horizon)
    model = make_model("CrossDomainPGELLA", stream, config, protocol, seed)
    learn_until_all_seen(model, protocol)
    model.novel_domain_start = "aligned"
    return model


def _zero_start_learner(model: CrossDomainPGELLA, settings: dict[str, Any], seed: int) -> CrossDomainPGELLA:
    """``PG`` on the model's stream (no task learned: every new task starts from θ = 0)."""
    protocol = Protocol(**{**settings["protocol"], "domains": tuple(settings["protocol"]["domains"])})
    config = {section: dict(values) for section, values in settings["hyperparams"].items()}
    config["PG"]["new_task_start"] = "zero"
    assert model.task_stream is not None
    return make_model("PG", model.task_stream, config, protocol, seed)


def _policies(model: CrossDomainPGELLA, pg: CrossDomainPGELLA, task: Task, n: int, rng_seed: int,
              oracle: np.ndarray | None) -> dict[str, np.ndarray]:
    """Each method's policy on ``task`` after ``n`` trajectories drawn from ``rng_seed``."""
    policies = {"CrossDomainPGELLA": model.adapt(task, n, rng=rng_seed), "PG": pg.adapt(task, n, rng=rng_seed)}
    model.novel_domain_start = "paper"
    try:
        policies["CrossDomainPGELLA-paper"] = model.adapt(task, n, rng=rng_seed)
        if oracle is not None:
            model.initial_weights[task.name] = oracle
            try:
                policies["Oracle"] = model.adapt(task, n, rng=rng_seed)
            finally:
                del model.initial_weights[task.name]
    finally:
        model.novel_domain_start = "aligned"
    return policies


def _score_tasks(model: CrossDomainPGELLA, pg: CrossDomainPGELLA, tasks: Sequence[Task], seed: int, key: int,
                 settings: dict[str, Any], oracles: Sequence[np.ndarray] | None = None) -> dict[str, Any]:
    """``returns`` ``(n_methods, n_tasks, n_values)`` (NaN: no oracle), the chosen ``sources`` and their ``errors``."""
    n_values = settings["n_values"]
    returns = np.full((len(NOVEL_METHODS), len(tasks), len(n_values)), np.nan)
    sources, errors = [], []
    for j, task in enumerate(tasks):
        evaluation_seed = _seed_of(seed, key, j, 11)
        for position, n in enumerate(n_values):
            rng_seed = _seed_of(seed, key, j, n, 13)
            oracle = None if oracles is None else oracles[j]
            for method, weights in _policies(model, pg, task, n, rng_seed, oracle).items():
                returns[NOVEL_METHODS.index(method), j, position] = mean_action_return(model, task, weights,
                                                                                     evaluation_seed)
        # The alignment adapt(task, 0) made (the same generator: the model's, seeded, jumped ahead).
        start = align_novel_task(model, task, np.random.Generator(
            np.random.default_rng(_seed_of(seed, key, j, n_values[0], 13)).bit_generator.jumped()))
        sources.append(start.source or "none")
        errors.append(start.error)
    return {"returns": returns, "sources": sources, "errors": errors}


def _acid_tasks(model: CrossDomainPGELLA, seed: int, family: str, settings: dict[str, Any]
                ) -> tuple[list[Task], list[np.ndarray]]:
    """New tasks of an acid family (a new group) and the oracle start of each: the original's prior, mapped."""
    domain, horizon = ACID_FAMILIES[family], settings["protocol"]["horizon"]
    specs = heldout_specs(seed, settings["tasks_per_domain"], settings["new_tasks"], (domain,), horizon)
    state_dim = specs[0].make().unwrapped.state_dim
    coordinates = random_coordinates(state_dim, seed=_seed_of(seed, 23, len(family)))
    factories = [family_factory(spec, coordinates, settings["n_extra"], None) for spec in specs]
    probe = factories[0]()
    stream = MultiDomainTaskStream(seed=seed, max_observation_dim=probe.observation_space.shape[0],
                                   max_action_dim=probe.action_space.shape[0])
    tasks = [stream.add_task(factory, group=family, name=f"{family}-new{j}") for j, factory in enumerate(factories)]
    features = np.zeros((state_dim + int(model.policy.use_bias), state_dim + settings["n_extra"]
                         + int(model.policy.use_bias)))
    features[:state_dim, :state_dim] = np.linalg.inv(coordinates)
    if model.policy.use_bias:
        features[-1, -1] = 1.0
    prior = model.knowledge.prior_theta(domain)
    return tasks, [prior @ features for _ in tasks]


def run_novel_seed(seed: int, settings: dict[str, Any]) -> dict[str, Any]:
    """One seed: ``{domain: {"returns", "sources", "errors"}}`` for the six domains and the acid families."""
    start_time = time.perf_counter()
    domains = list(settings["protocol"]["domains"])
    out: dict[str, Any] = {}
    for position, domain in enumerate(settings["novel_domains"]):
        model = _learned_model(seed, [d for d in domains if d != domain], settings)
        specs = heldout_specs(seed, settings["tasks_per_domain"], settings["new_tasks"], (domain,),
                              settings["protocol"]["horizon"])
        tasks = list(MultiDomainTaskStream(specs, seed=seed).tasks)
        out[domain] = _score_tasks(model, _zero_start_learner(model, settings, seed), tasks, seed, position, settings)
    families = [f for f in settings["acid_families"] if ACID_FAMILIES[f] in domains]
    if families:
        model = _learned_model(seed, domains, settings)
        pg = _zero_start_learner(model, settings, seed)
        for position, family in enumerate(families):
            tasks, oracles = _acid_tasks(model, seed, family, settings)
            out[family] = _score_tasks(model, pg, tasks, seed, 100 + position, settings, oracles)
    return {"domains": out, "wall_time": time.perf_counter() - start_time}


# ---------------------------------------------------------------------------------------------------- cache
def _seed_path(out: pathlib.Path, seed: int) -> pathlib.Path:
    return out / "seeds" / f"novel_{seed}.npz"


def _run_and_cache(seed: int, settings: dict[str, Any], path: str, key: str) -> float:
    result = run_novel_seed(seed, settings)
    domains = result["domains"]
    meta = {"fingerprint": key, "wall_time": result["wall_time"], "domains": list(domains),
            "sources": {d: v["sources"] for d, v in domains.items()},
            "errors": {d: [float(e) for e in v["errors"]] for d, v in domains.items()}}
    arrays = {f"returns_{i}": v["returns"] for i, v in enumerate(domains.values())}
    with atomic_path(pathlib.Path(path)) as temporary:
        np.savez(temporary, meta=np.array(json.dumps(meta)), **arrays)
    return result["wall_time"]


def _load_seed(path: pathlib.Path, key: str) -> dict[str, Any] | None:
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            returns = [data[f"returns_{i}"] for i in range(len(meta["domains"]))]
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    if meta.get("fingerprint") != key:
        return None
    return {d: {"returns": r, "sources": meta["sources"][d], "errors": meta["errors"][d]}
            for d, r in zip(meta["domains"], returns, strict=True)}


# ---------------------------------------------------------------------------------------------------- tables
def per_domain(results: Sequence[dict[str, Any]]) -> dict[str, np.ndarray]:
    """``{domain: (n_seeds, n_methods, n_values)}``: each seed's mean over the domain's new tasks."""
    return {domain: np.stack([r[domain]["returns"].mean(axis=1) for r in results]) for domain in results[0]}


def chosen_sources(results: Sequence[dict[str, Any]]) -> dict[str, Counter]:
    """How often each source was chosen per domain (over seeds and new tasks)."""
    return {domain: Counter(s for r in results for s in r[domain]["sources"]) for domain in results[0]}


def novel_rows(returns: dict[str, np.ndarray], sources: dict[str, Counter],
               n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, values in returns.items():
        for m, method in enumerate(NOVEL_METHODS):
            if np.all(np.isnan(values[:, m])):
                continue
            mean, low, high = t_interval(values[:, m])
            source = {"CrossDomainPGELLA": sources[domain].most_common(1)[0][0],
                      "Oracle": ACID_FAMILIES.get(domain, "none")}.get(method, "none")
            rows.extend((domain, source, method, n, mean[p], low[p], high[p], values.shape[0])
                        for p, n in enumerate(n_values))
    return rows


def paired_rows(returns: dict[str, np.ndarray], n_values: Sequence[int]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, values in returns.items():
        for method, baseline in PAIRS:
            m, b = NOVEL_METHODS.index(method), NOVEL_METHODS.index(baseline)
            if np.all(np.isnan(values[:, m])):
                continue
            mean, low, high = t_interval(values[:, m] - values[:, b])
            rows.extend((domain, method, baseline, n, mean[p], low[p], high[p], values.shape[0])
                        for p, n in enumerate(n_values))
    return rows


def source_rows(results: Sequence[dict[str, Any]]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, counts in chosen_sources(results).items():
        pairs = [(s, e) for r in results for s, e in zip(r[domain]["sources"], r[domain]["errors"], strict=True)]
        for source, count in counts.most_common():
            errors = [e for s, e in pairs if s == source]
            rows.append((domain, source, count, len(pairs), float(np.nanmean(errors)) if errors else float("nan")))
    return rows


def _cell(values: np.ndarray) -> str:
    mean, low, high = (float(v) for v in t_interval(values))
    return f"{mean:+.1f} [{low:+.1f}, {high:+.1f}]"


def summary_markdown(returns: dict[str, np.ndarray], n_values: Sequence[int]) -> str:
    """The figures of issue 18, item 1: the acid families' zero-shot gain against the oracle's, the six domains'
    jumpstart over PG (n = 0 and 10) and the shortfall against the paper's start."""
    index = NOVEL_METHODS.index
    cd, paper, pg, oracle = (index(m) for m in NOVEL_METHODS)
    lines = ["| domain | n | CD − PG | CD − paper | (CD − paper)/|R_zero| | Oracle − PG |", "|---|---|---|---|---|---|"]
    zero_position = list(n_values).index(0) if 0 in n_values else None
    passes, acid_lines, worst = 0, [], {}
    for domain, values in returns.items():
        zero = np.abs(np.nanmean(values[:, pg, zero_position])) if zero_position is not None else np.nan
        ahead = []
        for p, n in enumerate(n_values):
            shortfall = float(np.nanmean(values[:, cd, p] - values[:, paper, p]) / zero)
            worst[domain] = min(worst.get(domain, np.inf), shortfall)
            has_oracle = not np.all(np.isnan(values[:, oracle, p]))
            lines.append(f"| {domain} | {n} | {_cell(values[:, cd, p] - values[:, pg, p])} | "
                         f"{_cell(values[:, cd, p] - values[:, paper, p])} | {shortfall:+.3f} | "
                         + (f"{_cell(values[:, oracle, p] - values[:, pg, p])} |" if has_oracle else "– |"))
            if n in (0, 10):
                ahead.append(float(t_interval(values[:, cd, p] - values[:, pg, p])[1]) > 0)
        if domain in ACID_FAMILIES and zero_position is not None:
            gain = float(np.mean(values[:, cd, zero_position] - values[:, pg, zero_position]))
            ceiling = float(np.mean(values[:, oracle, zero_position] - values[:, pg, zero_position]))
            low = float(t_interval(values[:, cd, zero_position] - values[:, pg, zero_position])[1])
            verdict = "met" if gain >= 0.5 * ceiling and low > 0 else "not met"
            acid_lines.append(f"- {domain}: zero-shot gain {gain:+.1f} (CI low {low:+.1f}), oracle's {ceiling:+.1f}: "
                              f"{gain / ceiling:.0%} of it — {verdict}")
        elif len(ahead) == 2 and all(ahead):
            passes += 1
    six = [d for d in returns if d not in ACID_FAMILIES]
    below = [d for d in six if worst[d] < -PAPER_MARGIN]
    lines += ["", "Acid families met first (gain ≥ 50 % of the oracle's, paired CI above zero):", *acid_lines,
              f"- six domains: jumpstart above PG at n = 0 and 10 (paired CI above zero) on {passes} of {len(six)} "
              f"(needed: 3); worse than the paper's start by > {PAPER_MARGIN:.0%} of |R_zero| on "
              f"{len(below)} ({', '.join(below) or 'none'})"]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------------------------------- main
def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.novel", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    cli.add_seed_arguments(parser, seeds=30)
    parser.add_argument("--tasks-per-domain", type=int, default=3, help="Tasks per known domain.")
    parser.add_argument("--new-tasks", type=int, default=3, help="New tasks per novel domain.")
    parser.add_argument("--n-values", type=int, nargs="+", default=list(N_VALUES), help="Trajectories seen.")
    parser.add_argument("--n-extra", type=int, default=2, help="Irrelevant features of the acid families.")
    cli.add_protocol_arguments(parser)
    parser.add_argument("--novel-domains", nargs="+", default=None, help="Met as novel (default: every domain).")
    parser.add_argument("--acid", nargs="*", default=list(ACID_FAMILIES), help="Acid families met first.")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.novel``."""
    args = make_parser().parse_args(argv)
    run = cli.start_command(args, argv)
    out, config = run.out, run.config
    protocol = make_protocol(config, n_trajectories=args.n_trajectories, domains=args.domains)
    check_n_values(args.n_values)
    unknown = set(args.acid) - set(ACID_FAMILIES)
    if unknown:
        raise SystemExit(f"--acid: unknown family {sorted(unknown)}; known: {list(ACID_FAMILIES)}.")
    settings = {"hyperparams": hyperparams_of(config), "protocol": protocol.as_dict(),
                "tasks_per_domain": args.tasks_per_domain, "new_tasks": args.new_tasks, "n_values": args.n_values,
                "n_extra": args.n_extra, "novel_domains": list(args.novel_domains or protocol.domains),
                "acid_families": list(args.acid), "methods": list(NOVEL_METHODS)}
    results, todo = cli.run_cached_seeds(run, args, "novel", settings, _seed_path, _load_seed, _run_and_cache,
                                     "novel-domain seeds")
    seeds = run.seeds
    returns = per_domain(results)  # type: ignore[arg-type]
    write_csv_atomic(out / "novel.csv", HEADER, novel_rows(returns, chosen_sources(results), args.n_values))  # type: ignore[arg-type]
    write_csv_atomic(out / "novel_paired.csv", PAIRED_HEADER, paired_rows(returns, args.n_values))
    write_csv_atomic(out / "novel_sources.csv", SOURCES_HEADER, source_rows(results))  # type: ignore[arg-type]
    summary = summary_markdown(returns, args.n_values)
    write_text_atomic(out / "novel.md", summary)
    run.write_record({"command": run.command, "seeds": seeds, "seeds_computed": todo, "settings": settings,
                      "wall_time_s": run.wall_time()})
    cli.report(summary, out, run.wall_time(), args.quiet)
    return 0


if __name__ == "__main__":
    sys.exit(main())
