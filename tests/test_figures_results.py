"""The result files of ``reproduce`` (issue 12): their mode, complete tables, one name per method, readable figures."""

from __future__ import annotations

import contextlib
import csv
import os
import pathlib
import re
import stat
from collections.abc import Iterator

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.text import Text

from sb3_xdomain.experiments import reproduce
from sb3_xdomain.experiments.figures import plot_figure2, plot_figure3
from sb3_xdomain.experiments.results import (
    PAPER_JUMPSTART,
    atomic_path,
    jumpstart_values,
    method_name,
    summary_markdown,
    t_interval,
    write_csv_atomic,
    write_text_atomic,
)

#: Both figures at a tiny size: 3 domains (HC, the novel one, among them), 1 task each, 2 evaluation iterations.
TINY = ["--figure", "all", "--seeds", "2", "--rounds-cap", "6", "--eval-iterations", "2", "--n-trajectories", "6",
        "--domains", "SM", "CP", "HC", "--tasks-per-domain", "1", "--quiet"]

#: Every spelling a method has had in the outputs (the keys, the paper's names, the old figure labels).
ALIASES: dict[str, tuple[str, ...]] = {
    "CrossDomainPGELLA": ("CrossDomainPGELLA", "Cross-Domain", "Cross-domain", "CD"),
    "PGELLA": ("PGELLA", "PG-ELLA"),
    "PG": ("PG", "Standard PG", "standard PG"),
    "PG-lifelong": ("PG-lifelong", "PG (lifelong α_t)"),
    "ThetaStar": ("ThetaStar", "θ* alone"),
}


@contextlib.contextmanager
def umask(mask: int) -> Iterator[None]:
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def mode(path: pathlib.Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


@pytest.fixture(scope="module")
def outputs(tmp_path_factory: pytest.TempPathFactory) -> pathlib.Path:
    """One tiny ``reproduce`` run of both figures, written under umask 0o022."""
    out = tmp_path_factory.mktemp("reproduce") / "out"
    with umask(0o022):
        assert reproduce.main([*TINY, "--out", str(out)]) == 0
    return out


def synthetic(n_seeds: int, domains: tuple[str, ...] = ("SM", "DM", "CP", "DCP", "Bike", "HC"),
              methods: tuple[str, ...] = ("CrossDomainPGELLA", "PGELLA", "PG"),
              n_points: int = 60) -> dict[str, dict[str, np.ndarray]]:
    """Curves ``{domain: {method: (n_seeds, n_points)}}``; the bicycle's jumpstart is ~ +400 %, the others' ~ +20 %."""
    rng = np.random.default_rng(0)
    out: dict[str, dict[str, np.ndarray]] = {}
    for domain in domains:
        base = -100.0 if domain != "Bike" else -1000.0
        out[domain] = {}
        for k, method in enumerate(methods):
            lift = 0.0 if method == "PG" else (5.0 if domain == "Bike" else 0.2 + 0.05 * k) * abs(base)
            start = base + lift + rng.normal(0, 3, size=(n_seeds, 1))
            out[domain][method] = start + np.linspace(0, 50, n_points) + rng.normal(0, 1, size=(n_seeds, n_points))
    return out


def figure_texts(fig: plt.Figure) -> list[str]:
    return [t.get_text() for t in fig.findobj(Text) if t.get_text()]


def n_legends(fig: plt.Figure) -> int:
    return len(fig.legends) + sum(ax.get_legend() is not None for ax in fig.axes)


def markdown_tables(text: str) -> list[list[list[str]]]:
    """The tables of a markdown text, each a list of rows of cells (the separator row left out)."""
    tables: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            if not all(set(cell) <= set("-") for cell in cells):
                current.append(cells)
        elif current:
            tables.append(current)
            current = []
    return tables


def assert_complete(text: str) -> None:
    tables = markdown_tables(text)
    assert tables
    for table in tables:
        width = len(table[0])
        for row in table:
            assert len(row) == width, row
            for cell in row:
                assert cell, row
                assert not cell.endswith("→") and not cell.startswith("→"), row
                assert "nan" not in cell.split(), row


def names_used(text: str) -> dict[str, set[str]]:
    """For each method, which of its :data:`ALIASES` occur in ``text`` as whole names (longest spellings first)."""
    spellings = sorted(((alias, method) for method, aliases in ALIASES.items() for alias in aliases),
                       key=lambda pair: -len(pair[0]))
    found: dict[str, set[str]] = {method: set() for method in ALIASES}
    for alias, method in spellings:
        pattern = re.compile(rf"(?<![\w\-*]){re.escape(alias)}(?![\w\-*])")
        if pattern.search(text):
            found[method].add(alias)
            text = pattern.sub(" ", text)
    return found


# ---------------------------------------------------------------------------------------------------- modes
@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002], ids=oct)
def test_atomic_files_get_the_mode_of_the_umask(tmp_path, mask):
    with umask(mask):
        write_text_atomic(tmp_path / "a.md", "text")
        write_csv_atomic(tmp_path / "b.csv", ("x",), [(1.0,)])
        with atomic_path(tmp_path / "c.npz") as temporary:
            np.savez(temporary, x=np.zeros(2))
        # a file of the old, 0600 writer is corrected by the next write (as re-runs of a cached folder do)
        old = tmp_path / "old.csv"
        old.write_text("x\n")
        old.chmod(0o600)
        write_csv_atomic(old, ("x",), [(2,)])
        plot_figure3(synthetic(3, domains=("HC",)), tmp_path / "fig3.png")
    for name in ("a.md", "b.csv", "c.npz", "old.csv", "fig3.png"):
        assert mode(tmp_path / name) == 0o666 & ~mask, name
    assert not list(tmp_path.glob(".*")), "a temporary file was left behind"


