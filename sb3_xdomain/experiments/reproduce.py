"""
Reproduce Figures 2 and 3 of Bou Ammar, Eaton, Luna, Ruvolo (IJCAI 2015).

    python -m sb3_xdomain.experiments.reproduce --figure all --seeds 30 --jobs 2 --out results/
    sb3-xdomain-reproduce --figure 2 --seeds 5 --out /tmp/fig2      # the same, as a console script

For each seed s (``--seed-offset`` … ``--seed-offset + --seeds − 1``) and figure, the protocol of
:mod:`sb3_xdomain.experiments.protocol` runs with the hyperparameters of ``hyperparams/reproduce.yml`` (or
``--hyperparams``, changed with ``--set SECTION.KEY=VALUE``): the suite ``make_suite_stream(suite_seed=s,
order_seed=s)``, lifelong rounds until every task was seen, then the eNAC learning curves of every task. Seeds run
in ``--jobs`` processes; each finished seed is cached in ``OUT/seeds/fig<F>_<s>.npz`` (written atomically, with a
fingerprint of the configuration), so an interrupted run continues where it stopped and a re-run with the same
configuration redoes nothing.

``--protocol`` picks the protocol (``docs/protocols.md``): ``paper`` (the default) is §7 as written; ``authors`` is
what the authors' MATLAB code runs — every task trained to θ* by ``--theta-star-iterations`` eNAC iterations, the
lifelong phase starting from θ*, standard PG from θ ~ U[0, 1) — with the controls ``PG-lifelong`` and
``ThetaStar`` (the curve from θ* alone). Its seeds are cached apart (``OUT/seeds/fig2-authors_<s>.npz``, another
fingerprint), so the two protocols never mix; Figure 3 has only the paper's. It writes to ``OUT``:

- ``curves.csv`` — ``figure, domain, method, iteration, mean, ci_low, ci_high, n_seeds``: the mean over seeds of
  each seed's average curve over the domain's tasks, with a 95 % Student-t interval over seeds;
- ``jumpstart.csv`` — ``domain, method, jumpstart_mean, ci_low, ci_high, n_seeds``: (R_method(0) − R_PG(0)) /
  |R_PG(0)| of each seed's domain-average returns at iteration 0 (Fig. 2d), 95 % t-interval over seeds, over the
  protocol's own standard PG; the controls are methods too;
- ``auc.csv`` — area under the first 50 iterations (sum of the mean returns of iterations 0-49), both figures;
- ``differences.csv`` — paired (same seed) differences Cross-Domain − PG-ELLA of the jumpstart and the area;
- ``fig2.png``, ``fig3.png``, ``summary.md`` (the tables) and ``run.json`` (hyperparameters, package versions,
  seeds, wall time).

Flags that shorten the protocol (for tests and quick looks): ``--rounds-cap``, ``--eval-iterations``,
``--n-trajectories``, ``--domains``, ``--tasks-per-domain``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import sys
import time
from typing import Any

import numpy as np

from sb3_xdomain.experiments.cli import report
from sb3_xdomain.experiments.config import (
    add_config_arguments,
    apply_overrides,
    default_hyperparams_path,
    fingerprint,
    hyperparams_of,
    load_config,
    make_protocol,
)
from sb3_xdomain.experiments.protocol import (
    PROTOCOLS,
    THETA_STAR_STARTS,
    Protocol,
    SeedResult,
    run_lifelong_seed,
    run_novel_domain_seed,
)
from sb3_xdomain.experiments.provenance import PACKAGES, git_revision, package_versions  # noqa: F401
from sb3_xdomain.experiments.results import (
    AUC_HEADER,
    CURVES_HEADER,
    DIFFERENCE_HEADER,
    JUMPSTART_HEADER,
    PG_START,
    atomic_path,
    auc_rows,
    curve_rows,
    difference_rows,
    domain_curves,
    jumpstart_rows,
    summary_markdown,
    write_csv_atomic,
    write_text_atomic,
)
from sb3_xdomain.experiments.runner import add_runner_arguments, limit_threads  # noqa: F401 (re-exported)
from sb3_xdomain.experiments.runner import run_jobs as run_experiment_jobs


# ---------------------------------------------------------------------------------------------------- cache
def seed_label(figure: int, seed: int, protocol: str = "paper") -> str:
    """``fig<F>_<s>`` (the paper's protocol, the names it always had) or ``fig<F>-<protocol>_<s>``."""
    return f"fig{figure}_{seed}" if protocol == "paper" else f"fig{figure}-{protocol}_{seed}"


def seed_path(out: pathlib.Path, figure: int, seed: int, protocol: str = "paper") -> pathlib.Path:
    return out / "seeds" / f"{seed_label(figure, seed, protocol)}.npz"


def save_seed(path: pathlib.Path, result: SeedResult, key: str) -> None:
    """Store one seed's result atomically (a temporary file in the same folder, then ``os.replace``)."""
    meta = {"methods": result.methods, "tasks": result.tasks, "domains": result.domains, "rounds": result.rounds,
            "wall_time": result.wall_time, "fingerprint": key}
    if result.extras:
        meta["extras"] = result.extras
    with atomic_path(path) as temporary:
        np.savez(temporary, curves=result.curves, meta=np.array(json.dumps(meta)))


def load_seed(path: pathlib.Path, key: str | None = None) -> SeedResult | None:
    """A cached seed, or ``None`` if there is none, it is unreadable, or it was computed with another config."""
    if not path.exists():
        return None
    try:
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            curves = data["curves"]
    except (OSError, ValueError, KeyError, json.JSONDecodeError):
        return None
    if key is not None and meta.get("fingerprint") != key:
        return None
    return SeedResult(curves=curves, methods=meta["methods"], tasks=meta["tasks"], domains=meta["domains"],
                      rounds=meta["rounds"], wall_time=meta["wall_time"], extras=meta.get("extras", {}))


# ---------------------------------------------------------------------------------------------------- jobs
def run_job(
    figure: int,
    seed: int,
    hyperparams: dict[str, dict[str, Any]],
    protocol: dict[str, Any],
    pg_lifelong: bool,
    path: str,
    key: str,
    progress: Any = None,
) -> tuple[int, int, float]:
    """Run one seed of one figure and cache it; ``progress`` (a queue or a callable) hears of every task done."""
    proto = Protocol(**{**protocol, "domains": tuple(protocol["domains"])})

    def on_task() -> None:
        if progress is None:
            return
        if callable(progress):
            progress(1)
        else:
            progress.put(1)

    if figure == 2:
        result = run_lifelong_seed(seed, hyperparams, proto, extra_pg_lifelong=pg_lifelong, on_task=on_task)
    else:
        result = run_novel_domain_seed(seed, hyperparams, proto, on_task=on_task)
    save_seed(pathlib.Path(path), result, key)
    return figure, seed, result.wall_time


def _job_units(figure: int, protocol: Protocol) -> int:
    """Progress units (tasks evaluated, and with ``authors`` tasks pre-trained to θ*) of one job."""
    if figure == 2:
        return protocol.tasks_per_domain * len(protocol.domains) * (2 if protocol.name == "authors" else 1)
    return protocol.tasks_per_domain


def run_jobs(
    jobs: list[dict[str, Any]], n_workers: int, units: list[int], verbose: bool = True, backend: str = "loky",
    scheduler: str | None = None,
) -> None:
    """Run the jobs (keyword arguments of :func:`run_job`) with the experiments' runner, with a progress bar."""
    run_experiment_jobs(
        run_job, jobs, n_workers, backend, scheduler, units=units, description="tasks evaluated", verbose=verbose,
        on_result=lambda done: f"fig{done[0]} seed {done[1]}: {done[2]:.0f} s",
    )


# ---------------------------------------------------------------------------------------------------- main
def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m sb3_xdomain.experiments.reproduce",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--figure", choices=["2", "3", "all", "heldout"], default="all",
                        help="Which figure(s) to reproduce; 'heldout': new tasks of known domains "
                             "(sb3_xdomain.experiments.heldout, with its defaults for its own settings).")
    parser.add_argument("--seeds", type=int, default=30, help="Number of seeds (suite, order and learner seeds).")
    parser.add_argument("--seed-offset", type=int, default=0, help="First seed.")
    add_runner_arguments(parser, "Worker processes (seeds run in parallel).")
    parser.add_argument("--out", required=True, help="Output folder.")
    add_config_arguments(parser)
    parser.add_argument("--rounds-cap", type=int, default=None, help="At most this many lifelong rounds.")
    parser.add_argument("--eval-iterations", type=int, default=None, help="eNAC iterations of each curve.")
    parser.add_argument("--n-trajectories", type=int, default=None, help="Trajectories per round and iteration.")
    parser.add_argument("--domains", nargs="+", default=None, help="Domains of the suite (default: all six).")
    parser.add_argument("--tasks-per-domain", type=int, default=None, help="Tasks per domain.")
    parser.add_argument("--novel-rounds", type=int, default=None,
                        help="Figure 3: lifelong rounds on each novel task before its curves.")
    parser.add_argument("--protocol", choices=list(PROTOCOLS), default=None,
                        help="Figure 2's protocol (docs/protocols.md): 'paper' (default: section 7 as written) or "
                             "'authors' (theta* pre-training, lifelong phase from theta*, PG from U[0, 1), controls "
                             "PG-lifelong and ThetaStar).")
    parser.add_argument("--theta-star-iterations", type=int, default=None,
                        help="--protocol authors: eNAC iterations of each task's theta* pre-training (default 200).")
    parser.add_argument("--theta-star-start", choices=list(THETA_STAR_STARTS), default=None,
                        help="--protocol authors: where theta* pre-training starts, 'zeros' (default) or 'uniform' "
                             "(U[0, 1) per entry, as the authors' main.m).")
    parser.add_argument("--pg-lifelong", action="store_true",
                        help="Figure 2: also train PG through the lifelong rounds and add a curve from its alpha_t "
                             "('PG-lifelong': the same data, no transfer; always on with --protocol authors).")
    parser.add_argument("--no-plots", action="store_true", help="Skip fig2.png / fig3.png.")
    parser.add_argument("--quiet", action="store_true", help="No progress bar.")
    return parser


