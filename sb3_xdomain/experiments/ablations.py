"""
What was tried where the paper's ordering did not hold: one-at-a-time changes of ``hyperparams/reproduce.yml``.

    python -m sb3_xdomain.experiments.ablations --seeds 10 --jobs 2 --out /tmp/ablations

Each variant is one run of :mod:`sb3_xdomain.experiments.reproduce` (``--seeds``, ``--eval-iterations 50`` by
default and r more for Figure 3, ``--no-plots``) in ``OUT/<variant>``, so the variants are resumable and cached
like the reproduction itself; the tables are then read from the seeds' results and written to ``OUT/ablations.md`` and
``OUT/ablations.csv``:

- Figure 2 variants: the jumpstart over PG (95 % t-interval over seeds) per domain, and its mean over the six
  domains, of CrossDomainPGELLA and of the paired difference CrossDomainPGELLA − PGELLA (the same seed's suite,
  order and noise). ``chosen`` also trains PG through the lifelong rounds (``PG-lifelong``: the same data as the
  lifelong methods, no knowledge base), which separates the rounds of learning from the transfer.
- Figure 3 variants: the area under the first 50 iterations on the novel helicopter domain for CrossDomainPGELLA,
  PGELLA, PG, and "PG after r": PG's curve from iteration r on, where r is the number of lifelong rounds each novel
  task got (the same trajectories, spent on eNAC alone).

The seeds are the reported ones (0 … ``--seeds`` − 1): this is an analysis of the reported configuration, not a
search — no value found here replaces one in ``hyperparams/reproduce.yml`` (the search uses other seeds, see
:mod:`sb3_xdomain.experiments.tune`).
"""

from __future__ import annotations

import argparse
import glob
import pathlib
import sys
import time
from typing import Any

import numpy as np

from sb3_xdomain.envs import DOMAINS
from sb3_xdomain.experiments import reproduce
from sb3_xdomain.experiments.results import (
    AUC_ITERATIONS,
    auc_values,
    domain_curves,
    jumpstart_values,
    t_interval,
    write_csv_atomic,
)

CROSS = "CrossDomainPGELLA"
E3, E7 = "0.049787068367863944", "0.0009118819655545162"  # e^-3, e^-7 around the paper's mu = e^-5

#: name -> (figure, what is changed, extra ``reproduce`` arguments).
VARIANTS: dict[str, tuple[int, str, list[str]]] = {
    "chosen": (2, "hyperparams/reproduce.yml as reported", ["--pg-lifelong"]),
    "rollout_alpha": (2, "both: rollout_from=alpha", ["--set", "rollout_from=alpha"]),
    "cd_gradient": (2, "CD: update_rule=gradient (the paper's step)", ["--set", f"{CROSS}.update_rule=gradient"]),
    "cd_hessian_cost": (2, "CD: hessian_weighting=cost", ["--set", f"{CROSS}.hessian_weighting=cost"]),
    "cd_hessian_shifted": (2, "CD: hessian_weighting=shifted", ["--set", f"{CROSS}.hessian_weighting=shifted"]),
    "cd_psi_identity": (2, "CD: psi_init=identity", ["--set", f"{CROSS}.psi_init=identity"]),
    "cd_psi_random": (2, "CD: psi_init=random", ["--set", f"{CROSS}.psi_init=random"]),
    "cd_k1_d4": (2, "CD: k=1, d=4 (the authors' demo)",
                 ["--set", f"{CROSS}.n_components=1", "--set", f"{CROSS}.latent_dim=4"]),
    "cd_k7_d10": (2, "CD: k=7, d=10", ["--set", f"{CROSS}.n_components=7", "--set", f"{CROSS}.latent_dim=10"]),
    "pgella_k2": (2, "PG-ELLA: k=2 (CD's k)", ["--set", "PGELLA.n_components=2"]),
    "mu_e-3": (2, "both: mu1=mu2=mu3=e^-3",
               ["--set", f"mu1={E3}", "--set", f"{CROSS}.mu2={E3}", "--set", f"mu3={E3}"]),
    "mu_e-7": (2, "both: mu1=mu2=mu3=e^-7",
               ["--set", f"mu1={E7}", "--set", f"{CROSS}.mu2={E7}", "--set", f"mu3={E7}"]),
    "f3_chosen": (3, "hyperparams/reproduce.yml as reported", []),
    "f3_rounds3": (3, "3 lifelong rounds per novel task", ["--novel-rounds", "3"]),
    "f3_psi_identity": (3, "CD: psi_init=identity", ["--set", f"{CROSS}.psi_init=identity"]),
    "f3_psi_random": (3, "CD: psi_init=random", ["--set", f"{CROSS}.psi_init=random"]),
    "f3_k7_d10": (3, "CD: k=7, d=10", ["--set", f"{CROSS}.n_components=7", "--set", f"{CROSS}.latent_dim=10"]),
}


def _novel_rounds(extra: list[str]) -> int:
    return int(extra[extra.index("--novel-rounds") + 1]) if "--novel-rounds" in extra else 1


def _interval(values: np.ndarray, scale: float = 1.0, signed: bool = True) -> str:
    mean, low, high = (scale * float(v) for v in t_interval(values))
    form = "{:+.0f}" if signed else "{:.0f}"
    return f"{form.format(mean)} [{form.format(low)}, {form.format(high)}]"


def _load(out: pathlib.Path, figure: int) -> list[Any]:
    files = sorted(glob.glob(str(out / "seeds" / f"fig{figure}_*.npz")))
    results = [reproduce.load_seed(pathlib.Path(f)) for f in files]
    return [r for r in results if r is not None]


