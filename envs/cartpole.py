"""Cart-pole domains with their nonlinear equations of motion: Cart-Pole (CP) and Double Cart-Pole (DCP)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from .core import ControlEnv, ParameterCheck, check_nonnegative, check_positive
from .kernels import DOUBLE_CART_POLE_CONSTANTS, cart_pole_accelerations, double_cart_pole_accelerations
from .numerics import sin_cos


class CartPoleEnv(ControlEnv):
    """
    ## Description

    Cart-Pole (CP) of Bou Ammar et al. (2015, §7; PG-ELLA, 2014): a uniform pole hinged on a cart that moves on
    a straight track; a horizontal force on the cart must keep the pole upright. Unlike Gymnasium's
    `CartPole-v1` the force is continuous, the track has viscous friction and the pole length, the masses and
    the friction are arguments.

    The equations of motion are the nonlinear ones of Barto, Sutton & Anderson (1983), as corrected and
    re-derived by Florian (2007, "Correct equations for the dynamics of the cart-pole system"), with viscous
    cart friction `-d ẋ` in place of Coulomb friction and without joint friction. With `ℓ = l/2` the distance
    from the hinge to the pole's centre of mass, `M` the cart and `m` the pole mass, `θ` the pole angle from
    the upright (positive when the tip leans towards +x) and `F` the force (Lagrange's equations of a cart and
    a uniform rod, moment of inertia `m l²/12` about its centre):

    ```
    (M + m) ẍ + m ℓ cos θ θ̈ = F - d ẋ + m ℓ θ̇² sin θ
    m ℓ cos θ ẍ + (4/3) m ℓ² θ̈ = m g ℓ sin θ
    ```

    which give Florian's `θ̈ = (g sin θ + cos θ (-F + d ẋ - m ℓ θ̇² sin θ)/(M + m)) / (ℓ (4/3 - m cos² θ/(M + m)))`
    and `ẍ = (F - d ẋ + m ℓ (θ̇² sin θ - θ̈ cos θ)) / (M + m)`. One step holds `F` for `dt` seconds and
    integrates these equations with `substeps` (default 2) classical fourth-order Runge-Kutta steps of
    `dt / substeps` (`integrator="rk4"`, the default) or explicit Euler steps (`"euler"`, the scheme of the
    authors' code). Two substeps keep the energy error of a frictionless, falling pole below 1e-4 over an
    episode.

    Without control the upright position is unstable (the linearisation has the real eigenvalue
    `sqrt(6 g (M + m) / (l (4 M + m)))`, 4-10 1/s for the benchmark's poles): the pole falls and swings below
    the cart. The angle is not wrapped, so the observation stays continuous.

    ## Action Space

    `Box(-action_bound, action_bound, (1,), float64)`: the force on the cart in N (default bound 20 N), clipped.

    ## Observation Space

    `Box(-inf, inf, (4,), float64)`, the state relative to the goal (the goal is the upright pole at rest at
    the track's origin):

    | Num | Observation            | Min  | Max | Unit  |
    |-----|------------------------|------|-----|-------|
    | 0   | cart position x        | -Inf | Inf | m     |
    | 1   | cart velocity ẋ        | -Inf | Inf | m/s   |
    | 2   | pole angle θ           | -Inf | Inf | rad   |
    | 3   | pole angular velocity θ̇ | -Inf | Inf | rad/s |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||`, `w_x = 2`, `w_a = 0.01` (authors' code; see `SimpleMassEnv`).

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)`, `start_mean = (0.5, 0, 0.1, 0)` (pole 5.7° from the upright),
    `start_std = 0.01`. Task suites fix a `start_mean` per task from cart position `[0.2, 1]` m, velocity
    `[-0.2, 0.2]` m/s, angle `[0.05, 0.2]` rad and angular velocity `[-0.2, 0.2]` rad/s: within 0.2 rad of the
    upright a linear controller catches the pole well inside the force bound.

    ## Episode End

    1. Termination: never (fixed-length trajectories, as in the paper; a fallen pole keeps costing).
    2. Truncation: after `horizon` steps (default 50).

    ## Arguments

    | Parameter            | Default              | Range (benchmark tasks) | Description                        |
    |----------------------|----------------------|-------------------------|------------------------------------|
    | `cart_mass`          | 1.0                  | [0.5, 1.5]              | cart mass M in kg                  |
    | `pole_mass`          | 0.15                 | [0.1, 0.2]              | pole mass m in kg                  |
    | `pole_length`        | 0.5                  | [0.2, 0.8]              | full pole length l in m            |
    | `damping`            | 0.05                 | [0.01, 0.09]            | cart friction d in N s/m           |
    | `gravity`            | 9.81                 |                         | g in m/s²                          |
    | `action_bound`       | 20.0                 |                         | force bound in N                   |
    | `start_mean`         | (0.5, 0, 0.1, 0)     |                         | mean start state                   |
    | `integrator`         | `"rk4"`              |                         | `"rk4"` or `"euler"`               |
    | `substeps`           | 2                    |                         | integrator steps per env step      |

    and `dt` (0.05), `horizon` (50), `state_cost_weight` (2), `action_cost_weight` (0.01), `start_std` (0.01),
    `goal` (zeros) as for `SimpleMassEnv`. The ranges are those of the PG-ELLA paper.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "CP"
    state_names: ClassVar[tuple[str, ...]] = ("cart_position", "cart_velocity", "pole_angle", "pole_angular_velocity")
    action_names: ClassVar[tuple[str, ...]] = ("force",)
    stackable: ClassVar[bool] = True  # the physics is elementwise in the parameters (stack_tasks)
    compiled_kernel: ClassVar[str | None] = "cartpole"  # sb3_xdomain.envs.compiled.kernel_for
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {
        "cart_mass": (check_positive, "kg"), "pole_mass": (check_positive, "kg"), "pole_length": (check_positive, "m"),
        "damping": (check_nonnegative, "N s/m"), "gravity": (check_positive, "m/s^2"),
    }
    default_start_mean: ClassVar[tuple[float, ...]] = (0.5, 0.0, 0.1, 0.0)
    default_substeps: ClassVar[int | None] = 2

    def __init__(
        self, cart_mass: float = 1.0, pole_mass: float = 0.15, pole_length: float = 0.5, damping: float = 0.05,
        gravity: float = 9.81, **settings: Any,
    ):
        self._set_parameters(
            cart_mass=cart_mass, pole_mass=pole_mass, pole_length=pole_length, damping=damping, gravity=gravity
        )
        super().__init__(**settings)

    def _derivatives(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        # The equations of motion are those the compiled kernels run: one function, the same operations.
        x_dot, theta_dot = state[1], state[3]
        sin, cos = sin_cos(state[2])
        x_acc, theta_acc = cart_pole_accelerations(
            x_dot, sin, cos, theta_dot, action[0], self.cart_mass, self.pole_mass, 0.5 * self.pole_length,
            self.damping, self.gravity,
        )
        out = np.empty_like(state)
        out[0], out[1], out[2], out[3] = x_dot, x_acc, theta_dot, theta_acc
        return out

    def _advance(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        return self._integrate(state, action)

    def energy(self, state: np.ndarray) -> np.ndarray:
        """Mechanical energy (J) of each row of absolute states: conserved when ``damping=0`` and ``F=0``."""
        big_m, m, g = self.cart_mass, self.pole_mass, self.gravity
        half = 0.5 * self.pole_length
        x_dot, theta, theta_dot = state[:, 1], state[:, 2], state[:, 3]
        kinetic = (
            0.5 * (big_m + m) * x_dot**2
            + m * half * x_dot * theta_dot * np.cos(theta)
            + 0.5 * (4.0 / 3.0) * m * half**2 * theta_dot**2
        )
        return kinetic + m * g * half * np.cos(theta)


class DoubleCartPoleEnv(ControlEnv):
    """
    ## Description

    Double Cart-Pole (DCP) of Bou Ammar et al. (2015, §7): two uniform poles in series on a cart — pole 1 hinged
    on the cart, pole 2 hinged on the tip of pole 1 — balanced upright by a horizontal force on the cart.

    The equations of motion are the standard Lagrangian model of a double inverted pendulum on a cart, in the
    form of Bogdanov (2004, "Optimal control of a double inverted pendulum on a cart", OGI tech. report
    CSE-04-006): `D(θ) q̈ + C(θ, θ̇) θ̇ + G(θ) = H F` with `q = (x, θ₁, θ₂)`, absolute pole angles from the
    upright (positive when a tip leans towards +x), uniform rods (`ℓᵢ = lᵢ/2`, `Iᵢ = mᵢ lᵢ²/12`), plus viscous
    cart friction `-d ẋ`:

    ```
    D = [[M + m₁ + m₂,              (m₁ℓ₁ + m₂l₁) cos θ₁,        m₂ℓ₂ cos θ₂        ],
         [(m₁ℓ₁ + m₂l₁) cos θ₁,     m₁ℓ₁² + I₁ + m₂l₁²,          m₂l₁ℓ₂ cos(θ₁ - θ₂)],
         [m₂ℓ₂ cos θ₂,              m₂l₁ℓ₂ cos(θ₁ - θ₂),          m₂ℓ₂² + I₂         ]]
    D q̈ = [F - d ẋ + (m₁ℓ₁ + m₂l₁) θ̇₁² sin θ₁ + m₂ℓ₂ θ̇₂² sin θ₂,
           (m₁ℓ₁ + m₂l₁) g sin θ₁ - m₂l₁ℓ₂ θ̇₂² sin(θ₁ - θ₂),
           m₂ℓ₂ g sin θ₂ + m₂l₁ℓ₂ θ̇₁² sin(θ₁ - θ₂)]
    ```

    (`D` is solved row by row in closed form, by Cramer's rule.) One step holds `F` for `dt` seconds and
    integrates with `substeps` (default 4) fourth-order Runge-Kutta steps of `dt / substeps` (`"rk4"`,
    default) or Euler steps (`"euler"`). The light outer pole makes the equations stiff once the poles fall:
    in a frictionless fall from ±0.3 rad the energy error after 50 steps is about 35 % with 2 substeps, 2 % with
    4 and 0.05 % with 8. Near upright, where the controllers act, all three agree to 1e-6. The default of 4
    halves the cost of 8 (the double cart-pole is the most expensive domain of the suite by far) at a 2 % energy
    error in falls; pass `substeps=8` for a more faithful fall. The upright position is unstable, with two
    unstable modes.

    ## Action Space

    `Box(-action_bound, action_bound, (1,), float64)`: the force on the cart in N (default bound 20 N), clipped.

    ## Observation Space

    `Box(-inf, inf, (6,), float64)`, the state relative to the goal (both poles upright, at rest, cart at 0):

    | Num | Observation                 | Min  | Max | Unit  |
    |-----|-----------------------------|------|-----|-------|
    | 0   | cart position x             | -Inf | Inf | m     |
    | 1   | cart velocity ẋ             | -Inf | Inf | m/s   |
    | 2   | angle of pole 1, θ₁         | -Inf | Inf | rad   |
    | 3   | angular velocity θ̇₁         | -Inf | Inf | rad/s |
    | 4   | angle of pole 2, θ₂         | -Inf | Inf | rad   |
    | 5   | angular velocity θ̇₂         | -Inf | Inf | rad/s |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||`, `w_x = 2`, `w_a = 0.01` (authors' code; see `SimpleMassEnv`).

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)`, `start_mean = (0.2, 0, 0.05, 0, -0.03, 0)`, `start_std = 0.01`.
    Task suites fix a `start_mean` per task from cart position `[0.1, 0.5]` m, angles `[0.02, 0.08]` and
    `[-0.05, 0.05]` rad, and rates within ±0.1 (m/s, rad/s): close enough to the upright for a linear
    controller to recover within the force bound.

    ## Episode End

    1. Termination: never (fixed-length trajectories, as in the paper).
    2. Truncation: after `horizon` steps (default 50).

    ## Arguments

    No ranges are published for this domain; the benchmark's are chosen around the single cart-pole's.

    | Parameter            | Default                    | Range (benchmark tasks) | Description              |
    |----------------------|----------------------------|-------------------------|--------------------------|
    | `cart_mass`          | 1.0                        | [0.5, 1.5]              | cart mass M in kg        |
    | `pole_mass_1`        | 0.15                       | [0.1, 0.2]              | mass m₁ of pole 1 in kg  |
    | `pole_mass_2`        | 0.1                        | [0.05, 0.15]            | mass m₂ of pole 2 in kg  |
    | `pole_length_1`      | 0.6                        | [0.4, 0.8]              | length l₁ in m           |
    | `pole_length_2`      | 0.4                        | [0.2, 0.6]              | length l₂ in m           |
    | `damping`            | 0.05                       | [0.01, 0.09]            | cart friction d, N s/m   |
    | `gravity`            | 9.81                       |                         | g in m/s²                |
    | `action_bound`       | 20.0                       |                         | force bound in N         |
    | `start_mean`         | (0.2, 0, 0.05, 0, -0.03, 0)|                         | mean start state         |
    | `integrator`         | `"rk4"`                    |                         | `"rk4"` or `"euler"`     |
    | `substeps`           | 4                          |                         | integrator steps per step|

    and `dt` (0.05), `horizon` (50), `state_cost_weight` (2), `action_cost_weight` (0.01), `start_std` (0.01),
    `goal` (zeros) as for `SimpleMassEnv`.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "DCP"
    state_names: ClassVar[tuple[str, ...]] = (
        "cart_position",
        "cart_velocity",
        "pole_1_angle",
        "pole_1_angular_velocity",
        "pole_2_angle",
        "pole_2_angular_velocity",
    )
    action_names: ClassVar[tuple[str, ...]] = ("force",)
    stackable: ClassVar[bool] = True  # the physics is elementwise in the parameters (stack_tasks)
    compiled_kernel: ClassVar[str | None] = "double_cartpole"
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {
        "cart_mass": (check_positive, "kg"), "pole_mass_1": (check_positive, "kg"),
        "pole_mass_2": (check_positive, "kg"), "pole_length_1": (check_positive, "m"),
        "pole_length_2": (check_positive, "m"), "damping": (check_nonnegative, "N s/m"),
        "gravity": (check_positive, "m/s^2"),
    }
    default_start_mean: ClassVar[tuple[float, ...]] = (0.2, 0.0, 0.05, 0.0, -0.03, 0.0)
    default_substeps: ClassVar[int | None] = 4

    def __init__(
        self, cart_mass: float = 1.0, pole_mass_1: float = 0.15, pole_mass_2: float = 0.1, pole_length_1: float = 0.6,
        pole_length_2: float = 0.4, damping: float = 0.05, gravity: float = 9.81, **settings: Any,
    ):
        self._set_parameters(
            cart_mass=cart_mass, pole_mass_1=pole_mass_1, pole_mass_2=pole_mass_2, pole_length_1=pole_length_1,
            pole_length_2=pole_length_2, damping=damping, gravity=gravity,
        )
        super().__init__(**settings)  # (which calls _precompute)

    def _precompute(self) -> None:
        # The constant parts of D and of the right-hand side, computed once rather than in every RK4 stage.
        m0, m1, m2, g = self.cart_mass, self.pole_mass_1, self.pole_mass_2, self.gravity
        l1, l2 = self.pole_length_1, self.pole_length_2
        h1, h2 = 0.5 * l1, 0.5 * l2
        self._d11 = m0 + m1 + m2
        self._c1 = m1 * h1 + m2 * l1  # first moment of pole 1 and the mass it carries
        self._c2 = m2 * h2
        self._d22 = m1 * h1 * h1 + m1 * l1 * l1 / 12.0 + m2 * l1 * l1
        self._d33 = m2 * h2 * h2 + m2 * l2 * l2 / 12.0
        self._c12 = m2 * l1 * h2
        self._g1 = self._c1 * g
        self._g2 = self._c2 * g

    def _derivatives(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        # The equations of motion are those the compiled kernels run: one function, the same operations.
        x_dot, w1, w2 = state[1], state[3], state[5]
        s1, c1 = sin_cos(state[2])
        s2, c2 = sin_cos(state[4])
        constants = tuple(getattr(self, name) for name in DOUBLE_CART_POLE_CONSTANTS)
        x_acc, acc1, acc2 = double_cart_pole_accelerations(x_dot, s1, c1, w1, s2, c2, w2, action[0], constants)
        out = np.empty_like(state)
        out[0], out[1], out[2], out[3], out[4], out[5] = x_dot, x_acc, w1, acc1, w2, acc2
        return out

    def _advance(self, state: np.ndarray, action: np.ndarray) -> np.ndarray:
        return self._integrate(state, action)

    def energy(self, state: np.ndarray) -> np.ndarray:
        """Mechanical energy (J) of each row of absolute states: conserved when ``damping=0`` and ``F=0``."""
        v, t1, w1, t2, w2 = state[:, 1], state[:, 2], state[:, 3], state[:, 4], state[:, 5]
        kinetic = 0.5 * (
            self._d11 * v * v
            + self._d22 * w1 * w1
            + self._d33 * w2 * w2
            + 2.0 * self._c1 * np.cos(t1) * v * w1
            + 2.0 * self._c2 * np.cos(t2) * v * w2
            + 2.0 * self._c12 * np.cos(t1 - t2) * w1 * w2
        )
        return kinetic + self._g1 * np.cos(t1) + self._g2 * np.cos(t2)
