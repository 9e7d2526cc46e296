"""Loading is bounded by what a file declares (issue 21, item 4): crafted model files that are small on disk but
inflate, parse or nest without bound are refused with a ``CorruptModelFileError`` before they take memory, and the
peak RSS of loading any of them stays within twice what its declared arrays need plus 100 MB."""

from __future__ import annotations

import io
import json
import os
import pathlib
import subprocess
import sys
import zipfile
from collections.abc import Iterator

import pytest
import torch as th

from sb3_xdomain import CrossDomainPGELLA, make_suite_stream
from sb3_xdomain.cdpgella.persistence.serialization import CorruptModelFileError
from sb3_xdomain.cdpgella.persistence.state_dicts import META_KEY

MB = 2**20
SLACK = 100 * MB  # the figure: peak RSS <= 2 x the declared arrays + 100 MB


def stream():
    return make_suite_stream(tasks_per_domain=1, horizon=10)


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> pathlib.Path:
    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=4, seed=0)
    model.learn(80)
    path = tmp_path_factory.mktemp("saved") / "model.zip"
    model.save(path)
    return path


def craft(source: pathlib.Path, target: pathlib.Path, name: str, chunks: Iterator[bytes]) -> pathlib.Path:
    """``source`` with its entry ``name`` replaced by ``chunks``, deflated as they stream (nothing held whole)."""
    with zipfile.ZipFile(source) as archive:
        entries = {entry: archive.read(entry) for entry in archive.namelist() if entry != name}
    with zipfile.ZipFile(target, "w") as archive:
        for entry, content in entries.items():
            archive.writestr(entry, content)
        info = zipfile.ZipInfo(name)
        info.compress_type = zipfile.ZIP_DEFLATED
        with archive.open(info, "w", force_zip64=True) as out:
            for chunk in chunks:
                out.write(chunk)
    return target


