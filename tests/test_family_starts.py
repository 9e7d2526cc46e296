"""``family_starts``: the starts a domain's exactly known tasks can give a new task, end to end at a tiny size."""

from __future__ import annotations

import csv

import numpy as np

from sb3_xdomain.experiments import family_starts


def test_family_starts_end_to_end(tmp_path):
    assert family_starts.main(["--seeds", "1", "--seed-offset", "5", "--domains", "CP", "--new-tasks", "2",
                               "--max-evaluations", "40", "--out", str(tmp_path)]) == 0
    with open(tmp_path / "family_starts.csv") as handle:
        rows = list(csv.DictReader(handle))
    starts = {"mean", "mean×0.5", "mean×0.75", "mean×1.25", "family", "best-on-known", "own"}
    assert {row["start"] for row in rows} == starts and len(rows) == 2 * len(starts)
    score = {(row["task"], row["start"]): float(row["relative_return"]) for row in rows}
    for task in {row["task"] for row in rows}:
        # The new task's own LQR gain recovers most of the zero policy's cost on the cart-pole.
        assert score[task, "own"] > 0.5
        assert np.isfinite([score[task, start] for start in starts]).all()
    assert "| CP | own | 0 / 2 |" in (tmp_path / "family_starts.md").read_text()


def test_family_gain_is_no_worse_than_the_mean_on_the_known_tasks():
    """Powell starts from the mean gain, so on the known tasks' objective the family gain cannot lose."""
    from sb3_xdomain.envs import make_paper_suite

    known = [spec.make() for spec in make_paper_suite(seed=5, tasks_per_domain=3, domains=("CP",))]
    scores = [family_starts._relative_return_function(env, 3) for env in known]
    gains = np.array([env.unwrapped.reference_gain() for env in known])
    mean = gains.mean(axis=0)
    worst_mean = min(score(mean) for score in scores)
    assert worst_mean > 0  # the mean of three cart-pole LQR gains stabilises each of the three
    family = family_starts.family_gain(scores, mean, max_evaluations=60)
    assert np.mean([score(family) for score in scores]) >= np.mean([score(mean) for score in scores])
    assert len(family_starts.seed_family_starts(5, "CP", 3, 1, max_evaluations=40)) == 7
