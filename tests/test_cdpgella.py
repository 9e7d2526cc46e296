import csv
import io
import re
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import configure

from sb3_xdomain import (
    PG,
    PGELLA,
    CrossDomainPGELLA,
    LifelongEvaluationCallback,
    MultiDomainTaskStream,
    ReencodeCallback,
    StopTrainingWhenAllTasksSeen,
    TaskSpaceError,
    make_suite_stream,
)
from sb3_xdomain.cdpgella.policies import UnknownTaskError

N, M = 8, 50  # trajectories per round, horizon: small rounds keep these tests fast
ROUND = N * M


def small_stream(seed: int = 0, order="random") -> MultiDomainTaskStream:
    return make_suite_stream(suite_seed=0, tasks_per_domain=2, domains=("SM", "CP", "HC"), order=order, order_seed=seed)


def make_model(cls=CrossDomainPGELLA, seed: int = 0, stream=None, order="random", **kwargs):
    kwargs.setdefault("n_trajectories", N)
    stream = stream if stream is not None else small_stream(seed, order=order)
    return cls("LinearGaussianPolicy", stream, seed=seed, **kwargs)


def knowledge_snapshot(model) -> dict:
    return {task: model.transferred_weights(task).copy() for task in model.tasks}


def assert_same_knowledge(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for task in a:
        np.testing.assert_array_equal(a[task], b[task])


def test_learn_returns_self_and_learns_every_met_task():
    model = make_model()
    assert model.learn(12 * ROUND) is model
    assert model.n_rounds == 12 and model.num_timesteps == 12 * ROUND
    assert set(model.tasks) == set(model.task_stream.seen_tasks)
    for name in model.tasks:
        task = model.task_stream.task(name)
        theta = model.transferred_weights(name)
        assert theta.shape == (task.action_dim, task.observation_dim)
        assert np.all(np.isfinite(theta))
    # One shared knowledge base with a projection per group met.
    assert list(model.knowledge.bases) == ["shared"]
    assert set(model.knowledge.bases["shared"].groups) == set(model.knowledge.groups)


def test_same_seed_same_result_other_seed_differs():
    a, b, c = make_model(seed=1), make_model(seed=1), make_model(seed=2)
    for model in (a, b, c):
        model.learn(8 * ROUND)
    assert_same_knowledge(knowledge_snapshot(a), knowledge_snapshot(b))
    assert knowledge_snapshot(a).keys() != knowledge_snapshot(c).keys() or any(
        not np.array_equal(x, y) for x, y in zip(knowledge_snapshot(a).values(), knowledge_snapshot(c).values())
    )


def test_baselines_are_configurations():
    pgella, pg = make_model(PGELLA), make_model(PG)
    pgella.learn(10 * ROUND)
    pg.learn(10 * ROUND)
    assert set(pgella.knowledge.bases) == set(pgella.knowledge.groups)  # one knowledge base per domain
    assert pg.knowledge.bases == {}
    for name in pg.tasks:  # PG's policy is the base learner's α_t
        np.testing.assert_array_equal(pg.transferred_weights(name), pg.knowledge.alpha(name))
    with pytest.raises(ValueError, match="per_domain"):
        PGELLA("LinearGaussianPolicy", small_stream(), knowledge_sharing="cross_domain")


def test_predict_by_index_name_and_padded_observation():
    model = make_model(order="cycle")
    model.learn(6 * ROUND)  # every task once
    stream = model.task_stream
    for task in stream.tasks:
        obs = np.linspace(-1, 1, task.observation_dim)
        by_index, _ = model.predict(obs, task=task.index, deterministic=True)
        by_name, _ = model.predict(obs, task=task.name, deterministic=True)
        expected = np.clip(model.transferred_weights(task.name) @ obs, task.action_space.low, task.action_space.high)
        np.testing.assert_allclose(by_index, expected)
        np.testing.assert_array_equal(by_index, by_name)
        batch, _ = model.predict(np.stack([obs, obs]), task=task.name, deterministic=True)
        assert batch.shape == (2, task.action_dim)
        padded, _ = model.predict(stream.pad_observation(task, obs), deterministic=True)
        np.testing.assert_allclose(padded[: task.action_dim], expected)
    # SB3's own evaluation helper drives the padded Gymnasium view.
    mean_reward, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=3, deterministic=True)
    assert np.isfinite(mean_reward)


