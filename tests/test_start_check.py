"""``start_check``: a new task's start played against the zero policy before its first round (docs/prior.md)."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.callbacks import task_zero_return
from sb3_xdomain.cdpgella.starts import START_CHECK_TRAJECTORIES

N, HORIZON = 10, 50


def stream():
    return make_suite_stream(suite_seed=0, tasks_per_domain=2, domains=("DCP",), order="cycle")


def model(**kwargs):
    return CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=N, seed=0, **kwargs)


def bad_gain() -> np.ndarray:
    # Pushing the cart along with the pole's fall: the poles fall faster than with no control at all.
    gain = np.zeros((1, 6))
    gain[0, 2] = gain[0, 4] = 40.0
    return gain


def test_a_start_worse_than_no_control_is_refused_and_the_round_starts_from_zero():
    unchecked = model(initial_weights={"DCP-0": bad_gain()})
    unchecked.learn(N * HORIZON)
    np.testing.assert_array_equal(unchecked._last_sample.weights, bad_gain())
    checked = model(initial_weights={"DCP-0": bad_gain()}, start_check=0.1)
    checked.learn(N * HORIZON)
    np.testing.assert_array_equal(checked._last_sample.weights, np.zeros((1, 6)))
    # The check played the start and the zero action; those steps are interaction and count.
    assert checked.num_timesteps == unchecked.num_timesteps + 2 * START_CHECK_TRAJECTORIES * HORIZON
    task = checked.task_stream.task("DCP-0")
    zero, _ = task_zero_return(task, HORIZON, START_CHECK_TRAJECTORIES)
    start, _ = task_zero_return(task, HORIZON, START_CHECK_TRAJECTORIES, bad_gain(), checked.policy.use_bias)
    assert start is None or start < zero - 0.1 * abs(zero)


def test_a_good_start_is_kept_and_nothing_else_changes():
    # DCP-1 starts from the prior of DCP-0's round; it passes the check (margin 10: any start not 11 times worse
    # than no control), and the rounds are bit for bit those of the unchecked model: the check draws its start
    # states from a generator of its own.
    plain, checked = model(), model(start_check=10.0)
    for learner in (plain, checked):
        learner.learn(2 * N * HORIZON)
    assert plain.tasks == checked.tasks == ["DCP-0", "DCP-1"]
    np.testing.assert_array_equal(plain.knowledge.alpha("DCP-1"), checked.knowledge.alpha("DCP-1"))
    np.testing.assert_array_equal(plain._last_sample.weights, checked._last_sample.weights)
    assert np.any(checked._last_sample.weights)
    assert checked.num_timesteps == plain.num_timesteps + 2 * START_CHECK_TRAJECTORIES * HORIZON


def test_start_check_is_validated_and_saved(tmp_path):
    with pytest.raises(ValueError, match="start_check"):
        model(start_check=-0.5)
    learner = model(start_check=0.1)
    learner.save(tmp_path / "model")
    assert CrossDomainPGELLA.load(tmp_path / "model", env=stream()).start_check == 0.1
