"""The shared knowledge of cross-domain lifelong policy gradients (Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015, §5).

Each task ``t`` of group (domain) ``g`` has parameters ``θ_t = Ψ_g L s_t`` with a repository ``L ∈ R^{d×k}`` shared
by every group, a projection ``Ψ_g ∈ R^{d_g×d}`` per group and a sparse code ``s_t ∈ R^k`` per task. Given each
task's one-step solution ``α_t`` and Hessian ``Γ_t`` (see :mod:`sb3_xdomain.common.base_learners`; ``θ`` is the
row-major vec of the ``(n_a, n_x)`` gain matrix), the knowledge base minimises the paper's eq. 5

    ê = Σ_g (1/|G_g|) Σ_{t∈G_g} [ ||α_t − Ψ_g L s_t||²_{Γ_t} + μ1 ||s_t||₁ ] + μ2 Σ_g ||Ψ_g||²_F + μ3 ||L||²_F

by alternating over ``L``, ``Ψ_g`` (eq. 6, 7, or exact block solves) and the codes (Lasso).

**Per-group sufficient statistics** (docs/design.md §2). With the *column-major* vec of the ``(d_g, k)`` basis
``B_g = Ψ_g L`` (``B.reshape(-1, order="F")``) and ``vec(Γ M s sᵀ) = (s sᵀ ⊗ Γ) vec(M)``, each group keeps

    A_g = Σ_t (s_t s_tᵀ) ⊗ Γ_t,   b_g = Σ_t vec(Γ_t α_t s_tᵀ) = Σ_t s_t ⊗ (Γ_t α_t),
    c_g = Σ_t α_tᵀ Γ_t α_t,       l_g = Σ_t ||s_t||₁,        |G_g|

so that ``Σ_t ||α_t − B s_t||²_{Γ_t} = c_g − 2 vec(B)ᵀ b_g + vec(B)ᵀ A_g vec(B)``: the objective, both gradients
and both exact solves need no sum over tasks, and a round costs the same at T = 10 or T = 10 000 tasks. When a task
is observed again or re-encoded its old contribution is subtracted before the new one is added (as ELLA does).
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg
from sklearn.exceptions import ConvergenceWarning
from sklearn.linear_model import Lasso, LassoLars

MU_DEFAULT = math.exp(-5)  # the paper's μ1 = μ2 = μ3 = e⁻⁵ (§7)
UPDATE_RULES = ("exact", "gradient")
PSI_INITS = ("fit", "identity", "random")
CODE_PRIORS = ("zero", "group_mean")
_STATE_VERSION = 1
_STATE_KEYS = frozenset(
    {
        "version",
        "params",
        "latent_dim",
        "L",
        "groups",
        "param_dims",
        "psi",
        "tasks",
        "task_groups",
        "alphas",
        "hessians",
        "codes",
        "statistics",
        "nnz_counts",
        "code_sum",
        "rng_state",
    }
)


def _vec(matrix: np.ndarray) -> np.ndarray:
    """Column-major vec (docs/design.md §2)."""
    return matrix.reshape(-1, order="F")


def _mat(vector: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """The inverse of :func:`_vec`."""
    return vector.reshape((rows, cols), order="F")


@dataclass
class _GroupStatistics:
    """The sufficient statistics of one group (see the module docstring)."""

    A: np.ndarray  # (k d_g, k d_g)  Σ (s sᵀ) ⊗ Γ
    b: np.ndarray  # (k d_g,)        Σ s ⊗ (Γ α)
    c: float  # Σ αᵀ Γ α
    l1: float  # Σ ||s||₁
    n: int  # |G_g|
    s: np.ndarray  # (k,)  Σ s_t, the group's code sum (its prior code s̄_g = s / n)

    @classmethod
    def zeros(cls, n_components: int, param_dim: int) -> _GroupStatistics:
        size = n_components * param_dim
        return cls(A=np.zeros((size, size)), b=np.zeros(size), c=0.0, l1=0.0, n=0, s=np.zeros(n_components))

    def copy(self) -> _GroupStatistics:
        return _GroupStatistics(A=self.A.copy(), b=self.b.copy(), c=self.c, l1=self.l1, n=self.n, s=self.s.copy())

    def add(self, alpha: np.ndarray, hessian: np.ndarray, code: np.ndarray, sign: float) -> None:
        """Add (``sign=+1``) or remove (``-1``) one task's contribution, in place."""
        gamma_alpha = hessian @ alpha
        if np.any(code):
            self.A += sign * np.kron(np.outer(code, code), hessian)
            self.b += sign * np.kron(code, gamma_alpha)
        self.c += sign * float(alpha @ gamma_alpha)
        self.l1 += sign * float(np.abs(code).sum())
        self.s = self.s + sign * code
        self.n += int(sign)
        if self.n == 0:  # no task left: drop the rounding residue of the subtractions
            self.A[:] = 0.0
            self.b[:] = 0.0
            self.c = 0.0
            self.l1 = 0.0
            self.s[:] = 0.0
        self.l1 = max(self.l1, 0.0)


def _sqrt_factor(hessian: np.ndarray) -> np.ndarray:
    """``U`` with ``Γ = U Uᵀ``: the Cholesky factor, or ``V √λ`` for a PSD Γ that is numerically singular."""
    try:
        return np.linalg.cholesky(hessian)
    except np.linalg.LinAlgError:
        eigenvalues, eigenvectors = np.linalg.eigh(hessian)
        # Clipping the tiny negative eigenvalues of a PSD Γ avoids the complex square roots of a naive sqrtm
        # (a pitfall of public implementations, docs/design.md §2); a clearly indefinite Γ was refused by validation.
        return eigenvectors * np.sqrt(np.clip(eigenvalues, 0.0, None))


