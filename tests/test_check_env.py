"""Gymnasium's ``check_env`` on every registered ``xdomain/`` id, and the seeding of a task stream's padded view."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import sb3_xdomain  # noqa: F401  (registers the ``xdomain/`` ids)
from sb3_xdomain import MultiDomainTaskStream, make_suite_stream
from sb3_xdomain.envs import make_paper_suite

XDOMAIN_IDS = sorted(env_id for env_id in gym.registry if env_id.startswith("xdomain/"))

# check_env's complaints about the determinism of seeded resets and steps that are only warnings.
DETERMINISM_WARNINGS = ("non-deterministic", "not equal although similar", "not properly been updated")


def _check(env: gym.Env) -> None:
    """``check_env`` (skipping the render checks of envs that declare no render mode), failing on its determinism
    warnings as well as on its errors."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=not env.metadata.get("render_modes"))
    messages = [str(warning.message) for warning in caught]
    assert not [m for m in messages if any(text in m for text in DETERMINISM_WARNINGS)], messages


def test_every_domain_and_suite_is_registered():
    from sb3_xdomain.common.suites import DOMAIN_SUITE_IDS, PAPER_SUITE_ID
    from sb3_xdomain.envs import ENV_IDS

    assert {*ENV_IDS.values(), *DOMAIN_SUITE_IDS.values(), PAPER_SUITE_ID} <= set(XDOMAIN_IDS)


@pytest.mark.parametrize("env_id", XDOMAIN_IDS)
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    try:
        _check(env.unwrapped)
        _check(env)  # through the wrappers gym.make adds
    finally:
        env.close()


def test_check_env_passes_on_a_stream_of_any_gymnasium_tasks():
    # a task that is not one of the benchmark domains (its own np_random, seeded through its reset)
    specs = make_paper_suite(seed=2, tasks_per_domain=1, domains=("SM", "DCP"))
    stream = MultiDomainTaskStream([*specs, "Pendulum-v1"], seed=0)
    _check(stream)
    stream.close()


def _episode(stream: MultiDomainTaskStream, actions: np.ndarray, seed: int | None) -> tuple[str, np.ndarray]:
    """The task of a reset and its rows ``(observation, reward, terminated, truncated)`` under the given actions."""
    observation, info = stream.reset(seed=seed)
    rows = [np.concatenate([observation, [0.0, False, False]])]
    for action in actions:
        observation, reward, terminated, truncated, _ = stream.step(action)
        rows.append(np.concatenate([observation, [reward, terminated, truncated]]))
    return info["task"], np.stack(rows)


def test_seeded_reset_is_a_function_of_the_seed():
    stream = make_suite_stream(suite_seed=0)
    actions = np.random.default_rng(0).uniform(-1.0, 1.0, (5, stream.action_space.shape[0]))
    episodes = []
    for _ in range(3):
        episodes.append(_episode(stream, actions, seed=123))
        # whatever happened in between (other episodes, other seeds, other tasks) must not matter
        episodes.append(_episode(stream, actions, seed=None))
        stream.reset(seed=7, options={"task": 4})
        stream.step(actions[0])
        stream.reset()
    seeded, unseeded = episodes[0::2], episodes[1::2]
    for task, rows in seeded[1:]:
        assert task == seeded[0][0] and np.array_equal(rows, seeded[0][1])
    # the unseeded reset after a seeded one continues the cycle deterministically
    for task, rows in unseeded[1:]:
        assert task == unseeded[0][0] != seeded[0][0] and np.array_equal(rows, unseeded[0][1])
    # another seed: the same (first) task of the cycle, another start state
    task, rows = _episode(stream, actions, seed=456)
    assert task == seeded[0][0] and not np.array_equal(rows[0], seeded[0][1][0])
    # a seeded reset with an explicit task: that task, deterministically
    first, _ = stream.reset(seed=5, options={"task": "CP-1"})
    stream.reset()
    again, info = stream.reset(seed=5, options={"task": "CP-1"})
    assert info["task"] == "CP-1" and np.array_equal(first, again)


def test_resets_leave_the_lifelong_order_alone():
    # the learner's next_task() draws from its own generator: seeding or running the padded view changes nothing
    left, right = make_suite_stream(suite_seed=3), make_suite_stream(suite_seed=3)
    actions = np.zeros((3, left.action_space.shape[0]))
    order = []
    for round_ in range(12):
        _episode(left, actions, seed=round_ if round_ % 2 else None)
        order.append(left.next_task().name)
    assert order == [right.next_task().name for _ in range(12)]
    assert left.get_state()["rng_state"] == right.get_state()["rng_state"]