def select_figures(figure: str, protocol: Protocol, quiet: bool = False) -> list[int]:
    """
    The figures ``--figure`` asks for. Figure 3 has only the paper's protocol: ``all`` means Figure 2 alone under
    another protocol, and ``3`` is refused.
    """
    if figure == "all" and protocol.name != "paper":
        if not quiet:
            print(f"--protocol {protocol.name}: Figure 2 only (Figure 3 runs only the paper's protocol).",
                  file=sys.stderr)
        return [2]
    if figure == "all":
        return [2, 3]
    if figure == "3" and protocol.name != "paper":
        raise SystemExit(f"Figure 3 runs only the paper's protocol; use --figure 2 with --protocol {protocol.name}.")
    return [int(figure)]


def _heldout(args: argparse.Namespace) -> int:
    """``--figure heldout``: :mod:`sb3_xdomain.experiments.heldout` with this command's shared flags."""
    from sb3_xdomain.experiments import heldout

    argv = ["--seeds", str(args.seeds), "--seed-offset", str(args.seed_offset), "--jobs", str(args.jobs),
            "--out", args.out]
    for flag, value in (("--hyperparams", args.hyperparams), ("--rounds-cap", args.rounds_cap),
                        ("--n-trajectories", args.n_trajectories)):
        if value is not None:
            argv += [flag, str(value)]
    for override in args.overrides:
        argv += ["--set", override]
    if args.domains:
        argv += ["--domains", *args.domains]
    argv += ["--quiet"] * args.quiet + ["--no-plots"] * args.no_plots
    return heldout.main(argv)


