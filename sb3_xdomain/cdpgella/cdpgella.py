"""Cross-Domain PG-ELLA (Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015) and its two baselines, PG-ELLA and PG."""

from __future__ import annotations

import copy
import io
import os
import pathlib
import tempfile
import time
import warnings
import zipfile
from collections import deque
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule, safe_mean
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv, VecEnvWrapper

from sb3_xdomain.cdpgella.policies import LinearGaussianPolicy, TaskPolicy, UnknownTaskError
from sb3_xdomain.common.base_learners import ENAC, BaseLearner, Reinforce
from sb3_xdomain.common.callbacks import BasisUpdateCallback, ReencodeCallback, RoundProgressBarCallback
from sb3_xdomain.common.knowledge import LifelongKnowledge
from sb3_xdomain.common.natural_gradient import TrustRegionNAC, sampling_sigma
from sb3_xdomain.common.random_search import ARS
from sb3_xdomain.common.sampling import TrajectorySampler, make_sampler
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, Task

SelfCrossDomainPGELLA = TypeVar("SelfCrossDomainPGELLA", bound="CrossDomainPGELLA")

BASE_LEARNERS: dict[str, type[BaseLearner]] = {
    "enac": ENAC,
    "reinforce": Reinforce,
    "trnac": TrustRegionNAC,
    "ars": ARS,
}
#: Where a task met for the first time starts exploring: θ = 0 (standard PG, the paper) or its group's prior.
NEW_TASK_STARTS = ("zero", "prior")
# Marks a zip written by this package, so that `load` can tell a foreign file apart (bump on format changes).
SAVE_FORMAT_VERSION = 1


def find_task_stream(env: GymEnv | VecEnv | None) -> MultiDomainTaskStream | None:
    """The :class:`MultiDomainTaskStream` inside ``env`` (a stream, a wrapper of one, or a one-env DummyVecEnv)."""
    if env is None:
        return None
    venv: Any = env
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    if isinstance(venv, DummyVecEnv):
        if len(venv.envs) != 1:
            return None
        venv = venv.envs[0]
    if isinstance(venv, VecEnv):
        return None
    unwrapped = getattr(venv, "unwrapped", venv)
    return unwrapped if isinstance(unwrapped, MultiDomainTaskStream) else None


