"""
Tuned baselines: rl-zoo3 hyperparameter files ``hyperparams/<algo>.yml`` keyed by the six domain ids (shipped:
:data:`TUNED_ALGOS`, ``ars.yml``, ``ppo.yml`` and ``trpo.yml``; SAC and TD3 are not tuned, see ``docs/results.md``), and
the API that builds a model from them as rl-zoo3 would.

Anyone can run a tuned baseline with the zoo (it hands algorithms other than its own straight to rl-zoo3)::

    python -m sb3_xdomain.zoo train --algo ars --env xdomain/CartPole-v0 -conf hyperparams/ars.yml \\
        --env-kwargs cart_mass:1.0 pole_mass:0.2

and :func:`make_tuned_model` builds the same model for any env factory (the comparison's tasks);
:func:`mean_action` is its deterministic action at raw states (through its ``VecNormalize`` statistics).

**How the files are tuned** (each file's header says it for its algorithm, each domain's comments give its
studies): rl-zoo3's own optimizer (``-optimize``: Optuna TPE with rl-zoo3's 10 random start-up trials, median
pruner, rl-zoo3's samplers of ``rl_zoo3.hyperparams_opt``), 16 trials per domain — the number of trials our own
base-learner settings got (:mod:`sb3_xdomain.experiments.tune`) — at the stream's per-task step budget of the domain
(:data:`BUDGETS`). rl-zoo3's objective trains and evaluates on one env, so each domain is tuned on its first task of
the held-apart suite seed 1000 (``make_paper_suite(seed=1000, tasks_per_domain=1)``, passed as ``--env-kwargs``;
never the reported seeds 0-29). The objective is rl-zoo3's: the mean return of the last of ``--n-evaluations 5``
evaluations of 10 deterministic episodes. Where a best trial sat at a bound of one of rl-zoo3's ranges, the range is
widened (:data:`WIDENED`): rl-zoo3's own sampler is run on a trial whose ``suggest_*`` ranges are replaced
(:class:`WidenedTrial`, registered in ``rl_zoo3.hyperparams_opt.HYPERPARAMS_SAMPLER``)::

    python -m sb3_xdomain.experiments.baselines optimize --algo ars --env xdomain/SimpleMass-v0 [--widen [N]] \\
        --log-folder LOG --storage LOG/ars.log
    python -m sb3_xdomain.experiments.baselines write --algo ars --storage LOG/ars.log   # -> hyperparams/ars.yml

``optimize`` writes the base file (budget and :data:`FIXED` keys) and runs ``python -m sb3_xdomain.zoo train
-optimize ...`` (:func:`optimize_arguments`) in this process, the study in an Optuna journal file, so that it can be
resumed (``--n-trials`` more, with another ``--seed``); ``write`` turns each domain's best trial into the entry
(rl-zoo3's ``HYPERPARAMS_CONVERTER``) with comments on its studies. Run it with ``OMP_NUM_THREADS=1``.
"""

from __future__ import annotations

import argparse
import ast
import copy
import math
import os
import sys
import tempfile
import textwrap
from collections.abc import Callable, Sequence
from importlib import resources
from typing import Any

import gymnasium as gym
import numpy as np
import optuna
import yaml
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from torch import nn

import sb3_xdomain.envs as xdomain_envs
from sb3_xdomain.envs import ENV_IDS, make_paper_suite, reference_returns

# The files shipped; FIXED lists every algorithm the commands can tune.
TUNED_ALGOS = ("ars", "ppo", "trpo")
HYPERPARAMS_PACKAGE = "sb3_xdomain.hyperparams"
TUNING_SEED = 1000
N_TRIALS = 16
N_EVALUATIONS = 5
EVAL_EPISODES = 10
# Per-task step budget of each domain: the mean over seeds of the lifelong learner's steps on the domain's first task.
BUDGETS = {ENV_IDS["SM"]: 16111, ENV_IDS["DM"]: 13056, ENV_IDS["CP"]: 12500, ENV_IDS["DCP"]: 16111,
           ENV_IDS["Bike"]: 12778, ENV_IDS["HC"]: 18611}
