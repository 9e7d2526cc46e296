"""What a lifelong learner knows: every task's α_t and Γ_t, and the knowledge base(s) that encode them."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

from sb3_xdomain.knowledge.knowledge_base import KnowledgeBase
from sb3_xdomain.learners.base import PolicyGradientResult

SHARING_MODES = ("cross_domain", "per_domain", "none")
_SHARED = "shared"


def to_torch_state(value: Any) -> Any:
    """Turn numpy arrays (nested in dicts, lists and tuples) into tensors, so ``torch.load(weights_only=True)`` can
    read them back from a saved model."""
    if isinstance(value, np.ndarray):
        return th.from_numpy(np.ascontiguousarray(value).copy())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {key: to_torch_state(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_torch_state(item) for item in value)
    return value


def to_numpy_state(value: Any) -> Any:
    """The inverse of :func:`to_torch_state`."""
    if isinstance(value, th.Tensor):
        return value.detach().cpu().numpy().copy()
    if isinstance(value, dict):
        return {key: to_numpy_state(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return type(value)(to_numpy_state(item) for item in value)
    return value


class LifelongKnowledge:
    """
    The learned state of :class:`~sb3_xdomain.CrossDomainPGELLA` and its two baselines, which differ only in how
    tasks share a knowledge base:

    - ``"cross_domain"``: one shared repository L with a projection Ψ_g per group, θ_t = Ψ_g L s_t (the paper);
    - ``"per_domain"``: one knowledge base per group with Ψ = I, θ_t = L_g s_t (PG-ELLA, the single-domain case);
    - ``"none"``: no sharing, θ_t = α_t (standard policy gradient, one learner per task).

    :param sharing: One of the modes above.
    :param knowledge_base_kwargs: Keyword arguments of every :class:`KnowledgeBase`.
    :param seed: Seed of the knowledge bases' initialisation.
    """

    def __init__(self, sharing: str, knowledge_base_kwargs: dict[str, Any] | None = None, seed: int | None = None):
        if sharing not in SHARING_MODES:
            raise ValueError(f"knowledge_sharing must be one of {SHARING_MODES}, not {sharing!r}.")
        self.sharing = sharing
        self.knowledge_base_kwargs = dict(knowledge_base_kwargs or {})
        self.seed = seed
        if sharing != "none":  # a knowledge base is built at a group's first task: check its settings now
            self._new_base(seed)
        self.bases: dict[str, KnowledgeBase] = {}
        self.task_groups: dict[str, str] = {}
        self.task_shapes: dict[str, tuple[int, int]] = {}
        # α_t of the tasks without a knowledge base (sharing "none"); the knowledge bases keep their own.
        self.alphas: dict[str, np.ndarray] = {}
        self.visits: dict[str, int] = {}

    # ------------------------------------------------------------------ routing
    def base_for(self, group: str) -> KnowledgeBase | None:
        """The knowledge base that encodes the tasks of ``group`` (``None`` without sharing)."""
        if self.sharing == "none":
            return None
        key = _SHARED if self.sharing == "cross_domain" else group
        return self.bases.get(key)

    def _base_for_new_group(self, group: str, param_dim: int, psi: np.ndarray | None = None) -> KnowledgeBase | None:
        if self.sharing == "none":
            return None
        key = _SHARED if self.sharing == "cross_domain" else group
        if key not in self.bases:
            # Distinct but reproducible seeds per knowledge base.
            self.bases[key] = self._new_base(None if self.seed is None else self.seed + len(self.bases))
        base = self.bases[key]
        if not base.has_group(group):
            base.add_group(group, param_dim, psi if self.sharing == "cross_domain" else None)
        return base

    def _new_base(self, seed: int | None) -> KnowledgeBase:
        """A knowledge base with ``knowledge_base_kwargs``; a ``ValueError`` naming a bad or unknown setting."""
        try:
            base = KnowledgeBase(**self.knowledge_base_kwargs, fixed_projection=self.sharing == "per_domain", seed=seed)
        except TypeError as error:
            raise ValueError(
                f"knowledge_base_kwargs={self.knowledge_base_kwargs!r} has a key KnowledgeBase does not take or the "
                f"algorithm sets itself (fixed_projection, seed): {error}"
            ) from error
        return base.set_params()  # checks every parameter (its errors name it, its value and the range)

    @property
    def tasks(self) -> list[str]:
        return list(self.task_groups)

    @property
    def groups(self) -> list[str]:
        return list(dict.fromkeys(self.task_groups.values()))

    def has_task(self, task: str) -> bool:
        return task in self.task_groups

    def check_task(self, task: str, group: str, shape: tuple[int, int]) -> None:
        """Raise a ``ValueError`` if a learned task comes in another group or with another policy shape."""
        if task in self.task_groups and (self.task_groups[task] != group or self.task_shapes[task] != shape):
            raise ValueError(
                f"Task {task!r} was learned in group {self.task_groups[task]!r} with policy shape "
                f"{self.task_shapes[task]}, now it comes as group {group!r} with shape {shape}. A task's spaces "
                "and group cannot change; add it to the stream under a new name."
            )

    # ------------------------------------------------------------------ learning
    def observe(self, task: str, group: str, shape: tuple[int, int], result: PolicyGradientResult,
                descriptor: np.ndarray | None = None, initial_psi: np.ndarray | None = None) -> None:
        """
        Record a round's α_t and Γ_t for ``task`` (the knowledge base drops the task's previous contribution), and
        its descriptor if it has one. ``initial_psi``: the first Ψ_g of a group met here for the first time
        (cross-domain sharing; ``docs/alignment.md``), before the knowledge base's ``psi_init="fit"`` correction.

        :raises ValueError: If the task was seen before in another group or with another shape, or the knowledge
            base refuses α_t, Γ_t (too large, not PSD, ...); nothing changes (a new group or knowledge base is
            removed again).
        """
        self.check_task(task, group, shape)
        alpha, hessian = np.asarray(result.alpha, dtype=np.float64), np.asarray(result.hessian, dtype=np.float64)
        if not (np.all(np.isfinite(alpha)) and np.all(np.isfinite(hessian))):
            raise ValueError(
                f"The base learner returned NaN or inf for task {task!r}; nothing was learned from this round. "
                "Lower the learning rate or the exploration noise."
            )
        if alpha.shape != (shape[0] * shape[1],):
            raise ValueError(f"alpha of task {task!r} has shape {alpha.shape}; its policy shape {shape} needs "
                             f"({shape[0] * shape[1]},) (the row-major vec of the gain)")
        existing = self.base_for(group)
        before = None if existing is not None and existing.has_group(group) else self.snapshot()
        try:
            base = self._base_for_new_group(group, shape[0] * shape[1], initial_psi)
            if base is not None:
                base.observe_task(task, group, alpha, hessian, descriptor, result.excess_loss)
        except BaseException:
            if before is not None:  # a rejected first task of a group leaves neither the group nor a new base
                self.restore(before)
            raise
        self.task_groups[task] = group
        self.task_shapes[task] = shape
        if base is None:
            self.alphas[task] = alpha.copy()
        self.visits[task] = self.visits.get(task, 0) + 1

    def revive_dead_columns(self, group: str) -> int:
        base = self.base_for(group)
        return 0 if base is None else base.revive_dead_columns()

    def theta(self, task: str) -> np.ndarray:
        """The task's policy weights Θ_t (n_a × n_x): Ψ_g L s_t, L_g s_t, or α_t without sharing."""
        n_a, n_x = self.task_shapes[task]
        base = self.base_for(self.task_groups[task])
        vector = self.alphas[task] if base is None else base.theta(task)
        return np.asarray(vector, dtype=np.float64).reshape(n_a, n_x)

    def prior_theta(self, group: str, descriptor: np.ndarray | None = None) -> np.ndarray | None:
        """
        The group's prior policy (n_a × n_x), what the tasks learned in it so far say about a new one, or ``None``
        before the group's first task: Ψ_g L s̄_g (cross-domain), L_g s̄_g (PG-ELLA) — the mean θ_t of the group,
        through its basis — and the mean α_t of the group's tasks without sharing. With the new task's
        ``descriptor`` and a knowledge base whose ``descriptor_mode`` is not ``"off"``: the basis times its
        zero-shot code.
        """
        members = [task for task, g in self.task_groups.items() if g == group]
        if not members:
            return None
        shape = self.task_shapes[members[0]]
        base = self.base_for(group)
        if base is None:
            return np.mean([self.alphas[task] for task in members], axis=0).reshape(shape)
        prior = base.prior_theta(group, descriptor)
        return None if prior is None else prior.reshape(shape)

    def alpha(self, task: str) -> np.ndarray:
        """The task's latest base-learner parameters α_t as a matrix (n_a × n_x)."""
        base = self.base_for(self.task_groups[task])
        vector = self.alphas[task] if base is None else base.alphas_[task]
        return vector.reshape(self.task_shapes[task])

    def diagnostics(self) -> dict[str, float]:
        """Objective ê (eq. 5, summed over knowledge bases) and the number of non-zero codes."""
        if not self.bases:
            return {}
        return {
            "objective": float(sum(base.objective() for base in self.bases.values())),
            "n_nonzero_codes": float(sum(base.n_nonzero_codes for base in self.bases.values())),
        }

    def snapshot(self) -> dict[str, Any]:
        """Everything as it is now, to :meth:`restore` if a later step of a round fails (cheap: see
        :meth:`KnowledgeBase.snapshot`)."""
        return {
            "bases": {key: (base, base.snapshot()) for key, base in self.bases.items()},
            "registry": (dict(self.task_groups), dict(self.task_shapes), dict(self.alphas), dict(self.visits)),
        }

    def restore(self, snapshot: dict[str, Any]) -> None:
        """Return to a :meth:`snapshot`."""
        self.bases = {}
        for key, (base, state) in snapshot["bases"].items():
            base.restore(state)
            self.bases[key] = base
        task_groups, task_shapes, alphas, visits = snapshot["registry"]
        self.task_groups, self.task_shapes = dict(task_groups), dict(task_shapes)
        self.alphas, self.visits = dict(alphas), dict(visits)

    # ------------------------------------------------------------------ persistence
    def state_dict(self) -> dict[str, Any]:
        """Everything, as tensors and plain Python values (what SB3's ``get_parameters`` and ``save`` store)."""
        return {
            "sharing": self.sharing,
            "tasks": list(self.task_groups),
            "task_groups": dict(self.task_groups),
            "task_shapes": {task: list(shape) for task, shape in self.task_shapes.items()},
            "alphas": to_torch_state(self.alphas),
            "visits": dict(self.visits),
            "bases": {key: to_torch_state(base.state_dict()) for key, base in self.bases.items()},
            "base_groups": {key: list(base.groups) for key, base in self.bases.items()},
        }

    def load_state_dict(self, state: dict[str, Any], strict: bool = True) -> None:
        """
        Restore :meth:`state_dict` (SB3's ``set_parameters`` calls this).

        :raises ValueError: If the state is not one of this kind of learner, or is inconsistent; nothing changes.
        """
        required = {"sharing", "task_groups", "task_shapes", "alphas", "visits", "bases"}
        missing = required - set(state)
        if missing:
            raise ValueError(f"Not a knowledge state of sb3-xdomain: missing {sorted(missing)}.")
        if strict and state["sharing"] != self.sharing:
            raise ValueError(
                f"The saved knowledge uses knowledge_sharing={state['sharing']!r}, this model "
                f"{self.sharing!r}: load it into a model of the same kind (CrossDomainPGELLA, PGELLA or PG)."
            )
        bases: dict[str, KnowledgeBase] = {}
        for key, base_state in state["bases"].items():
            base = KnowledgeBase(**self.knowledge_base_kwargs, fixed_projection=self.sharing == "per_domain")
            base.load_state_dict(to_numpy_state(base_state), strict=True)
            bases[key] = base
        alphas = {task: np.asarray(value, dtype=np.float64) for task, value in to_numpy_state(state["alphas"]).items()}
        shapes = {task: (int(shape[0]), int(shape[1])) for task, shape in state["task_shapes"].items()}
        if self.sharing != "none":
            alphas = {}  # in the knowledge bases (files of release 0.1 also hold them here)
        elif set(alphas) != set(state["task_groups"]):
            raise ValueError("Inconsistent knowledge state: the tasks of alphas and groups differ.")
        if set(shapes) != set(state["task_groups"]) or set(state["visits"]) != set(state["task_groups"]):
            raise ValueError("Inconsistent knowledge state: the tasks of shapes, visits and groups differ.")
        in_bases = {task for base in bases.values() for task in base.tasks}
        if self.sharing != "none" and in_bases != set(state["task_groups"]):
            raise ValueError("Inconsistent knowledge state: the knowledge bases hold other tasks than the registry.")
        # Commit only once everything has been read.
        self.bases = bases
        self.task_groups = dict(state["task_groups"])
        self.task_shapes = shapes
        self.alphas = alphas
        self.visits = {task: int(n) for task, n in state["visits"].items()}
