"""One demonstration set on disk: an HDF5 file read and written demo group by group.

:class:`DemoSet` is one object-skill-mode set file (the layout is in
:mod:`lfd_drake.data.format`); :func:`read_demo` / :func:`write_demo` convert one demo
group to and from a :class:`~lfd_drake.data.format.Demonstration`;
:func:`open_set_file` opens a file read-only and checks its schema.

Atomic writes
-------------
Adding demos rebuilds the file: a new file is written next to the old one (same
directory, a hidden ``.{name}.{pid}.{random}.tmp`` name), the old demos are copied
into it group by group (``H5Ocopy``, which copies the compressed chunks as they are),
the new demos are written, the file is closed and ``fsync``-ed, then
``os.replace`` swaps it in and the directory is ``fsync``-ed. The old file is only
ever opened read-only, so a crash or an exception at any point leaves either the old
file or the complete new one, never a half-written file (HDF5 has no journal: an
in-place append interrupted mid-write can corrupt the whole file, not just the new
group). The price is that each append copies the whole set, O(file size): record in
batches with :meth:`DemoSet.extend` when clouds make files large. Deleting a group
in place would also leak its space; a rebuild compacts. A per-file lock
(``fcntl.flock`` on a hidden ``.{name}.lock`` next to it, left in place) serializes
concurrent writers on one machine so neither loses the other's demos; readers need
no lock.

Checksums
---------
Every array is stored chunked with HDF5's per-chunk Fletcher-32 checksum
(``fletcher32``; features and clouds gzip-compressed as before), the file's metadata
(object headers, group indices) uses the HDF5 1.10 formats, which carry checksums,
and the string attributes are fixed-length, so they live in those checksummed
headers. The one value outside them, the scalar ``scenario_yaml`` string, has its
CRC-32 in the group attribute ``scenario_crc32``. Reading a damaged chunk, header or
string then fails instead of returning other numbers: :func:`read_demo` and
:func:`check_demo` report it as a :class:`~lfd_drake.data.format.DatasetFileError`
naming the file, the demo group and the dataset. Files written before (no
checksums) still load; their damage may go unnoticed.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import operator
import os
import re
import uuid
import zlib
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lfd_drake import __version__
from lfd_drake.data.format import (
    GZIP_LEVEL,
    MODES,
    REQUIRED_ARRAY_FIELDS,
    SCHEMA,
    SCHEMA_VERSION,
    SKILLS,
    DatasetFileError,
    Demonstration,
    check_choice,
    check_name,
    set_filename,
)

__all__ = [
    "CHECKSUMS",
    "SCENARIO_CRC",
    "DemoSet",
    "check_demo",
    "demo_groups",
    "group_name",
    "open_set_file",
    "read_demo",
    "read_demo_meta",
    "write_demo",
]

#: HDF5 format versions of the files written (1.10: checksummed metadata).
LIBVER = ("v110", "latest")
#: Write checksums (tests turn this off to make files like the older ones).
CHECKSUMS = True
#: Group attribute holding the CRC-32 of the utf-8 ``scenario_yaml`` text.
SCENARIO_CRC = "scenario_crc32"

_GROUP_PREFIX = "demo_"
_GROUP_RE = re.compile(r"^demo_(\d+)$")


# ---------------------------------------------------------------------- file access


def _check_root(path: Path, f: h5py.File) -> tuple[str, str, str]:
    """Checks the schema attributes of an open file; returns its set key."""
    try:
        return _root_key(path, f)
    except DatasetFileError:
        raise
    except Exception as e:  # h5py: OSError / KeyError from damaged metadata
        raise DatasetFileError(
            path, f"damaged: cannot read the root attributes ({_why(e)})"
        ) from None


def _why(e: BaseException) -> str:
    """An error as text; h5py's OSError / KeyError (what HDF5 errors become,
    damage included) without the type."""
    if isinstance(e, OSError | KeyError) and len(e.args) == 1:
        return str(e.args[0])
    return f"{type(e).__name__}: {e}"


def _root_key(path: Path, f: h5py.File) -> tuple[str, str, str]:
    schema = f.attrs.get("schema")
    if isinstance(schema, bytes):
        schema = schema.decode("utf-8", "replace")
    if schema != SCHEMA:
        found = "no 'schema' attribute" if schema is None else f"schema {schema!r}"
        raise DatasetFileError(
            path, f"not a demonstration file ({found}, expected {SCHEMA!r})"
        )
    try:
        version = operator.index(f.attrs["schema_version"])
    except (KeyError, TypeError):
        raise DatasetFileError(path, "missing or non-integer schema_version") from None
    if version > SCHEMA_VERSION:
        raise DatasetFileError(
            path,
            f"schema_version {version} is newer than this lfd_drake reads "
            f"({SCHEMA_VERSION}); upgrade lfd_drake",
        )
    if version < 1:
        raise DatasetFileError(path, f"invalid schema_version {version}")
    try:
        key = tuple(_attr_str(f, k) for k in ("object", "skill", "mode"))
        check_name("object", key[0])
        check_choice("skill", key[1], SKILLS)
        check_choice("mode", key[2], MODES)
    except (KeyError, ValueError) as e:
        raise DatasetFileError(path, f"bad set attributes: {e}") from None
    return key  # type: ignore[return-value]


@contextlib.contextmanager
def open_set_file(path: Path) -> Iterator[tuple[h5py.File, tuple[str, str, str]]]:
    """Opens a dataset file read-only and checks its schema."""
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise
    except Exception as e:  # h5py raises OSError for non-HDF5 / truncated files
        raise DatasetFileError(path, f"cannot open as HDF5 ({e})") from None
    with f:
        yield f, _check_root(path, f)


def demo_groups(path: Path, f: h5py.File) -> dict[int, str]:
    """``{demo_index: group name}`` of a file (other names are ignored).

    Raises:
        DatasetFileError: the file's group index is damaged.
    """
    out: dict[int, str] = {}
    try:
        for name in f:
            m = _GROUP_RE.match(name)
            if m:
                out[int(m.group(1))] = name
    except Exception as e:
        raise DatasetFileError(
            path, f"damaged: cannot list the demo groups ({_why(e)})"
        ) from None
    return dict(sorted(out.items()))


def group_name(index: int) -> str:
    """The group of demo ``index``: ``"demo_00012"``."""
    return f"{_GROUP_PREFIX}{index:05d}"


def _attr_str(g: h5py.Group | h5py.File, name: str) -> str:
    v = g.attrs[name]
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def read_demo_meta(g: h5py.Group) -> dict[str, Any]:
    """The demo's attributes as Python values (no arrays read)."""
    a = g.attrs
    return {
        "demo_index": int(a["demo_index"]),
        "label": _attr_str(g, "label"),
        "near_miss_kind": _attr_str(g, "near_miss_kind"),
        "teacher": _attr_str(g, "teacher"),
        "teacher_seed": int(a["teacher_seed"]),
        "final_opening": float(a["final_opening"]),
        "max_opening": float(a["max_opening"]),
        "object_displacement": float(a["object_displacement"]),
        "success": bool(a["success"]),
        "label_agrees": bool(a["label_agrees"]),
        "params": json.loads(_attr_str(g, "params_json")),
    }


