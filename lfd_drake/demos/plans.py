"""Demonstration plans: what a teacher means to do, drafted, marked and timed.

A :class:`DemoPlan` is one demonstration as the teacher means to give it: waypoints
``X_OE`` in the object frame O, their times, the phases, and the keyframe times,
plus the dense, teacher-timed hand path the robot is commanded to follow. A
:class:`~lfd_drake.demos.teachers.Teacher` builds one from a scripted lid path
(:func:`~lfd_drake.sim.scripted.object_path`) as a :class:`PlanDraft` that the
near-miss builders (:mod:`lfd_drake.demos.near_misses`) edit, adds wobbly
intermediate waypoints (:func:`AddVias`), marks the keyframes
(:func:`MarkKeyframes`), samples the motion through the waypoints
(:func:`TeacherTimedPath`) and adds hand jitter (:class:`HandJitter`: smooth
low-frequency noise on the waypoint positions).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from lfd_drake.demos.styles import DrawInteger, TeacherStyle
from lfd_drake.sim.pour import PourPathParams
from lfd_drake.sim.scripted import LidPath, LidPathParams, to_world

#: Default rate of a continuous recording [Hz].
CONTINUOUS_RATE = 10.0
#: Rate at which a teacher's hand motion is sampled into the commanded path [Hz].
PATH_RATE = 20.0

#: Intents of a demonstration.
POSITIVE = "positive"
NEAR_MISS = "near_miss"

#: Phases in which the finger follows the lid or the ladle tips (marked "during the
#: sweep"), and those that begin the action.
_ACTION_PHASES = ("sweep", "push", "lift", "tilt")
_CONTACT_PHASES = ("contact", "side_contact", "lower")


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
    #: The drawn path knobs (a pour's are :class:`~lfd_drake.sim.pour.PourPathParams`).
    params: LidPathParams | PourPathParams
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
class PlanDraft:
    """A plan under construction: a :class:`~lfd_drake.sim.scripted.LidPath`'s
    waypoints (times, poses ``X_OE``, phase names, lid angles) plus the keyframe
    marks, edited in place by the near-miss builders and the teacher."""

    times: list[float]
    poses: list[RigidTransform]
    names: list[str]
    thetas: list[float]
    keys: list[bool]

    @staticmethod
    def FromPath(path: LidPath) -> PlanDraft:
        n = len(path.times)
        return PlanDraft(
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


def AddVias(d: PlanDraft, rng: np.random.Generator, count: int) -> None:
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


def MarkKeyframes(d: PlanDraft, s: TeacherStyle, rng: np.random.Generator) -> None:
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
    m = min(DrawInteger(rng, s.sweep_keyframes), len(action))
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


def TeacherTimedPath(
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
    dot = float(np.clip(q0 @ q1, -1.0, 1.0))
    if dot > 0.9995:
        q = q0 + s * (q1 - q0)
    else:
        a = np.arccos(dot)
        q = (np.sin((1 - s) * a) * q0 + np.sin(s * a) * q1) / np.sin(a)
    return RotationMatrix(Quaternion(q / np.linalg.norm(q)))