# The keys that are not tuned (rl-zoo3's usual choices for continuous control).
FIXED: dict[str, dict[str, Any]] = {
    "ars": {"policy": "LinearPolicy", "normalize": "dict(norm_obs=True, norm_reward=False)"},
    "ppo": {"policy": "MlpPolicy", "normalize": True},
    "trpo": {"policy": "MlpPolicy", "normalize": True},
    "sac": {"policy": "MlpPolicy"},
    "td3": {"policy": "MlpPolicy"},
}
# Ranges of rl-zoo3's samplers replaced by ``--widen N`` (WIDENED[algo][N - 1], name: (low, high)); a range not
# named keeps rl-zoo3's. Level 2 is for domains whose best trial of level 1 still sat at a widened bound.
WIDENED: dict[str, list[dict[str, tuple[float, float]]]] = {
    # SimpleMass with rl-zoo3's ranges: the best trial had n_delta_pow 2 (its low bound) and learning_rate 0.0018
    # (upper bound 0.002), and no trial moved far from the zero policy.
    # Level 2: DoubleMass and CartPole, whose best trial of level 1 had learning_rate 0.41 (bound 0.5).
    "ars": [{"learning_rate": (1e-5, 0.5), "n_delta_pow": (0, 6)},
            {"learning_rate": (1e-5, 5.0), "n_delta_pow": (0, 6)}],
}
# What each file's header says about its studies beyond the per-domain comments.
NOTES = {
    "ars": "rl-zoo3's ranges were tried on SimpleMass (16 trials): no trial moved far from the zero policy and the "
           "best sat at n_delta_pow's low and learning_rate's high bound, so every domain got its 16 trials with the "
           "widened ranges 1 (n_delta_pow 0 is n_delta = 1, the smallest possible: that bound cannot be widened). "
           "On DoubleMass and CartPole the best of those sat at learning_rate's widened high bound (0.41 of 0.5): "
           "they got 16 more trials with the ranges 2, and each entry is the best trial of all its domain's "
           "studies. DoubleCartPole's study was stopped after 3 trials (1-2 min a trial) to give the other domains "
           "theirs first, then resumed with --seed 1001 (rl-zoo3 seeds its sampler with --seed: the same seed would "
           "draw the same random trials again; the task is the same, the env's start-state noise is seeded 1001).",
    "ppo": "Every domain got its 16 trials with rl-zoo3's ranges (release 0.3; 40-70 s a trial on the busy 2-core "
           "machine, about 15 minutes a domain). The ranges were not widened where a best trial sat at a bound (each "
           "domain says which): widening would have given PPO more trials than our own settings got, unless its "
           "16 were split between the two ranges.",
    "trpo": "Every domain got its 16 trials with rl-zoo3's ranges (release 0.4; about 34 s a trial on the 2-core "
            "machine with two other jobs running, 55 minutes for the six domains), run from a frozen checkout of "
            "the package's code. The ranges were not widened where a best trial sat at a bound (each domain says "
            "which), as for PPO.",
}
ACTIVATIONS = {name: getattr(nn, name) for name in ("Tanh", "ReLU", "ELU", "LeakyReLU", "Sigmoid", "Identity")}


# ---------------------------------------------------------------------------------------------------- reading
def parse_literal(text: str) -> Any:
    """
    A hyperparameter string of rl-zoo3's files (``"dict(net_arch=[64, 64], activation_fn=nn.Tanh)"``) as data,
    without ``eval``: literals, ``dict(key=value, ...)`` and the activation classes ``nn.Tanh``, ``nn.ReLU``, ...

    :param text: The string.
    :return: The value it denotes.
    :raises ValueError: For anything else (a call of another name, a variable, an expression).
    """

    def value(node: ast.expr) -> Any:
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "dict" and not node.args:
            if any(keyword.arg is None for keyword in node.keywords):
                raise ValueError(f"`**` in {text!r}")
            return {keyword.arg: value(keyword.value) for keyword in node.keywords}
        if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "nn"
                and node.attr in ACTIVATIONS):
            return ACTIVATIONS[node.attr]
        if isinstance(node, ast.List | ast.Tuple):
            items = [value(item) for item in node.elts]
            return items if isinstance(node, ast.List) else tuple(items)
        if isinstance(node, ast.Dict) and None not in node.keys:
            return {value(key): value(item) for key, item in zip(node.keys, node.values)}  # type: ignore[arg-type]
        return ast.literal_eval(node)

    try:
        return value(ast.parse(text.strip(), mode="eval").body)
    except (SyntaxError, ValueError, TypeError) as error:
        raise ValueError(f"Not a literal hyperparameter value: {text!r} ({error})") from error


