"""A model file is data: saving writes no pickle, loading runs nothing from the file (issue: safe loading)."""

from __future__ import annotations

import json
import pathlib
import pickle
import zipfile

import numpy as np
import pytest
from conftest import rewrite
from stable_baselines3.common.base_class import BaseAlgorithm

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.persistence import serialization
from sb3_xdomain.cdpgella.persistence.serialization import PICKLE_KEY, UnsafeModelFileError

N, M = 4, 50


class Payload:
    """Unpickling it creates a file: proof that code from the file ran."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (pathlib.Path.touch, (self.marker,))


def stream():
    return make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM", "CP"))


@pytest.fixture(scope="module", params=[CrossDomainPGELLA, PGELLA, PG])
def saved(request, tmp_path_factory):
    cls = request.param
    model = cls("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    model.learn(4 * N * M)
    path = tmp_path_factory.mktemp(cls.__name__) / "model.zip"
    model.save(path)
    return cls, model, path


def pickled(marker: pathlib.Path) -> dict:
    import base64

    import cloudpickle

    return {PICKLE_KEY: base64.b64encode(cloudpickle.dumps(Payload(marker))).decode(), "__module__": "x"}


def test_save_writes_data_only_and_load_continues_exactly(saved):
    cls, model, path = saved
    with zipfile.ZipFile(path) as archive:
        assert PICKLE_KEY not in archive.read("data").decode()
    loaded = cls.load(path, env=stream())
    obs = np.array([0.3, -0.2])
    assert np.array_equal(loaded.predict(obs, task="SM-0", deterministic=True)[0],
                          model.predict(obs, task="SM-0", deterministic=True)[0])
    for name in model.tasks:
        assert np.array_equal(loaded.transferred_weights(name), model.transferred_weights(name))


@pytest.mark.parametrize("where", ["data", "policy_class", "nested", "pth"])
def test_no_payload_runs_on_a_default_load(saved, tmp_path, where):
    cls, _, path = saved
    marker = tmp_path / "ran"

    def edit(entries):
        if where == "pth":
            entries["policy.pth"] = pickle.dumps(Payload(marker))
            return entries
        data = json.loads(entries["data"])
        if where == "data":
            data["evil"] = pickled(marker)
        elif where == "policy_class":
            data["policy_class"] = pickled(marker)
        else:
            data["_last_round"] = {"task": pickled(marker)}
        entries["data"] = json.dumps(data).encode()
        return entries

    evil = rewrite(path, tmp_path / "evil.zip", edit)
    for loader in (cls.load, CrossDomainPGELLA.load):
        with pytest.raises(ValueError) as error:
            loader(evil, env=stream())
        assert not marker.exists()
        assert where == "pth" or "allow_pickle_code_execution" in str(error.value) or isinstance(
            error.value, UnsafeModelFileError
        )


def test_a_release_01_file_needs_the_opt_in_and_then_converts(saved, tmp_path):
    cls, model, _ = saved
    old = tmp_path / "old.zip"
    BaseAlgorithm.save(model, old)  # how release 0.1 saved: SB3's cloudpickled data
    with pytest.raises(UnsafeModelFileError, match="allow_pickle_code_execution"):
        cls.load(old, env=stream())
    loaded = cls.load(old, env=stream(), allow_pickle_code_execution=True)
    loaded.save(tmp_path / "converted.zip")
    converted = cls.load(tmp_path / "converted.zip", env=stream())
    for name in model.tasks:
        assert np.array_equal(converted.transferred_weights(name), model.transferred_weights(name))


def test_a_release_01_file_with_flat_settings_loads_with_the_opt_in_into_the_nested_dicts(tmp_path):
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0,
                              knowledge_base_kwargs={"n_components": 2, "mu1": 0.01},
                              base_learner_kwargs={"hessian_weighting": "fisher"})
    model.learn(2 * N * M)
    # Release 0.1's layout: SB3's cloudpickled data, the settings flat (None: the class's default), no kwargs dicts.
    del model.knowledge_base_kwargs, model.base_learner_kwargs
    model.n_components, model.mu1, model.hessian_weighting, model.gamma = 2, 0.01, "fisher", None
    old = tmp_path / "old.zip"
    BaseAlgorithm.save(model, old)
    with pytest.raises(UnsafeModelFileError, match="allow_pickle_code_execution"):
        CrossDomainPGELLA.load(old, env=stream())
    loaded = CrossDomainPGELLA.load(old, env=stream(), allow_pickle_code_execution=True)
    assert loaded.knowledge_base_kwargs == {"n_components": 2, "mu1": 0.01}
    assert loaded.base_learner_kwargs == {"hessian_weighting": "fisher"}
    assert not any(hasattr(loaded, name) for name in ("n_components", "mu1", "hessian_weighting", "gamma"))
    for name in model.tasks:
        assert np.array_equal(loaded.transferred_weights(name), model.transferred_weights(name))
    loaded.learn(N * M)  # and it learns on
    # Saved again, it is a file of today: loads without the opt-in, with the same settings.
    loaded.save(tmp_path / "converted.zip")
    converted = CrossDomainPGELLA.load(tmp_path / "converted.zip", env=stream())
    assert converted.knowledge_base_kwargs == {"n_components": 2, "mu1": 0.01}


def test_a_flat_setting_in_a_file_of_today_is_refused(saved, tmp_path):
    _, _, path = saved

    def add_flat_setting(entries):
        data = json.loads(entries["data"])
        data["mu1"] = 0.01
        return {**entries, "data": json.dumps(data).encode()}

    edited = rewrite(path, tmp_path / "flat.zip", add_flat_setting)
    with pytest.raises(ValueError, match=r"entries \['mu1'\] that are not attributes"):
        CrossDomainPGELLA.load(edited, env=stream())


def test_an_interrupted_save_leaves_nothing_behind_next_time(saved, tmp_path):
    _, model, _ = saved
    # The name an interrupted save leaves: its host tag and the pid of a writer that is gone.
    stale = tmp_path / f".model.zip.{serialization._HOST_TAG}-999999999.dead.tmp"
    stale.write_bytes(b"half a model")
    model.save(tmp_path / "model.zip")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["model.zip"]


def test_truncated_and_missing_files_say_so(saved, tmp_path):
    cls, _, path = saved
    raw = path.read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(raw[: int(0.97 * len(raw))])
    with pytest.raises(ValueError, match="truncated or corrupt") as error:
        cls.load(cut)
    assert "PPO" not in str(error.value)
    with pytest.raises(FileNotFoundError, match="nope"):
        cls.load(tmp_path / "nope")
