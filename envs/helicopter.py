"""The Helicopter (HC) domain: the linearised CH-47 tandem-rotor helicopter in forward flight at 40 knots."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .core import ArrayLike, LinearControlEnv, check_array

#: Longitudinal stability derivatives of the CH-47 at 40 knots (state u, w, q, θ), as reproduced from
#: Narendra & Tripathi (1973) in control textbooks (the primary source was not checked here).
CH47_STATE_MATRIX: tuple[tuple[float, ...], ...] = (
    (-0.02, 0.005, 2.4, -32.0),
    (-0.14, 0.44, -1.3, -30.0),
    (0.0, 0.018, -1.6, 1.2),
    (0.0, 0.0, 1.0, 0.0),
)
#: Control derivatives of the same model (inputs: collective and differential collective thrust).
CH47_INPUT_MATRIX: tuple[tuple[float, ...], ...] = (
    (0.14, -0.12),
    (0.36, -8.6),
    (0.35, 0.009),
    (0.0, 0.0),
)


class HelicopterEnv(LinearControlEnv):
    """
    ## Description

    Helicopter (HC) of Bou Ammar et al. (2015, §7): "a linearised model of a CH-47 tandem-rotor helicopter
    in horizontal flight at 40 knots; the goal is to stabilise it by controlling the collective and
    differential rotor thrust". The model is the classic longitudinal one identified by Narendra & Tripathi
    (1973, "Identification and optimization of aircraft dynamics", J. Aircraft 10(4)), as reproduced in
    control textbooks (this package relies on that reproduction; the primary source was not checked):

    ```
    ẋ = A x + B u,   x = (u, w, q, θ),   u = (collective, differential)
    A = [[-0.02, 0.005, 2.4, -32], [-0.14, 0.44, -1.3, -30], [0, 0.018, -1.6, 1.2], [0, 0, 1, 0]]
    B = [[0.14, -0.12], [0.36, -8.6], [0.35, 0.009], [0, 0]]
    ```

    with `u`, `w` the perturbations of the forward and vertical velocity (ft/s), `q` the pitch rate (rad/s)
    and `θ` the pitch angle (rad). The nominal model is unstable (an oscillatory pair at `0.49 ± 0.42i` 1/s
    and a real mode at `0.065` 1/s). Tasks differ by their coefficients: `state_matrix` and `input_matrix`
    are arguments, and the benchmark scales each aerodynamic coefficient (every nonzero entry except the
    kinematic `θ̇ = q`) by its own factor drawn from `[0.9, 1.1]`. One step holds `u` for `dt` seconds,
    integrated exactly (zero-order hold, the default), with one RK4 step, or with one Euler step.

    ## Action Space

    `Box(-action_bound, action_bound, (2,), float64)`: collective and differential thrust in the model's
    input units (default bound 5 on each), clipped.

    ## Observation Space

    `Box(-inf, inf, (4,), float64)`, the state relative to the goal (trim at 40 knots):

    | Num | Observation                   | Min  | Max | Unit  |
    |-----|-------------------------------|------|-----|-------|
    | 0   | forward velocity perturbation | -Inf | Inf | ft/s  |
    | 1   | vertical velocity perturbation| -Inf | Inf | ft/s  |
    | 2   | pitch rate q                  | -Inf | Inf | rad/s |
    | 3   | pitch angle θ                 | -Inf | Inf | rad   |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||`, `w_x = 2`, `w_a = 0.01` (authors' code; see `SimpleMassEnv`).

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)`, `start_mean = (1, 1, 0, 0.05)`, `start_std = 0.01`. Task suites
    fix a `start_mean` per task from `u, w ∈ [0.5, 2]` ft/s, `q ∈ [-0.05, 0.05]` rad/s, `θ ∈ [0.02, 0.1]` rad.

    ## Episode End

    1. Termination: never (fixed-length trajectories, as in the paper).
    2. Truncation: after `horizon` steps (default 50).

    ## Arguments

    | Parameter      | Default              | Description                                                   |
    |----------------|----------------------|---------------------------------------------------------------|
    | `state_matrix` | `CH47_STATE_MATRIX`  | 4 x 4 matrix A (benchmark: each nonzero aerodynamic entry x U[0.9, 1.1]) |
    | `input_matrix` | `CH47_INPUT_MATRIX`  | 4 x 2 matrix B (same band)                                    |
    | `action_bound` | 5.0                  | bound on each input                                           |
    | `start_mean`   | (1, 1, 0, 0.05)      | mean start state                                              |
    | `integrator`   | `"exact"`            | `"exact"`, `"rk4"` or `"euler"`                               |

    and `dt` (0.05), `horizon` (50), `state_cost_weight` (2), `action_cost_weight` (0.01), `start_std` (0.01),
    `goal` (zeros) as for `SimpleMassEnv`.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "HC"
    state_names: ClassVar[tuple[str, ...]] = ("forward_velocity", "vertical_velocity", "pitch_rate", "pitch_angle")
    action_names: ClassVar[tuple[str, ...]] = ("collective", "differential")

    default_action_bound: ClassVar[ArrayLike] = 5.0
    default_start_mean: ClassVar[tuple[float, ...]] = (1.0, 1.0, 0.0, 0.05)

    def __init__(self, state_matrix: ArrayLike | None = None, input_matrix: ArrayLike | None = None, **settings: Any):
        owner = type(self).__name__
        self.state_matrix = check_array(
            owner, "state_matrix", CH47_STATE_MATRIX if state_matrix is None else state_matrix, (4, 4)
        )
        self.input_matrix = check_array(
            owner, "input_matrix", CH47_INPUT_MATRIX if input_matrix is None else input_matrix, (4, 2)
        )
        super().__init__(**settings)

    @property
    def parameters(self) -> dict[str, Any]:
        return {"state_matrix": self.state_matrix.tolist(), "input_matrix": self.input_matrix.tolist()}

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        return self.state_matrix.copy(), self.input_matrix.copy()
