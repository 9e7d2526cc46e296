"""Γ_t is local: the encoding is checked against the base learner's own loss (docs/prior.md, "Γ_t is local").

On held-apart suite seed 1000 (model-based learner, 3 tasks per domain) the Lasso encoded a learned helicopter task
at 4 % of its α_t's norm, along a direction in which the model's cost is flat at α_t, and the task's return fell
from −16 to −289; the same mechanism undid a new bicycle task after its first round on a reported seed.
"""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain.knowledge import KnowledgeBase
from sb3_xdomain.knowledge.encoding import LOSS_CHECK_FACTOR, secant_correction


def spd_with_a_flat_direction(rng: np.random.Generator, dim: int, flat: np.ndarray) -> np.ndarray:
    """A random SPD matrix with eigenvalues in [1, 3], except 10⁻³ along ``flat``."""
    u = flat / np.linalg.norm(flat)
    q, _ = np.linalg.qr(np.column_stack([u, rng.standard_normal((dim, dim - 1))]))
    return (q * np.concatenate([[1e-3], rng.uniform(1.0, 3.0, dim - 1)])) @ q.T


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_secant_correction_meets_the_loss_along_the_step_and_changes_nothing_else(seed):
    rng = np.random.default_rng(seed)
    step = rng.standard_normal(4)
    hessian = spd_with_a_flat_direction(rng, 4, step + 0.1 * rng.standard_normal(4))
    quadratic = step @ hessian @ step
    loss = 0.5 * np.linalg.eigvalsh(hessian)[-1] * (step @ step)  # below the cap
    corrected = secant_correction(hessian, step, loss)
    assert corrected is not None
    assert step @ corrected @ step == pytest.approx(loss, rel=1e-10)
    assert loss > 10 * quadratic
    orthogonal = np.linalg.svd(step[None])[2][1:]  # the directions orthogonal to the step
    np.testing.assert_allclose(corrected @ orthogonal.T, hessian @ orthogonal.T, atol=1e-12)
    np.testing.assert_allclose(corrected, corrected.T)
    assert np.all(np.linalg.eigvalsh(corrected) > 0)
    # A huge (or infinite) loss raises the curvature along the step only to Γ's largest eigenvalue.
    for huge in (1e12, np.inf):
        capped = secant_correction(hessian, step, huge)
        assert step @ capped @ step / (step @ step) == pytest.approx(np.linalg.eigvalsh(hessian)[-1], rel=1e-10)
    # Nothing to correct: a loss within the factor, a NaN loss, a zero step.
    assert secant_correction(hessian, step, LOSS_CHECK_FACTOR * quadratic) is None
    assert secant_correction(hessian, step, float("nan")) is None
    assert secant_correction(hessian, np.zeros(4), 1.0) is None


def learned_group(seed: int, loss_checks: int) -> tuple[KnowledgeBase, list[np.ndarray]]:
    """Five similar tasks whose Γ_t are flat along their own α_t (a gain's own scale), learned as the lifelong
    algorithm learns them (observe, update, re-encode); the learner's loss is stiff in every direction."""
    rng = np.random.default_rng(seed)
    kb = KnowledgeBase(n_components=2, latent_dim=4, code_prior="group_mean", loss_checks=loss_checks, seed=seed)
    alphas = [np.array([3.0, 2.0, -3.0]) + 0.3 * rng.standard_normal(3) for _ in range(5)]
    for i, alpha in enumerate(alphas):
        kb.observe_task(f"t{i}", "g", alpha, spd_with_a_flat_direction(rng, 3, alpha),
                        excess_loss=lambda theta, alpha=alpha: float((theta - alpha) @ (theta - alpha)))
        kb.update_basis("g")
        for task in kb.tasks:
            kb.reencode(task)
    return kb, alphas


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_checked_encoding_keeps_each_task_near_its_alpha(seed):
    def misses(kb: KnowledgeBase, alphas: list[np.ndarray]) -> np.ndarray:
        return np.array([np.linalg.norm(kb.theta(f"t{i}") - a) / np.linalg.norm(a) for i, a in enumerate(alphas)])

    unchecked = misses(*learned_group(seed, loss_checks=0))
    kb, alphas = learned_group(seed, loss_checks=3)
    checked = misses(kb, alphas)
    assert unchecked.max() > 0.3  # the paper's encoding: some θ_t far from α_t along the flat direction
    assert checked.max() < 0.1 and checked.max() < unchecked.max() / 3
    # The stored Γ_t are the corrected ones, and the statistics agree with them.
    objective = kb.objective()
    kb.recompute_statistics()
    assert kb.objective() == pytest.approx(objective, rel=1e-9)


def test_loss_checks_is_validated_and_saved():
    with pytest.raises(ValueError, match="loss_checks must be an int >= 0"):
        KnowledgeBase().set_params(loss_checks=-1)
    kb, _ = learned_group(0, loss_checks=2)
    state = kb.state_dict()
    assert KnowledgeBase().load_state_dict(state).loss_checks == 2
    older = {**state, "params": {k: v for k, v in state["params"].items() if k != "loss_checks"}}
    assert KnowledgeBase().load_state_dict(older).loss_checks == 0  # a file learned before the check


@pytest.mark.slow
def test_heldapart_seed_1000_keeps_every_learned_task_near_its_alpha():
    """The traced case end to end (about a minute): after the lifelong phase of held-apart suite seed 1000 with the
    model-based learner, every learned task acts within 10 % of |R_zero| of its own α_t (release 0.6: HC-2 at −289
    against −16 for its α_t, zero policy −447)."""
    import warnings

    from sb3_xdomain.common.suites import make_suite_stream
    from sb3_xdomain.experiments.config import hyperparams_of, load_config, make_protocol
    from sb3_xdomain.experiments.heldout import mean_action_return
    from sb3_xdomain.experiments.protocol import learn_until_all_seen, make_model

    config = load_config()
    config["common"]["base_learner"] = "model"
    config["CrossDomainPGELLA"]["new_task_start"] = "prior"
    protocol = make_protocol(config)
    stream = make_suite_stream(suite_seed=1000, tasks_per_domain=3, domains=protocol.domains, order="random",
                               order_seed=1000, horizon=protocol.horizon)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        model = make_model("CrossDomainPGELLA", stream, hyperparams_of(config), protocol, 1000)
        learn_until_all_seen(model, protocol)
    for task in stream.tasks:
        theta = model.knowledge.theta(task.name)
        alpha = model.knowledge.alpha(task.name).reshape(theta.shape)
        returns = [mean_action_return(model, task, weights, 7) for weights in (theta, alpha, np.zeros_like(theta))]
        assert returns[0] >= returns[1] - 0.1 * abs(returns[2]), (task.name, returns)


def test_cross_domain_checks_its_encodings_and_pgella_stays_as_published():
    from sb3_xdomain import PGELLA, CrossDomainPGELLA, make_suite_stream

    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1)
    assert CrossDomainPGELLA("LinearGaussianPolicy", stream, seed=0)._knowledge_base_settings()["loss_checks"] == 3
    assert PGELLA("LinearGaussianPolicy", stream, seed=0)._knowledge_base_settings()["loss_checks"] == 0
    chosen = PGELLA("LinearGaussianPolicy", stream, seed=0, knowledge_base_kwargs={"loss_checks": 2})
    assert chosen._knowledge_base_settings()["loss_checks"] == 2
