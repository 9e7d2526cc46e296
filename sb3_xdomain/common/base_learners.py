"""Base policy-gradient learners: one gradient step on a batch of trajectories, and the Hessian Γ_t.

They give the pair (α_t, Γ_t) that the knowledge base of Bou Ammar et al. (IJCAI 2015, §5.2, eq. 5) encodes:
α_t = θ + η I⁻¹ ∇J (one natural-gradient step, "Approximate Learning Objective") and Γ_t, the Hessian of the
reward-weighted log-likelihood bound at α_t.

The policy is linear-Gaussian, ``a ~ N(Θ x, σ² I)`` with ``Θ ∈ R^{n_a × n_x}``. Its parameter vector is the
**row-major** (numpy C-order) vec ``θ = Θ.reshape(-1)``, so ``θ[i * n_x + j] = Θ[i, j]`` and ``d_g = n_a · n_x``.
With this convention

    ∇_θ log π(a|x)  = ((a − Θ x) ⊗ x) / σ²
    ∇²_θ log π(a|x) = −(I_{n_a} ⊗ x xᵀ) / σ²

(with the column-major vec of linear algebra texts the Hessian is ``−(x xᵀ ⊗ I_{n_a}) / σ²`` instead). The
Hessian does not depend on θ, so evaluating it "at α_t" (the paper) or at the sampling parameters is the same.

σ may also be one standard deviation per action dimension, ``(n_a,)`` (the learners that learn σ,
:mod:`sb3_xdomain.common.natural_gradient`); then ``σ²`` above reads ``diag(σ²)`` and the Hessian is
``−(diag(σ⁻²) ⊗ x xᵀ)``. The learners choose their own rollouts through :meth:`BaseLearner.sample` (plain
linear-Gaussian sampling unless overridden, see :mod:`sb3_xdomain.common.random_search`). ``docs/base_learners.md``
compares the learners.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

if TYPE_CHECKING:  # sampling imports this module
    from sb3_xdomain.common.sampling import TrajectorySampler

HESSIAN_WEIGHTINGS = ("cost", "fisher", "shifted")


def _check_finite(name: str, value: np.ndarray, where: np.ndarray | None = None) -> None:
    """Raise a ``ValueError`` naming ``name`` when ``value`` (restricted to ``where``) is not finite."""
    bad = ~np.isfinite(value)
    if where is not None:
        bad &= where
    if np.any(bad):
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"{name} contains {int(bad.sum())} non-finite value(s) (NaN or inf) on valid steps, the first at index "
            f"{index}. Check the environment (a diverging simulation?) or mark those steps invalid with `mask`."
        )


@dataclass
class Trajectories:
    """A batch of ``N`` trajectories of length at most ``M`` sampled from one task.

    Steps where ``mask`` is ``False`` (after an early termination, say) are ignored everywhere; their entries
    may hold anything, NaN padding included.

    :param observations: ``(N, M, n_x)`` the policy features ``x_m`` (a bias feature already appended if used)
    :param actions: ``(N, M, n_a)`` the sampled actions, before any clipping by the environment
    :param rewards: ``(N, M)`` the rewards ``r_{m+1}``
    :param mask: ``(N, M)`` boolean, ``True`` on valid steps; ``None`` means every step is valid
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    mask: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.observations = np.asarray(self.observations, dtype=np.float64)
        self.actions = np.asarray(self.actions, dtype=np.float64)
        self.rewards = np.asarray(self.rewards, dtype=np.float64)
        if self.mask is not None:
            self.mask = np.asarray(self.mask, dtype=bool)

    @property
    def n_trajectories(self) -> int:
        """The number ``N`` of trajectories."""
        return int(self.rewards.shape[0])

    @property
    def valid(self) -> np.ndarray:
        """``(N, M)`` boolean mask of the valid steps (all ``True`` when ``mask`` is ``None``)."""
        if self.mask is None:
            return np.ones(self.rewards.shape, dtype=bool)
        return self.mask

    @property
    def returns(self) -> np.ndarray:
        """``(N,)`` the undiscounted return ``Σ_m r_{m+1}`` of each trajectory (valid steps only)."""
        return np.where(self.valid, self.rewards, 0.0).sum(axis=1)

    def discounted_returns(self, gamma: float) -> np.ndarray:
        """``(N,)`` the discounted return ``Σ_m γ^m r_{m+1}`` of each trajectory (valid steps only).

        :param gamma: the discount factor
        """
        discounts = gamma ** np.arange(self.rewards.shape[1], dtype=np.float64)
        return (np.where(self.valid, self.rewards, 0.0) * discounts).sum(axis=1)

    def validate(self) -> None:
        """Check shapes and values.

        :raises ValueError: on a shape mismatch, or NaN/inf on a valid step, with what is wrong and what to do
        """
        if self.rewards.ndim != 2:
            raise ValueError(f"rewards must have shape (N, M), got {self.rewards.shape}")
        n, m = self.rewards.shape
        if n < 1 or m < 1:
            raise ValueError(f"need at least one trajectory of at least one step, got rewards of shape {(n, m)}")
        for name, value in (("observations", self.observations), ("actions", self.actions)):
            if value.ndim != 3 or value.shape[:2] != (n, m):
                raise ValueError(
                    f"{name} must have shape (N, M, dim) = ({n}, {m}, dim) to match rewards, got {value.shape}"
                )
            if value.shape[2] < 1:
                raise ValueError(f"{name} has an empty last dimension: {value.shape}")
        if self.mask is not None and self.mask.shape != (n, m):
            raise ValueError(f"mask must have shape (N, M) = {(n, m)} like rewards, got {self.mask.shape}")
        valid = self.valid
        if not np.any(valid):
            raise ValueError("mask marks no step as valid: there is nothing to learn from")
        _check_finite("rewards", self.rewards, valid)
        _check_finite("observations", self.observations, valid[..., None])
        _check_finite("actions", self.actions, valid[..., None])


