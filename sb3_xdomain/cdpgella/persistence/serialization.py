"""
Pickle-free model files (issue 11): SB3 cloudpickles what ``json.dumps`` rejects, and unpickling runs code from the
file. Here ``data`` is tagged JSON (a JSON object whose reserved key :data:`TAG` names its kind), and reading unpickles
nothing unless the caller opts in.
"""

from __future__ import annotations

import base64
import contextlib
import errno
import io
import json
import math
import os
import pathlib
import pickle
import platform
import re
import struct
import tempfile
import time
import zipfile
import zlib
from collections import deque
from collections.abc import Mapping
from typing import IO, Any

import numpy as np
import stable_baselines3 as sb3
import torch as th
from gymnasium import spaces
from stable_baselines3.common.save_util import json_to_data
from stable_baselines3.common.utils import ConstantSchedule, FloatSchedule, LinearSchedule, get_device, get_system_info

TAG = "__sb3_xdomain__"  # the reserved key of a tagged value
PICKLE_KEY = ":serialized:"  # the key of a value that SB3 cloudpickled
_ARRAY_KINDS = frozenset("biufcmMSU")  # fixed-size dtypes: their bytes are the value (object ones would need pickle)
_BIT_GENERATORS = frozenset({"PCG64", "PCG64DXSM", "MT19937", "Philox", "SFC64"})
# The SB3 schedules, stored as a named spec: their kind and constructor arguments (kept as attributes of the same name).
_SCHEDULES = {FloatSchedule: ("float", ("value_schedule",)), ConstantSchedule: ("constant", ("val",)),
              LinearSchedule: ("linear", ("start", "end", "end_fraction"))}
_SCHEDULE_KINDS = {kind: (cls, fields) for cls, (kind, fields) in _SCHEDULES.items()}
#: Reading a file is bounded before anything is inflated, so that loading any file peaks at most at twice what its
#: declared arrays need plus 100 MB (issue 21). The ``data`` entry holds settings, task records and
#: buffers, no large array (those are tensor entries): kilobytes to a few megabytes for any real model, so it may hold
#: at most MAX_DATA_BYTES and MAX_JSON_VALUES values (an empty list costs 56 bytes parsed from 3 bytes of text: the
#: count, not the size, bounds what parsing takes), nested at most MAX_JSON_DEPTH deep. A ``.pth`` entry may declare no
#: more bytes than the records its own zip directory lists (at most MAX_TENSOR_RECORDS, uncompressed as torch.save
#: writes them), and an entry above MAX_PLAIN_ENTRY_BYTES may inflate at most MAX_INFLATION times its stored size (this
#: package writes its entries stored; a deflate bomb inflates a thousandfold).
MAX_DATA_BYTES = 16 * 2**20
MAX_JSON_VALUES = 2**19
MAX_JSON_DEPTH = 100
MAX_TENSOR_RECORDS = 2**17
MAX_PLAIN_ENTRY_BYTES = 16 * 2**20
MAX_INFLATION = 100
_RECORD_OVERHEAD = 256  # bytes a torch.save record may take beyond its data and name: headers, alignment padding
STALE_AFTER_S = 3600.0  # age (s) after which a temporary is abandoned even if its writer lives (big saves are slow)
# A writer's pid says whether it lives only in its own host and pid namespace (the folder may be shared): tag both.
_PID_NAMESPACE = os.stat("/proc/self/ns/pid").st_ino if os.path.exists("/proc/self/ns/pid") else 0
_WRITING: set[str] = set()  # the temporaries this process's saves are writing now (any thread)
_HOST_TAG = f"{zlib.crc32(f'{platform.node()}|{_PID_NAMESPACE}'.encode()):08x}"
Classes = Mapping[str, type] | None
PathOrFile = str | os.PathLike | IO[bytes]


class SerializationError(ValueError):
    """A value cannot be encoded without pickle, or an encoded value is malformed."""


class UnsafeModelFileError(ValueError):
    """A model file holds pickled Python objects, which would run code when loaded."""