def _plan_jobs(
    out: pathlib.Path, figures: list[int], seeds: list[int], keys: dict[int, str], hyperparams: dict[str, Any],
    protocol: Protocol, pg_lifelong: bool,
) -> tuple[list[dict[str, Any]], list[str], list[int]]:
    """The (figure, seed) jobs not in the cache, the labels of the cached ones, and each job's progress units."""
    jobs, reused, units = [], [], []
    for figure in figures:
        for seed in seeds:
            path = seed_path(out, figure, seed, protocol.name)
            if load_seed(path, keys[figure]) is not None:
                reused.append(seed_label(figure, seed, protocol.name))
                continue
            jobs.append({"figure": figure, "seed": seed, "hyperparams": hyperparams, "protocol": protocol.as_dict(),
                         "pg_lifelong": pg_lifelong and figure == 2, "path": str(path), "key": keys[figure]})
            units.append(_job_units(figure, protocol))
    return jobs, reused, units


def _write_tables(
    out: pathlib.Path, figures: list[int], seeds: list[int], keys: dict[int, str], protocol: Protocol,
    no_plots: bool,
) -> tuple[dict[int, Any], dict[str, float], dict[str, dict[str, int]], str]:
    """Read every seed back, write the csv tables, ``summary.md`` and the figures."""
    per_figure: dict[int, dict[str, dict[str, np.ndarray]]] = {}
    seed_times: dict[str, float] = {}
    rounds: dict[str, dict[str, int]] = {}
    curve_table, jump_table, auc_table, diff_table = [], [], [], []
    for figure in figures:
        results = []
        for seed in seeds:
            result = load_seed(seed_path(out, figure, seed, protocol.name), keys[figure])
            if result is None:
                raise RuntimeError(f"Seed {seed} of figure {figure} is missing from {out / 'seeds'}.")
            results.append(result)
            seed_times[seed_label(figure, seed, protocol.name)] = result.wall_time
            rounds[seed_label(figure, seed, protocol.name)] = result.rounds
        per_domain = domain_curves(results)
        per_figure[figure] = per_domain
        curve_table += curve_rows(figure, per_domain)
        auc_table += auc_rows(figure, per_domain)
        diff_table += difference_rows(figure, per_domain)
        if figure == 2:
            jump_table += jumpstart_rows(per_domain)
    write_csv_atomic(out / "curves.csv", CURVES_HEADER, curve_table)
    if 2 in figures:
        write_csv_atomic(out / "jumpstart.csv", JUMPSTART_HEADER, jump_table)
    write_csv_atomic(out / "auc.csv", AUC_HEADER, auc_table)
    write_csv_atomic(out / "differences.csv", DIFFERENCE_HEADER, diff_table)
    summary = summary_markdown(per_figure.get(2), per_figure.get(3), protocol.novel_rounds, protocol.name)
    write_text_atomic(out / "summary.md", summary)
    if not no_plots:
        from sb3_xdomain.experiments.figures import plot_figure2, plot_figure3

        if 2 in per_figure:
            plot_figure2(per_figure[2], out / "fig2.png", protocol.name)
        if 3 in per_figure:
            plot_figure3(per_figure[3], out / "fig3.png")
    return per_figure, seed_times, rounds, summary


