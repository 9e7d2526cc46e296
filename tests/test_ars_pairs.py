"""ARS draws its trajectories in pairs: an odd ``n_trajectories`` is never taken silently (issue 21, item 7). The
constructor and ``learn`` say so (``test_round_and_file_bounds.py``); so does the what-if round of ``adapt``."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream

HORIZON = 10


def make_model(**kwargs):
    stream = make_suite_stream(tasks_per_domain=1, domains=("SM", "CP"), horizon=HORIZON)
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream, n_trajectories=4, seed=0, **kwargs)
    model.learn(2 * 4 * HORIZON)
    return model


def test_an_odd_n_in_adapt_with_ars_warns_where_it_is_called():
    model = make_model()
    task = model.task_stream.tasks[0]
    with pytest.warns(UserWarning, match="n_trajectories=5 makes 2 directions, 4 trajectories in the what-if round") \
            as caught:
        odd = model.adapt(task, 5, rng=1)
    assert caught[0].filename == __file__  # the user's line, not the library's
    # what the warning says: the round is the one of 4 trajectories
    assert np.array_equal(odd, model.adapt(task, 4, rng=1))


@pytest.mark.parametrize("n, base_learner", [(4, "ars"), (6, "ars"), (5, "enac")])
def test_an_even_n_or_a_learner_without_pairs_does_not_warn_in_adapt(n, base_learner):
    model = make_model(base_learner=base_learner)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.adapt(model.task_stream.tasks[0], n, rng=1)
