"""A new task's prior start is never catastrophic (issue 18): the bicycle case of held-apart suite seed 1030, and the
two mechanisms behind it (docs/prior.md, "Why a prior could be catastrophic")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sb3_xdomain import MultiDomainTaskStream
from sb3_xdomain.common.sampling import make_sampler
from sb3_xdomain.experiments.heldout import heldout_specs
from sb3_xdomain.knowledge import KnowledgeBase

#: Cross-Domain PG-ELLA's knowledge-base settings of ``hyperparams/reproduce.yml`` with ``new_task_start="prior"``.
CD_SETTINGS = {"n_components": 2, "latent_dim": 12, "mu1": math.exp(-5), "mu2": math.exp(-5), "mu3": math.exp(-5),
               "code_prior": "group_mean"}

#: The bicycle's rounds of the lifelong phase of ``make_suite_stream(suite_seed=1030, tasks_per_domain=10,
#: order_seed=1030)`` up to its 47th round (held-apart seed; ``python -m sb3_xdomain.experiments.heldout
#: --seed-offset 1030 --seeds 1``): the task, α_t and the upper triangle of Γ_t (row by row) that the base learner
#: (ARS, Fisher Γ) returned, recorded before the fix. The 9th is a revisit of Bike-2 whose Γ is 10⁴ times that of
#: the tasks before it; before the fix its update bent the basis to fit the new α with Bike-2's old code, every
#: other bicycle policy moved by up to 8 times its norm, and the prior of the three new bicycle tasks scored
#: −17 941, −16 812 and −30 984 (zero policy −4794, −1867, −5990; in the full run, after 40 more rounds that
#: learned from it, −44 818, −28 943, −34 721).
BICYCLE_ROUNDS = [
    ("Bike-2", [0.51280626, 0.67088118, -0.0027588221],
     [132907.11, 432966.05, -1512.5426, 1410873.2, -5102.2093, 92.564837]),
    ("Bike-8", [0.63667019, 1.0428768, 0.027648162],
     [349.7226, 984.54368, 13.273714, 2828.6652, 20.356494, 5.7048461]),
    ("Bike-3", [0.61114169, 1.4076103, -0.17593202],
     [1.9713768, 2.070258, 0.74031715, 7.9944162, 0.10364319, 0.37282438]),
    ("Bike-1", [0.76481022, 1.5324702, -0.12703747],
     [2.2071726, 0.40552629, 1.2690653, 7.5356539, -0.57575503, 0.89759165]),
    ("Bike-4", [0.67131288, 1.7023784, -0.1785237],
     [9.5480084, 16.036396, 4.4918184, 54.627554, 0.56403471, 4.0452693]),
    ("Bike-6", [1.1791053, 1.5858523, -0.50087945],
     [0.26430848, -0.062189531, 0.12769748, 0.63157236, -0.089119048, 0.085592651]),
    ("Bike-7", [0.79801019, 1.9008879, 0.27886941],
     [1.7075634, 0.0014757688, 0.76392123, 3.8314165, -0.41295788, 0.46916954]),
    ("Bike-4", [1.1851211, 2.0199303, -0.3216338],
     [1.3667709, -0.080329742, 1.1581179, 2.2576711, -0.44773786, 1.1008972]),
    ("Bike-2", [0.8270837, 1.2732374, 0.10573074],
     [3352.1495, 10083.756, 310.65088, 30611.91, 819.21738, 77.101048]),
]


def symmetric(upper: list[float], dim: int) -> np.ndarray:
    matrix = np.zeros((dim, dim))
    matrix[np.triu_indices(dim)] = upper
    return matrix + np.triu(matrix, 1).T


def lifelong_round(kb: KnowledgeBase, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray) -> None:
    """What one round of ``CrossDomainPGELLA.learn`` asks of the knowledge base (docs/design.md §3)."""
    kb.observe_task(task, group, alpha, hessian)
    kb.update_basis(group)  # BasisUpdateCallback
    kb.revive_dead_columns()  # ReencodeCallback
    kb.reencode(task)


def test_recorded_bicycle_revisit_keeps_the_prior_and_its_zero_shot_return():
    kb = KnowledgeBase(**CD_SETTINGS, seed=1030)
    for task, alpha, upper in BICYCLE_ROUNDS:
        lifelong_round(kb, task, "Bike", np.array(alpha), symmetric(upper, 3))
    alphas = np.array([kb.alphas_[task] for task in kb.tasks])
    thetas = np.array([kb.theta(task) for task in kb.tasks])
    # every learned bicycle policy stays near its own α (before the fix: up to 8.3 ||α|| away)
    assert np.max(np.linalg.norm(thetas - alphas, axis=1) / np.linalg.norm(alphas, axis=1)) < 0.5
    prior = kb.prior_theta("Bike")
    mean_alpha = alphas.mean(axis=0)
    assert np.linalg.norm(prior - mean_alpha) < 0.2 * np.linalg.norm(mean_alpha)  # before: 4.6 ||mean α||
    # ... and the three new bicycle tasks of that seed do not start worse than from zero (the figure)
    specs = heldout_specs(1030, 10, 3, ("Bike",), 50)
    for task in MultiDomainTaskStream(specs, seed=1030).tasks:
        sampler = make_sampler(task.env, 50, False, task.name)
        returns = {}
        for name, weights in (("prior", prior), ("zero", np.zeros(3))):
            batch = sampler.sample(weights.reshape(1, 3), 0.0, 100, np.random.default_rng(0))  # mean action
            returns[name] = float(np.mean(batch.returns))
        assert returns["prior"] >= returns["zero"] - 0.1 * abs(returns["zero"]), (task.name, returns)


def test_a_revisit_is_encoded_in_the_current_basis_before_the_update():
    rng = np.random.default_rng(3)
    kb = KnowledgeBase(**CD_SETTINGS, seed=3)
    for i in range(3):
        lifelong_round(kb, f"t{i}", "g", rng.standard_normal(4), np.diag(rng.uniform(0.5, 2.0, 4)))
    alpha, hessian = rng.standard_normal(4), np.diag(rng.uniform(0.5, 2.0, 4))
    expected = kb.encode(alpha, hessian, kb.basis("g"), kb.prior_code("g", exclude="t1"))
    old = kb.code("t1")
    kb.observe_task("t1", "g", alpha, hessian)
    np.testing.assert_allclose(kb.code("t1"), expected)
    assert not np.allclose(kb.code("t1"), old)
    # the statistics hold the new code: they equal the ones rebuilt from the stored tasks
    stats = kb.statistics_["g"].copy()
    kb.recompute_statistics()
    np.testing.assert_allclose(stats.A, kb.statistics_["g"].A, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(stats.s, kb.statistics_["g"].s, rtol=1e-9, atol=1e-12)
    assert kb.n_nonzero_codes == int(sum(np.count_nonzero(kb.code(t)) for t in kb.tasks))


def spd(rng: np.random.Generator, dim: int, low: float, high: float) -> np.ndarray:
    """A random SPD matrix with eigenvalues from ``low`` to ``high`` (the benchmark's Γ span 10⁻² .. 10⁴)."""
    rotation, _ = np.linalg.qr(rng.standard_normal((dim, dim)))
    return (rotation * np.geomspace(low, high, dim)) @ rotation.T


@pytest.mark.parametrize("seed", range(3))
def test_steps_of_L_for_other_domains_leave_a_quiet_domains_policies_alone(seed):
    # A domain whose Γ is 10³ times smaller than the others' (the bicycle's, balanced) and that is not visited
    # while 40 rounds of two other domains move L: every step of L is followed by a solve of its Ψ as well.
    rng = np.random.default_rng(seed)
    kb = KnowledgeBase(**CD_SETTINGS, seed=seed)
    others = [("heavy", 6, 1e1, 1e4), ("mid", 4, 2e1, 8e2)]
    for r in range(3):
        for group, dim, low, high in others:
            lifelong_round(kb, f"{group}-{r}", group, rng.standard_normal(dim), spd(rng, dim, low, high))
        alpha = np.array([1.9, 2.3, -0.2]) + 0.5 * rng.standard_normal(3)
        lifelong_round(kb, f"quiet-{r}", "quiet", alpha, spd(rng, 3, 1e-2, 1.0))
    thetas = {task: kb.theta(task) for task in kb.tasks if kb.group_of(task) == "quiet"}
    prior = kb.prior_theta("quiet")
    for r in range(40):
        group, dim, low, high = others[r % 2]
        task = f"{group}-{r % 3}"
        alpha = kb.alphas_[task] + 0.3 * rng.standard_normal(dim)
        lifelong_round(kb, task, group, alpha, spd(rng, dim, low, high))
    # before the fix the quiet domain's prior moved by 3.2, 0.95 and 3.7 times its norm on these three seeds
    assert np.linalg.norm(kb.prior_theta("quiet") - prior) < 0.1 * np.linalg.norm(prior)
    for task, theta in thetas.items():
        assert np.linalg.norm(kb.theta(task) - theta) < 0.2 * np.linalg.norm(theta)
