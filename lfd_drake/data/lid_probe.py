"""How much of a task's state a linear reduction of the features is handed.

``lfd-drake dataset lid-probe DIR --set box1_open_continuous --kinds pcae_generic,
pcae_task`` fits PCA (8 components, the baselines' latent size) to the observed
frames of a set's positives, for each feature kind, and reports against the
ground-truth lid angle (``lid_angle_true``, stored for evaluation only, never a
feature):

* ``pc1_variance_share``: the first principal component's share of the features'
  variance;
* ``pc1_lid_abs_r``: ``|r|`` between the first component and the lid angle;
* ``pca8_lid_r2``: R² of a least-squares fit of the lid angle on the 8 components
  (in-sample; the question is whether the angle is there, not a prediction).

A PCAE pretrained on the task objects puts the lid angle in the first component
(PCA finds the task's whole state); a skill-agnostic one need not. Pure numpy: no
Drake, no torch.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from lfd_drake.data.features import (
    check_kinds,
    features_path,
    load_feature_kind,
    read_sidecar,
)
from lfd_drake.data.load import load_dataset

__all__ = ["PCA_COMPONENTS", "format_lid_probe", "lid_probe", "set_lid_probe"]

#: Components of the PCA (the latent size of the baselines).
PCA_COMPONENTS = 8


def lid_probe(
    features: np.ndarray, lid: np.ndarray, components: int = PCA_COMPONENTS
) -> dict[str, float]:
    """The three figures of the module doc for frames ``features`` (N, F) and their
    lid angles ``lid`` (N,)."""
    X = np.asarray(features, float)
    y = np.asarray(lid, float)
    if X.ndim != 2 or len(X) != len(y) or len(X) <= components:
        raise ValueError(
            f"lid probe: need more than {components} frames of (N, F) features and "
            f"N lid angles, got {X.shape} and {y.shape}"
        )
    Xc = X - X.mean(axis=0)
    _, s, Vt = np.linalg.svd(Xc, full_matrices=False)
    var = s**2
    Z = Xc @ Vt[:components].T
    r = np.corrcoef(Z[:, 0], y)[0, 1] if np.std(y) > 0 else np.nan
    A = np.c_[Z, np.ones(len(Z))]
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    resid = y - A @ coef
    ss = float(((y - y.mean()) ** 2).sum())
    return {
        "frames": int(len(X)),
        "pc1_variance_share": float(var[0] / var.sum()),
        "pc1_lid_abs_r": float(abs(r)),
        "pca8_lid_r2": float(1.0 - (resid**2).sum() / ss) if ss > 0 else float("nan"),
    }


def set_lid_probe(
    data_dir: str | os.PathLike[str],
    set_name: str,
    kinds: Sequence[str] | str = ("pcae",),
    *,
    label: str = "positive",
) -> dict[str, Any]:
    """:func:`lid_probe` of each kind on the observed frames of set ``set_name``'s
    demos of ``label`` (``object_skill_mode``). Raises ``ValueError`` naming a set
    without such demos or without ``lid_angle_true``."""
    kinds = check_kinds(kinds)
    parts = set_name.split("_")
    if len(parts) != 3:
        raise ValueError(f"--set: {set_name!r} is not object_skill_mode")
    demos = load_dataset(data_dir, *parts, label=label, clouds=False)
    if not demos:
        raise ValueError(f"{data_dir}: no {label} demos of {set_name}")
    side = read_sidecar(features_path(data_dir, demos[0].set_key))
    out: dict[str, Any] = {"set": set_name, "label": label, "demos": len(demos)}
    for kind in kinds:
        xs, lids = [], []
        for d in demos:
            if d.lid_angle_true is None:
                raise ValueError(f"{data_dir}: {set_name} demo {d.demo_index}: no lid")
            x, valid = load_feature_kind(data_dir, d, kind, side)
            xs.append(x)
            lids.append(np.asarray(d.lid_angle_true, float)[valid])
        out[kind] = lid_probe(np.concatenate(xs), np.concatenate(lids))
    return out


def format_lid_probe(result: dict[str, Any]) -> str:
    """A printed table of :func:`set_lid_probe`'s result."""
    rows = [
        f"{result['set']} ({result['demos']} {result['label']} demos)",
        f"{'kind':<14}{'frames':>8}{'PC1 share':>11}{'|r| PC1-lid':>13}"
        f"{'R2 PCA8-lid':>13}",
    ]
    for kind, r in result.items():
        if isinstance(r, dict):
            rows.append(
                f"{kind:<14}{r['frames']:>8}{r['pc1_variance_share']:>11.3f}"
                f"{r['pc1_lid_abs_r']:>13.3f}{r['pca8_lid_r2']:>13.3f}"
            )
    return "\n".join(rows)
