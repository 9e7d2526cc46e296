"""Cost of a knowledge-base round as the number of tasks grows, and the two studies behind its defaults.

``python -m sb3_xdomain.benchmarks.kb_benchmark`` fills a :class:`~sb3_xdomain.knowledge.KnowledgeBase`
with synthetic tasks over six groups (``d_g ∈ {2, 4, 4, 6, 4, 8}``, like the paper's six domains) up to
T = 10, 100, 1 000 and 10 000 tasks, and at each T times one round (``observe_task`` of a revisited task +
``update_basis`` + ``reencode``; median over repeated rounds) and its peak memory (``tracemalloc``), for both
update rules. The per-group sufficient statistics make the round independent of T: the last column is the
ratio to T = 10 (target ≤ 1.5×).

``--study stream`` measures how a new group's ``Ψ_g`` should start and which update rule learns better
(the ``psi_init``, ``update_rule`` and ``damping`` defaults);
``--study hessian-weighting`` measures the trajectory weights of Γ (the ``hessian_weighting`` default of the
base learners) against the exact curvature of linear-quadratic tasks.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from collections.abc import Sequence
from typing import Any

import numpy as np

from sb3_xdomain.knowledge import KnowledgeBase
from sb3_xdomain.learners import ENAC, Trajectories

GROUP_DIMS = (2, 4, 4, 6, 4, 8)
TASK_COUNTS = (10, 100, 1_000, 10_000)


def _random_task(rng: np.random.Generator, param_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic ``(α, Γ)``: a normal vector and a random SPD matrix."""
    factor = rng.standard_normal((param_dim, param_dim))
    return rng.standard_normal(param_dim), factor @ factor.T / param_dim + 0.1 * np.eye(param_dim)


def _fill(kb: KnowledgeBase, start: int, stop: int, rng: np.random.Generator, dims: Sequence[int]) -> None:
    for i in range(start, stop):
        g = i % len(dims)
        alpha, hessian = _random_task(rng, dims[g])
        kb.observe_task(f"task{i}", f"group{g}", alpha, hessian)


def _round(kb: KnowledgeBase, task: str, alpha: np.ndarray, hessian: np.ndarray) -> None:
    group = kb.group_of(task)
    kb.observe_task(task, group, alpha, hessian)
    kb.update_basis(group)
    kb.reencode(task)


