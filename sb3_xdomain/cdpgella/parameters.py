"""``get_parameters`` and ``set_parameters`` of the lifelong learners: tensor state dicts with SB3's key checks.

As for any SB3 algorithm, ``get_parameters()`` maps each object to a state dict of tensors:

- ``"policy"``: the :class:`~sb3_xdomain.cdpgella.policies.LinearGaussianPolicy`'s table of every learned task's Θ_t,
  action bounds and index, and the current σ — what acts, derived from the knowledge;
- ``"knowledge"``: everything learned (L, every Ψ_g, α_t, Γ_t, s_t, the statistics, the generator state), flattened
  by :func:`~sb3_xdomain.cdpgella.state_dicts.flatten_state`.

``set_parameters`` checks as SB3 does: an unknown object name is a ``ValueError``; with ``exact_match`` a missing
object is a ``ValueError`` and a missing or unexpected key inside an object a ``RuntimeError``
(:class:`~sb3_xdomain.cdpgella.state_dicts.StateDictKeyError`). Two things differ, as the knowledge is not a network
of fixed shape: the knowledge is replaced whole (its keys are those its own ``"meta"`` entry lists: a missing one
raises even without ``exact_match``, which only lets unknown keys through), and the policy's table is checked against
the knowledge, not loaded (the knowledge is what acts). A learned task the model has no record of (parameters of
another model) gets its record — index and action bounds — from the policy's table. Either everything is loaded or
nothing changes.
"""

from __future__ import annotations

import copy
import io
import math
import pathlib
from collections.abc import Mapping
from typing import Any

import torch as th

from sb3_xdomain.cdpgella.policies import read_task_table
from sb3_xdomain.cdpgella.state_dicts import META_KEY, flatten_state, unflatten_state
from sb3_xdomain.cdpgella.tasks import new_record
from sb3_xdomain.common.serialization import read_model_zip

#: The objects of ``get_parameters`` (as SB3's ``_get_torch_save_params``).
OBJECTS = ("policy", "knowledge")


def get_parameters(model: Any) -> dict[str, dict[str, th.Tensor]]:
    """The model's parameters: per object, a state dict of tensors (see the module docstring)."""
    return {"policy": model.policy.state_dict(), "knowledge": flatten_state(model.knowledge.state_dict())}


def _is_nested_knowledge(state: Any) -> bool:
    # Files of release 0.1 and of save format 2 hold the knowledge's nested state itself (and an empty policy).
    return isinstance(state, Mapping) and META_KEY not in state and "sharing" in state


def _keep_learned_records(model: Any) -> None:
    # Records and pending updates of tasks the new knowledge does not hold would name tasks it cannot act on.
    knowledge = model.knowledge
    model._task_info = {name: record for name, record in model._task_info.items() if knowledge.has_task(name)}
    model._pending_reencode = [name for name in model._pending_reencode if knowledge.has_task(name)]
    model._pending_basis_groups = [group for group in model._pending_basis_groups if group in knowledge.groups]


def _add_missing_records(model: Any, policy_state: Mapping[str, Any]) -> None:
    """Records (index, action bounds) of learned tasks the model has none of, from the policy's table."""
    table, _, _ = read_task_table(policy_state, model.policy.use_bias)
    stream = model.task_stream
    for name, policy in table.items():
        if name in model._task_info or not model.knowledge.has_task(name):
            continue
        in_stream = stream is not None and any(task.name == name for task in stream.tasks)
        if in_stream:
            model._task_info[name] = new_record(stream.task(name))
        else:  # known by its table only: no fingerprint to check it by
            model._task_info[name] = {
                "index": policy.index, "fingerprint": None,
                "action_low": [float(v) for v in policy.action_low],
                "action_high": [float(v) for v in policy.action_high],
                "action_dtype": policy.action_dtype.str,
            }


def set_parameters(
    model: Any,
    load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, Any],
    exact_match: bool = True,
    device: th.device | str = "auto",
) -> None:
    """
    Load parameters from :func:`get_parameters` or from a saved model's file (see the module docstring).

    :raises ValueError: For an unknown object name, a missing object (with ``exact_match``), or a state that does
        not fit the model (another ``knowledge_sharing``, inconsistent knowledge, a policy table that is not the
        knowledge's).
    :raises StateDictKeyError: For missing or (with ``exact_match``) unexpected keys.
    """
    if isinstance(load_path_or_dict, dict):
        params = load_path_or_dict
    else:
        _, params, _ = read_model_zip(load_path_or_dict, load_data=False, device=device)
    # A policy wrapped by th.compile saves its keys under "_orig_mod." (as SB3 strips it, GH#2137).
    params = {name: {key.removeprefix("_orig_mod."): value for key, value in state.items()}
              if isinstance(state, dict) else state for name, state in params.items()}
    for name in params:
        if name not in OBJECTS:
            raise ValueError(f"Key {name} is an invalid object name: {type(model).__name__}'s parameters are "
                             f"{list(OBJECTS)} (see get_parameters()).")
    if exact_match and set(params) != set(OBJECTS):
        raise ValueError(
            f"Names of parameters do not match agents' parameters: expected {set(OBJECTS)}, got {set(params)}. Pass "
            "both (from get_parameters()), or exact_match=False to load one."
        )
    saved = (model.knowledge.snapshot(), copy.deepcopy(model._task_info), list(model._pending_reencode),
             list(model._pending_basis_groups), model.policy.current_sigma)
    try:
        nested = False
        if "knowledge" in params:
            state = params["knowledge"]
            nested = _is_nested_knowledge(state)
            knowledge_state = state if nested else unflatten_state(state, exact_match, "the knowledge")
            model.knowledge.load_state_dict(knowledge_state, strict=exact_match)
            _keep_learned_records(model)
        policy_state = params.get("policy")
        if policy_state is not None and not (nested and not policy_state):  # format 2 saved an empty policy
            _add_missing_records(model, policy_state)
            model.policy.load_state_dict(policy_state, strict=exact_match)
            sigma = model.policy.current_sigma
            if not (math.isfinite(sigma) and sigma >= 0):  # what predict's noise is scaled by
                raise ValueError(f"The policy's current_sigma must be a finite number >= 0, not {sigma!r}.")
    except BaseException:
        model.knowledge.restore(saved[0])
        model._task_info, model._pending_reencode, model._pending_basis_groups = saved[1], saved[2], saved[3]
        model.policy.current_sigma = saved[4]
        raise
