"""Whole rollouts of the six benchmark domains compiled with numba: one call per batch instead of one per step.

:func:`rollout` rolls linear-Gaussian policies out on a system with the kernels of :mod:`.kernels` (what they
compute, and how closely they follow the numpy loop, is said there); this module chooses the kernel and packs the
system's parameters for it.

Why: :meth:`ControlEnv.batch_step` is vectorised over rows, but a rollout calls it (and a dozen numpy operations
around it) once per step, and for batches of a few hundred rows those calls, not the arithmetic, are the cost
(``python -m sb3_xdomain.benchmarks envs`` prints the comparison). A compiled loop over rows and steps runs the
same scalar arithmetic without them.

How the path is chosen: :func:`rollout` returns ``None`` — and the samplers run their numpy loop over
``batch_step`` — when numba is not installed (or ``NUMBA_DISABLE_JIT`` is set), when the environment variable
``SB3_XDOMAIN_COMPILED`` is ``0`` (or ``false``/``no``/``off``: set it to disable the compiled rollouts), or when
the system is not one the kernels know (:func:`kernel_for`): a class that declares a kernel in its
``compiled_kernel`` attribute — the six domains, and any :class:`LinearControlEnv` of the user's — and whose
subclass overrides none of the methods the kernels stand in for (``batch_step``, ``_advance``, ``_integrate``,
``_derivatives``, ``_precompute``, ``_stack_parameters``). A subclass that changes the physics thus keeps its own
code instead of silently getting its parent's kernel.

Compiled code is cached next to :mod:`.kernels` (``cache=True``) where that folder (or numba's user-wide cache
folder) is writable; elsewhere each process compiles once, on its first rollout (a few seconds).
"""

from __future__ import annotations

import os
import weakref
from typing import Any

import numpy as np

from .core import ControlEnv, LinearControlEnv
from .kernels import (
    CART_POLE,
    DOUBLE_CART_POLE,
    DOUBLE_CART_POLE_CONSTANTS,
    cart_pole_accelerations,
    double_cart_pole_accelerations,
    linear_rollout,
    nonlinear_rollout,
    numba,
)

__all__ = [
    "DOUBLE_CART_POLE_CONSTANTS",
    "ENV_VAR",
    "KERNELS",
    "KERNEL_METHODS",
    "available",
    "cart_pole_accelerations",
    "double_cart_pole_accelerations",
    "kernel_for",
    "rollout",
]

#: The environment variable that turns the compiled rollouts off (``0``, ``false``, ``no`` or ``off``).
ENV_VAR = "SB3_XDOMAIN_COMPILED"
_OFF_VALUES = frozenset({"0", "false", "no", "off"})

#: The kernels a class may name in its ``compiled_kernel`` attribute (see :func:`kernel_for`).
KERNELS: tuple[str, ...] = ("linear", "cartpole", "double_cartpole")

#: The methods a kernel stands in for: a system whose class overrides any of them is left to the numpy loop.
KERNEL_METHODS: tuple[str, ...] = (
    "batch_step", "_advance", "_integrate", "_derivatives", "_precompute", "_stack_parameters",
)


def available() -> bool:
    """Whether :func:`rollout` may compile: numba is importable and ``SB3_XDOMAIN_COMPILED`` does not turn it off
    (nor does ``NUMBA_DISABLE_JIT``: the kernels run as plain Python then, far slower than the numpy loop)."""
    return (
        numba is not None
        and not numba.config.DISABLE_JIT
        and os.environ.get(ENV_VAR, "1").strip().lower() not in _OFF_VALUES
    )


# ----------------------------------------------------------------------------------------------------------------
# Dispatch
# ----------------------------------------------------------------------------------------------------------------
def _per_row(values: list[Any]) -> np.ndarray:
    """``(p, len(values))`` from scalars (``p = 1``) or per-row arrays of a stacked simulator (``p`` rows)."""
    columns = np.broadcast_arrays(*(np.atleast_1d(np.asarray(value, dtype=np.float64)) for value in values))
    return np.ascontiguousarray(np.stack(columns, axis=1))


def _c_array(array: Any) -> np.ndarray:
    """``array`` as a writable C-contiguous float64 array (a kernel is compiled once per array type)."""
    array = np.ascontiguousarray(array, dtype=np.float64)
    return array if array.flags.writeable else array.copy()


#: The kernel's form of each linear system's ``_columns`` (rebuilt when the system gets new columns).
_COLUMNS: weakref.WeakKeyDictionary[ControlEnv, tuple[Any, np.ndarray, np.ndarray]] = weakref.WeakKeyDictionary()


def _linear_columns(system: LinearControlEnv) -> tuple[np.ndarray, np.ndarray]:
    """``positions`` and ``coefficients`` of :func:`.kernels.linear_rollout` from ``system._columns`` (see
    ``affine_rows``)."""
    columns = system._columns  # [(0 for A_d or 1 for B_d, column j, (state_dim, 1 or rows) coefficients)]
    cached = _COLUMNS.get(system)
    if cached is not None and cached[0] is columns:
        return cached[1], cached[2]
    n_obs = system.state_dim
    if columns:
        positions = np.array([source * n_obs + j for source, j, _ in columns], dtype=np.int64)
        coefficients = _c_array(np.stack([c for _, _, c in columns]))  # (c, state_dim, p)
    else:  # A_d = 0 and B_d = 0
        positions, coefficients = np.zeros(0, dtype=np.int64), np.zeros((0, n_obs, 1))
    _COLUMNS[system] = (columns, positions, coefficients)
    return positions, coefficients


