"""Simulated kinesthetic teachers: positive and near-miss lid demonstrations.

The thesis (sections 3.2 and 5.2) collects, per object and skill, as many
*near-miss* demonstrations as positives from two to four people, given as keyframe
or continuous demonstrations by guiding the robot's end-effector. Here a
:class:`Teacher` plays one person: a named :class:`TeacherStyle` is a distribution
over the knobs of the scripted lid paths
(:class:`~lfd_drake.sim.scripted.LidPathParams`:
phase durations, stand-off and approach height, the opening pitch, sweep end
angle, press depth, where along the lid and how far off-centre the finger works,
pauses) plus hand jitter (smooth low-frequency noise on the waypoint positions),
extra intermediate waypoints, hesitations mid-sweep and which waypoints the teacher
marks as keyframes. :meth:`Teacher.plan` draws a :class:`DemoPlan`: waypoints
``X_OE`` in the object frame O, their times, the phases, and the keyframe times.

A near-miss is a named transformation of the same teacher's nominal plan
(:data:`NEAR_MISS_KINDS`): for ``open`` the lid is lifted and dropped back, held
ajar and let go, the finger slips off the lip, or the box is pushed instead of the
lid; for ``close`` the lid is pushed but not past vertical, the finger slides off
the lid's edge, the teacher stops short, or the box is shoved. A drawer has its own
kinds (:data:`DRAWER_NEAR_MISS_KINDS`, picked by :func:`NearMissKinds`): pulled only
part way, the finger slipping up off the handle, or pulled past the stop dragging
the cabinet; pushed part way, slipping over the handle, or shoving the cabinet back.

:func:`RecordDemonstration` runs a plan through an
:class:`~lfd_drake.demos.episode.EpisodeRunner` and labels the outcome from physics
(:func:`LabelOutcome`: final lid angle and how far the box moved). A recording
whose label disagrees with its intent (a "positive" that fails, a "near-miss" that
succeeds or that never got close) is re-drawn with the next sub-seed, up to
``max_attempts``; then :class:`DemonstrationError` says why each try was rejected.

Seeding: every draw comes from ``numpy.random.default_rng`` keyed by the teacher's
seed, its style, the object, the skill, the demonstration index and the attempt, so
the same teacher and index give the same plan and, on the same runner, the same
simulation. A near-miss of index ``i`` transforms the very nominal plan that
positive ``i`` would be (the near-miss's own choices come from a separate stream).

Ground truth (lid angle, box pose) is for labelling only: nothing that learns may
read it.
"""

from __future__ import annotations

import dataclasses as dc
import zlib
from collections.abc import Callable

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from lfd_drake.demos.episode import EpisodeResult, EpisodeRunner
from lfd_drake.sim.replay import TrajectoryLog
from lfd_drake.sim.scripted import (
    DrawerGeometry,
    GeometryOf,
    HingedLidGeometry,
    LidPath,
    LidPathParams,
    StartOpening,
    object_path,
    to_world,
)

#: Open success: final lid angle above this [rad] (vertical is about 1.53 rad for
#: the boxes' lids; past it the lid falls open onto its 2.0 rad stop).
OPEN_SUCCESS_ANGLE = 1.5
#: Close success: final lid angle below this [rad].
CLOSE_SUCCESS_ANGLE = 0.15
#: Drawer open success: final opening at least this [m] (of its 0.15 m travel).
DRAWER_OPEN_SUCCESS = 0.08
#: Drawer close success: final opening at most this [m].
DRAWER_CLOSE_SUCCESS = 0.01
#: A success must leave the box where it was: displacement below this [m].
MAX_DISPLACEMENT = 0.02
#: Default rate of a continuous recording [Hz].
CONTINUOUS_RATE = 10.0
#: Rate at which a teacher's hand motion is sampled into the commanded path [Hz].
PATH_RATE = 20.0

#: Intents of a demonstration.
POSITIVE = "positive"
NEAR_MISS = "near_miss"

#: Finger (closed) half-thickness, as in :mod:`lfd_drake.sim.scripted`.
_FINGER_HALF = 0.00875
#: Phases in which the finger follows the lid (it may be marked "during the sweep").
_ACTION_PHASES = ("sweep", "push", "lift")
_CONTACT_PHASES = ("contact", "side_contact")

Range = tuple[float, float]


def _key(text: str) -> int:
    return zlib.crc32(text.encode())


# --------------------------------------------------------------------------------
# Styles


