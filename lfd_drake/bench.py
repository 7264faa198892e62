"""Benchmarks: ``lfd-drake bench station --seconds 5 --json``.

Measured figures belong here (JSON out), not in timed tests.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from lfd_drake import DIAGRAMS_DIR
from lfd_drake.scenario import LoadScenario


def _pin_cores(cores: int) -> list[int]:
    if cores <= 0 or not hasattr(os, "sched_setaffinity"):
        return (
            sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
        )
    available = sorted(os.sched_getaffinity(0))
    chosen = available[:cores]
    os.sched_setaffinity(0, chosen)
    return chosen


def bench_station(
    scenario_file: str,
    seconds: float = 5.0,
    object_name: str | None = None,
    seed: int = 0,
    render_samples: int = 10,
) -> dict:
    """Real-time factors of the station running the scripted lid-opening path.

    - ``realtime_factor_physics``: plant + controller + diff IK, no camera.
    - ``realtime_factor_with_camera``: plus the camera at its fps rendering what
      perception needs (depth + label, no colour).
    - ``realtime_factor_with_rgb_camera``: the same with colour rendered too.
    - ``render_ms_per_frame``: depth + label render time per camera sample, and
      ``render_ms`` per image kind measured alone.
    """
    from lfd_drake.episode import EpisodeRunner

    base = LoadScenario(filename=scenario_file)
    obj = object_name or base.objects[0].name
    cam = next(iter(base.cameras))
    results: dict = {"scenario": scenario_file, "object": obj, "seconds": seconds}

    def run(scenario, include_cameras):
        runner = EpisodeRunner(
            scenario, include_cameras=include_cameras, record_period=None
        )
        runner.RunScripted(obj, "open", rng=np.random.default_rng(seed), duration=0.2)
        res = runner.RunScripted(
            obj, "open", rng=np.random.default_rng(seed), duration=seconds
        )
        return res

    phys = run(base, False)
    results["realtime_factor_physics"] = round(phys.realtime_factor, 3)
    perception = LoadScenario(
        filename=scenario_file, data=f"cameras: {{{cam}: {{rgb: false}}}}"
    )
    with_cam = run(perception, True)
    results["realtime_factor_with_camera"] = round(with_cam.realtime_factor, 3)
    rgb = LoadScenario(
        filename=scenario_file, data=f"cameras: {{{cam}: {{rgb: true}}}}"
    )
    with_rgb = run(rgb, True)
    results["realtime_factor_with_rgb_camera"] = round(with_rgb.realtime_factor, 3)
    frames = seconds * perception.cameras[cam].fps
    results["render_ms_per_frame"] = round(
        1000 * (with_cam.wall_seconds - phys.wall_seconds) / frames, 2
    )
    results["render_ms"] = _render_ms(rgb, cam, render_samples)
    results["camera"] = {
        "width": base.cameras[cam].width,
        "height": base.cameras[cam].height,
        "fps": base.cameras[cam].fps,
    }
    return results


def _render_ms(scenario, cam: str, samples: int) -> dict:
    from pydrake.systems.analysis import Simulator

    from lfd_drake.station import MakeStation, RandomizeObjects, ResetRobot

    station = MakeStation(scenario)
    sim = Simulator(station)
    ctx = sim.get_mutable_context()
    RandomizeObjects(station, ctx, scenario, np.random.default_rng(0))
    X = ResetRobot(station, ctx, scenario)
    station.GetInputPort("panda.X_WE_desired").FixValue(ctx, X)
    station.GetInputPort("panda.gripper_width_desired").FixValue(ctx, [0.0])
    station.GetInputPort("panda.use_robot_state").FixValue(ctx, False)
    sensor = station.GetSubsystemByName(cam)
    out = {}
    for port in ("color_image", "depth_image_32f", "label_image"):
        sensor_ctx = sensor.GetMyContextFromRoot(ctx)
        sensor.GetOutputPort(port).Eval(sensor_ctx)  # first frame: setup cost
        times = []
        for k in range(samples):
            ctx.SetTime(0.01 * (k + 1))  # new time: invalidates the cached image
            t = time.perf_counter()
            sensor.GetOutputPort(port).Eval(sensor_ctx)
            times.append(time.perf_counter() - t)
        out[port] = round(1000 * float(np.median(times)), 2)
    return out


def bench_perception(
    scenario_files: list[str],
    views: int = 16,
    seed: int = 0,
    pcae_path: str | None = None,
    probe_views: int = 120,
) -> dict:
    """Perception scored against ground truth over random rendered views.

    Per object: ``views`` views (half with the arm near the box, in front of it
    for the camera), random object pose and lid angle. ``ms_per_frame`` times
    cloud + self-filter + segmentation + pose + PCAE encoding of one frame (the
    render itself is in ``bench station``). ``pcae_lid_angle_probe_r2``: a ridge
    probe from the 128-D features to the lid angle, fitted on two thirds of
    ``probe_views`` views per object and scored on the held-out third.
    """
    from lfd_drake.perception.evaluate import PerceptionProbe
    from lfd_drake.perception.systems import LoadPcae
    from lfd_drake.pretrain import LidAngleProbe

    pcae = LoadPcae(pcae_path)
    ious, pos, yaw, ms, removed = [], [], [], [], []
    feats, angles = [], []
    per_object = {}
    for path in scenario_files:
        scenario = LoadScenario(filename=path, data="cameras: {camera: {rgb: false}}")
        name = scenario.objects[0].name
        probe = PerceptionProbe(scenario, name, pcae=pcae)
        rng = np.random.default_rng(seed)
        probe.View(rng)  # warm-up (first render)
        o_iou, o_pos, o_yaw = [], [], []
        for k in range(max(views, probe_views)):
            view = probe.View(rng, arm_near_box=(k % 2 == 1))
            if view["features"] is not None:
                feats.append(view["features"])
                angles.append(view["true_lid_angle"])
            if k >= views:
                continue
            s = probe.Score(view)
            o_iou.append(s["iou"])
            o_pos.append(s["pos_err_cm"])
            o_yaw.append(s["yaw_err_deg"])
            removed.append(s["robot_removed_fraction"])
            ms.append(1000 * view["seconds"])
        per_object[name] = {
            "segmentation_iou_mean": round(float(np.mean(o_iou)), 4),
            "pose_error_cm_max": round(float(np.max(o_pos)), 3),
            "yaw_error_deg_max": round(float(np.max(o_yaw)), 3),
        }
        ious += o_iou
        pos += o_pos
        yaw += o_yaw
    return {
        "views": len(ious),
        "segmentation_iou_mean": round(float(np.mean(ious)), 4),
        "segmentation_iou_min": round(float(np.min(ious)), 4),
        "pose_error_cm_max": round(float(np.max(pos)), 3),
        "pose_error_cm_mean": round(float(np.mean(pos)), 3),
        "yaw_error_deg_max": round(float(np.max(yaw)), 3),
        "self_filter_removed_min": round(float(np.min(removed)), 5),
        "ms_per_frame": round(float(np.median(ms)), 2),
        "ms_per_frame_p90": round(float(np.percentile(ms, 90)), 2),
        "pcae_lid_angle_probe_r2": round(
            LidAngleProbe(np.asarray(feats), np.asarray(angles), seed), 4
        ),
        "per_object": per_object,
    }


def bench_main(args) -> int:
    cores = _pin_cores(args.cores)
    if args.what == "station":
        results = bench_station(args.scenario, seconds=args.seconds, seed=args.seed)
    elif args.what == "perception":
        files = [str(DIAGRAMS_DIR / f"{n}.scenario.yaml") for n in ("box1", "box2")]
        results = bench_perception(
            files, views=args.views, seed=args.seed, pcae_path=args.pcae
        )
    else:
        raise SystemExit(f"unknown benchmark '{args.what}'")
    results["cores"] = cores
    if args.json:
        print(json.dumps(results))
    else:
        for k, v in results.items():
            print(f"{k:34s} {v}")
    return 0
