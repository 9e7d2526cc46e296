"""Task descriptors: the coupled dictionary (TaDeLL), zero-shot codes, the stream's and the knowledge base's checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import same

from sb3_xdomain import CrossDomainPGELLA, MultiDomainTaskStream, make_suite_stream
from sb3_xdomain.envs import PARAMETER_RANGES, make_paper_suite, task_descriptor
from sb3_xdomain.envs.helicopter import CH47_INPUT_MATRIX, CH47_STATE_MATRIX
from sb3_xdomain.envs.tasks import HELICOPTER_COEFFICIENT_BAND
from sb3_xdomain.knowledge import KnowledgeBase
from sb3_xdomain.knowledge.descriptors import RIDGE_GRID, DescriptorDictionary, descriptor_regression, fit_dictionary
from sb3_xdomain.knowledge.statistics import sqrt_factor


def descriptor_linear_family(seed: int, n_tasks: int, d_g: int = 6, m: int = 3):
    """Tasks whose best parameters are an affine function of their descriptors, α = a0 + W φ."""
    rng = np.random.default_rng(seed)
    weights, offset = rng.standard_normal((d_g, m)), rng.standard_normal(d_g)
    descriptors = rng.uniform(-1.0, 1.0, (n_tasks, m))
    return descriptors, descriptors @ weights.T + offset, (weights, offset)


def learned_base(descriptors, alphas, descriptor_mode="zero_shot", rounds=3, k=4):
    kb = KnowledgeBase(n_components=k, latent_dim=6, code_prior="group_mean", descriptor_mode=descriptor_mode, seed=0)
    hessian = 5.0 * np.eye(alphas.shape[1])
    for i, (phi, alpha) in enumerate(zip(descriptors, alphas, strict=True)):
        kb.observe_task(f"t{i}", "g", alpha, hessian, phi)
        for _ in range(rounds):
            kb.update_basis("g")
            for task in kb.tasks:
                kb.reencode(task)
    return kb


@pytest.mark.parametrize("seed", range(3))
def test_descriptor_linear_family_gets_the_right_zero_shot_policy(seed):
    descriptors, alphas, (weights, offset) = descriptor_linear_family(seed, 12)
    kb = learned_base(descriptors, alphas)
    coupled = learned_base(descriptors, alphas, descriptor_mode="coupled")
    without = learned_base(descriptors, alphas, descriptor_mode="off")
    new = np.random.default_rng(100 + seed).uniform(-1.0, 1.0, (10, 3))
    targets = new @ weights.T + offset
    errors = [np.linalg.norm(kb.prior_theta("g", phi) - t) / np.linalg.norm(t) for phi, t in zip(new, targets,
                                                                                              strict=True)]
    mean_errors = [np.linalg.norm(kb.prior_theta("g") - t) / np.linalg.norm(t) for t in targets]
    coupled_errors = [np.linalg.norm(coupled.prior_theta("g", phi) - t) / np.linalg.norm(t)
                      for phi, t in zip(new, targets, strict=True)]
    # The code route, E[s | φ] through the basis (what "coupled" fits D_g with), finds the family too.
    dictionary = kb.descriptor_dictionary("g")
    basis_errors = [np.linalg.norm(kb.basis("g") @ dictionary.zero_shot_code(phi) - t) / np.linalg.norm(t)
                    for phi, t in zip(new, targets, strict=True)]
    # Beyond the most unusual known task a prediction is shrunk back onto their spread (within_spread) and, for the
    # α regression (both modes' start), onto their reach along itself (within_reach): a few per cent of the target
    # off there (the box's corners lie outside the known tasks' hull), still far closer than the mean.
    assert np.median(basis_errors) < 0.01
    assert max(np.median(errors), np.median(coupled_errors)) < 0.05
    assert np.median(mean_errors) > 0.3
    assert all(e < m for e, m in zip(errors, mean_errors, strict=True))  # on the segment from the mean to the target
    # Between the known tasks (convex combinations of their descriptors) neither shrinks: the start is the target.
    mixing = np.random.default_rng(200 + seed).dirichlet(np.ones(3), size=10)
    inside = np.array([w @ descriptors[i:i + 3] for i, w in enumerate(mixing)])
    inside_errors = [np.linalg.norm(kb.prior_theta("g", phi) - t) / np.linalg.norm(t)
                     for phi, t in zip(inside, inside @ weights.T + offset, strict=True)]
    assert max(inside_errors) < 0.01
    # descriptor_mode="off" stores descriptors but never uses them: the prior is the group's mean, as before.
    for phi in new[:3]:
        np.testing.assert_array_equal(without.prior_theta("g", phi), without.prior_theta("g"))
    # and the policies still fit their α (the coupling costs the policy fit little)
    smallest = np.linalg.norm(alphas, axis=1).min()
    assert max(np.linalg.norm(kb.theta(t) - kb.alphas_[t]) for t in kb.tasks) < 0.05 * smallest


def test_descriptor_zero_shot_needs_three_described_tasks():
    descriptors, alphas, _ = descriptor_linear_family(0, 4)
    kb = KnowledgeBase(n_components=2, descriptor_mode="zero_shot", code_prior="group_mean", seed=0)
    kb.observe_task("a", "g", alphas[0], np.eye(6), descriptors[0])
    kb.observe_task("b", "g", alphas[1], np.eye(6), descriptors[1])
    np.testing.assert_array_equal(kb.prior_theta("g", descriptors[3]), kb.prior_theta("g"))
    assert kb.descriptor_dictionary("g") is None
    kb.observe_task("c", "g", alphas[2], np.eye(6))  # a task without a descriptor does not count
    assert kb.descriptor_dictionary("g") is None
    kb.observe_task("c", "g", alphas[2], np.eye(6), descriptors[2])
    assert kb.descriptor_dictionary("g") is not None


def zero_shot_spread(kb, rng, m, through_basis=False):
    """Mean distance of zero-shot starts from the group's mean, in units of the tasks' own distance from it (the
    knowledge base's start, or with ``through_basis`` the code route B_g E[s | φ] alone)."""
    mean = kb.prior_theta("g")
    spread = np.mean([np.linalg.norm(kb.theta(t) - mean) for t in kb.tasks])
    dictionary = kb.descriptor_dictionary("g")

    def start(phi):
        return kb.basis("g") @ dictionary.zero_shot_code(phi) if through_basis else kb.prior_theta("g", phi)

    return np.mean([np.linalg.norm(start(phi) - mean) for phi in rng.uniform(-1, 1, (10, m))]) / spread


def test_uninformative_descriptors_give_the_group_mean_and_coupling_invents_a_relation():
    # Descriptors drawn independently of the tasks. Zero-shot: leave-one-out picks a large ridge and a new task
    # starts near the group's mean. Coupled (TaDeLL's encoding): the codes are pulled towards the descriptors, the
    # next D fits the pull, and through the basis the descriptors then seem to predict the policies: those starts
    # scatter as widely as the tasks themselves (why "zero_shot" is what the held-out experiment uses;
    # docs/prior.md). The start the knowledge base gives regresses the α_t themselves, not the codes, and does not
    # see the pull.
    spreads = {"zero_shot": [], "coupled": [], "coupled, through the basis": []}
    for seed in range(4):
        rng = np.random.default_rng(seed)
        alphas, descriptors = rng.standard_normal((12, 6)), rng.uniform(-1.0, 1.0, (12, 8))
        zero_shot = learned_base(descriptors, alphas, "zero_shot", rounds=1)
        coupled = learned_base(descriptors, alphas, "coupled", rounds=1)
        spreads["zero_shot"].append(zero_shot_spread(zero_shot, rng, 8))
        spreads["coupled"].append(zero_shot_spread(coupled, rng, 8))
        spreads["coupled, through the basis"].append(zero_shot_spread(coupled, rng, 8, through_basis=True))
        prediction = descriptor_regression(alphas, descriptors, rng.uniform(-1, 1, 8))
        assert np.linalg.norm(prediction - alphas.mean(0)) < 0.5 * np.mean(np.linalg.norm(alphas - alphas.mean(0),
                                                                                             axis=1))
    means = {key: np.mean(values) for key, values in spreads.items()}
    assert means["zero_shot"] < 0.25 < 0.5 < means["coupled, through the basis"]
    assert means["coupled"] < 0.5 * means["coupled, through the basis"]


def coupled_objective(s, alpha, hessian, basis, rows, centre, mu1):
    residual = sqrt_factor(hessian).T @ (alpha - basis @ s)
    descriptor_residual = rows[1] - rows[0] @ s
    return float(residual @ residual + descriptor_residual @ descriptor_residual + mu1 * np.abs(s - centre).sum())


@pytest.mark.parametrize("seed", range(4))
def test_coupled_encoding_is_optimal_by_finite_differences(seed):
    # argmin_s ||α − B s||²_Γ + w ||φ̃ − D (s − s̄)||² + μ1 ||s − c||₁: no coordinate move of ±ε lowers it, and the
    # finite-difference gradient of the smooth part meets the ℓ1 subgradient condition (KKT).
    rng = np.random.default_rng(seed)
    d_g, k, m, mu1 = 6, 4, 3, 2.0
    kb = KnowledgeBase(n_components=k, mu1=mu1, lasso_tol=1e-12)
    factor = rng.standard_normal((d_g, d_g))
    hessian = factor @ factor.T / d_g + 0.2 * np.eye(d_g)
    alpha, basis, centre = rng.standard_normal(d_g), rng.standard_normal((d_g, k)), rng.standard_normal(k)
    dictionary = DescriptorDictionary(basis=rng.standard_normal((m, k)), code_map=rng.standard_normal((k, m)),
                                      code_mean=rng.standard_normal(k), mean=rng.standard_normal(m),
                                      scale=rng.uniform(0.5, 2.0, m), weight=3.0)
    rows = dictionary.lasso_rows(rng.standard_normal(m))
    code = kb.encode(alpha, hessian, basis, centre, rows)
    value = coupled_objective(code, alpha, hessian, basis, rows, centre, mu1)
    eps = 1e-5
    for i in range(k):
        for sign in (1.0, -1.0):
            moved = code.copy()
            moved[i] += sign * eps
            assert coupled_objective(moved, alpha, hessian, basis, rows, centre, mu1) >= value - 1e-9

        def smooth(x, i=i):
            moved = code.copy()
            moved[i] = x
            return coupled_objective(moved, alpha, hessian, basis, rows, centre, 0.0)

        gradient = (smooth(code[i] + eps) - smooth(code[i] - eps)) / (2 * eps)
        if abs(code[i] - centre[i]) > 1e-8:
            assert gradient == pytest.approx(-mu1 * np.sign(code[i] - centre[i]), abs=1e-4)
        else:
            assert abs(gradient) <= mu1 + 1e-4
    # without the descriptor's rows the code is another one (the rows do enter the encoding)
    assert not np.allclose(kb.encode(alpha, hessian, basis, centre), code)


def test_dictionary_is_the_ridge_minimiser_by_finite_differences():
    rng = np.random.default_rng(3)
    codes, descriptors = rng.standard_normal((9, 3)), rng.standard_normal((9, 4))
    codes[:, 0] += descriptors[:, 1]  # something to find
    dictionary = fit_dictionary(codes, descriptors, weight=1.0)
    standardised = (descriptors - dictionary.mean) / dictionary.scale
    centred = codes - dictionary.code_mean
    penalty = dictionary.ridges[0]
    assert penalty < max(RIDGE_GRID) * 9

    def objective(basis):
        return float(np.sum((standardised - centred @ basis.T) ** 2) + penalty * np.sum(basis**2))

    eps = 1e-6
    for index in np.ndindex(dictionary.basis.shape):
        step = np.zeros_like(dictionary.basis)
        step[index] = eps
        gradient = (objective(dictionary.basis + step) - objective(dictionary.basis - step)) / (2 * eps)
        assert abs(gradient) < 1e-5
    np.testing.assert_allclose(dictionary.scale, descriptors.std(axis=0))


def test_descriptor_regression_recovers_an_affine_map():
    descriptors, alphas, (weights, offset) = descriptor_linear_family(5, 10)
    new = np.array([0.3, -0.2, 0.5])
    np.testing.assert_allclose(descriptor_regression(alphas, descriptors, new), weights @ new + offset, rtol=1e-2,
                               atol=1e-2)
    np.testing.assert_array_equal(descriptor_regression(alphas[:1], descriptors[:1], new), alphas[0])


def test_bad_descriptors_raise_and_change_nothing():
    descriptors, alphas, _ = descriptor_linear_family(1, 3)
    kb = learned_base(descriptors, alphas, rounds=1)
    before = kb.state_dict()
    for bad, message in (([np.nan, 0.0, 1.0], "NaN"), ([1.0, 2.0], "entries"), ([[1.0]], "vector"),
                         ("abc", "numbers")):
        with pytest.raises(ValueError, match=message):
            kb.observe_task("t0", "g", alphas[0] + 0.1, 5.0 * np.eye(6), bad)
    assert same(kb.state_dict(), before)
    with pytest.raises(ValueError, match="entries"):
        kb.prior_theta("g", [1.0, 2.0])
    with pytest.raises(ValueError, match="descriptor_weight"):
        KnowledgeBase(descriptor_weight=-1.0).set_params()
    with pytest.raises(ValueError, match="descriptor_mode"):
        KnowledgeBase(descriptor_mode="on").set_params()


def test_descriptors_survive_state_dict_and_corrupt_ones_are_refused():
    descriptors, alphas, _ = descriptor_linear_family(2, 5)
    kb = learned_base(descriptors, alphas, rounds=1)
    state = kb.state_dict()
    restored = KnowledgeBase().load_state_dict(state)
    phi = np.array([0.1, 0.2, -0.3])
    np.testing.assert_array_equal(restored.prior_theta("g", phi), kb.prior_theta("g", phi))
    corrupt = dict(state, descriptors={**state["descriptors"], "t0": np.array([np.inf, 0.0, 0.0])})
    with pytest.raises(ValueError, match="finite"):
        restored.load_state_dict(corrupt)
    np.testing.assert_array_equal(restored.prior_theta("g", phi), kb.prior_theta("g", phi))
    uneven = dict(state, descriptors={**state["descriptors"], "t0": np.zeros(2)})
    with pytest.raises(ValueError, match="differ in length"):
        restored.load_state_dict(uneven)
    # a state written before descriptors existed loads without them
    older = {key: value for key, value in state.items() if key != "descriptors"}
    older["params"] = {key: value for key, value in state["params"].items()
                       if key not in ("descriptor_mode", "descriptor_weight")}
    assert KnowledgeBase().load_state_dict(older).descriptors_ == {}


def test_suite_descriptors_map_parameter_ranges_to_unit_interval():
    for domain, ranges in PARAMETER_RANGES.items():
        if not ranges:
            continue
        low = task_descriptor(domain, {name: bounds[0] for name, bounds in ranges.items()})
        high = task_descriptor(domain, {name: bounds[1] for name, bounds in ranges.items()})
        np.testing.assert_allclose(low, -1.0)
        np.testing.assert_allclose(high, 1.0)
    np.testing.assert_allclose(task_descriptor("HC", {}), 0.0)
    scaled = np.array(CH47_STATE_MATRIX) * HELICOPTER_COEFFICIENT_BAND[1]
    hc = task_descriptor("HC", {"state_matrix": scaled.tolist(), "input_matrix": CH47_INPUT_MATRIX})
    assert hc.size == 17 and np.count_nonzero(np.isclose(hc, 1.0)) == 11 and np.count_nonzero(hc == 0.0) == 6
    for spec in make_paper_suite(seed=4, tasks_per_domain=2):
        assert np.all(np.abs(spec.descriptor) <= 1.0 + 1e-12)


def test_stream_carries_descriptors_and_checks_them():
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=1, domains=("SM", "CP"))
    spec = make_paper_suite(seed=0, tasks_per_domain=1, domains=("SM",))[0]
    np.testing.assert_array_equal(stream.task("SM-0").descriptor, spec.descriptor)
    task = stream.add_task(("xdomain/SimpleMass-v0", {"mass": 4.0}), group="SM", name="own", descriptor=[0, 1, 2])
    assert task.descriptor.tolist() == [0.0, 1.0, 2.0] and not task.descriptor.flags.writeable
    n_tasks = stream.n_tasks
    with pytest.raises(ValueError, match="length 2"):
        stream.add_task("xdomain/SimpleMass-v0", group="SM", name="short", descriptor=[0.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        stream.add_task("xdomain/SimpleMass-v0", group="SM", name="nan", descriptor=[0.0, math.nan, 1.0])
    assert stream.n_tasks == n_tasks
    assert MultiDomainTaskStream(["xdomain/SimpleMass-v0"]).tasks[0].descriptor is None


def test_model_with_descriptors_learns_saves_and_loads(tmp_path):
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=3, domains=("SM",))
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=10, seed=0, new_task_start="prior",
                              knowledge_base_kwargs={"descriptor_mode": "zero_shot", "n_components": 2})
    model.learn(total_timesteps=12 * 10 * 50)
    assert len(model.knowledge.tasks) == 3
    new = make_suite_stream(suite_seed=0, tasks_per_domain=5, domains=("SM",)).task("SM-4")
    start = model.start_weights(new)
    assert not np.allclose(start, model.knowledge.prior_theta("SM"))
    model.save(tmp_path / "model")
    loaded = CrossDomainPGELLA.load(tmp_path / "model", env=stream)
    np.testing.assert_array_equal(loaded.start_weights(new), start)


