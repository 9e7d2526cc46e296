"""
Turning per-seed curves into the reported numbers: per-domain curves, jumpstart and area under the curve, each
with a 95 % confidence interval over seeds, and the CSV files and summary of ``reproduce``.

Confidence intervals are Student-t intervals over seeds, ``mean ± t_{0.975, n−1} · sd / √n`` (each seed is one
independent draw of the suite, the order and the noise). With a single seed they are NaN.
"""

from __future__ import annotations

import contextlib
import csv
import os
import pathlib
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np
from scipy import stats

from sb3_xdomain.experiments.protocol import SeedResult

#: The paper's jumpstart over PG (Fig. 2d, read off the plot): domain -> (PG-ELLA, Cross-Domain), as fractions.
PAPER_JUMPSTART: dict[str, tuple[float, float]] = {
    "DCP": (0.12, 0.25),
    "SM": (0.27, 0.27),
    "DM": (0.56, 0.61),
    "CP": (0.78, 0.84),
    "Bike": (0.84, 0.84),
}

#: The paper's curves, start -> end (Fig. 2a-c, 3): (figure, domain) -> method -> (start, end).
PAPER_CURVES: dict[tuple[int, str], dict[str, tuple[float, float]]] = {
    (2, "DCP"): {"CrossDomainPGELLA": (-272, -237), "PGELLA": (-318, -247), "PG": (-362, -256)},
    (2, "HC"): {"CrossDomainPGELLA": (-470, -345), "PGELLA": (-548, -350), "PG": (-468, -358)},
    (2, "CP"): {"CrossDomainPGELLA": (-500, -370), "PGELLA": (-650, -370), "PG": (-3050, -400)},
    (3, "HC"): {"CrossDomainPGELLA": (-438, -365), "PGELLA": (-478, -375), "PG": (-500, -378)},
}

#: Standard PG's start, the baseline of the jumpstart, in each protocol (``Protocol.name``).
PG_START: dict[str, str] = {
    "paper": "standard PG from theta = 0",
    "authors": "standard PG from theta ~ U[0, 1) (the authors' constructPolicies.m)",
}

#: The methods of the jumpstart table and their names in it, in order (the controls last).
JUMPSTART_NAMES: dict[str, str] = {
    "PGELLA": "PG-ELLA",
    "CrossDomainPGELLA": "Cross-Domain",
    "PG-lifelong": "PG (lifelong α_t)",
    "ThetaStar": "θ* alone",
}

#: Iterations of the area under the curve of Figure 3 (the paper's "first 50 iterations").
AUC_ITERATIONS = 50


