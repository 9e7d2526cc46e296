"""The numba kernels of :mod:`sb3_xdomain.envs.compiled`: whole rollouts of the six domains in nopython mode.

What is compiled: a linear-Gaussian policy's rollout of ``horizon`` steps on ``rows`` copies of a system —
features ``x = (obs, 1?)``, actions ``a = Θ x + σ ε`` (the sampled, unclipped ones the likelihood needs), clipping
to the action bounds, the reward ``-w_x ||obs|| - w_a ||a_clipped||`` on the state the step starts from, and the
step itself: the one-step matrices ``(A_d, B_d)`` of the linear domains (SM, DM, Bike, HC, per row when stacked by
:func:`~sb3_xdomain.envs.stack_tasks`) in :func:`linear_rollout`, or ``substeps`` RK4/Euler steps of the
cart-poles' equations of motion in :func:`nonlinear_rollout`. The start states and the noise ``ε`` are drawn in
numpy by the caller, as the numpy loop draws them, so a seed's random numbers do not change.

The kernels repeat the numpy code's operations in its order (``affine_rows``' column sums, ``sin_cos``' half-angle
tangent, the RK4 stages, the goal offsets of ``batch_step``; the cart-poles' equations of motion after the sines and
cosines, :func:`cart_pole_accelerations` and :func:`double_cart_pole_accelerations`, are one function for both, which
``cartpole.py`` calls on arrays), so trajectories agree with the numpy loop to rounding:
the policy's dot product (``einsum``'s summation order), ``tan`` (numpy's SIMD kernel against libm's) and the
rewards' norms (see ``_SQUARES_LOW``) may differ in the last bit or two. Stable closed loops keep it at that (the
tests hold them to ``rtol = atol = 1e-9``); a chaotic one — a double cart-pole driven hard into its force bounds —
amplifies it after tens of steps, as it would between two numpy builds. Every row is computed independently, so
a row's result does not depend on the batch size or on the tasks it is stacked with.

Both kernels keep the rows' observations and clipped actions component-major (``z[k, i]``: coordinate ``k`` of
``(x, u)`` in row ``i``) and share the per-step helpers that do not depend on the dynamics: the features, the
policies' actions (:func:`_act`) and the goal offsets. This module imports nothing of the package, so the
environments can import its equations of motion.

Compiled code is cached next to this file (``cache=True``) where that folder (or numba's user-wide cache folder)
is writable; elsewhere each process compiles once, on its first rollout (a few seconds). Numba's cache checks
only the file of the function it compiled, so everything a kernel calls lives in this file.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

try:
    import numba
except ImportError:  # numba is a dependency, but the numpy path keeps the package usable without it
    numba = None

#: The kinds of system of :func:`nonlinear_rollout`.
CART_POLE, DOUBLE_CART_POLE = 1, 2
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


# ----------------------------------------------------------------------------------------------------------------
# Kernels, in the operation order of the numpy implementation. The helpers called per row and step take and return
# scalars only, or are inlined: an array passed to a numba function costs atomic reference-count updates per call,
# more than the arithmetic of a step of the linear domains.
# ----------------------------------------------------------------------------------------------------------------
@_jit(inline=True)
def _sin_cos(angle: float) -> tuple[float, float]:  # pragma: no cover - compiled
    # numerics.sin_cos: both from t = tan(θ/2), with its operations in its order
    t = math.tan(0.5 * angle)
    cos = t * t
    inverse = 1.0 / (cos + 1.0)
    cos = (1.0 - cos) * inverse
    return (t + t) * inverse, cos


# The equations of motion of the cart-poles, after the sines and cosines: plain elementwise arithmetic, so that the
# numpy methods (``CartPoleEnv._derivatives``, on arrays of rows) and the kernels (compiled, on scalars) run the
# same operations in the same order. They live here, not in cartpole.py, because numba's cache (``cache=True``)
# checks only the file of the function it compiled: a change elsewhere would leave stale kernels behind.
def cart_pole_accelerations(
    x_dot: Any, sin: Any, cos: Any, theta_dot: Any, force: Any, big_m: Any, m: Any, half: Any, d: Any, g: Any
) -> tuple[Any, Any]:
    """
    ``(ẍ, θ̈)`` of the cart-pole (see :class:`~sb3_xdomain.envs.CartPoleEnv`), elementwise in numbers or arrays.

    :param x_dot: cart velocity ẋ.
    :param sin: ``sin θ`` of the pole angle.
    :param cos: ``cos θ``.
    :param theta_dot: pole angular velocity θ̇.
    :param force: the (clipped) force on the cart.
    :param big_m: cart mass.
    :param m: pole mass.
    :param half: half the pole length (hinge to the pole's centre of mass).
    :param d: cart friction.
    :param g: gravity.
    """
    # mass matrix [[a11, a12], [a12, a22]] and right-hand side (r1, r2) of Lagrange's equations
    a11 = big_m + m
    a12 = (m * half) * cos
    a22 = (4.0 / 3.0) * m * half * half
    r1 = force - d * x_dot + (m * half) * theta_dot * theta_dot * sin
    r2 = (m * g * half) * sin
    det = a11 * a22 - a12 * a12
    return (a22 * r1 - a12 * r2) / det, (a11 * r2 - a12 * r1) / det


def double_cart_pole_accelerations(
    x_dot: Any, s1: Any, c1: Any, w1: Any, s2: Any, c2: Any, w2: Any, force: Any, constants: tuple[Any, ...]
) -> tuple[Any, Any, Any]:
    """
    ``(ẍ, θ̈₁, θ̈₂)`` of the double cart-pole (see :class:`~sb3_xdomain.envs.DoubleCartPoleEnv`), elementwise.

    :param x_dot: cart velocity ẋ.
    :param s1: ``sin θ₁``; ``c1``: ``cos θ₁``; ``w1``: θ̇₁; likewise ``s2``, ``c2``, ``w2`` for pole 2.
    :param force: the (clipped) force on the cart.
    :param constants: ``DoubleCartPoleEnv._precompute``'s ``(_d11, _c1, _c2, _d22, _d33, _c12, _g1, _g2)`` and the
        cart friction ``damping`` (:data:`DOUBLE_CART_POLE_CONSTANTS`).
    """
    a, m1, m2, e, i, m12, g1, g2, damping = constants
    s12 = s1 * c2 - c1 * s2  # sin(θ₁ - θ₂)
    c12 = c1 * c2 + s1 * s2  # cos(θ₁ - θ₂)
    # symmetric mass matrix [[a, b, c], [b, e, f], [c, f, i]]
    b = m1 * c1
    c = m2 * c2
    f = m12 * c12
    r1 = force - damping * x_dot + m1 * w1 * w1 * s1 + m2 * w2 * w2 * s2
    r2 = g1 * s1 - m12 * w2 * w2 * s12
    r3 = g2 * s2 + m12 * w1 * w1 * s12
    # Cramer's rule with the cofactors of the symmetric matrix (elementwise, so exact row by row)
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


#: The attributes of a :class:`~sb3_xdomain.envs.DoubleCartPoleEnv` that :func:`double_cart_pole_accelerations`
#: takes as ``constants``, in order.
DOUBLE_CART_POLE_CONSTANTS: tuple[str, ...] = ("_d11", "_c1", "_c2", "_d22", "_d33", "_c12", "_g1", "_g2", "damping")

_cart_pole_physics = _jit(inline=True)(cart_pole_accelerations)
_double_cart_pole_physics = _jit(inline=True)(double_cart_pole_accelerations)


@_jit(inline=True)
def _cart_pole_accelerations(
    x_dot: float, theta: float, theta_dot: float, force: float, big_m: float, m: float, length: float, d: float,
    g: float,
) -> tuple[float, float]:  # pragma: no cover - compiled
    # CartPoleEnv._derivatives: (ẍ, θ̈); the other two derivatives are ẋ and θ̇ themselves
    sin, cos = _sin_cos(theta)
    return _cart_pole_physics(x_dot, sin, cos, theta_dot, force, big_m, m, 0.5 * length, d, g)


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
    return _double_cart_pole_physics(x_dot, s1, c1, w1, s2, c2, w2, force, (a, m1, m2, e, i, m12, g1, g2, damping))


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


@_jit(inline=True)
def _row_norm(z: np.ndarray, start: int, stop: int, i: int) -> float:  # pragma: no cover - compiled
    """The norm of ``z[start:stop, i]`` (row_norm's, see ``_SQUARES_LOW``), in scalars: for one row at a time.

    It tests the sum of squares itself against the bounds; :func:`_column_norms` (all rows at once, its roots in one
    SIMD loop) tests the square of the root. The two differ only where the sum lies within an ulp or two of a bound,
    and then by at most an ulp of the norm (the same bound as against row_norm).
    """
    if stop - start == 1:
        return abs(z[start, i])
    squares = 0.0
    for j in range(start, stop):
        squares += z[j, i] * z[j, i]
    if _SQUARES_LOW < squares < _SQUARES_HIGH:
        return math.sqrt(squares)
    # row_norm itself: hypot folded over the coordinates in order
    norm = math.hypot(z[start, i], z[start + 1, i])
    for j in range(start + 2, stop):
        norm = math.hypot(norm, z[j, i])
    return norm


@_jit(inline=True)
def _rollout_arrays(
    observations: np.ndarray, noise: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:  # pragma: no cover - compiled
    """The arrays a rollout fills — features ``(rows, horizon, n_x)``, sampled actions ``(rows, horizon, n_a)`` and
    rewards ``(rows, horizon)`` —, ``z`` ``(n_obs + n_a, rows)`` holding the observations (component-major) and
    room for the clipped actions, and the rows of each policy, ``rows / K`` (the arguments of :func:`rollout`)."""
    rows, n_obs = observations.shape
    horizon, n_a = noise.shape[0], noise.shape[2]
    features = np.empty((rows, horizon, weights.shape[2]))
    actions = np.empty((rows, horizon, n_a))
    rewards = np.empty((rows, horizon))
    z = np.empty((n_obs + n_a, rows))
    for j in range(n_obs):
        for i in range(rows):
            z[j, i] = observations[i, j]
    return features, actions, rewards, z, rows // weights.shape[0]


@_jit(inline=True)
def _act(
    t: int, z: np.ndarray, features: np.ndarray, actions: np.ndarray, noise: np.ndarray, weights: np.ndarray,
    sigma: float, use_bias: bool, low: np.ndarray, high: np.ndarray, per_policy: int,
) -> None:  # pragma: no cover - compiled
    """Step ``t`` of the policies: the features ``x = (z[:n_obs], 1?)``, the sampled actions ``Θ x + σ ε`` and, into
    ``z[n_obs:]``, the clipped ones, each policy ``k`` on its block of rows (``k N … (k + 1) N - 1``)."""
    n_a = noise.shape[2]
    n_obs = z.shape[0] - n_a
    for i in range(z.shape[1]):
        for j in range(n_obs):
            features[i, t, j] = z[j, i]
        if use_bias:
            features[i, t, n_obs] = 1.0
    # Θ x + σ ε, clipped as np.minimum(np.maximum(a, low), high)
    for k in range(weights.shape[0]):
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


@_jit(inline=True)
def _add_to_states(z: np.ndarray, offset: np.ndarray) -> None:  # pragma: no cover - compiled
    """``z[j] += offset[j]`` for the state coordinates ``j``: from observations to absolute states (``goal``) and
    back (``-goal``; ``s - g`` and ``s + (-g)`` are the same floating-point operation)."""
    for j in range(offset.shape[0]):
        for i in range(z.shape[1]):
            z[j, i] += offset[j]


@_jit(inline=True)
def _linear_step(
    z: np.ndarray, following: np.ndarray, positions: np.ndarray, coefficients: np.ndarray
) -> None:  # pragma: no cover - compiled
    """``z[:n_obs] = A_d x + B_d u`` of the (absolute) states and clipped actions in ``z``, as ``affine_rows`` sums
    it (the arguments of :func:`linear_rollout`; ``following`` ``(n_obs, rows)`` is scratch)."""
    n_obs, rows = following.shape
    per_row = coefficients.shape[2] > 1
    for r in range(n_obs):
        for i in range(rows):
            following[r, i] = 0.0  # A_d = 0 and B_d = 0 (no columns)
        for c in range(positions.shape[0]):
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
        for i in range(rows):
            z[j, i] = following[j, i]


@_jit
def linear_rollout(
    observations: np.ndarray, noise: np.ndarray, weights: np.ndarray, sigma: float, use_bias: bool, low: np.ndarray,
    high: np.ndarray, state_cost_weight: float, action_cost_weight: float, goal: np.ndarray, zero_goal: bool,
    positions: np.ndarray, coefficients: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The rollout of a :class:`~sb3_xdomain.envs.LinearControlEnv`: ``x' = A_d x + B_d u`` as ``affine_rows``
    sums it.

    Component-major, like ``affine_rows``: each operation is a loop over contiguous rows without calls, which the
    compiler turns into SIMD instructions.

    :param observations: ``(rows, n_obs)`` the start observations; ``noise``, ``weights``, ``sigma`` and
        ``use_bias`` as in :func:`~sb3_xdomain.envs.compiled.rollout`.
    :param low: ``(n_a,)`` the lower action bounds; ``high`` the upper ones.
    :param goal: ``(n_obs,)`` the goal state (observations are ``x - goal``); ``zero_goal``: whether it is 0.
    :param positions: ``(c,)`` each column's coordinate in ``(x, u)``: ``j`` for column ``j`` of ``A_d``,
        ``state_dim + j`` for column ``j`` of ``B_d``, in ``affine_rows``' summation order.
    :param coefficients: ``(c, state_dim, p)`` the columns, for every row (``p = rows``) or for all (``p = 1``).
    :return: features ``(rows, horizon, n_x)``, sampled actions ``(rows, horizon, n_a)``, rewards ``(rows, horizon)``.
    """
    features, actions, rewards, z, per_policy = _rollout_arrays(observations, noise, weights)
    n_obs, rows = observations.shape[1], observations.shape[0]
    following = np.empty((n_obs, rows))
    norms = np.empty(rows)
    minus_goal = -goal
    for t in range(noise.shape[0]):
        _act(t, z, features, actions, noise, weights, sigma, use_bias, low, high, per_policy)
        # the rewards, on the observations and the clipped actions (rewards = -w_x |x| - w_a |a|, as batch_step)
        _column_norms(z, 0, n_obs, norms)
        for i in range(rows):
            rewards[i, t] = (-state_cost_weight) * norms[i]
        _column_norms(z, n_obs, z.shape[0], norms)
        for i in range(rows):
            rewards[i, t] -= action_cost_weight * norms[i]
        # the step, on absolute states
        if not zero_goal:
            _add_to_states(z, goal)
        _linear_step(z, following, positions, coefficients)
        if not zero_goal:
            _add_to_states(z, minus_goal)
    return features, actions, rewards


@_jit
def nonlinear_rollout(
    observations: np.ndarray, noise: np.ndarray, weights: np.ndarray, sigma: float, use_bias: bool, low: np.ndarray,
    high: np.ndarray, state_cost_weight: float, action_cost_weight: float, goal: np.ndarray, zero_goal: bool,
    kind: int, parameters: np.ndarray, dt: float, substeps: int, euler: bool,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """The rollout of a cart-pole (the arguments up to ``zero_goal`` are those of :func:`linear_rollout`).

    Row by row, in scalars: the ``tan`` calls of the equations of motion, not the loops, are the cost here.

    :param kind: :data:`CART_POLE` or :data:`DOUBLE_CART_POLE`.
    :param parameters: ``(p, n)`` the parameters of ``_*_advance``, for every row (``p = rows``) or for all (1).
    :param dt: seconds per step, integrated by ``substeps`` Euler (``euler``) or RK4 steps.
    """
    features, actions, rewards, z, per_policy = _rollout_arrays(observations, noise, weights)
    n_obs, rows = observations.shape[1], observations.shape[0]
    row_parameters = parameters.shape[0] > 1
    minus_goal = -goal
    # Steps outside, rows inside: consecutive rows are independent, so the processor overlaps their arithmetic
    # (a row's own steps form one long dependency chain).
    for t in range(noise.shape[0]):
        _act(t, z, features, actions, noise, weights, sigma, use_bias, low, high, per_policy)
        for i in range(rows):  # the rewards (norms: see _SQUARES_LOW)
            rewards[i, t] = (-state_cost_weight) * _row_norm(z, 0, n_obs, i) - action_cost_weight * _row_norm(
                z, n_obs, z.shape[0], i
            )
        # the step, on absolute states
        if not zero_goal:
            _add_to_states(z, goal)
        for i in range(rows):
            q = i if row_parameters else 0
            if kind == CART_POLE:
                z[0, i], z[1, i], z[2, i], z[3, i] = _cart_pole_advance(
                    z[0, i], z[1, i], z[2, i], z[3, i], z[n_obs, i], parameters[q, 0], parameters[q, 1],
                    parameters[q, 2], parameters[q, 3], parameters[q, 4], dt, substeps, euler,
                )
            else:  # DOUBLE_CART_POLE
                z[0, i], z[1, i], z[2, i], z[3, i], z[4, i], z[5, i] = _double_cart_pole_advance(
                    z[0, i], z[1, i], z[2, i], z[3, i], z[4, i], z[5, i], z[n_obs, i], parameters[q, 0],
                    parameters[q, 1], parameters[q, 2], parameters[q, 3], parameters[q, 4], parameters[q, 5],
                    parameters[q, 6], parameters[q, 7], parameters[q, 8], dt, substeps, euler,
                )
        if not zero_goal:
            _add_to_states(z, minus_goal)
    return features, actions, rewards