def test_a_prediction_beyond_the_known_tasks_is_shrunk_onto_their_spread():
    from sb3_xdomain.knowledge.descriptors import within_spread

    rng = np.random.default_rng(2)
    known = rng.standard_normal((10, 3)) * np.array([1.0, 0.5, 0.1])
    known -= known.mean(axis=0)
    inverse = np.linalg.pinv(known.T @ known / 10)
    radius = max(row @ inverse @ row for row in known)
    inside = 0.5 * known[0]
    np.testing.assert_array_equal(within_spread(inside, known), inside)
    far = 10.0 * known[1]
    shrunk = within_spread(far, known)
    assert shrunk @ inverse @ shrunk == pytest.approx(radius)
    np.testing.assert_allclose(shrunk / np.linalg.norm(shrunk), far / np.linalg.norm(far))


def test_a_prediction_goes_no_farther_along_itself_than_the_farthest_known_task():
    from sb3_xdomain.knowledge.descriptors import within_reach

    # Gains spread far on one side of their mean (one stiff task): the ellipsoid would let a prediction go as far
    # on the other side; the reach stops it at the farthest known task in its direction.
    known = np.array([[1.0, 0.0], [1.2, 0.1], [0.9, -0.1], [5.0, 0.0]])
    known -= known.mean(axis=0)
    inside = 0.5 * known[3]
    np.testing.assert_array_equal(within_reach(inside, known), inside)
    below = -3.0 * np.array([1.0, 0.0])
    shortened = within_reach(below, known)
    np.testing.assert_allclose(shortened, np.array([known[:, 0].min(), 0.0]))
    assert within_reach(np.array([0.0, 0.0]), known).tolist() == [0.0, 0.0]
    # A direction no known task moves in: the mean.
    flat = np.array([[1.0, 0.0], [-1.0, 0.0]])
    np.testing.assert_array_equal(within_reach(np.array([0.0, 2.0]), flat), np.zeros(2))


