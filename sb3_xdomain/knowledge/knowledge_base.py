"""The shared knowledge of cross-domain lifelong policy gradients (Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015, §5).

Each task ``t`` of group (domain) ``g`` has parameters ``θ_t = Ψ_g L s_t`` with a repository ``L ∈ R^{d×k}`` shared
by every group, a projection ``Ψ_g ∈ R^{d_g×d}`` per group and a sparse code ``s_t ∈ R^k`` per task. Given each
task's one-step solution ``α_t`` and Hessian ``Γ_t`` (see :mod:`sb3_xdomain.learners`; ``θ`` is the row-major vec
of the ``(n_a, n_x)`` gain matrix), the knowledge base minimises the paper's eq. 5

    ê = Σ_g (1/|G_g|) Σ_{t∈G_g} [ ||α_t − Ψ_g L s_t||²_{Γ_t} + μ1 ||s_t||₁ ] + μ2 Σ_g ||Ψ_g||²_F + μ3 ||L||²_F

by alternating over ``L``, ``Ψ_g`` (:mod:`~sb3_xdomain.knowledge.update_rules`) and the codes (the Lasso of
:mod:`~sb3_xdomain.knowledge.encoding`), from per-group sufficient statistics
(:mod:`~sb3_xdomain.knowledge.statistics`) so that no step loops over the tasks.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from sb3_xdomain.knowledge import state as knowledge_state
from sb3_xdomain.knowledge.descriptors import (
    DescriptorDictionary,
    coupling_rows,
    group_dictionary,
    task_descriptor,
    zero_shot_theta,
)
from sb3_xdomain.knowledge.encoding import fit_projection, lasso_code, revive_columns, secant_correction
from sb3_xdomain.knowledge.guards import divergence, objective_before_update
from sb3_xdomain.knowledge.parameters import PARAM_NAMES, EstimatorParams
from sb3_xdomain.knowledge.statistics import (
    GroupStatistics,
    explicit_objective,
    explicit_statistics,
    regularisation,
    statistics_objective,
)
from sb3_xdomain.knowledge.update_rules import basis_steps, objective_gradients
from sb3_xdomain.knowledge.validation import check_params, checked_task_inputs

MU_DEFAULT = math.exp(-5)  # the paper's μ1 = μ2 = μ3 = e⁻⁵ (§7)
#: How much one update of L and Ψ_g may raise ê before it counts as diverged (only a user's step size can raise it).
DIVERGENCE_FACTOR = 1e3

# The learned attributes: what a failed first call deletes again.
_LEARNED = ("L_", "rng_", "latent_dim_", "psi_", "param_dims_", "statistics_", "task_groups_", "alphas_", "hessians_",
            "codes_", "nnz_counts_", "code_sum_", "descriptors_")


class KnowledgeBase(EstimatorParams):
    """Shared repository ``L``, group projections ``Ψ_g`` and sparse task codes (paper §5, eq. 5-7).

    Estimator-like (scikit-learn habits): ``__init__`` only stores the parameters; learned state ends in ``_``
    and is created when the first group is added. Every public call either completes or leaves the state as it
    was (it raises ``ValueError``).

    **Round.** :meth:`observe_task` (stores ``α_t, Γ_t``; a new task is encoded at once), :meth:`update_basis`
    (``L`` and ``Ψ_g``), :meth:`reencode` (Lasso for ``s_t``). None of them loops over the tasks.

    **Update rules** (:data:`~sb3_xdomain.knowledge.update_rules.UPDATE_RULES`): ``"gradient"`` (the paper's eq. 6,
    7 re-derived) or ``"exact"`` (default): damped block minimisers ``argmin ê + ρ ||X − X_prev||²_F`` in ``L`` and
    in every ``Ψ_g`` (undamped, the solve sends each direction no task constrains to 0; docs/design.md §2). ``L``
    (``Ψ_g``) stays while every code (of the group) is zero. **A new group**: ``Ψ_g`` starts as ``I_{d_g×d}``;
    ``psi_init="fit"`` (default) applies the minimum-norm correction that makes ``Ψ_g L s = α_t`` exact at its first
    task (:func:`~sb3_xdomain.knowledge.encoding.fit_projection`), ``"random"`` draws ``Ψ_g ~ N(0, 1/d)``. **L** is
    drawn from ``N(0, 1)``, columns of unit norm; with ``auto_revive`` a column whose codes are all zero is drawn
    again before every encoding (ELLA), which changes no ``θ``. **PG-ELLA** (``fixed_projection=True``, Bou Ammar
    et al., ICML 2014): one group, ``Ψ = I``, ``d = d_g``, no ``μ2`` term. **Prior-centred encoding**
    (``code_prior="group_mean"``, ``docs/prior.md``): the Lasso shrinks a code towards the mean code of the group's
    *other* tasks. **Descriptors** (``descriptor_mode``): :mod:`~sb3_xdomain.knowledge.descriptors`.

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
    :param damping: the proximal weight ρ of the exact rule, absolute, in the units of Γ; 0: the plain exact block
        minimiser
    :param psi_init: how a new group's ``Ψ_g`` starts: ``"fit"``, ``"identity"`` or ``"random"``
    :param fixed_projection: PG-ELLA: one group, ``Ψ = I``
    :param lasso_max_iter: ``max_iter`` of scikit-learn's ``Lasso`` (coordinate descent); when it is reached (nearly
        collinear columns of ``Uᵀ B_g``), scikit-learn's ``LassoLars`` solves the same problem exactly instead
    :param lasso_tol: ``tol`` of scikit-learn's ``Lasso`` (small: the problems have ``k`` unknowns)
    :param auto_revive: call :meth:`revive_dead_columns` before every Lasso encoding
    :param code_prior: where the Lasso shrinks a code: ``"zero"`` (the paper, ``μ1 ||s||₁``) or
        ``"group_mean"`` (``μ1 ||s − s̄_g||₁``)
    :param descriptor_mode: what the tasks' descriptors are used for (:mod:`~sb3_xdomain.knowledge.descriptors`):
        ``"off"`` (stored, not used), ``"zero_shot"`` (a new task starts from the code its descriptor predicts) or
        ``"coupled"`` (also TaDeLL's coupled encoding of every task, with ``descriptor_weight``)
    :param descriptor_weight: the weight of a descriptor's rows in the coupled encoding (``"coupled"`` only)
    :param loss_checks: how many times a new round's code is checked against the base learner's own loss estimate
        and Γ_t corrected (:meth:`observe_task`); 0: never, the paper's encoding. Only learners that estimate the
        loss (the model-based one) are checked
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
        descriptor_mode: str = "off",
        descriptor_weight: float = 1.0,
        loss_checks: int = 3,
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
        self.descriptor_mode = descriptor_mode
        self.descriptor_weight = descriptor_weight
        self.loss_checks = loss_checks
        self.seed = seed

    @property
    def is_initialised(self) -> bool:
        """Whether the learned state exists (a first group was added)."""
        return getattr(self, "L_", None) is not None

    def _require_group(self, group: str) -> None:
        if not self.is_initialised or group not in self.psi_:
            known = list(self.psi_) if self.is_initialised else []
            raise ValueError(f"unknown group {group!r}; known groups: {known}. Add it with add_group()")

    def _require_task(self, task: str) -> None:
        if not self.is_initialised or task not in self.task_groups_:
            raise ValueError(f"unknown task {task!r}: observe it first with observe_task()")

    def has_group(self, group: str) -> bool:
        """Whether ``group`` was added."""
        return self.is_initialised and group in self.psi_

    def has_task(self, task: str) -> bool:
        """Whether ``task`` was observed."""
        return self.is_initialised and task in self.task_groups_

    @property
    def groups(self) -> list[str]:
        """The groups, in the order they were added."""
        return list(self.psi_) if self.is_initialised else []

    @property
    def tasks(self) -> list[str]:
        """The tasks, in the order they were first observed."""
        return list(self.task_groups_) if self.is_initialised else []

    def group_of(self, task: str) -> str:
        """The group of ``task``."""
        self._require_task(task)
        return self.task_groups_[task]

    def n_tasks(self, group: str | None = None) -> int:
        """The number of tasks of ``group`` (``|G_g|``), or of all groups for ``None``."""
        if group is None:
            return len(self.task_groups_) if self.is_initialised else 0
        self._require_group(group)
        return self.statistics_[group].n

    @property
    def n_nonzero_codes(self) -> int:
        """The number of non-zero code entries over all tasks."""
        return int(self.nnz_counts_.sum()) if self.is_initialised else 0

    def param_dim(self, group: str) -> int:
        """The parameter dimension ``d_g`` of ``group``."""
        self._require_group(group)
        return self.param_dims_[group]

    def code(self, task: str) -> np.ndarray:
        """A copy of the code ``s_t``."""
        self._require_task(task)
        return self.codes_[task].copy()

    def basis(self, group: str) -> np.ndarray:
        """The group's basis ``B_g = Ψ_g L``, ``(d_g, k)``."""
        self._require_group(group)
        return self.psi_[group] @ self.L_

    def theta(self, task: str) -> np.ndarray:
        """The task's parameters ``θ_t = Ψ_g L s_t``, ``(d_g,)`` (row-major vec of its ``(n_a, n_x)`` gain)."""
        self._require_task(task)
        return self.basis(self.task_groups_[task]) @ self.codes_[task]

    def prior_code(self, group: str, exclude: str | None = None) -> np.ndarray | None:
        """The group's mean code ``s̄_g`` over its tasks, ``None`` if there are none; leaving out ``exclude``
        (leave-one-out: a task's own prior excludes it)."""
        self._require_group(group)
        stats = self.statistics_[group]
        total, count = stats.s, stats.n
        if exclude is not None and self.task_groups_.get(exclude) == group:
            total, count = total - self.codes_[exclude], count - 1
        return None if count == 0 else total / count

    def prior_theta(self, group: str, descriptor: np.ndarray | None = None) -> np.ndarray | None:
        """The group's prior policy ``B_g s̄_g = Ψ_g L s̄_g`` (the mean ``θ_t`` of its tasks), ``None`` if it has
        no task yet. What a new task of the group starts from with ``new_task_start="prior"``. With a descriptor
        and ``descriptor_mode`` other than ``"off"``, once three of the group's tasks have descriptors: the
        regression of the group's α_t on their descriptors at the new one
        (:func:`~sb3_xdomain.knowledge.descriptors.zero_shot_theta`).

        :param group: the group name
        :param descriptor: the new task's descriptor, or ``None``
        """
        if not self.has_group(group):
            return None
        code = self.prior_code(group)
        if code is None:
            return None
        zero_shot = None if descriptor is None else zero_shot_theta(self, group, descriptor)
        return self.basis(group) @ code if zero_shot is None else zero_shot

    def descriptor_dictionary(self, group: str, exclude: str | None = None) -> DescriptorDictionary | None:
        """The group's descriptor dictionary fitted to its current codes (leaving ``exclude`` out), or ``None`` with
        ``descriptor_mode="off"`` or fewer than three tasks with a descriptor."""
        return group_dictionary(self, group, exclude)

    def _centre(self, group: str, exclude: str | None = None) -> np.ndarray | None:
        """The Lasso's centre for a task of ``group``: its prior code with ``code_prior="group_mean"``."""
        return self.prior_code(group, exclude) if self.code_prior == "group_mean" else None

    def _initialise(self, first_param_dim: int) -> None:
        """Create the learned state; ``d`` follows from ``latent_dim`` or the first group."""
        check_params(self)
        derived = self.fixed_projection or self.latent_dim is None
        latent_dim = first_param_dim if derived else int(self.latent_dim)
        self.rng_ = np.random.default_rng(self.seed)
        L = self.rng_.standard_normal((latent_dim, self.n_components))
        self.L_ = L / np.linalg.norm(L, axis=0, keepdims=True)
        self.latent_dim_ = latent_dim
        self.psi_: dict[str, np.ndarray] = {}
        self.param_dims_: dict[str, int] = {}
        self.statistics_: dict[str, GroupStatistics] = {}
        self.task_groups_: dict[str, str] = {}
        self.alphas_: dict[str, np.ndarray] = {}
        self.hessians_: dict[str, np.ndarray] = {}
        self.codes_: dict[str, np.ndarray] = {}
        self.nnz_counts_ = np.zeros(self.n_components, dtype=np.int64)  # per column of L: tasks with s_j != 0
        self.code_sum_ = np.zeros(self.n_components)  # Σ_t s_t over every task (the "fit" fallback)
        self.descriptors_: dict[str, np.ndarray] = {}

    def add_group(self, group: str, param_dim: int, psi: np.ndarray | None = None) -> None:
        """Start a new group: its ``Ψ_g`` (truncated identity, or random for ``psi_init="random"``; see the class
        docstring) and empty statistics. :meth:`observe_task` calls it for an unknown group.

        :param group: the group name
        :param param_dim: the group's parameter dimension ``d_g = n_a · n_x``
        :param psi: ``(d_g, d)`` the group's first ``Ψ_g`` instead (an aligned domain's, ``docs/alignment.md``)
        :raises ValueError: for a known group, a bad dimension, or a second group with ``fixed_projection``
        """
        if not (isinstance(param_dim, (int, np.integer)) and param_dim >= 1):
            raise ValueError(f"param_dim must be an int >= 1, got {param_dim!r}")
        param_dim = int(param_dim)
        if self.has_group(group):
            raise ValueError(f"group {group!r} already exists (d_g = {self.param_dims_[group]})")
        if self.fixed_projection and self.is_initialised and self.psi_:
            raise ValueError(
                f"fixed_projection=True (PG-ELLA) has exactly one group, {self.groups[0]!r}; cannot add {group!r}"
            )
        check_params(self)
        rng_state = self.rng_.bit_generator.state if self.is_initialised else None
        created = not self.is_initialised
        try:
            if created:
                self._initialise(param_dim)
            d = self.latent_dim_
            if psi is not None and not self.fixed_projection:
                psi = np.array(psi, dtype=np.float64).reshape(param_dim, d)
            elif self.psi_init == "random" and not self.fixed_projection:
                psi = self.rng_.standard_normal((param_dim, d)) / math.sqrt(d)
            else:
                psi = np.eye(param_dim, d)
        except BaseException:
            self._rollback(created, rng_state)
            raise
        self.psi_[group] = psi
        self.param_dims_[group] = param_dim
        self.statistics_[group] = GroupStatistics.zeros(self.n_components, param_dim)

    def _rollback(self, created: bool, rng_state: dict | None) -> None:
        """Undo a failed call: delete the learned state it created, or restore the generator it advanced."""
        if created:
            for name in _LEARNED:
                if hasattr(self, name):
                    delattr(self, name)
        elif rng_state is not None:
            self.rng_.bit_generator.state = rng_state

    def encode(
        self, alpha: np.ndarray, hessian: np.ndarray, basis: np.ndarray, centre: np.ndarray | None = None,
        extra_rows: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """The Lasso code ``(k,)`` of ``α`` ``(d_g,)`` with Hessian ``Γ`` ``(d_g, d_g)`` in ``basis`` ``(d_g, k)``,
        centred on ``centre`` (``None``: 0), with a descriptor's ``extra_rows`` (``None``: none), with this knowledge
        base's μ1 and solver settings (paper §5.2, :func:`~sb3_xdomain.knowledge.encoding.lasso_code`)."""
        return lasso_code(alpha, hessian, basis, self.mu1, centre, self.lasso_max_iter, self.lasso_tol, extra_rows)

    def _revived(self, L: np.ndarray) -> tuple[np.ndarray, int]:
        """``L`` with its dead columns (no task's code uses them) drawn again (a new array), and how many."""
        dead = self.nnz_counts_ == 0 if self.task_groups_ else np.zeros(self.n_components, dtype=bool)
        return revive_columns(L, dead, self.rng_)

    def revive_dead_columns(self) -> int:
        """Draw again every column of ``L`` whose codes are all zero (ELLA, Ruvolo & Eaton 2013, re-initialises
        them before encoding). No task's ``θ`` changes; the statistics (in terms of ``α, Γ, s``) stay valid. A
        no-op before the first task.

        :return: the number of columns drawn again
        """
        if not self.is_initialised:
            return 0
        L, n_dead = self._revived(self.L_)
        self.L_ = L
        return n_dead

    def _fit_psi(self, psi: np.ndarray, L: np.ndarray, alpha: np.ndarray, hessian: np.ndarray) -> np.ndarray:
        """``psi_init="fit"``: the code in the current basis, else the mean code of all tasks, else ``1/k``."""
        candidates = [self.encode(alpha, hessian, psi @ L)]
        if self.task_groups_:
            candidates.append(self.code_sum_ / len(self.task_groups_))
        candidates.append(np.full(self.n_components, 1.0 / self.n_components))
        return fit_projection(psi, L, alpha, candidates)

    def _checked_code(
        self, alpha: np.ndarray, hessian: np.ndarray, basis: np.ndarray, centre: np.ndarray | None,
        extra_rows: tuple[np.ndarray, np.ndarray] | None, excess_loss: Callable[[np.ndarray], float] | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The task's code and its Γ_t after up to ``loss_checks`` secant corrections: while the base learner's loss
        at ``θ = B_g s`` exceeds the quadratic ``||θ − α||²_Γ`` :data:`~sb3_xdomain.knowledge.encoding.
        LOSS_CHECK_FACTOR` times, Γ_t is raised along ``θ − α`` (:func:`~sb3_xdomain.knowledge.encoding.
        secant_correction`) and the task encoded again (``docs/prior.md``, "Γ_t is local")."""
        code = self.encode(alpha, hessian, basis, centre, extra_rows)
        if excess_loss is None:
            return code, hessian
        for _ in range(self.loss_checks):
            theta = basis @ code
            corrected = secant_correction(hessian, theta - alpha, excess_loss(theta))
            if corrected is None:
                break
            hessian = corrected
            code = self.encode(alpha, hessian, basis, centre, extra_rows)
        return code, hessian

    def observe_task(
        self, task: str, group: str, alpha: np.ndarray, hessian: np.ndarray, descriptor: np.ndarray | None = None,
        excess_loss: Callable[[np.ndarray], float] | None = None,
    ) -> None:
        """Store a task's ``α_t`` and ``Γ_t`` and update the group's statistics.

        The task is encoded at once (Lasso in the current basis; for the first task of a group with
        ``psi_init="fit"``, ``Ψ_g`` is fitted first) so that it contributes to the next :meth:`update_basis`; a
        revisit's old contribution (old ``α, Γ, s``) is swapped for the new one. A new group gets ``d_g = alpha.size``.

        :param task: the task name
        :param group: the task's group
        :param alpha: ``(d_g,)`` the one-step solution α_t (row-major vec of the ``(n_a, n_x)`` gain)
        :param hessian: ``(d_g, d_g)`` Γ_t, symmetric positive (semi-)definite
        :param descriptor: the task's descriptor (kept from an earlier call if ``None``), coupled into its code with
            ``descriptor_weight > 0``
        :param excess_loss: the base learner's own loss of acting with θ instead of α_t, in Γ's units
            (``PolicyGradientResult.excess_loss``); with ``loss_checks > 0`` the code is checked against it and Γ_t
            corrected where it underestimates the loss (the stored Γ_t is the corrected one). ``None``: no check
        :raises ValueError: on a wrong shape, NaN/inf, a non-PSD Γ, α or Γ beyond the supported scale, a bad descriptor
            (:data:`~sb3_xdomain.knowledge.guards.SUPPORTED_SCALE`), or a task under a new group; the state is unchanged
        """
        alpha, hessian = checked_task_inputs(self, task, group, alpha, hessian)
        descriptor = task_descriptor(self, task, group, descriptor)
        new_group = not self.has_group(group)
        created = not self.is_initialised
        rng_state = None if created else self.rng_.bit_generator.state
        if new_group:
            self.add_group(group, alpha.shape[0])
        try:
            stats = self.statistics_[group].copy()
            L, psi = self.L_, self.psi_[group]
            nnz_counts, code_sum = self.nnz_counts_.copy(), self.code_sum_.copy()
            old = self.codes_.get(task)
            if old is not None:
                stats.add(self.alphas_[task], self.hessians_[task], old, -1.0)
            else:
                old = np.zeros(self.n_components)
                if self.auto_revive:
                    L, _ = self._revived(L)
                if self.psi_init == "fit" and stats.n == 0 and not self.fixed_projection:
                    psi = self._fit_psi(psi, L, alpha, hessian)
            # A revisit is encoded again too, before the next update (PG-ELLA's Algorithm 1): with its old code that
            # update bends B_g until B_g s_old fits the new α_t, for every task of the group (docs/prior.md).
            code, hessian = self._checked_code(alpha, hessian, psi @ L, self._centre(group, exclude=task),
                                               coupling_rows(self, group, task, descriptor), excess_loss)
            nnz_counts += (code != 0).astype(np.int64) - (old != 0)
            code_sum += code - old
            stats.add(alpha, hessian, code, +1.0)
            if not stats.is_finite():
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
        if descriptor is not None:
            self.descriptors_[task] = descriptor

    def _drop_group(self, group: str, created: bool) -> None:
        if created:
            return  # _rollback deletes the whole learned state
        for store in (self.psi_, self.param_dims_, self.statistics_):
            store.pop(group, None)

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
            code = self.encode(alpha, hessian, self.psi_[group] @ L, self._centre(group, exclude=task),
                               coupling_rows(self, group, task, self.descriptors_.get(task)))
            stats = self.statistics_[group].copy()
            with np.errstate(over="ignore", invalid="ignore"):  # an overflow is refused just below
                stats.add(alpha, hessian, old, -1.0)
                stats.add(alpha, hessian, code, +1.0)
            if not stats.is_finite():
                raise ValueError(f"re-encoding task {task!r} overflowed the statistics of group {group!r}; its α or Γ "
                                 "is too large")
        except BaseException:
            self._rollback(False, rng_state)
            raise
        self.L_ = L
        self.statistics_[group] = stats
        self.nnz_counts_ = self.nnz_counts_ - (old != 0) + (code != 0)
        self.code_sum_ = self.code_sum_ - old + code
        self.codes_[task] = code
        return code.copy()

    def gradients(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """The gradients of ê (eq. 5) from the statistics, at the current ``L``, ``Ψ``, codes.

        :return: ``∂ê/∂L`` ``(d, k)`` and ``{group: ∂ê/∂Ψ_g}`` (zero for ``fixed_projection``)
        """
        if not self.is_initialised:
            raise ValueError("the knowledge base is empty: observe a task first")
        return objective_gradients(self)

    def update_basis(self, group: str, *, update_L: bool = True, update_psi: bool = True) -> dict[str, float]:
        """Update ``L`` and ``Ψ_g`` (§5.2, "Learning the Policy"): gradient steps (eq. 6, 7 re-derived) or exact
        alternating block solves (docs/design.md §2), ``n_gradient_steps`` times, ``L`` first.

        :param group: the group whose ``Ψ_g`` is updated (``L`` uses every group)
        :param update_L: update ``L`` (``False``: keep the shared knowledge fixed, e.g. to learn a novel domain's
            ``Ψ`` from a trained ``L``, paper Fig. 3)
        :param update_psi: update ``Ψ_g`` (ignored with ``fixed_projection``) and, after a step of ``L``, every other
            group's ``Ψ_h`` (a step of the shared ``L`` moves every basis; docs/prior.md); ``False``: no ``Ψ`` changes
        :return: ``{"objective", "objective_before", "delta_L" (||ΔL||_F), "delta_psi" (||ΔΨ_g||_F)}``
        :raises ValueError: for an unknown group or a numerical failure; the state is then unchanged
        """
        self._require_group(group)
        check_params(self)
        objective_before = objective_before_update(self)
        L, psi = self.L_, self.psi_[group]
        update_L = update_L and any(s.l1 > 0 for s in self.statistics_.values())
        refit_others = update_psi and not self.fixed_projection
        update_psi = refit_others and self.statistics_[group].l1 > 0
        with np.errstate(over="ignore", invalid="ignore"):  # a divergence raises in basis_steps or below instead
            L, psis = basis_steps(self, group, L, psi, update_L, update_psi, refit_others)
            delta_L = float(np.linalg.norm(L - self.L_))
            delta_psi = float(np.linalg.norm(psis[group] - self.psi_[group]))
        previous = self.L_, {g: self.psi_[g] for g in psis}
        self.L_ = L
        self.psi_.update(psis)  # Ψ_g and, after a step of L, the other groups' refitted Ψ_h (basis_steps)
        with np.errstate(over="ignore", invalid="ignore"):
            objective = self.objective()
        # A step may not blow the objective up: a gradient step too long for the curvature (a user's
        # learning_rate_L) gives finite but meaningless bases (an L of 1e216) long before NaN.
        problem = divergence(self.update_rule, objective_before, objective, DIVERGENCE_FACTOR)
        if problem is not None:
            self.L_ = previous[0]
            self.psi_.update(previous[1])
            raise ValueError(problem)
        return {"objective": objective, "objective_before": objective_before, "delta_L": delta_L,
                "delta_psi": delta_psi}

    def objective(self) -> float:
        """ê of eq. 5 at the current codes, from the statistics (no sum over tasks):
        ``Σ_g (c_g − 2 vec(B_g)ᵀ b_g + vec(B_g)ᵀ A_g vec(B_g) + μ1 l_g) / |G_g| + μ2 Σ_g ||Ψ_g||² + μ3 ||L||²``.

        :return: the objective (0 for an empty knowledge base)
        """
        return statistics_objective(self)

    def objective_explicit(self) -> float:
        """ê of eq. 5 by summing over the tasks (for tests; its cost grows with the number of tasks)."""
        return explicit_objective(self, regularisation(self) if self.is_initialised else 0.0)

    def recompute_statistics(self) -> None:
        """Rebuild every statistic from the stored tasks (cost grows with the number of tasks). Removing old
        contributions accumulates rounding error in ``A_g, b_g, c_g``; call this now and then on long runs."""
        if not self.is_initialised:
            return
        self.statistics_, self.nnz_counts_, self.code_sum_ = explicit_statistics(
            self.n_components, self.param_dims_, self.task_groups_, self.alphas_, self.hessians_, self.codes_
        )

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to restore this knowledge base exactly, as plain containers and copied arrays: the
        parameters, ``L``, every ``Ψ_g``, each task's ``α, Γ, s``, group and descriptor, the statistics, the
        generator state."""
        return knowledge_state.state_dict(self)

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> KnowledgeBase:
        """Restore a :meth:`state_dict`: the parameters and the learned state (replacing both).

        :param state: the state
        :param strict: refuse unknown or missing keys and check the statistics against the stored tasks; with
            ``False`` unknown keys are ignored and the statistics are rebuilt from the tasks
        :return: self
        :raises ValueError: for an inconsistent state; this knowledge base is then unchanged
        """
        params = knowledge_state.checked_params(state, strict, PARAM_NAMES)
        new = KnowledgeBase(**params)
        check_params(new)
        if set(state) - {"version", "params"}:
            knowledge_state.load_learned(new, state, strict)
        self.__dict__.clear()
        self.__dict__.update(new.__dict__)
        return self

    def snapshot(self) -> dict[str, Any]:
        """The learned state as it is now, cheaply, to :meth:`restore` if a later step of a round fails."""
        return knowledge_state.snapshot(self, _LEARNED)

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Return to a :meth:`snapshot` (an empty one: no learned state)."""
        knowledge_state.restore(self, snapshot, _LEARNED)

    def copy(self) -> KnowledgeBase:
        """A deep copy (e.g. a snapshot to roll back to)."""
        return copy.deepcopy(self)

