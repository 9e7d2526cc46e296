"""
The acid test of cross-domain sharing: a domain seen through other coordinates, learned after the original.

    python -m sb3_xdomain.experiments.acid --domain CP --seeds 10 --jobs 2 --out results/acid

For each seed s, a *family* of the domain is made: tasks of the domain (its own parameter ranges) observed as
``y = [M_s x, z]`` (:class:`sb3_xdomain.envs.transformed.TransformedObservationEnv`: a fixed random change of
coordinates ``M_s`` and ``--n-extra`` irrelevant decaying features). The family's best linear policies are the
original domain's mapped through ``M_s⁻¹`` — what a projection Ψ_g expresses — so if sharing across domains
works anywhere, it works here. The lifelong phase meets ``--original-tasks`` tasks of the domain until all were
seen, then ``--family-tasks`` tasks of the family join and it goes on until those were seen too. Then new family
tasks (never seen) are scored as in :mod:`sb3_xdomain.experiments.heldout`, after n ∈ ``--n-values`` trajectories,
with the mean action on 100 start states:

- ``CrossDomainPGELLA``: the shared L, a Ψ_g for the family, starting new tasks from the family's prior;
- ``CrossDomainPGELLA-alone``: the same learner on the family's tasks only (no original domain): what the family's
  own tasks give;
- ``PGELLA``: a knowledge base per domain (the family's sees only its own tasks), prior start;
- ``PG``: one base-learner step from θ = 0; ``DomainMean``: the mean α_t of PG's family tasks.

Writes ``acid.csv`` (``domain, method, n_trajectories, return_mean, ci_low, ci_high, n_seeds``), ``acid_paired.csv``
(CrossDomainPGELLA minus each other method, same seed and n), ``acid.md`` and ``run.json``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np

from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task
from sb3_xdomain.envs import TaskSpec, make_paper_suite
from sb3_xdomain.envs.transformed import TransformedObservationEnv, random_coordinates
from sb3_xdomain.experiments.cli import add_seed_arguments, start_command
from sb3_xdomain.experiments.config import (
    hyperparams_of,
    make_protocol,
)
from sb3_xdomain.experiments.heldout import mean_action_return
from sb3_xdomain.experiments.protocol import Protocol, learn_until_all_seen, make_model
from sb3_xdomain.experiments.results import t_interval, write_csv_atomic, write_text_atomic
from sb3_xdomain.experiments.runner import run_jobs

ACID_METHODS = ("CrossDomainPGELLA", "CrossDomainPGELLA-alone", "PGELLA", "PG", "DomainMean")
HEADER = ("domain", "method", "n_trajectories", "return_mean", "ci_low", "ci_high", "n_seeds")


def family_factory(spec: TaskSpec, coordinates: np.ndarray, n_extra: int, horizon: int | None) -> Any:
    """A factory of the transformed task (the stream makes the env when it needs it)."""

    def make() -> TransformedObservationEnv:
        env = spec.make() if horizon is None else spec.make(horizon=horizon)
        return TransformedObservationEnv(env, coordinates, n_extra=n_extra)

    return make


def _family_tasks(seed: int, domain: str, n_original: int, n_family: int, n_new: int, n_extra: int,
                  horizon: int | None) -> tuple[list[TaskSpec], list[tuple[str, Any]], list[tuple[str, Any]]]:
    specs = make_paper_suite(seed=seed, tasks_per_domain=n_original + n_family + n_new, domains=(domain,))
    if horizon is not None:
        specs = [TaskSpec(s.name, s.domain, s.env_id, {**s.kwargs, "horizon": horizon}) for s in specs]
    state_dim = specs[0].make().unwrapped.state_dim
    coordinates = random_coordinates(state_dim, seed=int(np.random.SeedSequence([seed, 23]).generate_state(1)[0]))
    family = [(f"{domain}T-{i}", family_factory(spec, coordinates, n_extra, None))
              for i, spec in enumerate(specs[n_original:])]
    return specs[:n_original], family[:n_family], family[n_family:]


def _stream(seed: int, family: list[tuple[str, Any]]) -> MultiDomainTaskStream:
    """An empty stream whose padded view is wide enough for the family's tasks (they have the most features)."""
    probe = family[0][1]()
    return MultiDomainTaskStream(seed=seed, max_observation_dim=probe.observation_space.shape[0],
                                 max_action_dim=probe.action_space.shape[0])


def _learn(method: str, original: list[TaskSpec], family: list[tuple[str, Any]], group: str,
           hyperparams: dict[str, dict[str, Any]], protocol: Protocol, seed: int, start: str) -> Any:
    """Lifelong learning of the original tasks until all were seen, then of the family's too."""
    config = {section: dict(values) for section, values in hyperparams.items()}
    base = "CrossDomainPGELLA" if method.startswith("CrossDomainPGELLA") else method
    config[base]["new_task_start"] = start
    stream = _stream(seed, family)
    for spec in original:
        stream.add_task(spec)
    if not original:
        for name, factory in family:
            stream.add_task(factory, group=group, name=name)
    model = make_model(base, stream, config, protocol, seed)
    if original:
        learn_until_all_seen(model, protocol)
        for name, factory in family:
            stream.add_task(factory, group=group, name=name)
    learn_until_all_seen(model, protocol)
    return model


