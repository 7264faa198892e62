"""Cameras cropped to the perception region: the same pixels, fewer of them."""

from __future__ import annotations

import numpy as np
import pytest

from lfd_drake.resources import scenario_file
from lfd_drake.sim.camera_crop import CameraWindow
from lfd_drake.sim.scenario import (
    CROP_CAMERAS,
    DumpScenario,
    LoadScenario,
    ScenarioError,
)

CROP = CROP_CAMERAS
NO_NOISE = "cameras: {camera: {rgb: false}}\ndepth_noise: {enabled: false}\n"


def _box1(data: str = "") -> object:
    return LoadScenario(filename=scenario_file("box1"), data=data)


def test_the_crop_keeps_the_sensor_and_is_idempotent():
    full, crop = _box1().cameras["camera"], _box1(CROP).cameras["camera"]
    assert (full.width, full.height) == (640, 480)
    # box1's region appears in about a third of the image.
    assert 0.25 < crop.width * crop.height / (640 * 480) < 0.45
    assert crop.focal_x() == pytest.approx(full.focal_x())
    assert crop.focal_y() == pytest.approx(full.focal_y())
    x0, y0 = np.subtract(full.principal_point(), crop.principal_point())
    assert x0 == int(x0) and y0 == int(y0) and x0 > 0 and y0 >= 0
    region = _box1().perception_region
    assert CameraWindow(full, region.lower, region.upper) == (
        int(x0),
        int(y0),
        crop.width,
        crop.height,
    )
    # Cropping the crop again (a dumped scenario read back) changes nothing.
    again = LoadScenario(data=DumpScenario(_box1(CROP))).cameras["camera"]
    assert (again.width, again.height) == (crop.width, crop.height)
    assert again.principal_point() == pytest.approx(crop.principal_point())
    # A smaller box gives a window inside the first.
    small = CameraWindow(full, [0.4, -0.1, 0.0], [0.6, 0.1, 0.2])
    assert small[0] >= x0 and small[1] >= y0
    assert small[0] + small[2] <= x0 + crop.width
    assert small[1] + small[3] <= y0 + crop.height


#: The packaged scenarios with a perception region (two_boxes has none).
REGION_SCENARIOS = ["box1", "box2", "sqr1", "oct1", "drawer", "bowl"]


@pytest.mark.parametrize("name", REGION_SCENARIOS)
def test_cropped_images_and_segmentation_are_the_full_images_window(name):
    from lfd_drake.perception.evaluate import PerceptionProbe

    full_s = LoadScenario(filename=scenario_file(name), data=NO_NOISE)
    crop_s = LoadScenario(filename=scenario_file(name), data=NO_NOISE + CROP)
    obj = full_s.objects[0].name
    full = PerceptionProbe(full_s, obj, pcae=None)
    crop = PerceptionProbe(crop_s, obj, pcae=None)
    cam_f, cam_c = full_s.cameras["camera"], crop_s.cameras["camera"]
    x0, y0 = np.subtract(cam_f.principal_point(), cam_c.principal_point()).astype(int)
    window = np.s_[y0 : y0 + cam_c.height, x0 : x0 + cam_c.width]
    rng_f, rng_c = np.random.default_rng(3), np.random.default_rng(3)
    for k in range(4 if name == "box1" else 2):
        a = full.View(rng_f, arm_near_box=(k % 2 == 1))
        b = crop.View(rng_c, arm_near_box=(k % 2 == 1))
        assert b["depth"].shape == (cam_c.height, cam_c.width)
        np.testing.assert_array_equal(b["label"], a["label"][window])
        d_a, d_b = a["depth"][window], b["depth"]
        np.testing.assert_array_equal(np.isfinite(d_a), np.isfinite(d_b))
        finite = np.isfinite(d_a)
        # The depth buffer's precision: tens of micrometres at a few pixels
        # (the depth noise's sigma is 1.2 mm), most pixels equal.
        diff = np.abs(d_a[finite] - d_b[finite])
        assert np.max(diff) < 1e-4 and np.median(diff) == 0
        # The object is segmented from the same points (up to one at a
        # threshold, by float rounding) and posed alike.
        assert len(a["points"]) > 2000
        assert abs(len(a["points"]) - len(b["points"])) <= 1
        mean_a, mean_b = a["points"].mean(axis=0), b["points"].mean(axis=0)
        assert np.allclose(mean_a, mean_b, atol=1e-4)
        assert a["X_WO"].IsNearlyEqualTo(b["X_WO"], 1e-3)


def test_bad_perception_regions_name_the_field(tmp_path):
    with pytest.raises(ScenarioError, match=r"perception_region\.crop needs"):
        LoadScenario(data=CROP)
    with pytest.raises(ScenarioError, match=r"perception_region\.lower .* below"):
        _box1("perception_region: {lower: [0.3, 0, 0], upper: [0.2, 0.1, 0.1]}")
    with pytest.raises(ScenarioError, match="3 finite numbers"):
        _box1("perception_region: {lower: [0.3, 0], upper: [0.4, 0.1]}")
    # Behind the camera (above and behind it: it looks down at the table).
    behind = "perception_region: {lower: [0.4, -1.2, 2], upper: [0.6, -1, 2.2], "
    with pytest.raises(ScenarioError, match="not wholly in front of cameras.camera"):
        _box1(behind + "crop: true}")
    beside = "perception_region: {lower: [3, 0, 0], upper: [3.2, 0.2, 0.2], "
    with pytest.raises(ScenarioError, match="outside the image of cameras.camera"):
        _box1(beside + "crop: true}")
    # Without crop, a region is only validated, never applied.
    assert _box1(beside + "crop: false}").cameras["camera"].width == 640


def test_rl_settings_crop_only_the_rollouts_cameras():
    from lfd_drake.experiments.reinforcement import rollout_scenario
    from lfd_drake.experiments.settings import RlSettings, upgrade_rl_settings

    assert rollout_scenario(RlSettings()).cameras["camera"].width == 640
    cropped = rollout_scenario(RlSettings(crop_cameras=True)).cameras["camera"]
    assert cropped.width == _box1(CROP).cameras["camera"].width < 640
    assert not cropped.rgb
    # Runs stored before the option had full images.
    assert upgrade_rl_settings({"object": "box1"})["crop_cameras"] is False


def test_bench_features_with_cropped_cameras_stay_within_a_noise_draw(tmp_path):
    from lfd_drake.tools.bench_features import bench_features

    files = [str(scenario_file("box1"))]
    full = bench_features(files, views=4, save=tmp_path / "full.npz")
    crop = bench_features(
        files, views=4, against=tmp_path / "full.npz", crop_cameras=True
    )
    assert crop["crop_cameras"] is True and full["crop_cameras"] is False
    assert crop["against"]["views"] == 4 and crop["against"]["unseen_mismatch"] == 0
    # The crop is a new noise draw: as far from the full image's features as
    # another draw (the noise moves them by about 0.7-0.8 on average).
    noise = max(full["noise_draw"]["mean"], crop["noise_draw"]["mean"])
    assert 0.2 < crop["against"]["mean"] < 2 * noise