def tuned_hyperparameters(algo: str, env_id: str) -> dict[str, Any]:
    """
    The tuned rl-zoo3 entry of an algorithm for a domain, as written in the packaged ``hyperparams/<algo>.yml``
    (strings such as ``policy_kwargs`` and ``normalize`` are left as rl-zoo3 reads them).

    :param algo: An algorithm with a file (:data:`TUNED_ALGOS`).
    :param env_id: One of :data:`sb3_xdomain.envs.ENV_IDS`.
    :return: A copy of the entry.
    :raises KeyError: For an algorithm without a file or an env id without an entry.
    """
    path = resources.files(HYPERPARAMS_PACKAGE) / f"{algo}.yml"
    if algo not in FIXED or not path.is_file():
        raise KeyError(f"No tuned hyperparameters for {algo!r}; tuned: {', '.join(TUNED_ALGOS)}.")
    entries = yaml.safe_load(path.read_text())
    if env_id not in entries:
        raise KeyError(f"{algo}.yml has no entry for {env_id!r}; it has {', '.join(entries)}.")
    return copy.deepcopy(entries[env_id])


# ---------------------------------------------------------------------------------------------------- building
class TunedModelBuilder(ExperimentManager):
    """
    rl-zoo3's ``ExperimentManager`` reduced to building a model from one hyperparameter entry on an env factory:
    its own preprocessing (schedules such as ``"lin_0.001"``, ``normalize``, ``n_envs``, action noise) and its
    ``VecNormalize`` wrapping, with the env made by the factory instead of ``gym.make(env_id)``.
    """

    def __init__(self, algo: str, env_id: str, env_factory: Callable[[], gym.Env], seed: int, device: str = "auto"):
        super().__init__(argparse.Namespace(), algo, env_id, log_folder=tempfile.gettempdir(), seed=seed, verbose=0,
                         device=device)
        self.env_factory = env_factory

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> VecEnv:
        env = make_vec_env(self.env_factory, n_envs=n_envs, seed=self.seed)
        return self._maybe_normalize(env, eval_env)

    def build(self, entry: dict[str, Any]) -> tuple[BaseAlgorithm, VecEnv]:
        """
        The model of an entry and its training VecEnv (rl-zoo3's ``setup_experiment`` without files or callbacks).

        :param entry: An rl-zoo3 entry (:func:`tuned_hyperparameters`); strings of ``policy_kwargs`` and
            ``normalize`` are parsed with :func:`parse_literal`, not evaluated.
        """
        entry = copy.deepcopy(entry)
        for key in ("policy_kwargs", "normalize"):
            if isinstance(entry.get(key), str):
                entry[key] = parse_literal(entry[key])
        entry.pop("env_kwargs", None)  # the factory's env is the task
        hyperparams, _, _, _ = self._preprocess_hyperparams(entry)
        env = self.create_envs(1 if self.algo == "ars" else self.n_envs)
        hyperparams = self._preprocess_action_noise(hyperparams, {}, env)
        model = ALGOS[self.algo](env=env, seed=self.seed, verbose=0, device=self.device, **hyperparams)
        return model, env


