"""A natural-gradient base learner with a KL trust region and a learned exploration σ.

The plain eNAC step ``α = θ + η w`` (:class:`~sb3_xdomain.learners.ENAC`) moves θ by an amount that
scales with the rewards and the features, so one η is too small on one domain and too large on another. Here the
step length comes from a bound δ on the policy change instead (the "natural policy gradient with a trust region"
of Kakade 2002, Peters & Schaal 2008 §3.3, Schulman et al. 2015 "TRPO"): for the linear-Gaussian policy
``a ~ N(Θ x, diag(σ²))`` the mean KL divergence per visited state between the policies of ``z`` and ``z + Δ``,
``z = (θ, log σ)``, is to second order ``½ Δᵀ F Δ`` with the per-step Fisher information

    F = blockdiag( diag(σ⁻²) ⊗ E[x xᵀ],  2 I_{n_a} )

(``E`` over the batch's valid steps; the ``2`` is the Fisher information of ``log σ_i`` of a Gaussian, and θ
and log σ are orthogonal; with one σ shared by the actions the log σ block is the scalar ``2 n_a``), so the
step ``Δ = η w`` along a natural gradient ``w`` with

    η = sqrt(2 δ / wᵀ F w)                                                        (1)

changes the policy by exactly ``KL = δ`` per step, whatever the reward scale.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import BaseLearner, PolicyGradientResult

ESTIMATORS = ("enac", "fisher")


def sampling_sigma(stored: float | np.ndarray | list[float]) -> float | np.ndarray:
    """A task's σ as the samplers take it: a float for one shared σ, an ``(n_a,)`` array for one per action.

    :param stored: ``PolicyGradientResult.sigma`` (or its list, as the algorithm keeps it), or a float
    :return: the σ to sample (and to compute Γ_t) with
    """
    values = np.atleast_1d(np.asarray(stored, dtype=np.float64))
    return float(values[0]) if values.shape == (1,) else values


class TrustRegionNAC(BaseLearner):
    """Natural policy gradient with a KL trust region and a learned per-action σ (Peters & Schaal 2008, eNAC).

    Paper: https://doi.org/10.1016/j.neucom.2007.11.026 (Peters & Schaal, "Natural Actor-Critic", 2008), the
    trust-region step as in https://arxiv.org/abs/1502.05477 (Schulman et al., TRPO, 2015), see the module docstring.

    The natural gradient ``w`` of ``z = (θ, log σ)`` comes from one of two estimators:

    - ``"enac"``: the eNAC regression ``R_i ≈ ψ_iᵀ w + J`` of the returns on the trajectory scores (compatible
      function approximation: the coefficients are ``F⁻¹ ∇J`` with the empirical Fisher ``E[ψ ψᵀ]``);
    - ``"fisher"``: the REINFORCE gradient ``g`` with the variance-minimising baseline of each component
      (:class:`~sb3_xdomain.learners.Reinforce`), then ``w = F⁻¹ g`` by an exact solve with the
      analytic per-step Fisher ``F`` of the module docstring (these policies have a handful of parameters).

    The scores are ``ψ_θ = Σ_m (diag(σ⁻²)(a_m − Θ x_m)) ⊗ x_m`` and, for ``log σ_i``,
    ``ψ_{log σ_i} = Σ_m ((a_{m,i} − Θ_i x_m)² / σ_i² − 1)`` (summed over ``i`` for a shared σ). The step is
    eq. (1) of the module docstring, then each ``σ_i`` is clipped to ``sigma_range × sigma_reference`` (the
    algorithm sets ``sigma_reference`` to its own, initial σ; without it the batch's σ is the reference) so that
    the exploration cannot collapse or explode.

    ``Γ_t`` is the :class:`~sb3_xdomain.learners.BaseLearner` Hessian **of the σ the batch was
    sampled with**: the reward-weighted log-likelihood bound of §5.2 is that of the sampling distribution; the new σ
    is only returned in ``PolicyGradientResult.sigma`` for the next batch of the task.

    :param max_kl: the trust region δ, the mean KL divergence per step between the old and the new policy. The
        default 0.1 was chosen on suite seeds 1000–1004 with σ = 1 (``docs/base_learners.md``); 0.2 ties there, 0.5
        breaks the bicycle
    :param estimator: ``"enac"`` (regression) or ``"fisher"`` (REINFORCE gradient, exact Fisher solve), above
    :param learn_sigma: include ``log σ`` in the step; ``False`` keeps σ fixed
    :param sigma_per_action: learn one σ per action dimension instead of one σ shared by all of them. The shared
        one is the default: it travels as a float, which every sampler takes (the compiled rollouts of
        :mod:`sb3_xdomain.envs.compiled` take only a scalar σ), and only the helicopter has two actions
    :param sigma_range: bounds of the learned σ relative to the reference σ, ``(low, high)``
    :param rcond: relative cut-off of the singular values of the regression (``"enac"``) or of ``F``
        (``"fisher"``), after scaling to unit norm/diagonal, so that constant or zero features do not blow up
    :param base_settings: the discount and the settings of Γ (see :class:`~sb3_xdomain.learners.BaseLearner`);
        ``learning_rate`` and ``normalize_step`` are accepted, so that the algorithm can pass them to every
        learner, and unused
    """

    steps_along_gradient: ClassVar[bool] = False  # the step length comes from the KL bound; σ is learned

    def __init__(
        self,
        max_kl: float = 0.1,
        estimator: str = "enac",
        learn_sigma: bool = True,
        sigma_per_action: bool = False,
        sigma_range: tuple[float, float] = (1e-3, 10.0),
        rcond: float = 1e-10,
        **base_settings: Any,
    ) -> None:
        # learning_rate and normalize_step are accepted (the algorithm passes them to every learner) and unused:
        # the step length comes from the KL bound.
        super().__init__(**base_settings)
        self.max_kl = max_kl
        self.estimator = estimator
        self.learn_sigma = learn_sigma
        self.sigma_per_action = sigma_per_action
        self.sigma_range = sigma_range
        self.rcond = rcond

    def _check_params(self) -> None:
        super()._check_params()
        if not (np.isfinite(self.max_kl) and self.max_kl > 0):
            raise ValueError(f"max_kl must be a finite number > 0, got {self.max_kl}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        low, high = self.sigma_range
        if not 0 < low <= 1 <= high < np.inf:
            raise ValueError(f"sigma_range must be (low, high) with 0 < low <= 1 <= high < inf, got {self.sigma_range}")

    # ------------------------------------------------------------------------------------------------ the math
    def full_scores(self, theta: np.ndarray, sigma: np.ndarray, trajectories: Trajectories) -> np.ndarray:
        """The trajectory scores of ``z = (θ, log σ)``: ``ψ_θ`` (row-major like θ), then ``ψ_{log σ}`` if learned.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: ``(n_a,)`` the σ that sampled the actions
        :param trajectories: the batch
        :return: ``(N, d_g + n_σ)`` with ``learn_sigma`` (``n_σ`` = n_a per action, else 1), else ``(N, d_g)``
        """
        valid = trajectories.valid[..., None]
        x = np.where(valid, trajectories.observations, 0.0)
        residual = np.where(valid, trajectories.actions - x @ theta.T, 0.0)  # (N, M, n_a)
        n = trajectories.n_trajectories
        # ∇_Θ log N(a; Θx, diag σ²) = diag(σ⁻²)(a − Θx) xᵀ, summed over the steps.
        psi_theta = np.einsum("nma,nmx->nax", residual / sigma**2, x).reshape(n, -1)
        if not self.learn_sigma:
            return psi_theta
        # ∂/∂ log σ_i of −(a_i − Θ_i x)²/(2σ_i²) − log σ_i  =  (a_i − Θ_i x)²/σ_i² − 1, on valid steps only.
        psi_sigma = np.where(valid, (residual / sigma) ** 2 - 1.0, 0.0).sum(axis=1)
        if not self.sigma_per_action:  # one log σ for every action: the chain rule sums the actions' scores
            psi_sigma = psi_sigma.sum(axis=1, keepdims=True)
        return np.hstack([psi_theta, psi_sigma])

    def fisher(self, sigma: np.ndarray, trajectories: Trajectories) -> np.ndarray:
        """The per-step Fisher information ``F`` of ``z`` (module docstring): ``½ Δᵀ F Δ`` is the mean KL per step.

        :param sigma: ``(n_a,)`` the σ that sampled the actions
        :param trajectories: the batch
        :return: ``(d, d)``, ``d = d_g + n_σ`` with ``learn_sigma``, else ``d_g``
        """
        valid = trajectories.valid
        x = trajectories.observations[valid]  # (steps, n_x)
        second_moment = x.T @ x / x.shape[0]  # E[x xᵀ] over the valid steps
        fisher_theta = np.kron(np.diag(sigma**-2), second_moment)
        if not self.learn_sigma:
            return fisher_theta
        n_a = sigma.shape[0]
        d_g = fisher_theta.shape[0]
        n_sigma = n_a if self.sigma_per_action else 1
        fisher = np.zeros((d_g + n_sigma, d_g + n_sigma))
        fisher[:d_g, :d_g] = fisher_theta
        # The Fisher information of log σ_i is 2 per action it scales (θ and σ are orthogonal).
        fisher[d_g:, d_g:] = 2.0 * np.eye(n_a) if self.sigma_per_action else 2.0 * n_a
        return fisher

    def natural_gradient(self, theta: np.ndarray, sigma: np.ndarray, trajectories: Trajectories) -> np.ndarray:
        """The natural gradient ``w`` of ``z = (θ, log σ)`` (the class docstring's ``estimator``), up to scale.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: ``(n_a,)`` the σ that sampled the actions
        :param trajectories: the batch
        :return: ``(d,)`` like :meth:`fisher`
        """
        psi = self.full_scores(theta, sigma, trajectories)
        returns = trajectories.discounted_returns(self.gamma)
        if self.estimator == "enac":
            design = np.hstack([psi, np.ones((psi.shape[0], 1))])
            scale = np.linalg.norm(design, axis=0)
            scale[scale == 0] = 1.0
            coef, *_ = np.linalg.lstsq(design / scale, returns, rcond=self.rcond)
            return coef[:-1] / scale[:-1]
        # REINFORCE with the componentwise variance-minimising baseline (Peters & Schaal 2008, Neural Networks).
        psi_sq = psi**2
        denominator = psi_sq.sum(axis=0)
        safe = np.where(denominator > 0, denominator, 1.0)
        baseline = np.where(denominator > 0, psi_sq.T @ returns / safe, 0.0)
        gradient = (psi * (returns[:, None] - baseline[None, :])).mean(axis=0)
        # w = F⁻¹ g, exact, on the Jacobi-scaled F so that the cut-off does not depend on the feature units; a zero
        # feature (F singular) gets no step in its direction.
        fisher = self.fisher(sigma, trajectories)
        diagonal = np.sqrt(np.diag(fisher))
        diagonal[diagonal == 0] = 1.0
        scaled = fisher / np.outer(diagonal, diagonal)
        solution, *_ = np.linalg.lstsq(scaled, gradient / diagonal, rcond=self.rcond)
        return solution / diagonal

    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The θ part of the natural gradient ``w`` (before the trust-region step size).

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: the exploration standard deviation σ (a scalar or ``(n_a,)``)
        :param trajectories: the batch
        :return: ``(d_g,)``
        """
        theta = self._theta_matrix(theta, trajectories)
        sigma_vector = self._check_sigma_vector(sigma, theta.shape[0])
        return self.natural_gradient(theta, sigma_vector, trajectories)[: theta.size]

    def step(  # type: ignore[override]
        self, theta: np.ndarray, sigma: float | np.ndarray, trajectories: Trajectories
    ) -> PolicyGradientResult:
        """One trust-region step: ``z' = z + η w`` with ``η = sqrt(2 δ / wᵀ F w)`` (module docstring, eq. 1).

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions (a flat ``θ`` is read row-major)
        :param sigma: the σ that sampled the actions, a scalar or one per action dimension ``(n_a,)``
        :param trajectories: the batch
        :return: α, Γ (of the sampling σ), the natural gradient of θ, the mean return and the new σ, ``(n_a,)``
            per action or ``(1,)`` shared (``None`` without ``learn_sigma``; see :func:`sampling_sigma`)
        :raises ValueError: on inputs of the wrong shape or with NaN/inf
        """
        self._check_params()
        trajectories.validate()
        theta = self._theta_matrix(theta, trajectories)
        n_a = theta.shape[0]
        sigma_vector = self._check_sigma_vector(sigma, n_a)
        w = self.natural_gradient(theta, sigma_vector, trajectories)
        if not np.all(np.isfinite(w)):
            raise ValueError("the natural gradient estimate is not finite: rescale the rewards or the features")
        quadratic = float(w @ self.fisher(sigma_vector, trajectories) @ w)
        eta = np.sqrt(2.0 * self.max_kl / quadratic) if quadratic > 0 else 0.0  # eq. (1)
        delta = eta * w
        d_g = theta.size
        alpha = theta.reshape(-1) + delta[:d_g]
        new_sigma = None
        if self.learn_sigma:
            reference = sigma_vector if self.sigma_reference is None else float(self.sigma_reference)
            low, high = self.sigma_range
            current = sigma_vector if self.sigma_per_action else sigma_vector[:1]
            new_sigma = np.clip(current * np.exp(delta[d_g:]), low * reference, high * reference)
            if not self.sigma_per_action:
                new_sigma = new_sigma[:1]
        return PolicyGradientResult(
            alpha=alpha,
            # Γ of the σ the batch was drawn with: a scalar σ keeps ENAC's exact arithmetic.
            hessian=self.hessian(sigma if np.ndim(sigma) == 0 else sigma_vector, trajectories),
            gradient=w[:d_g],
            mean_return=float(trajectories.returns.mean()),
            sigma=new_sigma,
        )
