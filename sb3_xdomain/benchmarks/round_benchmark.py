"""
Wall time of one full lifelong round on the paper's suite, split into its parts.

``python -m sb3_xdomain.benchmarks round [--rounds 60] [--seed 0] [--base-learner ars]`` runs CrossDomainPGELLA
on the 18-task suite (100 trajectories × 50 steps a round) and prints, per part of the round, the median time and
its share: sampling the trajectories, the base learner (α_t, Γ_t) with their record in the knowledge base, the L/Ψ
update and the Lasso re-encoding — the public methods :meth:`~sb3_xdomain.CrossDomainPGELLA.learn` calls.

``python -m sb3_xdomain.benchmarks round --tasks 100 5000 [--rounds 60]`` measures instead how a whole round of
``learn`` (its rollback snapshot, the callbacks and the logging included) scales with the tasks already learned:
for each count T, a model meets T tasks of the six domains once (rounds of 2 trajectories), then the CPU time of
each of ``--rounds`` rounds of ``--n-trajectories`` trajectories on learned tasks (the domains in turn, the same
sequence for every T) is taken, side by side in one process, and compared by the median over cycles of one round
of each domain (the domains' costs differ severalfold) and by the mean. The same is then printed for the what-if
round of :meth:`~sb3_xdomain.CrossDomainPGELLA.adapt` on the same tasks (its rollback is the rounds' own).
"""

from __future__ import annotations

import argparse
import time
import warnings
from collections import defaultdict

import numpy as np


def run(
    rounds: int = 60, seed: int = 0, n_trajectories: int = 100, sharing: str = "cross_domain",
    base_learner: str = "ars",
) -> dict[str, list[float]]:
    """
    Time ``rounds`` lifelong rounds part by part.

    :return: The seconds of each part in every round, and ``"total"``.
    """
    from stable_baselines3.common.logger import configure

    from sb3_xdomain import CrossDomainPGELLA, make_suite_stream

    model = CrossDomainPGELLA(
        "LinearGaussianPolicy", make_suite_stream(suite_seed=seed), n_trajectories=n_trajectories, seed=seed,
        knowledge_sharing=sharing, base_learner=base_learner,
    )
    timings: dict[str, list[float]] = defaultdict(list)
    stream = model.task_stream
    assert stream is not None
    model.set_logger(configure(None, []))
    for _ in range(rounds):
        task = stream.next_task()
        start = time.perf_counter()
        sample = model.sample_round(task)
        sampled = time.perf_counter()
        model.record_round(task, sample)
        recorded = time.perf_counter()
        model.update_knowledge_basis()
        updated = time.perf_counter()
        model.reencode_pending_tasks()
        encoded = time.perf_counter()
        for part, seconds in (
            ("sample trajectories", sampled - start),
            ("base learner + record", recorded - sampled),
            ("update L and Psi", updated - recorded),
            ("Lasso re-encoding", encoded - updated),
            ("total", encoded - start),
        ):
            timings[part].append(seconds)
    return dict(timings)


