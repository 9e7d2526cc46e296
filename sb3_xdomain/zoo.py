"""
rl-zoo3 for sb3-xdomain: ``python -m sb3_xdomain.zoo train|enjoy [rl-zoo3 flags]`` (or ``sb3-xdomain-zoo``).

rl-zoo3 has no plugin hook, so this entry point adds ``cdpgella`` (:class:`~sb3_xdomain.CrossDomainPGELLA`),
``pgella`` (:class:`~sb3_xdomain.PGELLA`) and ``pg`` (:class:`~sb3_xdomain.PG`) to its tables, then hands over to
rl-zoo3's own ``train`` and ``enjoy``: every rl-zoo3 flag keeps working, and the outputs have rl-zoo3's layout
(``logs/<algo>/<env>_<n>/`` with ``/`` of the env id replaced by ``-``). The classes, their samplers and the checks
of their hyperparameters are in :mod:`sb3_xdomain.zoo_algorithms`. For example::

    python -m sb3_xdomain.zoo train --algo cdpgella --env xdomain/PaperSuite-v0 --eval-episodes 18
    python -m sb3_xdomain.zoo enjoy --algo cdpgella --env xdomain/PaperSuite-v0 -f logs --no-render
    python -m sb3_xdomain.zoo train --algo cdpgella --env xdomain/CartPoleSuite-v0 -optimize \\
        --storage logs/study.log --study-name cp --n-trials 20 --seed 1   # start several such workers

What the zoo adds to rl-zoo3:

- Without ``-conf/--conf-file``, the hyperparameters are read from this package's ``hyperparams/<algo>.yml``.
- Hyperparameters are checked against the algorithm's constructor before anything is built: a key that is not a
  constructor argument (nor one rl-zoo3 itself reads) is an error naming it and listing the valid ones.
- ``learn`` of these algorithms steps a round's ``n_trajectories`` trajectories in lockstep, as SB3 steps
  ``n_envs`` environments: rl-zoo3's step-counted frequencies (``--eval-freq``, ``--save-freq`` and the evaluations
  of ``-optimize``) are divided by ``n_trajectories`` as rl-zoo3 divides them by ``n_envs``, and ``-P`` shows a
  progress bar in environment steps.
- ``-optimize`` ends by printing the study's best trial as a hyperparameter file, keyed by the env id, the
  knowledge base's and the base learner's settings nested in ``knowledge_base_kwargs`` / ``base_learner_kwargs``, and
  writes it as ``best_hyperparams.yml`` into the run's log folder: ``train -conf .../best_hyperparams.yml`` trains
  with it. A flat knowledge-base or learner name at the top of an entry (``n_components: 3``) is an error naming
  the dict it belongs in.
- The evaluation env is built with the same ``env_kwargs`` as the training env (the same task stream).
- On the stream's Gymnasium view (what rl-zoo3's evaluation and ``enjoy`` play), a task of the stream that has not
  been learned yet is played with the policy a new task starts from (θ = 0, the zero action) instead of failing.
- ``--storage`` is an RDB URL (``sqlite:///study.db``) or an Optuna journal file ending in ``.log`` (rl-zoo3
  opens it with ``JournalStorage(JournalFileBackend(path))``); give each worker its own ``--seed``.
- The log folder's ``0.monitor.csv`` records the training, one row per trajectory (``r``, ``l``, ``t`` and its
  ``task`` and ``group``; :class:`~sb3_xdomain.cdpgella.callbacks.MonitorRecordCallback`), so that
  ``python -m rl_zoo3.plots.plot_train -a cdpgella -e <env> -f logs -w 100`` (it needs seaborn) and SB3's
  ``load_results`` see it. (rl-zoo3's Monitor wraps the stream's Gymnasium view, which training never steps.)
- ``train`` ends with the return of θ_t on every task learned, its normalised return (R - R0)/|R0| (R0: the zero
  policy's) and each domain's mean; ``enjoy`` ends with the mean reward per task and per domain, after rl-zoo3's one
  "Mean reward" over all episodes (which mixes domains whose scales differ by 100×). A task the model never learned
  (played with the policy a new task starts from) is marked ``*`` and left out of the domain means, which then
  show the mean over all tasks beside them.
- ``enjoy`` reads the run folder's ``config.yml`` and ``args.yml`` safely first (:func:`check_log_folder`):
  rl-zoo3 reads them with ``yaml.UnsafeLoader``, so a crafted folder could run code; a file with any Python tag but
  the two that rl-zoo3's ``train`` writes is refused, naming the file.

An episode of the Gymnasium view is one episode of one task, and episodes cycle through the tasks: with
``--eval-episodes`` equal to the number of tasks, each evaluation plays every task once.
"""

