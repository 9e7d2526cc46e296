"""
What the experiment commands share: their seed flags, how a run starts, and how seeds cached on disk are reused.

Each command (``heldout``, ``novel``, ``acid``, ``stability``, ``ceiling``, ``compare``) declares its own flags after
:func:`add_seed_arguments`, starts with :func:`start_command` and, where its seeds are cached one file each, runs
the missing ones with :func:`run_cached_seeds`.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time
from collections.abc import Callable
from typing import Any

from sb3_xdomain.experiments.config import add_config_arguments, apply_overrides, fingerprint, load_config
from sb3_xdomain.experiments.results import write_text_atomic
from sb3_xdomain.experiments.runner import add_runner_arguments, run_jobs


def add_seed_arguments(
    parser: argparse.ArgumentParser,
    seeds: int,
    seeds_help: str = "Number of seeds.",
    jobs_help: str = "Worker processes (seeds run in parallel).",
    config: bool = True,
) -> None:
    """
    Add ``--seeds``, ``--seed-offset``, the runner's ``--jobs/--backend/--scheduler``, ``--out`` and (with
    ``config``) ``--hyperparams``/``--set``.

    :param parser: The command's parser.
    :param seeds: Default of ``--seeds``.
    :param seeds_help: Help of ``--seeds``.
    :param jobs_help: Help of ``--jobs``.
    :param config: Whether the command reads ``hyperparams/reproduce.yml`` (and its overrides).
    """
    parser.add_argument("--seeds", type=int, default=seeds, help=seeds_help)
    parser.add_argument("--seed-offset", type=int, default=0, help="First seed.")
    add_runner_arguments(parser, jobs_help)
    parser.add_argument("--out", required=True, help="Output folder.")
    if config:
        add_config_arguments(parser)


@dataclasses.dataclass
class CommandRun:
    """
    One invocation of an experiment command.

    :param out: The output folder (created).
    :param seeds: ``--seed-offset`` … ``--seed-offset + --seeds − 1``.
    :param config: The hyperparameters with ``--set`` applied (``None`` for a command without them).
    :param command: The command line, for ``run.json``.
    :param started: :func:`time.perf_counter` at the start.
    """

    out: pathlib.Path
    seeds: list[int]
    config: dict[str, Any] | None
    command: list[str]
    started: float

    def wall_time(self) -> float:
        """Seconds since the command started."""
        return time.perf_counter() - self.started

    def write_record(self, record: dict[str, Any], name: str = "run.json") -> None:
        """Write ``record`` as the run's JSON record (atomically: an interrupted run leaves the previous one)."""
        write_text_atomic(self.out / name, json.dumps(record, indent=2, default=str))


def start_command(args: argparse.Namespace, argv: list[str] | None, config: bool = True) -> CommandRun:
    """
    Start a command parsed with :func:`add_seed_arguments`: create ``--out`` and read the hyperparameters.

    :param args: The parsed flags.
    :param argv: The arguments ``main`` was called with (``None``: the process's own).
    :param config: Whether to read ``--hyperparams`` and apply ``--set``.
    """
    started = time.perf_counter()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    hyperparams = apply_overrides(load_config(args.hyperparams), args.overrides) if config else None
    return CommandRun(out=out, seeds=list(range(args.seed_offset, args.seed_offset + args.seeds)),
                      config=hyperparams, command=[sys.argv[0], *(argv if argv is not None else sys.argv[1:])],
                      started=started)


def run_cached_seeds(
    run: CommandRun,
    args: argparse.Namespace,
    name: str,
    settings: dict[str, Any],
    seed_path: Callable[[pathlib.Path, int], pathlib.Path],
    load_seed: Callable[[pathlib.Path, str], Any],
    run_and_cache: Callable[..., Any],
    description: str,
) -> tuple[list[Any], list[int]]:
    """
    Compute the seeds whose cache file is missing or was written with other settings, then read every seed.

    :param run: The command's run (its folder and seeds).
    :param args: The parsed flags (``--jobs``, ``--backend``, ``--scheduler``, ``--quiet`` if the command has it).
    :param name: The command's name, part of the settings' fingerprint.
    :param settings: Everything a seed's result depends on (JSON-serialisable).
    :param seed_path: ``(out, seed)`` → that seed's cache file.
    :param load_seed: ``(path, fingerprint)`` → the cached result, or ``None`` if absent or stale.
    :param run_and_cache: A module-level function ``(seed, settings, path, key)`` that computes a seed and writes
        its cache file (it runs in the worker processes).
    :param description: The progress bar's label.
    :return: Every seed's result, in seed order, and the seeds computed by this call.
    """
    key = fingerprint(name, settings)
    todo = [s for s in run.seeds if load_seed(seed_path(run.out, s), key) is None]
    quiet = getattr(args, "quiet", False)
    if not quiet:
        print(f"{description}: {len(todo)} to run, {len(run.seeds) - len(todo)} cached", file=sys.stderr)
    jobs = [{"seed": s, "settings": settings, "path": str(seed_path(run.out, s)), "key": key} for s in todo]
    run_jobs(run_and_cache, jobs, args.jobs, args.backend, args.scheduler, description=description,
             verbose=not quiet)
    results = [load_seed(seed_path(run.out, s), key) for s in run.seeds]
    missing = [s for s, result in zip(run.seeds, results, strict=True) if result is None]
    if missing:
        raise RuntimeError(f"seed(s) {missing} are missing from {run.out / 'seeds'} after the run: a worker wrote "
                           "elsewhere or its file could not be read back; run the command again to recompute them.")
    return results, todo


def add_protocol_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--domains``, ``--n-trajectories`` (shorter protocols, for tests and quick looks) and ``--quiet``."""
    parser.add_argument("--domains", nargs="+", default=None, help="The suite's domains (default: all six).")
    parser.add_argument("--n-trajectories", type=int, default=None, help="Trajectories per lifelong round.")
    parser.add_argument("--quiet", action="store_true", help="Print nothing but errors.")


def report(summary: str, out: pathlib.Path, wall_time: float, quiet: bool, detail: str = "") -> None:
    """Print a command's summary and where it wrote it (nothing with ``quiet``)."""
    if not quiet:
        print(summary)
        print(f"Wrote {out} in {wall_time:.0f} s{f' ({detail})' if detail else ''}.")
