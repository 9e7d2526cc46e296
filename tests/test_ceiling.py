"""The limit of a linear policy (``python -m sb3_xdomain.experiments.ceiling``)."""

import csv

import numpy as np
import pytest

from sb3_xdomain.envs import make_paper_suite, rollout_returns
from sb3_xdomain.experiments import ceiling
from sb3_xdomain.experiments.compare_tables import EVAL_SEED, N_EVAL


@pytest.fixture(scope="module")
def simple_mass():
    spec = make_paper_suite(seed=1000, tasks_per_domain=1, domains=("SM",))[0]
    return spec.make()


@pytest.fixture(scope="module")
def found(simple_mass):
    return ceiling.task_ceiling(simple_mass)


def test_the_limit_climbs_from_the_lqr_start_and_is_its_own_return(simple_mass, found):
    system = simple_mass.unwrapped
    starts = system.batch_reset(N_EVAL, np.random.default_rng(EVAL_SEED))
    assert found.theta.shape == (1, 2)
    # The reported value is the gain's return on the comparison's start states, by the reference numpy loop.
    assert found.ceiling == pytest.approx(float(rollout_returns(system, found.theta, starts).mean()), abs=1e-12)
    assert found.zero == pytest.approx(float(rollout_returns(system, None, starts).mean()), abs=1e-12)
    assert found.ceiling >= found.lqr > found.zero
    assert found.lqr_action_weight in ceiling.ACTION_WEIGHTS
    # LQR on the true model is a near-optimal start on this linear system, but not the limit: the cost is a norm
    assert found.ceiling > found.lqr + 1e-3


def test_the_limit_is_a_local_optimum_of_the_return(simple_mass, found):
    system = simple_mass.unwrapped
    starts = system.batch_reset(N_EVAL, np.random.default_rng(EVAL_SEED))
    rng = np.random.default_rng(0)
    scale = 0.02 * np.abs(found.theta).max()
    for _ in range(20):
        nearby = found.theta + scale * rng.standard_normal(found.theta.shape)
        assert float(rollout_returns(system, nearby, starts).mean()) <= found.ceiling + 1e-6 * abs(found.ceiling)


def test_fraction_of_limit():
    assert ceiling.fraction_of_limit(-100.0, -100.0, -10.0) == 0.0
    assert ceiling.fraction_of_limit(-10.0, -100.0, -10.0) == 1.0
    assert ceiling.fraction_of_limit(-55.0, -100.0, -10.0) == pytest.approx(0.5)
    assert ceiling.fraction_of_limit(-190.0, -100.0, -10.0) == pytest.approx(-1.0)  # worse than the zero policy


def test_command_writes_one_row_per_task(tmp_path, capsys):
    out = tmp_path / "ceiling"
    assert ceiling.main(["--seeds", "1", "--seed-offset", "1000", "--tasks-per-domain", "2", "--domains", "SM", "DM",
                         "--out", str(out)]) == 0
    with open(out / "ceiling.csv", newline="") as stream:
        reader = csv.DictReader(stream)
        assert tuple(reader.fieldnames) == ceiling.CEILING_HEADER
        rows = list(reader)
    assert [(r["domain"], r["task_index"]) for r in rows] == [("SM", "0"), ("SM", "1"), ("DM", "0"), ("DM", "1")]
    assert all(float(r["ceiling"]) >= float(r["lqr"]) > float(r["zero"]) for r in rows)
    assert "| SM | 2 |" in (out / "ceiling.md").read_text() and "| DM | 2 |" in capsys.readouterr().out
