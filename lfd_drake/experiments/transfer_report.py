"""The transfer experiments' summaries, tables and figures (Tables 8.1, 8.2,
Figures 8.2, 8.3, 8.5): :func:`summarize_transfer` compares the accuracies with
and without transfer per pair and limit, :func:`format_transfer_tables` prints
them, :func:`plot_transfer` draws them (matplotlib is imported when it does).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.experiments.common import mean_std, pct, save_figure, text_grid
from lfd_drake.experiments.settings import MODES, SOURCE_FEATURES
from lfd_drake.learning.pipeline import VERDICT_FIELDS
from lfd_drake.learning.transfer import (
    EFFECTS,
    SIGNIFICANCE_TESTS,
    compare_accuracies,
    count_effects,
    detectable_difference,
    format_limit,
    sign_test,
)

__all__ = [
    "FIGURES",
    "format_transfer_tables",
    "limit_key",
    "plot_transfer",
    "record_key",
    "summarize_transfer",
]

FIGURES = {
    "skill": "fig8_2_skill.png",
    "object": "fig8_3_object.png",
    "domain": "fig8_5_domain.png",
}
TABLE_NAMES = {"skill": "Table 8.1", "object": "Table 8.2", "domain": "Figure 8.5"}
TITLES = {
    "skill": "same object - different skill",
    "object": "same skill - different object",
    "domain": "perceptual domain adaptation",
}
#: Record fields whose means :func:`summarize_transfer` reports per cell.
VERDICT_SUMMARY: tuple[str, ...] = (
    "positive_accuracy",
    "near_miss_accuracy",
    *VERDICT_FIELDS,
)


def limit_key(limit: int | None) -> int:
    """A target data limit as a record key (``all`` is 0)."""
    return 0 if limit is None else int(limit)


def record_key(r: dict[str, Any]) -> tuple[str, str, int, int]:
    """``(task, method, seed, limit key)`` of a transfer record."""
    lim = r.get("limit")
    return (r["task"], r["method"], int(r["seed"]), limit_key(lim))


def _cell_effects(cells: Sequence[dict[str, Any]], key: str) -> dict[str, int]:
    """Counts of the effects of the cells' ``key`` tests, and ``untested``: cells
    without one (fewer than 2 seeds on a side)."""
    tested = [c[key] for c in cells if key in c and c[key]["p_value"] is not None]
    return {**count_effects(tested), "untested": len(cells) - len(tested)}


def summarize_transfer(
    records: Sequence[dict[str, Any]],
    setting: str,
    pairs: Sequence[tuple[str, str]],
    modes: dict[str, str],
    limits: Sequence[int | None],
    seeds: Sequence[int],
    test: str = "welch",
    alpha: float = 0.05,
    scratch_method: str = "scratch",
) -> dict[str, Any]:
    """Per pair and limit: accuracy with / without transfer (mean, std over seeds,
    ``ddof = 0``), the test's p-value and the effect; per limit (all modes and each
    mode) the counts of positive / negative / no significant effect, and
    ``untested``: pairs with fewer than 2 seeds (no test). Only seeds with both
    results count (so the comparison stays paired by split).

    Each cell also has the optimal-threshold accuracies (``optimal_with`` /
    ``optimal_without``, thesis 6.1: the best threshold for the test set, so the
    representation's ranking alone) with their ``optimal_test``, and ``verdicts``:
    the mean fractions, with and without transfer, of test positives accepted
    (``positive_accuracy``), of near-misses rejected (``near_miss_accuracy``) and
    the :data:`~lfd_drake.learning.pipeline.VERDICT_FIELDS` (``None`` for
    records written before those fields existed). ``optimal_counts`` counts the
    effects on the optimal-threshold accuracy as ``counts`` does.

    The tests' sensitivity: each tested cell's ``detectable`` is the smallest true
    difference its test would find at 80 % power
    (:func:`~lfd_drake.learning.transfer.detectable_difference`), and
    ``across_pairs`` per limit is the sign test over the pairs' mean differences
    (pairs with a higher / lower mean with transfer, ties, p) with their mean: a
    consistent effect too small for the per-pair tests shows there."""
    seed_set = {int(s) for s in seeds}
    got: dict[tuple[str, str, int, int], dict[str, Any]] = {}
    for r in records:
        if r.get("error") or int(r["seed"]) not in seed_set:
            continue
        got[record_key(r)] = r
    per_pair = []
    for src, tgt in pairs:
        entry: dict[str, Any] = {
            "source": src,
            "target": tgt,
            "mode": modes[tgt],
            "limits": {},
        }
        method = f"{setting}:{src}"
        for lim in limits:
            k = limit_key(lim)
            both = sorted(
                s
                for s in seed_set
                if (tgt, method, s, k) in got and (tgt, scratch_method, s, k) in got
            )
            w = [got[(tgt, method, s, k)] for s in both]
            wo = [got[(tgt, scratch_method, s, k)] for s in both]
            cell: dict[str, Any] = {
                "with": mean_std(r["accuracy"] for r in w),
                "without": mean_std(r["accuracy"] for r in wo),
                "seeds": both,
                "n_target_train": wo[0]["n_target_train"] if both else None,
                # Ranking alone (thesis 6.1's optimal threshold) and the verdicts'
                # reasons: where an effect comes from (representation or threshold).
                "optimal_with": mean_std(r.get("optimal_accuracy") for r in w),
                "optimal_without": mean_std(r.get("optimal_accuracy") for r in wo),
                "verdicts": {
                    f: {
                        "with": mean_std(r.get(f) for r in w)["mean"],
                        "without": mean_std(r.get(f) for r in wo)["mean"],
                    }
                    for f in VERDICT_SUMMARY
                },
            }
            if both:
                acc_w, acc_wo = [r["accuracy"] for r in w], [r["accuracy"] for r in wo]
                cell["test"] = compare_accuracies(acc_w, acc_wo, test, alpha).to_dict()
                cell["detectable"] = detectable_difference(acc_w, acc_wo, test, alpha)
                opt_w = [r.get("optimal_accuracy") for r in w]
                opt_wo = [r.get("optimal_accuracy") for r in wo]
                if None not in opt_w and None not in opt_wo:
                    cell["optimal_test"] = compare_accuracies(
                        opt_w, opt_wo, test, alpha
                    ).to_dict()
            entry["limits"][format_limit(lim)] = cell
        per_pair.append(entry)
    across: dict[str, dict[str, Any]] = {}
    for lim in limits:
        name = format_limit(lim)
        diffs = [
            p["limits"][name]["test"]["diff"]
            for p in per_pair
            if "test" in p["limits"][name]
        ]
        across[name] = {
            **sign_test(diffs),
            "mean_difference": float(np.mean(diffs)) if diffs else None,
        }
    counts: dict[str, dict[str, dict[str, int]]] = {"all": {}}
    optimal_counts: dict[str, dict[str, dict[str, int]]] = {}
    for mode in MODES:
        if any(p["mode"] == mode for p in per_pair):
            counts[mode] = {}
    for lim in limits:
        name = format_limit(lim)
        for group in counts:
            cells = [p["limits"][name] for p in per_pair if group in ("all", p["mode"])]
            counts[group][name] = _cell_effects(cells, "test")
            optimal_counts.setdefault(group, {})[name] = _cell_effects(
                cells, "optimal_test"
            )
    return {
        "setting": setting,
        "title": TITLES[setting],
        "test": test,
        "test_name": SIGNIFICANCE_TESTS[test],
        "alpha": alpha,
        "limits": [format_limit(x) for x in limits],
        "seeds": sorted(seed_set),
        "pairs": per_pair,
        "counts": counts,
        "optimal_counts": optimal_counts,
        "across_pairs": across,
    }


def _short(task: str) -> str:
    return task.rsplit("_", 1)[0]


def _pair_label(summary: dict[str, Any], p: dict[str, Any]) -> str:
    if summary["setting"] == "domain":
        return f"{_short(p['target'])}: {SOURCE_FEATURES} -> {summary.get('features')}"
    return f"{_short(p['source'])} -> {_short(p['target'])}"


def _change(v: dict[str, Any] | None) -> str:
    """``"without -> with"`` in % (rounded), or ``"-"``."""
    if not v or v.get("with") is None or v.get("without") is None:
        return "-"
    return f"{100 * v['without']:.0f} -> {100 * v['with']:.0f}"


def _points(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def _across_pairs_lines(summary: dict[str, Any]) -> list[str]:
    """The sign test over the pairs' mean differences, per limit (older summaries
    have none: no lines)."""
    across = summary.get("across_pairs")
    if not across:
        return []
    limits = summary["limits"]
    rows = [["across pairs", *limits]]
    for key, label in (
        ("higher", "higher with transfer"),
        ("lower", "lower"),
        ("ties", "ties"),
    ):
        rows.append([label, *(str(across[lim][key]) for lim in limits)])
    means = [_points(across[lim]["mean_difference"]) for lim in limits]
    rows.append(["mean difference", *means])
    ps = [across[lim]["p_value"] for lim in limits]
    rows.append(["sign test p", *("-" if p is None else f"{p:.4f}" for p in ps)])
    return [
        "",
        "Across pairs: pairs whose mean accuracy is higher / lower with transfer, "
        "the mean of their differences (points) and the sign test's p:",
        *text_grid(rows, 1),
    ]


def format_transfer_tables(summary: dict[str, Any]) -> str:
    """Table 8.1 / 8.2 (effect counts per limit, per mode group; the same counts on
    the optimal-threshold accuracy) and the per-pair table (accuracy % with /
    without, difference, p, effect, optimal-threshold accuracies, positives
    accepted and near-misses rejected), as plain text."""
    setting = summary["setting"]
    limits = summary["limits"]
    n_seeds = len(summary["seeds"])
    out = [
        f"{TABLE_NAMES[setting]} ({summary['title']}): pairs by effect of transfer "
        f"on monitoring accuracy; {summary['test_name']}, p < {summary['alpha']}, "
        f"over up to {n_seeds} seed(s)"
    ]
    label = {
        "positive": "Positive transfer",
        "negative": "Negative transfer",
        "none": "No significant effect",
    }
    for group, by_lim in summary["counts"].items():
        rows = [[f"data limit ({group} modes)" if group == "all" else group, *limits]]
        for eff in EFFECTS:
            rows.append([label[eff], *(str(by_lim[lim][eff]) for lim in limits)])
        if any(by_lim[lim].get("untested") for lim in limits):
            rows.append(
                [
                    "Untested (< 2 seeds)",
                    *(str(by_lim[lim].get("untested", 0)) for lim in limits),
                ]
            )
        out += ["", *text_grid(rows, 1)]
    opt_counts = summary.get("optimal_counts", {}).get("all")
    if opt_counts:
        rows = [["optimal threshold (all modes)", *limits]]
        for eff in EFFECTS:
            rows.append([label[eff], *(str(opt_counts[lim][eff]) for lim in limits)])
        out += [
            "",
            "The same counts on the optimal-threshold accuracy (the test set's best "
            "threshold: the representation's ranking alone, thesis 6.1):",
            *text_grid(rows, 1),
        ]
    out += _across_pairs_lines(summary)
    out += [
        "",
        "Per pair: accuracy (%) mean ± std over seeds; detect: the smallest "
        "difference (points) the test finds at 80 % power with these seeds; opt: "
        "optimal-threshold accuracy (%), mean; pos / nm: test positives accepted / "
        "near-misses rejected (%), without -> with",
    ]
    rows = [
        [
            "source -> target",
            "mode",
            "limit",
            "n",
            "without",
            "with",
            "diff",
            "p",
            "effect",
            "detect",
            "opt without",
            "opt with",
            "pos",
            "nm",
        ]
    ]
    for p in summary["pairs"]:
        for lim in limits:
            c = p["limits"][lim]
            t = c.get("test")
            rows.append(
                [
                    _pair_label(summary, p),
                    p["mode"],
                    lim,
                    str(c["with"]["n"]),
                    pct(c["without"]),
                    pct(c["with"]),
                    "-" if t is None else f"{100 * t['diff']:+.1f}",
                    "-" if t is None or t["p_value"] is None else f"{t['p_value']:.3f}",
                    "" if t is None or t["effect"] == "none" else t["effect"],
                    _points(c.get("detectable")),
                    pct(c.get("optimal_without"), std=False),
                    pct(c.get("optimal_with"), std=False),
                    _change(c.get("verdicts", {}).get("positive_accuracy")),
                    _change(c.get("verdicts", {}).get("near_miss_accuracy")),
                ]
            )
    out += text_grid(rows, 1)
    return "\n".join(out) + "\n"


def plot_transfer(summary: dict[str, Any], path: Path) -> None:
    """Figures 8.2 / 8.3 / 8.5: one panel per unordered task pair (and mode), the
    two directions in blue and red; light bars without transfer, dark bars with;
    x: target data limits; std error bars; a star marks a significant effect."""
    from matplotlib.figure import Figure

    groups: dict[tuple[str, frozenset[str]], list[dict[str, Any]]] = {}
    for p in summary["pairs"]:
        # Domain: one panel per object (its skills); else per unordered pair.
        names = (
            (p["target"].split("_")[0],)
            if summary["setting"] == "domain"
            else (p["source"], p["target"])
        )
        groups.setdefault((p["mode"], frozenset(names)), []).append(p)
    if not groups:
        return
    keys = sorted(groups, key=lambda k: (MODES.index(k[0]), sorted(k[1])))
    ncol = min(4, len(keys))
    nrow = -(-len(keys) // ncol)
    fig = Figure(figsize=(4.2 * ncol, 3.4 * nrow + 0.6), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False)
    limits = summary["limits"]
    # Seeds per limit (the most any arm of any pair has there): when they differ,
    # each tick says its own.
    n_at = {
        lim: max(
            (
                int(p["limits"][lim][arm]["n"] or 0)
                for p in summary["pairs"]
                for arm in ("with", "without")
            ),
            default=0,
        )
        for lim in limits
    }
    same_n = len(set(n_at.values())) <= 1
    colors = [("#9ecae1", "#08519c"), ("#fcae91", "#a50f15")]
    for ax, key in zip(axes.flat, keys, strict=False):
        ps = sorted(groups[key], key=lambda p: p["target"])
        x = np.arange(len(limits))
        w = 0.8 / (2 * len(ps))
        for j, p in enumerate(ps):
            light, dark = colors[j % 2]
            name = _pair_label(summary, p)
            for k, (arm, col) in enumerate((("without", light), ("with", dark))):
                cells = [p["limits"][lim][arm] for lim in limits]
                ax.bar(
                    x - 0.4 + w * (2 * j + k + 0.5),
                    [100 * (c["mean"] or 0) for c in cells],
                    w,
                    yerr=[100 * (c["std"] or 0) for c in cells],
                    capsize=2,
                    color=col,
                    label=f"{name}, {'transfer' if arm == 'with' else 'no transfer'}",
                )
            # A star over the transfer bar marks a significant effect.
            for i, lim in enumerate(limits):
                t = p["limits"][lim].get("test")
                if t and t["effect"] != "none":
                    c = p["limits"][lim]["with"]
                    ax.text(
                        x[i] - 0.4 + w * (2 * j + 1.5),
                        min(100 * (c["mean"] + c["std"]) + 1, 101),
                        "*",
                        ha="center",
                        fontsize=10,
                    )
        ticks = ["No limit" if lim == "all" else lim for lim in limits]
        if not same_n:
            ticks = [
                f"{t}\n(n={n_at[lim]})" for t, lim in zip(ticks, limits, strict=True)
            ]
        ax.set_xticks(x, ticks)
        ax.set_ylim(0, 105)
        ax.grid(axis="y", alpha=0.3)
        names = sorted({_short(t) for t in key[1]})
        ax.set_title(f"{' / '.join(names)} ({key[0]})", fontsize=9)
        ax.legend(
            fontsize=6,
            loc="upper center",
            bbox_to_anchor=(0.5, -0.1 if same_n else -0.2),
            ncols=2,
        )
    for ax in list(axes.flat)[len(keys) :]:
        ax.set_visible(False)
    for ax in axes[:, 0]:
        ax.set_ylabel("accuracy (%)")
    fig.suptitle(
        f"Transfer, {summary['title']}: accuracy at target data limits "
        + (f"({len(summary['seeds'])} seeds)" if same_n else "(n: seeds per limit)")
    )
    save_figure(fig, path)
