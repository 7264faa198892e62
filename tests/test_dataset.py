"""The demonstration dataset on disk: round trips, atomic writes, damaged files."""

from __future__ import annotations

import json
import os
import shutil
import warnings

import h5py
import numpy as np
import pytest

from lfd_drake.cli import main
from lfd_drake.data import store
from lfd_drake.data.format import (
    ARRAY_FIELDS,
    SCHEMA_VERSION,
    DatasetFileError,
    DatasetWarning,
    Demonstration,
    set_filename,
)
from lfd_drake.data.load import load_arrays, load_dataset
from lfd_drake.data.store import DemoSet
from lfd_drake.data.summary import format_summary_table, summarize


def _quat_to_rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _poses(rng: np.random.Generator, T: int) -> tuple[np.ndarray, np.ndarray]:
    quats = rng.normal(size=(T, 4))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    X = np.tile(np.eye(4), (T, 1, 1))
    for t in range(T):
        X[t, :3, :3] = _quat_to_rot(quats[t])
    X[:, :3, 3] = rng.normal(size=(T, 3))
    return X, quats


def make_demo(
    index: int,
    T: int = 6,
    *,
    object: str = "box1",
    skill: str = "open",
    mode: str = "keyframe",
    label: str = "positive",
    kind: str = "",
    teacher: str = "smooth",
    agrees: bool = True,
    no_obs: tuple[int, ...] = (),
    cloud: bool = True,
    seed: int | None = None,
) -> Demonstration:
    rng = np.random.default_rng(index if seed is None else seed)
    X_WE, _ = _poses(rng, T)
    X_WO, _ = _poses(rng, T)
    _, quats = _poses(rng, T)
    nobs = np.zeros(T, bool)
    nobs[list(no_obs)] = True
    action = np.concatenate([rng.normal(size=(T, 3)), quats], axis=1)
    features = rng.normal(size=(T, 128)).astype(np.float32)
    # Undefined at no-observation frames: NaN is allowed there.
    action[nobs] = np.nan
    features[nobs] = np.nan
    X_WO[nobs] = np.nan
    success = (label == "positive") == agrees
    return Demonstration(
        object=object,
        skill=skill,
        mode=mode,
        label=label,
        near_miss_kind=kind,
        teacher=teacher,
        teacher_seed=100 + index,
        demo_index=index,
        final_opening=float(rng.uniform(0, 1.5)),
        max_opening=1.6,
        object_displacement=0.01 * index,
        success=success,
        label_agrees=agrees,
        scenario_yaml=f"scenario:\n  seed: {index}\n",
        params={"speed": 0.5, "waypoints": np.arange(3), "name": teacher},
        time=np.cumsum(rng.uniform(0.1, 1.0, size=T)),
        q=rng.normal(size=(T, 9)),
        X_WE=X_WE,
        X_WO=X_WO,
        action=action,
        features=features,
        no_observation=nobs,
        cloud=rng.normal(size=(T, 50, 3)).astype(np.float32) if cloud else None,
        lid_angle_true=rng.uniform(0, 1.5, size=T) if cloud else None,
    )


def assert_same(a: Demonstration, b: Demonstration) -> None:
    assert a.metadata() == b.metadata()
    for name in ARRAY_FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        if x is None or y is None:
            assert x is None and y is None, name
            continue
        assert x.dtype == y.dtype, name
        np.testing.assert_array_equal(x, y, err_msg=name)


def write_set(directory, demos) -> DemoSet:
    s = DemoSet.in_dir(directory, *demos[0].set_key)
    s.extend(demos)
    return s


# ------------------------------------------------------------------ Demonstration


def _with_rotation_scaled(X: np.ndarray) -> np.ndarray:
    X = X.copy()
    X[1, :3, :3] *= 2
    return X


def _with_quaternion_scaled(action: np.ndarray, factor: float) -> np.ndarray:
    action = action.copy()
    action[2, 3:] *= factor
    return action


def _demo_kwargs(good: Demonstration, **changes) -> dict:
    kw = {f: getattr(good, f) for f in good.metadata()}
    kw.update({f: getattr(good, f) for f in ARRAY_FIELDS})
    kw.update(changes)
    return kw


