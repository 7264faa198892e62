"""VFH / GASD descriptors, the RGB CNN features, their Drake systems and the
dataset feature tool (re-rendering stored frames)."""

import socket

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lfd_drake.perception.descriptors import (
    GASD_DIM,
    VFH_DIM,
    estimate_normals,
    gasd,
    vfh,
)
from lfd_drake.perception.shapes import lid_box_cloud, primitive_cloud

VIEW = np.array([0.0, -0.8, 1.15])


def _rigid(seed: int):
    rng = np.random.default_rng(seed)
    R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix()
    return R, rng.normal(size=3)


def test_dimensions_and_normalisation():
    P = lid_box_cloud(0, lid_angle=0.0)
    h, g = vfh(P, VIEW), gasd(P)
    assert h.shape == (VFH_DIM,) == (308,)
    assert g.shape == (GASD_DIM,) == (512,)
    # Five VFH sub-histograms (4 x 45 + 128), each in percent.
    for lo, hi in ((0, 45), (45, 90), (90, 135), (135, 180), (180, 308)):
        assert h[lo:hi].sum() == pytest.approx(100.0)
    assert g.sum() == pytest.approx(1.0) and g.min() >= 0


def test_normals_are_unit_and_face_the_viewpoint():
    rng = np.random.default_rng(0)
    P = np.c_[rng.uniform(-0.1, 0.1, (500, 2)), np.zeros(500)]  # plane z = 0
    N = estimate_normals(P, viewpoint=[0, 0, 1])
    np.testing.assert_allclose(np.linalg.norm(N, axis=1), 1.0)
    assert np.all(N[:, 2] > 0.999)


def test_rigid_invariance_where_the_papers_say_so():
    P = lid_box_cloud(1, lid_angle=0.6)
    R, t = _rigid(3)
    Q = P @ R.T + t
    # VFH: invariant when cloud and viewpoint move together ...
    np.testing.assert_allclose(vfh(Q, R @ VIEW + t), vfh(P, VIEW), atol=1e-9)
    # ... and viewpoint-dependent otherwise (the point of its viewpoint part).
    assert np.abs(vfh(Q, VIEW) - vfh(P, VIEW)).sum() > 20.0
    # GASD: invariant to any rigid motion (its own reference frame) and to scale.
    np.testing.assert_allclose(gasd(Q), gasd(P), atol=1e-12)
    np.testing.assert_allclose(gasd(2.5 * P), gasd(P), atol=1e-12)


def test_descriptors_discriminate_shapes():
    box_a = primitive_cloud(0, "box", dims=(0.2, 0.3, 0.12), yaw=0.0)
    box_b = primitive_cloud(1, "box", dims=(0.2, 0.3, 0.12), yaw=0.0)  # resampled
    cyl = primitive_cloud(0, "cylinder", dims=(0.1, 0.12), yaw=0.0)
    open_lid = lid_box_cloud(0, lid_angle=1.4)
    closed = lid_box_cloud(1, lid_angle=0.0)
    closed_b = lid_box_cloud(2, lid_angle=0.0)
    for f in (lambda P: vfh(P, VIEW), gasd):
        same = np.abs(f(box_a) - f(box_b)).sum()
        other = np.abs(f(box_a) - f(cyl)).sum()
        assert other > 2.0 * same, (other, same)
        same_lid = np.abs(f(closed) - f(closed_b)).sum()
        lid = np.abs(f(closed) - f(open_lid)).sum()
        assert lid > 2.0 * same_lid, (lid, same_lid)


def test_descriptor_errors():
    with pytest.raises(ValueError, match="at least 4 points"):
        gasd(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="normals"):
        vfh(np.zeros((10, 3)) + np.arange(10)[:, None], VIEW, normals=np.ones((3, 3)))


# --------------------------------------------------------------------------- Drake


