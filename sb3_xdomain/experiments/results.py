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

#: The one name of each method in every output of ``reproduce`` (CSV, ``summary.md``, figures). The names are the
#: method keys themselves — the class a user instantiates (``CrossDomainPGELLA``, ``PGELLA``, ``PG``) and the
#: controls' names in ``--pg-lifelong`` / ``--protocol authors`` — because scripts and tests select CSV rows by them;
#: change a name here and every file changes with it.
METHOD_NAMES: dict[str, str] = {
    "CrossDomainPGELLA": "CrossDomainPGELLA",
    "PGELLA": "PGELLA",
    "PG": "PG",
    "PG-lifelong": "PG-lifelong",
    "ThetaStar": "ThetaStar",
}

#: The methods measured against PG (jumpstart), in the order of the tables and the jumpstart panel (controls last).
JUMPSTART_METHODS: tuple[str, ...] = ("PGELLA", "CrossDomainPGELLA", "PG-lifelong", "ThetaStar")

#: The paper's jumpstart over PG (Fig. 2d, read off the plot): domain -> (PGELLA, CrossDomainPGELLA), as fractions.
PAPER_JUMPSTART: dict[str, tuple[float, float]] = {
    "DCP": (0.12, 0.25),
    "SM": (0.27, 0.27),
    "DM": (0.56, 0.61),
    "CP": (0.78, 0.84),
    "Bike": (0.84, 0.84),
}

#: The paper's domains without a significant jumpstart in Fig. 2d (the others are in :data:`PAPER_JUMPSTART`).
PAPER_NOT_SIGNIFICANT: tuple[str, ...] = ("HC",)

#: Which entry of a :data:`PAPER_JUMPSTART` pair belongs to which method.
PAPER_JUMPSTART_INDEX: dict[str, int] = {"PGELLA": 0, "CrossDomainPGELLA": 1}

#: The paper's curves, start -> end (Fig. 2a-c, 3): (figure, domain) -> method -> (start, end).
PAPER_CURVES: dict[tuple[int, str], dict[str, tuple[float, float]]] = {
    (2, "DCP"): {"CrossDomainPGELLA": (-272, -237), "PGELLA": (-318, -247), "PG": (-362, -256)},
    (2, "HC"): {"CrossDomainPGELLA": (-470, -345), "PGELLA": (-548, -350), "PG": (-468, -358)},
    (2, "CP"): {"CrossDomainPGELLA": (-500, -370), "PGELLA": (-650, -370), "PG": (-3050, -400)},
    (3, "HC"): {"CrossDomainPGELLA": (-438, -365), "PGELLA": (-478, -375), "PG": (-500, -378)},
}

#: PG's start, the baseline of the jumpstart, in each protocol (``Protocol.name``).
PG_START: dict[str, str] = {
    "paper": "PG from theta = 0",
    "authors": "PG from theta ~ U[0, 1) (the authors' constructPolicies.m)",
}

#: The methods of the jumpstart table and their names in it, in order (the controls last).
JUMPSTART_NAMES: dict[str, str] = {method: METHOD_NAMES[method] for method in JUMPSTART_METHODS}

#: Below this many seeds the outputs carry :func:`few_seeds_warning`: with n seeds the 95 % interval is
#: t_{0.975, n−1} · sd / √n, and t alone is 12.7 at n = 2 and 2.8 at n = 5 (2.26 at n = 10), on top of an sd
#: estimated from a handful of values — such intervals cannot tell the methods apart.
MIN_SEEDS = 10

#: Iterations of the area under the curve of Figure 3 (the paper's "first 50 iterations").
AUC_ITERATIONS = 50


def method_name(method: str) -> str:
    """The name of ``method`` (a key of :data:`METHOD_NAMES`; other keys are their own name) in every output."""
    return METHOD_NAMES.get(method, method)


def paired_name(method: str, other: str, minus: str = " − ") -> str:
    """The name of the paired (same seed) difference ``method`` − ``other``, from :func:`method_name`."""
    return f"{method_name(method)}{minus}{method_name(other)}"


def n_seeds_of(per_domain: dict[str, dict[str, np.ndarray]]) -> int:
    """The number of seeds of ``{domain: {method: (n_seeds, n_points)}}`` (the smallest, were they to differ)."""
    return min(values.shape[0] for methods in per_domain.values() for values in methods.values())


