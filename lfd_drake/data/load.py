"""A dataset directory: every set file in it, loaded for learning or evaluation.

Every file in ``DIR`` matching ``*.h5`` (not starting with ``.``) is part of the
dataset; the directory is not searched recursively. The root attributes, not the file
name, say which set a file holds (:mod:`lfd_drake.data.format`).

A file or demo that cannot be read (also one whose checksums show damage, see
:mod:`lfd_drake.data.store`) is skipped and reported: each
:class:`~lfd_drake.data.format.DatasetFileError` is appended to the ``errors`` list
when the caller passes one, otherwise it is issued as a
:class:`~lfd_drake.data.format.DatasetWarning`; ``strict=True`` raises the first one
instead. Reading while a recording holds the directory's
:data:`~lfd_drake.data.format.RECORDING_LOCK` warns that the sets may be incomplete.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TypedDict, Unpack

import h5py
import numpy as np

from lfd_drake.data.format import (
    LABELS,
    MODES,
    RECORDING_LOCK,
    SKILLS,
    DatasetFileError,
    Demonstration,
    check_choice,
    report_problem,
    set_filename,
)
from lfd_drake.data.store import demo_groups, group_name, open_set_file, read_demo
from lfd_drake.fileio import lock_held

__all__ = ["Selection", "iter_set_files", "load_arrays", "load_dataset"]


def _dataset_files(directory: Path) -> list[Path]:
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: no such dataset directory")
    return sorted(
        p for p in directory.glob("*.h5") if not p.name.startswith(".") and p.is_file()
    )


def _mode_order(key: tuple[str, str, str]) -> tuple[int, str, int]:
    obj, skill, mode = key
    return (MODES.index(mode), obj, SKILLS.index(skill))


def iter_set_files(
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
            with open_set_file(path) as (_, key):
                opened.append((path, key))
        except DatasetFileError as e:
            report_problem(e, strict=strict, errors=errors)
    opened.sort(key=lambda pk: (pk[0].name != set_filename(*pk[1]), pk[0].name))
    chosen: dict[tuple[str, str, str], Path] = {}
    for path, key in opened:
        if key in chosen:
            report_problem(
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
            with open_set_file(path) as (f, key2):
                yield path, f, key2
        except DatasetFileError as e:  # changed since the first pass
            report_problem(e, strict=strict, errors=errors)


class Selection(TypedDict, total=False):
    """Which demos :func:`load_dataset` and :func:`load_arrays` load, and how they
    report problems (documented in :func:`load_dataset`; absent: None / False)."""

    object: str | None
    skill: str | None
    mode: str | None
    label: str | None
    strict: bool
    errors: list[DatasetFileError] | None


def _load(
    directory: Path, selection: Selection, *, clouds: bool
) -> Iterator[tuple[Path, Demonstration]]:
    unknown = sorted(set(selection) - set(Selection.__annotations__))
    if unknown:
        raise TypeError(f"unexpected keyword arguments {unknown}")
    filters = tuple(selection.get(name) for name in ("object", "skill", "mode"))
    label = selection.get("label")
    strict = selection.get("strict", False)
    errors = selection.get("errors")
    if label is not None:
        check_choice("label", label, LABELS)
    if lock_held(directory / RECORDING_LOCK):
        warnings.warn(
            f"{directory}: a recording (lfd-drake record / dataset build) is writing "
            "it now; its sets may be incomplete",
            stacklevel=3,
        )
    for path, f, key in iter_set_files(directory, strict=strict, errors=errors):
        if any(
            want is not None and want != have
            for want, have in zip(filters, key, strict=True)
        ):
            continue
        try:
            groups = demo_groups(path, f)
        except DatasetFileError as e:
            report_problem(e, strict=strict, errors=errors)
            continue
        for i, name in groups.items():
            try:
                d = read_demo(path, f, key, i, name, clouds=clouds, label=label)
            except DatasetFileError as e:
                report_problem(e, strict=strict, errors=errors)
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
    selection = Selection(
        object=object, skill=skill, mode=mode, label=label, strict=strict, errors=errors
    )
    return [d for _, d in _load(Path(directory), selection, clouds=clouds)]


def load_arrays(
    directory: str | os.PathLike[str],
    *,
    min_frames: int = 1,
    **selection: Unpack[Selection],
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Demos as ``(features (T_i, F) float32, actions (T_i, 7))`` pairs for learning.

    No-observation frames are removed; a demo left with fewer than ``min_frames``
    frames is skipped (reported like a broken demo). Neither clouds nor
    ``lid_angle_true`` are returned. Order and the other (keyword) arguments as
    :func:`load_dataset`.
    """
    strict = selection.get("strict", False)
    errors = selection.get("errors")
    out = []
    for path, d in _load(Path(directory), selection, clouds=False):
        if d.n_valid < min_frames:
            report_problem(
                DatasetFileError(
                    path,
                    f"only {d.n_valid} observed frames (< {min_frames}); skipped",
                    group=group_name(d.demo_index),
                ),
                strict=strict,
                errors=errors,
            )
            continue
        out.append((d.features_valid(), d.actions_valid()))
    return out
