"""
The lifelong learner against what a user would pick instead, on each task, at the same environment steps.

    python -m sb3_xdomain.experiments.compare --seeds 30 --jobs 2 --out results/compare
    python -m sb3_xdomain.experiments.compare --seeds 2 --max-steps 30000 --methods PPO-MLP ARS --out /tmp/compare

For each seed s (``--seed-offset`` … ``--seed-offset + --seeds − 1``) and each of the first ``--tasks-per-domain``
tasks of each domain of the suite ``make_suite_stream(suite_seed=s, order_seed=s)``:

- ``"CrossDomainPGELLA"`` learns the whole suite as in Figure 2 (``hyperparams/reproduce.yml``, or
  ``--hyperparams`` changed with ``--set SECTION.KEY=VALUE``; lifelong rounds until every task was seen). The
  task's **budget** is the environment steps it got: its visits × N × M. After the lifelong phase it goes on
  learning the task alone with its base learner (eNAC from θ_t, N trajectories an iteration: Figure 2's curve);
- ``"PPO-MLP"``: SB3's ``PPO("MlpPolicy")`` (defaults, 64-64) and ``"PPO-linear"`` (``net_arch=[]``, a linear
  Gaussian policy and value function) learn the task alone, on a ``VecNormalize`` env (as rl-zoo3 does for
  continuous control; the returns span −10 … −10⁵);
- ``"ARS"``: sb3-contrib's ``ARS("LinearPolicy")`` with its defaults learns the task alone.

Every method's policy is evaluated on the same 100 fixed start states of the task (:func:`batch_return`, the raw
rewards), with the **mean action** (``mean_action``) and with the **stochastic policy** (``stochastic``: the
Gaussian the method explores with, its noise drawn from a fixed seed; ARS's policy is deterministic, so both are
the same). The baselines are evaluated after every update (PPO: 2048 steps, ARS: 16 episodes); their value "at
the budget" is their last evaluation at or before it (the policy they had when they had spent it). Every history
runs to ``max(--max-steps, budget)`` and gives the steps each method needs to first reach each other method's
return at the budget (``inf``: never within it). The lifelong learner's steps count the task's own samples only
(its history: the zero policy at 0, θ_t after each visit, θ_t at the end of the lifelong phase at the budget,
then the eNAC iterations).

Writes to ``OUT`` (``docs/compare.md`` describes them):

- ``compare.csv`` — ``domain, method, steps, return_mean, ci_low, ci_high, n_seeds``: the mean-action return at
  the budget (each seed's mean over its tasks; mean and 95 % Student-t interval over seeds), ``steps`` the mean
  budget; ``compare_stochastic.csv`` — the same with the stochastic policy;
- ``steps_to_reach.csv`` — ``domain, method, target_method, median_steps, n_reached, n_seeds``: the steps
  ``method`` needs to reach ``target_method``'s mean-action return at the budget (median over the seeds' tasks;
  ``n_reached`` of them reached it); ``steps_to_reach_stochastic.csv`` — the same with the stochastic policies;
- ``paired.csv`` — ``domain, comparison, mode, mean, ci_low, ci_high, n_seeds``: CrossDomainPGELLA − method at
  the budget, paired on the same seed and task;
- ``histories.csv`` (every evaluation), ``compare.md`` (the tables) and ``run.json`` (settings, versions, seeds,
  wall time).

Seeds and methods run in ``--jobs`` processes; each finished lifelong seed is cached in
``OUT/seeds/compare_lifelong_<s>.json`` and each baseline in ``OUT/seeds/compare_<method>_<s>.json``, with a
fingerprint of what it ran with, so a re-run redoes nothing and an interrupted run continues where it stopped.
A baseline's fingerprint holds its tasks and steps, not the lifelong learner's hyperparameters: a new
``reproduce.yml`` reruns the lifelong learner only (the budgets depend on the task order alone, and a baseline's
steps are ``max(--max-steps, budget)``).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import pathlib
import platform
import sys
import time
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_xdomain.cdpgella.callbacks import StopTrainingWhenAllTasksSeen
from sb3_xdomain.experiments.cli import add_seed_arguments, start_command
from sb3_xdomain.experiments.compare_tables import (
    BASELINES,
    CACHE_VERSION,
    CEILING,
    DEFAULT_METHODS,
    EVAL_SEED,
    LIFELONG,
    METHODS,
    MODES,
    N_EVAL,
    NOISE_SEED,
    PACKAGES,
    PGELLA,
    TUNED,
    ZERO,
    Comparison,
    write_outputs,
)
from sb3_xdomain.experiments.config import (
    default_hyperparams_path,
    fingerprint,
    hyperparams_of,
    make_protocol,
)
from sb3_xdomain.experiments.evaluation import Actor, batch_return, evaluate, linear_actor  # noqa: F401 (API)
from sb3_xdomain.experiments.protocol import Protocol, make_model
from sb3_xdomain.experiments.provenance import git_revision, package_versions
from sb3_xdomain.experiments.results import write_text_atomic
from sb3_xdomain.experiments.runner import limit_threads, run_jobs
from sb3_xdomain.experiments.single_task import run_baseline, run_ceiling, suite_specs

#: What each ``--tasks`` compares: the first task of each domain, or every task of the suite.
TASK_SELECTIONS = ("first", "all")

# ---------------------------------------------------------------------------------------------------- the runs
def compared_tasks(protocol: Protocol, tasks_per_domain: int) -> list[str]:
    """The names of the compared tasks: the first ``tasks_per_domain`` of each domain."""
    if not 1 <= tasks_per_domain <= protocol.tasks_per_domain:
        raise ValueError(f"--tasks-per-domain must be in 1 … {protocol.tasks_per_domain} (the suite's tasks per "
                         f"domain), got {tasks_per_domain}.")
    return [f"{domain}-{i}" for domain in protocol.domains for i in range(tasks_per_domain)]


class _VisitRecorder(BaseCallback):
    """After each round on a watched task (and the knowledge-base update), evaluates its θ_t."""

    def __init__(self, envs: dict[str, Any], round_steps: int) -> None:
        super().__init__()
        self.envs, self.round_steps = envs, round_steps
        self.history: dict[str, list[list[float]]] = {name: [] for name in envs}

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        name = self.model.last_round["task"]
        if name in self.envs:
            model = self.model
            actor = linear_actor(model.transferred_weights(name), model.policy.current_sigma, model.policy.use_bias)
            steps = model.knowledge.visits[name] * self.round_steps  # type: ignore[attr-defined]
            self.history[name].append([steps, *evaluate(self.envs[name], actor)])


def run_lifelong(seed: int, config: dict[str, Any], tasks_per_domain: int, max_steps: int,
                 method: str = LIFELONG) -> dict[str, Any]:
    """
    A lifelong learner on the seed's suite (Figure 2's lifelong phase), then its own base learner from θ_t on each
    compared task.

    :param seed: Suite seed, order seed and the model's seed.
    :param config: The hyperparameter file's content (with the overrides).
    :param tasks_per_domain: Compared tasks of each domain.
    :param max_steps: Each task's history runs to ``max(max_steps, budget)`` steps.
    :param method: :data:`LIFELONG` or :data:`PGELLA` (the same stream, so the same rounds and budgets).
    :return: JSON-serialisable: per compared task its budget, visits and history ``[[steps, mean-action return,
        stochastic return], ...]``, and the seed's rounds and wall time.
    """
    from sb3_xdomain.common.suites import make_suite_stream

    limit_threads()
    start = time.perf_counter()
    protocol = make_protocol(config)
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain,
                               domains=protocol.domains, order="random", order_seed=seed, horizon=protocol.horizon)
    model = make_model(method, stream, hyperparams_of(config), protocol, seed)
    names = compared_tasks(protocol, tasks_per_domain)
    round_steps = protocol.n_trajectories * protocol.horizon
    recorder = _VisitRecorder({name: stream.task(name).env for name in names}, round_steps)
    # learn_until_all_seen, with the recorder (it only reads the model, with its own generators)
    rounds = model.n_rounds
    model.learn(total_timesteps=protocol.max_rounds * round_steps,
                callback=[StopTrainingWhenAllTasksSeen(), recorder], reset_num_timesteps=False)
    rounds = model.n_rounds - rounds
    sigma, use_bias, learner = model.policy.current_sigma, model.policy.use_bias, model.base_learner
    tasks = []
    for position, name in enumerate(names):
        task = stream.task(name)
        visits = int(model.knowledge.visits.get(name, 0))
        budget = visits * round_steps
        zeros = np.zeros(model.policy_shape(task))
        history = [[0, *evaluate(task.env, linear_actor(zeros, sigma, use_bias))]]
        history += [row for row in recorder.history[name] if row[0] < budget]
        weights = model.transferred_weights(name) if visits else zeros
        history.append([budget, *evaluate(task.env, linear_actor(weights, sigma, use_bias))])
        sampler = model.sampler(task)
        rng = np.random.default_rng(np.random.SeedSequence([seed, position, 13]))
        steps, step_sigma = budget, sigma
        while steps < max(max_steps, budget):
            # The model's own base learner, with the rollouts it chooses (ARS: its perturbed policies).
            batch = learner.sample(sampler, weights, step_sigma, protocol.n_trajectories, rng)
            result = learner.step(weights, step_sigma, batch)
            weights = np.asarray(result.alpha).reshape(weights.shape)
            if result.sigma is not None:
                step_sigma = result.sigma
            steps += round_steps
            history.append([steps, *evaluate(task.env, linear_actor(weights, sigma, use_bias))])
        tasks.append({"task": name, "domain": task.group, "visits": visits, "budget": budget, "history": history})
    wall = time.perf_counter() - start
    print(f"seed {seed} {method}: {rounds} lifelong rounds and the compared tasks' histories in {wall:.0f} s",
          file=sys.stderr, flush=True)
    return {"seed": seed, "method": method, "tasks": tasks, "rounds": rounds, "wall_time": wall}


def run_method(method: str, seed: int, config: dict[str, Any], tasks_per_domain: int, max_steps: int,
               task_steps: dict[str, int]) -> dict[str, Any]:
    """
    One method other than the lifelong learner that sets the budgets, on the seed's compared tasks.

    :param method: :data:`PGELLA`, :data:`CEILING` or a single-task baseline (:data:`BASELINES`, :data:`TUNED`).
    :param seed: The suite's seed and the method's.
    :param config: The hyperparameter file's content (PG-ELLA's settings).
    :param tasks_per_domain: Compared tasks of each domain.
    :param max_steps: Each history runs to ``max(max_steps, budget)`` steps.
    :param task_steps: The steps of each compared task's history (from the lifelong run's budgets).
    :return: JSON-serialisable, with a ``tasks`` list like :func:`run_lifelong`'s.
    """
    protocol = make_protocol(config).as_dict()
    if method == PGELLA:
        return run_lifelong(seed, config, tasks_per_domain, max_steps, method=PGELLA)
    if method == CEILING:
        return run_ceiling(seed, protocol, list(task_steps))
    return run_baseline(method, seed, protocol, task_steps)


# ---------------------------------------------------------------------------------------------------- cache
def _cache_file(out: pathlib.Path, seed: int, method: str) -> pathlib.Path:
    return out / "seeds" / (f"compare_lifelong_{seed}.json" if method == LIFELONG else f"compare_{method}_{seed}.json")


def _load(path: pathlib.Path, key: str) -> dict[str, Any] | None:
    """A cached result computed with the fingerprint ``key`` (else ``None``: it is redone)."""
    try:
        stored = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    return stored["result"] if stored.get("fingerprint") == key else None


def _save(path: pathlib.Path, key: str, settings: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """Cache a result (atomically); returns it as it will be read back."""
    text = json.dumps({"fingerprint": key, "settings": settings, "result": result})
    write_text_atomic(path, text)
    return json.loads(text)["result"]


def _lifelong_settings(seed: int, config: dict[str, Any], tasks_per_domain: int, max_steps: int) -> dict[str, Any]:
    return {"version": CACHE_VERSION, "method": LIFELONG, "seed": seed, "hyperparams": hyperparams_of(config),
            "protocol": make_protocol(config).as_dict(), "tasks_per_domain": tasks_per_domain,
            "max_steps": max_steps, "evaluation": [N_EVAL, EVAL_SEED, NOISE_SEED]}


def _method_settings(method: str, seed: int, config: dict[str, Any], protocol: Protocol,
                     task_steps: dict[str, int]) -> dict[str, Any]:
    """What a method's cached result depends on: its settings (PG-ELLA's hyperparameters, a tuned file's entry,
    the limit's search), its tasks and their steps."""
    specs = {spec.name: spec for spec in suite_specs(seed, protocol)}
    if method == PGELLA:
        settings: Any = hyperparams_of(config)
    elif method in TUNED:
        from sb3_xdomain.experiments.baselines import tuned_hyperparameters

        settings = {specs[name].env_id: tuned_hyperparameters(TUNED[method], specs[name].env_id)
                    for name in task_steps}
    elif method == CEILING:
        from sb3_xdomain.experiments.ceiling import ACTION_WEIGHTS, MAX_EVALUATIONS

        settings = [ACTION_WEIGHTS, MAX_EVALUATIONS]
    else:
        settings = BASELINES[method]
    return {"version": CACHE_VERSION, "method": method, "settings": settings, "seed": seed,
            "tasks": {name: [specs[name].env_id, specs[name].kwargs, steps] for name, steps in task_steps.items()},
            "evaluation": [N_EVAL, EVAL_SEED, NOISE_SEED]}