#: (what is changed, the message the error must carry: it names the field).
BAD_DEMOS = {
    "label": (lambda g: {"label": "failure"}, r": label must be one of"),
    "skill": (lambda g: {"skill": "lift"}, r": skill must be one of"),
    "mode": (lambda g: {"mode": "teleop"}, r": mode must be one of"),
    "object": (lambda g: {"object": "box 1/../x"}, r": object must be a non-empty"),
    # A near-miss needs a kind; a positive must not have one.
    "near_miss_without_kind": (
        lambda g: {"label": "near_miss", "near_miss_kind": ""},
        r": a near_miss needs a non-empty near_miss_kind",
    ),
    "positive_with_kind": (
        lambda g: {"near_miss_kind": "too_short"},
        r": a positive has near_miss_kind 'too_short'",
    ),
    "q": (lambda g: {"q": g.q[:, :7]}, r": q must have shape \(6, 9\)"),
    "features": (
        lambda g: {"features": g.features[:-1]},
        r": features must have shape \(6, \?\)",
    ),
    "X_WE": (lambda g: {"X_WE": g.X_WE[:, :3]}, r": X_WE must have shape"),
    "action": (
        lambda g: {"action": _with_quaternion_scaled(g.action, 1 + 1e-5)},
        r": action quaternions \(wxyz\) must be unit",
    ),
    "time": (
        lambda g: {"time": g.time[::-1]},
        r": time must be finite and non-decreasing",
    ),
    "demo_index": (lambda g: {"demo_index": -1}, r": demo_index must be >= 0"),
    "success": (lambda g: {"success": "yes"}, r": success must be a bool"),
    "params": (
        lambda g: {"params": {"f": object()}},
        r": params is not JSON serializable",
    ),
    "X_WO": (
        lambda g: {"X_WO": _with_rotation_scaled(g.X_WO)},
        r": X_WO: rotation part is not a rotation",
    ),
}


def test_good_demo_is_accepted():
    good = make_demo(0)
    assert good.n_frames == 6 and good.n_valid == 6
    assert good.params["waypoints"] == [0, 1, 2]  # normalized through JSON
    # Slightly off but within 1e-6 is fine.
    Demonstration(
        **_demo_kwargs(good, action=_with_quaternion_scaled(good.action, 1 + 1e-7))
    )


@pytest.mark.parametrize("case", list(BAD_DEMOS))
def test_validation_rejects_bad_demo_naming_the_field(case):
    good = make_demo(0)
    changes, message = BAD_DEMOS[case]
    kw = _demo_kwargs(good, **changes(good))
    with pytest.raises(ValueError, match=message) as err:
        Demonstration(**kw)
    assert str(err.value).startswith("invalid demonstration ")


def test_valid_frames_drop_no_observation():
    d = make_demo(1, T=7, no_obs=(0, 3, 4))
    assert d.n_valid == 4
    np.testing.assert_array_equal(d.features_valid(), d.features[[1, 2, 5, 6]])
    np.testing.assert_array_equal(d.actions_valid(), d.action[[1, 2, 5, 6]])
    assert np.all(np.isfinite(d.features_valid()))


# --------------------------------------------------------------------- round trip


def test_round_trip_varying_lengths(tmp_path):
    demos = [
        make_demo(0, T=3),
        make_demo(1, T=11, no_obs=(2,)),
        make_demo(2, T=1, cloud=False),
        make_demo(5, T=40, label="near_miss", kind="too_short", agrees=False),
    ]
    s = write_set(tmp_path, demos[:2])
    s.append(demos[2])
    s.extend(demos[3:])
    path = tmp_path / "box1_open_keyframe.h5"
    assert s.path == path and path.is_file()
    assert s.existing_indices() == [0, 1, 2, 5]
    assert len(s) == 4 and 5 in s and 3 not in s
    assert s.key == ("box1", "open", "keyframe")
    loaded = DemoSet.open(path).load()
    assert len(loaded) == 4
    for a, b in zip(demos, loaded, strict=True):
        assert_same(a, b)
    (only,) = s.load([5])
    assert_same(demos[3], only)
    assert s.load([1], clouds=False)[0].cloud is None
    with pytest.raises(KeyError):
        s.load([3])
    with h5py.File(path, "r") as f:
        # Fixed-length utf-8 (in the checksummed header): h5py gives bytes.
        assert f.attrs["schema"] == b"lfd_drake.demos"
        assert f.attrs["schema_version"] == SCHEMA_VERSION
        assert sorted(f) == ["demo_00000", "demo_00001", "demo_00002", "demo_00005"]
        assert f["demo_00001/features"].compression == "gzip"
        assert f["demo_00001/cloud"].compression == "gzip"
        assert json.loads(f["demo_00005"].attrs["params_json"])["speed"] == 0.5
    # No temporary files left behind (only the hidden lock file).
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        ".box1_open_keyframe.h5.lock",
        "box1_open_keyframe.h5",
    ]