@dc.dataclass(frozen=True)
class TeacherStyle:
    """A teacher's habits: uniform ranges the per-demonstration knobs are drawn from.

    Durations are the scripted ones (:class:`LidPathParams`) times ``speed`` (above
    1 is slower). Lengths are in metres, angles in radians unless named ``_deg``.
    """

    name: str
    description: str = ""
    speed: Range = (1.0, 1.0)
    pitch_deg: Range = (25.0, 25.0)
    press: Range = (0.006, 0.006)
    along_open: Range = (1.0, 1.0)
    along_close: Range = (0.75, 0.75)
    lateral: Range = (0.0, 0.0)
    sweep_to_open: Range = (1.8, 1.8)
    sweep_to_close: Range = (1.2, 1.2)
    standoff: Range = (1.0, 1.0)
    approach_height: Range = (0.0, 0.0)
    pause: Range = (0.3, 0.3)
    #: Number of sweep waypoints (inclusive range).
    sweep_points: tuple[int, int] = (6, 6)
    #: Chance of a mid-sweep hesitation, and how long it lasts [s].
    hesitation_prob: float = 0.0
    hesitation: Range = (0.5, 0.5)
    #: RMS of the smooth hand jitter per axis [m] (0: none).
    jitter: float = 0.0
    #: Extra intermediate (wobbly) waypoints in free space (inclusive range).
    extra_waypoints: tuple[int, int] = (0, 0)
    #: Keyframe demonstrations: the teacher pauses this long at each keyframe [s].
    keyframe_dwell: Range = (0.4, 0.4)
    #: How many waypoints during the sweep the teacher marks (inclusive range).
    sweep_keyframes: tuple[int, int] = (2, 2)
    #: Whether the teacher also marks the pose before contact and the retreat.
    marks_approach: bool = True
    marks_retreat: bool = False
    #: Time the teacher holds still at the end, the last keyframe [s].
    end_hold: float = 0.8
    #: Drawers: how far the teacher pulls the drawer out [m], and where the push
    #: ends (at or below 0: pressed shut against the stop) [m].
    drawer_open_to: Range = (0.11, 0.11)
    drawer_close_to: Range = (-0.003, -0.003)

    def __post_init__(self) -> None:
        for f in dc.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple) and len(v) == 2 and v[0] > v[1]:
                raise ValueError(f"TeacherStyle '{self.name}'.{f.name}: {v} is empty")
        if not 0.0 <= self.hesitation_prob <= 1.0:
            raise ValueError(
                f"TeacherStyle '{self.name}'.hesitation_prob not in [0, 1]"
            )


#: The named styles (people) of the simulated dataset.
TEACHER_STYLES: dict[str, TeacherStyle] = {
    s.name: s
    for s in (
        TeacherStyle(
            name="careful",
            description="slow and steady, centred on the tab, marks many keyframes",
            speed=(1.2, 1.5),
            pitch_deg=(22.0, 30.0),
            press=(0.005, 0.008),
            along_open=(0.98, 1.0),
            along_close=(0.7, 0.8),
            lateral=(-0.01, 0.01),
            sweep_to_open=(1.75, 1.9),
            sweep_to_close=(1.1, 1.3),
            standoff=(1.0, 1.3),
            approach_height=(0.0, 0.03),
            pause=(0.3, 0.6),
            sweep_points=(6, 8),
            jitter=0.001,
            keyframe_dwell=(0.4, 0.6),
            sweep_keyframes=(2, 3),
            marks_approach=True,
            marks_retreat=True,
            drawer_open_to=(0.10, 0.12),
            drawer_close_to=(-0.004, -0.002),
        ),
        TeacherStyle(
            name="quick",
            description="fast, few waypoints and few keyframes, barely pauses",
            speed=(0.5, 0.7),
            pitch_deg=(20.0, 35.0),
            press=(0.004, 0.009),
            along_open=(0.96, 1.0),
            along_close=(0.6, 0.85),
            lateral=(-0.02, 0.02),
            sweep_to_open=(1.65, 1.85),
            sweep_to_close=(1.2, 1.45),
            standoff=(0.9, 1.1),
            approach_height=(0.0, 0.02),
            pause=(0.1, 0.2),
            sweep_points=(4, 5),
            jitter=0.002,
            keyframe_dwell=(0.15, 0.25),
            sweep_keyframes=(1, 1),
            marks_approach=False,
            end_hold=0.6,
            drawer_open_to=(0.09, 0.12),
            drawer_close_to=(-0.006, 0.0),
        ),
        TeacherStyle(
            name="sloppy",
            description="imprecise contact, wobbly approach, a few mm of hand jitter",
            speed=(0.8, 1.2),
            pitch_deg=(15.0, 38.0),
            press=(0.003, 0.011),
            along_open=(0.95, 1.02),
            along_close=(0.55, 0.9),
            lateral=(-0.03, 0.03),
            sweep_to_open=(1.65, 1.95),
            sweep_to_close=(1.0, 1.45),
            standoff=(0.8, 1.5),
            approach_height=(0.0, 0.05),
            pause=(0.0, 0.4),
            sweep_points=(4, 7),
            hesitation_prob=0.3,
            hesitation=(0.2, 0.6),
            jitter=0.004,
            extra_waypoints=(1, 3),
            keyframe_dwell=(0.2, 0.5),
            sweep_keyframes=(1, 2),
            marks_approach=False,
            drawer_open_to=(0.09, 0.125),
            drawer_close_to=(-0.008, 0.0),
        ),
        TeacherStyle(
            name="hesitant",
            description="slow, long pauses at contact and mid-sweep",
            speed=(1.1, 1.6),
            pitch_deg=(20.0, 30.0),
            press=(0.004, 0.008),
            along_open=(0.97, 1.0),
            along_close=(0.65, 0.85),
            lateral=(-0.015, 0.015),
            sweep_to_open=(1.7, 1.9),
            sweep_to_close=(1.1, 1.35),
            standoff=(1.1, 1.5),
            approach_height=(0.01, 0.04),
            pause=(0.6, 1.2),
            sweep_points=(6, 8),
            hesitation_prob=0.8,
            hesitation=(0.4, 1.0),
            jitter=0.002,
            extra_waypoints=(1, 2),
            keyframe_dwell=(0.5, 0.9),
            sweep_keyframes=(2, 3),
            marks_approach=True,
            drawer_open_to=(0.095, 0.115),
            drawer_close_to=(-0.005, -0.001),
        ),
    )
}


