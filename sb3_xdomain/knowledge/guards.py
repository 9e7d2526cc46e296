"""Numerical guards of the knowledge base: the scale of α_t, Γ_t it supports, and clear errors where float64 ends.

The statistics sum ``(s sᵀ) ⊗ Γ``, ``s ⊗ Γα`` and ``αᵀ Γ α`` over the tasks, and the Lasso squares ``Uᵀ α``
(``||Uᵀ α||² = αᵀ Γ α``). A task whose α or Γ is so large that these overflow is refused before anything changes,
with a message that gives the supported scale; every other numerical failure (an overflow in a solve, a library
error of scikit-learn, NumPy or SciPy) becomes a ``ValueError`` that says what is wrong and what to do, and the
knowledge base is left as it was.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

#: The largest |α_i| and |Γ_ij| the knowledge base accepts.
MAX_ENTRY = 1e100
#: The largest αᵀ Γ α (a task's contribution to the statistic c_g; ||Uᵀ α||² in the Lasso) it accepts.
MAX_ENERGY = 1e200
#: What to do about a task beyond the supported scale.
NORMALISE_HINT = (
    "Normalise the task's observations and rewards (e.g. stable_baselines3's VecNormalize, or a wrapper that "
    "rescales them) so that α_t and Γ_t are of order 1, or weight Γ_t by the Fisher information "
    "(base_learner_kwargs=dict(hessian_weighting='fisher'))"
)
SUPPORTED_SCALE = f"|α_i| <= {MAX_ENTRY:.0e}, |Γ_ij| <= {MAX_ENTRY:.0e} and αᵀΓα <= {MAX_ENERGY:.0e}"
#: The errors numerical libraries raise on overflowing or degenerate data (turned into clear ``ValueError``s).
LIBRARY_ERRORS = (ArithmeticError, np.linalg.LinAlgError, ValueError)


def _energy(alpha: np.ndarray, hessian: np.ndarray) -> float:
    """|αᵀ Γ α| without overflow (scaled by the largest entries first), ``inf`` beyond float64."""
    a_max = float(np.abs(alpha).max(initial=0.0))
    h_max = float(np.abs(hessian).max(initial=0.0))
    if a_max == 0.0 or h_max == 0.0:
        return 0.0
    unit = alpha / a_max
    scaled = abs(float(unit @ (hessian / h_max) @ unit))
    if scaled == 0.0:
        return 0.0
    log10 = math.log10(scaled) + 2.0 * math.log10(a_max) + math.log10(h_max)
    return math.inf if log10 > 308.0 else 10.0**log10


def check_input_scale(task: str, alpha: np.ndarray, hessian: np.ndarray) -> None:
    """Refuse a task's finite α_t, Γ_t whose magnitude would overflow the statistics (see :data:`SUPPORTED_SCALE`)."""
    a_max = float(np.abs(alpha).max(initial=0.0))
    h_max = float(np.abs(hessian).max(initial=0.0))
    energy = _energy(alpha, hessian) if a_max <= MAX_ENTRY and h_max <= MAX_ENTRY else math.inf
    if a_max > MAX_ENTRY or h_max > MAX_ENTRY or energy > MAX_ENERGY:
        raise ValueError(
            f"α and Γ of task {task!r} are too large for the knowledge base's float64 statistics (max |α_i| = "
            f"{a_max:.3g}, max |Γ_ij| = {h_max:.3g}, αᵀΓα = {energy:.3g}); supported: {SUPPORTED_SCALE}. "
            f"{NORMALISE_HINT}. Nothing was changed"
        )


def too_large(what: str) -> ValueError:
    """The error for a computation that overflowed float64 although each task was within the supported scale."""
    return ValueError(
        f"{what} overflowed float64: the knowledge base's statistics or its L, Ψ_g, codes are too large (each "
        f"task should be within {SUPPORTED_SCALE}, and a tiny Γ_t with mu1 = 0 can give huge codes: keep mu1 > 0). "
        f"{NORMALISE_HINT}. Nothing was changed"
    )


def library_error(what: str, error: BaseException) -> ValueError:
    """A library's error (scikit-learn, NumPy, SciPy) on the knowledge base's numbers, as a clear ``ValueError``."""
    return ValueError(
        f"{what} failed in {type(error).__module__}.{type(error).__name__} ({error}): the numbers are degenerate or "
        f"beyond float64 (supported: {SUPPORTED_SCALE}; keep mu1 > 0). {NORMALISE_HINT}. Nothing was changed"
    )


def all_finite(*arrays: Any) -> bool:
    """Whether every array (or number) is finite."""
    return all(bool(np.all(np.isfinite(array))) for array in arrays)


def objective_before_update(kb: Any) -> float:
    """ê before an update of L/Ψ, refused when float64 cannot hold it (every step would be meaningless)."""
    with np.errstate(over="ignore", invalid="ignore"):
        value = kb.objective()
    if not np.isfinite(value):
        raise too_large(f"the objective ê (eq. 5) before the {kb.update_rule} update of L/Ψ")
    return value


def divergence(rule: str, before: float, after: float, factor: float) -> str | None:
    """Why an update of L/Ψ that took ê from ``before`` to ``after`` counts as diverged, or ``None``."""
    if np.isfinite(after) and after <= factor * max(before, 1.0):
        return None
    if rule == "gradient":
        advice = "lower learning_rate_L / learning_rate_psi or leave them None (automatic)"
    else:  # a block minimiser raises ê only through rounding: a (nearly) singular system
        advice = "its system is (nearly) singular: keep damping > 0 (default 0.1) and mu2, mu3 > 0"
    return f"the {rule} update of L/Ψ diverged (objective from {before:.3g} to {after:.3g}); {advice}"
