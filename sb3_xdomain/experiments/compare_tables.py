"""The comparison's tables: per domain and method the return at every budget, steps to reach, paired differences.

What :mod:`sb3_xdomain.experiments.compare` computes, summarised: ``compare.csv``, ``compare_stochastic.csv``,
``steps_to_reach.csv``, ``paired.csv``, ``history.csv`` and ``summary.md``.
"""

from __future__ import annotations

import pathlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sb3_xdomain.experiments.results import t_interval, write_csv_atomic, write_text_atomic

#: The lifelong learner; it always runs (its lifelong phase sets the budgets).
LIFELONG = "CrossDomainPGELLA"
#: The other lifelong learner: PG-ELLA, one knowledge base per domain, through the same stream (the same budgets).
PGELLA = "PGELLA"
#: The single-task learners with their libraries' defaults, and their settings (PPO: ``policy_kwargs``).
BASELINES: dict[str, dict[str, Any]] = {"PPO-MLP": {}, "PPO-linear": {"net_arch": []}, "ARS": {}}
#: The single-task learners tuned per domain: method → the rl-zoo3 algorithm of ``hyperparams/<algo>.yml``.
TUNED: dict[str, str] = {"ARS-tuned": "ars", "PPO-tuned": "ppo", "SAC-tuned": "sac", "TD3-tuned": "td3",
                         "TRPO-tuned": "trpo"}
#: The references every return is measured against: the limit of a linear policy and the zero policy. They
#: learn nothing (no steps to reach anything): they are reported at the budget and in the paired differences.
CEILING, ZERO = "Ceiling", "Zero"
REFERENCES: tuple[str, ...] = (CEILING, ZERO)
METHODS: tuple[str, ...] = (LIFELONG, PGELLA, *TUNED, "ARS", "PPO-MLP", "PPO-linear", *REFERENCES)
#: The methods run by default: those with a tuned file (``hyperparams/{ars,ppo,trpo}.yml``; SAC and TD3 need their
#: file first, ``docs/results.md``) and the untuned ones a user would try first.
DEFAULT_METHODS: tuple[str, ...] = (LIFELONG, PGELLA, "ARS-tuned", "PPO-tuned", "TRPO-tuned", "ARS", "PPO-MLP",
                                    *REFERENCES)
#: How each policy is evaluated: its mean action, and a draw from the policy it explores with.
MODES: tuple[str, ...] = ("mean_action", "stochastic")
#: Start states of every evaluation (seed of their generator), and the seed of the stochastic policies' noise.
N_EVAL, EVAL_SEED, NOISE_SEED = 100, 12345, 54321
PACKAGES = ("sb3-xdomain", "stable-baselines3", "sb3-contrib", "gymnasium", "numpy", "scipy", "torch")
#: Changes when what a cached result holds changes.
CACHE_VERSION = 1

COMPARE_HEADER = ("domain", "method", "steps", "return_mean", "ci_low", "ci_high", "n_seeds")
STEPS_HEADER = ("domain", "method", "target_method", "median_steps", "n_reached", "n_seeds")
PAIRED_HEADER = ("domain", "comparison", "mode", "mean", "ci_low", "ci_high", "n_seeds")
HISTORY_HEADER = ("seed", "domain", "task", "method", "steps", "return_mean_action", "return_stochastic")
FRACTION_HEADER = ("domain", "method", "fraction_mean", "ci_low", "ci_high", "n_seeds")
STREAM_HEADER = ("domain", "task_index", "method", "steps", "return_mean", "ci_low", "ci_high", "n_seeds")
STREAM_STEPS_HEADER = ("domain", "task_index", "method", "target_method", "median_steps", "median_ratio", "n_reached",
                       "n_runs")


def value_at(history: Sequence[Sequence[float]], steps: float, column: int = 1) -> float:
    """The last evaluation at or before ``steps`` (the policy the method had then); ``history`` is sorted."""
    value = float("nan")
    for row in history:
        if row[0] > steps:
            break
        value = float(row[column])
    return value


def steps_to_reach(history: Sequence[Sequence[float]], target: float, limit: float, column: int = 1) -> float:
    """The first evaluation's steps (at most ``limit``) whose return is at least ``target``; ``inf`` if none."""
    for row in history:
        if row[0] > limit:
            break
        if row[column] >= target:
            return float(row[0])
    return float("inf")


