"""New tasks start from what the knowledge base knows: the prior-centred Lasso, the group prior, ``adapt``."""

from __future__ import annotations

import numpy as np
import pytest
import torch as th

from sb3_xdomain import CrossDomainPGELLA, MultiDomainTaskStream, make_suite_stream
from sb3_xdomain.experiments.heldout import heldout_specs, mean_action_return
from sb3_xdomain.knowledge import KnowledgeBase
from sb3_xdomain.knowledge.statistics import sqrt_factor


def random_spd(rng: np.random.Generator, dim: int) -> np.ndarray:
    factor = rng.standard_normal((dim, dim))
    return factor @ factor.T / dim + 0.2 * np.eye(dim)


def centred_lasso_objective(s, alpha, hessian, basis, centre, mu1):
    residual = sqrt_factor(hessian).T @ (alpha - basis @ s)
    return float(residual @ residual + mu1 * np.abs(s - centre).sum())


@pytest.mark.parametrize("seed", range(5))
def test_prior_centred_lasso_is_optimal_by_finite_differences(seed):
    # min_s ||α − B s||²_Γ + μ1 ||s − c||₁: at the solution no coordinate move of ±ε lowers the objective, and the
    # finite-difference gradient of the smooth part meets the subgradient condition of the ℓ1 term (KKT).
    rng = np.random.default_rng(seed)
    d_g, k, mu1 = 6, 4, 4.0
    kb = KnowledgeBase(n_components=k, mu1=mu1, lasso_tol=1e-12)
    alpha, hessian = rng.standard_normal(d_g), random_spd(rng, d_g)
    basis, centre = rng.standard_normal((d_g, k)), rng.standard_normal(k)
    code = kb.encode(alpha, hessian, basis, centre)
    value = centred_lasso_objective(code, alpha, hessian, basis, centre, mu1)
    eps = 1e-5
    for i in range(k):
        for sign in (1.0, -1.0):
            moved = code.copy()
            moved[i] += sign * eps
            assert centred_lasso_objective(moved, alpha, hessian, basis, centre, mu1) >= value - 1e-9
    factor = sqrt_factor(hessian)

    def smooth(s):
        residual = factor.T @ (alpha - basis @ s)
        return float(residual @ residual)

    gradient = np.array([(smooth(code + eps * e) - smooth(code - eps * e)) / (2 * eps) for e in np.eye(k)])
    offset = code - centre
    active = np.abs(offset) > 1e-8
    np.testing.assert_allclose(gradient[active], -mu1 * np.sign(offset[active]), atol=1e-4)
    assert np.all(np.abs(gradient[~active]) <= mu1 + 1e-4)
    assert np.any(~active), "the test needs a coordinate held at the prior to check the ℓ1 condition"


def test_zero_centre_is_the_papers_lasso():
    rng = np.random.default_rng(3)
    kb = KnowledgeBase(n_components=3)
    alpha, hessian, basis = rng.standard_normal(4), random_spd(rng, 4), rng.standard_normal((4, 3))
    np.testing.assert_allclose(kb.encode(alpha, hessian, basis, np.zeros(3)), kb.encode(alpha, hessian, basis))


def test_group_mean_prior_is_leave_one_out_and_pulls_codes():
    rng = np.random.default_rng(0)
    # A huge μ1 makes the offset from the centre zero: each re-encoded code is the mean of the other tasks' codes.
    kb = KnowledgeBase(n_components=2, latent_dim=3, code_prior="group_mean", seed=0)
    for i in range(3):
        kb.observe_task(f"t{i}", "g", rng.standard_normal(3), random_spd(rng, 3))
    codes = {t: kb.code(t) for t in kb.tasks}
    np.testing.assert_allclose(kb.prior_code("g"), np.mean(list(codes.values()), axis=0))
    np.testing.assert_allclose(kb.prior_code("g", exclude="t0"), (codes["t1"] + codes["t2"]) / 2)
    np.testing.assert_allclose(kb.prior_theta("g"), kb.basis("g") @ kb.prior_code("g"))
    kb.set_params(mu1=1e9)
    expected = kb.prior_code("g", exclude="t1")
    np.testing.assert_allclose(kb.reencode("t1"), expected)
    # The group's code sum follows the re-encoding (it is part of the statistics).
    np.testing.assert_allclose(kb.statistics_["g"].s, sum(kb.code(t) for t in kb.tasks))


