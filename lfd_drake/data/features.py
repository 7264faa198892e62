"""Alternative perceptual features of a stored dataset, by re-rendering its frames.

``lfd-drake dataset features DIR --kinds pcae,vfh,gasd,rgb [--mode keyframe]`` adds,
for every demonstration frame of ``DIR``, the skill-agnostic features of thesis 6.2
(Figure 6.3) and the second perceptual domain of thesis 8.3:

* ``vfh`` (308) and ``gasd`` (512) global descriptors of the segmented object cloud
  (:mod:`lfd_drake.perception.descriptors`; VFH's viewpoint is the camera);
* ``rgb`` (1280): ImageNet CNN features of the *unsegmented* colour image
  (:mod:`lfd_drake.perception.rgb_features`);
* ``pcae`` (128): the PCAE features again, from the re-rendered cloud (a check of
  the re-rendering against the stored ``features``).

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
            features_rgb    (T, 1280) float32 (every frame)

A side-car is written atomically (:func:`lfd_drake.fileio.atomic_open`) after every
``batch`` demos with everything computed so far, so an interrupted run resumes:
demos that already have every requested kind are skipped; nothing is recomputed or
replaced unless ``--overwrite``. The stored set files are never written.

:func:`load_feature_kind` returns one kind per demo for learning (used by
``lfd_drake.experiments.monitoring.load_tasks(features=...)``).
"""

from __future__ import annotations

import argparse
import json
import os
import time
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from lfd_drake.fileio import atomic_open, save_figure
from lfd_drake.perception.evaluate import StaticCameraRig

__all__ = [
    "FEATURE_DIMS",
    "FEATURE_KINDS",
    "FrameRenderer",
    "add_features_parser",
    "compute_dataset_features",
    "features_path",
    "load_feature_kind",
    "read_sidecar",
]

SCHEMA = "lfd_drake.features"
SCHEMA_VERSION = 1
#: Feature kinds and their sizes.
FEATURE_DIMS = {"pcae": 128, "vfh": 308, "gasd": 512, "rgb": 1280}
FEATURE_KINDS = tuple(FEATURE_DIMS)
#: Below this displacement [m] the box is taken as static at its true start pose.
STATIC_DISPLACEMENT = 0.005
FEATURES_DIR = "features"


def features_path(data_dir: str | os.PathLike[str], key: Sequence[str]) -> Path:
    """``DIR/features/{object}_{skill}_{mode}.h5``."""
    obj, skill, mode = key
    return Path(data_dir) / FEATURES_DIR / f"{obj}_{skill}_{mode}.h5"


def source_crc(time_s: np.ndarray, q: np.ndarray) -> int:
    """Checksum of a demo's ``time`` and ``q`` (ties a side-car to its demo)."""
    crc = zlib.crc32(np.ascontiguousarray(time_s, dtype=np.float64).tobytes())
    return zlib.crc32(np.ascontiguousarray(q, dtype=np.float64).tobytes(), crc)


def _check_kinds(kinds: Sequence[str] | str) -> list[str]:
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


def _write_sidecar(
    path: Path, key: Sequence[str], source: str, demos: dict[int, dict[str, Any]]
) -> None:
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
                g.create_dataset(name, data=arr, **opts)


# --------------------------------------------------------------------------- render


def object_poses(demo: Any) -> np.ndarray:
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


class FrameRenderer(StaticCameraRig):
    """The station of a demo's scenario, rendering a given configuration.

    Args:
        scenario_yaml: the demo's ``scenario_yaml``; colour is switched on.
        object_name: the perceived object.
        rgb: render the colour image too.
    """

    def __init__(self, scenario_yaml: str, object_name: str, rgb: bool = True) -> None:
        from lfd_drake.sim.scenario import LoadScenario
        from lfd_drake.sim.station import MakeStation

        scenario = LoadScenario(data=scenario_yaml)
        scenario = LoadScenario(
            data=f"cameras: {{camera: {{rgb: {'true' if rgb else 'false'}}}}}",
            defaults=scenario,
        )
        super().__init__(
            MakeStation(scenario, camera_holds=False), scenario, object_name
        )
        self._panda = self.plant.GetModelInstanceByName(scenario.robot.model_instance)
        self.rgb = bool(rgb)

    def set_state(self, q_panda: np.ndarray, X_WO: np.ndarray, lid: float) -> None:
        from pydrake.math import RigidTransform

        self.plant.SetFreeBodyPose(self.plant_context, self._base, RigidTransform(X_WO))
        q = self.plant.GetPositions(self.plant_context).copy()
        q[self._hinge.position_start()] = float(lid)
        self.plant.SetPositions(self.plant_context, q)
        self.plant.SetPositions(
            self.plant_context, self._panda, np.asarray(q_panda, float)
        )

    def render(self) -> dict[str, Any]:
        """Colour (H, W, 4 uint8, if on), noisy depth, labels, ``X_WC``, and the
        perception chain's ``points`` (N, 3) and ``X_WO`` / ``pose_valid``."""
        s, c = self.sensor, self.sensor_context
        depth = s.depth_image_32F_output_port().Eval(c).data[:, :, 0].copy()
        if self.noise is not None:
            depth = self.noise.apply(depth)
        labels = s.label_image_output_port().Eval(c).data[:, :, 0]
        X_WC = s.body_pose_in_world_output_port().Eval(c)
        seg = self.segmenter.segment(depth, labels, X_WC)
        X_WO, ok = self.estimator.estimate(seg["points"])
        out = {
            "depth": depth,
            "X_WC": X_WC,
            "points": seg["points"],
            "X_WO": X_WO,
            "pose_valid": bool(ok) and len(seg["points"]) > 0,
        }
        if self.rgb:
            out["rgb"] = np.array(s.color_image_output_port().Eval(c).data, copy=True)
        return out


