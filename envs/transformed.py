"""A benchmark domain seen through other coordinates: the "acid test" of cross-domain sharing.

A task of a known domain observed as ``y = [M x, z]``: a fixed invertible linear change ``M`` of the state
coordinates, plus ``n_extra`` irrelevant features ``z`` that decay on their own (``z' = decay · z``) and touch
neither the dynamics nor the reward. The best linear policy of the transformed task is the original one mapped
through ``M⁻¹`` (``Θ' = [Θ M⁻¹, 0]``): exactly the structure ``θ' = Ψ θ`` that a projection Ψ_g of Cross-Domain
PG-ELLA can express. If cross-domain sharing works, a family learned after its original domain must profit from it.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .core import BatchedEnv, ControlEnv


def random_coordinates(state_dim: int, seed: int, spread: float = 0.5) -> np.ndarray:
    """A random well-conditioned change of coordinates: an orthogonal matrix times ``exp(U[-spread, spread])`` scales.

    :param state_dim: the dimension of the state
    :param seed: its seed (one matrix per family)
    :param spread: log-range of the scales (the condition number is at most ``exp(2 spread)``)
    """
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.standard_normal((state_dim, state_dim)))
    q *= np.sign(np.diag(r))
    return q * np.exp(rng.uniform(-spread, spread, state_dim))


class TransformedObservationEnv(BatchedEnv):
    """
    ## Description
    A :class:`~sb3_xdomain.envs.core.ControlEnv` task observed in other coordinates, ``y = [M x, z]``.

    ## Action Space
    The inner task's.

    ## Observation Space
    ``Box(-inf, inf, (state_dim + n_extra,), float64)``: ``M x`` (the inner state ``x`` relative to its goal), then
    the irrelevant features ``z``.

    ## Rewards
    The inner task's, on ``x``.

    ## Starting State
    The inner task's ``x_0``; ``z_0 ~ N(0, I)``.

    ## Episode End
    As the inner task (truncated after its horizon).

    ## Arguments
    :param env: the inner task (an env whose ``unwrapped`` is a ``ControlEnv``)
    :param coordinates: ``M``, ``(state_dim, state_dim)``, invertible
    :param n_extra: the number of irrelevant features
    :param decay: ``z' = decay · z``

    ## Version History
    * v0: initial version
    """

    metadata: dict[str, Any] = {"render_modes": []}  # noqa: RUF012 - Gymnasium's convention

    def __init__(self, env: gym.Env, coordinates: np.ndarray, n_extra: int = 2, decay: float = 0.9) -> None:
        inner = env.unwrapped
        if not isinstance(inner, ControlEnv):
            raise TypeError(f"TransformedObservationEnv needs a ControlEnv task, got {type(inner).__name__}")
        coordinates = np.asarray(coordinates, dtype=np.float64)
        if coordinates.shape != (inner.state_dim, inner.state_dim):
            raise ValueError(f"coordinates must have shape {(inner.state_dim,) * 2}, got {coordinates.shape}")
        if np.linalg.cond(coordinates) > 1e8:
            raise ValueError("coordinates must be an invertible, well-conditioned matrix")
        if isinstance(n_extra, bool) or not isinstance(n_extra, int) or n_extra < 0:
            raise ValueError(f"n_extra must be an integer >= 0, got {n_extra!r}")
        if not 0.0 <= decay < 1.0:
            raise ValueError(f"decay must lie in [0, 1), got {decay!r}")
        self.inner = inner
        self.coordinates = coordinates
        self.inverse = np.linalg.inv(coordinates)
        self.n_extra = n_extra
        self.decay = float(decay)
        self.horizon = inner.horizon
        self.action_space = inner.action_space
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(inner.state_dim + n_extra,), dtype=np.float64)
        self.state: np.ndarray | None = None  # the current observation (reset/step are BatchedEnv's)
        self._elapsed_steps = 0

    # -- the batched interface of the benchmark domains (what the samplers use) -----------------------------------
    def batch_reset(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """``n`` start observations: the inner task's start states, transformed, then ``z_0 ~ N(0, I)``."""
        states = self.inner.batch_reset(n, rng)
        return np.concatenate([states @ self.coordinates.T, rng.standard_normal((n, self.n_extra))], axis=1)

    def batch_step(self, observations: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One step of ``n`` copies: back to the inner coordinates, the inner step, forward again."""
        observations = np.asarray(observations, dtype=np.float64)
        state_dim = self.inner.state_dim
        states = observations[:, :state_dim] @ self.inverse.T
        next_states, rewards, terminated = self.inner.batch_step(states, actions)
        extra = self.decay * observations[:, state_dim:]
        return np.concatenate([next_states @ self.coordinates.T, extra], axis=1), rewards, terminated
