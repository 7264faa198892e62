"""Recording demonstrations end to end: teachers, physics, perception, dataset."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lfd_drake.data.load import load_arrays, load_dataset
from lfd_drake.data.summary import summarize
from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.outcome import (
    CLOSE_SUCCESS_ANGLE,
    MAX_DISPLACEMENT,
    OPEN_SUCCESS_ANGLE,
)
from lfd_drake.demos.recorder import MakeJobs, RecordOne, RecordSet
from lfd_drake.learning.pcae import PcaeFeatures
from lfd_drake.perception.systems import DEFAULT_PCAE_WEIGHTS, LoadPcae
from lfd_drake.resources import scenario_file
from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.station import GetPlant, MakeStation

#: The documented outcome thresholds (README): open above 1.5 rad, close below
#: 0.15 rad, the box moved less than 2 cm.
OPEN_RAD, CLOSE_RAD, MOVED_M = 1.5, 0.15, 0.02


@pytest.fixture(scope="module")
def pcae_file(tmp_path_factory):
    if DEFAULT_PCAE_WEIGHTS.exists():
        return None  # the shipped weights
    pcae = PcaeFeatures.untrained(0)
    return str(
        pcae.save(tmp_path_factory.mktemp("pcae") / "enc.npz", encoder_only=True)
    )


@pytest.fixture(scope="module")
def box1_hinge_range() -> tuple[float, float]:
    """The box1 lid hinge's position limits, from the station's plant."""
    plant = GetPlant(
        MakeStation(LoadScenario(filename=scenario_file("box1")), include_cameras=False)
    )
    hinge = plant.GetJointByName("lid_hinge", plant.GetModelInstanceByName("box1"))
    return hinge.position_lower_limits()[0], hinge.position_upper_limits()[0]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, pcae_file):
    out = tmp_path_factory.mktemp("demos")
    jobs = MakeJobs("box1", "open", "keyframe", 2, 2, 2, seed=3, pcae_path=pcae_file)
    jobs += MakeJobs(
        "box1", "close", "continuous", 2, 2, 2, seed=3, rate=5.0, pcae_path=pcae_file
    )
    summary = RecordSet(out, jobs, progress=False)
    return out, jobs, summary


def test_small_recording_labels_match_physics(recorded, box1_hinge_range):
    out, jobs, summary = recorded
    assert summary["failed"] == [] and summary["recorded"] == 8
    assert (OPEN_SUCCESS_ANGLE, CLOSE_SUCCESS_ANGLE, MAX_DISPLACEMENT) == (
        OPEN_RAD,
        CLOSE_RAD,
        MOVED_M,
    )
    lower, upper = box1_hinge_range
    demos = load_dataset(out)
    assert len(demos) == 8
    for d in demos:
        # The label, from the recorded physics and the documented thresholds.
        lid_in_class = (
            d.final_opening > OPEN_RAD
            if d.skill == "open"
            else d.final_opening < CLOSE_RAD
        )
        assert d.success == (lid_in_class and d.object_displacement < MOVED_M)
        assert d.label_agrees
        assert d.success == (d.label == "positive")
        if d.label == "near_miss":
            # A near-miss fails on the lid, or by knocking the box away.
            assert (not lid_in_class) or d.object_displacement >= MOVED_M
        # The ground truth of every frame: a finite angle the hinge can take.
        assert d.lid_angle_true.shape == (d.n_frames,)
        assert np.all(np.isfinite(d.lid_angle_true))
        assert np.all(d.lid_angle_true >= lower - 1e-3)
        assert np.all(d.lid_angle_true <= upper + 1e-3)
        assert d.final_opening <= d.max_opening + 1e-9
        assert lower - 1e-3 <= d.final_opening <= upper + 1e-3
    near = [d for d in demos if d.label == "near_miss"]
    assert all(d.near_miss_kind for d in near)
    # Near-misses almost succeeded: the lid moved on most of them.
    opens = [d for d in near if d.skill == "open"]
    assert max(d.max_opening for d in opens) > 0.3


def test_ground_truth_lid_angle_is_the_plants_hinge_angle(pcae_file):
    """``lid_angle_true`` at a frame, and the outcome's final opening, are the
    plant's hinge angle at that time (mid-sweep, where the lid moves): the same
    scripted episode run to the frame's time, and read from the plant there."""
    scenario = LoadScenario(
        filename=scenario_file("box1"), data="cameras: {camera: {rgb: false}}"
    )
    runner = EpisodeRunner(
        scenario,
        perception_object="box1",
        pcae=LoadPcae(pcae_file),
        camera_holds=False,
        record_period=None,
    )
    plant = GetPlant(runner.station)
    hinge = plant.GetJointByName("lid_hinge", plant.GetModelInstanceByName("box1"))
    at = 5.0  # the scripted sweep lifts the lid from about 3.8 s to 7 s

    def run(**kwargs):
        return runner.RunScripted(
            "box1", "open", rng=np.random.default_rng(3), **kwargs
        )

    to_frame = run(duration=at)
    angle = hinge.get_angle(plant.GetMyContextFromRoot(runner.simulator.get_context()))
    assert 0.3 < angle < hinge.position_upper_limits()[0]
    assert to_frame.final_opening["box1"] == pytest.approx(angle, abs=1e-12)
    sampled = run(duration=at + 0.5, sample_times=[at])
    np.testing.assert_array_equal(sampled.frames["time"], [at])
    assert sampled.frames["lid_angle_true"][0] == pytest.approx(angle, abs=1e-9)
    # Half a second later the lid has gone on rising.
    assert sampled.final_opening["box1"] > angle + 0.1


