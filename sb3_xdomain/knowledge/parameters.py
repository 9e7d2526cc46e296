"""A knowledge base's constructor parameters, read and set as scikit-learn estimators' are (``get_params``,
``set_params``), with the checks of :mod:`~sb3_xdomain.knowledge.validation` run on every change."""

from __future__ import annotations

from typing import Any, Self

from sb3_xdomain.knowledge.validation import check_params

PARAM_NAMES = (
    "n_components", "latent_dim", "mu1", "mu2", "mu3", "update_rule", "learning_rate_L", "learning_rate_psi",
    "n_gradient_steps", "damping", "psi_init", "fixed_projection", "lasso_max_iter", "lasso_tol", "auto_revive",
    "code_prior", "descriptor_mode", "descriptor_weight", "loss_checks", "seed",
)


class EstimatorParams:
    """``get_params``/``set_params``/``repr`` over :data:`PARAM_NAMES`, for
    :class:`~sb3_xdomain.knowledge.KnowledgeBase`. Unlike scikit-learn's ``BaseEstimator.set_params``, a change
    is checked and undone if it is invalid, and the structural parameters cannot change once the knowledge base
    holds a first group."""

    is_initialised: bool

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters (scikit-learn style).

        :return: a dict of parameter name to value
        """
        return {name: getattr(self, name) for name in PARAM_NAMES}

    def set_params(self, **params: Any) -> Self:
        """Set constructor parameters (scikit-learn style). The structural ones (``n_components``,
        ``latent_dim``, ``fixed_projection``) cannot change once the first group was added.

        :param params: parameter name to value
        :return: self
        """
        unknown = set(params) - set(PARAM_NAMES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(PARAM_NAMES)}")
        if self.is_initialised:
            for name in ("n_components", "latent_dim", "fixed_projection"):
                if name in params and params[name] != getattr(self, name):
                    raise ValueError(f"{name} cannot change after the first group was added")
        old = self.get_params()
        for name, value in params.items():
            setattr(self, name, value)
        try:
            check_params(self)
        except ValueError:
            for name, value in old.items():
                setattr(self, name, value)
            raise
        return self

    def __repr__(self) -> str:
        defaults = type(self)().get_params()
        changed = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items() if v != defaults[k])
        return f"{type(self).__name__}({changed})"
