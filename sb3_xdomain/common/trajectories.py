"""A batch of trajectories sampled from one task: what the samplers produce and the base learners consume."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def check_finite(name: str, value: np.ndarray, where: np.ndarray | None = None) -> None:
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
        check_finite("rewards", self.rewards, valid)
        check_finite("observations", self.observations, valid[..., None])
        check_finite("actions", self.actions, valid[..., None])
