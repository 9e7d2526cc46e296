"""Saving and restoring a :class:`~sb3_xdomain.knowledge.knowledge_base.KnowledgeBase` as plain containers and arrays.

A state is checked completely before anything is replaced: shapes, finiteness, symmetry of every Γ_t, the
generator state, and (strict loading) the statistics against the stored tasks, so that a corrupt or edited state
raises a ``ValueError`` and leaves the knowledge base as it was.
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np

from sb3_xdomain.knowledge.statistics import BOUND_NAMES, GroupStatistics, KnowledgeState, explicit_statistics

STATE_VERSION = 1
STATE_KEYS = frozenset(
    {
        "version", "params", "latent_dim", "L", "groups", "param_dims", "psi", "tasks", "task_groups", "alphas",
        "hessians", "codes", "statistics", "nnz_counts", "code_sum", "rng_state", "memory_order",
        "descriptors",
    }
)
#: Keys a state may lack (states written before they existed): ``memory_order`` (all "C" then), ``descriptors``
#: (no task had one).
OPTIONAL_KEYS = frozenset({"memory_order", "descriptors"})
#: How much of the accumulated magnitude of a statistic (``GroupStatistics.bound``) its rounding may have left.
ROUNDING_PER_MAGNITUDE = 1e-8


def memory_order(array: np.ndarray) -> str:
    """``"F"`` for a Fortran-ordered matrix (the exact solves return ``L`` and ``Ψ_g`` so), else ``"C"``.

    A restored ``L`` or ``Ψ_g`` keeps its order: a product of the same numbers in another memory order may round
    differently, and a loaded model would then act with a θ_t that differs in the last bit.
    """
    return "F" if array.flags.f_contiguous and not array.flags.c_contiguous else "C"


def _in_order(array: np.ndarray, order: Any, what: str) -> np.ndarray:
    if order not in ("C", "F"):
        raise ValueError(f"memory_order of {what} must be 'C' or 'F', got {order!r}")
    return np.asfortranarray(array) if order == "F" else array


def state_dict(kb: KnowledgeState) -> dict[str, Any]:
    """Everything needed to restore ``kb`` exactly (see :meth:`KnowledgeBase.state_dict`)."""
    state: dict[str, Any] = {"version": STATE_VERSION, "params": kb.get_params()}
    if not kb.is_initialised:
        return state
    state.update(
        latent_dim=kb.latent_dim_,
        L=kb.L_.copy(),
        groups=list(kb.psi_),
        param_dims=dict(kb.param_dims_),
        psi={g: p.copy() for g, p in kb.psi_.items()},
        tasks=list(kb.task_groups_),
        task_groups=dict(kb.task_groups_),
        alphas={t: a.copy() for t, a in kb.alphas_.items()},
        hessians={t: h.copy() for t, h in kb.hessians_.items()},
        codes={t: s.copy() for t, s in kb.codes_.items()},
        statistics={
            g: {"A": s.A.copy(), "b": s.b.copy(), "c": s.c, "l1": s.l1, "n": s.n, "s": s.s.copy(),
                "bound": s.bound.copy()}
            for g, s in kb.statistics_.items()
        },
        nnz_counts=kb.nnz_counts_.copy(),
        code_sum=kb.code_sum_.copy(),
        rng_state=copy.deepcopy(kb.rng_.bit_generator.state),
        memory_order={"L": memory_order(kb.L_), "psi": {g: memory_order(p) for g, p in kb.psi_.items()}},
        descriptors={t: v.copy() for t, v in kb.descriptors_.items()},
    )
    return state


def checked_params(state: Any, strict: bool, param_names: tuple[str, ...]) -> dict[str, Any]:
    """The constructor parameters of a state, after checking its keys and version."""
    if not isinstance(state, dict):
        raise ValueError(f"state must be a dict from state_dict(), got {type(state).__name__}")
    keys = set(state)
    required = {"version", "params"}
    if strict and keys - STATE_KEYS:
        raise ValueError(f"unknown key(s) in state: {sorted(keys - STATE_KEYS)}")
    if required - keys:
        raise ValueError(f"state lacks {sorted(required - keys)}")
    if state["version"] != STATE_VERSION:
        raise ValueError(f"state version {state['version']!r} is not supported (expected {STATE_VERSION})")
    params = dict(state["params"])
    params.setdefault("code_prior", "zero")  # files of release 0.1.0 predate the option
    params.setdefault("descriptor_mode", "off")  # and files before 0.2.0 these
    params.setdefault("descriptor_weight", 1.0)
    params.setdefault("loss_checks", 0)  # files before 0.7.0 were learned without the check
    if set(params) != set(param_names):
        raise ValueError(f"state params must have exactly the keys {list(param_names)}")
    return params


def _array(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    out = np.array(_numbers(value, what), dtype=np.float64, copy=True)
    if out.shape != shape:
        raise ValueError(f"{what} has shape {out.shape}, expected {shape}")
    if not np.all(np.isfinite(out)):
        raise ValueError(f"{what} contains NaN or inf")
    return out


def _load_groups(kb: KnowledgeState, state: dict[str, Any], d: int) -> tuple[dict[str, int], dict[str, np.ndarray]]:
    groups = list(state["groups"])
    if len(set(groups)) != len(groups) or set(groups) != set(state["param_dims"]) or set(groups) != set(state["psi"]):
        raise ValueError("groups, param_dims and psi of the state name different groups")
    if kb.fixed_projection and len(groups) > 1:
        raise ValueError("a fixed_projection (PG-ELLA) state has at most one group")
    param_dims: dict[str, int] = {}
    psis: dict[str, np.ndarray] = {}
    for g in groups:
        d_g = state["param_dims"][g]
        if not (isinstance(d_g, (int, np.integer)) and d_g >= 1):
            raise ValueError(f"param_dims[{g!r}] must be an int >= 1, got {d_g!r}")
        param_dims[g] = int(d_g)
        psis[g] = _array(state["psi"][g], (int(d_g), d), f"psi[{g!r}]")
        if kb.fixed_projection and (d_g != d or not np.array_equal(psis[g], np.eye(d))):
            raise ValueError("a fixed_projection (PG-ELLA) state must have Ψ = I and d = d_g")
    return param_dims, psis


def _load_tasks(
    state: dict[str, Any], param_dims: dict[str, int], k: int
) -> tuple[dict[str, str], dict[str, np.ndarray], dict[str, np.ndarray], dict[str, np.ndarray]]:
    tasks = list(state["tasks"])
    task_groups = dict(state["task_groups"])
    if len(set(tasks)) != len(tasks) or set(tasks) != set(task_groups):
        raise ValueError("tasks and task_groups of the state name different tasks")
    for name in ("alphas", "hessians", "codes"):
        if set(state[name]) != set(tasks):
            raise ValueError(f"{name} of the state does not cover exactly the tasks")
    alphas, hessians, codes = {}, {}, {}
    for t in tasks:
        g = task_groups[t]
        if g not in param_dims:
            raise ValueError(f"task {t!r} belongs to unknown group {g!r}")
        d_g = param_dims[g]
        alphas[t] = _array(state["alphas"][t], (d_g,), f"alphas[{t!r}]")
        hessians[t] = _array(state["hessians"][t], (d_g, d_g), f"hessians[{t!r}]")
        codes[t] = _array(state["codes"][t], (k,), f"codes[{t!r}]")
        if not np.allclose(hessians[t], hessians[t].T, rtol=0, atol=1e-8 * max(np.abs(hessians[t]).max(), 1e-300)):
            raise ValueError(f"hessians[{t!r}] is not symmetric")
        # The rule `observe_task` applies (validation.checked_task_inputs): a state whose Γ_t it would refuse is not
        # loaded either, even with statistics rebuilt to match it (eq. 5 is unbounded below with a negative Γ_t).
        eigenvalues = np.linalg.eigvalsh(0.5 * (hessians[t] + hessians[t].T))
        if eigenvalues[0] < -1e-10 * max(eigenvalues[-1], 0.0) or eigenvalues[-1] <= 0:
            raise ValueError(f"hessians[{t!r}] is not positive semi-definite (eigenvalues in [{eigenvalues[0]:.3g}, "
                             f"{eigenvalues[-1]:.3g}])")
    return {t: task_groups[t] for t in tasks}, alphas, hessians, codes


def _load_descriptors(given: Any, task_groups: dict[str, str]) -> dict[str, np.ndarray]:
    """The tasks' descriptors: finite vectors of known tasks, one length per group."""
    if not isinstance(given, dict) or not set(given) <= set(task_groups):
        raise ValueError("descriptors of the state must map known tasks to vectors")
    descriptors, sizes = {}, {}
    for task, value in given.items():
        vector = _numbers(value, f"descriptors[{task!r}]")
        group = task_groups[task]
        if vector.ndim != 1 or vector.size == 0 or not np.all(np.isfinite(vector)):
            raise ValueError(f"descriptors[{task!r}] must be a non-empty vector of finite numbers")
        if sizes.setdefault(group, vector.size) != vector.size:
            raise ValueError(f"the descriptors of group {group!r} in the state differ in length")
        descriptors[task] = np.array(vector, dtype=np.float64)
    return descriptors