class _Extractors:
    """The feature extractors, loaded once."""

    def __init__(self, kinds: Sequence[str], pcae_path: str | None = None) -> None:
        self.kinds = list(kinds)
        self.pcae = None
        self.rgb = None
        if "pcae" in kinds:
            from lfd_drake.perception.systems import LoadPcae, PointCloudEncoder

            self.pcae = PointCloudEncoder(LoadPcae(pcae_path))
        if "rgb" in kinds:
            from lfd_drake.perception.rgb_features import RgbCnnFeatures

            self.rgb = RgbCnnFeatures(threads=1)

    def frame(self, frame: dict[str, Any]) -> dict[str, np.ndarray | None]:
        from lfd_drake.perception.descriptors import gasd, vfh

        out: dict[str, np.ndarray | None] = {}
        ok = frame["pose_valid"]
        P = frame["points"]
        if "vfh" in self.kinds:
            out["vfh"] = vfh(P, frame["X_WC"].translation()) if ok else None
        if "gasd" in self.kinds:
            out["gasd"] = gasd(P) if ok else None
        if "pcae" in self.kinds:
            out["pcae"] = self.pcae.encode(P, frame["X_WO"]) if ok else None
        if "rgb" in self.kinds:
            out["rgb"] = self.rgb.transform(frame["rgb"])
        return out


