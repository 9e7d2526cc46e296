"""Regressions of issue 21: a failed round leaves nothing, model files set declared attributes only, arguments are
bounded at construction, odd ARS budgets, relative output folders, literal ``policy_kwargs``, a flat round cost."""

from __future__ import annotations

import copy
import json
import pathlib
import zipfile
from typing import Any
from unittest import mock

import numpy as np
import pytest
from conftest import model_state, rewrite, same, set_data_entry
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import LinearSchedule

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.persistence.serialization import CorruptModelFileError

N, HORIZON = 4, 10
ROUND = N * HORIZON
CLASSES = [CrossDomainPGELLA, PGELLA, PG]


class InjectedFailure(RuntimeError):
    """The failure a test injects after a round's knowledge update."""


def stream(**kwargs: Any):
    return make_suite_stream(tasks_per_domain=1, horizon=HORIZON, **kwargs)


def make_model(cls: type = CrossDomainPGELLA, env: Any = None, **kwargs: Any) -> Any:
    kwargs.setdefault("n_trajectories", N)
    kwargs.setdefault("seed", 0)
    return cls("LinearGaussianPolicy", env if env is not None else stream(), **kwargs)


# ------------------------------------------------------------------------------------------------ model files' keys
@pytest.fixture(scope="module")
def saved_file(tmp_path_factory) -> pathlib.Path:
    model = make_model()
    model.learn(2 * ROUND)
    path = tmp_path_factory.mktemp("saved") / "model.zip"
    model.save(path)
    return path


@pytest.mark.parametrize("key, value", [("save", 0.0), ("predict", 1), ("learn", "x"), ("n_rounds", 3),
                                        ("__class__", "x"), ("not_an_attribute", 1)])
def test_a_data_entry_that_is_no_declared_attribute_is_refused(saved_file, tmp_path, key, value):
    crafted = rewrite(saved_file, tmp_path / "crafted.zip", set_data_entry(key, value))
    with pytest.raises(CorruptModelFileError, match=key):
        CrossDomainPGELLA.load(crafted, env=stream())


def test_a_saved_model_still_loads_and_saves(saved_file, tmp_path):
    model = CrossDomainPGELLA.load(saved_file, env=stream())
    model.save(tmp_path / "again.zip")
    assert (tmp_path / "again.zip").stat().st_size > 0


# ------------------------------------------------------------------------------------------------ a failed round
def _full_disk(*args: Any, **kwargs: Any) -> None:
    raise OSError(28, "No space left on device")


def _no_simulator(*args: Any, **kwargs: Any) -> None:
    raise InjectedFailure("the simulator opens once")


FAILURES_AFTER_THE_ROUND = {
    "logger-dump": (Logger, "dump", _full_disk, OSError),
    "zero-policy-return": (CrossDomainPGELLA, "_zero_policy_return", _no_simulator, InjectedFailure),
}


@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
@pytest.mark.parametrize("where", sorted(FAILURES_AFTER_THE_ROUND))
def test_a_failure_after_the_rounds_update_leaves_no_trace(cls, where):
    owner, name, failure, error = FAILURES_AFTER_THE_ROUND[where]
    model = make_model(cls, sigma=LinearSchedule(1.0, 0.1, 1.0))  # σ changes every round
    model.learn(3 * ROUND)
    before = model_state(model)
    zero_returns = copy.deepcopy(model._zero_policy_returns)
    with mock.patch.object(owner, name, failure), pytest.raises(error):
        model.learn(2 * ROUND, reset_num_timesteps=False)
    after = model_state(model)
    for key, value in before.items():
        assert same(value, after[key]), f"{key} changed by the failed round"
    assert model._zero_policy_returns == zero_returns
    model.learn(ROUND, reset_num_timesteps=False)  # and it learns on
    assert model.n_rounds == before["n_rounds"] + 1


# ------------------------------------------------------------------------------------------------ odd N with ARS
def test_an_odd_n_with_ars_warns_at_construction_and_at_learn():
    env = stream()
    with pytest.warns(UserWarning, match="n_trajectories=5 makes 2 directions, 4 trajectories"):
        model = make_model(env=env, n_trajectories=5)
    with pytest.warns(UserWarning, match="make 3 round"):
        model.learn(2 * 5 * HORIZON)
    assert model.n_rounds == 3


def test_an_even_n_or_another_learner_does_not_warn():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        make_model(n_trajectories=6).learn(2 * 6 * HORIZON)
        make_model(n_trajectories=5, base_learner="enac").learn(2 * 5 * HORIZON)


