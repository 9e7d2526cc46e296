"""
Deprecated: use ``python -m sb3_xdomain.experiments.compare`` (PPO-MLP, PPO-linear and ARS against the lifelong
learner, mean-action and stochastic returns, paired differences; ``docs/compare.md``).

    python -m sb3_xdomain.experiments.compare_ppo --seeds 3 --jobs 2 --out /tmp/ppo

This alias warns (``DeprecationWarning``) and runs :mod:`sb3_xdomain.experiments.compare` with the same flags and,
unless ``--methods`` is given, ``--methods CrossDomainPGELLA PPO-MLP PPO-linear`` (the methods it compared), so
``OUT`` gets that command's files and its cache. It also writes the files it wrote before, from the same runs:
``ppo.csv`` (one row per seed and task: ``steps_given`` (the budget), ``ours_theta`` (θ_t's mean-action return),
``zero_policy``, and per PPO variant ``<variant>_at_budget``, ``<variant>_steps_to_ours``, ``<variant>_final``),
``ppo_curves.csv``, ``ppo_summary.csv`` (per domain), ``ppo.md`` and ``ppo_run.json``. Two things changed: PPO's
return at the budget is its last evaluation at or before the budget (it used to be interpolated between the two
around it), and the runs are cached in ``OUT/seeds/compare_*.json`` (the old ``ppo_<seed>.json`` are not read).
"""

from __future__ import annotations

import json
import pathlib
import sys
import warnings
from typing import Any

import numpy as np

from sb3_xdomain.experiments import compare
from sb3_xdomain.experiments.compare import N_EVAL, batch_return, steps_to_reach  # noqa: F401 (the old names)
from sb3_xdomain.experiments.results import write_csv_atomic, write_text_atomic

PPO_VARIANTS: tuple[str, ...] = ("PPO-MLP", "PPO-linear")
LEGACY_METHODS: tuple[str, ...] = (compare.LIFELONG, *PPO_VARIANTS)


def legacy_rows(comparison: compare.Comparison, max_steps: int) -> list[dict[str, Any]]:
    """The rows of the old ``ppo.csv`` (one per seed and task), from the comparison's mean-action returns."""
    records = {(r["seed"], r["task"], r["method"]): r for r in comparison.records()}
    rows = []
    for (seed, task, method), record in records.items():
        if method != compare.LIFELONG:
            continue
        ours = record["mean_action"]
        row: dict[str, Any] = {"seed": seed, "domain": record["domain"], "task": task, "steps_given": record["budget"],
                               "ours_theta": ours, "zero_policy": record["history"][0][1]}
        for variant in PPO_VARIANTS:
            if (seed, task, variant) not in records:
                continue
            ppo = records[seed, task, variant]
            row[f"{variant}_at_budget"] = ppo["mean_action"]
            row[f"{variant}_steps_to_ours"] = steps_to_reach(ppo["history"], ours, max(max_steps, record["budget"]))
            row[f"{variant}_final"] = ppo["history"][-1][1]
        rows.append(row)
    return rows


def legacy_summary(rows: list[dict[str, Any]]) -> tuple[list[tuple[Any, ...]], str]:
    """Per-domain means (returns) and medians (steps) of the old ``ppo_summary.csv``, and the ``ppo.md`` table."""
    variants = [v for v in PPO_VARIANTS if f"{v}_at_budget" in rows[0]]
    header = ["domain", "n", "steps_given", "zero_policy", "ours_theta", *(f"{v}_at_budget" for v in variants)]
    for variant in variants:
        header += [f"{variant}_steps_to_ours_median", f"{variant}_reached"]
    lines = ["| domain | tasks | steps given (mean) | zero policy | ours θ_t | "
             + " | ".join(f"{v} at budget" for v in variants) + " | "
             + " | ".join(f"{v} steps to ours (median, reached)" for v in variants) + " |",
             "|---|" + "---|" * (4 + 2 * len(variants))]
    table = []
    for domain in dict.fromkeys(r["domain"] for r in rows):
        sel = [r for r in rows if r["domain"] == domain]
        out: list[Any] = [domain, len(sel), *(float(np.mean([r[k] for r in sel])) for k in header[2:5 + len(variants)])]
        cells = []
        for variant in variants:
            steps = np.array([r[f"{variant}_steps_to_ours"] for r in sel])
            median, reached = float(np.median(steps)), int(np.isfinite(steps).sum())
            out += [median, reached]
            cells.append(f"{median:,.0f} ({reached}/{len(sel)})" if np.isfinite(median) else
                         f"> max ({reached}/{len(sel)})")
        table.append(tuple(out))
        lines.append(f"| {domain} | {len(sel)} | {out[2]:,.0f} | " + " | ".join(f"{v:.0f}" for v in out[3:5 + len(
            variants)]) + " | " + " | ".join(cells) + " |")
    return [tuple(header), *table], "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Entry point of the deprecated ``python -m sb3_xdomain.experiments.compare_ppo``."""
    warnings.warn("python -m sb3_xdomain.experiments.compare_ppo is deprecated: use python -m "
                  "sb3_xdomain.experiments.compare (it also runs ARS; add --methods to choose).", DeprecationWarning,
                  stacklevel=2)
    argv = list(sys.argv[1:] if argv is None else argv)
    if not any(item == "--methods" or item.startswith("--methods=") for item in argv):
        argv += ["--methods", *LEGACY_METHODS]
    if not any(item.startswith(("--tasks", "--tasks-per-domain")) for item in argv):
        argv += ["--tasks", "first"]  # what it compared: the first task of each domain
    args = compare.make_parser(prog="python -m sb3_xdomain.experiments.compare_ppo").parse_args(argv)
    try:
        comparison = compare.run(args)
    except KeyboardInterrupt:
        print("Interrupted: finished runs are cached; run the same command again to continue.", file=sys.stderr)
        return 130
    out = pathlib.Path(args.out)
    rows = legacy_rows(comparison, args.max_steps)
    keys = list(rows[0])
    write_csv_atomic(out / "ppo.csv", keys, [[row.get(k, "") for k in keys] for row in rows])
    write_csv_atomic(out / "ppo_curves.csv", ("seed", "task", "variant", "steps", "mean_return"),
                     [(r["seed"], r["task"], r["method"], h[0], h[1]) for r in comparison.records()
                      if r["method"] in PPO_VARIANTS for h in r["history"]])
    table, markdown = legacy_summary(rows)
    write_csv_atomic(out / "ppo_summary.csv", table[0], table[1:])
    write_text_atomic(out / "ppo.md", markdown)
    write_text_atomic(out / "ppo_run.json", json.dumps(json.loads((out / "run.json").read_text()), indent=2))
    print(markdown)
    return 0


if __name__ == "__main__":
    sys.exit(main())
