"""Flat tensor state dicts with SB3's (PyTorch's) key checks, for what is not an ``nn.Module``.

SB3's ``get_parameters`` returns, per object, a state dict mapping names to tensors, and ``set_parameters`` loads it
with ``load_state_dict(state, strict=exact_match)``: a missing or unexpected key raises a ``RuntimeError``. The
knowledge of a lifelong learner is a nested structure of tensors, names and numbers (L, every Ψ_g, α_t, Γ_t, s_t, the
statistics, the generator state). :func:`flatten_state` turns it into such a state dict: one tensor per array, under
a dotted path (``"bases.shared.psi.SM"``), and the rest (names, counts, settings) as JSON in one ``uint8`` tensor
under :data:`META_KEY`, which also lists the tensor keys it expects, so that :func:`unflatten_state` can tell a
missing or an unknown key as PyTorch does. Everything stays readable by ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
import torch as th

from sb3_xdomain.cdpgella.persistence.serialization import parse_json

#: The key of the JSON skeleton of a flattened state.
META_KEY = "meta"
_TENSOR = "__tensor__"  # marks where a tensor goes in the skeleton


class StateDictKeyError(RuntimeError, ValueError):
    """
    A state dict lacks keys or has unknown ones. A ``RuntimeError``, as PyTorch's ``load_state_dict`` raises (what
    SB3's ``set_parameters`` users and tests expect), and a ``ValueError``, as the package's load checks raise.
    """


def escape_key(part: str) -> str:
    """One part of a dotted key: ``%`` and ``.`` escaped, so that any name (a task's, say) keeps keys unambiguous."""
    return part.replace("%", "%25").replace(".", "%2E")


def unescape_key(part: str) -> str:
    """The inverse of :func:`escape_key`."""
    return part.replace("%2E", ".").replace("%25", "%")


def check_keys(
    given: Iterable[str], expected: Iterable[str], strict: bool, what: str, required: Iterable[str] = ()
) -> None:
    """
    Raise :class:`StateDictKeyError` as ``nn.Module.load_state_dict`` does: with ``strict``, for missing or unexpected
    keys; without, only for missing ``required`` ones (what cannot be left as it is).
    """
    given, expected, required = list(given), list(expected), set(required)
    given_set, expected_set = set(given), set(expected)
    missing = [key for key in expected if key not in given_set]
    unexpected = [key for key in given if key not in expected_set]
    if not strict:
        missing, unexpected = [key for key in missing if key in required], []
    if missing or unexpected:
        parts = []
        if missing:
            parts.append("Missing key(s) in state_dict: " + ", ".join(f'"{key}"' for key in missing[:10]))
        if unexpected:
            parts.append("Unexpected key(s) in state_dict: " + ", ".join(f'"{key}"' for key in unexpected[:10]))
        raise StateDictKeyError(f"Error(s) in loading state_dict for {what}: " + ". ".join(parts) + ".")


def json_tensor(value: Any) -> th.Tensor:
    """A JSON-able value as a ``uint8`` tensor of its UTF-8 JSON text (floats and big integers exactly)."""
    return th.from_numpy(np.frombuffer(json.dumps(value).encode(), dtype=np.uint8).copy())


def tensor_json(tensor: Any, what: str) -> Any:
    """The inverse of :func:`json_tensor`."""
    if not isinstance(tensor, th.Tensor) or tensor.dtype != th.uint8 or tensor.ndim != 1:
        raise ValueError(f"{what} is not a uint8 tensor of JSON text (from get_parameters).")
    try:  # bounded in values and depth: the skeleton is walked recursively below, and a file may be crafted
        return parse_json(tensor.cpu().numpy().tobytes(), what)
    except ValueError as error:
        raise ValueError(f"{what} is not a uint8 tensor of JSON text (from get_parameters): {error}") from error


def flatten_state(state: Mapping[str, Any]) -> dict[str, th.Tensor]:
    """
    A nested state (dicts and lists of tensors, arrays and JSON-able values) as a flat state dict of tensors.

    :raises TypeError: For a dict key that is not a string, or a value that is neither a tensor, an array nor JSON.
    """
    tensors: dict[str, th.Tensor] = {}

    def skeleton(value: Any, path: list[str]) -> Any:
        if isinstance(value, th.Tensor | np.ndarray):
            key = ".".join(escape_key(part) for part in path)
            tensors[key] = value if isinstance(value, th.Tensor) else th.from_numpy(np.ascontiguousarray(value).copy())
            return {_TENSOR: key}
        if isinstance(value, Mapping):
            if not all(isinstance(name, str) for name in value):
                raise TypeError(f"A state's dict keys must be strings (at {'.'.join(path) or 'the top'}).")
            return {name: skeleton(item, [*path, name]) for name, item in value.items()}
        if isinstance(value, list | tuple):
            return [skeleton(item, [*path, str(i)]) for i, item in enumerate(value)]
        if isinstance(value, np.generic):
            return value.item()
        if value is None or isinstance(value, bool | int | float | str):
            return value
        raise TypeError(f"Cannot put {type(value).__name__} at {'.'.join(path)} in a state dict.")

    meta = skeleton(state, [])
    if META_KEY in tensors:
        raise TypeError(f"A state's tensor at {META_KEY!r} would take the place of its skeleton.")
    return {META_KEY: json_tensor(meta), **tensors}


def unflatten_state(flat: Mapping[str, Any], strict: bool, what: str) -> dict[str, Any]:
    """
    The nested state of a :func:`flatten_state` state dict.

    :param flat: The state dict.
    :param strict: Refuse unexpected keys (missing ones are always refused: the state cannot be rebuilt without them).
    :param what: What the state is of, for the error messages.
    :raises StateDictKeyError: For missing (or, with ``strict``, unexpected) keys.
    :raises ValueError: For a malformed skeleton.
    """
    if not isinstance(flat, Mapping):
        raise ValueError(f"The state dict of {what} must be a dict of tensors (from get_parameters), not "
                         f"{type(flat).__name__}.")
    check_keys(flat, [META_KEY], False, what, required=[META_KEY])
    meta = tensor_json(flat[META_KEY], f"The {META_KEY!r} entry of the state dict of {what}")
    expected: list[str] = []

    def collect(value: Any) -> None:
        if isinstance(value, dict):
            if set(value) == {_TENSOR}:
                expected.append(str(value[_TENSOR]))
            for item in value.values():
                collect(item)
        elif isinstance(value, list):
            for item in value:
                collect(item)

    collect(meta)
    check_keys(flat, [META_KEY, *expected], strict, what, required=expected)

    def build(value: Any) -> Any:
        if isinstance(value, dict):
            if set(value) == {_TENSOR}:
                tensor = flat[value[_TENSOR]]
                if not isinstance(tensor, th.Tensor):
                    raise ValueError(f"{value[_TENSOR]!r} of the state dict of {what} is not a tensor.")
                return tensor
            return {name: build(item) for name, item in value.items()}
        if isinstance(value, list):
            return [build(item) for item in value]
        return value

    nested = build(meta)
    if not isinstance(nested, dict):
        raise ValueError(f"The state dict of {what} does not describe a state.")
    return nested