def test_keyframe_demos_have_3_to_8_frames_and_perception(recorded):
    out, _, _ = recorded
    for d in load_dataset(out, mode="keyframe"):
        assert 3 <= d.n_frames <= 8
        assert d.features.shape == (d.n_frames, 128)
        assert d.no_observation.mean() < 0.5
        assert np.allclose(np.linalg.norm(d.action[~d.no_observation, 3:], axis=1), 1)
    for d in load_dataset(out, mode="continuous"):
        # 5 Hz over the whole plan.
        assert np.allclose(np.diff(d.time), 0.2, atol=1e-6)


def test_perceived_object_pose_is_close_to_the_truth(recorded):
    out, _, _ = recorded
    for d in load_dataset(out):
        X_true = np.array(d.params["true_X_WO"])
        seen = np.flatnonzero(~d.no_observation)
        assert len(seen) > 0
        # The box stays put unless the teacher pushed it: then only its first
        # sighting is compared with the initial pose.
        if d.object_displacement > 0.005:
            seen = seen[:1]
        err = np.linalg.norm(d.X_WO[seen, :2, 3] - X_true[:2, 3], axis=1)
        assert np.median(err) < 0.01, (d.demo_index, d.near_miss_kind, err)


def test_summary_counts_and_resume(recorded):
    out, jobs, _ = recorded
    rows = {(r.object, r.skill, r.mode): r for r in summarize(out)}
    assert rows[("box1", "open", "keyframe")].counts == "2+2"
    assert rows[("box1", "close", "continuous")].counts == "2+2"
    assert all(r.label_agreement == 1.0 for r in rows.values())
    again = RecordSet(out, jobs, progress=False)
    assert again["recorded"] == 0 and again["skipped"] == 8
    features = [f for f, _ in load_arrays(out, skill="open", label="positive")]
    assert len(features) == 2 and features[0].shape[1] == 128


