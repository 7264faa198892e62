"""The experiments' demonstration tasks: a dataset directory read into one
:class:`TaskData` per set (an object-skill-mode task, Table 5.1), with the
no-observation frames removed and a fingerprint of the data (results computed on
other data are not reused). No Drake.
"""

from __future__ import annotations

import dataclasses as dc
import hashlib
import os
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from lfd_drake.data.features import (
    FEATURE_KINDS,
    PCAE_VARIANT_KINDS,
    features_path,
    load_feature_kind,
    read_sidecar,
    stored_pcae_variant,
)
from lfd_drake.data.format import DatasetFileError
from lfd_drake.data.load import load_dataset

__all__ = ["TaskData", "data_fingerprint", "load_tasks"]


@dc.dataclass
class TaskData:
    """The demonstrations of one task (an object-skill-mode set).

    ``positives`` / ``near_misses`` are ``(features (T, F), actions (T, 7))`` pairs
    with the no-observation frames removed; ``*_ids`` their ``demo_index``es;
    ``near_miss_kinds`` how each near-miss fails (its ``near_miss_kind``).
    ``fingerprint`` is a hash of the demos and their ids (results computed on other
    data are not reused; the kinds, labels of the same demos, are not in it).
    """

    object: str
    skill: str
    mode: str
    positives: list[tuple[np.ndarray, np.ndarray]]
    positive_ids: list[int]
    near_misses: list[tuple[np.ndarray, np.ndarray]]
    near_miss_ids: list[int]
    fingerprint: str = ""
    near_miss_kinds: list[str] = dc.field(default_factory=list)

    def __post_init__(self) -> None:
        if not self.near_miss_kinds:
            self.near_miss_kinds = [""] * len(self.near_misses)
        if len(self.near_miss_kinds) != len(self.near_misses):
            raise ValueError(
                f"{len(self.near_miss_kinds)} near-miss kinds for "
                f"{len(self.near_misses)} near-misses"
            )

    @property
    def name(self) -> str:
        """``"{object}_{skill}_{mode}"``, like the set's file name."""
        return f"{self.object}_{self.skill}_{self.mode}"

    def info(self) -> dict[str, Any]:
        return {
            "task": self.name,
            "object": self.object,
            "skill": self.skill,
            "mode": self.mode,
            "n_positive": len(self.positives),
            "n_near_miss": len(self.near_misses),
            "near_miss_kinds": {
                k: self.near_miss_kinds.count(k)
                for k in sorted(set(self.near_miss_kinds))
            },
        }


def data_fingerprint(
    pos: Sequence[tuple[np.ndarray, np.ndarray]],
    pos_ids: Sequence[int],
    nm: Sequence[tuple[np.ndarray, np.ndarray]],
    nm_ids: Sequence[int],
) -> str:
    """A hash of the demos (positives, near-misses, their ids and arrays)."""
    h = hashlib.sha1()
    for tag, demos, ids in (("p", pos, pos_ids), ("n", nm, nm_ids)):
        for (x, a), i in zip(demos, ids, strict=True):
            h.update(f"{tag}{i}:{x.shape}:{a.shape};".encode())
            h.update(np.ascontiguousarray(x, dtype=np.float32).tobytes())
            h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    return h.hexdigest()[:16]


def load_tasks(
    data_dir: str | os.PathLike[str],
    sets: Sequence[str] | None = None,
    *,
    only_agreeing: bool = False,
    min_frames: int = 2,
    features: str = "pcae",
) -> list[TaskData]:
    """Read the dataset directory into one :class:`TaskData` per set (Table 5.1 order).

    ``sets``: task names (``box1_open_keyframe``) to keep, in the dataset's order;
    an unknown name is a ``ValueError``. ``only_agreeing``: drop demos whose physics
    outcome disagreed with their label. Demos with fewer than ``min_frames``
    observed frames are dropped. Unreadable files / demos are warned about and
    skipped (see :mod:`lfd_drake.data.load`).

    ``features``: the perceptual features to learn from (thesis 6.2): ``"pcae"``
    (stored with the demos), or ``"vfh"``, ``"gasd"``, ``"rgb"`` from the side-car
    files of ``lfd-drake dataset features`` (:mod:`lfd_drake.data.features`);
    frames the re-rendered segmentation missed are dropped for the cloud
    descriptors. Without ``sets``, a set with no side-car file is skipped with a
    warning; a named set's missing side-car or demo is a ``ValueError`` naming it.
    """
    if features not in FEATURE_KINDS:
        raise ValueError(
            f"features must be one of {list(FEATURE_KINDS)}, got {features!r}"
        )
    sidecars: dict[tuple[str, str, str], dict] = {}

    errors: list[DatasetFileError] = []
    demos = load_dataset(data_dir, clouds=False, errors=errors)
    for e in errors:
        warnings.warn(f"dataset: {e}", RuntimeWarning, stacklevel=2)
    grouped: dict[tuple[str, str, str], dict[str, list[Any]]] = {}
    dropped = 0
    for d in demos:
        if features == "pcae" or (
            PCAE_VARIANT_KINDS.get(features) == stored_pcae_variant(d)
        ):  # the stored features
            x, valid = d.features_valid(), ~np.asarray(d.no_observation, bool)
        else:
            name = "_".join(d.set_key)
            if sets is not None and name not in {s.strip() for s in sets}:
                continue
            if d.set_key not in sidecars:
                side = features_path(data_dir, d.set_key)
                if sets is None and not side.exists():
                    warnings.warn(
                        f"{side}: no {features} features; set {name} skipped",
                        RuntimeWarning,
                        stacklevel=2,
                    )
                    sidecars[d.set_key] = {}
                else:
                    sidecars[d.set_key] = {"recs": read_sidecar(side)}
            if not sidecars[d.set_key]:
                continue
            x, valid = load_feature_kind(
                data_dir, d, features, sidecars[d.set_key]["recs"]
            )
        g = grouped.setdefault(
            d.set_key,
            {"pos": [], "pos_ids": [], "nm": [], "nm_ids": [], "nm_kinds": []},
        )
        if int(valid.sum()) < min_frames or (only_agreeing and not d.label_agrees):
            dropped += 1
            continue
        pair = (x, np.asarray(d.action, dtype=np.float64)[valid])
        if d.label == "positive":
            g["pos"].append(pair)
            g["pos_ids"].append(int(d.demo_index))
        else:
            g["nm"].append(pair)
            g["nm_ids"].append(int(d.demo_index))
            g["nm_kinds"].append(str(d.near_miss_kind))
    tasks = [
        TaskData(
            object=k[0],
            skill=k[1],
            mode=k[2],
            positives=g["pos"],
            positive_ids=g["pos_ids"],
            near_misses=g["nm"],
            near_miss_ids=g["nm_ids"],
            fingerprint=data_fingerprint(g["pos"], g["pos_ids"], g["nm"], g["nm_ids"]),
            near_miss_kinds=g["nm_kinds"],
        )
        for k, g in grouped.items()
    ]
    if sets is not None:
        wanted = [s.strip() for s in sets if s.strip()]
        by_name = {t.name: t for t in tasks}
        unknown = [s for s in wanted if s not in by_name]
        if unknown:
            raise ValueError(
                f"unknown set(s) {unknown}; {data_dir} has {sorted(by_name)}"
            )
        keep = set(wanted)
        tasks = [t for t in tasks if t.name in keep]
    if not tasks:
        raise ValueError(f"{data_dir}: no demonstration sets to run")
    return tasks