@pytest.fixture(scope="module")
def scene():
    """box1's station with colour on, the perception chain and every feature
    system, rendering on demand (lid at 0.9 rad)."""
    from pydrake.systems.framework import DiagramBuilder

    from lfd_drake.perception.feature_systems import AddFeatureSystem
    from lfd_drake.perception.systems import AddPerceptionChain
    from lfd_drake.resources import scenario_file
    from lfd_drake.sim.scenario import LoadScenario
    from lfd_drake.sim.station import MakeStation, RandomizeObjects

    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data="cameras: {camera: {rgb: true}}",
    )
    builder = DiagramBuilder()
    station = builder.AddNamedSystem(
        "station", MakeStation(scenario, camera_holds=False)
    )
    chain = AddPerceptionChain(builder, station, scenario, "box1")
    ports = {
        k: AddFeatureSystem(builder, station, chain, k) for k in ("vfh", "gasd", "rgb")
    }
    for k, p in ports.items():
        builder.ExportOutput(p, f"features_{k}")
    builder.ExportOutput(chain.ports["object_cloud"], "cloud")
    builder.ExportOutput(station.GetOutputPort("camera.X_WC"), "X_WC")
    builder.ExportOutput(station.GetOutputPort("camera.rgb_image"), "rgb")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    station_context = diagram.GetMutableSubsystemContext(station, context)
    RandomizeObjects(
        station,
        station_context,
        scenario,
        np.random.default_rng(0),
        openings={"box1": 0.9},
    )
    return diagram, context


def test_feature_systems_match_the_functions(scene):
    diagram, context = scene
    P = diagram.GetOutputPort("cloud").Eval(context).xyzs().T
    X_WC = diagram.GetOutputPort("X_WC").Eval(context)
    assert len(P) > 1000
    h = diagram.GetOutputPort("features_vfh").Eval(context)
    np.testing.assert_allclose(h, vfh(P, X_WC.translation()))
    np.testing.assert_allclose(
        diagram.GetOutputPort("features_gasd").Eval(context), gasd(P)
    )
    f = diagram.GetOutputPort("features_rgb").Eval(context)
    assert f.shape == (1280,) and np.all(np.isfinite(f)) and f.std() > 0.01


def test_rgb_extractor_loads_offline_and_is_deterministic(scene, monkeypatch, tmp_path):
    def no_network(*args, **kwargs):
        raise OSError("network disabled in this test")

    monkeypatch.setattr(socket.socket, "connect", no_network)
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "no_cache"))
    from lfd_drake.perception.rgb_features import RGB_FEATURE_DIM, RgbCnnFeatures

    cnn = RgbCnnFeatures()
    diagram, context = scene
    image = np.array(diagram.GetOutputPort("rgb").Eval(context).data)
    assert image.shape == (480, 640, 4) and image.dtype == np.uint8
    a, b = cnn.transform(image), cnn.transform(image.copy())
    assert a.shape == (RGB_FEATURE_DIM,) == (1280,) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    # The pooled ReLU6 activations: non-negative, at most 6, not all alike.
    assert a.min() >= 0 and a.max() <= 6 and (a > 0).mean() > 0.3
    # A different scene gives different features.
    assert np.abs(cnn.transform(image[::-1].copy()) - a).mean() > 0.01
    with pytest.raises(ValueError, match="uint8"):
        cnn.transform(image.astype(np.float32))


# ------------------------------------------------------------- dataset features


