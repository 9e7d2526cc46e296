"""A novel domain starts from what other domains learned: the state alignment and ``novel_domain_start``."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from sb3_xdomain import CrossDomainPGELLA, MultiDomainTaskStream, make_suite_stream
from sb3_xdomain.envs import make_paper_suite
from sb3_xdomain.envs.transformed import random_coordinates
from sb3_xdomain.experiments.acid import family_factory
from sb3_xdomain.experiments.heldout import mean_action_return
from sb3_xdomain.knowledge.alignment import (
    StateAlignment,
    align_domains,
    fit_linear_dynamics,
    map_cost,
    map_policy,
    policy_map,
)
from sb3_xdomain.learners.system_id import fit_model


def simulate(A, B, steps, n, rng, observe=None, noise=0.0):
    """Triples of ``x' = A x + B a`` from random states and actions, seen as ``observe @ x`` (plus noise)."""
    observe = np.eye(A.shape[0]) if observe is None else observe
    x = rng.standard_normal((n, A.shape[0]))
    states, actions, following = [], [], []
    for _ in range(steps):
        a = rng.standard_normal((n, B.shape[1]))
        x_next = x @ A.T + a @ B.T
        states.append(x @ observe.T)
        actions.append(a)
        following.append(x_next @ observe.T)
        x = x_next
    view = [np.concatenate(v) for v in (states, actions, following)]
    return [v + noise * rng.standard_normal(v.shape) for v in view]


def random_system(rng, n, m):
    A = np.eye(n) + 0.1 * rng.standard_normal((n, n))
    return A / max(1.0, np.max(np.abs(np.linalg.eigvals(A)))), rng.standard_normal((n, m))


@pytest.mark.parametrize("seed", range(4))
def test_alignment_recovers_a_known_linear_map(seed):
    # The target is the source seen through y = M x: the alignment must find P = M⁻¹ (x = P y) with error ~ 0.
    rng = np.random.default_rng(seed)
    A, B = random_system(rng, 4, 1)
    M = random_coordinates(4, seed=seed)
    source = fit_linear_dynamics(*simulate(A, B, 10, 200, rng))
    target = fit_linear_dynamics(*simulate(A, B, 10, 200, rng, observe=M))
    alignment = align_domains(source, target, ridge=1e-9)
    assert alignment.error < 1e-6
    np.testing.assert_allclose(alignment.projection, np.linalg.inv(M), atol=1e-4)


def test_alignment_zeroes_features_no_action_moves():
    # y = [M x, z] with z' = 0.9 z independent of the actions: P = [M⁻¹, 0], as the acid test's oracle maps.
    rng = np.random.default_rng(7)
    A, B = random_system(rng, 3, 1)
    M = random_coordinates(3, seed=3)
    big_A = np.block([[A, np.zeros((3, 2))], [np.zeros((2, 3)), 0.9 * np.eye(2)]])
    big_B = np.vstack([B, np.zeros((2, 1))])
    observe = np.block([[M, np.zeros((3, 2))], [np.zeros((2, 3)), np.eye(2)]])
    source = fit_linear_dynamics(*simulate(A, B, 10, 200, rng))
    target = fit_linear_dynamics(*simulate(big_A, big_B, 10, 200, rng, observe=observe))
    alignment = align_domains(source, target, ridge=1e-9)
    expected = np.hstack([np.linalg.inv(M), np.zeros((3, 2))])
    np.testing.assert_allclose(alignment.projection, expected, atol=1e-3)
    assert alignment.error < 1e-5


def test_alignment_error_tells_related_from_unrelated_systems():
    rng = np.random.default_rng(11)
    A, B = random_system(rng, 4, 1)
    other_A, other_B = random_system(rng, 4, 1)
    source = fit_linear_dynamics(*simulate(A, B, 10, 200, rng, noise=1e-3))
    same = fit_linear_dynamics(*simulate(A, B, 10, 200, rng, observe=random_coordinates(4, 5), noise=1e-3))
    other = fit_linear_dynamics(*simulate(other_A, other_B, 10, 200, rng, noise=1e-3))
    assert align_domains(source, same).error < 0.1 * align_domains(source, other).error


def test_mapped_policy_acts_as_the_source_policy_and_its_vector_form_agrees():
    rng = np.random.default_rng(2)
    A, B = random_system(rng, 3, 1)
    M = random_coordinates(3, seed=9)
    alignment = align_domains(fit_linear_dynamics(*simulate(A, B, 10, 200, rng)),
                              fit_linear_dynamics(*simulate(A, B, 10, 200, rng, observe=M)), ridge=1e-9)
    theta = rng.standard_normal((1, 4))  # with a bias feature
    mapped = map_policy(theta, alignment, use_bias=True)
    x = rng.standard_normal(3)
    np.testing.assert_allclose(mapped @ np.append(M @ x, 1.0), theta @ np.append(x, 1.0), atol=1e-4)
    np.testing.assert_allclose(policy_map(alignment, use_bias=True) @ theta.ravel(), mapped.ravel(), atol=1e-12)


