"""Cross-Domain PG-ELLA (Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015) and its two baselines, PG-ELLA and PG."""

from __future__ import annotations

import contextlib
import copy
import warnings
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import FloatSchedule

from sb3_xdomain.cdpgella.environments import resolve_task_stream
from sb3_xdomain.cdpgella.hyperparameters import (
    DEFAULT_BASE_LEARNER_KWARGS,
    check_seed_and_verbose,
    check_settings,
    refuse_flat_settings,
    settings_dict,
)
from sb3_xdomain.cdpgella.novel_domains import NovelDomainStart
from sb3_xdomain.cdpgella.persistence.model import SAVE_FORMAT_VERSION, ModelPersistence
from sb3_xdomain.cdpgella.policies import LinearGaussianPolicy
from sb3_xdomain.cdpgella.rollback import RoundRollback
from sb3_xdomain.cdpgella.round_logs import RoundLogs
from sb3_xdomain.cdpgella.sb3_interface import SB3Interface
from sb3_xdomain.cdpgella.starts import TaskStarts
from sb3_xdomain.cdpgella.task_records import TaskRecords, bind_to_stream, check_same_task
from sb3_xdomain.common.sampling import TrajectorySampler
from sb3_xdomain.common.task_stream import Task
from sb3_xdomain.common.trajectories import Trajectories
from sb3_xdomain.knowledge import LifelongKnowledge
from sb3_xdomain.learners import (
    BASE_LEARNERS,
    RandomSearchLearner,
    accumulate_squares,
    make_base_learner,
    root_mean_squares,
    sampling_sigma,
)

SelfCrossDomainPGELLA = TypeVar("SelfCrossDomainPGELLA", bound="CrossDomainPGELLA")


@dataclass
class RoundSample:
    """The rollouts of a round: the weights and σ they were drawn around, and the trajectories."""

    weights: np.ndarray
    sigma: float | np.ndarray
    trajectories: Trajectories