def figure2_rows(name: str, out: pathlib.Path) -> tuple[list[str], list[tuple[str, list[np.ndarray]]]]:
    """
    The domains, and ``(quantity, per-domain per-seed jumpstarts)`` for the methods the variant changes (all for
    ``chosen``) and for the paired gap CD − PG-ELLA.
    """
    per_domain = domain_curves(_load(out, 2))
    domains = [d for d in DOMAINS if d in per_domain]
    if name == "chosen":
        methods = [m for m in (CROSS, "PGELLA", "PG-lifelong") if m in per_domain[domains[0]]]
    elif name.startswith("cd_"):
        methods = [CROSS]
    elif name.startswith("pgella_"):
        methods = ["PGELLA"]
    else:
        methods = [CROSS, "PGELLA"]
    rows = [(m, [jumpstart_values(per_domain[d], m) for d in domains]) for m in methods]
    gap = [jumpstart_values(per_domain[d], CROSS) - jumpstart_values(per_domain[d], "PGELLA") for d in domains]
    rows.append(("CD − PG-ELLA", gap))
    return domains, rows


def figure3_row(name: str, out: pathlib.Path, rounds: int) -> tuple[int, dict[str, np.ndarray]]:
    """
    Per-seed area under the first iterations on the novel domain, with PG's curve shifted by ``rounds``; every
    quantity sums the same number of iterations (:data:`AUC_ITERATIONS`, fewer only in a shortened run).
    """
    curves = domain_curves(_load(out, 3))["HC"]
    n_iterations = min(AUC_ITERATIONS, curves["PG"].shape[1] - rounds)
    shifted = {"PG": curves["PG"][:, rounds:]}
    values = {m: auc_values(curves, m, n_iterations) for m in (CROSS, "PGELLA", "PG")}
    values[f"PG after {rounds}"] = auc_values(shifted, "PG", n_iterations)
    values["CD − PG-ELLA"] = values[CROSS] - values["PGELLA"]
    values[f"CD − PG after {rounds}"] = values[CROSS] - values[f"PG after {rounds}"]
    return n_iterations, values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sb3_xdomain.experiments.ablations", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--eval-iterations", type=int, default=AUC_ITERATIONS,
                        help="eNAC iterations of each curve (Figure 3 variants: r more, see the module docstring).")
    parser.add_argument("--out", required=True)
    parser.add_argument("--only", nargs="+", choices=list(VARIANTS), default=None, help="Run only these variants.")
    parser.add_argument("--extra", nargs=argparse.REMAINDER, default=[],
                        help="Arguments passed on to every reproduce run (tests: a shortened protocol).")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    out = pathlib.Path(args.out)
    names = args.only or list(VARIANTS)
    for name in names:
        figure, _, extra = VARIANTS[name]
        tic = time.perf_counter()
        # Figure 3 compares with PG shifted by r iterations: its curves need AUC_ITERATIONS + r iterations.
        iterations = args.eval_iterations if figure == 2 else args.eval_iterations + _novel_rounds(extra)
        code = reproduce.main(["--figure", str(figure), "--seeds", str(args.seeds), "--jobs", str(args.jobs),
                               "--eval-iterations", str(iterations), "--out", str(out / name),
                               "--no-plots", "--quiet", *extra, *args.extra])
        if code != 0:
            return code
        print(f"{name}: {time.perf_counter() - tic:.0f} s", file=sys.stderr, flush=True)

    table: list[tuple[Any, ...]] = []
    lines = [f"Figure 2 variants ({args.seeds} seeds, {args.eval_iterations} iterations): jumpstart over PG, % "
             "[95 % t-interval]"]
    header_domains: list[str] | None = None
    for name in names:
        figure, change, _ = VARIANTS[name]
        if figure != 2:
            continue
        domains, rows = figure2_rows(name, out / name)
        if header_domains is None:
            header_domains = domains
            lines += ["", "| variant | change | quantity | " + " | ".join(domains) + " | mean over domains |",
                      "|---|---|---|" + "---|" * (len(domains) + 1)]
        for quantity, per_domain in rows:
            mean = np.mean(per_domain, axis=0)
            cells = [_interval(v, 100) for v in per_domain]
            lines.append(f"| {name} | {change} | {quantity} | " + " | ".join(cells) + f" | {_interval(mean, 100)} |")
            for domain, values in zip((*domains, "mean"), (*per_domain, mean)):
                m, lo, hi = t_interval(values)
                table.append((2, name, quantity, domain, float(m), float(lo), float(hi), len(values)))
    lines += ["", f"Figure 3 variants ({args.seeds} seeds): area under the first iterations (n) on the novel "
              "helicopter domain [95 % t-interval]", "",
              "| variant | change | n | CD | PG-ELLA | PG | PG after r | CD − PG-ELLA | CD − PG after r |",
              "|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        figure, change, extra = VARIANTS[name]
        if figure != 3:
            continue
        rounds = _novel_rounds(extra)
        n_iterations, values = figure3_row(name, out / name, rounds)
        cells = [_interval(v) for v in values.values()]
        lines.append(f"| {name} | {change} (r = {rounds}) | {n_iterations} | " + " | ".join(cells) + " |")
        for quantity, v in values.items():
            m, lo, hi = t_interval(v)
            table.append((3, name, quantity, "HC", float(m), float(lo), float(hi), len(v)))
    markdown = "\n".join(lines) + "\n"
    write_csv_atomic(out / "ablations.csv", ("figure", "variant", "quantity", "domain", "mean", "ci_low",
                                             "ci_high", "n_seeds"), table)
    (out / "ablations.md").write_text(markdown)
    print(markdown)
    print(f"Wrote {out} in {time.perf_counter() - start:.0f} s.", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
