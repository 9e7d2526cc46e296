"""Single-task use is plain SB3 use, and SB3 habits meet clear errors (issue 12).

Each test fails on the behaviour before the issue: a plain env in a DummyVecEnv refused, a single task's model with
the padded spaces ("please use (4,)"), float64 actions, unseeded predict noise, ``is_success`` dropped, policies that
could not be saved and loaded, nested non-tensor parameters, ``VecNormalize`` accepted but bypassed, and errors that
did not say what to do.
"""

import csv
import io

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecNormalize

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, TaskSpaceError, make_suite_stream
from sb3_xdomain.cdpgella.persistence.state_dicts import StateDictKeyError
from sb3_xdomain.cdpgella.policies import LinearGaussianPolicy, UnknownTaskError

N = 4  # trajectories per round


class Reach(gym.Env):
    """Bring a point to the origin; float32 spaces and ``info["is_success"]``: sampled episode by episode."""

    observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.uniform(-1, 1, 2).astype(np.float32)
        return self.x.copy(), {}

    def step(self, action):
        self.x = (0.9 * self.x + 0.1 * float(np.asarray(action).reshape(-1)[0])).astype(np.float32)
        distance = float(np.linalg.norm(self.x))
        return self.x.copy(), -distance, False, False, {"is_success": distance < 0.5}


def reach(horizon: int = 20) -> gym.Env:
    return gym.wrappers.TimeLimit(Reach(), max_episode_steps=horizon)


def mass() -> gym.Env:
    return gym.make("xdomain/SimpleMass-v0")


def stream():
    return make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM", "CP"), order="cycle")


@pytest.mark.parametrize("wrap", ["bare", "dummy_vec_env", "make_vec_env"])
def test_a_single_env_has_its_own_spaces(wrap):
    env = mass()
    given = {"bare": lambda: env, "dummy_vec_env": lambda: DummyVecEnv([lambda: env]),
             "make_vec_env": lambda: make_vec_env(mass, n_envs=1)}[wrap]()
    model = PG("LinearGaussianPolicy", given, n_trajectories=N, seed=0)
    assert model.observation_space == env.observation_space and model.action_space == env.action_space
    model.learn(4 * N * 50)
    assert model.tasks == [model.task_stream.tasks[0].name]
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    theta = model.transferred_weights(0)
    np.testing.assert_allclose(action, np.clip(theta @ obs, env.action_space.low, env.action_space.high))
    np.testing.assert_array_equal(action, model.predict(obs, task=0, deterministic=True)[0])
    mean, _ = evaluate_policy(model, Monitor(mass()), n_eval_episodes=2)
    assert np.isfinite(mean)


def test_eval_callback_on_the_users_own_env(tmp_path):
    model = CrossDomainPGELLA("LinearGaussianPolicy", mass(), n_trajectories=N, seed=0)
    evaluation = EvalCallback(Monitor(mass()), eval_freq=50, n_eval_episodes=2, log_path=str(tmp_path), warn=False)
    model.learn(3 * N * 50, callback=evaluation)
    assert len(evaluation.evaluations_timesteps) == 3 and np.isfinite(evaluation.best_mean_reward)


@pytest.mark.parametrize("given", ["plain", "stream"])
def test_vec_normalize_is_refused_with_what_to_do(given):
    # Training samples each task's own env: VecNormalize's statistics would never move while predict() would see
    # normalised observations. Refused, naming the alternatives (no wrapper, or a Gymnasium wrapper in the env).
    venv = VecNormalize(DummyVecEnv([mass if given == "plain" else stream]))
    with pytest.raises(ValueError, match=r"VecNormalize.*NormalizeObservation"):
        PG("LinearGaussianPolicy", venv, n_trajectories=N)
    model = PG("LinearGaussianPolicy", mass(), n_trajectories=N)
    with pytest.raises(ValueError, match="VecNormalize"):
        model.set_env(venv)


def test_actions_come_in_the_action_spaces_dtype():
    model = PG("LinearGaussianPolicy", reach(), n_trajectories=N, seed=0)
    model.learn(2 * N * 20)
    obs = np.array([0.5, -0.5], dtype=np.float32)
    for deterministic in (True, False):
        single, _ = model.predict(obs, deterministic=deterministic)
        batch, _ = model.predict(np.stack([obs, obs]), deterministic=deterministic)
        by_task, _ = model.predict(obs, task=0, deterministic=deterministic)
        assert single.dtype == batch.dtype == by_task.dtype == np.float32
        assert single.shape == (1,) and batch.shape == (2, 1) and model.action_space.contains(single)
    # The padded view of a stream is float64, as the stream's action space.
    padded = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    assert padded.predict(padded.task_stream.pad_observation(padded.task_stream.tasks[0], np.zeros(2)))[0].dtype \
        == np.float64


