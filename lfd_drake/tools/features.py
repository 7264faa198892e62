"""Alternative perceptual features of a stored dataset, by re-rendering its frames.

``lfd-drake dataset features DIR --kinds pcae,vfh,gasd,rgb [--mode keyframe]`` adds,
for every demonstration frame of ``DIR``, the skill-agnostic features of thesis 6.2
(Figure 6.3) and the second perceptual domain of thesis 8.3, in the side-car files of
:mod:`lfd_drake.data.features`:

* ``vfh`` (308) and ``gasd`` (512) global descriptors of the segmented object cloud
  (:mod:`lfd_drake.perception.descriptors`; VFH's viewpoint is the camera);
* ``rgb`` (1280): ImageNet CNN features of the *unsegmented* colour image
  (:mod:`lfd_drake.perception.rgb_features`);
* ``pcae`` (128): the PCAE features again, from the re-rendered cloud (a check of
  the re-rendering against the stored ``features``);
* ``pcae_generic``, ``pcae_task`` (128): the features of that PCAE variant (whatever
  ``--pcae`` says), e.g. the task PCAE's features of a dataset recorded with the
  default generic one.

The stored demos hold the full configuration of every frame, so nothing is
re-simulated: the station is put in each frame's state and the camera renders it.
Per frame: the Panda's ``q`` (9), the lid at ``lid_angle_true`` and the box base at
its pose. The true base pose is stored only at the start of a demo
(``params["true_X_WO"]``); it is used for every frame when the box moved less than
:data:`STATIC_DISPLACEMENT` (``object_displacement``), otherwise the perceived
motion since the first observed frame is applied to it
(``X_WO(t) = X_WO_perc(t) X_WO_perc(t0)^-1 X_WO_true(0)``). The depth image then
goes through the station's seeded depth-noise model and the real perception chain
(self-filter, segmentation, pose estimate), as when recording. Ground truth is used
only to re-create the scene, never as a feature.

The side-car of a set is rewritten after every ``batch`` demos with everything
computed so far, so an interrupted run resumes: demos that already have every
requested kind are skipped; nothing is recomputed or replaced unless ``--overwrite``.
The stored set files are never written.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from lfd_drake.data.features import (
    FEATURE_DIMS,
    FEATURE_KINDS,
    PCAE_VARIANT_KINDS,
    check_kinds,
    features_path,
    read_sidecar,
    source_crc,
    write_sidecar,
)
from lfd_drake.data.format import Demonstration
from lfd_drake.data.load import load_dataset
from lfd_drake.perception.descriptors import gasd, vfh
from lfd_drake.perception.rgb_features import RgbCnnFeatures
from lfd_drake.perception.rig import FrameRenderer
from lfd_drake.perception.systems import LoadPcae, PointCloudEncoder

__all__ = [
    "STATIC_DISPLACEMENT",
    "FeatureExtractors",
    "compute_dataset_features",
    "demo_features",
    "object_poses",
]

#: Below this displacement [m] the box is taken as static at its true start pose.
STATIC_DISPLACEMENT = 0.005


def object_poses(demo: Demonstration) -> np.ndarray:
    """The box base pose per frame (T, 4, 4) used to re-create the scene (see the
    module doc)."""
    X0 = np.asarray(demo.params["true_X_WO"], dtype=float)
    T = demo.n_frames
    out = np.repeat(X0[None], T, axis=0)
    if float(demo.object_displacement) < STATIC_DISPLACEMENT:
        return out
    seen = np.flatnonzero(~np.asarray(demo.no_observation, bool))
    if len(seen) == 0:
        return out
    t0 = int(seen[0])
    inv0 = np.linalg.inv(demo.X_WO[t0])
    last = X0
    for t in range(T):
        if not demo.no_observation[t]:
            X = demo.X_WO[t] @ inv0 @ X0
            # keep the box upright (perceived poses are planar already)
            last = X
        out[t] = last
    return out


class FeatureExtractors:
    """The feature extractors of ``kinds``, loaded once (``pcae_path``: PCAE
    encoder weights, None: the shipped ones)."""

    def __init__(self, kinds: Sequence[str], pcae_path: str | None = None) -> None:
        self.kinds = list(kinds)
        self.rgb = None
        #: The PCAE encoder of each PCAE kind.
        self.pcae: dict[str, PointCloudEncoder] = {}
        if "pcae" in kinds:
            self.pcae["pcae"] = PointCloudEncoder(LoadPcae(pcae_path))
        for kind, variant in PCAE_VARIANT_KINDS.items():
            if kind in kinds:
                self.pcae[kind] = PointCloudEncoder(LoadPcae(variant))
        if "rgb" in kinds:
            self.rgb = RgbCnnFeatures(threads=1)

    def frame(self, frame: dict[str, Any]) -> dict[str, np.ndarray | None]:
        """Every kind of one rendered frame (:meth:`FrameRenderer.render`); None
        for a cloud kind where the pose is not valid."""
        out: dict[str, np.ndarray | None] = {}
        ok = frame["pose_valid"]
        P = frame["points"]
        if "vfh" in self.kinds:
            out["vfh"] = vfh(P, frame["X_WC"].translation()) if ok else None
        if "gasd" in self.kinds:
            out["gasd"] = gasd(P) if ok else None
        for kind, encoder in self.pcae.items():
            out[kind] = encoder.encode(P, frame["X_WO"]) if ok else None
        if "rgb" in self.kinds:
            out["rgb"] = self.rgb.transform(frame["rgb"])
        return out


def demo_features(
    renderer: FrameRenderer, extractors: FeatureExtractors, demo: Demonstration
) -> dict[str, Any]:
    """Every requested kind for every frame of one demo (a side-car record)."""
    T = demo.n_frames
    poses = object_poses(demo)
    lid = demo.lid_angle_true
    if lid is None:
        raise ValueError(f"demo {demo.demo_index}: no lid_angle_true to re-render")
    rec: dict[str, Any] = {
        "n_frames": T,
        "source_crc": source_crc(demo.time, demo.q),
        "observed": np.zeros(T, bool),
    }
    for k in extractors.kinds:
        rec[f"features_{k}"] = np.full((T, FEATURE_DIMS[k]), np.nan, np.float32)
    for t in range(T):
        renderer.set_state(demo.q[t], poses[t], lid[t])
        frame = renderer.render()
        rec["observed"][t] = frame["pose_valid"]
        for k, v in extractors.frame(frame).items():
            if v is not None:
                rec[f"features_{k}"][t] = v
    return rec


def compute_dataset_features(
    data_dir: str | os.PathLike[str],
    kinds: Sequence[str] | str = FEATURE_KINDS,
    *,
    object: str | None = None,
    skill: str | None = None,
    mode: str | None = None,
    max_demos: int | None = None,
    overwrite: bool = False,
    batch: int = 8,
    pcae_path: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Re-renders the frames of the matching sets and writes their side-cars.

    Returns a summary: per set the demos computed / skipped, frames, seconds per
    frame, re-rendered observation rate and, with ``pcae``, the difference between
    the re-rendered and the stored PCAE features on frames observed in both.
    """
    kinds = check_kinds(kinds)
    data_dir = Path(data_dir)
    demos = load_dataset(data_dir, object, skill, mode, clouds=False, strict=True)
    by_set: dict[tuple[str, str, str], list[Demonstration]] = {}
    for d in demos:
        by_set.setdefault(d.set_key, []).append(d)
    extractors = FeatureExtractors(kinds, pcae_path)
    renderers: dict[tuple[str, str], FrameRenderer] = {}
    summary: dict[str, Any] = {"kinds": kinds, "sets": {}}
    for key, set_demos in by_set.items():
        if max_demos is not None:
            set_demos = set_demos[:max_demos]
        path = features_path(data_dir, key)
        have = read_sidecar(path)
        todo = []
        for d in set_demos:
            rec = have.get(d.demo_index)
            crc = source_crc(d.time, d.q)
            if rec is not None and rec["source_crc"] != crc:
                if not overwrite:
                    raise ValueError(
                        f"{path}: demo_{d.demo_index:05d} was computed from other "
                        "data (source_crc differs); pass --overwrite to recompute"
                    )
                rec = None
            done = rec is not None and all(f"features_{k}" in rec for k in kinds)
            if overwrite or not done:
                todo.append(d)
        stats = {"demos": len(set_demos), "computed": 0, "skipped": 0, "frames": 0}
        stats["skipped"] = len(set_demos) - len(todo)
        t0 = time.perf_counter()
        bar = tqdm(
            total=len(todo), desc=f"features {'_'.join(key)}", disable=not progress
        )
        dirty = 0
        for d in todo:
            rkey = (d.scenario_yaml, d.object)
            if rkey not in renderers:
                renderers[rkey] = FrameRenderer(
                    d.scenario_yaml, d.object, "rgb" in kinds
                )
            rec = demo_features(renderers[rkey], extractors, d)
            old = have.get(d.demo_index, {})
            if old and old.get("source_crc") == rec["source_crc"]:
                merged = dict(old)
                merged.update(rec)  # requested kinds replaced, others kept
                rec = merged
            have[d.demo_index] = rec
            stats["computed"] += 1
            stats["frames"] += d.n_frames
            dirty += 1
            bar.update(1)
            if dirty >= batch:
                write_sidecar(path, key, f"{'_'.join(key)}.h5", have)
                dirty = 0
        bar.close()
        if dirty:
            write_sidecar(path, key, f"{'_'.join(key)}.h5", have)
        sec = time.perf_counter() - t0
        stats["seconds"] = round(sec, 1)
        if stats["frames"]:
            stats["seconds_per_frame"] = round(sec / stats["frames"], 4)
        obs = [
            have[d.demo_index]["observed"] for d in set_demos if d.demo_index in have
        ]
        if obs:
            stats["observed_rate"] = round(float(np.concatenate(obs).mean()), 4)
        if "pcae" in kinds:
            stats["pcae_check"] = _pcae_check(set_demos, have)
        summary["sets"]["_".join(key)] = stats
    return summary


def _pcae_check(
    demos: Sequence[Demonstration], have: dict[int, dict[str, Any]]
) -> dict:
    """Re-rendered vs stored PCAE features on frames observed in both."""
    diffs, norms, cos = [], [], []
    for d in demos:
        rec = have.get(d.demo_index)
        if rec is None or "features_pcae" not in rec:
            continue
        both = rec["observed"] & ~np.asarray(d.no_observation, bool)
        a = rec["features_pcae"][both].astype(float)
        b = np.asarray(d.features, float)[both]
        diffs.append(np.linalg.norm(a - b, axis=1))
        norms.append(np.linalg.norm(b, axis=1))
        cos.append(
            np.sum(a * b, 1)
            / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
        )
    if not diffs:
        return {}
    dd, nn, cc = np.concatenate(diffs), np.concatenate(norms), np.concatenate(cos)
    return {
        "frames": int(len(dd)),
        "relative_l2_median": round(float(np.median(dd / nn)), 4),
        "relative_l2_p90": round(float(np.quantile(dd / nn, 0.9)), 4),
        "cosine_median": round(float(np.median(cc)), 4),
        "cosine_min": round(float(cc.min()), 4),
    }