def test_every_reproduce_output_gets_the_mode_of_the_umask(outputs):
    files = [p for p in outputs.rglob("*") if p.is_file()]
    assert {p.name for p in files} >= {"curves.csv", "jumpstart.csv", "auc.csv", "differences.csv", "summary.md",
                                       "fig2.png", "fig3.png", "run.json", "fig2_0.npz", "fig3_1.npz"}
    assert {p.name: oct(mode(p)) for p in files} == {p.name: oct(0o644) for p in files}


# ---------------------------------------------------------------------------------------------------- summary
def test_summary_rows_are_complete(outputs):
    text = (outputs / "summary.md").read_text()
    assert_complete(text)
    rows = [line for line in text.splitlines() if line.startswith("|")]
    assert all(line.endswith("|") and not re.search(r"→\s*\|", line) for line in rows)
    # the row of PG on the lifelong methods' samples has its start and its end
    shifted = next(line for line in rows if "same samples" in line)
    assert re.search(r"\| -?\d+ → -?\d+ \|", shifted), shifted


def test_summary_tables_keep_their_columns_when_domains_differ():
    # a domain without a method gets "—" in that column instead of a short row
    fig2 = synthetic(3, domains=("SM", "CP"))
    del fig2["CP"]["PGELLA"]
    fig2["SM"]["PG-lifelong"] = fig2["SM"]["PG"] + 5.0
    text = summary_markdown(fig2, synthetic(1, domains=("HC",)), novel_rounds=1)
    assert_complete(text)  # one seed: "n/a", never "nan"
    assert "n/a" in text


@pytest.mark.parametrize("n_seeds", [3, 10])
def test_summary_warns_of_few_seeds(n_seeds):
    text = summary_markdown(synthetic(n_seeds, domains=("SM",)), synthetic(n_seeds, domains=("HC",)))
    assert ("Warning" in text) == (n_seeds < 10)


