"""The demonstration dataset on disk: one HDF5 file per object-skill-mode set.

A :class:`Demonstration` is one recorded demo: metadata (who, what, intended label,
what physics made of it) plus per-frame arrays. The recorder builds them and adds
them to a :class:`DemoSet` (one file); learning code reads a whole directory with
:func:`load_dataset` / :func:`load_arrays`; ``lfd-drake dataset summary DIR`` prints
a table like the thesis's Table 5.1 (:func:`summarize`).

Downstream contract
-------------------
* Frames flagged ``no_observation`` (the segmentation found no object, so there is no
  perceived pose and no PCAE feature) are **removed before learning**:
  :meth:`Demonstration.features_valid`, :meth:`Demonstration.actions_valid` and
  :func:`load_arrays` drop them. At those frames ``X_WO``, ``action``, ``features``
  and ``cloud`` are undefined (NaN is allowed there and nothing is validated).
* ``lid_angle_true`` is simulator ground truth, stored **for evaluation only**
  (plots, checking the learned goal model). Learning code must not read it;
  :func:`load_arrays` never returns it.

File layout (``schema = "lfd_drake.demos"``, ``schema_version = 1``)
------------------------------------------------------------------
``DIR/{object}_{skill}_{mode}.h5`` (:func:`set_filename`), e.g.
``DIR/box1_open_keyframe.h5``::

    /                      attrs: schema, schema_version, object, skill, mode,
                                  lfd_drake_version (of the last writer)
    /demo_00012/           one group per demo, named by demo_index (5 digits)
        attrs:   demo_index, label, near_miss_kind, teacher, teacher_seed,
                 final_opening, max_opening, object_displacement, success,
                 label_agrees, params_json (the ``params`` dict as JSON text)
        time            (T,)      float64  s
        q               (T, 9)    float64  joint positions (7 arm + 2 fingers)
        X_WE            (T, 4, 4) float64  end-effector pose in world
        X_WO            (T, 4, 4) float64  perceived object pose in world
        action          (T, 7)    float64  X_OE: xyz + unit quaternion wxyz
        features        (T, F)    float32  PCAE features (F = 128), gzip + shuffle
        no_observation  (T,)      bool
        cloud           (T, N, 3) float32  optional, gzip + shuffle
        lid_angle_true  (T,)      float64  optional, evaluation only
        scenario_yaml   ()        utf-8 string (a dataset: attributes are limited
                                  to 64 KiB, a scenario can be longer)

The root attributes, not the file name, say which set a file holds. Every file in
``DIR`` matching ``*.h5`` (not starting with ``.``) is part of the dataset; the
directory is not searched recursively.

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

Errors
------
A file that cannot be read (random bytes, truncated, an HDF5 file without the schema
attribute, a newer ``schema_version``, a broken demo group) is a
:class:`DatasetFileError` naming the file (and the demo group). The directory
loaders skip it and go on: each error is appended to the ``errors`` list when the
caller passes one, otherwise it is issued as a :class:`DatasetWarning` via
:func:`warnings.warn`; ``strict=True`` raises the first one instead. A broken demo
group skips only that demo; an unreadable file skips the file.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses as dc
import fcntl
import json
import math
import operator
import os
import re
import sys
import uuid
import warnings
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lfd_drake import __version__
from lfd_drake.fileio import lock_held

__all__ = [
    "LABELS",
    "MODES",
    "SCHEMA",
    "SCHEMA_VERSION",
    "SKILLS",
    "DatasetFileError",
    "DatasetWarning",
    "DemoSet",
    "Demonstration",
    "SetSummary",
    "add_dataset_parser",
    "format_summary_table",
    "load_arrays",
    "load_dataset",
    "set_filename",
    "summarize",
    "summary_main",
]

#: Value of the root ``schema`` attribute of every demonstration file.
SCHEMA = "lfd_drake.demos"
#: Lock file a recording (``lfd-drake record``, ``dataset build``) holds in the
#: dataset directory while it writes (see :func:`lfd_drake.fileio.exclusive_lock`).
RECORDING_LOCK = ".recording.lock"
#: Layout version written into (and the newest one read from) every file.
SCHEMA_VERSION = 1

#: Allowed ``skill`` values (Table 5.1; the recorder produces open/close).
SKILLS = ("open", "close", "pour")
#: Allowed ``mode`` values, in the order of Table 5.1.
MODES = ("keyframe", "continuous")
#: Allowed ``label`` values (the intent of the teacher).
LABELS = ("positive", "near_miss")

#: Joint positions per frame: 7 arm joints + 2 fingers.
N_Q = 9
#: Feature dimension of the thesis's PCAE (not enforced; constant within a file).
FEATURE_DIM = 128
#: Tolerance on ``|‖quaternion‖ - 1|`` of the actions.
QUATERNION_TOL = 1e-6
#: Tolerance on ``R^T R = I`` and the bottom row of the 4x4 poses.
ROTATION_TOL = 1e-5
#: gzip level for features and clouds.
GZIP_LEVEL = 4

_GROUP_PREFIX = "demo_"
_GROUP_RE = re.compile(r"^demo_(\d+)$")
_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")
_META_ATTRS = (
    "demo_index",
    "label",
    "near_miss_kind",
    "teacher",
    "teacher_seed",
    "final_opening",
    "max_opening",
    "object_displacement",
    "success",
    "label_agrees",
    "params_json",
)
_REQUIRED_DATASETS = (
    "time",
    "q",
    "X_WE",
    "X_WO",
    "action",
    "features",
    "no_observation",
)


# --------------------------------------------------------------------------- errors


class DatasetFileError(ValueError):
    """A dataset file (or one demo group in it) that cannot be used.

    Attributes:
        path: the file.
        group: the demo group (``"demo_00012"``), or None for the whole file.
        reason: what is wrong, without the file name.
    """

    def __init__(
        self, path: str | os.PathLike[str], reason: str, group: str | None = None
    ):
        self.path = Path(path)
        self.group = group
        self.reason = reason
        where = f"{self.path}" + (f" [{group}]" if group else "")
        super().__init__(f"{where}: {reason}")

    def to_dict(self) -> dict[str, Any]:
        """``{"file", "demo", "error"}`` for JSON output."""
        return {"file": str(self.path), "demo": self.group, "error": self.reason}


class DatasetWarning(UserWarning):
    """Issued for a skipped file or demo when no ``errors`` list is passed."""


def _report(
    err: DatasetFileError, *, strict: bool, errors: list[DatasetFileError] | None
) -> None:
    if strict:
        raise err
    if errors is not None:
        errors.append(err)
    else:
        warnings.warn(str(err), DatasetWarning, stacklevel=3)


# --------------------------------------------------------------------- demonstration


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


def _normalize_params(params: Any) -> dict[str, Any]:
    if not isinstance(params, dict):
        raise ValueError(f"params must be a dict, got {type(params).__name__}")
    try:
        text = json.dumps(params, default=_json_default, allow_nan=True)
    except (TypeError, ValueError) as e:
        raise ValueError(f"params is not JSON serializable: {e}") from e
    return json.loads(text)


def _check_name(field: str, value: Any) -> str:
    if not isinstance(value, str) or not _NAME_RE.match(value):
        raise ValueError(
            f"{field} must be a non-empty name of letters, digits, '_' or '-', "
            f"got {value!r}"
        )
    return value


def _check_choice(field: str, value: Any, allowed: Sequence[str]) -> str:
    if value not in allowed:
        raise ValueError(f"{field} must be one of {list(allowed)}, got {value!r}")
    return str(value)


def _check_poses(field: str, X: np.ndarray, rows: np.ndarray) -> None:
    """Checks that ``X[rows]`` are finite rigid transforms."""
    Xs = X[rows]
    if not np.all(np.isfinite(Xs)):
        raise ValueError(f"{field} has non-finite values at observed frames")
    if Xs.shape[0] == 0:
        return
    bottom = np.abs(Xs[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max()
    if bottom > ROTATION_TOL:
        raise ValueError(f"{field}: bottom row is not [0, 0, 0, 1] (error {bottom:g})")
    R = Xs[:, :3, :3]
    ortho = np.abs(np.einsum("tji,tjk->tik", R, R) - np.eye(3)).max()
    if ortho > ROTATION_TOL or np.any(np.linalg.det(R) < 0):
        raise ValueError(f"{field}: rotation part is not a rotation (error {ortho:g})")


@dc.dataclass(kw_only=True, eq=False)
class Demonstration:
    """One recorded demonstration: metadata and per-frame arrays (T frames).

    Construction validates everything (:meth:`validate`) and converts the arrays to
    their stored dtypes; ``params`` is normalized through JSON (numpy values become
    lists / numbers), so a loaded demo equals the one written. Arrays are not
    copied when they already have the right dtype.

    Identity and intent:
        object: object name (``"box1"``); skill: one of :data:`SKILLS`;
        mode: one of :data:`MODES`; label: one of :data:`LABELS` (the teacher's
        intent); near_miss_kind: how a near-miss fails (non-empty for near-misses,
        ``""`` for positives); teacher: teacher style name; teacher_seed: its seed;
        demo_index: index within the set (unique per file, ``>= 0``).

    Outcome (from physics, computed by the recorder):
        final_opening, max_opening: opening of the object at the end / at most;
        object_displacement: how far the object was pushed; success: whether the
        skill's goal was reached; label_agrees: whether that outcome matches
        ``label`` (a "positive" that failed, or a "near_miss" that succeeded,
        disagrees).

    Provenance:
        scenario_yaml: the scenario YAML text that produced it; params: free-form
        JSON-serializable teacher / plan parameters.

    Per frame:
        time (T,) s, non-decreasing; q (T, 9) joint positions; X_WE (T, 4, 4)
        end-effector pose; X_WO (T, 4, 4) *perceived* object pose; action (T, 7)
        X_OE as xyz + unit quaternion wxyz; features (T, F) float32 PCAE features;
        no_observation (T,) bool, frames without a perceived object (their
        X_WO / action / features / cloud are undefined and dropped before learning).

    Optional:
        cloud (T, N, 3) float32 segmented object clouds; lid_angle_true (T,)
        ground-truth opening, **for evaluation only: learning code must not read
        it**.
    """

    object: str
    skill: str
    mode: str
    label: str
    near_miss_kind: str = ""
    teacher: str
    teacher_seed: int
    demo_index: int
    final_opening: float
    max_opening: float
    object_displacement: float
    success: bool
    label_agrees: bool
    scenario_yaml: str = ""
    params: dict[str, Any] = dc.field(default_factory=dict)
    time: np.ndarray
    q: np.ndarray
    X_WE: np.ndarray
    X_WO: np.ndarray
    action: np.ndarray
    features: np.ndarray
    no_observation: np.ndarray
    cloud: np.ndarray | None = None
    lid_angle_true: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.validate()

    # ------------------------------------------------------------------ validation
    def validate(self) -> None:
        """Checks and normalizes all fields; raises ValueError naming the problem."""
        try:
            self._validate()
        except ValueError as e:
            raise ValueError(f"invalid demonstration {self._label()}: {e}") from None

    def _label(self) -> str:
        return (
            f"{self.object!r}/{self.skill!r}/{self.mode!r} "
            f"demo_index={self.demo_index!r}"
        )

    def _validate(self) -> None:
        _check_name("object", self.object)
        _check_choice("skill", self.skill, SKILLS)
        _check_choice("mode", self.mode, MODES)
        _check_choice("label", self.label, LABELS)
        if not isinstance(self.near_miss_kind, str):
            raise ValueError("near_miss_kind must be a str")
        if self.label == "positive" and self.near_miss_kind:
            raise ValueError(
                f"a positive has near_miss_kind {self.near_miss_kind!r} (must be '')"
            )
        if self.label == "near_miss" and not self.near_miss_kind:
            raise ValueError("a near_miss needs a non-empty near_miss_kind")
        if not isinstance(self.teacher, str) or not self.teacher:
            raise ValueError(f"teacher must be a non-empty str, got {self.teacher!r}")
        for name in ("teacher_seed", "demo_index"):
            value = getattr(self, name)
            if isinstance(value, bool | np.bool_):
                raise ValueError(f"{name} must be an int, got {value!r}")
            try:
                setattr(self, name, operator.index(value))
            except TypeError:
                raise ValueError(f"{name} must be an int, got {value!r}") from None
        if self.demo_index < 0:
            raise ValueError(f"demo_index must be >= 0, got {self.demo_index}")
        for name in ("final_opening", "max_opening", "object_displacement"):
            value = float(getattr(self, name))
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
            setattr(self, name, value)
        for name in ("success", "label_agrees"):
            value = getattr(self, name)
            if not isinstance(value, bool | np.bool_):
                raise ValueError(f"{name} must be a bool, got {value!r}")
            setattr(self, name, bool(value))
        if not isinstance(self.scenario_yaml, str):
            raise ValueError("scenario_yaml must be a str")
        self.params = _normalize_params(self.params)

        self.time = np.asarray(self.time, dtype=np.float64)
        if self.time.ndim != 1 or self.time.shape[0] < 1:
            raise ValueError(
                f"time must have shape (T,), T >= 1, got {self.time.shape}"
            )
        T = self.time.shape[0]
        if not np.all(np.isfinite(self.time)) or np.any(np.diff(self.time) < 0):
            raise ValueError("time must be finite and non-decreasing")

        def arr(name: str, dtype: type, shape: tuple[int | None, ...]) -> np.ndarray:
            a = np.asarray(getattr(self, name), dtype=dtype)
            ok = a.ndim == len(shape) and all(
                s is None or a.shape[i] == s for i, s in enumerate(shape)
            )
            if not ok:
                want = (
                    "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
                )
                raise ValueError(f"{name} must have shape {want}, got {a.shape}")
            setattr(self, name, a)
            return a

        q = arr("q", np.float64, (T, N_Q))
        X_WE = arr("X_WE", np.float64, (T, 4, 4))
        X_WO = arr("X_WO", np.float64, (T, 4, 4))
        action = arr("action", np.float64, (T, 7))
        features = arr("features", np.float32, (T, None))
        if features.shape[1] < 1:
            raise ValueError("features must have at least one column")
        nobs = np.asarray(self.no_observation)
        if nobs.dtype != np.bool_:
            if not np.all(np.isin(nobs, (0, 1))):
                raise ValueError("no_observation must be boolean")
            nobs = nobs.astype(bool)
        self.no_observation = nobs
        arr("no_observation", np.bool_, (T,))
        valid = ~self.no_observation

        if not np.all(np.isfinite(q)):
            raise ValueError("q has non-finite values")
        all_rows = np.ones(T, dtype=bool)
        _check_poses("X_WE", X_WE, all_rows)
        _check_poses("X_WO", X_WO, valid)
        a = action[valid]
        if not np.all(np.isfinite(a)):
            raise ValueError("action has non-finite values at observed frames")
        if a.shape[0]:
            err = np.abs(np.linalg.norm(a[:, 3:7], axis=1) - 1.0).max()
            if err > QUATERNION_TOL:
                raise ValueError(
                    f"action quaternions (wxyz) must be unit to {QUATERNION_TOL:g}, "
                    f"error {err:g}"
                )
        if not np.all(np.isfinite(features[valid])):
            raise ValueError("features have non-finite values at observed frames")
        if self.cloud is not None:
            arr("cloud", np.float32, (T, None, 3))
        if self.lid_angle_true is not None:
            arr("lid_angle_true", np.float64, (T,))

    # ------------------------------------------------------------------- derived
    @property
    def n_frames(self) -> int:
        """T, all frames."""
        return int(self.time.shape[0])

    @property
    def valid_mask(self) -> np.ndarray:
        """(T,) bool, True at frames with an observation (kept for learning)."""
        return ~self.no_observation

    @property
    def n_valid(self) -> int:
        """Frames kept for learning."""
        return int(np.count_nonzero(self.valid_mask))

    @property
    def set_key(self) -> tuple[str, str, str]:
        """``(object, skill, mode)``: which file the demo belongs in."""
        return (self.object, self.skill, self.mode)

    def features_valid(self) -> np.ndarray:
        """(T_valid, F) float32 features with the no-observation frames removed."""
        return self.features[self.valid_mask]

    def actions_valid(self) -> np.ndarray:
        """(T_valid, 7) actions (X_OE, xyz + wxyz) without no-observation frames."""
        return self.action[self.valid_mask]

    def metadata(self) -> dict[str, Any]:
        """All non-array fields as a dict (JSON-serializable)."""
        return {
            f.name: getattr(self, f.name)
            for f in dc.fields(self)
            if f.name not in _ARRAY_FIELDS
        }


_ARRAY_FIELDS = frozenset(
    (
        "time",
        "q",
        "X_WE",
        "X_WO",
        "action",
        "features",
        "no_observation",
        "cloud",
        "lid_angle_true",
    )
)


# ---------------------------------------------------------------------- file access


def set_filename(object: str, skill: str, mode: str) -> str:
    """The canonical file name of a set: ``"{object}_{skill}_{mode}.h5"``."""
    _check_name("object", object)
    _check_choice("skill", skill, SKILLS)
    _check_choice("mode", mode, MODES)
    return f"{object}_{skill}_{mode}.h5"


def _check_root(path: Path, f: h5py.File) -> tuple[str, str, str]:
    """Checks the schema attributes of an open file; returns its set key."""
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
        _check_name("object", key[0])
        _check_choice("skill", key[1], SKILLS)
        _check_choice("mode", key[2], MODES)
    except (KeyError, ValueError) as e:
        raise DatasetFileError(path, f"bad set attributes: {e}") from None
    return key  # type: ignore[return-value]


@contextlib.contextmanager
def _open_checked(path: Path) -> Iterator[tuple[h5py.File, tuple[str, str, str]]]:
    """Opens a dataset file read-only and checks its schema."""
    try:
        f = h5py.File(path, "r")
    except FileNotFoundError:
        raise
    except Exception as e:  # h5py raises OSError for non-HDF5 / truncated files
        raise DatasetFileError(path, f"cannot open as HDF5 ({e})") from None
    with f:
        yield f, _check_root(path, f)


def _demo_groups(path: Path, f: h5py.File) -> dict[int, str]:
    """``{demo_index: group name}`` of a file (other names are ignored)."""
    out: dict[int, str] = {}
    for name in f:
        m = _GROUP_RE.match(name)
        if m:
            out[int(m.group(1))] = name
    return dict(sorted(out.items()))


def _group_name(index: int) -> str:
    return f"{_GROUP_PREFIX}{index:05d}"


def _attr_str(g: h5py.Group | h5py.File, name: str) -> str:
    v = g.attrs[name]
    return v.decode("utf-8") if isinstance(v, bytes) else str(v)


def _read_meta(g: h5py.Group) -> dict[str, Any]:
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


def _read_demo(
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

    Raises DatasetFileError naming the file and group on any problem.
    """
    try:
        g = f[name]
        meta = _read_meta(g)
        if meta["demo_index"] != index:
            raise ValueError(
                f"attribute demo_index {meta['demo_index']} does not match the name"
            )
        if label is not None and meta["label"] != label:
            return None
        missing = [d for d in _REQUIRED_DATASETS if d not in g]
        if missing:
            raise ValueError(f"missing datasets {missing}")
        arrays = {d: g[d][()] for d in _REQUIRED_DATASETS}
        arrays["cloud"] = g["cloud"][()] if clouds and "cloud" in g else None
        arrays["lid_angle_true"] = (
            g["lid_angle_true"][()] if "lid_angle_true" in g else None
        )
        scenario = g["scenario_yaml"].asstr()[()] if "scenario_yaml" in g else ""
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
    except Exception as e:
        raise DatasetFileError(path, f"{type(e).__name__}: {e}", group=name) from None


