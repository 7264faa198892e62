"""The demonstration format: what one recorded demo is, and how it is laid out on disk.

A :class:`Demonstration` is one recorded demo: metadata (who, what, intended label,
what physics made of it) plus per-frame arrays. The recorder builds them and adds
them to a :class:`~lfd_drake.data.store.DemoSet` (one file); learning code reads a
whole directory with :func:`~lfd_drake.data.load.load_dataset` /
:func:`~lfd_drake.data.load.load_arrays`; ``lfd-drake dataset summary DIR`` prints a
table like the thesis's Table 5.1 (:func:`lfd_drake.data.summary.summarize`).

Downstream contract
-------------------
* Frames flagged ``no_observation`` (the segmentation found no object, so there is no
  perceived pose and no PCAE feature) are **removed before learning**:
  :meth:`Demonstration.features_valid`, :meth:`Demonstration.actions_valid` and
  :func:`~lfd_drake.data.load.load_arrays` drop them. At those frames ``X_WO``,
  ``action``, ``features`` and ``cloud`` are undefined (NaN is allowed there and
  nothing is validated).
* ``lid_angle_true`` is simulator ground truth, stored **for evaluation only**
  (plots, checking the learned goal model). Learning code must not read it;
  :func:`~lfd_drake.data.load.load_arrays` never returns it.

File layout (``schema = "lfd_drake.demos"``, ``schema_version = 1``)
------------------------------------------------------------------
``DIR/box1_open_keyframe.h5``::

    /                      attrs: schema, schema_version, object, skill, mode,
                                  lfd_drake_version (of the last writer)
    /demo_00012/           one group per demo, named by demo_index (5 digits)
        attrs:   demo_index, label, near_miss_kind, teacher, teacher_seed,
                 final_opening, max_opening, object_displacement, success,
                 label_agrees, params_json (the ``params`` dict as JSON text),
                 scenario_crc32 (CRC-32 of the utf-8 scenario_yaml)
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

String attributes are fixed-length utf-8 (h5py reads them as ``bytes``; files
written before the checksums hold variable-length strings, read as ``str``). Every
array is chunked with a Fletcher-32 checksum per chunk, ``scenario_yaml`` has its
CRC-32 in the group attribute ``scenario_crc32`` (see :mod:`lfd_drake.data.store`,
"Checksums"); files without them still load.

The root attributes, not the file name, say which set a file holds. Every file in
``DIR`` matching ``*.h5`` (not starting with ``.``) is part of the dataset; the
directory is not searched recursively.

Writing a file (atomically, with a per-file lock) is :mod:`lfd_drake.data.store`;
reading a directory is :mod:`lfd_drake.data.load`.

Errors
------
A file that cannot be read (random bytes, truncated, damaged metadata, an HDF5 file
without the schema attribute, a newer ``schema_version``, a broken demo group, a
dataset that fails its checksum) is a
:class:`DatasetFileError` naming the file (and the demo group). The directory
loaders skip it and go on: each error is appended to the ``errors`` list when the
caller passes one, otherwise it is issued as a :class:`DatasetWarning` via
:func:`warnings.warn`; ``strict=True`` raises the first one instead. A broken demo
group skips only that demo; an unreadable file skips the file.
"""

from __future__ import annotations

import dataclasses as dc
import json
import math
import operator
import os
import re
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "ARRAY_FIELDS",
    "LABELS",
    "MODES",
    "OPTIONAL_ARRAY_FIELDS",
    "RECORDING_LOCK",
    "REQUIRED_ARRAY_FIELDS",
    "SCHEMA",
    "SCHEMA_VERSION",
    "SKILLS",
    "DatasetFileError",
    "DatasetWarning",
    "Demonstration",
    "set_filename",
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

_NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_-]*$")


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


def report_problem(
    err: DatasetFileError, *, strict: bool, errors: list[DatasetFileError] | None
) -> None:
    """How the readers report a problem: raise it with ``strict``, else append it to
    ``errors`` when given, else warn (:class:`DatasetWarning`)."""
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


def check_name(field: str, value: Any) -> str:
    """``value`` if it is a name (letters, digits, ``_``, ``-``), else ValueError."""
    if not isinstance(value, str) or not _NAME_RE.match(value):
        raise ValueError(
            f"{field} must be a non-empty name of letters, digits, '_' or '-', "
            f"got {value!r}"
        )
    return value


def check_choice(field: str, value: Any, allowed: Sequence[str]) -> str:
    """``value`` if it is one of ``allowed``, else ValueError naming ``field``."""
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
        check_name("object", self.object)
        check_choice("skill", self.skill, SKILLS)
        check_choice("mode", self.mode, MODES)
        check_choice("label", self.label, LABELS)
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
            if f.name not in ARRAY_FIELDS
        }


#: The per-frame array fields every :class:`Demonstration` (and every demo group of
#: a file) has, in the order a file's group is read.
REQUIRED_ARRAY_FIELDS = (
    "time",
    "q",
    "X_WE",
    "X_WO",
    "action",
    "features",
    "no_observation",
)
#: The per-frame array fields that may be None (absent from a file's group).
OPTIONAL_ARRAY_FIELDS = ("cloud", "lid_angle_true")
#: The per-frame array fields of a :class:`Demonstration` (the rest is metadata).
ARRAY_FIELDS = frozenset(REQUIRED_ARRAY_FIELDS + OPTIONAL_ARRAY_FIELDS)


def set_filename(object: str, skill: str, mode: str) -> str:
    """The canonical file name of a set: ``"{object}_{skill}_{mode}.h5"``."""
    check_name("object", object)
    check_choice("skill", skill, SKILLS)
    check_choice("mode", mode, MODES)
    return f"{object}_{skill}_{mode}.h5"