# --------------------------------------------------------------------------------
# Plans


@dc.dataclass
class DemoPlan:
    """One demonstration as the teacher means to give it, in the object frame O.

    ``poses_O[i]`` (``X_OE``) is reached at ``times[i]``; ``phases[i]`` names what
    the hand does there, ``thetas[i]`` is the lid angle the finger follows there
    (NaN in free space). ``keyframe_indices`` are the waypoints the teacher marks
    (keyframe demonstrations record perception at :attr:`keyframe_times`; in the
    ``"keyframe"`` mode the teacher dwells there before moving on).

    ``path_times``/``path_poses_O`` sample the hand's motion through the waypoints
    (hand jitter included) densely; that is what the robot is commanded to follow.
    Two equal consecutive waypoints are a hold: the hand stops there.
    """

    object_name: str
    skill: str
    times: np.ndarray
    poses_O: list[RigidTransform]
    path_times: np.ndarray
    path_poses_O: list[RigidTransform]
    phases: list[str]
    thetas: np.ndarray
    keyframe_indices: list[int]
    params: LidPathParams
    style: str
    mode: str
    intent: str = POSITIVE
    kind: str = POSITIVE
    seed: int = 0
    index: int = 0
    attempt: int = 0

    @property
    def duration(self) -> float:
        """Time of the last waypoint [s]."""
        return float(self.times[-1])

    @property
    def keyframe_times(self) -> np.ndarray:
        """Times [s] at which a keyframe recorder samples perception."""
        return self.times[self.keyframe_indices]

    @property
    def keyframe_phases(self) -> list[str]:
        return [self.phases[i] for i in self.keyframe_indices]

    def continuous_times(self, rate: float = CONTINUOUS_RATE) -> np.ndarray:
        """Times [s] of a continuous recording at ``rate`` Hz over the whole plan."""
        if rate <= 0:
            raise ValueError(f"rate must be positive, got {rate}")
        return np.arange(0.0, self.duration + 1e-9, 1.0 / rate)

    def sample_times(self, rate: float = CONTINUOUS_RATE) -> np.ndarray:
        """The keyframe times in the keyframe mode, else :meth:`continuous_times`."""
        if self.mode == "keyframe":
            return self.keyframe_times
        return self.continuous_times(rate)

    def positions(self) -> np.ndarray:
        """Waypoint positions ``p_OE`` as an (N, 3) array."""
        return np.array([X.translation() for X in self.poses_O])

    def poses_W(self, X_WO: RigidTransform) -> list[RigidTransform]:
        """The waypoints in the world, for an object at ``X_WO``."""
        return to_world(X_WO, self.poses_O)

    def path_W(self, X_WO: RigidTransform) -> list[RigidTransform]:
        """The teacher-timed dense path (at :attr:`path_times`) in the world."""
        return to_world(X_WO, self.path_poses_O)

    def as_array(self) -> np.ndarray:
        """Times and flattened 4x4 poses, (N, 17): for exact comparisons."""
        return np.column_stack(
            [self.times, np.array([X.GetAsMatrix4().ravel() for X in self.poses_O])]
        )

    def metadata(self) -> dict:
        """JSON-able description (for the trajectory log)."""
        return {
            "object": self.object_name,
            "skill": self.skill,
            "teacher": self.style,
            "mode": self.mode,
            "intent": self.intent,
            "kind": self.kind,
            "seed": int(self.seed),
            "index": int(self.index),
            "attempt": int(self.attempt),
            "phases": list(self.phases),
            "times": [float(t) for t in self.times],
            "keyframe_indices": [int(i) for i in self.keyframe_indices],
            "keyframe_times": [float(t) for t in self.keyframe_times],
        }


@dc.dataclass
class _Draft:
    """A plan under construction (a LidPath plus the keyframe marks)."""

    times: list[float]
    poses: list[RigidTransform]
    names: list[str]
    thetas: list[float]
    keys: list[bool]

    @staticmethod
    def FromPath(path: LidPath) -> _Draft:
        n = len(path.times)
        return _Draft(
            list(path.times),
            list(path.poses),
            list(path.names),
            list(path.thetas),
            [False] * n,
        )

    def __len__(self) -> int:
        return len(self.times)

    def indices(self, *names: str) -> list[int]:
        return [i for i, n in enumerate(self.names) if n in names]

    def insert(
        self, i: int, t: float, X: RigidTransform, name: str, theta: float = np.nan
    ) -> None:
        """Inserts a waypoint before index ``i`` (times are not shifted)."""
        self.times.insert(i, float(t))
        self.poses.insert(i, X)
        self.names.insert(i, name)
        self.thetas.insert(i, float(theta))
        self.keys.insert(i, False)

    def hold(self, i: int, dt: float, name: str | None = None) -> None:
        """Holds waypoint ``i`` for ``dt`` seconds (later times shift by ``dt``);
        a keyframe mark on ``i`` moves to the end of the hold."""
        if dt <= 0:
            return
        for j in range(i + 1, len(self)):
            self.times[j] += dt
        self.insert(
            i + 1,
            self.times[i] + dt,
            self.poses[i],
            name or self.names[i],
            self.thetas[i],
        )
        self.keys[i + 1], self.keys[i] = self.keys[i], False

    def translate(self, i: int, d: np.ndarray) -> None:
        self.poses[i] = RigidTransform(np.asarray(d, float)) @ self.poses[i]