# ------------------------------------------------------------------------------------------------ relative --out
def test_the_commands_make_a_relative_out_absolute(tmp_path, monkeypatch):
    from sb3_xdomain.experiments import heldout, reproduce

    monkeypatch.chdir(tmp_path)
    for parser in (reproduce.make_parser(), heldout.make_parser()):
        args = parser.parse_args(["--out", "results/run"])
        assert args.out == str(tmp_path / "results" / "run")
    args = reproduce.make_parser().parse_args(["--out", "/already/absolute"])
    assert args.out == "/already/absolute"


def test_dask_workers_write_a_relative_out_where_the_client_reads_it(tmp_path, monkeypatch):
    distributed = pytest.importorskip("dask.distributed")
    from sb3_xdomain.experiments import reproduce

    workers, client = tmp_path / "workers", tmp_path / "client"
    workers.mkdir()
    client.mkdir()
    monkeypatch.chdir(workers)  # the workers' working directory is where they were started
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        monkeypatch.chdir(client)
        short = ["--rounds-cap", "2", "--eval-iterations", "1", "--n-trajectories", "4", "--domains", "SM",
                 "--tasks-per-domain", "1", "--quiet", "--no-plots"]
        assert reproduce.main(["--figure", "2", "--seeds", "2", "--jobs", "2", "--backend", "dask", "--scheduler",
                               cluster.scheduler_address, "--out", "out", *short]) == 0
    assert (client / "out" / "seeds" / "fig2_0.npz").exists() and (client / "out" / "seeds" / "fig2_1.npz").exists()
    assert not (workers / "out").exists()


# ------------------------------------------------------------------------------------------------ zoo and checkpoints
ZOO_YAML = """
xdomain/SimpleMassSuite-v0:
  n_timesteps: 200
  policy: 'LinearGaussianPolicy'
  n_trajectories: 4
  env_kwargs:
    tasks_per_domain: 1
  policy_kwargs: "{policy_kwargs}"
"""


def test_a_policy_kwargs_string_in_a_yml_is_read_as_data_only(tmp_path, monkeypatch, capsys):
    from sb3_xdomain.zoo import main

    monkeypatch.chdir(tmp_path)
    code = "__import__('pathlib').Path('ran').touch() or dict(use_bias=True)"
    (tmp_path / "x.yml").write_text(ZOO_YAML.format(policy_kwargs=code))
    with pytest.raises(SystemExit) as error:
        main(["train", "--algo", "cdpgella", "--env", "xdomain/SimpleMassSuite-v0", "-conf", "x.yml"])
    assert error.value.code == 2
    assert "policy_kwargs" in capsys.readouterr().err
    assert not (tmp_path / "ran").exists()
    from sb3_xdomain.zoo import literal_data

    assert literal_data("dict(use_bias=True)") == {"use_bias": True}
    assert literal_data("{'use_bias': False}") == {"use_bias": False}
    for text in (code, "dict(**x)", "dict(a=f())", "nn.ReLU"):
        with pytest.raises(ValueError, match="not a literal"):
            literal_data(text)


def test_a_killed_checkpoint_saves_temporary_goes_at_the_next_save_into_the_folder(saved_file, tmp_path):
    from sb3_xdomain.cdpgella.persistence import serialization

    model = CrossDomainPGELLA.load(saved_file, env=stream())
    # What kill -9 during CheckpointCallback's save of step 400 leaves; the next checkpoint has another name.
    stale = tmp_path / f".rl_model_400_steps.zip.{serialization._HOST_TAG}-999999999.dead.tmp"
    stale.write_bytes(b"half a model")
    model.save(tmp_path / "rl_model_800_steps.zip")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rl_model_800_steps.zip"]


# ------------------------------------------------------------------------------------------------ a round's cost
def test_the_rounds_snapshot_does_not_grow_with_the_tasks_learned():
    import time

    model = make_model()
    model.learn(2 * ROUND)
    task = model.task_stream.tasks[0]

    def snapshot_seconds() -> float:
        best = float("inf")
        for _ in range(20):
            start = time.perf_counter()
            model._round_snapshot(task, 1.0)
            best = min(best, time.perf_counter() - start)
        return best

    few = snapshot_seconds()
    record = next(iter(model._task_info.values()))
    model._task_info.update({f"other-{i}": copy.deepcopy(record) for i in range(5000)})
    many = snapshot_seconds()
    assert many < 3 * few + 1e-4, (few, many)


