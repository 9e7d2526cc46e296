"""Whole rollouts of the six benchmark domains compiled with numba: one call per batch instead of one per step.

What is compiled: a linear-Gaussian policy's rollout of ``horizon`` steps on ``rows`` copies of a system —
features ``x = (obs, 1?)``, actions ``a = Θ x + σ ε`` (the sampled, unclipped ones the likelihood needs), clipping
to the action bounds, the reward ``-w_x ||obs|| - w_a ||a_clipped||`` on the state the step starts from, and the
step itself: the one-step matrices ``(A_d, B_d)`` of the linear domains (SM, DM, Bike, HC, per row when stacked by
:func:`~sb3_xdomain.envs.stack_tasks`), or ``substeps`` RK4/Euler steps of the cart-poles' equations of motion.
The start states and the noise ``ε`` are drawn in numpy by the caller, as the numpy loop draws them, so a seed's
random numbers do not change.

Why: :meth:`ControlEnv.batch_step` is vectorised over rows, but a rollout calls it (and a dozen numpy operations
around it) once per step, and for batches of a few hundred rows those calls, not the arithmetic, are the cost
(``python -m sb3_xdomain.benchmarks envs`` prints the comparison). A compiled loop over rows and steps runs the
same scalar arithmetic without them.

The kernels repeat the numpy code's operations in its order (``affine_rows``' column sums, ``sin_cos``' half-angle
tangent, the RK4 stages, the goal offsets of ``batch_step``), so trajectories agree with the numpy loop to rounding:
the policy's dot product (``einsum``'s summation order), ``tan`` (numpy's SIMD kernel against libm's) and the
rewards' norms (see ``_SQUARES_LOW``) may differ in the last bit or two. Stable closed loops keep it at that (the
tests hold them to ``rtol = atol = 1e-9``); a chaotic one — a double cart-pole driven hard into its force bounds —
amplifies it after tens of steps, as it would between two numpy builds. Every row is computed independently, so
a row's result does not depend on the batch size or on the tasks it is stacked with.

How the path is chosen: :func:`rollout` returns ``None`` — and the samplers run their numpy loop over
``batch_step`` — when numba is not installed (or ``NUMBA_DISABLE_JIT`` is set), when the environment variable
``SB3_XDOMAIN_COMPILED`` is ``0`` (or ``false``/``no``/``off``: set it to disable the compiled rollouts), or when
the system is not one the kernels know: one of the six domains, or a :class:`LinearControlEnv` of the user's,
that overrides none of the methods the kernels stand in for (``batch_step``, ``_advance``, ``_integrate``,
``_derivatives``, ``_precompute``, ``_stack_parameters``). A subclass that changes the physics thus keeps its own
code instead of silently getting its parent's kernel.

Compiled code is cached next to this file (``cache=True``) where that folder (or numba's user-wide cache folder)
is writable; elsewhere each process compiles once, on its first rollout (a few seconds).
"""

from __future__ import annotations

import math
import os
import weakref
from collections.abc import Callable
from typing import Any

import numpy as np

from .cartpole import CartPoleEnv, DoubleCartPoleEnv
from .core import ControlEnv, LinearControlEnv

try:
    import numba
except ImportError:  # numba is a dependency, but the numpy path keeps the package usable without it
    numba = None

#: The environment variable that turns the compiled rollouts off (``0``, ``false``, ``no`` or ``off``).
ENV_VAR = "SB3_XDOMAIN_COMPILED"
_OFF_VALUES = frozenset({"0", "false", "no", "off"})

#: The methods a kernel stands in for: a system whose class overrides any of them is left to the numpy loop.
KERNEL_METHODS: tuple[str, ...] = (
    "batch_step", "_advance", "_integrate", "_derivatives", "_precompute", "_stack_parameters",
)

# The nonlinear kernel's kinds of system.
_CART_POLE, _DOUBLE_CART_POLE = 1, 2
# The norms in the rewards: √(Σ x_j²) where the sum of squares can neither have overflowed nor lost a term to
# underflow — within an ulp or two of row_norm's hypot fold, at a fraction of the cost of the libm calls (the
# rewards never feed back into the dynamics, so the difference stays at that) — and row_norm's fold elsewhere,
# which keeps its results for huge, tiny, infinite and NaN coordinates.
_SQUARES_LOW, _SQUARES_HIGH = 1e-290, 1e300


