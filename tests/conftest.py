"""Helpers shared by the test modules: exact equality of nested states, a model's learned state, editing a saved
model's zip (``from conftest import ...``; the test folder is on the import path); and hypothesis without an
example database."""

from __future__ import annotations

import copy
import json
import os
import pathlib
import tempfile
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

# Nothing of hypothesis in the source tree (it writes .hypothesis/ by default: examples, and a cache of constants).
set_hypothesis_home_dir(os.path.join(tempfile.gettempdir(), "sb3-xdomain-hypothesis"))
settings.register_profile("sb3-xdomain", database=None)
settings.load_profile("sb3-xdomain")


def same(a: Any, b: Any) -> bool:
    """Exact equality of nested states: dicts, sequences, arrays and tensors bit for bit, floats by their bits."""
    if isinstance(a, dict):
        return isinstance(b, dict) and set(a) == set(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, th.Tensor):
        return (isinstance(b, th.Tensor) and a.dtype == b.dtype and a.shape == b.shape
                and a.detach().cpu().numpy().tobytes() == b.detach().cpu().numpy().tobytes())
    if isinstance(a, np.ndarray):
        return (isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape
                and a.tobytes() == b.tobytes())
    if isinstance(a, float):
        return isinstance(b, float) and np.float64(a).tobytes() == np.float64(b).tobytes()
    return type(a) is type(b) and a == b


def model_state(model: Any) -> dict[str, Any]:
    """Everything a round may change in a lifelong model (copies): what a failed round must leave as it was."""
    return {
        "parameters": copy.deepcopy(model.get_parameters()),
        "task_info": copy.deepcopy(model._task_info),
        "rng": copy.deepcopy(model._rng.bit_generator.state),
        "num_timesteps": model.num_timesteps,
        "n_rounds": model.n_rounds,
        "sigma": model.policy.current_sigma,
        "pending": (list(model._pending_basis_groups), list(model._pending_reencode)),
    }


def rewrite(source: pathlib.Path, target: pathlib.Path,
            edit: Callable[[dict[str, bytes]], dict[str, bytes]]) -> pathlib.Path:
    """Copy a model zip through ``edit`` (entry name → bytes, in and out): how a crafted or corrupt file is made."""
    with zipfile.ZipFile(source) as archive:
        entries = {name: archive.read(name) for name in archive.namelist()}
    entries = edit(entries)
    with zipfile.ZipFile(target, "w") as archive:
        for name, content in entries.items():
            archive.writestr(name, content)
    return target


def set_data_entry(key: str, value: Any):
    """An edit for :func:`rewrite`: the file's ``data`` entry with ``key`` set to ``value``."""

    def edit(entries):
        data = json.loads(entries["data"])
        data[key] = value
        entries["data"] = json.dumps(data).encode()
        return entries

    return edit
