"""The tuned baselines' rl-zoo3 files (``hyperparams/{ars,ppo,trpo}.yml``) and sb3_xdomain.experiments.baselines."""

import os
import pathlib
from importlib import resources

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

import sb3_xdomain.envs  # noqa: F401  (registers the ids)
from sb3_xdomain.envs import ENV_IDS
from sb3_xdomain.experiments.baselines import (
    BUDGETS,
    TUNED_ALGOS,
    WidenedTrial,
    format_literal,
    make_tuned_model,
    mean_action,
    parse_literal,
    tuned_hyperparameters,
)
from sb3_xdomain.zoo import main as zoo_main

SHIPPED = [algo for algo in TUNED_ALGOS if (resources.files("sb3_xdomain.hyperparams") / f"{algo}.yml").is_file()]
# Sizes overridden (where an entry has them) so that a few hundred steps take seconds: ARS steps 2 n_delta whole
# episodes per update, PPO/TRPO a whole rollout of n_steps.
FAST = {"n_delta": 2, "n_top": 1, "n_steps": 64, "batch_size": 32, "n_epochs": 1, "n_critic_updates": 1}


def _path(algo):
    return str(resources.files("sb3_xdomain.hyperparams") / f"{algo}.yml")


def test_a_file_is_shipped():
    assert "ars" in SHIPPED


@pytest.mark.parametrize("algo", SHIPPED)
def test_each_file_has_the_six_domains_at_their_budgets(algo):
    text = pathlib.Path(_path(algo)).read_text()
    entries = yaml.safe_load(text)
    assert sorted(entries) == sorted(ENV_IDS.values())
    for env_id, entry in entries.items():
        assert entry["n_timesteps"] == BUDGETS[env_id]
        assert tuned_hyperparameters(algo, env_id) == entry
        for key in ("policy_kwargs", "normalize"):
            if isinstance(entry.get(key), str):
                parse_literal(entry[key])  # literal data only
    assert "trials" in text.split("\n\n")[0]  # the header says how it was tuned


@pytest.mark.parametrize("algo", SHIPPED)
def test_every_entry_trains_with_the_zoo(algo, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for env_id in ENV_IDS.values():
        entry = tuned_hyperparameters(algo, env_id)
        fast = [f"{key}:{value}" for key, value in FAST.items() if key in entry]
        zoo_main(["train", "--algo", algo, "--env", env_id, "-conf", _path(algo), "-n", "200", "-f", "logs",
                  "--seed", "0", "--eval-freq", "-1", "--device", "cpu", *(["--hyperparams", *fast] if fast else [])])
        name = env_id.replace("/", "-")
        assert os.path.isfile(tmp_path / "logs" / algo / f"{name}_1" / f"{name}.zip")


@pytest.mark.parametrize("algo", SHIPPED)
def test_make_tuned_model_builds_and_learns_on_every_domain(algo):
    for env_id in ENV_IDS.values():
        entry = tuned_hyperparameters(algo, env_id)
        entry.update({key: value for key, value in FAST.items() if key in entry})
        model, vec_env = make_tuned_model(algo, lambda env_id=env_id: gym.make(env_id), seed=0, hyperparams=entry,
                                          device="cpu")
        model.learn(200)
        assert isinstance(vec_env, VecNormalize) == bool(entry.get("normalize"))
        states = np.zeros((3, *vec_env.observation_space.shape))
        action = mean_action(model, vec_env, states)
        assert action.shape == (3, *vec_env.action_space.shape) and np.all(np.isfinite(action))


@pytest.mark.parametrize("algo", ["ppo", "trpo", "sac", "td3"])
def test_make_tuned_model_builds_the_other_algorithms_from_an_entry(algo):
    entry = {"n_timesteps": 200, "policy": "MlpPolicy", "policy_kwargs": "dict(net_arch=[16])"}
    entry.update({"normalize": True, "n_steps": 64, "batch_size": 32} if algo in ("ppo", "trpo") else
                 {"learning_starts": 100, "noise_type": "normal", "noise_std": 0.1} if algo == "td3" else
                 {"learning_starts": 100})
    model, vec_env = make_tuned_model(algo, lambda: gym.make(ENV_IDS["DM"]), seed=0, hyperparams=entry, device="cpu")
    model.learn(200)
    assert np.all(np.isfinite(mean_action(model, vec_env, np.zeros((2, *vec_env.observation_space.shape)))))


def test_make_tuned_model_reads_the_packaged_entry_from_the_env_id():
    model, vec_env = make_tuned_model("ars", lambda: gym.make(ENV_IDS["CP"]), seed=1, device="cpu")
    entry = tuned_hyperparameters("ars", ENV_IDS["CP"])
    assert model.n_delta == entry["n_delta"] and model.seed == 1
    assert isinstance(vec_env, VecNormalize) and not vec_env.norm_reward


def test_schedules_and_policy_kwargs_as_rl_zoo3_builds_them():
    entry = {"n_timesteps": 100, "policy": "MlpPolicy", "normalize": True, "n_steps": 64, "batch_size": 32,
             "gamma": 0.95, "learning_rate": "lin_0.001",
             "policy_kwargs": "dict(net_arch=dict(pi=[8], vf=[8]), activation_fn=nn.ReLU)"}
    model, vec_env = make_tuned_model("ppo", lambda: gym.make(ENV_IDS["SM"]), seed=0, hyperparams=entry, device="cpu")
    assert model.lr_schedule(1.0) == pytest.approx(0.001) and model.lr_schedule(0.5) == pytest.approx(0.0005)
    assert model.policy.activation_fn is nn.ReLU and model.policy.net_arch == {"pi": [8], "vf": [8]}
    assert vec_env.gamma == 0.95  # rl-zoo3 normalises the return with the algorithm's discount


def test_policy_kwargs_are_parsed_as_data_not_code():
    text = "dict(net_arch=dict(pi=[64, 64], vf=[64]), activation_fn=nn.Tanh, log_std_init=-1.5, ortho_init=False)"
    value = parse_literal(text)
    assert value == {"net_arch": {"pi": [64, 64], "vf": [64]}, "activation_fn": nn.Tanh, "log_std_init": -1.5,
                     "ortho_init": False}
    assert parse_literal(format_literal(value)) == value
    for code in ("__import__('os').system('true')", "dict(**x)", "nn.Module.__subclasses__()", "open('f')"):
        with pytest.raises(ValueError):
            parse_literal(code)


def test_widened_trial_replaces_only_the_named_ranges():
    study = optuna.create_study()
    trial = WidenedTrial(study.ask(), {"learning_rate": (0.1, 0.2)})
    assert 0.1 <= trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True) <= 0.2
    assert 0.0 <= trial.suggest_float("delta_std", 0.0, 0.3) <= 0.3
    assert trial.params["learning_rate"] >= 0.1
