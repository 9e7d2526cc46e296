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
:mod:`sb3_xdomain.learners.natural_gradient`); then ``σ²`` above reads ``diag(σ²)`` and the Hessian is
``−(diag(σ⁻²) ⊗ x xᵀ)``. The learners choose their own rollouts through :meth:`BaseLearner.sample` (plain
linear-Gaussian sampling unless overridden, see :mod:`sb3_xdomain.learners.random_search`). ``docs/base_learners.md``
compares the learners.
"""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from sb3_xdomain.common.sampling import TrajectorySampler
from sb3_xdomain.common.trajectories import Trajectories, check_finite

HESSIAN_WEIGHTINGS = ("cost", "fisher", "shifted")


@dataclass
class PolicyGradientResult:
    """The outcome of one base-learner step on a task.

    :param alpha: ``(d_g,)`` the parameters after the step, ``α_t`` (row-major vec of ``Θ``)
    :param hessian: ``(d_g, d_g)`` ``Γ_t``, symmetric positive definite
    :param gradient: ``(d_g,)`` the gradient used (natural for eNAC, vanilla for REINFORCE), before the step size
    :param mean_return: the mean undiscounted return of the batch
    :param sigma: ``(n_a,)`` (one per action) or ``(1,)`` (shared) the exploration standard deviation the task
        should be sampled with next, for a learner that learns it
        (:class:`~sb3_xdomain.learners.natural_gradient.TrustRegionNAC`); ``None``: keep the one the batch was
        sampled with. ``hessian`` is always the one of the batch's own σ
    :param excess_loss: the learner's own estimate of what acting with parameters ``θ`` ``(d_g,)`` instead of α_t
        costs, in the units of ``||θ − α_t||²_Γ`` (which approximates it near α_t; the model-based learner's
        ``2 κ (J(θ) − J(α_t))``, :mod:`~sb3_xdomain.learners.model_based`), or ``None`` where the learner has no
        estimate beyond Γ_t. The knowledge base checks its encodings with it (``docs/prior.md``, "Γ_t is local")
    :param cautious_alpha: ``(d_g,)`` a gain for the task with wider stability margins than α_t, for the starts of
        the group's *new* tasks, whose dynamics differ (the model-based learner's "expensive-control" LQR gain), or
        ``None`` where the learner has none (``new_task_start="cautious"``, ``docs/prior.md``)
    :param relative_cost: the learner's own estimate of ``log(J(θ) / J(α_t))`` for parameters ``θ`` ``(d_g,)``: how
        much more acting with θ costs on this task than α_t, scale-free (``inf`` where θ fails on the task), or
        ``None`` where the learner has no estimate (with ``new_task_start="cautious"`` each task scores the two
        starts its group's other tasks would have given it)
    """

    alpha: np.ndarray
    hessian: np.ndarray
    gradient: np.ndarray
    mean_return: float
    sigma: np.ndarray | None = None
    excess_loss: Callable[[np.ndarray], float] | None = field(default=None, repr=False, compare=False)
    cautious_alpha: np.ndarray | None = None
    relative_cost: Callable[[np.ndarray], float] | None = field(default=None, repr=False, compare=False)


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
        ridges = (self.hessian_ridge, self.hessian_ridge_floor)
        # Written so that NaN fails too (every comparison with NaN is false).
        if not (all(np.isfinite(r) and r >= 0 for r in ridges) and sum(ridges) > 0):
            raise ValueError(
                "hessian_ridge and hessian_ridge_floor must be finite, >= 0 and not both 0 (Γ must be positive "
                "definite), "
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
        check_finite("theta", theta)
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
        hessian = np.kron(scales, block)
        d_g = n_a * n_x
        ridge = self.hessian_ridge * np.trace(hessian) / d_g + self.hessian_ridge_floor
        hessian[np.diag_indices(d_g)] += ridge
        if not np.all(np.isfinite(hessian)):
            raise ValueError(
                "Γ is not finite: the features or the returns are too large (overflow); rescale the observations"
            )
        return hessian

    def step_weights(
        self, theta: np.ndarray, sigma: float | np.ndarray, trajectories: Trajectories
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The parameters after :meth:`step`, and the σ to sample with next (``None``: unchanged), without Γ_t.

        A learning curve needs only these, and Γ_t is half the cost of an eNAC step. A learner whose :meth:`step` is
        ``θ + η g`` (``g / ||g||`` with ``normalize_step``) and keeps σ says so with ``steps_along_gradient`` and
        gets this shortcut; any other learner's own :meth:`step` is used.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the batch
        :param sigma: the exploration σ of the batch
        :param trajectories: the batch
        :return: ``(d_g,)`` α and the learned σ or ``None``
        """
        if not self.steps_along_gradient:
            result = self.step(theta, sigma, trajectories)
            return result.alpha, result.sigma
        gradient = self.gradient(theta, sigma, trajectories)  # type: ignore[arg-type]
        if not np.all(np.isfinite(gradient)):
            return self.step(theta, sigma, trajectories).alpha, None  # the step raises its explanatory error
        if self.normalize_step:
            norm = np.linalg.norm(gradient)
            gradient = gradient / norm if norm > 0 else np.zeros_like(gradient)
        return theta.reshape(-1) + self.learning_rate * gradient, None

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