def _jit(function: Callable | None = None, *, inline: bool = False) -> Any:
    """``numba.njit`` with an on-disk cache where one can be written, without one elsewhere; as is without numba.

    :param inline: inline the function into its callers at numba's level (the small per-step helpers: a call
        per row and step would cost more than their arithmetic).
    """
    if function is None:
        return lambda f: _jit(f, inline=inline)
    if numba is None:
        return function
    options = {"inline": "always"} if inline else {}
    try:
        return numba.njit(cache=True, **options)(function)
    except RuntimeError:  # "no locator available": neither this folder nor a user cache folder is writable
        return numba.njit(cache=False, **options)(function)


def available() -> bool:
    """Whether :func:`rollout` may compile: numba is importable and ``SB3_XDOMAIN_COMPILED`` does not turn it off
    (nor does ``NUMBA_DISABLE_JIT``: the kernels run as plain Python then, far slower than the numpy loop)."""
    return (
        numba is not None
        and not numba.config.DISABLE_JIT
        and os.environ.get(ENV_VAR, "1").strip().lower() not in _OFF_VALUES
    )


# ----------------------------------------------------------------------------------------------------------------
# Kernels, in the operation order of the numpy implementation. The helpers called per row and step take and return
# scalars only: an array passed to a numba function costs atomic reference-count updates per call, more than the
# arithmetic of a step of the linear domains.
# ----------------------------------------------------------------------------------------------------------------
@_jit(inline=True)
def _sin_cos(angle: float) -> tuple[float, float]:  # pragma: no cover - compiled
    # core.sin_cos: both from t = tan(θ/2), with its operations in its order
    t = math.tan(0.5 * angle)
    cos = t * t
    inverse = 1.0 / (cos + 1.0)
    cos = (1.0 - cos) * inverse
    return (t + t) * inverse, cos