def _random_metrics(rng: np.random.Generator, n: int, d: int, flat: float = 1.0) -> np.ndarray:
    """``n`` positive definite ``(d, d)`` metrics, each with one direction ``flat`` times as stiff as the others."""
    metrics = []
    for _ in range(n):
        rotation, _ = np.linalg.qr(rng.standard_normal((d, d)))
        metrics.append(rotation @ np.diag([flat] + [1.0] * (d - 1)) @ rotation.T)
    return np.array(metrics)


@pytest.mark.parametrize("shape", [(10, 5, 3), (4, 3, 6)])
def test_metric_regression_is_the_leave_one_out_minimiser_of_the_weighted_losses(shape):
    from sb3_xdomain.knowledge.descriptors import metric_regression

    n, d, m = shape
    rng = np.random.default_rng(n)
    standardised, alphas = rng.standard_normal((n, m)), rng.standard_normal((n, d))
    hessians = _random_metrics(rng, n, d, flat=0.05) * rng.uniform(0.1, 10.0, (n, 1, 1))
    metrics = np.array([d * h / np.trace(h) for h in hessians])
    features = np.hstack([np.ones((n, 1)), standardised])
    penalty = np.kron(np.eye(d), np.diag([0.0] + [1.0] * m))

    def fit(rows, ridge):  # the weighted normal equations written out, one Kronecker block per task
        normal = sum(np.kron(metrics[i], np.outer(features[i], features[i])) for i in rows)
        moment = sum(np.kron(metrics[i] @ alphas[i], features[i]) for i in rows)
        return np.linalg.solve(normal + ridge * penalty, moment).reshape(d, m + 1)

    def loo_misses(ridge):
        return np.array([alphas[i] - fit([j for j in range(n) if j != i], ridge) @ features[i] for i in range(n)])

    def loo_error(ridge):
        return sum(miss @ metric @ miss for miss, metric in zip(loo_misses(ridge), metrics, strict=True))

    coefficients, ridge, misses = metric_regression(standardised, alphas, hessians)
    grid = np.array(RIDGE_GRID) * n
    assert ridge == pytest.approx(grid[np.argmin([loo_error(r) for r in grid])])
    np.testing.assert_allclose(coefficients, fit(range(n), ridge), atol=1e-9)
    np.testing.assert_allclose(misses, loo_misses(ridge), atol=1e-9)


