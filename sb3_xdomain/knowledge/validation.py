"""Checks of a knowledge base's parameters and of the α_t, Γ_t it is given, before anything changes."""

from __future__ import annotations

from collections.abc import Hashable
from typing import Any

import numpy as np

from sb3_xdomain.knowledge.guards import check_input_scale
from sb3_xdomain.knowledge.statistics import KnowledgeState
from sb3_xdomain.knowledge.update_rules import UPDATE_RULES

PSI_INITS = ("fit", "identity", "random")
CODE_PRIORS = ("zero", "group_mean")
DESCRIPTOR_MODES = ("off", "zero_shot", "coupled")



def check_params(kb: KnowledgeState) -> None:
    """Raise a ``ValueError`` naming the first invalid constructor parameter of ``kb``, its value and the range."""
    if not (isinstance(kb.n_components, (int, np.integer)) and kb.n_components >= 1):
        raise ValueError(f"n_components must be an int >= 1, got {kb.n_components!r}")
    if kb.latent_dim is not None and not (
        isinstance(kb.latent_dim, (int, np.integer)) and kb.latent_dim >= 1
    ):
        raise ValueError(f"latent_dim must be None or an int >= 1, got {kb.latent_dim!r}")
    for name in ("mu1", "mu2", "mu3"):
        value = getattr(kb, name)
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    if kb.update_rule not in UPDATE_RULES:
        raise ValueError(f"update_rule must be one of {tuple(UPDATE_RULES)}, got {kb.update_rule!r}")
    for name in ("learning_rate_L", "learning_rate_psi"):
        value = getattr(kb, name)
        if value is not None and not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be None (automatic) or a finite number > 0, got {value!r}")
    if not (isinstance(kb.n_gradient_steps, (int, np.integer)) and kb.n_gradient_steps >= 1):
        raise ValueError(f"n_gradient_steps must be an int >= 1, got {kb.n_gradient_steps!r}")
    if not (np.isfinite(kb.damping) and kb.damping >= 0):
        raise ValueError(f"damping must be a finite number >= 0, got {kb.damping!r}")
    if kb.psi_init not in PSI_INITS:
        raise ValueError(f"psi_init must be one of {PSI_INITS}, got {kb.psi_init!r}")
    if not (isinstance(kb.lasso_max_iter, (int, np.integer)) and kb.lasso_max_iter >= 1):
        raise ValueError(f"lasso_max_iter must be an int >= 1, got {kb.lasso_max_iter!r}")
    if not (np.isfinite(kb.lasso_tol) and kb.lasso_tol > 0):
        raise ValueError(f"lasso_tol must be a finite number > 0, got {kb.lasso_tol!r}")
    if kb.code_prior not in CODE_PRIORS:
        raise ValueError(f"code_prior must be one of {CODE_PRIORS}, got {kb.code_prior!r}")
    if kb.descriptor_mode not in DESCRIPTOR_MODES:
        raise ValueError(f"descriptor_mode must be one of {DESCRIPTOR_MODES}, got {kb.descriptor_mode!r}")
    weight = kb.descriptor_weight
    if isinstance(weight, bool) or not isinstance(weight, (int, float, np.floating, np.integer)) or not (
        np.isfinite(weight) and weight >= 0
    ):
        raise ValueError(f"descriptor_weight must be a finite number >= 0, got {weight!r}")
    checks = kb.loss_checks
    if isinstance(checks, bool) or not isinstance(checks, (int, np.integer)) or checks < 0:
        raise ValueError(f"loss_checks must be an int >= 0 (0: no check), got {checks!r}")


def _float_array(value: Any, name: str, task: str) -> np.ndarray:
    try:
        return np.array(value, dtype=np.float64, copy=True)
    except (TypeError, ValueError, OverflowError) as error:
        raise ValueError(f"{name} of task {task!r} must be an array of numbers ({error})") from error


def checked_task_inputs(
    kb: KnowledgeState, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """α_t, Γ_t as float64 copies (Γ symmetrised) after checking shapes, finiteness, scale, symmetry and PSD-ness."""
    for name, value in (("task", task), ("group", group)):
        if not isinstance(value, Hashable):
            raise ValueError(f"the {name} name must be hashable (a str), got {type(value).__name__} {value!r}")
    alpha, hessian = _float_array(alpha, "alpha", task), _float_array(hessian, "hessian", task)
    if alpha.ndim != 1 or alpha.size == 0:
        raise ValueError(
            f"alpha must be a non-empty vector (the row-major vec of the (n_a, n_x) gain), got shape {alpha.shape}"
        )
    d_g = kb.param_dims_[group] if kb.has_group(group) else alpha.shape[0]
    if alpha.shape != (d_g,):
        raise ValueError(f"alpha of task {task!r} must have shape ({d_g},) for group {group!r}, got {alpha.shape}")
    if hessian.shape != (d_g, d_g):
        raise ValueError(
            f"hessian of task {task!r} must have shape ({d_g}, {d_g}) for group {group!r}, got {hessian.shape}"
        )
    if not np.all(np.isfinite(alpha)):
        raise ValueError(f"alpha of task {task!r} contains NaN or inf; the base learner diverged")
    if not np.all(np.isfinite(hessian)):
        raise ValueError(f"hessian of task {task!r} contains NaN or inf; the base learner diverged")
    check_input_scale(task, alpha, hessian)
    if not np.any(hessian):
        raise ValueError(f"hessian of task {task!r} is zero: Γ_t carries no information (no state visited?)")
    scale = max(float(np.abs(hessian).max()), np.finfo(float).tiny)
    if np.abs(hessian - hessian.T).max() > 1e-8 * scale:
        raise ValueError(f"hessian of task {task!r} is not symmetric")
    hessian = 0.5 * (hessian + hessian.T)
    eigenvalues = np.linalg.eigvalsh(hessian)
    if eigenvalues[0] < -1e-10 * max(eigenvalues[-1], 0.0) or eigenvalues[-1] <= 0:
        raise ValueError(
            f"hessian of task {task!r} is not positive semi-definite (eigenvalues in [{eigenvalues[0]:.3g}, "
            f"{eigenvalues[-1]:.3g}]). With negative rewards, weight Γ by the cost or use the Fisher "
            "information (BaseLearner hessian_weighting='cost' or 'fisher') and keep a ridge"
        )
    if kb.has_task(task) and kb.task_groups_[task] != group:
        raise ValueError(
            f"task {task!r} was observed under group {kb.task_groups_[task]!r}, not {group!r}; "
            "a task cannot change group"
        )
    return alpha, hessian