def make_tuned_model(algo: str, env_factory: Callable[[], gym.Env], seed: int, env_id: str | None = None,
                     hyperparams: dict[str, Any] | None = None, device: str = "auto") -> tuple[BaseAlgorithm, VecEnv]:
    """
    A model of ``algo`` with its tuned hyperparameters, built as rl-zoo3's ``train`` builds it from the packaged
    file (``VecNormalize`` if ``normalize``, ``n_envs`` copies of the env, ``policy_kwargs``, schedules).

    With ``normalize``, the policy sees normalised observations: act on ``vec_env.normalize_obs(obs)``
    (``vec_env`` is then a ``VecNormalize``; freeze it with ``vec_env.training = False`` to evaluate).

    :param algo: An algorithm with a file (:data:`TUNED_ALGOS`), or any rl-zoo3 algorithm with ``hyperparams``.
    :param env_factory: Makes one env of the task (called ``n_envs`` times).
    :param seed: The seed of the model and the envs.
    :param env_id: The entry to use (default: the id of the factory's env, ``env.spec.id``).
    :param hyperparams: An entry to use instead of the packaged one.
    :param device: The torch device.
    :return: ``(model, vec_env)``; ``model.learn(n)`` trains it (the entry's ``n_timesteps`` is the budget).
    """
    if env_id is None:
        probe = env_factory()
        env_id = probe.spec.id if probe.spec is not None else None
        probe.close()
        if env_id is None:
            raise ValueError("The factory's env has no spec: pass env_id.")
    entry = tuned_hyperparameters(algo, env_id) if hyperparams is None else hyperparams
    return TunedModelBuilder(algo, env_id, env_factory, seed, device=device).build(entry)


def mean_action(model: BaseAlgorithm, vec_env: VecEnv, states: np.ndarray) -> np.ndarray:
    """
    The model's deterministic action (the policy's mean, clipped to the action space as SB3's ``predict`` does)
    at raw env states, normalised first with the ``VecNormalize`` statistics if ``vec_env`` has them (without
    updating them).

    :param model: A model of :func:`make_tuned_model`.
    :param vec_env: Its VecEnv.
    :param states: Observations, one per row.
    :return: The actions, one per row.
    """
    states = np.asarray(states, dtype=np.float32)
    if isinstance(vec_env, VecNormalize):
        states = vec_env.normalize_obs(states)
    action, _ = model.predict(states, deterministic=True)
    return np.asarray(action)


# ---------------------------------------------------------------------------------------------------- tuning
class WidenedTrial:
    """An Optuna trial whose ``suggest_float``/``suggest_int`` use other ranges for some names (rl-zoo3's samplers
    hard-code theirs); every other call goes to the trial."""

    def __init__(self, trial: optuna.Trial, ranges: dict[str, tuple[float, float]]):
        self.trial, self.ranges = trial, ranges

    def suggest_float(self, name: str, low: float, high: float, **kwargs: Any) -> float:
        low, high = self.ranges.get(name, (low, high))
        return self.trial.suggest_float(name, low, high, **kwargs)

    def suggest_int(self, name: str, low: int, high: int, **kwargs: Any) -> int:
        low, high = self.ranges.get(name, (low, high))
        return self.trial.suggest_int(name, int(low), int(high), **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.trial, name)