def test_same_seed_reproduces_the_same_demo(recorded, pcae_file):
    out, jobs, _ = recorded
    first = RecordOne(jobs[0])
    stored = next(
        d
        for d in load_dataset(out, mode="keyframe")
        if d.demo_index == jobs[0].demo_index
    )
    np.testing.assert_allclose(first.q, stored.q, atol=1e-9)
    np.testing.assert_allclose(first.features, stored.features, atol=1e-5)
    assert first.final_opening == pytest.approx(stored.final_opening, abs=1e-9)
    assert json.dumps(first.params["plan"]) == json.dumps(stored.params["plan"])


def test_lid_angle_plot_separates_positives_from_near_misses(recorded, tmp_path):
    from lfd_drake.data.plots import plot_lid_angles

    out, _, _ = recorded
    png = tmp_path / "lid.png"
    result = plot_lid_angles(
        out, "box1", "close", "continuous", png, success_angle=CLOSE_SUCCESS_ANGLE
    )
    assert png.stat().st_size > 10_000
    assert result["positives"] == 2 and result["near_misses"] == 2
    assert result["mean_final_angle"]["positive"] < CLOSE_SUCCESS_ANGLE
    with pytest.raises(FileExistsError, match="lid.png"):
        plot_lid_angles(out, "box1", "close", "continuous", png)
    with pytest.raises(ValueError, match="no demos of box2"):
        plot_lid_angles(out, "box2", "close", "continuous", tmp_path / "x.png")


def test_dataset_spec_errors_name_the_file_and_field(tmp_path):
    from lfd_drake.demos.build import LoadRecordableSpec

    bad = tmp_path / "bad.yaml"
    bad.write_text("sets:\n- {object: box1, skill: pour, mode: keyframe}\n")
    with pytest.raises(
        ValueError, match=r"bad.yaml: sets\[0\].skill 'pour': box1 cannot be poured"
    ):
        LoadRecordableSpec(bad)
    bad.write_text("sets:\n- {object: bowl, skill: flip, mode: keyframe}\n")
    with pytest.raises(ValueError, match=r"bad.yaml: sets\[0\].skill: 'flip'"):
        LoadRecordableSpec(bad)
    bad.write_text("sets:\n- {object: box1, skill: open, mode: keyframe, extra: 1}\n")
    with pytest.raises(ValueError, match="bad.yaml.*extra"):
        LoadRecordableSpec(bad)
    bad.write_text("sets:\n- {object: box9, skill: open, mode: keyframe}\n")
    with pytest.raises(ValueError, match="box9.scenario.yaml not found"):
        LoadRecordableSpec(bad)


def test_shipped_dataset_definitions_have_the_shape_of_table_5_1():
    from lfd_drake.demos.build import JobsFromSpec, LoadRecordableSpec
    from lfd_drake.resources import dataset_spec_file

    spec = LoadRecordableSpec(dataset_spec_file("standard"))
    counts = {
        (s.object, s.skill, s.mode): (s.positives, s.near_misses) for s in spec.sets
    }
    for obj in ("box1", "box2"):
        for skill in ("open", "close"):
            assert counts[(obj, skill, "keyframe")] == (40, 40)
    assert counts[("box1", "open", "continuous")] == (50, 50)
    assert counts[("box2", "close", "continuous")] == (30, 30)
    # The issue-7 objects, keyframe only (Table 5.1: oct1, sqr1 30+30, drawer 20+20).
    for obj, n in (("oct1", 30), ("sqr1", 30), ("drawer", 20)):
        for skill in ("open", "close"):
            assert counts[(obj, skill, "keyframe")] == (n, n)
            assert (obj, skill, "continuous") not in counts
    # Pour (Table 5.1's last rows): the bowl and the open oct1, 30+30 keyframe.
    for obj in ("bowl", "oct1"):
        assert counts[(obj, "pour", "keyframe")] == (30, 30)
    jobs = JobsFromSpec(spec)
    assert len(jobs) == 4 * 80 + 2 * 100 + 2 * 60 + 2 * (60 + 60 + 40) + 2 * 60
    oct1_pour = {
        j.scenario_file for j in jobs if j.skill == "pour" and j.object_name == "oct1"
    }
    assert [Path(f).name for f in oct1_pour] == ["oct1_pour.scenario.yaml"]
    assert len({(j.object_name, j.skill, j.mode, j.demo_index) for j in jobs}) == len(
        jobs
    )
    assert len(JobsFromSpec(LoadRecordableSpec(dataset_spec_file("small")))) == 64