def _load_rng(rng_state: Any) -> np.random.Generator:
    rng = np.random.default_rng()
    if not isinstance(rng_state, dict) or rng_state.get("bit_generator") != type(rng.bit_generator).__name__:
        raise ValueError(f"rng_state must be the state of a {type(rng.bit_generator).__name__} generator")
    try:
        rng.bit_generator.state = copy.deepcopy(rng_state)
    except (TypeError, ValueError, KeyError) as error:
        raise ValueError(f"rng_state of the state cannot be restored: {error}") from error
    return rng


def load_learned(kb: KnowledgeState, state: dict[str, Any], strict: bool) -> None:
    """Set the learned state of a fresh ``kb`` (its parameters already set) from ``state``, checking it all."""
    needed = STATE_KEYS - {"version", "params"} - OPTIONAL_KEYS
    if not strict:
        needed -= {"statistics", "nnz_counts", "code_sum"}
    missing = needed - set(state)
    if missing:
        raise ValueError(f"state lacks {sorted(missing)}")
    k = kb.n_components
    d = state["latent_dim"]
    if not (isinstance(d, (int, np.integer)) and d >= 1):
        raise ValueError(f"latent_dim in state must be an int >= 1, got {d!r}")
    if kb.latent_dim is not None and not kb.fixed_projection and d != kb.latent_dim:
        raise ValueError(f"latent_dim {d} of the state disagrees with the parameter latent_dim={kb.latent_dim}")
    L = _array(state["L"], (d, k), "L")
    param_dims, psis = _load_groups(kb, state, d)
    orders = state.get("memory_order", {"L": "C", "psi": {}})
    if not (isinstance(orders, dict) and isinstance(orders.get("psi"), dict) and set(orders["psi"]) <= set(psis)):
        raise ValueError("memory_order of the state must be {'L': 'C' or 'F', 'psi': {group: 'C' or 'F'}}")
    L = _in_order(L, orders.get("L"), "L")
    psis = {g: _in_order(p, orders["psi"].get(g, "C"), f"psi[{g!r}]") for g, p in psis.items()}
    task_groups, alphas, hessians, codes = _load_tasks(state, param_dims, k)
    rng = _load_rng(state["rng_state"])
    descriptors = _load_descriptors(state.get("descriptors", {}), task_groups)
    kb.descriptors_ = descriptors
    kb.L_, kb.latent_dim_ = L, int(d)
    kb.psi_, kb.param_dims_ = psis, param_dims
    kb.task_groups_ = task_groups
    kb.alphas_, kb.hessians_, kb.codes_ = alphas, hessians, codes
    kb.rng_ = rng
    statistics, nnz_counts, code_sum = explicit_statistics(k, param_dims, task_groups, alphas, hessians, codes)
    if strict:
        # verified against the tasks, then taken as they are, so that a restored knowledge base continues
        # bit for bit like the original (rebuilt statistics differ from accumulated ones by rounding)
        check_loaded_statistics(kb, state, statistics, nnz_counts, code_sum)
        statistics = {
            g: GroupStatistics(
                A=np.array(v["A"], dtype=np.float64),
                b=np.array(v["b"], dtype=np.float64),
                c=float(v["c"]),
                l1=float(v["l1"]),
                n=int(v["n"]),
                # Σ s_t of the group: files of release 0.1.0 lack it; it follows from the codes
                s=np.array(v["s"], dtype=np.float64) if "s" in v else statistics[g].s,
                # states written before the bound existed: no rounding allowance beyond the relative one
                bound=np.array(v["bound"], dtype=np.float64) if "bound" in v else np.zeros(len(BOUND_NAMES)),
            )
            for g, v in state["statistics"].items()
        }
        code_sum = np.array(state["code_sum"], dtype=np.float64)
    kb.statistics_ = statistics
    kb.nnz_counts_ = nnz_counts
    kb.code_sum_ = code_sum
