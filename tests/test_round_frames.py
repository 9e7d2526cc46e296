"""One round reads top to bottom: inside ``model.learn()``, the L/Ψ update reaches its linear solve and the
re-encoding reaches scikit-learn's ``Lasso.fit`` through at most six frames of the package's own code (issue 20)."""

from __future__ import annotations

import traceback

import scipy.linalg
from sklearn.linear_model import Lasso

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream

MAX_FRAMES = 6


def package_frames() -> list[str]:
    return [f"{frame.filename.rsplit('sb3_xdomain/', 1)[-1]}:{frame.name}" for frame in traceback.extract_stack()
            if "/sb3_xdomain/" in frame.filename]


def test_the_update_and_the_reencoding_are_few_frames_below_learn(monkeypatch):
    stacks: dict[str, list[str]] = {}
    solve, fit = scipy.linalg.solve, Lasso.fit

    def recording_solve(*args, **kwargs):
        frames = package_frames()
        if any(name.endswith(":update_knowledge_basis") for name in frames):
            stacks.setdefault("solve", frames)
        return solve(*args, **kwargs)

    def recording_fit(self, *args, **kwargs):
        frames = package_frames()
        if any(name.endswith(":reencode_pending_tasks") for name in frames):
            stacks.setdefault("lasso", frames)
        return fit(self, *args, **kwargs)

    monkeypatch.setattr(scipy.linalg, "solve", recording_solve)
    monkeypatch.setattr(Lasso, "fit", recording_fit)
    model = CrossDomainPGELLA("LinearGaussianPolicy", make_suite_stream(tasks_per_domain=1, horizon=10),
                              n_trajectories=4, seed=0)
    model.learn(8 * model.trajectories_per_round() * 10)
    assert set(stacks) == {"solve", "lasso"}
    for what, frames in stacks.items():
        assert frames[0] == "cdpgella/cdpgella.py:learn", (what, frames)
        assert len(frames) <= MAX_FRAMES, (what, frames)
