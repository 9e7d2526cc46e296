"""
The base learners at equal samples: each learner alone on the first task of each domain.

    python -m sb3_xdomain.experiments.learners --seeds 1000-1004 --learner enac --learner "trnac:max_kl=0.05"

For each suite seed s and each domain, the first task of ``make_paper_suite(seed=s)`` (horizon 50) is learned by
each learner from θ = 0 for ``--rounds`` rounds of ``--n-trajectories`` trajectories (one ``learner.sample`` and one
``learner.step`` per round, the exploration σ of a learner that learns it carried from round to round as
:class:`~sb3_xdomain.CrossDomainPGELLA` does), and the final θ is scored on 100 fixed start states with the mean
action (:func:`batch_return`, the start states of ``compare``), next to the zero policy. A learner is written
``NAME[:key=value,...]`` with NAME a key of ``sb3_xdomain.cdpgella.cdpgella.BASE_LEARNERS`` and the values read
as Python literals or else as strings (``trnac:max_kl=0.05,estimator=fisher``). Prints a markdown table
(domain × learner, mean over the seeds) and, with ``--out``, writes one CSV row per seed, domain and learner.

    python -m sb3_xdomain.experiments.learners --seeds 1000-1004 --lifelong "trnac:max_kl=0.1"

runs the learner inside CrossDomainPGELLA instead (:func:`lifelong_check`).
"""

from __future__ import annotations

import argparse
import ast
import pathlib
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from sb3_xdomain.common.sampling import make_sampler, policy_features
from sb3_xdomain.experiments.compare import batch_return  # the same 100 start states as the comparison
from sb3_xdomain.experiments.results import relative_gain
from sb3_xdomain.learners import BaseLearner
from sb3_xdomain.learners.natural_gradient import sampling_sigma


def linear_actor(weights: np.ndarray, use_bias: bool) -> Callable[[np.ndarray], np.ndarray]:
    """The mean action ``Θ x`` of the linear policy, as ``observations -> actions``."""
    return lambda observation: policy_features(observation, use_bias) @ weights.T


DEFAULT_LEARNERS = ("enac:learning_rate=0.025668225990466444",)
#: The column of sb3-contrib's ``ARS("LinearPolicy")`` with its defaults, measured beside the learners.
SB3_CONTRIB_ARS = "ARS (sb3-contrib)"


def _literal(text: str) -> Any:
    """A Python literal, or the text itself (``estimator=fisher`` needs no quotes)."""
    try:
        return ast.literal_eval(text)
    except (ValueError, SyntaxError):
        return text


def parse_kwargs(text: str) -> dict[str, Any]:
    """``"key=value,key=value"`` as a dict, the values read by :func:`_literal`."""
    kwargs = {}
    for item in filter(None, text.split(",")):
        key, _, value = item.partition("=")
        kwargs[key.strip()] = _literal(value.strip())
    return kwargs


def parse_learner(text: str) -> tuple[str, Callable[[], BaseLearner]]:
    """``"NAME[:key=value,...]"`` as (the text, a factory of the learner)."""
    from sb3_xdomain.learners import BASE_LEARNERS

    name, _, rest = text.partition(":")
    if name not in BASE_LEARNERS:
        raise ValueError(f"unknown learner {name!r}; one of {sorted(BASE_LEARNERS)}")
    kwargs = parse_kwargs(rest)
    learner_class = BASE_LEARNERS[name]
    return text, lambda: learner_class(**kwargs)


def run_learner(
    spec: Any,
    learner: BaseLearner,
    rounds: int = 4,
    n_trajectories: int = 100,
    sigma: float = 1.0,
    seed: int = 0,
    use_bias: bool = False,
) -> dict[str, Any]:
    """
    ``rounds`` rounds of ``learner`` on one task from θ = 0; the mean-action return of the final θ.

    :param spec: the task (a :class:`~sb3_xdomain.envs.TaskSpec`, its ``make()`` gives the environment)
    :param learner: the base learner
    :param rounds: the rounds (one sample and one step each)
    :param n_trajectories: the trajectories per round
    :param sigma: the initial exploration σ (the algorithm's ``sigma``)
    :param seed: the seed of the sampling
    :param use_bias: append the bias feature (the policy's ``use_bias``)
    :return: ``final`` and ``zero`` (mean-action returns on 100 fixed start states), ``steps``, the final ``sigma``
        and each round's batch mean return ``batch_returns``
    """
    env = spec.make()
    sampler = make_sampler(env, None, use_bias, spec.name)
    n_a = env.action_space.shape[0]
    n_x = env.observation_space.shape[0] + int(use_bias)
    theta = np.zeros((n_a, n_x))
    task_sigma: float | np.ndarray = sigma
    learner.sigma_reference = sigma
    rng = np.random.default_rng(seed)
    steps, batch_returns = 0, []
    for _ in range(rounds):
        batch = learner.sample(sampler, theta, task_sigma, n_trajectories, rng)
        result = learner.step(theta, task_sigma, batch)
        theta = result.alpha.reshape(n_a, n_x)
        if result.sigma is not None:
            task_sigma = sampling_sigma(result.sigma)
        steps += int(batch.valid.sum())
        batch_returns.append(result.mean_return)
    return {
        "final": batch_return(env, linear_actor(theta, use_bias)),
        "zero": batch_return(env, linear_actor(np.zeros_like(theta), use_bias)),
        "steps": steps,
        "sigma": np.atleast_1d(np.asarray(task_sigma, dtype=np.float64)).tolist(),
        "batch_returns": batch_returns,
    }