def _task_steps(lifelong: dict[str, Any], max_steps: int) -> dict[str, int]:
    return {task["task"]: max(max_steps, int(task["budget"])) for task in lifelong["tasks"]}


# ---------------------------------------------------------------------------------------------------- main
class _Cache:
    """The per-run cache of ``OUT/seeds``: each lifelong seed and each (seed, baseline) under its fingerprint."""

    def __init__(self, out: pathlib.Path, config: dict[str, Any], protocol: Protocol, tasks_per_domain: int,
                 max_steps: int, result: Comparison, baselines: list[str]) -> None:
        self.out, self.config, self.protocol = out, config, protocol
        self.tasks_per_domain, self.max_steps = tasks_per_domain, max_steps
        self.result, self.baselines = result, baselines

    def _lifelong_key(self, seed: int) -> tuple[str, dict[str, Any]]:
        settings = _lifelong_settings(seed, self.config, self.tasks_per_domain, self.max_steps)
        return fingerprint(settings), settings

    def _baseline_key(self, seed: int, method: str) -> tuple[str, dict[str, Any]]:
        steps = _task_steps(self.result.lifelong[seed], self.max_steps)
        settings = _method_settings(method, seed, self.config, self.protocol, steps)
        return fingerprint(settings), settings

    def reuse_lifelong(self, seed: int) -> bool:
        """Read a cached lifelong seed (and its cached baselines); whether there was one."""
        value = _load(_cache_file(self.out, seed, LIFELONG), self._lifelong_key(seed)[0])
        if value is None:
            return False
        self.result.lifelong[seed] = value
        self.result.reused.append(f"{LIFELONG}_{seed}")
        return True

    def keep_lifelong(self, seed: int, value: dict[str, Any]) -> None:
        key, settings = self._lifelong_key(seed)
        self.result.lifelong[seed] = _save(_cache_file(self.out, seed, LIFELONG), key, settings, value)
        self.result.computed.append(f"{LIFELONG}_{seed}")

    def baselines_to_run(self, seed: int) -> list[str]:
        """The baselines of a seed not in the cache (the cached ones are read into the result)."""
        todo = []
        for method in self.baselines:
            cached = _load(_cache_file(self.out, seed, method), self._baseline_key(seed, method)[0])
            if cached is None:
                todo.append(method)
            else:
                self.result.baselines[seed, method] = cached
                self.result.reused.append(f"{method}_{seed}")
        return todo

    def keep_baseline(self, seed: int, method: str, value: dict[str, Any]) -> None:
        key, settings = self._baseline_key(seed, method)
        self.result.baselines[seed, method] = _save(_cache_file(self.out, seed, method), key, settings, value)
        self.result.computed.append(f"{method}_{seed}")


