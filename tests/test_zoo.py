import os
import re
import subprocess
import sys
from importlib import resources

import gymnasium as gym
import numpy as np
import optuna
import pytest
import rl_zoo3
import rl_zoo3.enjoy
import rl_zoo3.exp_manager
import rl_zoo3.train
import yaml
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA
from sb3_xdomain.cdpgella.callbacks import format_task_returns
from sb3_xdomain.cdpgella.hyperparameters import split_hyperparameters
from sb3_xdomain.common.suites import DOMAIN_SUITE_IDS, PAPER_SUITE_ID
from sb3_xdomain.zoo import (
    BEST_HYPERPARAMS_FILE,
    ZOO_ALGOS,
    ZooConfigError,
    best_hyperparameters,
    check_hyperparams,
    default_config,
    main,
    register_algorithms,
)

ALGO_NAMES = ["cdpgella", "pgella", "pg"]
PUBLIC_CLASSES = {"cdpgella": CrossDomainPGELLA, "pgella": PGELLA, "pg": PG}
SUITE_IDS = [PAPER_SUITE_ID, *DOMAIN_SUITE_IDS.values()]
ENV_ID = "xdomain/SimpleMassSuite-v0"
ENV_NAME = "xdomain-SimpleMassSuite-v0"  # rl-zoo3's folder name: "/" becomes "-"
# A tiny budget: rounds of 4 trajectories of 50 steps, 3 rounds, one task.
TINY_YAML = f"""
{ENV_ID}:
  n_timesteps: 600
  policy: 'LinearGaussianPolicy'
  n_trajectories: 4
  env_kwargs:
    tasks_per_domain: 1
  callback:
    - sb3_xdomain.BasisUpdateCallback: {{every: 1}}
    - sb3_xdomain.ReencodeCallback: {{every: 1}}
"""


