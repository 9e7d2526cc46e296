"""
Wall time of one full lifelong round on the paper's suite, split into its parts.

``python -m sb3_xdomain.benchmarks round [--rounds 60] [--seed 0]`` runs CrossDomainPGELLA on the 18-task suite
(100 trajectories × 50 steps a round) and prints, per part of the round, the median time and its share:
sampling the trajectories, the base learner (α_t, Γ_t) with their record in the knowledge base, the L/Ψ update
and the Lasso re-encoding — the public methods :meth:`~sb3_xdomain.CrossDomainPGELLA.learn` calls.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict

import numpy as np


def run(
    rounds: int = 60, seed: int = 0, n_trajectories: int = 100, sharing: str = "cross_domain"
) -> dict[str, list[float]]:
    """
    Time ``rounds`` lifelong rounds part by part.

    :return: The seconds of each part in every round, and ``"total"``.
    """
    from stable_baselines3.common.logger import configure

    from sb3_xdomain import CrossDomainPGELLA, make_suite_stream

    model = CrossDomainPGELLA(
        "LinearGaussianPolicy", make_suite_stream(suite_seed=seed), n_trajectories=n_trajectories, seed=seed,
        knowledge_sharing=sharing,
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--n-trajectories", type=int, default=100)
    parser.add_argument("--sharing", default="cross_domain", choices=["cross_domain", "per_domain", "none"])
    args = parser.parse_args(argv)
    timings = run(args.rounds, args.seed, args.n_trajectories, args.sharing)
    update_parts = ("update L and Psi", "Lasso re-encoding")
    timings["knowledge-base update (all)"] = list(np.sum([timings[part] for part in update_parts], axis=0))
    medians = {part: float(np.median(values)) for part, values in timings.items()}
    means = {part: float(np.mean(values)) for part, values in timings.items()}
    print(f"One lifelong round ({args.n_trajectories} x 50 steps, {args.sharing}) over {args.rounds} rounds:")
    print(f"{'part':<32}{'median ms':>10}{'share':>8}{'mean ms':>10}{'share':>8}")
    for part in timings:
        print(
            f"{part:<32}{1e3 * medians[part]:>10.2f}{medians[part] / medians['total']:>8.1%}"
            f"{1e3 * means[part]:>10.2f}{means[part] / means['total']:>8.1%}"
        )


if __name__ == "__main__":
    main()
