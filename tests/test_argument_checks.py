"""Issue 21, item 6: the arguments the first round of checks left out, checked at construction and at load with a
ValueError that names the argument, its value and the accepted range (or the memory the value would need)."""

from __future__ import annotations

import json
import re
from typing import Any

import pytest
from conftest import rewrite

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream

N, HORIZON = 4, 10


def stream():
    return make_suite_stream(tasks_per_domain=1, horizon=HORIZON)


CASES = [
    ({"horizon": 10**12}, r"horizon=1000000000000 would need [\d,.]+ GiB"),  # not "n_trajectories=4 would need"
    ({"novel_domain_start": "aligned", "novel_domain_kwargs": {"n_trajectories": 10**12}},
     r"novel_domain_kwargs=.* would need [\d,.]+ GiB"),
    ({"stats_window_size": "x"}, r"stats_window_size must be an integer >= 1, not 'x'"),
    ({"stats_window_size": True}, r"stats_window_size must be an integer >= 1, not True"),
    ({"stats_window_size": 10**12}, r"stats_window_size=1000000000000 would need [\d,.]+ GiB"),
    ({"tensorboard_log": 5}, r"tensorboard_log must be a folder \(str\) or None, not 5"),
    ({"policy_kwargs": "x"}, r"policy_kwargs must be a dict .*not 'x'"),
]


@pytest.mark.parametrize("kwargs, message", CASES, ids=[str(kwargs)[:40] for kwargs, _ in CASES])
def test_an_argument_is_checked_at_construction(kwargs: dict[str, Any], message: str):
    env = stream()
    with pytest.raises(ValueError, match=message):
        CrossDomainPGELLA("LinearGaussianPolicy", env, n_trajectories=N, seed=0, **kwargs)
    assert env.round == 0


@pytest.mark.parametrize("key, value, message", [("_stats_window_size", "x", "stats_window_size"),
                                                 ("tensorboard_log", 5, "tensorboard_log"),
                                                 ("_stats_window_size", 10**12, "GiB")])
def test_an_argument_edited_into_a_file_is_checked_at_load(tmp_path, key, value, message):
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0)
    model.learn(N * HORIZON)
    model.save(tmp_path / "model.zip")

    def edit(entries):
        data = json.loads(entries["data"])
        data[key] = value
        return {**entries, "data": json.dumps(data).encode()}

    with pytest.raises(ValueError, match=message):
        CrossDomainPGELLA.load(rewrite(tmp_path / "model.zip", tmp_path / "crafted.zip", edit), env=stream())
    CrossDomainPGELLA.load(tmp_path / "model.zip", env=stream())  # the file as saved loads


@pytest.mark.parametrize("name, value", [("knowledge_base_kwargs", "x"), ("base_learner_kwargs", [1]),
                                         ("initial_weights", "x"), ("novel_domain_kwargs", 3)])
def test_a_dict_argument_of_another_type_is_named(name: str, value: Any):
    # dict(value or {}) used to raise a bare "dictionary update sequence element" error naming neither.
    env = stream()
    with pytest.raises(TypeError, match=rf"{name} must be a dict \(or None\), not {re.escape(repr(value))}"):
        CrossDomainPGELLA("LinearGaussianPolicy", env, n_trajectories=N, seed=0, **{name: value})
    assert env.round == 0


@pytest.mark.parametrize("ridge", [{"hessian_ridge": float("nan")}, {"hessian_ridge_floor": float("inf")}])
def test_a_non_finite_hessian_ridge_is_refused(ridge: dict[str, float]):
    with pytest.raises(ValueError, match="hessian_ridge and hessian_ridge_floor must be finite"):
        CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0, base_learner_kwargs=ridge)
