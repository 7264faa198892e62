"""The RL experiment's summary, table and figures (thesis Figures 7.3 / 7.5 / 7.6):
:func:`summarize` aggregates the run records of
:mod:`lfd_drake.experiments.reinforcement`, :func:`format_table` prints them, the
``plot_*`` functions draw them (matplotlib is imported when a figure is drawn).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.experiments.common import mean_std, save_figure

__all__ = [
    "format_panel_tables",
    "format_table",
    "plot_lid_angles",
    "plot_monitoring",
    "plot_monitoring_panels",
    "plot_success",
    "plot_success_panels",
    "summarize",
]


def summarize(records: Sequence[dict[str, Any]], methods: Sequence[str]) -> dict:
    """Per method: greedy success ratio per checkpoint (mean / std over runs,
    ``ddof = 0``), initial / final success, the monitor's accuracy during RL over
    every execution and over the greedy ones (thesis Figure 7.6)."""
    out: dict[str, Any] = {}
    for m in methods:
        rs = [r for r in records if r["method"] == m and not r.get("error")]
        if not rs:
            out[m] = {"n_runs": 0}
            continue
        curves = np.asarray([r["greedy_success"] for r in rs], dtype=np.float64)
        out[m] = {
            "n_runs": len(rs),
            "seeds": sorted(int(r["seed"]) for r in rs),
            "greedy_success_mean": curves.mean(axis=0).tolist(),
            "greedy_success_std": curves.std(axis=0).tolist(),
            "greedy_return_mean": np.mean(
                [r["greedy_return"] for r in rs], axis=0
            ).tolist(),
            "initial_success": mean_std([r["initial_success"] for r in rs]),
            "final_success": mean_std([r["final_success"] for r in rs]),
            "monitoring_accuracy_during_rl": mean_std(
                [r["monitoring_accuracy_during_rl"] for r in rs]
            ),
            "greedy_monitoring_accuracy": mean_std(
                [r.get("greedy_monitoring_accuracy") for r in rs]
            ),
            # Does the return rank the run's executions by outcome (ROC AUC)?
            "return_auc": mean_std([r.get("return_auc") for r in rs]),
            "seconds": mean_std([r["seconds"] for r in rs]),
        }
    return out


def format_table(summary: dict[str, Any]) -> str:
    """Printed table: per method, success per checkpoint and monitoring accuracy."""
    rows = [
        [
            "method",
            "runs",
            "greedy success per episode (0 = before RL)",
            "mon. acc (all)",
            "mon. acc (greedy)",
            "return AUC",
        ]
    ]
    for m, s in summary.items():
        if not s.get("n_runs"):
            rows.append([m, "0", "-", "-", "-", "-"])
            continue
        curve = " ".join(
            f"{a:.2f}±{b:.2f}"
            for a, b in zip(
                s["greedy_success_mean"], s["greedy_success_std"], strict=True
            )
        )
        accs = [
            s["monitoring_accuracy_during_rl"],
            s.get("greedy_monitoring_accuracy") or {"n": 0},
            s.get("return_auc") or {"n": 0},
        ]
        rows.append(
            [
                m,
                str(s["n_runs"]),
                curve,
                *(f"{a['mean']:.2f}±{a['std']:.2f}" if a["n"] else "-" for a in accs),
            ]
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines) + "\n"


def format_panel_tables(panels: dict[str, dict[str, Any]]) -> str:
    """:func:`format_table` of each ``{task: per-method summary}``, each under its
    task's name and followed by a blank line."""
    return "".join(f"{task}\n{format_table(m)}\n" for task, m in panels.items())


def _success_axes(ax: Any, summary: dict[str, Any], title: str) -> None:
    """One panel: greedy success ratio over episodes, a +-1 std band per method."""
    for m, s in summary.items():
        if not s.get("n_runs"):
            continue
        mu = np.asarray(s["greedy_success_mean"])
        sd = np.asarray(s["greedy_success_std"])
        x = np.arange(mu.size)
        ax.plot(x, mu, marker="o", label=f"{m} (n={s['n_runs']})")
        ax.fill_between(x, np.clip(mu - sd, 0, 1), np.clip(mu + sd, 0, 1), alpha=0.2)
    if names := [s for s in summary.values() if s.get("n_runs")]:
        ax.set_xticks(range(len(names[0]["greedy_success_mean"])))
    ax.set_xlabel("episode (0: before RL)")
    ax.set_ylabel("greedy success ratio")
    ax.set_ylim(-0.05, 1.05)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()


def plot_success(summary: dict[str, Any], path: Path, title: str) -> None:
    """Greedy success ratio over episodes with a +-1 std band per method."""
    plot_success_panels({title: summary}, path)


def plot_success_panels(panels: dict[str, dict[str, Any]], path: Path) -> None:
    """:func:`plot_success` side by side, one panel per ``{title: summary}``
    (thesis Figures 7.3 / 7.5: one panel per skill or object)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(panels), figsize=(6 * len(panels), 3.8), squeeze=False
    )
    for ax, (title, summary) in zip(axes[0], panels.items(), strict=True):
        _success_axes(ax, summary, title)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_monitoring(summary: dict[str, Any], path: Path, title: str) -> None:
    """Monitoring accuracy during RL per method (mean, std error bar)."""
    plot_monitoring_panels({title: summary}, path)


def plot_monitoring_panels(panels: dict[str, dict[str, Any]], path: Path) -> None:
    """Figure 7.6: per panel (``{title: summary}``) and method, the monitor's
    accuracy over the greedy executions and over every execution during RL
    (mean over runs, one std error bar)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(
        1, len(panels), figsize=(4.5 * len(panels), 3.5), squeeze=False
    )
    kinds = (
        ("greedy_monitoring_accuracy", "greedy executions"),
        ("monitoring_accuracy_during_rl", "all executions"),
    )
    for ax, (title, summary) in zip(axes[0], panels.items(), strict=True):
        names = [m for m, s in summary.items() if s.get("n_runs")]
        x = np.arange(len(names))
        for k, (key, label) in enumerate(kinds):
            acc = [summary[m].get(key) or {"mean": None, "std": None} for m in names]
            ax.bar(
                x + (k - 0.5) * 0.38,
                [a["mean"] or 0.0 for a in acc],
                0.38,
                yerr=[a["std"] or 0.0 for a in acc],
                capsize=3,
                label=label,
            )
        ax.set_xticks(x, names)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("monitoring accuracy during RL")
        ax.set_title(title)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)


def plot_lid_angles(rec: dict[str, Any], path: Path, title: str) -> bool:
    """The lid angle (ground truth) of every greedy execution over time; False
    when the record has none (e.g. a run resumed from an older state)."""
    traces = [(i, t) for i, t in enumerate(rec.get("greedy_lid_angle") or []) if t]
    if not traces:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5))
    cmap = plt.get_cmap("viridis")
    n = max(len(rec["greedy_lid_angle"]) - 1, 1)
    for i, tr in traces:
        ok = rec["greedy_success"][i]
        ax.plot(
            tr["t"],
            tr["angle"],
            color=cmap(i / n),
            label=f"greedy after episode {i} ({'success' if ok else 'fail'})",
        )
    ax.set_xlabel("time [s]")
    ax.set_ylabel("lid angle [rad] (ground truth)")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return True
