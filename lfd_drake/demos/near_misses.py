"""Near-misses: named ways of almost succeeding, as edits of a teacher's plan.

The thesis (sections 3.2 and 5.2) collects, per object and skill, as many
*near-miss* demonstrations as positives. Here a near-miss is a named transformation
(:class:`NearMissKind`) of the same teacher's nominal plan: of the drawn path knobs
(:class:`~lfd_drake.sim.scripted.LidPathParams`) and of the waypoints built from
them (a :class:`~lfd_drake.demos.plans.PlanDraft`), drawing from the near-miss's
own random stream.

For a lid (:data:`NEAR_MISS_KINDS`) on ``open`` the lid is lifted and dropped back,
held ajar and let go, the finger slips off the lip, or the box is pushed instead of
the lid; on ``close`` the lid is pushed but not past vertical, the finger slides off
the lid's edge, the teacher stops short, or the box is shoved. A drawer has its own
kinds (:data:`DRAWER_NEAR_MISS_KINDS`, picked by :func:`NearMissKinds`): pulled only
part way, the finger slipping up off the handle, or pulled past the stop dragging
the cabinet; pushed part way, slipping over the handle, or shoving the cabinet back.
A pour (:data:`POUR_NEAR_MISS_KINDS`) spills beside the rim, tips too little, tips
too early, or tips and levels again too fast for the pasta to leave the ladle.
"""

from __future__ import annotations

import dataclasses as dc
from collections.abc import Callable

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from lfd_drake.demos.plans import PlanDraft
from lfd_drake.demos.styles import DrawUniform
from lfd_drake.sim.pour import PourPathParams
from lfd_drake.sim.scripted import (
    DrawerGeometry,
    GeometryOf,
    HingedLidGeometry,
    LidPathParams,
)

#: Finger (closed) half-thickness, as in :mod:`lfd_drake.sim.scripted`.
_FINGER_HALF = 0.00875


def _radial(theta: float) -> np.ndarray:
    """Unit vector from the hinge toward the lid's free edge at lid angle theta."""
    return np.array([-np.cos(theta), 0.0, np.sin(theta)])


#: Edits of a near-miss: of the drawn knobs, and of the waypoints built from them.
ParamsEdit = Callable[[LidPathParams, np.random.Generator], LidPathParams]
PathEdit = Callable[
    [PlanDraft, HingedLidGeometry, LidPathParams, np.random.Generator], None
]


@dc.dataclass(frozen=True)
class NearMissKind:
    """A named way of almost succeeding.

    ``params`` edits the teacher's drawn path knobs; ``path`` edits the nominal
    waypoints built from them. Both draw from the near-miss's own stream.
    ``min_progress`` is how far the lid must have moved toward the goal [rad]
    (max angle for open, 2.0 minus the min angle for close) for the recording to
    count as *almost*: one that did not is re-drawn.
    """

    name: str
    skill: str
    description: str
    min_progress: float = 0.0
    params: ParamsEdit | None = None
    path: PathEdit | None = None


@dc.dataclass(frozen=True)
class RedrawSweep:
    """A :data:`ParamsEdit`: the sweep ends at ``sweep_to`` drawn from its range
    (an angle [rad], a drawer's opening [m]) and, with ``t_sweep_scale``, takes
    that many times as long (drawn next)."""

    sweep_to: tuple[float, float]
    t_sweep_scale: tuple[float, float] | None = None

    def __call__(self, p: LidPathParams, rng: np.random.Generator) -> LidPathParams:
        sweep_to = DrawUniform(rng, self.sweep_to)
        if self.t_sweep_scale is None:
            return dc.replace(p, sweep_to=sweep_to)
        scale = DrawUniform(rng, self.t_sweep_scale)
        return dc.replace(p, sweep_to=sweep_to, t_sweep=p.t_sweep * scale)


@dc.dataclass(frozen=True)
class HoldAtSweepEnd:
    """A :data:`PathEdit`: the hand holds still at the sweep's last waypoint for a
    duration [s] drawn from ``seconds``."""

    seconds: tuple[float, float]

    def __call__(
        self, d: PlanDraft, geom: object, p: LidPathParams, rng: np.random.Generator
    ) -> None:
        d.hold(d.indices("sweep")[-1], DrawUniform(rng, self.seconds), "hold")


def _slip(
    d: PlanDraft, start: float, slip_at: float, distance: float, sweep_to: float
) -> None:
    """The finger drifts off the lid radially: fully ``distance`` out by the time
    the path's lid angle reaches ``slip_at`` (from ``start``); it stays off."""
    first = d.indices("sweep")[0]
    for i in range(first, len(d)):
        theta = d.thetas[i]
        if np.isnan(theta):
            theta = sweep_to
        frac = np.clip((theta - start) / (slip_at - start), 0.0, 1.0)
        d.translate(i, distance * frac * _radial(theta))


