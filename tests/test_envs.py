"""The six benchmark domains: Gymnasium/SB3 API, physics, batched simulation and the task suite."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
import scipy.linalg
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_xdomain.envs import (
    DOMAINS,
    ENV_IDS,
    PARAMETER_RANGES,
    BatchedVecEnv,
    BicycleEnv,
    CartPoleEnv,
    ControlEnv,
    DoubleCartPoleEnv,
    SimpleMassEnv,
    TaskSpec,
    make_paper_suite,
    reference_returns,
    rollout_returns,
    sample_task_parameters,
    stack_tasks,
)
from sb3_xdomain.envs.core import sin_cos

ALL_IDS = sorted(ENV_IDS.values())
UNSTABLE = ("CP", "DCP", "Bike", "HC")

# Every physical keyword argument of each domain (HC's are its matrices, tested separately).
PHYSICAL_PARAMETERS = {
    "SM": ("mass", "spring_constant", "damping"),
    "DM": ("mass_1", "mass_2", "spring_constant_1", "spring_constant_2", "damping_1", "damping_2"),
    "CP": ("cart_mass", "pole_mass", "pole_length", "damping", "gravity"),
    "DCP": ("cart_mass", "pole_mass_1", "pole_mass_2", "pole_length_1", "pole_length_2", "damping", "gravity"),
    # The mass cancels in the point-mass lean equation (documented); the other seven act.
    "Bike": ("com_height", "com_offset", "wheelbase", "trail", "head_angle", "speed", "gravity"),
    "HC": ("state_matrix", "input_matrix"),
}
FIRST_MASS_LIKE = {"SM": "mass", "DM": "mass_1", "CP": "cart_mass", "DCP": "pole_mass_2", "Bike": "com_height"}


def _unwrapped(env_id: str, **kwargs) -> ControlEnv:
    return gym.make(env_id, **kwargs).unwrapped


def _domain(env_id: str) -> str:
    return next(d for d, i in ENV_IDS.items() if i == env_id)


# ---------------------------------------------------------------------------------------------------------------
# Registration and API
# ---------------------------------------------------------------------------------------------------------------
def test_registration():
    assert tuple(ENV_IDS) == DOMAINS == ("SM", "DM", "CP", "DCP", "Bike", "HC")
    for domain, env_id in ENV_IDS.items():
        spec = gym.spec(env_id)
        assert spec.max_episode_steps == 50
        env = gym.make(env_id).unwrapped
        assert env.domain == domain
        assert env.horizon == 50


def _unexpected_warnings(caught, allowed: tuple[str, ...]) -> list[str]:
    return [str(w.message) for w in caught if not any(a in str(w.message) for a in allowed)]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_gymnasium_check_env(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(_unwrapped(env_id), skip_render_check=True)
    # Accepted on purpose: actions in physical units (not [-1, 1]) and unbounded observations (the
    # linear unstable domains diverge, the cart-pole angles are not wrapped).
    allowed = ("symmetric and normalized space", "minimum value is -infinity", "maximum value is infinity")
    assert not _unexpected_warnings(caught, allowed)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_sb3_check_env(env_id):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.make(env_id), warn=True)
    # Accepted on purpose: physical action units, and float64 spaces (exact batched/single agreement).
    allowed = ("symmetric and normalized Box action space", "np.float32")
    assert not _unexpected_warnings(caught, allowed)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_spaces_and_interface(env_id):
    env = _unwrapped(env_id)
    assert env.observation_space.shape == (env.state_dim,)
    assert env.action_space.shape == (env.action_dim,)
    assert env.observation_space.dtype == env.action_space.dtype == np.float64
    assert np.all(np.isfinite(env.action_space.low)) and np.all(np.isfinite(env.action_space.high))
    assert len(env.state_names) == env.state_dim and env.dt > 0
    params = env.parameters
    assert params and all(k in PHYSICAL_PARAMETERS[env.domain] or k == "mass" for k in params)
    starts = env.batch_reset(5, np.random.default_rng(0))
    assert starts.shape == (5, env.state_dim)
    obs, rew, term = env.batch_step(starts, np.zeros((5, env.action_dim)))
    assert obs.shape == (5, env.state_dim) and rew.shape == (5,) and term.shape == (5,) and term.dtype == bool
    a_d, b_d = env.linearize()
    assert a_d.shape == (env.state_dim, env.state_dim) and b_d.shape == (env.state_dim, env.action_dim)
    assert env.reference_gain().shape == (env.action_dim, env.state_dim)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_same_seed_determinism(env_id):
    def trajectory(seed):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(0)
        out = [obs]
        for _ in range(10):
            obs, reward, *_ = env.step(env.action_space.sample())
            out += [obs, np.array([reward])]
        return np.concatenate(out)

    assert np.array_equal(trajectory(3), trajectory(3))
    assert not np.array_equal(trajectory(3), trajectory(4))


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_truncation_at_horizon(env_id):
    env = gym.make(env_id)
    env.reset(seed=0)
    for t in range(1, 51):
        _, _, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape))
        assert not terminated
        assert truncated == (t == 50)
    task = TaskSpec("x", _domain(env_id), env_id, {"horizon": 7})
    env = task.make()
    env.reset(seed=0)
    flags = [env.step(np.zeros(env.action_space.shape))[3] for _ in range(7)]
    assert flags == [False] * 6 + [True]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_reset_draws_from_start_distribution(env_id):
    env = _unwrapped(env_id, start_std=0.1)
    starts = np.stack([env.reset(seed=s)[0] for s in range(400)])
    assert np.allclose(starts.mean(axis=0), env.start_mean, atol=0.03)
    assert np.allclose(starts.std(axis=0), 0.1, rtol=0.2)
    # batch_reset(n, rng) gives the rows that n single draws from the same generator give
    rng_a, rng_b = np.random.default_rng(1), np.random.default_rng(1)
    assert np.array_equal(env.batch_reset(4, rng_a), np.concatenate([env.batch_reset(1, rng_b) for _ in range(4)]))


# ---------------------------------------------------------------------------------------------------------------
# Batched simulation
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_batch_step_equals_single_step(env_id):
    env = _unwrapped(env_id)
    rng = np.random.default_rng(0)
    n = 64
    obs = env.batch_reset(n, rng) + rng.normal(scale=0.3, size=(n, env.state_dim))
    # some actions beyond the bounds, to exercise the clipping
    actions = rng.uniform(-1.5, 1.5, size=(n, env.action_dim)) * env.action_bound
    next_obs, rewards, terminated = env.batch_step(obs, actions)
    assert not terminated.any()
    for i in range(n):
        env.reset(seed=i)
        env.state = obs[i].copy()
        single_obs, single_reward, *_ = env.step(actions[i])
        assert np.array_equal(single_obs, next_obs[i])
        assert single_reward == rewards[i]
    # pure: the env's own state is untouched by batch_step
    before = env.state.copy()
    env.batch_step(obs, actions)
    assert np.array_equal(env.state, before)


@pytest.mark.parametrize("domain", DOMAINS)
def test_stacked_tasks_step_like_each_task(domain):
    # three tasks of a domain in one simulator: every row bit for bit as its own task's simulator, for 30 steps
    systems = [spec.make().unwrapped for spec in make_paper_suite(seed=4, domains=(domain,))]
    physics = {tuple(np.concatenate([np.ravel(v) for v in s.parameters.values()])) for s in systems}
    assert len(physics) == 3  # the tasks differ
    rows = [5, 1, 7]
    stacked = stack_tasks([systems[0], systems[1], systems[2]], rows)
    rng = np.random.default_rng(1)
    obs = np.concatenate([s.batch_reset(r, rng) for s, r in zip(systems, rows)]) * 3.0
    bounds = np.cumsum([0, *rows])
    for _ in range(30):
        actions = rng.normal(size=(sum(rows), systems[0].action_dim)) * systems[0].action_bound
        next_obs, rewards, _ = stacked.batch_step(obs, actions)
        for system, lo, hi in zip(systems, bounds[:-1], bounds[1:]):
            own_obs, own_rewards, _ = system.batch_step(obs[lo:hi], actions[lo:hi])
            assert np.array_equal(next_obs[lo:hi], own_obs) and np.array_equal(rewards[lo:hi], own_rewards)
        obs = next_obs
    with pytest.raises(ValueError, match="exactly 13 rows"):
        stacked.batch_step(obs[:4], actions[:4])


def test_stack_tasks_refuses_what_it_cannot_stack():
    with pytest.raises(ValueError, match="one class"):
        stack_tasks([CartPoleEnv(), DoubleCartPoleEnv()], [2, 2])
    with pytest.raises(ValueError, match="differ in `dt`"):
        stack_tasks([CartPoleEnv(), CartPoleEnv(dt=0.02)], [2, 2])
    with pytest.raises(ValueError, match="row count"):
        stack_tasks([CartPoleEnv()], [0])

    class OwnPhysics(CartPoleEnv):
        stackable = False  # e.g. a user's domain that builds matrices from its parameters

    with pytest.raises(ValueError, match="does not declare `stackable = True`"):
        stack_tasks([OwnPhysics(), OwnPhysics()], [2, 2])

    class OwnAdvance(SimpleMassEnv):
        def _advance(self, state, action):
            return state

    with pytest.raises(ValueError, match="overrides _advance"):
        stack_tasks([OwnAdvance(), OwnAdvance()], [2, 2])


def test_sin_cos_matches_numpy():
    angle = np.concatenate([np.linspace(-40.0, 40.0, 400_001), [np.pi, -np.pi, 0.0, np.pi / 2, 1e-300, -1e-12]])
    sin, cos = sin_cos(angle)
    # within 2 ulp of 1 (the largest value): absolute, since both formulas are sums of O(1) terms
    assert np.max(np.abs(sin - np.sin(angle))) <= 2 * np.spacing(1.0)
    assert np.max(np.abs(cos - np.cos(angle))) <= 2 * np.spacing(1.0)
    # relative accuracy where sin is tiny (small angles), as the pendulums near upright need
    small = np.array([1e-300, 1e-12, -3e-8])
    np.testing.assert_allclose(sin_cos(small)[0], np.sin(small), rtol=4e-16)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_actions_are_clipped(env_id):
    env = _unwrapped(env_id)
    obs = env.batch_reset(2, np.random.default_rng(0))
    bound = env.action_bound
    a = env.batch_step(obs, np.stack([3 * bound, -3 * bound]))
    b = env.batch_step(obs, np.stack([bound, -bound]))
    for x, y in zip(a, b):
        assert np.array_equal(x, y)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_batched_vec_env_matches_dummy_vec_env(env_id):
    n_envs, seed = 4, 11
    dummy = DummyVecEnv([lambda: gym.make(env_id) for _ in range(n_envs)])
    dummy.seed(seed)
    batched = BatchedVecEnv(env_id, n_envs, seed=seed)
    assert batched.num_envs == n_envs
    assert batched.observation_space == dummy.observation_space and batched.action_space == dummy.action_space
    assert np.array_equal(dummy.reset(), batched.reset())
    env = _unwrapped(env_id)
    rng = np.random.default_rng(0)
    n_dones = 0
    for _ in range(110):  # two auto-resets
        actions = rng.uniform(-1.2, 1.2, size=(n_envs, env.action_dim)) * env.action_bound
        obs_d, rew_d, done_d, infos_d = dummy.step(actions)
        obs_b, rew_b, done_b, infos_b = batched.step(actions)
        assert np.array_equal(obs_d, obs_b)
        assert np.array_equal(rew_d, rew_b) and rew_d.dtype == rew_b.dtype
        assert np.array_equal(done_d, done_b)
        for info_d, info_b in zip(infos_d, infos_b):
            assert info_d.keys() == info_b.keys()
            assert info_d["TimeLimit.truncated"] == info_b["TimeLimit.truncated"]
            if "terminal_observation" in info_d:
                assert np.array_equal(info_d["terminal_observation"], info_b["terminal_observation"])
        n_dones += int(done_b.sum())
    assert n_dones == 2 * n_envs
    # a reset without a new seed continues each copy's generator, as DummyVecEnv does
    assert np.array_equal(dummy.reset(), batched.reset())
    assert batched.get_attr("domain") == [env.domain] * n_envs
    assert batched.env_is_wrapped(gym.wrappers.TimeLimit) == [True] * n_envs


def test_batched_vec_env_arguments():
    venv = BatchedVecEnv(CartPoleEnv(pole_length=0.3), 3, seed=0)
    assert venv.get_attr("pole_length") == [0.3] * 3
    assert venv.reset().shape == (3, 4)
    with pytest.raises(TypeError, match="ControlEnv"):
        BatchedVecEnv(gym.make("Pendulum-v1"), 2)
    with pytest.raises(ValueError, match="n_envs"):
        BatchedVecEnv(ENV_IDS["SM"], 0)


# ---------------------------------------------------------------------------------------------------------------
# Keyword arguments
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("env_id", ALL_IDS)
def test_physical_parameters_change_the_dynamics(env_id):
    domain = _domain(env_id)
    base = _unwrapped(env_id)
    rng = np.random.default_rng(0)
    obs = base.batch_reset(3, rng) + rng.normal(scale=0.2, size=(3, base.state_dim))
    actions = rng.uniform(-0.5, 0.5, size=(3, base.action_dim)) * base.action_bound
    reference, _, _ = base.batch_step(obs, actions)
    for name in PHYSICAL_PARAMETERS[domain]:
        value = base.parameters[name]
        changed = np.array(value) * 1.1 if name.endswith("matrix") else value * 1.1
        if name == "head_angle":
            changed = value * 0.95
        other = _unwrapped(env_id, **{name: changed})
        assert other.parameters[name] != value
        assert not np.allclose(other.batch_step(obs, actions)[0], reference, rtol=0, atol=1e-12), name
    for name, value in (("dt", base.dt * 2), ("state_cost_weight", 1.0), ("action_cost_weight", 1.0)):
        other = _unwrapped(env_id, **{name: value})
        changed_step = other.batch_step(obs, actions)
        assert any(not np.array_equal(x, y) for x, y in zip(changed_step, base.batch_step(obs, actions))), name


def test_bicycle_mass_cancels():
    obs = np.array([[0.1, 0.2, 0.05]])
    act = np.array([[0.3]])
    a = BicycleEnv(mass=60.0).batch_step(obs, act)[0]
    b = BicycleEnv(mass=100.0).batch_step(obs, act)[0]
    assert np.array_equal(a, b)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_bad_keyword_arguments(env_id):
    domain = _domain(env_id)
    env = _unwrapped(env_id)
    if domain in FIRST_MASS_LIKE:
        name = FIRST_MASS_LIKE[domain]
        with pytest.raises(ValueError, match=f"`{name}` must be > 0"):
            gym.make(env_id, **{name: -1.0})
        with pytest.raises(ValueError, match=f"`{name}` must be finite"):
            gym.make(env_id, **{name: math.nan})
        with pytest.raises(ValueError, match=f"`{name}` must be a real number"):
            gym.make(env_id, **{name: "heavy"})
    else:
        with pytest.raises(ValueError, match=r"`state_matrix` must have shape \(4, 4\)"):
            gym.make(env_id, state_matrix=np.eye(3))
        with pytest.raises(ValueError, match="`input_matrix` must be finite"):
            gym.make(env_id, input_matrix=np.full((4, 2), np.inf))
    for dt in (0.0, -0.05, math.inf):
        with pytest.raises(ValueError, match="`dt`"):
            gym.make(env_id, dt=dt)
    with pytest.raises(ValueError, match=rf"`start_mean` must have shape \({env.state_dim},\)"):
        gym.make(env_id, start_mean=np.zeros(env.state_dim + 1))
    with pytest.raises(ValueError, match="`start_mean` must be finite"):
        gym.make(env_id, start_mean=np.full(env.state_dim, np.nan))
    with pytest.raises(ValueError, match="`start_std` must be >= 0"):
        gym.make(env_id, start_std=-1.0)
    with pytest.raises(ValueError, match="`horizon` must be an integer >= 1"):
        gym.make(env_id, horizon=0)
    with pytest.raises(ValueError, match="`action_bound` must be > 0"):
        gym.make(env_id, action_bound=0.0)
    with pytest.raises(ValueError, match="`integrator` must be one of"):
        gym.make(env_id, integrator="leapfrog")
    with pytest.raises(ValueError, match=r"unknown keyword argument.*'masss'.*valid arguments are:.*dt"):
        gym.make(env_id, masss=1.0)


def test_bicycle_geometry_is_checked():
    with pytest.raises(ValueError, match="`head_angle` must lie in"):
        BicycleEnv(head_angle=2.0)
    with pytest.raises(ValueError, match=r"`com_offset`.*smaller than `wheelbase`"):
        BicycleEnv(com_offset=1.2, wheelbase=1.0)


# ---------------------------------------------------------------------------------------------------------------
# Physics
# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [CartPoleEnv, DoubleCartPoleEnv])
def test_cart_poles_conserve_energy_without_friction(cls):
    # Lagrange's equations conserve energy: a check of the equations of motion as coded. The states are
    # violent (poles swinging through the bottom), and the drift must vanish as the step shrinks.
    # The double cart-pole's default of 4 substeps trades some of this accuracy in falls for speed (see its
    # docstring); the equations are checked with 8, and the default's error is bounded below.
    substeps = 8 if cls is DoubleCartPoleEnv else 2
    for dt, tolerance in ((0.05, 1e-3), (0.01, 1e-5)):
        env = cls(damping=0.0, dt=dt, substeps=substeps)
        state = np.random.default_rng(0).normal(scale=0.5, size=(20, env.state_dim))
        energy = env.energy(state)
        for _ in range(round(2.5 / dt)):
            state = env._advance(state, np.zeros((20, 1)))
        assert np.max(np.abs(env.energy(state) - energy)) < tolerance * np.abs(energy).max(), dt


def test_double_cart_pole_default_integration_error_in_a_fall():
    # Violent frictionless motion from ±0.5 rad over one 50-step episode: the default (4 substeps) keeps the energy
    # error within 5 %, and near upright it agrees with the fine integration (8 substeps) to 1e-6.
    fine, default = DoubleCartPoleEnv(damping=0.0, substeps=8), DoubleCartPoleEnv(damping=0.0)
    state = np.random.default_rng(0).normal(scale=0.5, size=(20, 6))
    energy, moved = default.energy(state), state
    for _ in range(50):
        moved = default._advance(moved, np.zeros((20, 1)))
    assert np.max(np.abs(default.energy(moved) - energy)) < 0.05 * np.abs(energy).max()
    upright = np.random.default_rng(1).normal(scale=0.01, size=(20, 6))
    np.testing.assert_allclose(default._advance(upright, np.zeros((20, 1))), fine._advance(upright, np.zeros((20, 1))),
                               atol=1e-6)


def test_cart_pole_matches_gymnasium_equations():
    # Without friction, the force enters as in Gymnasium's CartPole (Florian 2007), whose `length` is half ours.
    env = CartPoleEnv(cart_mass=1.0, pole_mass=0.1, pole_length=1.0, damping=0.0, gravity=9.8)
    state = np.array([[0.1, -0.3, 0.2, 0.5]])
    x_dot, theta, theta_dot = state[0, 1:]
    force, total, half = 3.0, 1.1, 0.5
    temp = (force + 0.1 * half * theta_dot**2 * np.sin(theta)) / total
    theta_acc = (9.8 * np.sin(theta) - np.cos(theta) * temp) / (half * (4 / 3 - 0.1 * np.cos(theta) ** 2 / total))
    x_acc = temp - 0.1 * half * theta_acc * np.cos(theta) / total
    assert np.allclose(env._derivatives(state.T, np.array([[force]])).T, [[x_dot, x_acc, theta_dot, theta_acc]])


def test_linear_integrators():
    env = SimpleMassEnv(integrator="euler")
    a, b = env.continuous_matrices()
    x, u = np.array([[0.7, -0.2]]), np.array([[1.5]])
    # the authors' scheme x <- x + dt (A x + B u)
    assert np.allclose(env.batch_step(x, u)[0], x + env.dt * (x @ a.T + u @ b.T), rtol=0, atol=1e-15)
    exact = SimpleMassEnv()
    assert np.allclose(exact.linearize()[0], scipy.linalg.expm(a * exact.dt))
    rk4 = SimpleMassEnv(integrator="rk4")
    assert np.allclose(rk4.linearize()[0], exact.linearize()[0], atol=1e-7)


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_linearize_predicts_small_motions(env_id):
    env = _unwrapped(env_id)
    a_d, b_d = env.linearize()
    rng = np.random.default_rng(0)
    x = rng.normal(scale=1e-4, size=(5, env.state_dim))
    u = rng.normal(scale=1e-4, size=(5, env.action_dim))
    predicted = x @ a_d.T + u @ b_d.T
    assert np.allclose(env.batch_step(x, u)[0], predicted, rtol=0, atol=1e-9)


def test_falling_directions():
    # the pole leaning towards +x falls further; a push towards +x tilts it back
    cp = CartPoleEnv()
    d = cp._derivatives(np.array([[0.0, 0.0, 0.1, 0.0], [0.0, 0.0, 0.0, 0.0]]).T, np.array([[0.0, 5.0]])).T
    assert d[0, 3] > 0 and d[1, 3] < 0 and d[1, 1] > 0
    # the bicycle leaning right falls right; steering right lifts it
    bike = BicycleEnv()
    a, b = bike.continuous_matrices()
    assert a[1, 0] > 0 and a[1, 2] < 0 and b[1, 0] < 0


@pytest.mark.parametrize("domain", DOMAINS)
def test_open_loop_stability(domain):
    for task in make_paper_suite(0, domains=(domain,)):
        env = task.make().unwrapped
        radius = np.max(np.abs(np.linalg.eigvals(env.linearize()[0])))
        if domain in UNSTABLE:
            assert radius > 1.0 + 1e-3, task.name
        else:
            assert radius < 1.0, task.name
        if domain in ("CP", "DCP", "Bike"):
            # and left alone the state really runs away from the goal
            obs = env.batch_reset(10, np.random.default_rng(0))
            start = np.linalg.norm(obs, axis=1)
            for _ in range(env.horizon):
                obs, _, _ = env.batch_step(obs, np.zeros((10, env.action_dim)))
            assert np.all(np.linalg.norm(obs, axis=1) > 3 * start), task.name


# ---------------------------------------------------------------------------------------------------------------
# Tasks and the suite
# ---------------------------------------------------------------------------------------------------------------
def test_paper_suite_is_reproducible():
    suite = make_paper_suite(seed=0)
    assert len(suite) == 18
    names = [task.name for task in suite]
    assert names == [f"{d}-{i}" for d in DOMAINS for i in range(3)]
    assert suite == make_paper_suite(seed=0)
    assert suite != make_paper_suite(seed=1)
    # a domain's tasks do not depend on which other domains are drawn
    assert make_paper_suite(seed=0, domains=("CP",)) == [t for t in suite if t.domain == "CP"]
    for task in suite:
        assert task.env_id == ENV_IDS[task.domain]
        env = task.make().unwrapped
        assert np.array_equal(env.start_mean, task.kwargs["start_mean"])
        for name, (low, high) in PARAMETER_RANGES[task.domain].items():
            assert low <= env.parameters[name] <= high
    with pytest.raises(ValueError, match="unknown domain"):
        make_paper_suite(domains=("SM", "Pong"))


def test_sample_task_parameters():
    a = sample_task_parameters("HC", 5)
    assert a == sample_task_parameters("HC", np.random.default_rng(5))
    nominal = np.array(gym.make(ENV_IDS["HC"]).unwrapped.state_matrix)
    ratio = np.divide(a["state_matrix"], nominal, out=np.ones((4, 4)), where=nominal != 0)
    assert np.all((ratio >= 0.9) & (ratio <= 1.1)) and ratio[3, 2] == 1.0
    with pytest.raises(ValueError, match="unknown domain"):
        sample_task_parameters("Pong", 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reference_controller_beats_zero_policy(seed):
    rows = reference_returns(make_paper_suite(seed), n=20, seed=0)
    for row in rows:
        # the LQR removes at least 10% of the zero policy's cost on every task (the least on DM, whose first
        # mass is reached only through a spring: 12-35% over seeds 0-9; 35-100% on the other domains)
        assert row["reference_return"] > row["zero_return"]
        assert row["cost_reduction"] > 0.10, row


def test_rollout_returns_zero_policy():
    env = SimpleMassEnv()
    starts = env.batch_reset(3, np.random.default_rng(0))
    returns = rollout_returns(env, None, starts)
    obs, total = starts, np.zeros(3)
    for _ in range(env.horizon):
        obs, reward, _ = env.batch_step(obs, np.zeros((3, 1)))
        total += reward
    assert np.allclose(returns, total)


def test_goal_is_the_origin_of_the_observation():
    # a cart-pole asked to hold the cart at x = 1 m: an equilibrium, so its LQR brings the observation to 0
    env = CartPoleEnv(goal=(1.0, 0.0, 0.0, 0.0), start_mean=(0.0, 0.0, 0.05, 0.0))
    obs, _ = env.reset(seed=0)
    assert np.allclose(obs, [-1.0, 0.0, 0.05, 0.0], atol=0.05)
    gain = env.reference_gain()
    obs = obs[np.newaxis]
    for _ in range(200):
        obs, reward, _ = env.batch_step(obs, obs @ gain.T)
    assert np.linalg.norm(obs) < 1e-3
    assert reward[0] > -1e-2
