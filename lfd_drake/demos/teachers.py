"""Simulated kinesthetic teachers: positive and near-miss demonstrations, recorded.

The thesis (sections 3.2 and 5.2) collects, per object and skill, as many
*near-miss* demonstrations as positives from two to four people, given as keyframe
or continuous demonstrations by guiding the robot's end-effector. Here a
:class:`Teacher` plays one person: a named
:class:`~lfd_drake.demos.styles.TeacherStyle` (the person's habits, as ranges) and a
seed. :meth:`Teacher.Plan` draws a :class:`~lfd_drake.demos.plans.DemoPlan` from the
style, transformed by a near-miss kind
(:class:`~lfd_drake.demos.near_misses.NearMissKind`) when asked for one.

:func:`RecordDemonstration` runs a plan through an
:class:`~lfd_drake.demos.episode.EpisodeRunner` and labels the outcome from physics
(:func:`~lfd_drake.demos.outcome.OutcomeOf`: final lid angle and how far the box
moved). A recording whose label disagrees with its intent
(:func:`~lfd_drake.demos.outcome.Mismatch`: a "positive" that fails, a "near-miss"
that succeeds or that never got close) is re-drawn with the next sub-seed, up to
``max_attempts``; then :class:`~lfd_drake.demos.outcome.DemonstrationError` says why
each try was rejected.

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

import numpy as np
from pydrake.math import RigidTransform

from lfd_drake.demos.episode import EpisodeRunner, UnreachablePathError
from lfd_drake.demos.near_misses import NearMissKinds
from lfd_drake.demos.outcome import (
    DemonstrationError,
    Mismatch,
    Outcome,
    OutcomeOf,
)
from lfd_drake.demos.plans import (
    NEAR_MISS,
    PATH_RATE,
    POSITIVE,
    AddVias,
    DemoPlan,
    HandJitter,
    MarkKeyframes,
    PlanDraft,
    TeacherTimedPath,
)
from lfd_drake.demos.styles import (
    TEACHER_STYLES,
    DrawInteger,
    DrawUniform,
    TeacherStyle,
)
from lfd_drake.sim.pour import ContainerGeometryOf, PourPathParams, pour_path
from lfd_drake.sim.replay import TrajectoryLog
from lfd_drake.sim.scripted import (
    DrawerGeometry,
    GeometryOf,
    LidPathParams,
    StartOpening,
    object_path,
)


def _key(text: str) -> int:
    return zlib.crc32(text.encode())


class Teacher:
    """One simulated person: a style and a seed.

    Args:
        style: a name in :data:`~lfd_drake.demos.styles.TEACHER_STYLES` or a
            :class:`~lfd_drake.demos.styles.TeacherStyle`.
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

    def DrawParams(
        self, skill: str, rng: np.random.Generator
    ) -> LidPathParams | PourPathParams:
        """The path knobs of one nominal demonstration (a pour's:
        :meth:`DrawPourParams`)."""
        if skill == "pour":
            return self.DrawPourParams(rng)
        s = self.style
        speed = DrawUniform(rng, s.speed)
        base = LidPathParams()
        opening = skill == "open"
        return LidPathParams(
            t_approach=base.t_approach * speed * DrawUniform(rng, (0.9, 1.1)),
            t_contact=base.t_contact * speed * DrawUniform(rng, (0.9, 1.1)),
            t_sweep=base.t_sweep * speed * DrawUniform(rng, (0.9, 1.1)),
            t_retreat=base.t_retreat * speed * DrawUniform(rng, (0.9, 1.1)),
            sweep_to=DrawUniform(rng, s.sweep_to_open if opening else s.sweep_to_close),
            press=DrawUniform(rng, s.press),
            along=DrawUniform(rng, s.along_open if opening else s.along_close),
            lateral=DrawUniform(rng, s.lateral),
            pause=DrawUniform(rng, s.pause),
            sweep_points=DrawInteger(rng, s.sweep_points),
            pitch_deg=DrawUniform(rng, s.pitch_deg),
            standoff=DrawUniform(rng, s.standoff),
            approach_height=DrawUniform(rng, s.approach_height),
            retreat_height=DrawUniform(rng, (0.0, 0.03)),
        )

    def DrawPourParams(self, rng: np.random.Generator) -> PourPathParams:
        """The pour knobs of one nominal demonstration."""
        s = self.style
        speed = DrawUniform(rng, s.speed)
        base = PourPathParams()

        def seconds(t: float) -> float:
            return t * speed * DrawUniform(rng, (0.9, 1.1))

        aim = DrawUniform(rng, s.pour_aim)
        angle = rng.uniform(0.0, 2 * np.pi)
        return PourPathParams(
            t_approach=seconds(base.t_approach),
            t_lower=seconds(base.t_lower),
            t_tilt=seconds(base.t_tilt),
            t_hold=seconds(base.t_hold) + DrawUniform(rng, s.pause),
            t_return=seconds(base.t_return),
            t_retreat=seconds(base.t_retreat),
            tilt=DrawUniform(rng, s.pour_tilt),
            clearance=DrawUniform(rng, s.pour_clearance),
            offset=(
                base.offset[0] + aim * np.cos(angle),
                base.offset[1] + aim * np.sin(angle),
            ),
            tilt_points=max(2, DrawInteger(rng, s.sweep_points) // 2),
            start_height=base.start_height + DrawUniform(rng, s.approach_height),
            start_side=base.start_side * DrawUniform(rng, s.standoff),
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

        ``kind`` is ``"positive"`` or one of the object's near-miss kinds
        (:func:`~lfd_drake.demos.near_misses.NearMissKinds`);
        ``attempt`` selects the sub-seed (re-draws).
        """
        if skill not in ("open", "close", "pour"):
            raise ValueError(f"skill must be 'open', 'close' or 'pour', got '{skill}'")
        pour = skill == "pour"
        geom = ContainerGeometryOf(object_name) if pour else GeometryOf(object_name)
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
            params = dc.replace(params, sweep_to=DrawUniform(rng("drawer"), to))
        kind_rng = rng(f"near_miss:{kind}")
        if near_miss is not None and near_miss.params is not None:
            params = near_miss.params(params, kind_rng)
        path = pour_path(geom, params) if pour else object_path(geom, skill, params)
        d = PlanDraft.FromPath(path)
        extras = rng("extras")
        # Hesitation mid-sweep (drawn for every plan so the streams line up).
        hesitate = extras.random() < s.hesitation_prob
        hesitation = DrawUniform(extras, s.hesitation)
        where = extras.random()
        if near_miss is not None and near_miss.path is not None:
            near_miss.path(d, geom, params, kind_rng)
        sweep = d.indices("sweep", "tilt")
        if hesitate and len(sweep) >= 2:
            d.hold(sweep[int(where * (len(sweep) - 1))], hesitation, "hesitate")
        AddVias(d, extras, DrawInteger(extras, s.extra_waypoints))
        MarkKeyframes(d, s, rng("keyframes"))
        d.insert(len(d), d.times[-1] + s.end_hold, d.poses[-1], "end", np.nan)
        d.keys[-1] = True
        if self.mode == "keyframe":
            dwell = rng("dwell")
            for i in [j for j in range(len(d) - 1) if d.keys[j]][::-1]:
                d.hold(i, DrawUniform(dwell, s.keyframe_dwell))
        jitter = HandJitter.Draw(rng("jitter"), s.jitter)
        path_times, path_poses = TeacherTimedPath(d.times, d.poses, self.path_rate)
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


@dc.dataclass
class TeacherDemonstration:
    """A recorded, physics-labelled demonstration (before it goes to the dataset:
    :mod:`lfd_drake.demos.recorder` turns it into a
    :class:`lfd_drake.data.format.Demonstration`).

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
    the world (``to_world(X_WO, poses_O)``) and labels it by physics; a draw whose
    start the arm cannot reach is re-drawn too. Raises
    :class:`DemonstrationError` when ``max_attempts`` draws all disagree with
    the intent. ``sample_times(plan) -> list of times`` (optional) makes the run
    sample the runner's frames (perception) at those times.
    """
    # A pour starts from the scenario's own state (the pasta in the ladle).
    start = None if skill == "pour" else {object_name: StartOpening(object_name, skill)}
    rejected: list[str] = []
    for attempt in range(max_attempts):
        plan = teacher.Plan(object_name, skill, index, kind=kind, attempt=attempt)
        world = teacher.Rng(object_name, skill, index, attempt, "world")
        X_WO = runner.Reset(world, start)
        try:
            result = runner.Run(
                list(plan.path_times),
                plan.path_W(X_WO[object_name]),
                X_WO=X_WO,
                settle=settle,
                metadata=plan.metadata(),
                sample_times=None if sample_times is None else sample_times(plan),
            )
        except UnreachablePathError as e:
            rejected.append(f"attempt {attempt}: {e}")
            continue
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