def _open_slipped_path(d: PlanDraft, geom, p: LidPathParams, rng) -> None:
    sweep_to = 1.8 if p.sweep_to is None else p.sweep_to
    slip_at = DrawUniform(rng, (1.0, 1.4))
    distance = DrawUniform(rng, (0.025, 0.04)) + geom.lid_length * max(
        0.0, 1.0 - p.along
    )
    _slip(d, 0.0, slip_at, distance, sweep_to)


def _open_pushed_box_path(
    d: PlanDraft, geom: HingedLidGeometry, p: LidPathParams, rng
) -> None:
    """Contact too low: the finger meets the front wall, shoves the box, then the
    teacher lifts it, catching the lip a little, and gives up."""
    drop = DrawUniform(rng, (0.035, 0.05))
    push = DrawUniform(rng, (0.03, 0.05))
    lift = DrawUniform(rng, (0.02, 0.04))
    i_app = d.indices("approach")[-1]
    i_con = d.indices("contact")[0]
    app = RigidTransform([0.0, 0.0, -drop]) @ d.poses[i_app]
    to_wall = geom.lid_length * (p.along - 1.0) + geom.front_overhang - 0.002
    con = RigidTransform([to_wall, 0.0, -drop]) @ d.poses[i_con]
    pushed = RigidTransform([push, 0.0, 0.0]) @ con
    lifted = RigidTransform([0.0, 0.0, drop + lift]) @ pushed
    retreat = RigidTransform([-0.08, 0.0, 0.05 + p.retreat_height]) @ lifted
    t_app, t_con = d.times[i_app], d.times[i_con]
    t_push = t_con + p.t_contact * DrawUniform(rng, (1.0, 1.5))
    t_lift = t_push + p.t_sweep * DrawUniform(rng, (0.3, 0.5))
    t_hold = t_lift + DrawUniform(rng, (0.3, 0.8))
    keep = i_app  # waypoints before the approach stay (start, vias)
    for lst in (d.times, d.poses, d.names, d.thetas, d.keys):
        del lst[keep:]
    nan = np.nan
    d.insert(len(d), t_app, app, "approach", nan)
    d.insert(len(d), t_con, con, "contact", nan)
    d.insert(len(d), t_push, pushed, "push", nan)
    d.insert(len(d), t_lift, lifted, "lift", nan)
    d.insert(len(d), t_hold, lifted, "hold", nan)
    d.insert(len(d), t_hold + p.t_retreat, retreat, "retreat", nan)


def _close_slipped_path(d: PlanDraft, geom, p: LidPathParams, rng) -> None:
    sweep_to = 1.2 if p.sweep_to is None else p.sweep_to
    slip_at = DrawUniform(rng, (1.72, 1.85))
    distance = geom.lid_length * (1.0 - p.along) + DrawUniform(rng, (0.03, 0.06))
    _slip(d, geom.max_angle, slip_at, distance, sweep_to)


def _close_pushed_box_path(
    d: PlanDraft, geom: HingedLidGeometry, p: LidPathParams, rng
) -> None:
    """The finger comes down beside the box (O's +y side, toward the robot),
    shoves it sideways, then goes over the open lid and closes it."""
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    y = geom.half_width + _FINGER_HALF + DrawUniform(rng, (0.005, 0.01))
    x = DrawUniform(rng, (-0.03, 0.03))
    z = DrawUniform(rng, (0.06, 0.08))
    push = DrawUniform(rng, (0.035, 0.055))
    top = geom.hinge_z + 0.17
    over = [geom.hinge_x, 0.0, geom.hinge_z + geom.lid_length + 0.1]
    s = p.t_approach / 2.5  # the teacher's pace
    bump = [
        (0.0, [x, y, top], "start"),
        (1.5 * s, [x, y, z], "side_contact"),
        (1.5 * s + p.t_contact * 1.2, [x, y - push, z], "push"),
        (2.9 * s + p.t_contact * 1.2, [x, y - push, top], "lift"),
        (4.1 * s + p.t_contact * 1.2, over, "via"),
    ]
    shift = bump[-1][0] + 1.5 * s
    for j in range(len(d)):
        d.times[j] += shift
    d.names[0] = "via"
    for k, (t, p_O, name) in enumerate(bump):
        d.insert(k, t, RigidTransform(R_down, p_O), name)


