"""Property-based tests (hypothesis) of the knowledge base and of the algorithm's round (issue 11).

Random α_t, Γ_t at every scale (well-scaled, ill-conditioned, singular, rank one, zero, indefinite, 1e±150, 1e±300,
NaN), random settings and random failures injected inside the calls. The invariants:

(a) the state never holds a non-finite value (L, Ψ_g, the codes, α, Γ, the statistics, every θ_t);
(b) a call either succeeds, or raises a ``ValueError`` raised by the package itself with a message (no
    ``LinAlgError``, ``OverflowError``, ``FloatingPointError`` or scikit-learn error leaks), or lets an injected
    failure through, and then leaves ``state_dict()`` exactly as it was (the generator state included);
(c) ``state_dict`` → ``load_state_dict`` gives the same state and bit-identical θ_t, and both continue alike.

The default suite runs a few hundred examples; ``pytest -m slow tests/test_properties.py`` runs ≥ 10,000 and
reports the counts.
"""

from __future__ import annotations

import collections
import contextlib
import io
import math
import pathlib
import traceback
import warnings
from collections.abc import Callable, Iterator
from typing import Any
from unittest import mock

import numpy as np
import pytest
from conftest import model_state, same
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import sb3_xdomain
from sb3_xdomain import PG, PGELLA, CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.knowledge import KnowledgeBase, LifelongKnowledge, encoding, statistics, update_rules
from sb3_xdomain.knowledge import knowledge_base as kb_module
from sb3_xdomain.knowledge.lifelong import to_numpy_state, to_torch_state
from sb3_xdomain.learners.base import PolicyGradientResult

PACKAGE = pathlib.Path(sb3_xdomain.__file__).resolve().parent
GROUP_DIMS = {"a": 2, "b": 3}


class InjectedFailure(RuntimeError):
    """A failure injected into a step (it must come out as it is, and change nothing)."""


class InjectedInterrupt(BaseException):
    """An injected failure that is no ``Exception`` (as KeyboardInterrupt): the rollbacks catch BaseException."""


# ---------------------------------------------------------------------------------------------------- helpers
def raised_by_package(error: BaseException) -> bool:
    """Whether the innermost frame that raised ``error`` is the package's own code (not a library's)."""
    frames = traceback.extract_tb(error.__traceback__)
    return bool(frames) and pathlib.Path(frames[-1].filename).resolve().is_relative_to(PACKAGE)


def finite_state(kb: KnowledgeBase) -> bool:
    """Invariant (a): every learned number of ``kb`` is finite, every θ_t too."""
    if not kb.is_initialised:
        return True
    arrays = [kb.L_, kb.code_sum_, *kb.psi_.values(), *kb.codes_.values(), *kb.alphas_.values(),
              *kb.hessians_.values()]
    for stats in kb.statistics_.values():
        arrays += [stats.A, stats.b, np.array([stats.c, stats.l1]), stats.s, getattr(stats, "bound", 0.0)]
    with np.errstate(over="ignore", invalid="ignore"):
        arrays += [kb.theta(task) for task in kb.tasks]
    return all(bool(np.all(np.isfinite(array))) for array in arrays)