def register_widened_sampler(algo: str, ranges: dict[str, tuple[float, float]]) -> None:
    """Make rl-zoo3's ``-optimize`` use its own sampler of ``algo`` with ``ranges`` replaced (:class:`WidenedTrial`)."""
    original = HYPERPARAMS_SAMPLER[algo]

    def sampler(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
        return original(WidenedTrial(trial, ranges), n_actions, n_envs, additional_args)  # type: ignore[arg-type]

    HYPERPARAMS_SAMPLER[algo] = sampler


def tuning_task(env_id: str, seed: int = TUNING_SEED) -> xdomain_envs.TaskSpec:
    """The domain's first task of the held-apart suite seed ``seed``."""
    return next(task for task in make_paper_suite(seed=seed, tasks_per_domain=1) if task.env_id == env_id)


def env_kwargs_arguments(kwargs: dict[str, Any]) -> list[str]:
    """``--env-kwargs`` arguments (``key:value``, values as Python literals) for rl-zoo3's parser."""
    return [f"{key}:{value!r}".replace(" ", "") for key, value in kwargs.items()]


def study_name(algo: str, env_id: str, widened: int) -> str:
    """The name of a domain's study in the algorithm's journal file (``widened``: the level of WIDENED, 0: none)."""
    return f"{algo}-{env_id.split('/')[-1]}{'-widened' if widened else ''}{widened if widened > 1 else ''}"


def optimize_arguments(algo: str, env_id: str, conf: str, storage: str, widened: int, log_folder: str,
                       n_trials: int = N_TRIALS, seed: int = TUNING_SEED) -> list[str]:
    """
    The ``sb3_xdomain.zoo train -optimize`` arguments of one domain's study (``n_trials`` more trials of it).

    rl-zoo3 seeds its sampler and the env with ``--seed``: a study resumed with the same seed would draw its
    first chunk's random trials again, so a second chunk is run with another ``seed``.
    """
    return ["train", "--algo", algo, "--env", env_id, "-conf", conf, "-optimize", "--n-trials", str(n_trials),
            "--n-timesteps", str(BUDGETS[env_id]), "--sampler", "tpe", "--pruner", "median",
            "--eval-episodes", str(EVAL_EPISODES), "--n-evaluations", str(N_EVALUATIONS), "--n-jobs", "1",
            "--seed", str(seed), "--device", "cpu", "--no-optim-plots", "-f", log_folder,
            "--storage", storage, "--study-name", study_name(algo, env_id, widened),
            "--env-kwargs", *env_kwargs_arguments(tuning_task(env_id).kwargs)]


def optimize(algo: str, env_id: str, storage: str, widened: int, log_folder: str, n_trials: int = N_TRIALS,
             seed: int = TUNING_SEED) -> None:
    """Run rl-zoo3's optimizer (through the zoo) for one domain, with the ranges of level ``widened`` of WIDENED."""
    from sb3_xdomain.zoo import main as zoo_main

    if widened:
        register_widened_sampler(algo, WIDENED[algo][widened - 1])
    os.makedirs(log_folder, exist_ok=True)
    conf = os.path.join(log_folder, f"base_{algo}.yml")
    with open(conf, "w") as file:
        yaml.safe_dump({env: {"n_timesteps": BUDGETS[env], **FIXED[algo]} for env in BUDGETS}, file)
    zoo_main(optimize_arguments(algo, env_id, conf, storage, widened, log_folder, n_trials, seed))


# ---------------------------------------------------------------------------------------------------- writing
def format_literal(value: Any) -> str:
    """A value of ``policy_kwargs`` as the string rl-zoo3 evaluates (and :func:`parse_literal` reads)."""
    if isinstance(value, dict):
        return "dict(" + ", ".join(f"{key}={format_literal(item)}" for key, item in value.items()) + ")"
    if isinstance(value, type) and issubclass(value, nn.Module):
        return f"nn.{value.__name__}"
    if isinstance(value, list | tuple):
        items = ", ".join(format_literal(item) for item in value)
        return f"[{items}]" if isinstance(value, list) else f"({items}{',' if len(value) == 1 else ''})"
    return repr(value)


def _rounded(value: Any) -> Any:
    return float(f"{value:.6g}") if isinstance(value, float) else value


def best_entry(algo: str, env_id: str, trial: optuna.trial.FrozenTrial) -> dict[str, Any]:
    """The yml entry of a domain from its best trial: :data:`FIXED`, the budget and rl-zoo3's conversion of the
    sampled values (``HYPERPARAMS_CONVERTER``)."""
    converted = HYPERPARAMS_CONVERTER[algo](dict(trial.params))
    entry: dict[str, Any] = {"n_timesteps": BUDGETS[env_id], **FIXED[algo]}
    for key, value in converted.items():
        entry[key] = format_literal(value) if key == "policy_kwargs" else _rounded(value)
    return entry


def at_bounds(trial: optuna.trial.FrozenTrial, margin: float = 0.05) -> list[str]:
    """The numeric parameters of a trial within ``margin`` (a fraction of the range, in log scale for log ranges)
    of a bound of their range, as ``"name (low|high)"``."""
    found = []
    for name, distribution in trial.distributions.items():
        if not isinstance(distribution, optuna.distributions.FloatDistribution | optuna.distributions.IntDistribution):
            continue
        low, high, value = distribution.low, distribution.high, trial.params[name]
        if distribution.log:
            low, high, value = math.log(low), math.log(high), math.log(value)
        fraction = (value - low) / (high - low) if high > low else 0.5
        if fraction <= margin or fraction >= 1 - margin:
            found.append(f"{name} ({'low' if fraction <= margin else 'high'})")
    return found


def ranges(trial: optuna.trial.FrozenTrial) -> str:
    """The sampled ranges of a trial, for the file's header."""
    def text(distribution: optuna.distributions.BaseDistribution) -> str:
        if isinstance(distribution, optuna.distributions.CategoricalDistribution):
            return "{" + ", ".join(map(str, distribution.choices)) + "}"
        scale = " log" if getattr(distribution, "log", False) else ""
        return f"[{distribution.low:g}, {distribution.high:g}]{scale}"  # type: ignore[attr-defined]

    return ", ".join(f"{name} {text(distribution)}" for name, distribution in trial.distributions.items())


def open_storage(storage: str) -> Any:
    """An Optuna journal file (``*.log``, as rl-zoo3 opens it) or an RDB URL."""
    if storage.endswith(".log"):
        return optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(storage))
    return storage


