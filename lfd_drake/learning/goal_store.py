"""A trained goal model on disk: a representation and a goal HMM in one directory.

The live monitor of ``lfd-drake teach --goal-model DIR`` reads it
(:func:`LoadGoalModel`); :func:`SaveGoalModel` writes it from what
:func:`lfd_drake.rl.goal.TrainGoalModel` returns. Layout::

    DIR/goal_model.json     {"format": "lfd_drake.goal_model", "version": 1,
                             "representation": FILE, "representation_class": NAME,
                             "goal_hmm": "goal_hmm.pkl", "threshold": float,
                             ... the caller's metadata (object, skill, mode, method)}
    DIR/representation.pt   a ThesisModel (ThesisModel.save), or
    DIR/representation.pkl  a PCA / UMAP baseline (its save)
    DIR/goal_hmm.pkl        the GoalHMM (GoalHMM.save)

The pickles are only for trusted files (as :meth:`GoalHMM.load` says).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.baselines import PcaRepresentation, UmapRepresentation
from lfd_drake.learning.goal_model import GoalHMM
from lfd_drake.learning.representation import ThesisModel

__all__ = ["GOAL_MODEL_FILE", "LoadGoalModel", "SaveGoalModel"]

#: The index file of a goal-model directory.
GOAL_MODEL_FILE = "goal_model.json"
_FORMAT = "lfd_drake.goal_model"
_VERSION = 1
_CLASSES = {
    "ThesisModel": (ThesisModel, "representation.pt"),
    "PcaRepresentation": (PcaRepresentation, "representation.pkl"),
    "UmapRepresentation": (UmapRepresentation, "representation.pkl"),
}


def SaveGoalModel(
    directory: str | os.PathLike[str], representation: Any, hmm: GoalHMM, **meta: Any
) -> Path:
    """Writes ``representation`` and ``hmm`` into ``directory`` (created); ``meta``
    (JSON values: object, skill, mode, method, ...) goes into the index file.
    Returns the index file's path."""
    name = type(representation).__name__
    if name not in _CLASSES:
        raise ValueError(
            f"cannot save a {name} representation (one of {sorted(_CLASSES)})"
        )
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    rep_file = _CLASSES[name][1]
    representation.save(out / rep_file)
    hmm.save(out / "goal_hmm.pkl")
    index = {
        **meta,
        "format": _FORMAT,
        "version": _VERSION,
        "representation": rep_file,
        "representation_class": name,
        "goal_hmm": "goal_hmm.pkl",
        "threshold": float(hmm.threshold_),
    }
    atomic_write_text(out / GOAL_MODEL_FILE, json.dumps(index, indent=2))
    return out / GOAL_MODEL_FILE


def LoadGoalModel(
    directory: str | os.PathLike[str],
) -> tuple[Any, GoalHMM, dict[str, Any]]:
    """``(representation, goal_hmm, index)`` from a directory written by
    :func:`SaveGoalModel`. Raises ``ValueError`` naming the directory when it is not
    one (FileNotFoundError when it or a file is missing)."""
    d = Path(directory)
    index_file = d / GOAL_MODEL_FILE
    if not index_file.exists():
        raise FileNotFoundError(
            f"{d}: not a goal-model directory (no {GOAL_MODEL_FILE})"
        )
    try:
        index = json.loads(index_file.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{index_file}: not JSON ({e})") from None
    if not isinstance(index, dict) or index.get("format") != _FORMAT:
        raise ValueError(f"{index_file}: not a {_FORMAT} index")
    if int(index.get("version", 0)) > _VERSION:
        raise ValueError(
            f"{index_file}: version {index['version']} is newer than {_VERSION}"
        )
    name = index.get("representation_class")
    if name not in _CLASSES:
        raise ValueError(f"{index_file}: unknown representation_class {name!r}")
    representation = _CLASSES[name][0].load(d / index["representation"])
    hmm = GoalHMM.load(d / index["goal_hmm"])
    return representation, hmm, index