def repeated(head: bytes, chunk: bytes, n_bytes: int, tail: bytes = b"") -> Iterator[bytes]:
    yield head
    for _ in range(n_bytes // len(chunk)):
        yield chunk
    yield tail


def data_of(saved: pathlib.Path) -> bytes:
    with zipfile.ZipFile(saved) as archive:
        return archive.read("data")


def crafted_files(saved: pathlib.Path, folder: pathlib.Path) -> dict[str, tuple[pathlib.Path, int]]:
    """Crafted files by name, each with the bytes its declared arrays need (0: it declares none)."""
    data = data_of(saved)
    lists = craft(saved, folder / "lists.zip", "data",  # 40 MB of "[]," parse into 13 M lists (2 GB)
                  repeated(data[:-1] + b', "x": [', b"[]," * (MB // 3), 40 * MB, b"[]]}"))
    spaces = craft(saved, folder / "spaces.zip", "data", repeated(data, b" " * MB, 63 * MB))
    # 100 MB that deflate only 60-fold (within the inflation bound), and no tensor file at all
    noise = craft(saved, folder / "noise.zip", "knowledge.pth",
                  repeated(b"", b"".join(os.urandom(12) + bytes(1012) for _ in range(1024)), 100 * MB))
    meta = ("[" + "[]," * (4 * MB) + "[]]").encode()  # a 12 MB skeleton of 4 M lists in knowledge.pth
    buffer = io.BytesIO()
    th.save({META_KEY: th.frombuffer(bytearray(meta), dtype=th.uint8)}, buffer)
    skeleton = craft(saved, folder / "skeleton.zip", "knowledge.pth", iter([buffer.getvalue()]))
    return {"valid": (saved, 0), "lists": (lists, 0), "spaces": (spaces, 0), "noise": (noise, 0),
            "skeleton": (skeleton, len(meta))}


PEAK_SCRIPT = """
import json, os, resource, sys, warnings
warnings.simplefilter("ignore")
from sb3_xdomain import CrossDomainPGELLA

def rss_kib():
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmRSS:"))

paths = json.loads(sys.argv[1])
CrossDomainPGELLA.load(paths["valid"])  # the lazy imports and torch's first load, before anything is measured
for name, path in paths.items():
    read, write = os.pipe()
    if os.fork() == 0:  # a child per file: its peak RSS is its own (ru_maxrss only grows)
        start = rss_kib()
        try:
            CrossDomainPGELLA.load(path)
            outcome = "loaded"
        except Exception as error:
            outcome = type(error).__name__ + ": " + str(error)[:300]
        peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        os.write(write, json.dumps([name, (peak - start) * 1024, outcome]).encode())
        os._exit(0)
    os.close(write)
    os.wait()
    with os.fdopen(read) as pipe:
        print(pipe.read())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/self/status and forks")
def test_the_peak_rss_of_loading_a_crafted_file_is_bounded_by_what_it_declares(saved, tmp_path):
    files = crafted_files(saved, tmp_path)
    assert all(path.stat().st_size < 5 * MB for path, _ in files.values())  # small on disk, all of them
    paths = json.dumps({name: str(path) for name, (path, _) in files.items()})
    run = subprocess.run([sys.executable, "-c", PEAK_SCRIPT, paths], capture_output=True, text=True, timeout=300,
                         check=True)
    results = {name: (peak, outcome) for name, peak, outcome in map(json.loads, run.stdout.splitlines())}
    print({name: f"{peak / MB:.1f} MB" for name, (peak, _) in results.items()})  # the figures, with pytest -s
    assert set(results) == set(files), run.stdout + run.stderr
    assert results["valid"][1] == "loaded"
    for name, (peak, outcome) in results.items():
        declared = files[name][1]
        assert peak <= 2 * declared + SLACK, f"{name}: peak {peak / MB:.0f} MB ({outcome})"
        if name != "valid":
            assert outcome.startswith("CorruptModelFileError") or "state dict" in outcome, (name, outcome)


@pytest.mark.parametrize("text, problem", [(b"[" * 5000 + b"]" * 5000, "nested deeper"),
                                           (b"[" * 101 + b"]" * 101, "nested deeper"),
                                           (b"[" + b"0," * 2**19 + b"0]", "JSON values"),
                                           (b'{"a": ', "not JSON")])
def test_json_is_parsed_with_a_depth_and_a_value_bound(text, problem):
    from sb3_xdomain.cdpgella.persistence.serialization import parse_json

    with pytest.raises(ValueError, match=problem):
        parse_json(text, "the text")
    assert parse_json(b"[" * 100 + b"]" * 100, "the text") is not None
    assert parse_json(json.dumps({"a": list(range(1000))}), "the text") == {"a": list(range(1000))}


def test_a_tensor_entry_that_declares_more_than_its_records_is_refused(saved, tmp_path):
    with zipfile.ZipFile(saved) as archive:
        knowledge = archive.read("knowledge.pth")
    # 2 MB before the records (a zip may start with anything): the file would be read whole for nothing
    padded = craft(saved, tmp_path / "padded.zip", "knowledge.pth", iter([b"PK\3\4" + bytes(2 * MB), knowledge]))
    with pytest.raises(CorruptModelFileError, match="tensor records account for"):
        CrossDomainPGELLA.load(padded, env=stream())
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as inner:  # torch.save never compresses
        inner.writestr("archive/data.pkl", b"\0" * MB)
    deflated = craft(saved, tmp_path / "deflated.zip", "knowledge.pth", iter([buffer.getvalue()]))
    with pytest.raises(CorruptModelFileError, match="compressed records"):
        CrossDomainPGELLA.load(deflated, env=stream())
    CrossDomainPGELLA.load(craft(saved, tmp_path / "same.zip", "knowledge.pth", iter([knowledge])), env=stream())


@pytest.mark.parametrize("bound", ["MAX_DATA_BYTES", "MAX_JSON_VALUES"])
def test_save_refuses_a_data_entry_that_load_would_refuse(tmp_path, monkeypatch, bound):
    # A file this package writes must be one it can read: a model whose task records outgrow the load bounds fails
    # at save, with the previous file kept, not at a later load.
    from sb3_xdomain.cdpgella.persistence import serialization

    model = CrossDomainPGELLA("LinearGaussianPolicy", stream(), n_trajectories=4, seed=0)
    model.learn(2 * 4 * 10)
    path = tmp_path / "model.zip"
    model.save(path)
    before = path.read_bytes()
    data = json.loads(zipfile.ZipFile(path).read("data"))
    size = len(zipfile.ZipFile(path).read("data"))
    monkeypatch.setattr(serialization, bound, size // 2 if bound == "MAX_DATA_BYTES" else len(json.dumps(data)) // 40)
    with pytest.raises(serialization.SerializationError, match="more than a file may hold to load again"):
        model.save(path)
    assert path.read_bytes() == before
    monkeypatch.undo()
    CrossDomainPGELLA.load(path, env=stream())