def test_dataset_build_records_resumes_and_keeps_its_definition(
    tmp_path, pcae_file, capsys
):
    from lfd_drake.cli import main
    from lfd_drake.resources import dataset_spec_file

    spec = tmp_path / "tiny.yaml"
    spec.write_text(
        "seed: 5\nsets:\n"
        "- {object: box2, skill: open, mode: keyframe, positives: 1, near_misses: 1}\n"
    )
    out = tmp_path / "data"
    pcae = ["--pcae", pcae_file] if pcae_file else []
    assert main(["dataset", "build", str(spec), "--out", str(out), *pcae]) == 0
    (row,) = summarize(out)
    assert (row.object, row.skill, row.mode, row.counts) == (
        "box2",
        "open",
        "keyframe",
        "1+1",
    )
    assert row.label_agreement == 1.0
    assert (out / "dataset.yaml").read_text() == spec.read_text()
    # Re-running resumes without re-recording; another definition is refused.
    assert main(["dataset", "build", str(spec), "--out", str(out), *pcae]) == 0
    assert len(load_dataset(out)) == 2
    other = tmp_path / "other.yaml"
    other.write_text(spec.read_text().replace("seed: 5", "seed: 6"))
    assert main(["dataset", "build", str(other), "--out", str(out), *pcae]) == 2
    # SPEC may be a packaged definition's name (here refused as another one).
    capsys.readouterr()
    assert main(["dataset", "build", "small", "--out", str(out), *pcae]) == 2
    assert f"than {dataset_spec_file('small')}" in capsys.readouterr().err
    assert main(["dataset", "build", "nosuch", "--out", str(out), *pcae]) == 2
    assert "known: small, standard" in capsys.readouterr().err


def test_resume_records_a_damaged_demo_again_and_keeps_the_rest(recorded, tmp_path):
    """A demo whose stored features fail their checksum is not done: a resumed
    recording records it again (the same demo: same seed) and keeps the others."""
    import shutil

    import h5py

    out, jobs, _ = recorded
    copy = tmp_path / "demos"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns(".*"))
    path = copy / "box1_open_keyframe.h5"
    with h5py.File(path) as f:
        offset = f["demo_00001/features"].id.get_chunk_info(0).byte_offset
    data = bytearray(path.read_bytes())
    data[offset + 8 : offset + 40] = np.random.default_rng(0).bytes(32)
    path.write_bytes(bytes(data))
    assert [e.group for e in _errors_of(copy)] == ["demo_00001"]

    again = RecordSet(copy, jobs, progress=False)
    assert again["recorded"] == 1 and again["skipped"] == 7
    (damaged,) = again["damaged"]
    assert "demo_00001" in damaged and "features" in damaged
    assert _errors_of(copy) == []
    before = {(d.mode, d.demo_index): d for d in load_dataset(out)}
    after = {(d.mode, d.demo_index): d for d in load_dataset(copy, strict=True)}
    assert before.keys() == after.keys()
    for key, d in after.items():
        b = before[key]
        if key == ("keyframe", 1):  # recorded again (as the same-seed test)
            np.testing.assert_allclose(d.q, b.q, atol=1e-9)
            np.testing.assert_allclose(d.features, b.features, atol=1e-5)
        else:  # kept as they were, provenance included
            np.testing.assert_array_equal(d.features, b.features)
            assert d.params == b.params


def _errors_of(directory) -> list:
    errors: list = []
    summarize(directory, errors=errors)
    return errors
