"""The monitoring experiment's summary, tables and figures (Table 6.1, Figures
6.1, 6.2, 6.4, 6.5): :func:`summarize_results` aggregates the result records of
:mod:`lfd_drake.experiments.monitoring`, :func:`format_tables` prints them, and
the ``plot_*`` functions draw them (matplotlib is imported when a figure is
drawn).
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.execution import Job, run_jobs, single_thread
from lfd_drake.experiments.common import (
    derived_seed,
    mean_std,
    pct,
    save_figure,
    text_grid,
)
from lfd_drake.experiments.monitoring_kinds import (
    apart_summary,
    format_kind_tables,
    pool_kinds,
)
from lfd_drake.experiments.settings import MODES, MonitoringSettings
from lfd_drake.experiments.tasks import TaskData
from lfd_drake.learning.pipeline import (
    VERDICT_FIELDS,
    fit_representation,
    new_representation,
    parse_method,
)
from lfd_drake.learning.pipeline_settings import split_indices

__all__ = [
    "ABLATION_LABELS",
    "format_tables",
    "plot_ablation",
    "plot_latent",
    "plot_task_bars",
    "summarize_results",
]

#: Bar labels of Figure 6.4.
ABLATION_LABELS: dict[str, str] = {
    "normal": "Normal",
    "no_nsp": "No NSP",
    "no_decoder": "No Decoder",
    "no_decoder_no_contrastive": "No Decoder + No Neg Loss",
    "no_action": "No Action",
    "no_contrastive": "No Neg Loss",
}


# --------------------------------------------------------------------------- summary


def summarize_results(
    records: Sequence[dict[str, Any]],
    tasks: Sequence[dict[str, Any]],
    methods: Sequence[str],
    seeds: Sequence[int],
) -> dict[str, Any]:
    """Aggregate result records (one per task, method, seed) into the summary.

    ``tasks``: :meth:`TaskData.info` dicts (order of the tables). Only records of
    the given tasks, methods and seeds without an error count.

    Layout: ``per_task[task][method] = {"normal": {mean, std, n}, "optimal": {...},
    "positive_accuracy", "near_miss_accuracy", the :data:`VERDICT_FIELDS`,
    "train_seconds", "seconds", "n_states", "contrastive_active_fraction"}`` (the
    last ones: means over seeds; ``None`` where no record has the field, e.g.
    records stored before it existed), ``per_kind`` / ``apart`` (per near-miss
    kind, pooled over seeds: :func:`~lfd_drake.experiments.monitoring_kinds.pool_kinds`)
    and ``table_6_1[method][mode] = {"normal":
    {mean, std, n_tasks, n_seeds}, "optimal": {...}, "contrastive_active": ...}``:
    the mean over the mode's tasks of the per-task means, and the std over seeds of
    the per-seed average over the tasks that seed has results for;
    ``contrastive_active`` is the mean over the mode's tasks of the fraction of
    ours' training batches with L_C > 0 (``None`` where no task has one).
    ``apart``: the apart near-miss kinds per method, mode, skill and kind
    (:func:`~lfd_drake.experiments.monitoring_kinds.apart_summary`).
    """
    task_names = [t["task"] for t in tasks]
    mode_of = {t["task"]: t["mode"] for t in tasks}
    seed_set = {int(s) for s in seeds}
    by_key: dict[tuple[str, str], dict[int, dict[str, Any]]] = {}
    for r in records:
        if r.get("error") or r["task"] not in mode_of or r["method"] not in methods:
            continue
        if int(r["seed"]) not in seed_set:
            continue
        by_key.setdefault((r["task"], r["method"]), {})[int(r["seed"])] = r

    fields = {"normal": "accuracy", "optimal": "optimal_accuracy"}
    per_task: dict[str, dict[str, Any]] = {}
    for t in task_names:
        per_task[t] = {}
        for m in methods:
            runs = by_key.get((t, m))
            if not runs:
                continue
            rs = [runs[s] for s in sorted(runs)]
            entry: dict[str, Any] = {
                k: mean_std([r[f] for r in rs]) for k, f in fields.items()
            }
            for f in (
                "positive_accuracy",
                "near_miss_accuracy",
                *VERDICT_FIELDS,
                "train_seconds",
                "seconds",
                "n_states",
                "contrastive_active_fraction",
            ):
                entry[f] = mean_std([r.get(f) for r in rs])["mean"]
            entry["per_kind"] = pool_kinds(rs, "per_kind")
            entry["apart"] = pool_kinds(rs, "apart")
            per_task[t][m] = entry

    table: dict[str, dict[str, Any]] = {}
    seed_means: dict[tuple[str, str], dict[str, tuple[set, dict[int, float]]]] = {}
    for m in methods:
        table[m] = {}
        for mode in MODES:
            mode_tasks = [
                t for t in task_names if mode_of[t] == mode and m in per_task[t]
            ]
            if not mode_tasks:
                continue
            cell: dict[str, Any] = {}
            for k, f in fields.items():
                task_means = [per_task[t][m][k]["mean"] for t in mode_tasks]
                per_seed: dict[int, list[float]] = {}
                for t in mode_tasks:
                    for s, r in by_key[(t, m)].items():
                        per_seed.setdefault(s, []).append(float(r[f]))
                seed_avgs = [float(np.mean(v)) for v in per_seed.values()]
                cell[k] = {
                    "mean": float(np.mean(task_means)),
                    "std": float(np.std(seed_avgs)),
                    "n_tasks": len(mode_tasks),
                    "n_seeds": len(seed_avgs),
                }
                complete = {
                    s: float(np.mean(v))
                    for s, v in per_seed.items()
                    if len(v) == len(mode_tasks)
                }
                seed_means.setdefault((mode, k), {})[m] = (set(mode_tasks), complete)
            active = [
                per_task[t][m]["contrastive_active_fraction"]
                for t in mode_tasks
                if per_task[t][m]["contrastive_active_fraction"] is not None
            ]
            cell["contrastive_active"] = float(np.mean(active)) if active else None
            table[m][mode] = cell
    _paired_tests(table, seed_means, list(methods))
    return {
        "methods": list(methods),
        "seeds": sorted(seed_set),
        "tasks": list(tasks),
        "per_task": per_task,
        "table_6_1": table,
        "apart": apart_summary(per_task, tasks, methods),
    }


def _paired_tests(
    table: dict[str, dict[str, Any]],
    seed_means: dict[tuple[str, str], dict[str, tuple[set, dict[int, float]]]],
    methods: list[str],
) -> None:
    """Adds ``p`` to each method's cells but the first's (the reference, ours):
    the two-sided paired t-test over the seeds both have on every task of the
    mode, on the seed's task average (None with fewer than 3 such seeds or on
    other tasks)."""
    from scipy import stats

    ref = methods[0]
    for (mode, k), by_method in seed_means.items():
        if ref not in by_method:
            continue
        ref_tasks, ref_means = by_method[ref]
        for m, (tasks, means) in by_method.items():
            if m == ref:
                continue
            seeds = sorted(set(ref_means) & set(means))
            p = None
            if tasks == ref_tasks and len(seeds) >= 3:
                a = [ref_means[s] for s in seeds]
                b = [means[s] for s in seeds]
                same = np.allclose(a, b)  # identical runs: no difference to test
                p = 1.0 if same else float(stats.ttest_rel(a, b).pvalue)
            table[m][mode][k]["p"] = p
            table[m][mode][k]["p_against"] = ref


def format_tables(summary: dict[str, Any]) -> str:
    """Table 6.1 (methods x {normal, optimal} x {keyframe, continuous}, accuracies in
    % as mean ± std), the fraction of ours' training batches whose contrastive
    hinge acted (where a method has one) and the per-task table, as plain text."""
    methods = summary["methods"]
    table = summary["table_6_1"]
    n_seeds = len(summary["seeds"])
    rows = [
        ["method", "normal threshold", "", "optimal threshold", ""],
        ["", "keyframe", "continuous", "keyframe", "continuous"],
    ]
    for m in methods:
        cells = [m]
        for k in ("normal", "optimal"):
            for mode in MODES:
                cell = table.get(m, {}).get(mode, {}).get(k)
                text = pct(cell)
                if cell is not None and cell.get("p") is not None:
                    text += f" (p {cell['p']:.2g})"
                cells.append(text)
        rows.append(cells)
    out = [
        "Table 6.1: monitoring accuracy (%) averaged over the tasks of each mode; "
        f"± std over {n_seeds} seed(s) of the task average; p: paired t-test over "
        f"seeds against {methods[0]}",
        *text_grid(rows, 2),
    ]
    active = [
        (m, mode, table[m][mode]["contrastive_active"])
        for m in methods
        for mode in MODES
        if table.get(m, {}).get(mode, {}).get("contrastive_active") is not None
    ]
    if active:
        out.append(
            "Training batches with L_C > 0 (contrastive hinge active), mean over "
            "tasks and seeds: "
            + ", ".join(f"{m} {mode} {100 * v:.1f} %" for m, mode, v in active)
        )
    out += ["", "Per task: accuracy (%) mean ± std over seeds (n = seeds)"]
    rows = [
        ["task", "method", "normal", "optimal", "n", "pos acc", "nm acc", "L_C>0 %"]
    ]
    for t in summary["tasks"]:
        for m in methods:
            e = summary["per_task"].get(t["task"], {}).get(m)
            if e is None:
                continue
            rows.append(
                [
                    t["task"],
                    m,
                    pct(e["normal"]),
                    pct(e["optimal"]),
                    str(e["normal"]["n"]),
                    "-"
                    if e["positive_accuracy"] is None
                    else f"{100 * e['positive_accuracy']:.1f}",
                    "-"
                    if e["near_miss_accuracy"] is None
                    else f"{100 * e['near_miss_accuracy']:.1f}",
                    "-"
                    if e.get("contrastive_active_fraction") is None
                    else f"{100 * e['contrastive_active_fraction']:.1f}",
                ]
            )
    out += text_grid(rows, 1)
    out += format_kind_tables(summary)
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------- plots


def _method_colors(methods: Sequence[str]) -> dict[str, Any]:
    import matplotlib

    cmap = matplotlib.colormaps["tab10"]
    return {m: cmap(i % 10) for i, m in enumerate(methods)}


def _display(method: str) -> str:
    base, variant = parse_method(method)
    if variant is None:
        return {"ours": "Ours", "pca": "PCA", "umap": "UMAP"}[base]
    return f"Ours ({ABLATION_LABELS.get(variant, variant)})"


def plot_task_bars(summary: dict[str, Any], path: Path, threshold: str) -> None:
    """Figures 6.1 / 6.2: per-task accuracy bars (mean, std error bars) of the
    non-ablation methods, keyframe tasks left and continuous tasks right."""
    from matplotlib.figure import Figure

    methods = [m for m in summary["methods"] if ":" not in m] or summary["methods"]
    colors = _method_colors(methods)
    panels = [
        (mode, [t for t in summary["tasks"] if t["mode"] == mode]) for mode in MODES
    ]
    panels = [(mode, ts) for mode, ts in panels if ts]
    widths = [max(len(ts), 1.5) for _, ts in panels]
    fig = Figure(
        figsize=(2.0 + 0.9 * sum(widths) * max(1, len(methods) / 3), 4.2),
        layout="constrained",
    )
    axes = fig.subplots(1, len(panels), squeeze=False, width_ratios=widths)[0]
    w = 0.8 / len(methods)
    for ax, (mode, ts) in zip(axes, panels, strict=True):
        x = np.arange(len(ts))
        for j, m in enumerate(methods):
            means, stds = [], []
            for t in ts:
                e = summary["per_task"].get(t["task"], {}).get(m)
                st = e[threshold] if e else None
                means.append(100 * st["mean"] if st and st["mean"] is not None else 0)
                stds.append(100 * st["std"] if st and st["std"] is not None else 0)
            ax.bar(
                x - 0.4 + w * (j + 0.5),
                means,
                w,
                yerr=stds,
                capsize=2,
                color=colors[m],
                label=_display(m),
            )
        ax.set_xticks(x, [f"{t['object']}\n{t['skill']}" for t in ts], fontsize=8)
        ax.set_ylim(0, 105)
        ax.set_title(mode.capitalize())
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel(f"accuracy (%), {threshold} threshold")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(
        handles, labels, loc="outside lower center", ncols=len(methods), fontsize=8
    )
    n = len(summary["seeds"])
    fig.suptitle(f"Monitoring accuracy, {threshold} threshold ({n} seeds)")
    save_figure(fig, path)


def plot_ablation(summary: dict[str, Any], path: Path) -> None:
    """Figure 6.4: average accuracy of the normal model and its ablation variants per
    mode (normal threshold solid, optimal threshold hatched; std error bars)."""
    from matplotlib.figure import Figure

    table = summary["table_6_1"]
    variants = ["ours"] + [m for m in summary["methods"] if m.startswith("ours:")]
    panels = [
        (mode, [m for m in variants if mode in table.get(m, {})]) for mode in MODES
    ]
    panels = [(mode, ms) for mode, ms in panels if ms]
    if not panels:
        return
    fig = Figure(
        figsize=(2.0 + 1.3 * sum(len(ms) for _, ms in panels), 4.6),
        layout="constrained",
    )
    axes = fig.subplots(
        1, len(panels), squeeze=False, width_ratios=[len(ms) for _, ms in panels]
    )[0]
    for ax, (mode, ms) in zip(axes, panels, strict=True):
        x = np.arange(len(ms))
        for k, (thr, style) in enumerate(
            (("normal", {}), ("optimal", {"hatch": "//", "alpha": 0.6}))
        ):
            cells = [table[m][mode][thr] for m in ms]
            ax.bar(
                x - 0.2 + 0.4 * k,
                [100 * c["mean"] for c in cells],
                0.4,
                yerr=[100 * c["std"] for c in cells],
                capsize=2,
                color="tab:blue" if thr == "normal" else "tab:orange",
                label=f"{thr} threshold",
                **style,
            )
        labels = [
            ABLATION_LABELS.get(parse_method(m)[1] or "normal", m).replace(
                " + ", "\n+ "
            )
            for m in ms
        ]
        ax.set_xticks(x, labels, fontsize=8, rotation=20)
        ax.set_ylim(0, 105)
        ax.set_title(mode.capitalize())
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylabel("average accuracy (%)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=2, fontsize=8)
    fig.suptitle("Ablation study (average over tasks)")
    save_figure(fig, path)


def _latent_job(
    task: TaskData, method: str, seed: int, settings: MonitoringSettings
) -> dict[str, Any]:
    """Fit ``method`` with a 2-D latent on the training split of (task, seed) and
    encode every positive demo of the task (for Figure 6.5)."""
    with single_thread():
        s2 = dc.replace(settings, latent_dim=2)
        split = split_indices(
            len(task.positives), len(task.near_misses), seed, task.name
        )
        train = [task.positives[i] for i in split["train"]]
        val = [task.positives[i] for i in split["val"]]
        rep = new_representation(
            method, task.mode, derived_seed(seed, task.name, 2), s2
        )
        # Only the final goal HMM can fail here, after the representation is fitted;
        # the plot needs the representation only.
        with contextlib.suppress(ValueError, RuntimeError):
            fit_representation(rep, train, val, derived_seed(seed, task.name, 3), s2)
        zs = rep.transform_demos(task.positives)
        zn = rep.transform_demos(task.near_misses) if task.near_misses else []
    return {"task": task.name, "method": method, "latents": zs, "near_misses": zn}


def plot_latent(
    tasks: Sequence[TaskData],
    methods: Sequence[str],
    seed: int,
    settings: MonitoringSettings,
    path: Path,
    execution: dict[str, Any] | None = None,
) -> None:
    """Figure 6.5: 2-D latents of the open tasks (keyframe ones if any), one column
    per method and two rows per task: every positive frame coloured by the frame's
    normalised position in its demonstration (0 first, 1 last), and every frame of
    the positives and the near-misses coloured by outcome (each demo's last frame
    drawn larger). Each method is trained with latent size 2 on the training demos
    of ``seed``'s split. ``execution``: ``backend`` / ``workers`` / ``address`` of
    :func:`lfd_drake.execution.run_jobs` (default serial)."""
    from matplotlib.figure import Figure

    chosen = [t for t in tasks if t.skill == "open" and t.mode == "keyframe"]
    chosen = chosen or [t for t in tasks if t.skill == "open"] or list(tasks[:1])
    base = [m for m in methods if ":" not in m] or list(methods[:1])
    work = [(t, m) for t in chosen for m in base]
    results = run_jobs(
        [
            Job(
                f"latent/{t.name}/{m}",
                _latent_job,
                dict(task=t, method=m, seed=seed, settings=settings),
                seed=seed,
            )
            for t, m in work
        ],
        **(execution or {}),
    )
    for r in results:
        if not r.ok:
            raise RuntimeError(f"latent plot: job {r.key} failed: {r.error}")
    got = {(r.value["task"], r.value["method"]): r.value for r in results}
    fig = Figure(
        figsize=(3.2 * len(base) + 1.2, 6.0 * len(chosen) + 0.6), layout="constrained"
    )
    axes = fig.subplots(2 * len(chosen), len(base), squeeze=False)
    sc = None
    for i, t in enumerate(chosen):
        for j, m in enumerate(base):
            zs, zn = got[(t.name, m)]["latents"], got[(t.name, m)]["near_misses"]
            ax, ax_out = axes[2 * i, j], axes[2 * i + 1, j]
            z = np.concatenate(zs, axis=0)
            pos = np.concatenate(
                [np.linspace(0.0, 1.0, len(zi)) if len(zi) > 1 else [1.0] for zi in zs]
            )
            sc = ax.scatter(
                z[:, 0], z[:, 1], c=pos, cmap="viridis", s=8, vmin=0, vmax=1
            )
            for group, colour, label in (
                (zs, "tab:blue", "success"),
                (zn, "tab:red", "near-miss"),
            ):
                if not len(group):
                    continue
                zg = np.concatenate(group, axis=0)
                ax_out.scatter(zg[:, 0], zg[:, 1], s=5, c=colour, alpha=0.35)
                last = np.stack([g[-1] for g in group])
                ax_out.scatter(
                    last[:, 0],
                    last[:, 1],
                    s=28,
                    c=colour,
                    edgecolors="k",
                    linewidths=0.4,
                    label=f"{label} (last frame)",
                )
            for a in (ax, ax_out):
                a.set_xticks([])
                a.set_yticks([])
            if i == 0:
                ax.set_title(_display(m))
            if j == 0:
                ax.set_ylabel(f"{t.name}\nby position", fontsize=8)
                ax_out.set_ylabel(f"{t.name}\nby outcome", fontsize=8)
                ax_out.legend(fontsize=6, loc="best")
    if sc is not None:
        fig.colorbar(sc, ax=axes, label="position in demonstration", shrink=0.8)
    fig.suptitle(f"2-D latent space, seed {seed}")
    save_figure(fig, path)
