"""Teacher styles: a person's habits as data, loaded from YAML into a dataclass.

A :class:`TeacherStyle` is a distribution over the knobs of the scripted lid paths
(:class:`~lfd_drake.sim.scripted.LidPathParams`: phase durations, stand-off and
approach height, the opening pitch, sweep end angle, press depth, where along the
lid and how far off-centre the finger works, pauses) plus hand jitter, extra
intermediate waypoints, hesitations mid-sweep and which waypoints the teacher marks
as keyframes: uniform ranges ``[low, high]`` that a
:class:`~lfd_drake.demos.teachers.Teacher` draws from (:func:`DrawUniform`,
:func:`DrawInteger`) per demonstration.

The named styles of the simulated dataset (:data:`TEACHER_STYLES`: ``careful``,
``quick``, ``sloppy``, ``hesitant``) ship as ``teacher_styles.yaml`` in this package
and are read with :func:`LoadTeacherStyles`, which loads each style with Drake's
``yaml_load_typed`` over the dataclass defaults, as
:func:`lfd_drake.sim.scenario.LoadScenario` does for scenarios. Unknown fields and
bad values fail with a :class:`TeacherStyleError` that names the file, the style
and the field.
"""

import dataclasses as dc
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump, yaml_load, yaml_load_typed

#: A uniform range ``[low, high]`` (``low == high``: that value, drawn without
#: using the generator).
Range = list[float]


def _range(low: float, high: float | None = None):
    """A dataclass field whose default is the range ``[low, high]``."""
    high = low if high is None else high
    return dc.field(default_factory=lambda: [low, high])


class TeacherStyleError(ValueError):
    """A teacher style (file or value) is invalid; the message names the file, the
    style and the field."""


@dc.dataclass
class TeacherStyle:
    """A teacher's habits: uniform ranges the per-demonstration knobs are drawn from.

    Durations are the scripted ones (:class:`LidPathParams`) times ``speed`` (above
    1 is slower). Lengths are in metres, angles in radians unless named ``_deg``.
    Ranges given as tuples are stored as lists (the YAML form).
    """

    name: str
    description: str = ""
    speed: Range = _range(1.0)
    pitch_deg: Range = _range(25.0)
    press: Range = _range(0.006)
    along_open: Range = _range(1.0)
    along_close: Range = _range(0.75)
    lateral: Range = _range(0.0)
    sweep_to_open: Range = _range(1.8)
    sweep_to_close: Range = _range(1.2)
    standoff: Range = _range(1.0)
    approach_height: Range = _range(0.0)
    pause: Range = _range(0.3)
    #: Number of sweep waypoints (inclusive range).
    sweep_points: list[int] = _range(6)
    #: Chance of a mid-sweep hesitation, and how long it lasts [s].
    hesitation_prob: float = 0.0
    hesitation: Range = _range(0.5)
    #: RMS of the smooth hand jitter per axis [m] (0: none).
    jitter: float = 0.0
    #: Extra intermediate (wobbly) waypoints in free space (inclusive range).
    extra_waypoints: list[int] = _range(0)
    #: Keyframe demonstrations: the teacher pauses this long at each keyframe [s].
    keyframe_dwell: Range = _range(0.4)
    #: How many waypoints during the sweep the teacher marks (inclusive range).
    sweep_keyframes: list[int] = _range(2)
    #: Whether the teacher also marks the pose before contact and the retreat.
    marks_approach: bool = True
    marks_retreat: bool = False
    #: Time the teacher holds still at the end, the last keyframe [s].
    end_hold: float = 0.8
    #: Drawers: how far the teacher pulls the drawer out [m], and where the push
    #: ends (at or below 0: pressed shut against the stop) [m].
    drawer_open_to: Range = _range(0.11)
    drawer_close_to: Range = _range(-0.003)
    #: Pour: how far the teacher tips the ladle [rad], how high its floor is
    #: above the rim [m], and how far from the container's centre it aims [m].
    pour_tilt: Range = _range(2.0)
    pour_clearance: Range = _range(0.06)
    pour_aim: Range = _range(0.0, 0.01)

    def __post_init__(self) -> None:
        for f in dc.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (list, tuple)):
                continue
            if len(v) != 2 or not np.all(np.isfinite(v)):
                raise ValueError(
                    f"TeacherStyle '{self.name}'.{f.name}: {list(v)} is not a range "
                    "[low, high]"
                )
            if v[0] > v[1]:
                raise ValueError(f"TeacherStyle '{self.name}'.{f.name}: {v} is empty")
            setattr(self, f.name, list(v))
        if not 0.0 <= self.hesitation_prob <= 1.0:
            raise ValueError(
                f"TeacherStyle '{self.name}'.hesitation_prob not in [0, 1]"
            )