def _write_demo(f: h5py.File, demo: Demonstration) -> None:
    """Writes one demo group into an open (temporary) file."""
    g = f.create_group(_group_name(demo.demo_index))
    g.attrs["demo_index"] = np.int64(demo.demo_index)
    g.attrs["label"] = demo.label
    g.attrs["near_miss_kind"] = demo.near_miss_kind
    g.attrs["teacher"] = demo.teacher
    g.attrs["teacher_seed"] = np.int64(demo.teacher_seed)
    g.attrs["final_opening"] = np.float64(demo.final_opening)
    g.attrs["max_opening"] = np.float64(demo.max_opening)
    g.attrs["object_displacement"] = np.float64(demo.object_displacement)
    g.attrs["success"] = np.bool_(demo.success)
    g.attrs["label_agrees"] = np.bool_(demo.label_agrees)
    g.attrs["params_json"] = json.dumps(demo.params)
    for name in ("time", "q", "X_WE", "X_WO", "action", "no_observation"):
        g.create_dataset(name, data=getattr(demo, name))
    packed = {"compression": "gzip", "compression_opts": GZIP_LEVEL, "shuffle": True}
    g.create_dataset("features", data=demo.features, **packed)
    if demo.cloud is not None:
        g.create_dataset("cloud", data=demo.cloud, **packed)
    if demo.lid_angle_true is not None:
        g.create_dataset("lid_angle_true", data=demo.lid_angle_true)
    g.create_dataset(
        "scenario_yaml", data=demo.scenario_yaml, dtype=h5py.string_dtype()
    )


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
            with _open_checked(path) as (_, found):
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
            with _open_checked(self.path) as (_, key):
                self._key = key
        return self._key

    def existing_indices(self) -> list[int]:
        """Sorted demo indices in the file (``[]`` if it does not exist yet)."""
        if not self.path.exists():
            return []
        with _open_checked(self.path) as (f, _):
            return list(_demo_groups(self.path, f))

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
        self, demos: Iterable[Demonstration], *, overwrite: bool = False
    ) -> None:
        """Adds demos in one atomic rewrite of the file.

        Everything is checked before the file is touched: each demo is
        re-validated, all must belong to this set and have distinct
        ``demo_index``es, and the feature dimension must match the file's.

        Args:
            demos: the demonstrations to add.
            overwrite: replace demos whose ``demo_index`` is already in the file
                (otherwise that raises FileExistsError and nothing changes).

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
            self._rewrite(demos, key, dims.pop(), overwrite=overwrite)

    def _rewrite(
        self,
        demos: list[Demonstration],
        key: tuple[str, str, str],
        feature_dim: int,
        *,
        overwrite: bool,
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
                src, found = stack.enter_context(_open_checked(path))
                if found != key:
                    raise ValueError(f"{path}: holds set {found}, not {key}")
                old = _demo_groups(path, src)
                clash = sorted(new & set(old))
                if clash and not overwrite:
                    raise FileExistsError(
                        f"{path}: demo_index {clash} already stored; "
                        "pass overwrite=True to replace"
                    )
                keep = [name for i, name in old.items() if i not in new]
                if keep:
                    old_dim = src[keep[0]]["features"].shape[1]
                    if old_dim != feature_dim:
                        raise ValueError(
                            f"{path}: features have {feature_dim} columns, "
                            f"the file's have {old_dim}"
                        )
            tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex}.tmp")
            try:
                with h5py.File(tmp, "w-") as dst:
                    dst.attrs["schema"] = SCHEMA
                    dst.attrs["schema_version"] = np.int64(SCHEMA_VERSION)
                    dst.attrs["object"], dst.attrs["skill"], dst.attrs["mode"] = key
                    dst.attrs["lfd_drake_version"] = __version__
                    for name in keep:
                        assert src is not None
                        src.copy(src[name], dst, name=name)
                    for d in sorted(demos, key=lambda d: d.demo_index):
                        _write_demo(dst, d)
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
        with _open_checked(self.path) as (f, key):
            groups = _demo_groups(self.path, f)
            if indices is None:
                wanted = list(groups)
            else:
                wanted = sorted(set(indices))
                missing = [i for i in wanted if i not in groups]
                if missing:
                    raise KeyError(f"{self.path}: no demo_index {missing}")
            out = []
            for i in wanted:
                d = _read_demo(self.path, f, key, i, groups[i], clouds=clouds)
                assert d is not None
                out.append(d)
            return out


# ------------------------------------------------------------------ directory loading


def _dataset_files(directory: Path) -> list[Path]:
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: no such dataset directory")
    return sorted(
        p for p in directory.glob("*.h5") if not p.name.startswith(".") and p.is_file()
    )


def _mode_order(key: tuple[str, str, str]) -> tuple[int, str, int]:
    obj, skill, mode = key
    return (MODES.index(mode), obj, SKILLS.index(skill))


def _iter_sets(
    directory: Path,
    *,
    strict: bool,
    errors: list[DatasetFileError] | None,
) -> Iterator[tuple[Path, h5py.File, tuple[str, str, str]]]:
    """Yields each readable set file open (in Table 5.1 order), reporting the rest.

    A second file holding an already seen set is reported and skipped (its demos
    would otherwise be counted twice); the canonically named file wins.
    """
    opened: list[tuple[Path, tuple[str, str, str]]] = []
    for path in _dataset_files(directory):
        try:
            with _open_checked(path) as (_, key):
                opened.append((path, key))
        except DatasetFileError as e:
            _report(e, strict=strict, errors=errors)
    opened.sort(key=lambda pk: (pk[0].name != set_filename(*pk[1]), pk[0].name))
    chosen: dict[tuple[str, str, str], Path] = {}
    for path, key in opened:
        if key in chosen:
            _report(
                DatasetFileError(
                    path, f"set {key} is also stored in {chosen[key].name}; skipped"
                ),
                strict=strict,
                errors=errors,
            )
            continue
        chosen[key] = path
    for key in sorted(chosen, key=_mode_order):
        path = chosen[key]
        try:
            with _open_checked(path) as (f, key2):
                yield path, f, key2
        except DatasetFileError as e:  # changed since the first pass
            _report(e, strict=strict, errors=errors)


def _load(
    directory: Path,
    filters: tuple[str | None, str | None, str | None],
    label: str | None,
    *,
    strict: bool,
    clouds: bool,
    errors: list[DatasetFileError] | None,
) -> Iterator[tuple[Path, Demonstration]]:
    if label is not None:
        _check_choice("label", label, LABELS)
    if lock_held(directory / RECORDING_LOCK):
        warnings.warn(
            f"{directory}: a recording (lfd-drake record / dataset build) is writing "
            "it now; its sets may be incomplete",
            stacklevel=3,
        )
    for path, f, key in _iter_sets(directory, strict=strict, errors=errors):
        if any(
            want is not None and want != have
            for want, have in zip(filters, key, strict=True)
        ):
            continue
        for i, name in _demo_groups(path, f).items():
            try:
                d = _read_demo(path, f, key, i, name, clouds=clouds, label=label)
            except DatasetFileError as e:
                _report(e, strict=strict, errors=errors)
                continue
            if d is not None:
                yield path, d


def load_dataset(
    directory: str | os.PathLike[str],
    object: str | None = None,
    skill: str | None = None,
    mode: str | None = None,
    label: str | None = None,
    *,
    strict: bool = False,
    clouds: bool = True,
    errors: list[DatasetFileError] | None = None,
) -> list[Demonstration]:
    """Loads every demo under ``directory`` matching the filters.

    Demos come in Table 5.1 order (keyframe before continuous, then object, skill),
    then by demo_index. Unreadable files and demos are skipped and reported (see
    the module docstring); the rest loads.

    Args:
        directory: holds the ``*.h5`` set files.
        object, skill, mode, label: keep only these (None: all).
        strict: raise the first :class:`DatasetFileError` instead of skipping.
        clouds: also read the point clouds (the largest arrays).
        errors: if given, problems are appended here instead of being warned.

    Raises:
        FileNotFoundError: ``directory`` does not exist.
        DatasetFileError: with ``strict``, the first unreadable file / demo.
    """
    return [
        d
        for _, d in _load(
            Path(directory),
            (object, skill, mode),
            label,
            strict=strict,
            clouds=clouds,
            errors=errors,
        )
    ]


def load_arrays(
    directory: str | os.PathLike[str],
    object: str | None = None,
    skill: str | None = None,
    mode: str | None = None,
    label: str | None = None,
    *,
    strict: bool = False,
    min_frames: int = 1,
    errors: list[DatasetFileError] | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Demos as ``(features (T_i, F) float32, actions (T_i, 7))`` pairs for learning.

    No-observation frames are removed; a demo left with fewer than ``min_frames``
    frames is skipped (reported like a broken demo). Neither clouds nor
    ``lid_angle_true`` are returned. Order and other arguments as
    :func:`load_dataset`.
    """
    out = []
    for path, d in _load(
        Path(directory),
        (object, skill, mode),
        label,
        strict=strict,
        clouds=False,
        errors=errors,
    ):
        if d.n_valid < min_frames:
            _report(
                DatasetFileError(
                    path,
                    f"only {d.n_valid} observed frames (< {min_frames}); skipped",
                    group=_group_name(d.demo_index),
                ),
                strict=strict,
                errors=errors,
            )
            continue
        out.append((d.features_valid(), d.actions_valid()))
    return out


