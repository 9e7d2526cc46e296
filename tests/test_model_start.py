"""``new_task_start="model"``: a new task of a known group starts from the LQR of its own reward-free model under its
group's cost (``docs/prior.md``, "A start from the task's own model")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, MultiDomainTaskStream, StopTrainingWhenAllTasksSeen, make_suite_stream
from sb3_xdomain.envs import make_paper_suite
from sb3_xdomain.experiments.heldout import mean_action_return


def learned(start, seed=0, **kwargs):
    stream = make_suite_stream(suite_seed=seed, tasks_per_domain=2, domains=("CP",), order_seed=seed, horizon=50)
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=10, horizon=50, new_task_start=start,
                              seed=seed, **kwargs)
    model.learn(4 * 10 * 50)
    return model


def new_cart_pole(seed):
    specs = make_paper_suite(seed=seed, tasks_per_domain=3, domains=("CP",))[2:]
    return MultiDomainTaskStream(specs, seed=seed).tasks[0]


def test_model_start_holds_the_pole_zero_shot_and_adapt_keeps_nothing():
    model = learned("model")
    steps = model.num_timesteps
    for seed in (1, 2, 3):
        task = new_cart_pole(seed)
        own = model.adapt(task, 0, rng=4)
        assert model.num_timesteps == steps and model._model_starts == {}  # adapt changes nothing
        model.new_task_start = "prior"
        assert not np.allclose(model.adapt(task, 0, rng=4), own)
        model.new_task_start = "model"
        zero, start = (mean_action_return(model, task, weights, 9) for weights in (np.zeros_like(own), own))
        # The cart-pole's zero policy drops the pole (about -600); the LQR of the task's own model holds it.
        assert start > zero + 0.5 * abs(zero)


def test_model_start_counts_its_steps_and_is_dropped_after_the_first_round():
    model = learned("model")
    stream = model.task_stream
    task = stream.add_task(make_paper_suite(seed=5, tasks_per_domain=3, domains=("CP",))[2], name="CP-new")
    before = model.num_timesteps
    assert model.prepare_new_task(task)
    start = model._model_starts[task.name]
    assert start is not None and np.any(start)
    assert model.num_timesteps > before  # the random-policy steps of the task and of its group's tasks
    np.testing.assert_array_equal(model.start_weights(task), start)
    assert not model.prepare_new_task(task)  # once per task
    model.collect_round(task)
    assert task.name not in model._model_starts


def test_model_start_falls_back_to_the_prior_without_a_group_and_is_not_saved(tmp_path):
    model = learned("model")
    helicopter = MultiDomainTaskStream(make_paper_suite(seed=0, tasks_per_domain=1, domains=("HC",)), seed=0).tasks[0]
    assert not np.any(model.adapt(helicopter, 0, rng=1))  # an unknown group: no prior, no group cost
    task = new_cart_pole(1)
    model.save(tmp_path / "model.zip")
    loaded = CrossDomainPGELLA.load(tmp_path / "model.zip", env=model.task_stream)
    assert loaded.new_task_start == "model" and loaded._model_starts == {}
    np.testing.assert_allclose(loaded.adapt(task, 0, rng=2), model.adapt(task, 0, rng=2))


@pytest.mark.parametrize("start", ["prior", "zero"])
def test_other_starts_draw_no_reward_free_trajectories(start):
    model = learned(start)
    task = new_cart_pole(1)
    assert not model.prepare_new_task(task)
    assert model._model_starts == {}



def test_adapt_refuses_another_task_under_a_learned_name():
    model = learned("model")
    spec = make_paper_suite(seed=7, tasks_per_domain=2, domains=("CP",))[1]  # named CP-1, as a learned task
    impostor = MultiDomainTaskStream([spec], seed=7).tasks[0]
    assert model.knowledge.has_task(impostor.name)
    before = model.knowledge.theta(impostor.name).copy()
    with pytest.raises(ValueError, match="not the task of that name"):
        model.adapt(impostor, 0)
    np.testing.assert_array_equal(model.knowledge.theta(impostor.name), before)
    own = next(task for task in model.task_stream.tasks if task.name == impostor.name)
    np.testing.assert_array_equal(model.adapt(own, 0), before)


def test_a_double_cart_pole_the_prior_drops_starts_from_its_own_model_holding_the_poles():
    # The case of notebook 2's last cell: the prior of three learned double cart-poles is too stiff for this one.
    stream = make_suite_stream(suite_seed=0, tasks_per_domain=3, domains=("DCP",), order_seed=0, horizon=50)
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, seed=0, new_task_start="model")
    model.learn(100 * model.n_trajectories * 50, callback=StopTrainingWhenAllTasksSeen(min_rounds=2))
    spec = make_paper_suite(seed=2, tasks_per_domain=3, domains=("DCP",))[2]
    task = MultiDomainTaskStream([dataclasses.replace(spec, name="DCP-new")], seed=2).tasks[0]
    own = model.adapt(task, 0, rng=0)
    model.new_task_start = "prior"
    prior = model.adapt(task, 0, rng=0)
    zero, prior_return, own_return = (mean_action_return(model, task, weights, 0)
                                      for weights in (np.zeros_like(own), prior, own))
    assert own_return > zero + 0.5 * abs(zero)  # the zero policy drops the poles (about -1200)
    assert own_return > prior_return + 0.5 * abs(zero)