def test_demos_must_match_the_set(tmp_path):
    s = write_set(tmp_path, [make_demo(0)])
    with pytest.raises(ValueError, match="holds set"):
        s.append(make_demo(1, object="box2"))
    with pytest.raises(ValueError, match="several sets"):
        DemoSet.open(tmp_path / "new.h5").extend(
            [make_demo(1), make_demo(2, skill="close")]
        )
    with pytest.raises(ValueError, match="given twice"):
        s.extend([make_demo(3), make_demo(3)])
    with pytest.raises(DatasetFileError, match="holds set"):
        DemoSet.open(s.path, object="box1", skill="close", mode="keyframe")
    assert s.existing_indices() == [0]
    assert not (tmp_path / "new.h5").exists()


# ---------------------------------------------------------------------- atomicity


def test_existing_index_raises_overwrite_replaces(tmp_path):
    s = write_set(tmp_path, [make_demo(0), make_demo(1)])
    before = s.path.read_bytes()
    replacement = make_demo(1, T=9, seed=77)
    with pytest.raises(FileExistsError, match=r"demo_index \[1\]"):
        s.append(replacement)
    with pytest.raises(FileExistsError):
        s.extend([make_demo(2), replacement])  # all or nothing
    assert s.path.read_bytes() == before
    s.append(replacement, overwrite=True)
    assert s.existing_indices() == [0, 1]
    a, b = s.load()
    assert_same(a, make_demo(0))
    assert_same(b, replacement)


def test_failed_write_leaves_old_file_intact(tmp_path, monkeypatch):
    s = write_set(tmp_path, [make_demo(0), make_demo(1)])
    before = s.path.read_bytes()

    def assert_untouched():
        assert s.path.read_bytes() == before
        assert [p.name for p in tmp_path.glob("*.tmp")] == []
        assert [p.name for p in tmp_path.glob(".*.tmp")] == []
        assert s.existing_indices() == [0, 1]

    # 1. An invalid demo (mutated after construction) is rejected before any change.
    bad = make_demo(2)
    bad.action[0, 3:] = [2.0, 0, 0, 0]
    with pytest.raises(ValueError, match="unit"):
        s.extend([make_demo(3), bad])
    assert_untouched()

    # 2. Failing midway through writing the new file (after the first new demo).
    real_write = store.write_demo
    calls = []

    def failing_write(f, demo):
        calls.append(demo.demo_index)
        if len(calls) == 2:
            raise OSError("disk full (simulated)")
        real_write(f, demo)

    monkeypatch.setattr(store, "write_demo", failing_write)
    with pytest.raises(OSError, match="disk full"):
        s.extend([make_demo(3), make_demo(4)])
    assert calls == [3, 4]
    monkeypatch.setattr(store, "write_demo", real_write)
    assert_untouched()

    # 3. Failing at the final rename.
    def failing_replace(src, dst):
        raise OSError("rename failed (simulated)")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(OSError, match="rename failed"):
        s.append(make_demo(3))
    monkeypatch.undo()
    assert_untouched()

    # And it still works afterwards.
    s.append(make_demo(3))
    assert s.existing_indices() == [0, 1, 3]


def test_foreign_file_is_never_replaced(tmp_path):
    path = tmp_path / set_filename("box1", "open", "keyframe")
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(DatasetFileError, match=path.name):
        DemoSet.open(path)
    with pytest.raises(DatasetFileError, match=path.name):
        DemoSet(path).append(make_demo(0))
    assert path.read_bytes() == b"not hdf5 at all"


def test_resume_with_existing_indices(tmp_path):
    recorded = []

    def record_all(n, crash_at=None):
        s = DemoSet.in_dir(tmp_path, "box2", "close", "continuous")
        done = set(s.existing_indices())
        for i in range(n):
            if i in done:
                continue
            if i == crash_at:
                raise KeyboardInterrupt
            recorded.append(i)
            s.append(make_demo(i, object="box2", skill="close", mode="continuous"))
        return s

    with pytest.raises(KeyboardInterrupt):
        record_all(5, crash_at=3)
    s = record_all(5)
    assert recorded == [0, 1, 2, 3, 4]
    assert s.existing_indices() == [0, 1, 2, 3, 4]
    assert DemoSet.in_dir(
        tmp_path, "box2", "close", "continuous"
    ).existing_indices() == [
        0,
        1,
        2,
        3,
        4,
    ]
    assert DemoSet.open(tmp_path / "nothing_yet.h5").existing_indices() == []