def _read_array(g: h5py.Group, name: str) -> Any:
    """All of dataset ``name`` (which verifies its chunks' checksums)."""
    try:
        return g[name][()]
    except Exception as e:
        raise _DatasetError(name, e) from None


class _DatasetError(Exception):
    """A dataset of a group could not be read (becomes a DatasetFileError)."""

    def __init__(self, dataset: str, error: BaseException) -> None:
        why = _why(error)
        if "filter returned failure" in why:  # Fletcher-32 (or gzip) failed
            why = f"fails its checksum or does not decompress ({why})"
        super().__init__(f"dataset {dataset!r}: {why}")


def _read_scenario(g: h5py.Group) -> str:
    """The group's ``scenario_yaml`` text, checked against its CRC if stored."""
    if "scenario_yaml" not in g:
        return ""
    try:
        text = g["scenario_yaml"].asstr()[()]
    except Exception as e:
        raise _DatasetError("scenario_yaml", e) from None
    crc = g.attrs.get(SCENARIO_CRC)
    if crc is not None and zlib.crc32(text.encode("utf-8")) != int(crc):
        raise ValueError(f"dataset 'scenario_yaml': does not match its {SCENARIO_CRC}")
    return text


def read_demo(
    path: Path,
    f: h5py.File,
    key: tuple[str, str, str],
    index: int,
    name: str,
    *,
    clouds: bool,
    label: str | None = None,
) -> Demonstration | None:
    """Reads one demo group; None when it does not have ``label``.

    Raises DatasetFileError naming the file and group (and the dataset, for a
    damaged one) on any problem.
    """
    try:
        g = f[name]
        meta = read_demo_meta(g)
        if meta["demo_index"] != index:
            raise ValueError(
                f"attribute demo_index {meta['demo_index']} does not match the name"
            )
        if label is not None and meta["label"] != label:
            return None
        missing = [d for d in REQUIRED_ARRAY_FIELDS if d not in g]
        if missing:
            raise ValueError(f"missing datasets {missing}")
        arrays = {d: _read_array(g, d) for d in REQUIRED_ARRAY_FIELDS}
        arrays["cloud"] = _read_array(g, "cloud") if clouds and "cloud" in g else None
        arrays["lid_angle_true"] = (
            _read_array(g, "lid_angle_true") if "lid_angle_true" in g else None
        )
        scenario = _read_scenario(g)
        return Demonstration(
            object=key[0],
            skill=key[1],
            mode=key[2],
            scenario_yaml=scenario,
            **meta,
            **arrays,
        )
    except DatasetFileError:
        raise
    except _DatasetError as e:
        raise DatasetFileError(path, f"damaged: {e}", group=name) from None
    except Exception as e:
        raise DatasetFileError(path, _why(e), group=name) from None


