"""Figure 6.3: monitoring accuracy per perceptual feature kind and method.

Compares finished runs of ``lfd-drake experiment monitoring --features KIND`` (their
``summary.json``, one run per kind of :data:`lfd_drake.data.features.FEATURE_KINDS`):
a bar plot and a JSON table of their Table 6.1 cells; nothing is recomputed.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.fileio import atomic_write_text, save_figure

__all__ = ["compare_features", "format_comparison"]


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
