"""Damaged files: HDF5 checksums in the dataset, ``dataset verify``, PCAE weights.

The corruption recipes of the bad-input issue, reproduced with seeded bytes, and
property-based mutations (hypothesis) of a set file and of a weights file: each ends
in the documented error or in data equal to what was written, never in an uncaught
exception or different numbers.
"""

from __future__ import annotations

import io
import json
import tempfile
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_dataset import assert_same, make_demo, write_set

from lfd_drake.cli import main
from lfd_drake.data import store
from lfd_drake.data.format import DatasetFileError
from lfd_drake.data.load import load_dataset
from lfd_drake.data.store import DemoSet
from lfd_drake.data.summary import summarize
from lfd_drake.data.verify import verify_dataset
from lfd_drake.learning.pcae import PcaeFeatures, WeightsError

torch.set_num_threads(1)

SET = "box1_open_keyframe.h5"
#: Examples per property (deterministic: derandomize).
EXAMPLES = 120
PROPERTY = settings(
    max_examples=EXAMPLES,
    derandomize=True,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)


def corrupt(path: Path, offset: int, n: int, seed: int = 0) -> None:
    """The issue's recipe: ``n`` random bytes (seeded) written at ``offset``."""
    data = bytearray(path.read_bytes())
    data[offset : offset + n] = np.random.default_rng(seed).bytes(n)
    path.write_bytes(bytes(data))


def four_demos(**kw) -> list:
    """A 4-demo keyframe set (2 + 2) of about 150 kB (clouds of 300 points)."""
    demos = []
    for i in range(4):
        label = "positive" if i % 2 == 0 else "near_miss"
        d = make_demo(
            i, T=8, label=label, kind="" if label == "positive" else "ajar", **kw
        )
        d.cloud = np.random.default_rng(i).normal(size=(8, 300, 3)).astype(np.float32)
        d.validate()
        demos.append(d)
    return demos


@pytest.fixture
def two_sets(tmp_path):
    """box1 open keyframe (4 demos) and box1 close keyframe (2 demos)."""
    opened = four_demos()
    closed = [make_demo(i, T=6, skill="close") for i in range(2)]
    for d in closed:
        d.cloud = np.random.default_rng(9 + d.demo_index).normal(size=(6, 400, 3))
        d.validate()
    write_set(tmp_path, opened)
    write_set(tmp_path, closed)
    return tmp_path, opened, closed


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


# ------------------------------------------------------------------- checksums


def test_every_array_is_written_with_a_checksum(tmp_path):
    write_set(tmp_path, [make_demo(0), make_demo(1, cloud=False)])
    assert (tmp_path / SET).read_bytes()[8] >= 2  # superblock with a checksum
    with h5py.File(tmp_path / SET) as f:
        for g in f.values():
            for name, ds in g.items():
                if name == "scenario_yaml":  # scalar: its CRC is an attribute
                    assert ds.shape == ()
                    assert g.attrs[store.SCENARIO_CRC] > 0
                    continue
                assert ds.fletcher32 and ds.chunks, name
            assert g["features"].compression == "gzip"
            assert g["features"].compression_opts == 4
            assert isinstance(g.attrs["label"], bytes)  # fixed-length: in the header
    assert_same(load_dataset(tmp_path)[0], make_demo(0))


def test_files_without_checksums_still_load_and_extend(tmp_path, monkeypatch):
    monkeypatch.setattr(store, "CHECKSUMS", False)
    write_set(tmp_path, [make_demo(0), make_demo(1)])
    with h5py.File(tmp_path / SET) as f:
        assert not f["demo_00000/q"].fletcher32
        assert not isinstance(f["demo_00000"].attrs["label"], bytes)
    monkeypatch.setattr(store, "CHECKSUMS", True)
    DemoSet.in_dir(tmp_path, "box1", "open", "keyframe").append(make_demo(2))
    demos = load_dataset(tmp_path)
    for i, d in enumerate(demos):
        assert_same(d, make_demo(i))
    report = verify_dataset(tmp_path)
    assert report.ok and (report.files, report.demos) == (1, 3)