def check_demo(path: Path, f: h5py.File, name: str) -> None:
    """Reads every attribute and all of every dataset of group ``name`` (which
    verifies their checksums); cheaper than :func:`read_demo` (no validation).

    Raises DatasetFileError naming the file, the group and the attribute or
    dataset.
    """
    what = "the group"
    try:
        g = f[name]
        what = "its attribute list"
        for attr in list(g.attrs):
            what = f"attribute {attr!r}"
            g.attrs[attr]
        what = "its attributes"
        read_demo_meta(g)
        what = "its dataset list"
        datasets = list(g)
        for d in datasets:
            if d != "scenario_yaml":
                _read_array(g, d)
        _read_scenario(g)
    except _DatasetError as e:
        raise DatasetFileError(path, f"damaged: {e}", group=name) from None
    except Exception as e:
        raise DatasetFileError(path, f"{what}: {_why(e)}", group=name) from None


def _text(value: str) -> np.bytes_:
    """A string attribute, fixed-length utf-8 (kept in the checksummed header)."""
    return np.bytes_(value.encode("utf-8"))


def _array_options(packed: bool) -> dict[str, Any]:
    opts: dict[str, Any] = {}
    if CHECKSUMS:
        opts = {"chunks": True, "fletcher32": True}
    if packed:
        opts |= {"compression": "gzip", "compression_opts": GZIP_LEVEL, "shuffle": True}
    return opts


def write_demo(f: h5py.File, demo: Demonstration) -> None:
    """Writes one demo group into an open (temporary) file."""
    g = f.create_group(group_name(demo.demo_index))
    text = _text if CHECKSUMS else str
    g.attrs["demo_index"] = np.int64(demo.demo_index)
    g.attrs["label"] = text(demo.label)
    g.attrs["near_miss_kind"] = text(demo.near_miss_kind)
    g.attrs["teacher"] = text(demo.teacher)
    g.attrs["teacher_seed"] = np.int64(demo.teacher_seed)
    g.attrs["final_opening"] = np.float64(demo.final_opening)
    g.attrs["max_opening"] = np.float64(demo.max_opening)
    g.attrs["object_displacement"] = np.float64(demo.object_displacement)
    g.attrs["success"] = np.bool_(demo.success)
    g.attrs["label_agrees"] = np.bool_(demo.label_agrees)
    g.attrs["params_json"] = text(json.dumps(demo.params))
    plain, packed = _array_options(False), _array_options(True)
    for name in ("time", "q", "X_WE", "X_WO", "action", "no_observation"):
        g.create_dataset(name, data=getattr(demo, name), **plain)
    g.create_dataset("features", data=demo.features, **packed)
    if demo.cloud is not None:
        g.create_dataset("cloud", data=demo.cloud, **packed)
    if demo.lid_angle_true is not None:
        g.create_dataset("lid_angle_true", data=demo.lid_angle_true, **plain)
    g.create_dataset(
        "scenario_yaml", data=demo.scenario_yaml, dtype=h5py.string_dtype()
    )
    if CHECKSUMS:
        g.attrs[SCENARIO_CRC] = np.int64(zlib.crc32(demo.scenario_yaml.encode()))


def _fsync_path(path: Path, *, directory: bool = False) -> None:
    fd = os.open(
        path, os.O_RDONLY | (getattr(os, "O_DIRECTORY", 0) if directory else 0)
    )
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def _write_lock(path: Path) -> Iterator[None]:
    """Exclusive lock for writers of ``path`` (a hidden sidecar file, kept)."""
    lock = path.with_name(f".{path.name}.lock")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _feature_dim(f: h5py.File, names: list[str]) -> int | None:
    """The feature columns of the first of the groups ``names`` whose header
    reads (None: none does)."""
    for name in names:
        try:
            return int(f[name]["features"].shape[1])
        except Exception:  # a damaged group: copied as it is, reported on reading
            continue
    return None


