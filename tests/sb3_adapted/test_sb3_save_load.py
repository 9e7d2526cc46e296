"""Adapted from SB3's tests/test_save_load.py (the tests that concern an algorithm; SB3's own ``open_path`` helpers,
the replay buffer, SAC's entropy coefficient, DQN's q-net and CNN feature extractors have no counterpart here)."""

import base64
import json
import os
import tempfile
import warnings
import zipfile
from collections import OrderedDict
from copy import deepcopy

import numpy as np
import pytest
import torch as th
from _adapt import MODEL_LIST, make
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvBox
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, get_device
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_xdomain import TaskSpaceError
from sb3_xdomain.cdpgella.persistence.serialization import SerializationError

pytestmark = pytest.mark.sb3_adapted  # left out of the default run (pyproject.toml)

NO_PICKLE = pytest.mark.xfail(strict=True, raises=SerializationError, reason=(
    "design: a model file holds no pickle, so a lambda learning rate or sigma cannot be saved (SB3 pickles it); "
    "floats and SB3's schedule classes are saved"))
RANDOM_PARAMETERS = pytest.mark.xfail(strict=True, raises=(NotImplementedError, ValueError, RuntimeError), reason=(
    "design: the parameters are the tasks' θ_t views, integer tensors (a task's index, the knowledge's metadata "
    "bytes) and the knowledge's arrays, which must agree with its statistics: th.rand_like of every tensor is "
    "not a valid state"))

HORIZON = 100  # IdentityEnvBox is not registered with a time limit: the algorithm is told its episode length


def select_env():
    return IdentityEnvBox(-10, 10)


@RANDOM_PARAMETERS
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load(tmp_path, model_class):
    env = DummyVecEnv([select_env])
    model = make(model_class, env, learning_rate=1e-3, horizon=HORIZON, verbose=1)
    model.learn(total_timesteps=128)

    env.reset()
    observations = np.concatenate([env.step([env.action_space.sample()])[0] for _ in range(10)], axis=0)
    original_params = deepcopy(model.get_parameters())

    invalid_object_params = deepcopy(original_params)
    invalid_object_params["I_should_not_be_a_valid_object"] = "and_I_am_an_invalid_tensor"
    with pytest.raises(ValueError):
        model.set_parameters(invalid_object_params, exact_match=True)
    with pytest.raises(ValueError):
        model.set_parameters(invalid_object_params, exact_match=False)
    missing_object_params = dict(list(original_params.items())[:-1])
    with pytest.raises(ValueError):
        model.set_parameters(missing_object_params, exact_match=True)
    missing_state_dict_tensor_params = {
        name: dict(list(params.items())[:-1]) for name, params in original_params.items()}
    with pytest.raises(RuntimeError):
        model.set_parameters(missing_state_dict_tensor_params, exact_match=True)

    # Random values in every tensor but the last of each state dict must be taken.
    random_params = {
        name: params if "optim" in name
        else OrderedDict((key, th.rand_like(value)) for key, value in list(params.items())[:-1])
        for name, params in original_params.items()}
    model.set_parameters(random_params, exact_match=False)
    new_params = model.get_parameters()
    for name in original_params:
        if "optim" in name:
            continue
        last_key = list(original_params[name])[-1]
        for key in original_params[name]:
            if key == last_key:
                assert th.allclose(original_params[name][key], new_params[name][key])
            else:
                assert not th.allclose(original_params[name][key], new_params[name][key])
    params = new_params
    selected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "test_save.zip")
    del model

    for device in ["auto", "cpu", "cuda"]:
        model = model_class.load(str(tmp_path / "test_save.zip"), env=env, device=device)
        assert model.device.type == get_device(device).type
        assert model.policy.device.type == get_device(device).type
        new_params = model.get_parameters()
        for name in new_params:
            if "optim" in name:
                continue
            for key in params[name]:
                assert new_params[name][key].device.type == get_device(device).type
                assert th.allclose(params[name][key].to("cpu"), new_params[name][key].to("cpu"))
        new_selected_actions, _ = model.predict(observations, deterministic=True)
        assert np.allclose(selected_actions, new_selected_actions, 1e-4)
        model.learn(total_timesteps=128)
        del model

    model = model_class.load(tmp_path / "test_save.zip")
    model.policy = th.compile(model.policy)
    model.save(tmp_path / "test_save.zip")
    model_class.load(tmp_path / "test_save.zip")
    os.remove(tmp_path / "test_save.zip")


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_without_random_parameters(tmp_path, model_class):
    """test_save_load from "Check" on: the same save/load/device/learn/compile checks, on the learned parameters
    (the random-parameter step is test_save_load's, which fails here for the documented reason)."""
    env = DummyVecEnv([select_env])
    model = make(model_class, env, learning_rate=1e-3, horizon=HORIZON, verbose=1)
    model.learn(total_timesteps=128)
    env.reset()
    observations = np.concatenate([env.step([env.action_space.sample()])[0] for _ in range(10)], axis=0)
    params = deepcopy(model.get_parameters())
    selected_actions, _ = model.predict(observations, deterministic=True)
    model.save(tmp_path / "test_save.zip")
    for device in ["auto", "cpu", "cuda"]:
        model = model_class.load(str(tmp_path / "test_save.zip"), env=env, device=device)
        assert model.device.type == get_device(device).type
        assert model.policy.device.type == get_device(device).type
        new_params = model.get_parameters()
        for name in new_params:
            for key in params[name]:
                assert new_params[name][key].device.type == get_device(device).type
                assert th.allclose(params[name][key].to("cpu"), new_params[name][key].to("cpu"))
        assert np.allclose(selected_actions, model.predict(observations, deterministic=True)[0], 1e-4)
        model.learn(total_timesteps=128)
    model = model_class.load(tmp_path / "test_save.zip")
    model.policy = th.compile(model.policy)
    model.save(tmp_path / "test_save.zip")
    model_class.load(tmp_path / "test_save.zip")


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_set_env(tmp_path, model_class):
    env = DummyVecEnv([select_env])
    env2 = DummyVecEnv([select_env])
    env3 = select_env()
    env4 = DummyVecEnv([select_env for _ in range(2)])
    # A round is N trajectories of HORIZON steps: SB3's 64 steps become one round.
    steps = 2 * HORIZON
    model = make(model_class, env, horizon=HORIZON)
    model.learn(total_timesteps=64)
    assert model.num_timesteps == steps

    model.set_env(env2, force_reset=True)
    assert model._last_obs is None
    model.learn(total_timesteps=64, reset_num_timesteps=True)
    assert model.num_timesteps == steps

    model.set_env(env3)
    model.learn(total_timesteps=64)
    # SB3 refuses another number of envs with an AssertionError; a VecEnv of several envs is refused here with a
    # ValueError that says n_trajectories plays the part of n_envs.
    with pytest.raises(ValueError):
        model.set_env(env4)

    model.set_env(model.get_env(), force_reset=False)
    assert model._last_obs is not None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 2 * steps

    current_env = model.get_env()
    model.save(tmp_path / "test_save.zip")
    del model
    model = model_class.load(tmp_path / "test_save.zip", env=current_env, force_reset=False)
    assert model._last_obs is not None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 3 * steps

    del model
    model = model_class.load(tmp_path / "test_save.zip", env=env3, force_reset=True)
    assert model._last_obs is None
    model.learn(total_timesteps=64, reset_num_timesteps=False)
    assert model.num_timesteps == 3 * steps



