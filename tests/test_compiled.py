"""The compiled rollouts (``sb3_xdomain.envs.compiled``): the numpy loop's trajectories, and the fallbacks to it."""

import json
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest

from sb3_xdomain.common.sampling import (
    BatchedSampler,
    CannotStackError,
    NonFiniteRolloutError,
    numpy_rollout,
    sample_stacked_tasks,
)
from sb3_xdomain.envs import ENV_IDS, CartPoleEnv, SimpleMassEnv, compiled, kernels, make_paper_suite, stack_tasks

pytestmark = pytest.mark.skipif(not compiled.available(), reason="numba is not installed or SB3_XDOMAIN_COMPILED=0")

# Coordinate 0 of every domain (a position, the lean, the forward speed) can be offset without leaving the model.
GOAL_OFFSET = 0.3


def _policies(system, use_bias, scales=(1.0, 0.5)):
    """The domain's LQR gain at several scales (a bias column of 0.1 where used): stable closed loops, whose
    trajectories the ulp-level differences of the two implementations (``tan``, the dot product's order) cannot
    make diverge. (In a chaotic one, a double cart-pole driven hard into the bounds, they would, after tens of
    steps, as two numpy builds with different ``tan`` kernels would.)"""
    gain = system.reference_gain()
    if use_bias:
        gain = np.concatenate([gain, np.full((system.action_dim, 1), 0.1)], axis=1)
    return np.stack([scale * gain for scale in scales])


def _assert_same(ours, reference):
    assert ours is not None
    for name, a, b in zip(("features", "actions", "rewards"), ours, reference[:3]):
        assert a.shape == b.shape, name
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-9, err_msg=name)
    assert reference[3].all()  # the benchmark never terminates


def _compare(system, starts, weights, sigma, use_bias, seed=0):
    rows = starts.shape[0]
    noise = np.random.default_rng(seed).standard_normal((system.horizon, rows, system.action_dim))
    ours = compiled.rollout(system, starts, noise, weights, sigma, use_bias)
    _assert_same(ours, numpy_rollout(system, starts, noise, weights, sigma, use_bias))
    return ours


@pytest.mark.parametrize("use_bias", [False, True])
@pytest.mark.parametrize("domain", list(ENV_IDS))
def test_each_domain_matches_the_numpy_loop(domain, use_bias):
    system = gym.make(ENV_IDS[domain]).unwrapped
    weights = _policies(system, use_bias)
    starts = system.batch_reset(2 * 3, np.random.default_rng(1))
    sigma = 0.3 * float(np.max(system.action_bound))
    features, actions, _ = _compare(system, starts, weights, sigma, use_bias)
    bound = system.action_bound
    assert np.any(np.abs(actions) > bound)  # the clipping is exercised (the sampled actions stay unclipped)
    if use_bias:
        np.testing.assert_array_equal(features[..., -1], 1.0)


@pytest.mark.parametrize("domain", list(ENV_IDS))
def test_stacked_tasks_and_goals_match_the_numpy_loop(domain):
    # three tasks of the domain in one simulator (per-row parameters), with a goal away from the origin
    goal = np.zeros(gym.make(ENV_IDS[domain]).unwrapped.state_dim)
    goal[0] = GOAL_OFFSET
    specs = make_paper_suite(seed=2, tasks_per_domain=3, domains=(domain,))
    systems = [gym.make(spec.env_id, **{**spec.kwargs, "goal": goal}).unwrapped for spec in specs]
    n = 3
    stacked = stack_tasks(systems, [n] * len(systems))
    rng = np.random.default_rng(3)
    starts = np.concatenate([system.batch_reset(n, rng) for system in systems])
    weights = np.stack([_policies(system, True, (1.0,))[0] for system in systems])
    ours = _compare(stacked, starts, weights, 0.2 * float(np.max(systems[0].action_bound)), True)
    # each task's rows are its own rollout (the compiled kernel is row-wise too)
    for i, system in enumerate(systems):
        rows = slice(i * n, (i + 1) * n)
        noise = np.random.default_rng(0).standard_normal((system.horizon, 3 * n, system.action_dim))[:, rows]
        sigma = 0.2 * float(np.max(system.action_bound))
        alone = compiled.rollout(system, starts[rows], noise, weights[i : i + 1], sigma, True)
        for a, b in zip(alone, ours):
            np.testing.assert_array_equal(a, b[rows])