#: Near-miss kinds per skill. Measured on box1 (4 styles x 5 demos each, 4 ms
#: plant step): open ``dropped`` max lid angle 1.11-1.39 rad, ``ajar`` 0.49-0.88,
#: ``slipped`` 0.29-0.74, ``pushed_box`` 0.13-0.35 with the box moved 3.6-7.5 cm;
#: all end shut. Close (from 2.0 rad) ``fell_back`` min angle 1.55-1.75,
#: ``slipped`` 1.65-1.82, ``stopped_short`` 1.62-1.87, all end at 2.0;
#: ``pushed_box`` ends shut with the box moved 3.7-5.8 cm.
NEAR_MISS_KINDS: dict[str, dict[str, NearMissKind]] = {
    "open": {
        k.name: k
        for k in (
            NearMissKind(
                "dropped",
                "open",
                "lid lifted most of the way, let go before vertical: falls shut",
                min_progress=0.8,
                params=RedrawSweep((1.05, 1.35)),
            ),
            NearMissKind(
                "ajar",
                "open",
                "lid raised part way and held ajar, then let go: falls shut",
                min_progress=0.3,
                params=RedrawSweep((0.45, 0.85), t_sweep_scale=(0.8, 1.2)),
                path=HoldAtSweepEnd((0.8, 1.5)),
            ),
            NearMissKind(
                "slipped",
                "open",
                "finger slides out off the lip during the sweep: lid falls shut",
                min_progress=0.25,
                path=_open_slipped_path,
            ),
            NearMissKind(
                "pushed_box",
                "open",
                "contact too low: the box is shoved, the lid only lifted a little",
                min_progress=0.05,
                path=_open_pushed_box_path,
            ),
        )
    },
    "close": {
        k.name: k
        for k in (
            NearMissKind(
                "fell_back",
                "close",
                "lid pushed toward vertical but not past it: falls back open",
                min_progress=0.2,
                params=RedrawSweep((1.76, 1.88)),
            ),
            NearMissKind(
                "slipped",
                "close",
                "finger slides off the lid's free edge before vertical: stays open",
                min_progress=0.15,
                path=_close_slipped_path,
            ),
            NearMissKind(
                "stopped_short",
                "close",
                "lid pushed a little, held, then the teacher gives up",
                min_progress=0.05,
                params=RedrawSweep((1.9, 1.96), t_sweep_scale=(1.0, 1.3)),
                path=HoldAtSweepEnd((0.8, 1.5)),
            ),
            NearMissKind(
                "pushed_box",
                "close",
                "box shoved sideways before the lid is closed: lid shut, box moved",
                min_progress=1.0,
                path=_close_pushed_box_path,
            ),
        )
    },
}


def _drawer_rise(
    d: PlanDraft, begin: float, end: float, rise: float, stay: bool
) -> None:
    """The finger rises off the handle while the drawer opening the path follows
    goes from ``begin`` to ``end`` [m]: fully ``rise`` up from ``end`` on, and it
    stays up; with ``stay`` it also stops moving along x there."""
    first = d.indices("sweep")[0]
    x_stop = None
    for i in range(first, len(d)):
        theta = d.thetas[i]
        frac = (
            1.0 if np.isnan(theta) else np.clip((theta - begin) / (end - begin), 0, 1)
        )
        d.translate(i, [0.0, 0.0, rise * frac])
        if stay and frac >= 1.0:
            X = d.poses[i]
            x_stop = X.translation()[0] if x_stop is None else x_stop
            p_new = X.translation().copy()
            p_new[0] = x_stop
            d.poses[i] = RigidTransform(X.rotation(), p_new)


def _drawer_open_slipped_path(d: PlanDraft, geom, p: LidPathParams, rng) -> None:
    slip = DrawUniform(rng, (0.025, 0.045))
    _drawer_rise(d, 0.4 * slip, slip, 0.04, stay=False)


def _drawer_dragged_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=0.15 + DrawUniform(rng, (0.07, 0.1)))


def _drawer_close_slipped_path(d: PlanDraft, geom, p: LidPathParams, rng) -> None:
    slip = DrawUniform(rng, (0.05, 0.075))
    _drawer_rise(d, slip + 0.02, slip, 0.09, stay=False)


def _drawer_shoved_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=-DrawUniform(rng, (0.06, 0.08)))