# --------------------------------------------------------------------------- summary


@dc.dataclass
class SetSummary:
    """One row of the dataset table (one set file), all derived from the file.

    Attributes:
        object, skill, mode: the set.
        file: its file name.
        n_positive, n_near_miss: demos by intended label.
        n_teachers: distinct teacher names.
        frames_mean, frames_min, frames_max: frames per demo (T, all frames).
        no_observation_fraction: of all frames, those without an observation.
        near_miss_kinds: sorted distinct kinds among the near-misses.
        label_agreement: fraction of demos whose physics outcome matched their
            label (NaN for an empty set).
        n_errors: demos of this file that could not be read (not counted above).
    """

    object: str
    skill: str
    mode: str
    file: str
    n_positive: int
    n_near_miss: int
    n_teachers: int
    frames_mean: float
    frames_min: int
    frames_max: int
    no_observation_fraction: float
    near_miss_kinds: list[str]
    label_agreement: float
    n_errors: int = 0

    @property
    def counts(self) -> str:
        """``"40+40"``: positives + near-misses, as in Table 5.1."""
        return f"{self.n_positive}+{self.n_near_miss}"

    @property
    def n_demos(self) -> int:
        return self.n_positive + self.n_near_miss

    def to_dict(self) -> dict[str, Any]:
        """Fields plus ``counts``; NaN becomes None (valid JSON)."""
        d = dc.asdict(self)
        d["counts"] = self.counts
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        return d


