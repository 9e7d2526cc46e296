"""The experiments' runner: the same jobs give the same results in this process, in local workers, on Dask."""

from __future__ import annotations

import numpy as np
import pytest

from sb3_xdomain.experiments import reproduce
from sb3_xdomain.experiments.runner import run_jobs

SHORT = ["--rounds-cap", "6", "--eval-iterations", "2", "--n-trajectories", "6", "--domains", "SM", "HC",
         "--tasks-per-domain", "1", "--quiet", "--no-plots"]


def draw(seed: int, n: int) -> list[float]:
    return np.random.default_rng(seed).standard_normal(n).tolist()


def test_results_come_back_in_the_order_of_the_jobs():
    jobs = [{"seed": seed, "n": 3} for seed in (5, 1, 9, 2)]
    expected = [draw(**job) for job in jobs]
    assert run_jobs(draw, jobs, n_jobs=1, verbose=False) == expected
    assert run_jobs(draw, jobs, n_jobs=2, verbose=False) == expected
    with pytest.raises(ValueError, match="backend"):
        run_jobs(draw, jobs, n_jobs=2, backend="mpi", verbose=False)
    with pytest.raises(ValueError, match="--scheduler"):
        run_jobs(draw, jobs, n_jobs=2, backend="dask", verbose=False)


@pytest.fixture(scope="module")
def dask_scheduler():
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_dask_backend_gives_the_same_results(dask_scheduler):
    jobs = [{"seed": seed, "n": 4} for seed in range(5)]
    assert run_jobs(draw, jobs, n_jobs=2, backend="dask", scheduler=dask_scheduler, verbose=False) == [
        draw(**job) for job in jobs
    ]


def test_reproduce_on_a_dask_cluster_matches_a_local_run(tmp_path, dask_scheduler):
    local, cluster = tmp_path / "local", tmp_path / "cluster"
    assert reproduce.main(["--figure", "2", "--seeds", "2", "--jobs", "1", "--out", str(local), *SHORT]) == 0
    assert reproduce.main(["--figure", "2", "--seeds", "2", "--jobs", "2", "--backend", "dask", "--scheduler",
                           dask_scheduler, "--out", str(cluster), *SHORT]) == 0
    for seed in (0, 1):
        with np.load(local / "seeds" / f"fig2_{seed}.npz") as a, np.load(cluster / "seeds" / f"fig2_{seed}.npz") as b:
            assert np.array_equal(a["curves"], b["curves"])