def test_scenario_text_is_checked_against_its_crc(tmp_path):
    write_set(tmp_path, [make_demo(0), make_demo(1)])
    with h5py.File(tmp_path / SET, "a") as f:
        f["demo_00001"].attrs[store.SCENARIO_CRC] = np.int64(1)
    errors: list[DatasetFileError] = []
    assert [d.demo_index for d in load_dataset(tmp_path, errors=errors)] == [0]
    (e,) = errors
    assert e.group == "demo_00001" and "scenario_yaml" in e.reason


# ----------------------------------------------- the corruption recipes


def test_corrupt_set_file_is_named_and_the_good_sets_load(two_sets, capsys):
    """Item 2: 20000 random bytes at offset 2000 of a set file."""
    directory, opened, _ = two_sets
    bad = directory / "box1_close_keyframe.h5"
    corrupt(bad, 2000, 20000)
    errors: list[DatasetFileError] = []
    demos = load_dataset(directory, errors=errors)
    assert len(demos) == 4
    for d, want in zip(demos, opened, strict=True):
        assert_same(d, want)
    assert errors and all(e.path == bad for e in errors)

    code, out, err = run_cli(capsys, "dataset", "summary", str(directory))
    assert code == 1
    open_row, *close_row = out.splitlines()[2:]  # the good set is listed
    assert open_row.split()[:4] == ["keyframe", "box1", "open", "2+2"]
    assert all("unreadable" in row for row in close_row)  # if its root reads
    assert err.startswith(f"error: {bad}")
    code, out, err = run_cli(capsys, "dataset", "verify", str(directory))
    assert code == 1 and str(bad) in err
    assert out.strip().endswith("damaged or unreadable")


def test_corrupt_demo_is_reported_not_loaded(tmp_path, capsys):
    """Item 3: 3000 random bytes at offset 70000 of a 4-demo keyframe file."""
    demos = four_demos()
    write_set(tmp_path, demos)
    path = tmp_path / SET
    assert path.stat().st_size > 73000
    corrupt(path, 70000, 3000)
    code, out, _ = run_cli(capsys, "dataset", "summary", "--json", str(tmp_path))
    doc = json.loads(out)
    assert code == 1 and doc["errors"]
    assert all(e["file"] == str(path) and e["demo"] for e in doc["errors"])
    damaged = {e["demo"] for e in doc["errors"]}
    errors: list[DatasetFileError] = []
    loaded = load_dataset(tmp_path, errors=errors)
    assert {e.group for e in errors} == damaged
    assert len(loaded) == 4 - len(damaged)
    for d in loaded:
        assert_same(d, demos[d.demo_index])
    good, bad = DemoSet(path).check()
    assert {store.group_name(i) for i in bad} == damaged
    assert good == [d.demo_index for d in loaded]


def test_a_damaged_demo_is_replaced_the_rest_kept(tmp_path):
    demos = four_demos()
    write_set(tmp_path, demos)
    path = tmp_path / SET
    with h5py.File(path) as f:
        offset = f["demo_00002/features"].id.get_chunk_info(0).byte_offset
    corrupt(path, offset + 10, 16)
    s = DemoSet(path)
    good, bad = s.check()
    assert good == [0, 1, 3] and list(bad) == [2]
    assert "features" in str(bad[2]) and "demo_00002" in str(bad[2])
    with pytest.raises(FileExistsError):
        s.append(demos[2])
    s.extend([demos[2]], replace=bad)
    for d, want in zip(load_dataset(tmp_path, strict=True), demos, strict=True):
        assert_same(d, want)