def test_predict_bad_inputs():
    model = make_model(order=[0])
    model.learn(ROUND)
    with pytest.raises(UnknownTaskError, match="Unknown task 'nope'"):
        model.predict(np.zeros(2), task="nope")
    with pytest.raises(UnknownTaskError, match="not been learned yet"):
        model.predict(np.zeros(4), task=3)
    with pytest.raises(ValueError, match=r"must have shape \(2,\)"):
        model.predict(np.zeros(4), task=0)
    with pytest.raises(ValueError, match="NaN"):
        model.predict(np.array([np.nan, 0.0]), task=0)


def test_save_load_identical_predictions_and_continuation(tmp_path):
    reference = make_model(seed=3)
    reference.learn(10 * ROUND)

    model = make_model(seed=3)
    model.learn(5 * ROUND)
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=small_stream(seed=3))
    assert_same_knowledge(knowledge_snapshot(model), knowledge_snapshot(loaded))
    for name in model.tasks:
        obs = np.ones(model.task_stream.task(name).observation_dim)
        np.testing.assert_array_equal(
            model.predict(obs, task=name, deterministic=True)[0], loaded.predict(obs, task=name, deterministic=True)[0]
        )
    loaded.learn(5 * ROUND, reset_num_timesteps=False)
    assert loaded.num_timesteps == reference.num_timesteps
    assert loaded.task_stream.seen_tasks == reference.task_stream.seen_tasks
    assert_same_knowledge(knowledge_snapshot(reference), knowledge_snapshot(loaded))
    # Without an env the model still predicts.
    bare = CrossDomainPGELLA.load(tmp_path / "model.zip")
    name = model.tasks[0]
    obs = np.ones(model.task_stream.task(name).observation_dim)
    np.testing.assert_array_equal(
        bare.predict(obs, task=name, deterministic=True)[0], model.predict(obs, task=name, deterministic=True)[0]
    )


def test_get_and_set_parameters_carry_the_knowledge():
    source, target = make_model(seed=0), make_model(seed=5)
    source.learn(6 * ROUND)
    target.set_parameters(source.get_parameters())
    for name in source.tasks:
        np.testing.assert_array_equal(source.knowledge.theta(name), target.knowledge.theta(name))
    with pytest.raises(ValueError, match="knowledge_sharing"):
        make_model(PG).set_parameters(source.get_parameters())


def test_failed_save_leaves_previous_file_whole(tmp_path, monkeypatch):
    model = make_model()
    model.learn(2 * ROUND)
    path = tmp_path / "model.zip"
    model.save(path)
    before = path.read_bytes()
    model.learn(2 * ROUND)

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("sb3_xdomain.cdpgella.persistence.serialization._write_archive", broken)
    with pytest.raises(OSError, match="disk full"):
        model.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["model.zip"]  # no temporary left behind


