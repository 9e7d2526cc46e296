"""The experiments' one runner: seeds × jobs in worker processes, with a progress bar, on joblib.

``--jobs N`` runs jobs in N local processes (joblib's ``loky`` backend); ``--backend dask --scheduler ADDRESS`` sends
them to a Dask cluster through joblib's Dask backend (``pip install "dask[distributed]"``), so the same command
runs on a laptop or a cluster. Every job is a call ``function(**kwargs)`` of a module-level function; each worker
uses one BLAS and torch thread (the jobs are the parallelism). What a job caches (a finished seed) is its own
business: :func:`sb3_xdomain.experiments.cli.run_cached_seeds` runs only the seeds not cached yet.
"""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from tqdm.auto import tqdm

BACKENDS = ("loky", "dask")
#: The destinations of the paths the jobs write or read (the output folder; tune's base configuration), made absolute
#: once parsed (:func:`add_runner_arguments`).
OUTPUT_DESTINATIONS = ("out", "base")
#: The destinations of storage addresses the jobs open (tune's Optuna ``--storage``): a journal file (no ``://``) or
#: an SQLite URL with a relative file is made absolute; another database URL names a server and is kept.
STORAGE_DESTINATIONS = ("storage",)
_SQLITE = "sqlite:///"


def add_runner_arguments(parser: argparse.ArgumentParser, jobs_help: str = "Worker processes.") -> None:
    """
    Add ``--jobs``, ``--backend`` and ``--scheduler`` to an experiment's command line, and make its ``--out`` (and
    the other paths the jobs are given: :data:`OUTPUT_DESTINATIONS`, :data:`STORAGE_DESTINATIONS`) absolute once
    parsed (whether they are added before or after these): a Dask worker would read a relative path from its own
    working directory, so the client would not find what the workers wrote, nor the workers what the client named.
    """
    parser.add_argument("--jobs", type=int, default=1, help=jobs_help)
    parser.add_argument("--backend", choices=BACKENDS, default="loky",
                        help="Where jobs run: local processes (loky) or a Dask cluster (dask, with --scheduler).")
    parser.add_argument("--scheduler", default=None,
                        help="Address of the Dask scheduler (e.g. tcp://10.0.0.5:8786) for --backend dask.")
    parse_known_args = parser.parse_known_args

    # argparse has no hook after parsing; parse_args and parse_known_args both end in parse_known_args.
    def parse_with_absolute_outputs(*args: Any, **kwargs: Any) -> tuple[argparse.Namespace, list[str]]:
        namespace, rest = parse_known_args(*args, **kwargs)
        absolute_outputs(namespace)
        return namespace, rest

    parser.parse_known_args = parse_with_absolute_outputs  # type: ignore[method-assign]


def absolute_outputs(namespace: argparse.Namespace) -> argparse.Namespace:
    """
    Make the paths of parsed arguments (:data:`OUTPUT_DESTINATIONS`) absolute, keeping their type, and the files of
    storage addresses (:data:`STORAGE_DESTINATIONS`).
    """
    for name in OUTPUT_DESTINATIONS:
        value = getattr(namespace, name, None)
        if isinstance(value, str | os.PathLike) and not os.path.isabs(value):
            setattr(namespace, name, type(value)(os.path.abspath(value)))
    for name in STORAGE_DESTINATIONS:
        value = getattr(namespace, name, None)
        if isinstance(value, str):
            setattr(namespace, name, absolute_storage(value))
    return namespace


def absolute_storage(address: str) -> str:
    """
    A storage address whose file is named absolutely: a journal file's path (no ``://``), or an SQLite URL's file
    (``sqlite:///study.db`` → ``sqlite:////…/study.db``; SQLAlchemy reads three slashes as relative, four as
    absolute). Another URL (a database server, an in-memory SQLite) is returned as it is.
    """
    if "://" not in address:
        return os.path.abspath(address)
    if address.startswith(_SQLITE):
        path = address[len(_SQLITE):]
        if path and not path.startswith(("/", ":memory:")) and not path.startswith("?"):
            return _SQLITE + os.path.abspath(path)
    return address


def limit_threads() -> None:
    """One BLAS / torch thread per worker process: the seeds are the parallelism (and BLAS is no help here)."""
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:  # pragma: no cover - threadpoolctl comes with scikit-learn
        pass
    import torch

    torch.set_num_threads(1)


def _call(function: Callable[..., Any], kwargs: dict[str, Any]) -> Any:
    limit_threads()
    return function(**kwargs)


@contextlib.contextmanager
def _backend(backend: str, scheduler: str | None, n_jobs: int) -> Iterator[None]:
    import joblib

    if backend == "loky":
        with joblib.parallel_config(backend="loky", n_jobs=n_jobs, inner_max_num_threads=1):
            yield
        return
    if backend != "dask":
        raise ValueError(f"backend must be one of {BACKENDS}, not {backend!r}.")
    try:
        from dask.distributed import Client
    except ImportError as error:
        raise ImportError('--backend dask needs Dask: pip install "dask[distributed]"') from error
    if scheduler is None:
        raise ValueError("--backend dask needs --scheduler ADDRESS (the Dask scheduler to send the jobs to).")
    with Client(scheduler), joblib.parallel_config(backend="dask", n_jobs=n_jobs):
        yield


def run_jobs(
    function: Callable[..., Any],
    jobs: Sequence[dict[str, Any]],
    n_jobs: int = 1,
    backend: str = "loky",
    scheduler: str | None = None,
    units: Sequence[int] | None = None,
    description: str = "jobs",
    verbose: bool = True,
    on_result: Callable[[Any], str | None] | None = None,
) -> list[Any]:
    """
    ``function(**job)`` for every job, in ``n_jobs`` workers (in this process when ``n_jobs == 1`` and
    ``backend == "loky"``), with a progress bar.

    :param function: A module-level function (it is pickled to the workers).
    :param jobs: Its keyword arguments, one dict per job.
    :param n_jobs: Workers.
    :param backend: ``"loky"`` (local processes) or ``"dask"`` (the cluster at ``scheduler``).
    :param scheduler: The Dask scheduler's address.
    :param units: Progress units of each job (default 1 each).
    :param description: The progress bar's label.
    :param verbose: Show the progress bar.
    :param on_result: Called with each result as it arrives; what it returns is shown beside the bar.
    :return: The results, in the order of ``jobs``.
    """
    import joblib

    units = list(units) if units is not None else [1] * len(jobs)
    bar = tqdm(total=sum(units), desc=description, unit="unit", disable=not verbose, smoothing=0.05)
    results: list[Any] = [None] * len(jobs)
    try:
        if n_jobs <= 1 and backend == "loky":
            outputs: Any = ((i, _call(function, job)) for i, job in enumerate(jobs))
            for i, result in outputs:
                _collect(results, i, result, units, bar, on_result)
            return results
        with _backend(backend, scheduler, n_jobs):
            parallel = joblib.Parallel(return_as="generator_unordered")
            indexed = parallel(joblib.delayed(_indexed)(i, function, job) for i, job in enumerate(jobs))
            for i, result in indexed:
                _collect(results, i, result, units, bar, on_result)
        return results
    finally:
        bar.close()


def _indexed(index: int, function: Callable[..., Any], kwargs: dict[str, Any]) -> tuple[int, Any]:
    return index, _call(function, kwargs)


def _collect(results: list[Any], index: int, result: Any, units: Sequence[int], bar: tqdm,
             on_result: Callable[[Any], str | None] | None) -> None:
    results[index] = result
    bar.update(units[index])
    note = on_result(result) if on_result is not None else None
    if note:
        bar.set_postfix_str(note)
