"""Simulated teachers: styles, plans, near-misses and physics labels.

Each simulated demonstration costs about 1-2 s here, so the physics tests run a
few chosen demonstrations on one runner per scenario (cameras off).
"""

from __future__ import annotations

import logging

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.near_misses import NEAR_MISS_KINDS, NearMissKinds
from lfd_drake.demos.outcome import (
    CLOSE_SUCCESS_ANGLE,
    DRAWER_CLOSE_SUCCESS,
    DRAWER_OPEN_SUCCESS,
    MAX_DISPLACEMENT,
    OPEN_SUCCESS_ANGLE,
    DemonstrationError,
    LabelOutcome,
    Mismatch,
    Outcome,
    SuccessThreshold,
)
from lfd_drake.demos.plans import NEAR_MISS, POSITIVE, HandJitter
from lfd_drake.demos.styles import (
    TEACHER_STYLES,
    LoadTeacherStyles,
    TeacherStyle,
    TeacherStyleError,
)
from lfd_drake.demos.teachers import (
    RecordDemonstration,
    RecordDemonstrations,
    Teacher,
)
from lfd_drake.resources import models_dir, scenario_file
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.scripted import OBJECT_GEOMETRY, LidPathParams, lid_path
from lfd_drake.sim.station import SolveInverseKinematics
from lfd_drake.sim.systems import MakePosePath

SKILLS = ("open", "close")


@pytest.fixture(scope="module")
def runner1():
    scenario = LoadScenario(filename=scenario_file("box1"))
    return EpisodeRunner(scenario, include_cameras=False, record_period=0.1)


@pytest.fixture(scope="module")
def runner2():
    scenario = LoadScenario(filename=scenario_file("box2"))
    return EpisodeRunner(scenario, include_cameras=False, record_period=None)


@pytest.fixture(scope="module")
def recorded(runner1):
    """Demonstrations on box1, recorded once per (style, seed, skill, index, kind)."""
    cache = {}

    def record(style, seed, skill, index, kind=POSITIVE):
        key = (style, seed, skill, index, kind)
        if key not in cache:
            cache[key] = RecordDemonstration(
                runner1, Teacher(style, seed), "box1", skill, index, kind=kind
            )
        return cache[key]

    return record


def _no_diff_ik_trouble(caplog) -> None:
    bad = [
        r.getMessage() for r in caplog.records if "Differential IK" in r.getMessage()
    ]
    assert bad == [], f"the path left the Panda's reach: {bad[:3]}"


# ------------------------------------------------------------------ no simulation


def test_there_are_several_valid_styles():
    assert len(TEACHER_STYLES) >= 3
    assert {"careful", "quick", "sloppy", "hesitant"} <= set(TEACHER_STYLES)
    with pytest.raises(ValueError, match="speed"):
        TeacherStyle(name="bad", speed=(2.0, 1.0))
    with pytest.raises(ValueError, match="unknown teacher style"):
        Teacher("nobody", 0)
    with pytest.raises(ValueError, match="near-miss kind"):
        Teacher("careful", 0).Plan("box1", "open", 0, kind="fell_back")
    for skill in SKILLS:
        assert len(NEAR_MISS_KINDS[skill]) >= 3


#: Every field of the named styles, as the code had them before they moved to
#: ``teacher_styles.yaml`` (defaults, then each style's own values).
_STYLE_DEFAULTS = dict(
    description="",
    speed=(1.0, 1.0),
    pitch_deg=(25.0, 25.0),
    press=(0.006, 0.006),
    along_open=(1.0, 1.0),
    along_close=(0.75, 0.75),
    lateral=(0.0, 0.0),
    sweep_to_open=(1.8, 1.8),
    sweep_to_close=(1.2, 1.2),
    standoff=(1.0, 1.0),
    approach_height=(0.0, 0.0),
    pause=(0.3, 0.3),
    sweep_points=(6, 6),
    hesitation_prob=0.0,
    hesitation=(0.5, 0.5),
    jitter=0.0,
    extra_waypoints=(0, 0),
    keyframe_dwell=(0.4, 0.4),
    sweep_keyframes=(2, 2),
    marks_approach=True,
    marks_retreat=False,
    end_hold=0.8,
    drawer_open_to=(0.11, 0.11),
    drawer_close_to=(-0.003, -0.003),
    pour_tilt=(2.0, 2.0),
    pour_clearance=(0.06, 0.06),
    pour_aim=(0.0, 0.01),
)
_STYLE_VALUES = {
    "careful": dict(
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
        pour_tilt=(2.0, 2.2),
        pour_clearance=(0.04, 0.06),
        pour_aim=(0.0, 0.008),
    ),
    "quick": dict(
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
        pour_tilt=(1.9, 2.3),
        pour_clearance=(0.05, 0.08),
        pour_aim=(0.0, 0.015),
    ),
    "sloppy": dict(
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
        pour_tilt=(1.85, 2.3),
        pour_clearance=(0.04, 0.09),
        pour_aim=(0.0, 0.025),
    ),
    "hesitant": dict(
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
        pour_tilt=(1.9, 2.1),
        pour_clearance=(0.04, 0.07),
        pour_aim=(0.0, 0.012),
    ),
}


