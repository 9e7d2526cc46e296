"""Augmented Random Search (ARS) as a base learner: α_t from one random-search update around θ.

Mania, Guy, Recht, "Simple random search provides a competitive approach to reinforcement learning" (NeurIPS
2018), Algorithm 1, V1-t: draw K directions ``δ_k`` (i.i.d. standard normal, the shape of Θ), roll out the
deterministic policies ``Θ ± ν δ_k`` once each, keep the ``b`` directions with the largest ``max(r_k⁺, r_k⁻)``
and step

    Θ' = Θ + α / (b σ_R) Σ_{k ∈ top b} (r_k⁺ − r_k⁻) δ_k                                           (ARS)

with ``σ_R`` the standard deviation of the ``2b`` returns used. ``K = N / 2`` keeps the round's ``N``
trajectories (the same environment steps as eNAC's round).

**Γ_t.** The paper's Γ_t (§5.2) is the Hessian of the reward-weighted log-likelihood bound of the *linear-Gaussian*
policy, ``mean_i w(τ_i) Σ_m (I ⊗ x_m x_mᵀ) / σ²``; it does not depend on the actions, only on the visited states,
the trajectory weights and σ. ARS's rollouts are deterministic, so there is no σ of the sampling; we use the same
expression on the states the perturbed rollouts visited with ``σ_ref`` = **the task's exploration σ** (the
algorithm's ``sigma``, the σ passed to :meth:`RandomSearchLearner.step`). Γ_t is then exactly the Hessian an eNAC
round of that task would report for the same states and returns, so its scale relative to the other tasks' Γ (which
weighs the tasks against each other in the knowledge base, eq. 5) is the one of the default learner and does not
depend on ARS's ν. The alternative ``σ_ref = ν · RMS(x)`` (the action spread of the perturbations) would make Γ_t ∝
E[xxᵀ]/E[xᵀx], roughly scale-free, i.e. a task's weight in eq. 5 would no longer grow with the magnitude of its
states, which changes the knowledge-base objective whenever ν changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sb3_xdomain.common.sampling import TrajectorySampler
from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import BaseLearner, PolicyGradientResult


@dataclass
class PerturbedTrajectories(Trajectories):
    """The rollouts of ARS: trajectory ``k`` used ``Θ + ν δ_k``, trajectory ``K + k`` used ``Θ − ν δ_k``.

    :param observations: ``(2K, M, n_x)`` the policy features
    :param actions: ``(2K, M, n_a)`` the (deterministic) actions
    :param rewards: ``(2K, M)`` the rewards
    :param mask: ``(2K, M)`` boolean, ``True`` on valid steps; ``None`` means every step is valid
    :param directions: ``(K, n_a, n_x)`` the directions ``δ_k``
    :param noise: ν, the scale of the perturbations
    """

    directions: np.ndarray | None = None
    noise: float = 0.0

    @property
    def n_directions(self) -> int:
        """The number ``K`` of directions."""
        assert self.directions is not None
        return int(self.directions.shape[0])


def _concatenate(batches: list[Trajectories]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    observations = np.concatenate([b.observations for b in batches])
    actions = np.concatenate([b.actions for b in batches])
    rewards = np.concatenate([b.rewards for b in batches])
    mask = None
    if any(b.mask is not None for b in batches):
        mask = np.concatenate([b.valid for b in batches])
    return observations, actions, rewards, mask


class RandomSearchLearner(BaseLearner):
    """Augmented Random Search V1-t (Mania et al. 2018), one search update per round around θ.

    Paper: https://arxiv.org/abs/1803.07055 (Mania, Guy, Recht, "Simple random search provides a competitive
    approach to reinforcement learning", NeurIPS 2018); the update and Γ_t are in the module docstring.

    :meth:`sample` draws ``K = n_trajectories // 2`` directions and rolls out ``Θ ± ν δ_k`` with deterministic
    actions (one trajectory each); :meth:`step` applies the update (ARS). With ``paired_starts`` the two rollouts of
    a direction start from the same state (common random numbers: ``r⁺ − r⁻`` then measures the direction, not the
    start state), which the paper does not do; without, every rollout has its own start state, as in the paper.

    The defaults were chosen on suite seeds 1000–1004 (``docs/base_learners.md``): on the raw (unnormalised)
    features of the benchmark α = ν = 0.3 and b = K/2 are best inside the lifelong algorithm; paired starts tie
    with the paper's independent ones there, so the paper's are the default.

    **State normalisation (ARS V2).** With ``normalize_states`` the search runs in the coordinates
    ``z = D⁻¹ x``, ``D = diag(s)``, ``s`` each feature's root mean square over the states seen so far (V2's
    running statistics, without the mean shift, which a linear policy without bias cannot carry): the policy
    ``u = M z = (M D⁻¹) x`` is perturbed as ``M ± ν δ_k`` and updated as ``M + α/(b σ_R) Σ (r⁺ − r⁻) δ_k``, i.e.
    ``Θ ± ν δ_k D⁻¹`` and ``Θ + α/(b σ_R) Σ (r⁺ − r⁻) δ_k D⁻¹``: one step length for features whose scales differ
    a hundredfold (a cart's position and a pole's angular velocity). The scales ``s`` are set by the caller before
    :meth:`sample` (:attr:`state_scale`; the lifelong algorithm keeps them per group, ``docs/base_learners.md``);
    until there are any, and for a feature whose scale is below ``1e-8``, the search is V1's.

    :param learning_rate: α of the update (ARS), the algorithm's ``learning_rate``; the update is divided by σ_R,
        so α is in units of ``δ`` (of Θ's entries), independent of the reward scale
    :param noise: ν, the scale of the perturbations ``± ν δ_k``
    :param top_fraction: ``b / K``, the fraction of the directions kept (1: ARS V1 without "-t")
    :param paired_starts: start both rollouts of a direction from the same state
    :param normalize_states: search in the coordinates of the states' scales :attr:`state_scale` (ARS V2, above)
    :param base_settings: the discount and the settings of Γ (see :class:`~sb3_xdomain.learners.BaseLearner`);
        ``normalize_step`` is accepted and unused (the update is already divided by σ_R)
    """

    def __init__(
        self,
        learning_rate: float = 0.3,
        noise: float = 0.3,
        top_fraction: float = 0.5,
        paired_starts: bool = False,
        normalize_states: bool = False,
        **base_settings: Any,
    ) -> None:
        # The update is already divided by the returns' spread σ_R: a normalised step would undo it.
        super().__init__(learning_rate=learning_rate, **{**base_settings, "normalize_step": False})
        self.noise = noise
        self.top_fraction = top_fraction
        self.paired_starts = paired_starts
        self.normalize_states = normalize_states
        #: ``(n_x,)`` each policy feature's scale ``s`` (root mean square), set by the caller before :meth:`sample`
        #: when ``normalize_states``; ``None``: no scales yet (V1's search).
        self.state_scale: np.ndarray | None = None

    def _check_params(self) -> None:
        super()._check_params()
        if not (np.isfinite(self.noise) and self.noise > 0):
            raise ValueError(f"noise (ν) must be a finite number > 0, got {self.noise}")
        if not 0 < self.top_fraction <= 1:
            raise ValueError(f"top_fraction must lie in (0, 1], got {self.top_fraction}")

    def sample(
        self,
        sampler: TrajectorySampler,
        theta: np.ndarray,
        sigma: float | np.ndarray,
        n_trajectories: int,
        rng: np.random.Generator,
    ) -> PerturbedTrajectories:
        """Roll out ``Θ ± ν δ_k``, ``k < K = n_trajectories // 2``, deterministically, one trajectory each.

        :param sampler: the task's sampler (``sample_stacked`` where it has one, else one ``sample`` per policy)
        :param theta: ``(n_a, n_x)`` the parameters to search around
        :param sigma: unused (the rollouts are deterministic; Γ_t uses the σ passed to :meth:`step`)
        :param n_trajectories: N; ``2K ≤ N`` trajectories are drawn
        :param rng: the generator of the directions and the start states
        :return: the batch, the ``K`` ``+`` rollouts first
        """
        self._check_params()
        theta = np.asarray(theta, dtype=np.float64)
        n_directions = int(n_trajectories) // 2
        if n_directions < 1:
            raise ValueError(
                f"ARS needs at least 2 trajectories per round (one direction, two signs), got {n_trajectories}"
            )
        directions = rng.standard_normal((n_directions, *theta.shape))
        scale = self._feature_scale(theta.shape[1])
        if scale is not None:  # V2: the directions δ_k D⁻¹ of the normalised search (class docstring)
            directions = directions / scale
        plus, minus = theta + self.noise * directions, theta - self.noise * directions
        if self.paired_starts:
            # Both signs from one seed: the batched samplers draw row k's start state from the k-th block of the
            # generator's normals, so row k of the + and of the − batch start from the same state.
            seed = int(rng.integers(2**63 - 1))
            batches = self._rollouts(sampler, plus, np.random.default_rng(seed))
            batches += self._rollouts(sampler, minus, np.random.default_rng(seed))
        else:
            batches = self._rollouts(sampler, np.concatenate([plus, minus]), rng)
        observations, actions, rewards, mask = _concatenate(batches)
        return PerturbedTrajectories(observations, actions, rewards, mask, directions=directions, noise=self.noise)

    def _feature_scale(self, n_features: int) -> np.ndarray | None:
        """``s`` of each feature for the directions ``δ_k D⁻¹`` (1 where unusable); ``None``: V1's search."""
        if not self.normalize_states or self.state_scale is None:
            return None
        scale = np.asarray(self.state_scale, dtype=np.float64).reshape(-1)
        if scale.shape != (n_features,):
            raise ValueError(f"state_scale has {scale.size} entries; the policy has {n_features} features")
        return np.where(np.isfinite(scale) & (scale >= 1e-8), scale, 1.0)

    @staticmethod
    def _rollouts(sampler: TrajectorySampler, weights: np.ndarray, rng: np.random.Generator) -> list[Trajectories]:
        sample_policies = getattr(sampler, "sample_policies", None)
        if sample_policies is not None:  # the batched sampler: every policy's episode in one simulation
            return [sample_policies(weights, 0.0, rng)]
        return [sampler.sample(w, 0.0, 1, rng) for w in weights]

    def search_direction(self, trajectories: PerturbedTrajectories) -> np.ndarray:
        """``1 / (b σ_R) Σ_{top b} (r⁺ − r⁻) δ_k`` (ARS, without α), flattened row-major like θ.

        :param trajectories: the batch of :meth:`sample`
        :return: ``(d_g,)``; zero when all the returns used are equal
        """
        n_directions = trajectories.n_directions
        assert trajectories.directions is not None
        returns = trajectories.discounted_returns(self.gamma)
        if returns.shape[0] != 2 * n_directions:
            raise ValueError(f"ARS needs 2K = {2 * n_directions} trajectories for K directions, got {returns.shape[0]}")
        r_plus, r_minus = returns[:n_directions], returns[n_directions:]
        n_top = max(1, int(np.ceil(self.top_fraction * n_directions)))
        # The b directions with the largest max(r⁺, r⁻) (V1-t); a stable sort keeps ties in their order.
        top = np.argsort(-np.maximum(r_plus, r_minus), kind="stable")[:n_top]
        spread = float(np.std(np.concatenate([r_plus[top], r_minus[top]])))
        if not spread > 0:
            return np.zeros(trajectories.directions[0].size)
        weighted = np.tensordot(r_plus[top] - r_minus[top], trajectories.directions[top], axes=1)
        return weighted.reshape(-1) / (n_top * spread)

    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The search direction of :meth:`search_direction`.

        :param theta: ``(n_a, n_x)`` the parameters searched around (unused: the update is around them)
        :param sigma: unused
        :param trajectories: a :class:`PerturbedTrajectories` batch
        :return: ``(d_g,)``
        """
        if not isinstance(trajectories, PerturbedTrajectories) or trajectories.directions is None:
            raise ValueError(
                "ARS learns from the perturbed rollouts of RandomSearchLearner.sample (a PerturbedTrajectories "
                "batch), not from linear-Gaussian trajectories: sample with learner.sample(sampler, theta, sigma, n, "
                "rng)"
            )
        return self.search_direction(trajectories)

    def step(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> PolicyGradientResult:
        """``α = θ + learning_rate · search direction`` and Γ of the visited states with ``σ_ref = sigma``.

        :param theta: ``(n_a, n_x)`` the parameters searched around (a flat ``θ`` is read row-major)
        :param sigma: the task's exploration σ, the ``σ_ref`` of Γ_t (module docstring)
        :param trajectories: the batch of :meth:`sample`
        :return: α, Γ, the search direction and the mean return of the perturbed rollouts
        :raises ValueError: on inputs of the wrong shape or with NaN/inf, or a batch that is not ARS's
        """
        self._check_params()
        trajectories.validate()
        theta = self._theta_matrix(theta, trajectories)
        direction = self.gradient(theta, sigma, trajectories)
        if not np.all(np.isfinite(direction)):
            raise ValueError("the ARS update is not finite: rescale the rewards")
        return PolicyGradientResult(
            alpha=theta.reshape(-1) + self.learning_rate * direction,
            hessian=self.hessian(sigma, trajectories),
            gradient=direction,
            mean_return=float(trajectories.returns.mean()),
        )


def accumulate_squares(moments: dict[str, Any] | None, trajectories: Trajectories) -> dict[str, Any]:
    """
    The running second moments of the policy features, with a batch's valid steps added (ARS V2's running
    statistics, without the mean; :class:`RandomSearchLearner`): a new dict, ``moments`` is left as it was.

    :param moments: ``{"count": steps, "sum_squares": [Σ x_j²]}`` so far, or ``None``
    :param trajectories: the batch
    :return: the moments with the batch's steps
    """
    valid = trajectories.valid.reshape(-1)
    features = trajectories.observations.reshape(-1, trajectories.observations.shape[-1])[valid]
    count = int(features.shape[0]) + (0 if moments is None else int(moments["count"]))
    sums = np.square(features).sum(axis=0)
    if moments is not None:
        sums = sums + np.asarray(moments["sum_squares"], dtype=np.float64)
    return {"count": count, "sum_squares": [float(value) for value in sums]}


def root_mean_squares(moments: dict[str, Any] | None) -> np.ndarray | None:
    """Each feature's root mean square from :func:`accumulate_squares`' moments; ``None`` before any step."""
    if moments is None or not moments["count"]:
        return None
    return np.sqrt(np.asarray(moments["sum_squares"], dtype=np.float64) / moments["count"])


def _finite_and_nonnegative(value: float) -> bool:
    try:
        return math.isfinite(value) and value >= 0
    except OverflowError:  # an integer past float's range (JSON reads one as int)
        return False


def check_state_moments(state_moments: Any) -> None:
    """
    Check a model's per-group moments (from a file): a dict of group → ``{"count", "sum_squares"}``, the count a
    whole number ≥ 0 and the sums finite and ≥ 0.

    :raises ValueError: Naming the group and what is wrong.
    """
    if not isinstance(state_moments, dict):
        raise ValueError(f"_state_moments must be a dict of groups, not {type(state_moments).__name__}")
    for group, moments in state_moments.items():
        if not isinstance(moments, dict) or set(moments) != {"count", "sum_squares"}:
            raise ValueError(f"_state_moments[{group!r}] must be a dict with 'count' and 'sum_squares'")
        count, sums = moments["count"], moments["sum_squares"]
        if isinstance(count, bool) or not isinstance(count, int) or count < 0:
            raise ValueError(f"_state_moments[{group!r}]['count'] must be a whole number >= 0, not {count!r}")
        if (not isinstance(sums, list)
                or not all(isinstance(v, float | int) and not isinstance(v, bool) for v in sums)
                or not all(_finite_and_nonnegative(v) for v in sums)):
            raise ValueError(f"_state_moments[{group!r}]['sum_squares'] must be a list of finite numbers >= 0")