def test_seed_seeds_the_predict_noise():
    obs = np.array([0.5, -0.5], dtype=np.float32)
    actions = []
    for _ in range(2):
        model = PG("LinearGaussianPolicy", reach(), n_trajectories=N, seed=3)
        model.learn(N * 20)
        actions.append(np.stack([model.predict(obs, task=0, deterministic=False)[0] for _ in range(5)]))
    np.testing.assert_array_equal(actions[0], actions[1])
    assert len(np.unique(actions[0])) > 1  # it is noise
    model.set_random_seed(3)  # SB3's reseeding reseeds the noise too
    np.testing.assert_array_equal(np.stack([model.predict(obs)[0] for _ in range(5)]), actions[0])


def test_is_success_reaches_sb3(tmp_path):
    model = PG("LinearGaussianPolicy", reach(), n_trajectories=N, seed=0)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    seen = []

    def watch(local_vars, _):
        seen.extend(info["is_success"] for info in local_vars["infos"] if "is_success" in info)
        return True

    model.learn(3 * N * 20, callback=watch)
    assert len(seen) == 3 * N and len(model.ep_success_buffer) == 3 * N
    with open(tmp_path / "progress.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert all(0.0 <= float(row["rollout/success_rate"]) <= 1.0 for row in rows)


@pytest.mark.parametrize("env", ["plain", "stream"])
def test_a_policy_saves_and_loads_on_its_own(env, tmp_path):
    model = CrossDomainPGELLA("LinearGaussianPolicy", reach() if env == "plain" else stream(), n_trajectories=N,
                              seed=0, sigma=0.5)
    model.learn(3 * N * 20 if env == "plain" else 2 * N * 50)
    model.policy.save(tmp_path / "policy.pt")
    policy = LinearGaussianPolicy.load(tmp_path / "policy.pt")
    observations = np.stack([model.observation_space.sample() for _ in range(3)])
    if env == "stream":
        observations[:, -1] = [0, 1, 1]
    np.testing.assert_array_equal(policy.predict(observations, deterministic=True)[0],
                                  model.predict(observations, deterministic=True)[0])
    for name in model.tasks:  # the saved policy holds every learned task's Θ_t, by name and index
        np.testing.assert_array_equal(policy.task_policy(name).weights, model.transferred_weights(name))
    assert policy.current_sigma == 0.5
    with pytest.raises(UnknownTaskError, match="holds"):
        policy.predict(np.zeros(2), task="nope")


@pytest.mark.parametrize("cls", [CrossDomainPGELLA, PGELLA, PG])
def test_parameters_are_tensor_state_dicts_with_key_checks(cls):
    model = cls("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    model.learn(2 * N * 50)
    params = model.get_parameters()
    assert set(params) == {"policy", "knowledge"}
    assert all(isinstance(value, th.Tensor) for state in params.values() for value in state.values())
    buffer = io.BytesIO()
    th.save(params, buffer)
    buffer.seek(0)
    th.load(buffer, weights_only=True)
    for name in params:  # a state dict lacking a key is refused, each object's
        for key in params[name]:
            incomplete = {**params, name: {k: v for k, v in params[name].items() if k != key}}
            with pytest.raises(RuntimeError, match="Missing key"):
                model.set_parameters(incomplete, exact_match=True)
    extra = {**params, "knowledge": {**params["knowledge"], "unknown": th.zeros(1)}}
    with pytest.raises(RuntimeError, match="Unexpected key"):
        model.set_parameters(extra, exact_match=True)
    model.set_parameters(extra, exact_match=False)  # unknown keys ignored, as nn.Module does
    # The policy's table is the knowledge's Θ_t: loading other weights into it is refused (set the knowledge).
    name = model.tasks[0]
    edited = {**params, "policy": {**params["policy"], f"{name}.weights": params["policy"][f"{name}.weights"] + 1}}
    with pytest.raises(ValueError, match="set the knowledge"):
        model.set_parameters(edited)
    with pytest.raises(StateDictKeyError):
        model.set_parameters({"policy": params["policy"], "knowledge": {}}, exact_match=False)


def test_parameters_of_another_model_bring_its_tasks():
    source, target = (CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=seed)
                      for seed in (0, 1))
    source.learn(2 * N * 50)
    target.learn(N * 50)
    target.set_parameters(source.get_parameters())
    assert target.tasks == source.tasks
    for task in source.task_stream.tasks:
        obs = np.ones(task.observation_dim)
        np.testing.assert_array_equal(target.predict(obs, task=task.name, deterministic=True)[0],
                                      source.predict(obs, task=task.name, deterministic=True)[0])


@pytest.mark.parametrize("cls", [PG, PGELLA])
def test_load_with_the_plain_env(cls, tmp_path):
    model = cls("LinearGaussianPolicy", mass(), n_trajectories=N, seed=0)
    model.learn(2 * N * 50)
    model.save(tmp_path / "model.zip")
    reference = cls("LinearGaussianPolicy", mass(), n_trajectories=N, seed=0).learn(4 * N * 50)
    for env in (mass(), DummyVecEnv([mass])):
        loaded = cls.load(tmp_path / "model.zip", env=env)
        assert loaded.observation_space == mass().observation_space
        loaded.learn(2 * N * 50, reset_num_timesteps=False)
        np.testing.assert_array_equal(loaded.transferred_weights(0), reference.transferred_weights(0))


def test_predict_without_task_on_a_tasks_own_observation_says_task():
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    model.learn(N * 50)
    with pytest.raises(ValueError, match=r"predict\(obs, task="):
        model.predict(np.zeros(2))


def test_sb3_policy_names_and_network_settings_are_refused_with_what_to_do():
    with pytest.raises(ValueError, match=r"Policy MlpPolicy unknown.*'LinearGaussianPolicy'"):
        PG("MlpPolicy", mass())
    with pytest.raises(ValueError, match=r"net_arch.*use_bias"):
        PG("LinearGaussianPolicy", mass(), policy_kwargs=dict(net_arch=[64, 64]))
    with pytest.raises(ValueError, match=r"PG\(sigma=...\)"):
        PG("LinearGaussianPolicy", mass(), policy_kwargs=dict(sigma=0.1))


class _SquareActions(gym.Env):
    observation_space = spaces.Box(-1.0, 1.0, (2,), np.float64)
    action_space = spaces.Box(-1.0, 1.0, (2, 2), np.float64)


@pytest.mark.parametrize("env", [lambda: gym.make("CartPole-v1"), _SquareActions])
@pytest.mark.parametrize("vectorized", [False, True])
def test_unlearnable_action_spaces_are_value_errors(env, vectorized):
    given = DummyVecEnv([env]) if vectorized else env()
    with pytest.raises(TaskSpaceError, match=r"continuous|flatten"):
        CrossDomainPGELLA("LinearGaussianPolicy", given)


def test_several_envs_are_refused_with_what_to_do():
    with pytest.raises(ValueError, match="n_trajectories"):
        PG("LinearGaussianPolicy", DummyVecEnv([mass, mass]))
    venv = SubprocVecEnv([mass], start_method="fork")
    try:
        with pytest.raises(ValueError, match="DummyVecEnv"):
            PG("LinearGaussianPolicy", venv)
    finally:
        venv.close()


def test_the_users_env_is_stepped_only_by_training():
    # The normalised return's zero-policy reference must not run extra episodes on the user's own env object.
    from stable_baselines3.common.monitor import Monitor

    env = Monitor(gym.make("Pendulum-v1"))
    model = PG("LinearGaussianPolicy", env, n_trajectories=4, seed=0)
    model.learn(2 * 4 * 200)
    assert env.get_total_steps() == model.num_timesteps == 2 * 4 * 200


def test_parameters_of_a_compiled_policy_load():
    # th.compile prefixes a module's keys with "_orig_mod." (SB3 GH#2137); set_parameters takes them.
    model = PG("LinearGaussianPolicy", gym.make("xdomain/SimpleMass-v0"), n_trajectories=4, seed=0)
    model.learn(4 * 50)
    params = model.get_parameters()
    params["policy"] = {f"_orig_mod.{key}": value for key, value in params["policy"].items()}
    other = PG("LinearGaussianPolicy", gym.make("xdomain/SimpleMass-v0"), n_trajectories=4, seed=1)
    other.learn(4 * 50)
    assert not all(th.equal(a, b) for a, b in zip(other.policy.state_dict().values(),
                                                   model.policy.state_dict().values(), strict=True))
    other.set_parameters(params, exact_match=True)
    assert other.policy.state_dict().keys() == model.policy.state_dict().keys()
    for key, value in model.policy.state_dict().items():
        assert th.equal(other.policy.state_dict()[key], value), key


def test_the_learners_table_measures_sb3_contribs_ars_beside_the_learners():
    from sb3_xdomain.experiments.learners import SB3_CONTRIB_ARS, compare_learners, summary_table

    # 4 × 4 × 50 = 800 steps: the 16 episodes of one update of sb3-contrib's default ARS (n_delta = 8).
    rows = compare_learners(["ars"], seeds=[0], rounds=4, n_trajectories=4)
    contrib = [row for row in rows if row["learner"] == SB3_CONTRIB_ARS]
    ours = [row for row in rows if row["learner"] == "ars"]
    assert len(contrib) == len(ours) == 6
    for mine, theirs in zip(ours, contrib, strict=True):
        assert theirs["task"] == mine["task"] and theirs["zero"] == pytest.approx(mine["zero"])
        assert 0 < theirs["steps"] <= 4 * 4 * 50 and np.isfinite(theirs["final"])
    assert SB3_CONTRIB_ARS in summary_table(rows).splitlines()[0]
