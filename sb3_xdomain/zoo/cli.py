"""
The zoo's command line, ``python -m sb3_xdomain.zoo train|enjoy [rl-zoo3 flags]`` (or ``sb3-xdomain-zoo``):
:func:`main` checks what it can before rl-zoo3 starts (the env id, ``--storage``), reads the packaged
``hyperparams/<algo>.yml`` without ``-conf``, and hands over to rl-zoo3's own ``train`` or ``enjoy`` with the zoo's
``ExperimentManager`` and ``enjoy``'s hooks in place (:func:`_handed_over`).
"""

from __future__ import annotations

import argparse
import difflib
import importlib
import inspect
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from importlib import resources
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import optuna
import rl_zoo3.enjoy
import rl_zoo3.train
from rl_zoo3.enjoy import enjoy as zoo_enjoy
from rl_zoo3.train import train as zoo_train
from stable_baselines3.common.vec_env import VecEnv

from sb3_xdomain.zoo.algorithms import ZOO_ALGOS, ZooCrossDomainPGELLA, register_algorithms
from sb3_xdomain.zoo.callbacks import TaskReturnsVecEnv
from sb3_xdomain.zoo.experiment_manager import PROG, ZooExperimentManager
from sb3_xdomain.zoo.log_folder import UnsafeLogFolderError, check_log_folder
from sb3_xdomain.zoo.yml_entries import ZooConfigError

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

HYPERPARAMS_PACKAGE = "sb3_xdomain.hyperparams"


# ---------------------------------------------------------------------------------------------------- enjoy's hooks
def _checked_get_model_path(*args: Any, **kwargs: Any) -> tuple[str, str, str]:
    """rl-zoo3's ``get_model_path``, then :func:`check_log_folder` on the folder whose yml files enjoy reads next."""
    found = _ZOO_GET_MODEL_PATH(*args, **kwargs)
    bound = inspect.signature(_ZOO_GET_MODEL_PATH).bind(*args, **kwargs).arguments
    check_log_folder(os.path.join(found[2], bound["env_name"]), bound["algo"])
    return found


def _create_test_env(*args: Any, **kwargs: Any) -> VecEnv:
    env = TaskReturnsVecEnv(_ZOO_CREATE_TEST_ENV(*args, **kwargs))
    ZooCrossDomainPGELLA.played_envs.append(env)
    return env


_ZOO_GET_MODEL_PATH, _ZOO_CREATE_TEST_ENV = rl_zoo3.enjoy.get_model_path, rl_zoo3.enjoy.create_test_env


# ---------------------------------------------------------------------------------------------------- entry point
def default_config(algo: str) -> Traversable:
    """
    This package's hyperparameter file for an algorithm (``hyperparams/<algo>.yml``).

    :param algo: ``"cdpgella"``, ``"pgella"`` or ``"pg"``.
    :return: The packaged file (use ``importlib.resources.as_file`` to get a path).
    """
    return resources.files(HYPERPARAMS_PACKAGE) / f"{algo}.yml"


def _preparser() -> argparse.ArgumentParser:
    # Only the flags the zoo needs to look at; everything is left for rl-zoo3's own parser.
    parser = argparse.ArgumentParser(add_help=False)
    parser.add_argument("--algo", default=None)
    parser.add_argument("--env", default=None)
    parser.add_argument("-conf", "--conf-file", default=None)
    parser.add_argument("--gym-packages", nargs="+", default=[])
    parser.add_argument("--storage", default=None)
    parser.add_argument("--no-render", action="store_true")
    return parser


def _check_env_id(env_id: str) -> None:
    if env_id in gym.registry:
        return
    ours = sorted(name for name in gym.registry if name.startswith("xdomain/") and name.endswith("Suite-v0"))
    close = difflib.get_close_matches(env_id, list(gym.registry), n=1)
    hint = f" Did you mean {close[0]!r}?" if close else ""
    raise ZooConfigError(
        f"Unknown environment id {env_id!r}: it is not registered with Gymnasium.{hint} The task streams of "
        f"sb3-xdomain are {', '.join(ours)} (pass --gym-packages to register ids of other packages)."
    )


def _check_storage(storage: str) -> None:
    if "://" in storage:
        _initialise_rdb_storage(storage)
        return
    if storage.endswith(".log"):
        return
    raise ZooConfigError(
        f"--storage {storage!r} is neither a database URL (e.g. sqlite:///study.db, postgresql://...) nor an Optuna "
        "journal file: rl-zoo3 opens a path as JournalStorage(JournalFileBackend(path)) only when it ends in '.log'."
    )


