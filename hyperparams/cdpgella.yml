# rl-zoo3 hyperparameters of Cross-Domain PG-ELLA (sb3_xdomain.CrossDomainPGELLA), keyed by env id.
#   python -m sb3_xdomain.zoo train --algo cdpgella --env xdomain/PaperSuite-v0
# A round is n_trajectories trajectories of the tasks' horizon (50 steps): n_timesteps = rounds x 100 x 50.
# Every key other than n_timesteps, env_kwargs and callback is a constructor argument of CrossDomainPGELLA.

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}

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
  n_components: 2
  latent_dim: 4
  update_rule: 'exact'
  base_learner: 'ars'
  hessian_weighting: 'fisher'
  rollout_from: 'theta'
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}