def demo_features(
    renderer: FrameRenderer, extractors: _Extractors, demo: Any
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
    from tqdm import tqdm

    from lfd_drake.data.dataset import load_dataset

    kinds = _check_kinds(kinds)
    data_dir = Path(data_dir)
    demos = load_dataset(data_dir, object, skill, mode, clouds=False, strict=True)
    by_set: dict[tuple[str, str, str], list[Any]] = {}
    for d in demos:
        by_set.setdefault(d.set_key, []).append(d)
    extractors = _Extractors(kinds, pcae_path)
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
                _write_sidecar(path, key, f"{'_'.join(key)}.h5", have)
                dirty = 0
        bar.close()
        if dirty:
            _write_sidecar(path, key, f"{'_'.join(key)}.h5", have)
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


def _pcae_check(demos: Sequence[Any], have: dict[int, dict[str, Any]]) -> dict:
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


# --------------------------------------------------------------------------- loading


def load_feature_kind(
    data_dir: str | os.PathLike[str], demo: Any, kind: str, sidecar: dict | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """One demo's features of ``kind`` for learning: ``(features (T', F), valid
    (T,) bool)`` where ``valid`` keeps the frames observed in the stored demo (the
    actions need the perceived pose) and, for the cloud descriptors, in the
    re-rendered one; ``features`` are those frames'.

    ``kind="pcae"`` returns the stored features. ``sidecar``: the set's
    :func:`read_sidecar` (read here if None). Raises ``ValueError`` naming the
    side-car file and demo group when they are missing or stale.
    """
    stored_valid = ~np.asarray(demo.no_observation, bool)
    if kind == "pcae":
        return np.asarray(demo.features)[stored_valid], stored_valid
    _check_kinds([kind])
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


# --------------------------------------------------------------------------- CLI


def features_main(args: argparse.Namespace) -> int:
    import torch

    torch.set_num_threads(1)
    summary = compute_dataset_features(
        args.dir,
        args.kinds,
        object=args.object,
        skill=args.skill,
        mode=args.mode,
        max_demos=args.max_demos,
        overwrite=args.overwrite,
        pcae_path=args.pcae,
        progress=not args.json,
    )
    print(json.dumps(summary, indent=2))
    return 0


def add_features_parser(dataset_subparsers: Any) -> argparse.ArgumentParser:
    """Registers ``dataset features DIR`` on the ``dataset`` sub-parsers."""
    p = dataset_subparsers.add_parser(
        "features",
        help="VFH / GASD / RGB-CNN / PCAE features of every frame, by re-rendering",
        description=(__doc__ or "").split("\n\n")[0],
    )
    p.add_argument("dir", metavar="DIR", help="dataset directory")
    p.add_argument(
        "--kinds",
        default=",".join(FEATURE_KINDS),
        help="comma-separated of pcae, vfh, gasd, rgb (default all)",
    )
    p.add_argument("--object", default=None)
    p.add_argument("--skill", default=None)
    p.add_argument("--mode", default=None, choices=("keyframe", "continuous"))
    p.add_argument("--max-demos", type=int, default=None, help="per set (for checks)")
    p.add_argument("--pcae", default=None, help="PCAE weights (default: shipped)")
    p.add_argument(
        "--overwrite", action="store_true", help="recompute demos already computed"
    )
    p.add_argument("--json", action="store_true", help="no progress bar")
    p.set_defaults(func=features_main)
    return p


# ------------------------------------------------------ Figure 6.3 comparison


def compare_features(
    runs: dict[str, str | os.PathLike[str]],
    out: str | os.PathLike[str],
    mode: str = "keyframe",
    threshold: str = "normal",
) -> dict[str, Any]:
    """Figure 6.3: monitoring accuracy per feature kind and method.

    ``runs``: feature kind -> output directory of ``lfd-drake experiment monitoring
    --features KIND`` (its ``summary.json``). Writes ``out/fig6_3_features.png``
    (bars: mean over the mode's tasks, error bars: std over seeds of the task
    average) and ``out/features_comparison.json``; returns the table
    ``{kind: {method: {"normal": {...}, "optimal": {...}}}}`` (the summaries'
    Table 6.1 cells).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lfd_drake.fileio import atomic_write_text

    table: dict[str, Any] = {}
    for kind, d in runs.items():
        path = Path(d) / "summary.json"
        if not path.exists():
            raise FileNotFoundError(f"{path}: no monitoring summary for {kind}")
        summary = json.loads(path.read_text())
        got = summary.get("features", "pcae")
        if got != kind:
            raise ValueError(f"{path}: computed with features {got!r}, not {kind!r}")
        table[kind] = {
            m: cells[mode] for m, cells in summary["table_6_1"].items() if mode in cells
        }
    kinds = list(table)
    methods = sorted(
        {m for k in kinds for m in table[k]}, key=["ours", "pca", "umap"].index
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), sharey=True)
    width = 0.8 / max(1, len(methods))
    for ax, thr in zip(axes, ("normal", "optimal"), strict=True):
        for j, m in enumerate(methods):
            means = [
                100 * table[k].get(m, {}).get(thr, {}).get("mean", np.nan)
                for k in kinds
            ]
            stds = [
                100 * table[k].get(m, {}).get(thr, {}).get("std", np.nan) for k in kinds
            ]
            ax.bar(
                np.arange(len(kinds)) + (j - (len(methods) - 1) / 2) * width,
                means,
                width,
                yerr=stds,
                capsize=2,
                label={"ours": "Ours", "pca": "PCA", "umap": "UMAP"}.get(m, m),
            )
        ax.set_xticks(np.arange(len(kinds)), [k.upper() for k in kinds])
        ax.set_title(f"{mode}, {thr} threshold")
        ax.set_ylim(40, 110)
        ax.set_yticks(range(40, 101, 10))
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("monitoring accuracy (%)")
    axes[1].legend(loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout()
    save_figure(fig, out / "fig6_3_features.png", dpi=110, tight=False)
    plt.close(fig)
    result = {
        "mode": mode,
        "runs": {k: str(v) for k, v in runs.items()},
        "table": table,
    }
    atomic_write_text(
        out / "features_comparison.json", json.dumps(result, indent=2) + "\n"
    )
    return result


def format_comparison(result: dict[str, Any]) -> str:
    """The comparison as a text table (accuracy %, mean ± std over seeds)."""
    table = result["table"]
    methods = sorted(
        {m for k in table for m in table[k]}, key=["ours", "pca", "umap"].index
    )
    lines = [
        f"Figure 6.3 ({result['mode']}): monitoring accuracy (%), "
        "normal / optimal threshold"
    ]
    lines.append("features  " + "  ".join(f"{m:>27}" for m in methods))
    for kind, cells in table.items():
        row = []
        for m in methods:
            c = cells.get(m)
            if c is None:
                row.append(f"{'-':>27}")
                continue
            n, o = c["normal"], c["optimal"]
            row.append(
                f"{100 * n['mean']:5.1f} ± {100 * n['std']:4.1f} / "
                f"{100 * o['mean']:5.1f} ± {100 * o['std']:4.1f} (n={n['n_seeds']})"
            )
        lines.append(f"{kind:<8}  " + "  ".join(row))
    return "\n".join(lines) + "\n"


def _compare_cli(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m lfd_drake.data.features",
        description="Figure 6.3: compare monitoring runs with different features.",
    )
    p.add_argument(
        "runs", nargs="+", metavar="KIND=DIR", help="e.g. pcae=out/m_pcae vfh=out/m_vfh"
    )
    p.add_argument("--out", required=True)
    p.add_argument("--mode", default="keyframe", choices=("keyframe", "continuous"))
    args = p.parse_args(argv)
    runs = dict(r.split("=", 1) for r in args.runs)
    result = compare_features(runs, args.out, args.mode)
    print(format_comparison(result), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(_compare_cli())
