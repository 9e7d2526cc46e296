# Tuned PPO baselines for the six domains, in rl-zoo3's format. Run one with
#   python -m sb3_xdomain.zoo train --algo ppo --env <id> -conf hyperparams/ppo.yml [--env-kwargs ...]
# or build it with sb3_xdomain.experiments.baselines.make_tuned_model (as rl-zoo3 builds it).
#
# How it was tuned: rl-zoo3's own optimizer (-optimize: Optuna TPE with rl-zoo3's 10 random start-up
# trials, median pruner, rl-zoo3's sampler of ppo), 16 trials per domain (the number our own
# base-learner settings got), n_timesteps = the stream's per-task step budget of the domain, on one env:
# the domain's first task of the held-apart suite seed 1000 (make_paper_suite(seed=1000,
# tasks_per_domain=1), passed as --env-kwargs; rl-zoo3's objective sees a single env, so seed 1001 was not
# used). Objective (rl-zoo3's): the mean return of the last of 5 evaluations of 10 deterministic
# episodes of 50 steps (returns are costs: higher is better). Command, per domain:
#   python -m sb3_xdomain.experiments.baselines optimize --algo ppo --env ID [--widen N]
# which runs in-process (after registering the widened sampler for --widen N):
#   python -m sb3_xdomain.zoo train --algo ppo --env ID -conf base_ppo.yml -optimize
#     --n-trials 16 --n-timesteps BUDGET --sampler tpe --pruner median --eval-episodes 10 --n-evaluations 5
#     --n-jobs 1 --seed 1000 --device cpu --no-optim-plots -f LOG --storage /work/runs/ppo_studies.log
#     --study-name ALGO-DOMAIN[-widened[N]] --env-kwargs <the task's kwargs, key:value>
#   (base_ALGO.yml: the budget as n_timesteps and the fixed keys below; OMP_NUM_THREADS=1, 2 busy cores)
# Fixed keys: {'policy': 'MlpPolicy', 'normalize': True}.
# Ranges: rl-zoo3's, widened where a best trial sat at a bound: none
# Every domain got its 16 trials with rl-zoo3's ranges (release 0.3; 40-70 s a trial on the busy 2-core machine,
# about 15 minutes a domain). The ranges were not widened where a best trial sat at a bound (each domain says
# which): widening would have given PPO more trials than our own settings got, unless its 16 were split between
# the two ranges.
# Then: python -m sb3_xdomain.experiments.baselines write --algo ppo --storage STUDIES.log

# xdomain/SimpleMass-v0: tuned on task SM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -97.25, LQR reference controller -51.04 (100 start states)
#   rl-zoo3's ranges: 16 trials (2 pruned, 72 s a trial), best trial 15: -53.36
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low), ent_coef (high)
#   entry: the best trial of its studies, trial 15 of rl-zoo3's ranges (-53.36)
xdomain/SimpleMass-v0:
  n_timesteps: 16111
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 4.21213e-05
  ent_coef: 0.0557091
  clip_range: 0.3
  n_epochs: 5
  max_grad_norm: 1.70125
  gamma: 0.9998
  gae_lambda: 0.997178
  batch_size: 4
  n_steps: 256

# xdomain/DoubleMass-v0: tuned on task DM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 13056 steps
#   for scale, on this task: zero policy -229.78, LQR reference controller -162.07 (100 start states)
#   rl-zoo3's ranges: 16 trials (5 pruned, 39 s a trial), best trial 0: -165.97
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: n_steps_pow (low), one_minus_gamma (high)
#   entry: the best trial of its studies, trial 0 of rl-zoo3's ranges (-165.97)
xdomain/DoubleMass-v0:
  n_timesteps: 13056
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.Tanh)
  learning_rate: 0.00101763
  ent_coef: 3.06428e-07
  clip_range: 0.4
  n_epochs: 5
  max_grad_norm: 1.56402
  gamma: 0.977407
  gae_lambda: 0.997204
  batch_size: 128
  n_steps: 32

# xdomain/CartPole-v0: tuned on task CP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12500 steps
#   for scale, on this task: zero policy -636.12, LQR reference controller -85.34 (100 start states)
#   rl-zoo3's ranges: 16 trials (3 pruned, 51 s a trial), best trial 1: -629.60
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low), n_steps_pow (high), ent_coef (low)
#   entry: the best trial of its studies, trial 1 of rl-zoo3's ranges (-629.60)
xdomain/CartPole-v0:
  n_timesteps: 12500
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
  learning_rate: 6.80284e-05
  ent_coef: 1.76093e-08
  clip_range: 0.1
  n_epochs: 5
  max_grad_norm: 0.71587
  gamma: 0.999306
  gae_lambda: 0.986816
  batch_size: 4
  n_steps: 4096

# xdomain/DoubleCartPole-v0: tuned on task DCP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -1103.97, LQR reference controller -19.25 (100 start states)
#   rl-zoo3's ranges: 16 trials (3 pruned, 58 s a trial), best trial 5: -1056.22
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low), n_steps_pow (high)
#   entry: the best trial of its studies, trial 5 of rl-zoo3's ranges (-1056.22)
xdomain/DoubleCartPole-v0:
  n_timesteps: 16111
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.000446553
  ent_coef: 0.000227077
  clip_range: 0.3
  n_epochs: 1
  max_grad_norm: 1.68732
  gamma: 0.999848
  gae_lambda: 0.938588
  batch_size: 4
  n_steps: 4096

# xdomain/Bicycle-v0: tuned on task Bike-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12778 steps
#   for scale, on this task: zero policy -6175.88, LQR reference controller -8.91 (100 start states)
#   rl-zoo3's ranges: 16 trials (3 pruned, 31 s a trial), best trial 1: -599.73
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low), n_steps_pow (high), ent_coef (low)
#   entry: the best trial of its studies, trial 1 of rl-zoo3's ranges (-599.73)
xdomain/Bicycle-v0:
  n_timesteps: 12778
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), activation_fn=nn.Tanh)
  learning_rate: 6.80284e-05
  ent_coef: 1.76093e-08
  clip_range: 0.1
  n_epochs: 5
  max_grad_norm: 0.71587
  gamma: 0.999306
  gae_lambda: 0.986816
  batch_size: 4
  n_steps: 4096

# xdomain/Helicopter-v0: tuned on task HC-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 18611 steps
#   for scale, on this task: zero policy -697.92, LQR reference controller -14.64 (100 start states)
#   rl-zoo3's ranges: 16 trials (0 pruned, 28 s a trial), best trial 11: -178.71
#     ranges: batch_size_pow [2, 10], n_steps_pow [5, 12], one_minus_gamma [0.0001, 0.03] log, one_minus_gae_lambda [0.0001, 0.1] log, learning_rate [1e-05, 0.002] log, ent_coef [1e-08, 0.1] log, clip_range {0.1, 0.2, 0.3, 0.4}, n_epochs {1, 5, 10, 20}, max_grad_norm [0.3, 2], net_arch {tiny, small, medium}, activation_fn {tanh, relu}
#     best at a bound: batch_size_pow (low)
#   entry: the best trial of its studies, trial 11 of rl-zoo3's ranges (-178.71)
xdomain/Helicopter-v0:
  n_timesteps: 18611
  policy: MlpPolicy
  normalize: true
  policy_kwargs: dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), activation_fn=nn.ReLU)
  learning_rate: 0.000107884
  ent_coef: 0.013643
  clip_range: 0.3
  n_epochs: 5
  max_grad_norm: 1.80554
  gamma: 0.999847
  gae_lambda: 0.956224
  batch_size: 4
  n_steps: 2048