def _u(rng: np.random.Generator, r: Range) -> float:
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def _i(rng: np.random.Generator, r: tuple[int, int]) -> int:
    return int(rng.integers(r[0], r[1] + 1))


def _radial(theta: float) -> np.ndarray:
    """Unit vector from the hinge toward the lid's free edge at lid angle theta."""
    return np.array([-np.cos(theta), 0.0, np.sin(theta)])


# --------------------------------------------------------------------------------
# Near-misses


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


#: Edits of a near-miss: of the drawn knobs, and of the waypoints built from them.
ParamsEdit = Callable[[LidPathParams, np.random.Generator], LidPathParams]
PathEdit = Callable[
    [_Draft, HingedLidGeometry, LidPathParams, np.random.Generator], None
]


def _hold_top(d: _Draft, hold: float) -> None:
    sweep = d.indices("sweep")
    d.hold(sweep[-1], hold, "hold")


def _open_dropped_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=_u(rng, (1.05, 1.35)))


def _open_ajar_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(
        p, sweep_to=_u(rng, (0.45, 0.85)), t_sweep=p.t_sweep * _u(rng, (0.8, 1.2))
    )


def _open_ajar_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    _hold_top(d, _u(rng, (0.8, 1.5)))


def _slip(
    d: _Draft, start: float, slip_at: float, distance: float, sweep_to: float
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


def _open_slipped_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    sweep_to = 1.8 if p.sweep_to is None else p.sweep_to
    slip_at = _u(rng, (1.0, 1.4))
    distance = _u(rng, (0.025, 0.04)) + geom.lid_length * max(0.0, 1.0 - p.along)
    _slip(d, 0.0, slip_at, distance, sweep_to)


def _open_pushed_box_path(
    d: _Draft, geom: HingedLidGeometry, p: LidPathParams, rng
) -> None:
    """Contact too low: the finger meets the front wall, shoves the box, then the
    teacher lifts it, catching the lip a little, and gives up."""
    drop = _u(rng, (0.035, 0.05))
    push = _u(rng, (0.03, 0.05))
    lift = _u(rng, (0.02, 0.04))
    i_app = d.indices("approach")[-1]
    i_con = d.indices("contact")[0]
    app = RigidTransform([0.0, 0.0, -drop]) @ d.poses[i_app]
    to_wall = geom.lid_length * (p.along - 1.0) + geom.front_overhang - 0.002
    con = RigidTransform([to_wall, 0.0, -drop]) @ d.poses[i_con]
    pushed = RigidTransform([push, 0.0, 0.0]) @ con
    lifted = RigidTransform([0.0, 0.0, drop + lift]) @ pushed
    retreat = RigidTransform([-0.08, 0.0, 0.05 + p.retreat_height]) @ lifted
    t_app, t_con = d.times[i_app], d.times[i_con]
    t_push = t_con + p.t_contact * _u(rng, (1.0, 1.5))
    t_lift = t_push + p.t_sweep * _u(rng, (0.3, 0.5))
    t_hold = t_lift + _u(rng, (0.3, 0.8))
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


def _close_fell_back_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=_u(rng, (1.76, 1.88)))


def _close_stopped_short_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(
        p, sweep_to=_u(rng, (1.9, 1.96)), t_sweep=p.t_sweep * _u(rng, (1.0, 1.3))
    )


def _close_stopped_short_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    _hold_top(d, _u(rng, (0.8, 1.5)))


def _close_slipped_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    sweep_to = 1.2 if p.sweep_to is None else p.sweep_to
    slip_at = _u(rng, (1.72, 1.85))
    distance = geom.lid_length * (1.0 - p.along) + _u(rng, (0.03, 0.06))
    _slip(d, geom.max_angle, slip_at, distance, sweep_to)


def _close_pushed_box_path(
    d: _Draft, geom: HingedLidGeometry, p: LidPathParams, rng
) -> None:
    """The finger comes down beside the box (O's +y side, toward the robot),
    shoves it sideways, then goes over the open lid and closes it."""
    R_down = RotationMatrix(RollPitchYaw(np.pi, 0.0, 0.0))
    y = geom.half_width + _FINGER_HALF + _u(rng, (0.005, 0.01))
    x = _u(rng, (-0.03, 0.03))
    z = _u(rng, (0.06, 0.08))
    push = _u(rng, (0.035, 0.055))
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
                params=_open_dropped_params,
            ),
            NearMissKind(
                "ajar",
                "open",
                "lid raised part way and held ajar, then let go: falls shut",
                min_progress=0.3,
                params=_open_ajar_params,
                path=_open_ajar_path,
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
                params=_close_fell_back_params,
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
                params=_close_stopped_short_params,
                path=_close_stopped_short_path,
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


def _drawer_short_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=_u(rng, (0.03, 0.055)))


def _drawer_hold_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    _hold_top(d, _u(rng, (0.5, 1.2)))


def _drawer_rise(d: _Draft, begin: float, end: float, rise: float, stay: bool) -> None:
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


def _drawer_open_slipped_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    slip = _u(rng, (0.025, 0.045))
    _drawer_rise(d, 0.4 * slip, slip, 0.04, stay=False)


def _drawer_dragged_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=0.15 + _u(rng, (0.07, 0.1)))


def _drawer_close_slipped_path(d: _Draft, geom, p: LidPathParams, rng) -> None:
    slip = _u(rng, (0.05, 0.075))
    _drawer_rise(d, slip + 0.02, slip, 0.09, stay=False)