def _initialise_rdb_storage(url: str, attempts: int = 10) -> None:
    """
    Create a database storage's tables before rl-zoo3 opens it. Workers started together would otherwise race to
    create the schema (SQLite: "table alembic_version already exists"); once one has, opening it is safe.
    """
    import time

    from sqlalchemy.exc import IntegrityError, OperationalError

    for attempt in range(attempts):
        try:
            optuna.storages.RDBStorage(url)
            return
        except (IntegrityError, OperationalError):
            if attempt == attempts - 1:
                raise
            time.sleep(0.2 * (attempt + 1))


@contextmanager
def _handed_over(command: str, argv: Sequence[str], algo: str | None = None) -> Iterator[None]:
    """
    rl-zoo3's scripts parse ``sys.argv``, ``train`` builds ``rl_zoo3.train.ExperimentManager``, and ``enjoy`` finds
    its run folder with ``get_model_path`` (checked here, :func:`check_log_folder`) and builds its env with
    ``create_test_env`` (wrapped here for this package's algorithms,
    :class:`~sb3_xdomain.zoo.callbacks.TaskReturnsVecEnv`).
    """
    saved = sys.argv, rl_zoo3.train.ExperimentManager, rl_zoo3.enjoy.get_model_path, rl_zoo3.enjoy.create_test_env
    sys.argv = [f"{PROG} {command}", *argv]
    rl_zoo3.train.ExperimentManager = ZooExperimentManager  # type: ignore[misc]
    rl_zoo3.enjoy.get_model_path = _checked_get_model_path
    if algo in ZOO_ALGOS:
        rl_zoo3.enjoy.create_test_env = _create_test_env
    try:
        yield
    finally:
        (sys.argv, rl_zoo3.train.ExperimentManager, rl_zoo3.enjoy.get_model_path,  # type: ignore[misc]
         rl_zoo3.enjoy.create_test_env) = saved
        ZooCrossDomainPGELLA.played_envs.clear()


COMMANDS: dict[str, Callable[[], None]] = {"train": zoo_train, "enjoy": zoo_enjoy}
USAGE = f"""usage: python -m {PROG} {{train,enjoy}} [rl-zoo3 flags]

rl-zoo3's train and enjoy, with the algorithms cdpgella, pgella and pg of sb3-xdomain.
Run `python -m {PROG} train --help` for the flags. Example:

  python -m {PROG} train --algo cdpgella --env xdomain/PaperSuite-v0
  python -m {PROG} enjoy --algo cdpgella --env xdomain/PaperSuite-v0 -f logs --no-render
"""


def main(argv: Sequence[str] | None = None) -> None:
    """
    Run rl-zoo3's ``train`` or ``enjoy`` with this package's algorithms.

    :param argv: ``["train" | "enjoy", *rl-zoo3 flags]`` (default: ``sys.argv[1:]``).
    :raises SystemExit: With status 2 and a message for a command line or hyperparameters that cannot run.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if not args or args[0] in ("-h", "--help"):
        print(USAGE, file=sys.stdout if args else sys.stderr)
        raise SystemExit(0 if args else 2)
    command, rest = args[0], args[1:]
    if command not in COMMANDS:
        print(USAGE, file=sys.stderr)
        print(f"{PROG}: error: unknown command {command!r}; choose from {', '.join(COMMANDS)}.", file=sys.stderr)
        raise SystemExit(2)
    register_algorithms()
    known, _ = _preparser().parse_known_args(rest)
    try:
        for module in known.gym_packages:
            importlib.import_module(module)
        if known.env is not None:
            _check_env_id(known.env)
        if command == "train" and known.storage is not None:
            _check_storage(known.storage)
        with ExitStack() as stack:
            if known.algo in ZOO_ALGOS:
                if command == "train" and known.conf_file is None:
                    path = stack.enter_context(resources.as_file(default_config(known.algo)))
                    rest = [*rest, "--conf-file", str(path)]
                if command == "enjoy" and not known.no_render:
                    # A task stream has nothing to render (and rl-zoo3 would pass it render_mode="human").
                    rest = [*rest, "--no-render"]
            with _handed_over(command, rest, known.algo):
                COMMANDS[command]()
    except (ZooConfigError, UnsafeLogFolderError) as error:
        print(f"{PROG} {command}: error: {error}", file=sys.stderr)
        raise SystemExit(2) from error
