"""
The limit of a linear policy on each task: what every method's return is measured against.

    python -m sb3_xdomain.experiments.ceiling --seeds 30 --jobs 2 --out results/ceiling
    python -m sb3_xdomain.experiments.ceiling --seeds 30 --tasks-per-domain 3 --out results/ceiling

The benchmark's policies are linear, ``a = Θ x``, so the physics of a task says how good any of them can be: the
**ceiling** of a task is the best mean-action return of a linear policy on the comparison's evaluation start
states (the :data:`~sb3_xdomain.experiments.compare_tables.N_EVAL` fixed start states of seed
:data:`~sb3_xdomain.experiments.compare_tables.EVAL_SEED`, the ones every method of ``compare`` is scored on).
:func:`task_ceiling` finds it in two steps:

1. **LQR on the linearisation.** The env's own :meth:`~sb3_xdomain.envs.ControlEnv.linearize` (exact for the
   linear domains, finite differences around the goal for the cart-poles) and the discrete-time LQR gain of
   :meth:`~sb3_xdomain.envs.ControlEnv.reference_gain` for ``Q = I`` and each action weight ``R = r I`` of
   :data:`ACTION_WEIGHTS`; the best of them on the return starts the search. LQR minimises a quadratic cost over
   an infinite horizon; the benchmark charges ``w_x ||x|| + w_a ||a||`` (norms, not squares) over ``M`` steps, and
   clips the action, so the LQR gain is near the limit, not at it.
2. **Local search on the return itself**: Powell's derivative-free method (:func:`scipy.optimize.minimize`) on
   the mean-action return of those start states, from the LQR gain, repeated while it still improves.

The result is a local optimum, so strictly a lower bound of the best linear policy; it uses the env's true model
and the evaluation start states themselves, which no learner sees — it is the limit, not a competitor. Every
method's return ``R`` is then also reported as the **fraction of the limit**,
``(R − R_zero) / (R_ceiling − R_zero)`` (:func:`fraction_of_limit`): 0 is the zero policy, 1 the limit.

Writes ``OUT/ceiling.csv`` (``seed, domain, task, task_index, zero, lqr, ceiling, lqr_action_weight,
evaluations``: one row per task) and ``OUT/ceiling.md`` (per domain: the mean over seeds and tasks, and the LQR
start's fraction of the limit).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.optimize

from sb3_xdomain.experiments.cli import add_seed_arguments, start_command
from sb3_xdomain.experiments.compare_tables import EVAL_SEED, N_EVAL
from sb3_xdomain.experiments.results import t_interval, write_csv_atomic, write_text_atomic
from sb3_xdomain.experiments.runner import run_jobs

#: The action weights ``r`` of the LQR starts (``Q = I``, ``R = r I``); the best on the return starts the search.
ACTION_WEIGHTS: tuple[float, ...] = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)
#: Evaluations of the return one Powell search may spend.
MAX_EVALUATIONS = 4000

CEILING_HEADER = ("seed", "domain", "task", "task_index", "zero", "lqr", "ceiling", "lqr_action_weight",
                  "evaluations")


@dataclass
class TaskCeiling:
    """
    The best linear policy found for a task, and the two references it is measured from.

    :param theta: ``(n_a, n_x)`` the gain of the limit, ``a = Θ x``.
    :param ceiling: Its mean-action return on the evaluation start states.
    :param lqr: The return of the LQR start (the best action weight's).
    :param zero: The return of the zero policy on the same start states.
    :param lqr_action_weight: The action weight ``r`` of that LQR start.
    :param evaluations: Returns evaluated by the search.
    """

    theta: np.ndarray
    ceiling: float
    lqr: float
    zero: float
    lqr_action_weight: float
    evaluations: int


def fraction_of_limit(value: float | np.ndarray, zero: float | np.ndarray,
                      ceiling: float | np.ndarray) -> float | np.ndarray:
    """``(value − zero) / (ceiling − zero)``: 0 for the zero policy, 1 at the limit (negative: worse than zero)."""
    return (np.asarray(value) - zero) / (np.asarray(ceiling) - zero)


def mean_return_function(system: Any, starts: np.ndarray) -> Any:
    """``Θ ↦`` mean-action return from ``starts``: the compiled rollout where the domain has one, else numpy."""
    from sb3_xdomain.envs import compiled, rollout_returns

    n_a, n_x = system.action_dim, system.state_dim
    noise = np.zeros((system.horizon, starts.shape[0], n_a))

    def mean_return(theta: np.ndarray) -> float:
        gain = np.asarray(theta, dtype=np.float64).reshape(n_a, n_x)
        if not np.all(np.isfinite(gain)):
            return -np.inf
        with np.errstate(all="ignore"):
            batch = compiled.rollout(system, starts, noise, gain[None], 0.0, False)
            rewards = rollout_returns(system, gain, starts) if batch is None else batch[2].sum(axis=1)
        value = float(np.mean(rewards))
        return value if np.isfinite(value) else -np.inf

    return mean_return


def task_ceiling(env: Any, n: int = N_EVAL, seed: int = EVAL_SEED,
                 action_weights: tuple[float, ...] = ACTION_WEIGHTS,
                 max_evaluations: int = MAX_EVALUATIONS) -> TaskCeiling:
    """
    The best linear policy of a task on its evaluation start states (module docstring: LQR, then local search).

    :param env: The task's env (a benchmark domain; wrappers are looked through). Its state is not touched.
    :param n: Start states of the evaluation.
    :param seed: Seed of their generator (``batch_reset(n, np.random.default_rng(seed))``, as ``compare`` draws
        them).
    :param action_weights: The LQR starts' action weights.
    :param max_evaluations: Returns one Powell search may evaluate.
    :return: The limit's gain and return, the LQR start's, and the zero policy's.
    """
    from sb3_xdomain.envs import rollout_returns

    system = env.unwrapped
    starts = system.batch_reset(n, np.random.default_rng(seed))
    mean_return = mean_return_function(system, starts)
    shape = (system.action_dim, system.state_dim)
    zero = float(rollout_returns(system, np.zeros(shape), starts).mean())
    start, start_value, start_weight = np.zeros(shape), zero, float("nan")
    for weight in action_weights:
        try:
            gain = system.reference_gain(action_weight=np.full(system.action_dim, weight))
        except (np.linalg.LinAlgError, ValueError):  # no stabilising solution of the Riccati equation
            continue
        value = mean_return(gain)
        if value > start_value:
            start, start_value, start_weight = gain, value, float(weight)
    best, best_value, evaluations = start.reshape(-1), start_value, 0
    while True:  # Powell from the best point so far, as long as a search still improves it
        found = scipy.optimize.minimize(lambda theta: -mean_return(theta), best, method="Powell",
                                        options={"maxfev": max_evaluations, "xtol": 1e-7, "ftol": 1e-10})
        evaluations += int(found.nfev)
        if not -found.fun > best_value + 1e-9 * abs(best_value):
            break
        best, best_value = np.asarray(found.x, dtype=np.float64), float(-found.fun)
    theta = best.reshape(shape)
    # The reported value by the reference numpy loop (the compiled rollout equals it to rounding).
    ceiling = float(rollout_returns(system, theta, starts).mean())
    return TaskCeiling(theta=theta, ceiling=ceiling, lqr=float(start_value), zero=zero,
                       lqr_action_weight=start_weight, evaluations=evaluations)


# ---------------------------------------------------------------------------------------------------- command
def seed_ceilings(seed: int, tasks_per_domain: int, domains: list[str] | None = None) -> list[dict[str, Any]]:
    """
    The ceiling of every task of suite seed ``seed`` (``make_paper_suite(seed=seed, tasks_per_domain=…)``).

    :param seed: The suite seed (the same tasks ``compare`` and ``reproduce`` use for that seed).
    :param tasks_per_domain: Tasks of each domain.
    :param domains: The domains (default: all six).
    :return: One JSON-serialisable row per task (the columns of :data:`CEILING_HEADER`, and ``theta``).
    """
    from sb3_xdomain.envs import make_paper_suite

    kwargs = {} if domains is None else {"domains": tuple(domains)}
    rows = []
    for spec in make_paper_suite(seed=seed, tasks_per_domain=tasks_per_domain, **kwargs):
        env = spec.make()
        found = task_ceiling(env)
        env.close()
        rows.append({"seed": seed, "domain": spec.domain, "task": spec.name,
                     "task_index": int(spec.name.rsplit("-", 1)[1]), "zero": found.zero, "lqr": found.lqr,
                     "ceiling": found.ceiling, "lqr_action_weight": found.lqr_action_weight,
                     "evaluations": found.evaluations, "theta": found.theta.tolist()})
    return rows


def summary_markdown(rows: list[dict[str, Any]]) -> str:
    """Per domain: zero policy, LQR start and limit (mean [95 % CI] over seeds), and the LQR start's fraction."""
    seeds = sorted({row["seed"] for row in rows})
    lines = [f"# The limit of a linear policy ({len(seeds)} seed(s))", "",
             "Mean-action return on the 100 evaluation start states; per seed the mean over its tasks, then mean "
             "[95 % Student-t CI] over seeds. Fraction: (LQR − zero) / (limit − zero).", "",
             "| domain | tasks | zero policy | LQR start | limit | LQR's fraction of the limit |",
             "|---|---:|---:|---:|---:|---:|"]
    for domain in dict.fromkeys(row["domain"] for row in rows):
        cells = []
        for key in ("zero", "lqr", "ceiling"):
            per_seed = np.array([np.mean([r[key] for r in rows if r["domain"] == domain and r["seed"] == s])
                                 for s in seeds])
            mean, low, high = t_interval(per_seed)
            cells.append(f"{mean:.1f}" if not np.isfinite(low) else f"{mean:.1f} [{low:.1f}, {high:.1f}]")
        mine = [r for r in rows if r["domain"] == domain]
        fraction = np.mean([fraction_of_limit(r["lqr"], r["zero"], r["ceiling"]) for r in mine])
        lines.append(f"| {domain} | {len(mine)} | " + " | ".join(cells) + f" | {100 * fraction:.1f} % |")
    return "\n".join(lines) + "\n"


def make_parser(prog: str = "python -m sb3_xdomain.experiments.ceiling") -> argparse.ArgumentParser:
    """The command's flags."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_seed_arguments(parser, seeds=3, seeds_help="Number of suite seeds.",
                       jobs_help="Worker processes (one seed each).", config=False)
    parser.add_argument("--tasks-per-domain", type=int, default=3, help="Tasks of each domain (the suite's first).")
    parser.add_argument("--domains", nargs="+", default=None, help="Only these domains (default: all six).")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.ceiling``."""
    args = make_parser().parse_args(argv)
    run = start_command(args, argv, config=False)
    out, seeds = run.out, run.seeds
    jobs = [{"seed": s, "tasks_per_domain": args.tasks_per_domain, "domains": args.domains} for s in seeds]
    results = run_jobs(seed_ceilings, jobs, args.jobs, args.backend, args.scheduler, description="ceiling seeds")
    rows = [row for seed_rows in results for row in seed_rows]
    write_csv_atomic(out / "ceiling.csv", CEILING_HEADER, [tuple(row[k] for k in CEILING_HEADER) for row in rows])
    text = summary_markdown(rows)
    write_text_atomic(out / "ceiling.md", text)
    print(text)
    print(f"Wrote {out} ({len(rows)} tasks, {run.wall_time():.0f} s).", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