def _drawer_shoved_params(p: LidPathParams, rng) -> LidPathParams:
    return dc.replace(p, sweep_to=-_u(rng, (0.06, 0.08)))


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
                params=_drawer_short_params,
                path=_drawer_hold_path,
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
                params=_drawer_short_params,
                path=_drawer_hold_path,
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


def NearMissKinds(object_name: str, skill: str) -> dict[str, NearMissKind]:
    """The near-miss kinds of ``skill`` on ``object_name`` (a lid or a drawer)."""
    if skill not in ("open", "close"):
        raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")
    if isinstance(GeometryOf(object_name), DrawerGeometry):
        return DRAWER_NEAR_MISS_KINDS[skill]
    return NEAR_MISS_KINDS[skill]


# --------------------------------------------------------------------------------
# Teacher


class Teacher:
    """One simulated person: a style and a seed.

    Args:
        style: a name in :data:`TEACHER_STYLES` or a :class:`TeacherStyle`.
        seed: the person's seed; with the demonstration index it fixes every draw.
        mode: ``"keyframe"`` (the teacher dwells at each keyframe) or
            ``"continuous"`` (one motion without pauses at keyframes).
        path_rate: rate [Hz] at which the hand's motion is sampled for the robot.
    """

    def __init__(
        self,
        style: str | TeacherStyle,
        seed: int,
        *,
        mode: str = "keyframe",
        path_rate: float = PATH_RATE,
    ) -> None:
        if isinstance(style, str):
            if style not in TEACHER_STYLES:
                raise ValueError(
                    f"unknown teacher style '{style}'; known: {sorted(TEACHER_STYLES)}"
                )
            style = TEACHER_STYLES[style]
        if mode not in ("keyframe", "continuous"):
            raise ValueError(f"mode must be 'keyframe' or 'continuous', got '{mode}'")
        if path_rate <= 0:
            raise ValueError(f"path_rate must be positive, got {path_rate}")
        self.style = style
        self.seed = int(seed)
        self.mode = mode
        self.path_rate = float(path_rate)

    def __repr__(self) -> str:
        return f"Teacher({self.style.name!r}, seed={self.seed}, mode={self.mode!r})"

    def Rng(
        self,
        object_name: str,
        skill: str,
        index: int,
        attempt: int = 0,
        stream: str = "nominal",
    ) -> np.random.Generator:
        """The generator of one stream of one draw (nominal plan, near-miss, world)."""
        return np.random.default_rng(
            [
                self.seed,
                _key(self.style.name),
                _key(object_name),
                _key(skill),
                int(index),
                int(attempt),
                _key(stream),
            ]
        )

    def DrawParams(self, skill: str, rng: np.random.Generator) -> LidPathParams:
        """The path knobs of one nominal demonstration."""
        s = self.style
        speed = _u(rng, s.speed)
        base = LidPathParams()
        opening = skill == "open"
        return LidPathParams(
            t_approach=base.t_approach * speed * _u(rng, (0.9, 1.1)),
            t_contact=base.t_contact * speed * _u(rng, (0.9, 1.1)),
            t_sweep=base.t_sweep * speed * _u(rng, (0.9, 1.1)),
            t_retreat=base.t_retreat * speed * _u(rng, (0.9, 1.1)),
            sweep_to=_u(rng, s.sweep_to_open if opening else s.sweep_to_close),
            press=_u(rng, s.press),
            along=_u(rng, s.along_open if opening else s.along_close),
            lateral=_u(rng, s.lateral),
            pause=_u(rng, s.pause),
            sweep_points=_i(rng, s.sweep_points),
            pitch_deg=_u(rng, s.pitch_deg),
            standoff=_u(rng, s.standoff),
            approach_height=_u(rng, s.approach_height),
            retreat_height=_u(rng, (0.0, 0.03)),
        )

    def Plan(
        self,
        object_name: str,
        skill: str,
        index: int,
        *,
        kind: str = POSITIVE,
        attempt: int = 0,
    ) -> DemoPlan:
        """Draws demonstration ``index`` of ``skill`` on ``object_name``.

        ``kind`` is ``"positive"`` or a near-miss kind of :data:`NEAR_MISS_KINDS`;
        ``attempt`` selects the sub-seed (re-draws).
        """
        if skill not in ("open", "close"):
            raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")
        geom = GeometryOf(object_name)
        near_miss = None
        if kind != POSITIVE:
            kinds = NearMissKinds(object_name, skill)
            if kind not in kinds:
                raise ValueError(
                    f"unknown {skill} near-miss kind '{kind}'; known: {sorted(kinds)}"
                )
            near_miss = kinds[kind]
        s = self.style

        def rng(stream: str) -> np.random.Generator:
            return self.Rng(object_name, skill, index, attempt, stream)

        params = self.DrawParams(skill, rng("nominal"))
        if isinstance(geom, DrawerGeometry):
            to = s.drawer_open_to if skill == "open" else s.drawer_close_to
            params = dc.replace(params, sweep_to=_u(rng("drawer"), to))
        kind_rng = rng(f"near_miss:{kind}")
        if near_miss is not None and near_miss.params is not None:
            params = near_miss.params(params, kind_rng)
        d = _Draft.FromPath(object_path(geom, skill, params))
        extras = rng("extras")
        # Hesitation mid-sweep (drawn for every plan so the streams line up).
        hesitate = extras.random() < s.hesitation_prob
        hesitation = _u(extras, s.hesitation)
        where = extras.random()
        if near_miss is not None and near_miss.path is not None:
            near_miss.path(d, geom, params, kind_rng)
        sweep = d.indices("sweep")
        if hesitate and len(sweep) >= 2:
            d.hold(sweep[int(where * (len(sweep) - 1))], hesitation, "hesitate")
        _add_vias(d, extras, _i(extras, s.extra_waypoints))
        _mark_keyframes(d, s, rng("keyframes"))
        d.insert(len(d), d.times[-1] + s.end_hold, d.poses[-1], "end", np.nan)
        d.keys[-1] = True
        if self.mode == "keyframe":
            dwell = rng("dwell")
            for i in [j for j in range(len(d) - 1) if d.keys[j]][::-1]:
                d.hold(i, _u(dwell, s.keyframe_dwell))
        jitter = HandJitter.Draw(rng("jitter"), s.jitter)
        path_times, path_poses = _teacher_timed_path(d.times, d.poses, self.path_rate)
        keys = [i for i, k in enumerate(d.keys) if k]
        return DemoPlan(
            object_name=object_name,
            skill=skill,
            times=np.array(d.times),
            poses_O=jitter.Apply(d.times, d.poses),
            path_times=path_times,
            path_poses_O=jitter.Apply(path_times, path_poses),
            phases=d.names,
            thetas=np.array(d.thetas),
            keyframe_indices=keys,
            params=params,
            style=s.name,
            mode=self.mode,
            intent=POSITIVE if near_miss is None else NEAR_MISS,
            kind=kind,
            seed=self.seed,
            index=int(index),
            attempt=int(attempt),
        )

    def Demonstrate(
        self,
        runner: EpisodeRunner,
        object_name: str,
        skill: str,
        index: int,
        *,
        kind: str = POSITIVE,
        max_attempts: int = 4,
    ) -> TeacherDemonstration:
        """:func:`RecordDemonstration` of this teacher's demonstration ``index``."""
        return RecordDemonstration(
            runner,
            self,
            object_name,
            skill,
            index,
            kind=kind,
            max_attempts=max_attempts,
        )