class CrossDomainPGELLA(BaseAlgorithm):
    """
    Cross-Domain Lifelong Policy Gradient (Cross-Domain PG-ELLA).
    Paper: https://www.ijcai.org/Proceedings/15/Papers/476.pdf (Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015)

    Each round, the task stream hands out a task t of group (domain) g; the learner samples ``n_trajectories``
    trajectories with the task's exploration parameters, the base learner (episodic Natural Actor-Critic by
    default) turns them into α_t and Γ_t (paper §5.2), and the callbacks update the shared repository L and the
    group's projection Ψ_g (eq. 6–7, or exact alternating solves) and re-encode s_t with the Lasso. The policy of
    every task is θ_t = Ψ_g L s_t. ``knowledge_sharing="per_domain"`` is PG-ELLA (:class:`PGELLA`) and
    ``"none"`` plain policy gradient (:class:`PG`): the same code with another configuration.

    :param policy: The policy model to use (``"LinearGaussianPolicy"``).
    :param env: The task stream: a :class:`~sb3_xdomain.MultiDomainTaskStream`, an env id registered as one (e.g.
        ``"xdomain/PaperSuite-v0"``), a VecEnv holding one, or a single-task env (wrapped in a one-task stream).
    :param learning_rate: Step size of the base learner (float or schedule): ARS's α (the default learner) or
        eNAC's η in α_t = θ + η F⁻¹∇J.
    :param n_trajectories: Trajectories N sampled per round (paper: 100).
    :param horizon: Trajectory length M (default: each task's ``max_episode_steps``; paper: 50).
    :param sigma: Standard deviation σ of the Gaussian exploration (float or schedule).
    :param n_components: Number k of latent components (columns of L).
    :param latent_dim: Number d of rows of the shared repository L (ignored by PG-ELLA, where d = d_g).
    :param mu1: Weight μ1 of the sparsity penalty ||s_t||_1 (paper: e⁻⁵).
    :param mu2: Weight μ2 of the projections' penalty ||Ψ_g||²_F (paper: e⁻⁵).
    :param mu3: Weight μ3 of the repository's penalty ||L||²_F (paper: e⁻⁵).
    :param update_rule: ``"exact"`` (alternating exact minimisers of eq. 5 in L and Ψ_g) or ``"gradient"``
        (the paper's gradient steps, eq. 6–7).
    :param learning_rate_L: Step size η_L of the gradient rule for L (eq. 6).
    :param learning_rate_psi: Step size η_Ψ of the gradient rule for Ψ_g (eq. 7).
    :param n_gradient_steps: Gradient steps per update with ``update_rule="gradient"``.
    :param damping: Proximal damping of the exact solves (``None`` keeps the knowledge base's default): without it
        the exact minimiser sends every direction the data do not constrain to zero and collapses the basis.
    :param psi_init: How a new group's projection Ψ_g starts (see :class:`~sb3_xdomain.common.knowledge_base.
        KnowledgeBase`); ``None`` keeps the knowledge base's default.
    :param base_learner: ``"enac"`` (episodic Natural Actor-Critic, the paper's), ``"reinforce"``, ``"trnac"``
        (natural gradient with a KL trust region and a learned per-task σ, :class:`~sb3_xdomain.common.
        natural_gradient.TrustRegionNAC`) or ``"ars"`` (augmented random search, :class:`~sb3_xdomain.common.
        random_search.ARS`); see ``docs/base_learners.md``. The default, ARS, moved θ furthest per round of every
        learner measured on held-apart suite seeds (1000–1004), alone and inside the lifelong algorithm.
    :param base_learner_kwargs: Extra constructor arguments of the base learner (e.g. ``dict(max_kl=0.1)`` for
        ``"trnac"``), on top of (and overriding) the ones derived from ``learning_rate``, ``gamma``,
        ``hessian_weighting``, ``hessian_ridge`` and ``normalize_step``.
    :param gamma: Discount factor of the base learner's returns.
    :param hessian_weighting: The trajectory weight w(τ) of Γ_t (docs/design.md §1): ``"fisher"`` (w = 1, the
        default: reward-free, so no domain outweighs another by its cost scale), ``"cost"`` (the authors' code) or
        ``"shifted"``.
    :param hessian_ridge: Ridge added to Γ_t so it is positive definite; ``None`` keeps the base learner's default.
    :param normalize_step: Whether a gradient learner's step (eNAC, REINFORCE) is η·g/||g|| instead of η·g (the
        unnormalised step needs η tuned per domain: with η = 0.1 eNAC diverges on the helicopter and the bicycle,
        whose gradients are orders of magnitude larger). ARS divides its step by the returns' spread already.
    :param rollout_from: Exploration parameters of a revisited task: ``"theta"`` (the transferred θ_t = Ψ_g L s_t,
        the default: transfer acts during training) or ``"alpha"`` (its previous α_t: the base learner runs on, as in
        PG-ELLA).
    :param new_task_start: Where a task met for the first time starts: ``"prior"`` (the default): its group's
        prior Ψ_g L s̄_g, the mean θ_t of the group's tasks learned so far (PG-ELLA: L_g s̄_g; PG: the mean α_t),
        with codes encoded towards s̄_g instead of 0 (``docs/prior.md``; on held-out tasks of held-apart suite seeds
        it beat θ = 0 on every domain), or ``"zero"`` (θ = 0, standard PG and the paper). A task of a new group
        starts from θ = 0 either way. It also decides what an unlearned task of the stream acts with on the padded
        view (``predict``, ``evaluate_policy``).
    :param initial_weights: Start weights Θ (n_a × n_x) of named tasks, used instead of ``new_task_start`` for
        their first round (e.g. pre-trained policies, as the authors' protocol starts every task from θ*).
    :param update_every: Rounds between two updates of L and Ψ_g (the default :class:`BasisUpdateCallback`).
    :param reencode_every: Rounds between two Lasso re-encodings (the default :class:`ReencodeCallback`).
    :param knowledge_sharing: ``"cross_domain"`` (this class), ``"per_domain"`` (PG-ELLA) or ``"none"`` (PG).
    :param policy_kwargs: Additional arguments for the policy (e.g. ``use_bias=True``).
    :param stats_window_size: Window size for the rollout logging (episodes).
    :param tensorboard_log: The log location for tensorboard (if None, no logging).
    :param seed: Seed of the sampling, the knowledge-base initialisation, torch and the env.
    :param verbose: Verbosity level: 0 no output, 1 info, 2 debug.
    :param device: Torch device (the computation is numpy; "cpu" is right).
    :param _init_setup_model: Whether or not to build the model at the creation of the instance.
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"LinearGaussianPolicy": LinearGaussianPolicy}
    default_knowledge_sharing: ClassVar[str] = "cross_domain"
    policy: LinearGaussianPolicy

    def __init__(
        self,
        policy: str | type[LinearGaussianPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 0.3,
        n_trajectories: int = 100,
        horizon: int | None = None,
        sigma: float | Schedule = 1.0,
        n_components: int | None = None,
        latent_dim: int | None = None,
        mu1: float = float(np.exp(-5)),
        mu2: float = float(np.exp(-5)),
        mu3: float = float(np.exp(-5)),
        update_rule: str = "exact",
        learning_rate_L: float | None = None,
        learning_rate_psi: float | None = None,
        n_gradient_steps: int | None = None,
        damping: float | None = None,
        psi_init: str | None = None,
        base_learner: str = "ars",
        base_learner_kwargs: dict[str, Any] | None = None,
        gamma: float | None = None,
        hessian_weighting: str = "fisher",
        hessian_ridge: float | None = None,
        normalize_step: bool = True,
        rollout_from: str = "theta",
        new_task_start: str = "prior",
        initial_weights: dict[str, Any] | None = None,
        update_every: int = 1,
        reencode_every: int = 1,
        knowledge_sharing: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        seed: int | None = None,
        verbose: int = 0,
        device: th.device | str = "cpu",
        _init_setup_model: bool = True,
    ) -> None:
        if isinstance(env, str):
            env = gym.make(env)
        if env is not None and not isinstance(env, VecEnv) and find_task_stream(env) is None:
            # A single task: present it as a one-task stream (this also checks its spaces).
            env = MultiDomainTaskStream([env], seed=seed)
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            seed=seed,
            supported_action_spaces=(spaces.Box,),
            support_multi_env=False,
        )
        if base_learner not in BASE_LEARNERS:
            raise ValueError(f"base_learner must be one of {sorted(BASE_LEARNERS)}, not {base_learner!r}.")
        if rollout_from not in ("alpha", "theta"):
            raise ValueError(f"rollout_from must be 'alpha' or 'theta', not {rollout_from!r}.")
        if new_task_start not in NEW_TASK_STARTS:
            raise ValueError(f"new_task_start must be one of {NEW_TASK_STARTS}, not {new_task_start!r}.")
        if update_rule not in ("exact", "gradient"):
            raise ValueError(f"update_rule must be 'exact' or 'gradient', not {update_rule!r}.")
        if int(n_trajectories) < 2:
            raise ValueError(f"n_trajectories must be at least 2, not {n_trajectories}.")
        self.n_trajectories = int(n_trajectories)
        self.horizon = horizon
        self.sigma = sigma
        self.n_components = n_components
        self.latent_dim = latent_dim
        self.mu1, self.mu2, self.mu3 = mu1, mu2, mu3
        self.update_rule = update_rule
        self.learning_rate_L = learning_rate_L
        self.learning_rate_psi = learning_rate_psi
        self.n_gradient_steps = n_gradient_steps
        self.damping = damping
        self.psi_init = psi_init
        self.base_learner_name = base_learner
        self.base_learner_kwargs = dict(base_learner_kwargs or {})
        self.gamma = gamma
        self.hessian_weighting = hessian_weighting
        self.hessian_ridge = hessian_ridge
        self.normalize_step = normalize_step
        self.rollout_from = rollout_from
        self.new_task_start = new_task_start
        self.initial_weights = {name: np.array(w, dtype=np.float64) for name, w in (initial_weights or {}).items()}
        self.update_every = int(update_every)
        self.reencode_every = int(reencode_every)
        self.knowledge_sharing = knowledge_sharing or self.default_knowledge_sharing
        # Learned or restored state (``load`` overwrites these before calling ``_setup_model``).
        self._rng: np.random.Generator | None = None
        self._task_info: dict[str, dict[str, Any]] = {}
        self._pending_basis_groups: list[str] = []
        self._pending_reencode: list[str] = []
        self._stream_state: dict[str, Any] | None = None
        self._last_round: dict[str, Any] = {}
        self._quiet_rounds = False
        self._save_format_version = SAVE_FORMAT_VERSION
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ setup
    def _knowledge_base_kwargs(self) -> dict[str, Any]:
        kwargs = {
            "n_components": self.n_components,
            "latent_dim": self.latent_dim,
            "mu1": self.mu1,
            "mu2": self.mu2,
            "mu3": self.mu3,
            "update_rule": self.update_rule,
            "learning_rate_L": self.learning_rate_L,
            "learning_rate_psi": self.learning_rate_psi,
            "n_gradient_steps": self.n_gradient_steps,
            "damping": self.damping,
            "psi_init": self.psi_init,
            # A prior start goes with a prior-centred encoding: the first α_t is one step from the prior, and
            # the Lasso should describe it as the group's typical task plus deviations (docs/prior.md).
            "code_prior": "group_mean" if self.new_task_start == "prior" else None,
        }
        return {key: value for key, value in kwargs.items() if value is not None}

    def _base_learner_kwargs(self) -> dict[str, Any]:
        kwargs = {
            "learning_rate": float(self.lr_schedule(1.0)),
            "gamma": self.gamma,
            "hessian_weighting": self.hessian_weighting,
            "hessian_ridge": self.hessian_ridge,
            "normalize_step": self.normalize_step,
        }
        kwargs = {key: value for key, value in kwargs.items() if value is not None}
        # Models saved before base_learner_kwargs existed do not have the attribute.
        return {**kwargs, **getattr(self, "base_learner_kwargs", {})}

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.sigma_schedule = FloatSchedule(self.sigma)
        self.set_random_seed(self.seed)
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        self.base_learner = BASE_LEARNERS[self.base_learner_name](**self._base_learner_kwargs())
        if not hasattr(self, "knowledge"):
            self.knowledge = LifelongKnowledge(self.knowledge_sharing, self._knowledge_base_kwargs(), seed=self.seed)
        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, sigma=self.sigma, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        if not isinstance(self.policy, LinearGaussianPolicy):
            raise TypeError(f"{type(self).__name__} needs a LinearGaussianPolicy, not {type(self.policy).__name__}.")
        self.policy.bind(self._resolve_task_policy)
        self._samplers: dict[str, TrajectorySampler] = {}
        self.task_stream = find_task_stream(self.env)
        if self.env is not None and self.task_stream is None:
            raise TypeError(
                f"{type(self).__name__} learns from a MultiDomainTaskStream (or a single task), but got {self.env}. "
                "Pass the stream itself, a registered stream id such as 'xdomain/PaperSuite-v0', or a one-env "
                "DummyVecEnv holding one."
            )
        if self.task_stream is not None and self._stream_state is not None:
            self._restore_stream_state()

    def _restore_stream_state(self) -> None:
        assert self.task_stream is not None and self._stream_state is not None
        try:
            self.task_stream.set_state(self._stream_state)
        except ValueError as error:
            warnings.warn(f"The stream's saved position was not restored: {error}", stacklevel=3)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "task_stream", "_samplers", "base_learner", "sigma_schedule",
                "_quiet_rounds"]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        # The knowledge (L, every Ψ_g, s_t, α_t, Γ_t, the statistics) is stored as state dicts of tensors, so that
        # get_parameters/set_parameters carry it and `torch.load(weights_only=True)` can read it back.
        return ["policy", "knowledge"], []

    # ------------------------------------------------------------------ tasks
    @property
    def n_rounds(self) -> int:
        """Rounds of lifelong learning done so far."""
        return self._n_updates

    @property
    def tasks(self) -> list[str]:
        """The tasks learned so far, in the order they were first met."""
        return self.knowledge.tasks

    def task_group(self, task: str) -> str:
        return self._task_info[task]["group"]

    def _task_name(self, key: int | str) -> str:
        """Resolve a task index (of the stream) or name to a learned task's name."""
        if isinstance(key, str):
            if key in self._task_info:
                return key
        elif isinstance(key, (int, np.integer)) and not isinstance(key, bool):
            for name, info in self._task_info.items():
                if info["index"] == int(key):
                    return name
        else:
            raise TypeError(f"task must be a task index (int) or name (str), not {type(key).__name__}.")
        known = ", ".join(f"{info['index']}: {name}" for name, info in list(self._task_info.items())[:20])
        if self.task_stream is not None and self._in_stream(key):
            raise UnknownTaskError(
                f"Task {key!r} is in the stream but has not been learned yet (learned: {known or 'none'}). Call "
                "learn() until the stream has handed it out, or ask about a learned task."
            )
        raise UnknownTaskError(
            f"Unknown task {key!r}: this model has learned {len(self._task_info)} tasks ({known or 'none'}). "
            "Pass one of their indices or names."
        )

    def _is_learned(self, key: int | str) -> bool:
        if isinstance(key, str):
            return key in self._task_info
        return any(info["index"] == int(key) for info in self._task_info.values())

    def _in_stream(self, key: int | str) -> bool:
        try:
            self.task_stream.task(key)  # type: ignore[union-attr]
        except KeyError:
            return False
        return True

    def _resolve_task_policy(self, key: int | str, start_unlearned: bool = False) -> TaskPolicy:
        if start_unlearned and self.task_stream is not None and self._in_stream(key):
            task = self.task_stream.task(key)
            if task.name not in self._task_info:
                # A task of the stream not met yet acts with the policy it would start from (θ = 0, or its group's
                # prior): SB3's evaluate_policy, EvalCallback and rl-zoo3's enjoy play every task of the stream.
                return TaskPolicy(
                    name=task.name,
                    index=task.index,
                    weights=self.start_weights(task),
                    observation_dim=task.observation_dim,
                    action_low=np.asarray(task.action_space.low, dtype=np.float64),
                    action_high=np.asarray(task.action_space.high, dtype=np.float64),
                )
        if start_unlearned and self.task_stream is None and not self._is_learned(key):
            # Without a stream (e.g. rl-zoo3's enjoy loads the model without its env) the task's own spaces are
            # unknown: act with the zero policy on the padded view, as a task that was never learned starts.
            n_actions, n_features = self.action_space.shape[0], self.observation_space.shape[0] - 1  # type: ignore[index]
            return TaskPolicy(
                name=str(key),
                index=int(key) if not isinstance(key, str) else -1,
                weights=np.zeros((n_actions, n_features + int(self.policy.use_bias))),
                observation_dim=n_features,
                action_low=np.asarray(self.action_space.low, dtype=np.float64),  # type: ignore[union-attr]
                action_high=np.asarray(self.action_space.high, dtype=np.float64),  # type: ignore[union-attr]
            )
        name = self._task_name(key)
        info = self._task_info[name]
        return TaskPolicy(
            name=name,
            index=info["index"],
            weights=self.knowledge.theta(name),
            observation_dim=info["observation_dim"],
            action_low=info["action_low"],
            action_high=info["action_high"],
        )

    def transferred_weights(self, task: int | str) -> np.ndarray:
        """θ_t as a matrix Θ_t (n_a × n_x): Ψ_g L s_t (PG-ELLA: L_g s_t; PG: α_t)."""
        return self.knowledge.theta(self._task_name(task))

    def _register_task(self, task: Task) -> None:
        info = self._task_info.get(task.name)
        if info is not None:
            if info["group"] != task.group or info["observation_dim"] != task.observation_dim:
                raise ValueError(
                    f"Task {task.name!r} was learned in group {info['group']!r} with {info['observation_dim']} "
                    f"state features; the stream now gives it in group {task.group!r} with {task.observation_dim}. "
                    "Give a changed task a new name."
                )
            info["index"] = task.index
            return
        self._task_info[task.name] = {
            "index": task.index,
            "group": task.group,
            "observation_dim": task.observation_dim,
            "action_dim": task.action_dim,
            "action_low": np.asarray(task.action_space.low, dtype=np.float64).copy(),
            "action_high": np.asarray(task.action_space.high, dtype=np.float64).copy(),
        }

    def _sampler(self, task: Task) -> TrajectorySampler:
        if task.name not in self._samplers:
            self._samplers[task.name] = make_sampler(task.env, self.horizon, self.policy.use_bias, task.name)
        return self._samplers[task.name]

    def _policy_shape(self, task: Task) -> tuple[int, int]:
        return task.action_dim, task.observation_dim + int(self.policy.use_bias)

    def start_weights(self, task: Task) -> np.ndarray:
        """
        The weights a task not learned yet starts from: its ``initial_weights`` if given; else, with
        ``new_task_start="prior"`` and once its group has a task, the group's prior (the mean θ_t of the group's
        tasks, through the basis); else zeros (the default initial policy of standard PG).
        """
        shape = self._policy_shape(task)
        given = self.initial_weights.get(task.name)
        if given is not None:
            if given.shape != shape:
                raise ValueError(
                    f"initial_weights[{task.name!r}] has shape {given.shape}; the task's policy has shape {shape} "
                    "(n_actions, n_features)."
                )
            return given.copy()
        if self.new_task_start == "prior":
            prior = self.knowledge.prior_theta(task.group)
            if prior is not None and prior.shape == shape:
                return prior
        return np.zeros(shape)

    def exploration_weights(self, task: Task) -> np.ndarray:
        """
        The weights the round's trajectories are sampled with: :meth:`start_weights` for a new task, then the
        task's previous α_t (``rollout_from="alpha"``) or its transferred θ_t.
        """
        if not self.knowledge.has_task(task.name):
            return self.start_weights(task)
        if self.rollout_from == "theta":
            return self.knowledge.theta(task.name)
        return self.knowledge.alpha(task.name)

    # ------------------------------------------------------------------ the lifelong round
    def collect_round(self, task: Task) -> dict[str, Any]:
        """
        One round on ``task``: sample N trajectories, run the base learner, and record α_t, Γ_t in the knowledge.
        Nothing is changed if the task's data or the base learner's result contain NaN or inf.
        """
        assert self._rng is not None
        progress = self._current_progress_remaining
        sigma = float(self.sigma_schedule(progress))
        self.policy.current_sigma = sigma
        shape = self._policy_shape(task)
        weights = self.exploration_weights(task)
        # A learner that learns σ (TrustRegionNAC) left the task's own σ in its info; a new task starts from `sigma`.
        task_sigma = self._task_info.get(task.name, {}).get("sigma")
        sample_sigma = sigma if task_sigma is None else sampling_sigma(task_sigma)
        self.base_learner.sigma_reference = sigma
        # The learner chooses its rollouts (ARS: perturbed deterministic policies); Γ_t uses `sample_sigma`.
        trajectories = self.base_learner.sample(self._sampler(task), weights, sample_sigma, self.n_trajectories,
                                                self._rng)
        self.base_learner.learning_rate = float(self.lr_schedule(progress))
        result = self.base_learner.step(weights, sample_sigma, trajectories)
        self._register_task(task)
        if result.sigma is not None:
            self._task_info[task.name]["sigma"] = [float(value) for value in result.sigma]
        new_task = not self.knowledge.has_task(task.name)
        self.knowledge.observe(task.name, task.group, shape, result)
        if task.group not in self._pending_basis_groups:
            self._pending_basis_groups.append(task.group)
        if task.name not in self._pending_reencode:
            self._pending_reencode.append(task.name)
        returns = trajectories.returns
        if trajectories.mask is None:
            lengths = np.full(len(returns), trajectories.rewards.shape[1])
        else:
            lengths = trajectories.mask.sum(axis=1)
        self.ep_info_buffer.extend({"r": float(r), "l": int(n)} for r, n in zip(returns, lengths, strict=True))  # type: ignore[union-attr]
        n_steps = int(lengths.sum())
        self.num_timesteps += n_steps
        return {"task": task.name, "group": task.group, "mean_return": float(np.mean(returns)), "new_task": new_task,
                "n_steps": n_steps, "gradient_norm": float(np.linalg.norm(result.gradient))}

    def update_knowledge_basis(self) -> dict[str, float]:
        """
        Update L and Ψ_g for every group met since the last update (eq. 6–7 or the exact solves) and log the
        diagnostics (``train/objective``, ``train/delta_L``, ``train/delta_psi``, ``train/n_nonzero_codes``).
        """
        diagnostics = {"delta_L": 0.0, "delta_psi": 0.0}
        for group in self._pending_basis_groups:
            step = self.knowledge.update_basis(group)
            diagnostics["delta_L"] += step.get("delta_L", 0.0)
            diagnostics["delta_psi"] += step.get("delta_psi", 0.0)
        self._pending_basis_groups = []
        if not self.knowledge.bases:  # PG: no knowledge base, nothing to report
            return {}
        diagnostics.update(self.knowledge.diagnostics())
        for key, value in diagnostics.items():
            self._record(f"train/{key}", value)
        return diagnostics

    def reencode_pending_tasks(self) -> int:
        """Revive unused columns of L, then re-encode s_t (Lasso) of every task met since the last re-encoding."""
        revived = 0
        for group in dict.fromkeys(self._task_info[name]["group"] for name in self._pending_reencode):
            revived += self.knowledge.revive_dead_columns(group)
        for name in self._pending_reencode:
            self.knowledge.reencode(name)
        self._record("train/revived_columns", revived)
        count = len(self._pending_reencode)
        self._pending_reencode = []
        return count

    def _record(self, key: str, value: float) -> None:
        # The knowledge-base diagnostics are logged from within learn(); adapt() runs the same code quietly, also
        # on a model that never learned (and so has no logger).
        if not self._quiet_rounds and getattr(self, "_logger", None) is not None:
            self.logger.record(key, value)

    # ------------------------------------------------------------------ what-if rounds
    _SNAPSHOT_ATTRIBUTES = ("knowledge", "_task_info", "_pending_basis_groups", "_pending_reencode",
                            "ep_info_buffer", "num_timesteps", "_rng", "n_trajectories", "_last_round")

    def adapt(
        self, task: Task, n_trajectories: int | None = None, rng: np.random.Generator | int | None = None
    ) -> np.ndarray:
        """
        The policy Θ_t (n_a × n_x) the model would act with on ``task`` after one more lifelong round on it, of
        ``n_trajectories`` trajectories: sampling from the task's exploration weights, the base-learner step,
        the L/Ψ update and the re-encoding — the code of :meth:`learn` — without changing the model. A task need
        not be in the model's stream (a held-out task of a known domain, say).

        :param task: The task (a :class:`~sb3_xdomain.common.task_stream.Task` of any stream).
        :param n_trajectories: Trajectories of the round (default: the model's); 0: no round, the policy the model
            acts with now (θ_t of a learned task, :meth:`start_weights` of a new one).
        :param rng: Generator or seed of the round's start states and noise (default: a fresh one seeded 0).
        :return: Θ_t after the round.
        """
        n = self.n_trajectories if n_trajectories is None else n_trajectories
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0 or n == 1:
            raise ValueError(f"n_trajectories must be 0 or an integer >= 2, not {n_trajectories!r}.")
        if n == 0:
            if self.knowledge.has_task(task.name):
                return self.knowledge.theta(task.name).copy()
            return self.start_weights(task)
        saved = {name: copy.deepcopy(getattr(self, name)) for name in self._SNAPSHOT_ATTRIBUTES}
        saved_sigma = self.policy.current_sigma
        try:
            self._quiet_rounds = True
            self._rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng or 0)
            self.n_trajectories = int(n)
            if self.ep_info_buffer is None:
                self.ep_info_buffer = deque(maxlen=self._stats_window_size)
            self.collect_round(task)
            self.update_knowledge_basis()
            self.reencode_pending_tasks()
            return self.knowledge.theta(task.name).copy()
        finally:
            for name, value in saved.items():
                setattr(self, name, value)
            self.policy.current_sigma = saved_sigma
            if task.name not in self._task_info:
                self._samplers.pop(task.name, None)  # a task met only here keeps no sampler
            self._quiet_rounds = False

    # ------------------------------------------------------------------ learn
    def _init_callback(self, callback: MaybeCallback, progress_bar: bool = False) -> BaseCallback:
        # The knowledge-base update and the re-encoding are callbacks (schedulable, replaceable); add the default
        # ones unless the user passed their own, and put them first so user callbacks see the updated knowledge.
        user: list[BaseCallback] = []
        if callback is not None:
            items = callback if isinstance(callback, list) else [callback]
            user = [item if isinstance(item, BaseCallback) else ConvertCallback(item) for item in items]

        def flatten(callbacks: Iterable[BaseCallback]) -> list[BaseCallback]:
            out: list[BaseCallback] = []
            for item in callbacks:
                out.extend(flatten(item.callbacks) if isinstance(item, CallbackList) else [item])
            return out

        present = flatten(user)
        defaults: list[BaseCallback] = []
        if not any(isinstance(item, BasisUpdateCallback) for item in present):
            defaults.append(BasisUpdateCallback(every=self.update_every))
        if not any(isinstance(item, ReencodeCallback) for item in present):
            defaults.append(ReencodeCallback(every=self.reencode_every))
        callbacks = defaults + user
        if progress_bar:
            callbacks.append(RoundProgressBarCallback())
        combined = CallbackList(callbacks)
        combined.init_callback(self)
        return combined

    def learn(
        self: SelfCrossDomainPGELLA,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfCrossDomainPGELLA:
        """
        Run lifelong rounds until ``total_timesteps`` environment steps have been taken (a round is
        ``n_trajectories`` × horizon steps; callbacks' ``on_step`` is called once per round).

        :param total_timesteps: The total number of environment steps to learn from.
        :param callback: Callback(s) called every round (after the knowledge-base callbacks).
        :param log_interval: Rounds between two logger dumps.
        :param tb_log_name: The name of the run for TensorBoard logging (default: the class name).
        :param reset_num_timesteps: Whether to reset the current timestep number (used in logging).
        :param progress_bar: Display a progress bar using tqdm and rich.
        :return: The trained model.
        """
        if self.task_stream is None:
            raise RuntimeError("This model has no task stream: pass one with set_env() (or at load) before learn().")
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name or type(self).__name__, progress_bar
        )
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
            callback.on_rollout_start()
            task = self.task_stream.next_task()
            self._last_round = self.collect_round(task)
            self._n_updates += 1
            callback.update_locals(locals())
            keep_going = callback.on_step()
            callback.on_rollout_end()
            self._record_round(self._last_round)
            if log_interval is not None and self._n_updates % log_interval == 0:
                self.dump_logs()
            if not keep_going:
                break
        callback.on_training_end()
        return self

    def _record_round(self, info: dict[str, Any]) -> None:
        self.logger.record("rollout/round_return", info["mean_return"])
        self.logger.record(f"rollout/return/{info['task']}", info["mean_return"], exclude="stdout")
        self.logger.record(f"rollout/group_return/{info['group']}", info["mean_return"], exclude="stdout")
        self.logger.record("rollout/n_tasks_seen", len(self._task_info))
        self.logger.record("rollout/n_groups_seen", len(self.knowledge.groups))
        self.logger.record("train/gradient_norm", info["gradient_norm"])
        self.logger.record("train/sigma", self.policy.current_sigma)
        self.logger.record("train/learning_rate", self.base_learner.learning_rate)

    def dump_logs(self) -> None:
        time_elapsed = max((time.time_ns() - self.start_time) / 1e9, 1e-9)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / time_elapsed)
        if self.ep_info_buffer:
            self.logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer]))
            self.logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer]))
        self.logger.record("time/rounds", self._n_updates)
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(time_elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        self.logger.dump(step=self.num_timesteps)

    # ------------------------------------------------------------------ evaluation
    def evaluate_tasks(
        self,
        tasks: Iterable[int | str] | None = None,
        n_trajectories: int = 20,
        deterministic: bool = True,
        rng: np.random.Generator | None = None,
    ) -> dict[str, float]:
        """
        Mean return of the transferred policy θ_t on each task (default: every task learned so far).

        :param tasks: Task indices or names.
        :param n_trajectories: Trajectories per task.
        :param deterministic: Roll out the mean action (σ = 0) rather than the exploration policy.
        :param rng: Generator for start states and noise (default: a fresh one seeded 0; never the training one).
        :return: Task name → mean return.
        """
        if self.task_stream is None:
            raise RuntimeError("Evaluating needs the task stream: pass one with set_env().")
        rng = rng if rng is not None else np.random.default_rng(0)
        names = list(self._task_info) if tasks is None else [self._task_name(task) for task in tasks]
        sigma = 0.0 if deterministic else self.policy.current_sigma
        returns = {}
        for name in names:
            task = self.task_stream.task(name)
            batch = self._sampler(task).sample(self.knowledge.theta(name), sigma, n_trajectories, rng)
            returns[name] = float(np.mean(batch.returns))
        return returns

    def predict(  # type: ignore[override]
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        task: int | str | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        The action of the transferred policy θ_t for an observation.

        :param observation: A task's own observation with ``task``; otherwise the stream's padded observation
            (its last entry names the task), as SB3's evaluation helpers and rl-zoo3 pass it. On the padded
            observation, a task of the stream that has not been learned yet acts with its initial policy (θ = 0).
        :param state: Unused.
        :param episode_start: Unused.
        :param deterministic: Return the mean action Θ_t x rather than a sample.
        :param task: The task's index in the stream or its name.
        :return: The action(s) and ``None``.
        :raises UnknownTaskError: For a task that has not been learned.
        :raises ValueError: For an observation of the wrong shape for the task, or with NaN.
        """
        return self.policy.predict(observation, state, episode_start, deterministic, task=task)

    # ------------------------------------------------------------------ environments and persistence
    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """
        Hand the model another task stream. Unlike other SB3 algorithms, the new stream may hold other tasks and
        domains (its padded spaces may differ): knowledge is kept per task name, and tasks already learned must
        keep their group and spaces.
        """
        stream = find_task_stream(env)
        if stream is None and not isinstance(env, VecEnv):
            env, stream = MultiDomainTaskStream([env], seed=self.seed), None
            stream = env
        if stream is None:
            raise TypeError(
                "set_env needs a MultiDomainTaskStream, a single-task env, or a one-env DummyVecEnv of one."
            )
        for task in stream.tasks:
            info = self._task_info.get(task.name)
            if info is not None and (info["group"] != task.group or info["observation_dim"] != task.observation_dim):
                raise ValueError(
                    f"The new stream's task {task.name!r} (group {task.group!r}, {task.observation_dim} states) "
                    f"differs from the learned task of that name (group {info['group']!r}, "
                    f"{info['observation_dim']} states). Rename one of them."
                )
        wrapped = self._wrap_env(env, self.verbose)
        if wrapped.observation_space != self.observation_space or wrapped.action_space != self.action_space:
            self.observation_space, self.action_space = wrapped.observation_space, wrapped.action_space
            self.policy = self.policy_class(  # type: ignore[assignment]
                self.observation_space, self.action_space, self.lr_schedule, sigma=self.sigma, **self.policy_kwargs
            ).to(self.device)
            self.policy.bind(self._resolve_task_policy)
        super().set_env(wrapped, force_reset=force_reset)
        self.task_stream = stream
        self._samplers = {}

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """
        Save everything (L, every Ψ_g, s_t, α_t, Γ_t, the statistics, the stream's position, the random state).
        The file is written next to its destination and moved into place only once complete, so a save that fails
        half-way leaves a previous file whole.
        """
        self._stream_state = None if self.task_stream is None else self.task_stream.get_state()
        if isinstance(path, io.BufferedIOBase):
            super().save(path, exclude=exclude, include=include)
            return
        destination = pathlib.Path(path)
        if destination.suffix == "":
            destination = destination.with_name(destination.name + ".zip")
        destination.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=f".{destination.name}.", suffix=".tmp", dir=destination.parent)
        os.close(handle)
        try:
            with open(temporary, "wb") as stream:
                super().save(stream, exclude=exclude, include=include)  # type: ignore[arg-type]
            os.replace(temporary, destination)
        finally:
            if os.path.exists(temporary):
                os.remove(temporary)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfCrossDomainPGELLA],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfCrossDomainPGELLA:
        """
        Load a model saved by :meth:`save`. Given the same stream, the model continues where it stopped (the
        stream's position and every random state are restored).

        :raises ValueError: If the file is missing, corrupt, or not a model of this package.
        """
        try:
            data, _, _ = load_from_zip_file(path, device="cpu", custom_objects=custom_objects, load_data=True)
        except (ValueError, zipfile.BadZipFile, KeyError, EOFError, RuntimeError, OSError) as error:
            raise ValueError(
                f"Cannot read {path!r} as a saved {cls.__name__} model: {error}. Pass the .zip written by "
                f"{cls.__name__}.save()."
            ) from error
        if not data or data.get("_save_format_version") is None or "knowledge_sharing" not in data:
            policy_class = None if not data else data.get("policy_class")
            raise ValueError(
                f"{path!r} is not a model saved by sb3-xdomain (its policy is {policy_class!r}): load it with the "
                "class that saved it (e.g. stable_baselines3.PPO.load)."
            )
        expected = cls.default_knowledge_sharing
        if data["knowledge_sharing"] != expected and cls is not CrossDomainPGELLA:
            raise ValueError(
                f"{path!r} holds a model with knowledge_sharing={data['knowledge_sharing']!r}; {cls.__name__} "
                f"expects {expected!r}. Load it with CrossDomainPGELLA.load (or the class that saved it)."
            )
        if isinstance(path, io.BufferedIOBase):
            path.seek(0)
        model = super().load(path, env=env, device=device, custom_objects=custom_objects,
                             print_system_info=print_system_info, force_reset=force_reset, **kwargs)
        return model


class PGELLA(CrossDomainPGELLA):
    """
    PG-ELLA (Bou Ammar, Eaton, Ruvolo, Taylor, ICML 2014): the single-domain special case, with one knowledge base
    L_g per group and Ψ = I (θ_t = L_g s_t). The same code as :class:`CrossDomainPGELLA`, configured with
    ``knowledge_sharing="per_domain"``; see it for the parameters.
    """

    default_knowledge_sharing: ClassVar[str] = "per_domain"

    def __init__(self, policy: str | type[LinearGaussianPolicy], env: GymEnv | str | None, **kwargs: Any) -> None:
        kwargs.setdefault("knowledge_sharing", "per_domain")
        if kwargs["knowledge_sharing"] != "per_domain":
            raise ValueError("PGELLA always uses knowledge_sharing='per_domain'; use CrossDomainPGELLA otherwise.")
        super().__init__(policy, env, **kwargs)


class PG(CrossDomainPGELLA):
    """
    Standard policy gradient: an independent base learner (episodic Natural Actor-Critic by default) per task,
    θ_t = α_t, no knowledge shared. The same code as :class:`CrossDomainPGELLA`, configured with
    ``knowledge_sharing="none"``; see it for the parameters.
    """

    default_knowledge_sharing: ClassVar[str] = "none"

    def __init__(self, policy: str | type[LinearGaussianPolicy], env: GymEnv | str | None, **kwargs: Any) -> None:
        kwargs.setdefault("knowledge_sharing", "none")
        if kwargs["knowledge_sharing"] != "none":
            raise ValueError("PG always uses knowledge_sharing='none'; use CrossDomainPGELLA otherwise.")
        super().__init__(policy, env, **kwargs)
