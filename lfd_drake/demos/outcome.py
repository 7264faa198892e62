"""Outcomes: a demonstration labelled by physics, and whether that fits its intent.

:func:`OutcomeOf` labels an episode from the ground truth (:func:`LabelOutcome`:
the final lid angle or drawer opening against :func:`SuccessThreshold`, and how far
the object moved); :func:`Mismatch` says why a recording disagrees with its plan's
intent (a "positive" that fails, a "near-miss" that succeeds or that never got
close), and :class:`DemonstrationError` is raised when every re-draw did.

Ground truth (lid angle, box pose) is for labelling only: nothing that learns may
read it.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from lfd_drake.demos.episode import EpisodeResult
from lfd_drake.demos.near_misses import NearMissKinds
from lfd_drake.demos.plans import NEAR_MISS, POSITIVE, DemoPlan
from lfd_drake.sim.scripted import DrawerGeometry, GeometryOf

#: Open success: final lid angle above this [rad] (vertical is about 1.53 rad for
#: the boxes' lids; past it the lid falls open onto its 2.0 rad stop).
OPEN_SUCCESS_ANGLE = 1.5
#: Close success: final lid angle below this [rad].
CLOSE_SUCCESS_ANGLE = 0.15
#: Drawer open success: final opening at least this [m] (of its 0.15 m travel).
DRAWER_OPEN_SUCCESS = 0.08
#: Drawer close success: final opening at most this [m].
DRAWER_CLOSE_SUCCESS = 0.01
#: Pour success: at least this fraction of the pasta pieces inside the container
#: at the end (30 pieces: 24; a scripted pour lands all of them,
#: docs/experiments/pour.md).
POUR_SUCCESS_FRACTION = 0.8
#: A success must leave the box where it was: displacement below this [m].
MAX_DISPLACEMENT = 0.02


class DemonstrationError(RuntimeError):
    """A demonstration kept disagreeing with its intent after every re-draw."""


@dc.dataclass(frozen=True)
class Outcome:
    """The physics' verdict on one run."""

    success: bool
    final_opening: float
    start_opening: float
    max_opening: float
    min_opening: float
    displacement: float

    @property
    def label(self) -> str:
        return POSITIVE if self.success else NEAR_MISS

    def progress(self, skill: str) -> float:
        """How far the lid [rad], drawer [m] or fill fraction moved toward the
        goal at best."""
        if skill in ("open", "pour"):
            return self.max_opening - self.start_opening
        return self.start_opening - self.min_opening


def SuccessThreshold(skill: str, object_name: str | None = None) -> float:
    """The final opening a success must pass: above it for ``open`` and
    ``pour``, below it for ``close``. Lids (and ``object_name=None``):
    :data:`OPEN_SUCCESS_ANGLE` / :data:`CLOSE_SUCCESS_ANGLE` [rad]; drawers:
    :data:`DRAWER_OPEN_SUCCESS` / :data:`DRAWER_CLOSE_SUCCESS` [m]; pour: the fill
    fraction :data:`POUR_SUCCESS_FRACTION` of any container."""
    if skill == "pour":
        return POUR_SUCCESS_FRACTION
    if skill not in ("open", "close"):
        raise ValueError(f"skill must be 'open', 'close' or 'pour', got '{skill}'")
    drawer = object_name is not None and isinstance(
        GeometryOf(object_name), DrawerGeometry
    )
    if drawer:
        return DRAWER_OPEN_SUCCESS if skill == "open" else DRAWER_CLOSE_SUCCESS
    return OPEN_SUCCESS_ANGLE if skill == "open" else CLOSE_SUCCESS_ANGLE


def LabelOutcome(
    skill: str,
    final_opening: float,
    displacement: float,
    object_name: str | None = None,
) -> bool:
    """Success by physics: for ``open`` the final opening above
    :func:`SuccessThreshold` (lids: :data:`OPEN_SUCCESS_ANGLE`), for ``pour`` the
    fill fraction at least :data:`POUR_SUCCESS_FRACTION`, for ``close`` below it
    (lids: :data:`CLOSE_SUCCESS_ANGLE`; a drawer's in metres); and the object
    moved less than :data:`MAX_DISPLACEMENT`."""
    threshold = SuccessThreshold(skill, object_name)
    if skill == "pour":
        ok = final_opening >= threshold
    else:
        ok = final_opening > threshold if skill == "open" else final_opening < threshold
    return bool(ok and displacement < MAX_DISPLACEMENT)


def OutcomeOf(result: EpisodeResult, object_name: str, skill: str) -> Outcome:
    """Labels an :class:`~lfd_drake.demos.episode.EpisodeResult` by physics."""
    log = result.openings[object_name]
    final = result.final_opening[object_name]
    moved = result.object_displacement[object_name]
    return Outcome(
        success=LabelOutcome(skill, final, moved, object_name),
        final_opening=float(final),
        start_opening=float(log[0]) if len(log) else float("nan"),
        max_opening=float(np.max(log)) if len(log) else float(final),
        min_opening=float(np.min(log)) if len(log) else float(final),
        displacement=float(moved),
    )


def Mismatch(plan: DemoPlan, outcome: Outcome) -> str | None:
    """Why a recording disagrees with its plan's intent, or None when it agrees."""
    if plan.skill == "pour":
        what, quantity, unit = "fill", "fill fraction", ""
    elif isinstance(GeometryOf(plan.object_name), DrawerGeometry):
        what, quantity, unit = "drawer", "drawer opening", " m"
    else:
        what, quantity, unit = "lid", "lid opening", " rad"
    if plan.intent == POSITIVE:
        if outcome.success:
            return None
        return (
            f"positive failed: final {plan.skill} {quantity} "
            f"{outcome.final_opening:.3f}{unit}, box moved "
            f"{outcome.displacement * 100:.1f} cm"
        )
    if outcome.success:
        return (
            f"near-miss '{plan.kind}' succeeded: final {quantity} "
            f"{outcome.final_opening:.3f}{unit}"
        )
    need = NearMissKinds(plan.object_name, plan.skill)[plan.kind].min_progress
    got = outcome.progress(plan.skill)
    if got < need:
        return (
            f"near-miss '{plan.kind}' not close enough: {what} moved {got:.3f}"
            f"{unit} toward the goal, wants {need:.3f}"
        )
    return None