class CrossDomainPGELLA(RoundRollback, TaskRecords, TaskStarts, RoundLogs, ModelPersistence, SB3Interface,
                        BaseAlgorithm):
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
        ``"xdomain/PaperSuite-v0"``) or a one-env DummyVecEnv holding one (the model's spaces are then the stream's
        padded view); or a single task's env, bare, as an id or in a one-env DummyVecEnv (learned as a one-task
        stream; the model's spaces are the env's own, as with PPO). VecEnvs of several envs and VecNormalize are
        refused (:mod:`sb3_xdomain.cdpgella.environments`).
    :param learning_rate: Step size of the base learner (float or schedule): ARS's α (the default learner) or
        eNAC's η in α_t = θ + η F⁻¹∇J.
    :param n_trajectories: Trajectories N sampled per round (paper: 100). ARS draws them in pairs (θ ± νδ_k): an
        odd N makes ⌊N/2⌋ directions and 2⌊N/2⌋ trajectories a round, with a warning (here and in :meth:`adapt`).
        As with SB3's on-policy algorithms, ``learn`` counts the steps the rounds take and runs whole rounds, so a
        budget that is not a whole number of rounds (of 2⌊N/2⌋ trajectories with ARS) is rounded up, with a warning
        that says how many rounds and steps it makes.
    :param horizon: Trajectory length M (default: each task's ``max_episode_steps``; paper: 50).
    :param sigma: Standard deviation σ of the Gaussian exploration (float or schedule).
    :param base_learner: ``"enac"`` (episodic Natural Actor-Critic, the paper's), ``"reinforce"``, ``"trnac"``
        (natural gradient with a KL trust region and a learned per-task σ, :class:`~sb3_xdomain.common.
        natural_gradient.TrustRegionNAC`), ``"ars"`` (augmented random search, :class:`~sb3_xdomain.common.
        random_search.ARS`) or ``"model"`` (the certainty-equivalent gain of a linear model fitted to the round,
        :class:`~sb3_xdomain.learners.model_based.ModelBasedLearner`); see ``docs/base_learners.md``. The
        default, ARS, moved θ furthest per round of every learner measured on held-apart suite seeds (1000–1004),
        alone and inside the lifelong algorithm (the model-based learner came later, measured in that file).
    :param base_learner_kwargs: Constructor arguments of the base learner (e.g. ``dict(noise=0.2)`` for ARS,
        ``dict(max_kl=0.1)`` for ``"trnac"``, ``gamma``, ``hessian_weighting`` — the trajectory weight w(τ) of Γ_t,
        docs/design.md §1 — or ``hessian_ridge``), over :data:`~sb3_xdomain.cdpgella.hyperparameters.
        DEFAULT_BASE_LEARNER_KWARGS` (``hessian_weighting="fisher"``, ``normalize_step=True``).
    :param knowledge_base_kwargs: Constructor arguments of the knowledge base(s)
        (:class:`~sb3_xdomain.knowledge.KnowledgeBase`): ``n_components`` (k), ``latent_dim`` (d; ignored by
        PG-ELLA), ``mu1``, ``mu2``, ``mu3`` (paper: e⁻⁵), ``update_rule`` (``"exact"`` damped solves or the paper's
        ``"gradient"`` eq. 6–7), ``damping``, ``psi_init``, ``learning_rate_L``, ``learning_rate_psi``,
        ``n_gradient_steps``, ``lasso_max_iter``, ``lasso_tol``, ``auto_revive``, ``descriptor_mode``,
        ``descriptor_weight``. A setting given flat (``mu1=…`` as a constructor argument, as release 0.1 took it) is
        refused with a ``TypeError`` that names the dict it belongs in.
    :param rollout_from: Exploration parameters of a revisited task: ``"theta"`` (the transferred θ_t = Ψ_g L s_t,
        the default: transfer acts during training) or ``"alpha"`` (its previous α_t: the base learner runs on, as in
        PG-ELLA).
    :param new_task_start: Where a task met for the first time starts: ``"prior"`` (the default): its group's
        prior Ψ_g L s̄_g, the mean θ_t of the group's tasks learned so far (PG-ELLA: L_g s̄_g; PG: the mean α_t),
        with codes encoded towards s̄_g instead of 0 (``docs/prior.md``; on held-out tasks of held-apart suite seeds
        it beat θ = 0 on every domain), ``"cautious"``: with a base learner that returns cautious gains (the model-based
        one: its model's LQR gain under a raised action cost, wider stability margins than α_t), the mean of the
        group's cautious gains where, scored by each learned task's own model on the starts the group's other tasks
        would have given it, they serve the group better than the mean α_t, and the prior otherwise (and whenever a
        descriptor gives the start; ``docs/prior.md``, "A cautious start"), ``"model"``: before its first round, the
        LQR gain of the task's own linear model fitted to reward-free random-policy trajectories of it, under its
        group's quadratic cost fitted to random-policy trajectories of up to three of the group's learned tasks (the
        sizes of ``novel_domain_kwargs``; the steps count in ``num_timesteps``; the prior if there is no model or
        gain; ``docs/prior.md``, "A start from the task's own model"), or ``"zero"`` (θ = 0, standard PG and the
        paper). A task of a new group starts from θ = 0 either way. It also decides what an unlearned task of the
        stream acts with on the padded view (``predict``, ``evaluate_policy``).
    :param novel_domain_start: Where the first task of a group with no task yet starts: ``"paper"`` (the default:
        θ = 0, and Ψ_g fitted to its first α_t, the paper's §5) or ``"aligned"``: reward-free random-policy
        trajectories of it and of every known group are aligned (a linear map between their states,
        :mod:`sb3_xdomain.knowledge.alignment`), and the best-aligned group's Ψ, mapped into the new task's
        spaces, is the new group's first Ψ_g. The first task starts from the LQR gain of its own reward-free
        model under the source's cost read through the map (``transfer="cost"``, the default) or from the source's
        prior mapped (``transfer="policy"``); no source if no alignment is good enough (``docs/alignment.md``). The
        trajectories' steps count in ``num_timesteps``.
    :param novel_domain_kwargs: Settings of ``"aligned"`` over :data:`~sb3_xdomain.cdpgella.hyperparameters.
        DEFAULT_NOVEL_DOMAIN_KWARGS`: ``n_trajectories``, ``horizon`` and ``action_noise`` (a share of the action
        bound) of the random-policy trajectories per task, ``max_error`` (the largest alignment error that picks a
        source; ``None``: 1 with the cost, 0.01 with the policy), ``tie_factor`` (sources within it of the best error
        tie; the one with fewest states wins), ``ridge``, ``transfer`` (``"cost"`` or ``"policy"``) and
        ``cost_prior`` (the share of an even cost in the task's own units added to the source's, 0.1).
    :param start_check: ``None`` (the default) or a margin m ≥ 0: before a new task's first round from a non-zero
        start, the start's mean action and the zero action are played from the same 10 start states, and the task
        starts from zero instead if the start's return is below the zero policy's by more than m · |R0|
        (:mod:`sb3_xdomain.cdpgella.start_check`; those steps count in ``num_timesteps``).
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
    #: ``loss_checks`` of the knowledge base unless ``knowledge_base_kwargs`` sets it: each new code is checked
    #: against the base learner's own loss (the model-based learner's; docs/prior.md, "Γ_t is local").
    default_loss_checks: ClassVar[int] = 3
    policy: LinearGaussianPolicy

    def __init__(
        self,
        policy: str | type[LinearGaussianPolicy],
        env: GymEnv | str | None,
        learning_rate: float | Schedule = 0.3,
        n_trajectories: int = 100,
        horizon: int | None = None,
        sigma: float | Schedule = 1.0,
        base_learner: str = "ars",
        base_learner_kwargs: dict[str, Any] | None = None,
        knowledge_base_kwargs: dict[str, Any] | None = None,
        rollout_from: str = "theta",
        new_task_start: str = "prior",
        novel_domain_start: str = "paper",
        novel_domain_kwargs: dict[str, Any] | None = None,
        start_check: float | None = None,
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
        **flat_settings: Any,
    ) -> None:
        if self.default_knowledge_sharing != "cross_domain" and knowledge_sharing not in (
            None, self.default_knowledge_sharing
        ):  # PGELLA and PG are configurations of this class
            raise ValueError(
                f"{type(self).__name__} always uses knowledge_sharing={self.default_knowledge_sharing!r}, not "
                f"{knowledge_sharing!r}; use CrossDomainPGELLA otherwise."
            )
        seed, verbose = check_seed_and_verbose(seed, verbose)
        if isinstance(env, str):
            env = gym.make(env)
        # The stream to learn from; a single env (bare or in a one-env DummyVecEnv) becomes a one-task stream around
        # it and keeps its own spaces, as with PPO (this also checks the spaces and refuses what cannot work).
        stream, own_task_spaces = resolve_task_stream(env, seed, type(self).__name__)
        super().__init__(
            policy, env, learning_rate=learning_rate, policy_kwargs=policy_kwargs, stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log, verbose=verbose, device=device, seed=seed,
            supported_action_spaces=(spaces.Box,), support_multi_env=False,
        )
        self.n_trajectories = n_trajectories
        self.horizon = horizon
        self.sigma = sigma
        self.base_learner_name = base_learner
        self.base_learner_kwargs = settings_dict("base_learner_kwargs", base_learner_kwargs)
        self.knowledge_base_kwargs = settings_dict("knowledge_base_kwargs", knowledge_base_kwargs)
        refuse_flat_settings(flat_settings, base_learner)
        self.rollout_from = rollout_from
        self.new_task_start = new_task_start
        self.novel_domain_start = novel_domain_start
        self.novel_domain_kwargs = settings_dict("novel_domain_kwargs", novel_domain_kwargs)
        self.start_check = start_check
        self.initial_weights = settings_dict("initial_weights", initial_weights)  # float64 once checked
        self.update_every = update_every
        self.reencode_every = reencode_every
        self.knowledge_sharing = knowledge_sharing or self.default_knowledge_sharing
        self.task_stream = stream  # before the checks: the memory bounds and initial_weights' shapes read it
        check_settings(self, self._stats_window_size)
        self._warn_odd_pairs()
        self._init_round_state()
        self._save_format_version = SAVE_FORMAT_VERSION
        self._own_task_spaces = own_task_spaces  # the model's spaces are its single task's own (saved: load needs it)
        if _init_setup_model:
            self._setup_model()

    def _init_round_state(self) -> None:
        """The learned or restored state of the rounds, empty (``load`` overwrites it before ``_setup_model``)."""
        self._rng: np.random.Generator | None = None
        self._task_info: dict[str, dict[str, Any]] = {}
        self._pending_basis_groups: list[str] = []
        self._pending_reencode: list[str] = []
        self._stream_state: dict[str, Any] | None = None
        self._last_round: dict[str, Any] = {}
        self._last_sample: RoundSample | None = None
        self._novel_starts: dict[str, NovelDomainStart] = {}  # aligned starts of groups with no task yet
        self._model_starts: dict[str, np.ndarray | None] = {}  # new_task_start="model": new tasks' own-model starts
        # Per group, the running second moments of the states its rounds visited (ARS V2's statistics, with
        # base_learner_kwargs=dict(normalize_states=True)): what scale suits a domain is knowledge kept with it.
        self._state_moments: dict[str, dict[str, Any]] = {}
        self._quiet_rounds = False
        self._deferred_saves: list[tuple[Any, Any, Any]] | None = None  # saves called during a round of learn

    # ------------------------------------------------------------------ setup
    def _knowledge_base_settings(self) -> dict[str, Any]:
        # A prior start goes with a prior-centred encoding: the first α_t is one step from the prior, and the Lasso
        # should describe it as the group's typical task plus deviations (docs/prior.md).
        code_prior = "zero" if self.new_task_start == "zero" else "group_mean"
        return {"code_prior": code_prior, "loss_checks": self.default_loss_checks, **self.knowledge_base_kwargs}

    def _base_learner_settings(self) -> dict[str, Any]:
        return {"learning_rate": float(self.lr_schedule(1.0)), **DEFAULT_BASE_LEARNER_KWARGS,
                **self.base_learner_kwargs}

    def _setup_model(self) -> None:
        self._setup_lr_schedule()
        self.sigma_schedule = FloatSchedule(self.sigma)
        self.set_random_seed(self.seed)
        if self._rng is None:
            self._rng = np.random.default_rng(self.seed)
        self.base_learner = make_base_learner(self.base_learner_name, **self._base_learner_settings())
        if not hasattr(self, "knowledge"):
            self.knowledge = LifelongKnowledge(self.knowledge_sharing, self._knowledge_base_settings(), seed=self.seed)
        self.policy = self._make_policy()
        self._samplers: dict[str, TrajectorySampler] = {}
        if self.task_stream is not None:  # found (or built) from the env by __init__
            bind_to_stream(self._task_info, self.task_stream)
            if self._stream_state is not None:
                self._restore_stream_state()

    def _warn_odd_pairs(self, n: int | None = None,
                        counted: str = "a round, and learn() counts the steps it takes") -> None:
        # stacklevel 3: the frame that called __init__ or adapt, the user's.
        n = self.n_trajectories if n is None else int(n)
        if self._draws_pairs() and n % 2:
            warnings.warn(
                f"ARS draws its trajectories in pairs (θ ± νδ_k): n_trajectories={n} makes {n // 2} directions, "
                f"{2 * (n // 2)} trajectories {counted}. Pass an even n_trajectories to get what you ask for.",
                stacklevel=3,
            )

    def _draws_pairs(self) -> bool:
        return issubclass(BASE_LEARNERS[self.base_learner_name], RandomSearchLearner)

    def trajectories_per_round(self) -> int:
        """The trajectories a round draws: ``n_trajectories``, or with ARS the 2⌊N/2⌋ of its ⌊N/2⌋ directions."""
        return 2 * (self.n_trajectories // 2) if self._draws_pairs() else self.n_trajectories

    def _warn_partial_round(self, total_timesteps: int) -> None:
        assert self.task_stream is not None
        # What a round takes, not what n_trajectories says: ARS draws pairs, so an odd N takes N - 1 trajectories.
        round_steps = self.trajectories_per_round() * self.sampler(self.task_stream.tasks[0]).horizon
        remaining = total_timesteps - self.num_timesteps
        if remaining > 0 and remaining % round_steps:
            rounds = -(-remaining // round_steps)
            warnings.warn(
                f"learn() runs whole rounds of {self.trajectories_per_round()} trajectories x horizon = {round_steps} "
                f"steps: {remaining} steps make {rounds} round(s), {rounds * round_steps} steps.", stacklevel=3
            )

    # ------------------------------------------------------------------ the lifelong round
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
        Run lifelong rounds until ``total_timesteps`` environment steps have been taken. A round is
        ``n_trajectories`` × horizon steps, counted as SB3 counts an on-policy algorithm with ``n_envs =
        n_trajectories``: callbacks' ``on_step`` is called once per step of the N trajectories (so SB3's
        ``EvalCallback(eval_freq=...)`` and ``CheckpointCallback(save_freq=...)`` count as with N envs), and the
        knowledge-base callbacks act at the end of each round. A budget that is not a whole number of rounds is
        rounded up (with a warning). A round completes or leaves nothing: if any of it raises (the environment, the
        base learner, the knowledge base, R0, the logging, a callback or its save), the model and the stream's
        position are as before the round, so that calling ``learn`` again after a transient failure continues as
        the uninterrupted run would have.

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
        self._warn_partial_round(total_timesteps)
        callback.on_training_start(locals(), globals())
        while self.num_timesteps < total_timesteps:
            # A round completes or leaves nothing: the window covers all of it, from the progress and the stream's
            # draw (the stream's position is saved with the model, and a learn called again after a transient
            # failure then continues as the uninterrupted run) to R0, the logging, the callbacks and their saves.
            progress, stream_state = self._current_progress_remaining, self.task_stream.get_state()
            before = None
            try:
                self._update_current_progress_remaining(self.num_timesteps, total_timesteps)
                callback.on_rollout_start()
                task = self.task_stream.next_task()
                self._take_successes(task)  # episodes run between rounds (evaluations) are not the round's
                before = self._round_snapshot(task, progress)
                self._deferred_saves = []  # what callbacks save during the round, written once it is complete
                keep_going = self._collect_round(task, callback)
                # The L/Ψ update and the Lasso re-encoding (BasisUpdateCallback, ReencodeCallback), here in learn
                # itself so that the update's solve is few frames below learn (docs/design.md, "One round").
                callback.on_rollout_end()
                self._log_round(self._last_round, log_interval)
                saves, self._deferred_saves = self._deferred_saves, None
                for arguments in saves:
                    self.save(*arguments)
            except BaseException:
                self._deferred_saves = None
                if before is not None:
                    self._restore_round(before)
                self._current_progress_remaining = progress
                self.task_stream.set_state(stream_state)
                raise
            if not keep_going:
                break
        callback.on_training_end()
        return self

    def _collect_round(self, task: Task, callback: BaseCallback) -> bool:
        """
        The first part of a round of :meth:`learn` on ``task``: sample and record it, then its ``on_step`` calls.

        :return: Whether the callbacks asked to go on.
        """
        self._last_round = self.collect_round(task)
        self._n_updates += 1
        return self._step_callbacks(callback, task)


    def sample_round(self, task: Task) -> RoundSample:
        """
        The first half of a round on ``task``: the base learner's rollouts (N trajectories, or ARS's perturbed
        policies) around the task's exploration weights (a new task's start checked first with ``start_check``).
        Advances only the model's random generator.
        """
        assert self._rng is not None
        progress = self._current_progress_remaining
        sigma = float(self.sigma_schedule(progress))
        self.policy.current_sigma = sigma
        self.prepare_novel_group(task)
        self.prepare_new_task(task)
        weights = self.exploration_weights(task)
        if not self.knowledge.has_task(task.name):
            weights, check_steps, refused = self._checked_start(task, weights)
            self.num_timesteps += check_steps
            self._record("train/start_refused", float(refused))
        # A learner that learns σ (TrustRegionNAC) left the task's own σ in its record; a new task starts from `sigma`.
        task_sigma = self._task_info.get(task.name, {}).get("sigma")
        sample_sigma = sigma if task_sigma is None else sampling_sigma(task_sigma)
        self.base_learner.sigma_reference = sigma
        if getattr(self.base_learner, "normalize_states", False):
            self.base_learner.state_scale = root_mean_squares(self._state_moments.get(task.group))
        # The learner chooses its rollouts (ARS: perturbed deterministic policies); Γ_t uses `sample_sigma`.
        trajectories = self.base_learner.sample(self.sampler(task), weights, sample_sigma, self.n_trajectories,
                                                self._rng)
        return RoundSample(weights=weights, sigma=sample_sigma, trajectories=trajectories)

    def record_round(self, task: Task, sample: RoundSample) -> dict[str, Any]:
        """
        The second half of a round: the base-learner step (α_t, Γ_t) on ``sample`` and its record in the knowledge
        (the knowledge base drops the task's previous contribution). The task is registered only once the
        knowledge has accepted the round, so a failure leaves no trace of it.
        """
        self.base_learner.learning_rate = float(self.lr_schedule(self._current_progress_remaining))
        result = self.base_learner.step(sample.weights, sample.sigma, sample.trajectories)
        new_task = not self.knowledge.has_task(task.name)
        check_same_task(self._task_info, task)
        novel = self._novel_starts.get(task.group)
        self.knowledge.observe(task.name, task.group, self.policy_shape(task), result, task.descriptor,
                               None if novel is None else novel.psi)
        self._novel_starts.pop(task.group, None)  # the group has a task now: its prior takes over
        self._model_starts.pop(task.name, None)  # the task is learned: its own θ_t takes over
        if getattr(self.base_learner, "normalize_states", False):  # replaced, not changed: the rollback keeps it
            self._state_moments = {**self._state_moments,
                                   task.group: accumulate_squares(self._state_moments.get(task.group),
                                                                  sample.trajectories)}
        self._register_task(task)
        if result.sigma is not None:
            self._task_info[task.name]["sigma"] = [float(value) for value in result.sigma]
        if self.new_task_start == "cautious":  # two model evaluations a round, that no other start reads
            self.record_start_scores(task, result.cautious_alpha, result.relative_cost)
        if task.group not in self._pending_basis_groups:
            self._pending_basis_groups.append(task.group)
        if task.name not in self._pending_reencode:
            self._pending_reencode.append(task.name)
        trajectories = sample.trajectories
        returns = trajectories.returns
        if trajectories.mask is None:
            lengths = np.full(len(returns), trajectories.rewards.shape[1])
        else:
            lengths = trajectories.mask.sum(axis=1)
        if self.ep_info_buffer is None:  # a round outside learn() (adapt, the round benchmark)
            self.ep_info_buffer = deque(maxlen=self._stats_window_size)
        self.ep_info_buffer.extend({"r": float(r), "l": int(n)} for r, n in zip(returns, lengths, strict=True))
        n_steps = int(lengths.sum())
        self._last_sample = sample
        return {"task": task.name, "group": task.group, "mean_return": float(np.mean(returns)), "new_task": new_task,
                "n_steps": n_steps, "gradient_norm": float(np.linalg.norm(result.gradient))}

    def collect_round(self, task: Task) -> dict[str, Any]:
        """
        One round on ``task``: :meth:`sample_round` then :meth:`record_round`. Either it completes or it raises and
        the model (its knowledge, task records, counters and random generator) is as before (the draw of ``task``
        from the stream is the caller's: :meth:`learn` puts the stream back too).
        """
        assert self._rng is not None
        rng_state = copy.deepcopy(self._rng.bit_generator.state)
        try:
            return self.record_round(task, self.sample_round(task))
        except BaseException:
            self._rng.bit_generator.state = rng_state
            raise

    def update_knowledge_basis(self) -> dict[str, float]:
        """
        Update L and Ψ_g for every group met since the last update (eq. 6–7 or the exact solves) and log the
        diagnostics (``train/objective``, ``train/delta_L``, ``train/delta_psi``, ``train/n_nonzero_codes``).
        """
        diagnostics = {"delta_L": 0.0, "delta_psi": 0.0}
        with self._all_or_nothing():
            for group in self._pending_basis_groups:
                base = self.knowledge.base_for(group)  # None for PG: no knowledge base
                step = {} if base is None else base.update_basis(group)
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
        with self._all_or_nothing():
            for group in dict.fromkeys(self.knowledge.task_groups[name] for name in self._pending_reencode):
                revived += self.knowledge.revive_dead_columns(group)
            for name in self._pending_reencode:
                base = self.knowledge.base_for(self.knowledge.task_groups[name])
                if base is not None:
                    base.reencode(name)
        self._record("train/revived_columns", revived)
        count = len(self._pending_reencode)
        self._pending_reencode = []
        return count

    @contextlib.contextmanager
    def _all_or_nothing(self) -> Iterator[None]:
        # Each knowledge-base call is atomic; a step over several groups or tasks is made so too: if one of them
        # raises, the knowledge is put back as it was before the first (the pending lists are kept for a retry).
        # Within a round of learn or adapt's what-if round (quiet), the round's own snapshot puts back all of it
        # already: one snapshot a round (each copies the knowledge's containers, whose size grows with the tasks).
        if getattr(self, "_deferred_saves", None) is not None or self._quiet_rounds:
            yield
            return
        snapshot = self.knowledge.snapshot()
        try:
            yield
        except BaseException:
            self.knowledge.restore(snapshot)
            raise


class PGELLA(CrossDomainPGELLA):
    """
    PG-ELLA (Bou Ammar, Eaton, Ruvolo, Taylor, ICML 2014): the single-domain special case, with one knowledge base
    L_g per group and Ψ = I (θ_t = L_g s_t). The same code as :class:`CrossDomainPGELLA`, configured with
    ``knowledge_sharing="per_domain"``; see it for the parameters.
    """

    default_knowledge_sharing: ClassVar[str] = "per_domain"
    #: PG-ELLA as published: its encodings are not checked against the base learner's loss. On held-apart seeds
    #: 1000–1009 the check doubled its helicopter catastrophes (its basis, one gradient step per round, keeps
    #: moving θ_t into other flat directions; docs/prior.md, "Γ_t is local"). ``knowledge_base_kwargs`` can set it.
    default_loss_checks: ClassVar[int] = 0


class PG(CrossDomainPGELLA):
    """
    Standard policy gradient: an independent base learner (ARS by default) per task,
    θ_t = α_t, no knowledge shared. The same code as :class:`CrossDomainPGELLA`, configured with
    ``knowledge_sharing="none"``; see it for the parameters.
    """

    default_knowledge_sharing: ClassVar[str] = "none"