def test_verify_clean_and_corrupt_with_side_cars(two_sets, capsys):
    directory, _, _ = two_sets
    (directory / "dataset.yaml").write_text("seed: 1\n")
    side = directory / "features" / SET
    side.parent.mkdir()
    with h5py.File(side, "w") as f:
        f.attrs["schema"] = "lfd_drake.features"
        f.attrs["schema_version"] = 1
        g = f.create_group("demo_00000")
        for attr in ("demo_index", "n_frames", "source_crc"):
            g.attrs[attr] = np.int64(0)
        g.create_dataset("observed", data=np.ones(4000, bool), fletcher32=True)
    code, out, err = run_cli(capsys, "dataset", "verify", str(directory))
    assert (code, err) == (0, "")
    assert out == "2 files, 6 demos (and 2 other files), all readable\n"

    with h5py.File(side) as f:
        offset = f["demo_00000/observed"].id.get_chunk_info(0).byte_offset
    corrupt(side, offset, 8)
    corrupt(directory / SET, 70000, 3000)
    code, out, err = run_cli(capsys, "dataset", "verify", str(directory))
    assert code == 1
    lines = err.splitlines()
    assert any(str(side) in line for line in lines)
    assert any(f"{directory / SET} [demo_0000" in line for line in lines)
    assert all(line.startswith("error: ") for line in lines)
    code, _, err = run_cli(capsys, "dataset", "verify", str(directory / "nothing"))
    assert code != 0 and "nothing" in err


# ------------------------------------------------------- property: set bytes

_ORIGINAL = four_demos()[:2]


def _set_file_bytes() -> bytes:
    with tempfile.TemporaryDirectory() as d:
        write_set(d, _ORIGINAL)
        return (Path(d) / SET).read_bytes()


_SET_BYTES = _set_file_bytes()


