"""The interface every benchmark domain shares: :class:`ControlEnv` and its linear special case.

A domain is a continuous-time system ``ẋ = f(x, u)`` observed relative to a goal state. One environment step
holds the action constant for ``dt`` seconds (zero-order hold) and advances the state with a stated integrator.
The same vectorised code serves ``step()`` (one row) and :meth:`ControlEnv.batch_step` (``n`` rows), so single
and batched simulation agree bit for bit: every operation in the step is elementwise over rows, and the few
matrix-vector products are written as explicit column sums instead of BLAS calls, whose summation order may
depend on the batch size (the row-wise numerics live in :mod:`sb3_xdomain.envs.numerics`).
"""

from __future__ import annotations

import copy
import inspect
import math
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
import scipy.linalg
from gymnasium import spaces

# The row-wise numerics; ``sin_cos`` is re-exported for the modules that import it from here.
from .numerics import affine_rows, discretize, matrix_columns, row_norm
from .numerics import sin_cos as sin_cos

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
# The base classes
# ----------------------------------------------------------------------------------------------------------------
#: How :meth:`ControlEnv._set_parameters` checks a physical parameter: ``check(owner, name, value, unit)`` returns
#: the value as a float or raises ``ValueError`` (:func:`check_positive`, :func:`check_nonnegative`, ...).
ParameterCheck = Callable[[str, str, Any, str], float]


class BatchedEnv(gym.Env[np.ndarray, np.ndarray]):
    """The Gymnasium interface of a batched simulator: ``reset``/``step`` are one row of ``batch_reset``/``batch_step``.

    Single and batched simulation thus share one code path (with ``n = 1``), so they agree bit for bit. Subclasses
    implement :meth:`batch_reset` and :meth:`batch_step` and set ``horizon`` and the spaces.
    """

    horizon: int
    #: The current observation (``None`` before the first :meth:`reset`).
    state: np.ndarray | None = None
    _elapsed_steps: int = 0

    def batch_reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Draw ``n`` start observations from ``rng``, shape ``(n, observation_dim)``."""
        raise NotImplementedError

    def batch_step(self, observations: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Next observations ``(n, observation_dim)``, rewards ``(n,)`` and terminated flags ``(n,)`` of ``n`` rows."""
        raise NotImplementedError

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Draw a start observation with :meth:`batch_reset` from ``self.np_random``.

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
        act = np.asarray(action, dtype=np.float64).reshape(1, *self.action_space.shape)
        next_obs, reward, terminated = self.batch_step(self.state[np.newaxis], act)
        self.state = next_obs[0]
        self._elapsed_steps += 1
        truncated = self._elapsed_steps >= self.horizon
        return self.state.copy(), float(reward[0]), bool(terminated[0]), truncated, {}