@pytest.mark.parametrize(
    "env_id, kwargs",
    [
        ("xdomain/CartPole-v0", {"integrator": "euler", "substeps": 3}),
        ("xdomain/DoubleCartPole-v0", {"integrator": "euler", "substeps": 8}),
        ("xdomain/SimpleMass-v0", {"integrator": "euler"}),
        ("xdomain/Helicopter-v0", {"integrator": "rk4", "action_bound": [1.0, 4.0]}),
    ],
)
def test_integrators_and_bounds_match_the_numpy_loop(env_id, kwargs):
    system = gym.make(env_id, **kwargs).unwrapped
    starts = system.batch_reset(4, np.random.default_rng(4))
    _compare(system, starts, _policies(system, False, (1.0,)), 0.3 * float(np.max(system.action_bound)), False)


def test_sampler_uses_numpy_when_compiled_rollouts_are_off(monkeypatch):
    env = gym.make("xdomain/CartPole-v0")
    sampler = BatchedSampler(env, None, use_bias=True, name="CP")
    weights = _policies(env.unwrapped, True)
    fast = sampler.sample_stacked(weights, 0.5, 5, np.random.default_rng(7))
    calls = []

    def spy(*args, **kwargs):
        calls.append(1)
        return numpy_rollout(*args, **kwargs)

    monkeypatch.setattr("sb3_xdomain.common.sampling.numpy_rollout", spy)
    sampler.sample_stacked(weights, 0.5, 5, np.random.default_rng(7))
    assert not calls  # compiled
    for value in ("0", "off"):
        monkeypatch.setenv(compiled.ENV_VAR, value)
        assert not compiled.available()
        slow = sampler.sample_stacked(weights, 0.5, 5, np.random.default_rng(7))
        for a, b in zip(fast, slow):
            for name in ("observations", "actions", "rewards"):
                np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
    assert len(calls) == 2
    monkeypatch.delenv(compiled.ENV_VAR)
    monkeypatch.setattr(compiled, "numba", None)  # as if numba were not installed
    noise = np.zeros((50, 1, 1))
    assert compiled.rollout(env.unwrapped, np.zeros((1, 4)), noise, np.zeros((1, 1, 5)), 0.1, True) is None
    sampler.sample_stacked(weights, 0.5, 5, np.random.default_rng(7))
    assert len(calls) == 3


def test_protocol_stacked_sampler_is_compiled_and_agrees(monkeypatch):
    specs = make_paper_suite(seed=0, tasks_per_domain=2, domains=("DCP",))
    samplers = [BatchedSampler(spec.make(), None, False, spec.name) for spec in specs]
    n = 3
    system = stack_tasks([s.env.unwrapped for s in samplers], [n, n])
    weights = [_policies(s.env.unwrapped, False, (1.0,))[0] for s in samplers]
    fast = sample_stacked_tasks(system, samplers, weights, 0.5, n, [np.random.default_rng(i) for i in range(2)])
    monkeypatch.setenv(compiled.ENV_VAR, "0")
    slow = sample_stacked_tasks(system, samplers, weights, 0.5, n, [np.random.default_rng(i) for i in range(2)])
    for a, b in zip(fast, slow):
        for name in ("observations", "actions", "rewards"):
            np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9)
    # and each batch is the sampler's own
    monkeypatch.delenv(compiled.ENV_VAR)
    alone = samplers[1].sample(weights[1], 0.5, n, np.random.default_rng(1))
    np.testing.assert_array_equal(alone.rewards, fast[1].rewards)


def test_non_finite_rollouts_take_the_explanatory_error_paths():
    env = gym.make("xdomain/SimpleMass-v0")
    sampler = BatchedSampler(env, None, False, "SM")
    with pytest.raises(NonFiniteRolloutError, match="NaN or inf"):
        sampler.sample(np.array([[np.nan, 0.0]]), 0.5, 2, np.random.default_rng(0))
    with pytest.raises(CannotStackError):
        sample_stacked_tasks(env.unwrapped, [sampler], [np.array([[np.nan, 0.0]])], 0.5, 2, [np.random.default_rng(0)])


class _FrictionlessCartPole(CartPoleEnv):
    """A user's variant with its own physics: must keep it."""

    def _derivatives(self, state, action):
        out = super()._derivatives(state, action)
        out[1] += self.damping * state[1]
        return out


class _TerminatingMass(SimpleMassEnv):
    def batch_step(self, observations, actions):
        obs, rewards, _ = super().batch_step(observations, actions)
        return obs, rewards, np.abs(obs[:, 0]) > 0.5


class _StiffMass(SimpleMassEnv):
    """Only the matrices change: the linear kernel, which steps ``_columns``, still simulates it exactly."""

    def continuous_matrices(self):
        a, b = super().continuous_matrices()
        return 2.0 * a, b


