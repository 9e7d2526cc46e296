"""Throughput of the compiled rollouts against the numpy batched simulator and SB3's ``DummyVecEnv``.

For each domain, on the same task (the registered defaults) and the same policy — its LQR gain
(:meth:`~sb3_xdomain.envs.ControlEnv.reference_gain`) with exploration noise σ = 0.1 × the action bound — it times
``n_trajectories`` trajectories of ``horizon`` steps (the paper's round: 100 x 50) three ways:

* ``numpy``: :func:`~sb3_xdomain.common.sampling.numpy_rollout`, the batched sampler's loop without the compiled
  rollouts: one ``batch_step`` over all rows per time step;
* ``compiled``: :func:`sb3_xdomain.envs.compiled.rollout` on the same start states and noise, one call for the
  whole batch (compiled, or loaded from numba's cache, before the timing starts);
* ``dummyvecenv``: ``DummyVecEnv`` over ``n_trajectories`` ``gym.make`` copies (wrappers included), reset and
  stepped ``horizon`` times with the policy applied to its observations in numpy.

It prints env-steps per second for each (the fastest of ``repeats`` runs), the ratios compiled/numpy and
compiled/DummyVecEnv, and the speed-up of a whole :meth:`BatchedSampler.sample
<sb3_xdomain.common.sampling.BatchedSampler.sample>` call (start states, noise and checks included), compiled
against ``SB3_XDOMAIN_COMPILED=0``; it checks that the compiled and the numpy trajectories agree
(``rtol = atol = 1e-9``). With ``--json`` it prints only
``{domain: {"numpy": steps_per_s, "compiled": steps_per_s, "dummyvecenv": steps_per_s}}``.

Run it with ``python -m sb3_xdomain.benchmarks envs`` or ``python -m sb3_xdomain.benchmarks.envs_benchmark``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_xdomain.common.sampling import BatchedSampler, numpy_rollout
from sb3_xdomain.envs import DOMAINS, ENV_IDS, compiled

#: The three simulators, in the order of the table and of the JSON.
SIMULATORS: tuple[str, ...] = ("numpy", "compiled", "dummyvecenv")


@contextmanager
def _compiled_rollouts(enabled: bool) -> Iterator[None]:
    """Turn the compiled rollouts on or off (``SB3_XDOMAIN_COMPILED``) for the ``with`` block."""
    previous = os.environ.get(compiled.ENV_VAR)
    os.environ[compiled.ENV_VAR] = "1" if enabled else "0"
    try:
        yield
    finally:
        if previous is None:
            del os.environ[compiled.ENV_VAR]
        else:
            os.environ[compiled.ENV_VAR] = previous


def _make(env_id: str, horizon: int) -> gym.Env:
    return gym.make(env_id, horizon=horizon, max_episode_steps=horizon)


def _best_time(function: Callable[[], Any], repeats: int) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        function()
        best = min(best, time.perf_counter() - start)
    return best


def _sample(sampler: BatchedSampler, theta: np.ndarray, sigma: float, n_trajectories: int, seed: int) -> None:
    sampler.sample(theta, sigma, n_trajectories, np.random.default_rng(seed))


def _run_dummy(vec_env: DummyVecEnv, theta: np.ndarray, sigma: float, noise: np.ndarray, seed: int) -> None:
    vec_env.seed(seed)
    obs = vec_env.reset()
    for step_noise in noise:
        obs, _, _, _ = vec_env.step(obs @ theta.T + sigma * step_noise)


def run(
    domains: Sequence[str] = DOMAINS,
    n_trajectories: int = 100,
    horizon: int = 50,
    repeats: int = 5,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Time the three simulators on each domain.

    :param domains: short domain names.
    :param n_trajectories: trajectories per batch (copies in ``DummyVecEnv``).
    :param horizon: steps per trajectory (the registered ``max_episode_steps`` is 50).
    :param repeats: runs per simulator; the fastest counts.
    :param seed: seed of the start states and of the exploration noise.
    :return: one row per domain with ``numpy``, ``compiled`` and ``dummyvecenv`` env-steps per second, the ratios
        ``compiled_over_numpy`` and ``compiled_over_dummyvecenv``, ``sampler_speedup`` (a whole
        ``BatchedSampler.sample``, numpy time over compiled time) and ``compiled_available`` (False when numba is
        missing or turned off: the "compiled" column then times the numpy loop).
    """
    rows = []
    for domain in domains:
        env_id = ENV_IDS[domain]
        env = _make(env_id, horizon)
        system = env.unwrapped
        theta = system.reference_gain()
        weights = theta[None]
        sigma = 0.1 * float(np.max(system.action_bound))
        rng = np.random.default_rng(seed)
        starts = system.batch_reset(n_trajectories, rng)
        noise = rng.standard_normal((horizon, n_trajectories, system.action_dim))

        numpy_run = partial(numpy_rollout, system, starts, noise, weights, sigma, False)
        compiled_run = partial(compiled.rollout, system, starts, noise, weights, sigma, False)
        available = compiled_run() is not None  # compiles (or loads) the kernel
        if available:
            for name, ours, reference in zip(("features", "actions", "rewards"), compiled_run(), numpy_run()):
                np.testing.assert_allclose(
                    ours, reference, rtol=1e-9, atol=1e-9, err_msg=f"{domain}: the compiled and the numpy {name} differ"
                )
        else:
            compiled_run = numpy_run
        dummy = DummyVecEnv([partial(_make, env_id, horizon) for _ in range(n_trajectories)])
        seconds = {
            "numpy": _best_time(numpy_run, repeats),
            "compiled": _best_time(compiled_run, repeats),
            "dummyvecenv": _best_time(partial(_run_dummy, dummy, theta, sigma, noise, seed), repeats),
        }
        dummy.close()
        sampler = BatchedSampler(env, horizon, use_bias=False, name=domain)
        batch_seconds = {}
        for enabled in (False, True):
            with _compiled_rollouts(enabled):
                batch_seconds[enabled] = _best_time(
                    partial(_sample, sampler, theta, sigma, n_trajectories, seed), repeats
                )
        env.close()
        n_env_steps = horizon * n_trajectories
        sps = {name: n_env_steps / seconds[name] for name in SIMULATORS}
        rows.append(
            {
                "domain": domain,
                "env_id": env_id,
                **sps,
                "compiled_over_numpy": sps["compiled"] / sps["numpy"],
                "compiled_over_dummyvecenv": sps["compiled"] / sps["dummyvecenv"],
                "sampler_speedup": batch_seconds[False] / batch_seconds[True],
                "compiled_available": available,
            }
        )
    return rows