class CorruptModelFileError(ValueError):
    """A model file is truncated or corrupt (not a zip, a cut zip, no ``data`` entry, unreadable JSON)."""

    def __init__(self, label: str, detail: str | None = None) -> None:
        # A lone argument is the whole message (as when the exception is unpickled, e.g. by multiprocessing).
        super().__init__(label if detail is None else f"{label!r} is truncated or corrupt ({detail}), so it cannot be "
                         "read as a saved model: save the model again, or copy the file again (an interrupted save, "
                         "copy or download cuts it).")


def _encode_array(array: np.ndarray, name: str, tag: str = "ndarray") -> dict[str, Any]:
    if array.dtype.kind not in _ARRAY_KINDS:
        raise SerializationError(f"{name} is an array of dtype {array.dtype}, which cannot be saved without pickle.")
    data = base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")  # exact (nan payloads, -0.0)
    return {TAG: tag, "dtype": array.dtype.str, "shape": list(array.shape), "data": data}


def encode_value(value: Any, name: str = "value", classes: Classes = None) -> Any:
    """
    Encode ``value`` as strict JSON data without pickle. Kinds (types matched exactly): None, bool, int, float, str,
    list, tuple, dict with str keys, deque, numpy arrays and scalars of fixed-size dtypes, ``np.random.Generator``,
    ``gymnasium.spaces.Box``, SB3's Float/Constant/LinearSchedule, and the classes of ``classes``.

    :param value: The value to encode.
    :param name: How error messages name it (e.g. ``"data['sigma']"``).
    :param classes: Classes that may be stored, by alias (e.g. the algorithm's ``policy_aliases``).
    :return: The encoded value.
    :raises SerializationError: If (part of) it is of another kind; the message says where.
    """
    kind = type(value)
    if value is None or kind in (bool, int, str):
        return value
    if kind is float:
        return value if math.isfinite(value) else {TAG: "float", "hex": value.hex()}
    if kind is np.ndarray or isinstance(value, np.generic):
        return _encode_array(np.asarray(value), name, "ndarray" if kind is np.ndarray else "npscalar")
    if kind in (list, tuple, deque):
        items = [encode_value(item, f"{name}[{i}]", classes) for i, item in enumerate(value)]
        extra = {"maxlen": value.maxlen} if kind is deque else {}
        return items if kind is list else {TAG: kind.__name__, "items": items, **extra}
    # A dict holding TAG or ":serialized:" is refused: the reader would take it for a tagged value or a pickle.
    if kind is dict and all(type(key) is str for key in value) and TAG not in value and PICKLE_KEY not in value:
        return {key: encode_value(item, f"{name}[{key!r}]", classes) for key, item in value.items()}
    if kind is np.random.Generator:
        return {TAG: "generator", "state": encode_value(value.bit_generator.state, f"{name}.bit_generator", classes)}
    if kind is spaces.Box:
        return {TAG: "box", "dtype": value.dtype.str, "shape": list(value.shape),
                "low": _encode_array(value.low, f"{name}.low"), "high": _encode_array(value.high, f"{name}.high")}
    if kind in _SCHEDULES:
        schedule, fields = _SCHEDULES[kind]
        return {TAG: "schedule", "kind": schedule,
                **{field: encode_value(getattr(value, field), f"{name}.{field}", classes) for field in fields}}
    # A class is stored by an alias that the reader maps back itself: importing a name from a file could run code.
    alias = next((alias for alias, known in (classes or {}).items() if known is value), None)
    if alias is not None:
        return {TAG: "class", "name": alias}
    if isinstance(value, type):
        problem = f"the class {value.__module__}.{value.__qualname__}, which is not among {sorted(classes or {})}"
    elif callable(value):
        problem = (f"the callable {value!r}: pass a float or an SB3 schedule (stable_baselines3.common.utils."
                   "ConstantSchedule, LinearSchedule or FloatSchedule of these) instead")
    elif kind is dict:
        problem = f"a dict whose keys are not all str or hold {TAG!r} or {PICKLE_KEY!r} ({list(value)!r})"
    else:
        problem = f"a {kind.__module__}.{kind.__qualname__} (encode_value lists the kinds that can be)"
    raise SerializationError(f"{name} cannot be saved without pickle: it is {problem}.")