def test_the_shipped_styles_have_the_values_of_the_code_they_replace():
    import dataclasses as dc

    assert list(TEACHER_STYLES) == list(_STYLE_VALUES)  # the order too
    for name, own in _STYLE_VALUES.items():
        style = TEACHER_STYLES[name]
        assert style.name == name
        want = {**_STYLE_DEFAULTS, **own}
        assert {f.name for f in dc.fields(TeacherStyle)} == {"name", *want}
        for field, value in want.items():
            got = getattr(style, field)
            if isinstance(value, tuple):  # ranges are stored as lists
                assert isinstance(got, list), (name, field, got)
                got = tuple(got)
                assert [type(v) for v in got] == [type(v) for v in value]
            assert got == value and type(got) is type(value), (name, field, got)
    # A style built in code equals the one loaded from the file.
    quick = TeacherStyle(name="quick", **_STYLE_DEFAULTS | _STYLE_VALUES["quick"])
    assert quick == TEACHER_STYLES["quick"]


def test_a_bad_styles_file_names_the_file_the_style_and_the_field(tmp_path):
    good = "speed: [1.0, 1.2]"
    cases = {
        "spede: [1.0, 1.2]": "spede",  # unknown field
        "speed: [1.2, 1.0]": "'bad'.speed",  # empty range
        "speed: [1.0]": "'bad'.speed",  # not a range
        "pitch_deg: fast": "pitch_deg",  # not numbers
        "hesitation_prob: 1.5": "'bad'.hesitation_prob",
        "name: other": "name must equal its key 'bad'",
    }
    for text, field in cases.items():
        path = tmp_path / "styles.yaml"
        path.write_text(f"good:\n  {good}\nbad:\n  {text}\n")
        with pytest.raises(TeacherStyleError) as error:
            LoadTeacherStyles(path)
        message = str(error.value)
        assert str(path) in message and "bad" in message and field in message, text
    path.write_text(f"good:\n  {good}\n")
    assert LoadTeacherStyles(path)["good"].speed == [1.0, 1.2]
    with pytest.raises(TeacherStyleError, match="not found"):
        LoadTeacherStyles(tmp_path / "none.yaml")


def test_same_seed_gives_the_same_plan():
    for skill, kind in (("open", POSITIVE), ("close", "slipped")):
        a = Teacher("sloppy", 5).Plan("box1", skill, 3, kind=kind)
        b = Teacher("sloppy", 5).Plan("box1", skill, 3, kind=kind)
        np.testing.assert_array_equal(a.as_array(), b.as_array())
        np.testing.assert_array_equal(a.path_times, b.path_times)
        assert a.keyframe_indices == b.keyframe_indices and a.params == b.params
        for other in (
            Teacher("sloppy", 6).Plan("box1", skill, 3, kind=kind),
            Teacher("sloppy", 5).Plan("box1", skill, 4, kind=kind),
            Teacher("sloppy", 5).Plan("box1", skill, 3, kind=kind, attempt=1),
        ):
            assert a.as_array().shape != other.as_array().shape or not np.allclose(
                a.as_array(), other.as_array()
            )


def test_a_near_miss_transforms_the_same_nominal_plan():
    teacher = Teacher("careful", 2)
    positive = teacher.Plan("box1", "open", 1)
    dropped = teacher.Plan("box1", "open", 1, kind="dropped")
    assert dropped.intent == NEAR_MISS and positive.intent == POSITIVE
    # Same knobs but for the sweep's end, which the near-miss cuts short.
    assert dc_replace_sweep(positive.params, dropped.params.sweep_to) == dropped.params
    assert dropped.params.sweep_to < 1.4 < positive.params.sweep_to


def dc_replace_sweep(params: LidPathParams, sweep_to: float) -> LidPathParams:
    import dataclasses as dc

    return dc.replace(params, sweep_to=sweep_to)


