"""The transfer experiments end to end at a tiny size: held-out tasks, the acid test, the stability slope."""

from __future__ import annotations

import csv

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from sb3_xdomain.envs.transformed import TransformedObservationEnv, random_coordinates
from sb3_xdomain.experiments import acid, heldout, stability


def read_csv(path):
    with open(path) as handle:
        return list(csv.DictReader(handle))


def test_heldout_end_to_end_and_resumes(tmp_path, capsys):
    argv = ["--seeds", "2", "--suite-sizes", "1", "2", "--heldout-per-domain", "1", "--n-values", "0", "4",
            "--curve-iterations", "2", "--n-trajectories", "8", "--domains", "SM", "HC", "--rounds-cap", "12",
            "--out", str(tmp_path), "--quiet"]
    assert heldout.main(argv) == 0
    rows = read_csv(tmp_path / "heldout.csv")
    assert list(rows[0]) == list(heldout.HELDOUT_HEADER)
    assert {row["method"] for row in rows} == set(heldout.HELDOUT_METHODS)
    assert {(row["domain"], row["n_trajectories"]) for row in rows} == {(d, n) for d in ("SM", "HC") for n in "04"}
    assert all(int(row["n_seeds"]) == 2 for row in rows)
    zero_shot = {row["method"]: float(row["return_mean"]) for row in rows
                 if row["domain"] == "HC" and row["n_trajectories"] == "0"}
    # At n = 0 PG acts with θ = 0 and DomainMean-step with the mean itself.
    assert zero_shot["DomainMean-step"] == zero_shot["DomainMean"]
    assert (tmp_path / "heldout_T2.csv").exists() and (tmp_path / "heldout.png").exists()
    paired = read_csv(tmp_path / "heldout_paired.csv")
    assert {row["baseline"] for row in paired} == {"PG"}
    curves = read_csv(tmp_path / "heldout_curves.csv")
    assert {row["iteration"] for row in curves} == {"0", "1", "2"}
    # A second run reuses both cached seeds and writes the same table.
    before = (tmp_path / "heldout.csv").read_text()
    seed_files = sorted((tmp_path / "seeds").iterdir())
    mtimes = [path.stat().st_mtime_ns for path in seed_files]
    assert heldout.main(argv) == 0
    assert [path.stat().st_mtime_ns for path in sorted((tmp_path / "seeds").iterdir())] == mtimes
    assert (tmp_path / "heldout.csv").read_text() == before


def test_heldout_tasks_are_new_tasks_of_the_domain():
    from sb3_xdomain.envs import make_paper_suite

    suite = make_paper_suite(seed=4, tasks_per_domain=3, domains=("CP",))
    new = heldout.heldout_specs(4, 3, 2, ("CP",), None)
    assert [spec.name for spec in new] == ["CP-new0", "CP-new1"]
    assert all(spec.kwargs != old.kwargs for spec in new for old in suite)
    # The same draws as the suite's continuation: a larger suite holds them.
    longer = make_paper_suite(seed=4, tasks_per_domain=5, domains=("CP",))
    assert [spec.kwargs for spec in new] == [spec.kwargs for spec in longer[3:]]


def test_transformed_task_is_the_inner_task_in_other_coordinates():
    inner = gym.make("xdomain/CartPole-v0")
    coordinates = random_coordinates(4, seed=0)
    env = TransformedObservationEnv(inner, coordinates, n_extra=2)
    check_env(env, skip_render_check=True)
    rng = np.random.default_rng(0)
    observations = env.batch_reset(5, np.random.default_rng(1))
    states = inner.unwrapped.batch_reset(5, np.random.default_rng(1))
    np.testing.assert_allclose(observations[:, :4], states @ coordinates.T)
    actions = rng.standard_normal((5, 1))
    next_obs, rewards, _ = env.batch_step(observations, actions)
    next_states, inner_rewards, _ = inner.unwrapped.batch_step(states, actions)
    np.testing.assert_allclose(next_obs[:, :4], next_states @ coordinates.T, atol=1e-12)
    np.testing.assert_allclose(next_obs[:, 4:], 0.9 * observations[:, 4:])
    np.testing.assert_allclose(rewards, inner_rewards, rtol=1e-12)
    with pytest.raises(ValueError, match="coordinates"):
        TransformedObservationEnv(inner, np.zeros((4, 4)))


def test_acid_end_to_end(tmp_path):
    argv = ["--domain", "SM", "--seeds", "2", "--original-tasks", "2", "--family-tasks", "1", "--new-tasks", "1",
            "--n-values", "0", "4", "--n-trajectories", "8", "--out", str(tmp_path)]
    assert acid.main(argv) == 0
    rows = read_csv(tmp_path / "acid.csv")
    assert {row["method"] for row in rows} == set(acid.ACID_METHODS)
    assert all(np.isfinite(float(row["return_mean"])) for row in rows)
    assert {row["method"] for row in read_csv(tmp_path / "acid_paired.csv")} == set(acid.ACID_METHODS[1:])


def test_stability_slope_recovers_a_known_rate():
    rounds = np.arange(1, 101, dtype=np.float64)
    assert stability.log_log_slope(3.0 / rounds, skip=5) == pytest.approx(-1.0)
    assert stability.log_log_slope(2.0 * rounds**-0.5, skip=5) == pytest.approx(-0.5)


def test_stability_end_to_end(tmp_path):
    argv = ["--seeds", "2", "--tasks-per-domain", "4", "--domains", "SM", "HC", "--skip", "2",
            "--set", "common.learning_rate=0.02", "--out", str(tmp_path)]
    assert stability.main(argv) == 0
    rows = read_csv(tmp_path / "stability.csv")
    assert len(rows) == 2 * 8
    assert all(float(row["delta_L"]) >= 0 for row in rows)
    slopes = read_csv(tmp_path / "stability_slopes.csv")
    assert [row["quantity"] for row in slopes] == list(stability.QUANTITIES)


def test_reproduce_figure_heldout_forwards(tmp_path):
    from sb3_xdomain.experiments import reproduce

    argv = ["--figure", "heldout", "--seeds", "1", "--domains", "SM", "--n-trajectories", "8", "--rounds-cap", "6",
            "--out", str(tmp_path), "--quiet", "--no-plots"]
    assert reproduce.main(argv) == 0
    rows = read_csv(tmp_path / "heldout.csv")
    assert {row["domain"] for row in rows} == {"SM"}
    assert not (tmp_path / "heldout.png").exists()
    import json

    assert json.loads((tmp_path / "run.json").read_text())["heldout"]["seeds"] == [0]


@pytest.mark.slow
def test_heldout_full_protocol_knowledge_beats_one_step_from_zero(tmp_path):
    # The held-out figure at the paper's sizes on 10 seeds: after 10 trajectories of a new task, Cross-Domain's
    # policy is ahead of PG's step from θ = 0 on the same samples on at least 4 of the 6 domains (paired interval
    # above zero). Measured on seeds 0-29: all six.
    assert heldout.main(["--seeds", "10", "--suite-sizes", "3", "--jobs", "2", "--out", str(tmp_path), "--quiet"]) == 0
    rows = read_csv(tmp_path / "heldout_paired.csv")
    wins = [row["domain"] for row in rows if row["method"] == "CrossDomainPGELLA" and row["n_trajectories"] == "10"
            and float(row["ci_low"]) > 0]
    assert len(wins) >= 4, wins