def _decode_array(encoded: dict[str, Any], name: str) -> np.ndarray:
    # From JSON, np.dtype() builds plain or structured dtypes only (the latter of kind "V", refused below).
    dtype, shape = np.dtype(encoded["dtype"]), encoded["shape"]
    if dtype.kind not in _ARRAY_KINDS or not all(type(n) is int and n >= 0 for n in shape):
        raise SerializationError(f"{name} has an unsupported dtype or shape ({encoded['dtype']!r}, {shape!r}).")
    raw, count = base64.b64decode(encoded["data"], validate=True), math.prod(shape)
    if len(raw) != count * dtype.itemsize:
        raise SerializationError(f"{name} holds {len(raw)} bytes, not the {count * dtype.itemsize} of {shape}.")
    return np.frombuffer(raw, dtype=dtype, count=count).reshape(shape).copy()  # a copy is writable, the view not


def _decode_tagged(encoded: dict[str, Any], tag: str, name: str, classes: Classes) -> Any:
    if tag == "float":
        return float.fromhex(encoded["hex"])
    if tag in ("ndarray", "npscalar"):
        array = _decode_array(encoded, name)
        return array if tag == "ndarray" else array[()]
    if tag in ("tuple", "deque"):
        items = [decode_value(item, f"{name}[{i}]", classes) for i, item in enumerate(encoded["items"])]
        return tuple(items) if tag == "tuple" else deque(items, maxlen=encoded["maxlen"])
    if tag == "box":
        low, high = _decode_array(encoded["low"], f"{name}.low"), _decode_array(encoded["high"], f"{name}.high")
        return spaces.Box(low=low, high=high, shape=tuple(encoded["shape"]), dtype=np.dtype(encoded["dtype"]))
    if tag == "generator":
        state = decode_value(encoded["state"], f"{name}.state", classes)
        if state.get("bit_generator") not in _BIT_GENERATORS:
            raise SerializationError(f"{name} names an unsupported bit generator: {state.get('bit_generator')!r}.")
        bit_generator = getattr(np.random, state["bit_generator"])()
        bit_generator.state = state
        return np.random.Generator(bit_generator)
    if tag == "schedule":
        schedule, fields = _SCHEDULE_KINDS[encoded["kind"]]
        args = [decode_value(encoded[field], f"{name}.{field}", classes) for field in fields]
        if not all(isinstance(arg, (int, float, np.number, *_SCHEDULES)) and type(arg) is not bool for arg in args):
            raise SerializationError(f"{name} is a {encoded['kind']!r} schedule with bad arguments {args!r}.")
        return schedule(*args)
    if tag == "class":
        if encoded["name"] not in (classes or {}):
            raise SerializationError(f"{name} names the class {encoded['name']!r}, not among {sorted(classes or {})}.")
        return classes[encoded["name"]]  # type: ignore[index]
    raise SerializationError(f"{name} is tagged with the unknown kind {tag!r}.")


def decode_value(encoded: Any, name: str = "value", classes: Classes = None) -> Any:
    """
    Decode what :func:`encode_value` produced. Never unpickles or imports anything (a ``":serialized:"`` dict comes
    back as the plain dict it is: :func:`read_model_zip` refuses those first).

    :param encoded: The JSON data.
    :param name: How error messages name the value.
    :param classes: The classes that a stored class may name, by alias.
    :return: The decoded value.
    :raises SerializationError: If a tagged value is malformed or of an unknown kind.
    """
    if encoded is None or type(encoded) in (bool, int, float, str):
        return encoded
    if type(encoded) is list:
        return [decode_value(item, f"{name}[{i}]", classes) for i, item in enumerate(encoded)]
    if type(encoded) is not dict:
        raise SerializationError(f"{name} is a {type(encoded).__name__}, which JSON does not produce.")
    if TAG not in encoded:
        return {key: decode_value(item, f"{name}[{key!r}]", classes) for key, item in encoded.items()}
    try:
        return _decode_tagged(encoded, encoded[TAG], name, classes)
    except SerializationError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise SerializationError(f"{name} is a malformed {encoded[TAG]!r} value: {error!r}.") from error


