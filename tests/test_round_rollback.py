"""A round of ``learn`` that raises anywhere leaves nothing, the stream's draw included, so that ``learn`` called again
after a transient failure continues as the uninterrupted run (issue 21, item 1); and the rollback's snapshot, which
``adapt`` uses as well, costs what the round changes, not what the model has learned (issue 21, item 5)."""

from __future__ import annotations

import copy
import time
from typing import Any
from unittest import mock

import numpy as np
import pytest
from conftest import same
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import LinearSchedule

from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, make_suite_stream

N, HORIZON = 4, 10
ROUND = N * HORIZON
ROUNDS, FAILING_ROUND = 8, 4
CLASSES = [CrossDomainPGELLA, PGELLA, PG]


class TransientFailure(RuntimeError):
    """A failure that happens once (a simulator that opens once, a full disk freed since)."""


def make_model(cls: type = CrossDomainPGELLA, **kwargs: Any) -> Any:
    # A random task order (the suite's default) and a σ that changes every round: a retried round that drew another
    # task, or ran at another point of the schedule, gives other parameters.
    stream = make_suite_stream(tasks_per_domain=2, horizon=HORIZON)
    return cls("LinearGaussianPolicy", stream, n_trajectories=N, seed=0, sigma=LinearSchedule(1.0, 0.2, 1.0),
               **kwargs)


class FailOnce(BaseCallback):
    """Raises once, in ``where``, during the model's round ``at_round`` (counted from 1)."""

    def __init__(self, where: str, at_round: int = FAILING_ROUND) -> None:
        super().__init__()
        self.where, self.at_round, self.failed = where, at_round, False

    def _fail(self, where: str, round_number: int) -> None:
        if where == self.where and round_number == self.at_round and not self.failed:
            self.failed = True
            raise TransientFailure(f"once, in {where}")

    def _on_rollout_start(self) -> None:
        self._fail("on_rollout_start", self.model.n_rounds + 1)

    def _on_step(self) -> bool:
        self._fail("on_step", self.model.n_rounds)  # the round is counted before its steps
        return True

    def _on_rollout_end(self) -> None:
        self._fail("on_rollout_end", self.model.n_rounds)


def failing_once(method: Any, calls: int) -> Any:
    """``method`` raising :class:`TransientFailure` (or a full disk) at its ``calls``-th call, then working again."""
    count = {"n": 0}

    def wrapper(self: Any, *args: Any, **kwargs: Any) -> Any:
        count["n"] += 1
        if count["n"] == calls:
            raise OSError(28, "No space left on device") if method is Logger.dump else TransientFailure("once")
        return method(self, *args, **kwargs)

    return wrapper


def learned(model: Any) -> dict[str, Any]:
    """θ, L, s (the knowledge's and the policy's tensors), each task's θ_t, and where the stream and counters are."""
    return {"parameters": copy.deepcopy(model.get_parameters()),
            "theta": {name: model.transferred_weights(name) for name in model.tasks},
            "stream": model.task_stream.get_state(), "num_timesteps": model.num_timesteps,
            "n_rounds": model.n_rounds, "rng": copy.deepcopy(model._rng.bit_generator.state)}


def assert_same_run(expected: dict[str, Any], got: dict[str, Any]) -> None:
    assert list(expected["theta"]) == list(got["theta"])
    for name, theta in expected["theta"].items():
        assert np.array_equal(theta, got["theta"][name]), name
    for key in ("parameters", "stream", "num_timesteps", "n_rounds", "rng"):
        assert same(expected[key], got[key]), key


@pytest.fixture(scope="module")
def uninterrupted() -> dict[type, dict[str, Any]]:
    runs = {}
    for cls in CLASSES:
        model = make_model(cls)
        model.learn(ROUNDS * ROUND)
        runs[cls] = learned(model)
    return runs


WHERE = ["on_rollout_start", "on_step", "on_rollout_end", "logger-dump", "zero-policy-return", "checkpoint-save"]