def test_the_metric_regression_ignores_what_a_task_return_does_not_pin_down():
    """Each task's α_t is its affine target plus a large error along the one direction its return hardly depends on
    (Γ_t small there, a different direction for each task): weighed by Γ_t the regression triangulates the map from
    the directions that are pinned down, the plain one fits the errors."""
    rng = np.random.default_rng(0)
    d, m, n = 4, 2, 12
    weights, offset = rng.standard_normal((d, m)), rng.standard_normal(d)
    descriptors = rng.uniform(-1.0, 1.0, (n, m))
    hessians = _random_metrics(rng, n, d, flat=1e-3)
    flat = np.array([np.linalg.eigh(h)[1][:, 0] for h in hessians])
    alphas = descriptors @ weights.T + offset + 3.0 * rng.standard_normal((n, 1)) * flat
    misses = {"plain": [], "metric": []}
    for new in rng.uniform(-0.8, 0.8, (20, m)):
        target = weights @ new + offset
        misses["plain"].append(np.linalg.norm(descriptor_regression(alphas, descriptors, new) - target))
        misses["metric"].append(np.linalg.norm(descriptor_regression(alphas, descriptors, new, hessians) - target))
    assert np.mean(misses["metric"]) < 0.2 * np.mean(misses["plain"])
    assert np.max(misses["metric"]) < 0.1 * np.linalg.norm(offset)
