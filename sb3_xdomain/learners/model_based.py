"""A model-based base learner: certainty-equivalent control of a linear model fitted to the round's own batch.

From one batch of a task (N trajectories of M steps) it fits (:mod:`sb3_xdomain.learners.system_id`)

    x_{m+1} ≈ A x_m + B ā_m + c,  ā = clip(a, −b, b)   (the dynamics, weighted least squares, b estimated)
    −r_m   ≈ q(z_m) = k + z_mᵀ H z_m,  z = [x; ā]       (the cost, a local quadratic, H made PSD)

and returns as α_t the stationary linear gain that is optimal for this model (certainty equivalence): the LQR gain
of ``(A, B, H)`` (``scipy.linalg.solve_discrete_are``) refined by L-BFGS on the model's own finite-horizon cost

    J(Θ) = mean_i Σ_{m<M} γ^m q(x̂_m, ū_m),  ū_m = clip(Θ x̂_m, −b, b),  x̂_0 = x_{i,0},  x̂_{m+1} = A x̂_m + B ū_m + c,

over the batch's empirical start states and its horizon M (with its exact gradient, :mod:`~sb3_xdomain.learners.
model_cost`). Γ_t is the Hessian ``∇²J`` at α_t (central differences of that gradient), symmetrised and floored to
positive definite. Mania, Tu & Recht (NeurIPS 2019, "Certainty
equivalence is efficient for linear quadratic control") show why this uses few samples on linear tasks: the
sub-optimality of the CE controller is quadratic in the model error. The derivation, the choices and when it fails
(strongly nonlinear tasks, costs far from quadratic) are in ``docs/base_learners.md``.

The policy features may carry constant columns (the policy's bias feature, a 1 on every step, with ``use_bias``):
they are not states. They are detected on the batch (a column with one value on every valid step) and enter the
model as part of the offset ``c``; their gain entries act as a constant action and are optimised by J like the rest.
Nothing here reads the environment: only the batch's observations, actions (as sampled, before any clipping by the
environment: the saturation is estimated from the fit) and rewards.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import scipy.optimize

from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.learners.base import BaseLearner, PolicyGradientResult
from sb3_xdomain.learners.model_cost import cost_and_gradient, cost_hessian
from sb3_xdomain.learners.system_id import ModelFitError, TaskModel, fit_model


def lqr_gain(model: TaskModel) -> np.ndarray | None:
    """The infinite-horizon LQR gain ``K`` ``(n_a, n_s)`` of ``(A, B)`` with cost ``H`` (``None`` if it has none)."""
    a, b, h = model.a_matrix, model.b_matrix, model.cost_hessian
    n_s = a.shape[0]
    q, s, r = h[:n_s, :n_s], h[:n_s, n_s:], h[n_s:, n_s:]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = scipy.linalg.solve_discrete_are(a, b, q, r, s=s)
            gain = -np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a + s.T)
    except (np.linalg.LinAlgError, ValueError):
        return None
    return gain if np.all(np.isfinite(gain)) else None


def cautious_gain(model: TaskModel, theta: np.ndarray, action_cost_factor: float) -> np.ndarray | None:
    """The LQR gain of ``(A, B)`` under the fitted cost with its action block ``H_uu`` raised ``action_cost_factor``
    times, as a full ``(n_a, n_x)`` gain (the constant features' entries from ``theta``); ``None`` without one.

    "Expensive control": as the action cost grows the LQR gain moves from the certainty-equivalent one, which is
    optimal for this model and, as the return rewards, close to the edge of its stable set, towards the gentlest
    gain that still stabilises the model (the unstable poles mirrored into the unit circle). A *new* task of the
    group has other dynamics; on the double cart-pole the mean of the group's CE gains is too stiff for a lighter
    task than any known one, and the mean of these gentler gains is not (``docs/prior.md``, "A cautious start").
    """
    n_s = model.a_matrix.shape[0]
    hessian = model.cost_hessian.copy()
    hessian[n_s:, n_s:] *= action_cost_factor
    gain = lqr_gain(dataclasses.replace(model, cost_hessian=hessian))
    if gain is None:
        return None
    full = np.array(theta, dtype=np.float64, copy=True)
    full[:, model.states] = gain
    return full


HESSIAN_SCALES = ("model", "fisher")


class ModelBasedLearner(BaseLearner):
    """Certainty-equivalent control of a linear model and a quadratic cost fitted to the batch (module docstring).

    The round samples ``a ~ N(Θ x, σ² I)`` like eNAC (the exploration noise excites ``B``). :meth:`step` fits the
    model (:func:`fit_model`), starts from the better (in ``J``) of θ and the model's LQR gain, refines it by L-BFGS
    on ``J`` and returns ``α = θ + step_fraction · (K − θ)``; Γ_t is ``∇²J(α)`` made positive definite.

    **Fallback.** When the design does not identify the model (a condition number above 1e12, the cost has no
    curvature), or the model's cost or its minimiser is not finite (an unstable model that neither the LQR nor
    L-BFGS stabilises from θ), the step is ``α = θ`` with the :class:`~sb3_xdomain.learners.BaseLearner` Γ of the
    batch (a ``RuntimeWarning`` says why): the learner never returns NaN.

    **The scale of Γ_t** weighs the tasks against each other in the knowledge base (eq. 5). ``"model"``: the
    Hessian of the model's expected cost of one episode, in units of the rewards (a second-order expansion of the
    task's loss around α_t, so eq. 5 sums the tasks' approximate losses). ``"fisher"``: the same matrix rescaled
    to the trace of the Fisher Γ of the batch (``mean Σ_m I ⊗ x xᵀ / σ²``, what the other learners report with
    ``hessian_weighting="fisher"``), so that only its shape comes from the model. ``"fisher"`` is the default: the
    raw ``∇²J`` is 10–10⁴ times smaller than the Fisher Γ the knowledge base's settings were tuned with, and it
    spreads over three orders of magnitude from domain to domain (a saturating gain makes ``J`` nearly flat), so a
    task can drop out of eq. 5 (measured in ``docs/base_learners.md``).

    :param step_fraction: the damping of the step toward the certainty-equivalent gain, in (0, 1] (1: the CE gain)
    :param refine_iterations: L-BFGS iterations on ``J`` after the LQR (0: the LQR gain, or θ, as it is)
    :param model_ridge: the ridge of both least-squares fits, relative to the scaled design (unit-RMS columns)
    :param cost_floor: the smallest eigenvalue of the fitted cost's ``H`` and of its action block, relative to
        ``λ_max(H)``
    :param hessian_scale: ``"model"`` or ``"fisher"``, the scale of Γ_t (above)
    :param locality: the fits weigh a step by ``exp(−½ ||x||² / ρ²)``, ``ρ = locality · RMS ||x_0||``
        (:func:`locality_weights`); ``None``: unweighted
    :param cost_linear: fit the linear terms ``lᵀ z`` of the cost; ``False`` centres the quadratic at the origin
        of the features (the point a linear policy regulates to)
    :param cost_prior: the ridge of the cost fit toward the isotropic cost of
        :func:`~sb3_xdomain.learners.system_id.isotropic_cost` (in the fit's unit-RMS columns) instead of toward 0:
        the curvature in the directions the batch leaves open; 0: a plain ridge ``model_ridge``
    :param cautious_cost_factor: the factor on the fitted cost's action block of the gain every step also returns
        for the starts of the group's new tasks (:func:`cautious_gain`, ``PolicyGradientResult.cautious_alpha``;
        256, chosen on held-apart seeds, ``docs/prior.md``)
    :param hessian_radius: 0 (default): Γ_t is the local ``∇²J(α)``; ``r > 0``: each of its eigenvalues raised to the
        model's curvature over ``r ||α||`` along its eigenvector (:func:`secant_hessian`). With 1 it kept helicopter
        and bicycle gains whole inside the lifelong learner but cost double cart-pole tasks their policy
        (``docs/base_learners.md``); the knowledge base's ``loss_checks`` (with :class:`ModelExcessLoss`) is the default
        remedy instead

    The defaults (``locality=1``, ``cost_linear=False``, ``cost_prior=1e-2``, ``step_fraction=1``: alone, on suite
    seeds 1000–1004; ``hessian_scale="fisher"``: inside the lifelong algorithm, seeds 1000–1002) were chosen on
    held-apart seeds (``docs/base_learners.md``).
    :param base_settings: the discount γ of ``J``, and ``hessian_ridge``/``hessian_ridge_floor``, the floor of Γ_t's
        eigenvalues (relative to ``trace/d_g``, and absolute); ``hessian_weighting`` and ``normalize_weights`` are
        those of the fallback Γ; ``learning_rate`` and ``normalize_step`` are accepted, so that the algorithm can
        pass them to every learner, and unused
    """

    steps_along_gradient: ClassVar[bool] = False  # the step is to the model's optimum, not along a gradient

    def __init__(
        self,
        step_fraction: float = 1.0,
        refine_iterations: int = 100,
        model_ridge: float = 1e-8,
        cost_floor: float = 1e-6,
        hessian_scale: str = "fisher",
        locality: float | None = 1.0,
        cost_linear: bool = False,
        cost_prior: float = 1e-2,
        hessian_radius: float = 0.0,
        cautious_cost_factor: float = 256.0,
        **base_settings: Any,
    ) -> None:
        super().__init__(**base_settings)
        self.cautious_cost_factor = cautious_cost_factor
        self.hessian_radius = hessian_radius
        self.cost_prior = cost_prior
        self.cost_linear = cost_linear
        self.locality = locality
        self.step_fraction = step_fraction
        self.refine_iterations = refine_iterations
        self.model_ridge = model_ridge
        self.cost_floor = cost_floor
        self.hessian_scale = hessian_scale

    def _check_params(self) -> None:
        super()._check_params()
        if not (np.isfinite(self.step_fraction) and 0 < self.step_fraction <= 1):
            raise ValueError(f"step_fraction must lie in (0, 1], got {self.step_fraction}")
        if isinstance(self.refine_iterations, bool) or not (
            isinstance(self.refine_iterations, int | np.integer) and self.refine_iterations >= 0
        ):
            raise ValueError(f"refine_iterations must be an integer >= 0, got {self.refine_iterations!r}")
        for name in ("model_ridge", "cost_floor"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value < 1):
                raise ValueError(f"{name} must lie in [0, 1), got {value}")
        if self.locality is not None and not (np.isfinite(self.locality) and self.locality > 0):
            raise ValueError(f"locality must be None or a finite number > 0, got {self.locality}")
        if self.hessian_scale not in HESSIAN_SCALES:
            raise ValueError(f"hessian_scale must be one of {HESSIAN_SCALES}, got {self.hessian_scale!r}")
        if not (np.isfinite(self.hessian_radius) and self.hessian_radius >= 0):
            raise ValueError(f"hessian_radius must be a finite number >= 0, got {self.hessian_radius!r}")
        if not (np.isfinite(self.cautious_cost_factor) and self.cautious_cost_factor >= 1):
            raise ValueError(f"cautious_cost_factor must be a finite number >= 1, got {self.cautious_cost_factor!r}")

    # ------------------------------------------------------------------------------------------------ the model
    def fit(self, trajectories: Trajectories) -> TaskModel:
        """The batch's model (:func:`fit_model`), after the checks of the batch.

        :raises ValueError: NaN/inf on a valid step, wrong shapes, too few transitions
        :raises ModelFitError: a design that does not identify the model
        """
        self._check_params()
        trajectories.validate()
        return fit_model(trajectories, self.gamma, self.model_ridge, self.cost_floor, self.locality,
                         self.cost_linear, self.cost_prior)

    @staticmethod
    def model_cost(model: TaskModel, theta: np.ndarray) -> float:
        """``J(Θ)``: the model's mean cost of one episode of the mean action ``Θ x`` (θ flat or ``(n_a, n_x)``)."""
        return cost_and_gradient(model, theta, gradient=False)[0]

    def model_hessian(self, model: TaskModel, theta: np.ndarray) -> np.ndarray:
        """``∇²J(θ)`` ``(d_g, d_g)`` by central differences of the exact gradient, symmetrised (not yet made
        definite)."""
        return cost_hessian(model, theta)

    def certainty_equivalent_gain(self, model: TaskModel, theta: np.ndarray) -> np.ndarray | None:
        """The gain ``K`` ``(n_a, n_x)`` minimising ``J``: the better of θ and the LQR gain, refined by L-BFGS.

        :return: ``None`` when ``J`` is not finite at θ nor at the LQR gain
        """
        theta = np.asarray(theta, dtype=np.float64)
        candidates = [theta]
        lqr = lqr_gain(model)
        if lqr is not None:
            start = theta.copy()  # the constant features' entries (a feed-forward the LQR lacks) keep θ's values
            start[:, model.states] = lqr
            candidates.append(start)
        costs = [self.model_cost(model, c) for c in candidates]
        finite = [i for i, cost in enumerate(costs) if np.isfinite(cost)]
        if not finite:
            return None
        best = min(finite, key=lambda i: costs[i])
        gain, cost = candidates[best], costs[best]
        if self.refine_iterations > 0:
            refined = self._refine(model, gain)
            refined_cost = self.model_cost(model, refined)
            if np.all(np.isfinite(refined)) and np.isfinite(refined_cost) and refined_cost <= cost:
                gain = refined
        return gain

    def _refine(self, model: TaskModel, gain: np.ndarray) -> np.ndarray:
        """L-BFGS (``scipy.optimize.minimize``, exact gradients) on ``J / |J(gain)|`` from ``gain``."""
        scale = max(abs(self.model_cost(model, gain)), 1e-12)  # unit-free tolerances

        def value_and_gradient(flat: np.ndarray) -> tuple[float, np.ndarray]:
            value, gradient = cost_and_gradient(model, flat)
            if not np.isfinite(value):
                raise FloatingPointError
            return value / scale, gradient / scale  # type: ignore[operator]

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                solution = scipy.optimize.minimize(
                    value_and_gradient, gain.reshape(-1), jac=True, method="L-BFGS-B",
                    options={"maxiter": int(self.refine_iterations), "ftol": 1e-12, "gtol": 1e-9},
                )
        except FloatingPointError:
            return gain
        return solution.x.reshape(gain.shape)

    def definite(self, hessian: np.ndarray) -> np.ndarray:
        """``hessian`` with its eigenvalues raised to ``hessian_ridge · trace|·|/d_g + hessian_ridge_floor``."""
        eigenvalues, vectors = np.linalg.eigh(0.5 * (hessian + hessian.T))
        d_g = hessian.shape[0]
        floor = self.hessian_ridge * np.abs(eigenvalues).sum() / d_g + self.hessian_ridge_floor
        result = (vectors * np.maximum(eigenvalues, floor)) @ vectors.T
        return 0.5 * (result + result.T)

    # ------------------------------------------------------------------------------------------------ the step
    def gradient(self, theta: np.ndarray, sigma: float, trajectories: Trajectories) -> np.ndarray:
        """The model's ascent direction ``−∇J(θ)`` of the return (zero when the model cannot be fitted).

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions
        :param sigma: unused (the model does not depend on it)
        :param trajectories: the batch
        :return: ``(d_g,)`` row-major vec like θ
        """
        theta = self._theta_matrix(theta, trajectories)
        try:
            model = self.fit(trajectories)
        except ModelFitError:
            return np.zeros(theta.size)
        return self._model_gradient(model, theta)

    @staticmethod
    def _model_gradient(model: TaskModel, theta: np.ndarray) -> np.ndarray:
        _, gradient = cost_and_gradient(model, theta)
        return -gradient if gradient is not None and np.all(np.isfinite(gradient)) else np.zeros(theta.size)

    def _fallback(self, theta: np.ndarray, sigma: Any, trajectories: Trajectories, why: str) -> PolicyGradientResult:
        warnings.warn(f"the model-based learner stays at θ this round: {why}", RuntimeWarning, stacklevel=3)
        return PolicyGradientResult(
            alpha=theta.reshape(-1).copy(),
            hessian=self.hessian(sigma, trajectories),
            gradient=np.zeros(theta.size),
            mean_return=float(trajectories.returns.mean()),
        )

    def step(  # type: ignore[override]
        self, theta: np.ndarray, sigma: float | np.ndarray, trajectories: Trajectories
    ) -> PolicyGradientResult:
        """``α = θ + step_fraction · (K − θ)`` with ``K`` the model's CE gain, and ``Γ = ∇²J(α)`` made definite.

        :param theta: ``(n_a, n_x)`` the parameters that sampled the actions (a flat ``θ`` is read row-major)
        :param sigma: the σ the batch was sampled with (a scalar or ``(n_a,)``): only the fallback Γ and the
            ``"fisher"`` scale use it
        :param trajectories: the batch
        :return: α, Γ, the model's gradient ``−∇J(θ)`` and the batch's mean return
        :raises ValueError: on inputs of the wrong shape or with NaN/inf, or too few transitions to fit a model
        """
        self._check_params()
        trajectories.validate()
        theta = self._theta_matrix(theta, trajectories)
        try:
            model = self.fit(trajectories)
        except ModelFitError as error:
            return self._fallback(theta, sigma, trajectories, str(error))
        return self._model_step(model, theta, sigma, trajectories)

    def _model_step(
        self, model: TaskModel, theta: np.ndarray, sigma: Any, trajectories: Trajectories
    ) -> PolicyGradientResult:
        gain = self.certainty_equivalent_gain(model, theta)
        if gain is None:
            return self._fallback(theta, sigma, trajectories, "the model's cost is not finite at θ nor at its LQR gain")
        alpha = theta + self.step_fraction * (gain - theta)
        hessian = self.model_hessian(model, alpha)
        if not np.all(np.isfinite(hessian)):
            return self._fallback(theta, sigma, trajectories, "the model's cost has no finite curvature at α")
        if self.hessian_radius > 0:
            hessian = secant_hessian(model, alpha, hessian, self.hessian_radius * float(np.linalg.norm(alpha)))
        cautious = cautious_gain(model, alpha, self.cautious_cost_factor)
        scale = 1.0
        if self.hessian_scale == "fisher":
            fisher = self._fisher_twin().hessian(sigma, trajectories)
            scale = float(np.trace(fisher) / max(np.abs(np.linalg.eigvalsh(hessian)).sum(), 1e-300))
        excess_loss = ModelExcessLoss(model, alpha, scale)
        return PolicyGradientResult(
            alpha=alpha.reshape(-1),
            hessian=self.definite(scale * hessian),
            gradient=self._model_gradient(model, theta),
            mean_return=float(trajectories.returns.mean()),
            excess_loss=excess_loss,
            cautious_alpha=None if cautious is None else cautious.reshape(-1),
            relative_cost=excess_loss.relative,
        )

    def _fisher_twin(self) -> BaseLearner:
        """A copy of this learner whose :meth:`hessian` is the Fisher Γ (``w = 1``), for the ``"fisher"`` scale."""
        twin = ModelBasedLearner(gamma=self.gamma, hessian_weighting="fisher", hessian_ridge=self.hessian_ridge,
                                 hessian_ridge_floor=self.hessian_ridge_floor)
        return twin


