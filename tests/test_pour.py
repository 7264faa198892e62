"""The Pour skill's world: bowl, ladle, pasta, the fill fraction and scripted pours."""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from lfd_drake.cli import main
from lfd_drake.data.load import load_dataset
from lfd_drake.data.summary import summarize
from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.near_misses import POUR_NEAR_MISS_KINDS, NearMissKinds
from lfd_drake.demos.outcome import (
    POUR_SUCCESS_FRACTION,
    LabelOutcome,
    Mismatch,
    OutcomeOf,
)
from lfd_drake.demos.teachers import Teacher
from lfd_drake.resources import diagrams_dir, models_dir
from lfd_drake.sim.pour import (
    CONTAINER_GEOMETRY,
    LADLE,
    PiecePositions,
    PourPathParams,
    fraction_in_cup,
    fraction_inside,
    piece_grid,
    pour_path,
)
from lfd_drake.sim.scenario import LoadScenario, PiecesConfig, ScenarioError
from lfd_drake.sim.scripted import to_world
from lfd_drake.sim.station import ConfigurePackageMap, GetPlant
from lfd_drake.tools.pour_sweep import bench_pour

BOWL = diagrams_dir() / "bowl.scenario.yaml"
OCT1 = diagrams_dir() / "oct1_pour.scenario.yaml"