# ---------------------------------------------------------------------------------------------------- runs
@dataclass
class Comparison:
    """
    What a run of the command computed (or read from its cache).

    :param seeds: The seeds.
    :param methods: The methods reported, in order.
    :param lifelong: Per seed, :func:`run_lifelong`'s result.
    :param baselines: Per (seed, method), :func:`run_baseline`'s result.
    :param computed: The runs computed by this invocation (``"<method>_<seed>"``); ``reused``: read from the cache.
    """

    seeds: list[int]
    methods: list[str]
    lifelong: dict[int, dict[str, Any]] = field(default_factory=dict)
    baselines: dict[tuple[int, str], dict[str, Any]] = field(default_factory=dict)
    computed: list[str] = field(default_factory=list)
    reused: list[str] = field(default_factory=list)

    def records(self) -> list[dict[str, Any]]:
        """One record per seed, task and method: its budget, its history and its returns at the budget."""
        out = []
        for seed in self.seeds:
            lifelong = {task["task"]: task for task in self.lifelong[seed]["tasks"]}
            for method in self.methods:
                if method == LIFELONG:
                    tasks = list(lifelong.values())
                elif method == ZERO:  # the first score of the lifelong history: θ = 0, before any sample
                    tasks = [{**task, "history": task["history"][:1]} for task in lifelong.values()]
                else:
                    tasks = self.baselines[seed, method]["tasks"]
                for task in tasks:
                    budget = int(lifelong[task["task"]]["budget"])
                    history = task["history"]
                    out.append({"seed": seed, "domain": task["domain"], "task": task["task"],
                                "task_index": task_index(task["task"]), "method": method, "budget": budget,
                                "history": history,
                                **{mode: value_at(history, budget, 1 + m) for m, mode in enumerate(MODES)}})
        return out


def task_index(name: str) -> int:
    """A task's position within its domain, from its suite name (``"CP-2"`` → 2; 0 is a domain's first task)."""
    return int(name.rsplit("-", 1)[1])


# ---------------------------------------------------------------------------------------------------- outputs
def _per_seed(records: list[dict[str, Any]], seeds: list[int], value: Callable[[dict[str, Any]], float]) -> np.ndarray:
    """Each seed's mean of ``value`` over its records (NaN for a seed without any)."""
    out = []
    for seed in seeds:
        values = [value(r) for r in records if r["seed"] == seed]
        out.append(float(np.mean(values)) if values else float("nan"))
    return np.array(out)


def _learners(methods: Sequence[str]) -> list[str]:
    """The methods that learn from samples (the references have no steps to reach anything)."""
    return [m for m in methods if m not in REFERENCES]


def _fraction(record: dict[str, Any], index: dict[tuple[int, str, str], dict[str, Any]], mode: str) -> float:
    """A record's return as the fraction of the way from the zero policy to the limit (both on its task)."""
    zero = index[record["seed"], record["task"], ZERO][mode]
    ceiling = index[record["seed"], record["task"], CEILING][mode]
    return float((record[mode] - zero) / (ceiling - zero))


def summary_rows(comparison: Comparison, max_steps: int) -> dict[str, list[tuple[Any, ...]]]:
    """The rows of every output table: ``{"compare", "compare_stochastic", "steps_to_reach",
    "steps_to_reach_stochastic", "paired", "fraction", "compare_stream", "steps_to_reach_stream"}``."""
    records, seeds, methods = comparison.records(), comparison.seeds, comparison.methods
    tables: dict[str, list[tuple[Any, ...]]] = {name: [] for name in ("compare", "compare_stochastic",
                                                                     "steps_to_reach", "steps_to_reach_stochastic",
                                                                     "paired", "fraction")}
    domains = list(dict.fromkeys(r["domain"] for r in records))
    index = {(r["seed"], r["task"], r["method"]): r for r in records}
    learners = _learners(methods)
    for domain in domains:
        sel = {m: [r for r in records if r["domain"] == domain and r["method"] == m] for m in methods}
        steps = round(float(np.nanmean(_per_seed(sel[LIFELONG], seeds, lambda r: r["budget"]))))
        for m_index, mode in enumerate(MODES):
            suffix = "" if mode == "mean_action" else "_stochastic"
            for method in methods:
                values = _per_seed(sel[method], seeds, lambda r, mode=mode: r[mode])
                mean, low, high = t_interval(values)
                tables["compare" + suffix].append((domain, method, steps, float(mean), float(low), float(high),
                                                   int(np.isfinite(values).sum())))
            for method in learners:
                for target in learners:
                    if target == method:
                        continue
                    reached = np.array([steps_to_reach(r["history"], index[r["seed"], r["task"], target][mode],
                                                       max(max_steps, r["budget"]), 1 + m_index)
                                        for r in sel[method]])
                    median = float(np.median(reached)) if len(reached) else float("nan")
                    tables["steps_to_reach" + suffix].append((domain, method, target, median,
                                                              int(np.isfinite(reached).sum()), len(seeds)))
            for method in methods:
                if method == LIFELONG:
                    continue
                differences = _per_seed(sel[LIFELONG], seeds, lambda r, mode=mode, method=method: r[mode] - index[
                    r["seed"], r["task"], method][mode])
                mean, low, high = t_interval(differences)
                tables["paired"].append((domain, f"{LIFELONG}-{method}", mode, float(mean), float(low), float(high),
                                         int(np.isfinite(differences).sum())))
        if CEILING in methods and ZERO in methods:
            for method in methods:
                fractions = _per_seed(sel[method], seeds, lambda r: _fraction(r, index, "mean_action"))
                mean, low, high = t_interval(fractions)
                tables["fraction"].append((domain, method, float(mean), float(low), float(high),
                                           int(np.isfinite(fractions).sum())))
    tables.update(stream_rows(comparison, records, index, max_steps))
    return tables


