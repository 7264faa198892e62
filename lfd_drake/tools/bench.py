"""Benchmarks: ``lfd-drake bench station --seconds 5 --json``
(:func:`run_benchmark` with :class:`~lfd_drake.tools.settings.BenchSettings`).

Measured figures belong here (JSON out), not in timed tests.
"""

from __future__ import annotations

import cProfile
import dataclasses as dc
import io
import json
import os
import pstats
import resource
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from lfd_drake.data.load import load_dataset
from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.styles import TEACHER_STYLES
from lfd_drake.execution import Job, backend_session, run_jobs, single_thread
from lfd_drake.fileio import atomic_write_text
from lfd_drake.perception.evaluate import PerceptionProbe
from lfd_drake.perception.systems import LoadPcae
from lfd_drake.resources import diagrams_dir, scenario_file
from lfd_drake.sim.scenario import CROP_CAMERAS, LoadScenario
from lfd_drake.sim.station import MakeStation, RandomizeObjects, ResetRobot
from lfd_drake.tools.pretrain import LidAngleProbe
from lfd_drake.tools.settings import (
    BENCHMARKS,
    BenchSettings,
    scenario_path,
    worker_counts,
)

__all__ = [
    "BENCH_DATA",
    "MakeBenchRolloutSpec",
    "bench_perception",
    "bench_rollouts",
    "bench_station",
    "bench_train",
    "profile_rollout",
    "run_benchmark",
]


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
    crop_cameras: bool = False,
) -> dict:
    """Real-time factors of the station running the scripted lid-opening path
    (for a container: the scripted pour, pieces and all).

    - ``realtime_factor_physics``: plant + controller + diff IK, no camera.
    - ``realtime_factor_with_camera``: plus the camera at its fps rendering what
      perception needs (depth + label, no colour).
    - ``realtime_factor_with_rgb_camera``: the same with colour rendered too.
    - ``render_ms_per_frame``: depth + label render time per camera sample, and
      ``render_ms`` per image kind measured alone.

    ``crop_cameras``: the cameras cropped to the scenario's perception region.
    """
    crop = f"\n{CROP_CAMERAS}" if crop_cameras else ""
    base = LoadScenario(filename=scenario_file, data=crop)
    obj = object_name or base.objects[0].name
    cam = next(iter(base.cameras))
    results: dict = {"scenario": scenario_file, "object": obj, "seconds": seconds}

    kind = next(o.kind for o in base.objects if o.name == obj)
    skill = "pour" if kind == "container" else "open"
    results["skill"] = skill

    def run(scenario, include_cameras):
        runner = EpisodeRunner(
            scenario, include_cameras=include_cameras, record_period=None
        )
        runner.RunScripted(obj, skill, rng=np.random.default_rng(seed), duration=0.2)
        res = runner.RunScripted(
            obj, skill, rng=np.random.default_rng(seed), duration=seconds
        )
        return res

    phys = run(base, False)
    results["realtime_factor_physics"] = round(phys.realtime_factor, 3)
    perception = LoadScenario(
        filename=scenario_file, data=f"cameras: {{{cam}: {{rgb: false}}}}" + crop
    )
    with_cam = run(perception, True)
    results["realtime_factor_with_camera"] = round(with_cam.realtime_factor, 3)
    rgb = LoadScenario(
        filename=scenario_file, data=f"cameras: {{{cam}: {{rgb: true}}}}" + crop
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
    ``probe_views`` views per hinged-lid object and scored on the held-out third
    (a drawer's opening is in metres: left out of the probe);
    ``pcae_fill_probe_r2`` the same to a container's fill fraction (the Pour
    skill's state; views with a random part of the pieces piled in it). Per
    object, ``pcae_state_probe_r2`` is the probe on that object's views alone
    (lid angle, drawer opening or fill fraction).
    """
    pcae = LoadPcae(pcae_path)
    ious, pos, yaw, ms, removed = [], [], [], [], []
    # Features and true states pooled by object kind, for the pooled probes.
    pools: dict[str, tuple[list, list]] = {
        "hinged_lid": ([], []),
        "container": ([], []),
    }
    per_object = {}
    for path in scenario_files:
        scenario = LoadScenario(filename=path, data="cameras: {camera: {rgb: false}}")
        name = scenario.objects[0].name
        probe = PerceptionProbe(scenario, name, pcae=pcae)
        rng = np.random.default_rng(seed)
        probe.View(rng)  # warm-up (first render)
        o_iou, o_pos, o_yaw, o_ms = [], [], [], []
        o_feats, o_states = [], []
        for k in range(max(views, probe_views)):
            view = probe.View(rng, arm_near_box=(k % 2 == 1))
            if view["features"] is not None:
                o_feats.append(view["features"])
                o_states.append(view["true_state"])
            if k >= views:
                continue
            s = probe.Score(view)
            o_iou.append(s["iou"])
            o_pos.append(s["pos_err_cm"])
            o_yaw.append(s["yaw_err_deg"])
            removed.append(s["robot_removed_fraction"])
            o_ms.append(1000 * view["seconds"])
        per_object[Path(path).name.removesuffix(".scenario.yaml")] = {
            "segmentation_iou_mean": round(float(np.mean(o_iou)), 4),
            "pose_error_cm_max": round(float(np.max(o_pos)), 3),
            "yaw_error_deg_max": round(float(np.max(o_yaw)), 3),
            "ms_per_frame": round(float(np.median(o_ms)), 2),
            "pcae_state_probe_r2": _probe_r2(o_feats, o_states, seed),
        }
        if probe.obj.kind in pools:
            pools[probe.obj.kind][0].extend(o_feats)
            pools[probe.obj.kind][1].extend(o_states)
        ious += o_iou
        pos += o_pos
        yaw += o_yaw
        ms += o_ms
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
        # None: too few views of that kind to fit and score a probe.
        "pcae_lid_angle_probe_r2": _probe_r2(*pools["hinged_lid"], seed),
        "pcae_fill_probe_r2": _probe_r2(*pools["container"], seed),
        "per_object": per_object,
    }


def _probe_r2(features: list, states: list, seed: int) -> float | None:
    """:func:`~lfd_drake.tools.pretrain.LidAngleProbe`'s held-out R² of a linear
    probe from the features to the states, rounded; None for fewer than 6."""
    if len(features) < 6:
        return None
    return round(LidAngleProbe(np.asarray(features), np.asarray(states), seed), 4)


def _object_scenarios(objects: str) -> list[str]:
    """The scenario files of the comma-separated object names ``objects``
    (``diagrams/NAME.scenario.yaml``); raises ``FileNotFoundError`` naming those
    missing."""
    names = [n.strip() for n in objects.split(",") if n.strip()]
    files = [diagrams_dir() / f"{n}.scenario.yaml" for n in names]
    missing = [str(f) for f in files if not f.exists()]
    if missing:
        raise FileNotFoundError(f"objects: no scenario file {', '.join(missing)}")
    return [str(f) for f in files]


def run_benchmark(what: str, settings: BenchSettings | None = None) -> dict:
    """The benchmark ``what`` (one of ``BENCHMARKS``: ``station``,
    ``perception``, ``rollouts``, ``train``, ``pour``) with ``settings`` (default
    :class:`~lfd_drake.tools.settings.BenchSettings`), after pinning this process
    to ``settings.cores`` cores (default 1; for ``rollouts`` 0: no pinning).
    Returns its figures and ``cores``, the cores it ran on.

    Raises (before pinning):
        ValueError: an unknown benchmark or bad worker counts.
        FileNotFoundError: an unknown scenario or object.
    """
    s = settings or BenchSettings()
    if what not in BENCHMARKS:
        raise ValueError(f"unknown benchmark '{what}' (one of {', '.join(BENCHMARKS)})")
    scenario = scenario_path(s.scenario)
    workers = worker_counts(s.workers) if what == "rollouts" else []
    objects = _object_scenarios(s.objects) if what in ("perception", "features") else []
    # Rollouts spread over worker processes: no pinning unless asked.
    default_cores = 0 if what == "rollouts" else 1
    cores = _pin_cores(default_cores if s.cores is None else s.cores)
    if what == "rollouts":
        spec_options = {
            "data": s.data,
            "method": s.method,
            "duration": s.duration,
            "settle": s.settle,
            "scenario": scenario,
            "crop_cameras": s.crop_cameras,
        }
        if s.demos is not None:
            spec_options["demos"] = s.demos
        if s.epochs is not None:
            spec_options["epochs"] = s.epochs
        spec, info = _timed_spec(seed=s.seed, **spec_options)
        results = bench_rollouts(
            workers,
            backend=s.backend,
            address=s.address,
            rollouts=s.rollouts,
            seed=s.seed,
            spec=spec,
        )
        results.update(info)
        if s.profile:
            results["profile"] = profile_rollout(spec, s.profile, seed=s.seed)
    elif what == "train":
        results = bench_train(
            data=s.data,
            demos=20 if s.demos is None else s.demos,
            epochs=400 if s.epochs is None else s.epochs,
            seed=s.seed,
        )
    elif what == "station":
        results = bench_station(
            scenario, seconds=s.seconds, seed=s.seed, crop_cameras=s.crop_cameras
        )
    elif what == "features":
        from lfd_drake.tools.bench_features import bench_features

        results = bench_features(
            objects,
            views=s.views,
            seed=s.seed,
            pcae_path=s.pcae,
            save=s.save,
            against=s.against,
            crop_cameras=s.crop_cameras,
        )
    elif what == "pour":
        from lfd_drake.tools.pour_sweep import bench_pour

        results = bench_pour(scenario, seed=s.seed)
    else:
        results = bench_perception(
            objects, views=s.views, seed=s.seed, pcae_path=s.pcae
        )
    results["cores"] = cores
    return results


# --------------------------------------------------------------------------- rollouts

#: The dataset set whose first positives the RL / training benchmarks use.
BENCH_DATA = "box1_open_continuous"


def _bench_positives(data: str | None, n: int, seed: int) -> tuple[list, list, str]:
    """``n`` positives ``(features, actions)`` and their :class:`ActionDemo` s:
    the first ``n`` positives of ``data/BENCH_DATA.h5`` when that file exists,
    else ``n`` demonstrations recorded now (the ``quick`` teacher, perception in
    the loop). Returns them and a description of where they came from."""
    from lfd_drake import rl  # torch

    root = Path(data) if data is not None else Path("data") / "standard"
    path = root / f"{BENCH_DATA}.h5"
    if path.exists():
        found = load_dataset(
            root, "box1", "open", "continuous", "positive", clouds=False
        )
        demos = [d for d in found if d.n_valid >= 2][:n]
        if len(demos) < n:
            raise ValueError(f"{path}: {len(demos)} positives, the benchmark needs {n}")
        pairs = [
            (d.features_valid(), np.asarray(d.actions_valid(), dtype=np.float64))
            for d in demos
        ]
        where = f"{path}: first {n} positives"
        return pairs, rl.ActionDemosFromDataset(demos), where
    scenario = LoadScenario(
        filename=scenario_file("box1"),
        data="cameras: {camera: {rgb: false}}",
    )
    recorded = rl.RecordActionDemos(
        scenario,
        "box1",
        "open",
        "continuous",
        n,
        seed=seed,
        style=TEACHER_STYLES["quick"],
        progress=False,
    )
    pairs = [(d.features, d.actions) for d in recorded]
    return pairs, recorded, f"{path} absent: {n} demos recorded (quick teacher)"


def MakeBenchRolloutSpec(
    *,
    data: str | None = None,
    method: str = "ours",
    demos: int = 3,
    epochs: int = 20,
    duration: float | None = None,
    settle: float = 1.5,
    seed: int = 0,
    scenario: str | Path | None = None,
    crop_cameras: bool = False,
) -> tuple[object, dict]:
    """The :class:`~lfd_drake.rl.rollout.RolloutSpec` the rollout benchmark runs: box1
    open, continuous, the goal model ``method`` trained for ``epochs`` on
    ``demos`` positives (:func:`_bench_positives`), a DMP (20 bases) fitted to
    their actions, lasting ``duration`` seconds (default: the demos' mean), in
    the station of ``scenario`` (default ``diagrams/box1.scenario.yaml``; e.g.
    ``box1_fast.scenario.yaml`` for its 320x240 camera), its cameras cropped to
    the perception region with ``crop_cameras``. The goal model's
    quality does not matter for speed; its architecture does."""
    from lfd_drake import rl  # torch

    pairs, action_demos, where = _bench_positives(data, demos, seed)
    rep, hmm, values, _ = rl.TrainGoalModel(
        method,
        "continuous",
        pairs,
        seed=seed,
        epochs=epochs,
        eval_every=max(1, epochs // 2),
        hmm_restarts=1,
    )
    model = rl.FitActionModel(action_demos, "continuous", "open")
    if duration is not None:
        model = dc.replace(model, duration=float(duration))
    scenario = Path(scenario or scenario_file("box1"))
    spec = rl.RolloutSpec.FromFile(
        scenario,
        rl.RolloutOverrides(crop_cameras=crop_cameras),
        "box1",
        "open",
        model,
        rep,
        hmm,
        values,
        settle=float(settle),
        record_period=None,
    )
    camera = LoadScenario(data=spec.scenario_yaml).cameras["camera"]
    return spec, {
        "data": where,
        "method": method,
        "duration": model.duration,
        "scenario": str(scenario),
        "camera": f"{camera.width}x{camera.height}",
    }


def _timed_spec(**options) -> tuple[object, dict]:
    """:func:`MakeBenchRolloutSpec` and its info, with ``setup_seconds``."""
    t = time.perf_counter()
    spec, info = MakeBenchRolloutSpec(**options)
    info["setup_seconds"] = round(time.perf_counter() - t, 2)
    return spec, info


def _bench_rollout_job(spec, theta, rng_seed: list[int]) -> dict:
    """One rollout in a worker (diagram built once per worker) and what it cost."""
    from lfd_drake import rl  # torch

    cpu = time.process_time()
    res = rl.RolloutJob(spec, theta, rng_seed, keep_trajectory=False)
    return {
        "sim_seconds": float(res.sim_seconds),
        "wall_seconds": float(res.wall_seconds),
        "cpu_seconds": time.process_time() - cpu,
        "return": float(res.ret),
        "pid": os.getpid(),
        # Linux: kilobytes.
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }


def profile_rollout(spec, path: str | Path, *, seed: int = 0) -> dict:
    """cProfile of one rollout of ``spec`` in this process (after a warm-up
    rollout that builds the diagram), the mean parameters, rollout seed
    ``[seed, 7, 1]``: stats sorted by cumulative and by own time written to
    ``path`` (atomically; an existing file is an error). Returns the rollout's
    figures and the path."""
    from lfd_drake import rl  # torch

    path = Path(path)
    if path.exists():
        raise FileExistsError(f"{path}: exists; remove it or choose another --profile")
    theta = spec.action_model.initial_params()
    with single_thread():
        rl.RolloutJob(spec, theta, [seed, 7, 0], keep_trajectory=False)
        profiler = cProfile.Profile()
        cpu = time.process_time()
        profiler.enable()
        res = rl.RolloutJob(spec, theta, [seed, 7, 1], keep_trajectory=False)
        profiler.disable()
        cpu = time.process_time() - cpu
    figures = {
        "return": float(res.ret),
        "sim_seconds": round(float(res.sim_seconds), 3),
        "wall_seconds": round(float(res.wall_seconds), 2),
        "cpu_seconds": round(cpu, 2),
    }
    text = io.StringIO()
    text.write(f"# one bench rollout under cProfile: {json.dumps(figures)}\n")
    stats = pstats.Stats(profiler, stream=text)
    stats.sort_stats("cumulative").print_stats(60)
    stats.sort_stats("tottime").print_stats(40)
    atomic_write_text(path, text.getvalue())
    return {**figures, "path": str(path)}


def bench_rollouts(
    workers: list[int],
    *,
    backend: str = "local",
    address: str | None = None,
    rollouts: int = 8,
    spec=None,
    seed: int = 0,
    **spec_options,
) -> dict:
    """Rollouts per minute of one policy-search episode's worth of rollouts.

    Per worker count ``w``: a warm-up batch of ``w`` rollouts (each worker
    builds its diagram, :func:`~lfd_drake.execution.worker_cache`), then
    ``rollouts`` rollouts (different object poses, the mean parameters)
    timed from dispatch to the last result: ``rollouts_per_minute[w]``;
    ``speedup[w]`` relative to the first worker count; ``peak_rss_mb[w]`` the
    peak resident memory of each worker process. ``realtime_factor_full``:
    simulated / wall seconds of the rollouts themselves (physics, camera,
    perception, PCAE, encoder, HMM monitor and reward in the loop) with one
    worker (``cpu_realtime_factor_full`` the same over CPU seconds). The
    machine's load average is reported with the numbers: a busy machine slows
    every figure.
    """
    info: dict = {}
    if spec is None:
        spec, info = _timed_spec(seed=seed, **spec_options)
    theta = spec.action_model.initial_params()

    def jobs(tag: str, n: int) -> list:
        return [
            Job(
                key=f"{tag}_{k}",
                fn=_bench_rollout_job,
                kwargs={"spec": spec, "theta": theta, "rng_seed": [seed, 7, k]},
            )
            for k in range(n)
        ]

    def values(results) -> list[dict]:
        bad = [r for r in results if not r.ok]
        if bad:
            raise RuntimeError(f"bench rollout {bad[0].key} failed: {bad[0].error}")
        return [r.value for r in results]

    out: dict = {
        "backend": backend,
        "workers": list(workers),
        "rollouts": int(rollouts),
        "rollouts_per_minute": {},
        "speedup": {},
        "peak_rss_mb": {},
        "warmup_seconds": {},
        "seconds": {},
        "cpu_seconds_per_rollout": {},
        "load_average_before": [round(x, 2) for x in os.getloadavg()],
        "cpu_count": os.cpu_count(),
        **info,
    }
    one_worker: list[dict] = []
    for w in workers:
        with backend_session(backend, w, address):
            t = time.perf_counter()
            warm = values(
                run_jobs(
                    jobs(f"warm{w}", w), backend=backend, workers=w, address=address
                )
            )
            out["warmup_seconds"][str(w)] = round(time.perf_counter() - t, 2)
            t = time.perf_counter()
            done = values(
                run_jobs(
                    jobs(f"run{w}", rollouts),
                    backend=backend,
                    workers=w,
                    address=address,
                )
            )
            wall = time.perf_counter() - t
        rss: dict[int, float] = {}
        for v in warm + done:
            rss[v["pid"]] = max(rss.get(v["pid"], 0.0), v["peak_rss_mb"])
        out["seconds"][str(w)] = round(wall, 2)
        out["rollouts_per_minute"][str(w)] = round(60.0 * rollouts / wall, 3)
        out["peak_rss_mb"][str(w)] = [round(x, 1) for x in rss.values()]
        out["cpu_seconds_per_rollout"][str(w)] = round(
            float(np.mean([v["cpu_seconds"] for v in done])), 3
        )
        if w == 1:
            one_worker = done
    base = out["rollouts_per_minute"][str(workers[0])]
    out["speedup"] = {
        k: round(v / base, 3) for k, v in out["rollouts_per_minute"].items()
    }
    runs = one_worker
    if not runs:
        # No 1-worker run asked for: the realtime factor is measured in-process.
        runs = values(run_jobs(jobs("rtf", max(1, rollouts // 2)), backend="serial"))
        runs = runs[1:] or runs
    sim = sum(v["sim_seconds"] for v in runs)
    out["rollout_sim_seconds"] = round(sim / len(runs), 3)
    out["realtime_factor_full"] = round(sim / sum(v["wall_seconds"] for v in runs), 3)
    out["cpu_realtime_factor_full"] = round(
        sim / sum(v["cpu_seconds"] for v in runs), 3
    )
    out["load_average_after"] = [round(x, 2) for x in os.getloadavg()]
    return out


# --------------------------------------------------------------------------- train


def bench_train(
    *,
    data: str | None = None,
    demos: int = 20,
    epochs: int = 400,
    hmm_restarts: int = 3,
    seed: int = 0,
) -> dict:
    """Training time of the thesis model: ``epochs`` epochs on ``demos``
    positives (:func:`_bench_positives`: the first 20 of the standard
    dataset's ``box1_open_continuous`` when present), single-threaded, no
    validation selection; then the goal HMM's fit (``hmm_restarts`` restarts)
    on the latents. ``train_seconds`` is the fit alone: the one-time import
    the process's first optimiser triggers is ``optimizer_import_seconds``."""
    import torch

    from lfd_drake.learning.pipeline import (  # torch
        GoalModelSettings,
        new_goal_hmm,
        new_representation,
    )

    t = time.perf_counter()
    pairs, _, where = _bench_positives(data, demos, seed)
    prepare = time.perf_counter() - t
    settings = GoalModelSettings(epochs=epochs, eval_every=epochs)
    # The first torch optimiser of a process imports torch._dynamo (seconds,
    # once per process, whatever is trained after): paid and reported here,
    # before the training's clock.
    t = time.perf_counter()
    torch.optim.Adam([torch.zeros(1, requires_grad=True)])
    optimizer_import = time.perf_counter() - t
    with single_thread():
        rep = new_representation("ours", "continuous", seed, settings)
        t, c = time.perf_counter(), time.process_time()
        rep.fit(pairs)
        train, train_cpu = time.perf_counter() - t, time.process_time() - c
        latents = rep.transform_demos(pairs)
        t, c = time.perf_counter(), time.process_time()
        hmm = new_goal_hmm(seed + 1, hmm_restarts).fit(latents)
        hmm_seconds, hmm_cpu = time.perf_counter() - t, time.process_time() - c
    return {
        "data": where,
        "demos": len(pairs),
        "frames": int(sum(len(x) for x, _ in pairs)),
        "epochs": int(epochs),
        "train_seconds": round(train, 3),
        "seconds_per_epoch": round(train / max(1, epochs), 5),
        "hmm_fit_seconds": round(hmm_seconds, 3),
        # CPU seconds: what an idle core would take (the wall time above
        # includes waiting for a busy machine).
        "train_cpu_seconds": round(train_cpu, 3),
        "hmm_fit_cpu_seconds": round(hmm_cpu, 3),
        "hmm_restarts": int(hmm_restarts),
        "hmm_states": int(hmm.n_states_),
        "prepare_seconds": round(prepare, 2),
        "optimizer_import_seconds": round(optimizer_import, 2),
        "load_average": [round(x, 2) for x in os.getloadavg()],
    }
