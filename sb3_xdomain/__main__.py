"""``python -m sb3_xdomain`` (or ``sb3-xdomain``): learn the paper's 18-task suite on the defaults, report each task.

It builds the paper's suite (three tasks of each of the six domains, drawn from ``--seed``), runs
:class:`~sb3_xdomain.CrossDomainPGELLA` with its default hyperparameters until every task has been met (the paper's
protocol, §7; about 60 rounds of 100 trajectories × 50 steps), then prints, for every task, the mean-action return of
the zero policy a task starts from and of its transferred policy θ_t = Ψ_g L s_t, and the mean gain per domain.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from sb3_xdomain import CrossDomainPGELLA, StopTrainingWhenAllTasksSeen, make_suite_stream


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0, help="Seed of the suite, its order and the learner.")
    parser.add_argument("--tasks-per-domain", type=int, default=3, help="Tasks of each domain (paper: 3).")
    parser.add_argument("--save", default=None, help="Save the learned model to this .zip.")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    stream = make_suite_stream(suite_seed=args.seed, tasks_per_domain=args.tasks_per_domain)
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, seed=args.seed)
    round_steps = model.n_trajectories * model.sampler(stream.tasks[0]).horizon
    model.learn(1000 * round_steps, callback=StopTrainingWhenAllTasksSeen())

    def mean_return(task, weights) -> float:  # the mean action on the same 20 start states for both policies
        return float(np.mean(model.sampler(task).sample(weights, 0.0, 20, np.random.default_rng(0)).returns))

    print(f"CrossDomainPGELLA on the paper's suite (seed {args.seed}): {model.n_rounds} rounds, "
          f"{model.num_timesteps} steps, {time.perf_counter() - start:.0f} s\n")
    print(f"{'task':<10}{'domain':<8}{'zero policy':>14}{'learned θ_t':>14}{'gain':>9}")
    gains: dict[str, list[float]] = {}
    for task in stream.tasks:
        zero = mean_return(task, np.zeros(model.policy_shape(task)))
        learned = mean_return(task, model.transferred_weights(task.name))
        gain = (learned - zero) / abs(zero) if zero else float("nan")
        gains.setdefault(task.group, []).append(gain)
        print(f"{task.name:<10}{task.group:<8}{zero:>14.1f}{learned:>14.1f}{gain:>9.0%}")
    print("\nmean gain over the zero policy, per domain: "
          + ", ".join(f"{group} {np.mean(values):+.0%}" for group, values in gains.items()))
    if args.save:
        model.save(args.save)
        print(f"saved to {args.save}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
