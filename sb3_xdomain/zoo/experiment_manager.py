"""
:class:`ZooExperimentManager`: rl-zoo3's ``ExperimentManager`` as the zoo's ``train`` runs it, which checks this
package's hyperparameter entries, adds the zoo's callbacks and writes ``-optimize``'s best trial as a hyperparameter
file (:data:`BEST_HYPERPARAMS_FILE`).
"""

from __future__ import annotations

import copy
import os
import sys
from collections.abc import Callable
from typing import Any, ClassVar

import optuna
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from stable_baselines3.common.callbacks import (
    BaseCallback,
    ProgressBarCallback,
)
from stable_baselines3.common.env_util import unwrap_wrapper
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import VecEnv

from sb3_xdomain.cdpgella.callbacks import RoundProgressBarCallback
from sb3_xdomain.zoo.algorithms import ZOO_ALGOS
from sb3_xdomain.zoo.callbacks import MonitorRecordCallback, TaskReturnsReportCallback
from sb3_xdomain.zoo.yml_entries import best_hyperparameters, check_hyperparams

#: The zoo's command line (``python -m sb3_xdomain.zoo``), as messages name it.
PROG = "sb3_xdomain.zoo"
#: The file ``-optimize`` writes into the run's log folder: the best trial as a hyperparameter file.
BEST_HYPERPARAMS_FILE = "best_hyperparams.yml"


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