def summarize(
    directory: str | os.PathLike[str],
    *,
    strict: bool = False,
    errors: list[DatasetFileError] | None = None,
) -> list[SetSummary]:
    """One :class:`SetSummary` per set file under ``directory`` (Table 5.1 order).

    Reads only attributes, frame counts and the no-observation flags. Problems are
    reported as in :func:`load_dataset`.
    """
    rows = []
    for path, f, key in _iter_sets(Path(directory), strict=strict, errors=errors):
        labels: list[str] = []
        teachers: set[str] = set()
        kinds: set[str] = set()
        frames: list[int] = []
        agree: list[bool] = []
        n_nobs = 0
        n_err = 0
        for i, name in _demo_groups(path, f).items():
            try:
                g = f[name]
                meta = _read_meta(g)
                if meta["demo_index"] != i:
                    raise ValueError("attribute demo_index does not match the name")
                if meta["label"] not in LABELS:
                    raise ValueError(f"bad label {meta['label']!r}")
                T = int(g["time"].shape[0])
                nobs = int(np.count_nonzero(g["no_observation"][()]))
            except Exception as e:
                n_err += 1
                _report(
                    DatasetFileError(path, f"{type(e).__name__}: {e}", group=name),
                    strict=strict,
                    errors=errors,
                )
                continue
            labels.append(meta["label"])
            teachers.add(meta["teacher"])
            if meta["label"] == "near_miss":
                kinds.add(meta["near_miss_kind"])
            frames.append(T)
            n_nobs += nobs
            agree.append(meta["label_agrees"])
        n = len(frames)
        rows.append(
            SetSummary(
                object=key[0],
                skill=key[1],
                mode=key[2],
                file=path.name,
                n_positive=labels.count("positive"),
                n_near_miss=labels.count("near_miss"),
                n_teachers=len(teachers),
                frames_mean=float(np.mean(frames)) if n else math.nan,
                frames_min=min(frames) if n else 0,
                frames_max=max(frames) if n else 0,
                no_observation_fraction=n_nobs / sum(frames) if n else math.nan,
                near_miss_kinds=sorted(kinds),
                label_agreement=float(np.mean(agree)) if n else math.nan,
                n_errors=n_err,
            )
        )
    return rows


