"""The knowledge base: eq. 5 from the statistics, its gradients (eq. 6, 7 re-derived), the exact solves, the Lasso
scale, the state round trip and the error paths."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain.benchmarks import kb_benchmark
from sb3_xdomain.knowledge import KnowledgeBase
from sb3_xdomain.knowledge.statistics import sqrt_factor
from sb3_xdomain.knowledge.update_rules import system_L, system_psi

GROUP_DIMS = {"small": 2, "mid": 4, "large": 6}


def random_spd(rng: np.random.Generator, dim: int) -> np.ndarray:
    factor = rng.standard_normal((dim, dim))
    return factor @ factor.T / dim + 0.2 * np.eye(dim)


def filled_kb(seed: int = 0, n_tasks: int = 12, **params) -> KnowledgeBase:
    """A knowledge base over three groups with a few rounds of updates, so that L, Ψ and the codes are generic."""
    params = {"n_components": 3, "latent_dim": 4, "seed": seed, **params}
    kb = KnowledgeBase(**params)
    rng = np.random.default_rng(seed)
    groups = list(GROUP_DIMS)
    for i in range(n_tasks):
        group = groups[i % len(groups)]
        dim = GROUP_DIMS[group]
        kb.observe_task(f"t{i}", group, rng.standard_normal(dim), random_spd(rng, dim))
        kb.update_basis(group)
        kb.reencode(f"t{i}")
    return kb


def assert_states_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        va, vb = a[key], b[key]
        if isinstance(va, dict):
            assert isinstance(vb, dict), key
            assert_states_equal(va, vb)
        elif isinstance(va, np.ndarray):
            np.testing.assert_array_equal(va, vb, err_msg=str(key))
        else:
            assert va == vb, key


def finite_difference(f, x: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    grad = np.zeros_like(x)
    for idx in np.ndindex(x.shape):
        old = x[idx]
        x[idx] = old + eps
        plus = f()
        x[idx] = old - eps
        minus = f()
        x[idx] = old
        grad[idx] = (plus - minus) / (2 * eps)
    return grad


# ------------------------------------------------------------------------------------------------ objective
def test_objective_from_statistics_equals_explicit_sum():
    kb = filled_kb()
    assert kb.n_tasks() == 12
    assert [kb.n_tasks(g) for g in GROUP_DIMS] == [4, 4, 4]
    explicit = kb.objective_explicit()
    assert explicit > 0.0
    assert kb.objective() == pytest.approx(explicit, rel=1e-10)


def test_objective_without_tasks_is_the_regularisation():
    kb = KnowledgeBase(seed=1)
    assert kb.objective() == 0.0
    kb.add_group("g", 3)
    expected = kb.mu3 * np.sum(kb.L_**2) + kb.mu2 * np.sum(kb.psi_["g"] ** 2)
    assert kb.objective() == pytest.approx(expected, rel=1e-12)
    assert kb.objective_explicit() == pytest.approx(expected, rel=1e-12)


# ------------------------------------------------------------------------------------------------ gradients
def test_gradients_match_finite_differences():
    kb = filled_kb(seed=3)
    grad_L, grad_psi = kb.gradients()
    fd_L = finite_difference(kb.objective_explicit, kb.L_)
    np.testing.assert_allclose(grad_L, fd_L, rtol=1e-6, atol=1e-7)
    assert np.abs(grad_L).max() > 1e-3  # not a trivially zero gradient
    for group in GROUP_DIMS:
        fd_psi = finite_difference(kb.objective_explicit, kb.psi_[group])
        np.testing.assert_allclose(grad_psi[group], fd_psi, rtol=1e-6, atol=1e-7)


def test_statistics_give_the_gradients_of_explicit_sums_after_revisit_and_reencode():
    kb = filled_kb(seed=4)
    rng = np.random.default_rng(40)
    # revisit t1 with a new α, Γ: its old contribution must leave the statistics, and the revisit is encoded in the
    # current basis before the update (as ELLA does; docs/prior.md, issue 18)
    group = kb.group_of("t1")
    alpha, hessian = rng.standard_normal(4), random_spd(rng, 4)
    expected = kb.encode(alpha, hessian, kb.basis(group), kb.prior_code(group, exclude="t1"))
    kb.observe_task("t1", group, alpha, hessian)
    np.testing.assert_allclose(kb.code("t1"), expected)
    kb.update_basis("mid")
    kb.reencode("t1")
    kb.reencode("t4")
    rebuilt = kb.copy()
    rebuilt.recompute_statistics()
    for group in GROUP_DIMS:
        a, b = kb.statistics_[group], rebuilt.statistics_[group]
        np.testing.assert_allclose(a.A, b.A, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(a.b, b.b, rtol=1e-10, atol=1e-10)
        assert a.c == pytest.approx(b.c, rel=1e-10)
        assert a.l1 == pytest.approx(b.l1, rel=1e-10)
        assert a.n == b.n
    np.testing.assert_array_equal(kb.nnz_counts_, rebuilt.nnz_counts_)
    grad_L, grad_psi = kb.gradients()
    ref_L, ref_psi = rebuilt.gradients()
    np.testing.assert_allclose(grad_L, ref_L, rtol=1e-9, atol=1e-10)
    for group in GROUP_DIMS:
        np.testing.assert_allclose(grad_psi[group], ref_psi[group], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(kb.gradients()[0], finite_difference(kb.objective_explicit, kb.L_), atol=1e-6)


def test_systems_equal_the_kronecker_formulas_summed_over_tasks():
    """docs/design.md §2's systems written literally with np.kron and a sum over tasks (column-major vec)."""
    kb = filled_kb(seed=5)
    d, k = kb.L_.shape
    M_L = kb.mu3 * np.eye(d * k)
    r_L = np.zeros(d * k)
    for group in GROUP_DIMS:
        psi = kb.psi_[group]
        tasks = [t for t in kb.tasks if kb.group_of(t) == group]
        lift = np.kron(np.eye(k), psi)  # (I_k ⊗ Ψ_g)
        for t in tasks:
            s, gamma, alpha = kb.codes_[t], kb.hessians_[t], kb.alphas_[t]
            M_L += lift.T @ np.kron(np.outer(s, s), gamma) @ lift / len(tasks)
            r_L += lift.T @ (gamma @ np.outer(alpha, s)).reshape(-1, order="F") / len(tasks)
    M, r = system_L(kb, kb.psi_)
    np.testing.assert_allclose(M, M_L, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r, r_L, rtol=1e-10, atol=1e-12)

    group = "large"
    d_g = GROUP_DIMS[group]
    tasks = [t for t in kb.tasks if kb.group_of(t) == group]
    M_psi = kb.mu2 * np.eye(d * d_g)
    r_psi = np.zeros(d * d_g)
    lift = np.kron(kb.L_, np.eye(d_g))  # (L ⊗ I)
    for t in tasks:
        s, gamma, alpha = kb.codes_[t], kb.hessians_[t], kb.alphas_[t]
        M_psi += lift @ np.kron(np.outer(s, s), gamma) @ lift.T / len(tasks)
        r_psi += lift @ (gamma @ np.outer(alpha, s)).reshape(-1, order="F") / len(tasks)
    M, r = system_psi(kb, group, kb.L_)
    np.testing.assert_allclose(M, M_psi, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(r, r_psi, rtol=1e-10, atol=1e-12)


# ------------------------------------------------------------------------------------------------ update rules
def test_exact_solves_zero_the_block_gradient_and_beat_gradient_steps():
    base = filled_kb(seed=6, damping=0.0)
    before = base.objective()

    exact = base.copy()
    exact.update_basis("mid", update_psi=False)
    np.testing.assert_allclose(exact.gradients()[0], 0.0, atol=1e-9)
    exact.update_basis("mid", update_L=False)
    np.testing.assert_allclose(exact.gradients()[1]["mid"], 0.0, atol=1e-9)

    for learning_rate in (None, 1e-3, 1e-2):
        grad = base.copy().set_params(update_rule="gradient", learning_rate_L=learning_rate)
        grad.update_basis("mid", update_psi=False)
        ref = base.copy()
        ref.update_basis("mid", update_psi=False)
        assert ref.objective() <= grad.objective() + 1e-12
    auto = base.copy().set_params(update_rule="gradient")
    diag = auto.update_basis("mid")
    assert diag["objective_before"] == pytest.approx(before)
    assert diag["objective"] < before  # the automatic step size lowers ê
    assert diag["delta_L"] > 0 and diag["delta_psi"] > 0
    diag = base.update_basis("mid")
    assert diag["objective"] <= auto.objective() + 1e-12


def test_damped_exact_solve_lowers_the_objective_towards_the_block_minimum():
    kb = filled_kb(seed=7, damping=1.0)
    # Damp as strongly as the block's mean curvature, so that one proximal step is far from the minimiser.
    system, _ = system_L(kb, kb.psi_)
    kb.set_params(damping=float(np.trace(system)) / system.shape[0])
    target = kb.copy().set_params(damping=0.0)
    target.update_basis("small", update_psi=False)
    minimum = target.objective()
    values = [kb.objective()]
    for _ in range(30):
        kb.update_basis("small", update_psi=False)
        values.append(kb.objective())
    assert np.all(np.diff(values) <= 1e-12)  # a proximal step never raises ê ...
    assert values[1] > minimum + 1e-3  # ... is not the exact minimiser ...
    assert minimum <= values[-1] < minimum + 1e-2 * (values[0] - minimum)  # ... but converges to it


def test_gradient_rule_divergence_raises_and_keeps_the_state():
    kb = filled_kb(seed=8).set_params(update_rule="gradient", learning_rate_L=1e300, learning_rate_psi=1e300)
    state = kb.state_dict()
    with pytest.raises(ValueError, match="diverged"):
        kb.update_basis("mid")
    assert_states_equal(state, kb.state_dict())


def test_a_round_does_not_loop_over_tasks():
    class NoIteration(dict):
        def __iter__(self):
            raise AssertionError("a round iterated over all tasks")

        values = items = keys = __iter__

    kb = filled_kb(seed=9)
    for name in ("alphas_", "hessians_", "codes_", "task_groups_"):
        setattr(kb, name, NoIteration(getattr(kb, name)))
    rng = np.random.default_rng(9)
    for update_rule in ("exact", "gradient"):
        kb.set_params(update_rule=update_rule)
        kb.observe_task("t2", "large", rng.standard_normal(6), random_spd(rng, 6))
        kb.observe_task("brand-new", "large", rng.standard_normal(6), random_spd(rng, 6))
        kb.update_basis("large")
        kb.reencode("t2")
        kb.objective()
        kb.revive_dead_columns()


# ------------------------------------------------------------------------------------------------ Lasso
def test_lasso_code_satisfies_the_kkt_conditions_of_the_paper_scale():
    kb = filled_kb(seed=10, mu1=0.3)
    n_zero = 0
    for task in kb.tasks:
        code = kb.reencode(task)
        basis = kb.basis(kb.group_of(task))
        U = sqrt_factor(kb.hessians_[task])
        X, y = U.T @ basis, U.T @ kb.alphas_[task]
        # min ||y − X s||² + μ1 ||s||₁:  2 X_jᵀ(y − X s) = μ1 sign(s_j) if s_j ≠ 0, |2 X_jᵀ(y − X s)| ≤ μ1 else
        corr = 2 * X.T @ (y - X @ code)
        nonzero = code != 0
        np.testing.assert_allclose(corr[nonzero], 0.3 * np.sign(code[nonzero]), atol=1e-6)
        assert np.all(np.abs(corr[~nonzero]) <= 0.3 + 1e-6)
        n_zero += int((~nonzero).sum())
    assert n_zero > 0  # the penalty is active somewhere, so the scale of μ1 matters


# ------------------------------------------------------------------------------------------------ groups
def test_psi_init_fit_reconstructs_the_first_task_of_a_new_group():
    errors = {}
    rng = np.random.default_rng(11)
    alpha, gamma = rng.standard_normal(8), random_spd(rng, 8)
    for psi_init in ("fit", "identity", "random"):
        kb = filled_kb(seed=11, psi_init=psi_init)
        kb.observe_task("new", "novel", alpha, gamma)
        residual = alpha - kb.theta("new")
        errors[psi_init] = np.sqrt(residual @ gamma @ residual / (alpha @ gamma @ alpha))
    assert errors["fit"] < 0.02
    assert errors["identity"] > 0.3 and errors["random"] > 0.3  # a k = 3 basis cannot fit 8 numbers


def test_identity_start_is_the_top_rows_of_L():
    kb = KnowledgeBase(n_components=2, latent_dim=4, psi_init="identity", seed=0)
    kb.add_group("narrow", 3)
    kb.add_group("wide", 6)
    np.testing.assert_array_equal(kb.basis("narrow"), kb.L_[:3])
    np.testing.assert_array_equal(kb.basis("wide")[:4], kb.L_)
    np.testing.assert_array_equal(kb.basis("wide")[4:], 0.0)
    np.testing.assert_allclose(np.linalg.norm(kb.L_, axis=0), 1.0)


def test_fixed_projection_is_pg_ella():
    kb = KnowledgeBase(n_components=2, latent_dim=7, fixed_projection=True, seed=0)
    rng = np.random.default_rng(12)
    for i in range(4):
        kb.observe_task(f"t{i}", "only", rng.standard_normal(3), random_spd(rng, 3))
        diag = kb.update_basis("only")
        kb.reencode(f"t{i}")
        assert diag["delta_psi"] == 0.0
    assert kb.L_.shape == (3, 2)  # d = d_g, latent_dim ignored
    np.testing.assert_array_equal(kb.psi_["only"], np.eye(3))
    np.testing.assert_array_equal(kb.basis("only"), kb.L_)
    assert kb.objective() == pytest.approx(kb.objective_explicit(), rel=1e-10)
    explicit = np.mean(
        [
            (kb.alphas_[t] - kb.L_ @ kb.codes_[t]) @ kb.hessians_[t] @ (kb.alphas_[t] - kb.L_ @ kb.codes_[t])
            + kb.mu1 * np.abs(kb.codes_[t]).sum()
            for t in kb.tasks
        ]
    ) + kb.mu3 * np.sum(kb.L_**2)
    assert kb.objective() == pytest.approx(explicit, rel=1e-10)  # no μ2 ||I||² term
    with pytest.raises(ValueError, match="exactly one group"):
        kb.add_group("second", 3)
    with pytest.raises(ValueError, match="exactly one group"):
        kb.observe_task("x", "second", np.ones(3), np.eye(3))


def test_dead_column_is_revived_and_then_used():
    kb = KnowledgeBase(n_components=2, fixed_projection=True, auto_revive=False, damping=0.0, seed=13)
    kb.add_group("g", 3)
    kb.L_ = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
    for i, scale in enumerate((1.0, 2.0, -1.5)):
        kb.observe_task(f"t{i}", "g", scale * np.array([1.0, 0.0, 0.0]), np.eye(3))
    np.testing.assert_array_equal(kb.nnz_counts_, [3, 0])
    kb.update_basis("g")
    np.testing.assert_array_equal(kb.L_[:, 1], 0.0)  # the exact solve kills the unused column ...
    thetas = {t: kb.theta(t) for t in kb.tasks}
    kb.observe_task("other", "g", np.array([0.0, 0.0, 1.0]), np.eye(3))
    np.testing.assert_array_equal(kb.code("other"), 0.0)  # ... so a task along e3 cannot use it
    assert kb.revive_dead_columns() == 1
    assert np.linalg.norm(kb.L_[:, 1]) == pytest.approx(np.linalg.norm(kb.L_[:, 0]))
    for task, theta in thetas.items():
        np.testing.assert_array_equal(kb.theta(task), theta)  # revival changes no θ
    code = kb.reencode("other")
    assert code[1] != 0.0
    assert kb.nnz_counts_[1] == 1
    assert kb.revive_dead_columns() == 0


# ------------------------------------------------------------------------------------------------ state
def test_state_dict_round_trip_is_exact():
    kb = filled_kb(seed=14, psi_init="random")
    state = kb.state_dict()
    restored = KnowledgeBase().load_state_dict(state)
    assert restored.get_params() == kb.get_params()
    assert restored.tasks == kb.tasks and restored.groups == kb.groups
    for task in kb.tasks:
        np.testing.assert_array_equal(restored.theta(task), kb.theta(task))
    assert restored.objective() == kb.objective()
    # the generator state travels too: both continue identically (a new random Ψ, revived columns)
    rng = np.random.default_rng(14)
    alpha, gamma = rng.standard_normal(5), random_spd(rng, 5)
    for model in (kb, restored):
        model.observe_task("next", "fresh", alpha, gamma)
        model.update_basis("fresh")
        model.reencode("next")
    assert_states_equal(kb.state_dict(), restored.state_dict())
    # the state is a copy
    state["L"][:] = 0.0
    assert np.any(kb.L_ != 0.0)


def test_empty_state_round_trip():
    restored = KnowledgeBase().load_state_dict(KnowledgeBase(n_components=5, seed=3).state_dict())
    assert restored.n_components == 5 and restored.seed == 3 and restored.tasks == []


def test_inconsistent_state_raises_and_keeps_the_target_unchanged():
    source = filled_kb(seed=15)
    target = filled_kb(seed=16)
    reference = target.state_dict()

    def tampered(edit):
        state = source.state_dict()
        edit(state)
        return state

    bad_states = [
        tampered(lambda s: s["statistics"]["mid"]["A"].__iadd__(1.0)),
        tampered(lambda s: s["alphas"].__setitem__("t0", np.zeros(3))),
        tampered(lambda s: s["task_groups"].__setitem__("t0", "nowhere")),
        tampered(lambda s: s["codes"].pop("t1")),
        tampered(lambda s: s["psi"]["mid"].__setitem__((0, 0), np.nan)),
        tampered(lambda s: s.__setitem__("L", s["L"][:, :2])),
        tampered(lambda s: s["nnz_counts"].__iadd__(1)),
        tampered(lambda s: s.__setitem__("surplus", 1)),
        tampered(lambda s: s.pop("rng_state")),
    ]
    for state in bad_states:
        with pytest.raises(ValueError):
            target.load_state_dict(state)
        assert_states_equal(reference, target.state_dict())
    # strict=False rebuilds the statistics from the tasks instead of refusing them
    state = tampered(lambda s: s["statistics"]["mid"]["A"].__iadd__(1.0))
    relaxed = KnowledgeBase().load_state_dict(state, strict=False)
    assert relaxed.objective() == pytest.approx(source.objective(), rel=1e-10)


def test_a_state_with_a_negative_hessian_is_refused_even_with_matching_statistics():
    """Issue 21: a file's Γ_t of −1000·I loaded (and trained) once its statistics were rebuilt to match it."""
    source = filled_kb(seed=19)
    state = source.state_dict()
    dim = state["hessians"]["t0"].shape[0]
    state["hessians"]["t0"] = -1000.0 * np.eye(dim)
    target = filled_kb(seed=20)
    reference = target.state_dict()
    for strict in (True, False):  # strict=False rebuilds the statistics from the tasks: they then match Γ_t
        with pytest.raises(ValueError, match=r"hessians\['t0'\] is not positive semi-definite"):
            target.load_state_dict(state, strict=strict)
        assert_states_equal(reference, target.state_dict())


def test_copy_is_deep():
    kb = filled_kb(seed=17)
    snapshot = kb.copy()
    reference = snapshot.state_dict()
    kb.update_basis("mid")
    kb.reencode("t0")
    assert_states_equal(reference, snapshot.state_dict())


# ------------------------------------------------------------------------------------------------ bad inputs
@pytest.mark.parametrize(
    "task, group, alpha, hessian, message",
    [
        ("t0", "mid", np.ones(3), np.eye(3), "shape"),
        ("t0", "mid", np.ones((2, 2)), np.eye(4), "vector"),
        ("t0", "mid", np.ones(4), np.eye(3), "shape"),
        ("t0", "mid", np.array([1.0, np.nan, 0.0, 0.0]), np.eye(4), "NaN"),
        ("t0", "mid", np.ones(4), np.diag([1.0, np.inf, 1.0, 1.0]), "NaN"),
        ("t0", "mid", np.ones(4), np.diag([1.0, -1.0, 1.0, 1.0]), "positive semi-definite"),
        ("t0", "mid", np.ones(4), np.triu(np.ones((4, 4))), "symmetric"),
        ("t0", "small", np.ones(2), np.eye(2), "cannot change group"),  # t0 belongs to "small"
        ("brand-new", "fresh", np.ones(3), -np.eye(3), "positive semi-definite"),  # would add a group
    ],
)
def test_bad_inputs_raise_and_leave_the_state_unchanged(task, group, alpha, hessian, message):
    kb = filled_kb(seed=18)
    if task == "t0" and group == "small":
        task = "t1"  # t1 is in "mid" (task i is in group i mod 3)
    state = kb.state_dict()
    with pytest.raises(ValueError, match=message):
        kb.observe_task(task, group, alpha, hessian)
    assert_states_equal(state, kb.state_dict())
    assert not kb.has_group("fresh")


def test_other_bad_calls_raise():
    kb = filled_kb(seed=19)
    state = kb.state_dict()
    with pytest.raises(ValueError, match="unknown group"):
        kb.update_basis("nowhere")
    with pytest.raises(ValueError, match="unknown task"):
        kb.reencode("nobody")
    with pytest.raises(ValueError, match="already exists"):
        kb.add_group("mid", 4)
    with pytest.raises(ValueError, match="cannot change"):
        kb.set_params(n_components=7)
    with pytest.raises(ValueError, match="update_rule"):
        kb.set_params(update_rule="newton")
    assert kb.update_rule == "exact"
    assert_states_equal(state, kb.state_dict())
    with pytest.raises(ValueError, match="psi_init"):
        KnowledgeBase(psi_init="zeros").add_group("g", 2)
    empty = KnowledgeBase()
    with pytest.raises(ValueError, match="NaN"):
        empty.observe_task("t", "g", np.array([np.nan, 1.0]), np.eye(2))
    assert empty.groups == [] and empty.state_dict().keys() == {"version", "params"}


def test_benchmark_command_runs(capsys):

    rows = kb_benchmark.run(task_counts=(6, 12), n_rounds=3, n_memory_rounds=6)
    assert [(r["update_rule"], r["n_tasks"]) for r in rows] == [
        ("exact", 6),
        ("exact", 12),
        ("gradient", 6),
        ("gradient", 12),
    ]
    assert all(r["median_ms"] > 0 and r["peak_kib"] > 0 for r in rows)
    assert kb_benchmark.main(["--tasks", "6", "12", "--rounds", "2", "--rules", "exact"]) == 0
    assert "ratio" in capsys.readouterr().out