def t_interval(
    values: np.ndarray, axis: int = 0, confidence: float = 0.95
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """
    Mean and Student-t confidence interval along ``axis`` (NaN entries are ignored).

    :return: ``(mean, low, high)``.
    """
    values = np.asarray(values, dtype=np.float64)
    n = np.sum(np.isfinite(values), axis=axis)
    mean = np.nanmean(values, axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.nanstd(values, axis=axis, ddof=1) if values.shape[axis] > 1 else np.full_like(mean, np.nan)
        half = stats.t.ppf(0.5 + confidence / 2, np.maximum(n - 1, 1)) * sd / np.sqrt(n)
    half = np.where(n > 1, half, np.nan)
    return mean, mean - half, mean + half


def domain_curves(results: Sequence[SeedResult]) -> dict[str, dict[str, np.ndarray]]:
    """
    The per-seed average curve of each domain: ``{domain: {method: (n_seeds, n_iterations + 1)}}``.

    Each seed contributes the mean over the domain's tasks (the paper averages over tasks and trials).
    """
    out: dict[str, dict[str, list[np.ndarray]]] = {}
    for result in results:
        domains = np.asarray(result.domains)
        for domain in dict.fromkeys(result.domains):
            rows = domains == domain
            for m, method in enumerate(result.methods):
                out.setdefault(domain, {}).setdefault(method, []).append(result.curves[m, rows].mean(axis=0))
    return {d: {m: np.stack(v) for m, v in methods.items()} for d, methods in out.items()}


def jumpstart_values(curves: dict[str, np.ndarray], method: str, baseline: str = "PG") -> np.ndarray:
    """Per-seed jumpstart of ``method`` over ``baseline``, (R_method(0) − R_PG(0)) / |R_PG(0)| (paper Fig. 2d)."""
    base = curves[baseline][:, 0]
    return (curves[method][:, 0] - base) / np.abs(base)


def auc_values(curves: dict[str, np.ndarray], method: str, n_iterations: int = AUC_ITERATIONS) -> np.ndarray:
    """Per-seed area under the curve: the sum of the mean returns of iterations 0 … n_iterations − 1."""
    return curves[method][:, :n_iterations].sum(axis=1)


# ---------------------------------------------------------------------------------------------------- files
@contextlib.contextmanager
def atomic_path(path: str | pathlib.Path) -> Iterator[pathlib.Path]:
    """
    A temporary file beside ``path`` to write to; moved onto ``path`` (``os.replace``) when the block ends
    normally, removed when it raises — so ``path`` is never half written (an interrupted run leaves the old file).
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(handle)
    try:
        yield pathlib.Path(temporary)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)


def write_text_atomic(path: str | pathlib.Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as temporary:
        temporary.write_text(text)


def write_csv_atomic(path: str | pathlib.Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Write a CSV file through :func:`atomic_path` (never a half-written file)."""
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        for row in rows:
            writer.writerow([_format(value) for value in row])


def _format(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return f"{float(value):.6g}"
    return value


CURVES_HEADER = ("figure", "domain", "method", "iteration", "mean", "ci_low", "ci_high", "n_seeds")
JUMPSTART_HEADER = ("domain", "method", "jumpstart_mean", "ci_low", "ci_high", "n_seeds")
AUC_HEADER = ("figure", "domain", "method", "n_iterations", "auc_mean", "ci_low", "ci_high", "n_seeds")
DIFFERENCE_HEADER = ("figure", "domain", "quantity", "comparison", "mean", "ci_low", "ci_high", "n_seeds")


def curve_rows(figure: int, per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, methods in per_domain.items():
        for method, values in methods.items():
            mean, low, high = t_interval(values)
            for iteration in range(values.shape[1]):
                rows.append((figure, domain, method, iteration, mean[iteration], low[iteration], high[iteration],
                             values.shape[0]))
    return rows


def jumpstart_rows(per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, methods in per_domain.items():
        for method in methods:
            if method == "PG":
                continue
            values = jumpstart_values(methods, method)
            mean, low, high = t_interval(values)
            rows.append((domain, method, float(mean), float(low), float(high), len(values)))
    return rows


def auc_rows(figure: int, per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    rows = []
    for domain, methods in per_domain.items():
        for method in methods:
            values = auc_values(methods, method)
            mean, low, high = t_interval(values)
            rows.append((figure, domain, method, AUC_ITERATIONS, float(mean), float(low), float(high), len(values)))
    return rows


def difference_rows(figure: int, per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    """Paired (same seed) differences CrossDomainPGELLA − PGELLA of the jumpstart and the AUC."""
    rows: list[tuple[Any, ...]] = []
    for domain, methods in per_domain.items():
        if "CrossDomainPGELLA" not in methods or "PGELLA" not in methods:
            continue
        pairs = {
            "jumpstart": jumpstart_values(methods, "CrossDomainPGELLA") - jumpstart_values(methods, "PGELLA"),
            f"auc{AUC_ITERATIONS}": auc_values(methods, "CrossDomainPGELLA") - auc_values(methods, "PGELLA"),
        }
        for quantity, values in pairs.items():
            mean, low, high = t_interval(values)
            rows.append((figure, domain, quantity, "CrossDomainPGELLA-PGELLA", float(mean), float(low), float(high),
                         len(values)))
    return rows


def _pct(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{100 * value:+.0f} %"


def summary_markdown(
    fig2: dict[str, dict[str, np.ndarray]] | None,
    fig3: dict[str, dict[str, np.ndarray]] | None,
    novel_rounds: int = 1,
    protocol: str = "paper",
) -> str:
    """
    The tables of the report: jumpstart beside the paper's, curves start → end, areas under the curves.

    :param novel_rounds: Rounds of each novel task before Figure 3's curves (adds PG shifted by as many iterations).
    :param protocol: Figure 2's protocol (``"paper"`` or ``"authors"``): named in the headings, with its PG start.
    """
    lines: list[str] = []
    if fig2:
        n = next(iter(next(iter(fig2.values())).values())).shape[0]
        shown = [m for m in JUMPSTART_NAMES if any(m in v for v in fig2.values())]
        names = JUMPSTART_NAMES
        lines += [f"## Figure 2, {protocol} protocol: jumpstart over PG ({n} seeds, mean [95 % t-CI])", "",
                  f"Baseline: {PG_START.get(protocol, protocol)}; see docs/protocols.md.", "",
                  "| domain | " + " | ".join(names[m] for m in shown)
                  + " | Cross-Domain − PG-ELLA (paired) | paper PG-ELLA / Cross-Domain |",
                  "|---|" + "---|" * (len(shown) + 2)]
        for domain, methods in fig2.items():
            cells = []
            for method in shown:
                if method in methods:
                    mean, low, high = t_interval(jumpstart_values(methods, method))
                    cells.append(f"{_pct(mean)} [{_pct(low)}, {_pct(high)}]")
                else:
                    cells.append("—")
            if "PGELLA" in methods and "CrossDomainPGELLA" in methods:
                diff = jumpstart_values(methods, "CrossDomainPGELLA") - jumpstart_values(methods, "PGELLA")
                mean, low, high = t_interval(diff)
                cells.append(f"{_pct(mean)} [{_pct(low)}, {_pct(high)}]")
            else:
                cells.append("—")
            paper = PAPER_JUMPSTART.get(domain)
            cells.append("none significant" if paper is None else f"{_pct(paper[0])} / {_pct(paper[1])}")
            lines.append(f"| {domain} | " + " | ".join(cells) + " |")
        lines += ["", "## Figure 2: learning curves, mean return at iteration 0 → last (paper in brackets)", "",
                  "| domain | " + " | ".join(next(iter(fig2.values()))) + " |",
                  "|---|" + "---|" * len(next(iter(fig2.values())))]
        for domain, methods in fig2.items():
            cells = []
            for method, values in methods.items():
                mean = values.mean(axis=0)
                cell = f"{mean[0]:.0f} → {mean[-1]:.0f}"
                paper = PAPER_CURVES.get((2, domain), {}).get(method)
                if paper:
                    cell += f" ({paper[0]} → {paper[1]})"
                cells.append(cell)
            lines.append(f"| {domain} | " + " | ".join(cells) + " |")
        lines += ["", f"## Figure 2: area under the first {AUC_ITERATIONS} iterations (sum of mean returns)", "",
                  "| domain | " + " | ".join(next(iter(fig2.values()))) + " |",
                  "|---|" + "---|" * len(next(iter(fig2.values())))]
        for domain, methods in fig2.items():
            cells = []
            for method in methods:
                mean, low, high = t_interval(auc_values(methods, method))
                cells.append(f"{mean:.0f} [{low:.0f}, {high:.0f}]")
            lines.append(f"| {domain} | " + " | ".join(cells) + " |")
    if fig3:
        for domain, methods in fig3.items():
            n = next(iter(methods.values())).shape[0]
            lines += ["", f"## Figure 3: {domain} as a novel domain ({n} seeds)", "",
                      f"| method | start → end (paper) | jumpstart over PG | AUC first {AUC_ITERATIONS} it. "
                      f"[95 % CI] |", "|---|---|---|---|"]
            for method, values in methods.items():
                mean = values.mean(axis=0)
                paper = PAPER_CURVES.get((3, domain), {}).get(method)
                start_end = f"{mean[0]:.0f} → {mean[-1]:.0f}" + (f" ({paper[0]} → {paper[1]})" if paper else "")
                if method == "PG":
                    jump = "—"
                else:
                    jm, jl, jh = t_interval(jumpstart_values(methods, method))
                    jump = f"{_pct(jm)} [{_pct(jl)}, {_pct(jh)}]"
                am, al, ah = t_interval(auc_values(methods, method))
                lines.append(f"| {method} | {start_end} | {jump} | {am:.0f} [{al:.0f}, {ah:.0f}] |")
            if "PG" in methods and novel_rounds > 0 and methods["PG"].shape[1] > novel_rounds:
                # The lifelong methods had `novel_rounds` rounds of each novel task before their curve starts: PG
                # with as many samples is PG's curve `novel_rounds` iterations on.
                shifted = {"PG": methods["PG"][:, novel_rounds:]}
                am, al, ah = t_interval(auc_values(shifted, "PG"))
                start = shifted["PG"].mean(axis=0)[0]
                lines.append(f"| PG, {novel_rounds} iteration(s) on (same samples) | {start:.0f}"
                             f" → | — | {am:.0f} [{al:.0f}, {ah:.0f}] |")
    return "\n".join(lines) + "\n"
