"""Task streams of the paper's suite, reachable from one registered Gymnasium id (what rl-zoo3 needs)."""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
from gymnasium.envs.registration import WrapperSpec
from stable_baselines3.common.monitor import Monitor

from sb3_xdomain.common.task_stream import MultiDomainTaskStream

# Single-domain suites: one registered id per domain, e.g. ``xdomain/CartPoleSuite-v0``.
DOMAIN_SUITE_IDS = {
    "SM": "xdomain/SimpleMassSuite-v0",
    "DM": "xdomain/DoubleMassSuite-v0",
    "CP": "xdomain/CartPoleSuite-v0",
    "DCP": "xdomain/DoubleCartPoleSuite-v0",
    "Bike": "xdomain/BicycleSuite-v0",
    "HC": "xdomain/HelicopterSuite-v0",
}
PAPER_SUITE_ID = "xdomain/PaperSuite-v0"


def make_suite_stream(
    suite_seed: int = 0,
    tasks_per_domain: int = 3,
    domains: Sequence[str] | None = None,
    order: str | Sequence[int | str] = "random",
    order_seed: int | None = None,
    horizon: int | None = None,
    render_mode: str | None = None,
) -> MultiDomainTaskStream:
    """
    The paper's suite (3 tasks for each of the six domains, paper §7) as a :class:`MultiDomainTaskStream`.

    :param suite_seed: Seed that draws the tasks' physical parameters and start states.
    :param tasks_per_domain: Tasks per domain.
    :param domains: Domain short names (default: all six, ``sb3_xdomain.envs.DOMAINS``).
    :param order: The lifelong order (see :class:`MultiDomainTaskStream`).
    :param order_seed: Seed of the random order (default: ``suite_seed``).
    :param horizon: Episode length of every task (default: the environments' 50 steps).
    :param render_mode: Only ``None``: the domains do not render (rl-zoo3's ``enjoy`` passes it).
    :return: The stream; its tasks are named ``"SM-0"``, ``"SM-1"``, ... and grouped by domain.
    """
    from sb3_xdomain.envs import DOMAINS, make_paper_suite

    if render_mode is not None:
        raise ValueError(
            f"The xdomain task streams do not render (render_mode={render_mode!r}); pass render_mode=None "
            "(with rl-zoo3's enjoy: --no-render)."
        )

    specs = make_paper_suite(seed=suite_seed, tasks_per_domain=tasks_per_domain, domains=tuple(domains or DOMAINS))
    if horizon is not None:
        specs = [type(spec)(spec.name, spec.domain, spec.env_id, {**spec.kwargs, "horizon": horizon})
                 for spec in specs]
    return MultiDomainTaskStream(specs, seed=suite_seed if order_seed is None else order_seed, order=order)


class StreamMonitor(Monitor, gym.utils.RecordConstructorArgs):
    """
    SB3's Monitor, added last by ``gym.make`` to the stream ids, so that SB3's ``evaluate_policy`` reads each
    episode's return from ``info["episode"]`` instead of warning about a missing Monitor. It sees only the
    Gymnasium view's episodes (evaluation, ``enjoy``); recording its (no) arguments keeps ``gym.make(env.spec)``
    working.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        Monitor.__init__(self, env)


def register_suites() -> None:
    """Register ``xdomain/PaperSuite-v0`` and one ``xdomain/<Domain>Suite-v0`` per domain (idempotent)."""
    entry_point = "sb3_xdomain.common.suites:make_suite_stream"
    monitor = (WrapperSpec("StreamMonitor", "sb3_xdomain.common.suites:StreamMonitor", {}),)
    if PAPER_SUITE_ID not in gym.registry:
        gym.register(PAPER_SUITE_ID, entry_point=entry_point, disable_env_checker=True, additional_wrappers=monitor)
    for domain, env_id in DOMAIN_SUITE_IDS.items():
        if env_id not in gym.registry:
            gym.register(env_id, entry_point=entry_point, kwargs={"domains": (domain,)}, disable_env_checker=True,
                         additional_wrappers=monitor)