class Tally:
    """Counts of what the fuzz saw; ``strict`` raises at the first violation (so hypothesis shrinks it)."""

    def __init__(self, strict: bool) -> None:
        self.strict = strict
        self.counts: collections.Counter[str] = collections.Counter()
        self.examples: dict[str, str] = {}

    def violation(self, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        self.examples.setdefault(kind, detail)
        if self.strict:
            raise AssertionError(f"{kind}: {detail}")

    def report(self) -> str:
        counts = {kind: 0 for kind in VIOLATIONS} | dict(self.counts)
        return ", ".join(f"{key}={value}" for key, value in sorted(counts.items()))


VIOLATIONS = ("non-finite state", "raw error", "changed after error", "round trip differs")


# ---------------------------------------------------------------------------------------------------- inputs
#: Decimal exponents of the scale of α and Γ: mostly well-scaled (so that later calls meet a filled knowledge base),
#: else huge or tiny (1e±150, 1e±300), near the supported bound (1e100) or anywhere in between.
SCALES = [0.0] * 8 + [-150.0, 150.0, -300.0, 300.0, 100.0, -100.0, 60.0, -60.0]


@st.composite
def exponents(draw: Callable) -> float:
    return draw(st.sampled_from(SCALES) | st.floats(-160.0, 160.0))


@st.composite
def hessians(draw: Callable, dim: int) -> np.ndarray:
    kind = draw(st.sampled_from(["well"] * 4 + ["ill", "ill", "singular", "rank1", "zero", "indefinite", "asymmetric",
                                                 "nan", "huge-eigs"]))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    q, _ = np.linalg.qr(rng.standard_normal((dim, dim)))
    eig = rng.uniform(0.2, 2.0, dim)
    if kind == "ill":
        eig = 10.0 ** rng.uniform(-16.0, 0.0, dim)
    elif kind == "singular":
        eig[: max(1, dim - 1)] = 0.0
    elif kind == "rank1":
        eig = np.zeros(dim)
        eig[0] = 1.0
    elif kind == "zero":
        eig = np.zeros(dim)
    elif kind == "indefinite":
        eig[0] = -1.0
    elif kind == "huge-eigs":
        eig = 10.0 ** rng.uniform(-300.0, 300.0, dim)
    with np.errstate(over="ignore", invalid="ignore"):
        hessian = (q * eig) @ q.T
        hessian = 0.5 * (hessian + hessian.T) * 10.0 ** draw(exponents())
    if kind == "asymmetric":
        hessian = hessian + np.triu(np.ones((dim, dim)), 1)
    if kind == "nan":
        hessian = hessian.copy()
        hessian[0, 0] = np.nan
    return hessian


@st.composite
def alphas(draw: Callable, dim: int) -> np.ndarray:
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    kind = draw(st.sampled_from(["normal", "normal", "normal", "zero", "one-huge", "inf"]))
    alpha = rng.standard_normal(dim) * 10.0 ** draw(exponents())
    if kind == "zero":
        alpha[:] = 0.0
    elif kind == "one-huge":
        alpha[0] = 1e200
    elif kind == "inf":
        alpha[-1] = np.inf
    return alpha


kb_params = st.fixed_dictionaries({
    "n_components": st.integers(1, 3),
    "latent_dim": st.integers(1, 3),
    "update_rule": st.sampled_from(["exact", "gradient"]),
    "psi_init": st.sampled_from(["fit", "identity", "random"]),
    "code_prior": st.sampled_from(["zero", "group_mean"]),
    "damping": st.sampled_from([0.1, 0.0, 1e-8]),
    "mu1": st.sampled_from([math.exp(-5), 0.0, 1.0, 1e-12]),
    "mu2": st.sampled_from([math.exp(-5), 0.0]),
    "mu3": st.sampled_from([math.exp(-5), 0.0]),
    "learning_rate_L": st.sampled_from([None, None, 1e-3, 10.0]),
    "n_gradient_steps": st.integers(1, 2),
    "auto_revive": st.booleans(),
    "fixed_projection": st.booleans(),
    "seed": st.integers(0, 1000),
})

#: Where a failure can be injected inside the knowledge base's calls (owner, attribute).
INJECTION_POINTS = [
    (kb_module, "lasso_code"), (kb_module, "fit_projection"), (kb_module, "revive_columns"),
    (kb_module, "basis_steps"), (statistics.GroupStatistics, "add"), (encoding, "sqrt_factor"),
    (encoding.Lasso, "fit"), (update_rules.scipy.linalg, "solve"), (update_rules, "system_L"),
    (update_rules, "system_psi"),
]


@contextlib.contextmanager
def injected(inject: tuple[int, int, bool] | None) -> Iterator[None]:
    """``(point, after, interrupt)``: make ``INJECTION_POINTS[point]`` raise on its call ``after + 1`` in the block."""
    if inject is None:
        yield
        return
    (owner, name), after, interrupt = INJECTION_POINTS[inject[0]], inject[1], inject[2]
    original = getattr(owner, name)
    calls = [0]

    def failing(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        if calls[0] > after:
            raise (InjectedInterrupt if interrupt else InjectedFailure)(f"injected into {name}")
        return original(*args, **kwargs)

    with mock.patch.object(owner, name, failing):
        yield


injection = st.tuples(st.integers(0, len(INJECTION_POINTS) - 1), st.integers(0, 1), st.booleans())


@st.composite
def kb_cases(draw: Callable) -> tuple[dict[str, Any], list[tuple], list[Any], str]:
    """Settings, a sequence of calls (the last one replayed after a round trip), what to inject into each, and
    NumPy's floating-point error state."""
    params = draw(kb_params)
    if params["fixed_projection"]:
        params["latent_dim"] = None  # PG-ELLA: d = d_g, one group
    groups = ["a"] if params["fixed_projection"] else list(GROUP_DIMS)
    ops: list[tuple] = []
    for _ in range(draw(st.integers(2, 8))):
        kind = draw(st.sampled_from(["observe", "observe", "update", "reencode", "revive"]))
        group = draw(st.sampled_from(groups))
        if kind == "observe":
            dim = GROUP_DIMS[group]
            ops.append(("observe", f"t{draw(st.integers(0, 3))}-{group}", group, draw(alphas(dim)),
                        draw(hessians(dim))))
        elif kind == "update":
            ops.append(("update", group, draw(st.booleans()), draw(st.booleans())))
        else:
            ops.append((kind, draw(st.integers(0, 7))))
    injections = draw(st.lists(st.none() | injection, min_size=len(ops), max_size=len(ops)))
    # NumPy's error state: the default (warn), or np.seterr(over/invalid/divide="raise") as some users set it
    float_errors = draw(st.sampled_from(["warn", "warn", "warn", "raise"]))
    return params, ops, injections, float_errors


# ---------------------------------------------------------------------------------------------------- the fuzz
def run_operation(kb: KnowledgeBase, op: tuple) -> Any:
    kind = op[0]
    if kind == "observe":
        return kb.observe_task(op[1], op[2], op[3], op[4])
    if kind == "update":
        return kb.update_basis(op[1], update_L=op[2], update_psi=op[3])
    if kind == "reencode":
        tasks = kb.tasks
        return kb.reencode(tasks[op[1] % len(tasks)] if tasks else "nobody")
    return kb.revive_dead_columns()


def check_call(tally: Tally, kb: KnowledgeBase, op: tuple, inject: tuple | None) -> None:
    """One call under invariants (a) and (b)."""
    before = kb.state_dict()
    thetas = {task: kb.theta(task) for task in kb.tasks}
    tally.counts["calls"] += 1
    try:
        with injected(inject):
            run_operation(kb, op)
    except (InjectedFailure, InjectedInterrupt):
        tally.counts["injected failures"] += 1
    except ValueError as error:
        tally.counts["clear errors"] += 1
        if not raised_by_package(error) or not str(error):
            tally.violation("raw error", f"{op[0]}: {traceback.format_exc()[-1500:]}")
    except Exception:
        tally.violation("raw error", f"{op[0]}: {traceback.format_exc()[-1500:]}")
    else:
        tally.counts["successes"] += 1
        if op[0] == "revive" and any(not np.array_equal(theta, kb.theta(task)) for task, theta in thetas.items()):
            tally.violation("changed after error", "revive_dead_columns changed a θ_t (documented: it changes none)")
        if not finite_state(kb):
            tally.violation("non-finite state", f"after {op[0]}")
        return
    if not same(before, kb.state_dict()):
        tally.violation("changed after error", f"{op[0]} with injection {inject}")
    if not finite_state(kb):
        tally.violation("non-finite state", f"after a failed {op[0]}")


def outcome(kb: KnowledgeBase, op: tuple) -> str:
    try:
        run_operation(kb, op)
    except BaseException as error:
        return type(error).__name__
    return "ok"


def check_round_trip(tally: Tally, kb: KnowledgeBase, next_op: tuple) -> None:
    """Invariant (c): state_dict → load_state_dict (also through tensors) → the same state, θ_t, and next call."""
    state = kb.state_dict()
    try:
        loaded = KnowledgeBase().load_state_dict(state)
        via_tensors = KnowledgeBase().load_state_dict(to_numpy_state(to_torch_state(state)))
    except Exception:
        tally.violation("round trip differs", f"load_state_dict refused a state of the package: "
                                              f"{traceback.format_exc()[-800:]}")
        return
    for restored in (loaded, via_tensors):
        if not same(state, restored.state_dict()):
            tally.violation("round trip differs", "state_dict after load_state_dict")
        if any(not np.array_equal(kb.theta(task), restored.theta(task)) for task in kb.tasks):
            tally.violation("round trip differs", "a θ_t after load_state_dict")
    # the original and the loaded copy continue alike
    if outcome(kb, next_op) != outcome(loaded, next_op) or not same(kb.state_dict(), loaded.state_dict()):
        tally.violation("round trip differs", f"the loaded copy continues differently on {next_op[0]}")


def fuzz_knowledge_base(tally: Tally, case: tuple[dict[str, Any], list[tuple], list[Any], str]) -> None:
    params, ops, injections, float_errors = case
    tally.counts["cases"] += 1
    kb = KnowledgeBase(**params)
    with warnings.catch_warnings(), np.errstate(over=float_errors, invalid=float_errors, divide=float_errors):
        warnings.simplefilter("ignore")  # overflow warnings of the refused inputs
        check_call(tally, kb, ops[0], injections[0])
        # what a failed round of the algorithm goes back to: snapshot() now, restore() at the end
        snapshot, at_snapshot = kb.snapshot(), kb.state_dict()
        for op, inject in zip(ops[1:-1], injections[1:], strict=False):
            check_call(tally, kb, op, inject)
        check_round_trip(tally, kb, ops[-1])
        kb.restore(snapshot)
        if not same(at_snapshot, kb.state_dict()):
            tally.violation("changed after error", "restore(snapshot()) did not return to the snapshot's state")


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(case=kb_cases())
def test_knowledge_base_invariants(case):
    fuzz_knowledge_base(Tally(strict=True), case)


SLOW_TALLY = Tally(strict=False)


@settings(max_examples=10_000, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(case=kb_cases())
def _slow_fuzz(case):
    fuzz_knowledge_base(SLOW_TALLY, case)


@pytest.mark.slow
def test_knowledge_base_invariants_10000_cases(capsys):
    _slow_fuzz()
    counts = SLOW_TALLY.counts
    with capsys.disabled():
        print(f"\nknowledge-base fuzz: {SLOW_TALLY.report()}")
        for kind, detail in SLOW_TALLY.examples.items():
            print(f"first {kind}: {detail}")
    assert counts["cases"] >= 10_000
    assert all(counts[kind] == 0 for kind in VIOLATIONS), SLOW_TALLY.report()


# ---------------------------------------------------------------------------------------------------- LifelongKnowledge
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sharing=st.sampled_from(["cross_domain", "per_domain", "none"]), scales=st.lists(exponents(), min_size=1,
       max_size=5), seed=st.integers(0, 100))
def test_lifelong_knowledge_observe_is_atomic(sharing, scales, seed):
    """A refused observation (of a new group above all) leaves no group, no knowledge base and no task behind."""
    knowledge = LifelongKnowledge(sharing, {"n_components": 2}, seed=seed)
    rng = np.random.default_rng(seed)
    for i, exponent in enumerate(scales):
        group = "ab"[i % 2]
        shape = (1, 2) if group == "a" else (1, 3)
        dim = shape[0] * shape[1]
        factor = rng.standard_normal((dim, dim))
        result = PolicyGradientResult(alpha=rng.standard_normal(dim) * 10.0**exponent,
                                      hessian=(factor @ factor.T + np.eye(dim)) * 10.0**exponent,
                                      gradient=np.zeros(dim), mean_return=0.0)
        before = (knowledge.state_dict(), list(knowledge.bases))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                knowledge.observe(f"t{i}", group, shape, result)
        except ValueError as error:
            assert raised_by_package(error), traceback.format_exc()
            assert same(before[0], knowledge.state_dict()) and before[1] == list(knowledge.bases)
        for task in knowledge.tasks:
            assert np.all(np.isfinite(knowledge.theta(task)))


def test_lifelong_knowledge_refuses_bad_knowledge_base_kwargs():
    for kwargs, name in ((dict(mu1=-1), "mu1"), (dict(n_components=0), "n_components"),
                         (dict(update_rule="x"), "update_rule"), (dict(unknown=1), "unknown")):
        with pytest.raises(ValueError, match=name):
            LifelongKnowledge("cross_domain", kwargs)


# ---------------------------------------------------------------------------------------------------- the round
N_TRAJ, HORIZON = 4, 10
ROUND_STEPS = N_TRAJ * HORIZON


class RoundRecorder(BaseCallback):
    """Records the model at the start of each round (what a failed round must leave)."""

    def __init__(self) -> None:
        super().__init__()
        self.before: dict[str, Any] | None = None

    def _on_rollout_start(self) -> None:
        self.before = model_state(self.model)

    def _on_step(self) -> bool:
        return True


class FailingCallback(BaseCallback):
    """Raises in ``_on_step`` or ``_on_rollout_end`` of the round ``at``."""

    def __init__(self, where: str | None, at: int) -> None:
        super().__init__()
        self.where, self.at, self.rounds = where, at, 0

    def _on_rollout_start(self) -> None:
        self.rounds += 1

    def _on_step(self) -> bool:
        if self.where == "_on_step" and self.rounds == self.at:
            raise InjectedFailure("injected into _on_step")
        return True

    def _on_rollout_end(self) -> None:
        if self.where == "_on_rollout_end" and self.rounds == self.at:
            raise InjectedFailure("injected into _on_rollout_end")


def model_finite(model: Any) -> bool:
    bases_ok = all(finite_state(base) for base in model.knowledge.bases.values())
    return bases_ok and all(np.all(np.isfinite(model.knowledge.theta(task))) for task in model.tasks)


KNOWLEDGE_BASE_STEPS = ("update_basis", "reencode", "revive_dead_columns")
ROUND_STEPS_TO_BREAK = ["sample", "step", "observe", "update_basis", "reencode", "revive_dead_columns",
                        "_on_step", "_on_rollout_end", "scale"]


@contextlib.contextmanager
def broken_round(model: Any, where: str | None, at: int, exponent: float) -> Iterator[None]:
    """Make step ``where`` of the round ``at`` (1: the first of this learn) raise, or (``"scale"``) hand the
    knowledge α, Γ scaled by 10**exponent."""
    if where is None or where.startswith("_on_"):
        yield
        return
    rounds = [0]
    learner = model.base_learner
    original_sample, original_step = learner.sample, learner.step

    def counting_sample(*args: Any, **kwargs: Any) -> Any:
        rounds[0] += 1
        if where == "sample" and rounds[0] == at:
            raise InjectedFailure("injected into sample")
        return original_sample(*args, **kwargs)

    def step(*args: Any, **kwargs: Any) -> Any:
        result = original_step(*args, **kwargs)
        if where == "step" and rounds[0] == at:
            raise InjectedFailure("injected into step")
        if where == "scale" and rounds[0] == at:
            scale = 10.0**exponent
            return PolicyGradientResult(alpha=result.alpha * scale, hessian=result.hessian * scale,
                                        gradient=result.gradient, mean_return=result.mean_return,
                                        sigma=result.sigma)
        return result

    def failing(owner: Any, name: str) -> Any:
        original = getattr(owner, name)

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            if rounds[0] == at:
                raise InjectedFailure(f"injected into {name}")
            return original(*args, **kwargs)

        return wrapper

    patches = [mock.patch.object(learner, "sample", counting_sample), mock.patch.object(learner, "step", step)]
    if where == "observe":
        patches.append(mock.patch.object(LifelongKnowledge, "observe", failing(LifelongKnowledge, "observe")))
    elif where in KNOWLEDGE_BASE_STEPS:
        patches.append(mock.patch.object(KnowledgeBase, where, failing(KnowledgeBase, where)))
    with contextlib.ExitStack() as stack:
        for patch in patches:
            stack.enter_context(patch)
        yield


def predictions(model: Any) -> dict[str, np.ndarray]:
    out = {}
    for name in model.tasks:
        task = model.task_stream.task(name)
        obs = np.linspace(-1.0, 1.0, 3 * task.observation_dim).reshape(3, task.observation_dim)
        out[name] = model.predict(obs, task=name, deterministic=True)[0]
    return out


ALGORITHMS = {"CrossDomainPGELLA": CrossDomainPGELLA, "PGELLA": PGELLA, "PG": PG}


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    algorithm=st.sampled_from(list(ALGORITHMS)),
    base_learner=st.sampled_from(["ars", "enac", "trnac"]),
    new_task_start=st.sampled_from(["prior", "zero"]),
    first_rounds=st.integers(1, 3),
    where=st.sampled_from([None, *ROUND_STEPS_TO_BREAK]),
    at=st.integers(1, 3),
    exponent=st.sampled_from([150.0, 300.0, -150.0, 60.0, 0.0]),
    seed=st.integers(0, 50),
)
def test_a_round_completes_or_changes_nothing(algorithm, base_learner, new_task_start, first_rounds, where, at,
                                              exponent, seed):
    stream = make_suite_stream(suite_seed=seed % 3, tasks_per_domain=1, domains=("SM", "CP", "DM"),
                               order_seed=seed, horizon=HORIZON)
    model = ALGORITHMS[algorithm]("LinearGaussianPolicy", stream, n_trajectories=N_TRAJ, base_learner=base_learner,
                                  new_task_start=new_task_start, seed=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model.learn(first_rounds * ROUND_STEPS)
        recorder = RoundRecorder()
        failing = FailingCallback(where if where and where.startswith("_on_") else None, at)
        try:
            with broken_round(model, where, at, exponent):
                model.learn(3 * ROUND_STEPS, callback=CallbackList([recorder, failing]), reset_num_timesteps=False)
            failed = None
        except (InjectedFailure, ValueError) as error:
            failed = error
    assert model_finite(model)
    if failed is not None:
        if isinstance(failed, ValueError):
            assert where == "scale" and raised_by_package(failed), traceback.format_exc()
        assert recorder.before is not None
        now = model_state(model)
        for key, value in recorder.before.items():
            assert same(value, now[key]), f"{key} changed by the failed round ({where})"
    else:  # nothing to break: PG has no knowledge base; a scaled α, Γ may be within the supported scale
        assert where in (None, "scale") or (algorithm == "PG" and where in KNOWLEDGE_BASE_STEPS)
    # what was learned still acts, evaluates, saves and loads with the same predictions
    acted = predictions(model)
    returns = model.evaluate_tasks(n_trajectories=2)
    assert set(returns) == set(model.tasks) and all(np.isfinite(list(returns.values())))
    buffer = io.BytesIO()
    model.save(buffer)
    buffer.seek(0)
    loaded = ALGORITHMS[algorithm].load(buffer, env=stream)
    assert same(acted, predictions(loaded))
