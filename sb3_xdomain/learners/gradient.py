"""The paper's gradient learners: episodic Natural Actor-Critic (its base learner) and REINFORCE."""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import BaseLearner


class ENAC(BaseLearner):
    """Episodic Natural Actor-Critic (Peters & Schaal, "Natural Actor-Critic", Neurocomputing 71, 2008).

    Regresses each trajectory's discounted return on its score and a constant,
    ``R_i ≈ ψ_iᵀ w + J`` with ``ψ_i = Σ_m ∇_θ log π(a_m|x_m)``, by least squares; the coefficients ``w`` are the
    natural gradient ``F⁻¹ ∇J`` (compatible function approximation), and ``α = θ + η w`` is the paper's
    ``α_t = θ + η I⁻¹ ∇J`` (§5.2). A rank-deficient regression (fewer trajectories than ``d_g + 1``, constant
    features) gets the minimum-norm solution: singular values below ``rcond`` times the largest are cut, after
    the columns are scaled to unit norm so that the cut does not depend on the units of the features.

    :param rcond: relative cut-off of the singular values in the least-squares regression
    :param base_settings: the step size η, the discount and the settings of Γ (see :class:`BaseLearner`)
    """

    def __init__(self, rcond: float = 1e-10, **base_settings: Any) -> None:
        super().__init__(**base_settings)
        self.rcond = rcond

    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The natural gradient ``w`` of ``R_i ≈ ψ_iᵀ w + J`` (arguments: :meth:`BaseLearner.gradient`)."""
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
        """The REINFORCE gradient with the optimal baseline (arguments: :meth:`BaseLearner.gradient`)."""
        psi = self.scores(theta, sigma, trajectories)
        returns = trajectories.discounted_returns(self.gamma)
        psi_sq = psi**2
        denominator = psi_sq.sum(axis=0)
        safe = np.where(denominator > 0, denominator, 1.0)
        baseline = np.where(denominator > 0, psi_sq.T @ returns / safe, 0.0)
        return (psi * (returns[:, None] - baseline[None, :])).mean(axis=0)