# -------------------------------------------------------------------------- DemoSet


class DemoSet:
    """One object-skill-mode set: one HDF5 file, written copy-on-write.

    The file need not exist yet; it is created by the first :meth:`append` /
    :meth:`extend`, which takes the set's object/skill/mode from the demos (or from
    the ``object``/``skill``/``mode`` given to :meth:`open`). Nothing is cached:
    every call reads the file as it is on disk.

    Resuming a recording::

        ds = DemoSet.in_dir("data/demos", "box1", "open", "keyframe")
        done = set(ds.existing_indices())
        for i in range(80):
            if i not in done:
                ds.append(record(i))
    """

    def __init__(self, path: Path, key: tuple[str, str, str] | None = None) -> None:
        self.path = Path(path)
        self._key = key

    @classmethod
    def open(
        cls,
        path: str | os.PathLike[str],
        *,
        object: str | None = None,
        skill: str | None = None,
        mode: str | None = None,
    ) -> DemoSet:
        """Opens the set stored at ``path`` (an existing file is checked now).

        Raises:
            DatasetFileError: ``path`` exists but is not a readable demonstration
                file of this schema (it will never be overwritten), or it holds a
                different set than ``object``/``skill``/``mode``.
        """
        path = Path(path)
        given = (object, skill, mode)
        key: tuple[str, str, str] | None = None
        if all(v is not None for v in given):
            set_filename(*given)  # validates
            key = given  # type: ignore[assignment]
        elif any(v is not None for v in given):
            raise ValueError("give all of object, skill and mode, or none")
        if path.exists():
            with open_set_file(path) as (_, found):
                if key is not None and found != key:
                    raise DatasetFileError(path, f"holds set {found}, not {key}")
                key = found
        return cls(path, key)

    @classmethod
    def in_dir(
        cls, directory: str | os.PathLike[str], object: str, skill: str, mode: str
    ) -> DemoSet:
        """The set at its canonical path ``directory/{object}_{skill}_{mode}.h5``."""
        return cls.open(
            Path(directory) / set_filename(object, skill, mode),
            object=object,
            skill=skill,
            mode=mode,
        )

    @property
    def key(self) -> tuple[str, str, str] | None:
        """``(object, skill, mode)``, or None for a new file with no demos yet."""
        if self.path.exists():
            with open_set_file(self.path) as (_, key):
                self._key = key
        return self._key

    def existing_indices(self) -> list[int]:
        """Sorted demo indices in the file (``[]`` if it does not exist yet)."""
        if not self.path.exists():
            return []
        with open_set_file(self.path) as (f, _):
            return list(demo_groups(self.path, f))

    def check(self) -> tuple[list[int], dict[int, DatasetFileError]]:
        """Reads every demo whole (:func:`check_demo`, which verifies the
        checksums): the sorted indices of the sound demos, and
        ``{demo_index: error}`` of the damaged ones (``([], {})`` if the file does
        not exist yet).

        Raises:
            DatasetFileError: the file as a whole is unreadable.
        """
        if not self.path.exists():
            return [], {}
        good: list[int] = []
        damaged: dict[int, DatasetFileError] = {}
        with open_set_file(self.path) as (f, _):
            for i, name in demo_groups(self.path, f).items():
                try:
                    check_demo(self.path, f, name)
                except DatasetFileError as e:
                    damaged[i] = e
                else:
                    good.append(i)
        return good, damaged

    def __len__(self) -> int:
        return len(self.existing_indices())

    def __contains__(self, demo_index: object) -> bool:
        return demo_index in self.existing_indices()

    def __repr__(self) -> str:
        return f"DemoSet({str(self.path)!r})"

    def append(self, demo: Demonstration, *, overwrite: bool = False) -> None:
        """Adds one demo (copies the whole file; prefer :meth:`extend` in bulk)."""
        self.extend([demo], overwrite=overwrite)

    def extend(
        self,
        demos: Iterable[Demonstration],
        *,
        overwrite: bool = False,
        replace: Iterable[int] = (),
    ) -> None:
        """Adds demos in one atomic rewrite of the file.

        Everything is checked before the file is touched: each demo is
        re-validated, all must belong to this set and have distinct
        ``demo_index``es, and the feature dimension must match the file's.

        Args:
            demos: the demonstrations to add.
            overwrite: replace demos whose ``demo_index`` is already in the file
                (otherwise that raises FileExistsError and nothing changes).
            replace: indices that may be replaced without ``overwrite`` (the
                damaged demos :meth:`check` found, when they are re-recorded).

        Raises:
            ValueError: an invalid demo or one of another set.
            FileExistsError: an index already stored, without ``overwrite``.
            DatasetFileError: the existing file is unreadable (it is left alone).
        """
        demos = list(demos)
        if not demos:
            return
        seen: set[int] = set()
        for d in demos:
            if not isinstance(d, Demonstration):
                raise TypeError(f"expected Demonstration, got {type(d).__name__}")
            d.validate()
            if d.demo_index in seen:
                raise ValueError(f"demo_index {d.demo_index} given twice")
            seen.add(d.demo_index)
        keys = {d.set_key for d in demos}
        if len(keys) > 1:
            raise ValueError(f"demos of several sets in one extend: {sorted(keys)}")
        (key,) = keys
        dims = {d.features.shape[1] for d in demos}
        if len(dims) > 1:
            raise ValueError(f"demos with different feature dimensions {sorted(dims)}")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with _write_lock(self.path):
            self._rewrite(
                demos, key, dims.pop(), overwrite=overwrite, replace=set(replace)
            )

    def _rewrite(
        self,
        demos: list[Demonstration],
        key: tuple[str, str, str],
        feature_dim: int,
        *,
        overwrite: bool,
        replace: set[int],
    ) -> None:
        path = self.path
        if self._key is not None and key != self._key:
            raise ValueError(f"{path}: holds set {self._key}, not {key}")
        new = {d.demo_index for d in demos}
        keep: list[str] = []
        src: h5py.File | None = None
        stack = contextlib.ExitStack()
        with stack:
            if path.exists():
                src, found = stack.enter_context(open_set_file(path))
                if found != key:
                    raise ValueError(f"{path}: holds set {found}, not {key}")
                old = demo_groups(path, src)
                clash = sorted((new & set(old)) - replace)
                if clash and not overwrite:
                    raise FileExistsError(
                        f"{path}: demo_index {clash} already stored; "
                        "pass overwrite=True to replace"
                    )
                keep = [name for i, name in old.items() if i not in new]
                old_dim = _feature_dim(src, keep)
                if old_dim is not None and old_dim != feature_dim:
                    raise ValueError(
                        f"{path}: features have {feature_dim} columns, "
                        f"the file's have {old_dim}"
                    )
            tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
            try:
                libver = LIBVER if CHECKSUMS else None
                text = _text if CHECKSUMS else str
                with h5py.File(tmp, "w-", libver=libver) as dst:
                    dst.attrs["schema"] = text(SCHEMA)
                    dst.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
                    for attr, value in zip(
                        ("object", "skill", "mode"), key, strict=True
                    ):
                        dst.attrs[attr] = text(value)
                    dst.attrs["lfd_drake_version"] = text(__version__)
                    for name in keep:
                        assert src is not None
                        try:
                            src.copy(src[name], dst, name=name)
                        except Exception as e:
                            raise DatasetFileError(
                                path, f"damaged: cannot copy it ({_why(e)})", name
                            ) from None
                    for d in sorted(demos, key=lambda d: d.demo_index):
                        write_demo(dst, d)
                _fsync_path(tmp)
                os.replace(tmp, path)
            except BaseException:
                with contextlib.suppress(OSError):
                    tmp.unlink()
                raise
        _fsync_path(path.parent, directory=True)
        self._key = key

    def load(
        self, indices: Iterable[int] | None = None, *, clouds: bool = True
    ) -> list[Demonstration]:
        """Reads demos (all, or ``indices``), sorted by demo_index.

        Raises:
            KeyError: a requested index is not in the file.
            DatasetFileError: the file or a requested demo is unreadable.
        """
        if not self.path.exists():
            if indices is not None and list(indices):
                raise KeyError(f"{self.path}: does not exist")
            return []
        with open_set_file(self.path) as (f, key):
            groups = demo_groups(self.path, f)
            if indices is None:
                wanted = list(groups)
            else:
                wanted = sorted(set(indices))
                missing = [i for i in wanted if i not in groups]
                if missing:
                    raise KeyError(f"{self.path}: no demo_index {missing}")
            out = []
            for i in wanted:
                d = read_demo(self.path, f, key, i, groups[i], clouds=clouds)
                assert d is not None
                out.append(d)
            return out