def lqr(A, B, H):
    n = A.shape[0]
    Q, S, R = H[:n, :n], H[:n, n:], H[n:, n:]
    P = scipy.linalg.solve_discrete_are(A, B, Q, R, s=S)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A + S.T)


@pytest.mark.parametrize("seed", range(3))
def test_mapped_cost_gives_the_mapped_lqr_gain(seed):
    # Two views of one system (x = P y): the LQR of the target under the source's cost read through the map is the
    # source's LQR gain read through it, K_t = K_s P (what the cost start relies on).
    rng = np.random.default_rng(seed)
    A, B = random_system(rng, 4, 1)
    A = A * 1.05  # open-loop unstable, so the gain matters
    root = rng.standard_normal((5, 5))
    H = root @ root.T + 0.1 * np.eye(5)
    P = np.linalg.inv(random_coordinates(4, seed=seed))
    A_t, B_t = np.linalg.solve(P, A @ P), np.linalg.solve(P, B)
    alignment = StateAlignment(projection=P, action_map=np.eye(1), error=0.0)
    np.testing.assert_allclose(lqr(A_t, B_t, map_cost(H, alignment)), lqr(A, B, H) @ P, rtol=1e-6, atol=1e-8)
    with pytest.raises(ValueError, match="map_cost"):
        map_cost(H[:4, :4], alignment)


def test_a_given_cost_is_used_and_no_reward_read():
    rng = np.random.default_rng(0)
    task = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM",), horizon=20).tasks[0]
    from sb3_xdomain.common.sampling import make_sampler

    batch = make_sampler(task.env, 20, True, task.name).sample(np.zeros((1, 3)), 0.5, 20, rng)
    read = fit_model(batch, 1.0, 1e-8, 1e-6, 1.0, cost_linear=False, cost_prior=1e-2)
    batch.rewards[:] = np.nan  # a reward-free batch
    given = fit_model(batch, 1.0, 1e-8, 1e-6, 1.0, cost=(2 * np.eye(3), np.zeros(3)))
    np.testing.assert_array_equal(given.a_matrix, read.a_matrix)  # the same dynamics
    np.testing.assert_array_equal(given.cost_hessian, 2 * np.eye(3))
    with pytest.raises(ValueError, match="cost must be"):
        fit_model(batch, 1.0, 1e-8, 1e-6, 1.0, cost=(np.eye(2), np.zeros(2)))


# ---------------------------------------------------------------------------------------------------- the option
def family_task(seed, domain="HC", name="HC-acid-new0"):
    """A new task of a domain seen through other coordinates, the first of a new group."""
    spec = make_paper_suite(seed=seed, tasks_per_domain=4, domains=(domain,))[3]
    coordinates = random_coordinates(spec.make().unwrapped.state_dim, seed=seed + 1)
    factory = family_factory(spec, coordinates, 2, None)
    probe = factory()
    stream = MultiDomainTaskStream(seed=seed, max_observation_dim=probe.observation_space.shape[0],
                                   max_action_dim=probe.action_space.shape[0])
    return stream.add_task(factory, group=f"{domain}-acid", name=name), coordinates


def learned_model(novel_domain_start, seed=0, **kwargs):
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=2, domains=("SM", "HC"), order_seed=seed,
                               horizon=20)
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=20, horizon=20,
                              novel_domain_start=novel_domain_start, seed=seed, **kwargs)
    model.learn(8 * 20 * 20)
    return model


def policies_with(model, start, task, n, rng):
    model.novel_domain_start = start
    return model.adapt(task, n, rng=rng)


