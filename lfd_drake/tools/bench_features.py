"""``lfd-drake bench features``: do a change to the camera, rendering or perception
code keep the PCAE features? The yardstick is what the depth noise alone does.

Seeded views of each object (:class:`~lfd_drake.perception.evaluate.PerceptionProbe`:
random object pose and state, every second view with the arm near the object) are
rendered twice: with the scenario as it is and with another depth-noise draw
(``random_seed + 1``; the same view otherwise). The L2 distance between the two
views' 128-D PCAE features is the noise-draw distance. ``save`` writes the features
to an ``.npz``; ``against`` compares this run's features with such a file, view by
view: written before a change and compared after it, the change keeps the features
if its distances are no larger than the noise draw's.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.fileio import atomic_savez
from lfd_drake.perception.evaluate import PerceptionProbe
from lfd_drake.perception.systems import LoadPcae
from lfd_drake.rl.rollout import RolloutOverrides
from lfd_drake.sim.scenario import LoadScenario

__all__ = ["bench_features", "feature_distances"]

#: Format tag of the saved feature files.
FEATURES_FORMAT = "lfd_drake.bench_features/1"


def _views(
    scenario_file: str, seed_offset: int, views: int, seed: int, pcae, crop: bool
) -> list:
    """The features of ``views`` seeded views (NaN rows where nothing was seen),
    the cameras cropped to the perception region with ``crop``."""
    scenario = LoadScenario(
        filename=scenario_file, data=RolloutOverrides(crop_cameras=crop)
    )
    scenario.random_seed += seed_offset
    probe = PerceptionProbe(scenario, scenario.objects[0].name, pcae=pcae)
    rng = np.random.default_rng(seed)
    out = []
    for k in range(views):
        f = probe.View(rng, arm_near_box=(k % 2 == 1))["features"]
        out.append(np.full(128, np.nan) if f is None else np.asarray(f, float))
    return out


def feature_distances(a: np.ndarray, b: np.ndarray) -> dict[str, Any]:
    """Per-row L2 distances of two (views, D) feature arrays, over the rows both
    saw (``mean``, ``max``, ``views``; ``unseen_mismatch``: rows only one saw)."""
    seen_a, seen_b = np.isfinite(a).all(axis=1), np.isfinite(b).all(axis=1)
    both = seen_a & seen_b
    d = np.linalg.norm(a[both] - b[both], axis=1)
    return {
        "mean": round(float(d.mean()), 4) if d.size else None,
        "max": round(float(d.max()), 4) if d.size else None,
        "views": int(both.sum()),
        "unseen_mismatch": int((seen_a != seen_b).sum()),
    }


def bench_features(
    scenario_files: list[str],
    views: int = 20,
    seed: int = 0,
    pcae_path: str | None = None,
    save: str | os.PathLike[str] | None = None,
    against: str | os.PathLike[str] | None = None,
    crop_cameras: bool = False,
) -> dict[str, Any]:
    """The features of ``views`` views per object scenario against another
    depth-noise draw (``noise_draw``) and, with ``against``, against a saved run
    (``against``: its path and the distances, per object too). ``save`` writes
    this run's features (an existing file is an error, checked first).
    ``crop_cameras``: the cameras cropped to each scenario's perception region
    (the noise-draw views too).

    Raises:
        FileExistsError: ``save`` exists.
        ValueError: ``against`` is not a features file of the same objects,
            views and seed.
    """
    if save is not None and Path(save).exists():
        raise FileExistsError(f"save: {save} exists; choose another file")
    names = [Path(f).name.removesuffix(".scenario.yaml") for f in scenario_files]
    old = _load(against, names, views, seed) if against is not None else None
    pcae = LoadPcae(pcae_path)
    now, other = [], []
    for f in scenario_files:
        now += _views(f, 0, views, seed, pcae, crop_cameras)
        other += _views(f, 1, views, seed, pcae, crop_cameras)
    A, B = np.asarray(now), np.asarray(other)
    objects = np.repeat(names, views)
    out: dict[str, Any] = {
        "objects": names,
        "views": int(len(A)),
        "seed": int(seed),
        "crop_cameras": bool(crop_cameras),
        "noise_draw": feature_distances(A, B),
        "per_object": {
            n: {"noise_draw": feature_distances(A[objects == n], B[objects == n])}
            for n in names
        },
    }
    if old is not None:
        out["against"] = {"file": str(against), **feature_distances(A, old)}
        for n in names:
            out["per_object"][n]["against"] = feature_distances(
                A[objects == n], old[objects == n]
            )
    if save is not None:
        atomic_savez(
            save,
            {
                "format": np.array(FEATURES_FORMAT),
                "features": A,
                "objects": objects,
                "seed": np.array(seed),
            },
            overwrite=False,
        )
        out["saved"] = str(save)
    return out


def _load(path, names: list[str], views: int, seed: int) -> np.ndarray:
    """The features saved in ``path``, checked to be ``views`` views of each of
    the objects ``names`` at ``seed``."""
    try:
        with np.load(path) as z:
            fmt, feats = str(z["format"]), np.asarray(z["features"])
            objects, old_seed = list(z["objects"]), int(z["seed"])
    except (OSError, KeyError, ValueError) as e:
        raise ValueError(f"against: {path} is not a bench features file ({e})") from e
    want = list(np.repeat(names, views))
    if fmt != FEATURES_FORMAT or objects != want or old_seed != seed:
        raise ValueError(
            f"against: {path} holds views of {sorted(set(objects))} "
            f"({len(objects)} views, seed {old_seed}); this run: {names}, "
            f"{len(want)} views, seed {seed}"
        )
    return feats
