"""The Bicycle (Bike) domain: lean dynamics of a bicycle with a fixed rider, steered by the handlebar rate."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from .core import ArrayLike, LinearControlEnv, ParameterCheck, check_interval, check_positive


def _check_head_angle(owner: str, name: str, value: Any, unit: str) -> float:
    """The head tube's angle to the ground lies in ``(0, π/2]``."""
    return check_interval(owner, name, value, 0.0, math.pi / 2, unit)


class BicycleEnv(LinearControlEnv):
    """
    ## Description

    Bicycle (Bike) of Bou Ammar et al. (2015, §7): "a fixed rider, characterised by eight parameters; the goal
    is to keep the bike balanced as it rolls along the horizontal plane". The paper names no model; this is
    the second-order lean model of Åström, Klein & Lennartsson (2005, "Bicycle dynamics and control",
    IEEE Control Systems Magazine 25(4), the "simple model" with `J = m h²`, `D = m a h`), completed with the
    steering geometry — head angle `λ` and trail `c` — as the linearised Whipple model of Meijaard et al.
    (2007, Proc. R. Soc. A 463) has it for a point-mass rear frame (bicycle and rider rigidly joined, the
    "fixed rider") and a massless front fork without wheel gyroscopics.

    Bicycle and rider are a point mass `m` at height `h`, a distance `a` ahead of the rear contact, on a
    wheelbase `b`, rolling at constant speed `V`. `φ` is the lean angle (positive to the right), `δ` the steer
    angle about the head tube (positive to the right). Turning the handlebar by `δ` about an axis inclined at
    `λ` to the ground turns the front wheel by `δ sin λ` in the ground plane, and the trail makes the contact
    point swing as the fork turns, so the rear frame yaws at `ψ̇ = V (δ sin λ + (c / V) δ̇ sin λ) / b`. The
    centripetal acceleration of the mass (and the sideways shift of the support line by the trail, which
    lets gravity steer back) give the lean equation

    ```
    h² φ̈ = g h φ - (V h (a + c) sin λ / b) δ̇ - (sin λ / b) (V² h - g a c) δ,      δ̇ = ω
    ```

    The action is the steering rate `ω` (rad/s) the rider imposes on the handlebar. The mass cancels (it is
    kept as an argument because the paper counts it among the eight parameters, and for `parameters`).
    The trail's inertial coupling `-(a c h sin λ / b) δ̈` is dropped: it would make the input's derivative
    appear, and it equals the kept `δ̇` term times `a c / ((a + c) V)` ≈ 0.02 s times the relative rate of
    change of the steering rate — negligible unless the rider's steering rate changes within hundredths
    of a second. For `c = 0`, `λ = 90°` this is exactly Åström et
    al.'s model `J φ̈ = m g h φ - (D V / b) δ̇ - (m V² h / b) δ` (their sign convention differs).

    In state-space form with `x = (φ, φ̇, δ)`: `ẋ = A x + B ω`,
    `A = [[0, 1, 0], [g/h, 0, -sin λ (V² h - g a c)/(b h²)], [0, 0, 0]]`, `B = [[0], [-V (a + c) sin λ/(b h)], [1]]`.
    The upright bicycle with the handlebar held still is unstable (eigenvalue `sqrt(g/h)` ≈ 3 1/s): it falls
    unless the rider steers into the lean. One step holds `ω` for `dt` seconds, integrated exactly (zero-order
    hold, the default), with one RK4 step, or with one Euler step.

    ## Action Space

    `Box(-action_bound, action_bound, (1,), float64)`: the steering rate in rad/s (default bound 2 rad/s),
    clipped.

    ## Observation Space

    `Box(-inf, inf, (3,), float64)`, the state relative to the goal (upright, handlebar straight):

    | Num | Observation            | Min  | Max | Unit  |
    |-----|------------------------|------|-----|-------|
    | 0   | lean angle φ           | -Inf | Inf | rad   |
    | 1   | lean rate φ̇            | -Inf | Inf | rad/s |
    | 2   | steer angle δ          | -Inf | Inf | rad   |

    ## Rewards

    `r_t = -w_x ||x_t - x_goal|| - w_a ||a_t||`, `w_x = 2`, `w_a = 0.01` (authors' code; see `SimpleMassEnv`).

    ## Starting State

    `x_0 ~ N(start_mean, start_std² I)`, `start_mean = (0.1, 0, 0)`, `start_std = 0.01`. Task suites fix a
    `start_mean` per task from lean `[0.05, 0.2]` rad, lean rate `[-0.2, 0.2]` rad/s, steer `[-0.05, 0.05]` rad.

    ## Episode End

    1. Termination: never (fixed-length trajectories, as in the paper; the model is linear, so a bicycle
       left alone "falls" exponentially rather than hitting the ground — the cost grows accordingly).
    2. Truncation: after `horizon` steps (default 50).

    ## Arguments

    The eight physical parameters (the ranges are this package's choice; none are published):

    | Parameter     | Default           | Range (benchmark tasks) | Description                                  |
    |---------------|-------------------|-------------------------|----------------------------------------------|
    | `mass`        | 80.0              | [60, 100]               | mass m of bicycle and rider in kg            |
    | `com_height`  | 1.0               | [0.8, 1.2]              | height h of the centre of mass in m          |
    | `com_offset`  | 0.4               | [0.3, 0.5]              | a: centre of mass ahead of rear contact, m   |
    | `wheelbase`   | 1.0               | [0.9, 1.1]              | b in m                                       |
    | `trail`       | 0.08              | [0.05, 0.11]            | c in m                                       |
    | `head_angle`  | 1.2217 (70°)      | [65°, 75°]              | λ, head tube angle to the ground, in rad     |
    | `speed`       | 4.0               | [3, 6]                  | V in m/s                                     |
    | `gravity`     | 9.81              | [9.78, 9.83]            | g in m/s² (Earth's range)                    |
    | `action_bound`| 2.0               |                         | steering-rate bound in rad/s                 |
    | `start_mean`  | (0.1, 0, 0)       |                         | mean start state                             |
    | `integrator`  | `"exact"`         |                         | `"exact"`, `"rk4"` or `"euler"`              |

    and `dt` (0.05), `horizon` (50), `state_cost_weight` (2), `action_cost_weight` (0.01), `start_std` (0.01),
    `goal` (zeros) as for `SimpleMassEnv`.

    ## Version History

    * v0: Initial version.
    """

    domain: ClassVar[str] = "Bike"
    state_names: ClassVar[tuple[str, ...]] = ("lean_angle", "lean_rate", "steer_angle")
    action_names: ClassVar[tuple[str, ...]] = ("steer_rate",)
    parameter_checks: ClassVar[dict[str, tuple[ParameterCheck, str]]] = {
        "mass": (check_positive, "kg"), "com_height": (check_positive, "m"), "com_offset": (check_positive, "m"),
        "wheelbase": (check_positive, "m"), "trail": (check_positive, "m"), "head_angle": (_check_head_angle, "rad"),
        "speed": (check_positive, "m/s"), "gravity": (check_positive, "m/s^2"),
    }
    default_action_bound: ClassVar[ArrayLike] = 2.0
    default_start_mean: ClassVar[tuple[float, ...]] = (0.1, 0.0, 0.0)

    def __init__(
        self, mass: float = 80.0, com_height: float = 1.0, com_offset: float = 0.4, wheelbase: float = 1.0,
        trail: float = 0.08, head_angle: float = math.radians(70.0), speed: float = 4.0, gravity: float = 9.81,
        **settings: Any,
    ):
        self._set_parameters(
            mass=mass, com_height=com_height, com_offset=com_offset, wheelbase=wheelbase, trail=trail,
            head_angle=head_angle, speed=speed, gravity=gravity,
        )
        if self.com_offset >= self.wheelbase:
            raise ValueError(
                f"{type(self).__name__}: `com_offset` (centre of mass ahead of the rear contact) must be smaller than "
                f"`wheelbase`, got com_offset={self.com_offset!r}, wheelbase={self.wheelbase!r}"
            )
        super().__init__(**settings)

    def continuous_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        h, a, b, c = self.com_height, self.com_offset, self.wheelbase, self.trail
        v, g, s = self.speed, self.gravity, math.sin(self.head_angle)
        lean_from_steer = -s * (v * v * h - g * a * c) / (b * h * h)
        lean_from_rate = -v * (a + c) * s / (b * h)
        a_mat = np.array([[0.0, 1.0, 0.0], [g / h, 0.0, lean_from_steer], [0.0, 0.0, 0.0]])
        b_mat = np.array([[0.0], [lean_from_rate], [1.0]])
        return a_mat, b_mat
