"""Issue 21, item 9: the package's hyperparameter check reads the strings rl-zoo3 would ``eval`` as literal data
only, and a temporary that a killed save left is removed at the next save into the folder, even where the restarted
process got the killed one's pid (as in a container)."""

from __future__ import annotations

import os

import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.persistence import serialization
from sb3_xdomain.zoo import ZooConfigError, check_hyperparams

CODE = "__import__('os').system('touch ran') or dict(use_bias=True)"


@pytest.mark.parametrize("key", ["policy_kwargs", "monitor_kwargs"])
def test_the_hyperparameter_check_refuses_a_string_that_is_code(key):
    with pytest.raises(ZooConfigError, match=f"{key} in x.yml.*not a literal"):
        check_hyperparams("cdpgella", {"n_trajectories": 4, key: CODE}, "x.yml")
    with pytest.raises(ZooConfigError, match="must be a mapping"):
        check_hyperparams("cdpgella", {key: "[1, 2]"}, "x.yml")


def test_the_hyperparameter_check_turns_a_literal_string_into_data():
    hyperparams = {"n_trajectories": 4, "policy_kwargs": "dict(use_bias=True)", "monitor_kwargs": "{}"}
    check_hyperparams("cdpgella", hyperparams, "x.yml")
    assert hyperparams["policy_kwargs"] == {"use_bias": True} and hyperparams["monitor_kwargs"] == {}
    mapping = {"policy_kwargs": {"use_bias": False}}
    check_hyperparams("cdpgella", mapping, "x.yml")  # YAML data stays as it is
    assert mapping == {"policy_kwargs": {"use_bias": False}}


@pytest.mark.skipif(os.name == "nt", reason="pids are not checked on Windows")
def test_a_killed_saves_temporary_with_a_reused_pid_goes_at_the_next_save(tmp_path):
    # kill -9 during CheckpointCallback's save of step 400, then a restart that got the same pid (a container's).
    stale = tmp_path / f".rl_model_400_steps.zip.{serialization._HOST_TAG}-{os.getpid()}.k1ll3d.tmp"
    stale.write_bytes(b"half a model")
    model = CrossDomainPGELLA("LinearGaussianPolicy", make_suite_stream(tasks_per_domain=1, horizon=5),
                              n_trajectories=2, seed=0)
    model.save(tmp_path / "rl_model_800_steps.zip")
    assert sorted(path.name for path in tmp_path.iterdir()) == ["rl_model_800_steps.zip"]
    # A temporary this process is writing right now (another thread's save) stays.
    writing = tmp_path / f".other.zip.{serialization._HOST_TAG}-{os.getpid()}.w0rk1n.tmp"
    writing.write_bytes(b"")
    serialization._WRITING.add(writing.name)
    try:
        model.save(tmp_path / "rl_model_1200_steps.zip")
        assert writing.exists()
    finally:
        serialization._WRITING.discard(writing.name)