class ControlEnv(BatchedEnv):
    """Base class of the six benchmark domains: a continuous-time control system sampled every ``dt`` seconds.

    Subclasses set the class attributes below (:attr:`parameter_checks` lists their physical parameters), take
    their physical parameters as explicit keyword arguments and the common ones below as ``**settings``; their
    ``__init__`` stores the physical ones with :meth:`_set_parameters` and then calls ``super().__init__(**settings)``.
    They implement :meth:`_advance` (e.g. as :meth:`_integrate` of their :meth:`_derivatives`), or inherit it
    from :class:`LinearControlEnv`.

    Common arguments (every domain accepts them as ``gym.make`` keywords):

    :param action_bound: symmetric bound on the action, a number or one per action dimension; actions are
        clipped to ``[-action_bound, action_bound]`` before they act and before they are charged for
        (default: the domain's :attr:`default_action_bound`).
    :param dt: seconds per environment step (the action is held constant over it).
    :param horizon: steps per episode (the paper: 50). The env reports ``truncated=True`` once it has taken
        ``horizon`` steps; the registered ``TimeLimit`` wrapper (``max_episode_steps=50``) does the same for
        the default horizon, so pass ``max_episode_steps=horizon`` to ``gym.make`` as well when you change it
        (:meth:`sb3_xdomain.envs.TaskSpec.make` does this for you).
    :param state_cost_weight: weight ``w_x`` of ``||x - x_goal||`` in the cost.
    :param action_cost_weight: weight ``w_a`` of ``||a||`` in the cost.
    :param start_mean: mean of the start state ``x_0`` (absolute coordinates, not relative to the goal; default:
        the domain's :attr:`default_start_mean`).
    :param start_std: standard deviation of each start-state coordinate around ``start_mean``.
    :param goal: goal state ``x_goal``; observations are ``x - x_goal``. :meth:`linearize` and
        :meth:`reference_gain` work around the goal with zero action, so they regulate to it exactly only where
        it is an equilibrium (e.g. any cart position; a displaced spring needs a steady force the gain lacks).
    :param integrator: integration scheme of one step (see the domain's docstring for the choices).
    :param substeps: (nonlinear domains only) integrator steps per environment step, each of ``dt / substeps``
        (default: the domain's :attr:`default_substeps`).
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
    #: The physical parameters, by their ``gym.make`` keywords in :attr:`parameters` order: ``(check, unit)``.
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {}
    #: The domain's default ``action_bound``.
    default_action_bound: ClassVar[ArrayLike] = 20.0
    #: The domain's default ``start_mean``.
    default_start_mean: ClassVar[tuple[float, ...]] = ()
    #: The domain's default ``substeps``; ``None``: the domain takes no ``substeps`` (one step of its integrator).
    default_substeps: ClassVar[int | None] = None

    state_dim: int
    action_dim: int
    dt: float
    integrator: str
    substeps: int = 1
    #: Whether :func:`stack_tasks` may step several tasks of the class together: the physics must be elementwise in
    #: the physical parameters (see :meth:`_stack_parameters`). Off unless a domain declares it.
    stackable: ClassVar[bool] = False
    #: The kernel of :mod:`sb3_xdomain.envs.compiled` that simulates the class (``"linear"``, ``"cartpole"`` or
    #: ``"double_cartpole"``), or ``None``: set by the classes the kernels were written for, and honoured for a
    #: subclass only while it inherits the methods the kernel stands in for (see ``compiled.kernel_for``).
    compiled_kernel: ClassVar[str | None] = None
    #: Rows a simulator from :func:`stack_tasks` steps (``None``: any number).
    _row_count: int | None = None
    state_cost_weight: float
    action_cost_weight: float
    start_mean: np.ndarray
    start_std: float
    goal: np.ndarray
    action_bound: np.ndarray

    # -- construction ---------------------------------------------------------------------------------------------
    def _set_parameters(self, **values: Any) -> None:
        """Check the physical parameters with their :attr:`parameter_checks` and store them as attributes."""
        owner = type(self).__name__
        for name, value in values.items():
            check, unit = self.parameter_checks[name]
            setattr(self, name, check(owner, name, value, unit))

    def _valid_arguments(self) -> list[str]:
        """The keyword arguments the domain accepts: its own (physical) ones, then the common settings."""
        kinds = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
        valid: list[str] = []
        for cls in (type(self), ControlEnv):
            for name, p in inspect.signature(cls.__init__).parameters.items():
                if name != "self" and p.kind in kinds and name not in valid:
                    valid.append(name)
        return [name for name in valid if name != "substeps" or self.default_substeps is not None]

    def __init__(
        self,
        *,
        action_bound: ArrayLike | None = None,
        dt: float = 0.05,
        horizon: int = 50,
        state_cost_weight: float = 2.0,
        action_cost_weight: float = 0.01,
        start_mean: ArrayLike | None = None,
        start_std: float = 0.01,
        goal: ArrayLike | None = None,
        integrator: str | None = None,
        substeps: int | None = None,
        render_mode: str | None = None,
        **unknown: Any,
    ) -> None:
        """Check and store the common settings (see the class docstring), build the spaces and :meth:`_precompute`."""
        owner = type(self).__name__
        if substeps is not None and self.default_substeps is None:  # a domain without substeps does not take them
            unknown = {**unknown, "substeps": substeps}
        if unknown:
            raise ValueError(
                f"{owner}: unknown keyword argument(s) {', '.join(repr(k) for k in sorted(unknown))}; "
                f"valid arguments are: {', '.join(self._valid_arguments())}"
            )
        if render_mode is not None:
            raise ValueError(
                f"{owner}: `render_mode` must be None (the benchmark domains do not render), got {render_mode!r}"
            )
        action_bound = self.default_action_bound if action_bound is None else action_bound
        start_mean = self.default_start_mean if start_mean is None else start_mean
        substeps = (self.default_substeps or 1) if substeps is None else substeps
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
        self.state = None
        self._elapsed_steps = 0
        self._precompute()

    # -- the physics (subclasses) ---------------------------------------------------------------------------------
    def _precompute(self) -> None:
        """Constants derived from the physical parameters, once rather than in every step (override if any; called
        at the end of :meth:`__init__`).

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
        """The domain's physical parameters, by their ``gym.make`` keyword names (those of :attr:`parameter_checks`)."""
        return {name: getattr(self, name) for name in self.parameter_checks}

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


class LinearControlEnv(ControlEnv):
    """A domain with linear dynamics ``ẋ = A x + B u`` (SM, DM, Bike, HC).

    Subclasses implement :meth:`continuous_matrices`; one step is ``x' = A_d x + B_d u`` with the matrices of
    :func:`discretize` for the chosen integrator (``"exact"`` zero-order hold by default).
    """

    integrators: ClassVar[tuple[str, ...]] = ("exact", "rk4", "euler")
    stackable: ClassVar[bool] = True
    compiled_kernel: ClassVar[str | None] = "linear"

    def __init__(self, **settings: Any) -> None:
        super().__init__(**settings)
        self._setup_linear()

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