def study_lines(study: optuna.Study, label: str) -> tuple[list[str], optuna.trial.FrozenTrial | None]:
    """Comment lines on one study (trials, cost, best value, ranges, bounds) and its best trial."""
    finished = [trial for trial in study.trials if trial.state.is_finished()]
    pruned = sum(trial.state == optuna.trial.TrialState.PRUNED for trial in finished)
    scored = [trial for trial in finished if trial.state == optuna.trial.TrialState.COMPLETE]
    if not scored:
        return [f"#   {label}: no trial completed"], None
    best = max(scored, key=lambda trial: trial.value)  # type: ignore[arg-type, return-value]
    seconds = [(trial.datetime_complete - trial.datetime_start).total_seconds() for trial in finished
               if trial.datetime_complete and trial.datetime_start]
    bounds = at_bounds(best)
    lines = [f"#   {label}: {len(finished)} trials ({pruned} pruned, {sum(seconds) / len(seconds):.0f} s a trial), "
             f"best trial {best.number}: {best.value:.2f}",
             f"#     ranges: {ranges(best)}",
             f"#     best at a bound: {', '.join(bounds) if bounds else 'none'}"]
    if len(finished) < N_TRIALS:
        lines.append(f"#     UNFINISHED: {len(finished)} of {N_TRIALS} trials by the deadline; the best so far")
    return lines, best


def domain_block(algo: str, env_id: str, storage: Any) -> str:
    """The yml text of one domain: comments on its studies (rl-zoo3's ranges, widened) and the best entry."""
    names = {summary.study_name for summary in optuna.get_all_study_summaries(storage)}
    task = tuning_task(env_id)
    lines = [f"# {env_id}: tuned on task {task.name} of suite seed {TUNING_SEED}; objective: mean return of "
             f"{EVAL_EPISODES} deterministic episodes after {BUDGETS[env_id]} steps"]
    reference = reference_returns([task])[0]
    lines.append(f"#   for scale, on this task: zero policy {reference['zero_return']:.2f}, LQR reference controller "
                 f"{reference['reference_return']:.2f} (100 start states)")
    candidates = []
    levels = [(0, "rl-zoo3's ranges")] + [(level, f"widened ranges {level}") for level in
                                            range(1, len(WIDENED.get(algo, [])) + 1)]
    for widened, label in levels:
        if study_name(algo, env_id, widened) in names:
            study = optuna.load_study(study_name=study_name(algo, env_id, widened), storage=storage)
            more, found = study_lines(study, label)
            lines += more
            candidates += [(found.value, label, found)] if found is not None else []
    if not candidates:
        return "\n".join([*lines, "#   not tuned: no entry"]) + "\n"
    _, label, best = max(candidates, key=lambda candidate: candidate[0])
    lines.append(f"#   entry: the best trial of its studies, trial {best.number} of {label} ({best.value:.2f})")
    entry = yaml.safe_dump({env_id: best_entry(algo, env_id, best)}, sort_keys=False, default_flow_style=False)
    return "\n".join(lines) + "\n" + entry


