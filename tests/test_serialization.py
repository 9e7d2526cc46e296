"""Pickle-free model files (issue 11): ``sb3_xdomain.cdpgella.persistence.serialization``."""

from __future__ import annotations

import base64
import functools
import io
import json
import os
import pathlib
import pickle
import random
import signal
import subprocess
import sys
import time
import zipfile
from collections import deque
from typing import Any

import cloudpickle
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule

from sb3_xdomain import CrossDomainPGELLA, LinearGaussianPolicy, make_suite_stream
from sb3_xdomain.cdpgella.persistence import serialization
from sb3_xdomain.cdpgella.persistence.serialization import (
    PICKLE_KEY,
    TAG,
    CorruptModelFileError,
    SerializationError,
    UnsafeModelFileError,
    decode_value,
    encode_value,
    read_model_zip,
    remove_stale_temporaries,
    write_model_zip,
)

CLASSES = {"LinearGaussianPolicy": LinearGaussianPolicy}


class TouchOnUnpickle:
    """The payload of the malicious files: unpickling it creates ``marker`` (a harmless stand-in for any code)."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[Any, ...]:
        return pathlib.Path.touch, (pathlib.Path(self.marker),)


def assert_same(a: Any, b: Any, where: str = "value") -> None:
    """Exact equality: same types and dtypes, same bits (so nan == nan and -0.0 != 0.0), same random streams."""
    assert type(a) is type(b), f"{where}: {type(a)} != {type(b)}"
    if isinstance(a, (np.ndarray, np.generic)):
        assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), where
    elif isinstance(a, float):
        assert a.hex() == b.hex() or (a != a and b != b), f"{where}: {a!r} != {b!r}"
    elif isinstance(a, (list, tuple, deque)):
        assert len(a) == len(b) and getattr(a, "maxlen", None) == getattr(b, "maxlen", None), where
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for key in a:
            assert_same(a[key], b[key], f"{where}[{key!r}]")
    elif isinstance(a, np.random.Generator):
        assert_same(a.bit_generator.state, b.bit_generator.state, f"{where}.state")
        assert_same(a.random(4), b.random(4), f"{where} draws")
    elif isinstance(a, spaces.Box):
        assert a.dtype == b.dtype and a.shape == b.shape, where
        assert_same(a.low, b.low, f"{where}.low")
        assert_same(a.high, b.high, f"{where}.high")
    elif isinstance(a, (FloatSchedule, ConstantSchedule, LinearSchedule)):
        assert_same(vars(a), vars(b), where)
        for progress in (1.0, 0.7, 0.3, 0.0):
            assert_same(a(progress), b(progress), f"{where}({progress})")
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def json_round_trip(value: Any) -> Any:
    # Through strict JSON text, as in a file: NaN/Infinity literals would fail here.
    return decode_value(json.loads(json.dumps(encode_value(value, classes=CLASSES), allow_nan=False)), classes=CLASSES)


# ------------------------------------------------------------------------------------------------- round trips
DTYPES = ["<f8", ">f8", "<f4", "<f2", "<c16", "<i8", ">i4", "<u1", "|b1", "<U3", "|S2", "<M8[s]"]
arrays = hnp.arrays(dtype=st.sampled_from(DTYPES).map(np.dtype), shape=hnp.array_shapes(min_dims=0, max_dims=3,
                                                                                        min_side=0, max_side=4))
keys = st.text(max_size=6) | st.sampled_from([":type:", "dtype", "items", "__sb3_xdomain"])
leaves = (st.none() | st.booleans() | st.integers(-(2**130), 2**130) | st.floats() | st.text(max_size=6) | arrays
          | arrays.filter(lambda a: a.ndim == 0).map(lambda a: a[()]))
values = st.recursive(leaves, lambda children: (
    st.lists(children, max_size=4) | st.lists(children, max_size=4).map(tuple)
    | st.dictionaries(keys, children, max_size=4)
    | st.builds(deque, st.lists(children, max_size=4), maxlen=st.none() | st.integers(4, 9))), max_leaves=12)


@settings(max_examples=200, deadline=None, database=None)  # no example database in the tree
@given(values)
def test_nested_values_round_trip_exactly(value):
    assert_same(value, json_round_trip(value))


@settings(max_examples=50, deadline=None, database=None)
@given(st.lists(st.floats(), max_size=6), st.integers(-(2**200), 2**200))
def test_special_floats_and_big_ints(floats, big):
    value = {"floats": [*floats, float("nan"), float("inf"), -float("inf"), -0.0], "big": big,
             "array": np.array([*floats, np.nan, -np.inf, -0.0])}
    assert_same(value, json_round_trip(value))


@pytest.mark.parametrize("value", [{TAG: "ndarray", "dtype": "<f8"}, {PICKLE_KEY: "not a pickle"},
                                   {"fine": [{"nested": {TAG: 1}}]}])
def test_user_dicts_holding_the_reserved_keys_are_refused(value):
    # Stored as is, the reader would take them for a tagged value or for an SB3 pickle.
    with pytest.raises(SerializationError, match="__sb3_xdomain__"):
        encode_value(value, "data['policy_kwargs']")


@pytest.mark.parametrize("bit_generator", ["PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"])
def test_generators_continue_with_the_same_draws(bit_generator):
    rng = np.random.Generator(getattr(np.random, bit_generator)(12345))
    rng.random(3)
    rng.integers(0, 10, size=3, dtype=np.uint32)  # an odd number of 32-bit draws leaves a cached half word
    restored = json_round_trip(rng)
    assert_same(rng.bit_generator.state, restored.bit_generator.state)
    for draw in ("random", "standard_normal"):
        np.testing.assert_array_equal(getattr(rng, draw)(7), getattr(restored, draw)(7))
    np.testing.assert_array_equal(rng.integers(0, 2**62, 5), restored.integers(0, 2**62, 5))
    np.testing.assert_array_equal(rng.integers(0, 9, 5, dtype=np.uint32), restored.integers(0, 9, 5, dtype=np.uint32))


@pytest.mark.parametrize("box", [
    spaces.Box(-np.inf, np.inf, (7,), np.float64),
    spaces.Box(np.array([-20.0, -5.0]), np.array([20.0, 5.0]), dtype=np.float64),
    spaces.Box(-1, 1, (2, 3), np.float32),
    spaces.Box(0, 255, (4,), np.uint8),
])
def test_boxes_round_trip(box):
    restored = json_round_trip(box)
    assert_same(box, restored)
    assert restored == box


@pytest.mark.parametrize("schedule", [
    0.3, ConstantSchedule(0.5), LinearSchedule(1.0, 0.1, 0.5), FloatSchedule(0.3),
    FloatSchedule(LinearSchedule(0.3, 0.1, 1.0)), FloatSchedule(ConstantSchedule(np.float32(0.25))),
])
def test_schedules_round_trip_as_named_specs(schedule):
    encoded = json.dumps(encode_value(schedule))
    assert "cloudpickle" not in encoded and PICKLE_KEY not in encoded
    assert_same(schedule, json_round_trip(schedule))


def test_deques_keep_their_maxlen():
    buffer = deque(({"r": -float(i), "l": 50} for i in range(7)), maxlen=5)
    restored = json_round_trip(buffer)
    assert restored.maxlen == 5
    assert_same(buffer, restored)
    restored.append({"r": 0.0, "l": 1})
    assert len(restored) == 5


def test_classes_are_stored_by_alias_only():
    assert encode_value(LinearGaussianPolicy, classes=CLASSES) == {TAG: "class", "name": "LinearGaussianPolicy"}
    assert json_round_trip(LinearGaussianPolicy) is LinearGaussianPolicy
    with pytest.raises(SerializationError, match="not among"):
        encode_value(dict, "data['policy_class']", classes=CLASSES)
    with pytest.raises(SerializationError, match="not among"):
        decode_value({TAG: "class", "name": "os.system"}, classes=CLASSES)


@pytest.mark.parametrize("value", [lambda progress: progress, functools.partial(max, 1.0), print,
                                   type("Sub", (LinearSchedule,), {})(1.0, 0.0, 1.0)])
def test_other_callables_are_refused_with_advice(value):
    with pytest.raises(SerializationError) as error:
        encode_value(value, "data['sigma']")
    message = str(error.value)
    assert "data['sigma']" in message and "float" in message and "SB3" in message and "schedule" in message


@pytest.mark.parametrize("value", [
    {1: "int key"}, {1.5}, np.array([object()]), np.zeros(2, dtype=[("a", "<f8")]), np.ma.array([1.0]),
    object(), b"bytes", 1 + 2j, th.zeros(2), {"nested": [{"deep": {2, 3}}]},
])
def test_unsupported_values_are_refused(value):
    with pytest.raises(SerializationError):
        encode_value(value)


def test_refusals_name_where_the_value_is():
    with pytest.raises(SerializationError, match=r"data\['_task_info'\]\['HC-0'\]\['bad'\]"):
        write_model_zip(io.BytesIO(), {"_task_info": {"HC-0": {"bad": {1, 2}}}})


@pytest.mark.parametrize("encoded", [
    {TAG: "no such kind"},
    {TAG: "ndarray", "dtype": "<f8", "shape": [2], "data": base64.b64encode(b"\0" * 15).decode()},
    {TAG: "ndarray", "dtype": "|O", "shape": [1], "data": base64.b64encode(b"\0" * 8).decode()},
    {TAG: "ndarray", "dtype": [["a", "<f8"]], "shape": [1], "data": base64.b64encode(b"\0" * 8).decode()},
    {TAG: "ndarray", "dtype": "<f8,<i4", "shape": [1], "data": base64.b64encode(b"\0" * 12).decode()},
    {TAG: "npscalar", "dtype": "|V8", "shape": [], "data": base64.b64encode(b"\0" * 8).decode()},
    {TAG: "ndarray", "dtype": "<f8", "shape": [-1], "data": ""},
    {TAG: "ndarray", "dtype": "<f8", "shape": [1]},
    {TAG: "generator", "state": {"bit_generator": "RandomState"}},
    {TAG: "generator", "state": {"bit_generator": "PCG64", "state": "x"}},
    {TAG: "schedule", "kind": "cosine"},
    {TAG: "schedule", "kind": "linear", "start": "os.system", "end": 0.0, "end_fraction": 1.0},
    {TAG: "schedule", "kind": "linear", "start": True, "end": 0.0, "end_fraction": 1.0},
    {TAG: "schedule", "kind": "float", "value_schedule": {"__class__": "x"}},
    {TAG: "schedule", "kind": "float"},
    {TAG: "box", "dtype": "<f8", "shape": [1]},
    {TAG: "deque", "items": [], "maxlen": -1},
    {TAG: ["ndarray"]},
    {TAG: "tuple"},
    {TAG: "float", "hex": 3},
    {"ok": [{TAG: 7}]},
])
def test_malformed_values_are_refused(encoded):
    with pytest.raises(SerializationError):
        decode_value(encoded)


def test_only_bit_generators_are_called_by_name():
    # The legacy global generator is what a call of np.random.seed() (named by a malicious file) would reseed.
    np.random.seed(123)  # noqa: NPY002
    before = np.random.get_state()[1].copy()  # noqa: NPY002
    with pytest.raises(SerializationError, match="unsupported bit generator"):
        decode_value({TAG: "generator", "state": {"bit_generator": "seed"}})
    np.testing.assert_array_equal(np.random.get_state()[1], before)  # noqa: NPY002


# ------------------------------------------------------------------------------------------------- a real model
@pytest.fixture(scope="module")
def trained_model(tmp_path_factory) -> tuple[CrossDomainPGELLA, pathlib.Path]:
    model = CrossDomainPGELLA("LinearGaussianPolicy", make_suite_stream(tasks_per_domain=1), n_trajectories=4,
                              seed=0, sigma=LinearSchedule(1.0, 0.1, 0.5), learning_rate=LinearSchedule(0.3, 0.1, 1.0),
                              initial_weights={"SM-0": np.zeros((1, 2))})  # (n_a, n_x) of SM
    model.learn(4 * 50 * 4)
    path = tmp_path_factory.mktemp("model") / "sb3.zip"
    BaseAlgorithm.save(model, path)  # SB3's own save, as release 0.1 wrote its files: cloudpickle
    return model, path


def test_sb3s_save_pickles_these_entries(trained_model):
    _, path = trained_model
    with zipfile.ZipFile(path) as archive:
        pickled = {key for key, item in json.loads(archive.read("data")).items()
                   if isinstance(item, dict) and PICKLE_KEY in item}
    # What SB3 itself always pickles (the algorithm adds more, e.g. its random generator).
    assert {"policy_class", "lr_schedule", "observation_space", "action_space", "ep_info_buffer"} <= pickled
    with pytest.raises(UnsafeModelFileError) as error:
        read_model_zip(path)
    assert all(f"data[{key!r}]" in str(error.value) for key in pickled)


def test_a_real_model_round_trips_without_pickle(trained_model, tmp_path):
    _, path = trained_model
    # Our own, just-written file: trusted, so today's pickles may be read.
    data, params, pytorch_variables = read_model_zip(path, device="cpu", allow_pickle_code_execution=True)
    out = write_model_zip(tmp_path / "safe", data, params, pytorch_variables, classes=CLASSES)
    assert out == tmp_path / "safe.zip"
    with zipfile.ZipFile(out) as archive:
        text = archive.read("data").decode()
    assert PICKLE_KEY not in text and "NaN" not in text and "Infinity" not in text
    restored, restored_params, restored_variables = read_model_zip(out, device="cpu", classes=CLASSES)
    assert_same(data, restored)
    assert restored_variables == pytorch_variables
    assert list(restored_params) == list(params) == ["policy", "knowledge"]
    for name, state in params.items():
        sb3_state = load_from_zip_file(out, device="cpu")[1][name]
        assert_tensors_equal(state, restored_params[name])
        assert_tensors_equal(state, sb3_state)


def assert_tensors_equal(a: Any, b: Any) -> None:
    assert type(a) is type(b)
    if isinstance(a, th.Tensor):
        assert a.dtype == b.dtype and th.equal(a, b)
    elif isinstance(a, dict):
        assert list(a) == list(b)
        for key in a:
            assert_tensors_equal(a[key], b[key])
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_tensors_equal(x, y)
    else:
        assert a == b


# ------------------------------------------------------------------------------------------------- payloads
@pytest.fixture
def safe_file(tmp_path) -> pathlib.Path:
    data = {"policy_class": LinearGaussianPolicy, "_rng": np.random.default_rng(0), "sigma": 1.0,
            "_task_info": {"HC-0": {"action_low": np.array([-5.0, -5.0])}}}
    return write_model_zip(tmp_path / "model.zip", data, {"policy": {"w": th.arange(3.0)}}, {}, classes=CLASSES)


def rewrite(source: pathlib.Path, target: pathlib.Path, replace: dict[str, bytes]) -> pathlib.Path:
    """Copy a model zip, replacing (or adding) entries: how an attacker edits a shared model."""
    with zipfile.ZipFile(source) as old, zipfile.ZipFile(target, "w") as new:
        for name in old.namelist():
            new.writestr(name, replace.get(name, old.read(name)))
        for name in set(replace) - set(old.namelist()):
            new.writestr(name, replace[name])
    return target


def pickled_entry(marker: pathlib.Path) -> dict[str, str]:
    # What SB3's data_to_json writes for an object it cannot turn into JSON.
    return {":type:": "<class 'TouchOnUnpickle'>",
            PICKLE_KEY: base64.b64encode(cloudpickle.dumps(TouchOnUnpickle(marker))).decode()}


def with_data(safe_file: pathlib.Path, target: pathlib.Path, edit) -> pathlib.Path:
    with zipfile.ZipFile(safe_file) as archive:
        data = json.loads(archive.read("data"))
    edit(data)
    return rewrite(safe_file, target, {"data": json.dumps(data).encode()})


@pytest.mark.parametrize("where, expected", [
    ("evil", "data['evil']"),
    ("policy_class", "data['policy_class']"),
    ("nested", "data['_task_info']['HC-0']['action_low']"),
])
def test_pickles_in_data_do_not_run_on_a_default_read(safe_file, tmp_path, where, expected):
    marker = tmp_path / "marker"

    def edit(data):
        if where == "nested":
            data["_task_info"]["HC-0"]["action_low"] = pickled_entry(marker)
        else:
            data[where] = pickled_entry(marker)

    evil = with_data(safe_file, tmp_path / "evil.zip", edit)
    for source in (evil, io.BytesIO(evil.read_bytes())):
        with pytest.raises(UnsafeModelFileError) as error:
            read_model_zip(source, classes=CLASSES)
        assert not marker.exists()
        message = str(error.value)
        assert expected in message and "run code" in message and "allow_pickle_code_execution=True" in message
    if where != "nested":
        # Opting in unpickles top-level entries (SB3's json_to_data): the payload runs, so the test above would see it.
        read_model_zip(evil, classes=CLASSES, allow_pickle_code_execution=True)
        assert marker.exists()


def test_custom_objects_replace_pickled_entries_unread(safe_file, tmp_path):
    marker = tmp_path / "marker"
    evil = with_data(safe_file, tmp_path / "evil.zip", lambda data: data.update(policy_class=pickled_entry(marker)))
    data, _, _ = read_model_zip(evil, custom_objects={"policy_class": LinearGaussianPolicy})
    assert data["policy_class"] is LinearGaussianPolicy and not marker.exists()


@pytest.mark.filterwarnings("ignore:Detected pickle protocol:UserWarning")  # torch notes the payload's protocol
@pytest.mark.parametrize("entry", ["policy.pth", "pytorch_variables.pth", "extra.pth"])
@pytest.mark.parametrize("kind", ["pickle", "torch.save", "pickle protocol 2"])
def test_pickles_in_pth_entries_never_run(safe_file, tmp_path, entry, kind):
    marker = tmp_path / "marker"
    payload = {"w": TouchOnUnpickle(marker)}
    if kind == "torch.save":
        buffer = io.BytesIO()
        th.save(payload, buffer)
        raw = buffer.getvalue()
    else:
        raw = pickle.dumps(payload, protocol=2 if kind.endswith("2") else pickle.HIGHEST_PROTOCOL)
    evil = rewrite(safe_file, tmp_path / "evil.zip", {entry: raw})
    for opt_in in (False, True):
        with pytest.raises(UnsafeModelFileError, match=entry.replace(".", r"\.")) as error:
            read_model_zip(evil, classes=CLASSES, allow_pickle_code_execution=opt_in)
        assert not marker.exists()
        assert "weights_only=False" in str(error.value) and "never" in str(error.value)


# ------------------------------------------------------------------------------------------------- damaged files
def assert_corrupt(path_or_file: Any) -> None:
    with pytest.raises(CorruptModelFileError) as error:
        read_model_zip(path_or_file, classes=CLASSES)
    message = str(error.value)
    assert "truncated or corrupt" in message and "save the model again" in message
    assert "PPO" not in message and "load it with" not in message


def test_the_errors_survive_pickling(tmp_path):
    # multiprocessing (e.g. SubprocVecEnv, pytest-xdist) sends exceptions between processes as pickles.
    (tmp_path / "empty.zip").write_bytes(b"")
    with pytest.raises(CorruptModelFileError) as error:
        read_model_zip(tmp_path / "empty.zip")
    copy = pickle.loads(pickle.dumps(error.value))
    assert type(copy) is CorruptModelFileError and str(copy) == str(error.value)


@pytest.mark.parametrize("fraction", [0.1, 0.5, 0.97, 0.999])
def test_truncated_files(trained_model, tmp_path, fraction):
    raw = trained_model[1].read_bytes()
    cut = tmp_path / "cut.zip"
    cut.write_bytes(raw[: int(len(raw) * fraction)])
    assert_corrupt(cut)


def test_random_bytes_empty_files_and_zips_without_data(safe_file, tmp_path):
    (tmp_path / "random.zip").write_bytes(random.Random(0).randbytes(5000))
    (tmp_path / "empty.zip").write_bytes(b"")
    with zipfile.ZipFile(tmp_path / "nodata.zip", "w") as archive:
        archive.writestr("system_info.txt", "nothing else")
    for name in ("random.zip", "empty.zip", "nodata.zip"):
        assert_corrupt(tmp_path / name)
    assert_corrupt(io.BytesIO(b""))
    assert_corrupt(rewrite(safe_file, tmp_path / "text.zip", {"data": b"{not json"}))
    assert_corrupt(rewrite(safe_file, tmp_path / "list.zip", {"data": b"[1, 2]"}))
    assert_corrupt(rewrite(safe_file, tmp_path / "latin.zip", {"data": b'{"x": "\xff"}'}))
    assert_corrupt(rewrite(safe_file, tmp_path / "pth.zip", {"policy.pth": b""}))
    assert_corrupt(rewrite(safe_file, tmp_path / "pth2.zip", {"policy.pth": th_bytes({"w": th.zeros(100)})[:200]}))


def th_bytes(value: Any) -> bytes:
    buffer = io.BytesIO()
    th.save(value, buffer)
    return buffer.getvalue()


def test_a_flipped_byte_is_caught_by_the_checksum(safe_file, tmp_path):
    raw = bytearray(safe_file.read_bytes())
    raw[raw.index(b'"sigma"') + 2] ^= 0x01
    damaged = tmp_path / "flipped.zip"
    damaged.write_bytes(bytes(raw))
    assert_corrupt(damaged)


def test_missing_files_name_the_path_as_given(safe_file, tmp_path):
    given = str(tmp_path / "no" / "such_model")
    with pytest.raises(FileNotFoundError) as error:
        read_model_zip(given)
    assert error.value.filename == given and repr(given) in str(error.value)
    # Like SB3, the suffix may be left out.
    data, params, _ = read_model_zip(safe_file.with_suffix(""), classes=CLASSES)
    assert data["sigma"] == 1.0 and th.equal(params["policy"]["w"], th.arange(3.0))


# ------------------------------------------------------------------------------------------------- writing
def test_layout_matches_sb3(safe_file):
    with zipfile.ZipFile(safe_file) as archive:
        assert archive.namelist() == ["data", "pytorch_variables.pth", "policy.pth", "_stable_baselines3_version",
                                      "system_info.txt"]
    data, params, variables = load_from_zip_file(safe_file, device="cpu")  # SB3 reads it (unpickling nothing)
    assert th.equal(params["policy"]["w"], th.arange(3.0)) and variables == {} and data["sigma"] == 1.0


def test_file_objects(tmp_path):
    buffer = io.BytesIO()
    assert write_model_zip(buffer, {"x": (1, 2.5)}, {"policy": {}}) is None
    buffer.seek(0)
    assert read_model_zip(buffer)[0] == {"x": (1, 2.5)}


def temporaries(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


@pytest.mark.parametrize("failure", ["encode", "torch.save"])
def test_a_failed_save_leaves_the_previous_file_whole(safe_file, failure):
    before = safe_file.read_bytes()
    data, params = {"sigma": 1.0}, {"policy": {"w": th.zeros(2)}}
    if failure == "encode":
        data["sigma"] = lambda progress: progress
    else:
        params["policy"]["w"] = lambda: None  # th.save cannot pickle it
    with pytest.raises((SerializationError, pickle.PicklingError, AttributeError, TypeError)):
        write_model_zip(safe_file, data, params)
    assert safe_file.read_bytes() == before
    assert temporaries(safe_file.parent) == []


# Loads the module from its file: importing the sb3_xdomain package (its environments) would take seconds.
STALLING_SAVE = """
import importlib.util, sys, time
import torch
spec = importlib.util.spec_from_file_location("serialization", sys.argv[2])
serialization = importlib.util.module_from_spec(spec)
spec.loader.exec_module(serialization)