def _add_vias(d: _Draft, rng: np.random.Generator, count: int) -> None:
    """Inserts ``count`` wobbly waypoints in the free-space segments (start to
    approach, retreat to its predecessor), mid-way in time, offset a little up."""
    rng_offsets = rng.normal(0.0, 0.008, size=(3, 3))
    for k in range(count):
        if k % 2 == 0:
            i = d.indices("approach")
            if not i or i[0] == 0:
                continue
            j = i[0]
        else:
            j = d.indices("retreat")[-1]
        a, b = d.poses[j - 1], d.poses[j]
        p = 0.5 * (a.translation() + b.translation())
        off = rng_offsets[k % 3].copy()
        off[2] = abs(off[2]) + 0.005
        d.insert(
            j,
            0.5 * (d.times[j - 1] + d.times[j]),
            RigidTransform(a.rotation(), p + off),
            "via",
        )


def _mark_keyframes(d: _Draft, s: TeacherStyle, rng: np.random.Generator) -> None:
    """Marks start, (before contact), contact, some action waypoints (always the
    last), (retreat); the end is marked by the caller. 3 to 8 in all."""
    marks = [0]
    approach = d.indices("approach")
    contact = d.indices(*_CONTACT_PHASES)
    action = d.indices(*_ACTION_PHASES)
    if s.marks_approach and approach:
        marks.append(approach[-1])
    if contact:
        marks.append(contact[0])
    m = min(_i(rng, s.sweep_keyframes), len(action))
    if m > 0:
        picks = (
            np.linspace(len(action) - 1, 0, m + 1)[:m] if m > 1 else [len(action) - 1]
        )
        marks += [action[int(round(k))] for k in picks]
    retreat = d.indices("retreat")
    if s.marks_retreat and retreat:
        marks.append(retreat[-1])
    marks = sorted(set(marks))[:7]  # the end makes at most 8
    for i in marks:
        d.keys[i] = True


@dc.dataclass(frozen=True)
class HandJitter:
    """Smooth hand noise on positions: three sinusoids per axis (0.15-0.8 Hz).

    ``amplitude``, ``frequency`` [Hz] and ``phase`` are (3 axes, 3 sinusoids).
    """

    amplitude: np.ndarray
    frequency: np.ndarray
    phase: np.ndarray

    @staticmethod
    def Draw(rng: np.random.Generator, rms: float) -> HandJitter:
        """Jitter with per-axis RMS ``rms`` [m] (zero amplitude when ``rms`` <= 0)."""
        frequency = rng.uniform(0.15, 0.8, size=(3, 3))
        phase = rng.uniform(0.0, 2 * np.pi, size=(3, 3))
        amp = rng.normal(0.0, 1.0, size=(3, 3))
        # Each sinusoid has variance a^2 / 2: scale so the per-axis RMS is ``rms``.
        amp *= max(rms, 0.0) / np.sqrt(0.5 * np.sum(amp**2, axis=1, keepdims=True))
        return HandJitter(amp, frequency, phase)

    def At(self, t: float) -> np.ndarray:
        """The offset [m] at time ``t``."""
        return np.sum(
            self.amplitude * np.sin(2 * np.pi * self.frequency * t + self.phase),
            axis=1,
        )

    def Apply(self, times, poses: list[RigidTransform]) -> list[RigidTransform]:
        return [
            RigidTransform(self.At(t)) @ X for t, X in zip(times, poses, strict=True)
        ]