@pytest.mark.xfail(strict=True, raises=ValueError, reason=(
    "design: a round samples n_trajectories episodes of the task itself; n_trajectories plays the part of n_envs "
    "and a VecEnv of several envs is refused (SB3 loads a model onto another number of envs)"))
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_set_env_load_with_more_envs(tmp_path, model_class):
    """The end of SB3's test_set_env: load the model with a VecEnv of 2 envs, then learn."""
    make(model_class, DummyVecEnv([select_env]), horizon=HORIZON).learn(64).save(tmp_path / "test_save.zip")
    env4 = DummyVecEnv([select_env for _ in range(2)])
    model = model_class.load(tmp_path / "test_save.zip", env=env4)
    model.learn(total_timesteps=64)


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_exclude_include_saved_params(tmp_path, model_class):
    env = DummyVecEnv([select_env])
    model = make(model_class, env, horizon=HORIZON, verbose=2)
    model.save(tmp_path / "test_save", exclude=["verbose"])
    del model
    model = model_class.load(str(tmp_path / "test_save.zip"))
    assert model.verbose != 2

    model.verbose = 2
    model.save(tmp_path / "test_save", exclude=["verbose"], include=["verbose"])
    del model
    custom_objects = dict(learning_rate=2e-5, dummy=1.0)
    model = model_class.load(str(tmp_path / "test_save.zip"), custom_objects=custom_objects, print_system_info=True)
    assert model.verbose == 2
    assert model.learning_rate == custom_objects["learning_rate"]
    assert not hasattr(model, "dummy")


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_env_cnn(tmp_path, model_class):
    # SB3 learns an image env with "CnnPolicy"; the only policy here is linear in a flat state vector.
    env = FakeImageEnv(screen_height=40, screen_width=40, n_channels=2, discrete=False)
    with pytest.raises(TaskSpaceError):  # refused with a message, not learned
        make(model_class, env, horizon=HORIZON)


@RANDOM_PARAMETERS
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_policy(tmp_path, model_class):
    env = DummyVecEnv([select_env])
    model = make(model_class, env, learning_rate=1e-3, horizon=HORIZON, verbose=1)
    model.learn(total_timesteps=128)
    env.reset()
    observations = np.concatenate([env.step([env.action_space.sample()])[0] for _ in range(10)], axis=0)

    policy = model.policy
    policy_class = policy.__class__
    params = deepcopy(policy.state_dict())
    random_params = {name: th.rand_like(param) for name, param in params.items()}
    policy.load_state_dict(random_params)
    new_params = policy.state_dict()
    for key in params:
        assert not th.allclose(params[key], new_params[key]), "Parameters did not change as expected."
    params = new_params
    selected_actions, _ = policy.predict(observations, deterministic=True)
    policy.save(tmp_path / "policy.pkl")
    del policy

    policy = policy_class.load(tmp_path / "policy.pkl")
    new_params = policy.state_dict()
    for key in params:
        assert th.allclose(params[key], new_params[key])
    new_selected_actions, _ = policy.predict(observations, deterministic=True)
    assert np.allclose(selected_actions, new_selected_actions, 1e-4)