class FailAtRolloutEnd(BaseCallback):
    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        raise InjectedFailure("after the round")


def test_a_failed_revisit_puts_its_tasks_record_back():
    # TrustRegionNAC keeps a learned σ in the task's record: a revisit changes the record in place.
    env = make_suite_stream(tasks_per_domain=1, domains=("SM",), horizon=HORIZON)
    model = make_model(env=env, base_learner="trnac", base_learner_kwargs={"learn_sigma": True})
    model.learn(2 * ROUND)
    before = model_state(model)
    with pytest.raises(InjectedFailure):
        model.learn(ROUND, callback=FailAtRolloutEnd(), reset_num_timesteps=False)
    after = model_state(model)
    for key, value in before.items():
        assert same(value, after[key]), f"{key} changed by the failed round"


# ------------------------------------------------------------------------------------------------ arguments
UNCHECKED_ARGUMENTS = [
    ("n_trajectories", 10**9, "GiB"),
    ("n_trajectories", 2**63, "GiB"),
    ("horizon", 10**12, "GiB"),
    ("knowledge_base_kwargs", {"n_components": 10**7}, "GiB"),
    ("sigma", 0.0, "sigma"),
    ("initial_weights", {"SM-0": [[np.nan, 0.0, 0.0]]}, "initial_weights"),
    ("initial_weights", {"SM-0": [[0.0] * 7]}, "shape"),
    ("knowledge_base_kwargs", {"auto_revive": "no"}, "auto_revive"),
    ("knowledge_base_kwargs", {"mu1": "a"}, "mu1"),
    ("knowledge_base_kwargs", {"mu2": None}, "mu2"),
    ("knowledge_base_kwargs", {"lasso_tol": "x"}, "lasso_tol"),
    ("knowledge_base_kwargs", {"damping": [1.0]}, "damping"),
    ("knowledge_base_kwargs", {"n_components": True}, "n_components"),
    ("base_learner_kwargs", {"noise": "x"}, "noise"),
    ("seed", "abc", "seed"),
    ("seed", -1, "seed"),
    ("seed", 2**40, "seed"),
    ("verbose", "loud", "verbose"),
    ("policy_kwargs", {"use_bias": "yes"}, "use_bias"),
]


@pytest.mark.parametrize("name, value, shown", UNCHECKED_ARGUMENTS,
                         ids=[f"{n}={v!r}"[:40] for n, v, _ in UNCHECKED_ARGUMENTS])
def test_an_argument_is_checked_at_construction_with_a_clear_error(name, value, shown):
    env = stream()
    with pytest.raises(ValueError, match=shown) as caught:
        make_model(env=env, **{name: value})
    message = str(caught.value)
    named = next(iter(value)) if isinstance(value, dict) and name != "initial_weights" else name
    assert named in message, message
    assert env.round == 0


@pytest.mark.parametrize("key, value, shown", [("horizon", 10**12, "GiB"), ("n_trajectories", 10**9, "GiB"),
                                               ("sigma", 0.0, "sigma"), ("seed", -1, "seed")])
def test_a_setting_edited_into_a_file_is_checked_at_load(saved_file, tmp_path, key, value, shown):
    crafted = rewrite(saved_file, tmp_path / "crafted.zip", set_data_entry(key, value))
    with pytest.raises(ValueError, match=shown):
        CrossDomainPGELLA.load(crafted, env=stream())


# ------------------------------------------------------------------------------------------------ checkpoints
def test_a_checkpoint_taken_mid_round_resumes_exactly(tmp_path):
    from stable_baselines3.common.callbacks import CheckpointCallback

    rounds = 6
    uninterrupted = make_model()
    # on_step is called once per step of the round's N trajectories (HORIZON calls a round): 15 is mid-round 2.
    checkpoints = CheckpointCallback(save_freq=15, save_path=str(tmp_path), name_prefix="ckpt")
    uninterrupted.learn(rounds * ROUND, callback=checkpoints)
    path = tmp_path / f"ckpt_{15 * N}_steps.zip"
    assert path.exists()
    resumed = CrossDomainPGELLA.load(path, env=stream())
    assert resumed.n_rounds == 2 and not resumed._pending_basis_groups and not resumed._pending_reencode
    resumed.learn(rounds * ROUND - resumed.num_timesteps, reset_num_timesteps=False)
    assert resumed.n_rounds == rounds
    assert same(copy.deepcopy(uninterrupted.get_parameters()), copy.deepcopy(resumed.get_parameters()))
    for name in uninterrupted.tasks:
        assert same(uninterrupted.transferred_weights(name), resumed.transferred_weights(name))