@dataclass
class PolicyGradientResult:
    """The outcome of one base-learner step on a task.

    :param alpha: ``(d_g,)`` the parameters after the step, ``α_t`` (row-major vec of ``Θ``)
    :param hessian: ``(d_g, d_g)`` ``Γ_t``, symmetric positive definite
    :param gradient: ``(d_g,)`` the gradient used (natural for eNAC, vanilla for REINFORCE), before the step size
    :param mean_return: the mean undiscounted return of the batch
    :param sigma: ``(n_a,)`` (one per action) or ``(1,)`` (shared) the exploration standard deviation the task
        should be sampled with next, for a learner that learns it
        (:class:`~sb3_xdomain.common.natural_gradient.TrustRegionNAC`); ``None``: keep the one the batch was
        sampled with. ``hessian`` is always the one of the batch's own σ
    """

    alpha: np.ndarray
    hessian: np.ndarray
    gradient: np.ndarray
    mean_return: float
    sigma: np.ndarray | None = None


class BaseLearner(ABC):
    """Base class of the episodic policy-gradient learners for the linear-Gaussian policy ``a ~ N(Θ x, σ² I)``.

    ``steps_along_gradient``: whether :meth:`step`'s α is ``θ + η g`` (``g / ||g||`` with ``normalize_step``) with
    ``g`` from :meth:`gradient` and σ unchanged, so that a learning curve may skip Γ; a learner with another step
    (a trust region, a learned σ) sets it to ``False``.

    Estimator-like: ``__init__`` only stores the parameters. :meth:`step` returns ``α = θ + η g`` (``g`` from
    :meth:`gradient`) and ``Γ`` from :meth:`hessian`.

    **The Hessian Γ.** Paper §5.2: ``Γ_t = −E[ℜ(τ) Σ_m ∇²_θ log π(a_m|x_m)]``, i.e. here
    ``Γ = mean_i w(τ_i) Σ_m (I_{n_a} ⊗ x_m x_mᵀ) / σ² + ridge · I`` for a trajectory weight ``w``. The bound it
    comes from (Kober & Peters 2011) needs ``w ≥ 0``, the benchmark rewards are negative (docs/design.md §1), hence:

    - ``"cost"``: ``w = −R`` (the authors' code). Valid when rewards are ``≤ 0``; negative weights (trajectories
      with a positive return) are clipped to 0.
    - ``"fisher"``: ``w = 1``: Γ is the Fisher information of the trajectory distribution, reward-free.
    - ``"shifted"``: ``w = R − min_i R`` (a constant shift of the return leaves the optimal policy unchanged).

    ``R`` is the ``gamma``-discounted return. Should every weight be zero (all ``R`` equal under ``"shifted"``,
    all ``R ≥ 0`` under ``"cost"``) the weights fall back to 1 (Fisher) with a warning.

    With ``normalize_weights=True`` the weights are divided by their mean, so Γ is a weighted average of the
    per-trajectory Fisher matrices and does not scale with the reward. In the knowledge-base objective (eq. 5)
    each task then weighs by its state statistics (horizon, ``E[x xᵀ]``, σ) only; with ``False`` a task (or a
    whole domain) with larger costs pulls the shared basis ``L`` towards itself in proportion to its cost. The
    bound is only defined up to a factor ("∝" in §5.2), so the scale of Γ is a modelling choice, not given.

    **Defaults: ``"cost"``, not normalised** (the authors' code). Measured with
    ``python -m sb3_xdomain.benchmarks.kb_benchmark --study hessian-weighting`` on random linear-quadratic
    spring-mass tasks, against the exact ``−∇²J`` of the expected return: the three weightings give Γ of the same
    shape (cosine similarity 0.947, 0.947, 0.946), but only unnormalised weights follow the true curvature's scale from
    task to task (spread of ``log(||Γ||/||∇²J||)``: 0.45 for raw cost, 0.37 raw shifted, 0.87 for Fisher or any
    normalised weight). Raw shifted weights are the batch's return spread, zero for its worst trajectory and
    degenerate when returns tie, so the cost is the default; ``"fisher"`` is the choice for rewards of either sign.

    The ridge is ``hessian_ridge · trace(Γ)/d_g + hessian_ridge_floor``: relative, so it does not depend on the
    units of the features, plus an absolute floor for a Γ that is zero (features all zero on every step).

    :param learning_rate: the step size η of ``α = θ + η g`` (``η g / ||g||`` with ``normalize_step``). The
        default 0.1 with ``normalize_step=False`` is the paper's plain ``α = θ + η I⁻¹ ∇J``; the natural gradient
        is invariant to the units of the features but scales with the rewards, so tune η per reward scale
    :param gamma: the discount of the returns. Default 1: the paper's objective (eq. 1) is the undiscounted
        reward over a finite horizon M (the benchmark uses M = 50), so nothing needs discounting; a γ < 1 would
        optimise a different objective than the one that is reported
    :param hessian_weighting: ``"cost"``, ``"fisher"`` or ``"shifted"``, the trajectory weight ``w`` of Γ (above)
    :param normalize_weights: divide the weights of Γ by their mean (above)
    :param hessian_ridge: relative ridge added to Γ, times ``trace(Γ)/d_g``
    :param hessian_ridge_floor: absolute ridge added to Γ
    :param normalize_step: take a step of length η along ``g`` (``η g / ||g||``) instead of ``η g``; makes η
        independent of the scale of the rewards
    """

    steps_along_gradient: ClassVar[bool] = True

    def __init__(
        self,
        learning_rate: float = 0.1,
        gamma: float = 1.0,
        hessian_weighting: str = "cost",
        normalize_weights: bool = False,
        hessian_ridge: float = 1e-6,
        hessian_ridge_floor: float = 1e-8,
        normalize_step: bool = False,
    ) -> None:
        self.learning_rate = learning_rate
        self.gamma = gamma
        self.hessian_weighting = hessian_weighting
        self.normalize_weights = normalize_weights
        self.hessian_ridge = hessian_ridge
        self.hessian_ridge_floor = hessian_ridge_floor
        self.normalize_step = normalize_step
        # The task's initial exploration σ (the algorithm's ``sigma``), set before each step by the algorithm like
        # ``learning_rate``; the learners that learn σ bound it relative to this one (None: the batch's σ).
        self.sigma_reference: float | None = None

    # ------------------------------------------------------------------------------------------------ helpers
    def _check_params(self) -> None:
        if self.hessian_weighting not in HESSIAN_WEIGHTINGS:
            raise ValueError(f"hessian_weighting must be one of {HESSIAN_WEIGHTINGS}, got {self.hessian_weighting!r}")
        if not (np.isfinite(self.learning_rate) and self.learning_rate >= 0):
            raise ValueError(f"learning_rate must be a finite number >= 0, got {self.learning_rate}")
        if not 0.0 <= self.gamma <= 1.0:
            raise ValueError(f"gamma must lie in [0, 1], got {self.gamma}")
        if self.hessian_ridge < 0 or self.hessian_ridge_floor < 0 or self.hessian_ridge + self.hessian_ridge_floor <= 0:
            raise ValueError(
                "hessian_ridge and hessian_ridge_floor must be >= 0 and not both 0 (Γ must be positive definite), "
                f"got {self.hessian_ridge}, {self.hessian_ridge_floor}"
            )

    @staticmethod
    def _check_sigma(sigma: float) -> float:
        sigma = float(sigma)
        if not (np.isfinite(sigma) and sigma > 0):
            raise ValueError(f"sigma (the exploration standard deviation) must be finite and > 0, got {sigma}")
        return sigma

    @staticmethod
    def _check_sigma_vector(sigma: float | np.ndarray, n_a: int) -> np.ndarray:
        """σ as an ``(n_a,)`` array: a scalar is broadcast to every action dimension."""
        sigma = np.asarray(sigma, dtype=np.float64)
        if sigma.ndim == 0:
            sigma = np.full(n_a, float(sigma))
        if sigma.shape != (n_a,):
            raise ValueError(f"sigma must be a scalar or have shape (n_a,) = ({n_a},), got shape {sigma.shape}")
        if not np.all(np.isfinite(sigma) & (sigma > 0)):
            raise ValueError(f"sigma (the exploration standard deviation) must be finite and > 0, got {sigma}")
        return sigma

    @staticmethod
    def _theta_matrix(theta: np.ndarray, trajectories: Trajectories) -> np.ndarray:
        """``Θ`` as an ``(n_a, n_x)`` matrix; a flat ``θ`` is read row-major."""
        n_x = trajectories.observations.shape[2]
        n_a = trajectories.actions.shape[2]
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape == (n_a * n_x,):
            theta = theta.reshape(n_a, n_x)
        if theta.shape != (n_a, n_x):
            raise ValueError(
                f"theta must have shape (n_a, n_x) = {(n_a, n_x)} (or ({n_a * n_x},) row-major) to match the "
                f"trajectories, got {theta.shape}"
            )
        _check_finite("theta", theta)
        return theta

    # ------------------------------------------------------------------------------------------------ sampling
    def sample(
        self,
        sampler: TrajectorySampler,
        theta: np.ndarray,
        sigma: float | np.ndarray,
        n_trajectories: int,
        rng: np.random.Generator,
    ) -> Trajectories:
        """The batch :meth:`step` learns from: by default ``n_trajectories`` rollouts of ``a ~ N(Θ x, σ² I)``.

        A learner that needs other rollouts (perturbed deterministic policies for random search) overrides this;
        the algorithm always samples through it, so that :meth:`step` gets the batch it expects.

        :param sampler: the task's sampler
        :param theta: ``(n_a, n_x)`` the parameters to explore around
        :param sigma: the exploration standard deviation σ (a scalar, or one per action dimension)
        :param n_trajectories: N, the trajectories (environment episodes) of the round
        :param rng: the generator of the start states and the exploration noise
        :return: the batch
        """
        return sampler.sample(theta, sigma, n_trajectories, rng)  # type: ignore[arg-type]

    # ------------------------------------------------------------------------------------------------ the math
    def scores(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The score of every trajectory, ``ψ_i = Σ_m ∇_θ log π(a_m|x_m) = Σ_m ((a_m − Θ x_m) ⊗ x_m) / σ²``.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: the exploration standard deviation σ
        :param trajectories: the batch
        :return: ``(N, d_g)``, row-major vec like θ
        """
        sigma = self._check_sigma(sigma)
        theta = self._theta_matrix(theta, trajectories)
        valid = trajectories.valid[..., None]
        x = np.where(valid, trajectories.observations, 0.0)
        residual = np.where(valid, trajectories.actions - x @ theta.T, 0.0)  # (N, M, n_a)
        # Σ_m (a_m − Θ x_m) x_mᵀ, flattened row-major: the (i, j) entry lands at i * n_x + j.
        return np.einsum("nma,nmx->nax", residual, x).reshape(trajectories.n_trajectories, -1) / sigma**2

    def trajectory_weights(self, trajectories: Trajectories) -> np.ndarray:
        """The weights ``w(τ_i) ≥ 0`` of Γ (see the class docstring), normalised if ``normalize_weights``.

        :param trajectories: the batch
        :return: ``(N,)``
        """
        self._check_params()
        returns = trajectories.discounted_returns(self.gamma)
        if self.hessian_weighting == "fisher":
            weights = np.ones_like(returns)
        elif self.hessian_weighting == "cost":
            # The authors' code: w = −R, a valid weight only when R <= 0; a positive return gets weight 0.
            weights = np.maximum(-returns, 0.0)
        else:  # "shifted"
            weights = returns - returns.min()
        mean = weights.mean()
        if not mean > 0:
            warnings.warn(
                f"every trajectory weight of Γ is zero under hessian_weighting={self.hessian_weighting!r} "
                "(all returns >= 0 for 'cost', all equal for 'shifted'); falling back to w = 1 (the Fisher "
                "information) for this batch",
                RuntimeWarning,
                stacklevel=3,
            )
            return np.ones_like(returns)
        return weights / mean if self.normalize_weights else weights

    def hessian(self, sigma: float | np.ndarray, trajectories: Trajectories) -> np.ndarray:
        """``Γ = mean_i w(τ_i) Σ_m (I_{n_a} ⊗ x_m x_mᵀ) / σ² + ridge · I`` (paper §5.2, the second derivative).

        :param sigma: the exploration standard deviation σ the batch was sampled with (or one per action, ``(n_a,)``)
        :param trajectories: the batch
        :return: ``(d_g, d_g)`` symmetric positive definite, for the row-major vec of Θ
        """
        self._check_params()
        n_a = trajectories.actions.shape[2]
        per_action = np.ndim(sigma) != 0
        sigma_vector = self._check_sigma_vector(sigma, n_a) if per_action else None
        sigma = 1.0 if per_action else self._check_sigma(sigma)  # type: ignore[arg-type]
        trajectories.validate()
        weights = self.trajectory_weights(trajectories)
        valid = trajectories.valid[..., None]
        x = np.where(valid, trajectories.observations, 0.0)
        n_x = x.shape[2]
        # mean_i w_i Σ_m x_m x_mᵀ / σ²: one (n_x, n_x) block, repeated n_a times on the diagonal (I_{n_a} ⊗ ·).
        # As one matrix product over all (trajectory, step) rows (BLAS; an einsum of three operands is ~10× slower).
        rows = x.reshape(-1, n_x)
        weighted = (x * weights[:, None, None]).reshape(-1, n_x)
        block = (weighted.T @ rows) / (trajectories.n_trajectories * sigma**2)
        block = 0.5 * (block + block.T)
        # With one σ_i per action the i-th diagonal block is divided by σ_i² (diag(σ⁻²) ⊗ ·).
        scales = np.eye(n_a) if sigma_vector is None else np.diag(sigma_vector**-2)
        gamma_t = np.kron(scales, block)
        d_g = n_a * n_x
        ridge = self.hessian_ridge * np.trace(gamma_t) / d_g + self.hessian_ridge_floor
        gamma_t[np.diag_indices(d_g)] += ridge
        if not np.all(np.isfinite(gamma_t)):
            raise ValueError(
                "Γ is not finite: the features or the returns are too large (overflow); rescale the observations"
            )
        return gamma_t

    @abstractmethod
    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The ascent direction ``g`` of the step ``α = θ + η g``.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: the exploration standard deviation σ
        :param trajectories: the batch
        :return: ``(d_g,)`` row-major vec like θ
        """

    def step(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> PolicyGradientResult:
        """One policy-gradient step from ``θ`` on a batch sampled with ``θ``: ``α = θ + η g`` and ``Γ``.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions (a flat ``θ`` is read row-major)
        :param sigma: the exploration standard deviation σ
        :param trajectories: the batch
        :return: α, Γ, the gradient and the mean undiscounted return
        :raises ValueError: on inputs of the wrong shape or with NaN/inf
        """
        self._check_params()
        sigma = self._check_sigma(sigma)
        trajectories.validate()
        theta = self._theta_matrix(theta, trajectories)
        gradient = self.gradient(theta, sigma, trajectories)
        if not np.all(np.isfinite(gradient)):
            raise ValueError("the gradient estimate is not finite: rescale the rewards or the features")
        direction = gradient
        if self.normalize_step:
            norm = np.linalg.norm(gradient)
            direction = gradient / norm if norm > 0 else np.zeros_like(gradient)
        alpha = theta.reshape(-1) + self.learning_rate * direction
        return PolicyGradientResult(
            alpha=alpha,
            hessian=self.hessian(sigma, trajectories),
            gradient=gradient,
            mean_return=float(trajectories.returns.mean()),
        )


class ENAC(BaseLearner):
    """Episodic Natural Actor-Critic (Peters & Schaal, "Natural Actor-Critic", Neurocomputing 71, 2008).

    Regresses each trajectory's discounted return on its score and a constant,
    ``R_i ≈ ψ_iᵀ w + J`` with ``ψ_i = Σ_m ∇_θ log π(a_m|x_m)``, by least squares; the coefficients ``w`` are the
    natural gradient ``F⁻¹ ∇J`` (compatible function approximation), and ``α = θ + η w`` is the paper's
    ``α_t = θ + η I⁻¹ ∇J`` (§5.2). A rank-deficient regression (fewer trajectories than ``d_g + 1``, constant
    features) gets the minimum-norm solution: singular values below ``rcond`` times the largest are cut, after
    the columns are scaled to unit norm so that the cut does not depend on the units of the features.

    :param learning_rate: the step size η
    :param gamma: the discount of the returns (1: the paper's finite-horizon objective, eq. 1)
    :param hessian_weighting: ``"cost"``, ``"fisher"`` or ``"shifted"``, the trajectory weight of Γ
        (see :class:`BaseLearner`)
    :param normalize_weights: divide the weights of Γ by their mean
    :param hessian_ridge: relative ridge added to Γ, times ``trace(Γ)/d_g``
    :param hessian_ridge_floor: absolute ridge added to Γ
    :param normalize_step: step ``η w / ||w||`` instead of ``η w``
    :param rcond: relative cut-off of the singular values in the least-squares regression
    """

    def __init__(
        self,
        learning_rate: float = 0.1,
        gamma: float = 1.0,
        hessian_weighting: str = "cost",
        normalize_weights: bool = False,
        hessian_ridge: float = 1e-6,
        hessian_ridge_floor: float = 1e-8,
        normalize_step: bool = False,
        rcond: float = 1e-10,
    ) -> None:
        super().__init__(
            learning_rate=learning_rate,
            gamma=gamma,
            hessian_weighting=hessian_weighting,
            normalize_weights=normalize_weights,
            hessian_ridge=hessian_ridge,
            hessian_ridge_floor=hessian_ridge_floor,
            normalize_step=normalize_step,
        )
        self.rcond = rcond

    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The natural gradient ``w`` of the regression ``R_i ≈ ψ_iᵀ w + J``.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: the exploration standard deviation σ
        :param trajectories: the batch
        :return: ``(d_g,)``
        """
        psi = self.scores(theta, sigma, trajectories)
        returns = trajectories.discounted_returns(self.gamma)
        design = np.hstack([psi, np.ones((psi.shape[0], 1))])
        scale = np.linalg.norm(design, axis=0)
        scale[scale == 0] = 1.0  # a score that is zero for every trajectory: its coefficient stays 0
        coef, *_ = np.linalg.lstsq(design / scale, returns, rcond=self.rcond)
        return coef[:-1] / scale[:-1]


class Reinforce(BaseLearner):
    """Episodic REINFORCE (Williams 1992) with the variance-minimising baseline of each component.

    ``g_h = mean_i ψ_{i,h} (R_i − b_h)`` with ``b_h = Σ_i ψ_{i,h}² R_i / Σ_i ψ_{i,h}²`` (Peters & Schaal,
    "Reinforcement learning of motor skills with policy gradients", Neural Networks 21, 2008). The
    gradient is the vanilla one, not natural: its scale follows the rewards, so ``normalize_step`` helps.

    :param learning_rate: the step size η
    :param gamma: the discount of the returns (1: the paper's finite-horizon objective, eq. 1)
    :param hessian_weighting: ``"cost"``, ``"fisher"`` or ``"shifted"``, the trajectory weight of Γ
        (see :class:`BaseLearner`)
    :param normalize_weights: divide the weights of Γ by their mean
    :param hessian_ridge: relative ridge added to Γ, times ``trace(Γ)/d_g``
    :param hessian_ridge_floor: absolute ridge added to Γ
    :param normalize_step: step ``η g / ||g||`` instead of ``η g``
    """

    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The REINFORCE gradient with the optimal baseline.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: the exploration standard deviation σ
        :param trajectories: the batch
        :return: ``(d_g,)``
        """
        psi = self.scores(theta, sigma, trajectories)
        returns = trajectories.discounted_returns(self.gamma)
        psi_sq = psi**2
        denominator = psi_sq.sum(axis=0)
        safe = np.where(denominator > 0, denominator, 1.0)
        baseline = np.where(denominator > 0, psi_sq.T @ returns / safe, 0.0)
        return (psi * (returns[:, None] - baseline[None, :])).mean(axis=0)