@pytest.mark.parametrize("style", sorted(TEACHER_STYLES))
def test_keyframe_plans_mark_3_to_8_keyframes(style):
    for skill in SKILLS:
        for kind in (POSITIVE, *NEAR_MISS_KINDS[skill]):
            for index in range(3):
                plan = Teacher(style, 1).Plan("box1", skill, index, kind=kind)
                k = plan.keyframe_times
                assert 3 <= len(k) <= 8, (style, skill, kind, plan.keyframe_phases)
                assert np.all(np.diff(k) > 0)
                assert plan.keyframe_phases[-1] == "end"
                assert k[-1] == pytest.approx(plan.duration)
                assert np.all(np.diff(plan.times) > 0)
                np.testing.assert_array_equal(plan.sample_times(), k)
                assert plan.kind == kind


def test_continuous_plans_sample_at_10_hz_without_dwelling():
    keyframe = Teacher("careful", 4, mode="keyframe").Plan("box1", "open", 0)
    continuous = Teacher("careful", 4, mode="continuous").Plan("box1", "open", 0)
    t = continuous.sample_times()
    np.testing.assert_allclose(np.diff(t), 0.1)
    assert t[0] == 0.0 and continuous.duration - 0.1 < t[-1] <= continuous.duration
    # The keyframe teacher pauses at each keyframe: the same demo takes longer.
    n = len(keyframe.keyframe_indices)
    assert keyframe.duration > continuous.duration + 0.3 * (n - 1)
    assert 3 <= len(continuous.keyframe_times) <= 8
    assert continuous.keyframe_phases == keyframe.keyframe_phases


def test_teachers_differ_measurably():
    def plans(style):
        return [Teacher(style, 0).Plan("box1", "open", i) for i in range(5)]

    careful, quick, sloppy = plans("careful"), plans("quick"), plans("sloppy")
    mean = lambda ps: np.mean([p.duration for p in ps])  # noqa: E731
    assert mean(careful) > 1.8 * mean(quick)

    # Path shape, in normalised time: careful vs sloppy differ by > 1 cm RMS.
    def resampled(p, n=200):
        u = np.linspace(0, 1, n)
        P = np.array([X.translation() for X in p.path_poses_O])
        s = p.path_times / p.duration
        return np.column_stack([np.interp(u, s, P[:, j]) for j in range(3)])

    rms = np.mean(
        [
            np.sqrt(np.mean(np.sum((resampled(a) - resampled(b)) ** 2, axis=1)))
            for a, b in zip(careful, sloppy, strict=True)
        ]
    )
    assert rms > 0.01
    assert np.mean([len(p.keyframe_indices) for p in careful]) > np.mean(
        [len(p.keyframe_indices) for p in quick]
    )


def test_hand_jitter_is_smooth_and_a_few_mm():
    jitter = HandJitter.Draw(np.random.default_rng(0), 0.004)
    t = np.arange(0.0, 60.0, 0.05)
    offsets = np.array([jitter.At(ti) for ti in t])
    rms = np.sqrt(np.mean(offsets**2, axis=0))
    assert np.all((rms > 0.002) & (rms < 0.007))
    assert np.max(np.linalg.norm(np.diff(offsets, axis=0), axis=1)) < 0.002
    none = HandJitter.Draw(np.random.default_rng(0), 0.0)
    assert np.all(none.At(1.3) == 0)


def test_holds_are_real_stops():
    steady = TeacherStyle(name="steady", hesitation_prob=1.0, hesitation=(1.0, 1.0))
    plan = Teacher(steady, 0).Plan("box1", "open", 0)
    assert "hesitate" in plan.phases
    traj = MakePosePath(plan.path_times, plan.path_poses_O)
    holds = 0
    for i in range(len(plan.times) - 1):
        p = plan.poses_O[i].translation()
        if np.array_equal(p, plan.poses_O[i + 1].translation()):
            holds += 1
            for t in np.linspace(plan.times[i], plan.times[i + 1], 25):
                assert np.linalg.norm(traj.GetPose(t).translation() - p) < 1e-3
    assert holds >= len(plan.keyframe_indices) - 1  # dwells (+ the hesitation)
    # The station spline through the dense path passes every waypoint.
    for t, X in zip(plan.times, plan.poses_O, strict=True):
        assert np.linalg.norm(traj.GetPose(t).translation() - X.translation()) < 1e-6


