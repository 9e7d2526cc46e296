"""
rl-zoo3 for sb3-xdomain: ``python -m sb3_xdomain.zoo train|enjoy [rl-zoo3 flags]`` (or ``sb3-xdomain-zoo``).

rl-zoo3 has no plugin hook, so this entry point adds ``cdpgella`` (:class:`~sb3_xdomain.CrossDomainPGELLA`),
``pgella`` (:class:`~sb3_xdomain.PGELLA`) and ``pg`` (:class:`~sb3_xdomain.PG`) to its tables, then hands over to
rl-zoo3's own ``train`` and ``enjoy``: every rl-zoo3 flag keeps working, and the outputs have rl-zoo3's layout
(``logs/<algo>/<env>_<n>/`` with ``/`` of the env id replaced by ``-``). For example::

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
  ``task`` and ``group``; :class:`~sb3_xdomain.zoo.callbacks.MonitorRecordCallback`), so that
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

The modules:

- :mod:`sb3_xdomain.zoo.cli`: the command line (:func:`main`), the checks before rl-zoo3 starts, and the hand-over
  to rl-zoo3's ``train`` and ``enjoy``;
- :mod:`sb3_xdomain.zoo.algorithms`: the classes rl-zoo3 runs (``ZooCrossDomainPGELLA``, ``ZooPGELLA``,
  ``ZooPG``), their Optuna samplers and :func:`register_algorithms`;
- :mod:`sb3_xdomain.zoo.search_space`: the hyperparameter search space (also that of
  ``sb3_xdomain.experiments.tune``);
- :mod:`sb3_xdomain.zoo.yml_entries`: the checks of a hyperparameter entry (:func:`check_hyperparams`) and the
  best trial as one (:func:`best_hyperparameters`);
- :mod:`sb3_xdomain.zoo.experiment_manager`: rl-zoo3's ``ExperimentManager`` as the zoo's ``train`` runs it;
- :mod:`sb3_xdomain.zoo.callbacks`: the Monitor record, the end-of-training report and the env ``enjoy`` plays;
- :mod:`sb3_xdomain.zoo.log_folder`: the safe reading of a log folder before ``enjoy`` (:func:`check_log_folder`).
"""

from sb3_xdomain.zoo.algorithms import (
    ZOO_ALGOS,
    ZOO_SAMPLERS,
    ZooCrossDomainPGELLA,
    ZooPG,
    ZooPGELLA,
    convert_xdomain_params,
    register_algorithms,
    sample_cdpgella_params,
    sample_pg_params,
    sample_pgella_params,
    steps_to_calls,
)
from sb3_xdomain.zoo.callbacks import MonitorRecordCallback, TaskReturnsReportCallback, TaskReturnsVecEnv
from sb3_xdomain.zoo.cli import COMMANDS, HYPERPARAMS_PACKAGE, USAGE, default_config, main
from sb3_xdomain.zoo.experiment_manager import BEST_HYPERPARAMS_FILE, PROG, ZooExperimentManager
from sb3_xdomain.zoo.log_folder import LogFolderLoader, UnsafeLogFolderError, check_log_folder
from sb3_xdomain.zoo.yml_entries import (
    EVALUATED_KEYS,
    UNSUPPORTED_KEYS,
    ZOO_KEYS,
    ZOO_SUPPLIED,
    ZooConfigError,
    best_hyperparameters,
    check_hyperparams,
    literal_data,
    nested_place,
)

__all__ = [
    "BEST_HYPERPARAMS_FILE",
    "COMMANDS",
    "EVALUATED_KEYS",
    "HYPERPARAMS_PACKAGE",
    "PROG",
    "UNSUPPORTED_KEYS",
    "USAGE",
    "ZOO_ALGOS",
    "ZOO_KEYS",
    "ZOO_SAMPLERS",
    "ZOO_SUPPLIED",
    "LogFolderLoader",
    "MonitorRecordCallback",
    "TaskReturnsReportCallback",
    "TaskReturnsVecEnv",
    "UnsafeLogFolderError",
    "ZooConfigError",
    "ZooCrossDomainPGELLA",
    "ZooExperimentManager",
    "ZooPG",
    "ZooPGELLA",
    "best_hyperparameters",
    "check_hyperparams",
    "check_log_folder",
    "convert_xdomain_params",
    "default_config",
    "literal_data",
    "main",
    "nested_place",
    "register_algorithms",
    "sample_cdpgella_params",
    "sample_pg_params",
    "sample_pgella_params",
    "steps_to_calls",
]