def run_zoo(*args: str, cwd, timeout: float = 120) -> subprocess.CompletedProcess:
    """``python -m sb3_xdomain.zoo ...`` in a subprocess, as a user runs it."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    return subprocess.run(
        [sys.executable, "-m", "sb3_xdomain.zoo", *args], cwd=cwd, capture_output=True, text=True, timeout=timeout,
        env=env,
    )


def load_packaged(algo: str) -> dict:
    with resources.as_file(default_config(algo)) as path:
        return yaml.safe_load(path.read_text())


def test_registration_reaches_every_rl_zoo3_table():
    register_algorithms()
    register_algorithms()  # idempotent
    for table in (rl_zoo3.ALGOS, rl_zoo3.train.ALGOS, rl_zoo3.enjoy.ALGOS, rl_zoo3.exp_manager.ALGOS):
        for name in ALGO_NAMES:
            assert issubclass(table[name], PUBLIC_CLASSES[name])
    for name in ALGO_NAMES:
        assert name in HYPERPARAMS_SAMPLER and name in HYPERPARAMS_CONVERTER
    # The zoo classes keep their parents' knowledge sharing.
    assert [ZOO_ALGOS[name].default_knowledge_sharing for name in ALGO_NAMES] == ["cross_domain", "per_domain", "none"]


@pytest.mark.parametrize("algo", ALGO_NAMES)
def test_packaged_hyperparams_build_the_algorithm(algo):
    hyperparams = load_packaged(algo)
    assert set(SUITE_IDS) <= set(hyperparams)
    for env_id in SUITE_IDS:
        entry = hyperparams[env_id]
        assert entry["policy"] == "LinearGaussianPolicy"
        check_hyperparams(algo, entry)
        kwargs = {key: value for key, value in entry.items() if key not in ("n_timesteps", "env_kwargs", "callback")}
        model = ZOO_ALGOS[algo](env=gym.make(env_id, **entry["env_kwargs"]), **kwargs)
        assert isinstance(model, PUBLIC_CLASSES[algo])
        assert model.n_trajectories == 100 and entry["n_timesteps"] % (100 * 50) == 0
    # The paper's suite: 60 rounds of 100 trajectories of 50 steps.
    assert hyperparams[PAPER_SUITE_ID]["n_timesteps"] == 60 * 100 * 50


@pytest.mark.parametrize("algo", ALGO_NAMES)
def test_sampler_gives_constructor_arguments(algo):
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(3):
        trial = study.ask()
        sampled = HYPERPARAMS_SAMPLER[algo](trial, 1, 1, {})
        check_hyperparams(algo, sampled)
        assert HYPERPARAMS_CONVERTER[algo](trial.params) == sampled
        model = ZOO_ALGOS[algo]("LinearGaussianPolicy", gym.make(ENV_ID, tasks_per_domain=1), **sampled)
        assert model.sigma == sampled["sigma"]
    flat = {**sampled, **sampled.get("knowledge_base_kwargs", {}), **sampled.get("base_learner_kwargs", {})}
    assert {"learning_rate", "sigma", "noise"} <= set(flat)
    if algo != "pg":
        assert {"n_components", "hessian_weighting", "rollout_from", "update_rule"} <= set(flat)
        assert "n_components" in sampled["knowledge_base_kwargs"]  # sorted into the constructor's dicts


def test_check_hyperparams_messages():
    with pytest.raises(ZooConfigError, match=r"'n_trajectory' .* not a constructor argument of PGELLA\. Did you mean "
                                             r"'n_trajectories'\?.*sigma.*n_timesteps"):
        check_hyperparams("pgella", {"policy": "LinearGaussianPolicy", "n_trajectory": 4})
    with pytest.raises(ZooConfigError, match=r"'seed' .* rl-zoo3 from its --seed flag"):
        check_hyperparams("pg", {"seed": 3})
    with pytest.raises(ZooConfigError, match=r"'normalize' .* not supported by cdpgella"):
        check_hyperparams("cdpgella", {"normalize": True})
    with pytest.raises(ZooConfigError, match="n_envs=4"):
        check_hyperparams("cdpgella", {"n_envs": 4})


@pytest.mark.parametrize(
    ("entry", "place"),
    [
        ({"n_components": 3}, r"'n_components' .* belongs in knowledge_base_kwargs, not at the top level: write "
                              r"`knowledge_base_kwargs: \{n_components: 3\}`"),
        ({"mu1": 0.01}, r"'mu1' .* belongs in knowledge_base_kwargs"),
        ({"noise": 0.2}, r"'noise' .* belongs in base_learner_kwargs, not at the top level: write "
                         r"`base_learner_kwargs: \{noise: 0.2\}`"),
        ({"base_learner": "enac", "rcond": 1e-6}, r"'rcond' .* belongs in base_learner_kwargs"),
        ({"hessian_weighting": "fisher"}, r"'hessian_weighting' .* belongs in base_learner_kwargs"),
    ],
)
def test_a_flat_name_is_sent_where_it_belongs(entry, place, tmp_path, monkeypatch, capsys):
    with pytest.raises(ZooConfigError, match=place):
        check_hyperparams("cdpgella", {"policy": "LinearGaussianPolicy", **entry})
    # The same message from a yml, without a traceback.
    (tmp_path / "flat.yml").write_text(TINY_YAML + "".join(f"  {key}: {value}\n" for key, value in entry.items()))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as error:
        main(["train", "--algo", "cdpgella", "--env", ENV_ID, "-conf", "flat.yml"])
    assert error.value.code == 2
    assert re.search(place, capsys.readouterr().err.replace("\n", " "))
    # Nested, the same setting is accepted.
    check_hyperparams("cdpgella", {"policy": "LinearGaussianPolicy", **split_hyperparameters(entry)})


def test_best_hyperparameters_nests_the_trials_flat_names():
    entry = {"n_timesteps": 600, "policy": "LinearGaussianPolicy", "n_trajectories": 4, "sigma": 2.0,
             "env_kwargs": {"tasks_per_domain": 1}, "knowledge_base_kwargs": {"damping": 0.2}}
    params = {"learning_rate": 0.05, "sigma": 0.5, "noise": 0.3, "top_fraction": 0.5, "n_components": 3,
              "mu1": 0.001, "update_rule": "exact", "hessian_weighting": "fisher", "rollout_from": "alpha",
              "latent_dim": 5, "psi_init": "random"}
    best = best_hyperparameters("cdpgella", entry, params)
    assert best == {
        "n_timesteps": 600, "policy": "LinearGaussianPolicy", "n_trajectories": 4, "sigma": 0.5,
        "env_kwargs": {"tasks_per_domain": 1}, "learning_rate": 0.05, "rollout_from": "alpha",
        # rl-zoo3's objective replaces a top-level key: the trial ran without the entry's damping.
        "knowledge_base_kwargs": {"n_components": 3, "mu1": 0.001, "update_rule": "exact", "latent_dim": 5,
                                  "psi_init": "random"},
        "base_learner_kwargs": {"noise": 0.3, "top_fraction": 0.5, "hessian_weighting": "fisher"},
    }


def test_train_then_enjoy(tmp_path):
    # The packaged yaml, made tiny from the command line. Two tasks, but the stream hands out only the first:
    # rl-zoo3's evaluation and enjoy play both (the second with the initial policy).
    budget = ["-n", "1000", "--hyperparams", "n_trajectories:4", "--env-kwargs", "tasks_per_domain:2",
              "order:[0,0,0,0,0]"]
    result = run_zoo("train", "--algo", "cdpgella", "--env", ENV_ID, *budget, "--eval-freq", "400",
                     "--eval-episodes", "2", "--save-freq", "400", "--seed", "3", "-P", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "hyperparams/cdpgella.yml" in result.stdout.replace(os.sep, "/")
    assert "1,000/1,000" in result.stdout  # -P counts environment steps, not rounds
    run_dir = tmp_path / "logs" / "cdpgella" / f"{ENV_NAME}_1"
    for name in (f"{ENV_NAME}.zip", "best_model.zip", "evaluations.npz", "rl_model_400_steps.zip",
                 f"{ENV_NAME}/config.yml", f"{ENV_NAME}/args.yml"):
        assert (run_dir / name).is_file(), name
    # --eval-freq and --save-freq count environment steps: 400 steps are 2 rounds of 4 x 50.
    np.testing.assert_array_equal(np.load(run_dir / "evaluations.npz")["timesteps"], [400, 800])
    config = yaml.load((run_dir / ENV_NAME / "config.yml").read_text(), Loader=yaml.UnsafeLoader)
    assert config["n_trajectories"] == 4 and config["policy"] == "LinearGaussianPolicy"
    model = CrossDomainPGELLA.load(run_dir / f"{ENV_NAME}.zip")
    assert model.n_rounds == 5 and model.num_timesteps == 1000 and model.tasks == ["SM-0"]

    result = run_zoo("enjoy", "--algo", "cdpgella", "--env", ENV_ID, "-f", "logs", "--exp-id", "1", "-n", "120",
                     "--no-render", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "Loading logs/cdpgella/xdomain-SimpleMassSuite-v0_1/xdomain-SimpleMassSuite-v0.zip" in result.stdout
    rewards = [float(value) for value in re.findall(r"Episode Reward: (\S+)", result.stdout)]
    assert len(rewards) == 2 and np.all(np.isfinite(rewards))
    # SM-1 was never learned: marked, and the domain's mean is SM-0's alone (the mean over both beside it).
    per_task = result.stdout[result.stdout.index("Mean reward per task"):]
    assert re.search(r"^  SM-0 +SM ", per_task, re.MULTILINE) and re.search(r"^  SM-1 \* +SM ", per_task, re.MULTILINE)
    assert "never learned (1 of 2 tasks)" in per_task
    domain = re.search(r"^  SM +(-?\d+\.\d+)  all tasks (-?\d+\.\d+)$", per_task, re.MULTILINE)
    assert float(domain.group(1)) == pytest.approx(rewards[0], abs=0.01)
    assert float(domain.group(2)) == pytest.approx(np.mean(rewards), abs=0.01)


def test_task_returns_table_leaves_never_learned_tasks_out_of_the_domain_means():
    returns = {"SM-0": [-10.0, -12.0], "SM-1": [-100.0], "CP-0": [-4.0], "CP-1": [-6.0]}
    groups = {"SM-0": "SM", "SM-1": "SM", "CP-0": "CP", "CP-1": "CP"}
    zero = {"SM-0": -100.0, "SM-1": -100.0, "CP-0": -8.0, "CP-1": -8.0}
    unmarked = "\n".join(format_task_returns(returns, groups, zero))
    assert "*" not in unmarked and "Per domain (mean over its tasks):" in unmarked
    assert re.search(r"^  SM +-55\.50 +\+0\.445$", unmarked, re.MULTILINE)
    lines = "\n".join(format_task_returns(returns, groups, zero, learned=["SM-0", "CP-0"]))
    assert re.search(r"^  SM-1 \* +SM +-100\.00 +\+0\.000$", lines, re.MULTILINE)
    assert re.search(r"^  CP-1 \* +CP ", lines, re.MULTILINE) and not re.search(r"SM-0 \*", lines)
    assert "never learned (2 of 4 tasks)" in lines
    # Means over the learned tasks; all tasks in the last column; the normalised mean of the learned ones.
    assert re.search(r"^  SM +-11\.00 +\+0\.890  all tasks -55\.50$", lines, re.MULTILINE)
    assert re.search(r"^  CP +-4\.00 +\+0\.500  all tasks -5\.00$", lines, re.MULTILINE)
    assert "Mean normalised return over 2 domain(s) with a learned task: +0.695" in lines
    # A domain with no learned task has no mean of its own.
    lines = "\n".join(format_task_returns(returns, groups, None, learned=["SM-0"]))
    assert re.search(r"^  CP +none learned  all tasks -5\.00$", lines, re.MULTILINE)


def test_predict_plays_tasks_not_learned_yet_with_the_initial_policy():
    stream = gym.make(ENV_ID, tasks_per_domain=2, order=[0]).unwrapped
    model = ZOO_ALGOS["cdpgella"]("LinearGaussianPolicy", stream, n_trajectories=4, seed=0)
    model.learn(200)
    assert model.tasks == ["SM-0"]
    learned, new = (stream.pad_observation(stream.task(i), np.array([0.5, -0.2])) for i in (0, 1))
    expected, _ = model.predict(np.array([0.5, -0.2]), task=0, deterministic=True)
    np.testing.assert_allclose(model.predict(learned, deterministic=True)[0][:1], expected)
    # The task not learned yet acts with the policy it would start from: its domain's prior (new_task_start="prior"),
    # the mean θ_t of the domain's learned tasks, here SM-0's.
    start = model.start_weights(stream.task(1)) @ np.array([0.5, -0.2])
    np.testing.assert_allclose(start, model.transferred_weights("SM-0") @ np.array([0.5, -0.2]))
    np.testing.assert_allclose(model.predict(new, deterministic=True)[0], start)
    batch, _ = model.predict(np.stack([new, learned, new]), deterministic=True)
    np.testing.assert_allclose(batch, [start, expected, start])
    # An index that is no task of the stream is still an error.
    outside = learned.copy()
    outside[-1] = 7
    with pytest.raises(KeyError, match="Unknown task 7"):
        model.predict(outside)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["train", "--algo", "nope", "--env", ENV_ID], "argument --algo: invalid choice: 'nope'"),
        (["enjoy", "--algo", "nope", "--env", ENV_ID], "argument --algo: invalid choice: 'nope'"),
        (["train", "--algo", "cdpgella", "--env", "xdomain/SimpleMasSuite-v0"],
         "Unknown environment id 'xdomain/SimpleMasSuite-v0'.*Did you mean 'xdomain/SimpleMassSuite-v0'"),
        (["enjoy", "--algo", "pg", "--env", "Nope-v0"], "Unknown environment id 'Nope-v0'.*xdomain/PaperSuite-v0"),
        (["train", "--algo", "pg", "--env", ENV_ID, "--hyperparams", "learning_rte:0.1"],
         "'learning_rte' .* not a constructor argument of PG. Did you mean 'learning_rate'"),
        (["train", "--algo", "pg", "--env", ENV_ID, "-optimize", "--storage", "study.journal"],
         "neither a database URL .* nor an Optuna journal file"),
        (["plot", "--algo", "pg"], "unknown command 'plot'"),
    ],
)
def test_clear_errors(argv, message, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(SystemExit) as error:
        main(argv)
    assert error.value.code == 2
    assert re.search(message, capsys.readouterr().err.replace("\n", " "))
    assert not (tmp_path / "logs").exists()


def test_yaml_key_not_a_constructor_argument(tmp_path):
    (tmp_path / "bad.yml").write_text(TINY_YAML + "  n_trajectory: 4\n")
    result = run_zoo("train", "--algo", "cdpgella", "--env", ENV_ID, "-conf", "bad.yml", cwd=tmp_path)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    assert re.search(r"Hyperparameter 'n_trajectory' in bad\.yml .* not a constructor argument of CrossDomainPGELLA",
                     result.stderr)
    assert "n_trajectories, horizon, sigma" in result.stderr  # the valid keys are listed


@pytest.mark.parametrize(("algo", "storage"), [("cdpgella", "study.log"), ("pgella", "sqlite:///study.db")])
def test_two_workers_share_one_study(algo, storage, tmp_path):
    (tmp_path / "tiny.yml").write_text(TINY_YAML)
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    workers = [
        subprocess.Popen(
            [sys.executable, "-m", "sb3_xdomain.zoo", "train", "--algo", algo, "--env", ENV_ID, "-conf", "tiny.yml",
             "-optimize", "--storage", storage, "--study-name", "shared", "--n-trials", "2", "--seed", str(seed),
             "--eval-episodes", "2", "--no-optim-plots", "-f", f"logs{seed}"],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
        )
        for seed in (1, 2)
    ]
    outputs = [worker.communicate(timeout=180) for worker in workers]
    for worker, (_, stderr) in zip(workers, outputs):
        assert worker.returncode == 0, stderr[-3000:]
    if storage.endswith(".log"):
        storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(tmp_path / storage)))
    else:
        storage = f"sqlite:///{tmp_path / 'study.db'}"
    study = optuna.load_study(study_name="shared", storage=storage)
    trials = study.get_trials(states=(optuna.trial.TrialState.COMPLETE,))
    assert len(trials) == 4
    assert all(np.isfinite(trial.value) for trial in trials)
    assert {"learning_rate", "sigma", "n_components", "rollout_from"} <= set(trials[0].params)
    # One study, not two: the worker that finished last saw the other's trials.
    finished = [int(re.search(r"Number of finished trials:\s+(\d+)", stdout).group(1)) for stdout, _ in outputs]
    assert max(finished) == 4
    # Each worker wrote the best trial it saw into its log folder, nested, keyed by the env id; the last one's is
    # the study's best.
    files = [tmp_path / f"logs{seed}" / algo / f"{ENV_NAME}_1" / BEST_HYPERPARAMS_FILE for seed in (1, 2)]
    written = [yaml.safe_load(path.read_text()) for path in files]
    for content, (stdout, _) in zip(written, outputs):
        assert list(content) == [ENV_ID]
        assert "best_hyperparams.yml" in stdout and "knowledge_base_kwargs:" in stdout
    last = written[finished.index(4)][ENV_ID]
    best = study.best_trial.params
    assert last["knowledge_base_kwargs"]["n_components"] == best["n_components"]
    assert last["base_learner_kwargs"]["noise"] == best["noise"]
    assert last["sigma"] == best["sigma"] and last["rollout_from"] == best["rollout_from"]
    assert last["n_trajectories"] == 4 and last["env_kwargs"] == {"tasks_per_domain": 1}
    assert not {"n_components", "noise", "mu1", "top_fraction"} & set(last)
    if algo != "cdpgella":
        return
    # The file trains as it is.
    path = files[finished.index(4)]
    result = run_zoo("train", "--algo", algo, "--env", ENV_ID, "-conf", str(path), "-n", "400", "--seed", "5",
                     "-f", "retrained", cwd=tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    model = CrossDomainPGELLA.load(tmp_path / "retrained" / algo / f"{ENV_NAME}_1" / f"{ENV_NAME}.zip")
    assert model.knowledge_base_kwargs == last["knowledge_base_kwargs"]
    assert model.base_learner_kwargs == last["base_learner_kwargs"] and model.sigma == best["sigma"]
