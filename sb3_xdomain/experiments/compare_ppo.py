"""
What a user would pick instead: SB3's PPO on each task, with the environment steps the lifelong run gave it.

    python -m sb3_xdomain.experiments.compare_ppo --seeds 3 --jobs 2 --out /tmp/ppo

For each seed s and each task of the suite ``make_suite_stream(suite_seed=s, order_seed=s)`` (``--tasks-per-domain``
of each domain: by default the first), CrossDomainPGELLA learns the whole suite as in Figure 2 (hyperparameters of
``hyperparams/reproduce.yml``); the task then had ``visits × N × M`` environment steps (its lifelong rounds). PPO
learns the task alone, with

- ``"PPO-MLP"``: ``PPO("MlpPolicy", env)``, SB3's defaults (two hidden layers of 64 units);
- ``"PPO-linear"``: ``PPO("MlpPolicy", env, policy_kwargs=dict(net_arch=[]))``, a linear Gaussian policy (and a
  linear value function) like ours;

both with SB3's default PPO hyperparameters (``n_steps=2048``, ``batch_size=64``, 10 epochs, ``gamma=0.99``) on a
``VecNormalize`` env (observations and rewards normalised, as rl-zoo3 does for continuous control: the benchmark's
returns span −10 … −10⁵, which the default value function cannot fit otherwise). PPO is evaluated every
``n_steps`` steps on 100 start states of the task with its deterministic (mean) action, on the raw rewards.

Reported per task, on the same 100 start states: the return of our transferred policy θ_t = Ψ_g L s_t with the
mean action (``ours_theta``), of the zero policy standard PG starts from, of PPO after the lifelong run's budget
(linear interpolation of the evaluations around it), and the steps PPO needs to first reach ``ours_theta`` (up to
``--max-steps``; ``inf`` when it never does). Writes ``ppo.csv`` (one row per seed and task), ``ppo_summary.csv``
(per domain), ``ppo_curves.csv`` (PPO's evaluations) and ``ppo.md``. Each finished seed is kept in
``OUT/seeds/ppo_<seed>.json`` (with the settings it ran with), so an interrupted run continues where it stopped.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import json
import multiprocessing
import pathlib
import sys
import time
from typing import Any

import numpy as np

from sb3_xdomain.experiments.config import hyperparams_of, load_config, make_protocol
from sb3_xdomain.experiments.protocol import learn_until_all_seen, make_model
from sb3_xdomain.experiments.results import write_csv_atomic, write_text_atomic

PPO_VARIANTS: dict[str, dict[str, Any]] = {"PPO-MLP": {}, "PPO-linear": {"net_arch": []}}
N_EVAL = 100


def batch_return(env: Any, act: Any, n: int = N_EVAL, seed: int = 12345) -> float:
    """Mean return of ``act(observations) -> actions`` over ``n`` start states (batched simulator)."""
    system = env.unwrapped
    observation = system.batch_reset(n, np.random.default_rng(seed))
    total = np.zeros(n)
    for _ in range(system.horizon):
        observation, reward, _ = system.batch_step(observation, act(observation))
        total += reward
    return float(total.mean())


def run_task_ppo(
    spec: Any, variant: str, budget: int, max_steps: int, seed: int, normalize: bool = True
) -> list[tuple[int, float]]:
    """PPO on one task; its evaluations ``[(steps, mean return), ...]`` from 0 to ``max_steps``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    venv: Any = DummyVecEnv([spec.make])
    if normalize:
        venv = VecNormalize(venv, norm_obs=True, norm_reward=True)
    venv.seed(seed)
    model = PPO("MlpPolicy", venv, policy_kwargs=dict(PPO_VARIANTS[variant]), seed=seed, device="cpu", verbose=0)
    eval_env = spec.make()

    def act(observation: np.ndarray) -> np.ndarray:
        obs = venv.normalize_obs(observation) if normalize else observation
        action, _ = model.predict(obs.astype(np.float32), deterministic=True)
        return np.asarray(action, dtype=np.float64)

    history = [(0, batch_return(eval_env, act))]
    while model.num_timesteps < max_steps:
        model.learn(model.n_steps, reset_num_timesteps=False)
        history.append((int(model.num_timesteps), batch_return(eval_env, act)))
    eval_env.close()
    venv.close()
    return history


