"""Episode statistics where SB3 and rl-zoo3 look (issue 12), and log folders read safely by the zoo's enjoy (issue 11).

One tiny zoo run (6 rounds of 4 trajectories on one SM and one CP task) is shared by the tests of the zoo's outputs.
"""

import json
import os
import re
import shutil
import subprocess
import sys
import warnings
from collections import OrderedDict

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor, load_results

from sb3_xdomain import CrossDomainPGELLA, MultiDomainTaskStream, make_suite_stream
from sb3_xdomain.cdpgella.callbacks import normalized_return, zero_policy_return
from sb3_xdomain.common.suites import DOMAIN_SUITE_IDS, PAPER_SUITE_ID
from sb3_xdomain.envs import make_paper_suite
from sb3_xdomain.zoo import LogFolderLoader, MonitorRecordCallback, UnsafeLogFolderError, check_log_folder, main

ENV_NAME = "xdomain-PaperSuite-v0"  # rl-zoo3's folder name for PAPER_SUITE_ID
N_TRAJECTORIES, N_ROUNDS, HORIZON = 4, 6, 50
TRAIN = ["train", "--algo", "cdpgella", "--env", PAPER_SUITE_ID, "-n", str(N_TRAJECTORIES * N_ROUNDS * HORIZON),
         "--hyperparams", f"n_trajectories:{N_TRAJECTORIES}", "--env-kwargs", "tasks_per_domain:1",
         "domains:['SM','CP']", "--seed", "3"]
ENJOY = ["enjoy", "--algo", "cdpgella", "--env", PAPER_SUITE_ID, "-f", "logs", "--exp-id", "1", "-n", "250"]


