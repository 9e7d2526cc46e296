"""
The paper's stability claim (Propositions 1 and 4): the updates of the repository and of the projections shrink as
O(1/|G_g|), the number of tasks seen, so the knowledge base settles as tasks accumulate.

    python -m sb3_xdomain.experiments.stability --seeds 5 --tasks-per-domain 20 --out results/stability

For each seed, ``CrossDomainPGELLA`` (``hyperparams/reproduce.yml``) meets ``--tasks-per-domain`` new tasks of every
domain, each once, in a random order (a stream of new tasks: with revisits only, |G_g| would stop growing), and the
algorithm's own diagnostics ``train/delta_L`` (||ΔL||_F of the round's update) and ``train/delta_psi`` (Σ_g ||ΔΨ_g||_F)
are recorded after every round. The slope of log ||Δ|| on log(round) over rounds ``--skip`` … end is fitted per seed
by least squares; the claim predicts a slope of −1 (or steeper). Writes ``stability.csv`` (seed, round,
delta_L, delta_psi), ``stability_slopes.csv`` (quantity, slope_mean, ci_low, ci_high, n_seeds: 95 % t-interval of
the per-seed slopes) and ``run.json``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from sb3_xdomain.common.suites import make_suite_stream
from sb3_xdomain.experiments.cli import add_seed_arguments, start_command
from sb3_xdomain.experiments.config import hyperparams_of, make_protocol
from sb3_xdomain.experiments.protocol import make_model
from sb3_xdomain.experiments.results import t_interval, write_csv_atomic
from sb3_xdomain.experiments.runner import run_jobs

QUANTITIES = ("delta_L", "delta_psi")


class DiagnosticsRecorder(BaseCallback):
    """Keeps the knowledge-base diagnostics the algorithm logged in each round (the update runs at the end of the
    round, in the default callbacks, which come before a user's)."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict[str, float]] = []

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        values = self.model.logger.name_to_value
        self.rows.append({name: float(values.get(f"train/{name}", np.nan)) for name in QUANTITIES})


def run_stability_seed(seed: int, hyperparams: dict[str, dict[str, Any]], tasks_per_domain: int,
                       domains: tuple[str, ...]) -> np.ndarray:
    """``(n_rounds, 2)``: ||ΔL|| and Σ_g ||ΔΨ_g|| of every round of a stream of new tasks, each met once."""
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=tasks_per_domain, domains=domains)
    order = np.random.default_rng(seed).permutation(stream.n_tasks).tolist()
    stream.order = [stream.tasks[i].name for i in order]
    protocol = make_protocol({"protocol": {}}, domains=domains, tasks_per_domain=tasks_per_domain)
    model = make_model("CrossDomainPGELLA", stream, hyperparams, protocol, seed)
    recorder = DiagnosticsRecorder()
    model.learn(len(order) * protocol.n_trajectories * protocol.horizon, callback=recorder)
    return np.array([[row[name] for name in QUANTITIES] for row in recorder.rows])


def log_log_slope(values: np.ndarray, skip: int) -> float:
    """Least-squares slope of log(values[t]) on log(t + 1) for t >= skip (zero or missing values ignored)."""
    rounds = np.arange(1, len(values) + 1, dtype=np.float64)
    keep = (rounds > skip) & np.isfinite(values) & (values > 0)
    return float(np.polyfit(np.log(rounds[keep]), np.log(values[keep]), 1)[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.stability", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_seed_arguments(parser, seeds=5)
    parser.add_argument("--tasks-per-domain", type=int, default=20)
    parser.add_argument("--domains", nargs="+", default=["SM", "DM", "CP", "DCP", "Bike", "HC"])
    parser.add_argument("--skip", type=int, default=10, help="Rounds left out of the fit (the first tasks).")
    args = parser.parse_args(argv)
    run = start_command(args, argv)
    out, hyperparams, seeds = run.out, hyperparams_of(run.config), run.seeds
    rows, slopes = [], {name: [] for name in QUANTITIES}
    jobs = [{"seed": seed, "hyperparams": hyperparams, "tasks_per_domain": args.tasks_per_domain,
             "domains": tuple(args.domains)} for seed in seeds]
    for seed, deltas in zip(seeds, run_jobs(run_stability_seed, jobs, args.jobs, args.backend, args.scheduler,
                                            description="stability seeds", verbose=False), strict=True):
        for t, (delta_l, delta_psi) in enumerate(deltas, start=1):
            rows.append((seed, t, delta_l, delta_psi))
        for q, name in enumerate(QUANTITIES):
            slopes[name].append(log_log_slope(deltas[:, q], args.skip))
    write_csv_atomic(out / "stability.csv", ("seed", "round", *QUANTITIES), rows)
    slope_rows = []
    for name in QUANTITIES:
        mean, low, high = t_interval(np.array(slopes[name]))
        slope_rows.append((name, float(mean), float(low), float(high), len(seeds)))
    write_csv_atomic(out / "stability_slopes.csv", ("quantity", "slope_mean", "ci_low", "ci_high", "n_seeds"),
                     slope_rows)
    run.write_record({"command": run.command, "seeds": seeds, "slopes_per_seed": slopes,
                      "wall_time_s": run.wall_time(), "settings": vars(args)})
    for row in slope_rows:
        print(f"{row[0]}: log-log slope {row[1]:+.2f} [{row[2]:+.2f}, {row[3]:+.2f}] over {row[4]} seeds")
    return 0


if __name__ == "__main__":
    sys.exit(main())