def check_loaded_statistics(
    kb: KnowledgeState,
    state: dict[str, Any],
    statistics: dict[str, GroupStatistics],
    nnz_counts: np.ndarray,
    code_sum: np.ndarray,
) -> None:
    """Compare the state's statistics with those rebuilt from its tasks (strict loading)."""
    k = kb.n_components
    groups = list(kb.param_dims_)
    given = state["statistics"]
    if not isinstance(given, dict) or set(given) != set(groups):
        raise ValueError("statistics of the state do not cover exactly the groups")
    code_bound = 0.0
    for g in groups:
        stats, ref = given[g], statistics[g]
        size = k * kb.param_dims_[g]
        checked = [("A", (size, size)), ("b", (size,)), ("c", ()), ("l1", ()), ("n", ())]
        if "s" in stats:
            checked.append(("s", (k,)))
        bound = _loaded_bound(stats, g)
        code_bound += bound[BOUND_NAMES.index("s")]
        for name, shape in checked:
            got = _numbers(stats[name], f"statistics[{g!r}][{name!r}]")
            if got.shape != shape or not np.all(np.isfinite(got)):
                raise ValueError(f"statistics[{g!r}][{name!r}] has shape {got.shape} or NaN/inf, expected {shape}")
            want = np.asarray(getattr(ref, name), dtype=np.float64)
            # what subtracting old contributions may have left (the accumulated magnitude bounds it)
            allowance = ROUNDING_PER_MAGNITUDE * bound[BOUND_NAMES.index(name)] if name in BOUND_NAMES else 0.0
            tol = 1e-6 * (1.0 + float(np.max(np.abs(want)))) + allowance
            if float(np.max(np.abs(got - want))) > tol:
                raise ValueError(
                    f"statistics[{g!r}][{name!r}] disagree with the stored tasks' α, Γ, s: the state is "
                    "inconsistent (strict=False rebuilds the statistics from the tasks)"
                )
    given_counts = np.asarray(state["nnz_counts"])
    if given_counts.shape != (k,) or not np.array_equal(given_counts, nnz_counts):
        raise ValueError("nnz_counts of the state disagree with the stored codes")
    given_sum = _numbers(state["code_sum"], "code_sum")
    atol = 1e-6 + ROUNDING_PER_MAGNITUDE * code_bound
    if given_sum.shape != (k,) or not np.all(np.isfinite(given_sum)) or not np.allclose(given_sum, code_sum,
                                                                                         rtol=1e-6, atol=atol):
        raise ValueError("code_sum of the state disagrees with the stored codes")