from __future__ import annotations

import argparse
import copy
import difflib
import importlib
import inspect
import os
import sys
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from importlib import resources
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import optuna
import rl_zoo3.enjoy
import rl_zoo3.train
import yaml
from rl_zoo3.enjoy import enjoy as zoo_enjoy
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.train import train as zoo_train
from stable_baselines3.common.callbacks import (
    BaseCallback,
    ProgressBarCallback,
)
from stable_baselines3.common.env_util import unwrap_wrapper
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv

from sb3_xdomain.cdpgella.callbacks import (
    MonitorRecordCallback,
    RoundProgressBarCallback,
    TaskReturnsReportCallback,
    TaskReturnsVecEnv,
)
from sb3_xdomain.zoo_algorithms import (
    UNSUPPORTED_KEYS,
    ZOO_ALGOS,
    ZooConfigError,
    ZooCrossDomainPGELLA,
    best_hyperparameters,
    check_hyperparams,
    literal_data,
    register_algorithms,
)

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

PROG = "sb3_xdomain.zoo"
HYPERPARAMS_PACKAGE = "sb3_xdomain.hyperparams"
#: The file ``-optimize`` writes into the run's log folder: the best trial as a hyperparameter file.
BEST_HYPERPARAMS_FILE = "best_hyperparams.yml"


class UnsafeLogFolderError(Exception):
    """A log folder that ``enjoy`` refuses to hand to rl-zoo3, which would run code from it (see
    :func:`check_log_folder`). Not a ``ValueError``: rl-zoo3's ``enjoy`` takes those for a model to download."""