def at_budget(history: list[tuple[int, float]], budget: int) -> float:
    steps, returns = np.array([h[0] for h in history]), np.array([h[1] for h in history])
    return float(np.interp(budget, steps, returns))


def steps_to_reach(history: list[tuple[int, float]], target: float) -> float:
    for steps, value in history:
        if value >= target:
            return float(steps)
    return float("inf")


def run_seed(seed: int, config: dict[str, Any], tasks_per_domain: int, max_steps: int) -> dict[str, Any]:
    """Lifelong CrossDomainPGELLA on the seed's suite, then PPO on the chosen tasks."""
    from sb3_xdomain.common.suites import make_suite_stream
    from sb3_xdomain.experiments.reproduce import _limit_threads

    _limit_threads()
    start = time.perf_counter()
    protocol = make_protocol(config)
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=protocol.tasks_per_domain,
                               domains=protocol.domains, order="random", order_seed=seed, horizon=protocol.horizon)
    model = make_model("CrossDomainPGELLA", stream, hyperparams_of(config), protocol, seed)
    learn_until_all_seen(model, protocol)
    round_steps = protocol.n_trajectories * protocol.horizon
    specs = {spec.name: spec for spec in _suite_specs(seed, protocol)}
    rows, curves = [], []
    for domain in protocol.domains:
        for index in range(tasks_per_domain):
            name = f"{domain}-{index}"
            task = stream.task(name)
            theta = model.transferred_weights(name)
            env = task.env
            ours = batch_return(env, lambda x, theta=theta: x @ theta.T)
            n_a = theta.shape[0]
            zero = batch_return(env, lambda x, n_a=n_a: np.zeros((x.shape[0], n_a)))
            budget = int(model.knowledge.visits[name] * round_steps)
            row: dict[str, Any] = {"seed": seed, "domain": domain, "task": name, "steps_given": budget,
                                   "ours_theta": ours, "zero_policy": zero}
            for variant in PPO_VARIANTS:
                tic = time.perf_counter()
                history = run_task_ppo(specs[name], variant, budget, max(max_steps, budget), seed)
                print(f"seed {seed} {name} {variant}: {history[-1][0]} steps in {time.perf_counter() - tic:.0f} s",
                      file=sys.stderr, flush=True)
                row[f"{variant}_at_budget"] = at_budget(history, budget)
                row[f"{variant}_steps_to_ours"] = steps_to_reach(history, ours)
                row[f"{variant}_final"] = history[-1][1]
                curves += [(seed, name, variant, steps, value) for steps, value in history]
            rows.append(row)
    return {"rows": rows, "curves": curves, "wall_time": time.perf_counter() - start}


def _suite_specs(seed: int, protocol: Any) -> list[Any]:
    from sb3_xdomain.envs import make_paper_suite

    specs = make_paper_suite(seed=seed, tasks_per_domain=protocol.tasks_per_domain, domains=protocol.domains)
    return [type(s)(s.name, s.domain, s.env_id, {**s.kwargs, "horizon": protocol.horizon}) for s in specs]