def _write_run_info(out: pathlib.Path, run_info: dict[str, Any], wall_time: float, jobs: int, figures: list[int],
                    protocol_name: str) -> None:
    # Keep what earlier invocations on this folder computed (a resumed run's wall time is the sum of its parts).
    history = []
    if (out / "run.json").exists():
        try:
            previous = json.loads((out / "run.json").read_text())
            history = previous.get("history", [])
            if "heldout" in previous:  # the held-out figure's record, in the same folder
                run_info["heldout"] = previous["heldout"]
        except (OSError, json.JSONDecodeError):
            history = []
    history.append({"date": time.strftime("%Y-%m-%d %H:%M:%S"), "wall_time_s": wall_time, "jobs": jobs,
                    "figures": figures, "protocol": protocol_name, "seeds_computed": run_info["seeds_computed"]})
    run_info["history"] = history
    write_text_atomic(out / "run.json", json.dumps(run_info, indent=2))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sb3_xdomain.experiments.reproduce`` and ``sb3-xdomain-reproduce``."""
    args = make_parser().parse_args(argv)
    if args.figure == "heldout":
        return _heldout(args)
    start = time.perf_counter()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = apply_overrides(load_config(args.hyperparams), args.overrides)
    protocol = make_protocol(
        config, max_rounds=args.rounds_cap, eval_iterations=args.eval_iterations,
        n_trajectories=args.n_trajectories, domains=args.domains, tasks_per_domain=args.tasks_per_domain,
        novel_rounds=args.novel_rounds, name=args.protocol, theta_star_iterations=args.theta_star_iterations,
        theta_star_start=args.theta_star_start,
    )
    hyperparams = hyperparams_of(config)
    figures = select_figures(args.figure, protocol, quiet=args.quiet)
    if 3 in figures and protocol.novel_domain not in protocol.domains:
        raise SystemExit(f"Figure 3 needs the novel domain {protocol.novel_domain!r} among --domains.")
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    # The authors' protocol always has its controls; the paper's adds PG-lifelong only when asked.
    pg_lifelong = args.pg_lifelong or protocol.name == "authors"

    keys = {f: fingerprint(f, hyperparams, protocol.as_dict(), pg_lifelong and f == 2) for f in figures}
    jobs, reused, units = _plan_jobs(out, figures, seeds, keys, hyperparams, protocol, pg_lifelong)
    if reused and not args.quiet:
        print(f"Reusing {len(reused)} cached seed result(s) from {out / 'seeds'}.", file=sys.stderr)
    try:
        run_jobs(jobs, args.jobs, units, not args.quiet, args.backend, args.scheduler)
    except KeyboardInterrupt:
        print("Interrupted: finished seeds are cached; run the same command again to continue.", file=sys.stderr)
        return 130
    compute_time = time.perf_counter() - start
    _, seed_times, rounds, summary = _write_tables(out, figures, seeds, keys, protocol, args.no_plots)
    wall_time = time.perf_counter() - start
    run_info = {
        "command": [sys.argv[0], *(argv if argv is not None else sys.argv[1:])],
        "figures": figures,
        "seeds": seeds,
        "jobs": args.jobs,
        "hyperparams_file": str(args.hyperparams or default_hyperparams_path()),
        "overrides": args.overrides,
        "hyperparams": hyperparams,
        "protocol": {**protocol.as_dict(), "name": protocol.name},
        "pg_lifelong": pg_lifelong,
        "confidence_interval": "95 % Student-t interval over seeds (mean ± t_{0.975,n-1} sd/sqrt(n))",
        "jumpstart": "(R_method(0) - R_PG(0)) / |R_PG(0)| of each seed's domain-average returns at iteration 0, "
                     + PG_START[protocol.name],
        "versions": package_versions(),
        "git": git_revision(),
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform()},
        "wall_time_s": wall_time,  # this invocation (see "history" for earlier ones on the same folder)
        "compute_time_s": compute_time,
        "seeds_computed": [seed_label(j["figure"], j["seed"], protocol.name) for j in jobs],
        "seeds_reused": reused,
        "seed_wall_time_s": seed_times,
        "lifelong_rounds": rounds,
    }
    _write_run_info(out, run_info, wall_time, args.jobs, figures, protocol.name)
    report(summary, out, wall_time, args.quiet, f"{len(jobs)} seed run(s), {len(reused)} reused")
    return 0


if __name__ == "__main__":
    sys.exit(main())
