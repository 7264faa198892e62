"""Feature side-car files: alternative perceptual features of a stored dataset.

``lfd-drake dataset features DIR --kinds pcae,vfh,gasd,rgb`` computes, for every
demonstration frame of ``DIR``, the skill-agnostic features of thesis 6.2 (Figure 6.3)
and the second perceptual domain of thesis 8.3 by re-rendering the stored frames
(:mod:`lfd_drake.tools.features`), and stores them next to the dataset in the
side-car files described here:

* ``vfh`` (308) and ``gasd`` (512) global descriptors of the segmented object cloud;
* ``rgb`` (1280): ImageNet CNN features of the *unsegmented* colour image;
* ``pcae`` (128): the PCAE features again, from the re-rendered cloud (a check of
  the re-rendering against the stored ``features``);
* ``pcae_generic``, ``pcae_task`` (128): the features of a named PCAE variant
  (``generic``: pretrained on generic shapes only, the default; ``task``: on the task
  objects), from the re-rendered cloud. Where the stored ``features`` were made by
  that variant (:func:`stored_pcae_variant`), they are used as they are and no
  side-car is needed.

Side-car files, one per set, in ``DIR/features/`` (a sub-directory: the dataset
loader reads only ``DIR/*.h5``)::

    DIR/features/{object}_{skill}_{mode}.h5
        /  attrs: schema = "lfd_drake.features", schema_version = 1, object,
                  skill, mode, source (the set file's name)
        /demo_00012/  attrs: demo_index, n_frames, source_crc (of time and q)
            observed        (T,)    bool: the re-rendered frame's segmentation
                                    found the object (vfh / gasd / pcae valid)
            features_vfh    (T, 308) float32  (NaN where not observed)
            features_gasd   (T, 512) float32
            features_pcae   (T, 128) float32
            features_pcae_generic, features_pcae_task (T, 128) float32
            features_rgb    (T, 1280) float32 (every frame)

A side-car is written atomically (:func:`lfd_drake.fileio.atomic_open`, by
:func:`write_sidecar`) with everything computed so far, so an interrupted run
resumes. The stored set files are never written.

:func:`load_feature_kind` returns one kind per demo for learning (used by
``lfd_drake.experiments.monitoring.load_tasks(features=...)``).
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lfd_drake.data.format import Demonstration
from lfd_drake.fileio import atomic_open

__all__ = [
    "FEATURES_DIR",
    "FEATURE_DIMS",
    "FEATURE_KINDS",
    "PCAE_VARIANT_KINDS",
    "check_kinds",
    "features_path",
    "load_feature_kind",
    "read_sidecar",
    "source_crc",
    "stored_pcae_variant",
    "write_sidecar",
]

SCHEMA = "lfd_drake.features"
SCHEMA_VERSION = 1
#: Feature kinds and their sizes.
FEATURE_DIMS = {
    "pcae": 128,
    "vfh": 308,
    "gasd": 512,
    "rgb": 1280,
    "pcae_generic": 128,
    "pcae_task": 128,
}
FEATURE_KINDS = tuple(FEATURE_DIMS)
#: The kinds that are the features of one named PCAE variant, by variant.
PCAE_VARIANT_KINDS = {"pcae_generic": "generic", "pcae_task": "task"}
#: Sub-directory of the dataset directory holding the side-cars.
FEATURES_DIR = "features"


def features_path(data_dir: str | os.PathLike[str], key: Sequence[str]) -> Path:
    """``DIR/features/{object}_{skill}_{mode}.h5``."""
    obj, skill, mode = key
    return Path(data_dir) / FEATURES_DIR / f"{obj}_{skill}_{mode}.h5"


def source_crc(time_s: np.ndarray, q: np.ndarray) -> int:
    """Checksum of a demo's ``time`` and ``q`` (ties a side-car to its demo)."""
    crc = zlib.crc32(np.ascontiguousarray(time_s, dtype=np.float64).tobytes())
    return zlib.crc32(np.ascontiguousarray(q, dtype=np.float64).tobytes(), crc)


def check_kinds(kinds: Sequence[str] | str) -> list[str]:
    """The kinds of a ``--kinds`` value (a list, or comma-separated), checked and
    without repeats; ValueError for an unknown kind."""
    if isinstance(kinds, str):
        kinds = [k.strip() for k in kinds.split(",") if k.strip()]
    bad = [k for k in kinds if k not in FEATURE_DIMS]
    if bad or not kinds:
        raise ValueError(f"--kinds: unknown {bad}; choose from {list(FEATURE_KINDS)}")
    return list(dict.fromkeys(kinds))


# --------------------------------------------------------------------------- side-car


