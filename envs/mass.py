"""Spring-mass-damper domains: Simple Mass (SM) and Double Mass (DM)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .core import ArrayLike, LinearControlEnv, ParameterCheck, check_nonnegative, check_positive


class SimpleMassEnv(LinearControlEnv):
    """
    ## Description

    Simple Mass (SM) of Bou Ammar et al. (2015, §7; PG-ELLA, 2014): a mass on a linear spring with a viscous
    damper, pushed by a horizontal force. The goal is to bring the mass to the goal state (by default rest at
    the spring's rest position). The dynamics are those of the authors' code:

    ```
    m ẍ = -k x - d ẋ + F        i.e.   ẋ = A x + B F,   A = [[0, 1], [-k/m, -d/m]],   B = [[0], [1/m]]
    ```

    One step holds `F` for `dt` seconds. The default `integrator="exact"` uses the exact zero-order-hold
    solution (`A_d = e^{A dt}`); `"euler"` reproduces the authors' `x ← x + dt (A x + B F)`, and `"rk4"` is one
    Runge-Kutta step.

    ## Action Space

    `Box(-action_bound, action_bound, (1,), float64)`: the force `F` on the mass in N (default bound 20 N).
    Actions outside the bound are clipped before they act and before they are charged for.

    ## Observation Space

    `Box(-inf, inf, (2,), float64)`, the state relative to the goal:

    | Num | Observation           | Min  | Max | Unit |
    |-----|-----------------------|------|-----|------|
    | 0   | position x - x_goal   | -Inf | Inf | m    |
    | 1   | velocity ẋ - ẋ_goal   | -Inf | Inf | m/s  |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||` with `w_x = state_cost_weight = 2` and
    `w_a = action_cost_weight = 0.01` (the weights of the authors' code). The paper's text prints unit
    weights; with them a newton costs as much as a metre and, over the 2.5 s horizon of these lightly damped
    oscillators, doing nothing is optimal: on every SM and DM task of `make_paper_suite(0)` a direct search
    over linear policies finds none better than the zero policy, so those domains would have nothing to
    learn. With the authors' weights the best linear policy removes 27-73% of the zero policy's cost there
    (84-94% on CP either way). Both weights are arguments; the cost is charged on the state a step starts from
    and on the clipped action, as the paper writes it (`x_m`, `a_m` of the same step).

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)` with `start_mean = (1, 0)` and `start_std = 0.01` (the authors' code:
    covariance `1e-4 I`). Task suites fix a `start_mean` per task, drawn uniformly from position `[0.5, 2]` m
    and velocity `[0, 1]` m/s (`START_MEAN_RANGES`): like the authors' `2 U[0, 1)`, the mass starts displaced
    and moving away from the goal, so every task has something to correct.

    ## Episode End

    1. Termination: never — trajectories have a fixed length, as in the paper.
    2. Truncation: after `horizon` steps (default 50; the registered `TimeLimit` uses `max_episode_steps=50`).

    ## Arguments

    ```python
    >>> import gymnasium as gym
    >>> import sb3_xdomain
    >>> env = gym.make("xdomain/SimpleMass-v0", mass=3.5, spring_constant=2.0, damping=0.05)

    ```

    | Parameter            | Default     | Range (benchmark tasks) | Description                                |
    |----------------------|-------------|-------------------------|--------------------------------------------|
    | `mass`               | 4.0         | [3, 5]                  | mass m in kg                               |
    | `spring_constant`    | 4.0         | [1, 7]                  | spring constant k in N/m                   |
    | `damping`            | 0.05        | [0.01, 0.1]             | damping constant d in N s/m                |
    | `action_bound`       | 20.0        |                         | force bound in N                           |
    | `dt`                 | 0.05        |                         | seconds per step (authors' CD code)        |
    | `horizon`            | 50          |                         | steps per episode                          |
    | `state_cost_weight`  | 2.0         |                         | `w_x`                                      |
    | `action_cost_weight` | 0.01        |                         | `w_a`                                      |
    | `start_mean`         | (1.0, 0.0)  |                         | mean start state                           |
    | `start_std`          | 0.01        |                         | start-state standard deviation             |
    | `goal`               | (0, 0)      |                         | goal state                                 |
    | `integrator`         | `"exact"`   |                         | `"exact"`, `"rk4"` or `"euler"`            |

    The parameter ranges are those of the authors' cross-domain code (the PG-ELLA paper used
    `m ∈ [0.5, 5]`, `k ∈ [1, 10]`, `d ∈ [0.01, 0.2]`). Any positive value is accepted.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "SM"
    state_names: ClassVar[tuple[str, ...]] = ("position", "velocity")
    action_names: ClassVar[tuple[str, ...]] = ("force",)
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {
        "mass": (check_positive, "kg"), "spring_constant": (check_positive, "N/m"),
        "damping": (check_nonnegative, "N s/m"),
    }
    default_start_mean: ClassVar[tuple[float, ...]] = (1.0, 0.0)

    def __init__(self, mass: float = 4.0, spring_constant: float = 4.0, damping: float = 0.05, **settings: Any):
        self._set_parameters(mass=mass, spring_constant=spring_constant, damping=damping)
        super().__init__(**settings)

    @property
    def lqr_weights(self) -> tuple[ArrayLike, ArrayLike]:
        """``Q = I``, ``R = 1e-3``: over the 2.5 s horizon the slow oscillator rewards cheaper, firmer control."""
        return 1.0, 1e-3

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        m, k, d = self.mass, self.spring_constant, self.damping
        return np.array([[0.0, 1.0], [-k / m, -d / m]]), np.array([[0.0], [1.0 / m]])


class DoubleMassEnv(LinearControlEnv):
    """
    ## Description

    Double Mass (DM) of Bou Ammar et al. (2015, §7): two masses in a chain, mass 1 tied to a wall by spring
    `k₁` and damper `d₁`, mass 2 tied to mass 1 by spring `k₂` and damper `d₂`; the force acts on mass 2
    only. The goal is to bring mass 1 (and with it the whole chain) to the goal state. The dynamics are those
    of the authors' code, state `(x₁, x₂, ẋ₁, ẋ₂)`:

    ```
    m₁ ẍ₁ = -(k₁ + k₂) x₁ + k₂ x₂ - (d₁ + d₂) ẋ₁ + d₂ ẋ₂
    m₂ ẍ₂ =  k₂ x₁ - k₂ x₂ + d₂ ẋ₁ - d₂ ẋ₂ + F
    ```

    i.e. `A = [[0, 0, 1, 0], [0, 0, 0, 1], [-(k₁+k₂)/m₁, k₂/m₁, -(d₁+d₂)/m₁, d₂/m₁],
    [k₂/m₂, -k₂/m₂, d₂/m₂, -d₂/m₂]]`, `B = [[0], [0], [0], [1/m₂]]`. Integration as in `SimpleMassEnv`
    (default: exact zero-order hold).

    ## Action Space

    `Box(-action_bound, action_bound, (1,), float64)`: the force on mass 2 in N (default bound 20 N), clipped.

    ## Observation Space

    `Box(-inf, inf, (4,), float64)`, the state relative to the goal:

    | Num | Observation                 | Min  | Max | Unit |
    |-----|-----------------------------|------|-----|------|
    | 0   | position of mass 1, x₁      | -Inf | Inf | m    |
    | 1   | position of mass 2, x₂      | -Inf | Inf | m    |
    | 2   | velocity of mass 1, ẋ₁      | -Inf | Inf | m/s  |
    | 3   | velocity of mass 2, ẋ₂      | -Inf | Inf | m/s  |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||`, `w_x = 2`, `w_a = 0.01` (authors' code; see `SimpleMassEnv`
    for why these rather than the paper's unit weights). The cost is on the whole state: mass 1 cannot rest at
    the goal unless the chain does.

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)`, `start_mean = (1, 1, 0, 0)`, `start_std = 0.01`. Task suites fix a
    `start_mean` per task from positions `[0.5, 2]` m and velocities `[0, 1]` m/s (see `SimpleMassEnv`).

    ## Episode End

    1. Termination: never (fixed-length trajectories, as in the paper).
    2. Truncation: after `horizon` steps (default 50).

    ## Arguments

    | Parameter            | Default            | Range (benchmark tasks) | Description                     |
    |----------------------|--------------------|-------------------------|---------------------------------|
    | `mass_1`             | 3.5                | [3, 4]                  | mass m₁ in kg                   |
    | `mass_2`             | 1.5                | [1, 2]                  | mass m₂ in kg                   |
    | `spring_constant_1`  | 2.0                | [1, 3]                  | k₁ in N/m                       |
    | `spring_constant_2`  | 2.0                | [1, 3]                  | k₂ in N/m                       |
    | `damping_1`          | 0.05               | [0.01, 0.1]             | d₁ in N s/m                     |
    | `damping_2`          | 0.05               | [0.01, 0.1]             | d₂ in N s/m                     |
    | `action_bound`       | 20.0               |                         | force bound in N                |
    | `start_mean`         | (1.0, 1.0, 0, 0)   |                         | mean start state                |

    and `dt` (0.05), `horizon` (50), `state_cost_weight` (2), `action_cost_weight` (0.01), `start_std` (0.01),
    `goal` (zeros), `integrator` (`"exact"`) as for `SimpleMassEnv`. Ranges: the authors' cross-domain code.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "DM"
    state_names: ClassVar[tuple[str, ...]] = ("position_1", "position_2", "velocity_1", "velocity_2")
    action_names: ClassVar[tuple[str, ...]] = ("force_2",)
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {
        "mass_1": (check_positive, "kg"), "mass_2": (check_positive, "kg"),
        "spring_constant_1": (check_positive, "N/m"), "spring_constant_2": (check_positive, "N/m"),
        "damping_1": (check_nonnegative, "N s/m"), "damping_2": (check_nonnegative, "N s/m"),
    }
    default_start_mean: ClassVar[tuple[float, ...]] = (1.0, 1.0, 0.0, 0.0)
    #: ``Q = I``, ``R = 1e-3`` (see :attr:`SimpleMassEnv.lqr_weights`).
    lqr_weights = SimpleMassEnv.lqr_weights

    def __init__(
        self, mass_1: float = 3.5, mass_2: float = 1.5, spring_constant_1: float = 2.0, spring_constant_2: float = 2.0,
        damping_1: float = 0.05, damping_2: float = 0.05, **settings: Any,
    ):
        self._set_parameters(mass_1=mass_1, mass_2=mass_2, spring_constant_1=spring_constant_1,
                             spring_constant_2=spring_constant_2, damping_1=damping_1, damping_2=damping_2)
        super().__init__(**settings)

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        m1, m2 = self.mass_1, self.mass_2
        k1, k2 = self.spring_constant_1, self.spring_constant_2
        d1, d2 = self.damping_1, self.damping_2
        a = np.array(
            [
                [0.0, 0.0, 1.0, 0.0],
                [0.0, 0.0, 0.0, 1.0],
                [-(k1 + k2) / m1, k2 / m1, -(d1 + d2) / m1, d2 / m1],
                [k2 / m2, -k2 / m2, d2 / m2, -d2 / m2],
            ]
        )
        b = np.array([[0.0], [0.0], [0.0], [1.0 / m2]])
        return a, b