def format_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows of :func:`run` as a Markdown table."""
    lines = [
        "| domain | numpy (steps/s) | compiled (steps/s) | DummyVecEnv (steps/s) "
        "| compiled/numpy | compiled/DummyVecEnv | whole batch: compiled/numpy |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in rows:
        note = "" if row["compiled_available"] else " (numpy: not compiled)"
        lines.append(
            f"| {row['domain']} | {row['numpy']:,.0f} | {row['compiled']:,.0f}{note} | {row['dummyvecenv']:,.0f} "
            f"| {row['compiled_over_numpy']:.1f}x | {row['compiled_over_dummyvecenv']:.0f}x "
            f"| {row['sampler_speedup']:.1f}x |"
        )
    return "\n".join(lines)


def to_json(rows: Sequence[dict[str, Any]]) -> str:
    """``{domain: {"numpy": steps_per_s, "compiled": steps_per_s, "dummyvecenv": steps_per_s}}`` of :func:`run`."""
    return json.dumps({row["domain"]: {name: row[name] for name in SIMULATORS} for row in rows})


def main(argv: Sequence[str] | None = None) -> None:
    """Command-line entry point: parse ``argv``, :func:`run` and print the table (or the JSON)."""
    parser = argparse.ArgumentParser(
        prog="python -m sb3_xdomain.benchmarks envs",
        description="Env-steps per second of the numpy batched sampler, the compiled rollouts and DummyVecEnv.",
    )
    parser.add_argument("--domains", nargs="+", default=list(DOMAINS), choices=list(DOMAINS))
    parser.add_argument("--n-trajectories", type=int, default=100, help="trajectories (DummyVecEnv copies)")
    parser.add_argument("--horizon", type=int, default=50, help="steps per trajectory")
    parser.add_argument("--repeats", type=int, default=5, help="runs per simulator; the fastest counts")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true", help="print only the steps per second, as JSON")
    args = parser.parse_args(argv)
    rows = run(args.domains, args.n_trajectories, args.horizon, args.repeats, args.seed)
    print(to_json(rows) if args.json else format_table(rows))


if __name__ == "__main__":
    main()
