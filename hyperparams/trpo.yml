# Tuned TRPO baselines for the six domains, in rl-zoo3's format. Run one with
#   python -m sb3_xdomain.zoo train --algo trpo --env <id> -conf hyperparams/trpo.yml [--env-kwargs ...]
# or build it with sb3_xdomain.experiments.baselines.make_tuned_model (as rl-zoo3 builds it).
#
# How it was tuned: rl-zoo3's own optimizer (-optimize: Optuna TPE with rl-zoo3's 10 random start-up
# trials, median pruner, rl-zoo3's sampler of trpo), 16 trials per domain (the number our own
# base-learner settings got), n_timesteps = the stream's per-task step budget of the domain, on one env:
# the domain's first task of the held-apart suite seed 1000 (make_paper_suite(seed=1000,
# tasks_per_domain=1), passed as --env-kwargs; rl-zoo3's objective sees a single env, so seed 1001 was not
# used). Objective (rl-zoo3's): the mean return of the last of 5 evaluations of 10 deterministic
# episodes of 50 steps (returns are costs: higher is better). Command, per domain:
#   python -m sb3_xdomain.experiments.baselines optimize --algo trpo --env ID [--widen N]
# which runs in-process (after registering the widened sampler for --widen N):
#   python -m sb3_xdomain.zoo train --algo trpo --env ID -conf base_trpo.yml -optimize
#     --n-trials 16 --n-timesteps BUDGET --sampler tpe --pruner median --eval-episodes 10 --n-evaluations 5
#     --n-jobs 1 --seed 1000 --device cpu --no-optim-plots -f LOG --storage /work/runs/trpo_studies.log
#     --study-name ALGO-DOMAIN[-widened[N]] --env-kwargs <the task's kwargs, key:value>
#   (base_ALGO.yml: the budget as n_timesteps and the fixed keys below; OMP_NUM_THREADS=1, 2 busy cores)
# Fixed keys: {'policy': 'MlpPolicy', 'normalize': True}.
# Ranges: rl-zoo3's, widened where a best trial sat at a bound: none
# Every domain got its 16 trials with rl-zoo3's ranges (release 0.4; about 34 s a trial on the 2-core machine
# with two other jobs running, 55 minutes for the six domains), run from a frozen checkout of the package's
# code. The ranges were not widened where a best trial sat at a bound (each domain says which), as for PPO.
# Then: python -m sb3_xdomain.experiments.baselines write --algo trpo --storage STUDIES.log

# xdomain/SimpleMass-v0: tuned on task SM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -97.25, LQR reference controller -51.04 (100 start states)
#   rl-zoo3's ranges: 16 trials (0 pruned, 35 s a trial), best trial 11: -47.05
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: one_minus_gae_lambda (low)
#   entry: the best trial of its studies, trial 11 of rl-zoo3's ranges (-47.05)
xdomain/SimpleMass-v0:
  n_timesteps: 16111
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.000535191
  n_critic_updates: 26
  cg_max_steps: 14
  target_kl: 0.00631846
  gamma: 0.983504
  gae_lambda: 0.999896
  batch_size: 16
  n_steps: 64

# xdomain/DoubleMass-v0: tuned on task DM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 13056 steps
#   for scale, on this task: zero policy -229.78, LQR reference controller -162.07 (100 start states)
#   rl-zoo3's ranges: 16 trials (2 pruned, 29 s a trial), best trial 1: -159.20
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: n_critic_updates (high), cg_max_steps (high)
#   entry: the best trial of its studies, trial 1 of rl-zoo3's ranges (-159.20)
xdomain/DoubleMass-v0:
  n_timesteps: 13056
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.0010894
  n_critic_updates: 29
  cg_max_steps: 29
  target_kl: 0.00677426
  gamma: 0.993052
  gae_lambda: 0.999838
  batch_size: 32
  n_steps: 64

# xdomain/CartPole-v0: tuned on task CP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12500 steps
#   for scale, on this task: zero policy -636.12, LQR reference controller -85.34 (100 start states)
#   rl-zoo3's ranges: 16 trials (6 pruned, 29 s a trial), best trial 0: -584.70
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: n_steps_pow (low), one_minus_gamma (high), cg_max_steps (low)
#   entry: the best trial of its studies, trial 0 of rl-zoo3's ranges (-584.70)
xdomain/CartPole-v0:
  n_timesteps: 12500
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.00101763
  n_critic_updates: 10
  cg_max_steps: 6
  target_kl: 0.00622858
  gamma: 0.977407
  gae_lambda: 0.997204
  batch_size: 128
  n_steps: 32

# xdomain/DoubleCartPole-v0: tuned on task DCP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -1103.97, LQR reference controller -19.25 (100 start states)
#   rl-zoo3's ranges: 16 trials (4 pruned, 56 s a trial), best trial 0: -994.19
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: n_steps_pow (low), one_minus_gamma (high), cg_max_steps (low)
#   entry: the best trial of its studies, trial 0 of rl-zoo3's ranges (-994.19)
xdomain/DoubleCartPole-v0:
  n_timesteps: 16111
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.00101763
  n_critic_updates: 10
  cg_max_steps: 6
  target_kl: 0.00622858
  gamma: 0.977407
  gae_lambda: 0.997204
  batch_size: 128
  n_steps: 32

# xdomain/Bicycle-v0: tuned on task Bike-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12778 steps
#   for scale, on this task: zero policy -6175.88, LQR reference controller -8.91 (100 start states)
#   rl-zoo3's ranges: 16 trials (2 pruned, 19 s a trial), best trial 4: -347.45
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low)
#   entry: the best trial of its studies, trial 4 of rl-zoo3's ranges (-347.45)
xdomain/Bicycle-v0:
  n_timesteps: 12778
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
  learning_rate: 0.000370759
  n_critic_updates: 10
  cg_max_steps: 18
  target_kl: 0.0135512
  gamma: 0.996906
  gae_lambda: 0.999148
  batch_size: 4
  n_steps: 256

# xdomain/Helicopter-v0: tuned on task HC-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 18611 steps
#   for scale, on this task: zero policy -697.92, LQR reference controller -14.64 (100 start states)
#   rl-zoo3's ranges: 16 trials (3 pruned, 29 s a trial), best trial 11: -17.32
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, n_critic_updates [5, 30], cg_max_steps [5, 30], target_kl [0.001, 0.1] log, net_arch {small, medium}, activation_fn {tanh, relu}
#     best at a bound: one_minus_gae_lambda (low)
#   entry: the best trial of its studies, trial 11 of rl-zoo3's ranges (-17.32)
xdomain/Helicopter-v0:
  n_timesteps: 18611
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.00025449
  n_critic_updates: 23
  cg_max_steps: 22
  target_kl: 0.00631846
  gamma: 0.984708
  gae_lambda: 0.999893
  batch_size: 16
  n_steps: 64