def _same(a: RigidTransform, b: RigidTransform) -> bool:
    return bool(np.allclose(a.GetAsMatrix4(), b.GetAsMatrix4(), rtol=0.0, atol=1e-9))


def _teacher_timed_path(
    times: list[float], poses: list[RigidTransform], rate: float
) -> tuple[np.ndarray, list[RigidTransform]]:
    """Samples the teacher's motion through the waypoints at ``rate`` Hz.

    Positions follow a cubic Hermite curve with Catmull-Rom velocities, except that
    the hand is at rest at the first and last waypoint and on both ends of a hold
    (two equal consecutive waypoints): a hold is a real stop. Orientations are
    slerped with the same ease at stops. Dense enough that the station's cubic
    pose spline (:func:`~lfd_drake.sim.systems.MakePosePath`) through the samples
    follows this timing, instead of overshooting holds.
    """
    t = np.asarray(times, dtype=float)
    if np.any(np.diff(t) <= 0):
        raise ValueError(f"waypoint times must increase strictly: {t}")
    P = np.array([X.translation() for X in poses])
    n = len(t)
    stop = np.zeros(n, dtype=bool)
    stop[0] = stop[-1] = True
    for i in range(n - 1):
        if _same(poses[i], poses[i + 1]):
            stop[i] = stop[i + 1] = True
    V = np.zeros_like(P)
    for i in range(1, n - 1):
        if not stop[i]:
            V[i] = (P[i + 1] - P[i - 1]) / (t[i + 1] - t[i - 1])
    quats = []
    for X in poses:
        q = X.rotation().ToQuaternion().wxyz()
        if quats and q @ quats[-1] < 0:
            q = -q
        quats.append(q)
    out_t: list[float] = []
    out_X: list[RigidTransform] = []
    for i in range(n - 1):
        h = t[i + 1] - t[i]
        m = max(1, int(np.ceil(h * rate)))
        w0, w1 = (0.0 if stop[i] else 1.0), (0.0 if stop[i + 1] else 1.0)
        for k in range(m):
            u = k / m
            h00 = 2 * u**3 - 3 * u**2 + 1
            h10 = u**3 - 2 * u**2 + u
            h01 = -2 * u**3 + 3 * u**2
            h11 = u**3 - u**2
            p = h00 * P[i] + h10 * h * V[i] + h01 * P[i + 1] + h11 * h * V[i + 1]
            s = float(np.clip(h01 + w0 * h10 + w1 * h11, 0.0, 1.0))
            out_t.append(t[i] + u * h)
            out_X.append(RigidTransform(_slerp(quats[i], quats[i + 1], s), p))
    out_t.append(t[-1])
    out_X.append(poses[-1])
    return np.array(out_t), out_X


def _slerp(q0: np.ndarray, q1: np.ndarray, s: float) -> RotationMatrix:
    from pydrake.common.eigen_geometry import Quaternion

    dot = float(np.clip(q0 @ q1, -1.0, 1.0))
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        a = np.arccos(dot)
        q = (np.sin((1 - s) * a) * q0 + np.sin(s * a) * q1) / np.sin(a)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q)))


# --------------------------------------------------------------------------------
# Outcomes and recording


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
        """How far the lid [rad] or drawer [m] moved toward the goal at best."""
        if skill == "open":
            return self.max_opening - self.start_opening
        return self.start_opening - self.min_opening


