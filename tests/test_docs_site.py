"""The documentation: the MkDocs site builds with warnings as errors (its API reference from the docstrings
included), the README is a front page whose links resolve, and its install and test commands are CI's."""

import os
import pathlib
import re
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
# The pages that the README's material moved to (the other pages of docs/ have their own authors).
FRONT_PAGES = ["README.md", *(f"docs/{name}.md" for name in
                              ("index", "usage", "zoo", "how_it_works", "experiments", "benchmarks", "api"))]
# Words that describe the machine a number was measured on rather than any reader's.
MACHINE_WORDS = re.compile(r"\bhere\b|\bthis (\d+-core )?machine\b|\bthese machines\b|\blocal CPU build\b", re.I)
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)")


def _slug(heading: str) -> str:
    """The anchor Python-Markdown's ``toc`` (MkDocs) and GitHub give a heading, for the headings used here."""
    text = re.sub(r"[`*_]", "", heading).strip().lower()
    return re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", text))


def _anchors(page: pathlib.Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(encoding="utf-8"), flags=re.S)
    return {_slug(line.lstrip("#")) for line in text.splitlines() if re.match(r"#{1,6} ", line)}


def test_docs_site_builds_strict_with_the_api_reference(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    site = tmp_path / "site"
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT, capture_output=True, text=True, env={**os.environ, "PYTHONDONTWRITEBYTECODE": "1"},
    )
    log = result.stdout + result.stderr
    assert result.returncode == 0, log
    assert "WARNING" not in log, log
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    # The reference is rendered from the docstrings: classes under their import names (sb3_xdomain.envs lives in
    # the top-level envs/ folder), with their `:param x:` fields as a parameter table.
    for name in ("sb3_xdomain.CrossDomainPGELLA", "sb3_xdomain.MultiDomainTaskStream",
                 "sb3_xdomain.learners.RandomSearchLearner",
                 "sb3_xdomain.knowledge.KnowledgeBase", "sb3_xdomain.envs.CartPoleEnv"):
        assert f'id="{name}"' in api, name
    assert "knowledge_base_kwargs" in api and "Parameters" in api
    for page in ("usage", "zoo", "how_it_works", "experiments", "benchmarks", "results", "prior", "design"):
        assert (site / page / "index.html").is_file(), page


def test_readme_is_a_front_page_whose_links_resolve():
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    for heading in ("## Install", "## One command", "## A first example", "## Results", "## Documentation"):
        assert heading in text, heading
    targets = [target for target in LINK.findall(text) if not re.match(r"[a-z]+://", target)]
    assert any(target.startswith("docs/results.md") for target in targets)
    for target in targets:
        path, _, anchor = target.partition("#")
        page = ROOT / path if path else README
        assert page.is_file(), target
        if anchor:
            assert anchor in _anchors(page), target


def test_readme_commands_are_cis():
    """.ci/run installs the README's development line and runs the README's lint and test commands."""
    text = README.read_text(encoding="utf-8")
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
    commands = [line.split("#")[0].strip() for block in re.findall(r"```bash\n(.*?)```", text, re.S)
                for line in block.splitlines()]
    assert 'pip install -e ".[test]"' in commands and "pytest" in commands and "ruff check ." in commands
    assert "mkdocs build --strict" in commands  # what the site test above runs
    assert 'python -m pip install -e ".[test]"' in ci and "pytest" in ci and "ruff check ." in ci
    assert "python -m sb3_xdomain" in commands


def test_extras_install_what_each_use_needs():
    tomllib = pytest.importorskip("tomllib")  # Python 3.11 on
    project = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]
    extras = project["optional-dependencies"]
    assert {"zoo", "plots", "notebooks", "docs", "test"} <= set(extras)
    names = {key: {re.split(r"[\[<>=!~ ;]", requirement)[0] for requirement in value} for key, value in extras.items()}
    core = {re.split(r"[\[<>=!~ ;]", requirement)[0] for requirement in project["dependencies"]}
    assert "rl-zoo3" in core  # sb3_xdomain/zoo/ imports it at module level
    assert {"seaborn", "pandas"} <= names["plots"] and "mkdocs" in names["docs"]
    # The development install (the README's and CI's `.[test]`) brings the docs build and every extra the tests use.
    assert "sb3-xdomain[zoo,plots,docs]" in extras["test"]


@pytest.mark.parametrize("page", FRONT_PAGES)
def test_front_pages_name_no_particular_machine(page):
    text = (ROOT / page).read_text(encoding="utf-8")
    assert not MACHINE_WORDS.search(text), MACHINE_WORDS.search(text)
