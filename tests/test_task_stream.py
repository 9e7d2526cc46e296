import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_xdomain import MultiDomainTaskStream, TaskSpaceError
from sb3_xdomain.envs import make_paper_suite


class PointEnv(gym.Env):
    """A tiny linear system x' = x + 0.1 a with configurable dimensions (for stream tests)."""

    def __init__(self, n_x: int = 2, n_a: int = 1, bound: float = 1.0):
        self.observation_space = spaces.Box(-np.inf, np.inf, (n_x,), np.float64)
        self.action_space = spaces.Box(-bound, bound, (n_a,), np.float64)
        self.n_x, self.n_a = n_x, n_a

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.x = self.np_random.normal(size=self.n_x)
        return self.x.copy(), {}

    def step(self, action):
        self.x = self.x + 0.1 * np.resize(action, self.n_x)
        return self.x.copy(), -float(np.linalg.norm(self.x)), False, False, {}


def test_groups_from_spec_domains_and_seen_tasks():
    suite = make_paper_suite(seed=0, tasks_per_domain=2, domains=("SM", "CP"))
    stream = MultiDomainTaskStream(suite, seed=3)
    assert stream.groups == ["SM", "CP"]
    assert [t.name for t in stream.tasks] == [spec.name for spec in suite]
    assert stream.current_task is None and not stream.all_seen
    drawn = [stream.next_task().name for _ in range(40)]
    assert set(drawn) == {spec.name for spec in suite}
    assert stream.all_seen and stream.round == 40
    assert stream.seen_tasks == list(dict.fromkeys(drawn))
    assert stream.current_task.group == stream.task(drawn[-1]).group


def test_random_order_is_seeded_and_state_round_trips():
    suite = make_paper_suite(seed=0, tasks_per_domain=2, domains=("SM", "DM"))
    a, b = MultiDomainTaskStream(suite, seed=7), MultiDomainTaskStream(suite, seed=7)
    first = [a.next_task().name for _ in range(10)]
    assert first == [b.next_task().name for _ in range(10)]
    state = a.get_state()
    rest = [a.next_task().name for _ in range(10)]
    c = MultiDomainTaskStream(suite, seed=123)
    c.set_state(state)
    assert [c.next_task().name for _ in range(10)] == rest
    assert MultiDomainTaskStream(suite, seed=8).next_task() is not None


def test_explicit_order_then_random():
    stream = MultiDomainTaskStream([PointEnv(2), PointEnv(3)], seed=0, order=[1, 1, 0])
    assert [stream.next_task().index for _ in range(3)] == [1, 1, 0]
    stream.next_task()  # continues at random without error
    with pytest.raises(ValueError, match="order must be"):
        MultiDomainTaskStream([PointEnv()], order="sometimes")


def test_groups_derived_from_spaces_and_added_mid_way():
    stream = MultiDomainTaskStream([PointEnv(2), PointEnv(2), PointEnv(3)], seed=0)
    groups = [t.group for t in stream.tasks]
    assert groups[0] == groups[1] != groups[2]
    new = stream.add_task(PointEnv(5, 2))
    assert new.group not in groups[:3] and new.index == 3
    assert stream.groups[-1] == new.group
    # The new task can be drawn.
    assert any(stream.next_task().index == 3 for _ in range(50))


@pytest.mark.parametrize(
    "space, match",
    [
        (spaces.Discrete(3), "continuous"),
        (spaces.Box(-np.inf, np.inf, (1,)), "unbounded"),
    ],
)
def test_bad_action_spaces(space, match):
    env = PointEnv()
    env.action_space = space
    with pytest.raises(TaskSpaceError, match=match):
        MultiDomainTaskStream([env])


@pytest.mark.parametrize(
    "space",
    [spaces.Box(0, 255, (8, 8, 3), np.uint8), spaces.Dict({"x": spaces.Box(-1, 1, (2,))}), spaces.Discrete(4)],
)
def test_bad_observation_spaces(space):
    env = PointEnv()
    env.observation_space = space
    with pytest.raises(TaskSpaceError, match="observation"):
        MultiDomainTaskStream([env])


def test_task_must_match_its_group():
    stream = MultiDomainTaskStream([PointEnv(2)], groups=["points"])
    with pytest.raises(TaskSpaceError, match="does not match group 'points'"):
        stream.add_task(PointEnv(3), group="points")
    assert stream.n_tasks == 1


def test_unknown_task_lookup():
    stream = MultiDomainTaskStream([PointEnv(2)])
    with pytest.raises(KeyError, match="Unknown task"):
        stream.task(5)
    with pytest.raises(KeyError, match="Unknown task"):
        stream.task("nope")


def test_padded_gymnasium_view():
    stream = MultiDomainTaskStream([PointEnv(2, 1), PointEnv(4, 2, bound=3.0)], seed=0)
    assert stream.observation_space.shape == (5,) and stream.action_space.shape == (2,)
    np.testing.assert_array_equal(stream.action_space.high, [3.0, 3.0])
    obs, info = stream.reset(seed=0, options={"task": 0})
    assert obs.shape == (5,) and obs[-1] == 0 and np.all(obs[2:4] == 0) and info["task_index"] == 0
    obs, reward, _, _, info = stream.step(np.array([0.5, 0.9]))
    assert np.isfinite(reward) and info["task"] == stream.tasks[0].name
    obs, _ = stream.reset()
    obs, _ = stream.reset()
    assert obs[-1] == 1  # episodes cycle through the tasks
    with pytest.raises(ValueError, match="larger max_observation_dim"):
        stream.add_task(PointEnv(6))
        stream.reset(options={"task": 2})
