"""Where a lifelong learner meets SB3's users' habits: its policy, seeding and policy names.

:class:`SB3Interface` is mixed into :class:`~sb3_xdomain.cdpgella.lifelong.LifelongAlgorithm` before SB3's
``BaseAlgorithm``, whose methods of the same names it replaces or extends (``get_parameters``/``set_parameters``
live with ``save``/``load`` in :class:`~sb3_xdomain.cdpgella.persistence.ModelPersistence`):

- ``_get_policy_from_name``: an unknown policy name (``"MlpPolicy"``) says which policy to use;
- ``set_random_seed``: also seeds the noise of ``predict(deterministic=False)``;
- ``_make_policy``: the :class:`~sb3_xdomain.cdpgella.policies.LinearGaussianPolicy` over the model's spaces (a
  single env's own, or a stream's padded view), its ``policy_kwargs`` checked, bound to the knowledge.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.policies import BasePolicy

from sb3_xdomain.cdpgella.policies import LinearGaussianPolicy, check_policy_kwargs, noise_seed_for


class SB3Interface:
    """SB3's interface of a lifelong learner (see the module docstring); not used on its own."""

    policy_aliases: dict[str, type[BasePolicy]]
    policy: Any

    def _get_policy_from_name(self, policy_name: str) -> type[BasePolicy]:
        if policy_name in self.policy_aliases:
            return self.policy_aliases[policy_name]
        raise ValueError(
            f"Policy {policy_name} unknown: {type(self).__name__} learns linear-Gaussian policies whose weights come "
            f"from its knowledge base, so SB3's network policies do not apply. Use "
            f"{' or '.join(repr(name) for name in self.policy_aliases)} (policy_kwargs=dict(use_bias=True) for an "
            "affine one)."
        )

    def set_random_seed(self, seed: int | None = None) -> None:
        """SB3's seeding (Python, numpy, torch, the action space, the env) and the policy's ``predict`` noise."""
        super().set_random_seed(seed)
        if seed is not None and getattr(self, "policy", None) is not None:
            self.policy.seed_noise(noise_seed_for(seed))

    def _make_policy(self) -> LinearGaussianPolicy:
        """The policy over the model's spaces, bound to the knowledge, its ``predict`` noise seeded from ``seed``."""
        check_policy_kwargs(self.policy_class, self.policy_kwargs, type(self).__name__)
        kwargs = {"noise_seed": noise_seed_for(self.seed), **self.policy_kwargs}
        if self._own_task_spaces:  # a single env's own spaces: the policy acts on the stream's only task
            kwargs["task"] = 0
        policy = self.policy_class(self.observation_space, self.action_space, self.lr_schedule, sigma=self.sigma,
                                   **kwargs).to(self.device)
        if not isinstance(policy, LinearGaussianPolicy):
            raise TypeError(f"{type(self).__name__} needs a LinearGaussianPolicy, not {type(policy).__name__}.")
        policy.bind(self._resolve_task_policy, self._learned_task_policies)
        return policy