def format_summary_table(rows: Sequence[SetSummary]) -> str:
    """A plain-text table of :func:`summarize` rows, one line per set."""
    header = (
        "mode",
        "object",
        "skill",
        "pos+nm",
        "teachers",
        "frames mean (min-max)",
        "no-obs",
        "agree",
        "near-miss kinds",
    )

    def pct(x: float) -> str:
        return "-" if not math.isfinite(x) else f"{100 * x:.0f}%"

    body = [
        (
            r.mode,
            r.object,
            r.skill,
            r.counts + (f" ({r.n_errors} unreadable)" if r.n_errors else ""),
            str(r.n_teachers),
            "-"
            if not r.n_demos
            else f"{r.frames_mean:.1f} ({r.frames_min}-{r.frames_max})",
            pct(r.no_observation_fraction),
            pct(r.label_agreement),
            ", ".join(r.near_miss_kinds) or "-",
        )
        for r in rows
    ]
    widths = [max(len(c[i]) for c in [header, *body]) for i in range(len(header))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()
        for cells in [header, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if not rows:
        lines.append("(no demonstration sets)")
    return "\n".join(lines)


def summary_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset summary DIR [--json]``.

    Prints the table (problems to stderr), or with ``--json`` one JSON object
    ``{"sets": [...], "errors": [...]}`` on stdout. Returns 1 when some file or
    demo could not be read, else 0.
    """
    errors: list[DatasetFileError] = []
    rows = summarize(args.dir, errors=errors)
    if args.json:
        doc = {
            "sets": [r.to_dict() for r in rows],
            "errors": [e.to_dict() for e in errors],
        }
        print(json.dumps(doc, indent=2))
    else:
        print(format_summary_table(rows))
        for e in errors:
            print(f"error: {e}", file=sys.stderr)
    return 1 if errors else 0


def plot_lid_angles(
    directory: str | os.PathLike[str],
    object: str,
    skill: str,
    mode: str,
    out: str | os.PathLike[str],
    *,
    success_angle: float | None = None,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Plots the ground-truth lid angle over time of one set, positives (solid)
    against near-misses (dashed, by kind); writes a PNG atomically.

    ``success_angle`` draws the skill's success threshold. Returns what was
    plotted: counts, and per label the mean final angle [rad].
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out} exists (pass overwrite to replace it)")
    demos = [
        d
        for d in load_dataset(directory, object, skill, mode, clouds=False)
        if d.lid_angle_true is not None
    ]
    if not demos:
        raise ValueError(
            f"{directory}: no demos of {object} {skill} {mode} with a "
            "ground-truth lid angle"
        )
    kinds = sorted({d.near_miss_kind for d in demos if d.label == "near_miss"})
    colors = {
        k: plt.cm.Reds(0.45 + 0.5 * i / max(1, len(kinds))) for i, k in enumerate(kinds)
    }
    fig, ax = plt.subplots(figsize=(7, 4))
    labelled: set[str] = set()
    marker = "o" if mode == "keyframe" else None
    for d in demos:
        t = d.time - d.time[0]
        if d.label == "positive":
            name, style = "positive", dict(color="tab:blue", ls="-", alpha=0.7)
        else:
            name = f"near-miss: {d.near_miss_kind}"
            style = dict(color=colors[d.near_miss_kind], ls="--", alpha=0.8)
        ax.plot(
            t,
            d.lid_angle_true,
            marker=marker,
            ms=3,
            lw=1.2,
            label=None if name in labelled else name,
            **style,
        )
        labelled.add(name)
    if success_angle is not None:
        ax.axhline(success_angle, color="k", lw=0.8, ls=":", label="success threshold")
    ax.set_xlabel("time since the first frame [s]")
    from lfd_drake.sim.scripted import DRAWER_GEOMETRY

    drawer = object in DRAWER_GEOMETRY
    ax.set_ylabel(
        f"{'drawer opening' if drawer else 'lid angle'} (ground truth) "
        f"[{'m' if drawer else 'rad'}]"
    )
    n_pos = sum(d.label == "positive" for d in demos)
    ax.set_title(
        f"{object} {skill} ({mode}): {n_pos} positives, "
        f"{len(demos) - n_pos} near-misses"
    )
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    from lfd_drake.fileio import save_figure

    save_figure(fig, out, dpi=100, tight=False)
    plt.close(fig)
    final = {
        label: float(np.mean([d.lid_angle_true[-1] for d in demos if d.label == label]))
        for label in LABELS
        if any(d.label == label for d in demos)
    }
    return {
        "file": str(out),
        "positives": n_pos,
        "near_misses": len(demos) - n_pos,
        "mean_final_angle": final,
    }


def plot_main(args: argparse.Namespace) -> int:
    """``lfd-drake dataset plot DIR --object O --skill S --mode M --out PNG``."""
    from lfd_drake.demos.teachers import SuccessThreshold

    threshold = SuccessThreshold(args.skill, args.object)
    result = plot_lid_angles(
        args.dir,
        args.object,
        args.skill,
        args.mode,
        args.out,
        success_angle=threshold,
        overwrite=args.overwrite,
    )
    print(json.dumps(result, indent=2))
    return 0


def _build(args: argparse.Namespace) -> int:
    from lfd_drake.data.spec import build_main

    return build_main(args)


def add_dataset_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``dataset summary DIR [--json]`` on the CLI's subparsers."""
    p = subparsers.add_parser("dataset", help="inspect the demonstration dataset")
    dsub = p.add_subparsers(dest="dataset_command", required=True)
    s = dsub.add_parser(
        "summary", help="table of the sets in DIR (like the thesis's Table 5.1)"
    )
    s.add_argument("dir", metavar="DIR", help="directory of *.h5 set files")
    s.add_argument(
        "--json", action="store_true", help='print {"sets": [...], "errors": [...]}'
    )
    s.set_defaults(func=summary_main)
    b = dsub.add_parser(
        "build", help="record every set of a dataset definition (resumes)"
    )
    b.add_argument("spec", metavar="SPEC", help="e.g. datasets/standard.yaml")
    b.add_argument("--out", required=True, help="dataset directory")
    b.add_argument("--replays", action="store_true", help="save Meshcat replays")
    b.add_argument("--pcae", default=None, help="PCAE weights (default: shipped)")
    b.add_argument("--overwrite", action="store_true", help="re-record existing demos")
    from lfd_drake.execution import add_backend_arguments

    add_backend_arguments(b)
    b.set_defaults(func=_build)
    pl = dsub.add_parser("plot", help="lid angle over time of one set (PNG)")
    pl.add_argument("dir", metavar="DIR")
    pl.add_argument("--object", required=True)
    pl.add_argument("--skill", required=True, choices=("open", "close"))
    pl.add_argument("--mode", required=True, choices=MODES)
    pl.add_argument("--out", required=True, help="PNG file")
    pl.add_argument("--overwrite", action="store_true")
    pl.set_defaults(func=plot_main)
    return p