@pytest.mark.parametrize("where", WHERE)
@pytest.mark.parametrize("cls", CLASSES, ids=lambda c: c.__name__)
def test_learn_called_again_after_a_transient_failure_continues_as_the_uninterrupted_run(
        cls, where, uninterrupted, tmp_path):
    model = make_model(cls)
    callback: BaseCallback | None = None
    patch: Any = mock.patch.object(CrossDomainPGELLA, "learn", CrossDomainPGELLA.learn)  # nothing patched
    if where.startswith("on_"):
        callback = FailOnce(where)
    elif where == "logger-dump":  # one dump a round: the FAILING_ROUND-th fails
        patch = mock.patch.object(Logger, "dump", failing_once(Logger.dump, FAILING_ROUND))
    elif where == "zero-policy-return":  # R0 is measured for every round's log
        patch = mock.patch.object(CrossDomainPGELLA, "_zero_policy_return",
                                  failing_once(CrossDomainPGELLA._zero_policy_return, FAILING_ROUND))
    else:  # a checkpoint taken in on_step, written at the round's end, fails to write
        callback = CheckpointCallback(save_freq=FAILING_ROUND * HORIZON, save_path=str(tmp_path))
        patch = mock.patch.object(CrossDomainPGELLA, "save", failing_once(CrossDomainPGELLA.save, 2))
    with patch, pytest.raises((TransientFailure, OSError)):
        model.learn(ROUNDS * ROUND, callback=callback)
    # The failed round left nothing: the model is after round FAILING_ROUND - 1, the stream has not moved on ...
    assert model.n_rounds == FAILING_ROUND - 1
    assert model.task_stream.round == FAILING_ROUND - 1
    assert set(model.task_stream.seen_tasks) == set(model.tasks)
    # ... and learning again continues as if the failure had never been.
    model.learn(ROUNDS * ROUND - model.num_timesteps, reset_num_timesteps=False)
    assert_same_run(uninterrupted[cls], learned(model))


def test_a_failure_in_on_rollout_start_leaves_the_progress_as_it_was():
    model = make_model()
    model.learn(3 * ROUND)
    progress, sigma = model._current_progress_remaining, model.policy.current_sigma
    with pytest.raises(TransientFailure):
        model.learn(2 * ROUND, callback=FailOnce("on_rollout_start", at_round=4), reset_num_timesteps=False)
    assert model._current_progress_remaining == progress and model.policy.current_sigma == sigma
    assert model.n_rounds == 3 and model.task_stream.round == 3


def test_the_normal_path_is_the_same_with_the_rollback_exercised():
    # adapt() runs what-if rounds through the same snapshot, and a failed round is restored from it: neither may
    # change what learn does next, bit for bit.
    model = make_model()
    held_out = make_suite_stream(tasks_per_domain=3, horizon=HORIZON, suite_seed=7).tasks[2]
    for _ in range(ROUNDS):
        model.adapt(held_out, N, rng=1)
        model.adapt(model.task_stream.tasks[0], N)
        model.learn(ROUND, reset_num_timesteps=False)
    # The same budget in one call has another progress schedule: compare with a run of the same calls, unbothered.
    reference = make_model()
    for _ in range(ROUNDS):
        reference.learn(ROUND, reset_num_timesteps=False)
    assert_same_run(learned(reference), learned(model))


# ------------------------------------------------------------------------------------------------ the snapshot's cost
def learned_model(tasks_per_domain: int) -> Any:
    stream = make_suite_stream(tasks_per_domain=tasks_per_domain, domains=("SM",), horizon=HORIZON, order="cycle")
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=2, seed=0)
    model.learn(len(stream.tasks) * 2 * HORIZON)  # every task once
    return model


def adapt_seconds(model: Any) -> float:
    task = model.task_stream.tasks[0]
    best = float("inf")
    for _ in range(15):
        start = time.process_time()
        model.adapt(task, N)
        best = min(best, time.process_time() - start)
    return best


def test_a_what_if_round_costs_the_same_with_many_tasks_learned():
    few, many = learned_model(2), learned_model(300)
    state = learned(many)
    task_info = copy.deepcopy(many._task_info)
    few_seconds, many_seconds = adapt_seconds(few), adapt_seconds(many)
    # Deep-copying the 300 tasks' records and knowledge for each adapt() made it 3-4x dearer than with 2 tasks.
    assert many_seconds < 1.5 * few_seconds + 5e-4, (few_seconds, many_seconds)
    assert_same_run(state, learned(many))  # and adapt() changed nothing
    assert same(task_info, many._task_info)


def test_a_what_if_round_that_raises_leaves_nothing():
    from sb3_xdomain.knowledge import KnowledgeBase

    model = make_model()
    model.learn(3 * ROUND)
    state, task_info = learned(model), copy.deepcopy(model._task_info)
    held_out = make_suite_stream(tasks_per_domain=3, horizon=HORIZON, suite_seed=7).tasks[2]
    for task in (held_out, model.task_stream.task(model.tasks[0])):
        with mock.patch.object(KnowledgeBase, "reencode", side_effect=TransientFailure("once")), \
                pytest.raises(TransientFailure):
            model.adapt(task, N)
        assert_same_run(state, learned(model))
        assert same(task_info, model._task_info)
        assert not model._quiet_rounds