def _check_mutated_set(data: bytes) -> None:
    """Whatever the bytes: the readers report or return the original demos."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / SET
        path.write_bytes(data)
        errors: list[DatasetFileError] = []
        loaded = load_dataset(d, errors=errors)
        for demo in loaded:
            assert_same(demo, _ORIGINAL[demo.demo_index])
        named = {e.group for e in errors}
        for want in _ORIGINAL:
            if all(x.demo_index != want.demo_index for x in loaded):
                assert None in named or store.group_name(want.demo_index) in named
        assert all(isinstance(e, DatasetFileError) and e.path == path for e in errors)
        rows = summarize(d, errors=[])
        assert sum(r.n_demos for r in rows) <= len(_ORIGINAL)
        report = verify_dataset(d)
        if report.ok:
            assert len(loaded) == len(_ORIGINAL)


@PROPERTY
@given(
    offset=st.integers(0, len(_SET_BYTES) - 1),
    junk=st.binary(min_size=1, max_size=64),
)
def test_mutated_set_file_is_reported_or_equal(offset, junk):
    data = bytearray(_SET_BYTES)
    data[offset : offset + len(junk)] = junk
    _check_mutated_set(bytes(data[: len(_SET_BYTES)]))


@PROPERTY
@given(
    offset=st.integers(0, len(_SET_BYTES) - 1), bit=st.integers(0, 7), cut=st.booleans()
)
def test_bit_flipped_or_truncated_set_file_is_reported_or_equal(offset, bit, cut):
    data = bytearray(_SET_BYTES)
    data[offset] ^= 1 << bit
    _check_mutated_set(bytes(data[:offset] if cut else data))


# ------------------------------------------------------------------- weights


def _small_pcae() -> PcaeFeatures:
    return PcaeFeatures.untrained(
        0, n_points=32, code_dim=8, encoder_filters=(8, 8), decoder_hidden=(8,)
    )


def _weights_bytes(pcae: PcaeFeatures) -> bytes:
    with tempfile.TemporaryDirectory() as d:
        return pcae.save(Path(d) / "w.npz", encoder_only=True).read_bytes()


_PCAE = _small_pcae()
_WEIGHTS = _weights_bytes(_PCAE)
_PROBE = np.random.default_rng(1).normal(size=(3, 32, 3)).astype(np.float32) * 0.1
_CODES = _PCAE.transform(_PROBE)


def _assert_codes(codes: np.ndarray) -> None:
    # The same weights give the same codes up to float32 rounding: torch's thread
    # count (which a UMAP fit elsewhere in the session may change) reorders sums.
    np.testing.assert_allclose(codes, _CODES, rtol=1e-5, atol=1e-6)


def _rewrite_member(data: bytes, name: str, change) -> bytes:
    """The archive with member ``name`` (an array) replaced by ``change(array)``."""
    src = zipfile.ZipFile(io.BytesIO(data))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as dst:
        for info in src.infolist():
            raw = src.read(info)
            if info.filename == name:
                a = change(np.load(io.BytesIO(raw)))
                out = io.BytesIO()
                np.save(out, a)
                raw = out.getvalue()
            dst.writestr(info.filename, raw)
    return buf.getvalue()


@pytest.mark.parametrize(
    "case, match",
    [
        ("truncated", "no zip directory: truncated"),
        ("crc", "Bad CRC-32"),
        ("text", r"not a \.npz archive"),
        ("nan", "non-finite values"),
        ("huge", "non-finite features"),
        ("negative_var", "negative variances"),
        ("shape", "size mismatch"),
    ],
)
def test_bad_weights_raise_weights_error_naming_the_file(tmp_path, case, match):
    path = tmp_path / f"{case}.npz"
    first = "w/encoder.0.weight.npy"
    if case == "truncated":
        path.write_bytes(_WEIGHTS[: len(_WEIGHTS) // 2])
    elif case == "crc":
        z = zipfile.ZipFile(io.BytesIO(_WEIGHTS))
        info = z.getinfo(first)
        data = bytearray(_WEIGHTS)
        data[info.header_offset + 30 + len(first) + 200] ^= 0xFF  # in the member
        path.write_bytes(bytes(data))
    elif case == "text":
        path.write_text("hello\n")
    else:
        change = {
            "nan": (first, lambda a: np.full_like(a, np.nan)),
            "huge": (first, lambda a: np.full_like(a, 3e38)),
            "negative_var": ("w/encoder.1.running_var.npy", lambda a: -a),
            "shape": (first, lambda a: a[:4]),
        }[case]
        path.write_bytes(_rewrite_member(_WEIGHTS, *change))
    with pytest.raises(WeightsError, match=match) as info:
        PcaeFeatures.from_file(path)
    assert str(info.value).startswith(f"{path}: ")
    assert isinstance(info.value, ValueError)
    with pytest.raises(FileNotFoundError, match="nothing.npz"):
        PcaeFeatures.from_file(tmp_path / "nothing.npz")


def _check_mutated_weights(data: bytes) -> None:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "w.npz"
        path.write_bytes(data)
        try:
            pcae = PcaeFeatures.from_file(path)
        except WeightsError as e:
            assert str(e).startswith(str(path))
            return
        _assert_codes(pcae.transform(_PROBE))


@PROPERTY
@given(
    offset=st.integers(0, len(_WEIGHTS) - 1),
    junk=st.binary(min_size=1, max_size=32),
    cut=st.integers(0, 3),
)
def test_mutated_weights_raise_weights_error_or_load_equal(offset, junk, cut):
    data = bytearray(_WEIGHTS)
    data[offset : offset + len(junk)] = junk
    data = data[: len(_WEIGHTS)]
    if cut == 0:  # also truncated there
        data = data[:offset]
    _check_mutated_weights(bytes(data))


def test_record_validates_the_weights_once_before_anything(tmp_path):
    from lfd_drake.demos.recorder import MakeJobs, RecordSet

    bad = tmp_path / "bad.npz"
    bad.write_bytes(_WEIGHTS[:1000])
    jobs = MakeJobs("box1", "open", "keyframe", 1, 0, 1, 0, pcae_path=str(bad))
    with pytest.raises(WeightsError, match="bad.npz"):
        RecordSet(tmp_path / "out", jobs, progress=False)
    assert not (tmp_path / "out").exists()


def test_the_environment_names_the_weights_of_every_command(tmp_path, monkeypatch):
    from lfd_drake.perception.systems import PCAE_ENV, LoadPcae

    good = tmp_path / "good.npz"
    good.write_bytes(_WEIGHTS)
    monkeypatch.setenv(PCAE_ENV, str(good))
    _assert_codes(LoadPcae().transform(_PROBE))
    bad = tmp_path / "nan.npz"
    bad.write_bytes(
        _rewrite_member(
            _WEIGHTS, "w/encoder.0.weight.npy", lambda a: np.full_like(a, np.nan)
        )
    )
    monkeypatch.setenv(PCAE_ENV, str(bad))
    with pytest.raises(WeightsError, match=r"nan\.npz: weights: .* non-finite"):
        LoadPcae()
    assert LoadPcae(str(good)).code_dim == 8  # an explicit path wins