def write_file(algo: str, storage: str, path: str) -> None:
    """Write ``hyperparams/<algo>.yml`` from the best trial of every domain's study in ``storage``."""
    opened = open_storage(storage)
    blocks = [domain_block(algo, env_id, opened) for env_id in BUDGETS]
    widened = "; ".join(f"{level} " + ", ".join(f"{name} [{low:g}, {high:g}]" for name, (low, high) in ranges.items())
                        for level, ranges in enumerate(WIDENED.get(algo, []), 1))
    header = [
        f"# Tuned {algo.upper()} baselines for the six domains, in rl-zoo3's format. Run one with",
        f"#   python -m sb3_xdomain.zoo train --algo {algo} --env <id> -conf hyperparams/{algo}.yml [--env-kwargs ...]",
        "# or build it with sb3_xdomain.experiments.baselines.make_tuned_model (as rl-zoo3 builds it).",
        "#",
        "# How it was tuned: rl-zoo3's own optimizer (-optimize: Optuna TPE with rl-zoo3's 10 random start-up",
        f"# trials, median pruner, rl-zoo3's sampler of {algo}), {N_TRIALS} trials per domain (the number our own",
        "# base-learner settings got), n_timesteps = the stream's per-task step budget of the domain, on one env:",
        f"# the domain's first task of the held-apart suite seed {TUNING_SEED} (make_paper_suite(seed={TUNING_SEED},",
        "# tasks_per_domain=1), passed as --env-kwargs; rl-zoo3's objective sees a single env, so seed 1001 was not",
        f"# used). Objective (rl-zoo3's): the mean return of the last of {N_EVALUATIONS} evaluations of "
        f"{EVAL_EPISODES} deterministic",
        "# episodes of 50 steps (returns are costs: higher is better). Command, per domain:",
        f"#   python -m sb3_xdomain.experiments.baselines optimize --algo {algo} --env ID [--widen N]",
        "# which runs in-process (after registering the widened sampler for --widen N):",
        f"#   python -m sb3_xdomain.zoo train --algo {algo} --env ID -conf base_{algo}.yml -optimize",
        f"#     --n-trials {N_TRIALS} --n-timesteps BUDGET --sampler tpe --pruner median --eval-episodes "
        f"{EVAL_EPISODES} --n-evaluations {N_EVALUATIONS}",
        f"#     --n-jobs 1 --seed {TUNING_SEED} --device cpu --no-optim-plots -f LOG --storage {storage}",
        "#     --study-name ALGO-DOMAIN[-widened[N]] --env-kwargs <the task's kwargs, key:value>",
        "#   (base_ALGO.yml: the budget as n_timesteps and the fixed keys below; OMP_NUM_THREADS=1, 2 busy cores)",
        f"# Fixed keys: {FIXED[algo]}.",
        f"# Ranges: rl-zoo3's, widened where a best trial sat at a bound: {widened or 'none'}",
        *[f"# {line}" for line in textwrap.wrap(NOTES.get(algo, ""), 110)],
        f"# Then: python -m sb3_xdomain.experiments.baselines write --algo {algo} --storage STUDIES.log",
    ]
    with open(path, "w") as file:
        file.write("\n".join(header) + "\n\n" + "\n".join(blocks))


def main(argv: Sequence[str] | None = None) -> None:
    """``optimize`` one domain's study or ``write`` an algorithm's file (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.baselines")
    parser.add_argument("command", choices=["optimize", "write"])
    parser.add_argument("--algo", required=True, choices=sorted(FIXED))
    parser.add_argument("--env", choices=list(BUDGETS), help="optimize: the domain")
    parser.add_argument("--storage", default=None, help="the studies' journal file (default logs/baselines/ALGO.log)")
    parser.add_argument("--widen", type=int, nargs="?", const=1, default=0,
                        help="optimize: with the ranges of level N (default 1) of WIDENED")
    parser.add_argument("--n-trials", type=int, default=N_TRIALS, help="optimize: trials to add to the study")
    parser.add_argument("--seed", type=int, default=TUNING_SEED, help="optimize: rl-zoo3's --seed (sampler, env)")
    parser.add_argument("--log-folder", default="logs/baselines")
    parser.add_argument("--out", default=None, help="write: the file (default hyperparams/ALGO.yml)")
    args = parser.parse_args(argv)
    storage = args.storage or os.path.join(args.log_folder, f"{args.algo}.log")
    if args.command == "optimize":
        if args.env is None:
            parser.error("optimize needs --env")
        optimize(args.algo, args.env, storage, args.widen, args.log_folder, args.n_trials, args.seed)
    else:
        write_file(args.algo, storage, args.out or os.path.join("hyperparams", f"{args.algo}.yml"))


if __name__ == "__main__":
    main(sys.argv[1:])