def run(
    task_counts: Sequence[int] = TASK_COUNTS,
    update_rules: Sequence[str] = ("exact", "gradient"),
    n_rounds: int = 50,
    n_memory_rounds: int = 6,
    n_components: int = 4,
    latent_dim: int = 4,
    group_dims: Sequence[int] = GROUP_DIMS,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Time one knowledge-base round at each number of tasks.

    :param task_counts: the numbers of tasks T, increasing
    :param update_rules: the ``update_rule`` values to compare
    :param n_rounds: timed rounds per (T, rule), cycling over the groups; the median is reported
    :param n_memory_rounds: rounds under ``tracemalloc`` per (T, rule), cycling over the groups; the largest peak
        is reported (6: every group once)
    :param n_components: ``k``
    :param latent_dim: ``d``
    :param group_dims: ``d_g`` of each group; task ``i`` belongs to group ``i mod len(group_dims)``
    :param seed: seed of the tasks and of the knowledge base
    :return: one row per (T, rule): ``n_tasks``, ``update_rule``, ``median_ms``, ``peak_kib``, ``fill_s``
    """
    if min(task_counts) < len(group_dims):
        raise ValueError(f"every T must be at least the number of groups ({len(group_dims)}), got {list(task_counts)}")
    counts = sorted(task_counts)
    n_groups = len(group_dims)
    rng = np.random.default_rng(seed)
    kb = KnowledgeBase(n_components=n_components, latent_dim=latent_dim, seed=seed)
    snapshots: dict[int, KnowledgeBase] = {}
    fill_s: dict[int, float] = {}
    filled = 0
    for n_tasks in counts:
        start = time.perf_counter()
        _fill(kb, filled, n_tasks, rng, group_dims)
        fill_s[n_tasks] = time.perf_counter() - start
        filled = n_tasks
        snapshots[n_tasks] = kb.copy()
    rows: list[dict[str, Any]] = []
    for rule in update_rules:
        models = {n: snapshots[n].copy().set_params(update_rule=rule) for n in counts}
        times: dict[int, list[float]] = {n: [] for n in counts}
        peaks: dict[int, list[int]] = {n: [] for n in counts}
        for j in range(n_rounds + n_memory_rounds):
            # Round j revisits a random task of group j mod G with the same new (α, Γ) at every T, and the Ts
            # take turns, so that the group mix and any load on the machine are the same for every T.
            g = j % n_groups
            alpha, hessian = _random_task(rng, group_dims[g])
            measured = counts[j % len(counts) :] + counts[: j % len(counts)]
            for n_tasks in measured:
                task = f"task{g + n_groups * int(rng.integers(0, n_tasks // n_groups))}"
                if j < n_rounds:
                    tic = time.perf_counter()
                    _round(models[n_tasks], task, alpha, hessian)
                    times[n_tasks].append(time.perf_counter() - tic)
                else:
                    tracemalloc.start()
                    try:
                        base = tracemalloc.get_traced_memory()[0]
                        _round(models[n_tasks], task, alpha, hessian)
                        peaks[n_tasks].append(tracemalloc.get_traced_memory()[1] - base)
                    finally:
                        tracemalloc.stop()
        rows.extend(
            {
                "n_tasks": n,
                "update_rule": rule,
                "median_ms": 1e3 * float(np.median(times[n])) if times[n] else float("nan"),
                "peak_kib": max(peaks[n]) / 1024 if peaks[n] else float("nan"),
                "fill_s": fill_s[n],
            }
            for n in counts
        )
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    """A text table of :func:`run`'s rows with the ratio to the smallest T of the same rule.

    :param rows: the rows
    :return: the table
    """
    first: dict[str, dict[str, Any]] = {}
    for row in rows:
        first.setdefault(row["update_rule"], row)
    lines = [
        f"{'rule':<9}{'T':>7}{'round ms':>10}{'ratio':>7}{'peak KiB':>10}{'ratio':>7}",
        "-" * 50,
    ]
    for row in sorted(rows, key=lambda r: (r["update_rule"], r["n_tasks"])):
        ref = first[row["update_rule"]]
        lines.append(
            f"{row['update_rule']:<9}{row['n_tasks']:>7}{row['median_ms']:>10.3f}"
            f"{row['median_ms'] / ref['median_ms']:>6.2f}x{row['peak_kib']:>10.1f}"
            f"{row['peak_kib'] / ref['peak_kib']:>6.2f}x"
        )
    return "\n".join(lines)


# ============================================================================================ stream study
UPDATE_VARIANTS = {
    "gradient": {"update_rule": "gradient"},
    "exact": {"update_rule": "exact", "damping": 0.0},
    "exact-d0.1": {"update_rule": "exact", "damping": 0.1},
    "exact-d1": {"update_rule": "exact", "damping": 1.0},
}


def _synthetic_task(group: int, rng: np.random.Generator, L_true: np.ndarray, psi_true: dict[int, np.ndarray],
                    noise: float) -> tuple[np.ndarray, np.ndarray]:
    """One task of :func:`stream_study`'s known model: ``α = Ψ*_g L* s* + noise`` (two non-zero code entries) and a
    random positive definite Γ."""
    k = L_true.shape[1]
    code = np.zeros(k)
    code[rng.choice(k, size=2, replace=False)] = rng.standard_normal(2)
    alpha = psi_true[group] @ L_true @ code
    alpha = alpha + noise * rng.standard_normal(alpha.shape)
    factor = rng.standard_normal((alpha.size, alpha.size))
    return alpha, factor @ factor.T / alpha.size + 0.1 * np.eye(alpha.size)


def stream_study(
    psi_inits: Sequence[str] = ("fit", "identity", "random"),
    variants: Sequence[str] = tuple(UPDATE_VARIANTS),
    n_seeds: int = 5,
    n_old_tasks: int = 8,
    n_passes: int = 3,
    n_new_tasks: int = 5,
    n_held_out: int = 20,
    noise: float = 0.05,
) -> list[dict[str, Any]]:
    """How should a new group's ``Ψ_g`` start, and which update rule learns better? A synthetic lifelong
    stream with a known model ``α_t = Ψ*_g L* s*_t + noise`` (k = d = 4, two non-zero codes per task): five groups
    (``d_g = 2, 4, 4, 6, 4``) of ``n_old_tasks`` tasks each, interleaved and seen ``n_passes`` times, then a new
    group (``d_g = 8``) whose tasks arrive one by one; every round is ``observe_task + update_basis + reencode``.

    Errors are relative, ``||α − θ||_Γ / ||α||_Γ``, averaged over tasks and seeds: ``old_err`` over the old
    groups' tasks after their passes; after ``j`` tasks of the new group, ``seen_err`` over those ``j`` and
    ``held_out_err`` over ``n_held_out`` unseen tasks of the group encoded (Lasso) in its current basis: how much
    the group's first basis helps a new task (a proxy of the jumpstart).

    :param psi_inits: the ``psi_init`` values to compare
    :param variants: keys of :data:`UPDATE_VARIANTS` (update rule and damping)
    :param n_seeds: independent streams
    :param n_old_tasks: tasks per old group
    :param n_passes: passes over the old tasks (in a shuffled order)
    :param n_new_tasks: tasks of the new group
    :param n_held_out: unseen tasks of the new group used to measure its basis
    :param noise: standard deviation of the noise on α
    :return: one row per (psi_init, variant, j)
    """
    k = d = 4
    old_dims, new_dim = (2, 4, 4, 6, 4), 8
    results: dict[tuple[str, str, int], list[tuple[float, float, float]]] = {}
    for seed in range(n_seeds):
        rng = np.random.default_rng(1000 + seed)
        L_true = rng.standard_normal((d, k))
        psi_true = {g: rng.standard_normal((dg, d)) / np.sqrt(d) for g, dg in enumerate((*old_dims, new_dim))}
        truth = (rng, L_true, psi_true, noise)
        old = {(g, i): _synthetic_task(g, *truth) for g in range(len(old_dims)) for i in range(n_old_tasks)}
        new = [_synthetic_task(len(old_dims), *truth) for _ in range(n_new_tasks)]
        held_out = [_synthetic_task(len(old_dims), *truth) for _ in range(n_held_out)]
        order = list(old) * n_passes
        rng.shuffle(order)
        for psi_init in psi_inits:
            for variant in variants:
                kb = KnowledgeBase(n_components=k, latent_dim=d, psi_init=psi_init, seed=seed)
                kb.set_params(**UPDATE_VARIANTS[variant])
                for g, i in order:
                    _round_named(kb, f"old{g}-{i}", f"group{g}", *old[(g, i)])
                old_err = np.mean([_relative_error(kb.theta(f"old{g}-{i}"), *old[(g, i)]) for g, i in old])
                for j, (alpha, hessian) in enumerate(new, start=1):
                    _round_named(kb, f"new{j}", "new", alpha, hessian)
                    seen = np.mean([_relative_error(kb.theta(f"new{m}"), *new[m - 1]) for m in range(1, j + 1)])
                    basis = kb.basis("new")
                    unseen = np.mean([_relative_error(basis @ kb.encode(a, h, basis), a, h) for a, h in held_out])
                    results.setdefault((psi_init, variant, j), []).append((float(old_err), float(seen), float(unseen)))
    return [
        {
            "psi_init": psi_init,
            "variant": variant,
            "new_tasks": j,
            "old_err": float(np.mean([v[0] for v in values])),
            "seen_err": float(np.mean([v[1] for v in values])),
            "held_out_err": float(np.mean([v[2] for v in values])),
        }
        for (psi_init, variant, j), values in results.items()
    ]


def _round_named(kb: KnowledgeBase, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray) -> None:
    kb.observe_task(task, group, alpha, hessian)
    kb.update_basis(group)
    kb.reencode(task)


def _relative_error(theta: np.ndarray, alpha: np.ndarray, hessian: np.ndarray) -> float:
    residual = alpha - theta
    return float(np.sqrt(residual @ hessian @ residual / (alpha @ hessian @ alpha)))


# ============================================================================================ Γ weighting study
def _spring_mass(rng: np.random.Generator, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    stiffness, damping, mass = rng.uniform(0.5, 2.0), rng.uniform(0.1, 1.0), rng.uniform(0.5, 2.0)
    A = np.array([[1.0, dt], [-stiffness / mass * dt, 1.0 - damping / mass * dt]])
    B = np.array([[0.0], [dt / mass]])
    return A, B


def hessian_weighting_study(
    n_tasks: int = 30, n_trajectories: int = 100, horizon: int = 50, sigma: float = 0.5, seed: int = 1
) -> list[dict[str, Any]]:
    """Which trajectory weight makes Γ the curvature of the return? Random spring-mass tasks
    ``x' = A x + B a``, reward ``−||x||² − 0.1 ||a||²``, policy ``a ~ N(Θ x, σ²)`` at a random ``Θ``: the expected
    return ``J(θ)`` is exact (moment propagation) and ``H = −∇²J`` comes from finite differences. For each
    weighting (normalised or not), Γ from one batch is compared with ``H``: ``cosine`` (the shape,
    ``<Γ, H> / ||Γ|| ||H||``, averaged) and ``log_scale_spread`` (the standard deviation over tasks of
    ``log(||Γ|| / ||H||)``: small when Γ's scale follows the true curvature from task to task, which is how
    eq. 5 weighs the tasks against each other).

    :param n_tasks: random tasks
    :param n_trajectories: trajectories per batch
    :param horizon: steps per trajectory
    :param sigma: the exploration standard deviation
    :param seed: the seed
    :return: one row per (weighting, normalised)
    """
    rng = np.random.default_rng(seed)
    x0_mean, x0_std = np.array([1.0, 0.0]), 0.1

    def expected_return(theta: np.ndarray, A: np.ndarray, B: np.ndarray) -> float:
        gain = theta.reshape(1, 2)
        closed = A + B @ gain
        second = x0_std**2 * np.eye(2) + np.outer(x0_mean, x0_mean)  # E[x xᵀ]
        total = 0.0
        for _ in range(horizon):
            total -= np.trace(second) + 0.1 * (np.trace(gain @ second @ gain.T) + sigma**2)
            second = closed @ second @ closed.T + sigma**2 * B @ B.T
        return total

    def batch(theta: np.ndarray, A: np.ndarray, B: np.ndarray) -> Trajectories:
        gain = theta.reshape(1, 2)
        x = x0_mean + x0_std * rng.standard_normal((n_trajectories, 2))
        obs = np.zeros((n_trajectories, horizon, 2))
        act = np.zeros((n_trajectories, horizon, 1))
        rew = np.zeros((n_trajectories, horizon))
        for m in range(horizon):
            a = x @ gain.T + sigma * rng.standard_normal((n_trajectories, 1))
            obs[:, m], act[:, m], rew[:, m] = x, a, -(x**2).sum(1) - 0.1 * (a**2).sum(1)
            x = x @ A.T + a @ B.T
        return Trajectories(obs, act, rew)

    def neg_hessian(f: Any, theta: np.ndarray, eps: float = 1e-3) -> np.ndarray:
        n = theta.size
        H = np.zeros((n, n))
        for i in range(n):
            for j in range(n):
                ei, ej = np.eye(n)[i] * eps, np.eye(n)[j] * eps
                H[i, j] = f(theta + ei + ej) - f(theta + ei - ej) - f(theta - ei + ej) + f(theta - ei - ej)
        return -H / (4 * eps**2)

    options = [(w, nw) for w in ("cost", "fisher", "shifted") for nw in (False, True)]
    cosines: dict[tuple[str, bool], list[float]] = {o: [] for o in options}
    log_ratios: dict[tuple[str, bool], list[float]] = {o: [] for o in options}
    for _ in range(n_tasks):
        A, B = _spring_mass(rng)
        theta = rng.uniform(-1.5, 0.5, size=2)
        H = neg_hessian(lambda t, A=A, B=B: expected_return(t, A, B), theta)
        trajectories = batch(theta, A, B)
        for weighting, normalized in options:
            hessian_t = ENAC(hessian_weighting=weighting, normalize_weights=normalized).hessian(sigma, trajectories)
            norm_g, norm_h = np.linalg.norm(hessian_t), np.linalg.norm(H)
            cosines[(weighting, normalized)].append(float(np.sum(hessian_t * H) / (norm_g * norm_h)))
            log_ratios[(weighting, normalized)].append(float(np.log(norm_g / norm_h)))
    return [
        {
            "weighting": w,
            "normalized": nw,
            "cosine": float(np.mean(cosines[(w, nw)])),
            "log_scale_spread": float(np.std(log_ratios[(w, nw)])),
        }
        for w, nw in options
    ]


# ============================================================================================ command
def main(argv: Sequence[str] | None = None) -> int:
    """The command line: ``python -m sb3_xdomain.benchmarks.kb_benchmark [--tasks ...] [--study ...]``.

    :param argv: the arguments (``None``: ``sys.argv[1:]``)
    :return: the exit status
    """
    parser = argparse.ArgumentParser(
        prog="python -m sb3_xdomain.benchmarks.kb_benchmark",
        description="Per-round cost of the knowledge-base update versus the number of tasks.",
    )
    parser.add_argument("--tasks", type=int, nargs="+", default=list(TASK_COUNTS), help="numbers of tasks T")
    parser.add_argument("--rules", nargs="+", default=["exact", "gradient"], choices=["exact", "gradient"])
    parser.add_argument("--rounds", type=int, default=50, help="timed rounds per (T, rule)")
    parser.add_argument(
        "--memory-rounds", type=int, default=6, help="tracemalloc rounds per (T, rule), cycling over the groups"
    )
    parser.add_argument("--components", type=int, default=4, help="k")
    parser.add_argument("--latent-dim", type=int, default=4, help="d")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--study",
        choices=["stream", "hessian-weighting"],
        help="run one of the studies behind the defaults instead of the timing",
    )
    args = parser.parse_args(argv)
    if args.study == "stream":
        rows = stream_study()
        print(
            f"{'psi_init':<10}{'update':<12}{'old err':>8}"
            + "".join(f"{'seen/held-out j=' + str(j):>22}" for j in (1, 2, 5))
        )
        for psi_init in ("fit", "identity", "random"):
            for variant in UPDATE_VARIANTS:
                by_j = {r["new_tasks"]: r for r in rows if r["psi_init"] == psi_init and r["variant"] == variant}
                cells = "".join(f"{by_j[j]['seen_err']:>14.3f} /{by_j[j]['held_out_err']:>6.3f}" for j in (1, 2, 5))
                print(f"{psi_init:<10}{variant:<12}{by_j[1]['old_err']:>8.3f}{cells}")
        return 0
    if args.study == "hessian-weighting":
        print(f"{'weighting':<10}{'normalised':<12}{'cosine':>8}{'log-scale spread':>18}")
        for row in hessian_weighting_study():
            print(
                f"{row['weighting']:<10}{row['normalized']!s:<12}{row['cosine']:>8.3f}{row['log_scale_spread']:>18.3f}"
            )
        return 0
    rows = run(
        task_counts=args.tasks,
        update_rules=args.rules,
        n_rounds=args.rounds,
        n_memory_rounds=args.memory_rounds,
        n_components=args.components,
        latent_dim=args.latent_dim,
        seed=args.seed,
    )
    print(
        f"knowledge-base round (observe_task + update_basis + reencode), k={args.components}, d={args.latent_dim}, "
        f"groups d_g={list(GROUP_DIMS)}; median of {args.rounds} rounds, peak of {args.memory_rounds}"
    )
    print(format_table(rows))
    fills = {r["n_tasks"]: r["fill_s"] for r in rows}
    print("filling (observe_task of the new tasks): " + ", ".join(f"up to T={n}: {t:.1f}s" for n, t in fills.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
