"""``python -m sb3_xdomain.experiments.compare`` at a tiny size."""

import csv
import json

import pytest

from sb3_xdomain.experiments import compare, compare_tables

TINY = ["--seeds", "1", "--jobs", "1", "--max-steps", "64", "--domains", "SM", "HC", "--n-trajectories", "4"]


def read_csv(path):
    with open(path, newline="") as stream:
        reader = csv.DictReader(stream)
        return reader.fieldnames, list(reader)


def test_value_at_and_steps_to_reach():
    history = [[0, -10.0, -12.0], [100, -5.0, -6.0], [200, -7.0, -4.0]]
    assert compare_tables.value_at(history, 150) == -5.0  # the last evaluation at or before the budget
    assert compare_tables.value_at(history, 150, column=2) == -6.0
    assert compare_tables.value_at(history, 200) == -7.0
    assert compare_tables.steps_to_reach(history, -6.0, limit=1000) == 100
    assert compare_tables.steps_to_reach(history, -4.5, limit=1000, column=2) == 200
    assert compare_tables.steps_to_reach(history, -4.5, limit=150, column=2) == float("inf")
    assert compare_tables.steps_to_reach(history, 0.0, limit=1000) == float("inf")


def test_compare_end_to_end_and_cache(tmp_path, capsys):
    out = tmp_path / "compare"
    methods = ["CrossDomainPGELLA", "ARS", "PPO-MLP", "PPO-linear"]  # in compare.METHODS order
    argv = [*TINY, "--tasks", "first", "--methods", *methods, "--out", str(out)]
    assert compare.main(argv) == 0
    header, rows = read_csv(out / "compare.csv")
    assert header == ["domain", "method", "steps", "return_mean", "ci_low", "ci_high", "n_seeds"]
    assert [(r["domain"], r["method"]) for r in rows] == [(d, m) for d in ("SM", "HC") for m in methods]
    assert all(r["n_seeds"] == "1" and int(r["steps"]) >= 4 * 50 for r in rows)
    assert {r["steps"] for r in rows if r["domain"] == "SM"} == {rows[0]["steps"]}  # one budget for every method
    stochastic_header, stochastic = read_csv(out / "compare_stochastic.csv")
    assert stochastic_header == header and len(stochastic) == len(rows)
    # ARS's policy is deterministic: both evaluations agree; the lifelong learner's explores with sigma
    for mean, noisy in zip(rows, stochastic):
        assert (mean["return_mean"] == noisy["return_mean"]) == (mean["method"] == "ARS")
    header, steps = read_csv(out / "steps_to_reach.csv")
    assert header == ["domain", "method", "target_method", "median_steps", "n_reached", "n_seeds"]
    assert len(steps) == 2 * 4 * 3 and all(r["method"] != r["target_method"] for r in steps)
    assert all(r["median_steps"] == "inf" or float(r["median_steps"]) >= 0 for r in steps)
    header, paired = read_csv(out / "paired.csv")
    assert header == ["domain", "comparison", "mode", "mean", "ci_low", "ci_high", "n_seeds"]
    assert {(r["comparison"], r["mode"]) for r in paired} == {
        (f"CrossDomainPGELLA-{m}", mode) for m in ("PPO-MLP", "PPO-linear", "ARS") for mode in compare.MODES}
    _, stream = read_csv(out / "compare_stream.csv")  # --tasks first: only each domain's first task
    assert {r["task_index"] for r in stream} == {"0"} and len(stream) == 2 * 4
    markdown = (out / "compare.md").read_text()
    assert "mean action (mean_action)" in markdown and "stochastic policy (stochastic)" in markdown
    info = json.loads((out / "run.json").read_text())
    assert info["seeds"] == [0] and info["wall_time_s"] > 0 and "sb3-contrib" in info["versions"]
    assert sorted(info["computed"]) == sorted(f"{m}_0" for m in methods)
    capsys.readouterr()

    # a second run reuses every cached run and writes the same tables
    assert compare.main(argv) == 0
    assert "Reusing 1 cached seed(s) and 3 cached (seed, method) run(s)" in capsys.readouterr().err
    assert read_csv(out / "compare.csv")[1] == rows
    assert json.loads((out / "run.json").read_text())["computed"] == []


def test_compare_every_task_of_the_stream_with_the_limit(tmp_path):
    """``--tasks all``: every task of the suite, PG-ELLA through the same stream, a tuned baseline from its packaged
    rl-zoo3 file, the limit and the zero policy; the fraction of the limit is 1 for the limit and 0 for zero."""
    out = tmp_path / "stream"
    methods = ["CrossDomainPGELLA", "PGELLA", "ARS-tuned", "Ceiling", "Zero"]
    tiny = ["--seeds", "1", "--jobs", "1", "--max-steps", "64", "--domains", "SM", "DM", "--n-trajectories", "4"]
    assert compare.main([*tiny, "--methods", *methods, "--out", str(out)]) == 0
    header, stream = read_csv(out / "compare_stream.csv")
    assert header == ["domain", "task_index", "method", "steps", "return_mean", "ci_low", "ci_high", "n_seeds"]
    assert [(r["domain"], r["task_index"], r["method"]) for r in stream] == [
        (d, str(i), m) for d in ("SM", "DM") for i in range(3) for m in methods]
    value = {(r["domain"], r["task_index"], r["method"]): float(r["return_mean"]) for r in stream}
    for domain in ("SM", "DM"):
        for i in map(str, range(3)):
            # the limit starts from the LQR gain and only climbs from the best of it and the zero policy
            assert value[domain, i, "Ceiling"] > value[domain, i, "Zero"]
            assert value[domain, i, "CrossDomainPGELLA"] <= value[domain, i, "Ceiling"] + 1e-6
    _, fraction = read_csv(out / "fraction.csv")
    shares = {(r["domain"], r["method"]): float(r["fraction_mean"]) for r in fraction}
    assert all(shares[d, "Ceiling"] == pytest.approx(1.0) and shares[d, "Zero"] == 0.0 for d in ("SM", "DM"))
    header, reach = read_csv(out / "steps_to_reach_stream.csv")
    assert header == ["domain", "task_index", "method", "target_method", "median_steps", "median_ratio",
                      "n_reached", "n_runs"]
    # every learner but the lifelong one, per task position; the references learn nothing
    assert {(r["domain"], r["task_index"], r["method"]) for r in reach} == {
        (d, str(i), m) for d in ("SM", "DM") for i in range(3) for m in ("PGELLA", "ARS-tuned")}
    assert all(r["target_method"] == "CrossDomainPGELLA" for r in reach)
    info = json.loads((out / "run.json").read_text())
    assert info["tuned"] == {"ARS-tuned": "hyperparams/ars.yml"}
    assert "Zero_0" not in info["computed"] and "Ceiling_0" in info["computed"]