def run_task_scaling(
    task_counts: list[int], rounds: int = 60, seed: int = 0, n_trajectories: int = 100
) -> dict[str, dict[int, list[float]]]:
    """
    The CPU seconds of each of ``rounds`` rounds of ``learn``, and of as many what-if rounds of ``adapt`` on the same
    tasks, once the model has learned T tasks, for each T. The models are built first and their rounds then taken in
    turn (one of each T, then the next), so that a machine busy with other work slows every T alike.

    :param task_counts: The numbers of tasks T (spread over the six domains, rounded up to a multiple of six).
    :param rounds: Rounds timed per T (on tasks already learned, the same sequence of tasks for every T).
    :param seed: Seed of the suite and the model.
    :param n_trajectories: Trajectories of a timed round.
    :return: ``"learn"`` and ``"adapt"`` → T → the CPU seconds of each timed round (a first, untimed round of each
        warms the caches).
    """
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure

    from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
    from sb3_xdomain.envs import DOMAINS

    class RoundClock(BaseCallback):
        # CPU time from the round's start to the end of learn: the whole round, R0 and the logging included.
        def __init__(self) -> None:
            super().__init__()
            self.seconds: list[float] = []

        def _on_rollout_start(self) -> None:
            self._start = time.process_time()

        def _on_training_end(self) -> None:
            self.seconds.append(time.process_time() - self._start)

        def _on_step(self) -> bool:
            return True

    models, sequences = {}, {}
    for count in task_counts:
        per_domain = -(-count // len(DOMAINS))
        # Every task once, then the same timed sequence for every T: the domains in turn (their costs differ).
        timed = [f"{DOMAINS[i % len(DOMAINS)]}-{(i // len(DOMAINS)) % per_domain}" for i in range(rounds + 1)]
        stream = make_suite_stream(suite_seed=seed, tasks_per_domain=per_domain,
                                   order=[*range(per_domain * len(DOMAINS)), *timed])
        model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=2, seed=seed)
        model.set_logger(configure(None, []))
        model.learn(len(stream.tasks) * 2 * model.sampler(stream.tasks[0]).horizon)  # every task met once
        model.n_trajectories = n_trajectories
        models[len(stream.tasks)], sequences[len(stream.tasks)] = model, timed
    clocks = {count: RoundClock() for count in models}
    timings: dict[str, dict[int, list[float]]] = {"learn": {count: [] for count in models},
                                                  "adapt": {count: [] for count in models}}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # learn(1): one round, not a whole number of them
        for index in range(rounds + 1):
            for count, model in models.items():
                model.learn(1, callback=clocks[count], reset_num_timesteps=False)
                task = model.task_stream.task(sequences[count][index])
                start = time.process_time()
                model.adapt(task, n_trajectories, rng=seed)
                timings["adapt"][count].append(time.process_time() - start)
    for count, clock in clocks.items():
        timings["learn"][count] = clock.seconds[1:]
        timings["adapt"][count] = timings["adapt"][count][1:]
    return timings


def _print_task_scaling(timings: dict[int, list[float]], n_trajectories: int, what: str = "round of learn",
                        n_domains: int = 6) -> None:
    # The rounds visit the domains in turn, whose costs differ severalfold: the median of single rounds would fall
    # between two domains' costs. A cycle (one round of each domain) is the unit compared: its median and the mean.
    first: tuple[float, float] | None = None
    print(f"CPU per {what} ({n_trajectories} trajectories) by the number of tasks learned "
          f"(median over cycles of one round of each of the {n_domains} domains, and the mean):")
    print(f"{'tasks':>8}{'median ms':>12}{'mean ms':>10}{'x first (median)':>18}{'x first (mean)':>16}")
    for count, values in timings.items():
        cycles = len(values) // n_domains
        per_cycle = np.reshape(values[: cycles * n_domains], (cycles, n_domains)).mean(axis=1)
        median, mean = float(np.median(per_cycle)), float(np.mean(values))
        first = (median, mean) if first is None else first
        print(f"{count:>8}{1e3 * median:>12.2f}{1e3 * mean:>10.2f}{median / first[0]:>18.2f}{mean / first[1]:>16.2f}")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-trajectories", type=int, default=100)
    parser.add_argument("--sharing", default="cross_domain", choices=["cross_domain", "per_domain", "none"])
    parser.add_argument("--base-learner", default="ars", help="The base learner (e.g. ars, model).")
    parser.add_argument("--tasks", type=int, nargs="+", default=None,
                        help="Time whole rounds of learn after this many tasks each (e.g. 100 5000) instead.")
    args = parser.parse_args(argv)
    if args.tasks:
        scaling = run_task_scaling(args.tasks, args.rounds, args.seed, args.n_trajectories)
        _print_task_scaling(scaling["learn"], args.n_trajectories)
        _print_task_scaling(scaling["adapt"], args.n_trajectories, "what-if round of adapt()")
        return
    timings = run(args.rounds, args.seed, args.n_trajectories, args.sharing, args.base_learner)
    update_parts = ("update L and Psi", "Lasso re-encoding")
    timings["knowledge-base update (all)"] = list(np.sum([timings[part] for part in update_parts], axis=0))
    medians = {part: float(np.median(values)) for part, values in timings.items()}
    means = {part: float(np.mean(values)) for part, values in timings.items()}
    print(f"One lifelong round ({args.n_trajectories} x 50 steps, {args.sharing}, {args.base_learner}) over "
          f"{args.rounds} rounds:")
    print(f"{'part':<32}{'median ms':>10}{'share':>8}{'mean ms':>10}{'share':>8}")
    for part in timings:
        print(
            f"{part:<32}{1e3 * medians[part]:>10.2f}{medians[part] / medians['total']:>8.1%}"
            f"{1e3 * means[part]:>10.2f}{means[part] / means['total']:>8.1%}"
        )


if __name__ == "__main__":
    main()
