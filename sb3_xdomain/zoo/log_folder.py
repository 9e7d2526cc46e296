"""
The safety check of ``enjoy``: a run's ``config.yml`` and ``args.yml`` read safely (:class:`LogFolderLoader`) and
refused when rl-zoo3 would run code from them (:func:`check_log_folder`, :class:`UnsafeLogFolderError`).
"""

from __future__ import annotations

import os
from collections import OrderedDict

import yaml

from sb3_xdomain.zoo.algorithms import ZOO_ALGOS
from sb3_xdomain.zoo.yml_entries import UNSUPPORTED_KEYS, literal_data


class UnsafeLogFolderError(Exception):
    """A log folder that ``enjoy`` refuses to hand to rl-zoo3, which would run code from it (see
    :func:`check_log_folder`). Not a ``ValueError``: rl-zoo3's ``enjoy`` takes those for a model to download."""


class LogFolderLoader(yaml.SafeLoader):
    """
    ``yaml.SafeLoader`` and the two Python tags that rl-zoo3's ``train`` writes into ``config.yml`` and ``args.yml``
    (``yaml.dump`` of an ``OrderedDict``, and of a tuple from ``--env-kwargs``), built as those plain objects. Any
    other tag is an error, where rl-zoo3's ``yaml.UnsafeLoader`` would construct it (``!!python/object/apply:os.system
    [...]`` runs a command).
    """


def _construct_ordered_dict(loader: LogFolderLoader, node: yaml.Node) -> OrderedDict:
    # yaml.dump writes an OrderedDict as its one constructor argument, the list of [key, value] pairs.
    arguments = loader.construct_sequence(node, deep=True) if isinstance(node, yaml.SequenceNode) else None
    if not arguments or len(arguments) != 1 or not all(isinstance(p, list) and len(p) == 2 for p in arguments[0]):
        raise yaml.constructor.ConstructorError(None, None, "an OrderedDict yaml.dump did not write", node.start_mark)
    return OrderedDict(arguments[0])


_PYTHON_TAG = "tag:yaml.org,2002:python/"
LogFolderLoader.add_constructor(f"{_PYTHON_TAG}object/apply:collections.OrderedDict", _construct_ordered_dict)
LogFolderLoader.add_constructor(f"{_PYTHON_TAG}tuple", lambda loader, node: tuple(loader.construct_sequence(node)))


def check_log_folder(stats_path: str, algo: str) -> None:
    """
    Read a run's ``config.yml`` and ``args.yml`` (in ``<log folder>/<env name>/``) as rl-zoo3's ``enjoy`` will, but
    safely, and refuse what would run code: rl-zoo3 loads them with ``yaml.UnsafeLoader``, passes a string
    ``normalize`` to ``eval``, unpickles ``vecnormalize.pkl`` when ``normalize`` is set, and imports and calls the
    ``env_wrapper``/``vec_env_wrapper`` it names. Accepted: plain YAML data and the tags rl-zoo3's ``train`` writes
    (:class:`LogFolderLoader`), a ``normalize`` string that is a literal or ``dict(...)`` of literals; for this
    package's algorithms, no key that the zoo's ``train`` refuses and no pickle file. rl-zoo3 is not changed: for its
    own algorithms an ``env_wrapper`` it names is still imported and called (trust the folders you play).

    :param stats_path: The folder of ``config.yml`` and ``args.yml``.
    :param algo: The rl-zoo3 name of the algorithm.
    :raises UnsafeLogFolderError: Naming the file and what it holds.
    """
    for name in ("config.yml", "args.yml"):
        path = os.path.join(stats_path, name)
        if not os.path.isfile(path):
            continue
        try:
            with open(path) as handle:
                content = yaml.load(handle, Loader=LogFolderLoader)
        except yaml.constructor.ConstructorError as error:
            raise UnsafeLogFolderError(
                f"{path} holds a Python object that rl-zoo3 would construct with yaml.UnsafeLoader, running code from "
                f"the file ({error}). The zoo's enjoy accepts plain YAML and the tags rl-zoo3's train writes "
                "(!!python/object/apply:collections.OrderedDict, !!python/tuple). Do not play this folder."
            ) from error
        except (yaml.YAMLError, RecursionError) as error:  # RecursionError: nested deeper than Python recurses
            raise UnsafeLogFolderError(f"{path} is not valid YAML: {error!r}") from error
        if name != "config.yml":
            continue
        if not isinstance(content, dict):
            raise UnsafeLogFolderError(f"{path} does not hold a mapping of hyperparameters, as rl-zoo3's train writes.")
        try:
            _ = isinstance(content.get("normalize"), str) and literal_data(content["normalize"])
        except ValueError:
            raise UnsafeLogFolderError(f"{path}: normalize={content['normalize']!r} is code, which rl-zoo3 eval()s; "
                                       "a literal or dict(key=literal, ...) is accepted.") from None
        refused = [key for key in UNSUPPORTED_KEYS if key in content] if algo in ZOO_ALGOS else []
        if refused:
            raise UnsafeLogFolderError(f"{path} sets {', '.join(refused)}, which the zoo's train refuses for {algo}: "
                                       "rl-zoo3's enjoy would import, call or unpickle what they name.")
    pickles = [name for name in ("vecnormalize.pkl", "obs_rms.pkl") if os.path.exists(os.path.join(stats_path, name))]
    if algo in ZOO_ALGOS and pickles:
        raise UnsafeLogFolderError(f"{os.path.join(stats_path, pickles[0])}: the zoo's train never writes it for "
                                   f"{algo}, and rl-zoo3's enjoy would unpickle it (run code from it).")