def test_a_save_during_a_failed_round_writes_nothing(tmp_path):
    class SaveThenFail(BaseCallback):
        def _on_step(self) -> bool:
            self.model.save(tmp_path / "mid.zip")
            return True

        def _on_rollout_end(self) -> None:
            raise InjectedFailure("after the save")

    model = make_model()
    with pytest.raises(InjectedFailure):
        model.learn(ROUND, callback=SaveThenFail())
    assert not (tmp_path / "mid.zip").exists()
    model.save(tmp_path / "after.zip")  # saves work again outside learn
    assert (tmp_path / "after.zip").exists()


def test_runtime_state_in_a_file_is_never_read(saved_file, tmp_path):
    def edit(entries):
        data = json.loads(entries["data"])
        data["_deferred_saves"] = []  # would turn every save() into a no-op
        entries["data"] = json.dumps(data).encode()
        return entries

    model = CrossDomainPGELLA.load(rewrite(saved_file, tmp_path / "crafted.zip", edit), env=stream())
    model.save(tmp_path / "saved.zip")
    assert (tmp_path / "saved.zip").exists()


# ------------------------------------------------------------------------------------------------ bounded reading
def _rewrite_deflated(source: pathlib.Path, target: pathlib.Path, replaced: dict[str, bytes]) -> pathlib.Path:
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    entries.update(replaced)
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return target


def test_a_data_entry_over_its_bound_is_refused_before_it_is_inflated(saved_file, tmp_path, monkeypatch):
    from sb3_xdomain.cdpgella.persistence import serialization

    monkeypatch.setattr(serialization, "MAX_DATA_BYTES", 2**20)
    with zipfile.ZipFile(saved_file) as archive:
        data = archive.read("data")
    padded = data + b" " * (2 * 2**20)  # valid JSON, all whitespace after the object
    crafted = _rewrite_deflated(saved_file, tmp_path / "padded.zip", {"data": padded})
    with pytest.raises(CorruptModelFileError, match="'data' declares"):
        CrossDomainPGELLA.load(crafted, env=stream())


def test_a_deflate_bomb_in_a_tensor_entry_is_refused_before_it_is_inflated(saved_file, tmp_path, monkeypatch):
    from sb3_xdomain.cdpgella.persistence import serialization

    monkeypatch.setattr(serialization, "MAX_PLAIN_ENTRY_BYTES", 2**20)
    crafted = _rewrite_deflated(saved_file, tmp_path / "bomb.zip", {"knowledge.pth": bytes(8 * 2**20)})
    with pytest.raises(CorruptModelFileError, match="decompression bomb"):
        CrossDomainPGELLA.load(crafted, env=stream())


def test_a_knowledge_state_nested_too_deep_is_a_clear_error(saved_file, tmp_path):
    import io

    import torch as th

    from sb3_xdomain.cdpgella.persistence.state_dicts import META_KEY

    deep = ("[" * 5000 + "]" * 5000).encode()
    buffer = io.BytesIO()
    th.save({META_KEY: th.frombuffer(bytearray(deep), dtype=th.uint8)}, buffer)
    crafted = rewrite(saved_file, tmp_path / "deep.zip", lambda e: {**e, "knowledge.pth": buffer.getvalue()})
    with pytest.raises(ValueError, match=r"nested|JSON|recursion"):
        CrossDomainPGELLA.load(crafted, env=stream())


def test_a_nan_current_sigma_in_a_file_is_refused(saved_file):
    model = CrossDomainPGELLA.load(saved_file, env=stream())
    parameters = model.get_parameters()
    before = copy.deepcopy(parameters)
    parameters["policy"]["current_sigma"] = parameters["policy"]["current_sigma"] * float("nan")
    with pytest.raises(ValueError, match="current_sigma"):
        model.set_parameters(parameters)
    assert same(before, copy.deepcopy(model.get_parameters()))


def test_a_log_folder_config_nested_too_deep_is_refused_cleanly(tmp_path):
    from sb3_xdomain.zoo import UnsafeLogFolderError, check_log_folder

    (tmp_path / "config.yml").write_text("[" * 20000 + "]" * 20000)
    with pytest.raises(UnsafeLogFolderError, match="not valid YAML"):
        check_log_folder(str(tmp_path), "cdpgella")