def _pickled_paths(value: Any, name: str) -> list[str]:
    # Where parsed JSON holds a ":serialized:" (pickled) dict, at any depth (e.g. ["data['_rng']"]).
    if isinstance(value, list):
        return [found for i, item in enumerate(value) for found in _pickled_paths(item, f"{name}[{i}]")]
    if not isinstance(value, dict):
        return []
    return [name] * (PICKLE_KEY in value) + [found for key, item in value.items()
                                             for found in _pickled_paths(item, f"{name}[{key!r}]")]


def _open_for_reading(path_or_file: PathOrFile) -> tuple[str, IO[bytes], bool]:
    if not isinstance(path_or_file, (str, os.PathLike)):
        return str(getattr(path_or_file, "name", f"<{type(path_or_file).__name__}>")), path_or_file, False
    given = str(os.fspath(path_or_file))
    candidates = [given] if given.endswith(".zip") else [given, f"{given}.zip"]  # as SB3: "run" may be "run.zip"
    for candidate in candidates:
        with contextlib.suppress(FileNotFoundError):
            return candidate, open(candidate, "rb"), True
    raise FileNotFoundError(errno.ENOENT, f"No saved model at {given!r} (tried {' and '.join(candidates)})", given)


def read_bounded(archive: zipfile.ZipFile, name: str, label: str, limit: int | None = None,
                 tensor_file: bool = False) -> bytes:
    """
    An entry of a model zip, read only if what it declares is within bounds (:data:`MAX_DATA_BYTES` and the others),
    and never more than it declares.

    :param archive: The model zip.
    :param name: The entry.
    :param label: How the error messages name the file.
    :param limit: The most bytes it may declare (``None``: only the inflation bound).
    :param tensor_file: Whether it is a ``torch.save`` file: it may then declare no more than the records its own
        zip directory lists, checked on a stream before it is read (:func:`_check_tensor_entry`).
    :raises CorruptModelFileError: For an entry over its bound, naming it and the sizes.
    """
    info = archive.getinfo(name)
    bound = info.file_size if limit is None else min(info.file_size, limit)
    if limit is not None and info.file_size > limit:
        problem = f"its entry {name!r} declares {info.file_size:,} bytes, more than the {limit:,} it may hold"
    elif info.file_size > MAX_PLAIN_ENTRY_BYTES and info.file_size > MAX_INFLATION * max(info.compress_size, 1):
        problem = (f"its entry {name!r} would inflate {info.compress_size:,} stored bytes into {info.file_size:,} "
                   f"(more than {MAX_INFLATION}x: a decompression bomb)")
    else:
        if tensor_file:
            _check_tensor_entry(archive, info, label)
        with archive.open(info) as entry:
            raw = entry.read(bound + 1)
        if len(raw) <= bound:
            return raw
        problem = f"its entry {name!r} holds more than the {bound:,} bytes it declares"
    raise CorruptModelFileError(label, problem)


def _json_values_bound(raw: bytes) -> int:
    """An upper bound of the values JSON text holds, from its separators and brackets (strings may hold marks too)."""
    return sum(raw.count(mark) for mark in (b",", b":", b"[", b"{")) + 1


def parse_json(text: bytes | str, what: str, max_values: int = MAX_JSON_VALUES) -> Any:
    """
    JSON text as data, bounded: at most ``max_values`` values (counted before parsing, from the separators and
    brackets: what parsing allocates follows the count, not the length) nested at most :data:`MAX_JSON_DEPTH` deep.

    :param text: The JSON text.
    :param what: How the error messages name it.
    :param max_values: The most values it may hold.
    :raises ValueError: For text that is no JSON, holds too many values or is nested too deep, naming the bound.
    """
    raw = text.encode() if isinstance(text, str) else text
    values = _json_values_bound(raw)
    if values > max_values:
        raise ValueError(f"{what} holds up to {values:,} JSON values, more than the {max_values:,} it may hold")
    try:
        parsed = json.loads(raw)
    except RecursionError as error:  # the C parser's own bound: far deeper than MAX_JSON_DEPTH
        raise ValueError(f"{what} is JSON nested deeper than {MAX_JSON_DEPTH} levels") from error
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"{what} is not JSON text: {error}") from error
    level: list[tuple[Any, int]] = [(parsed, 1)]  # iterative: a recursive walk would hit the limit it checks
    while level:
        value, depth = level.pop()
        if depth > MAX_JSON_DEPTH:
            raise ValueError(f"{what} is JSON nested deeper than {MAX_JSON_DEPTH} levels")
        items = value.values() if isinstance(value, dict) else value if isinstance(value, list) else ()
        level.extend((item, depth + 1) for item in items if isinstance(item, dict | list))
    return parsed


