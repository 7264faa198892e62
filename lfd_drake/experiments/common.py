"""What the experiments share: seeds, result files, summaries, tables and figures.

Drake-free and cheap to import (numpy only; matplotlib figures come in built).

- **Seeds.** :func:`seed_stream` / :func:`derived_seed` (defined with the split in
  :mod:`lfd_drake.learning.pipeline_settings`, available here too) and
  :func:`resolve_seeds`, which turns ``--seeds N --first-seed S`` (or a list) into
  the sorted seeds.
- **Result files** (``OUT/results.jsonl``: one JSON object per line, appended and
  fsync-ed as each job ends, so a killed run loses at most the line being
  written): :func:`append_line`, :func:`parse_lines` (complete lines only; reports
  a torn or foreign line), :func:`rewrite_lines` (atomic), :func:`dumps` /
  :func:`json_safe` (NaN / inf become ``null``, numpy scalars plain numbers), and
  :func:`out_lock` (one run per OUT).
- **Summaries and output.** :func:`mean_std`, :func:`pct`, :func:`text_grid`
  (plain-text tables) and :func:`save_figure` (PNG written atomically; it lives in
  :mod:`lfd_drake.fileio`).
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lfd_drake.fileio import atomic_write_text, exclusive_lock, save_figure
from lfd_drake.learning.pipeline_settings import derived_seed, seed_stream

__all__ = [
    "append_line",
    "derived_seed",
    "dumps",
    "json_safe",
    "mean_std",
    "out_lock",
    "parse_lines",
    "pct",
    "resolve_seeds",
    "rewrite_lines",
    "save_figure",
    "seed_stream",
    "text_grid",
]

# --------------------------------------------------------------------------- seeds


def resolve_seeds(seeds: int | Sequence[int], first_seed: int = 0) -> list[int]:
    """``seeds`` seeds from ``first_seed`` (an int), or the given ones sorted."""
    if isinstance(seeds, (int, np.integer)):
        if seeds < 1:
            raise ValueError(f"seeds must be >= 1, got {seeds}")
        out = list(range(int(first_seed), int(first_seed) + int(seeds)))
    else:
        out = sorted({int(s) for s in seeds})
    if not out or out[0] < 0:
        raise ValueError(f"seeds must be non-negative, got {seeds}")
    return out


# --------------------------------------------------------------------------- files


def json_safe(obj: Any) -> Any:
    """``obj`` with numpy values as plain ones and non-finite floats as ``None``."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dumps(rec: dict[str, Any]) -> str:
    """One record as a single JSON line (keys sorted, no NaN)."""
    return json.dumps(json_safe(rec), sort_keys=True, allow_nan=False)


def parse_lines(
    path: Path, keys: Iterable[str] = ("task", "method", "seed")
) -> tuple[list[dict[str, Any]], bool]:
    """The complete, parseable JSON-object lines of ``path`` that have all ``keys``;
    and whether anything else (a torn last line, garbage) was found."""
    if not path.exists():
        return [], False
    need = set(keys)
    pieces = path.read_bytes().split(b"\n")
    damaged = bool(pieces[-1].strip())  # no trailing newline: torn last line
    recs = []
    for line in pieces[:-1]:
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except (json.JSONDecodeError, UnicodeDecodeError):
            damaged = True
            continue
        if isinstance(rec, dict) and need <= set(rec):
            recs.append(rec)
        else:
            damaged = True
    return recs, damaged


def rewrite_lines(path: Path, recs: Sequence[dict[str, Any]]) -> None:
    """Replace ``path`` atomically by these records, one line each."""
    atomic_write_text(path, "".join(dumps(r) + "\n" for r in recs))


def append_line(path: Path, rec: dict[str, Any]) -> None:
    """Append one complete JSON line, flushed and fsync-ed."""
    line = (dumps(rec) + "\n").encode("utf-8")
    with open(path, "ab") as f:
        f.write(line)
        f.flush()
        os.fsync(f.fileno())


@contextlib.contextmanager
def out_lock(out: Path, experiment: str) -> Iterator[None]:
    """Exclusive lock on OUT (``OUT/.{experiment}.lock``): two runs of the same
    experiment must not append to the same results. Raises
    :class:`~lfd_drake.fileio.LockedError` (a ``RuntimeError``)."""
    busy = f"{out}: another {experiment} run is using it"
    with exclusive_lock(out / f".{experiment}.lock", busy):
        yield


# --------------------------------------------------------------------------- output


def mean_std(values: Iterable[float | None]) -> dict[str, Any]:
    """``{"mean", "std", "n"}`` of the values that are not ``None`` (population
    std; ``None`` mean and std when there are none)."""
    v = np.asarray([x for x in values if x is not None], dtype=np.float64)
    if v.size == 0:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": float(v.mean()), "std": float(v.std()), "n": int(v.size)}


def pct(stat: dict[str, Any] | None, std: bool = True) -> str:
    """A :func:`mean_std` of fractions as ``"mean ± std"`` in % (``"mean"`` with
    ``std=False``), or ``"-"``."""
    if not stat or stat.get("mean") is None:
        return "-"
    if not std:
        return f"{100 * stat['mean']:.1f}"
    return f"{100 * stat['mean']:.1f} ± {100 * (stat.get('std') or 0.0):.1f}"


def text_grid(rows: Sequence[Sequence[str]], header_rows: int) -> list[str]:
    """Rows of cells as aligned text lines, a dashed rule after ``header_rows``."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = [
        "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
        for r in rows
    ]
    lines.insert(header_rows, "  ".join("-" * w for w in widths))
    return lines