@_jit(inline=True)
def _cart_pole_accelerations(
    x_dot: float, theta: float, theta_dot: float, force: float, big_m: float, m: float, length: float, d: float,
    g: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    # CartPoleEnv._derivatives: (ẍ, θ̈); the other two derivatives are ẋ and θ̇ themselves
    half = 0.5 * length
    sin, cos = _sin_cos(theta)
    a11 = big_m + m
    a12 = (m * half) * cos
    a22 = (4.0 / 3.0) * m * half * half
    r1 = force - d * x_dot + (m * half) * theta_dot * theta_dot * sin
    r2 = (m * g * half) * sin
    det = a11 * a22 - a12 * a12
    return (a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det


@_jit
def _cart_pole_advance(
    x: float, v: float, theta: float, w: float, force: float, big_m: float, m: float, length: float, d: float,
    g: float, dt: float, substeps: int, euler: bool,
) -> tuple[float, float, float, float]:  # pragma: no cover - compiled
    # ControlEnv._integrate on CartPoleEnv._derivatives; stage i's derivative is (v_i, a_i, w_i, b_i)
    h = dt / substeps
    for _ in range(substeps):
        a1, b1 = _cart_pole_accelerations(v, theta, w, force, big_m, m, length, d, g)
        if euler:
            x, v, theta, w = x + h * v, v + h * a1, theta + h * w, w + h * b1
            continue
        hh = 0.5 * h  # (the stages' positions never enter the derivatives)
        v2, w2 = v + hh * a1, w + hh * b1
        a2, b2 = _cart_pole_accelerations(v2, theta + hh * w, w2, force, big_m, m, length, d, g)
        v3, w3 = v + hh * a2, w + hh * b2
        a3, b3 = _cart_pole_accelerations(v3, theta + hh * w2, w3, force, big_m, m, length, d, g)
        v4, w4 = v + h * a3, w + h * b3
        a4, b4 = _cart_pole_accelerations(v4, theta + h * w3, w4, force, big_m, m, length, d, g)
        sixth = h / 6.0
        x = x + sixth * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        theta = theta + sixth * (w + 2.0 * w2 + 2.0 * w3 + w4)
        w = w + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return x, v, theta, w


@_jit(inline=True)
def _double_cart_pole_accelerations(
    x_dot: float, t1: float, w1: float, t2: float, w2: float, force: float, a: float, m1: float, m2: float,
    e: float, i: float, m12: float, g1: float, g2: float, damping: float,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    # DoubleCartPoleEnv._derivatives: (ẍ, θ̈₁, θ̈₂) with its _precompute constants
    # (a, m1, m2, e, i, m12, g1, g2) = (_d11, _c1, _c2, _d22, _d33, _c12, _g1, _g2)
    s1, c1 = _sin_cos(t1)
    s2, c2 = _sin_cos(t2)
    s12 = s1 * c2 - c1 * s2  # sin(θ₁ - θ₂)
    c12 = c1 * c2 + s1 * s2  # cos(θ₁ - θ₂)
    b = m1 * c1
    c = m2 * c2
    f = m12 * c12
    r1 = force - damping * x_dot + m1 * w1 * w1 * s1 + m2 * w2 * w2 * s2
    r2 = g1 * s1 - m12 * w2 * w2 * s12
    r3 = g2 * s2 + m12 * w1 * w1 * s12
    k11 = e * i - f * f
    k12 = c * f - b * i
    k13 = b * f - c * e
    k22 = a * i - c * c
    k23 = b * c - a * f
    k33 = a * e - b * b
    inverse_det = 1.0 / (a * k11 + b * k12 + c * k13)
    return (
        (k11 * r1 + k12 * r2 + k13 * r3) * inverse_det,
        (k12 * r1 + k22 * r2 + k23 * r3) * inverse_det,
        (k13 * r1 + k23 * r2 + k33 * r3) * inverse_det,
    )


@_jit
def _double_cart_pole_advance(
    x: float, v: float, t1: float, w1: float, t2: float, w2: float, force: float, a: float, m1: float, m2: float,
    e: float, i: float, m12: float, g1: float, g2: float, damping: float, dt: float, substeps: int, euler: bool,
) -> tuple[float, float, float, float, float, float]:  # pragma: no cover - compiled
    # ControlEnv._integrate on DoubleCartPoleEnv._derivatives; stage k's derivative is (v_k, a_k, p_k, b_k, q_k, c_k)
    h = dt / substeps
    for _ in range(substeps):
        a1, b1, c1 = _double_cart_pole_accelerations(v, t1, w1, t2, w2, force, a, m1, m2, e, i, m12, g1, g2, damping)
        if euler:
            x, v, t1, w1, t2, w2 = x + h * v, v + h * a1, t1 + h * w1, w1 + h * b1, t2 + h * w2, w2 + h * c1
            continue
        hh = 0.5 * h  # (the stages' positions never enter the derivatives)
        v2, p2, q2 = v + hh * a1, w1 + hh * b1, w2 + hh * c1
        a2, b2, c2 = _double_cart_pole_accelerations(
            v2, t1 + hh * w1, p2, t2 + hh * w2, q2, force, a, m1, m2, e, i, m12, g1, g2, damping
        )
        v3, p3, q3 = v + hh * a2, w1 + hh * b2, w2 + hh * c2
        a3, b3, c3 = _double_cart_pole_accelerations(
            v3, t1 + hh * p2, p3, t2 + hh * q2, q3, force, a, m1, m2, e, i, m12, g1, g2, damping
        )
        v4, p4, q4 = v + h * a3, w1 + h * b3, w2 + h * c3
        a4, b4, c4 = _double_cart_pole_accelerations(
            v4, t1 + h * p3, p4, t2 + h * q3, q4, force, a, m1, m2, e, i, m12, g1, g2, damping
        )
        sixth = h / 6.0
        x = x + sixth * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v = v + sixth * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        t1 = t1 + sixth * (w1 + 2.0 * p2 + 2.0 * p3 + p4)
        w1 = w1 + sixth * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        t2 = t2 + sixth * (w2 + 2.0 * q2 + 2.0 * q3 + q4)
        w2 = w2 + sixth * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
    return x, v, t1, w1, t2, w2


@_jit
def _column_norms(z: np.ndarray, start: int, stop: int, out: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out[i]`` = the norm of ``z[start:stop, i]`` (row_norm's, see ``_SQUARES_LOW``) for every column ``i``."""
    for i in range(z.shape[1]):
        out[i] = z[start, i] * z[start, i]
    for j in range(start + 1, stop):
        for i in range(z.shape[1]):
            out[i] += z[j, i] * z[j, i]
    for i in range(z.shape[1]):  # (a loop without branches or calls: SIMD)
        out[i] = math.sqrt(out[i])
    for i in range(z.shape[1]):
        squares = out[i] * out[i]
        if stop - start > 1 and _SQUARES_LOW < squares < _SQUARES_HIGH:
            continue
        # row_norm itself: |x| of one coordinate, else hypot folded over the coordinates in order
        norm = abs(z[start, i])
        if stop - start > 1:
            norm = math.hypot(z[start, i], z[start + 1, i])
            for j in range(start + 2, stop):
                norm = math.hypot(norm, z[j, i])
        out[i] = norm


@_jit
def _linear_rollout(
    observations: np.ndarray,
    noise: np.ndarray,
    weights: np.ndarray,
    sigma: float,
    use_bias: bool,
    low: np.ndarray,
    high: np.ndarray,
    state_cost_weight: float,
    action_cost_weight: float,
    goal: np.ndarray,
    zero_goal: bool,
    positions: np.ndarray,
    coefficients: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The rollout of a :class:`LinearControlEnv`: ``x' = A_d x + B_d u`` as ``affine_rows`` sums it.

    Component-major, like ``affine_rows``: ``z[k]`` holds coordinate ``k`` of ``(x, u)`` for every row, so each
    operation is a loop over contiguous rows without calls, which the compiler turns into SIMD instructions.

    :param positions: ``(c,)`` each column's coordinate in ``(x, u)``: ``j`` for column ``j`` of ``A_d``,
        ``state_dim + j`` for column ``j`` of ``B_d``, in ``affine_rows``' summation order.
    :param coefficients: ``(c, state_dim, p)`` the columns, for every row (``p = rows``) or for all (``p = 1``).
    """
    rows, n_obs = observations.shape
    horizon, n_a = noise.shape[0], noise.shape[2]
    n_policies, n_x = weights.shape[0], weights.shape[2]
    per_policy = rows // n_policies
    n_columns = positions.shape[0]
    per_row = coefficients.shape[2] > 1
    features = np.empty((rows, horizon, n_x))
    actions = np.empty((rows, horizon, n_a))
    rewards = np.empty((rows, horizon))
    z = np.empty((n_obs + n_a, rows))  # (observation, clipped action), then (absolute state, clipped action)
    following = np.empty((n_obs, rows))
    norms = np.empty(rows)
    for j in range(n_obs):
        for i in range(rows):
            z[j, i] = observations[i, j]
    for t in range(horizon):
        for i in range(rows):
            for j in range(n_obs):
                features[i, t, j] = z[j, i]
            if use_bias:
                features[i, t, n_obs] = 1.0
        # the policies, each on its block of rows: Θ x + σ ε, clipped as np.minimum(np.maximum(a, low), high)
        for k in range(n_policies):
            for a in range(n_a):
                lo, hi = low[a], high[a]
                for i in range(k * per_policy, (k + 1) * per_policy):
                    mean = weights[k, a, 0] * z[0, i]
                    for j in range(1, n_obs):
                        mean += weights[k, a, j] * z[j, i]
                    if use_bias:
                        mean += weights[k, a, n_obs] * 1.0
                    value = mean + sigma * noise[t, i, a]
                    actions[i, t, a] = value
                    z[n_obs + a, i] = lo if value < lo else (hi if value > hi else value)  # NaN stays NaN
        # the rewards, on the observations and the clipped actions (rewards = -w_x |x| - w_a |a|, as batch_step)
        _column_norms(z, 0, n_obs, norms)
        for i in range(rows):
            rewards[i, t] = (-state_cost_weight) * norms[i]
        _column_norms(z, n_obs, n_obs + n_a, norms)
        for i in range(rows):
            rewards[i, t] -= action_cost_weight * norms[i]
        # the step, on absolute states: affine_rows' column sums
        if not zero_goal:
            for j in range(n_obs):
                for i in range(rows):
                    z[j, i] += goal[j]
        for r in range(n_obs):
            for i in range(rows):
                following[r, i] = 0.0  # A_d = 0 and B_d = 0 (no columns)
            for c in range(n_columns):
                source = positions[c]
                if per_row:
                    if c == 0:
                        for i in range(rows):
                            following[r, i] = coefficients[c, r, i] * z[source, i]
                    else:
                        for i in range(rows):
                            following[r, i] += coefficients[c, r, i] * z[source, i]
                else:
                    coefficient = coefficients[c, r, 0]
                    if c == 0:
                        for i in range(rows):
                            following[r, i] = coefficient * z[source, i]
                    else:
                        for i in range(rows):
                            following[r, i] += coefficient * z[source, i]
        for j in range(n_obs):
            if zero_goal:
                for i in range(rows):
                    z[j, i] = following[j, i]
            else:
                for i in range(rows):
                    z[j, i] = following[j, i] - goal[j]
    return features, actions, rewards


@_jit
def _nonlinear_rollout(
    observations: np.ndarray,
    noise: np.ndarray,
    weights: np.ndarray,
    sigma: float,
    use_bias: bool,
    low: np.ndarray,
    high: np.ndarray,
    state_cost_weight: float,
    action_cost_weight: float,
    goal: np.ndarray,
    zero_goal: bool,
    kind: int,
    parameters: np.ndarray,
    dt: float,
    substeps: int,
    euler: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The rollout of a cart-pole (the arguments up to ``zero_goal`` are those of :func:`_linear_rollout`).

    Row by row, in scalars: the ``tan`` calls of the equations of motion, not the loops, are the cost here.

    :param kind: ``_CART_POLE`` or ``_DOUBLE_CART_POLE``.
    :param parameters: ``(p, n)`` the parameters of ``_*_advance``, for every row (``p = rows``) or for all (1).
    :param dt: seconds per step, integrated by ``substeps`` Euler (``euler``) or RK4 steps.
    """
    rows, n_obs = observations.shape
    horizon, n_a = noise.shape[0], noise.shape[2]
    n_policies, n_x = weights.shape[0], weights.shape[2]
    per_policy = rows // n_policies
    row_parameters = parameters.shape[0] > 1
    features = np.empty((rows, horizon, n_x))
    actions = np.empty((rows, horizon, n_a))
    rewards = np.empty((rows, horizon))
    state = observations.copy()
    joint = np.empty(n_obs + n_a)  # (absolute state, clipped action) of the current row
    policies = np.arange(rows) // per_policy  # each row's policy (an integer division per row and step is slow)
    # Steps outside, rows inside: consecutive rows are independent, so the processor overlaps their arithmetic
    # (a row's own steps form one long dependency chain).
    for t in range(horizon):
        for row in range(rows):
            policy = policies[row]
            # the policy: features x, sampled action Θ x + σ ε, clipped as np.minimum(np.maximum(a, low), high)
            for j in range(n_obs):
                features[row, t, j] = state[row, j]
            if use_bias:
                features[row, t, n_obs] = 1.0
            for a in range(n_a):
                mean = weights[policy, a, 0] * state[row, 0]
                for j in range(1, n_x):
                    mean += weights[policy, a, j] * (state[row, j] if j < n_obs else 1.0)
                value = mean + sigma * noise[t, row, a]
                actions[row, t, a] = value
                if value < low[a]:  # NaN stays NaN, as in numpy
                    value = low[a]
                if value > high[a]:
                    value = high[a]
                joint[n_obs + a] = value
            # the reward on the observation and the clipped action (norms: see _SQUARES_LOW)
            squares = 0.0
            for j in range(n_obs):
                squares += state[row, j] * state[row, j]
            if _SQUARES_LOW < squares < _SQUARES_HIGH:
                norm = math.sqrt(squares)
            else:  # row_norm itself: |x| of one coordinate, else hypot folded over the coordinates in order
                norm = abs(state[row, 0])
                if n_obs > 1:
                    norm = math.hypot(state[row, 0], state[row, 1])
                    for j in range(2, n_obs):
                        norm = math.hypot(norm, state[row, j])
            reward = (-state_cost_weight) * norm
            norm = abs(joint[n_obs])
            if n_a > 1:
                squares = 0.0
                for j in range(n_obs, n_obs + n_a):
                    squares += joint[j] * joint[j]
                if _SQUARES_LOW < squares < _SQUARES_HIGH:
                    norm = math.sqrt(squares)
                else:
                    norm = math.hypot(joint[n_obs], joint[n_obs + 1])
                    for j in range(n_obs + 2, n_obs + n_a):
                        norm = math.hypot(norm, joint[j])
            rewards[row, t] = reward - action_cost_weight * norm
            # the step, on absolute states
            for j in range(n_obs):
                joint[j] = state[row, j] if zero_goal else state[row, j] + goal[j]
            q = row if row_parameters else 0
            if kind == _CART_POLE:
                joint[0], joint[1], joint[2], joint[3] = _cart_pole_advance(
                    joint[0], joint[1], joint[2], joint[3], joint[n_obs], parameters[q, 0], parameters[q, 1],
                    parameters[q, 2], parameters[q, 3], parameters[q, 4], dt, substeps, euler,
                )
            else:  # _DOUBLE_CART_POLE
                joint[0], joint[1], joint[2], joint[3], joint[4], joint[5] = _double_cart_pole_advance(
                    joint[0], joint[1], joint[2], joint[3], joint[4], joint[5], joint[n_obs], parameters[q, 0],
                    parameters[q, 1], parameters[q, 2], parameters[q, 3], parameters[q, 4], parameters[q, 5],
                    parameters[q, 6], parameters[q, 7], parameters[q, 8], dt, substeps, euler,
                )
            for j in range(n_obs):
                state[row, j] = joint[j] if zero_goal else joint[j] - goal[j]
    return features, actions, rewards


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
    """``positions`` and ``coefficients`` of ``_rollout`` from ``system._columns`` (see ``affine_rows``)."""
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


def _nonlinear_parameters(system: ControlEnv) -> tuple[int, np.ndarray]:
    if isinstance(system, DoubleCartPoleEnv):
        names = ("_d11", "_c1", "_c2", "_d22", "_d33", "_c12", "_g1", "_g2", "damping")
        return _DOUBLE_CART_POLE, _per_row([getattr(system, name) for name in names])
    names = ("cart_mass", "pole_mass", "pole_length", "damping", "gravity")
    return _CART_POLE, _per_row([getattr(system, name) for name in names])


def kernel_for(system: Any) -> str | None:
    """The kernel that simulates ``system`` exactly as its ``batch_step`` does: ``"linear"``, ``"cartpole"``,
    ``"double_cartpole"``, or ``None`` when the kernels do not know it (see the module docstring).

    Independent of whether numba is available (see :func:`available`).
    """
    if not isinstance(system, ControlEnv):
        return None
    cls = type(system)
    # The closest class a kernel was written for; the subclass must inherit every method the kernel replaces.
    for known, name in ((DoubleCartPoleEnv, "double_cartpole"), (CartPoleEnv, "cartpole"),
                        (LinearControlEnv, "linear")):
        if issubclass(cls, known):
            if all(getattr(cls, method) is getattr(known, method) for method in KERNEL_METHODS):
                return name
            return None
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
    bounds[0], bounds[1] = system._clip_bounds  # scalars or arrays (see ControlEnv._setup)
    common = (
        observations, noise, weights, float(sigma), bool(use_bias), bounds[0], bounds[1],
        float(system.state_cost_weight), float(system.action_cost_weight), _c_array(system.goal),
        bool(system._zero_goal),
    )
    if kernel == "linear":
        return _linear_rollout(*common, *_linear_columns(system))
    kind, parameters = _nonlinear_parameters(system)
    return _nonlinear_rollout(
        *common, kind, parameters, float(system.dt), int(system.substeps), system.integrator == "euler"
    )