def ci_description(n_seeds: int) -> str:
    """What a shaded band or an error bar of the outputs is: the legend entry of the figures."""
    return f"shaded band / error bar: 95 % CI of the mean over {n_seeds} seed{'s' if n_seeds != 1 else ''} (Student t)"


def few_seeds_warning(n_seeds: int) -> str | None:
    """The warning that goes with results of fewer than :data:`MIN_SEEDS` seeds (``None`` from there on)."""
    if n_seeds >= MIN_SEEDS:
        return None
    if n_seeds < 2:
        return (f"Warning: {n_seeds} seed — no confidence intervals at all; differences between methods are "
                f"anecdotes. Run --seeds {MIN_SEEDS} or more.")
    t = float(stats.t.ppf(0.975, n_seeds - 1))
    return (f"Warning: only {n_seeds} seeds (< {MIN_SEEDS}): the 95 % intervals (t = {t:.1f} × sd/√n) are too wide "
            f"and unstable to compare methods. Run --seeds {MIN_SEEDS} or more.")


def auc_length(values: np.ndarray, n_iterations: int = AUC_ITERATIONS) -> int:
    """How many iterations :func:`auc_values` sums for curves ``values`` (fewer than asked on shortened runs)."""
    return min(n_iterations, values.shape[-1])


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


def relative_gain(value: Any, base: Any) -> Any:
    """``(value − base) / |base|``: a return's gain over a reference return in units of the reference's size (the
    paper's jumpstart and every "gain" of the experiments; arrays element-wise)."""
    return (value - base) / np.abs(base)


def jumpstart_values(curves: dict[str, np.ndarray], method: str, baseline: str = "PG") -> np.ndarray:
    """Per-seed jumpstart of ``method`` over ``baseline``, (R_method(0) − R_PG(0)) / |R_PG(0)| (paper Fig. 2d)."""
    return relative_gain(curves[method][:, 0], curves[baseline][:, 0])


def auc_values(curves: dict[str, np.ndarray], method: str, n_iterations: int = AUC_ITERATIONS) -> np.ndarray:
    """Per-seed area under the curve: the sum of the mean returns of iterations 0 … n_iterations − 1."""
    return curves[method][:, :n_iterations].sum(axis=1)