def stream_rows(comparison: Comparison, records: list[dict[str, Any]],
                index: dict[tuple[int, str, str], dict[str, Any]], max_steps: int) -> dict[str, list[tuple[Any, ...]]]:
    """
    Per domain and task position (``task_index``) within it: every method's mean-action return at the task's
    budget (``compare_stream``), and the steps each method needs to reach the lifelong learner's return there,
    also as a multiple of the lifelong learner's own steps on the task (``steps_to_reach_stream``).
    """
    seeds, methods = comparison.seeds, comparison.methods
    compare, reach = [], []
    positions = list(dict.fromkeys((r["domain"], r["task_index"]) for r in records))
    for domain, position in positions:
        sel = {m: [r for r in records if r["domain"] == domain and r["task_index"] == position and r["method"] == m]
               for m in methods}
        steps = round(float(np.nanmean(_per_seed(sel[LIFELONG], seeds, lambda r: r["budget"]))))
        for method in methods:
            values = _per_seed(sel[method], seeds, lambda r: r["mean_action"])
            mean, low, high = t_interval(values)
            compare.append((domain, position, method, steps, float(mean), float(low), float(high),
                            int(np.isfinite(values).sum())))
        for method in _learners(methods):
            if method == LIFELONG:
                continue
            reached = np.array([steps_to_reach(r["history"], index[r["seed"], r["task"], LIFELONG]["mean_action"],
                                               max(max_steps, r["budget"])) for r in sel[method]])
            ratios = reached / np.array([max(r["budget"], 1) for r in sel[method]])
            median = float(np.median(reached)) if len(reached) else float("nan")
            ratio = float(np.median(ratios)) if len(ratios) else float("nan")
            reach.append((domain, position, method, LIFELONG, median, ratio, int(np.isfinite(reached).sum()),
                          len(reached)))
    return {"compare_stream": compare, "steps_to_reach_stream": reach}


def _cell(mean: float, low: float, high: float) -> str:
    if not np.isfinite(low):
        return f"{mean:.0f}"
    return f"{mean:.0f} [{low:.0f}, {high:.0f}]"


def _steps_cell(median: float, reached: int, n: int) -> str:
    return f"{median:,.0f} ({reached}/{n})" if np.isfinite(median) else f"never ({reached}/{n})"


def summary_markdown(tables: dict[str, list[tuple[Any, ...]]], comparison: Comparison, max_steps: int) -> str:
    """The tables of ``compare.md``, each labelled with the policy it evaluates (mean action or stochastic)."""
    methods, n_seeds, records = comparison.methods, len(comparison.seeds), comparison.records()
    runs: dict[tuple[str, str], int] = {}
    for record in records:
        runs[record["domain"], record["method"]] = runs.get((record["domain"], record["method"]), 0) + 1
    n_runs = len(records) // max(len(methods), 1)
    lines = [f"# Comparison at the same environment steps per task ({n_seeds} seed(s), {n_runs} task run(s) per "
             "method)", "",
             "Returns on 100 fixed start states of each task; mean [95 % Student-t CI] over seeds. Steps: the "
             "lifelong run's budget of the task (visits × N × M), mean over seeds. ARS's policy is deterministic "
             "(its stochastic return is its mean-action return).", ""]
    labels = {"mean_action": "mean action", "stochastic": "stochastic policy"}
    for mode, key in (("mean_action", "compare"), ("stochastic", "compare_stochastic")):
        lines += [f"## Return at the budget — {labels[mode]} ({mode})", "",
                  "| domain | steps | " + " | ".join(methods) + " |", "|---|---:|" + "---:|" * len(methods)]
        rows = tables[key]
        for domain in dict.fromkeys(r[0] for r in rows):
            cells = {r[1]: _cell(r[3], r[4], r[5]) for r in rows if r[0] == domain}
            steps = next(r[2] for r in rows if r[0] == domain)
            lines.append(f"| {domain} | {steps:,} | " + " | ".join(cells[m] for m in methods) + " |")
        lines.append("")
    lines += ["## Paired difference CrossDomainPGELLA − method at the budget (same seed and task)", "",
              "| domain | comparison | mean action | stochastic |", "|---|---|---:|---:|"]
    paired: dict[tuple[str, str], dict[str, str]] = {}
    for domain, comparison_name, mode, mean, low, high, _ in tables["paired"]:
        paired.setdefault((domain, comparison_name), {})[mode] = _cell(mean, low, high)
    for (domain, comparison_name), cells in paired.items():
        lines.append(f"| {domain} | {comparison_name} | {cells['mean_action']} | {cells['stochastic']} |")
    lines.append("")
    learners = _learners(methods)
    for mode, key in (("mean_action", "steps_to_reach"), ("stochastic", "steps_to_reach_stochastic")):
        lines += [f"## Steps to reach the target's return at the budget — {labels[mode]} ({mode})", "",
                  f"Median over task runs (reached / runs), up to max(--max-steps = {max_steps:,}, budget); rows: "
                  "the method, columns: the target method.", "",
                  "| domain | method | " + " | ".join(learners) + " |", "|---|---|" + "---:|" * len(learners)]
        rows = tables[key]
        for domain in dict.fromkeys(r[0] for r in rows):
            for method in learners:
                cells = {r[2]: _steps_cell(r[3], r[4], runs[domain, method]) for r in rows
                         if r[0] == domain and r[1] == method}
                lines.append(f"| {domain} | {method} | " + " | ".join(cells.get(t, "—") for t in learners) + " |")
        lines.append("")
    return "\n".join(lines + _fraction_and_stream_markdown(tables, methods))