def _directory_counts(entry: IO[bytes], size: int) -> tuple[int, int]:
    """The record count and directory size a zip stream's end record declares (its zip64 one where present)."""
    tail_size = min(size, 22 + 2**16)  # the end record, after at most a 64 KiB comment
    entry.seek(size - tail_size)
    tail = entry.read(tail_size)
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or len(tail) - at < 22:
        raise zipfile.BadZipFile("no end of central directory record")
    count, directory_size = struct.unpack("<HL", tail[at + 10:at + 16])
    locator = tail.rfind(b"PK\x06\x07", 0, at)
    if locator >= 0 and at - locator == 20:  # zip64: the counts are in the record the locator points to
        (offset,) = struct.unpack("<Q", tail[locator + 8:locator + 16])
        entry.seek(offset)
        record = entry.read(56)
        if len(record) == 56 and record[:4] == b"PK\x06\x06":
            count, directory_size = struct.unpack("<32xQQ", record[:48])
    return count, directory_size


def _check_tensor_entry(archive: zipfile.ZipFile, info: zipfile.ZipInfo, label: str) -> None:
    """
    Refuse a ``.pth`` entry that declares more bytes than the records its own zip directory lists (torch.save writes
    a zip of uncompressed records), read as a stream: nothing of it is held in memory but its directory. An entry of
    another format (torch's legacy one) may hold :data:`MAX_PLAIN_ENTRY_BYTES`.

    :raises CorruptModelFileError: Naming the entry and the sizes.
    """
    with archive.open(info) as entry:
        if entry.read(4) != b"PK\x03\x04":  # torch's legacy format (or a pickle): no directory to bound it by
            if info.file_size <= MAX_PLAIN_ENTRY_BYTES:
                return  # small enough to read whole; torch.load(weights_only=True) decides what it is
            raise CorruptModelFileError(label, f"its entry {info.filename!r} is no torch.save zip file and declares "
                                        f"{info.file_size:,} bytes, more than the {MAX_PLAIN_ENTRY_BYTES:,} such an "
                                        "entry may hold")
        count, directory_size = _directory_counts(entry, info.file_size)
        if count > MAX_TENSOR_RECORDS or directory_size > MAX_TENSOR_RECORDS * (46 + 2 * _RECORD_OVERHEAD):
            raise CorruptModelFileError(label, f"its entry {info.filename!r} lists {count:,} records in a directory of "
                                        f"{directory_size:,} bytes, more than the {MAX_TENSOR_RECORDS:,} it may hold")
        records = zipfile.ZipFile(entry).infolist()
    compressed = [record.filename for record in records if record.compress_type != zipfile.ZIP_STORED]
    if compressed:
        raise CorruptModelFileError(label, f"its entry {info.filename!r} holds compressed records {compressed[:3]}, "
                                    "which torch.save never writes")
    needed = sum(record.file_size + 2 * len(record.filename) + _RECORD_OVERHEAD for record in records) + 2**16 + 22
    if info.file_size > needed:
        raise CorruptModelFileError(label, f"its entry {info.filename!r} declares {info.file_size:,} bytes, more than "
                                    f"the {needed:,} its {len(records)} tensor records account for")


