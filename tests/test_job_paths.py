"""The paths the experiment commands hand their jobs are absolute before the jobs are sent (issue 21, item 8): a Dask
worker reads a relative path from its own working directory, so the client would not find what the workers wrote
(``--out``; shown end to end on a local cluster in ``test_round_and_file_bounds.py``), nor would the workers find what
the client named or share its study (tune's ``--base`` and ``--storage``)."""

from __future__ import annotations

import argparse
import pathlib
from typing import Any

import pytest

from sb3_xdomain.experiments import runner


class JobsSent(Exception):
    """Raised by the stand-in of ``run_jobs``: the jobs were captured, the command stops there."""


def test_tunes_workers_are_handed_absolute_paths(tmp_path, monkeypatch):
    pytest.importorskip("optuna")
    from sb3_xdomain.experiments import tune

    sent: list[dict[str, Any]] = []

    def capture(function: Any, jobs: list[dict[str, Any]], *args: Any, **kwargs: Any) -> None:
        sent.extend(jobs)
        raise JobsSent

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(tune, "run_jobs", capture)
    base = pathlib.Path(tune.default_hyperparams_path()).read_text()
    (tmp_path / "base.yml").write_text(base)
    with pytest.raises(JobsSent):
        tune.main(["--trials", "1", "--storage", "study.log", "--base", "base.yml", "--out", "tuned",
                   "--backend", "dask", "--scheduler", "tcp://127.0.0.1:1"])
    (job,) = sent
    assert job["args"]["storage"] == str(tmp_path / "study.log")
    assert job["args"]["base"] == str(tmp_path / "base.yml")


def runner_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser()
    parser.add_argument("--storage")
    runner.add_runner_arguments(parser)
    parser.add_argument("--out")
    parser.add_argument("--base", type=pathlib.Path)
    return parser


def test_the_runner_makes_every_path_argument_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    args = runner_parser().parse_args(["--storage", "sqlite:///studies/s.db", "--out", "o", "--base", "b.yml"])
    assert args.storage == f"sqlite:///{tmp_path / 'studies' / 's.db'}"
    assert args.out == str(tmp_path / "o")
    assert args.base == tmp_path / "b.yml" and isinstance(args.base, pathlib.Path)
    args, _ = runner_parser().parse_known_args(["--storage", "journal.log"])
    assert args.storage == str(tmp_path / "journal.log")


@pytest.mark.parametrize("address", ["sqlite:////abs/s.db", "sqlite:///:memory:", "sqlite://",
                                     "postgresql://user@host/db", "mysql+pymysql://host/db", "/abs/journal.log"])
def test_an_absolute_or_server_storage_is_kept(address):
    assert runner.absolute_storage(address) == address