def secant_hessian(model: TaskModel, alpha: np.ndarray, hessian: np.ndarray, radius: float) -> np.ndarray:
    """``∇²J(α)`` with each eigenvalue raised to the model's curvature over ``radius`` along its eigenvector,
    ``(J(α + r v) + J(α − r v) − 2 J(α)) / r²`` (at most the largest eigenvalue; ``inf`` where J is not finite):
    the quadratic ``||θ − α||²_Γ`` then does not call a direction free in which the cost only *starts* flat."""
    if radius <= 0:
        return hessian
    eigenvalues, vectors = np.linalg.eigh(0.5 * (hessian + hessian.T))
    top = float(eigenvalues[-1])
    cost = ModelBasedLearner.model_cost
    centre = cost(model, alpha)
    raised = eigenvalues.copy()
    for i in range(eigenvalues.size):
        step = radius * vectors[:, i].reshape(alpha.shape)
        curvature = (cost(model, alpha + step) + cost(model, alpha - step) - 2.0 * centre) / radius**2
        curvature = curvature if np.isfinite(curvature) else np.inf
        raised[i] = max(eigenvalues[i], min(curvature, top))
    result = (vectors * raised) @ vectors.T
    return 0.5 * (result + result.T)


class ModelExcessLoss:
    """``θ ↦ 2 κ (J(θ) − J(α))``: what the model says acting with ``θ`` instead of α costs, in the units of Γ_t.

    Near α (where ``∇J(α) = 0`` for the CE gain) ``J(θ) − J(α) ≈ ½ (θ − α)ᵀ ∇²J (θ − α)``, and Γ_t = κ ∇²J (κ the
    ``"fisher"`` scale, or 1), so this is what ``||θ − α||²_{Γ_t}`` approximates; far from α it is not quadratic (a
    gain shrunk along a direction the cost is flat in near α can destabilise the task). ``inf`` where ``J`` is not
    finite. A plain object rather than a closure, so that a result can be copied and pickled.

    :param model: the fitted model of the round
    :param alpha: ``(n_a, n_x)`` α_t
    :param scale: κ
    """

    def __init__(self, model: TaskModel, alpha: np.ndarray, scale: float) -> None:
        self.model, self.alpha, self.scale = model, np.array(alpha, dtype=np.float64), float(scale)
        self.reference: float | None = None  # J(α), at the first call: PG and PG-ELLA never call it

    def _costs(self, theta: np.ndarray) -> tuple[float, float]:
        """``(J(θ), J(α))``, J(α) computed once."""
        if self.reference is None:
            self.reference = ModelBasedLearner.model_cost(self.model, self.alpha)
        cost = ModelBasedLearner.model_cost(self.model, np.asarray(theta, dtype=np.float64).reshape(self.alpha.shape))
        return cost, self.reference

    def __call__(self, theta: np.ndarray) -> float:
        cost, reference = self._costs(theta)
        value = 2.0 * self.scale * (cost - reference)
        return float(value) if np.isfinite(value) else float("inf")

    def relative(self, theta: np.ndarray) -> float:
        """``log(J(θ) / J(α))``, the same cost relative to α's, free of the task's cost scale (``inf`` where either is
        not finite and positive): ``PolicyGradientResult.relative_cost``."""
        cost, reference = self._costs(theta)
        if not (np.isfinite(cost) and cost > 0 and np.isfinite(reference) and reference > 0):
            return float("inf")
        return float(np.log(cost / reference))