def _read_data(archive: zipfile.ZipFile, label: str, custom_objects: dict[str, Any] | None, classes: Classes,
               allow_pickle_code_execution: bool) -> dict[str, Any]:
    names = archive.namelist()
    raw = read_bounded(archive, "data", label, MAX_DATA_BYTES) if "data" in names else b"null"
    try:
        parsed = parse_json(raw, "its 'data' entry")
    except ValueError as error:
        raise CorruptModelFileError(label, str(error)) from error
    if not isinstance(parsed, dict):
        raise CorruptModelFileError(label, "it has no 'data' entry holding a JSON object")
    custom = custom_objects or {}
    # Entries replaced by custom_objects are never looked at, as in SB3.
    pickled = [found for key, item in parsed.items() if key not in custom
               for found in _pickled_paths(item, f"data[{key!r}]")]
    if pickled and not allow_pickle_code_execution:
        raise UnsafeModelFileError(
            f"{label!r} holds pickled Python objects ({', '.join(pickled)}): unpickling them would run code from the "
            "file, so nothing was loaded. Only for a file you trust (e.g. one you saved with an older version), pass "
            "allow_pickle_code_execution=True, which runs that code, or replace those entries with custom_objects.")
    # The caller opted in: SB3 unpickles the top-level entries (nested ones stay dicts, as in SB3).
    unpickled = json_to_data(raw.decode("utf-8"), custom_objects=custom_objects) if pickled else {}
    del raw  # what the text took is free before the values are decoded
    data: dict[str, Any] = {}
    for key, item in parsed.items():
        if key in custom:
            data[key] = custom[key]
        elif not (isinstance(item, dict) and PICKLE_KEY in item):
            data[key] = decode_value(item, f"data[{key!r}]", classes)
        elif key in unpickled:  # SB3 warns about (and leaves out) what it could not unpickle
            data[key] = unpickled[key]
    return data


def _read_tensors(archive: zipfile.ZipFile, label: str, device: th.device) -> tuple[dict[str, Any], Any]:
    params: dict[str, Any] = {}
    for entry in (name for name in archive.namelist() if os.path.splitext(name)[1] == ".pth"):
        raw = read_bounded(archive, entry, label, tensor_file=True)
        try:  # weights_only always: a .pth is a pickle too, and only tensors and plain containers may come out of it
            params[os.path.splitext(entry)[0]] = th.load(io.BytesIO(raw), map_location=device, weights_only=True)
        except pickle.UnpicklingError as error:
            # Only torch's own diagnosis: the rest of its message suggests weights_only=False.
            tail = str(error).split("WeightsUnpickler error:", 1)[-1]
            reason = next((line.strip() for line in tail.splitlines() if line.strip()), "").split(". ")[0]
            raise UnsafeModelFileError(
                f"{label!r}: torch.load(weights_only=True) refused its entry {entry!r} ({reason}): it holds a pickle "
                "of Python objects other than tensors and plain containers, which could run code, or it is damaged. "
                "Nothing was loaded (.pth entries are never loaded with weights_only=False).") from error
        except (RuntimeError, EOFError) as error:
            raise CorruptModelFileError(label, f"its entry {entry!r} is not a readable tensor file: {error}") from error
    # The PyTorch variables; the other entries are state dicts ("tensors.pth": the name before SB3 0.9).
    pytorch_variables = params.pop("pytorch_variables", None)
    return params, params.pop("tensors", pytorch_variables)


