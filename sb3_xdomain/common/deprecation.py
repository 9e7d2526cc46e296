"""Old import paths kept for one release: a module whose names moved forwards them with a ``DeprecationWarning``."""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Callable
from typing import Any

#: Old module → where its names live now (0.2 moved the algorithm's parts out of ``sb3_xdomain.common``).
MOVED_MODULES: dict[str, tuple[str, ...]] = {
    "sb3_xdomain.common.base_learners": ("sb3_xdomain.learners.base", "sb3_xdomain.learners.gradient",
                                         "sb3_xdomain.common.trajectories"),
    "sb3_xdomain.common.natural_gradient": ("sb3_xdomain.learners.natural_gradient",),
    "sb3_xdomain.common.random_search": ("sb3_xdomain.learners.random_search",),
    "sb3_xdomain.common.knowledge_base": ("sb3_xdomain.knowledge.base", "sb3_xdomain.knowledge.statistics",
                                          "sb3_xdomain.knowledge.validation", "sb3_xdomain.knowledge.update_rules"),
    "sb3_xdomain.common.knowledge": ("sb3_xdomain.knowledge.lifelong",),
    "sb3_xdomain.common.callbacks": ("sb3_xdomain.cdpgella.callbacks",),
    "sb3_xdomain.common.evaluation": ("sb3_xdomain.cdpgella.evaluation",),
    "sb3_xdomain.experiments.compare_ppo": ("sb3_xdomain.experiments.compare",),
}


def forward_to_new_modules(old: str) -> Callable[[str], Any]:
    """
    A module ``__getattr__`` for ``old`` that finds each name in its new module (:data:`MOVED_MODULES`), with a
    ``DeprecationWarning`` naming the new path. The new modules are imported on first use only, so an old module
    adds no import edge to the package's layers.

    :param old: The old module's name (``__name__``).
    :return: The function to assign to the old module's ``__getattr__``.
    """
    targets = MOVED_MODULES[old]

    def __getattr__(name: str) -> Any:
        if name.startswith("__"):
            raise AttributeError(name)
        for target in targets:
            module = importlib.import_module(target)
            if hasattr(module, name):
                warnings.warn(
                    f"{old}.{name} moved to {target}.{name}; the old path is removed in the next release.",
                    DeprecationWarning,
                    stacklevel=2,
                )
                return getattr(module, name)
        raise AttributeError(f"module {old!r} has no attribute {name!r} (its names moved to {', '.join(targets)})")

    return __getattr__