class ZooExperimentManager(ExperimentManager):
    """
    rl-zoo3's ``ExperimentManager`` with what this package's algorithms need: their hyperparameters checked against
    the constructor and a progress bar counted in environment steps. For every algorithm, the evaluation env is
    built with the yaml's ``env_kwargs`` too, and a missing pandas does not fail ``-optimize`` after its trials.
    """

    _ours: ClassVar[tuple[str, ...]] = tuple(ZOO_ALGOS)

    def _preprocess_hyperparams(
        self, hyperparams: dict[str, Any]
    ) -> tuple[dict[str, Any], Callable | None, list[BaseCallback], Callable | None]:
        if self.algo in self._ours:
            source = f"{self.config}{' or --hyperparams' if self.custom_hyperparams else ''} for {self.env_name.gym_id}"
            check_hyperparams(self.algo, hyperparams, source)  # also turns the strings rl-zoo3 eval()s into data
        result = super()._preprocess_hyperparams(hyperparams)
        # rl-zoo3 2.9 binds eval_env_kwargs to the command line's env_kwargs before it reads the yaml's (the
        # `env_kwargs` key of rl-baselines3-zoo#504), so the evaluation env would be another task stream.
        if self._eval_env_kwargs_args is None:
            self.eval_env_kwargs = self.env_kwargs
        return result

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        # The entry as the yml (with --hyperparams) gives it, before the preprocessing turns it into objects: what
        # best_hyperparams.yml starts from.
        self._entry = copy.deepcopy(dict(saved_hyperparams))
        return hyperparams, saved_hyperparams

    def objective(self, trial: optuna.Trial) -> float:
        self._study = trial.study  # rl-zoo3 keeps its study local; the best trial is read from it at the end
        return super().objective(trial)

    def hyperparameters_optimization(self) -> None:
        try:
            super().hyperparameters_optimization()
        except ImportError as error:
            # rl-zoo3 writes its report with `study.trials_dataframe()`, which needs pandas, a package neither
            # rl-zoo3 nor SB3 >= 2.5 depends on; by then every trial is done (and stored in --storage).
            if "pandas" not in str(error):
                raise
            print(
                f"Warning: rl-zoo3's report of the study (a csv of the trials and a pickle of the study) needs pandas "
                f"({error}); `pip install pandas` to get it. The trials are in the study"
                f"{' in ' + self.storage if self.storage else ''}.",
                file=sys.stderr,
            )
        if self.algo in self._ours:
            self.write_best_hyperparameters()

    def _finished_study(self) -> optuna.Study | None:
        study = getattr(self, "_study", None)
        if study is None and self.storage is not None and self.study_name is not None:
            # This worker ran no trial (--max-total-trials was reached): the study is in the storage.
            storage: Any = self.storage
            if storage.endswith(".log"):
                storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
            study = optuna.load_study(study_name=self.study_name, storage=storage)
        return study

    def write_best_hyperparameters(self) -> str | None:
        """
        Print the study's best trial as a hyperparameter file and write it to ``best_hyperparams.yml`` in the run's
        log folder: the entry of the env id as the trials ran it (the yml's entry, ``--hyperparams``,
        ``--env-kwargs`` and ``-n``, with the trial's parameters as rl-zoo3's objective sets them: top-level keys
        replaced), the knowledge base's and base learner's settings nested (:func:`best_hyperparameters`).
        ``python -m sb3_xdomain.zoo train --algo <algo> --env <env> -conf <that file>`` trains with them.

        :return: The path written, or ``None`` when the study has no completed trial.
        """
        study = self._finished_study()
        completed = [] if study is None else study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
        if not completed:
            print("No trial completed: no best_hyperparams.yml is written.", file=sys.stderr)
            return None
        entry = {**self._entry, "n_timesteps": self.n_timesteps}
        if self.env_kwargs:
            entry["env_kwargs"] = dict(self.env_kwargs)
        trial = study.best_trial  # type: ignore[union-attr]
        best = best_hyperparameters(self.algo, entry, trial.params)
        text = yaml.safe_dump({self.env_name.gym_id: best}, sort_keys=False)
        path = os.path.join(self.save_path, BEST_HYPERPARAMS_FILE)
        os.makedirs(self.save_path, exist_ok=True)
        with open(path, "w") as handle:
            handle.write(text)
        print(f"Best trial ({trial.number}, value {trial.value}) as a hyperparameter file, "
              f"written to {path} (train with: python -m {PROG} train --algo {self.algo} --env "
              f"{self.env_name.gym_id} -conf {path}):\n{text}")
        return path

    def create_callbacks(self) -> None:
        super().create_callbacks()
        if self.algo in self._ours:
            # SB3's bar advances by the VecEnv's one env per on_step call; a call here is n_trajectories steps.
            self.callbacks = [
                RoundProgressBarCallback() if type(item) is ProgressBarCallback else item for item in self.callbacks
            ]
            if not self.optimize_hyperparameters:
                # Training never steps the Gymnasium view that rl-zoo3's Monitor wraps: the record of the trajectories
                # takes that Monitor's file (see create_envs), where plot_train and load_results look.
                self.callbacks += [MonitorRecordCallback(os.path.join(self.save_path, "0.monitor.csv")),
                                   TaskReturnsReportCallback(verbose=self.verbose)]

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        env = super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        if self.algo in self._ours and not (eval_env or no_log or self.optimize_hyperparameters):
            # The training env's Monitor would only ever write its header to 0.monitor.csv, which
            # MonitorRecordCallback rewrites when learn starts: close the Monitor's handle, so one writer owns the file.
            for monitor in (unwrap_wrapper(inner, Monitor) for inner in getattr(env, "envs", [])):
                if monitor is not None and monitor.results_writer is not None:
                    monitor.results_writer.close()
                    monitor.results_writer = None
        return env


# ---------------------------------------------------------------------------------------------------- enjoy
class LogFolderLoader(yaml.SafeLoader):
    """
    ``yaml.SafeLoader`` and the two Python tags that rl-zoo3's ``train`` writes into ``config.yml`` and ``args.yml``
    (``yaml.dump`` of an ``OrderedDict``, and of a tuple from ``--env-kwargs``), built as those plain objects. Any
    other tag is an error, where rl-zoo3's ``yaml.UnsafeLoader`` would construct it (``!!python/object/apply:os.system
    [...]`` runs a command).
    """