def read_model_zip(path_or_file: PathOrFile, *, load_data: bool = True, custom_objects: dict[str, Any] | None = None,
                   device: th.device | str = "auto", classes: Classes = None,
                   allow_pickle_code_execution: bool = False) -> tuple[dict[str, Any] | None, dict[str, Any], Any]:
    """
    Read a model zip like SB3's ``load_from_zip_file`` (same arguments and result), unpickling nothing by default.

    :param path_or_file: A binary file, or a path (a missing one is also tried with ``.zip`` appended, as in SB3).
    :param load_data: Whether to read the ``data`` entry (``False``: ``None`` is returned for it).
    :param custom_objects: Top-level ``data`` entries to use instead of the stored ones (which are then ignored).
    :param device: Where the tensors go (``"auto"``: CUDA if available).
    :param classes: The classes that a stored class may name, by alias (e.g. the algorithm's ``policy_aliases``).
    :param allow_pickle_code_execution: Unpickle ``":serialized:"`` entries with SB3's ``json_to_data``, which RUNS
        CODE FROM THE FILE: only for files you trust. ``.pth`` entries are read with ``weights_only=True`` anyway.
    :return: The class parameters, the state dicts by name, and the PyTorch variables.
    :raises FileNotFoundError: If there is no such file (named as given).
    :raises UnsafeModelFileError: If it holds pickles (in ``data`` without the opt-in, or in a ``.pth``).
    :raises CorruptModelFileError: If it is truncated or corrupt (``SerializationError`` if a tagged value is bad).
    """
    device = get_device(device)
    label, file, owned = _open_for_reading(path_or_file)
    try:
        with zipfile.ZipFile(file) as archive:
            data = (_read_data(archive, label, custom_objects, classes, allow_pickle_code_execution)
                    if load_data else None)
            params, pytorch_variables = _read_tensors(archive, label, device)
    # What zipfile, zlib, json and torch raise on a damaged file (NotImplementedError: an unknown compression).
    except (zipfile.BadZipFile, zlib.error, EOFError, NotImplementedError, RuntimeError, UnicodeDecodeError,
            json.JSONDecodeError) as error:  # RuntimeError includes RecursionError: JSON nested too deep
        # SB3's wording for a file that is no zip at all, kept so that its users' checks still match.
        detail = f"it wasn't a zip-file: {error}" if isinstance(error, zipfile.BadZipFile) else None
        raise CorruptModelFileError(label, detail or f"{type(error).__name__}: {error}") from error
    finally:
        if owned:
            file.close()
    return data, params, pytorch_variables


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)  # signal 0 only checks (the callers skip Windows, where it would send CTRL_C_EVENT)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        pass
    return True


def remove_stale_temporaries(destination: str | os.PathLike, stale_after: float = STALE_AFTER_S,
                             every_destination: bool = False) -> list[pathlib.Path]:
    """
    Remove the temporaries that killed saves of ``destination`` left next to it: those whose writer (its host and
    pid are in the name) is dead, and any older than ``stale_after``. A concurrent save's temporary is left alone.

    :param destination: The model file.
    :param stale_after: Age (s) after which any temporary of ``destination`` counts as abandoned.
    :param every_destination: Also those of the other files of the folder (a checkpoint callback never saves to
        the same name twice, so a killed save's temporary would otherwise stay for good).
    :return: The files removed.
    """
    destination = pathlib.Path(destination)
    name = ".+" if every_destination else re.escape(destination.name)
    pattern = re.compile(rf"\.{name}\.([0-9a-f]{{8}})-(\d+)\.[a-z0-9_]+\.tmp")
    removed, now = [], time.time()
    with contextlib.suppress(FileNotFoundError), os.scandir(destination.parent) as entries:
        for entry in entries:
            if (match := pattern.fullmatch(entry.name)) is None:
                continue
            with contextlib.suppress(OSError):  # gone already (another save removed it), a folder, or not ours
                pid = int(match[2])
                # A restarted process (a container's, say) may get the killed one's pid: a temporary of our own pid
                # that this process is not writing is as dead as one whose writer is gone.
                gone = entry.name not in _WRITING if pid == os.getpid() else not _pid_alive(pid)
                dead = os.name != "nt" and match[1] == _HOST_TAG and gone
                if dead or now - entry.stat(follow_symlinks=False).st_mtime > stale_after:
                    os.remove(entry.path)
                    removed.append(pathlib.Path(entry.path))
    return removed