def _numbers(value: Any, what: str) -> np.ndarray:
    try:
        return np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{what} of the state must be numbers, got {type(value).__name__}: {error}") from error


def _loaded_bound(stats: Any, group: str) -> np.ndarray:
    if not isinstance(stats, dict):
        raise ValueError(f"statistics[{group!r}] of the state must be a dict, got {type(stats).__name__}")
    if "bound" not in stats:
        return np.zeros(len(BOUND_NAMES))
    bound = _numbers(stats["bound"], f"statistics[{group!r}]['bound']")
    if bound.shape != (len(BOUND_NAMES),) or not np.all(np.isfinite(bound)) or np.any(bound < 0):
        raise ValueError(f"statistics[{group!r}]['bound'] must be {len(BOUND_NAMES)} finite numbers >= 0")
    return bound


def snapshot(kb: KnowledgeState, learned: tuple[str, ...]) -> dict[str, Any]:
    """
    The learned attributes ``learned`` of ``kb`` as they are now. Cheap: every update replaces arrays and
    statistics instead of changing them in place, so copying the containers is enough.
    """
    if not kb.is_initialised:
        return {}
    state = {name: getattr(kb, name) for name in learned}
    for name, value in state.items():
        if isinstance(value, dict):
            state[name] = dict(value)
    state["rng_"] = copy.deepcopy(kb.rng_.bit_generator.state)
    return state


def restore(kb: KnowledgeState, state: dict[str, Any], learned: tuple[str, ...]) -> None:
    """Put back a :func:`snapshot` (an empty one: no learned state)."""
    for name in learned:
        if hasattr(kb, name):
            delattr(kb, name)
    for name, value in state.items():
        if name == "rng_":
            kb.rng_ = np.random.default_rng()
            kb.rng_.bit_generator.state = copy.deepcopy(value)
        else:
            setattr(kb, name, dict(value) if isinstance(value, dict) else value)