def _fraction_and_stream_markdown(tables: dict[str, list[tuple[Any, ...]]], methods: Sequence[str]) -> list[str]:
    """The fraction of the limit per domain, and the return per task position (``--tasks all``)."""
    lines: list[str] = []
    if tables["fraction"]:
        lines += ["## Fraction of the way from the zero policy to the limit (mean action, at the budget)", "",
                  "Per task (R − R_zero) / (R_ceiling − R_zero); per seed the mean over its tasks; mean [95 % CI].",
                  "", "| domain | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
        for domain in dict.fromkeys(r[0] for r in tables["fraction"]):
            cells = {r[1]: f"{100 * r[2]:.0f} %" + (f" [{100 * r[3]:.0f}, {100 * r[4]:.0f}]"
                                                     if np.isfinite(r[3]) else "")
                     for r in tables["fraction"] if r[0] == domain}
            lines.append(f"| {domain} | " + " | ".join(cells[m] for m in methods) + " |")
        lines.append("")
    lines += ["## Every task of the stream: return at the task's budget (mean action)", "",
              "Per domain and position of the task in its domain (0: the domain's first task), mean [95 % CI] over "
              "seeds; steps: the lifelong learner's own steps on the task.", "",
              "| domain | task | steps | " + " | ".join(methods) + " |", "|---|---:|---:|" + "---:|" * len(methods)]
    for domain, position in dict.fromkeys((r[0], r[1]) for r in tables["compare_stream"]):
        rows = [r for r in tables["compare_stream"] if r[0] == domain and r[1] == position]
        cells = {r[2]: _cell(r[4], r[5], r[6]) for r in rows}
        lines.append(f"| {domain} | {position} | {rows[0][3]:,} | " + " | ".join(cells[m] for m in methods) + " |")
    return [*lines, ""]


def write_outputs(out: pathlib.Path, comparison: Comparison, max_steps: int) -> dict[str, list[tuple[Any, ...]]]:
    """Write the csv files and ``compare.md`` of a comparison; returns the tables."""
    tables = summary_rows(comparison, max_steps)
    write_csv_atomic(out / "compare.csv", COMPARE_HEADER, tables["compare"])
    write_csv_atomic(out / "compare_stochastic.csv", COMPARE_HEADER, tables["compare_stochastic"])
    write_csv_atomic(out / "steps_to_reach.csv", STEPS_HEADER, tables["steps_to_reach"])
    write_csv_atomic(out / "steps_to_reach_stochastic.csv", STEPS_HEADER, tables["steps_to_reach_stochastic"])
    write_csv_atomic(out / "paired.csv", PAIRED_HEADER, tables["paired"])
    write_csv_atomic(out / "compare_stream.csv", STREAM_HEADER, tables["compare_stream"])
    write_csv_atomic(out / "steps_to_reach_stream.csv", STREAM_STEPS_HEADER, tables["steps_to_reach_stream"])
    if tables["fraction"]:
        write_csv_atomic(out / "fraction.csv", FRACTION_HEADER, tables["fraction"])
    write_csv_atomic(out / "histories.csv", HISTORY_HEADER,
                     [(r["seed"], r["domain"], r["task"], r["method"], *row)
                      for r in comparison.records() for row in r["history"]])
    write_text_atomic(out / "compare.md", summary_markdown(tables, comparison, max_steps))
    return tables