def test_concurrent_writers_lose_nothing(tmp_path):
    import threading

    def writer(first):
        s = DemoSet.in_dir(tmp_path, "box1", "open", "keyframe")
        for i in range(first, first + 4):
            s.append(make_demo(i, T=3, cloud=False))

    threads = [threading.Thread(target=writer, args=(k,)) for k in (0, 10, 20)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    s = DemoSet.in_dir(tmp_path, "box1", "open", "keyframe")
    assert s.existing_indices() == [*range(4), *range(10, 14), *range(20, 24)]


# ------------------------------------------------------------------ damaged files


@pytest.fixture
def dataset_dir(tmp_path):
    """box1 open keyframe: 3+2; box1 close keyframe: 2+1; box2 open continuous: 1+1."""
    write_set(
        tmp_path,
        [
            make_demo(0, T=4, teacher="smooth"),
            make_demo(1, T=6, teacher="jerky", no_obs=(1,)),
            make_demo(2, T=8, teacher="smooth", agrees=False),
            make_demo(3, T=5, label="near_miss", kind="too_short", teacher="smooth"),
            make_demo(
                4, T=7, label="near_miss", kind="missed_handle", teacher="hesitant"
            ),
        ],
    )
    write_set(
        tmp_path,
        [
            make_demo(0, T=3, skill="close"),
            make_demo(1, T=3, skill="close"),
            make_demo(
                2,
                T=9,
                skill="close",
                label="near_miss",
                kind="lid_bounced",
                agrees=False,
            ),
        ],
    )
    write_set(
        tmp_path,
        [
            make_demo(0, T=30, object="box2", mode="continuous", cloud=False),
            make_demo(
                1,
                T=20,
                object="box2",
                mode="continuous",
                label="near_miss",
                kind="too_short",
                no_obs=(0, 1, 2, 3),
                cloud=False,
            ),
        ],
    )
    return tmp_path


def _damage(directory):
    """Adds a random-bytes file, a truncated copy, a foreign and a newer file."""
    good = directory / "box1_open_keyframe.h5"
    rng = np.random.default_rng(0)
    (directory / "random.h5").write_bytes(rng.bytes(4096))
    data = good.read_bytes()
    (directory / "truncated.h5").write_bytes(data[: len(data) // 2])
    with h5py.File(directory / "foreign.h5", "w") as f:
        f["x"] = np.arange(3)
    newer = directory / "drawer_open_keyframe.h5"
    shutil.copyfile(good, newer)
    with h5py.File(newer, "a") as f:
        f.attrs["object"] = "drawer"
        f.attrs["schema_version"] = SCHEMA_VERSION + 1
    (directory / "notes.txt").write_text("ignored")
    return ["drawer_open_keyframe.h5", "foreign.h5", "random.h5", "truncated.h5"]


def test_load_dataset_filters_and_order(dataset_dir):
    all_demos = load_dataset(dataset_dir)
    assert [(d.object, d.skill, d.mode, d.demo_index) for d in all_demos] == [
        ("box1", "open", "keyframe", i) for i in range(5)
    ] + [("box1", "close", "keyframe", i) for i in range(3)] + [
        ("box2", "open", "continuous", i) for i in range(2)
    ]
    assert len(load_dataset(dataset_dir, object="box1")) == 8
    assert len(load_dataset(dataset_dir, skill="close")) == 3
    assert len(load_dataset(dataset_dir, mode="continuous")) == 2
    pos = load_dataset(dataset_dir, object="box1", skill="open", label="positive")
    assert [d.demo_index for d in pos] == [0, 1, 2]
    assert_same(pos[1], make_demo(1, T=6, teacher="jerky", no_obs=(1,)))
    assert load_dataset(dataset_dir, object="oct1") == []
    with pytest.raises(FileNotFoundError):
        load_dataset(dataset_dir / "missing")


def test_damaged_files_reported_and_skipped(dataset_dir):
    bad_names = _damage(dataset_dir)
    with pytest.warns(DatasetWarning) as record:
        demos = load_dataset(dataset_dir)
    assert len(demos) == 10  # all the good ones
    messages = [str(w.message) for w in record]
    assert len(messages) == len(bad_names)
    for name, msg in zip(bad_names, sorted(messages), strict=True):
        assert name in msg
    joined = "\n".join(messages)
    assert "no 'schema' attribute" in joined
    assert "newer" in joined

    errors: list[DatasetFileError] = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # with an errors list nothing is warned
        arrays = load_arrays(dataset_dir, errors=errors)
    assert len(arrays) == 10
    assert sorted(e.path.name for e in errors) == bad_names

    with pytest.raises(DatasetFileError, match="drawer_open_keyframe.h5"):
        load_dataset(dataset_dir, strict=True)


def test_broken_demo_group_skips_only_that_demo(dataset_dir):
    path = dataset_dir / "box1_close_keyframe.h5"
    with h5py.File(path, "a") as f:
        del f["demo_00001/features"]
    errors: list[DatasetFileError] = []
    demos = load_dataset(dataset_dir, skill="close", errors=errors)
    assert [d.demo_index for d in demos] == [0, 2]
    (e,) = errors
    assert e.path == path and e.group == "demo_00001"
    assert "demo_00001" in str(e) and path.name in str(e)
    with pytest.raises(DatasetFileError, match="box1_close_keyframe.h5"):
        load_dataset(dataset_dir, strict=True)


def test_duplicate_set_file_is_skipped(dataset_dir):
    shutil.copyfile(dataset_dir / "box1_close_keyframe.h5", dataset_dir / "a_backup.h5")
    errors: list[DatasetFileError] = []
    assert len(load_dataset(dataset_dir, errors=errors)) == 10
    (e,) = errors
    assert e.path.name == "a_backup.h5" and "box1_close_keyframe.h5" in str(e)


# ------------------------------------------------------------------- load_arrays


def test_load_arrays_removes_no_observation_frames(dataset_dir):
    pairs = load_arrays(dataset_dir, object="box2")
    assert [(f.shape, a.shape) for f, a in pairs] == [
        ((30, 128), (30, 7)),
        ((16, 128), (16, 7)),
    ]
    for f, a in pairs:
        assert f.dtype == np.float32
        assert np.all(np.isfinite(f)) and np.all(np.isfinite(a))
    nm = make_demo(
        1,
        T=20,
        object="box2",
        mode="continuous",
        label="near_miss",
        kind="too_short",
        no_obs=(0, 1, 2, 3),
        cloud=False,
    )
    np.testing.assert_array_equal(pairs[1][0], nm.features[4:])
    np.testing.assert_array_equal(pairs[1][1], nm.action[4:])
    (pos,) = load_arrays(dataset_dir, object="box2", label="positive")
    assert pos[0].shape == (30, 128)

    errors: list[DatasetFileError] = []
    assert (
        len(load_arrays(dataset_dir, object="box2", min_frames=17, errors=errors)) == 1
    )
    (e,) = errors
    assert e.group == "demo_00001" and "box2_open_continuous.h5" in str(e)


# ----------------------------------------------------------------------- summary


def test_summary_counts_and_label_agreement(dataset_dir):
    rows = summarize(dataset_dir)
    assert [(r.object, r.skill, r.mode, r.counts) for r in rows] == [
        ("box1", "open", "keyframe", "3+2"),
        ("box1", "close", "keyframe", "2+1"),
        ("box2", "open", "continuous", "1+1"),
    ]
    r0, r1, r2 = rows
    assert r0.n_teachers == 3 and r1.n_teachers == 1
    assert r0.frames_mean == pytest.approx(6.0)
    assert (r0.frames_min, r0.frames_max) == (4, 8)
    assert r0.near_miss_kinds == ["missed_handle", "too_short"]
    assert r0.label_agreement == pytest.approx(4 / 5)
    assert r1.label_agreement == pytest.approx(2 / 3)
    assert r2.label_agreement == 1.0
    assert r2.no_observation_fraction == pytest.approx(4 / 50)
    assert r0.file == "box1_open_keyframe.h5"
    table = format_summary_table(rows)
    assert "3+2" in table and "80%" in table and "missed_handle, too_short" in table
    assert "6.0 (4-8)" in table


def test_summary_cli(dataset_dir, capsys):
    assert main(["dataset", "summary", str(dataset_dir), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["errors"] == []
    assert [s["counts"] for s in doc["sets"]] == ["3+2", "2+1", "1+1"]
    assert doc["sets"][0]["label_agreement"] == pytest.approx(0.8)

    bad_names = _damage(dataset_dir)
    assert main(["dataset", "summary", str(dataset_dir), "--json"]) == 1
    doc = json.loads(capsys.readouterr().out)
    assert len(doc["sets"]) == 3
    assert sorted(os.path.basename(e["file"]) for e in doc["errors"]) == bad_names

    assert main(["dataset", "summary", str(dataset_dir)]) == 1
    out, err = capsys.readouterr()
    assert "box2" in out and "1+1" in out
    assert all(name in err for name in bad_names)


def test_summary_of_empty_dir(tmp_path):
    assert summarize(tmp_path) == []
    assert "no demonstration sets" in format_summary_table([])


def test_a_definition_that_only_adds_sets_extends_the_stored_one():
    import dataclasses as dc

    from lfd_drake.data.spec import ExtendsDefinition, LoadDatasetSpec
    from lfd_drake.resources import dataset_spec_file

    spec = LoadDatasetSpec(dataset_spec_file("standard"))
    objects = {s.object for s in spec.sets}
    assert {"box1", "box2", "oct1", "sqr1", "drawer"} <= objects
    old = dc.replace(spec, sets=[s for s in spec.sets if s.object in ("box1", "box2")])
    assert ExtendsDefinition(old, spec) and not ExtendsDefinition(spec, old)
    changed = dc.replace(old, sets=[dc.replace(old.sets[0], positives=39)])
    assert not ExtendsDefinition(changed, spec)
    assert not ExtendsDefinition(dc.replace(old, seed=1), spec)


def test_one_recording_per_directory_and_readers_warn_while_it_writes(tmp_path, capsys):
    import warnings

    from lfd_drake.cli import main
    from lfd_drake.data.format import RECORDING_LOCK
    from lfd_drake.demos.recorder import RecordSet
    from lfd_drake.fileio import exclusive_lock, lock_held

    lock = tmp_path / RECORDING_LOCK
    assert not lock_held(lock)
    with exclusive_lock(lock, "busy"):  # as a running recording holds it
        assert lock_held(lock)
        with pytest.raises(RuntimeError, match="another recording is writing it"):
            RecordSet(tmp_path, [], progress=False)
        with pytest.warns(UserWarning, match="is writing it now; its sets may be"):
            assert load_dataset(tmp_path) == []
        argv = ["record", "--object", "box1", "--skill", "open", "--mode", "keyframe"]
        assert main([*argv, "--positives", "1", "--out", str(tmp_path)]) == 2
        assert "another recording is writing it" in capsys.readouterr().err
        assert not list(tmp_path.glob("*.h5"))  # nothing recorded
    assert not lock_held(lock)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_dataset(tmp_path) == []
        summary = RecordSet(tmp_path, [], progress=False)
    assert summary == {"recorded": 0, "skipped": 0, "failed": [], "damaged": []}
    assert not lock_held(lock)  # released when the recording ends


def test_figure_6_3_comparison_reads_the_runs_table_6_1_cells(tmp_path, capsys):
    cell = {"mean": 0.915, "std": 0.025, "n_tasks": 4, "n_seeds": 5}
    runs = []
    for i, kind in enumerate(("pcae", "vfh")):
        run = tmp_path / f"m_{kind}"
        run.mkdir()
        ours = {"normal": cell, "optimal": dict(cell, mean=0.5 + 0.1 * i)}
        table = {"ours": {"keyframe": ours}, "pca": {"continuous": ours}}
        summary = {"table_6_1": table} | ({"features": kind} if i else {})
        (run / "summary.json").write_text(json.dumps(summary))
        runs.append(f"{kind}={run}")
    fig = tmp_path / "fig"
    assert main(["experiment", "fig6-3", *runs, "--out", str(fig)]) == 0
    out = capsys.readouterr().out
    # Only the keyframe cells; "pca" has none in this mode.
    assert "features" in out and " 91.5 ±  2.5 /  50.0 ±  2.5 (n=5)" in out
    assert " 91.5 ±  2.5 /  60.0 ±  2.5 (n=5)" in out
    doc = json.loads((fig / "features_comparison.json").read_text())
    assert doc["table"]["vfh"] == {
        "ours": {"normal": cell, "optimal": {**cell, "mean": 0.6}}
    }
    assert (fig / "fig6_3_features.png").stat().st_size > 10_000
    # A run computed with other features than its name says is refused.
    other = ["experiment", "fig6-3", f"gasd={tmp_path / 'm_vfh'}", "--out", str(fig)]
    assert main(other) == 2
    assert "computed with features 'vfh', not 'gasd'" in capsys.readouterr().err