@NO_PICKLE
def test_load_invalid_object(tmp_path):
    model_class = MODEL_LIST[0]
    path = str(tmp_path / "model.zip")
    make(model_class, "Pendulum-v1", learning_rate=lambda _: 1.0).save(path)
    with zipfile.ZipFile(path, mode="r") as archive:
        json_data = json.loads(archive.read("data").decode())
    serialization = json_data["learning_rate"][":serialized:"]
    new_bytes = base64.b64decode(serialization.encode()).replace(b"CodeType", b"CodeTyps")
    json_data["learning_rate"][":serialized:"] = base64.b64encode(new_bytes).decode()
    # SB3 rewrites the entry with the `zip` command; Python's zipfile does the same here.
    with zipfile.ZipFile(path) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    entries["data"] = json.dumps(json_data, indent=4).encode()
    with zipfile.ZipFile(path, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    with pytest.warns(UserWarning, match=r"custom_objects"):
        model_class.load(path)
    with warnings.catch_warnings(record=True) as record:
        model_class.load(path, custom_objects=dict(learning_rate=lambda _: 1.0))
    assert len(record) == 0


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_settings_kept_on_reload(tmp_path, model_class):
    # SB3's test_dqn_target_update_interval: a constructor setting does not change when the model is reloaded.
    make(model_class, "Pendulum-v1", update_every=3).save(tmp_path / "model")
    model = model_class.load(tmp_path / "model")
    assert model.update_every == 3


@pytest.mark.filterwarnings("error")
def test_no_resource_warning(tmp_path):
    model_class = MODEL_LIST[0]
    make(model_class, "Pendulum-v1", device="cpu").save(tmp_path / "model")
    model_class.load(tmp_path / "model", device="cpu")
    make(model_class, "Pendulum-v1", device="cpu").save(str(tmp_path / "model"))
    model_class.load(str(tmp_path / "model"), device="cpu")
    with tempfile.TemporaryFile() as fp:
        make(model_class, "Pendulum-v1", device="cpu").save(fp)
        model_class.load(fp, device="cpu")
        assert not fp.closed


@NO_PICKLE
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_cast_lr_schedule(tmp_path, model_class):
    model = make(model_class, "Pendulum-v1", learning_rate=lambda t: t * np.sin(1.0))
    assert type(model.lr_schedule(1.0)) is float
    assert np.allclose(model.lr_schedule(0.5), 0.5 * np.sin(1.0))
    model.save(tmp_path / "model.zip")
    model = model_class.load(tmp_path / "model.zip")
    assert type(model.lr_schedule(1.0)) is float
    assert np.allclose(model.lr_schedule(0.5), 0.5 * np.sin(1.0))


@NO_PICKLE
@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_backward_compatible(tmp_path, model_class):
    # SB3 checks learning_rate and PPO's clip_range; the schedule besides the learning rate here is sigma.
    env = DummyVecEnv([lambda: IdentityEnvBox(-1, 1)])
    model = make(model_class, env, horizon=HORIZON, learning_rate=lambda _: 0.001, sigma=lambda _: 0.3)
    model.learn(total_timesteps=100)
    model.save(tmp_path / "test_schedule_safe.zip")
    model = model_class.load(tmp_path / "test_schedule_safe.zip", env=env)
    assert model.learning_rate(0) == 0.001
    assert model.learning_rate.__name__ == "<lambda>"
    assert model.sigma(0) == 0.3


@pytest.mark.parametrize("model_class", MODEL_LIST)
def test_save_load_clip_range_portable(tmp_path, model_class):
    # The learning-rate schedule is a FloatSchedule of a ConstantSchedule (no lambda closure) by default.
    env = DummyVecEnv([lambda: IdentityEnvBox(-1, 1)])
    model = make(model_class, env, horizon=HORIZON, learning_rate=0.2)
    model.learn(total_timesteps=128)
    assert isinstance(model.lr_schedule, FloatSchedule)
    assert isinstance(model.lr_schedule.value_schedule, ConstantSchedule)
    assert model.lr_schedule.value_schedule.val == 0.2
    model.save(tmp_path / "test_schedule_safe.zip")
    model = model_class.load(tmp_path / "test_schedule_safe.zip", env=env)
    assert isinstance(model.lr_schedule, FloatSchedule)
    assert isinstance(model.lr_schedule.value_schedule, ConstantSchedule)
    assert model.lr_schedule.value_schedule.val == 0.2