def test_code_sums_survive_a_state_round_trip_and_old_states_load():
    rng = np.random.default_rng(1)
    kb = KnowledgeBase(n_components=2, latent_dim=3, code_prior="group_mean", seed=0)
    for i in range(4):
        kb.observe_task(f"t{i}", "ab"[i % 2], rng.standard_normal(3), random_spd(rng, 3))
    state = kb.state_dict()
    restored = KnowledgeBase().load_state_dict(state)
    for group in ("a", "b"):
        np.testing.assert_array_equal(restored.prior_code(group), kb.prior_code(group))
    # A state of release 0.1.0: no code_prior parameter, no code sums in the statistics.
    state["params"].pop("code_prior")
    for statistics in state["statistics"].values():
        statistics.pop("s")
    old = KnowledgeBase().load_state_dict(state)
    assert old.code_prior == "zero"
    np.testing.assert_allclose(old.prior_code("a"), kb.prior_code("a"))


def assert_same_state(a, b) -> None:
    assert type(a) is type(b)
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for key in a:
            assert_same_state(a[key], b[key])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b, strict=True):
            assert_same_state(x, y)
    elif isinstance(a, th.Tensor):
        assert th.equal(a, b)
    else:
        assert a == b


def small_model(seed: int, new_task_start: str) -> CrossDomainPGELLA:
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=2, domains=("DM", "CP", "HC"), order_seed=seed)
    return CrossDomainPGELLA(
        "LinearGaussianPolicy", stream, n_trajectories=30, learning_rate=0.0257, rollout_from="theta",
        base_learner_kwargs={"normalize_step": False, "hessian_weighting": "fisher"},
        knowledge_base_kwargs={"n_components": 2, "latent_dim": 8}, new_task_start=new_task_start, seed=seed,
    )


def test_held_out_tasks_start_better_from_the_prior_than_from_zero():
    # Measured on seeds 0-7 (24 rounds of 30 trajectories on 6 tasks, then 2 new tasks of each domain): the
    # prior's mean-action return over the zero policy's, relative, averaged per seed: 0.08 … 0.30 (mean 0.21).
    gains_per_seed = []
    for seed in range(4):
        model = small_model(seed, "prior")
        model.learn(24 * 30 * 50)
        held_out = MultiDomainTaskStream(heldout_specs(seed, 2, 2, ("DM", "CP", "HC"), None), seed=seed)
        gains = []
        for task in held_out.tasks:
            start = model.start_weights(task)
            assert np.any(start != 0), "a new task of a known domain starts from its prior"
            prior = mean_action_return(model, task, start, seed=1)
            zero = mean_action_return(model, task, np.zeros_like(start), seed=1)
            gains.append((prior - zero) / abs(zero))
        gains_per_seed.append(np.mean(gains))
    assert min(gains_per_seed) > 0.03
    assert np.mean(gains_per_seed) > 0.1


def test_adapt_changes_nothing_and_matches_a_real_round():
    model = small_model(0, "prior")
    model.learn(12 * 30 * 50)
    held_out = MultiDomainTaskStream(heldout_specs(0, 2, 1, ("DM", "CP", "HC"), None), seed=0)
    task = held_out.tasks[1]
    before = model.get_parameters()
    rng_state = model._rng.bit_generator.state
    theta = model.adapt(task, 10, rng=5)
    np.testing.assert_array_equal(model.adapt(task, 10, rng=5), theta)
    after = model.get_parameters()
    assert model._rng.bit_generator.state == rng_state
    assert task.name not in model.tasks
    assert_same_state(before, after)
    np.testing.assert_array_equal(model.adapt(task, 0), model.start_weights(task))
    # The same round for real: the task joins the stream and gets 10 trajectories drawn from the same seed.
    model._rng = np.random.default_rng(5)
    model.n_trajectories = 10
    model.collect_round(task)
    model.update_knowledge_basis()
    model.reencode_pending_tasks()
    np.testing.assert_allclose(model.transferred_weights(task.name), theta)
    with pytest.raises(ValueError, match="n_trajectories"):
        model.adapt(task, 1)


def test_new_task_start_is_checked_and_zero_keeps_the_papers_start():
    with pytest.raises(ValueError, match="new_task_start"):
        small_model(0, "mean")
    model = small_model(0, "zero")
    model.learn(6 * 30 * 50)
    held_out = MultiDomainTaskStream(heldout_specs(0, 2, 1, ("HC",), None), seed=0)
    assert not np.any(model.start_weights(held_out.tasks[0]))


def test_heldout_says_which_domain_a_capped_lifelong_phase_never_met(tmp_path):
    # Three rounds cannot meet both domains' tasks; the domain means of the unmet one do not exist. The command used
    # to fail deep in the sampler with "'NoneType' object is not subscriptable".
    from sb3_xdomain.experiments import heldout

    with pytest.raises(RuntimeError, match=r"ended before .* met a task of \['SM'\]; raise --rounds-cap"):
        heldout.main(["--seeds", "1", "--suite-sizes", "3", "--heldout-per-domain", "1", "--n-values", "0",
                      "--curve-iterations", "1", "--rounds-cap", "3", "--n-trajectories", "4", "--domains", "SM", "CP",
                      "--no-plots", "--quiet", "--out", str(tmp_path)])
