"""Bit-for-bit equality of nested model and knowledge states, shared by the failure and property tests."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th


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