def test_user_subclasses_keep_their_own_code():
    for cls in (_FrictionlessCartPole, _TerminatingMass):
        system = cls()
        assert compiled.kernel_for(system) is None
        weights = np.zeros((1, system.action_dim, system.state_dim))
        noise = np.zeros((system.horizon, 2, system.action_dim))
        assert compiled.rollout(system, system.batch_reset(2, np.random.default_rng(0)), noise, weights, 0.1,
                                False) is None
    batch = BatchedSampler(gym.wrappers.TimeLimit(_TerminatingMass(), 50), None, False, "T").sample(
        np.zeros((1, 2)), 0.1, 3, np.random.default_rng(0)
    )
    assert batch.mask is not None and not batch.mask.all()  # its terminations were honoured
    stiff = _StiffMass()
    assert compiled.kernel_for(stiff) == "linear"
    _compare(stiff, stiff.batch_reset(3, np.random.default_rng(0)), np.zeros((1, 1, 2)), 1.0, False)
    assert compiled.kernel_for(object()) is None


def test_kernel_for_follows_the_closest_declaring_class():
    class OptedOut(SimpleMassEnv):
        compiled_kernel = None

    class Misnamed(SimpleMassEnv):
        compiled_kernel = "lienar"

    class Declared(SimpleMassEnv):  # vouches for its methods: those of its subclasses are checked against its own
        compiled_kernel = "linear"

    class Inherited(Declared):
        pass

    class Overriding(Declared):
        def batch_step(self, observations, actions):
            return super().batch_step(observations, actions)

    assert compiled.kernel_for(OptedOut()) is None
    with pytest.raises(ValueError, match="compiled_kernel"):
        compiled.kernel_for(Misnamed())
    assert compiled.kernel_for(Declared()) == compiled.kernel_for(Inherited()) == "linear"
    assert compiled.kernel_for(Overriding()) is None
    assert [compiled.kernel_for(gym.make(env_id).unwrapped) for env_id in ENV_IDS.values()] == [
        "linear", "linear", "cartpole", "double_cartpole", "linear", "linear"
    ]


def test_the_equations_of_motion_stay_importable_from_compiled():
    from sb3_xdomain.envs import cartpole, core, numerics

    assert compiled.cart_pole_accelerations is kernels.cart_pole_accelerations is cartpole.cart_pole_accelerations
    assert compiled.double_cart_pole_accelerations is kernels.double_cart_pole_accelerations
    assert compiled.DOUBLE_CART_POLE_CONSTANTS is kernels.DOUBLE_CART_POLE_CONSTANTS
    assert core.sin_cos is numerics.sin_cos


def test_unwritable_cache_falls_back_to_compiling_in_memory(monkeypatch):
    calls = []

    class FakeNumba:
        @staticmethod
        def njit(**options):
            calls.append(options)
            if options.get("cache"):
                raise RuntimeError("cannot cache function 'f': no locator available for file 'f.py'")
            return lambda function: function

    monkeypatch.setattr(kernels, "numba", FakeNumba)
    assert kernels._jit(len)([1, 2]) == 2
    assert calls == [{"cache": True}, {"cache": False}]


def test_package_works_without_numba():
    code = (
        "import sys; sys.modules['numba'] = None\n"
        "import gymnasium as gym, numpy as np\n"
        "from sb3_xdomain.envs import compiled\n"
        "from sb3_xdomain.common.sampling import BatchedSampler\n"
        "assert compiled.numba is None and not compiled.available()\n"
        "batch = BatchedSampler(gym.make('xdomain/CartPole-v0'), None, False, 'CP').sample(\n"
        "    np.zeros((1, 4)), 0.5, 3, np.random.default_rng(0))\n"
        "assert batch.rewards.shape == (3, 50) and np.isfinite(batch.rewards).all()\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_benchmark_command_runs(capsys):
    from sb3_xdomain.benchmarks import envs_benchmark

    rows = envs_benchmark.run(domains=("SM", "DCP"), n_trajectories=3, horizon=5, repeats=1)
    assert [row["domain"] for row in rows] == ["SM", "DCP"]
    assert all(row["compiled_available"] and row["compiled"] > 0 for row in rows)
    envs_benchmark.main(["--domains", "HC", "--n-trajectories", "2", "--horizon", "3", "--repeats", "1", "--json"])
    printed = json.loads(capsys.readouterr().out)
    assert list(printed) == ["HC"] and list(printed["HC"]) == ["numpy", "compiled", "dummyvecenv"]
    envs_benchmark.main(["--domains", "Bike", "--n-trajectories", "2", "--horizon", "3", "--repeats", "1"])
    assert "compiled/numpy" in capsys.readouterr().out
