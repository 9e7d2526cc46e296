"""Figures 2 and 3 of the paper from the aggregated curves (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from sb3_xdomain.experiments.results import (
    AUC_ITERATIONS,
    PAPER_JUMPSTART,
    atomic_path,
    auc_values,
    jumpstart_values,
    t_interval,
)

LABELS = {"CrossDomainPGELLA": "Cross-Domain", "PGELLA": "PG-ELLA", "PG": "Standard PG",
          "PG-lifelong": "PG (lifelong α_t)", "ThetaStar": "θ* alone"}
COLOURS = {"CrossDomainPGELLA": "tab:red", "PGELLA": "tab:blue", "PG": "tab:green", "PG-lifelong": "tab:gray",
           "ThetaStar": "tab:orange"}
#: Figure 2's title per protocol (``Protocol.name``).
TITLES = {"paper": "Learning after interleaved lifelong training",
          "authors": "Learning after θ* pre-training and lifelong training (the authors' protocol)"}
DOMAIN_TITLES = {"SM": "Simple mass", "DM": "Double mass", "CP": "Cart-pole", "DCP": "Double cart-pole",
                 "Bike": "Bicycle", "HC": "Helicopter"}


def _save(fig: plt.Figure, path: str | pathlib.Path) -> None:
    try:
        with atomic_path(path) as temporary:
            fig.savefig(temporary, dpi=120)
    finally:
        plt.close(fig)


def _curve_panel(ax: plt.Axes, methods: dict[str, np.ndarray], title: str) -> None:
    for method, values in methods.items():
        mean, low, high = t_interval(values)
        x = np.arange(mean.size)
        ax.plot(x, mean, color=COLOURS.get(method), label=LABELS.get(method, method), lw=1.5)
        if np.all(np.isfinite(low)):
            ax.fill_between(x, low, high, color=COLOURS.get(method), alpha=0.2, lw=0)
    ax.set_title(title)
    ax.set_xlabel("eNAC iteration")
    ax.set_ylabel("average return")
    ax.grid(alpha=0.3)


def plot_figure2(per_domain: dict[str, dict[str, np.ndarray]], path: str | pathlib.Path,
                 protocol: str = "paper") -> None:
    """
    Six learning-curve panels (mean and 95 % CI over seeds) and the jumpstart bars (paper Fig. 2a-d).

    :param protocol: The protocol the curves come from (``"paper"`` or ``"authors"``), for the title.
    """
    domains = list(per_domain)
    n_cols = 4
    n_rows = max(2, int(np.ceil(len(domains) / (n_cols - 1))))
    fig = plt.figure(figsize=(4.2 * n_cols, 3.4 * n_rows), layout="constrained")
    grid = fig.add_gridspec(n_rows, n_cols)
    for i, domain in enumerate(domains):
        ax = fig.add_subplot(grid[i // (n_cols - 1), i % (n_cols - 1)])
        _curve_panel(ax, per_domain[domain], DOMAIN_TITLES.get(domain, domain))
        if i == 0:
            ax.legend(fontsize=8)
    ax = fig.add_subplot(grid[:, n_cols - 1])
    methods = [m for m in ("PGELLA", "CrossDomainPGELLA", "PG-lifelong", "ThetaStar")
               if any(m in v for v in per_domain.values())]
    width = 0.8 / (len(methods) + 1)
    y = np.arange(len(domains))
    for k, method in enumerate(methods):
        means, errors = [], []
        for domain in domains:
            if method not in per_domain[domain]:
                means.append(np.nan)
                errors.append(np.nan)
                continue
            mean, low, _ = t_interval(jumpstart_values(per_domain[domain], method))
            means.append(100 * mean)
            errors.append(100 * (mean - low))
        ax.barh(y + k * width, means, width, xerr=np.nan_to_num(errors), color=COLOURS.get(method),
                label=LABELS.get(method, method), capsize=2)
    paper_cd = [100 * PAPER_JUMPSTART[d][1] if d in PAPER_JUMPSTART else np.nan for d in domains]
    ax.barh(y + len(methods) * width, paper_cd, width, color="none", edgecolor="tab:red", hatch="//",
            label="paper, Cross-Domain")
    ax.set_yticks(y + width * len(methods) / 2, domains)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel("jumpstart over standard PG (%)")
    ax.set_title("Jumpstart (95 % CI)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="x")
    n_seeds = next(iter(next(iter(per_domain.values())).values())).shape[0]
    fig.suptitle(f"{TITLES.get(protocol, protocol)} ({n_seeds} seeds)")
    _save(fig, path)


def plot_figure3(per_domain: dict[str, dict[str, np.ndarray]], path: str | pathlib.Path) -> None:
    """The novel domain's learning curves (all, and the first iterations) and the areas under the first iterations
    (paper Fig. 3)."""
    domain, methods = next(iter(per_domain.items()))
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(14, 3.8), layout="constrained",
                                              gridspec_kw={"width_ratios": [2, 2, 1.3]})
    title = DOMAIN_TITLES.get(domain, domain)
    _curve_panel(left, methods, f"{title} as a novel domain")
    left.legend(fontsize=8)
    first = {method: values[:, :AUC_ITERATIONS] for method, values in methods.items()}
    _curve_panel(middle, first, f"{title}: the first {AUC_ITERATIONS} iterations")
    names = list(methods)
    means, errors = [], []
    for method in names:
        mean, low, _ = t_interval(auc_values(methods, method))
        means.append(mean)
        errors.append(mean - low)
    right.bar(range(len(names)), means, yerr=np.nan_to_num(errors), capsize=3,
              color=[COLOURS.get(m) for m in names])
    right.set_xticks(range(len(names)), [LABELS.get(m, m) for m in names], fontsize=8)
    right.set_ylabel(f"sum of returns, iterations 0–{AUC_ITERATIONS - 1}")
    right.set_title(f"Area under the first {AUC_ITERATIONS} iterations")
    right.grid(alpha=0.3, axis="y")
    n_seeds = next(iter(methods.values())).shape[0]
    fig.suptitle(f"Novel domain after lifelong learning of the others ({n_seeds} seeds)")
    _save(fig, path)