#: Near-miss kinds of a drawer (progress in metres): ``open`` - pulled only part
#: way, the finger slipping up off the handle, or pulled past the stop so the
#: whole cabinet is dragged; ``close`` - pushed part way, the finger slipping up
#: over the handle, or pushed on past shut so the cabinet is shoved back.
DRAWER_NEAR_MISS_KINDS: dict[str, dict[str, NearMissKind]] = {
    "open": {
        k.name: k
        for k in (
            NearMissKind(
                "short",
                "open",
                "drawer pulled out only a few centimetres, then let go",
                min_progress=0.02,
                params=RedrawSweep((0.03, 0.055)),
                path=HoldAtSweepEnd((0.5, 1.2)),
            ),
            NearMissKind(
                "slipped",
                "open",
                "finger rises off the handle early in the pull: drawer stays ajar",
                min_progress=0.012,
                path=_drawer_open_slipped_path,
            ),
            NearMissKind(
                "dragged",
                "open",
                "pulled on past the drawer's stop: the whole cabinet is dragged",
                min_progress=0.08,
                params=_drawer_dragged_params,
            ),
        )
    },
    "close": {
        k.name: k
        for k in (
            NearMissKind(
                "stopped_short",
                "close",
                "drawer pushed part way, held, then the teacher gives up",
                min_progress=0.03,
                params=RedrawSweep((0.03, 0.055)),
                path=HoldAtSweepEnd((0.5, 1.2)),
            ),
            NearMissKind(
                "slipped",
                "close",
                "finger rides up over the handle mid-push: drawer stays open",
                min_progress=0.03,
                path=_drawer_close_slipped_path,
            ),
            NearMissKind(
                "shoved",
                "close",
                "pushed on past shut: drawer closed, the cabinet shoved back",
                min_progress=0.1,
                params=_drawer_shoved_params,
            ),
        )
    },
}


def _pour_spilled_params(p: PourPathParams, rng) -> PourPathParams:
    """Aimed too far toward the robot: the cup's floor 6-10 cm on O's -x side
    of the centre (where the tipped cup's opening faces), so the pasta lands just
    past the rim (measured on the bowl: -0.06 m lands none of it at the end)."""
    x = -DrawUniform(rng, (0.06, 0.10))
    return dc.replace(p, offset=(x, DrawUniform(rng, (-0.02, 0.02))))


def _pour_too_little_params(p: PourPathParams, rng) -> PourPathParams:
    """Tipped 1.3-1.45 rad (a full pour: 1.85-2.3): measured on the bowl, 1.4 rad
    lands 13 % of the pasta, 1.6 rad 90 %."""
    return dc.replace(p, tilt=DrawUniform(rng, (1.3, 1.45)))


def _pour_early_params(p: PourPathParams, rng) -> PourPathParams:
    """Tipped where the hand starts, 15-20 cm on the robot's side of the pouring
    spot (measured on the bowl: from the nominal start, 10 cm to the hand's side,
    57 % still lands inside; from 15 cm toward the robot, none)."""
    return dc.replace(
        p, early=DrawUniform(rng, (1.8, 2.2)), start_x=-DrawUniform(rng, (0.15, 0.2))
    )


def _pour_too_fast_params(p: PourPathParams, rng) -> PourPathParams:
    """Tipped and brought back level in well under a second: faster than the
    arm can turn (1.5 rad/s per joint), so the cup barely tips and the pasta
    stays in it."""
    return dc.replace(
        p,
        t_tilt=DrawUniform(rng, (0.15, 0.25)),
        t_hold=DrawUniform(rng, (0.05, 0.15)),
        t_return=DrawUniform(rng, (0.2, 0.3)),
        tilt_points=1,
    )


#: Near-miss kinds of a pour (progress: the most of the pasta inside at any
#: time): poured beside the rim, not tipped far enough (most stays in the ladle),
#: tipped where the hand starts (before it reaches the container), tipped and
#: levelled again too fast for the pasta to leave. (Pieces that bounce out are not
#: a kind: the SAP contact model has no restitution, and a fast tip from 24 cm up
#: lands all of them; docs/experiments/pour.md.)
POUR_NEAR_MISS_KINDS: dict[str, NearMissKind] = {
    k.name: k
    for k in (
        NearMissKind(
            "spilled",
            "pour",
            "poured beside the container, just past its rim",
            params=_pour_spilled_params,
        ),
        NearMissKind(
            "too_little",
            "pour",
            "ladle not tipped far enough: most of the pasta stays in it",
            params=_pour_too_little_params,
        ),
        NearMissKind(
            "early",
            "pour",
            "ladle tipped before it reaches the container",
            params=_pour_early_params,
        ),
        NearMissKind(
            "too_fast",
            "pour",
            "ladle tipped and levelled again in a rush: the pasta stays in it",
            params=_pour_too_fast_params,
        ),
    )
}


def NearMissKinds(object_name: str, skill: str) -> dict[str, NearMissKind]:
    """The near-miss kinds of ``skill`` on ``object_name`` (a lid, a drawer, or a
    container to pour into)."""
    if skill == "pour":
        return POUR_NEAR_MISS_KINDS
    if skill not in ("open", "close"):
        raise ValueError(f"skill must be 'open', 'close' or 'pour', got '{skill}'")
    if isinstance(GeometryOf(object_name), DrawerGeometry):
        return DRAWER_NEAR_MISS_KINDS[skill]
    return NEAR_MISS_KINDS[skill]
