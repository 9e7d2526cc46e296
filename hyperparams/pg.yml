# rl-zoo3 hyperparameters of standard policy gradient (sb3_xdomain.PG: eNAC per task, nothing shared), keyed
# by env id.
#   python -m sb3_xdomain.zoo train --algo pg --env xdomain/PaperSuite-v0
# A round is n_trajectories trajectories of the tasks' horizon (50 steps): n_timesteps = rounds x 100 x 50.
# Every key other than n_timesteps and env_kwargs is a constructor argument of PG.

# The paper's suite (section 7): 3 tasks of each of the six domains, 18 in all, drawn at random with replacement;
# 60 rounds.
xdomain/PaperSuite-v0:
  n_timesteps: 300000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

# One domain at a time: 3 tasks of the domain, 30 rounds.

xdomain/SimpleMassSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

xdomain/DoubleMassSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

xdomain/CartPoleSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

xdomain/DoubleCartPoleSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

xdomain/BicycleSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'

xdomain/HelicopterSuite-v0:
  n_timesteps: 150000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
  n_trajectories: 100
  learning_rate: 0.3
  sigma: 1.0
  base_learner: 'ars'