def _nonlinear_parameters(system: ControlEnv, kernel: str) -> tuple[int, np.ndarray]:
    """``kind`` and ``parameters`` of :func:`.kernels.nonlinear_rollout` for a cart-pole ``kernel``."""
    if kernel == "double_cartpole":
        return DOUBLE_CART_POLE, _per_row([getattr(system, name) for name in DOUBLE_CART_POLE_CONSTANTS])
    names = ("cart_mass", "pole_mass", "pole_length", "damping", "gravity")
    return CART_POLE, _per_row([getattr(system, name) for name in names])


def kernel_for(system: Any) -> str | None:
    """The kernel that simulates ``system`` exactly as its ``batch_step`` does: ``"linear"``, ``"cartpole"``,
    ``"double_cartpole"``, or ``None`` when the kernels do not know it (see the module docstring).

    The kernel is the ``compiled_kernel`` of the closest class in ``type(system).__mro__`` that sets it in its own
    body (:class:`ControlEnv` sets ``None``; :class:`LinearControlEnv` and the cart-poles name theirs); the system's
    class must inherit every method of :data:`KERNEL_METHODS` from that class unchanged. Independent of whether
    numba is available (see :func:`available`).

    :raises ValueError: when the class names a kernel that is not one of :data:`KERNELS`.
    """
    if not isinstance(system, ControlEnv):
        return None
    cls = type(system)
    owner = next(klass for klass in cls.__mro__ if "compiled_kernel" in vars(klass))  # ControlEnv at the latest
    kernel = vars(owner)["compiled_kernel"]
    if kernel is None:
        return None
    if kernel not in KERNELS:
        raise ValueError(f"{owner.__name__}.compiled_kernel must be None or one of {KERNELS}, got {kernel!r}")
    if all(getattr(cls, method) is getattr(owner, method) for method in KERNEL_METHODS):
        return kernel
    return None


def rollout(
    system: Any,
    observations: np.ndarray,
    noise: np.ndarray,
    weights: np.ndarray,
    sigma: float,
    use_bias: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """
    Roll the linear-Gaussian policies out on ``system`` with a compiled kernel, or return ``None`` when the
    caller should run its numpy loop (see the module docstring).

    Rows share a policy in blocks: rows ``k N … (k + 1) N - 1`` follow ``weights[k]``, ``N = rows / K``.

    :param system: the simulator (an unwrapped :class:`ControlEnv`, possibly from :func:`stack_tasks`).
    :param observations: ``(rows, state_dim)`` start observations (``batch_reset``).
    :param noise: ``(horizon, rows, n_a)`` standard-normal exploration noise.
    :param weights: ``(K, n_a, n_x)`` the policies' weights, ``n_x = state_dim + use_bias``.
    :param sigma: exploration noise σ: ``a = Θ x + σ ε``.
    :param use_bias: whether the features carry a constant 1 after the observation.
    :return: features ``(rows, horizon, n_x)``, sampled (unclipped) actions ``(rows, horizon, n_a)`` and rewards
        ``(rows, horizon)``, as the numpy loop over ``batch_step`` computes them (to rounding); or ``None``.
    """
    if not available():
        return None
    kernel = kernel_for(system)
    if kernel is None:
        return None
    observations, noise, weights = _c_array(observations), _c_array(noise), _c_array(weights)
    if observations.ndim != 2 or noise.ndim != 3 or weights.ndim != 3:
        return None  # the numpy loop raises the explanatory error
    rows, n_obs = observations.shape
    n_policies, n_a, n_x = weights.shape
    if (
        n_obs != system.state_dim
        or n_a != system.action_dim
        or n_x != n_obs + bool(use_bias)
        or noise.shape[1:] != (rows, n_a)
        or n_policies < 1
        or rows % n_policies
        or (system._row_count is not None and rows != system._row_count)
    ):
        return None  # the numpy loop raises the explanatory error
    if noise.shape[0] == 0:
        return np.empty((rows, 0, n_x)), np.empty((rows, 0, n_a)), np.empty((rows, 0))
    bounds = np.empty((2, n_a))
    bounds[0], bounds[1] = system._clip_bounds  # scalars or arrays (see ControlEnv.__init__)
    common = (
        observations, noise, weights, float(sigma), bool(use_bias), bounds[0], bounds[1],
        float(system.state_cost_weight), float(system.action_cost_weight), _c_array(system.goal),
        bool(system._zero_goal),
    )
    if kernel == "linear":
        return linear_rollout(*common, *_linear_columns(system))
    kind, parameters = _nonlinear_parameters(system, kernel)
    return nonlinear_rollout(
        *common, kind, parameters, float(system.dt), int(system.substeps), system.integrator == "euler"
    )
