# rl-zoo3 hyperparameters of Cross-Domain PG-ELLA (sb3_xdomain.CrossDomainPGELLA), keyed by env id.
#   python -m sb3_xdomain.zoo train --algo cdpgella --env xdomain/PaperSuite-v0
# A round is n_trajectories trajectories of the tasks' horizon (50 steps): n_timesteps = rounds x 100 x 50.
# Every other hyperparameter is CrossDomainPGELLA's constructor default, the best configuration measured on
# held-apart suite seeds (1000+; docs/base_learners.md, docs/prior.md): ARS with step 0.3, sigma 1, 100
# trajectories a round, Gamma_t as the Fisher information, revisited tasks explored around theta_t, new tasks
# started from their domain's prior.
# Change one with a key (a constructor argument), e.g. `knowledge_base_kwargs: {n_components: 4}` or
# `base_learner_kwargs: {noise: 0.2}`; keys other than n_timesteps, env_kwargs and callback are constructor arguments.

# The paper's suite (section 7): 3 tasks of each of the six domains, 18 in all, drawn at random with replacement;
# 60 rounds.
xdomain/PaperSuite-v0:
  n_timesteps: 300000
  env_kwargs:
    suite_seed: 0
    tasks_per_domain: 3
    order: 'random'
  policy: 'LinearGaussianPolicy'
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
  # The knowledge-base update (L, Psi_g) and the Lasso re-encoding of s_t after every round.
  callback:
    - sb3_xdomain.BasisUpdateCallback: {every: 1}
    - sb3_xdomain.ReencodeCallback: {every: 1}
