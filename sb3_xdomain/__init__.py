"""sb3-xdomain: cross-domain lifelong policy-gradient RL (Bou Ammar et al., IJCAI 2015) for Stable-Baselines3."""

import sb3_xdomain.envs  # noqa: F401  (registers the ``xdomain/`` Gymnasium ids)
from sb3_xdomain.cdpgella import PG, PGELLA, CrossDomainPGELLA, LinearGaussianPolicy
from sb3_xdomain.cdpgella.callbacks import (
    BasisUpdateCallback,
    LifelongEvaluationCallback,
    ReencodeCallback,
    StopTrainingWhenAllTasksSeen,
)
from sb3_xdomain.common.suites import make_suite_stream, register_suites
from sb3_xdomain.common.task_stream import MultiDomainTaskStream, TaskSpaceError

register_suites()

__version__ = "0.10.0"

__all__ = [
    "PG",
    "PGELLA",
    "BasisUpdateCallback",
    "CrossDomainPGELLA",
    "LifelongEvaluationCallback",
    "LinearGaussianPolicy",
    "MultiDomainTaskStream",
    "ReencodeCallback",
    "StopTrainingWhenAllTasksSeen",
    "TaskSpaceError",
    "make_suite_stream",
]