def _construct_ordered_dict(loader: LogFolderLoader, node: yaml.Node) -> OrderedDict:
    # yaml.dump writes an OrderedDict as its one constructor argument, the list of [key, value] pairs.
    arguments = loader.construct_sequence(node, deep=True) if isinstance(node, yaml.SequenceNode) else None
    if not arguments or len(arguments) != 1 or not all(isinstance(p, list) and len(p) == 2 for p in arguments[0]):
        raise yaml.constructor.ConstructorError(None, None, "an OrderedDict yaml.dump did not write", node.start_mark)
    return OrderedDict(arguments[0])


_PYTHON_TAG = "tag:yaml.org,2002:python/"
LogFolderLoader.add_constructor(f"{_PYTHON_TAG}object/apply:collections.OrderedDict", _construct_ordered_dict)
LogFolderLoader.add_constructor(f"{_PYTHON_TAG}tuple", lambda loader, node: tuple(loader.construct_sequence(node)))


def check_log_folder(stats_path: str, algo: str) -> None:
    """
    Read a run's ``config.yml`` and ``args.yml`` (in ``<log folder>/<env name>/``) as rl-zoo3's ``enjoy`` will, but
    safely, and refuse what would run code: rl-zoo3 loads them with ``yaml.UnsafeLoader``, passes a string
    ``normalize`` to ``eval``, unpickles ``vecnormalize.pkl`` when ``normalize`` is set, and imports and calls the
    ``env_wrapper``/``vec_env_wrapper`` it names. Accepted: plain YAML data and the tags rl-zoo3's ``train`` writes
    (:class:`LogFolderLoader`), a ``normalize`` string that is a literal or ``dict(...)`` of literals; for this
    package's algorithms, no key that the zoo's ``train`` refuses and no pickle file. rl-zoo3 is not changed: for its
    own algorithms an ``env_wrapper`` it names is still imported and called (trust the folders you play).

    :param stats_path: The folder of ``config.yml`` and ``args.yml``.
    :param algo: The rl-zoo3 name of the algorithm.
    :raises UnsafeLogFolderError: Naming the file and what it holds.
    """
    for name in ("config.yml", "args.yml"):
        path = os.path.join(stats_path, name)
        if not os.path.isfile(path):
            continue
        try:
            with open(path) as handle:
                content = yaml.load(handle, Loader=LogFolderLoader)
        except yaml.constructor.ConstructorError as error:
            raise UnsafeLogFolderError(
                f"{path} holds a Python object that rl-zoo3 would construct with yaml.UnsafeLoader, running code from "
                f"the file ({error}). The zoo's enjoy accepts plain YAML and the tags rl-zoo3's train writes "
                "(!!python/object/apply:collections.OrderedDict, !!python/tuple). Do not play this folder."
            ) from error
        except (yaml.YAMLError, RecursionError) as error:  # RecursionError: nested deeper than Python recurses
            raise UnsafeLogFolderError(f"{path} is not valid YAML: {error!r}") from error
        if name != "config.yml":
            continue
        if not isinstance(content, dict):
            raise UnsafeLogFolderError(f"{path} does not hold a mapping of hyperparameters, as rl-zoo3's train writes.")
        try:
            _ = isinstance(content.get("normalize"), str) and literal_data(content["normalize"])
        except ValueError:
            raise UnsafeLogFolderError(f"{path}: normalize={content['normalize']!r} is code, which rl-zoo3 eval()s; "
                                       "a literal or dict(key=literal, ...) is accepted.") from None
        refused = [key for key in UNSUPPORTED_KEYS if key in content] if algo in ZOO_ALGOS else []
        if refused:
            raise UnsafeLogFolderError(f"{path} sets {', '.join(refused)}, which the zoo's train refuses for {algo}: "
                                       "rl-zoo3's enjoy would import, call or unpickle what they name.")
    pickles = [name for name in ("vecnormalize.pkl", "obs_rms.pkl") if os.path.exists(os.path.join(stats_path, name))]
    if algo in ZOO_ALGOS and pickles:
        raise UnsafeLogFolderError(f"{os.path.join(stats_path, pickles[0])}: the zoo's train never writes it for "
                                   f"{algo}, and rl-zoo3's enjoy would unpickle it (run code from it).")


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
    :class:`~sb3_xdomain.cdpgella.callbacks.TaskReturnsVecEnv`).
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


if __name__ == "__main__":
    # Run the importable module's main, so that the classes rl-zoo3 is given are those of `sb3_xdomain.zoo` and
    # not copies defined in `__main__`.
    from sb3_xdomain.zoo import main as _main

    _main()
