"""The keyword arguments a class's constructor accepts, through ``**kwargs`` handed up the class hierarchy."""

from __future__ import annotations

import inspect


def constructor_arguments(cls: type) -> list[str]:
    """
    The keyword arguments of ``cls(...)``: its ``__init__``'s, then, while an ``__init__`` takes ``**kwargs``, those
    of the next class up that defines one (how the algorithms and the base learners pass settings to their parents).

    :param cls: The class.
    :return: The public argument names, most specific class first.
    """
    names: dict[str, None] = {}
    for klass in cls.__mro__:
        if "__init__" not in vars(klass) or klass is object:
            continue
        parameters = list(inspect.signature(klass.__init__).parameters.values())[1:]
        names.update((p.name, None) for p in parameters if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL))
        if not any(p.kind is p.VAR_KEYWORD for p in parameters):
            break
    return [name for name in names if not name.startswith("_")]
