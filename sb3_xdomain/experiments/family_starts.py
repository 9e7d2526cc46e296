"""
What a start built from a domain's known tasks can promise a new task of the domain, when those tasks are known
exactly.

    python -m sb3_xdomain.experiments.family_starts --seeds 20 --seed-offset 1000 --domains DCP --out results/family

The catastrophe figure of ``heldout`` asks that no new task start far below the zero policy. A lifelong learner's
start for a new task of a known domain is built from the domain's known tasks alone (before any sample of the new
one). This command asks how well *any* such start can do when the known tasks' best gains and their true dynamics
are given, so that the learner's errors play no part. For each suite seed, with the suite's first
``--tasks-per-domain`` tasks of a domain known and the next ``--new-tasks`` (``heldout``'s held-out tasks) new,
it scores on every new task these starts, each built from the known tasks only:

- ``mean``: the mean of the known tasks' LQR gains on their linearisation (``heldout``'s ``Reference-mean``);
- ``mean×c``: that mean scaled by each ``c`` of :data:`SCALES` (is a smaller or a larger gain safer?);
- ``family``: the gain that maximises the known tasks' mean return relative to their zero policy, on their true
  dynamics (Powell's method from ``mean``): the best linear policy for the known family as a whole;
- ``best-on-known``: the one of ``mean``, ``mean×c`` and the known gains whose worst relative return over the known
  tasks is highest (a check of the start on the known tasks before it is used);
- ``own``: the new task's own LQR gain (the reference).

Each start's score on a task is its mean-action return relative to the zero policy's, ``(R − R0) / |R0|``, on
:data:`N_STARTS` fixed start states (0: the zero policy; below −0.1: ``heldout``'s catastrophe). Writes
``OUT/family_starts.csv`` (``seed, domain, task, start, relative_return``, one row per new task and start) and
``OUT/family_starts.md`` (per domain and start: the catastrophes, the mean and the median).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
import scipy.optimize

from sb3_xdomain.experiments.ceiling import mean_return_function
from sb3_xdomain.experiments.cli import add_seed_arguments, start_command
from sb3_xdomain.experiments.results import write_csv_atomic, write_text_atomic
from sb3_xdomain.experiments.runner import run_jobs

#: The scales of the mean gain that are scored.
SCALES: tuple[float, ...] = (0.5, 0.75, 1.25)
#: Start states each start is scored on (drawn from a fixed seed per task).
N_STARTS = 50
#: A relative return below this is a catastrophe (``heldout``'s definition).
CATASTROPHE = -0.1
#: Returns one Powell search for the family gain may evaluate.
MAX_EVALUATIONS = 3000

HEADER = ("seed", "domain", "task", "start", "relative_return")


def _relative_return_function(env: Any, seed: int, n: int = N_STARTS) -> Any:
    """``Θ ↦ (R(Θ) − R0) / |R0|`` of the mean action on ``n`` start states of the task (``−inf``: it diverged)."""
    system = env.unwrapped
    mean_return = mean_return_function(system, system.batch_reset(n, np.random.default_rng(seed)))
    zero = mean_return(np.zeros((system.action_dim, system.state_dim)))
    return lambda gain: (mean_return(gain) - zero) / abs(zero)


def family_gain(scores: list[Any], start: np.ndarray, max_evaluations: int = MAX_EVALUATIONS) -> np.ndarray:
    """The gain maximising the mean of ``scores`` (relative returns on the known tasks), by Powell from ``start``
    (never worse than ``start`` on that mean)."""

    def negative_family_return(flat: np.ndarray) -> float:
        value = np.mean([score(flat) for score in scores])
        return -value if np.isfinite(value) else np.inf

    found = scipy.optimize.minimize(negative_family_return, start.reshape(-1), method="Powell",
                                    options={"maxfev": max_evaluations})
    best = np.asarray(found.x).reshape(start.shape)
    return best if negative_family_return(best) <= negative_family_return(start) else start


def seed_family_starts(seed: int, domain: str, tasks_per_domain: int, new_tasks: int,
                       max_evaluations: int = MAX_EVALUATIONS) -> list[tuple[Any, ...]]:
    """The rows of :data:`HEADER` for one suite seed and domain (module docstring)."""
    from sb3_xdomain.envs import heldout_specs, make_paper_suite

    known = [spec.make() for spec in make_paper_suite(seed=seed, tasks_per_domain=tasks_per_domain,
                                                      domains=(domain,))]
    new_specs = heldout_specs(seed, tasks_per_domain, new_tasks, (domain,), None)
    gains = np.array([env.unwrapped.reference_gain() for env in known])
    mean = gains.mean(axis=0)
    on_known = [_relative_return_function(env, 3) for env in known]
    candidates = {"mean": mean, **{f"mean×{c:g}": c * mean for c in SCALES}}

    family = family_gain(on_known, mean, max_evaluations)
    checked = {**candidates, **{f"known-{i}": gain for i, gain in enumerate(gains)}}
    worst = {name: min(score(gain) for score in on_known) for name, gain in checked.items()}
    best_on_known = checked[max(worst, key=lambda name: worst[name])]
    rows = []
    for spec in new_specs:
        env = spec.make()
        score = _relative_return_function(env, 7)
        starts = {**candidates, "family": family, "best-on-known": best_on_known,
                  "own": env.unwrapped.reference_gain()}
        rows.extend((seed, domain, spec.name, name, score(gain)) for name, gain in starts.items())
        env.close()
    for env in known:
        env.close()
    return rows


def summary_markdown(rows: list[tuple[Any, ...]]) -> str:
    """Per domain and start: the catastrophes among the new tasks, the mean and the median relative return."""
    lines = ["| domain | start | catastrophes | mean | median |", "|---|---|---:|---:|---:|"]
    for domain in dict.fromkeys(row[1] for row in rows):
        for start in dict.fromkeys(row[3] for row in rows if row[1] == domain):
            values = np.array([row[4] for row in rows if row[1] == domain and row[3] == start])
            lines.append(f"| {domain} | {start} | {int(np.sum(values < CATASTROPHE))} / {values.size} | "
                         f"{np.mean(values):+.3f} | {np.median(values):+.3f} |")
    return "\n".join(lines) + "\n"


def make_parser(prog: str = "python -m sb3_xdomain.experiments.family_starts") -> argparse.ArgumentParser:
    """The command's flags."""
    parser = argparse.ArgumentParser(prog=prog, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_seed_arguments(parser, seeds=20, seeds_help="Number of suite seeds.",
                       jobs_help="Worker processes (one seed and domain each).", config=False)
    parser.add_argument("--domains", nargs="+", default=["DCP"], help="The domains (default: the double cart-pole).")
    parser.add_argument("--tasks-per-domain", type=int, default=3, help="Known tasks of the domain.")
    parser.add_argument("--new-tasks", type=int, default=3, help="New tasks of the domain scored per seed.")
    parser.add_argument("--max-evaluations", type=int, default=MAX_EVALUATIONS,
                        help="Returns the family gain's search may evaluate.")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.family_starts``."""
    args = make_parser().parse_args(argv)
    run = start_command(args, argv, config=False)
    jobs = [{"seed": seed, "domain": domain, "tasks_per_domain": args.tasks_per_domain, "new_tasks": args.new_tasks,
             "max_evaluations": args.max_evaluations} for seed in run.seeds for domain in args.domains]
    results = run_jobs(seed_family_starts, jobs, args.jobs, args.backend, args.scheduler,
                       description="family-start seeds")
    rows = [row for seed_rows in results for row in seed_rows]
    write_csv_atomic(run.out / "family_starts.csv", HEADER, rows)
    text = summary_markdown(rows)
    write_text_atomic(run.out / "family_starts.md", text)
    print(text)
    print(f"Wrote {run.out} ({len(rows)} rows, {run.wall_time():.0f} s).", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