def _current_umask() -> int:
    # Linux reports it; os.umask() can only set it (changing it for a moment for every thread).
    with contextlib.suppress(OSError, ValueError, StopIteration), open("/proc/self/status") as status:
        return int(next(line for line in status if line.startswith("Umask:")).split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _write_archive(stream: IO[bytes], text: str | None, params: dict[str, Any] | None, pytorch_variables: Any) -> None:
    with zipfile.ZipFile(stream, mode="w") as archive:
        if text is not None:
            archive.writestr("data", text)
        tensors = {"pytorch_variables": pytorch_variables} if pytorch_variables is not None else {}
        for file_name, value in {**tensors, **(params or {})}.items():
            with archive.open(file_name + ".pth", mode="w", force_zip64=True) as entry:
                th.save(value, entry)
        archive.writestr("_stable_baselines3_version", sb3.__version__)
        archive.writestr("system_info.txt", get_system_info(print_info=False)[1])


def _check_loadable(text: str) -> None:
    """Refuse to write a ``data`` entry that loading would refuse (:data:`MAX_DATA_BYTES`, :data:`MAX_JSON_VALUES`):
    a file this package writes must be one it can read, so a model too large for the bounds fails at ``save``, with
    the previous file left as it was, instead of at a later ``load``."""
    raw = text.encode()
    values = _json_values_bound(raw)
    if len(raw) > MAX_DATA_BYTES or values > MAX_JSON_VALUES:
        raise SerializationError(
            f"The model's 'data' entry (task records, buffers, settings) would be {len(raw):,} bytes holding up to "
            f"{values:,} JSON values, more than a file may hold to load again ({MAX_DATA_BYTES:,} bytes, "
            f"{MAX_JSON_VALUES:,} values: the bounds that cap what loading a file may take, about 25,000 tasks). "
            "Nothing was written.")


def write_model_zip(path_or_file: PathOrFile, data: dict[str, Any] | None, params: dict[str, Any] | None = None,
                    pytorch_variables: Any = None, *, classes: Classes = None) -> pathlib.Path | None:
    """
    Write a model zip in SB3's layout (``data``, ``*.pth``, ``_stable_baselines3_version``, ``system_info.txt``) with
    :func:`encode_value`. A path is written into ``.<name>.<host>-<pid>.<random>.tmp`` next to it, then moved into
    place, so that a failed or killed save leaves a previous file whole (and :func:`remove_stale_temporaries` its
    temporary at the next save into the folder). The file's permissions follow the umask.

    :param path_or_file: A binary file, or a path (``.zip`` is appended when it has no suffix, as in SB3).
    :param data: The class parameters (str keys), or ``None`` for no ``data`` entry.
    :param params: State dicts by name, each written to ``<name>.pth`` (only tensors and plain containers load back).
    :param pytorch_variables: Other PyTorch variables (``pytorch_variables.pth``), or ``None``.
    :param classes: Classes that may be stored, by alias (e.g. the algorithm's ``policy_aliases``).
    :return: The path written (``None`` for a file).
    :raises SerializationError: If a value of ``data`` cannot be encoded (nothing is written then).
    """
    # Encoded first, so that a value that cannot be saved fails before anything is touched.
    if data is not None and any(type(key) is not str for key in data):
        raise SerializationError(f"data's keys must be attribute names, not {list(data)!r}.")
    encoded = None if data is None else {k: encode_value(v, f"data[{k!r}]", classes) for k, v in data.items()}
    text = None if encoded is None else json.dumps(encoded, indent=4, allow_nan=False)
    if text is not None:
        _check_loadable(text)
    if not isinstance(path_or_file, (str, os.PathLike)):
        _write_archive(path_or_file, text, params, pytorch_variables)
        return None
    destination = pathlib.Path(path_or_file)
    destination = destination if destination.suffix else destination.with_name(destination.name + ".zip")
    destination.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(destination, every_destination=True)
    prefix = f".{destination.name}.{_HOST_TAG}-{os.getpid()}."
    handle, temporary = tempfile.mkstemp(prefix=prefix, suffix=".tmp", dir=destination.parent)
    _WRITING.add(os.path.basename(temporary))
    try:
        with os.fdopen(handle, "wb") as stream:
            _write_archive(stream, text, params, pytorch_variables)
            stream.flush()
            os.fsync(stream.fileno())  # on disk before the rename makes it the model
        os.chmod(temporary, 0o666 & ~_current_umask())  # mkstemp creates 0600
        os.replace(temporary, destination)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.remove(temporary)
        raise
    finally:
        _WRITING.discard(os.path.basename(temporary))
    return destination