def test_load_rejects_corrupt_and_foreign_files(tmp_path):
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(b"this is not a zip file")
    with pytest.raises(ValueError, match="truncated or corrupt"):
        CrossDomainPGELLA.load(corrupt)
    truncated = tmp_path / "truncated.zip"
    model = make_model()
    model.learn(ROUND)
    buffer = io.BytesIO()
    model.save(buffer)
    truncated.write_bytes(buffer.getvalue()[: len(buffer.getvalue()) // 2])
    with pytest.raises(ValueError, match="truncated or corrupt"):
        CrossDomainPGELLA.load(truncated)
    ppo = PPO("MlpPolicy", "Pendulum-v1", n_steps=64, batch_size=32)
    ppo.save(tmp_path / "ppo.zip")
    with pytest.raises(ValueError, match="not a model saved by sb3-xdomain"):
        CrossDomainPGELLA.load(tmp_path / "ppo.zip")
    with pytest.raises(ValueError, match="not a model saved by sb3-xdomain"):  # without the suffix, as SB3 allows
        CrossDomainPGELLA.load(tmp_path / "ppo")
    model.save(tmp_path / "cd.zip")
    with pytest.raises(ValueError, match="knowledge_sharing"):
        PG.load(tmp_path / "cd.zip")
    with zipfile.ZipFile(tmp_path / "cd.zip") as archive:
        assert "data" in archive.namelist()


class NaNRewardEnv(gym.Env):
    """Returns NaN rewards once ``poisoned`` is set."""

    observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float64)
    action_space = spaces.Box(-1, 1, (1,), np.float64)
    poisoned = False

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.normal(size=2)
        return self.x.copy(), {}

    def step(self, action):
        self.x = 0.9 * self.x + 0.1 * action[0]
        reward = np.nan if NaNRewardEnv.poisoned else -float(np.sum(self.x**2))
        return self.x.copy(), reward, False, False, {}


def test_nan_rewards_raise_and_keep_knowledge():
    env = gym.wrappers.TimeLimit(NaNRewardEnv(), max_episode_steps=20)
    model = CrossDomainPGELLA("LinearGaussianPolicy", env, n_trajectories=5, seed=0)
    model.learn(3 * 5 * 20)
    before = knowledge_snapshot(model)
    state = model.knowledge.state_dict()
    NaNRewardEnv.poisoned = True
    try:
        with pytest.raises(ValueError, match="NaN or inf rewards"):
            model.learn(5 * 20)
    finally:
        NaNRewardEnv.poisoned = False
    assert_same_knowledge(before, knowledge_snapshot(model))
    assert model.knowledge.state_dict()["visits"] == state["visits"]


def test_discrete_and_unbounded_action_spaces_rejected():
    with pytest.raises(TaskSpaceError, match="continuous"):
        CrossDomainPGELLA("LinearGaussianPolicy", "CartPole-v1")
    with pytest.raises(TaskSpaceError, match="observation"):
        CrossDomainPGELLA("LinearGaussianPolicy", gym.make("CarRacing-v3") if "CarRacing-v3" in gym.registry
                          and _has_box2d() else _ImageEnv())


def _has_box2d() -> bool:
    try:
        import Box2D  # noqa: F401
    except ImportError:
        return False
    return True


class _ImageEnv(gym.Env):
    observation_space = spaces.Box(0, 255, (16, 16, 3), np.uint8)
    action_space = spaces.Box(-1, 1, (2,), np.float32)


def test_user_callbacks_schedule_and_evaluation():
    calls = []

    class CountRounds(BaseCallback):
        def _on_step(self) -> bool:
            calls.append(self.model.n_rounds)
            return True

    model = make_model()
    reencode = ReencodeCallback(every=3)
    evaluation = LifelongEvaluationCallback(eval_freq=2, n_trajectories=4)
    model.learn(6 * ROUND, callback=[reencode, evaluation, CountRounds()])
    # on_step once per step of the round's N trajectories (SB3's n_envs = N), the knowledge already updated.
    assert calls == [r for r in range(1, 7) for _ in range(ROUND // model.n_trajectories)]
    assert len(evaluation.history) == 3
    assert set(evaluation.history[-1]) >= set(model.tasks) | {"mean_return"}
    stream_order = [task.name for task in model.task_stream.tasks]
    for row in evaluation.history:
        tasks = [key for key in row if key not in ("round", "timesteps", "mean_return")]
        assert tasks == [name for name in stream_order if name in tasks]
    # A stop callback ends learn early.
    stopper = make_model(order="cycle")
    stopper.learn(100 * ROUND, callback=StopTrainingWhenAllTasksSeen())
    assert stopper.n_rounds == stopper.task_stream.n_tasks


def test_evaluation_callback_prints_its_evaluations_in_stream_order(capsys):
    def stream():
        return make_suite_stream(tasks_per_domain=2, domains=("SM", "CP"), order=[3, 0, 2])

    model = make_model(stream=stream())
    quiet = LifelongEvaluationCallback(eval_freq=1, n_trajectories=2)
    model.learn(3 * ROUND, callback=quiet)
    assert capsys.readouterr().out == ""
    model = make_model(stream=stream())
    evaluation = LifelongEvaluationCallback(eval_freq=3, n_trajectories=2, verbose=1)
    model.learn(3 * ROUND, callback=evaluation)
    out = capsys.readouterr().out
    assert model.tasks == ["CP-1", "SM-0", "CP-0"]  # the order they were met
    row = evaluation.history[-1]
    assert f"Evaluation after round 3 ({row['timesteps']} steps, 2 trajectories per task)" in out
    assert f"mean return over 3 task(s) = {row['mean_return']:.2f}" in out
    # Each task's return, in the stream's order, then each domain's mean.
    printed = re.findall(r"^  (\w+-\d) +(\w+) +(-?\d+\.\d+)$", out, re.MULTILINE)
    assert [(task, group) for task, group, _ in printed] == [("SM-0", "SM"), ("CP-0", "CP"), ("CP-1", "CP")]
    for task, _, value in printed:
        assert float(value) == pytest.approx(row[task], abs=0.01)
    cp = re.search(r"^  CP +(-?\d+\.\d+)$", out, re.MULTILINE)
    assert float(cp.group(1)) == pytest.approx((row["CP-0"] + row["CP-1"]) / 2, abs=0.01)
    # evaluate_tasks() lists the learned tasks in the stream's order too, not in the order they were met.
    assert list(model.evaluate_tasks(n_trajectories=2)) == ["SM-0", "CP-0", "CP-1"]


def test_flat_settings_are_refused_naming_the_dict_they_belong_in():
    with pytest.raises(TypeError, match=r"The setting\(s\) \['mu1', 'noise'\] are not constructor arguments of the "
                                        r"algorithm: they belong in knowledge_base_kwargs=\{'mu1': 0\.01\} and "
                                        r"base_learner_kwargs=\{'noise': 0\.2\}\."):
        CrossDomainPGELLA("LinearGaussianPolicy", small_stream(), mu1=0.01, noise=0.2)
    with pytest.raises(TypeError, match=r"belong in base_learner_kwargs=\{'normalize_step': False\}\. Unknown "
                                        r"argument\(s\): \['nope'\]"):
        PG("LinearGaussianPolicy", small_stream(), normalize_step=False, nope=1)
    with pytest.raises(TypeError, match=r"Unknown argument\(s\) \['nope'\] of the algorithm's constructor\. The "
                                        r"knowledge base's settings"):
        PGELLA("LinearGaussianPolicy", small_stream(), nope=1)
    # Nested, they are taken.
    model = CrossDomainPGELLA("LinearGaussianPolicy", small_stream(), knowledge_base_kwargs={"mu1": 0.01},
                              base_learner_kwargs={"noise": 0.2})
    assert model.knowledge.knowledge_base_kwargs["mu1"] == 0.01
    assert model.base_learner.noise == 0.2


def test_tensorboard_progress_bar_and_logger(tmp_path):
    model = make_model(tensorboard_log=str(tmp_path / "tb"))
    model.learn(3 * ROUND, progress_bar=True)
    assert list((tmp_path / "tb").rglob("events.out.tfevents*"))
    # The logger's keys: per round, per task and per group returns, and the knowledge-base diagnostics.
    csv_model = make_model()
    csv_model.set_logger(configure(str(tmp_path / "csv"), ["csv"]))
    csv_model.learn(4 * ROUND)
    with open(tmp_path / "csv" / "progress.csv") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 4
    keys = set(rows[0])
    expected = {"rollout/ep_rew_mean", "rollout/round_return", "rollout/n_tasks_seen", "train/objective",
                "train/delta_L", "train/delta_psi", "train/n_nonzero_codes", "time/rounds"}
    assert expected <= keys
    assert any(key.startswith("rollout/return/") for key in keys)
    assert any(key.startswith("rollout/group_return/") for key in keys)
    assert all(np.isfinite(float(row["train/objective"])) for row in rows)


def test_set_env_with_another_stream_keeps_knowledge():
    model = make_model(order="cycle")
    model.learn(6 * ROUND)
    before = knowledge_snapshot(model)
    bigger = make_suite_stream(suite_seed=0, tasks_per_domain=2, domains=("SM", "CP", "HC", "DCP"), order_seed=1)
    model.set_env(bigger)
    assert model.task_stream is bigger
    assert_same_knowledge(before, {t: model.transferred_weights(t) for t in before})
    model.learn(4 * ROUND, reset_num_timesteps=False)
    # A stream whose task of a known name has other spaces is refused.
    conflicting = MultiDomainTaskStream([gym.make("xdomain/DoubleCartPole-v0")])
    conflicting.tasks[0].name = model.tasks[0]
    conflicting._by_name = {model.tasks[0]: conflicting.tasks[0]}
    with pytest.raises(ValueError, match=r"group .* cannot change|not the task of that name"):
        model.set_env(conflicting)


def test_registered_suite_id_and_single_task_env():
    model = CrossDomainPGELLA("LinearGaussianPolicy", "xdomain/PaperSuite-v0", n_trajectories=4, seed=0)
    assert model.task_stream.n_tasks == 18 and len(model.task_stream.groups) == 6
    model.learn(2 * 4 * 50)
    single = CrossDomainPGELLA("LinearGaussianPolicy", gym.make("xdomain/SimpleMass-v0"), n_trajectories=4, seed=0)
    single.learn(2 * 4 * 50)
    assert single.tasks == [single.task_stream.tasks[0].name]


def test_progress_bar_ends_full_when_a_callback_stops_learning_early():
    from sb3_xdomain import StopTrainingWhenAllTasksSeen
    from sb3_xdomain.cdpgella.callbacks import RoundProgressBarCallback

    model = make_model()
    bar = RoundProgressBarCallback()
    model.learn(1000 * ROUND, callback=[StopTrainingWhenAllTasksSeen(), bar])
    assert model.num_timesteps < 1000 * ROUND  # stopped early
    assert bar.pbar.n == bar.pbar.total == model.num_timesteps