def run_acid_seed(seed: int, settings: dict[str, Any]) -> np.ndarray:
    """``(n_methods, n_new_tasks, n_values)`` mean-action returns on the family's new tasks."""
    protocol = Protocol(**{**settings["protocol"], "domains": tuple(settings["protocol"]["domains"])})
    domain, group = settings["domain"], f"{settings['domain']}-T"
    original, family, new = _family_tasks(seed, domain, settings["original_tasks"], settings["family_tasks"],
                                          settings["new_tasks"], settings["n_extra"], protocol.horizon)
    hyperparams = settings["hyperparams"]
    models = {
        "CrossDomainPGELLA": _learn("CrossDomainPGELLA", original, family, group, hyperparams, protocol, seed, "prior"),
        "CrossDomainPGELLA-alone": _learn("CrossDomainPGELLA", [], family, group, hyperparams, protocol, seed,
                                          "prior"),
        "PGELLA": _learn("PGELLA", original, family, group, hyperparams, protocol, seed, "prior"),
        "PG": _learn("PG", original, family, group, hyperparams, protocol, seed, "zero"),
    }
    new_stream = _stream(seed, family)
    tasks: list[Task] = [new_stream.add_task(factory, group=group, name=f"{domain}T-new{j}")
                         for j, (_, factory) in enumerate(new)]
    n_values = settings["n_values"]
    out = np.empty((len(ACID_METHODS), len(tasks), len(n_values)))
    owner = models["CrossDomainPGELLA"]
    for j, task in enumerate(tasks):
        evaluation_seed = int(np.random.SeedSequence([seed, j, 29]).generate_state(1)[0])
        for position, n in enumerate(n_values):
            rng_seed = int(np.random.SeedSequence([seed, j, n, 31]).generate_state(1)[0])
            for m, method in enumerate(ACID_METHODS):
                if method == "DomainMean":
                    policy = models["PG"].knowledge.prior_theta(group)
                else:
                    policy = models[method].adapt(task, n, rng=rng_seed)
                out[m, j, position] = mean_action_return(owner, task, policy, evaluation_seed)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.acid", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--domain", default="CP")
    add_seed_arguments(parser, seeds=10, jobs_help="Worker processes.")
    parser.add_argument("--original-tasks", type=int, default=6)
    parser.add_argument("--family-tasks", type=int, default=2)
    parser.add_argument("--new-tasks", type=int, default=3)
    parser.add_argument("--n-extra", type=int, default=2)
    parser.add_argument("--n-values", type=int, nargs="+", default=[0, 10, 20])
    parser.add_argument("--n-trajectories", type=int, default=None)
    args = parser.parse_args(argv)
    run = start_command(args, argv)
    out, config, seeds = run.out, run.config, run.seeds
    protocol = make_protocol(config, n_trajectories=args.n_trajectories, domains=[args.domain])
    settings = {"domain": args.domain, "original_tasks": args.original_tasks, "family_tasks": args.family_tasks,
                "new_tasks": args.new_tasks, "n_extra": args.n_extra, "n_values": args.n_values,
                "hyperparams": hyperparams_of(config), "protocol": protocol.as_dict()}
    results = run_jobs(run_acid_seed, [{"seed": s, "settings": settings} for s in seeds], args.jobs, args.backend,
                       args.scheduler, description="seeds", verbose=False)
    values = np.stack([r.mean(axis=1) for r in results])  # (n_seeds, n_methods, n_values)
    mean, low, high = t_interval(values)
    rows = [(args.domain, method, n, mean[m, p], low[m, p], high[m, p], len(seeds))
            for m, method in enumerate(ACID_METHODS) for p, n in enumerate(args.n_values)]
    write_csv_atomic(out / "acid.csv", HEADER, rows)
    paired = []
    lines = [f"Family of {args.domain} (new tasks, mean-action return; CD − method, paired, 95 % t-interval)\n",
             "| method | " + " | ".join(f"n={n}" for n in args.n_values) + " |",
             "|---|" + "---|" * len(args.n_values)]
    for m, method in enumerate(ACID_METHODS):
        difference = t_interval(values[:, 0] - values[:, m])
        cells = []
        for p, n in enumerate(args.n_values):
            cell = f"{mean[m, p]:.1f}"
            if m:
                paired.append((args.domain, method, n, difference[0][p], difference[1][p], difference[2][p],
                               len(seeds)))
                cell += f" (CD − it {difference[0][p]:+.1f} [{difference[1][p]:+.1f}, {difference[2][p]:+.1f}])"
            cells.append(cell)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    write_csv_atomic(out / "acid_paired.csv", ("domain", "method", "n_trajectories", "difference_mean", "ci_low",
                                               "ci_high", "n_seeds"), paired)
    summary = "\n".join(lines) + "\n"
    write_text_atomic(out / "acid.md", summary)
    run.write_record({"command": run.command, "settings": settings, "seeds": seeds, "wall_time_s": run.wall_time()})
    print(summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
