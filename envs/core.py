"""The interface every benchmark domain shares: :class:`ControlEnv` and its linear special case.

A domain is a continuous-time system ``ẋ = f(x, u)`` observed relative to a goal state. One environment step
holds the action constant for ``dt`` seconds (zero-order hold) and advances the state with a stated integrator.
The same vectorised code serves ``step()`` (one row) and :meth:`ControlEnv.batch_step` (``n`` rows), so single
and batched simulation agree bit for bit: every operation in the step is elementwise over rows, and the few
matrix-vector products are written as explicit column sums instead of BLAS calls, whose summation order may
depend on the batch size.
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import scipy.linalg
from gymnasium import spaces

ArrayLike = float | Sequence[float] | np.ndarray


# ----------------------------------------------------------------------------------------------------------------
# Argument checking: every error says which argument is wrong, what it was and what is allowed.
# ----------------------------------------------------------------------------------------------------------------
def _as_real(owner: str, name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise ValueError(f"{owner}: `{name}` must be a real number, got {value!r} ({type(value).__name__})")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{owner}: `{name}` must be finite, got {value!r}")
    return value


def check_positive(owner: str, name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ``ValueError`` unless it is a finite number > 0."""
    value = _as_real(owner, name, value)
    if value <= 0.0:
        unit = f" {unit}" if unit else ""
        raise ValueError(f"{owner}: `{name}` must be > 0{unit}, got {value!r}")
    return value