# ---------------------------------------------------------------------------------------------------- names
def test_one_name_per_method_in_csv_and_markdown(outputs):
    texts = {name: (outputs / name).read_text() for name in
             ("curves.csv", "jumpstart.csv", "auc.csv", "differences.csv", "summary.md")}
    used = names_used("\n".join(texts.values()))
    for method in ("CrossDomainPGELLA", "PGELLA", "PG"):
        assert used[method] == {method_name(method)}, (method, used[method])
    with open(outputs / "curves.csv", newline="") as handle:
        in_csv = {row["method"] for row in csv.DictReader(handle)}
    assert in_csv == {method_name(m) for m in ("CrossDomainPGELLA", "PGELLA", "PG")}
    with open(outputs / "differences.csv", newline="") as handle:
        comparisons = {row["comparison"] for row in csv.DictReader(handle)}
    assert comparisons == {f"{method_name('CrossDomainPGELLA')}-{method_name('PGELLA')}"}


# ---------------------------------------------------------------------------------------------------- figures
@pytest.mark.parametrize("n_seeds", [3, 10])
def test_figure2_is_readable(tmp_path, n_seeds):
    per_domain = synthetic(n_seeds)
    fig = plot_figure2(per_domain, tmp_path / "fig2.png")
    assert (tmp_path / "fig2.png").is_file()
    assert n_legends(fig) == 1
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    for method in ("CrossDomainPGELLA", "PGELLA", "PG"):
        assert method_name(method) in legend
    assert any("95 % CI" in entry and f"{n_seeds} seeds" in entry for entry in legend), legend
    warnings = [t for t in figure_texts(fig) if "warning" in t.lower()]
    assert bool(warnings) == (n_seeds < 10)
    if warnings:
        assert f"{n_seeds} seeds" in warnings[0]

    ax = next(a for a in fig.axes if "jumpstart" in a.get_title().lower())
    bars = {container.get_label(): container for container in ax.containers}
    domains = list(per_domain)
    for index, method in enumerate(("PGELLA", "CrossDomainPGELLA")):
        assert method_name(method) in bars
        # the paper's value of both methods, on every domain the paper has
        paper = next(line for line in ax.get_lines() if line.get_label() == f"{method_name(method)} (paper)")
        expected = [100 * PAPER_JUMPSTART[d][index] if d in PAPER_JUMPSTART else np.nan for d in domains]
        np.testing.assert_allclose(paper.get_xdata(), expected)
        # every measured value is written out, the bicycle's and the small ones alike
        texts = [t.get_text() for t in ax.texts]
        for domain in domains:
            mean = 100 * t_interval(jumpstart_values(per_domain[domain], method))[0]
            assert f"{mean:+.0f} %" in texts
    # and no domain's bar is squeezed to a sliver by the bicycle's +400 %: each is ≥ 3 % of the axis wide
    fig.canvas.draw()
    width = ax.get_window_extent().width
    for rectangle in bars[method_name("PGELLA")]:
        assert rectangle.get_window_extent().width >= 0.03 * width
    assert "higher is better" in ax.get_xlabel()
    plt.close(fig)


@pytest.mark.parametrize("n_seeds", [3, 12])
def test_figure3_is_readable(tmp_path, n_seeds):
    fig = plot_figure3(synthetic(n_seeds, domains=("HC",)), tmp_path / "fig3.png")
    assert n_legends(fig) == 1
    legend = [t.get_text() for t in fig.legends[0].get_texts()]
    assert {method_name(m) for m in ("CrossDomainPGELLA", "PGELLA", "PG")} <= set(legend)
    assert any("95 % CI" in entry and f"{n_seeds} seeds" in entry for entry in legend), legend
    area = next(a for a in fig.axes if "area" in a.get_title().lower())
    assert "higher is better" in area.get_ylabel()
    assert [t.get_text() for t in area.get_xticklabels()] == [method_name(m) for m in
                                                              ("CrossDomainPGELLA", "PGELLA", "PG")]
    assert any("warning" in t.lower() for t in figure_texts(fig)) == (n_seeds < 10)
    plt.close(fig)