# ---------------------------------------------------------------------------------------------------- files
def current_umask() -> int:
    """
    The process's umask. Read from ``/proc/self/status`` where there is one (Linux): ``os.umask`` can only be read
    by setting it, which for a moment changes it for every thread of the process.
    """
    with contextlib.suppress(OSError, ValueError):
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | pathlib.Path) -> Iterator[pathlib.Path]:
    """
    A temporary file beside ``path`` to write to; moved onto ``path`` (``os.replace``) when the block ends
    normally, removed when it raises — so ``path`` is never half written (an interrupted run leaves the old file).

    The file gets the mode ``open()`` gives a new file, ``0o666 & ~umask``, also where it replaces one: ``mkstemp``
    creates it 0600, which on a shared machine made every result readable by its writer only (issue 12), and a folder
    written that way is corrected by the next run.
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.close(handle)
    try:
        yield pathlib.Path(temporary)
        # After the writer is done (it may have re-created the file), before the file takes the final name.
        os.chmod(temporary, 0o666 & ~current_umask())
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
    """The rows of ``curves.csv`` (:data:`CURVES_HEADER`): mean and 95 % interval of every iteration."""
    rows = []
    for domain, methods in per_domain.items():
        for method, values in methods.items():
            mean, low, high = t_interval(values)
            for iteration in range(values.shape[1]):
                rows.append((figure, domain, method_name(method), iteration, mean[iteration], low[iteration],
                             high[iteration], values.shape[0]))
    return rows


def jumpstart_rows(per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    """The rows of ``jumpstart.csv`` (:data:`JUMPSTART_HEADER`): every method but PG, over PG."""
    rows = []
    for domain, methods in per_domain.items():
        for method in methods:
            if method == "PG":
                continue
            values = jumpstart_values(methods, method)
            mean, low, high = t_interval(values)
            rows.append((domain, method_name(method), float(mean), float(low), float(high), len(values)))
    return rows


def auc_rows(figure: int, per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    """The rows of ``auc.csv`` (:data:`AUC_HEADER`); ``n_iterations`` is what was summed (shortened runs: fewer)."""
    rows = []
    for domain, methods in per_domain.items():
        for method, curves in methods.items():
            values = auc_values(methods, method)
            mean, low, high = t_interval(values)
            rows.append((figure, domain, method_name(method), auc_length(curves), float(mean), float(low),
                         float(high), len(values)))
    return rows


def difference_rows(figure: int, per_domain: dict[str, dict[str, np.ndarray]]) -> list[tuple[Any, ...]]:
    """Paired (same seed) differences CrossDomainPGELLA − PGELLA of the jumpstart and the AUC."""
    rows: list[tuple[Any, ...]] = []
    comparison = paired_name("CrossDomainPGELLA", "PGELLA", minus="-")
    for domain, methods in per_domain.items():
        if "CrossDomainPGELLA" not in methods or "PGELLA" not in methods:
            continue
        pairs = {
            "jumpstart": jumpstart_values(methods, "CrossDomainPGELLA") - jumpstart_values(methods, "PGELLA"),
            # named by the iterations summed: auc50, unless a shortened run's curves are shorter
            f"auc{auc_length(methods['PGELLA'])}": auc_values(methods, "CrossDomainPGELLA")
            - auc_values(methods, "PGELLA"),
        }
        for quantity, values in pairs.items():
            mean, low, high = t_interval(values)
            rows.append((figure, domain, quantity, comparison, float(mean), float(low), float(high), len(values)))
    return rows


# ---------------------------------------------------------------------------------------------------- summary
def _pct(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{100 * value:+.0f} %"


def _num(value: float) -> str:
    return "n/a" if not np.isfinite(value) else f"{value:.0f}"


def _pct_ci(values: np.ndarray) -> str:
    mean, low, high = t_interval(values)
    return f"{_pct(mean)} [{_pct(low)}, {_pct(high)}]"


def _num_ci(values: np.ndarray) -> str:
    mean, low, high = t_interval(values)
    return f"{_num(mean)} [{_num(low)}, {_num(high)}]"


def _start_end(values: np.ndarray, paper: tuple[float, float] | None = None) -> str:
    mean = values.mean(axis=0)
    cell = f"{_num(mean[0])} → {_num(mean[-1])}"
    return cell + (f" ({paper[0]} → {paper[1]})" if paper else "")


def _methods_of(per_domain: dict[str, dict[str, np.ndarray]]) -> list[str]:
    """Every method of any domain, in order of appearance: the columns (a domain without one gets "—")."""
    return list(dict.fromkeys(method for methods in per_domain.values() for method in methods))


def _row(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _warning_lines(n_seeds: int) -> list[str]:
    warning = few_seeds_warning(n_seeds)
    return [] if warning is None else [f"> **{warning}**", ""]


def _figure2_markdown(fig2: dict[str, dict[str, np.ndarray]], protocol: str) -> list[str]:
    n = n_seeds_of(fig2)
    shown = [m for m in JUMPSTART_METHODS if any(m in v for v in fig2.values())]
    paired = paired_name("CrossDomainPGELLA", "PGELLA")
    paper_names = " / ".join(method_name(m) for m in PAPER_JUMPSTART_INDEX)
    lines = [f"## Figure 2, {protocol} protocol: jumpstart over {method_name('PG')} ({n} seeds, mean [95 % t-CI])",
             "", *_warning_lines(n),
             f"Baseline: {PG_START.get(protocol, protocol)}; see docs/protocols.md.", "",
             _row(["domain", *(method_name(m) for m in shown), f"{paired} (paired)", f"paper {paper_names}"]),
             "|---|" + "---|" * (len(shown) + 2)]
    for domain, methods in fig2.items():
        cells = [_pct_ci(jumpstart_values(methods, m)) if m in methods else "—" for m in shown]
        if "PGELLA" in methods and "CrossDomainPGELLA" in methods:
            cells.append(_pct_ci(jumpstart_values(methods, "CrossDomainPGELLA") - jumpstart_values(methods, "PGELLA")))
        else:
            cells.append("—")
        paper = PAPER_JUMPSTART.get(domain)
        if paper is not None:
            cells.append(" / ".join(_pct(paper[i]) for i in PAPER_JUMPSTART_INDEX.values()))
        else:
            cells.append("none significant" if domain in PAPER_NOT_SIGNIFICANT else "— (not in the paper)")
        lines.append(_row([domain, *cells]))

    columns = _methods_of(fig2)
    header = [_row(["domain", *(method_name(m) for m in columns)]), "|---|" + "---|" * len(columns)]
    lines += ["", "## Figure 2: learning curves, mean return at iteration 0 → last (paper in brackets)", "", *header]
    for domain, methods in fig2.items():
        lines.append(_row([domain, *(_start_end(methods[m], PAPER_CURVES.get((2, domain), {}).get(m))
                                     if m in methods else "—" for m in columns)]))
    n_auc = min(auc_length(values) for methods in fig2.values() for values in methods.values())
    lines += ["", f"## Figure 2: area under the first {n_auc} iterations (sum of mean returns, mean [95 % t-CI])", "",
              *header]
    for domain, methods in fig2.items():
        lines.append(_row([domain, *(_num_ci(auc_values(methods, m)) if m in methods else "—" for m in columns)]))
    return lines


def _figure3_markdown(domain: str, methods: dict[str, np.ndarray], novel_rounds: int) -> list[str]:
    n = n_seeds_of({domain: methods})
    n_auc = min(auc_length(values) for values in methods.values())
    lines = ["", f"## Figure 3: {domain} as a novel domain ({n} seeds)", "", *_warning_lines(n),
             _row(["method", "start → end (paper)", f"jumpstart over {method_name('PG')}",
                   f"AUC first {n_auc} it. [95 % CI]"]), "|---|---|---|---|"]
    for method, values in methods.items():
        jump = "—" if method == "PG" else _pct_ci(jumpstart_values(methods, method))
        lines.append(_row([method_name(method), _start_end(values, PAPER_CURVES.get((3, domain), {}).get(method)),
                           jump, _num_ci(auc_values(methods, method, n_auc))]))
    if "PG" in methods and novel_rounds > 0 and methods["PG"].shape[1] > novel_rounds:
        # The lifelong methods had `novel_rounds` rounds of each novel task before their curve starts: PG with as many
        # samples is PG's curve `novel_rounds` iterations on — the row to compare their start and area with.
        shifted = methods["PG"][:, novel_rounds:]
        curves = {"PG": methods["PG"], "shifted": shifted}
        # The same number of iterations as the other rows, or no area at all (a shortened run's curves can be too
        # short): a sum over fewer iterations would look better than theirs for no reason.
        area = (_num_ci(auc_values(curves, "shifted", n_auc)) if shifted.shape[1] >= n_auc
                else f"n/a (curve shorter than {n_auc} iterations)")
        lines.append(_row([f"{method_name('PG')}, {novel_rounds} iteration(s) on (same samples)", _start_end(shifted),
                           _pct_ci(jumpstart_values(curves, "shifted")), area]))
    return lines


def summary_markdown(
    fig2: dict[str, dict[str, np.ndarray]] | None,
    fig3: dict[str, dict[str, np.ndarray]] | None,
    novel_rounds: int = 1,
    protocol: str = "paper",
) -> str:
    """
    The tables of the report: jumpstart beside the paper's, curves start → end, areas under the curves. Methods
    are named by :func:`method_name`, as in the CSV files and the figures; with fewer than :data:`MIN_SEEDS` seeds
    each section opens with :func:`few_seeds_warning`.

    :param fig2: Figure 2's ``{domain: {method: (n_seeds, n_points)}}`` (:func:`domain_curves`), or ``None``.
    :param fig3: Figure 3's, or ``None``.
    :param novel_rounds: Rounds of each novel task before Figure 3's curves (adds PG shifted by as many iterations).
    :param protocol: Figure 2's protocol (``"paper"`` or ``"authors"``): named in the headings, with its PG start.
    """
    lines: list[str] = []
    if fig2:
        lines += _figure2_markdown(fig2, protocol)
    if fig3:
        for domain, methods in fig3.items():
            lines += _figure3_markdown(domain, methods, novel_rounds)
    return "\n".join(lines) + "\n"