def stall(value, entry):
    entry.write(b"x" * 1000)
    print("stalled", flush=True)
    time.sleep(120)

torch.save = stall
serialization.write_model_zip(sys.argv[1], {"sigma": 1.0}, {"policy": {}})
"""


def test_a_killed_save_leaves_the_previous_file_and_its_temporary_is_cleaned(safe_file):
    before = safe_file.read_bytes()
    command = [sys.executable, "-c", STALLING_SAVE, str(safe_file), serialization.__file__]
    child = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "stalled"
        left = temporaries(safe_file.parent)
        assert len(left) == 1 and f"-{child.pid}." in left[0] and left[0].startswith(".model.zip.")
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait()  # reaped: its pid is dead now
    assert safe_file.read_bytes() == before
    write_model_zip(safe_file, {"sigma": 2.0}, {"policy": {}})
    assert temporaries(safe_file.parent) == []
    assert read_model_zip(safe_file)[0] == {"sigma": 2.0}


def test_stale_cleanup_spares_live_writers_and_other_files(tmp_path):
    destination = tmp_path / "m.zip"
    dead_pid = subprocess.Popen([sys.executable, "-c", "pass"])
    dead_pid.wait()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    tag = serialization._HOST_TAG
    other_tag = "0" * 8 if tag != "0" * 8 else "1" * 8
    names = {
        "dead": f".m.zip.{tag}-{dead_pid.pid}.abc_123.tmp",
        "own": f".m.zip.{tag}-{os.getpid()}.concurrent.tmp",
        "live": f".m.zip.{tag}-{live.pid}.concurrent.tmp",
        "live but old": f".m.zip.{tag}-{live.pid}.ancient.tmp",
        "other host": f".m.zip.{other_tag}-{dead_pid.pid}.abc.tmp",
        "other destination": f".m.zip.old.{tag}-{dead_pid.pid}.abc.tmp",
        "unrelated": "m.zip.tmp",
    }
    try:
        for name in names.values():
            (tmp_path / name).write_bytes(b"partial")
        hours_ago = time.time() - 2 * serialization.STALE_AFTER_S
        os.utime(tmp_path / names["live but old"], (hours_ago, hours_ago))
        # This process's concurrent save: one of its own pid that it is not writing is a killed process's (pid reuse)
        serialization._WRITING.add(names["own"])
        removed = remove_stale_temporaries(destination)
        assert sorted(p.name for p in removed) == sorted([names["dead"], names["live but old"]])
        kept = {"own", "live", "other host", "other destination", "unrelated"}
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[k] for k in kept)
    finally:
        serialization._WRITING.discard(names["own"])
        live.kill()
        live.wait()


@pytest.mark.parametrize("umask", [0o022, 0o077, 0o002, 0o027])
def test_permissions_follow_the_umask(tmp_path, umask):
    previous = os.umask(umask)
    try:
        path = write_model_zip(tmp_path / "m.zip", {"x": 1})
    finally:
        os.umask(previous)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask


def test_saving_over_a_folder_is_refused(tmp_path):
    (tmp_path / "m.zip").mkdir()
    with pytest.raises(IsADirectoryError):
        write_model_zip(tmp_path / "m.zip", {"x": 1})


def test_top_level_keys_must_be_str():
    with pytest.raises(SerializationError, match="attribute names"):
        write_model_zip(io.BytesIO(), {3: 1})  # json.dumps would silently turn it into "3"
    # Each top-level entry is read on its own, so even the reserved names are harmless there.
    buffer = io.BytesIO()
    write_model_zip(buffer, {TAG: 1, PICKLE_KEY: [2.5]})
    assert read_model_zip(buffer)[0] == {TAG: 1, PICKLE_KEY: [2.5]}
