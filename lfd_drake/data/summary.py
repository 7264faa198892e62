"""The dataset table (like the thesis's Table 5.1): one row per set file.

:func:`summarize` reads every demo whole (which verifies the stored checksums, so a
damaged demo is reported) and counts attributes, frames and no-observation flags;
:func:`format_summary_table` prints the rows (``lfd-drake dataset summary DIR``).
"""

from __future__ import annotations

import dataclasses as dc
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.data.format import LABELS, DatasetFileError, report_problem
from lfd_drake.data.load import iter_set_files
from lfd_drake.data.store import check_demo, demo_groups, read_demo_meta

__all__ = ["HUMAN_TEACHER", "SetSummary", "format_summary_table", "summarize"]

#: ``teacher`` of a demonstration given by a person (``lfd-drake teach``).
HUMAN_TEACHER = "human"


def _teacher_of(meta: dict[str, Any]) -> tuple[str, str | None]:
    """The teacher to count and, for a human demo, the person's name."""
    if meta["teacher"] != HUMAN_TEACHER:
        return meta["teacher"], None
    params = meta.get("params")
    name = params.get("teacher_name") if isinstance(params, dict) else None
    name = str(name) if name else "unnamed"
    return f"{HUMAN_TEACHER}:{name}", name


@dc.dataclass
class SetSummary:
    """One row of the dataset table (one set file), all derived from the file.

    Attributes:
        object, skill, mode: the set.
        file: its file name.
        n_positive, n_near_miss: demos by intended label.
        n_teachers: distinct teachers (each person of the human demos counts as
            one: ``human:NAME``, the name from ``params["teacher_name"]``).
        frames_mean, frames_min, frames_max: frames per demo (T, all frames).
        no_observation_fraction: of all frames, those without an observation.
        near_miss_kinds: sorted distinct kinds among the near-misses.
        label_agreement: fraction of demos whose physics outcome matched their
            label (NaN for an empty set).
        n_errors: demos of this file that could not be read (not counted above).
        n_human: demos given by a person (``teacher == "human"``, ``lfd-drake
            teach``), counted in the positives / near-misses above too.
        human_teachers: sorted names of those persons.
    """

    object: str
    skill: str
    mode: str
    file: str
    n_positive: int
    n_near_miss: int
    n_teachers: int
    frames_mean: float
    frames_min: int
    frames_max: int
    no_observation_fraction: float
    near_miss_kinds: list[str]
    label_agreement: float
    n_errors: int = 0
    n_human: int = 0
    human_teachers: list[str] = dc.field(default_factory=list)

    @property
    def counts(self) -> str:
        """``"40+40"``: positives + near-misses, as in Table 5.1."""
        return f"{self.n_positive}+{self.n_near_miss}"

    @property
    def n_demos(self) -> int:
        return self.n_positive + self.n_near_miss

    def to_dict(self) -> dict[str, Any]:
        """Fields plus ``counts``; NaN becomes None (valid JSON)."""
        d = dc.asdict(self)
        d["counts"] = self.counts
        for k, v in d.items():
            if isinstance(v, float) and not math.isfinite(v):
                d[k] = None
        return d


def summarize(
    directory: str | os.PathLike[str],
    *,
    strict: bool = False,
    errors: list[DatasetFileError] | None = None,
) -> list[SetSummary]:
    """One :class:`SetSummary` per set file under ``directory`` (Table 5.1 order).

    Reads every demo whole (:func:`~lfd_drake.data.store.check_demo`: a damaged one
    is reported, not counted); the rows count attributes, frames and no-observation
    flags. Problems are reported as in :func:`load_dataset`.
    """
    rows = []
    for path, f, key in iter_set_files(Path(directory), strict=strict, errors=errors):
        labels: list[str] = []
        teachers: set[str] = set()
        kinds: set[str] = set()
        frames: list[int] = []
        agree: list[bool] = []
        humans: list[str] = []
        n_nobs = 0
        n_err = 0
        try:
            groups = demo_groups(path, f)
        except DatasetFileError as e:
            report_problem(e, strict=strict, errors=errors)
            groups = {}
            n_err += 1
        for i, name in groups.items():
            try:
                check_demo(path, f, name)
                g = f[name]
                meta = read_demo_meta(g)
                if meta["demo_index"] != i:
                    raise ValueError("attribute demo_index does not match the name")
                if meta["label"] not in LABELS:
                    raise ValueError(f"bad label {meta['label']!r}")
                T = int(g["time"].shape[0])
                nobs = int(np.count_nonzero(g["no_observation"][()]))
            except DatasetFileError as e:
                n_err += 1
                report_problem(e, strict=strict, errors=errors)
                continue
            except Exception as e:
                n_err += 1
                report_problem(
                    DatasetFileError(path, f"{type(e).__name__}: {e}", group=name),
                    strict=strict,
                    errors=errors,
                )
                continue
            labels.append(meta["label"])
            teacher, person = _teacher_of(meta)
            teachers.add(teacher)
            if person is not None:
                humans.append(person)
            if meta["label"] == "near_miss":
                kinds.add(meta["near_miss_kind"])
            frames.append(T)
            n_nobs += nobs
            agree.append(meta["label_agrees"])
        n = len(frames)
        rows.append(
            SetSummary(
                object=key[0],
                skill=key[1],
                mode=key[2],
                file=path.name,
                n_positive=labels.count("positive"),
                n_near_miss=labels.count("near_miss"),
                n_teachers=len(teachers),
                frames_mean=float(np.mean(frames)) if n else math.nan,
                frames_min=min(frames) if n else 0,
                frames_max=max(frames) if n else 0,
                no_observation_fraction=n_nobs / sum(frames) if n else math.nan,
                near_miss_kinds=sorted(kinds),
                label_agreement=float(np.mean(agree)) if n else math.nan,
                n_errors=n_err,
                n_human=len(humans),
                human_teachers=sorted(set(humans)),
            )
        )
    return rows


def format_summary_table(rows: Sequence[SetSummary]) -> str:
    """A plain-text table of :func:`summarize` rows, one line per set."""
    header = (
        "mode",
        "object",
        "skill",
        "pos+nm",
        "teachers",
        "frames mean (min-max)",
        "no-obs",
        "agree",
        "near-miss kinds",
    )

    def pct(x: float) -> str:
        return "-" if not math.isfinite(x) else f"{100 * x:.0f}%"

    body = [
        (
            r.mode,
            r.object,
            r.skill,
            r.counts + (f" ({r.n_errors} unreadable)" if r.n_errors else ""),
            str(r.n_teachers)
            + (f" (human: {', '.join(r.human_teachers)})" if r.n_human else ""),
            "-"
            if not r.n_demos
            else f"{r.frames_mean:.1f} ({r.frames_min}-{r.frames_max})",
            pct(r.no_observation_fraction),
            pct(r.label_agreement),
            ", ".join(r.near_miss_kinds) or "-",
        )
        for r in rows
    ]
    widths = [max(len(c[i]) for c in [header, *body]) for i in range(len(header))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()
        for cells in [header, *body]
    ]
    lines.insert(1, "  ".join("-" * w for w in widths))
    if not rows:
        lines.append("(no demonstration sets)")
    return "\n".join(lines)