def DrawUniform(rng: np.random.Generator, r: Sequence[float]) -> float:
    """A uniform draw from ``r`` (``[low, high]``); ``r[0]`` without a draw when
    the range is a single value."""
    return float(rng.uniform(r[0], r[1])) if r[1] > r[0] else float(r[0])


def DrawInteger(rng: np.random.Generator, r: Sequence[int]) -> int:
    """A uniform draw from the integers ``r[0]`` to ``r[1]`` inclusive."""
    return int(rng.integers(r[0], r[1] + 1))


#: What Drake's ``yaml_load_typed`` raises on a bad document.
_YAML_ERRORS = (RuntimeError, ValueError, TypeError, AssertionError)


def _failing_field(name: str, fields) -> str:
    """``.field`` for the first of a style's YAML ``fields`` that does not load on
    its own (Drake's message does not always name it), else ``""``."""
    if not isinstance(fields, dict):
        return ""
    for field, value in fields.items():
        try:
            yaml_load_typed(
                schema=TeacherStyle,
                data=yaml_dump({field: value}),
                defaults=TeacherStyle(name=name),
            )
        except _YAML_ERRORS:
            return f".{field}"
    return ""


def LoadTeacherStyles(filename: str | Path) -> dict[str, TeacherStyle]:
    """The styles of a YAML file that maps style names to :class:`TeacherStyle`
    fields (a field left out keeps the dataclass default), in file order.

    Raises :class:`TeacherStyleError` naming the file, the style and the field.
    """
    path = Path(filename)
    if not path.is_file():
        raise TeacherStyleError(f"{path}: teacher styles file not found")
    try:
        doc = yaml_load(filename=str(path))
    except (RuntimeError, ValueError) as e:
        raise TeacherStyleError(f"{path}: {e}") from e
    if not isinstance(doc, dict) or not doc:
        raise TeacherStyleError(f"{path}: must map style names to styles")
    styles = {}
    for name in doc:
        if not isinstance(name, str) or not name:
            raise TeacherStyleError(f"{path}: style name {name!r} is not a name")
        where = f"{path}: {name}"
        try:
            style = yaml_load_typed(
                schema=TeacherStyle,
                filename=str(path),
                child_name=name,
                defaults=TeacherStyle(name=name),
            )
        except _YAML_ERRORS as e:
            field = _failing_field(name, doc[name])
            raise TeacherStyleError(f"{where}{field}: {e}") from e
        if style.name != name:
            raise TeacherStyleError(
                f"{where}: name must equal its key '{name}', got '{style.name}'"
            )
        try:
            styles[name] = dc.replace(style)  # runs the checks of __post_init__
        except ValueError as e:
            raise TeacherStyleError(f"{path}: {e}") from e
    return styles


#: The shipped styles file (package data of :mod:`lfd_drake.demos`).
TEACHER_STYLES_FILE = resources.files("lfd_drake.demos") / "teacher_styles.yaml"


def _load_shipped_styles() -> dict[str, TeacherStyle]:
    with resources.as_file(TEACHER_STYLES_FILE) as path:
        return LoadTeacherStyles(path)


#: The named styles (people) of the simulated dataset, from
#: :data:`TEACHER_STYLES_FILE`.
TEACHER_STYLES: dict[str, TeacherStyle] = _load_shipped_styles()