def run_zoo(*args: str, cwd) -> subprocess.CompletedProcess:
    """``python -m sb3_xdomain.zoo ...`` in a subprocess, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "sb3_xdomain.zoo", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=180, env={**os.environ, "PYTHONWARNINGS": "ignore"})


@pytest.fixture(scope="module")
def zoo_run(tmp_path_factory):
    """The folder of one zoo training run (``logs/cdpgella/xdomain-PaperSuite-v0_1``) and its stdout."""
    cwd = tmp_path_factory.mktemp("zoo")
    result = run_zoo(*TRAIN, cwd=cwd)
    assert result.returncode == 0, result.stderr[-3000:]
    return cwd, result.stdout


def _run_dir(cwd):
    return cwd / "logs" / "cdpgella" / f"{ENV_NAME}_1"


class Capture(KVWriter):
    """A logger output that keeps every dump."""

    def __init__(self) -> None:
        self.dumps: list[dict] = []

    def write(self, key_values, key_excluded, step=0) -> None:
        self.dumps.append(dict(key_values))

    def close(self) -> None:
        pass


def two_domain_model(**kwargs) -> CrossDomainPGELLA:
    stream = make_suite_stream(tasks_per_domain=1, domains=("SM", "CP"), order=[0, 1, 0, 1])
    return CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=N_TRAJECTORIES, seed=0, **kwargs)


# ---------------------------------------------------------------------------------------------------- Monitor record
def test_zoo_training_fills_its_monitor_file(zoo_run):
    # Before: 0.monitor.csv held its header only (rl-zoo3's Monitor wraps the Gymnasium view; learn never steps it).
    run_dir = _run_dir(zoo_run[0])
    lines = (run_dir / "0.monitor.csv").read_text().splitlines()
    assert json.loads(lines[0][1:])["env_id"] == PAPER_SUITE_ID and lines[1] == "r,l,t,task,group"
    frame = load_results(str(run_dir))
    assert len(frame) == N_ROUNDS * N_TRAJECTORIES  # one row per trajectory
    assert set(frame["task"]) == {"SM-0", "CP-0"} and set(frame["group"]) == {"SM", "CP"}
    assert (frame["task"].str[:2] == frame["group"]).all()
    assert frame["l"].sum() == N_ROUNDS * N_TRAJECTORIES * HORIZON and np.all(np.diff(frame["t"]) >= 0)
    # A round's rows share its task; the domains' scales differ (CP's costs are larger), which is why the rows say so.
    by_group = frame.groupby("group")["r"].mean()
    assert by_group["CP"] < by_group["SM"] < 0


def test_plot_train_draws_the_zoo_training(zoo_run):
    pytest.importorskip("seaborn", reason="rl-zoo3's plot_train imports seaborn")
    cwd = zoo_run[0]
    # rl-zoo3's own script, unchanged; its plt.show() saves the figure and reports the points of each line instead.
    script = (
        "import json, sys\n"
        "import matplotlib\n"
        "matplotlib.use('Agg')\n"
        "from matplotlib import pyplot as plt\n"
        "def show():\n"
        "    plt.gcf().savefig('train.png')\n"
        "    print(json.dumps([len(line.get_xdata()) for line in plt.gca().get_lines()]))\n"
        "plt.show = show\n"
        "from rl_zoo3.plots.plot_train import plot_train\n"
        f"sys.argv = ['plot_train', '-a', 'cdpgella', '-e', '{ENV_NAME}', '-f', 'logs', '-w', '{N_TRAJECTORIES}']\n"
        "plot_train()\n"
    )
    result = subprocess.run([sys.executable, "-c", script], cwd=cwd, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-3000:]
    points = json.loads(result.stdout.strip().splitlines()[-1])
    # One curve, the rolling mean over 4 trajectories of the 24 rows.
    assert points == [N_ROUNDS * N_TRAJECTORIES - N_TRAJECTORIES + 1]
    assert (cwd / "train.png").stat().st_size > 10_000


def test_monitor_record_callback_in_plain_learn(tmp_path):
    model = two_domain_model()
    record = MonitorRecordCallback(tmp_path / "run")
    model.learn(2 * N_TRAJECTORIES * HORIZON, callback=record)
    model.learn(2 * N_TRAJECTORIES * HORIZON, callback=record, reset_num_timesteps=False)
    text = (tmp_path / "run.monitor.csv").read_text()
    assert text.count("#{") == 1 and text.count("r,l,t,task,group") == 1  # the second learn appends
    frame = load_results(str(tmp_path))
    assert list(frame["task"]) == [task for task in ["SM-0", "CP-0"] * 2 for _ in range(N_TRAJECTORIES)]
    # The rows are the trajectories of the rounds, as ep_info_buffer has them.
    np.testing.assert_allclose(frame["r"], [info["r"] for info in model.ep_info_buffer], atol=1e-6)


# ---------------------------------------------------------------------------------------------------- evaluate_policy
def _monitored(env_id: str) -> bool:
    return any("Monitor" in wrapper.name for wrapper in gym.spec(env_id).additional_wrappers)


@pytest.mark.parametrize("env_id", [PAPER_SUITE_ID, DOMAIN_SUITE_IDS["SM"]])
def test_evaluate_policy_on_a_registered_stream_does_not_warn(env_id):
    assert _monitored(env_id)
    env = gym.make(env_id, tasks_per_domain=1)
    model = CrossDomainPGELLA("LinearGaussianPolicy", env, n_trajectories=N_TRAJECTORIES, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rewards, lengths = evaluate_policy(model, gym.make(env_id, tasks_per_domain=1), n_eval_episodes=2,
                                           return_episode_rewards=True)
    assert lengths == [HORIZON, HORIZON] and np.all(np.isfinite(rewards))
    assert isinstance(gym.make(env_id), Monitor) and isinstance(gym.make(env_id).unwrapped, MultiDomainTaskStream)


# ---------------------------------------------------------------------------------------------------- normalised return
def test_normalized_return_is_logged_beside_ep_rew_mean():
    model = two_domain_model()
    capture = Capture()
    model.set_logger(Logger(None, [capture]))
    model.learn(4 * N_TRAJECTORIES * HORIZON)
    zero = {task: zero_policy_return(model, task) for task in ("SM-0", "CP-0")}
    assert zero["CP-0"] < 4 * zero["SM-0"] < 0  # the scales the normalised return puts side by side
    window = list(model.ep_info_buffer)  # 16 trajectories: the window holds every round
    last = capture.dumps[-1]
    expected = np.mean([normalized_return(info["r"], zero[info["task"]]) for info in window])
    assert last["rollout/normalized_return"] == pytest.approx(expected)
    assert last["rollout/ep_rew_mean"] == pytest.approx(np.mean([info["r"] for info in window]))  # kept, mixed
    for group, task in (("SM", "SM-0"), ("CP", "CP-0")):
        returns = [info["r"] for info in window if info["task"] == task]
        assert last[f"rollout/group_ep_rew_mean/{group}"] == pytest.approx(np.mean(returns))
        assert last[f"rollout/group_normalized_return/{group}"] == pytest.approx(
            np.mean([normalized_return(r, zero[task]) for r in returns]))
    # R0 is the zero policy's (θ = 0, σ = 0) mean return, measured once per task and kept with the model.
    assert model._zero_policy_returns == pytest.approx(zero)
    assert normalized_return(zero["SM-0"], zero["SM-0"]) == 0 and normalized_return(0.0, -50.0) == 1
    assert normalized_return(-1.0, 0.0) is None and normalized_return(-1.0, None) is None


@pytest.mark.parametrize("with_user_env", [False, True])
def test_normalising_changes_nothing_learned(monkeypatch, with_user_env):
    # The zero-policy rollouts use a generator of their own: the same seed learns bit for bit the same with and
    # without them (for a Gymnasium env of the user's too, which the sampler steps episode by episode).
    def learn(measure: bool) -> CrossDomainPGELLA:
        if with_user_env:
            specs = make_paper_suite(seed=0, tasks_per_domain=1, domains=("SM",))
            stream = MultiDomainTaskStream([*specs, "Pendulum-v1"], seed=0, order=[0, 1, 1, 0])
            model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=N_TRAJECTORIES, seed=0)
        else:
            model = two_domain_model()
        if not measure:
            monkeypatch.setattr(model, "_tag_round_episodes", lambda info: None)
        model.learn(4 * N_TRAJECTORIES * HORIZON)
        return model

    measured, plain = learn(True), learn(False)
    assert measured._zero_policy_returns and not getattr(plain, "_zero_policy_returns", None)
    assert measured.tasks == plain.tasks
    for task in measured.tasks:
        np.testing.assert_array_equal(measured.transferred_weights(task), plain.transferred_weights(task))
    assert measured._rng.bit_generator.state == plain._rng.bit_generator.state
    assert [info["r"] for info in measured.ep_info_buffer] == [info["r"] for info in plain.ep_info_buffer]


def test_saved_model_keeps_its_zero_policy_returns(tmp_path):
    model = two_domain_model()
    model.learn(2 * N_TRAJECTORIES * HORIZON)
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.task_stream)
    assert loaded._zero_policy_returns == model._zero_policy_returns


# ---------------------------------------------------------------------------------------------------- reports
def test_train_report_and_enjoy_give_per_task_and_per_domain_returns(zoo_run):
    cwd, stdout = zoo_run
    report = stdout[stdout.index("Returns of the learned policies"):]
    for task, group in (("SM-0", "SM"), ("CP-0", "CP")):
        assert re.search(rf"^  {task} +{group} +-\d+\.\d+ +[+-]\d\.\d{{3}}$", report, re.MULTILINE), report
    assert "Per domain (mean over its tasks):" in report and "Mean normalised return over 2 domain(s)" in report

    result = run_zoo(*ENJOY, cwd=cwd)
    assert result.returncode == 0, result.stderr[-3000:]
    episodes = [float(value) for value in re.findall(r"Episode Reward: (\S+)", result.stdout)]
    assert len(episodes) == 5  # 250 steps of 50-step episodes, cycling through SM-0 and CP-0
    per_task = result.stdout[result.stdout.index("Mean reward per task (5 episodes"):]
    found = {task: float(mean) for task, mean in re.findall(r"^  (\w+-\d) +\w+ +(-\d+\.\d+) \+/-", per_task,
                                                             re.MULTILINE)}
    # The Gymnasium view's episodes cycle through the stream's tasks from the first one (enjoy resets it seeded).
    cycle = gym.make(PAPER_SUITE_ID, tasks_per_domain=1, domains=("SM", "CP")).unwrapped.tasks
    names = [cycle[i % len(cycle)].name for i in range(len(episodes))]
    assert set(found) == {"SM-0", "CP-0"}
    for task, mean in found.items():
        assert mean == pytest.approx(np.mean([r for r, name in zip(episodes, names) if name == task]), abs=0.01)
    assert re.search(r"Per domain \(mean over its tasks\):\n  (SM|CP) ", per_task)


# ---------------------------------------------------------------------------------------------------- log folders
PAYLOAD = '!!python/object/apply:os.system ["touch {marker}"]'


@pytest.mark.parametrize("name", ["config.yml", "args.yml"])
def test_enjoy_refuses_a_log_folder_that_would_run_code(zoo_run, tmp_path, monkeypatch, capsys, name):
    shutil.copytree(zoo_run[0] / "logs", tmp_path / "logs")
    path = tmp_path / "logs" / "cdpgella" / f"{ENV_NAME}_1" / ENV_NAME / name
    marker = tmp_path / "marker"
    # One more [key, value] pair of the OrderedDict that rl-zoo3 dumped.
    path.write_text(path.read_text() + f"  - - hook\n    - {PAYLOAD.format(marker=marker)}\n")
    # The payload is live: rl-zoo3's loader runs it (here on a copy that touches another file).
    control = tmp_path / "control"
    yaml.load(path.read_text().replace(str(marker), str(control)), Loader=yaml.UnsafeLoader)
    assert control.exists()

    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as error:
        main(ENJOY)
    assert error.value.code == 2
    message = capsys.readouterr().err.replace("\n", " ")
    assert f"{os.path.join('logs', 'cdpgella', f'{ENV_NAME}_1', ENV_NAME, name)} holds a Python object" in message
    assert "python/object/apply:os.system" in message and "Traceback" not in message
    assert not marker.exists()


def test_log_folder_loader_reads_what_rl_zoo3_writes(zoo_run):
    folder = _run_dir(zoo_run[0]) / ENV_NAME
    for name in ("config.yml", "args.yml"):
        text = (folder / name).read_text()
        assert yaml.load(text, Loader=LogFolderLoader) == yaml.load(text, Loader=yaml.UnsafeLoader)
    written = yaml.dump(OrderedDict([("env_kwargs", {"domains": ("SM", "CP")}), ("n", 1)]))
    assert yaml.load(written, Loader=LogFolderLoader) == OrderedDict([("env_kwargs", {"domains": ("SM", "CP")}),
                                                                      ("n", 1)])
    check_log_folder(str(folder), "cdpgella")  # the zoo's own folder passes


@pytest.mark.parametrize(
    ("algo", "content", "extra", "message"),
    [
        ("ppo", "normalize: __import__('os').system('touch x')\n", None, "normalize=.* is code"),
        ("ppo", "policy: !!python/name:os.system ''\n", None, "holds a Python object"),
        ("cdpgella", "env_wrapper: gymnasium.wrappers.TimeAwareObservation\n", None, "sets env_wrapper"),
        ("cdpgella", "policy: LinearGaussianPolicy\n", "vecnormalize.pkl", "vecnormalize.pkl: .* would unpickle"),
    ],
)
def test_check_log_folder_refuses_what_rl_zoo3_would_run(tmp_path, algo, content, extra, message):
    (tmp_path / "config.yml").write_text(content)
    if extra:
        (tmp_path / extra).write_bytes(b"")
    with pytest.raises(UnsafeLogFolderError, match=message):
        check_log_folder(str(tmp_path), algo)


def test_check_log_folder_accepts_rl_zoo3s_plain_settings(tmp_path):
    config = yaml.dump(OrderedDict(normalize="dict(norm_obs=True, clip_obs=10.0)"))
    (tmp_path / "config.yml").write_text(config)
    assert check_log_folder(str(tmp_path), "ppo") is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.yml"]
    assert (tmp_path / "config.yml").read_text() == config
    # The same folder is refused once it holds something rl-zoo3 would run: the acceptance depends on the content.
    (tmp_path / "config.yml").write_text(yaml.dump(OrderedDict(normalize="__import__('os').getcwd()")))
    with pytest.raises(UnsafeLogFolderError):
        check_log_folder(str(tmp_path), "ppo")
