"""Plots of a stored dataset (ground truth, for checking a recording)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.data.format import LABELS
from lfd_drake.data.load import load_dataset
from lfd_drake.fileio import save_figure

__all__ = ["plot_lid_angles"]


def plot_lid_angles(
    directory: str | os.PathLike[str],
    object: str,
    skill: str,
    mode: str,
    out: str | os.PathLike[str],
    *,
    success_angle: float | None = None,
    drawer: bool = False,
    overwrite: bool = False,
) -> dict[str, Any]:
    """Plots the ground-truth lid angle over time of one set, positives (solid)
    against near-misses (dashed, by kind); writes a PNG atomically.

    ``success_angle`` draws the skill's success threshold; ``drawer``: the object
    is a drawer (its opening is a distance [m], not a lid angle [rad]). Returns
    what was plotted: counts, and per label the mean final angle [rad].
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