def test_aligned_start_changes_a_novel_groups_start_and_not_a_known_groups():
    aligned = learned_model("paper")  # the same knowledge for both starts; only the option differs
    aligned.novel_domain_kwargs = {"transfer": "policy"}  # the mapped prior, compared with the oracle's below
    known = MultiDomainTaskStream(make_paper_suite(seed=0, tasks_per_domain=3, domains=("HC",))[2:], seed=0).tasks[0]
    for n in (0, 4):
        np.testing.assert_array_equal(policies_with(aligned, "paper", known, n, 3),
                                      policies_with(aligned, "aligned", known, n, 3))
    novel, coordinates = family_task(0)
    assert not np.any(policies_with(aligned, "paper", novel, 0, 5))  # the paper's start: θ = 0
    steps = aligned.num_timesteps
    start = policies_with(aligned, "aligned", novel, 0, 5)
    assert np.any(start)
    assert aligned.num_timesteps == steps  # adapt changes nothing, the alignment's steps included
    # The known map: HC's prior through [M⁻¹, 0] (the oracle). The aligned start, from 20-step models of other HC
    # tasks, points the same way.
    oracle = aligned.knowledge.prior_theta("HC") @ np.hstack([np.linalg.inv(coordinates), np.zeros((4, 2))])
    cosine = np.sum(start * oracle) / (np.linalg.norm(start) * np.linalg.norm(oracle))
    assert cosine > 0.5
    # A round from each start differs too.
    assert not np.allclose(policies_with(aligned, "paper", novel, 4, 3), policies_with(aligned, "aligned", novel, 4, 3))


@pytest.mark.parametrize("transfer", ["policy", "cost"])
def test_aligned_round_counts_its_steps_and_sets_the_groups_psi(transfer):
    model = learned_model("aligned", novel_domain_kwargs={"transfer": transfer})
    novel, _ = family_task(0)
    model.task_stream.add_task(novel.env, group=novel.group, name=novel.name)
    before = model.num_timesteps
    task = model.task_stream.tasks[-1]
    model.prepare_novel_group(task)
    start = model._novel_starts[task.group]
    assert start.source == "HC" and start.n_steps > 0
    assert model.num_timesteps == before + start.n_steps
    mapped_prior = start.psi @ model.knowledge.bases["shared"].L_ @ model.knowledge.bases["shared"].prior_code("HC")
    if transfer == "policy":  # the start is the source's prior, mapped as its basis is
        np.testing.assert_allclose(mapped_prior, start.weights.ravel(), atol=1e-9)
    else:  # the start is the LQR of the task's own model; Ψ_g is the source's, mapped
        assert not np.allclose(mapped_prior, start.weights.ravel())
    np.testing.assert_array_equal(model.start_weights(task), start.weights)
    model.collect_round(task)
    assert task.group not in model._novel_starts  # the group has a task: its own prior takes over


def test_cost_transfer_starts_the_novel_group_from_its_own_models_lqr():
    # transfer="cost": the same source, its cost read through the alignment, solved on the new task's own reward-free
    # model. On three helicopters seen in other coordinates it beats the zero start zero-shot (by 2 to 17 here).
    model = learned_model("aligned")
    for seed in range(3):
        novel, _ = family_task(seed)
        model.novel_domain_kwargs = {"transfer": "policy"}
        policy_start = model.adapt(novel, 0, rng=5)
        model.novel_domain_kwargs = {"transfer": "cost"}
        cost_start = model.adapt(novel, 0, rng=5)
        assert model._novel_starts == {}  # adapt keeps nothing
        assert not np.allclose(cost_start, policy_start)
        zero = mean_action_return(model, novel, np.zeros_like(cost_start), 9)
        assert mean_action_return(model, novel, cost_start, 9) > zero + 1.0


def test_max_error_zero_keeps_the_papers_start():
    model = learned_model("aligned", novel_domain_kwargs={"max_error": 0.0})
    novel, _ = family_task(0)
    assert not np.any(model.adapt(novel, 0, rng=1))


@pytest.mark.parametrize("kwargs, match", [
    ({"novel_domain_start": "mapped"}, "novel_domain_start"),
    ({"novel_domain_kwargs": {"n_trajectory": 3}}, "unknown key"),
    ({"novel_domain_kwargs": {"horizon": 1}}, "horizon"),
    ({"novel_domain_kwargs": {"max_error": 2.0}}, "max_error"),
    ({"novel_domain_kwargs": {"tie_factor": 0.5}}, "tie_factor"),
    ({"novel_domain_kwargs": {"action_noise": 0.0}}, "action_noise"),
    ({"novel_domain_kwargs": {"transfer": "reward"}}, "transfer"),
])
def test_novel_domain_settings_are_checked(kwargs, match):
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM",))
    with pytest.raises(ValueError, match=match):
        CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=4, **kwargs)


def test_novel_domain_settings_survive_save_and_load(tmp_path):
    model = learned_model("aligned", novel_domain_kwargs={"max_error": 0.03})
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.task_stream)
    assert loaded.novel_domain_start == "aligned"
    assert loaded.novel_domain_kwargs == {"max_error": 0.03}
    novel, _ = family_task(0)
    np.testing.assert_allclose(loaded.adapt(novel, 0, rng=2), model.adapt(novel, 0, rng=2))