def test_outcome_thresholds_and_mismatch_reasons():
    assert OPEN_SUCCESS_ANGLE == 1.5 and CLOSE_SUCCESS_ANGLE == 0.15
    assert MAX_DISPLACEMENT == 0.02
    assert LabelOutcome("open", 1.6, 0.0) and not LabelOutcome("open", 1.4, 0.0)
    assert not LabelOutcome("open", 2.0, 0.03)
    assert LabelOutcome("close", 0.1, 0.01) and not LabelOutcome("close", 0.2, 0.0)
    teacher = Teacher("quick", 0)
    dropped = teacher.Plan("box1", "open", 0, kind="dropped")
    positive = teacher.Plan("box1", "open", 0)
    opened = Outcome(True, 2.0, 0.0, 2.0, 0.0, 0.001)
    lifted = Outcome(False, 0.0, 0.0, 1.2, 0.0, 0.001)
    barely = Outcome(False, 0.0, 0.0, 0.1, 0.0, 0.001)
    assert Mismatch(positive, opened) is None and Mismatch(dropped, lifted) is None
    assert "positive failed" in Mismatch(positive, lifted)
    assert "succeeded" in Mismatch(dropped, opened)
    assert "not close enough" in Mismatch(dropped, barely)


def test_geometry_table_has_the_models_walls():
    plant = MultibodyPlant(0.004)
    parser = Parser(plant)
    for name in OBJECT_GEOMETRY:
        parser.AddModels(str(models_dir() / f"{name}.sdf"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for name, geom in OBJECT_GEOMETRY.items():
        lid = plant.GetBodyByName("lid", plant.GetModelInstanceByName(name))
        tip_x = lid.EvalPoseInWorld(context).translation()[0] - geom.lid_length
        text = (models_dir() / f"{name}.sdf").read_text()
        front = _wall_face(text, "front_wall_collision", axis=0, sign=-1)
        side = _wall_face(text, "left_wall_collision", axis=1, sign=+1)
        assert front - tip_x == pytest.approx(geom.front_overhang, abs=1e-6)
        assert side == pytest.approx(geom.half_width, abs=1e-6)


def _wall_face(sdf: str, collision: str, axis: int, sign: int) -> float:
    """Outer face coordinate of a box collision from the SDF text."""
    import re

    block = sdf[sdf.index(f'<collision name="{collision}">') :]
    pose = [float(v) for v in re.search(r"<pose>([^<]+)</pose>", block)[1].split()]
    size = [float(v) for v in re.search(r"<size>([^<]+)</size>", block)[1].split()]
    return pose[axis] + sign * size[axis] / 2


def test_plans_stay_within_reach(box1_scenario):
    from pydrake.math import RigidTransform, RollPitchYaw

    from lfd_drake.sim.station import MakeControllerPlant

    plant = MakeControllerPlant(box1_scenario)
    obj = box1_scenario.objects[0]
    corners = [
        RigidTransform(RollPitchYaw(0, 0, np.radians(yaw)), [x, y, 0])
        for x, y, yaw in (
            (obj.x_range[1], obj.y_range[0], obj.yaw_range_deg[0]),
            (obj.x_range[0], obj.y_range[1], obj.yaw_range_deg[1]),
        )
    ]
    plans = [
        Teacher("sloppy", 3).Plan("box1", "open", 0, kind="pushed_box"),
        Teacher("careful", 3).Plan("box1", "close", 0, kind="pushed_box"),
        Teacher("hesitant", 3).Plan("box1", "open", 0),
    ]
    for plan in plans:
        for X_WO in corners:
            for i in plan.keyframe_indices:
                X_WE = X_WO @ plan.poses_O[i]
                assert (
                    SolveInverseKinematics(box1_scenario, X_WE, controller_plant=plant)
                    is not None
                ), (plan.kind, plan.phases[i], X_WE.translation())


# ------------------------------------------------------------------ physics


@pytest.mark.parametrize(
    "style, skill, index",
    [
        ("careful", "open", 0),
        ("sloppy", "open", 1),
        ("quick", "close", 0),
        ("hesitant", "close", 1),
    ],
)
def test_positives_succeed_by_physics(recorded, style, skill, index, caplog):
    caplog.set_level(logging.WARNING)
    demo = recorded(style, 7, skill, index)
    assert demo.success and demo.label == POSITIVE == demo.intent
    if skill == "open":
        assert demo.openings[0] < 0.01 and demo.final_opening > OPEN_SUCCESS_ANGLE
    else:
        assert demo.openings[0] > 1.9 and demo.final_opening < CLOSE_SUCCESS_ANGLE
    assert demo.displacement < MAX_DISPLACEMENT
    assert demo.teacher == style and demo.near_miss_kind == ""
    assert len(demo.opening_times) == len(demo.openings) > 10
    log = demo.trajectory
    assert log is not None and log.metadata["kind"] == POSITIVE
    assert log.times[-1] == pytest.approx(demo.plan.duration + 1.5, abs=0.15)
    assert log.metadata["keyframe_times"] == pytest.approx(
        list(demo.plan.keyframe_times)
    )
    _no_diff_ik_trouble(caplog)


NEAR_MISSES = [
    (skill, kind, style)
    for skill in SKILLS
    for kind, style in zip(
        NEAR_MISS_KINDS[skill], ("careful", "quick", "sloppy", "hesitant"), strict=True
    )
]


@pytest.mark.parametrize("skill, kind, style", NEAR_MISSES)
def test_near_misses_fail_by_physics_but_almost_succeed(
    recorded, skill, kind, style, caplog
):
    caplog.set_level(logging.WARNING)
    demo = recorded(style, 7, skill, 0, kind)
    assert not demo.success and demo.label == NEAR_MISS == demo.intent
    assert demo.kind == demo.near_miss_kind == kind
    assert demo.progress >= NEAR_MISS_KINDS[skill][kind].min_progress
    if kind == "pushed_box":
        assert demo.displacement > MAX_DISPLACEMENT
    elif skill == "open":
        # The lid was lifted well clear of the box, then fell shut.
        assert demo.outcome.max_opening > 0.25
        assert demo.final_opening < OPEN_SUCCESS_ANGLE
    else:
        # The lid was pushed toward vertical, then fell back open.
        assert demo.outcome.min_opening < 1.9
        assert demo.final_opening > CLOSE_SUCCESS_ANGLE
    _no_diff_ik_trouble(caplog)


def test_same_seed_reproduces_the_simulation(recorded, runner1):
    first = recorded("quick", 7, "close", 0)
    again = RecordDemonstration(runner1, Teacher("quick", 7), "box1", "close", 0)
    assert again.attempt == first.attempt
    np.testing.assert_array_equal(again.plan.as_array(), first.plan.as_array())
    assert abs(again.final_opening - first.final_opening) < 1e-9
    np.testing.assert_allclose(again.openings, first.openings, atol=1e-9)
    np.testing.assert_array_equal(again.X_WO.GetAsMatrix4(), first.X_WO.GetAsMatrix4())


def test_box2_positive_and_near_miss(runner2):
    positives, near_misses = RecordDemonstrations(
        runner2, [Teacher("careful", 1)], "box2", "open", 1
    )
    (positive,), (near_miss,) = positives, near_misses
    assert positive.success and positive.final_opening > OPEN_SUCCESS_ANGLE
    assert positive.displacement < MAX_DISPLACEMENT
    assert not near_miss.success and near_miss.kind == next(
        iter(NEAR_MISS_KINDS["open"])
    )
    assert near_miss.outcome.max_opening > 0.8


def test_a_positive_that_cannot_succeed_is_redrawn_then_refused(runner1):
    timid = TeacherStyle(
        name="timid",
        speed=(0.5, 0.5),
        sweep_to_open=(0.3, 0.4),
        keyframe_dwell=(0.1, 0.1),
    )
    with pytest.raises(
        DemonstrationError, match=r"(?s)attempt 0: positive failed.*attempt 1"
    ):
        RecordDemonstration(
            runner1, Teacher(timid, 0), "box1", "open", 0, max_attempts=2
        )


def test_a_failed_positive_is_redrawn_with_a_new_sub_seed(runner1):
    unsure = TeacherStyle(
        name="unsure",
        speed=(0.5, 0.5),
        sweep_to_open=(0.3, 1.9),
        keyframe_dwell=(0.1, 0.1),
    )
    teacher = Teacher(unsure, 0)
    # An index whose first draw stops far below vertical and whose second is past it.
    index = next(
        i
        for i in range(100)
        if teacher.Plan("box1", "open", i).params.sweep_to < 0.8
        and teacher.Plan("box1", "open", i, attempt=1).params.sweep_to > 1.7
    )
    demo = RecordDemonstration(runner1, teacher, "box1", "open", index)
    assert demo.attempt == 1 and demo.success
    assert len(demo.rejected) == 1 and "positive failed" in demo.rejected[0]
    assert demo.plan.attempt == 1


def test_lid_path_names_the_lid_angle_it_follows():
    geom = OBJECT_GEOMETRY["box1"]
    path = lid_path(geom, "open", LidPathParams(sweep_to=1.7, sweep_points=5))
    sweep = [th for th, n in zip(path.thetas, path.names, strict=True) if n == "sweep"]
    np.testing.assert_allclose(sweep, np.linspace(0.34, 1.7, 5))
    assert np.isnan(path.thetas[0]) and np.isnan(path.thetas[-1])
    with pytest.raises(ValueError, match="skill"):
        lid_path(geom, "pour")


# ------------------------------------------------------------------ more objects


@pytest.fixture(scope="module")
def drawer_runner():
    scenario = LoadScenario(filename=scenario_file("drawer"))
    return EpisodeRunner(scenario, include_cameras=False, record_period=None)


def test_drawer_thresholds_kinds_and_labels():
    assert SuccessThreshold("open", "drawer") == DRAWER_OPEN_SUCCESS == 0.08
    assert SuccessThreshold("close", "drawer") == DRAWER_CLOSE_SUCCESS == 0.01
    assert SuccessThreshold("open", "oct1") == OPEN_SUCCESS_ANGLE
    # A drawer's opening is in metres: 0.1 m open is a success, 0.1 rad is not.
    assert LabelOutcome("open", 0.1, 0.0, "drawer")
    assert not LabelOutcome("open", 0.1, 0.0, "sqr1")
    assert not LabelOutcome("open", 0.1, 0.03, "drawer")
    assert LabelOutcome("close", 0.005, 0.0, "drawer")
    assert not LabelOutcome("close", 0.02, 0.0, "drawer")
    for skill in SKILLS:
        assert NearMissKinds("oct1", skill) is NEAR_MISS_KINDS[skill]
        kinds = NearMissKinds("drawer", skill)
        assert len(kinds) == 3 and not set(kinds) & {"ajar", "dropped", "fell_back"}
        for kind in (POSITIVE, *kinds):
            plan = Teacher("sloppy", 2).Plan("drawer", skill, 0, kind=kind)
            assert plan.object_name == "drawer" and plan.kind == kind
            assert np.nanmax(plan.thetas) <= 0.25  # openings in metres
    with pytest.raises(ValueError, match="known"):
        Teacher("quick", 0).Plan("no_such_box", "open", 0)


@pytest.mark.parametrize(
    "skill, kind, style",
    [
        ("open", POSITIVE, "careful"),
        ("open", "dragged", "sloppy"),
        ("close", POSITIVE, "sloppy"),
        ("close", "stopped_short", "quick"),
    ],
)
def test_drawer_demonstrations_are_labelled_by_physics(
    drawer_runner, skill, kind, style, caplog
):
    caplog.set_level(logging.WARNING)
    demo = RecordDemonstration(
        drawer_runner, Teacher(style, 7), "drawer", skill, 0, kind=kind
    )
    threshold = SuccessThreshold(skill, "drawer")
    if skill == "open":
        assert demo.openings[0] < 0.005
    else:
        assert demo.openings[0] > 0.11
    if kind == POSITIVE:
        assert demo.success and demo.displacement < MAX_DISPLACEMENT
        if skill == "open":
            assert demo.final_opening >= threshold
        else:
            assert demo.final_opening <= threshold
        _no_diff_ik_trouble(caplog)
        return
    assert not demo.success and demo.near_miss_kind == kind
    assert demo.progress >= NearMissKinds("drawer", skill)[kind].min_progress
    if kind in ("dragged", "shoved"):  # the goal reached, the cabinet moved
        assert demo.displacement > MAX_DISPLACEMENT
    elif skill == "open":
        assert demo.final_opening < threshold
    else:
        assert demo.final_opening > threshold


def test_octagonal_box_teacher_positive_and_near_miss():
    # The lid near-misses are shared with box1 (tested above); the octagon's
    # narrow lip is what could make a teacher's positive miss.
    scenario = LoadScenario(filename=scenario_file("oct1"))
    runner = EpisodeRunner(scenario, include_cameras=False, record_period=None)
    teacher = Teacher("quick", 4)
    positive = RecordDemonstration(runner, teacher, "oct1", "open", 1)
    assert positive.success and positive.final_opening > OPEN_SUCCESS_ANGLE
    near_miss = RecordDemonstration(
        runner, teacher, "oct1", "close", 1, kind="fell_back"
    )
    assert not near_miss.success and near_miss.final_opening > CLOSE_SUCCESS_ANGLE
    assert near_miss.outcome.min_opening < 1.9
