"""
The hyperparameter search behind ``hyperparams/reproduce.yml`` (Optuna, TPE sampler), in three stages:

    python -m sb3_xdomain.experiments.tune --stage base --trials 16 --jobs 2 --fix sigma=1.0 \\
        --storage /tmp/tune/study.log --out /tmp/tune/base
    python -m sb3_xdomain.experiments.tune --stage cross --trials 40 --jobs 2 \\
        --storage /tmp/tune/study.log --out /tmp/tune/cross --base /tmp/tune/base/reproduce.yml
    python -m sb3_xdomain.experiments.tune --stage pgella --trials 30 --jobs 2 \\
        --storage /tmp/tune/study.log --out /tmp/tune/pgella --base /tmp/tune/cross/reproduce.yml

(the commands behind the packaged file: ``sigma`` was held at 1, see ``hyperparams/reproduce.yml`` for why).

Each stage starts from ``--base`` (default: the packaged ``reproduce.yml``), changes only its own keys and writes
the best configuration to ``OUT/reproduce.yml`` (with ``trials.csv`` and ``best.json``).

**Kept apart from the reported runs.** Trials use suite seeds 1000, 1001, 1002 (``--suite-seeds``): other tasks
(physical parameters, start states) and other task orders than the reported seeds 0-29, the same for every trial
so that trials are compared on the same problems.

**Stage ``base``: the base learner, for standard PG's own sake.** The eNAC step (``learning_rate``,
``normalize_step``) and the exploration ``sigma`` are shared by the three methods (every learning curve follows the
same eNAC), so they are chosen for standard PG alone — the baseline is not handicapped, and the lifelong methods
cannot buy transfer with a base learner that is bad at learning. Objective: the mean over tasks (18 per seed) of
clip((mean return of iterations 0 … K−1 − R(0)) / |R(0)|, −1, 1), K = 50: how much, and how fast, eNAC improves
from scratch; clipping per task makes a diverging task count −1 without deciding alone.

**Stage ``cross``: the knowledge base of CrossDomainPGELLA** (k, d, Γ weighting, update rule, ``rollout_from``,
``psi_init``), with the base learner of stage ``base``. Shortened protocol: the paper's lifelong phase (N = 100
trajectories of M = 50 steps a round, random order with replacement, until every task was seen), then K = 10
instead of 200 eNAC iterations per task, from θ_t and from scratch. Objective: the mean over seeds and the six
domains of

    ½ · clip(jumpstart, −1, 1) + ½ · clip(AUC gain, −1, 1),

with jumpstart = (R_method(0) − R_PG(0)) / |R_PG(0)| and AUC gain = (A_method − A_PG) / |A_PG|, A the sum of the
mean returns of iterations 0 … K−1, per domain (the average over its tasks); the AUC term rewards a start from which
eNAC keeps learning, not only a good first return.

**Stage ``pgella``:** the same for PG-ELLA's own k, Γ weighting, update rule and ``rollout_from``, with the
objective scored for PG-ELLA, so that the baseline's knowledge base is tuned as carefully as the method's.

μ1 = μ2 = μ3 = e⁻⁵ (the paper) throughout.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import pathlib
import sys
from typing import Any

import numpy as np
import yaml

from sb3_xdomain.experiments.config import (
    default_hyperparams_path,
    hyperparams_of,
    load_config,
    make_protocol,
    parse_value,
)
from sb3_xdomain.experiments.protocol import run_lifelong_seed
from sb3_xdomain.experiments.results import domain_curves, relative_gain, write_text_atomic
from sb3_xdomain.experiments.runner import add_runner_arguments, run_jobs
from sb3_xdomain.zoo.search_space import KNOWLEDGE_DIMENSIONS, learner_dimensions, suggest

DEFAULT_SUITE_SEEDS = (1000, 1001, 1002)
MU_PAPER = math.exp(-5)


STAGES: tuple[str, ...] = ("base", "cross", "pgella")
#: The method each stage's objective scores.
STAGE_METHOD: dict[str, str] = {"base": "PG", "cross": "CrossDomainPGELLA", "pgella": "PGELLA"}
#: The knowledge-base space each lifelong stage searches.
STAGE_SPACE: dict[str, str] = {"cross": "cdpgella", "pgella": "pgella"}
#: eNAC iterations of each curve, by stage (``--eval-iterations`` overrides).
STAGE_EVAL_ITERATIONS: dict[str, int] = {"base": 50, "cross": 10, "pgella": 10}


def suggest_stage(
    trial: Any, stage: str, fixed: dict[str, Any] | None = None, base_learner: str = "ars"
) -> dict[str, dict[str, Any]]:
    """
    The search space of a stage, from the package's one space (:mod:`sb3_xdomain.zoo.search_space`):
    ``{section: {key: value}}`` to merge into the base configuration. ``base``: the base learner's step, own
    settings and σ (the ``common`` section); ``cross`` and ``pgella``: the knowledge base of each method.

    :param fixed: Parameters held at a value instead of searched (``--fix NAME=VALUE``).
    :param base_learner: The learner of the ``base`` stage (the configuration's ``common.base_learner``).
    """
    if stage == "base":
        return {"common": suggest(trial, learner_dimensions(base_learner), fixed)}
    if stage in STAGE_SPACE:
        return {STAGE_METHOD[stage]: suggest(trial, KNOWLEDGE_DIMENSIONS[STAGE_SPACE[stage]], fixed)}
    raise ValueError(f"unknown stage {stage!r}; known: {STAGES}")


def merge(base: dict[str, Any], changes: dict[str, dict[str, Any]]) -> dict[str, Any]:
    config = copy.deepcopy(base)
    for section, values in changes.items():
        config.setdefault(section, {}).update(values)
    return config


def score(
    config: dict[str, Any],
    method: str,
    suite_seeds: tuple[int, ...],
    eval_iterations: int,
    domains: tuple[str, ...] | None = None,
) -> tuple[float, dict[str, float]]:
    """
    The objective of one configuration (see the module docstring) and its parts per domain.

    :param method: ``"PG"`` (stage ``base``: standard PG's own learning) or a lifelong method (its transfer).
    :return: ``(objective, {"jumpstart/<domain>": …, "auc_gain/<domain>": …})`` or, for PG,
        ``(objective, {"improvement/<domain>": …})``.
    """
    protocol = make_protocol(config, eval_iterations=eval_iterations, domains=domains)
    hyperparams = hyperparams_of(config)
    methods = () if method == "PG" else (method,)
    results = [run_lifelong_seed(seed, hyperparams, protocol, methods=methods) for seed in suite_seeds]
    terms, parts = [], {}
    if method == "PG":
        # Per task: the mean return of iterations 0 … K−1 relative to the start, clipped per task, so that a
        # diverging task counts as −1 but does not decide alone.
        for domain in dict.fromkeys(results[0].domains):
            values = []
            for result in results:
                pg = result.curves[result.methods.index("PG"), np.asarray(result.domains) == domain]
                values.append(relative_gain(pg[:, :eval_iterations].mean(axis=1), pg[:, 0]))
            improvement = np.concatenate(values)
            terms.append(np.clip(improvement, -1, 1).mean())
            parts[f"improvement/{domain}"] = float(np.median(improvement))
        return float(np.mean(terms)), parts
    per_domain = domain_curves(results)
    for domain, methods_curves in per_domain.items():
        ours, pg = methods_curves[method], methods_curves["PG"]
        jump = relative_gain(ours[:, 0], pg[:, 0])
        auc_ours, auc_pg = ours[:, :eval_iterations].sum(axis=1), pg[:, :eval_iterations].sum(axis=1)
        gain = relative_gain(auc_ours, auc_pg)
        terms.append(0.5 * np.clip(jump, -1, 1) + 0.5 * np.clip(gain, -1, 1))
        parts[f"jumpstart/{domain}"] = float(jump.mean())
        parts[f"auc_gain/{domain}"] = float(gain.mean())
    parts["rounds"] = float(np.mean([r.rounds[method] for r in results]))
    return float(np.mean(terms)), parts


def _storage(path: str) -> Any:
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    if "://" in path:
        return path
    pathlib.Path(path).parent.mkdir(parents=True, exist_ok=True)
    return JournalStorage(JournalFileBackend(path))


def _worker(args: dict[str, Any], n_trials: int, sampler_seed: int) -> None:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    base = load_config(args["base"])
    base["protocol"].update(args["protocol_changes"])
    method = STAGE_METHOD[args["stage"]]
    study = optuna.load_study(study_name=args["study_name"], storage=_storage(args["storage"]),
                              sampler=optuna.samplers.TPESampler(seed=sampler_seed, n_startup_trials=12))

    def objective(trial: optuna.Trial) -> float:
        learner = base["common"].get("base_learner", "ars")
        config = merge(base, suggest_stage(trial, args["stage"], args["fixed"], learner))
        try:
            value, parts = score(config, method, tuple(args["suite_seeds"]), args["eval_iterations"])
        except (ValueError, FloatingPointError, np.linalg.LinAlgError) as error:
            # A diverging configuration (NaN returns, a singular system) is a bad configuration, not a crash.
            trial.set_user_attr("error", str(error)[:200])
            return -1.0
        for key, item in parts.items():
            trial.set_user_attr(key, item)
        return value

    study.optimize(objective, n_trials=n_trials)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.tune", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stage", choices=list(STAGES), default="cross")
    parser.add_argument("--trials", type=int, default=60, help="Trials in all (split over --jobs workers).")
    add_runner_arguments(parser, "Worker processes sharing the study.")
    parser.add_argument("--storage", required=True, help="Optuna storage: an RDB URL or a journal file (.log).")
    parser.add_argument("--study-name", default=None, help="Default: reproduce-<stage>.")
    parser.add_argument("--out", required=True, help="Folder for trials.csv, best.json and reproduce.yml.")
    parser.add_argument("--base", default=None, help="Configuration the trials change (default: reproduce.yml).")
    parser.add_argument("--suite-seeds", type=int, nargs="+", default=list(DEFAULT_SUITE_SEEDS))
    parser.add_argument("--eval-iterations", type=int, default=None,
                        help="eNAC iterations per curve (default: 50 for stage base, 10 otherwise).")
    parser.add_argument("--seed", type=int, default=0, help="Seed of the TPE sampler (worker i uses seed + i).")
    parser.add_argument("--fix", action="append", default=[], metavar="NAME=VALUE",
                        help="Hold a parameter of the stage's space at a value instead of searching it.")
    parser.add_argument("--domains", nargs="+", default=None, help="Shorten the protocol (tests): these domains.")
    parser.add_argument("--tasks-per-domain", type=int, default=None, help="Shorten the protocol (tests).")
    parser.add_argument("--n-trajectories", type=int, default=None, help="Shorten the protocol (tests).")
    args = parser.parse_args(argv)
    if args.eval_iterations is None:
        args.eval_iterations = STAGE_EVAL_ITERATIONS[args.stage]

    import optuna

    study_name = args.study_name or f"reproduce-{args.stage}"
    if min(args.suite_seeds) < 1000:
        print("Warning: suite seeds below 1000 overlap the reported runs' seeds.", file=sys.stderr)
    study = optuna.create_study(study_name=study_name, storage=_storage(args.storage), direction="maximize",
                                load_if_exists=True)
    done = len([t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE])
    remaining = max(args.trials - done, 0)
    fixed = {item.split("=", 1)[0]: parse_value(item.split("=", 1)[1]) for item in args.fix}
    protocol_changes = {key: value for key, value in (("domains", args.domains),
                                                      ("tasks_per_domain", args.tasks_per_domain),
                                                      ("n_trajectories", args.n_trajectories)) if value is not None}
    job = {"stage": args.stage, "study_name": study_name, "storage": args.storage,
           "protocol_changes": protocol_changes, "fixed": fixed,
           "base": args.base or str(default_hyperparams_path()), "suite_seeds": args.suite_seeds,
           "eval_iterations": args.eval_iterations}
    if remaining:
        shares = [remaining // args.jobs + (i < remaining % args.jobs) for i in range(args.jobs)]
        workers = [{"args": job, "n_trials": n, "sampler_seed": args.seed + i} for i, n in enumerate(shares) if n]
        run_jobs(_worker, workers, args.jobs, args.backend, args.scheduler, description="workers", verbose=False)

    study = optuna.load_study(study_name=study_name, storage=_storage(args.storage))
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    frame = study.trials_dataframe()
    frame.to_csv(out / "trials.csv", index=False)
    best = study.best_trial
    base = load_config(args.base)
    learner = base["common"].get("base_learner", "ars")
    config = merge(base, suggest_stage(optuna.trial.FixedTrial(best.params), args.stage, fixed, learner))
    summary = {"study": study_name, "stage": args.stage, "n_trials": len(study.trials), "best_value": best.value,
               "best_params": best.params, "best_parts": best.user_attrs, "suite_seeds": args.suite_seeds,
               "eval_iterations": args.eval_iterations, "protocol_changes": protocol_changes, "fixed": fixed,
               "mu": MU_PAPER}
    (out / "best.json").write_text(json.dumps(summary, indent=2))
    header = f"# Best of {len(study.trials)} trials of study {study_name!r} (objective {best.value:.4f}).\n"
    write_text_atomic(out / "reproduce.yml", header + yaml.safe_dump(config, sort_keys=False))
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
