"""The station: models, scenario files, control, contact physics, camera, replay."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator

from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.resources import diagrams_dir, models_dir, scenario_file
from lfd_drake.sim.panda import HOME_Q, PANDA_URDF, ensure_panda_model
from lfd_drake.sim.replay import MeshcatHtmlPaths, ReplayInMeshcat, TrajectoryLog
from lfd_drake.sim.scenario import LoadScenario, ScenarioError
from lfd_drake.sim.scripted import OBJECT_GEOMETRY
from lfd_drake.sim.station import (
    ConfigurePackageMap,
    GetPlant,
    MakeControllerPlant,
    MakeStation,
    RandomizeObjects,
    ResetRobot,
)

SCENARIOS = sorted(diagrams_dir().glob("*.scenario.yaml"))
DMD_FILES = sorted(
    p for p in models_dir().glob("*.dmd.yaml") if "drake_models" not in p.name
)


def _parser():
    plant = MultibodyPlant(0.002)
    parser = Parser(plant)
    ConfigurePackageMap(parser)
    return plant, parser


@pytest.mark.parametrize(
    "sdf", sorted(models_dir().glob("*.sdf")), ids=lambda p: p.name
)
def test_every_model_file_parses(sdf):
    plant, parser = _parser()
    instances = parser.AddModels(str(sdf))
    plant.Finalize()
    assert len(instances) == 1
    assert plant.num_bodies() >= 2


def test_offline_panda_is_actuated_and_filtered(tmp_path):
    pkg = ensure_panda_model(tmp_path / "cache")
    assert (pkg / PANDA_URDF).exists() and (pkg / "package.xml").exists()
    assert not list(pkg.glob("meshes/*.stl")) and list(pkg.glob("meshes/*.obj"))
    # A second call reuses the cache.
    assert ensure_panda_model(tmp_path / "cache") == pkg
    plant, parser = _parser()
    parser.AddModels(str(pkg / PANDA_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_link0"))
    plant.Finalize()
    assert plant.num_actuators() == 9 and plant.num_positions() == 9
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.r_[HOME_Q, 0.0, 0.0])
    # Forward kinematics of Franka's modified-DH table: panda_link8 at about
    # [0.307, 0, 0.590] at home.
    p = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName("panda_link8"))
    np.testing.assert_allclose(p.translation(), [0.307, 0.0, 0.590], atol=2e-3)


def test_home_pose_has_no_self_collision(box1_scenario):
    station = MakeStation(box1_scenario, include_cameras=False)
    context = station.CreateDefaultContext()
    RandomizeObjects(station, context, box1_scenario, np.random.default_rng(0))
    ResetRobot(station, context, box1_scenario)
    query = station.GetOutputPort("query_object").Eval(context)
    pairs = query.ComputePointPairPenetration()
    plant = GetPlant(station)
    inspector = query.inspector()
    panda = plant.GetModelInstanceByName("panda")

    def instance(geometry_id):
        return plant.GetBodyFromFrameId(
            inspector.GetFrameId(geometry_id)
        ).model_instance()

    robot_pairs = [
        p for p in pairs if instance(p.id_A) == panda and instance(p.id_B) == panda
    ]
    assert robot_pairs == []


@pytest.mark.parametrize("dmd", DMD_FILES, ids=lambda p: p.name)
def test_every_directive_fragment_parses(dmd):
    plant, parser = _parser()
    directives = LoadModelDirectives(str(dmd))
    if any(
        d.add_weld and d.add_weld.parent.startswith("panda::")
        for d in directives.directives
    ):
        # A tool fragment (the ladle) is welded to the robot: add the robot first.
        robot = LoadModelDirectives(str(models_dir() / "panda.dmd.yaml"))
        ProcessModelDirectives(robot, plant, parser)
    added = ProcessModelDirectives(directives, plant, parser)
    plant.Finalize()
    assert len(added) >= 1


def test_objects_geometry_table_matches_the_models(box1_scenario):
    plant, parser = _parser()
    for name in OBJECT_GEOMETRY:
        parser.AddModels(str(models_dir() / f"{name}.sdf"))
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for name, geom in OBJECT_GEOMETRY.items():
        instance = plant.GetModelInstanceByName(name)
        X_OL = plant.GetBodyByName("lid", instance).EvalPoseInWorld(context)
        np.testing.assert_allclose(
            [X_OL.translation()[0], X_OL.translation()[2]],
            [geom.hinge_x, geom.hinge_z],
            atol=1e-6,
        )
        hinge = plant.GetJointByName("lid_hinge", instance)
        assert hinge.position_lower_limits()[0] == 0.0
        assert hinge.position_upper_limits()[0] == pytest.approx(geom.max_angle)
        assert hinge.default_damping() > 0


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.name)
def test_every_scenario_builds_and_simulates_one_second(path):
    scenario = LoadScenario(filename=path)
    station = MakeStation(scenario)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    RandomizeObjects(station, context, scenario, np.random.default_rng(1))
    X_WE = ResetRobot(station, context, scenario)
    station.GetInputPort("panda.X_WE_desired").FixValue(context, X_WE)
    station.GetInputPort("panda.gripper_width_desired").FixValue(context, [0.0])
    station.GetInputPort("panda.use_robot_state").FixValue(context, False)

    def objects() -> dict[str, tuple[float, np.ndarray]]:
        return {
            o.name: (
                station.GetOutputPort(f"{o.name}.{o.opening_signal}").Eval(context)[0],
                station.GetOutputPort(f"{o.name}.ground_truth_X_WO")
                .Eval(context)
                .translation(),
            )
            for o in scenario.objects
        }

    start = objects()
    simulator.AdvanceTo(1.0)
    # The Panda holds its home pose, at rest.
    state = station.GetOutputPort("panda.state").Eval(context)
    assert np.max(np.abs(state[:7] - np.asarray(scenario.robot.home_q))) < 1e-3
    assert np.max(np.abs(state[9:16])) < 1e-3
    X_now = station.GetOutputPort("panda.X_WE").Eval(context)
    assert np.linalg.norm(X_now.translation() - X_WE.translation()) < 1e-3
    for obj in scenario.objects:
        opening0, p0 = start[obj.name]
        opening, p = objects()[obj.name]
        if obj.kind == "container":
            # Nothing poured yet (at home the ladle hangs down and spills beside).
            assert opening0 == 0.0 and opening == 0.0, (obj.name, opening)
        elif obj.initial_opening == 0.0:
            # Nothing touched it: a closed lid (or drawer) stays closed.
            assert opening0 == pytest.approx(obj.initial_opening, abs=1e-9)
            assert abs(opening) < 0.01, (obj.name, opening)
        else:
            # A lid opened below vertical falls toward closed under gravity.
            assert opening0 == pytest.approx(obj.initial_opening, abs=1e-9)
            assert obj.kind == "hinged_lid" and obj.initial_opening < np.pi / 2
            assert 0.0 <= opening < obj.initial_opening - 0.1, (obj.name, opening)
        # The object only settles on the table: it does not move.
        assert np.linalg.norm(p - p0) < 0.003, (obj.name, p - p0)


def test_panda_holds_its_home_pose(box1_scenario):
    station = MakeStation(box1_scenario, include_cameras=False)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    RandomizeObjects(station, context, box1_scenario, np.random.default_rng(0))
    X_WE = ResetRobot(station, context, box1_scenario)
    station.GetInputPort("panda.X_WE_desired").FixValue(context, X_WE)
    station.GetInputPort("panda.gripper_width_desired").FixValue(context, [0.0])
    station.GetInputPort("panda.use_robot_state").FixValue(context, False)
    simulator.AdvanceTo(2.0)
    q = station.GetOutputPort("panda.state").Eval(context)[:7]
    assert np.max(np.abs(q - HOME_Q)) < 1e-3
    X_now = station.GetOutputPort("panda.X_WE").Eval(context)
    assert np.linalg.norm(X_now.translation() - X_WE.translation()) < 1e-3


def test_controller_actuation_order_matches_the_joints(box1_scenario):
    plant = GetPlant(MakeStation(box1_scenario, include_cameras=False))
    panda = plant.GetModelInstanceByName("panda")
    B = plant.MakeActuationMatrix()
    controller_plant = MakeControllerPlant(box1_scenario)
    for i, index in enumerate(plant.GetJointActuatorIndices(panda)):
        joint = plant.get_joint_actuator(index).joint()
        assert (
            joint.name()
            == controller_plant.get_joint_actuator(
                controller_plant.GetJointActuatorIndices()[i]
            )
            .joint()
            .name()
        )
        assert B[joint.velocity_start(), int(index)] == 1.0


@pytest.mark.parametrize("object_name", ["box1", "box2"])
def test_scripted_path_opens_the_closed_lid(object_name):
    scenario = LoadScenario(filename=scenario_file(object_name))
    runner = EpisodeRunner(scenario, include_cameras=False, record_period=None)
    result = runner.RunScripted(object_name, "open", rng=np.random.default_rng(3))
    assert result.openings[object_name][0] < 0.01  # it started closed
    assert result.final_opening[object_name] > 1.2
    assert result.object_displacement[object_name] < 0.01


@pytest.mark.parametrize("object_name", ["box1", "box2"])
def test_scripted_path_closes_the_open_lid(object_name):
    scenario = LoadScenario(filename=scenario_file(object_name))
    runner = EpisodeRunner(scenario, include_cameras=False, record_period=None)
    result = runner.RunScripted(object_name, "close", rng=np.random.default_rng(4))
    assert result.openings[object_name][0] > 1.9  # it started open
    assert result.final_opening[object_name] < 0.1
    assert result.object_displacement[object_name] < 0.01


def test_without_the_robot_the_lid_stays_put(box1_runner):
    # The same path far above the box touches nothing: the lid stays closed.
    from pydrake.math import RigidTransform

    from lfd_drake.sim.scripted import open_lid_keyposes, to_world

    X_WO = box1_runner.Reset(np.random.default_rng(0), {"box1": 0.0})
    times, poses_O, _ = open_lid_keyposes(OBJECT_GEOMETRY["box1"])
    lifted = [RigidTransform([0, 0, 0.25]) @ X for X in to_world(X_WO["box1"], poses_O)]
    result = box1_runner.Run(times, lifted, X_WO=X_WO)
    assert abs(result.final_opening["box1"]) < 0.01


def test_camera_sees_the_box(box1_scenario):
    from lfd_drake.tools.render import CaptureCameraImages

    images = CaptureCameraImages(box1_scenario, seed=2)
    assert images["rgb"].shape == (480, 640, 3)
    plant = GetPlant(images["station"])
    ids = [int(b) for b in plant.GetBodyIndices(plant.GetModelInstanceByName("box1"))]
    on_box = np.isin(images["label"], ids)
    assert np.count_nonzero(on_box & np.isfinite(images["depth"])) > 2000
    # The box is 0.8-2 m from the camera, inside the Kinect range.
    z = images["depth_clean"][on_box]
    assert 0.8 < np.median(z) < 2.0


def test_depth_noise_is_seeded_and_kinect_like(box1_scenario):
    from lfd_drake.sim.depth_noise import DepthNoise

    noise = box1_scenario.depth_noise
    system = DepthNoise(noise, 64, 48, seed=5)
    context = system.CreateDefaultContext()
    from pydrake.systems.sensors import ImageDepth32F

    image = ImageDepth32F(64, 48)
    image.mutable_data[:, :, 0] = 1.5
    image.mutable_data[0, :4, 0] = np.inf
    system.get_input_port().FixValue(context, image)
    a = np.array(system.get_output_port().Eval(context).data[:, :, 0])
    again = DepthNoise(noise, 64, 48, seed=5)
    context2 = again.CreateDefaultContext()
    again.get_input_port().FixValue(context2, image)
    b = np.array(again.get_output_port().Eval(context2).data[:, :, 0])
    np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
    np.testing.assert_array_equal(a[np.isfinite(a)], b[np.isfinite(b)])
    valid = np.isfinite(a)
    sigma = noise.sigma_base + noise.sigma_quadratic * (1.5 - 0.4) ** 2
    assert np.std(a[valid] - 1.5) == pytest.approx(sigma, rel=0.2)
    assert np.all(np.isinf(a[0, :4]))
    assert 0 < np.isnan(a).mean() < 0.05


def test_depth_noise_equals_its_formula(box1_scenario):
    """The in-place computation is the documented model, number for number."""
    import zlib

    from lfd_drake.sim.depth_noise import DepthNoise

    c = box1_scenario.depth_noise
    rng = np.random.default_rng(0)
    clean = rng.uniform(0.3, 4.5, (48, 64)).astype(np.float32)
    clean[::7, ::5] = np.inf
    clean[3, :9] = np.nan
    got = DepthNoise(c, 64, 48, seed=5).apply(clean)
    assert got.dtype == np.float32
    draws = np.random.Generator(np.random.SFC64([5, zlib.crc32(clean.tobytes())]))
    f32 = np.float32
    finite = np.isfinite(clean)
    with np.errstate(invalid="ignore", over="ignore"):
        sigma = f32(c.sigma_base) + f32(c.sigma_quadratic) * np.square(clean - f32(0.4))
        noise = draws.standard_normal(clean.shape, dtype=np.float32)
        want = np.where(finite, clean + noise * sigma, clean)
    k = draws.binomial(clean.size, c.dropout)
    want.reshape(-1)[draws.choice(clean.size, size=k, replace=False)] = np.nan
    want[finite & (clean < c.min_range)] = np.nan
    want[finite & (clean > c.max_range)] = np.inf
    np.testing.assert_array_equal(got, want)
    assert np.isnan(got[clean < c.min_range]).all()
    assert np.isinf(got[(clean > c.max_range) & np.isfinite(clean)]).all()


def test_recorded_run_exports_an_html_replay(box1_runner, tmp_path):
    from pydrake.geometry import StartMeshcat

    result = box1_runner.RunScripted(
        "box1", "open", rng=np.random.default_rng(0), duration=2.0
    )
    path = result.trajectory.save(tmp_path / "run.npz")
    with pytest.raises(FileExistsError):
        result.trajectory.save(path)
    log = TrajectoryLog.load(path)
    assert log.times[-1] == pytest.approx(2.0, abs=0.05)
    assert log.metadata["skill"] == "open"
    html = ReplayInMeshcat(log, StartMeshcat(), html_out=tmp_path / "run.html")
    paths = MeshcatHtmlPaths(Path(html).read_text())
    assert "/drake/visualizer/panda/panda_link0" in paths
    assert "/drake/visualizer/panda/panda_hand" in paths
    assert "/drake/visualizer/box1/lid" in paths
    assert any(p.startswith("/drake/visualizer/box1/base/") for p in paths)


def test_truncated_trajectory_file_is_reported_by_name(tmp_path):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"PK\x03\x04 not really a zip")
    with pytest.raises(ValueError, match="broken.npz"):
        TrajectoryLog.load(bad)


def test_scenario_errors_name_the_file_and_field(tmp_path):
    bad = tmp_path / "bad.scenario.yaml"
    bad.write_text(scenario_file("box1").read_text() + "\nbogus: 1\n")
    with pytest.raises(ScenarioError, match=r"bad\.scenario\.yaml.*bogus"):
        LoadScenario(filename=bad)
    with pytest.raises(ScenarioError, match=r"objects\[0\]\.yaw_range_deg"):
        LoadScenario(
            filename=scenario_file("box1"),
            data="objects: [{name: box1, yaw_range_deg: [10, 0]}]",
        )
    with pytest.raises(ScenarioError, match="depth_noise.dropout"):
        LoadScenario(data="depth_noise: {dropout: 1.5}")
    with pytest.raises(ScenarioError, match="not found"):
        LoadScenario(filename=tmp_path / "missing.yaml")


def test_scenario_base_file_is_overridden_field_by_field(tmp_path):
    from lfd_drake.sim.scenario import DumpScenario

    fast = LoadScenario(filename=scenario_file("box1_fast"))
    full = LoadScenario(filename=scenario_file("box1"))
    camera = fast.cameras["camera"]
    assert (camera.width, camera.height) == (320, 240)
    assert camera.fps == full.cameras["camera"].fps  # kept from the base
    assert fast.base == ""  # resolved
    assert fast.robot.visual_max_faces == 1000
    assert fast.robot.model_instance == full.robot.model_instance  # from the base
    camera.width, camera.height = 640, 480
    fast.robot.visual_max_faces = full.robot.visual_max_faces
    assert DumpScenario(fast) == DumpScenario(full)
    (tmp_path / "a.yaml").write_text("base: b.yaml\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ScenarioError, match="cycle"):
        LoadScenario(filename=tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text("base: nowhere.yaml\nrandom_seed: 3\n")
    with pytest.raises(ScenarioError, match=r"c\.yaml: base: .*nowhere\.yaml"):
        LoadScenario(filename=tmp_path / "c.yaml")
    with pytest.raises(ScenarioError, match="<data>: base"):
        LoadScenario(data="base: box1.scenario.yaml")


def test_panda_visual_meshes_have_at_most_the_scenario_faces():
    from lfd_drake.sim.panda import ensure_panda_model

    def faces(path):
        return sum(line.startswith("f ") for line in path.read_text().splitlines())

    light = ensure_panda_model(max_faces=1000)
    full = ensure_panda_model()
    assert light != full
    counts = {p.name: faces(p) for p in (light / "meshes").glob("*_visual.obj")}
    assert len(counts) >= 10 and max(counts.values()) <= 1000
    assert max(faces(p) for p in (full / "meshes").glob("*_visual.obj")) > 1000
    # Collision meshes are not decimated.
    for p in (light / "meshes").glob("*_collision.obj"):
        assert faces(p) == faces(full / "meshes" / p.name)
    with pytest.raises(ValueError, match="max_faces"):
        ensure_panda_model(max_faces=10)


def test_scenario_layers_file_then_data():
    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data="random_seed: 42\ncameras: {camera: {rgb: false}}",
    )
    assert scenario.random_seed == 42
    assert scenario.cameras["camera"].rgb is False
    assert scenario.cameras["camera"].depth is True  # kept from the file
    assert scenario.objects[0].name == "box1"


@pytest.mark.network
def test_drake_models_panda_variant_when_downloadable():
    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data=(
            "directives:\n"
            "- add_directives: {file: package://lfd_drake/panda_drake_models.dmd.yaml}\n"
            "- add_directives: {file: package://lfd_drake/table.dmd.yaml}\n"
            "- add_directives: {file: package://lfd_drake/box1.dmd.yaml}\n"
        ),
    )
    try:
        MakeControllerPlant(scenario)
    except RuntimeError as e:
        if "download" in str(e).lower():
            pytest.skip(f"drake_models is not downloadable here: {e}")
        raise
    station = MakeStation(scenario, include_cameras=False)
    assert station.HasInputPort("panda.X_WE_desired")


# ------------------------------------------------------------------ more objects

NEW_OBJECTS = ("sqr1", "oct1", "drawer")


def test_drawer_geometry_table_matches_the_model():
    import re

    from lfd_drake.sim.scripted import DRAWER_GEOMETRY

    plant, parser = _parser()
    parser.AddModels(str(models_dir() / "drawer.sdf"))
    plant.Finalize()
    geom = DRAWER_GEOMETRY["drawer"]
    slide = plant.GetJointByName("drawer_slide")
    assert slide.type_name() == "prismatic"
    np.testing.assert_allclose(slide.translation_axis(), [-1.0, 0.0, 0.0])
    assert slide.position_lower_limits()[0] == 0.0
    assert slide.position_upper_limits()[0] == pytest.approx(geom.max_opening)
    assert slide.default_damping() > 0 and geom.close_start < geom.max_opening
    text = (models_dir() / "drawer.sdf").read_text()

    def pose_size(name):
        block = text[text.index(f'<collision name="{name}">') :]
        pose = [float(v) for v in re.search(r"<pose>([^<]+)</pose>", block)[1].split()]
        size = [float(v) for v in re.search(r"<size>([^<]+)</size>", block)[1].split()]
        return pose, size

    pose, size = pose_size("handle_bar_collision")
    assert pose[0] + size[0] / 2 == pytest.approx(geom.bar_inner_x(0.0), abs=1e-6)
    assert pose[0] - size[0] / 2 == pytest.approx(geom.bar_outer_x(0.0), abs=1e-6)
    assert pose[2] == pytest.approx(geom.handle_z)
    pose, size = pose_size("front_collision")
    assert pose[0] - size[0] / 2 == pytest.approx(geom.front_x, abs=1e-6)
    pose, size = pose_size("left_wall_collision")
    assert pose[1] + size[1] / 2 == pytest.approx(geom.half_width, abs=1e-6)


@pytest.mark.parametrize("skill", ["open", "close"])
@pytest.mark.parametrize("object_name", NEW_OBJECTS)
def test_new_objects_scripted_path_reaches_success(object_name, skill):
    from lfd_drake.demos.outcome import LabelOutcome
    from lfd_drake.sim.scripted import StartOpening

    scenario = LoadScenario(filename=scenario_file(object_name))
    runner = EpisodeRunner(scenario, include_cameras=False, record_period=None)
    result = runner.RunScripted(object_name, skill, rng=np.random.default_rng(3))
    start = result.openings[object_name][0]
    assert start == pytest.approx(StartOpening(object_name, skill), abs=0.01)
    final = result.final_opening[object_name]
    moved = result.object_displacement[object_name]
    assert LabelOutcome(skill, final, moved, object_name), (final, moved)
    assert moved < 0.01


@pytest.mark.parametrize("object_name", NEW_OBJECTS)
def test_new_objects_are_segmented_and_posed(object_name):
    from lfd_drake.perception.evaluate import PerceptionProbe

    scenario = LoadScenario(
        filename=scenario_file(object_name),
        data="cameras: {camera: {rgb: false}}",
    )
    probe = PerceptionProbe(scenario, object_name)
    rng = np.random.default_rng(11)
    yaw = []
    for k in range(6):
        view = probe.View(rng, arm_near_box=(k % 2 == 1))
        assert view["pose_valid"]
        assert np.count_nonzero(np.isin(view["label"], probe.object_ids)) > 3000
        score = probe.Score(view)
        assert score["iou"] >= 0.9, score
        assert score["pos_err_cm"] <= 1.0, score
        yaw.append(score["yaw_err_deg"])
    # The square's and octagon's yaw has outliers (over 40 views: 1 and 5 above
    # 3 degrees, up to 25; docs/performance.md): most views, not every one.
    assert np.median(yaw) <= 2.0 and np.sum(np.array(yaw) <= 3.0) >= 5, yaw


def test_cameras_render_the_lighter_panda_meshes_meshcat_the_full_ones():
    """camera_max_faces: the perception role moves to 1000-face copies of the
    Panda's visual meshes (same frames and labels), illustration keeps 4000."""
    from pydrake.geometry import Mesh, Role

    from lfd_drake.sim.station import GetPlant, MakeStation, ResetRobot

    def panda_meshes(scenario):
        station = MakeStation(scenario, camera_holds=False)
        plant = GetPlant(station)
        sg = station.GetSubsystemByName("scene_graph")
        inspector = sg.model_inspector()
        panda = plant.GetModelInstanceByName("panda")
        frames = {plant.GetBodyFrameIdOrThrow(b) for b in plant.GetBodyIndices(panda)}
        out = {}
        for role in (Role.kPerception, Role.kIllustration):
            meshes = []
            for gid in inspector.GetAllGeometryIds(role):
                shape = inspector.GetShape(gid)
                if inspector.GetFrameId(gid) in frames and isinstance(shape, Mesh):
                    props = inspector.GetPerceptionProperties(gid)
                    label = props.GetProperty("label", "id") if props else None
                    label = int(label) if label is not None else None
                    meshes.append((str(shape.source().path()), label))
            out[role] = sorted(meshes, key=str)
        ctx = station.CreateDefaultContext()
        # An arm pose in front of the box (toward the camera).
        q = np.array([0.0, 0.3, 0.0, -1.6, 0.0, 1.9, 0.785])
        ResetRobot(station, ctx, scenario, q)
        labels = station.GetOutputPort("camera.label_image").Eval(ctx).data[:, :, 0]
        return out, np.array(labels)

    full = LoadScenario(filename=scenario_file("box1"))
    assert full.robot.camera_max_faces == 1000  # the packaged default
    light_meshes, light_labels = panda_meshes(full)
    full.robot.camera_max_faces = None
    full_meshes, full_labels = panda_meshes(full)
    perc, ill = light_meshes[Role.kPerception], light_meshes[Role.kIllustration]
    assert len(perc) == len(ill) == len(full_meshes[Role.kPerception]) >= 10
    assert all("_faces1000" in path for path, _ in perc)
    assert all("_faces1000" not in path for path, _ in ill)
    assert [p for p, _ in ill] == [p for p, _ in full_meshes[Role.kIllustration]]
    assert all(label is None for _, label in ill)  # no longer seen by cameras
    # The same render labels on the same links: the robot's pixels nearly agree.
    assert sorted(x for _, x in perc) == sorted(
        x for _, x in full_meshes[Role.kPerception]
    )
    robot = sorted({x for _, x in perc})
    a, b = np.isin(full_labels, robot), np.isin(light_labels, robot)
    assert a.sum() > 1000 and (a & b).sum() / (a | b).sum() > 0.97, (a.sum(), b.sum())
    with pytest.raises(ScenarioError, match="robot.camera_max_faces must be at"):
        LoadScenario(data="robot: {camera_max_faces: 50}")
