"""Perception systems on rendered station views, scored against ground truth."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ImageDepth32F, ImageLabel16I

from lfd_drake.learning.pcae import PcaeFeatures
from lfd_drake.perception.evaluate import PerceptionProbe
from lfd_drake.perception.systems import (
    DEFAULT_PCAE_WEIGHTS,
    AddPerceptionChain,
    LoadPcae,
)
from lfd_drake.resources import scenario_file
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.station import MakeStation, RandomizeObjects, ResetRobot

torch.set_num_threads(1)


def _untrained_pcae() -> PcaeFeatures:
    return PcaeFeatures.untrained(0)


@pytest.fixture(scope="module", params=["box1", "box2"])
def probe(request):
    name = request.param
    scenario = LoadScenario(
        filename=scenario_file(name),
        data="cameras: {camera: {rgb: false}}",
    )
    return PerceptionProbe(scenario, name, pcae=_untrained_pcae())


def test_segmentation_pose_and_self_filter_over_random_views(probe):
    rng = np.random.default_rng(11)
    scores = []
    for k in range(6):
        view = probe.View(rng, arm_near_box=(k % 2 == 1))
        assert view["pose_valid"]
        scores.append(probe.Score(view))
    ious = [s["iou"] for s in scores]
    assert min(ious) >= 0.9, ious
    assert max(s["pos_err_cm"] for s in scores) <= 1.0
    assert max(s["yaw_err_deg"] for s in scores) <= 3.0
    # The arm was in view (near the box in half the views) and was removed.
    assert min(s["robot_pixels"] for s in scores) > 1000
    assert min(s["robot_removed_fraction"] for s in scores) >= 0.99


def test_closed_and_open_lid_give_the_same_object_frame(probe):
    rng = np.random.default_rng(5)
    first = probe.View(rng, lid_angle=0.0)
    second = probe.View(rng, lid_angle=1.9, X_WO=first["true_X_WO"])
    delta = first["X_WO"].inverse() @ second["X_WO"]
    assert np.linalg.norm(delta.translation()) < 0.01
    assert abs(np.degrees(delta.rotation().ToAngleAxis().angle())) < 3.0


def test_no_object_in_view_is_flagged_not_raised(probe):
    segmenter = probe.segmenter
    X_WC = probe.sensor.body_pose_in_world_output_port().Eval(probe.sensor_context)
    h, w = (
        probe.scenario.cameras["camera"].height,
        probe.scenario.cameras["camera"].width,
    )
    # All depth missing (NaN / inf): nothing to segment.
    depth = np.full((h, w), np.nan, dtype=np.float32)
    depth[: h // 2] = np.inf
    out = segmenter.segment(depth, np.zeros((h, w), np.int16), X_WC)
    assert len(out["points"]) == 0 and not out["mask"].any()
    X, ok = probe.estimator.estimate(out["points"])
    assert not ok
    # The object moved off the table, out of the workspace crop.
    from pydrake.math import RigidTransform

    view = probe.View(
        np.random.default_rng(0), X_WO=RigidTransform([0.5, 2.5, 0.0]), lid_angle=0.0
    )
    assert not view["pose_valid"] and len(view["points"]) == 0


def _chain_diagram(scenario, name, pcae):
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(scenario))
    chain = AddPerceptionChain(builder, station, scenario, name, pcae=pcae)
    for key, port in chain.ports.items():
        builder.ExportOutput(port, key)
    for port in (
        "panda.X_WE_desired",
        "panda.gripper_width_desired",
        "panda.use_robot_state",
    ):
        builder.ExportInput(station.GetInputPort(port), port)
    return builder.Build(), station


def test_perception_chain_in_a_diagram_outputs_pose_action_and_features():
    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data="cameras: {camera: {rgb: false}}",
    )
    diagram, station = _chain_diagram(scenario, "box1", _untrained_pcae())
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    station_context = station.GetMyMutableContextFromRoot(context)
    X_WO = RandomizeObjects(
        station, station_context, scenario, np.random.default_rng(2)
    )
    X_WE = ResetRobot(station, station_context, scenario)
    diagram.GetInputPort("panda.X_WE_desired").FixValue(context, X_WE)
    diagram.GetInputPort("panda.gripper_width_desired").FixValue(context, [0.0])
    diagram.GetInputPort("panda.use_robot_state").FixValue(context, False)
    simulator.AdvanceTo(0.25)
    assert diagram.GetOutputPort("has_observation").Eval(context)[0] == 1.0
    assert diagram.GetOutputPort("pose_valid").Eval(context)[0] == 1.0
    X_est = diagram.GetOutputPort("X_WO").Eval(context)
    assert np.linalg.norm(X_est.translation() - X_WO["box1"].translation()) < 0.01
    action = diagram.GetOutputPort("action").Eval(context)
    assert abs(np.linalg.norm(action[3:]) - 1.0) < 1e-9
    X_OE = X_est.inverse() @ X_WE
    np.testing.assert_allclose(action[:3], X_OE.translation(), atol=1e-6)
    features = diagram.GetOutputPort("features").Eval(context)
    assert features.shape == (128,) and np.all(np.isfinite(features))
    assert np.linalg.norm(features) > 0


def test_perception_chain_needs_depth_and_label():
    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data="cameras: {camera: {label: false}}",
    )
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(scenario))
    with pytest.raises(ValueError, match=r"cameras\.camera.*label"):
        AddPerceptionChain(builder, station, scenario, "box1", pcae=_untrained_pcae())


def test_segmenter_ports_declare_the_expected_types():
    scenario = LoadScenario(filename=scenario_file("box1"))
    from lfd_drake.perception.systems import ObjectSegmenter

    seg = ObjectSegmenter(scenario.cameras["camera"], [1, 2])
    context = seg.CreateDefaultContext()
    seg.GetInputPort("depth_image").FixValue(context, ImageDepth32F(640, 480))
    seg.GetInputPort("label_image").FixValue(context, ImageLabel16I(640, 480))
    from pydrake.math import RigidTransform

    seg.GetInputPort("X_WC").FixValue(context, RigidTransform())
    # A zero depth image has no valid pixels: flagged, no error.
    assert seg.GetOutputPort("has_observation").Eval(context)[0] == 0.0
    assert seg.GetOutputPort("object_cloud").Eval(context).size() == 0


def test_shipped_pcae_weights_load_and_check_their_architecture(tmp_path):
    # The package ships them: a missing file is a broken package, not a skip.
    assert DEFAULT_PCAE_WEIGHTS.is_file(), f"{DEFAULT_PCAE_WEIGHTS} is missing"
    pcae = LoadPcae()
    assert pcae.n_points == 2048 and pcae.code_dim == 128
    small = PcaeFeatures.untrained(0, n_points=256)
    path = small.save(tmp_path / "small.npz", encoder_only=True)
    with pytest.raises(ValueError, match=r"small\.npz.*n_points"):
        PcaeFeatures().load(path, encoder_only=True)


def test_missing_pcae_weights_name_the_file(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"nothing\.npz.*pretrain-pcae"):
        LoadPcae(tmp_path / "nothing.npz")


def test_windowed_dilation_equals_the_whole_image_dilation():
    """The segmenter dilates on bounding-box windows padded by 2 pixels; inside
    the box (and, for a mask empty outside it, everywhere) that is the whole
    image's 2-iteration dilation."""
    from scipy import ndimage

    from lfd_drake.perception.geometry import mask_window

    rng = np.random.default_rng(0)
    for _ in range(20):
        mask = np.zeros((60, 80), bool)
        r, c = rng.integers(0, 55), rng.integers(0, 75)
        mask[r : r + rng.integers(1, 6), c : c + rng.integers(1, 6)] = True
        other = rng.random(mask.shape) < 0.05  # set outside the box too
        full = ndimage.binary_dilation(mask, iterations=2)
        win = mask_window(mask, pad=2)
        part = np.zeros_like(mask)
        part[win] = ndimage.binary_dilation(mask[win], iterations=2)
        np.testing.assert_array_equal(part, full)
        both = mask | other
        box = mask_window(mask, pad=0)
        np.testing.assert_array_equal(
            ndimage.binary_dilation(both[win], iterations=2)[
                box[0].start - win[0].start : box[0].stop - win[0].start,
                box[1].start - win[1].start : box[1].stop - win[1].start,
            ],
            ndimage.binary_dilation(both, iterations=2)[box],
        )