def first_tasks(seed: int, horizon: int = 50) -> list[Any]:
    """The first task of each domain of the paper suite of ``seed``, with horizon ``horizon``."""
    from sb3_xdomain.envs import make_paper_suite

    specs = make_paper_suite(seed=seed, tasks_per_domain=1)
    return [type(s)(s.name, s.domain, s.env_id, {**s.kwargs, "horizon": horizon}) for s in specs]


def sb3_contrib_ars(spec: Any, steps: int, seed: int) -> dict[str, Any]:
    """sb3-contrib's ``ARS("LinearPolicy")`` with its defaults on one task alone for ``steps`` environment steps
    (``experiments.single_task``, as ``compare`` runs it): the mean-action return of its policy when it had spent
    them, on the same start states as :func:`run_learner`'s."""
    from sb3_xdomain.experiments.single_task import learn_alone

    history = learn_alone("ARS", spec, steps, seed)
    spent = [row for row in history if row[0] <= steps]
    return {"final": spent[-1][1], "zero": history[0][1], "steps": int(spent[-1][0]), "sigma": [],
            "batch_returns": []}


def compare_learners(
    learners: Sequence[str], seeds: Sequence[int], rounds: int = 4, n_trajectories: int = 100, sigma: float = 1.0,
    with_sb3_contrib: bool = True,
) -> list[dict[str, Any]]:
    """One row per seed, domain and learner (see :func:`run_learner`); the learners given as ``NAME[:k=v,...]``;
    with ``with_sb3_contrib`` also sb3-contrib's ARS at the same steps (:func:`sb3_contrib_ars`)."""
    factories = [parse_learner(text) for text in learners]
    rows = []
    for seed in seeds:
        for spec in first_tasks(seed):
            for text, factory in factories:
                outcome = run_learner(spec, factory(), rounds, n_trajectories, sigma, seed=seed)
                rows.append({"seed": seed, "domain": spec.domain, "task": spec.name, "learner": text, **outcome})
            if with_sb3_contrib:
                outcome = sb3_contrib_ars(spec, rounds * n_trajectories * spec.kwargs["horizon"], seed)
                rows.append({"seed": seed, "domain": spec.domain, "task": spec.name, "learner": SB3_CONTRIB_ARS,
                             **outcome})
    return rows


