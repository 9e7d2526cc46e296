"""A model file sets only the attributes the class declares, each of the kind it keeps (issue 21, item 3): the explicit
list ``SAVED_ATTRIBUTES``, which must agree with what ``save`` writes."""

from __future__ import annotations

import pathlib

import pytest
from conftest import rewrite, set_data_entry

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.persistence.serialization import CorruptModelFileError, read_model_zip

N, HORIZON = 4, 10


def stream():
    return make_suite_stream(tasks_per_domain=1, horizon=HORIZON)


@pytest.fixture(scope="module")
def saved_file(tmp_path_factory) -> pathlib.Path:
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    model.learn(2 * N * HORIZON)
    path = tmp_path_factory.mktemp("saved") / "model.zip"
    model.save(path)
    return path


@pytest.mark.parametrize("cls, kwargs", [(CrossDomainPGELLA, {}), (PGELLA, {}), (PG, {}),
                                         (CrossDomainPGELLA, {"start_check": 0.1, "horizon": HORIZON,
                                                              "novel_domain_start": "aligned"})])
def test_what_save_writes_is_what_load_may_set(cls, kwargs, tmp_path):
    from sb3_xdomain.cdpgella.persistence.model import SAVED_ATTRIBUTES

    model = cls("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0, **kwargs)
    model.learn(2 * N * HORIZON)
    model.save(tmp_path / "model.zip")
    data, _, _ = read_model_zip(tmp_path / "model.zip", classes=cls.policy_aliases)
    assert set(data) <= set(SAVED_ATTRIBUTES), sorted(set(data) - set(SAVED_ATTRIBUTES))
    assert not [name for name in SAVED_ATTRIBUTES if hasattr(cls, name)]  # none shadows a method or property
    cls.load(tmp_path / "model.zip", env=stream()).learn(N * HORIZON)


@pytest.mark.parametrize("key, value", [("_rng", 1), ("ep_info_buffer", 5), ("_task_info", []),
                                        ("policy_class", "LinearGaussianPolicy"), ("n_trajectories", True),
                                        ("tensorboard_log", 5), ("observation_space", 5), ("sigma", "x"),
                                        ("_pending_reencode", {"a": 1})])
def test_a_declared_attribute_of_another_kind_is_refused(saved_file, tmp_path, key, value):
    crafted = rewrite(saved_file, tmp_path / "crafted.zip", set_data_entry(key, value))
    with pytest.raises(CorruptModelFileError, match=f"entry '{key}' is"):
        CrossDomainPGELLA.load(crafted, env=stream())


@pytest.mark.parametrize("key", ["save", "predict", "learn", "__dict__", "undeclared"])
def test_a_data_entry_outside_the_list_is_refused_by_name(saved_file, tmp_path, key):
    crafted = rewrite(saved_file, tmp_path / "crafted.zip", set_data_entry(key, 0))
    with pytest.raises(CorruptModelFileError, match=f"'{key}'.*SAVED_ATTRIBUTES"):
        CrossDomainPGELLA.load(crafted, env=stream())


def test_load_keyword_arguments_set_saved_attributes_only(saved_file, tmp_path):
    with pytest.raises(ValueError, match=r"'save'.*SAVED_ATTRIBUTES"):
        CrossDomainPGELLA.load(saved_file, env=stream(), save=lambda *args: None)
    model = CrossDomainPGELLA.load(saved_file, env=stream(), verbose=0)  # as SB3: a saved attribute, replaced
    model.save(tmp_path / "again.zip")
    assert (tmp_path / "again.zip").stat().st_size > 0