def SuccessThreshold(skill: str, object_name: str | None = None) -> float:
    """The final opening a success must pass: above it for ``open``, below it for
    ``close``. Lids (and ``object_name=None``): :data:`OPEN_SUCCESS_ANGLE` /
    :data:`CLOSE_SUCCESS_ANGLE` [rad]; drawers: :data:`DRAWER_OPEN_SUCCESS` /
    :data:`DRAWER_CLOSE_SUCCESS` [m]."""
    if skill not in ("open", "close"):
        raise ValueError(f"skill must be 'open' or 'close', got '{skill}'")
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
    :func:`SuccessThreshold` (lids: :data:`OPEN_SUCCESS_ANGLE`), for ``close``
    below it (lids: :data:`CLOSE_SUCCESS_ANGLE`; a drawer's in metres); and the
    object moved less than :data:`MAX_DISPLACEMENT`."""
    threshold = SuccessThreshold(skill, object_name)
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


@dc.dataclass
class TeacherDemonstration:
    """A recorded, physics-labelled demonstration (before it goes to the dataset:
    :mod:`lfd_drake.demos.recorder` turns it into a
    :class:`lfd_drake.data.dataset.Demonstration`).

    ``openings`` (the lid angle at ``opening_times``), ``X_WO`` and the outcome
    fields are ground truth, for evaluation only. ``trajectory`` is the plant's
    positions over time for replay (None when the runner does not record).
    ``rejected`` says why earlier draws of this index were re-drawn. ``frames``
    holds what was sampled at the recorder's times (see
    :class:`lfd_drake.demos.episode.EpisodeResult`), when it asked for any.
    """

    plan: DemoPlan
    intent: str
    kind: str
    teacher: str
    seed: int
    index: int
    attempt: int
    object_name: str
    skill: str
    X_WO: RigidTransform
    outcome: Outcome
    opening_times: np.ndarray
    openings: np.ndarray
    trajectory: TrajectoryLog | None
    rejected: list[str] = dc.field(default_factory=list)
    frames: dict | None = None

    @property
    def success(self) -> bool:
        return self.outcome.success

    @property
    def label(self) -> str:
        """``"positive"`` or ``"near_miss"``, from physics (equals the intent)."""
        return self.outcome.label

    @property
    def near_miss_kind(self) -> str:
        """The near-miss kind, ``""`` for a positive (as in :mod:`~lfd_drake.data`)."""
        return "" if self.intent == POSITIVE else self.kind

    @property
    def final_opening(self) -> float:
        return self.outcome.final_opening

    @property
    def max_opening(self) -> float:
        return self.outcome.max_opening

    @property
    def displacement(self) -> float:
        return self.outcome.displacement

    @property
    def progress(self) -> float:
        return self.outcome.progress(self.skill)


def Mismatch(plan: DemoPlan, outcome: Outcome) -> str | None:
    """Why a recording disagrees with its plan's intent, or None when it agrees."""
    drawer = isinstance(GeometryOf(plan.object_name), DrawerGeometry)
    what, unit = ("drawer", "m") if drawer else ("lid", "rad")
    if plan.intent == POSITIVE:
        if outcome.success:
            return None
        return (
            f"positive failed: final {plan.skill} {what} opening "
            f"{outcome.final_opening:.3f} {unit}, box moved "
            f"{outcome.displacement * 100:.1f} cm"
        )
    if outcome.success:
        return (
            f"near-miss '{plan.kind}' succeeded: final {what} opening "
            f"{outcome.final_opening:.3f} {unit}"
        )
    need = NearMissKinds(plan.object_name, plan.skill)[plan.kind].min_progress
    got = outcome.progress(plan.skill)
    if got < need:
        return (
            f"near-miss '{plan.kind}' not close enough: {what} moved {got:.3f} "
            f"{unit} toward the goal, wants {need:.3f}"
        )
    return None


def RecordDemonstration(
    runner: EpisodeRunner,
    teacher: Teacher,
    object_name: str,
    skill: str,
    index: int,
    *,
    kind: str = POSITIVE,
    max_attempts: int = 4,
    settle: float = 1.5,
    sample_times=None,
) -> TeacherDemonstration:
    """Plans, simulates and labels demonstration ``index``; re-draws on mismatch.

    Each attempt draws a new plan and object pose (sub-seed ``attempt``), resets
    the runner with the lid closed (open) or fully open (close), runs the plan in
    the world (``to_world(X_WO, poses_O)``) and labels it by physics. Raises
    :class:`DemonstrationError` when ``max_attempts`` draws all disagree with
    the intent. ``sample_times(plan) -> list of times`` (optional) makes the run
    sample the runner's frames (perception) at those times.
    """
    start = StartOpening(object_name, skill)
    rejected: list[str] = []
    for attempt in range(max_attempts):
        plan = teacher.Plan(object_name, skill, index, kind=kind, attempt=attempt)
        world = teacher.Rng(object_name, skill, index, attempt, "world")
        X_WO = runner.Reset(world, {object_name: start})
        result = runner.Run(
            list(plan.path_times),
            plan.path_W(X_WO[object_name]),
            X_WO=X_WO,
            settle=settle,
            metadata=plan.metadata(),
            sample_times=None if sample_times is None else sample_times(plan),
        )
        outcome = OutcomeOf(result, object_name, skill)
        why = Mismatch(plan, outcome)
        if why is None:
            return TeacherDemonstration(
                plan=plan,
                intent=plan.intent,
                kind=kind,
                teacher=teacher.style.name,
                seed=teacher.seed,
                index=int(index),
                attempt=attempt,
                object_name=object_name,
                skill=skill,
                X_WO=X_WO[object_name],
                outcome=outcome,
                opening_times=result.opening_times,
                openings=result.openings[object_name],
                trajectory=result.trajectory,
                rejected=rejected,
                frames=result.frames,
            )
        rejected.append(f"attempt {attempt}: {why}")
    raise DemonstrationError(
        f"{teacher!r} {skill} {object_name} #{index} ({kind}): no draw agreed with "
        f"its intent in {max_attempts} attempts:\n  " + "\n  ".join(rejected)
    )


def RecordDemonstrations(
    runner: EpisodeRunner,
    teachers: list[Teacher],
    object_name: str,
    skill: str,
    count: int,
    *,
    near_miss_kinds: list[str] | None = None,
    max_attempts: int = 4,
) -> tuple[list[TeacherDemonstration], list[TeacherDemonstration]]:
    """``count`` positives and ``count`` near-misses (thesis: "40+40").

    Demonstration ``i`` is given by ``teachers[i % len(teachers)]``; the near-miss
    kinds cycle through ``near_miss_kinds`` (default: all of the skill's).
    """
    kinds = near_miss_kinds or list(NearMissKinds(object_name, skill))
    positives, near_misses = [], []
    for i in range(count):
        teacher = teachers[i % len(teachers)]
        positives.append(
            RecordDemonstration(
                runner, teacher, object_name, skill, i, max_attempts=max_attempts
            )
        )
        near_misses.append(
            RecordDemonstration(
                runner,
                teacher,
                object_name,
                skill,
                i,
                kind=kinds[i % len(kinds)],
                max_attempts=max_attempts,
            )
        )
    return positives, near_misses