def summarise(rows: list[dict[str, Any]]) -> tuple[list[tuple[Any, ...]], str]:
    """Per-domain means (returns) and medians (steps), and the markdown table."""
    header = ("domain", "n", "steps_given", "zero_policy", "ours_theta", "PPO-MLP_at_budget", "PPO-linear_at_budget",
              "PPO-MLP_steps_to_ours_median", "PPO-MLP_reached", "PPO-linear_steps_to_ours_median",
              "PPO-linear_reached")
    table, lines = [], [
        "| domain | tasks | steps given (mean) | zero policy | ours θ_t | PPO-MLP at budget | PPO-linear at budget "
        "| PPO-MLP steps to ours (median, reached) | PPO-linear steps to ours (median, reached) |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for domain in dict.fromkeys(r["domain"] for r in rows):
        sel = [r for r in rows if r["domain"] == domain]

        def mean(key: str, sel: list[dict[str, Any]] = sel) -> float:
            return float(np.mean([r[key] for r in sel]))

        out: list[Any] = [domain, len(sel), mean("steps_given"), mean("zero_policy"), mean("ours_theta"),
                          mean("PPO-MLP_at_budget"), mean("PPO-linear_at_budget")]
        cells = []
        for variant in PPO_VARIANTS:
            steps = np.array([r[f"{variant}_steps_to_ours"] for r in sel])
            reached = int(np.isfinite(steps).sum())
            median = float(np.median(steps))
            out += [median, reached]
            cells.append(f"{median:,.0f} ({reached}/{len(sel)})" if np.isfinite(median) else f"> max ({reached}/"
                         f"{len(sel)})")
        table.append(tuple(out))
        lines.append(f"| {domain} | {len(sel)} | {out[2]:,.0f} | {out[3]:.0f} | {out[4]:.0f} | {out[5]:.0f} | "
                     f"{out[6]:.0f} | {cells[0]} | {cells[1]} |")
    return [header, *table], "\n".join(lines) + "\n"


def _seed_file(out: pathlib.Path, seed: int) -> pathlib.Path:
    return out / "seeds" / f"ppo_{seed}.json"


def _load_seed(out: pathlib.Path, seed: int, settings: dict[str, Any]) -> dict[str, Any] | None:
    """A finished seed's result, if it ran with the same settings (else it is redone)."""
    try:
        stored = json.loads(_seed_file(out, seed).read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if stored.get("settings") != json.loads(json.dumps(settings)):
        return None
    return stored["result"]


def _save_seed(out: pathlib.Path, seed: int, settings: dict[str, Any], result: dict[str, Any]) -> dict[str, Any]:
    """Keep a finished seed (written atomically); returns it as it will be read back (tuples become lists)."""
    path = _seed_file(out, seed)
    write_text_atomic(path, json.dumps({"settings": settings, "result": result}))
    return json.loads(path.read_text())["result"]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.compare_ppo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--seed-offset", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", required=True)
    parser.add_argument("--hyperparams", default=None)
    parser.add_argument("--tasks-per-domain", type=int, default=1, help="Tasks of each domain PPO learns.")
    parser.add_argument("--max-steps", type=int, default=100_000, help="PPO's steps per task (at least the budget).")
    parser.add_argument("--domains", nargs="+", default=None, help="Shorten the protocol (tests): these domains.")
    parser.add_argument("--n-trajectories", type=int, default=None, help="Shorten the protocol (tests).")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    config = load_config(args.hyperparams)
    for key, value in (("domains", args.domains), ("n_trajectories", args.n_trajectories)):
        if value is not None:
            config["protocol"][key] = value
    seeds = list(range(args.seed_offset, args.seed_offset + args.seeds))
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    settings = {"hyperparams": hyperparams_of(config), "protocol": config["protocol"],
                "tasks_per_domain": args.tasks_per_domain, "max_steps": args.max_steps}
    cached = {seed: _load_seed(out, seed, settings) for seed in seeds}
    todo = [seed for seed in seeds if cached[seed] is None]
    if len(todo) < len(seeds):
        print(f"Reusing {len(seeds) - len(todo)} cached seed(s) from {out / 'seeds'}.", file=sys.stderr)
    if args.jobs <= 1:
        for seed in todo:
            cached[seed] = _save_seed(out, seed, settings, run_seed(seed, config, args.tasks_per_domain,
                                                                    args.max_steps))
    else:
        context = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
            futures = {pool.submit(run_seed, seed, config, args.tasks_per_domain, args.max_steps): seed
                       for seed in todo}
            for future in concurrent.futures.as_completed(futures):
                cached[futures[future]] = _save_seed(out, futures[future], settings, future.result())
    results = [cached[seed] for seed in seeds]
    rows = [row for result in results for row in result["rows"]]
    keys = list(rows[0])
    write_csv_atomic(out / "ppo.csv", keys, [[row[k] for k in keys] for row in rows])
    write_csv_atomic(out / "ppo_curves.csv", ("seed", "task", "variant", "steps", "mean_return"),
                     [c for result in results for c in result["curves"]])
    table, markdown = summarise(rows)
    write_csv_atomic(out / "ppo_summary.csv", table[0], table[1:])
    (out / "ppo.md").write_text(markdown)
    info = {"seeds": seeds, "tasks_per_domain": args.tasks_per_domain, "max_steps": args.max_steps,
            "hyperparams": hyperparams_of(config), "wall_time_s": time.perf_counter() - start}
    (out / "ppo_run.json").write_text(json.dumps(info, indent=2))
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