def _geometry_bounds(name: str) -> dict[str, np.ndarray]:
    """Per collision geometry of ``name``'s model: the corners of its shape's
    bounding box in the model's body frame (boxes and cylinders)."""
    from pydrake.geometry import Box, Cylinder, SceneGraph

    plant = MultibodyPlant(0.0)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    ConfigurePackageMap(parser)
    parser.AddModels(str(models_dir() / f"{name}.sdf"))
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    out = {}
    for body_index in plant.GetBodyIndices(plant.GetModelInstanceByName(name)):
        body = plant.get_body(body_index)
        for gid in plant.GetCollisionGeometriesForBody(body):
            shape = inspector.GetShape(gid)
            X_BG = inspector.GetPoseInFrame(gid)
            if isinstance(shape, Box):
                half = np.array([shape.width(), shape.depth(), shape.height()]) / 2
            elif isinstance(shape, Cylinder):
                half = np.array([shape.radius(), shape.radius(), shape.length() / 2])
            else:
                continue
            corners = (
                np.array(
                    [[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
                )
                * half
            )
            out[inspector.GetName(gid).split("::")[-1]] = X_BG.multiply(corners.T).T
    return out


def test_container_and_ladle_tables_match_the_models():
    bowl = _geometry_bounds("bowl")
    walls = np.vstack([c for n, c in bowl.items() if "wall" in n])
    # The rim: the walls' top, at the geometry table's height.
    assert walls[:, 2].max() == pytest.approx(
        CONTAINER_GEOMETRY["bowl"].rim_height, abs=0.004
    )
    # The scenario's interior reaches the rim's inner edge, not past the wall.
    scenario = LoadScenario(filename=BOWL)
    radius = scenario.objects[0].interior_radius
    rim = np.hypot(walls[:, 0], walls[:, 1])
    assert rim.max() > radius > np.percentile(rim, 40)
    # The floor a pile rests on: the bowl's floor disc, oct1's bottom plates.
    disc = bowl["floor_collision"]
    geometry = CONTAINER_GEOMETRY["bowl"]
    assert disc[:, 2].max() == pytest.approx(geometry.floor_height, abs=1e-6)
    assert disc[:, 0].max() == pytest.approx(geometry.floor_radius + 0.004, abs=1e-6)
    oct1_model = _geometry_bounds("oct1")
    bottom = np.vstack([c for n, c in oct1_model.items() if n.startswith("bottom")])
    geometry = CONTAINER_GEOMETRY["oct1"]
    assert bottom[:, 2].max() == pytest.approx(geometry.floor_height, abs=1e-6)
    # The back wall's inner face (every flat is as far from O's z).
    inner = oct1_model["back_wall_collision"][:, 0].min()
    assert geometry.floor_radius == pytest.approx(inner, abs=1e-6)
    oct1 = LoadScenario(filename=OCT1).objects[0]
    assert oct1.interior_height > CONTAINER_GEOMETRY["oct1"].rim_height
    ladle = _geometry_bounds("ladle")
    floor = ladle["floor_collision"]
    # The cup floor's top face centre is the table's p_GF, and the scenario's.
    top = floor[floor[:, 2] > floor[:, 2].mean()]
    np.testing.assert_allclose(top.mean(axis=0), LADLE.p_GF, atol=1e-6)
    np.testing.assert_allclose(scenario.pieces.p_BF, LADLE.p_GF, atol=1e-9)
    wall = ladle["wall_far_collision"]
    assert wall[:, 2].max() - top[0, 2] == pytest.approx(LADLE.wall_height, abs=1e-6)
    assert scenario.pieces.wall_height == pytest.approx(LADLE.wall_height)
    # Only the cup collides: the handle passes between the fingers.
    assert not any("handle" in n for n in ladle)


def test_piece_grid_starts_apart_inside_the_cup():
    config = PiecesConfig(model_instance="pasta")
    p = piece_grid(config, 30)
    assert p.shape == (30, 3)
    gaps = np.linalg.norm(p[:, None] - p[None], axis=-1) + np.eye(30)
    assert gaps.min() >= config.pitch - 1e-12 > 2 * config.radius
    d = p - np.asarray(config.p_BF)
    assert np.all(np.abs(d[:, :2]) + config.radius < np.array(config.inner_size) / 2)
    assert d[:, 2].min() == pytest.approx(config.radius + 0.001)
    assert d[:, 2].max() + config.radius < config.wall_height
    with pytest.raises(ValueError, match="does not fit"):
        piece_grid(dc.replace(config, radius=0.06, pitch=0.13), 3)


def test_fraction_inside_counts_the_cylinder_of_the_container_frame():
    X_WO = RigidTransform([0.5, 0.1, 0.0])
    p_W = np.array(
        [
            [0.5, 0.1, 0.02],  # centre
            [0.59, 0.1, 0.05],  # inside the radius
            [0.61, 0.1, 0.05],  # outside the radius
            [0.5, 0.1, 0.2],  # above
            [0.5, 0.1, -0.01],  # below the table
        ]
    )
    assert fraction_inside(X_WO, p_W, 0.10, 0.09) == pytest.approx(2 / 5)
    assert fraction_inside(X_WO, p_W[:0], 0.10, 0.09) == 0.0


def test_scenario_rejects_a_container_without_contents_and_crowded_pieces():
    with pytest.raises(ScenarioError, match=r"objects\[0\]: a container needs"):
        LoadScenario(filename=BOWL, data="objects: [{name: bowl, kind: container}]")
    with pytest.raises(ScenarioError, match=r"pieces\.pitch .* twice pieces\.radius"):
        LoadScenario(filename=BOWL, data="pieces: {pitch: 0.01}")
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.outcome_joint is empty"):
        LoadScenario(
            filename=BOWL,
            data="objects: [{name: bowl, kind: drawer, outcome_joint: ''}]",
        )


@pytest.fixture(scope="module")
def bowl_runner():
    return EpisodeRunner(LoadScenario(filename=BOWL), include_cameras=False)


def _pour(runner: EpisodeRunner, name: str, params: PourPathParams, seed: int):
    X_WO = runner.Reset(np.random.default_rng(seed))
    times, poses, names = pour_path(CONTAINER_GEOMETRY[name], params).as_tuple()
    result = runner.Run(times, to_world(X_WO[name], poses), X_WO=X_WO)
    plant = GetPlant(runner.station)
    context = plant.GetMyContextFromRoot(runner.simulator.get_context())
    return result, plant, context


def test_a_scripted_pour_fills_the_bowl_and_perception_sees_it():
    scenario = LoadScenario(filename=BOWL)
    runner = EpisodeRunner(
        scenario, record_period=None, perception_object="bowl", camera_holds=False
    )
    X_WO = runner.Reset(np.random.default_rng(2))
    times, poses, _ = pour_path(CONTAINER_GEOMETRY["bowl"]).as_tuple()
    result = runner.Run(
        times, to_world(X_WO["bowl"], poses), X_WO=X_WO, sample_times=[0.5, 8.0, 10.0]
    )
    outcome = OutcomeOf(result, "bowl", "pour")
    assert result.final_opening["bowl"] >= POUR_SUCCESS_FRACTION
    assert outcome.success and outcome.displacement < 0.005
    assert outcome.start_opening == 0.0
    plant = GetPlant(runner.station)
    context = plant.GetMyContextFromRoot(runner.simulator.get_context())
    assert fraction_in_cup(plant, context, scenario.pieces) == 0.0
    # The pieces rest in the bowl, below its rim.
    P = PiecePositions(plant, context, scenario.pieces)
    assert P[:, 2].max() < CONTAINER_GEOMETRY["bowl"].rim_height
    # Perception: the round bowl found within a few millimetres in every frame...
    frames = result.frames
    assert not frames["no_observation"].any()
    err = np.linalg.norm(
        frames["X_WO"][:, :2, 3] - X_WO["bowl"].translation()[:2], axis=1
    )
    assert err.max() < 0.006
    # ... and its features changed by the pasta in it: the empty bowl (0.5 s) is
    # further from the full one than the full one's two frames are from each other.
    F = frames["features"]
    full = np.linalg.norm(F[1] - F[2])
    assert min(np.linalg.norm(F[0] - F[1]), np.linalg.norm(F[0] - F[2])) > 1.5 * full


def test_a_level_ladle_keeps_its_pasta_while_the_arm_moves():
    # The pour path without the tilt (the sweep of `lfd-drake bench pour`): 8 s
    # of moving above the bowl and back.
    knobs = {"tilt": 0.0, "t_hold": 0.5}
    times, _, _ = pour_path(
        CONTAINER_GEOMETRY["bowl"], dc.replace(PourPathParams(), **knobs)
    ).as_tuple()
    assert times[-1] > 5.0
    result = bench_pour(str(BOWL), pours={"level": knobs}, progress=False)
    level = result["pours"]["level"]
    assert level["in_ladle"] == 1.0 and level["fill"] == 0.0 and level["most"] == 0.0
    assert level["moved_cm"] < 0.5 and level["realtime_factor"] > 0
    assert not LabelOutcome("pour", level["fill"], 0.0)


def test_a_scripted_pour_fills_the_open_oct1(oct1_runner):
    result, plant, context = _pour(oct1_runner, "oct1", PourPathParams(), seed=5)
    assert result.final_opening["oct1"] >= POUR_SUCCESS_FRACTION
    assert result.object_displacement["oct1"] < 0.005
    # The lid stays open on its stop: the pasta went in through the top.
    instance = plant.GetModelInstanceByName("oct1")
    lid = plant.GetJointByName("lid_hinge", instance).get_angle(context)
    assert lid == pytest.approx(2.0, abs=0.05)


def test_pour_plans_mark_keyframes_and_reproduce():
    teacher = Teacher("careful", 7, mode="keyframe")
    plan = teacher.Plan("bowl", "pour", 2)
    assert plan.phases[0] == "start" and "tilt" in plan.phases
    assert 3 <= len(plan.keyframe_indices) <= 8
    # Keyframes: the start, the cup above the bowl, some of the tilt, the end.
    marked = {plan.phases[i] for i in plan.keyframe_indices}
    assert {"start", "lower", "tilt", "end"} <= marked
    assert np.array_equal(plan.as_array(), teacher.Plan("bowl", "pour", 2).as_array())
    other = teacher.Plan("bowl", "pour", 2, kind="too_little")
    assert other.params.tilt < 1.5 < plan.params.tilt
    with pytest.raises(ValueError, match="unknown pour near-miss kind 'ajar'"):
        teacher.Plan("bowl", "pour", 2, kind="ajar")
    assert set(NearMissKinds("oct1", "pour")) == {
        "spilled",
        "too_little",
        "early",
        "too_fast",
    }


@pytest.fixture(scope="module")
def oct1_runner():
    return EpisodeRunner(LoadScenario(filename=OCT1), include_cameras=False)


def test_a_draw_out_of_reach_is_drawn_again(oct1_runner):
    from lfd_drake.demos.outcome import DemonstrationError
    from lfd_drake.demos.teachers import RecordDemonstration

    # The standard dataset's oct1 pour #38 (the hesitant teacher's, seed 1, its
    # index 19): its first draw starts out of the arm's reach. That draw is a
    # rejected attempt, like one whose outcome disagrees (the build then kept
    # attempt 1); with one attempt allowed the error says why.
    teacher = Teacher("hesitant", 1, mode="keyframe")
    with pytest.raises(DemonstrationError, match="attempt 0: no IK solution for"):
        RecordDemonstration(oct1_runner, teacher, "oct1", "pour", 19, max_attempts=1)


@pytest.mark.parametrize(
    "name, kind",
    [("bowl", k) for k in sorted(POUR_NEAR_MISS_KINDS)]
    # The early pour starts furthest out: within the arm's reach over the higher
    # oct1 too.
    + [("oct1", "early")],
)
def test_each_pour_near_miss_fails_by_physics(request, name, kind):
    runner = request.getfixturevalue(f"{name}_runner")
    teacher = Teacher("quick", 1, mode="continuous")
    plan = teacher.Plan(name, "pour", 0, kind=kind)
    X_WO = runner.Reset(teacher.Rng(name, "pour", 0, 0, "world"))
    result = runner.Run(list(plan.path_times), plan.path_W(X_WO[name]), X_WO=X_WO)
    outcome = OutcomeOf(result, name, "pour")
    assert not outcome.success
    assert outcome.final_opening < POUR_SUCCESS_FRACTION
    assert Mismatch(plan, outcome) is None  # failed, and "almost" enough


def test_record_pours_into_the_bowl_labelled_by_physics(tmp_path, capsys):
    out = tmp_path / "demos"
    argv = ["record", "--object", "bowl", "--skill", "pour", "--mode", "keyframe"]
    argv += ["--positives", "1", "--near-misses", "1", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    [row] = summarize(out, errors=[])
    assert (row.n_positive, row.n_near_miss) == (1, 1)
    assert row.label_agreement == 1.0 and row.no_observation_fraction == 0.0
    demos = load_dataset(out)
    fills = {d.label: d.final_opening for d in demos}
    assert fills["positive"] >= POUR_SUCCESS_FRACTION > fills["near_miss"]
    # The perceived bowl is where the physics put it.
    for d in demos:
        X_true = np.array(d.params["true_X_WO"])
        err = np.linalg.norm(d.X_WO[:, :2, 3] - X_true[:2, 3], axis=1)
        assert err.max() < 0.01, (d.label, err)
    rc = main(["record", "--object", "box1", "--skill", "pour", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc != 0 and "--skill pour --object box1: box1 cannot be poured into" in err
    # A demo does not store where each piece was: no side-car features by
    # re-rendering, said in one line, nothing written.
    rc = main(["dataset", "features", str(out), "--kinds", "vfh"])
    err = capsys.readouterr().err
    assert rc != 0 and "pieces.model_instance: pasta" in err
    assert not any((out / "features").glob("*"))


def test_pour_path_rejects_phases_without_time():
    geometry = CONTAINER_GEOMETRY["bowl"]
    with pytest.raises(ValueError, match="pour path: t_tilt must be positive"):
        pour_path(geometry, PourPathParams(t_tilt=0.0))
    # A hold of 0 s is no hold: the waypoint is left out, the times increase.
    times, _, names = pour_path(geometry, PourPathParams(t_hold=0.0)).as_tuple()
    assert "hold" not in names and np.all(np.diff(times) > 0)
    times, _, names = pour_path(geometry, PourPathParams(early=1.8)).as_tuple()
    assert names[:3] == ["start", "tilt", "approach"] and np.all(np.diff(times) > 0)


def test_perception_probe_scores_part_filled_containers():
    from lfd_drake.perception.evaluate import PerceptionProbe
    from lfd_drake.sim.pour import pile_in_container

    # The static pile: on the floor disc, within the interior, no two pieces
    # overlapping, the lowest layer first.
    geometry = CONTAINER_GEOMETRY["bowl"]
    pile = pile_in_container(geometry, 30, 0.01, np.random.default_rng(0))
    assert pile.shape == (30, 3)
    assert np.hypot(pile[:, 0], pile[:, 1]).max() <= geometry.floor_radius - 0.01
    assert pile[:, 2].min() == pytest.approx(geometry.floor_height + 0.0105)
    gaps = np.linalg.norm(pile[:, None] - pile[None], axis=2) + np.eye(30)
    assert gaps.min() >= 0.02
    for path, name in ((BOWL, "bowl"), (OCT1, "oct1")):
        scenario = LoadScenario(filename=path, data="cameras: {camera: {rgb: false}}")
        probe = PerceptionProbe(scenario, name)
        rng = np.random.default_rng(1)
        empty = probe.View(rng, fill=0.0, arm_near_box=True)
        full = probe.View(rng, fill=0.8, X_WO=empty["true_X_WO"])
        assert empty["true_state"] == 0.0 and full["true_state"] == 0.8
        # 24 of the 30 pieces in the container count as part of it; the others
        # stay in the ladle (the self-filter's), or above the cut.
        assert len(full["true_contents"]) == 24 and not empty["true_contents"]
        for view in (empty, full):
            score = probe.Score(view)
            assert view["pose_valid"] and score["iou"] > 0.95, (name, score)
            assert score["pos_err_cm"] < 1.0 and score["robot_removed_fraction"] == 1.0

        # The pasta is in the cloud: points above the floor inside the rim.
        def inside(v):
            p = v["true_X_WO"].inverse().multiply(v["points"].T).T
            near = np.hypot(p[:, 0], p[:, 1]) < geometry.floor_radius - 0.02
            return np.count_nonzero(near & (p[:, 2] > 0.03))

        assert inside(full) > inside(empty) + 50, name