def _rendered_demo():
    """A 3-frame demo of box1 at rest with the lid at 0, 0.7 and 1.4 rad (the Panda
    at home): what the re-rendering needs is the stored configuration."""
    from lfd_drake.data.format import Demonstration
    from lfd_drake.resources import scenario_file
    from lfd_drake.sim.scenario import DumpScenario, LoadScenario

    scenario = LoadScenario(filename=scenario_file("box1"))
    X_WO = np.eye(4)
    X_WO[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    X_WO[:3, 3] = [0.5, 0.0, 0.0]
    T = 3
    q = np.tile(np.r_[scenario.robot.home_q, 0.0, 0.0], (T, 1))
    return Demonstration(
        object="box1",
        skill="open",
        mode="keyframe",
        label="positive",
        teacher="careful",
        teacher_seed=0,
        demo_index=0,
        final_opening=1.4,
        max_opening=1.4,
        object_displacement=0.0,
        success=True,
        label_agrees=True,
        scenario_yaml=DumpScenario(scenario),
        params={"true_X_WO": X_WO.tolist()},
        time=np.arange(T, dtype=float),
        q=q,
        X_WE=np.tile(np.eye(4), (T, 1, 1)),
        X_WO=np.tile(X_WO, (T, 1, 1)),
        action=np.tile([0.0, 0, 0, 1, 0, 0, 0], (T, 1)),
        features=np.zeros((T, 128), np.float32),
        no_observation=np.zeros(T, bool),
        lid_angle_true=np.array([0.0, 0.7, 1.4]),
    )


def test_dataset_features_rerender_resume_and_load(tmp_path):
    from lfd_drake.data.features import (
        features_path,
        load_feature_kind,
        read_sidecar,
    )
    from lfd_drake.data.store import DemoSet
    from lfd_drake.experiments.tasks import load_tasks
    from lfd_drake.tools.features import compute_dataset_features

    demo = _rendered_demo()
    DemoSet.in_dir(tmp_path, "box1", "open", "keyframe").append(demo)
    before = (tmp_path / "box1_open_keyframe.h5").read_bytes()
    s = compute_dataset_features(tmp_path, "vfh,gasd", progress=False)
    st = s["sets"]["box1_open_keyframe"]
    assert (st["computed"], st["frames"], st["observed_rate"]) == (1, 3, 1.0)
    path = features_path(tmp_path, demo.set_key)
    rec = read_sidecar(path)[0]
    assert rec["features_vfh"].shape == (3, 308) and rec["features_gasd"].shape == (
        3,
        512,
    )
    # The lid's opening changes the descriptors.
    g = rec["features_gasd"]
    assert np.abs(g[2] - g[0]).sum() > 0.3
    # The stored set is untouched; a re-run resumes (nothing recomputed) ...
    assert (tmp_path / "box1_open_keyframe.h5").read_bytes() == before
    again = compute_dataset_features(tmp_path, "gasd", progress=False)
    assert again["sets"]["box1_open_keyframe"]["skipped"] == 1
    x, valid = load_feature_kind(tmp_path, demo, "gasd")
    np.testing.assert_array_equal(x, g)
    assert valid.all()
    tasks = load_tasks(tmp_path, features="gasd", min_frames=2)
    np.testing.assert_array_equal(tasks[0].positives[0][0], g)
    # ... and a kind not computed yet is a clear error naming the side-car.
    with pytest.raises(ValueError, match=r"features_rgb.*dataset features"):
        load_feature_kind(tmp_path, demo, "rgb")
    with pytest.raises(ValueError, match="kinds"):
        compute_dataset_features(tmp_path, "sift", progress=False)
    # Side-cars of other data are refused, never silently replaced.
    import dataclasses

    moved = dataclasses.replace(demo, time=demo.time + 1.0)
    DemoSet.in_dir(tmp_path, "box1", "open", "keyframe").append(moved, overwrite=True)
    with pytest.raises(ValueError, match="other data.*--overwrite"):
        compute_dataset_features(tmp_path, "gasd", progress=False)
    with pytest.raises(ValueError, match="stale"):
        load_feature_kind(tmp_path, moved, "gasd")


def test_pcae_variant_kinds_use_the_stored_features_of_that_variant(tmp_path):
    from lfd_drake.data.features import load_feature_kind, stored_pcae_variant
    from lfd_drake.data.store import DemoSet
    from lfd_drake.perception.systems import PcaeIdentity
    from lfd_drake.tools.features import compute_dataset_features

    demo = _rendered_demo()
    # A demo recorded with the generic PCAE says so in its params (the recorder
    # writes PcaeIdentity); one without it is from before: the task weights.
    demo.params["pcae"] = PcaeIdentity("generic")
    assert demo.params["pcae"]["variant"] == "generic"
    assert PcaeIdentity("task")["file"] == "pcae_task.npz"
    assert stored_pcae_variant(demo) == "generic"
    legacy = dict(demo.params)
    legacy.pop("pcae")
    import dataclasses

    assert stored_pcae_variant(dataclasses.replace(demo, params=legacy)) == "task"
    DemoSet.in_dir(tmp_path, "box1", "open", "keyframe").append(demo)
    # The stored features serve pcae_generic without a side-car ...
    x, valid = load_feature_kind(tmp_path, demo, "pcae_generic")
    np.testing.assert_array_equal(x, demo.features)
    # ... while pcae_task needs one, computed with the task weights.
    with pytest.raises(ValueError, match=r"features_pcae_task.*dataset features"):
        load_feature_kind(tmp_path, demo, "pcae_task")
    s = compute_dataset_features(tmp_path, "pcae_task", progress=False)
    assert s["sets"]["box1_open_keyframe"]["computed"] == 1
    task, valid = load_feature_kind(tmp_path, demo, "pcae_task")
    assert task.shape == (3, 128) and valid.all()
    # It is the task encoder's code of the re-rendered cloud: not the generic one's.
    both = compute_dataset_features(tmp_path, "pcae_generic", progress=False)
    assert both["sets"]["box1_open_keyframe"]["computed"] == 1
    from lfd_drake.data.features import features_path, read_sidecar

    rec = read_sidecar(features_path(tmp_path, demo.set_key))[0]
    generic = rec["features_pcae_generic"]
    assert np.isfinite(generic).all() and np.abs(generic - task).max() > 1e-2