def make_parser(prog: str = "python -m sb3_xdomain.experiments.compare") -> argparse.ArgumentParser:
    """The command's flags (``prog``: the name its help shows)."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_seed_arguments(parser, seeds=3, seeds_help="Number of seeds (suite, order and learners' seeds).",
                       jobs_help="Worker processes (seeds and methods run in parallel).")
    parser.add_argument("--methods", nargs="+", choices=METHODS, default=list(DEFAULT_METHODS),
                        help="The methods to compare (CrossDomainPGELLA always runs: it sets the budgets). Default: "
                             + " ".join(DEFAULT_METHODS) + ".")
    parser.add_argument("--tasks", choices=TASK_SELECTIONS, default="all",
                        help="Compare the first task of each domain, or every task of the suite (default).")
    parser.add_argument("--tasks-per-domain", type=int, default=None,
                        help="Compare the first this many tasks of each domain (instead of --tasks).")
    parser.add_argument("--max-steps", type=int, default=100_000,
                        help="Steps of every method's history on a task (at least the task's budget).")
    parser.add_argument("--domains", nargs="+", default=None, help="Shorten the protocol (tests): these domains.")
    parser.add_argument("--n-trajectories", type=int, default=None, help="Shorten the protocol (tests): N.")
    return parser


def run(args: argparse.Namespace) -> Comparison:
    """Compute (or read from ``OUT/seeds``) every run the arguments ask for, then write the outputs."""
    command = start_command(args, None)
    out, config, seeds = command.out, command.config, command.seeds
    for key, value in (("domains", args.domains), ("n_trajectories", args.n_trajectories)):
        if value is not None:
            config["protocol"][key] = value
    protocol = make_protocol(config)
    if args.tasks_per_domain is None:
        args.tasks_per_domain = 1 if args.tasks == "first" else protocol.tasks_per_domain
    compared_tasks(protocol, args.tasks_per_domain)  # check the flag before any work
    if getattr(protocol, "name", "paper") != "paper":
        print(f"Warning: the hyperparameters ask for the {protocol.name!r} protocol; compare runs the paper's "
              "lifelong phase (no pre-training, whose steps the budgets would have to count).", file=sys.stderr)
    methods = [m for m in METHODS if m == LIFELONG or m in args.methods]
    baselines = [m for m in methods if m not in (LIFELONG, ZERO)]  # the zero policy is the histories' first score
    result = Comparison(seeds=seeds, methods=methods)

    cache = _Cache(out, config, protocol, args.tasks_per_domain, args.max_steps, result, baselines)
    missing = [seed for seed in seeds if not cache.reuse_lifelong(seed)]
    todo = [(seed, method) for seed in seeds if seed not in missing for method in cache.baselines_to_run(seed)]
    if result.reused:
        n_seeds = sum(name.startswith(LIFELONG) for name in result.reused)
        print(f"Reusing {n_seeds} cached seed(s) and {len(result.reused) - n_seeds} cached (seed, method) run(s) "
              f"from {out / 'seeds'}.", file=sys.stderr, flush=True)
    # Two phases: the lifelong runs set every task's budget, then the baselines run at those budgets.
    lifelong_jobs = [{"seed": seed, "config": config, "tasks_per_domain": args.tasks_per_domain,
                      "max_steps": args.max_steps} for seed in missing]
    # Each result is cached as it arrives (on_result), so that an interrupted run keeps every finished one.
    run_jobs(run_lifelong, lifelong_jobs, args.jobs, args.backend, args.scheduler, description="lifelong seeds",
             verbose=False, on_result=lambda value: cache.keep_lifelong(value["seed"], value))
    todo += [(seed, method) for seed in missing for method in cache.baselines_to_run(seed)]
    method_jobs = [{"method": method, "seed": seed, "config": config, "tasks_per_domain": args.tasks_per_domain,
                    "max_steps": args.max_steps, "task_steps": _task_steps(result.lifelong[seed], args.max_steps)}
                   for seed, method in todo]
    run_jobs(run_method, method_jobs, args.jobs, args.backend, args.scheduler, description="methods", verbose=False,
             on_result=lambda value: cache.keep_baseline(value["seed"], value["method"], value))
    compute_time = command.wall_time()
    write_outputs(out, result, args.max_steps)
    info = {
        "arguments": vars(args),
        "seeds": seeds,
        "methods": methods,
        "tasks": compared_tasks(protocol, args.tasks_per_domain),
        "hyperparams_file": str(args.hyperparams or default_hyperparams_path()),
        "hyperparams": hyperparams_of(config),
        "protocol": protocol.as_dict(),
        "baselines": BASELINES,
        "tuned": {method: f"hyperparams/{algo}.yml" for method, algo in TUNED.items() if method in methods},
        "evaluation": {"start_states": N_EVAL, "start_seed": EVAL_SEED, "noise_seed": NOISE_SEED, "modes": MODES},
        "confidence_interval": "95 % Student-t interval over seeds (mean ± t_{0.975,n-1} sd/sqrt(n))",
        "versions": package_versions(PACKAGES),
        "machine": {"cpus": multiprocessing.cpu_count(), "platform": platform.platform()},
        "computed": result.computed,
        "reused": result.reused,
        "run_wall_time_s": {f"{LIFELONG}_{s}": v["wall_time"] for s, v in result.lifelong.items()}
        | {f"{m}_{s}": v["wall_time"] for (s, m), v in result.baselines.items()},
        "compute_time_s": compute_time,
        "wall_time_s": command.wall_time(),
    }
    info["git"] = git_revision()
    command.write_record(info)
    return result


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.compare``."""
    args = make_parser().parse_args(argv)
    try:
        comparison = run(args)
    except KeyboardInterrupt:
        print("Interrupted: finished runs are cached; run the same command again to continue.", file=sys.stderr)
        return 130
    print((pathlib.Path(args.out) / "compare.md").read_text())
    print(f"Wrote {args.out} ({len(comparison.computed)} run(s) computed, {len(comparison.reused)} reused).",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