def check_nonnegative(owner: str, name: str, value: Any, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ``ValueError`` unless it is a finite number >= 0."""
    value = _as_real(owner, name, value)
    if value < 0.0:
        unit = f" {unit}" if unit else ""
        raise ValueError(f"{owner}: `{name}` must be >= 0{unit}, got {value!r}")
    return value


def check_interval(owner: str, name: str, value: Any, low: float, high: float, unit: str = "") -> float:
    """Return ``value`` as a float, or raise ``ValueError`` unless ``low < value <= high``."""
    value = _as_real(owner, name, value)
    if not low < value <= high:
        unit = f" {unit}" if unit else ""
        raise ValueError(f"{owner}: `{name}` must lie in ({low}, {high}]{unit}, got {value!r}")
    return value


def check_array(owner: str, name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as a float64 array of ``shape`` (a scalar is broadcast), or raise ``ValueError``."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: `{name}` must be a number or an array of shape {shape}, got {value!r}") from None
    if array.ndim == 0:
        array = np.full(shape, float(array))
    if array.shape != shape:
        raise ValueError(f"{owner}: `{name}` must have shape {shape}, got shape {array.shape} ({value!r})")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{owner}: `{name}` must be finite, got {value!r}")
    return array


# ----------------------------------------------------------------------------------------------------------------
# Row-wise numerics whose result for one row never depends on how many rows there are.
# ----------------------------------------------------------------------------------------------------------------
def row_norm(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of ``x`` (shape ``(n, d)``): ``hypot`` folded over the columns in order."""
    if x.shape[1] == 1:
        return np.abs(x[:, 0])
    norm = np.hypot(x[:, 0], x[:, 1])
    for j in range(2, x.shape[1]):
        norm = np.hypot(norm, x[:, j], out=norm)
    return norm


def sin_cos(angle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sin θ, cos θ)`` elementwise from one tangent of the half angle, ``t = tan(θ/2)``:
    ``sin θ = 2t / (1 + t²)``, ``cos θ = (1 - t²) / (1 + t²)``.

    Why: numpy (2.x, x86-64) runs float64 ``tan`` through SIMD kernels but ``sin`` and ``cos`` through scalar
    code — one ``tan`` of 900 values costs about a third of one ``sin`` where measured (``python -m
    sb3_xdomain.benchmarks curves`` prints the comparison) — and the RK4 stages of the cart-poles need both for
    every row 16 times a step. Within 2 ulp of ``np.sin``/``np.cos`` (tested); at ``θ = ±π`` too, where ``t`` is
    large but finite.
    """
    t = np.tan(0.5 * angle)
    cos = t * t
    inverse = cos + 1.0
    np.divide(1.0, inverse, out=inverse)  # 1 / (1 + t²); in place: the arrays are small, the calls are the cost
    np.subtract(1.0, cos, out=cos)
    cos *= inverse
    t += t
    t *= inverse
    return t, cos


def affine_rows(x: np.ndarray, u: np.ndarray, columns: Sequence[tuple[int, int, np.ndarray]]) -> np.ndarray:
    """``x @ A.T + u @ B.T`` for each row, as an explicit sum over the columns of ``A`` and ``B``.

    :param x: states, shape ``(n, d)``; ``A`` is ``d x d``.
    :param u: actions, shape ``(n, m)``.
    :param columns: the nonzero columns, as ``(0, j, A[:, j:j+1])`` for state column ``j`` and
        ``(1, j, B[:, j:j+1])`` for action column ``j``, in summation order (see :func:`matrix_columns`).
    :return: shape ``(n, k)`` (a transposed view: the sums run along contiguous rows of length ``n``).

    Each entry is ``A[k, 0] x[i, 0] + A[k, 1] x[i, 1] + ...`` summed in the same order whatever ``n`` is,
    which a BLAS product does not promise (see the module docstring).
    """
    sources = (x, u)
    acc: np.ndarray | None = None
    for source, j, coefficients in columns:
        term = coefficients * sources[source][:, j]
        if acc is None:
            acc = term
        else:
            acc += term
    if acc is None:  # A = 0 and B = 0
        return np.zeros_like(x)
    return acc.T


def matrix_columns(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int, np.ndarray]]:
    """The nonzero columns of ``A`` then ``B``, in the form :func:`affine_rows` takes."""
    columns = [(0, j, a[:, j : j + 1].copy()) for j in range(a.shape[1]) if np.any(a[:, j])]
    columns += [(1, j, b[:, j : j + 1].copy()) for j in range(b.shape[1]) if np.any(b[:, j])]
    return columns


def discretize(a: np.ndarray, b: np.ndarray, dt: float, integrator: str) -> tuple[np.ndarray, np.ndarray]:
    """One-step matrices ``(A_d, B_d)`` of ``ẋ = A x + B u`` with ``u`` held constant over ``dt``.

    ``"exact"`` is the zero-order-hold solution ``[[A_d, B_d], [0, I]] = expm(dt [[A, B], [0, 0]])``
    (Van Loan's block trick); ``"rk4"`` is one classical Runge-Kutta step, i.e. the degree-4 Taylor polynomial
    of the exact map; ``"euler"`` is ``(I + dt A, dt B)``, the scheme of the authors' MATLAB code.
    """
    n, m = b.shape
    if integrator == "exact":
        block = np.zeros((n + m, n + m))
        block[:n, :n] = a * dt
        block[:n, n:] = b * dt
        expm = scipy.linalg.expm(block)
        return expm[:n, :n].copy(), expm[:n, n:].copy()
    if integrator == "euler":
        return np.eye(n) + dt * a, dt * b
    if integrator == "rk4":
        ad = np.eye(n)
        term = np.eye(n)
        bd = np.zeros((n, m))
        for k in range(1, 5):
            # term = (dt A)^(k-1) / (k-1)!; B_d collects dt (dt A)^(k-1) B / k!
            bd = bd + dt * term @ b / k
            term = term @ a * dt / k
            ad = ad + term
        return ad, bd
    raise ValueError(f"unknown integrator {integrator!r}; allowed: 'exact', 'rk4', 'euler'")


# ----------------------------------------------------------------------------------------------------------------
# The base class
# ----------------------------------------------------------------------------------------------------------------
class ControlEnv(gym.Env[np.ndarray, np.ndarray]):
    """Base class of the six benchmark domains: a continuous-time control system sampled every ``dt`` seconds.

    Subclasses set the class attributes below, validate their physical parameters, call :meth:`_setup`
    and implement :meth:`_advance` (or inherit it from :class:`LinearControlEnv`).

    Common arguments (every domain accepts them as ``gym.make`` keywords):

    :param action_bound: symmetric bound on the action, a number or one per action dimension; actions are
        clipped to ``[-action_bound, action_bound]`` before they act and before they are charged for.
    :param dt: seconds per environment step (the action is held constant over it).
    :param horizon: steps per episode (the paper: 50). The env reports ``truncated=True`` once it has taken
        ``horizon`` steps; the registered ``TimeLimit`` wrapper (``max_episode_steps=50``) does the same for
        the default horizon, so pass ``max_episode_steps=horizon`` to ``gym.make`` as well when you change it
        (:meth:`sb3_xdomain.envs.TaskSpec.make` does this for you).
    :param state_cost_weight: weight ``w_x`` of ``||x - x_goal||`` in the cost.
    :param action_cost_weight: weight ``w_a`` of ``||a||`` in the cost.
    :param start_mean: mean of the start state ``x_0`` (absolute coordinates, not relative to the goal).
    :param start_std: standard deviation of each start-state coordinate around ``start_mean``.
    :param goal: goal state ``x_goal``; observations are ``x - x_goal``. :meth:`linearize` and
        :meth:`reference_gain` work around the goal with zero action, so they regulate to it exactly only where
        it is an equilibrium (e.g. any cart position; a displaced spring needs a steady force the gain lacks).
    :param integrator: integration scheme of one step (see the domain's docstring for the choices).
    :param substeps: (nonlinear domains) integrator steps per environment step, each of ``dt / substeps``.
    :param render_mode: only ``None`` (the domains do not render).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    #: Short domain name ("SM", "DM", "CP", "DCP", "Bike", "HC").
    domain: ClassVar[str] = ""
    #: Names of the state coordinates, in observation order.
    state_names: ClassVar[tuple[str, ...]] = ()
    #: Names of the action coordinates.
    action_names: ClassVar[tuple[str, ...]] = ()
    #: Integrators the domain accepts; the first is the default.
    integrators: ClassVar[tuple[str, ...]] = ("rk4", "euler")

    state_dim: int
    action_dim: int
    horizon: int
    dt: float
    integrator: str
    substeps: int = 1
    #: Whether :func:`stack_tasks` may step several tasks of the class together: the physics must be elementwise in
    #: the physical parameters (see :meth:`_stack_parameters`). Off unless a domain declares it.
    stackable: ClassVar[bool] = False
    #: Rows a simulator from :func:`stack_tasks` steps (``None``: any number).
    _row_count: int | None = None
    state_cost_weight: float
    action_cost_weight: float
    start_mean: np.ndarray
    start_std: float
    goal: np.ndarray
    action_bound: np.ndarray

    # -- construction ---------------------------------------------------------------------------------------------
    def _setup(
        self,
        *,
        action_bound: ArrayLike,
        dt: float,
        horizon: int,
        state_cost_weight: float,
        action_cost_weight: float,
        start_mean: ArrayLike,
        start_std: float,
        goal: ArrayLike | None,
        integrator: str | None,
        render_mode: str | None,
        unknown: dict[str, Any],
        substeps: int = 1,
    ) -> None:
        """Check and store the arguments common to all domains and build the spaces."""
        owner = type(self).__name__
        if unknown:
            kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
            valid = [
                name
                for name, p in inspect.signature(type(self).__init__).parameters.items()
                if name != "self" and p.kind in kinds
            ]
            raise ValueError(
                f"{owner}: unknown keyword argument(s) {', '.join(repr(k) for k in sorted(unknown))}; "
                f"valid arguments are: {', '.join(valid)}"
            )
        if render_mode is not None:
            raise ValueError(
                f"{owner}: `render_mode` must be None (the benchmark domains do not render), got {render_mode!r}"
            )
        self.render_mode = None
        self.state_dim = len(self.state_names)
        self.action_dim = len(self.action_names)
        self.dt = check_positive(owner, "dt", dt, "s")
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ValueError(f"{owner}: `horizon` must be an integer >= 1, got {horizon!r}")
        self.horizon = int(horizon)
        self.state_cost_weight = check_nonnegative(owner, "state_cost_weight", state_cost_weight)
        self.action_cost_weight = check_nonnegative(owner, "action_cost_weight", action_cost_weight)
        self.start_mean = check_array(owner, "start_mean", start_mean, (self.state_dim,))
        self.start_std = check_nonnegative(owner, "start_std", start_std)
        self.goal = np.zeros(self.state_dim) if goal is None else check_array(owner, "goal", goal, (self.state_dim,))
        self.action_bound = check_array(owner, "action_bound", action_bound, (self.action_dim,))
        if np.any(self.action_bound <= 0.0):
            raise ValueError(f"{owner}: `action_bound` must be > 0, got {action_bound!r}")
        if np.all(self.action_bound == self.action_bound[0]):
            bound = float(self.action_bound[0])
            self._clip_bounds: tuple[Any, Any] = (-bound, bound)
        else:
            self._clip_bounds = (-self.action_bound, self.action_bound.copy())
        self._zero_goal = not np.any(self.goal)
        integrator = self.integrators[0] if integrator is None else integrator
        if integrator not in self.integrators:
            raise ValueError(
                f"{owner}: `integrator` must be one of {', '.join(map(repr, self.integrators))}, got {integrator!r}"
            )
        self.integrator = integrator
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise ValueError(f"{owner}: `substeps` must be an integer >= 1, got {substeps!r}")
        self.substeps = int(substeps)
        # float64 spaces: the policy-gradient statistics are accumulated in double precision and batched
        # simulation must reproduce single-env simulation exactly, which a float32 round trip would break.
        self.action_space = spaces.Box(-self.action_bound, self.action_bound, dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.state_dim,), dtype=np.float64)
        self.state: np.ndarray | None = None
        self._elapsed_steps = 0

    # -- the physics (subclasses) ---------------------------------------------------------------------------------
    def _precompute(self) -> None:
        """Constants derived from the physical parameters, once rather than in every step (override if any).

        Elementwise in the parameters, so that :func:`stack_tasks` can call it with one value per row.
        """

    def _stack_parameters(self, systems: Sequence[ControlEnv], rows: Sequence[int]) -> None:
        """Make this copy of ``systems[0]`` simulate ``rows[i]`` rows of each ``systems[i]`` (see :func:`stack_tasks`).

        The default sets every physical parameter (:attr:`parameters`) to its per-row array and calls
        :meth:`_precompute`: right for domains whose physics is elementwise in the parameters.
        """
        for name in self.parameters:
            values = [np.asarray(system.parameters[name], dtype=np.float64) for system in systems]
            if any(value.ndim != 0 for value in values):
                raise ValueError(f"{type(self).__name__}: cannot stack the array parameter `{name}`")
            setattr(self, name, np.repeat(np.array(values), rows))
        self._precompute()

    def _advance(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Absolute states after one step of ``dt`` from ``state`` (n, state_dim) under ``action`` (n, action_dim).

        ``action`` is already clipped. Must be elementwise over rows.
        """
        raise NotImplementedError

    def _derivatives(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """Time derivative ``ẋ = f(x, u)`` (nonlinear domains), component-major.

        :param state: shape ``(state_dim, n)``: row ``k`` holds coordinate ``k`` of every copy (contiguous rows, so
            each elementwise operation runs over one contiguous array of length ``n``).
        :param action: shape ``(action_dim, n)``.
        :return: shape ``(state_dim, n)``.
        """
        raise NotImplementedError

    def _integrate(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        """``substeps`` steps of the chosen integrator on :meth:`_derivatives` (the nonlinear domains' _advance).

        Works on the component-major transposes of ``state`` (n, state_dim) and ``action`` (n, action_dim):
        numpy runs elementwise operations on contiguous rows faster than on strided columns.
        """
        f = self._derivatives
        h = self.dt / self.substeps
        state = np.ascontiguousarray(state.T)
        action = np.ascontiguousarray(action.T)
        for _ in range(self.substeps):
            if self.integrator == "euler":
                state = state + h * f(state, action)
                continue
            # classical fourth-order Runge-Kutta, the action held over the whole step
            k1 = f(state, action)
            k2 = f(state + (0.5 * h) * k1, action)
            k3 = f(state + (0.5 * h) * k2, action)
            k4 = f(state + h * k3, action)
            state = state + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        return state.T

    @property
    def parameters(self) -> dict[str, Any]:
        """The domain's physical parameters, by their ``gym.make`` keyword names."""
        raise NotImplementedError

    # -- the batched interface (used by the learning algorithm) ---------------------------------------------------
    def batch_reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` start observations ``x_0 - x_goal`` with ``x_0 ~ N(start_mean, start_std² I)``.

        :param n: number of start states.
        :param rng: the generator to draw from (row ``i`` uses the ``i``-th block of ``state_dim`` normals,
            so ``batch_reset(1, rng)`` called ``n`` times gives the same rows as one ``batch_reset(n, rng)``).
        :return: array of shape ``(n, state_dim)``.
        """
        return self.start_observations(rng.standard_normal((n, self.state_dim)))

    def start_observations(self, noise: np.ndarray) -> np.ndarray:
        """Start observations ``start_mean + start_std * noise - goal`` for standard-normal ``noise`` (n, d)."""
        return (self.start_mean + self.start_std * noise) - self.goal

    def batch_step(self, observations: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance ``n`` independent copies of the system one step; the env's own state is not touched.

        :param observations: shape ``(n, state_dim)``, states relative to the goal.
        :param actions: shape ``(n, action_dim)``; clipped to the action bounds before use.
        :return: next observations ``(n, state_dim)``, rewards ``(n,)`` and terminated flags ``(n,)`` (always
            False: the episode length is fixed, as in the paper). The reward of a step is charged on the state
            the step starts from and the clipped action, ``r = -w_x ||x - x_goal|| - w_a ||a||``.
        """
        obs = np.asarray(observations, dtype=np.float64)
        act = np.asarray(actions, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != self.state_dim:
            raise ValueError(f"observations must have shape (n, {self.state_dim}), got {obs.shape}")
        if act.shape != (obs.shape[0], self.action_dim):
            raise ValueError(f"actions must have shape ({obs.shape[0]}, {self.action_dim}), got {act.shape}")
        if self._row_count is not None and obs.shape[0] != self._row_count:
            raise ValueError(f"this stacked simulator steps exactly {self._row_count} rows, got {obs.shape[0]}")
        # Scalar bounds when all dimensions share one: numpy's broadcasting path is several times slower.
        low, high = self._clip_bounds
        act = np.minimum(np.maximum(act, low), high)
        rewards = (-self.state_cost_weight) * row_norm(obs)
        rewards -= self.action_cost_weight * row_norm(act)
        if self._zero_goal:  # skip two array operations in the common case
            return self._advance(obs, act), rewards, np.zeros(obs.shape[0], dtype=bool)
        return self._advance(obs + self.goal, act) - self.goal, rewards, np.zeros(obs.shape[0], dtype=bool)

    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """Discrete-time ``(A_d, B_d)`` of one step around the goal with zero action: ``δx' ≈ A_d δx + B_d u``.

        Nonlinear domains use central finite differences of the integrator (step ``1e-6``); linear ones
        override this with their exact one-step matrices.
        """
        eps = 1e-6
        d, m = self.state_dim, self.action_dim
        perturb = np.concatenate([np.eye(d + m), -np.eye(d + m)]) * eps
        states = self.goal + perturb[:, :d]
        actions = perturb[:, d:]
        nxt = self._advance(states, actions)
        jac = (nxt[: d + m] - nxt[d + m :]).T / (2.0 * eps)
        return jac[:, :d].copy(), jac[:, d:].copy()

    def reference_gain(
        self, state_weight: ArrayLike | None = None, action_weight: ArrayLike | None = None
    ) -> np.ndarray:
        """A reference linear controller ``a = K (x - x_goal)``: the discrete-time LQR of :meth:`linearize`.

        It minimises ``Σ_t δx_tᵀ Q δx_t + a_tᵀ R a_t`` with ``Q = diag(state_weight)`` and
        ``R = diag(action_weight)``; the defaults are the domain's :attr:`lqr_weights` (documented per domain,
        chosen so the controller stays mostly inside the action bounds from the benchmark's start states).

        :return: gain ``K`` of shape ``(action_dim, state_dim)``.
        """
        owner = type(self).__name__
        q_default, r_default = self.lqr_weights
        state_weight = q_default if state_weight is None else state_weight
        action_weight = r_default if action_weight is None else action_weight
        q = np.diag(check_array(owner, "state_weight", state_weight, (self.state_dim,)))
        r = np.diag(check_array(owner, "action_weight", action_weight, (self.action_dim,)))
        a, b = self.linearize()
        p = scipy.linalg.solve_discrete_are(a, b, q, r)
        return -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)

    @property
    def lqr_weights(self) -> tuple[ArrayLike, ArrayLike]:
        """Default diagonal ``(Q, R)`` of :meth:`reference_gain`: ``Q = I``, ``R = 1e-2 I``.

        Squared-state LQR weights only approximate the benchmark's norm cost; these make the controller
        decisive without driving it far into the action bounds from the benchmark's start states.
        """
        return 1.0, 1e-2

    # -- the Gymnasium interface ------------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Draw a start state from ``N(start_mean, start_std² I)`` with ``self.np_random``.

        ``options`` is accepted for API compatibility and ignored.
        """
        super().reset(seed=seed)
        self.state = self.batch_reset(1, self.np_random)[0]
        self._elapsed_steps = 0
        return self.state.copy(), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        if self.state is None:
            raise gym.error.ResetNeeded("Call reset() before step().")
        # The same code path as the batched simulator, with n = 1, so both agree bit for bit.
        act = np.asarray(action, dtype=np.float64).reshape(1, self.action_dim)
        next_obs, reward, terminated = self.batch_step(self.state[np.newaxis], act)
        self.state = next_obs[0]
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.horizon
        return self.state.copy(), float(reward[0]), bool(terminated[0]), truncated, {}


class LinearControlEnv(ControlEnv):
    """A domain with linear dynamics ``ẋ = A x + B u`` (SM, DM, Bike, HC).

    Subclasses implement :meth:`continuous_matrices`; one step is ``x' = A_d x + B_d u`` with the matrices of
    :func:`discretize` for the chosen integrator (``"exact"`` zero-order hold by default).
    """

    integrators: ClassVar[tuple[str, ...]] = ("exact", "rk4", "euler")
    stackable: ClassVar[bool] = True

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """The continuous-time ``(A, B)`` of the domain."""
        raise NotImplementedError

    def _setup_linear(self) -> None:
        a, b = self.continuous_matrices()
        self._a_d, self._b_d = discretize(a, b, self.dt, self.integrator)
        self._columns = matrix_columns(self._a_d, self._b_d)

    def _advance(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        return affine_rows(state, action, self._columns)

    def _stack_parameters(self, systems: Sequence[ControlEnv], rows: Sequence[int]) -> None:
        # Per-row columns of A_d and B_d: the union of the systems' nonzero columns, in affine_rows' order, so
        # each row's sum has the same terms in the same order as its own system's (plus exact zeros).
        if type(self)._advance is not LinearControlEnv._advance:
            raise ValueError(f"{type(self).__name__} overrides _advance: stack_tasks cannot tell how to stack it")
        matrices = [(system._a_d, system._b_d) for system in systems]  # type: ignore[attr-defined]
        used = sorted({(source, j) for a_d, b_d in matrices for source, j, _ in matrix_columns(a_d, b_d)})
        self._columns = [
            (source, j, np.concatenate([np.repeat(m[source][:, j : j + 1], r, axis=1) for m, r in zip(matrices, rows)],
                                       axis=1))
            for source, j in used
        ]

    def linearize(self) -> tuple[np.ndarray, np.ndarray]:
        """The exact one-step matrices ``(A_d, B_d)`` (copies)."""
        return self._a_d.copy(), self._b_d.copy()


#: Settings that tasks stepped together by :func:`stack_tasks` must share (only the physics may differ).
STACK_SHARED_SETTINGS: tuple[str, ...] = (
    "dt", "horizon", "integrator", "substeps", "state_cost_weight", "action_cost_weight", "goal", "action_bound",
)


def stack_tasks(systems: Sequence[ControlEnv], rows: Sequence[int]) -> ControlEnv:
    """One simulator that steps several tasks of one domain in one :meth:`~ControlEnv.batch_step` call.

    Rows ``sum(rows[:i]) … sum(rows[:i + 1]) - 1`` follow ``systems[i]``: its physical parameters are stored per
    row, so each row is computed with exactly the operations of its own system and the result equals
    ``systems[i].batch_step`` on those rows bit for bit — what batching several tasks' trajectories needs, since
    the per-call cost of numpy's elementwise operations, not the arithmetic, dominates small batches.

    The result is only a batched simulator (its :meth:`~ControlEnv.batch_step` takes exactly ``sum(rows)`` rows);
    draw start states with each task's own :meth:`~ControlEnv.batch_reset`.

    :param systems: Environments of one class (unwrapped), equal in :data:`STACK_SHARED_SETTINGS`; a system may
        appear several times.
    :param rows: Rows of each system.
    :raises ValueError: When the systems are of different classes or differ in a shared setting.
    """
    if not systems or len(systems) != len(rows) or any(int(r) < 1 for r in rows):
        raise ValueError(f"stack_tasks needs one row count >= 1 per system, got {len(systems)} systems and {rows!r}")
    first = systems[0]
    if not getattr(first, "stackable", False):
        raise ValueError(
            f"stack_tasks: {type(first).__name__} does not declare `stackable = True` (its physics must be "
            "elementwise in its physical parameters for rows of different tasks to share one simulator)"
        )
    for system in systems[1:]:
        if type(system) is not type(first):
            raise ValueError(
                f"stack_tasks: the systems must be of one class, got {type(first).__name__} and "
                f"{type(system).__name__}"
            )
        for name in STACK_SHARED_SETTINGS:
            if not np.array_equal(getattr(system, name), getattr(first, name)):
                raise ValueError(
                    f"stack_tasks: the systems differ in `{name}` ({getattr(first, name)!r} vs "
                    f"{getattr(system, name)!r}); only the physical parameters may differ"
                )
    stacked = copy.copy(first)
    stacked.state = None
    stacked._stack_parameters(systems, [int(r) for r in rows])
    stacked._row_count = int(sum(rows))
    return stacked
