# Tuned ARS baselines for the six domains, in rl-zoo3's format. Run one with
#   python -m sb3_xdomain.zoo train --algo ars --env <id> -conf hyperparams/ars.yml [--env-kwargs ...]
# or build it with sb3_xdomain.experiments.baselines.make_tuned_model (as rl-zoo3 builds it).
#
# How it was tuned: rl-zoo3's own optimizer (-optimize: Optuna TPE with rl-zoo3's 10 random start-up
# trials, median pruner, rl-zoo3's sampler of ars), 16 trials per domain (the number our own
# base-learner settings got), n_timesteps = the stream's per-task step budget of the domain, on one env:
# the domain's first task of the held-apart suite seed 1000 (make_paper_suite(seed=1000,
# tasks_per_domain=1), passed as --env-kwargs; rl-zoo3's objective sees a single env, so seed 1001 was not
# used). Objective (rl-zoo3's): the mean return of the last of 5 evaluations of 10 deterministic
# episodes of 50 steps (returns are costs: higher is better). Command, per domain:
#   python -m sb3_xdomain.experiments.baselines optimize --algo ars --env ID [--widen N]
# which runs in-process (after registering the widened sampler for --widen N):
#   python -m sb3_xdomain.zoo train --algo ars --env ID -conf base_ars.yml -optimize
#     --n-trials 16 --n-timesteps BUDGET --sampler tpe --pruner median --eval-episodes 10 --n-evaluations 5
#     --n-jobs 1 --seed 1000 --device cpu --no-optim-plots -f LOG --storage /tmp/bl/tune/ars.log
#     --study-name ALGO-DOMAIN[-widened[N]] --env-kwargs <the task's kwargs, key:value>
#   (base_ALGO.yml: the budget as n_timesteps and the fixed keys below; OMP_NUM_THREADS=1, 2 busy cores)
# Fixed keys: {'policy': 'LinearPolicy', 'normalize': 'dict(norm_obs=True, norm_reward=False)'}.
# Ranges: rl-zoo3's, widened where a best trial sat at a bound: 1 learning_rate [1e-05, 0.5], n_delta_pow [0, 6]; 2 learning_rate [1e-05, 5], n_delta_pow [0, 6]
# rl-zoo3's ranges were tried on SimpleMass (16 trials): no trial moved far from the zero policy and the best
# sat at n_delta_pow's low and learning_rate's high bound, so every domain got its 16 trials with the widened
# ranges 1 (n_delta_pow 0 is n_delta = 1, the smallest possible: that bound cannot be widened). On DoubleMass
# and CartPole the best of those sat at learning_rate's widened high bound (0.41 of 0.5): they got 16 more
# trials with the ranges 2, and each entry is the best trial of all its domain's studies. DoubleCartPole's study
# was stopped after 3 trials (1-2 min a trial) to give the other domains theirs first, then resumed with --seed
# 1001 (rl-zoo3 seeds its sampler with --seed: the same seed would draw the same random trials again; the task
# is the same, the env's start-state noise is seeded 1001).
# Then: python -m sb3_xdomain.experiments.baselines write --algo ars --storage STUDIES.log

# xdomain/SimpleMass-v0: tuned on task SM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -97.25, LQR reference controller -51.04 (100 start states)
#   rl-zoo3's ranges: 16 trials (0 pruned, 20 s a trial), best trial 5: -95.47
#     ranges: n_delta_pow [2, 6], learning_rate [1e-05, 0.002] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low), learning_rate (high)
#   widened ranges 1: 16 trials (0 pruned, 28 s a trial), best trial 13: -46.03
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low)
#   entry: the best trial of its studies, trial 13 of widened ranges 1 (-46.03)
xdomain/SimpleMass-v0:
  n_timesteps: 16111
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 0.282249
  delta_std: 0.0901946
  n_delta: 1
  n_top: 1

# xdomain/DoubleMass-v0: tuned on task DM-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 13056 steps
#   for scale, on this task: zero policy -229.78, LQR reference controller -162.07 (100 start states)
#   widened ranges 1: 16 trials (0 pruned, 18 s a trial), best trial 5: -172.32
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low), learning_rate (high)
#   widened ranges 2: 16 trials (3 pruned, 6 s a trial), best trial 2: -158.44
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: none
#   entry: the best trial of its studies, trial 2 of widened ranges 2 (-158.44)
xdomain/DoubleMass-v0:
  n_timesteps: 13056
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 0.626693
  delta_std: 0.0700539
  n_delta: 2
  n_top: 1

# xdomain/CartPole-v0: tuned on task CP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12500 steps
#   for scale, on this task: zero policy -636.12, LQR reference controller -85.34 (100 start states)
#   widened ranges 1: 16 trials (5 pruned, 24 s a trial), best trial 5: -509.59
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low), learning_rate (high)
#   widened ranges 2: 16 trials (3 pruned, 9 s a trial), best trial 14: -497.66
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: learning_rate (high)
#   entry: the best trial of its studies, trial 14 of widened ranges 2 (-497.66)
xdomain/CartPole-v0:
  n_timesteps: 12500
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 3.15264
  delta_std: 0.262105
  n_delta: 16
  n_top: 9

# xdomain/DoubleCartPole-v0: tuned on task DCP-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 16111 steps
#   for scale, on this task: zero policy -1103.97, LQR reference controller -19.25 (100 start states)
#   widened ranges 1: 16 trials (4 pruned, 74 s a trial), best trial 5: -1038.53
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low)
#   entry: the best trial of its studies, trial 5 of widened ranges 1 (-1038.53)
xdomain/DoubleCartPole-v0:
  n_timesteps: 16111
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 8.31713e-05
  delta_std: 0.112314
  n_delta: 1
  n_top: 1

# xdomain/Bicycle-v0: tuned on task Bike-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 12778 steps
#   for scale, on this task: zero policy -6175.88, LQR reference controller -8.91 (100 start states)
#   widened ranges 1: 16 trials (1 pruned, 18 s a trial), best trial 14: -488.14
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low)
#   entry: the best trial of its studies, trial 14 of widened ranges 1 (-488.14)
xdomain/Bicycle-v0:
  n_timesteps: 12778
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 0.0273654
  delta_std: 0.244839
  n_delta: 1
  n_top: 1

# xdomain/Helicopter-v0: tuned on task HC-0 of suite seed 1000; objective: mean return of 10 deterministic episodes after 18611 steps
#   for scale, on this task: zero policy -697.92, LQR reference controller -14.64 (100 start states)
#   widened ranges 1: 16 trials (1 pruned, 35 s a trial), best trial 15: -93.43
#     ranges: n_delta_pow [0, 6], learning_rate [1e-05, 0.5] log, delta_std [0.01, 0.3], top_frac_size [0.05, 1]
#     best at a bound: n_delta_pow (low)
#   entry: the best trial of its studies, trial 15 of widened ranges 1 (-93.43)
xdomain/Helicopter-v0:
  n_timesteps: 18611
  policy: LinearPolicy
  normalize: dict(norm_obs=True, norm_reward=False)
  learning_rate: 0.0683155
  delta_std: 0.131178
  n_delta: 1
  n_top: 1