def read_sidecar(path: Path) -> dict[int, dict[str, Any]]:
    """All demos of a side-car: ``{demo_index: {"n_frames", "source_crc",
    "observed", "features_<kind>": array, ...}}`` ({} if the file does not exist).

    Raises ``ValueError`` naming the file (and group) if it is not a side-car.
    """
    if not path.exists():
        return {}
    out: dict[int, dict[str, Any]] = {}
    try:
        with h5py.File(path, "r") as f:
            if f.attrs.get("schema") != SCHEMA:
                raise ValueError("attribute 'schema' is not " + SCHEMA)
            if int(f.attrs.get("schema_version", -1)) > SCHEMA_VERSION:
                raise ValueError(
                    f"schema_version {f.attrs['schema_version']} is newer than "
                    f"{SCHEMA_VERSION}"
                )
            for name, g in f.items():
                try:
                    i = int(g.attrs["demo_index"])
                    rec = {
                        "n_frames": int(g.attrs["n_frames"]),
                        "source_crc": int(g.attrs["source_crc"]),
                    }
                    for d in g:
                        rec[d] = g[d][()]
                except Exception as e:  # noqa: BLE001 - reported with the group
                    raise ValueError(f"group {name}: {type(e).__name__}: {e}") from e
                out[i] = rec
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    except OSError as e:
        raise ValueError(f"{path}: not a readable HDF5 file ({e})") from None
    return out


def write_sidecar(
    path: Path, key: Sequence[str], source: str, demos: dict[int, dict[str, Any]]
) -> None:
    """Writes a whole side-car atomically: ``key`` the set, ``source`` the set
    file's name, ``demos`` as :func:`read_sidecar` returns them."""
    packed = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    with atomic_open(path) as fobj, h5py.File(fobj, "w") as f:
        f.attrs["schema"] = SCHEMA
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["object"], f.attrs["skill"], f.attrs["mode"] = key
        f.attrs["source"] = source
        for i in sorted(demos):
            rec = demos[i]
            g = f.create_group(f"demo_{i:05d}")
            g.attrs["demo_index"] = np.int64(i)
            g.attrs["n_frames"] = np.int64(rec["n_frames"])
            g.attrs["source_crc"] = np.int64(rec["source_crc"])
            for name, arr in rec.items():
                if name in ("n_frames", "source_crc"):
                    continue
                opts = packed if name.startswith("features_") else {}
                # Per-chunk checksums (``lfd-drake dataset verify`` reads them).
                g.create_dataset(name, data=arr, chunks=True, fletcher32=True, **opts)


# --------------------------------------------------------------------------- loading


def stored_pcae_variant(demo: Demonstration) -> str:
    """The PCAE variant (``"generic"`` / ``"task"``, ``""`` for another weights file)
    that made a demo's stored ``features``, from ``params["pcae"]`` (written by the
    recorder). Demos recorded before the recorder stored it were made with the task
    weights, the default until then."""
    info = demo.params.get("pcae") if isinstance(demo.params, dict) else None
    if not isinstance(info, dict):
        return "task"
    return str(info.get("variant", ""))


def load_feature_kind(
    data_dir: str | os.PathLike[str],
    demo: Demonstration,
    kind: str,
    sidecar: dict | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """One demo's features of ``kind`` for learning: ``(features (T', F), valid
    (T,) bool)`` where ``valid`` keeps the frames observed in the stored demo (the
    actions need the perceived pose) and, for the cloud descriptors, in the
    re-rendered one; ``features`` are those frames'.

    ``kind="pcae"`` returns the stored features, and so does ``pcae_generic`` /
    ``pcae_task`` when the stored ones are that variant's. ``sidecar``: the set's
    :func:`read_sidecar` (read here if None). Raises ``ValueError`` naming the
    side-car file and demo group when they are missing or stale.
    """
    stored_valid = ~np.asarray(demo.no_observation, bool)
    variant = PCAE_VARIANT_KINDS.get(kind)
    if kind == "pcae" or (variant and variant == stored_pcae_variant(demo)):
        return np.asarray(demo.features)[stored_valid], stored_valid
    check_kinds([kind])
    path = features_path(data_dir, demo.set_key)
    side = read_sidecar(path) if sidecar is None else sidecar
    group = f"demo_{demo.demo_index:05d}"
    rec = side.get(demo.demo_index)
    if rec is None or f"features_{kind}" not in rec:
        raise ValueError(
            f"{path}: no {group}/features_{kind}; compute it with "
            f"`lfd-drake dataset features {data_dir} --kinds {kind}`"
        )
    if rec["source_crc"] != source_crc(demo.time, demo.q):
        raise ValueError(f"{path}: {group} was computed from other data (stale)")
    valid = stored_valid.copy()
    if kind != "rgb":
        valid &= np.asarray(rec["observed"], bool)
    return np.asarray(rec[f"features_{kind}"], np.float32)[valid], valid