class KnowledgeBase:
    """Shared repository ``L``, group projections ``Ψ_g`` and sparse task codes (paper §5, eq. 5-7).

    Estimator-like (scikit-learn habits): ``__init__`` only stores the parameters; learned state ends in ``_``
    and is created when the first group is added.

    **Round.** :meth:`observe_task` (stores ``α_t, Γ_t``; a new task is encoded at once), :meth:`update_basis`
    (``L`` and ``Ψ_g``), :meth:`reencode` (Lasso for ``s_t``). None of them loops over the tasks.

    **Update rules.** ``"gradient"``: the paper's eq. 6 and 7, derived again from eq. 5: the printed versions are
    half the gradient (the factor 2 of the quadratic is dropped) and written as increments to subtract,

        ∂ê/∂L   = Σ_g (1/|G_g|) Σ_t −2 Ψ_gᵀ Γ_t (α_t − Ψ_g L s_t) s_tᵀ + 2 μ3 L
        ∂ê/∂Ψ_g = (1/|G_g|) Σ_t −2 Γ_t (α_t − Ψ_g L s_t)(L s_t)ᵀ + 2 μ2 Ψ_g;

    a step is ``L ← L − η_L ∂ê/∂L``, then ``Ψ_g ← Ψ_g − η_Ψ ∂ê/∂Ψ_g`` at the new ``L`` (sequential, so each step
    lowers ê with the automatic step sizes). ``"exact"`` (default): ê is quadratic in ``L`` for fixed ``Ψ, s`` and
    in ``Ψ_g`` for fixed ``L, s``; the block minimisers solve (docs/design.md §2, checked by finite differences in the
    tests)

        [Σ_g (1/|G_g|) (I_k ⊗ Ψ_g)ᵀ A_g (I_k ⊗ Ψ_g) + μ3 I] vec(L) = Σ_g (1/|G_g|) (I_k ⊗ Ψ_g)ᵀ b_g
        [(L ⊗ I) A_g (Lᵀ ⊗ I) / |G_g| + μ2 I] vec(Ψ_g)       = (L ⊗ I) b_g / |G_g|.

    With ``damping = ρ > 0`` each solve is a proximal step, ``argmin ê + ρ ||X − X_prev||²_F``: it still lowers ê
    every time and has the same fixed points, but keeps the previous value in the directions no task constrains.
    ρ is absolute, in the units of Γ: it only has to outweigh μ2, μ3 (e⁻⁵ ≈ 0.007) where there are no data. An
    earlier version scaled it by the mean curvature trace(M)/n of the block; on the benchmark's Γ, whose
    eigenvalues span up to seven orders of magnitude (bicycle: 7e2 … 2e9), that froze every low-curvature
    direction and PG-ELLA's bicycle policies came out at a fraction of α (median ||α − θ|| / ||α|| of 0.76 on
    suite seed 2, against 0.12 with the absolute ρ = 0.1). **The undamped solve
    collapses**: with μ2, μ3 = e⁻⁵ it sends every direction of ``L`` and ``Ψ_g`` without data to 0, so after the
    first tasks the bases are rank-deficient, revived columns are annihilated by ``Ψ_g``, and the basis never
    grows. Measured with ``python -m sb3_xdomain.benchmarks.kb_benchmark --study stream`` (a synthetic stream from
    a known ``Ψ*_g L* s*``; relative error ``||α − θ||_Γ / ||α||_Γ`` of the old groups' tasks, and of unseen tasks
    of a new group after 5 of its tasks; ``psi_init="fit"``, 5 seeds):

        update rule           old tasks   new group, unseen tasks
        gradient (auto step)    0.063       0.361
        exact, damping 0        0.408       0.630
        exact, damping 0.1      0.038       0.219
        exact, damping 1        0.037       0.296

    Hence the default ``"exact"`` with ``damping=0.1``: it learns the best basis and, unlike a gradient step with a
    fixed rate, needs no tuning to the scale of Γ (∝ horizon / σ²). ``L`` (``Ψ_g``) is left unchanged while every
    code (of the group) is zero: the data term then does not depend on it, and the minimiser ``L = 0``
    (``Ψ_g = 0``) would be a fixed point nothing recovers from.

    **A new group.** ``Ψ_g`` starts as the truncated identity ``I_{d_g×d}``, so the group's first basis is the
    first ``d_g`` rows of ``L`` (zero rows beyond ``d``, like zero-padding). With ``psi_init="fit"`` (default),
    when the group's first task arrives, its code ``s`` is computed in that basis (falling back to the mean code
    of all tasks so far, then to ``1/k``, if ``L s = 0``) and ``Ψ_g`` gets the minimum-norm correction that makes
    ``Ψ_g L s = α_t`` exact, ``Ψ_g ← Ψ_g + (α_t − Ψ_g v) vᵀ / vᵀv`` with ``v = L s``; then the task is encoded again.
    ``"identity"`` keeps the truncated identity, ``"random"`` draws ``Ψ_g ~ N(0, 1/d)``. In the same study
    (exact, damping 0.1) the new group's first task is reconstructed with error 0.010 ("fit"), 0.030
    ("identity"), 0.030 ("random"), and unseen tasks of the group after its first task with 0.373, 0.377, 0.428;
    after 5 tasks 0.230, 0.228, 0.251. A random ``Ψ_g`` is the worst start, "fit" the best for the first tasks.

    **L.** Drawn from ``N(0, 1)`` with the seeded generator and its columns scaled to unit norm. A column whose
    codes are all zero gets no data gradient, and the exact solve sets it to exactly 0, after which Lasso can
    never pick it again; with ``auto_revive`` such columns are drawn again before every Lasso encoding (ELLA),
    see :meth:`revive_dead_columns`. This changes no task's ``θ`` (their codes are zero there).

    **PG-ELLA.** ``fixed_projection=True`` is the paper's single-domain special case (Bou Ammar et al., ICML
    2014): exactly one group, ``Ψ = I``, ``d = d_g`` (``latent_dim`` and ``psi_init`` are ignored), and the
    constant ``μ2 ||I||²`` is left out of the objective.

    **Lasso** (§5.2). With ``Γ_t = U Uᵀ`` (Cholesky), ``s_t = argmin ||Uᵀ α_t − Uᵀ B_g s||² + μ1 ||s||₁``;
    scikit-learn minimises ``(1/(2n)) ||y − X w||² + a ||w||₁``, hence ``a = μ1 / (2 d_g)``, ``fit_intercept=False``.
    ``Lasso`` (coordinate descent) first; should it not converge (nearly collinear columns), ``LassoLars`` (the exact
    homotopy, same objective) and the code with the lower objective is kept.

    **Prior-centred encoding** (``code_prior="group_mean"``, ``docs/prior.md``). The paper's penalty ``μ1 ||s||₁``
    pulls every code towards ``s = 0``, i.e. towards ``θ = 0``; a new task's first ``α_t``, one step from where it
    started, is then encoded as a small perturbation of zero, and what the group's other tasks say about it is
    lost. With the group's mean code ``s̄_g`` (over its *other* tasks: leave-one-out, so a task is never its own
    prior) the penalty becomes ``μ1 ||s − s̄_g||₁``: the task is described as the group's typical task plus a few
    sparse deviations. Substituting ``s = s̄_g + u`` gives an ordinary Lasso in ``u``,
    ``argmin_u ||Uᵀ(α − B s̄_g) − Uᵀ B u||² + μ1 ||u||₁``, solved by the same scikit-learn call. The statistics
    ``A_g, b_g`` are written in terms of ``s_t`` and do not change; eq. 5 keeps its form with ``||s_t − s̄_g||₁``
    in place of ``||s_t||₁`` (the ``objective`` diagnostic still reports the paper's ``||s_t||₁``). A group's
    only task, or a group's first task, has no prior and is encoded as in the paper.

    :param n_components: the number ``k`` of latent components (columns of ``L``)
    :param latent_dim: the number ``d`` of rows of ``L``; ``None``: the parameter dimension of the first group
    :param mu1: the weight μ1 of the ℓ1 penalty on the codes (paper: e⁻⁵)
    :param mu2: the weight μ2 of ``||Ψ_g||²_F`` (paper: e⁻⁵)
    :param mu3: the weight μ3 of ``||L||²_F`` (paper: e⁻⁵)
    :param update_rule: ``"exact"`` (block minimisers) or ``"gradient"`` (the paper's eq. 6, 7)
    :param learning_rate_L: the step size η_L of the gradient rule; ``None``: ``1 / λ_max`` of the Hessian of ê
        in ``L`` (the largest step that is sure to lower ê, recomputed every step)
    :param learning_rate_psi: the step size η_Ψ of the gradient rule; ``None``: like ``learning_rate_L``
    :param n_gradient_steps: the number of (``L``, ``Ψ_g``) steps per :meth:`update_basis` (alternating solves for
        the exact rule)
    :param damping: the proximal weight ρ of the exact rule, absolute, in the units of Γ (above); 0: the plain
        exact block minimiser of docs/design.md §2
    :param psi_init: how a new group's ``Ψ_g`` starts: ``"fit"``, ``"identity"`` or ``"random"`` (above)
    :param fixed_projection: PG-ELLA: one group, ``Ψ = I``
    :param lasso_max_iter: ``max_iter`` of scikit-learn's ``Lasso`` (coordinate descent); when it is reached (nearly
        collinear columns of ``Uᵀ B_g``), scikit-learn's ``LassoLars`` solves the same problem exactly instead
    :param lasso_tol: ``tol`` of scikit-learn's ``Lasso`` (small: the problems have ``k`` unknowns)
    :param auto_revive: call :meth:`revive_dead_columns` before every Lasso encoding
    :param code_prior: where the Lasso shrinks a code: ``"zero"`` (the paper, ``μ1 ||s||₁``) or
        ``"group_mean"`` (``μ1 ||s − s̄_g||₁``, the mean code of the task's group; see "Prior-centred encoding")
    :param seed: seed of the generator that draws ``L``, random ``Ψ_g`` and revived columns
    """

    def __init__(
        self,
        n_components: int = 2,
        latent_dim: int | None = 4,
        mu1: float = MU_DEFAULT,
        mu2: float = MU_DEFAULT,
        mu3: float = MU_DEFAULT,
        update_rule: str = "exact",
        learning_rate_L: float | None = None,
        learning_rate_psi: float | None = None,
        n_gradient_steps: int = 1,
        damping: float = 0.1,
        psi_init: str = "fit",
        fixed_projection: bool = False,
        lasso_max_iter: int = 10_000,
        lasso_tol: float = 1e-10,
        auto_revive: bool = True,
        code_prior: str = "zero",
        seed: int | None = None,
    ) -> None:
        self.n_components = n_components
        self.latent_dim = latent_dim
        self.mu1 = mu1
        self.mu2 = mu2
        self.mu3 = mu3
        self.update_rule = update_rule
        self.learning_rate_L = learning_rate_L
        self.learning_rate_psi = learning_rate_psi
        self.n_gradient_steps = n_gradient_steps
        self.damping = damping
        self.psi_init = psi_init
        self.fixed_projection = fixed_projection
        self.lasso_max_iter = lasso_max_iter
        self.lasso_tol = lasso_tol
        self.auto_revive = auto_revive
        self.code_prior = code_prior
        self.seed = seed

    # ======================================================================================== parameters
    _PARAM_NAMES = (
        "n_components",
        "latent_dim",
        "mu1",
        "mu2",
        "mu3",
        "update_rule",
        "learning_rate_L",
        "learning_rate_psi",
        "n_gradient_steps",
        "damping",
        "psi_init",
        "fixed_projection",
        "lasso_max_iter",
        "lasso_tol",
        "auto_revive",
        "code_prior",
        "seed",
    )

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters (scikit-learn style).

        :return: a dict of parameter name to value
        """
        return {name: getattr(self, name) for name in self._PARAM_NAMES}

    def set_params(self, **params: Any) -> KnowledgeBase:
        """Set constructor parameters (scikit-learn style). The structural ones (``n_components``,
        ``latent_dim``, ``fixed_projection``) cannot change once the first group was added.

        :param params: parameter name to value
        :return: self
        """
        unknown = set(params) - set(self._PARAM_NAMES)
        if unknown:
            raise ValueError(f"unknown parameter(s) {sorted(unknown)}; valid: {list(self._PARAM_NAMES)}")
        if self._initialised:
            for name in ("n_components", "latent_dim", "fixed_projection"):
                if name in params and params[name] != getattr(self, name):
                    raise ValueError(f"{name} cannot change after the first group was added")
        old = self.get_params()
        for name, value in params.items():
            setattr(self, name, value)
        try:
            self._check_params()
        except ValueError:
            for name, value in old.items():
                setattr(self, name, value)
            raise
        return self

    def __repr__(self) -> str:
        defaults = KnowledgeBase().get_params()
        changed = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items() if v != defaults[k])
        return f"KnowledgeBase({changed})"

    def _check_params(self) -> None:
        if not (isinstance(self.n_components, (int, np.integer)) and self.n_components >= 1):
            raise ValueError(f"n_components must be an int >= 1, got {self.n_components!r}")
        if self.latent_dim is not None and not (
            isinstance(self.latent_dim, (int, np.integer)) and self.latent_dim >= 1
        ):
            raise ValueError(f"latent_dim must be None or an int >= 1, got {self.latent_dim!r}")
        for name in ("mu1", "mu2", "mu3"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.update_rule not in UPDATE_RULES:
            raise ValueError(f"update_rule must be one of {UPDATE_RULES}, got {self.update_rule!r}")
        for name in ("learning_rate_L", "learning_rate_psi"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be None (automatic) or a finite number > 0, got {value!r}")
        if not (isinstance(self.n_gradient_steps, (int, np.integer)) and self.n_gradient_steps >= 1):
            raise ValueError(f"n_gradient_steps must be an int >= 1, got {self.n_gradient_steps!r}")
        if not (np.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"damping must be a finite number >= 0, got {self.damping!r}")
        if self.psi_init not in PSI_INITS:
            raise ValueError(f"psi_init must be one of {PSI_INITS}, got {self.psi_init!r}")
        if not (isinstance(self.lasso_max_iter, (int, np.integer)) and self.lasso_max_iter >= 1):
            raise ValueError(f"lasso_max_iter must be an int >= 1, got {self.lasso_max_iter!r}")
        if not (np.isfinite(self.lasso_tol) and self.lasso_tol > 0):
            raise ValueError(f"lasso_tol must be a finite number > 0, got {self.lasso_tol!r}")
        if self.code_prior not in CODE_PRIORS:
            raise ValueError(f"code_prior must be one of {CODE_PRIORS}, got {self.code_prior!r}")

    # ======================================================================================== introspection
    @property
    def _initialised(self) -> bool:
        return getattr(self, "L_", None) is not None

    def _require_group(self, group: str) -> None:
        if not self._initialised or group not in self.psi_:
            known = list(self.psi_) if self._initialised else []
            raise ValueError(f"unknown group {group!r}; known groups: {known}. Add it with add_group()")

    def _require_task(self, task: str) -> None:
        if not self._initialised or task not in self.task_groups_:
            raise ValueError(f"unknown task {task!r}: observe it first with observe_task()")

    def has_group(self, group: str) -> bool:
        """Whether ``group`` was added.

        :param group: the group name
        """
        return self._initialised and group in self.psi_

    def has_task(self, task: str) -> bool:
        """Whether ``task`` was observed.

        :param task: the task name
        """
        return self._initialised and task in self.task_groups_

    @property
    def groups(self) -> list[str]:
        """The groups, in the order they were added."""
        return list(self.psi_) if self._initialised else []

    @property
    def tasks(self) -> list[str]:
        """The tasks, in the order they were first observed."""
        return list(self.task_groups_) if self._initialised else []

    def group_of(self, task: str) -> str:
        """The group of ``task``.

        :param task: the task name
        """
        self._require_task(task)
        return self.task_groups_[task]

    def n_tasks(self, group: str | None = None) -> int:
        """The number of tasks of ``group`` (``|G_g|``), or of all groups for ``None``.

        :param group: the group name, or ``None``
        """
        if group is None:
            return len(self.task_groups_) if self._initialised else 0
        self._require_group(group)
        return self.statistics_[group].n

    @property
    def n_nonzero_codes(self) -> int:
        """The number of non-zero code entries over all tasks."""
        return int(self.nnz_counts_.sum()) if self._initialised else 0

    def param_dim(self, group: str) -> int:
        """The parameter dimension ``d_g`` of ``group``.

        :param group: the group name
        """
        self._require_group(group)
        return self.param_dims_[group]

    def code(self, task: str) -> np.ndarray:
        """A copy of the code ``s_t``.

        :param task: the task name
        """
        self._require_task(task)
        return self.codes_[task].copy()

    def basis(self, group: str) -> np.ndarray:
        """The group's basis ``B_g = Ψ_g L``, ``(d_g, k)``.

        :param group: the group name
        """
        self._require_group(group)
        return self.psi_[group] @ self.L_

    def theta(self, task: str) -> np.ndarray:
        """The task's parameters ``θ_t = Ψ_g L s_t``, ``(d_g,)`` (row-major vec of its ``(n_a, n_x)`` gain).

        :param task: the task name
        """
        self._require_task(task)
        return self.basis(self.task_groups_[task]) @ self.codes_[task]

    def prior_code(self, group: str, exclude: str | None = None) -> np.ndarray | None:
        """The group's mean code ``s̄_g`` over its tasks (without ``exclude``), ``None`` if there are none.

        :param group: the group name
        :param exclude: a task left out of the mean (leave-one-out: a task's own prior excludes it)
        """
        self._require_group(group)
        stats = self.statistics_[group]
        total, count = stats.s, stats.n
        if exclude is not None and self.task_groups_.get(exclude) == group:
            total, count = total - self.codes_[exclude], count - 1
        return None if count == 0 else total / count

    def prior_theta(self, group: str) -> np.ndarray | None:
        """The group's prior policy ``B_g s̄_g = Ψ_g L s̄_g`` (the mean ``θ_t`` of its tasks), ``None`` if it has
        no task yet. What a new task of the group starts from with ``new_task_start="prior"``.

        :param group: the group name
        """
        if not self.has_group(group):
            return None
        code = self.prior_code(group)
        return None if code is None else self.basis(group) @ code

    def _centre(self, group: str, exclude: str | None = None) -> np.ndarray | None:
        """The Lasso's centre for a task of ``group``: its prior code with ``code_prior="group_mean"``."""
        return self.prior_code(group, exclude) if self.code_prior == "group_mean" else None

    # ======================================================================================== groups and tasks
    def _initialise(self, first_param_dim: int) -> None:
        """Create the learned state; ``d`` follows from ``latent_dim`` or the first group."""
        self._check_params()
        derived = self.fixed_projection or self.latent_dim is None
        latent_dim = first_param_dim if derived else int(self.latent_dim)
        self.rng_ = np.random.default_rng(self.seed)
        L = self.rng_.standard_normal((latent_dim, self.n_components))
        self.L_ = L / np.linalg.norm(L, axis=0, keepdims=True)
        self.latent_dim_ = latent_dim
        self.psi_: dict[str, np.ndarray] = {}
        self.param_dims_: dict[str, int] = {}
        self.statistics_: dict[str, _GroupStatistics] = {}
        self.task_groups_: dict[str, str] = {}
        self.alphas_: dict[str, np.ndarray] = {}
        self.hessians_: dict[str, np.ndarray] = {}
        self.codes_: dict[str, np.ndarray] = {}
        self.nnz_counts_ = np.zeros(self.n_components, dtype=np.int64)  # per column of L: tasks with s_j != 0
        self.code_sum_ = np.zeros(self.n_components)  # Σ_t s_t over every task (the "fit" fallback)

    def add_group(self, group: str, param_dim: int) -> None:
        """Start a new group: its ``Ψ_g`` (truncated identity, or random for ``psi_init="random"``; see the class
        docstring) and empty statistics. :meth:`observe_task` calls it for an unknown group.

        :param group: the group name
        :param param_dim: the group's parameter dimension ``d_g = n_a · n_x``
        :raises ValueError: for a known group, a bad dimension, or a second group with ``fixed_projection``
        """
        if not (isinstance(param_dim, (int, np.integer)) and param_dim >= 1):
            raise ValueError(f"param_dim must be an int >= 1, got {param_dim!r}")
        param_dim = int(param_dim)
        if self.has_group(group):
            raise ValueError(f"group {group!r} already exists (d_g = {self.param_dims_[group]})")
        if self.fixed_projection and self._initialised and self.psi_:
            raise ValueError(
                f"fixed_projection=True (PG-ELLA) has exactly one group, {self.groups[0]!r}; cannot add {group!r}"
            )
        self._check_params()
        rng_state = self.rng_.bit_generator.state if self._initialised else None
        created = not self._initialised
        try:
            if created:
                self._initialise(param_dim)
            d = self.latent_dim_
            if self.psi_init == "random" and not self.fixed_projection:
                psi = self.rng_.standard_normal((param_dim, d)) / math.sqrt(d)
            else:
                psi = np.eye(param_dim, d)
        except BaseException:
            self._rollback(created, rng_state)
            raise
        self.psi_[group] = psi
        self.param_dims_[group] = param_dim
        self.statistics_[group] = _GroupStatistics.zeros(self.n_components, param_dim)

    _LEARNED = (
        "L_",
        "rng_",
        "latent_dim_",
        "psi_",
        "param_dims_",
        "statistics_",
        "task_groups_",
        "alphas_",
        "hessians_",
        "codes_",
        "nnz_counts_",
        "code_sum_",
    )

    def _rollback(self, created: bool, rng_state: dict | None) -> None:
        """Undo a failed call: delete the learned state it created, or restore the generator it advanced."""
        if created:
            for name in self._LEARNED:
                if hasattr(self, name):
                    delattr(self, name)
        elif rng_state is not None:
            self.rng_.bit_generator.state = rng_state

    def _validate_task_inputs(
        self, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        alpha = np.array(alpha, dtype=np.float64, copy=True)
        hessian = np.array(hessian, dtype=np.float64, copy=True)
        if alpha.ndim != 1:
            raise ValueError(
                f"alpha must be a vector (the row-major vec of the (n_a, n_x) gain), got shape {alpha.shape}"
            )
        d_g = self.param_dims_[group] if self.has_group(group) else alpha.shape[0]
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
        if self.has_task(task) and self.task_groups_[task] != group:
            raise ValueError(
                f"task {task!r} was observed under group {self.task_groups_[task]!r}, not {group!r}; "
                "a task cannot change group"
            )
        return alpha, hessian

    def _encode(
        self, alpha: np.ndarray, hessian: np.ndarray, basis: np.ndarray, centre: np.ndarray | None = None
    ) -> np.ndarray:
        """Lasso (§5.2): ``argmin_s ||Uᵀ α − Uᵀ B s||² + μ1 ||s − c||₁`` with ``Γ = U Uᵀ`` and the centre ``c``
        (``None``: ``c = 0``, the paper). Solved as ``s = c + u`` with ``u`` the Lasso of the residual
        ``α − B c`` (see "Prior-centred encoding")."""
        if centre is not None:
            return centre + self._encode(alpha - basis @ centre, hessian, basis)
        factor = _sqrt_factor(hessian)
        X = factor.T @ basis
        y = factor.T @ alpha
        if not np.any(X) or not np.any(y):
            return np.zeros(self.n_components)
        n = alpha.shape[0]
        # scikit-learn minimises (1/(2n))||y − Xw||² + a||w||₁: dividing our objective by 2n gives a = μ1/(2n).
        penalty = self.mu1 / (2 * n)
        lasso = Lasso(alpha=penalty, fit_intercept=False, max_iter=self.lasso_max_iter, tol=self.lasso_tol)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", ConvergenceWarning)
            lasso.fit(X, y)
        for other in caught:
            if not issubclass(other.category, ConvergenceWarning):
                warnings.warn(other.message, other.category, stacklevel=2)
        code = np.asarray(lasso.coef_, dtype=np.float64).reshape(-1).copy()
        if any(issubclass(w.category, ConvergenceWarning) for w in caught):
            # Coordinate descent crawls when the columns of Uᵀ B_g are nearly collinear (cond ~ 10², seen with
            # real Γ_t). scikit-learn's LARS solves the same Lasso exactly along its homotopy path in about k
            # steps; keep whichever code has the lower objective.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                lars = LassoLars(alpha=penalty, fit_intercept=False, fit_path=False, max_iter=max(500, 10 * X.shape[1]))
                lars.fit(X, y)
            candidate = np.asarray(lars.coef_, dtype=np.float64).reshape(-1)

            def lasso_objective(w: np.ndarray) -> float:
                return float(np.sum((y - X @ w) ** 2) + self.mu1 * np.abs(w).sum())

            if np.all(np.isfinite(candidate)) and lasso_objective(candidate) <= lasso_objective(code):
                code = candidate.copy()
        if not np.all(np.isfinite(code)):
            raise ValueError("the Lasso returned a non-finite code; Γ or α is badly scaled")
        return code

    def _dead_columns(self) -> np.ndarray:
        if not self.task_groups_:
            return np.zeros(self.n_components, dtype=bool)
        return self.nnz_counts_ == 0

    def _revived(self, L: np.ndarray) -> tuple[np.ndarray, int]:
        """``L`` with its dead columns drawn again (a new array), and how many."""
        dead = self._dead_columns()
        n_dead = int(dead.sum())
        if n_dead == 0:
            return L, 0
        norms = np.linalg.norm(L, axis=0)
        alive = ~dead & (norms > 0)
        scale = float(norms[alive].mean()) if np.any(alive) else 1.0
        fresh = self.rng_.standard_normal((L.shape[0], n_dead))
        fresh_norm = np.linalg.norm(fresh, axis=0, keepdims=True)
        fresh_norm[fresh_norm == 0] = 1.0
        L = L.copy()
        L[:, dead] = scale * fresh / fresh_norm
        return L, n_dead

    def revive_dead_columns(self) -> int:
        """Draw again every column of ``L`` whose codes are all zero (ELLA, Ruvolo & Eaton 2013, re-initialises
        them before encoding). Unit-norm random directions, scaled to the mean norm of the live columns. No
        task's ``θ`` changes; the statistics (in terms of ``α, Γ, s``) stay valid. A no-op before the first task.

        :return: the number of columns drawn again
        """
        if not self._initialised:
            return 0
        L, n_dead = self._revived(self.L_)
        self.L_ = L
        return n_dead

    def observe_task(self, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray) -> None:
        """Store a task's ``α_t`` and ``Γ_t`` and update the group's statistics.

        A revisited task keeps its code: its old contribution (old ``α, Γ``) is subtracted and the new one
        added. A new task is encoded at once (Lasso in the current basis; for the first task of a group with
        ``psi_init="fit"``, ``Ψ_g`` is fitted first) so that it contributes to the next :meth:`update_basis`.
        An unknown group is added with ``d_g = alpha.size``.

        :param task: the task name
        :param group: the task's group
        :param alpha: ``(d_g,)`` the one-step solution α_t (row-major vec of the ``(n_a, n_x)`` gain)
        :param hessian: ``(d_g, d_g)`` Γ_t, symmetric positive (semi-)definite
        :raises ValueError: on a wrong shape, NaN/inf, a non-PSD Γ, or a task under a new group; the state is
            then unchanged
        """
        alpha, hessian = self._validate_task_inputs(task, group, alpha, hessian)
        new_group = not self.has_group(group)
        created = not self._initialised
        rng_state = None if created else self.rng_.bit_generator.state
        if new_group:
            self.add_group(group, alpha.shape[0])
        try:
            stats = self.statistics_[group].copy()
            L, psi = self.L_, self.psi_[group]
            nnz_counts, code_sum = self.nnz_counts_.copy(), self.code_sum_.copy()
            if task in self.task_groups_:
                code = self.codes_[task]
                stats.add(self.alphas_[task], self.hessians_[task], code, -1.0)
            else:
                if self.auto_revive:
                    L, _ = self._revived(L)
                if self.psi_init == "fit" and stats.n == 0 and not self.fixed_projection:
                    psi = self._fit_psi(psi, L, alpha, hessian)
                code = self._encode(alpha, hessian, psi @ L, self._centre(group))
                nnz_counts += code != 0
                code_sum += code
            stats.add(alpha, hessian, code, +1.0)
            if not (np.all(np.isfinite(stats.A)) and np.all(np.isfinite(stats.b)) and np.isfinite(stats.c)):
                raise ValueError(f"the statistics of group {group!r} overflowed; α or Γ of task {task!r} is too large")
        except BaseException:
            if new_group:
                self._drop_group(group, created)
            self._rollback(created, rng_state)
            raise
        # commit
        self.L_, self.psi_[group], self.statistics_[group] = L, psi, stats
        self.nnz_counts_, self.code_sum_ = nnz_counts, code_sum
        self.task_groups_[task] = group
        self.alphas_[task], self.hessians_[task], self.codes_[task] = alpha, hessian, code

    def _drop_group(self, group: str, created: bool) -> None:
        if created:
            return  # _rollback deletes the whole learned state
        for store in (self.psi_, self.param_dims_, self.statistics_):
            store.pop(group, None)

    def _fit_psi(self, psi: np.ndarray, L: np.ndarray, alpha: np.ndarray, hessian: np.ndarray) -> np.ndarray:
        """``psi_init="fit"``: the minimum-norm correction of ``Ψ_g`` that makes ``Ψ_g L s = α`` exact."""
        tiny = 1e-12 * max(1.0, float(np.linalg.norm(L)))
        candidates = [self._encode(alpha, hessian, psi @ L)]
        if self.task_groups_:
            candidates.append(self.code_sum_ / len(self.task_groups_))
        candidates.append(np.full(self.n_components, 1.0 / self.n_components))
        for code in candidates:
            v = L @ code
            vv = float(v @ v)
            if math.sqrt(vv) > tiny:
                return psi + np.outer(alpha - psi @ v, v) / vv
        return psi

    def reencode(self, task: str) -> np.ndarray:
        """Encode ``α_t`` again in the current basis (Lasso, §5.2) and swap the task's contribution.

        :param task: the task name
        :return: the new code ``s_t`` (a copy)
        """
        self._require_task(task)
        group = self.task_groups_[task]
        rng_state = self.rng_.bit_generator.state
        try:
            L = self.L_
            if self.auto_revive:
                L, _ = self._revived(L)
            alpha, hessian, old = self.alphas_[task], self.hessians_[task], self.codes_[task]
            code = self._encode(alpha, hessian, self.psi_[group] @ L, self._centre(group, exclude=task))
            stats = self.statistics_[group].copy()
            stats.add(alpha, hessian, old, -1.0)
            stats.add(alpha, hessian, code, +1.0)
        except BaseException:
            self._rollback(False, rng_state)
            raise
        self.L_ = L
        self.statistics_[group] = stats
        self.nnz_counts_ = self.nnz_counts_ - (old != 0) + (code != 0)
        self.code_sum_ = self.code_sum_ - old + code
        self.codes_[task] = code
        return code.copy()

    # ======================================================================================== objective, gradients
    def _basis_gradient(self, group: str, L: np.ndarray, psi: np.ndarray) -> np.ndarray:
        """``∂/∂B_g`` of the group's data term: ``(2/|G_g|)(mat(A_g vec B) − mat(b_g))``, ``(d_g, k)``."""
        stats = self.statistics_[group]
        d_g, k = psi.shape[0], self.n_components
        if stats.n == 0:
            return np.zeros((d_g, k))
        # Σ_t Γ_t B s_t s_tᵀ = mat(A_g vec(B)),  Σ_t Γ_t α_t s_tᵀ = mat(b_g)   (docs/design.md §2)
        return 2.0 * (_mat(stats.A @ _vec(psi @ L), d_g, k) - _mat(stats.b, d_g, k)) / stats.n

    def _gradient_L(self, L: np.ndarray, psis: dict[str, np.ndarray]) -> np.ndarray:
        # ∂ê/∂L = Σ_g (1/|G_g|) Σ_t −2 Ψ_gᵀ Γ_t (α_t − Ψ_g L s_t) s_tᵀ + 2 μ3 L   (eq. 6, re-derived)
        grad = 2.0 * self.mu3 * L
        for group, psi in psis.items():
            grad = grad + psi.T @ self._basis_gradient(group, L, psi)
        return grad

    def _gradient_psi(self, group: str, L: np.ndarray, psi: np.ndarray) -> np.ndarray:
        # ∂ê/∂Ψ_g = (1/|G_g|) Σ_t −2 Γ_t (α_t − Ψ_g L s_t)(L s_t)ᵀ + 2 μ2 Ψ_g   (eq. 7, re-derived)
        return self._basis_gradient(group, L, psi) @ L.T + 2.0 * self.mu2 * psi

    def gradients(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The gradients of ê (eq. 5) from the statistics, at the current ``L``, ``Ψ``, codes.

        :return: ``∂ê/∂L`` ``(d, k)`` and ``{group: ∂ê/∂Ψ_g}`` (zero for ``fixed_projection``)
        """
        if not self._initialised:
            raise ValueError("the knowledge base is empty: observe a task first")
        grad_L = self._gradient_L(self.L_, self.psi_)
        grad_psi = {
            g: np.zeros_like(p) if self.fixed_projection else self._gradient_psi(g, self.L_, p)
            for g, p in self.psi_.items()
        }
        return grad_L, grad_psi

    def _system_L(self, psis: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """``M, r`` of ``M vec(L) = r``, the exact L-solve (docs/design.md §2).

        ê = vec(L)ᵀ M vec(L) − 2 rᵀ vec(L) + const."""
        d, k = self.latent_dim_, self.n_components
        M = self.mu3 * np.eye(d * k)
        r = np.zeros(d * k)
        for group, psi in psis.items():
            stats = self.statistics_[group]
            if stats.n == 0:
                continue
            d_g = psi.shape[0]
            A4 = stats.A.reshape(k, d_g, k, d_g)
            # (I_k ⊗ Ψ)ᵀ A_g (I_k ⊗ Ψ): block (i, j) is Ψᵀ A_g[i, j] Ψ
            M += np.einsum("pa,ipjq,qb->iajb", psi, A4, psi, optimize=True).reshape(d * k, d * k) / stats.n
            # (I_k ⊗ Ψ)ᵀ b_g = vec(Ψᵀ mat(b_g))
            r += _vec(psi.T @ _mat(stats.b, d_g, k)) / stats.n
        return M, r

    def _system_psi(self, group: str, L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``M, r`` of ``M vec(Ψ_g) = r``, the exact Ψ-solve (docs/design.md §2)."""
        stats = self.statistics_[group]
        d_g, d, k = self.param_dims_[group], self.latent_dim_, self.n_components
        A4 = stats.A.reshape(k, d_g, k, d_g)
        # (L ⊗ I) A_g (Lᵀ ⊗ I): entry ((a, p), (b, q)) is Σ_ij L[a, i] A_g[(i, p), (j, q)] L[b, j]
        M = np.einsum("ai,ipjq,bj->apbq", L, A4, L, optimize=True).reshape(d * d_g, d * d_g) / stats.n
        M += self.mu2 * np.eye(d * d_g)
        # (L ⊗ I) b_g = vec(mat(b_g) Lᵀ)
        r = _vec(_mat(stats.b, d_g, k) @ L.T) / stats.n
        return M, r

    @staticmethod
    def _solve(M: np.ndarray, r: np.ndarray, what: str) -> np.ndarray:
        M = 0.5 * (M + M.T)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", scipy.linalg.LinAlgWarning)
                x = scipy.linalg.solve(M, r, assume_a="pos", check_finite=False)
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgWarning, ValueError):
            # singular or not numerically PD (μ = 0 and no data in some direction): least squares, min-norm
            x = scipy.linalg.lstsq(M, r, check_finite=False)[0]
        if not np.all(np.isfinite(x)):
            raise ValueError(f"the exact {what} solve produced NaN/inf; the statistics are badly scaled")
        return x

    def _solve_damped(self, M: np.ndarray, r: np.ndarray, previous: np.ndarray, what: str) -> np.ndarray:
        """The proximal block solve ``argmin_v vᵀ M v − 2 rᵀ v + ρ ||v − v_prev||²`` with ``ρ = damping``
        (absolute); ``damping = 0`` is the exact minimiser."""
        rho = self.damping
        if rho == 0.0:
            return self._solve(M, r, what)
        return self._solve(M + rho * np.eye(M.shape[0]), r + rho * previous, what)

    @staticmethod
    def _auto_step(M: np.ndarray) -> float:
        # ê is vᵀ M v − 2 rᵀ v + const in the block v: Hessian 2M, so 1/(2 λ_max(M)) is the 1/Lipschitz step.
        lam = float(np.linalg.eigvalsh(0.5 * (M + M.T))[-1])
        return 1.0 / (2.0 * lam) if lam > 0 else 0.0

    def _basis_steps(
        self, group: str, L: np.ndarray, psi: np.ndarray, update_L: bool, update_psi: bool
    ) -> tuple[np.ndarray, np.ndarray]:
        """``n_gradient_steps`` of (L, then Ψ_g) on temporaries; raises on NaN/inf."""
        d, k = self.latent_dim_, self.n_components
        d_g = self.param_dims_[group]
        for _ in range(self.n_gradient_steps):
            psis = {**self.psi_, group: psi}
            if update_L:
                M, r = self._system_L(psis)
                if self.update_rule == "exact":
                    L = _mat(self._solve_damped(M, r, _vec(L), "L"), d, k)
                else:
                    step = self.learning_rate_L if self.learning_rate_L is not None else self._auto_step(M)
                    L = L - step * self._gradient_L(L, psis)
            if update_psi:
                M, r = self._system_psi(group, L)
                if self.update_rule == "exact":
                    psi = _mat(self._solve_damped(M, r, _vec(psi), "Ψ"), d_g, d)
                else:
                    step = self.learning_rate_psi if self.learning_rate_psi is not None else self._auto_step(M)
                    psi = psi - step * self._gradient_psi(group, L, psi)
            if not (np.all(np.isfinite(L)) and np.all(np.isfinite(psi))):
                raise ValueError(
                    f"the {self.update_rule} update of L/Ψ diverged (NaN/inf); lower learning_rate_L / "
                    "learning_rate_psi or leave them None (automatic)"
                )
        return L, psi

    def update_basis(self, group: str, *, update_L: bool = True, update_psi: bool = True) -> dict[str, float]:
        """Update ``L`` and ``Ψ_g`` (§5.2, "Learning the Policy"): gradient steps (eq. 6, 7 re-derived) or exact
        alternating block solves (docs/design.md §2), ``n_gradient_steps`` times, ``L`` first.

        :param group: the group whose ``Ψ_g`` is updated (``L`` uses every group)
        :param update_L: update ``L`` (``False``: keep the shared knowledge fixed, e.g. to learn a novel domain's
            ``Ψ`` from a trained ``L``, paper Fig. 3)
        :param update_psi: update ``Ψ_g`` (ignored with ``fixed_projection``)
        :return: ``{"objective", "objective_before", "delta_L" (||ΔL||_F), "delta_psi" (||ΔΨ_g||_F)}``
        :raises ValueError: for an unknown group or a numerical failure; the state is then unchanged
        """
        self._require_group(group)
        self._check_params()
        objective_before = self.objective()
        L, psi = self.L_, self.psi_[group]
        update_L = update_L and any(s.l1 > 0 for s in self.statistics_.values())
        update_psi = update_psi and not self.fixed_projection and self.statistics_[group].l1 > 0
        with np.errstate(over="ignore", invalid="ignore"):  # a divergence raises in _basis_steps instead
            L, psi = self._basis_steps(group, L, psi, update_L, update_psi)
        delta_L = float(np.linalg.norm(L - self.L_))
        delta_psi = float(np.linalg.norm(psi - self.psi_[group]))
        self.L_, self.psi_[group] = L, psi
        return {
            "objective": self.objective(),
            "objective_before": objective_before,
            "delta_L": delta_L,
            "delta_psi": delta_psi,
        }

    def _regularisation(self) -> float:
        value = self.mu3 * float(np.sum(self.L_**2))
        if not self.fixed_projection:
            value += self.mu2 * sum(float(np.sum(p**2)) for p in self.psi_.values())
        return value

    def objective(self) -> float:
        """ê of eq. 5 at the current codes, from the statistics (no sum over tasks):
        ``Σ_g (c_g − 2 vec(B_g)ᵀ b_g + vec(B_g)ᵀ A_g vec(B_g) + μ1 l_g) / |G_g| + μ2 Σ_g ||Ψ_g||² + μ3 ||L||²``.

        :return: the objective (0 for an empty knowledge base)
        """
        if not self._initialised:
            return 0.0
        value = self._regularisation()
        for group, stats in self.statistics_.items():
            if stats.n == 0:
                continue
            vb = _vec(self.psi_[group] @ self.L_)
            data = stats.c - 2.0 * float(vb @ stats.b) + float(vb @ stats.A @ vb)
            value += (max(data, 0.0) + self.mu1 * stats.l1) / stats.n
        return float(value)

    def objective_explicit(self) -> float:
        """ê of eq. 5 by summing over the tasks (for tests; its cost grows with the number of tasks).

        :return: the objective
        """
        if not self._initialised:
            return 0.0
        value = self._regularisation()
        for group in self.psi_:
            members = [t for t, g in self.task_groups_.items() if g == group]
            if not members:
                continue
            basis = self.psi_[group] @ self.L_
            total = 0.0
            for task in members:
                residual = self.alphas_[task] - basis @ self.codes_[task]
                total += float(residual @ self.hessians_[task] @ residual) + self.mu1 * float(
                    np.abs(self.codes_[task]).sum()
                )
            value += total / len(members)
        return float(value)

    def _explicit_statistics(self) -> tuple[dict[str, _GroupStatistics], np.ndarray, np.ndarray]:
        statistics = {g: _GroupStatistics.zeros(self.n_components, d) for g, d in self.param_dims_.items()}
        nnz_counts = np.zeros(self.n_components, dtype=np.int64)
        code_sum = np.zeros(self.n_components)
        for task, group in self.task_groups_.items():
            code = self.codes_[task]
            statistics[group].add(self.alphas_[task], self.hessians_[task], code, +1.0)
            nnz_counts += code != 0
            code_sum += code
        return statistics, nnz_counts, code_sum

    def recompute_statistics(self) -> None:
        """Rebuild every statistic from the stored tasks (cost grows with the number of tasks). Removing old
        contributions accumulates rounding error in ``A_g, b_g, c_g``; call this now and then on long runs."""
        if not self._initialised:
            return
        self.statistics_, self.nnz_counts_, self.code_sum_ = self._explicit_statistics()

    # ======================================================================================== state
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to restore this knowledge base exactly: the parameters, ``L``, every ``Ψ_g``, each
        task's ``α, Γ, s`` and group, the statistics and the generator state. Arrays are copies.

        :return: a dict of plain Python containers and numpy arrays
        """
        state: dict[str, Any] = {"version": _STATE_VERSION, "params": self.get_params()}
        if not self._initialised:
            return state
        state.update(
            latent_dim=self.latent_dim_,
            L=self.L_.copy(),
            groups=list(self.psi_),
            param_dims=dict(self.param_dims_),
            psi={g: p.copy() for g, p in self.psi_.items()},
            tasks=list(self.task_groups_),
            task_groups=dict(self.task_groups_),
            alphas={t: a.copy() for t, a in self.alphas_.items()},
            hessians={t: h.copy() for t, h in self.hessians_.items()},
            codes={t: s.copy() for t, s in self.codes_.items()},
            statistics={
                g: {"A": s.A.copy(), "b": s.b.copy(), "c": s.c, "l1": s.l1, "n": s.n, "s": s.s.copy()}
                for g, s in self.statistics_.items()
            },
            nnz_counts=self.nnz_counts_.copy(),
            code_sum=self.code_sum_.copy(),
            rng_state=copy.deepcopy(self.rng_.bit_generator.state),
        )
        return state

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> KnowledgeBase:
        """Restore a :meth:`state_dict`: the parameters and the learned state (replacing both).

        :param state: the state
        :param strict: refuse unknown or missing keys and check the statistics against the stored tasks; with
            ``False`` unknown keys are ignored and the statistics are rebuilt from the tasks
        :return: self
        :raises ValueError: for an inconsistent state; this knowledge base is then unchanged
        """
        if not isinstance(state, dict):
            raise ValueError(f"state must be a dict from state_dict(), got {type(state).__name__}")
        keys = set(state)
        required = {"version", "params"}
        if strict and keys - _STATE_KEYS:
            raise ValueError(f"unknown key(s) in state: {sorted(keys - _STATE_KEYS)}")
        if required - keys:
            raise ValueError(f"state lacks {sorted(required - keys)}")
        if state["version"] != _STATE_VERSION:
            raise ValueError(f"state version {state['version']!r} is not supported (expected {_STATE_VERSION})")
        params = dict(state["params"])
        params.setdefault("code_prior", "zero")  # files of release 0.1.0 predate the option
        if set(params) != set(self._PARAM_NAMES):
            raise ValueError(f"state params must have exactly the keys {list(self._PARAM_NAMES)}")
        new = KnowledgeBase(**params)
        new._check_params()
        if keys - required:
            new._load_learned(state, strict)
        self.__dict__.clear()
        self.__dict__.update(new.__dict__)
        return self

    def _load_learned(self, state: dict[str, Any], strict: bool) -> None:
        needed = _STATE_KEYS - {"version", "params"}
        if not strict:
            needed -= {"statistics", "nnz_counts", "code_sum"}
        missing = needed - set(state)
        if missing:
            raise ValueError(f"state lacks {sorted(missing)}")
        k = self.n_components
        d = state["latent_dim"]
        if not (isinstance(d, (int, np.integer)) and d >= 1):
            raise ValueError(f"latent_dim in state must be an int >= 1, got {d!r}")
        if self.latent_dim is not None and not self.fixed_projection and d != self.latent_dim:
            raise ValueError(f"latent_dim {d} of the state disagrees with the parameter latent_dim={self.latent_dim}")

        def array(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
            out = np.array(value, dtype=np.float64, copy=True)
            if out.shape != shape:
                raise ValueError(f"{what} has shape {out.shape}, expected {shape}")
            if not np.all(np.isfinite(out)):
                raise ValueError(f"{what} contains NaN or inf")
            return out

        L = array(state["L"], (d, k), "L")
        groups = list(state["groups"])
        if (
            len(set(groups)) != len(groups)
            or set(groups) != set(state["param_dims"])
            or set(groups) != set(state["psi"])
        ):
            raise ValueError("groups, param_dims and psi of the state name different groups")
        if self.fixed_projection and len(groups) > 1:
            raise ValueError("a fixed_projection (PG-ELLA) state has at most one group")
        param_dims: dict[str, int] = {}
        psis: dict[str, np.ndarray] = {}
        for g in groups:
            d_g = state["param_dims"][g]
            if not (isinstance(d_g, (int, np.integer)) and d_g >= 1):
                raise ValueError(f"param_dims[{g!r}] must be an int >= 1, got {d_g!r}")
            param_dims[g] = int(d_g)
            psis[g] = array(state["psi"][g], (int(d_g), d), f"psi[{g!r}]")
            if self.fixed_projection and (d_g != d or not np.array_equal(psis[g], np.eye(d))):
                raise ValueError("a fixed_projection (PG-ELLA) state must have Ψ = I and d = d_g")
        tasks = list(state["tasks"])
        task_groups = dict(state["task_groups"])
        if len(set(tasks)) != len(tasks) or set(tasks) != set(task_groups):
            raise ValueError("tasks and task_groups of the state name different tasks")
        for name in ("alphas", "hessians", "codes"):
            if set(state[name]) != set(tasks):
                raise ValueError(f"{name} of the state does not cover exactly the tasks")
        alphas, hessians, codes = {}, {}, {}
        for t in tasks:
            g = task_groups[t]
            if g not in param_dims:
                raise ValueError(f"task {t!r} belongs to unknown group {g!r}")
            d_g = param_dims[g]
            alphas[t] = array(state["alphas"][t], (d_g,), f"alphas[{t!r}]")
            hessians[t] = array(state["hessians"][t], (d_g, d_g), f"hessians[{t!r}]")
            codes[t] = array(state["codes"][t], (k,), f"codes[{t!r}]")
            if not np.allclose(hessians[t], hessians[t].T, rtol=0, atol=1e-8 * max(np.abs(hessians[t]).max(), 1e-300)):
                raise ValueError(f"hessians[{t!r}] is not symmetric")
        rng = np.random.default_rng()
        rng_state = state["rng_state"]
        if not isinstance(rng_state, dict) or rng_state.get("bit_generator") != type(rng.bit_generator).__name__:
            raise ValueError(f"rng_state must be the state of a {type(rng.bit_generator).__name__} generator")
        try:
            rng.bit_generator.state = copy.deepcopy(rng_state)
        except (TypeError, ValueError, KeyError) as error:
            raise ValueError(f"rng_state of the state cannot be restored: {error}") from error

        self.L_, self.latent_dim_ = L, int(d)
        self.psi_, self.param_dims_ = psis, param_dims
        self.task_groups_ = {t: task_groups[t] for t in tasks}
        self.alphas_, self.hessians_, self.codes_ = alphas, hessians, codes
        self.rng_ = rng
        statistics, nnz_counts, code_sum = self._explicit_statistics()
        if strict:
            # verified against the tasks, then taken as they are, so that a restored knowledge base continues
            # bit for bit like the original (rebuilt statistics differ from accumulated ones by rounding)
            self._check_loaded_statistics(state, statistics, nnz_counts, code_sum)
            statistics = {
                g: _GroupStatistics(
                    A=np.array(v["A"], dtype=np.float64),
                    b=np.array(v["b"], dtype=np.float64),
                    c=float(v["c"]),
                    l1=float(v["l1"]),
                    n=int(v["n"]),
                    # Σ s_t of the group: files of release 0.1.0 lack it; it follows from the codes
                    s=np.array(v["s"], dtype=np.float64) if "s" in v else statistics[g].s,
                )
                for g, v in state["statistics"].items()
            }
            code_sum = np.array(state["code_sum"], dtype=np.float64)
        self.statistics_ = statistics
        self.nnz_counts_ = nnz_counts
        self.code_sum_ = code_sum

    def _check_loaded_statistics(
        self,
        state: dict[str, Any],
        statistics: dict[str, _GroupStatistics],
        nnz_counts: np.ndarray,
        code_sum: np.ndarray,
    ) -> None:
        """Compare the state's statistics with those rebuilt from its tasks (strict loading)."""
        k = self.n_components
        groups = list(self.param_dims_)
        given = state["statistics"]
        if set(given) != set(groups):
            raise ValueError("statistics of the state do not cover exactly the groups")
        for g in groups:
            stats, ref = given[g], statistics[g]
            size = k * self.param_dims_[g]
            checked = [("A", (size, size)), ("b", (size,)), ("c", ()), ("l1", ()), ("n", ())]
            if "s" in stats:
                checked.append(("s", (k,)))
            for name, shape in checked:
                got = np.asarray(stats[name], dtype=np.float64)
                if got.shape != shape or not np.all(np.isfinite(got)):
                    raise ValueError(f"statistics[{g!r}][{name!r}] has shape {got.shape} or NaN/inf, expected {shape}")
                want = np.asarray(getattr(ref, name), dtype=np.float64)
                tol = 1e-6 * (1.0 + float(np.max(np.abs(want))))
                if float(np.max(np.abs(got - want))) > tol:
                    raise ValueError(
                        f"statistics[{g!r}][{name!r}] disagree with the stored tasks' α, Γ, s: the state is "
                        "inconsistent (strict=False rebuilds the statistics from the tasks)"
                    )
        given_counts = np.asarray(state["nnz_counts"])
        if given_counts.shape != (k,) or not np.array_equal(given_counts, nnz_counts):
            raise ValueError("nnz_counts of the state disagree with the stored codes")
        given_sum = np.asarray(state["code_sum"], dtype=np.float64)
        if given_sum.shape != (k,) or not np.allclose(given_sum, code_sum, rtol=1e-6, atol=1e-6):
            raise ValueError("code_sum of the state disagrees with the stored codes")

    def copy(self) -> KnowledgeBase:
        """A deep copy (e.g. a snapshot to roll back to).

        :return: the copy
        """
        return copy.deepcopy(self)
