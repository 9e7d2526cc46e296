"""
Figures 2 and 3 of the paper from the aggregated curves (matplotlib, Agg backend: no display needed).

Each figure has one legend for all its panels, naming the methods as every other output does
(:data:`~sb3_xdomain.experiments.results.METHOD_NAMES`) and saying what the bands are; with fewer than
:data:`~sb3_xdomain.experiments.results.MIN_SEEDS` seeds it carries a warning in red.
"""

from __future__ import annotations

import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.artist import Artist
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from sb3_xdomain.experiments.results import (
    JUMPSTART_METHODS,
    METHOD_NAMES,
    PAPER_JUMPSTART,
    PAPER_JUMPSTART_INDEX,
    atomic_path,
    auc_length,
    auc_values,
    ci_description,
    few_seeds_warning,
    jumpstart_values,
    method_name,
    n_seeds_of,
    t_interval,
)

#: The methods' names in the figures: the one mapping of :mod:`~sb3_xdomain.experiments.results`.
LABELS = METHOD_NAMES
COLOURS = {"CrossDomainPGELLA": "tab:red", "PGELLA": "tab:blue", "PG": "tab:green", "PG-lifelong": "tab:gray",
           "ThetaStar": "tab:orange"}
#: Figure 2's title per protocol (``Protocol.name``).
TITLES = {"paper": "Learning after interleaved lifelong training",
          "authors": "Learning after θ* pre-training and lifelong training (the authors' protocol)"}
DOMAIN_TITLES = {"SM": "Simple mass", "DM": "Double mass", "CP": "Cart-pole", "DCP": "Double cart-pole",
                 "Bike": "Bicycle", "HC": "Helicopter"}
#: The jumpstart axis is linear within ± this many percent and logarithmic beyond: one domain's jumpstart (the
#: bicycle's, with its −10⁴ returns) can be hundreds of percent and would squeeze every other domain's to a sliver.
JUMPSTART_LINEAR_PERCENT = 100.0
PAPER_MARKER = {"marker": "D", "markersize": 5, "markerfacecolor": "white", "markeredgecolor": "black",
                "linestyle": "none"}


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
        ax.plot(x, mean, color=COLOURS.get(method), label=method_name(method), lw=1.5)
        if np.all(np.isfinite(low)):
            ax.fill_between(x, low, high, color=COLOURS.get(method), alpha=0.2, lw=0)
    ax.set_title(title)
    ax.set_xlabel("eNAC iteration")
    ax.set_ylabel("average return (higher is better)")
    ax.grid(alpha=0.3)


def _figure_legend(fig: plt.Figure, methods: list[str], n_seeds: int, extra: tuple[Artist, ...] = ()) -> None:
    """
    The one legend of ``fig``: a line per method (the colour of its curves and bars), the bands, ``extra``; with
    fewer than :data:`~.results.MIN_SEEDS` seeds, :func:`~.results.few_seeds_warning` in red as its title.
    """
    handles = [Line2D([], [], color=COLOURS.get(m), lw=2, label=method_name(m)) for m in methods]
    handles.append(Patch(facecolor="0.5", alpha=0.3, label=ci_description(n_seeds)))
    # The warning is the legend's title, not a text of its own: the constrained layout keeps a figure legend clear
    # of the panels but lays it over a suptitle or supxlabel on the same side (matplotlib 3.11).
    legend = fig.legend(handles=[*handles, *extra], loc="outside lower center", ncols=len(handles) + len(extra),
                        fontsize=9, frameon=False, title=few_seeds_warning(n_seeds))
    legend.get_title().set(color="tab:red", fontweight="bold", fontsize=11)


def _jumpstart_panel(ax: plt.Axes, per_domain: dict[str, dict[str, np.ndarray]], methods: list[str]) -> None:
    """Horizontal bars of each method's jumpstart over PG per domain, the paper's value on its bar, values written."""
    domains = list(per_domain)
    y = np.arange(len(domains))
    height = 0.8 / len(methods)
    for k, method in enumerate(methods):
        offsets = y + (k - (len(methods) - 1) / 2) * height
        means, below, above = [], [], []
        for domain in domains:
            if method not in per_domain[domain]:
                means.append(np.nan)
                below.append(0.0)
                above.append(0.0)
                continue
            mean, low, high = (100 * v for v in t_interval(jumpstart_values(per_domain[domain], method)))
            means.append(mean)
            below.append(float(np.nan_to_num(mean - low)))
            above.append(float(np.nan_to_num(high - mean)))
        ax.barh(offsets, means, 0.9 * height, xerr=[below, above], color=COLOURS.get(method),
                label=method_name(method), capsize=2, error_kw={"lw": 0.8, "ecolor": "0.2"})
        # The measured values as a column of text right of the axis: readable whatever the scale, where an error
        # bar or a paper marker could hide the end of a bar.
        for offset, mean in zip(offsets, means, strict=True):
            text = f"{mean:+.0f} %" if np.isfinite(mean) else "—"
            ax.annotate(text, (1.02, offset), xycoords=("axes fraction", "data"), ha="left", va="center",
                        fontsize=7, color=COLOURS.get(method), annotation_clip=False)
        if method in PAPER_JUMPSTART_INDEX:
            index = PAPER_JUMPSTART_INDEX[method]
            paper = [100 * PAPER_JUMPSTART[d][index] if d in PAPER_JUMPSTART else np.nan for d in domains]
            ax.plot(paper, offsets, label=f"{method_name(method)} (paper)", **PAPER_MARKER)
    ax.set_xscale("symlog", linthresh=JUMPSTART_LINEAR_PERCENT, linscale=2.0)
    low, high = ax.get_xlim()
    ticks = [t for t in (-1e4, -1e3, -100, -50, 0, 50, 100, 1e3, 1e4) if low <= t <= high]
    ax.set_xticks(ticks, [f"{t:+.0f}" if t else "0" for t in ticks], fontsize=8)
    ax.set_yticks(y, domains)
    ax.invert_yaxis()  # the first domain on top, as in the curve panels
    ax.axvline(0, color="k", lw=0.8)
    ax.set_xlabel(f"jumpstart over {method_name('PG')} at iteration 0 (%, higher is better)\n"
                  f"symlog axis: linear within ±{JUMPSTART_LINEAR_PERCENT:.0f} %, logarithmic beyond")
    ax.set_title("Jumpstart (Fig. 2d)")
    ax.grid(alpha=0.3, axis="x")


