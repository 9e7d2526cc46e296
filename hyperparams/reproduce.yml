# Hyperparameters of the reported runs of `python -m sb3_xdomain.experiments.reproduce` (Figures 2 and 3 of
# Bou Ammar, Eaton, Luna, Ruvolo, IJCAI 2015). Read by `reproduce` (`--hyperparams` for another file, `--set
# SECTION.KEY=VALUE` to change one value); every key of `common` and of a method's section is a hyperparameter
# of that method (`common`: all three), listed flat: a constructor argument, or a setting of its knowledge base or
# base learner (sb3_xdomain.cdpgella.hyperparameters.split_hyperparameters sorts them into knowledge_base_kwargs
# and base_learner_kwargs). Where a value differs from the constructor's default, its comment says why.
#
# Chosen by the search `python -m sb3_xdomain.experiments.tune` (Optuna TPE; objectives in its module docstring)
# on suite seeds 1000, 1001, 1002 (other tasks and task orders than the reported seeds 0-29), in three stages:
#   base   (16 trials): common.learning_rate, common.normalize_step for standard PG's own learning (mean return
#                       of its first 50 eNAC iterations over its start);                      best 0.312
#   cross  (40 trials): CrossDomainPGELLA.* with `common` fixed (jumpstart over PG and area under the first 10
#                       iterations over PG, after the paper's lifelong phase);                best 0.181
#   pgella (30 trials): PGELLA.* with the same objective scored for PG-ELLA;                  best 0.153
# sigma = 1 is not searched: on the stochastic returns every objective prefers a larger sigma (a larger noise
# cost that a better controller then removes; two searches with sigma in [0.2, 2] went to the bound 2).
# mu1 = mu2 = mu3 = e^-5 (0.006738), the paper's values, were not searched.
# These searches ran with eNAC as the base learner; the knowledge-base settings they chose are kept with ARS,
# with which the base-learner check on the same held-apart seeds was run.
protocol:
  n_trajectories: 100     # trajectories per lifelong round and per eNAC iteration (paper: 100)
  horizon: 50             # steps per trajectory (paper: 50)
  tasks_per_domain: 3     # 3 tasks of each of the six domains: 18 tasks (paper)
  domains: [SM, DM, CP, DCP, Bike, HC]
  max_rounds: 1000        # safety cap; the lifelong phase stops once every task was seen (about 60 rounds)
  eval_iterations: 200    # eNAC iterations of each learning curve (paper: 200)
  novel_domain: HC        # Figure 3: the helicopter, learned after the other five domains
  novel_rounds: 1         # Figure 3: lifelong rounds on each HC task (in turn) before its curves
common:                   # shared by CrossDomainPGELLA, PGELLA and PG: every curve follows the same base learner
  policy: LinearGaussianPolicy
  # Augmented random search (the constructor's default): of eNAC (the tuned eta = 0.0257 below), the KL-bounded
  # natural gradient and ARS, it moved theta furthest in 4 rounds on suite seeds 1000-1004, alone and inside the
  # lifelong algorithm (python -m sb3_xdomain.experiments.learners; docs/base_learners.md). The paper's eNAC:
  #   --set common.base_learner=enac --set common.learning_rate=0.025668225990466444 --set common.normalize_step=false
  base_learner: ars
  learning_rate: 0.3        # ARS's step alpha (chosen on seeds 1000-1004 with noise nu = 0.3, the top half of the directions)
  sigma: 1.0                # exploration noise; with ARS only the scale of Gamma_t (its rollouts are deterministic)
  new_task_start: zero      # the paper's method: a new task starts from theta = 0 (the constructor's default, "prior",
                            # starts it from its domain's prior; see the held-out figure)
CrossDomainPGELLA:
  n_components: 2         # k (searched: 1 .. 8); the authors' demo: 1
  latent_dim: 12          # d (searched: 2 .. 12); the authors' demo: 4
  mu1: 0.006737946999085467   # e^-5 (paper)
  mu2: 0.006737946999085467   # e^-5 (paper)
  mu3: 0.006737946999085467   # e^-5 (paper)
  update_rule: exact      # alternating exact (damped) minimisers of eq. 5 (searched: exact, gradient)
  hessian_weighting: fisher   # w(tau) = 1, Gamma is the Fisher information (searched: cost, fisher, shifted)
  rollout_from: theta     # revisited tasks explore around theta_t = Psi_g L s_t (searched: alpha, theta)
  psi_init: fit           # a new group's Psi_g is fitted to its first task (searched: fit, identity, random)
PGELLA:
  n_components: 7         # k (searched: 1 .. 8)
  mu1: 0.006737946999085467   # e^-5 (paper)
  mu3: 0.006737946999085467   # e^-5 (paper)
  update_rule: gradient   # the paper's gradient step, automatic step size (searched: exact, gradient)
  hessian_weighting: shifted  # w(tau) = R - min R (searched: cost, fisher, shifted)
  rollout_from: theta     # (searched: alpha, theta)
PG: {}