def summary_table(rows: Sequence[dict[str, Any]]) -> str:
    """Markdown: the mean final return over the seeds per domain (rows) and learner (columns), and the zero policy."""
    domains = list(dict.fromkeys(row["domain"] for row in rows))
    learners = list(dict.fromkeys(row["learner"] for row in rows))
    header = ["domain", "zero", *learners]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for domain in domains:
        mine = [row for row in rows if row["domain"] == domain]
        zero = np.mean([row["zero"] for row in mine if row["learner"] == learners[0]])
        cells = [domain, f"{zero:.0f}"]
        for learner in learners:
            cells.append(f"{np.mean([row['final'] for row in mine if row['learner'] == learner]):.0f}")
        lines.append("| " + " | ".join(cells) + " |")
    # One score across domains: the mean over domains of (final − zero) / |zero|, the improvement over θ = 0.
    cells = ["gain", ""]
    for learner in learners:
        gains = [
            relative_gain(row["final"], row["zero"]) for row in rows if row["learner"] == learner
        ]
        cells.append(f"{100 * np.mean(gains):+.0f} %")
    lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def lifelong_check(
    seed: int, common: dict[str, Any] | None = None, method: str = "CrossDomainPGELLA"
) -> list[dict[str, Any]]:
    """
    The learner inside the lifelong algorithm: ``method`` with ``hyperparams/reproduce.yml`` (its ``common``
    section updated with ``common``, e.g. ``{"base_learner": "trnac", "base_learner_kwargs": {...}}``) learns
    ``make_suite_stream(suite_seed=seed)`` until every task was seen; then θ_t of the first task of each domain is
    scored with the mean action on the fixed start states, next to the zero policy.

    :return: one row per domain: ``task``, ``visits`` (lifelong rounds on it), ``theta`` and ``zero`` returns
    """
    from sb3_xdomain.common.suites import make_suite_stream
    from sb3_xdomain.experiments.config import hyperparams_of, load_config, make_protocol
    from sb3_xdomain.experiments.protocol import learn_until_all_seen, make_model

    config = load_config()
    config["common"].update(common or {})
    protocol = make_protocol(config)
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain,
                               domains=protocol.domains, horizon=protocol.horizon)
    visits: dict[str, int] = {}
    model = make_model(method, stream, hyperparams_of(config), protocol, seed)
    collect = model.collect_round

    def counting(task: Any) -> dict[str, Any]:
        visits[task.name] = visits.get(task.name, 0) + 1
        return collect(task)

    model.collect_round = counting  # type: ignore[method-assign]
    learn_until_all_seen(model, protocol)
    rows = []
    for spec in first_tasks(seed, protocol.horizon):
        if spec.domain not in protocol.domains:
            continue
        env = spec.make()
        theta = model.transferred_weights(spec.name)
        use_bias = model.policy.use_bias
        rows.append({
            "seed": seed, "domain": spec.domain, "task": spec.name, "visits": visits.get(spec.name, 0),
            "theta": batch_return(env, linear_actor(theta, use_bias)),
            "zero": batch_return(env, linear_actor(np.zeros_like(theta), use_bias)),
            "sigma": model.learned_sigma(spec.name),
        })
    return rows


def _seeds(text: str) -> list[int]:
    seeds: list[int] = []
    for part in text.split(","):
        low, _, high = part.partition("-")
        seeds.extend(range(int(low), int(high or low) + 1))
    return seeds


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default="1000-1004", help="suite seeds, e.g. 1000-1004 or 0-4,7")
    parser.add_argument("--learner", action="append", help="NAME[:key=value,...], repeatable")
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--n-trajectories", type=int, default=100)
    parser.add_argument("--sigma", type=float, default=1.0)
    parser.add_argument("--no-sb3-contrib", action="store_true", help="skip sb3-contrib's ARS column")
    parser.add_argument("--out", type=pathlib.Path, default=None, help="write learners.csv here")
    parser.add_argument("--lifelong", default=None, metavar="NAME[:k=v,...]",
                        help="instead: this learner inside CrossDomainPGELLA (lifelong_check) on --seeds")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.lifelong is not None:
        name, _, rest = args.lifelong.partition(":")
        kwargs = parse_kwargs(rest)
        common: dict[str, Any] = {"base_learner": name, "base_learner_kwargs": kwargs, "sigma": args.sigma}
        if name == "enac" and "learning_rate" in kwargs:  # the yml's eNAC step is the model's learning_rate
            common["learning_rate"] = kwargs.pop("learning_rate")
        lifelong = [row for seed in _seeds(args.seeds) for row in lifelong_check(seed, common)]
        print("| domain | visits | zero | θ_t |\n|---|---|---|---|")
        for domain in dict.fromkeys(row["domain"] for row in lifelong):
            mine = [row for row in lifelong if row["domain"] == domain]
            print(f"| {domain} | {np.mean([r['visits'] for r in mine]):.1f} | {np.mean([r['zero'] for r in mine]):.0f} "
                  f"| {np.mean([r['theta'] for r in mine]):.0f} |")
        print(f"\n{len(lifelong)} rows in {time.perf_counter() - start:.0f} s", file=sys.stderr)
        return
    rows = compare_learners(args.learner or list(DEFAULT_LEARNERS), _seeds(args.seeds), args.rounds,
                            args.n_trajectories, args.sigma, with_sb3_contrib=not args.no_sb3_contrib)
    print(summary_table(rows))
    print(f"\n{len(rows)} runs in {time.perf_counter() - start:.0f} s", file=sys.stderr)
    if args.out is not None:
        import csv

        args.out.mkdir(parents=True, exist_ok=True)
        with open(args.out / "learners.csv", "w", newline="") as handle:
            fields = ["seed", "domain", "task", "learner", "final", "zero", "steps", "sigma"]
            writer = csv.DictWriter(handle, fieldnames=fields, extrasaction="ignore")
            writer.writeheader()
            writer.writerows(rows)


if __name__ == "__main__":
    main()