def plot_figure2(per_domain: dict[str, dict[str, np.ndarray]], path: str | pathlib.Path,
                 protocol: str = "paper") -> plt.Figure:
    """
    Six learning-curve panels (mean and 95 % CI over seeds) and the jumpstart bars of every method beside the
    paper's values (paper Fig. 2a-d), with one legend for the whole figure.

    :param per_domain: ``{domain: {method: (n_seeds, n_points)}}`` (:func:`~.results.domain_curves`).
    :param path: Where the PNG goes (written atomically).
    :param protocol: The protocol the curves come from (``"paper"`` or ``"authors"``), for the title.
    :return: The figure (closed: for inspection, not for display).
    """
    domains = list(per_domain)
    n_cols = 4
    n_rows = max(2, int(np.ceil(len(domains) / (n_cols - 1))))
    fig = plt.figure(figsize=(4.4 * n_cols, 3.4 * n_rows + 1.0), layout="constrained")
    grid = fig.add_gridspec(n_rows, n_cols)
    for i, domain in enumerate(domains):
        ax = fig.add_subplot(grid[i // (n_cols - 1), i % (n_cols - 1)])
        _curve_panel(ax, per_domain[domain], DOMAIN_TITLES.get(domain, domain))
    all_methods = list(dict.fromkeys(m for methods in per_domain.values() for m in methods))
    lifelong = [m for m in JUMPSTART_METHODS if m in all_methods]
    _jumpstart_panel(fig.add_subplot(grid[:, n_cols - 1]), per_domain, lifelong)
    n_seeds = n_seeds_of(per_domain)
    fig.suptitle(f"{TITLES.get(protocol, protocol)} ({n_seeds} seeds)")
    paper = Line2D([], [], label="paper's jumpstart (Fig. 2d), on its method's bar", **PAPER_MARKER)
    _figure_legend(fig, all_methods, n_seeds, (paper,))
    _save(fig, path)
    return fig


def plot_figure3(per_domain: dict[str, dict[str, np.ndarray]], path: str | pathlib.Path) -> plt.Figure:
    """
    The novel domain's learning curves (all, and the first iterations) and the areas under the first iterations
    (paper Fig. 3), with one legend for the whole figure.

    :param per_domain: ``{domain: {method: (n_seeds, n_points)}}`` of the novel domain (the first one is drawn).
    :param path: Where the PNG goes (written atomically).
    :return: The figure (closed: for inspection, not for display).
    """
    domain, methods = next(iter(per_domain.items()))
    fig, (left, middle, right) = plt.subplots(1, 3, figsize=(14, 4.6), layout="constrained",
                                              gridspec_kw={"width_ratios": [2, 2, 1.3]})
    title = DOMAIN_TITLES.get(domain, domain)
    n_auc = min(auc_length(values) for values in methods.values())
    _curve_panel(left, methods, f"{title} as a novel domain")
    _curve_panel(middle, {method: values[:, :n_auc] for method, values in methods.items()},
                 f"{title}: the first {n_auc} iterations")
    names = list(methods)
    means, errors = [], []
    for method in names:
        mean, low, _ = t_interval(auc_values(methods, method, n_auc))
        means.append(mean)
        errors.append(mean - low)
    bars = right.bar(range(len(names)), means, yerr=np.nan_to_num(errors), capsize=3,
                     color=[COLOURS.get(m) for m in names])
    right.bar_label(bars, [f"{m:.0f}" for m in means], label_type="center", fontsize=8, color="white")
    right.set_xticks(range(len(names)), [method_name(m) for m in names], fontsize=8)
    right.set_ylabel(f"sum of returns, iterations 0–{n_auc - 1}\n(higher is better)")
    right.set_title(f"Area under the first {n_auc} iterations")
    right.grid(alpha=0.3, axis="y")
    n_seeds = n_seeds_of(per_domain)
    fig.suptitle(f"Novel domain after lifelong learning of the others ({n_seeds} seeds; higher is better)")
    _figure_legend(fig, names, n_seeds)
    _save(fig, path)
    return fig
