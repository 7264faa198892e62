"""Recording demonstrations: teachers -> simulation -> perception -> dataset.

``lfd-drake record --object box1 --skill close --mode keyframe --positives N
--near-misses N --teachers 3 --seed S --out DIR [--workers J] [--backend B]``
runs simulated teachers (:mod:`lfd_drake.demos.teachers`) through the station with the
perception chain in the loop (in parallel through :mod:`lfd_drake.execution`),
samples what the robot perceives at the teacher's keyframes (keyframe mode) or at
a fixed rate (continuous mode, default 10 Hz), labels each recording by physics and
appends it to ``DIR/{object}_{skill}_{mode}.h5`` (:mod:`lfd_drake.data.store`).

Re-running resumes: demonstrations already in the file are skipped (never
overwritten unless ``--overwrite``); a stored demo that fails its checksums
(:meth:`~lfd_drake.data.store.DemoSet.check`) is not done and is recorded again.
Demo indices are ``2 i`` for the i-th positive and ``2 i + 1`` for the i-th
near-miss, so asking for more of either later extends the set without
renumbering.
"""

from __future__ import annotations

import dataclasses as dc
import json
import os
import time
from pathlib import Path

import numpy as np

from lfd_drake.data.format import RECORDING_LOCK, DatasetFileError, Demonstration
from lfd_drake.data.spec import default_scenario
from lfd_drake.data.store import DemoSet
from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.near_misses import NearMissKinds
from lfd_drake.demos.styles import TEACHER_STYLES
from lfd_drake.demos.teachers import RecordDemonstration, Teacher
from lfd_drake.execution import Job, choose_backend, iter_jobs, worker_cache
from lfd_drake.fileio import exclusive_lock
from lfd_drake.perception.systems import PCAE_ENV, LoadPcae, PcaeIdentity
from lfd_drake.sim.scenario import DumpScenario, LoadScenario

#: Delay after a keyframe's waypoint at which perception is sampled [s] (the
#: teacher dwells there in keyframe mode).
KEYFRAME_SAMPLE_DELAY = 0.05


@dc.dataclass(frozen=True)
class RecordJob:
    """One demonstration to record (plain data: it crosses process boundaries)."""

    object_name: str
    skill: str
    mode: str
    label: str  # "positive" | "near_miss"
    number: int  # i-th positive / near-miss
    teacher_style: str
    teacher_seed: int
    kind: str  # "positive" or the near-miss kind
    scenario_file: str
    rate: float = 10.0
    cloud_points: int = 0
    replay_dir: str | None = None
    #: PCAE encoder weights (None: the ones shipped with lfd_drake).
    pcae_path: str | None = None

    @property
    def demo_index(self) -> int:
        return 2 * self.number + (0 if self.label == "positive" else 1)


def MakeJobs(
    object_name: str,
    skill: str,
    mode: str,
    positives: int,
    near_misses: int,
    teachers: int,
    seed: int,
    *,
    scenario_file: str | None = None,
    rate: float = 10.0,
    cloud_points: int = 0,
    replay_dir: str | None = None,
    pcae_path: str | None = None,
) -> list[RecordJob]:
    """The jobs of one set: teacher ``i % teachers`` gives demo ``i``; near-miss
    kinds cycle through the skill's kinds. Without ``pcae_path``, the weights
    ``LFD_DRAKE_PCAE`` names (if set) go into the jobs, so that workers on other
    machines use them too."""
    if pcae_path is None:
        pcae_path = os.environ.get(PCAE_ENV) or None
    styles = sorted(TEACHER_STYLES)
    if not 1 <= teachers <= len(styles):
        raise ValueError(f"--teachers must be in 1..{len(styles)}, got {teachers}")
    scenario_file = scenario_file or str(default_scenario(object_name, skill))
    kinds = sorted(NearMissKinds(object_name, skill))
    jobs = []
    for label, count in (("positive", positives), ("near_miss", near_misses)):
        for i in range(count):
            t = i % teachers
            jobs.append(
                RecordJob(
                    object_name=object_name,
                    skill=skill,
                    mode=mode,
                    label=label,
                    number=i,
                    teacher_style=styles[t],
                    teacher_seed=1000 * int(seed) + t,
                    kind="positive" if label == "positive" else kinds[i % len(kinds)],
                    scenario_file=scenario_file,
                    rate=rate,
                    cloud_points=cloud_points,
                    replay_dir=replay_dir,
                    pcae_path=pcae_path,
                )
            )
    return jobs


def _runner(job: RecordJob) -> EpisodeRunner:
    """The job's episode runner, built once per worker process."""

    def build():
        scenario = LoadScenario(
            filename=job.scenario_file, data="cameras: {camera: {rgb: false}}"
        )
        return EpisodeRunner(
            scenario,
            include_cameras=True,
            perception_object=job.object_name,
            pcae=LoadPcae(job.pcae_path),
            cloud_points=job.cloud_points,
            camera_holds=False,
            record_period=1.0 / 30.0,
        )

    key = ("recorder", job.scenario_file, job.object_name, job.cloud_points)
    return worker_cache((*key, job.pcae_path), build)


def RecordOne(job: RecordJob) -> Demonstration:
    """Simulates, perceives and labels one demonstration (re-drawn on mismatch)."""
    import torch

    torch.set_num_threads(1)
    runner = _runner(job)
    teacher = Teacher(job.teacher_style, job.teacher_seed, mode=job.mode)

    def sample_times(plan):
        if job.mode == "keyframe":
            return list(np.asarray(plan.keyframe_times) + KEYFRAME_SAMPLE_DELAY)
        return list(plan.continuous_times(job.rate))

    t0 = time.perf_counter()
    demo = RecordDemonstration(
        runner,
        teacher,
        job.object_name,
        job.skill,
        job.number,
        kind=job.kind,
        sample_times=sample_times,
    )
    frames = demo.frames
    success = demo.outcome.success
    label_agrees = success == (job.label == "positive")
    if job.replay_dir and demo.trajectory is not None:
        out = Path(job.replay_dir) / (
            f"{job.object_name}_{job.skill}_{job.mode}_{job.demo_index:05d}.npz"
        )
        demo.trajectory.save(out, overwrite=True)
    params = {
        "plan": demo.plan.metadata(),
        "path_params": dc.asdict(demo.plan.params),
        "attempt": int(demo.attempt),
        "rejected": list(demo.rejected),
        "true_X_WO": demo.X_WO.GetAsMatrix4().tolist(),
        "record_seconds": round(time.perf_counter() - t0, 2),
        # Which PCAE weights made `features` (variant, file name, CRC-32).
        "pcae": PcaeIdentity(job.pcae_path),
    }
    return Demonstration(
        object=job.object_name,
        skill=job.skill,
        mode=job.mode,
        label=job.label,
        near_miss_kind="" if job.label == "positive" else job.kind,
        teacher=job.teacher_style,
        teacher_seed=job.teacher_seed,
        demo_index=job.demo_index,
        final_opening=float(demo.outcome.final_opening),
        max_opening=float(demo.outcome.max_opening),
        object_displacement=float(demo.outcome.displacement),
        success=bool(success),
        label_agrees=bool(label_agrees),
        scenario_yaml=DumpScenario(runner.scenario),
        params=json.loads(json.dumps(params)),
        time=frames["time"],
        q=frames["q"],
        X_WE=frames["X_WE"],
        X_WO=frames["X_WO"],
        action=frames["action"],
        features=frames["features"].astype(np.float32),
        no_observation=frames["no_observation"].astype(bool),
        cloud=frames["cloud"].astype(np.float32) if "cloud" in frames else None,
        lid_angle_true=frames["lid_angle_true"],
    )


def RecordSet(
    out_dir: str | Path,
    jobs: list[RecordJob],
    *,
    n_jobs: int = 1,
    backend: str | None = None,
    address: str | None = None,
    overwrite: bool = False,
    progress: bool = True,
    batch: int = 8,
) -> dict:
    """Records the jobs not yet in their set file; appends in batches (atomic).

    The demos are recorded by :func:`lfd_drake.execution.run_jobs` (``backend``:
    ``serial`` / ``local`` / ``ray``; None: ``local`` if ``n_jobs`` > 1, ``ray``
    with an ``address``, else ``serial``; ``n_jobs``: the workers), and stored
    ``batch`` at a time per set as they come in (a demo is stored once; what was
    stored survives an interruption).

    Returns counts: ``recorded``, ``skipped`` (already there), ``failed`` (with
    the reasons: demo, seed and error; a crashed worker fails only its demo; a set
    file that cannot be read at all fails its demos and is left alone) and
    ``damaged`` (demos whose stored data failed its checksums: they are recorded
    again, the rest of their file is kept).

    The PCAE weights of the jobs are loaded (validated) once before anything
    else: bad weights raise here (:class:`~lfd_drake.learning.pcae.WeightsError`,
    FileNotFoundError), not in every demo.

    One recording per directory: it holds ``out_dir/.recording.lock`` while it
    runs (a second one raises :class:`~lfd_drake.fileio.LockedError`; readers of
    the directory warn).
    """
    for pcae_path in dict.fromkeys(j.pcae_path for j in jobs):
        LoadPcae(pcae_path)  # bad weights fail here, once, before any demo starts
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    busy = f"{out_dir}: another recording is writing it"
    with exclusive_lock(out_dir / RECORDING_LOCK, busy):
        return _record_set(
            out_dir, jobs, n_jobs, backend, address, overwrite, progress, batch
        )


def _record_set(
    out_dir: Path,
    jobs: list[RecordJob],
    n_jobs: int,
    backend: str | None,
    address: str | None,
    overwrite: bool,
    progress: bool,
    batch: int,
) -> dict:
    backend = choose_backend(backend, int(n_jobs), address)
    by_set: dict = {}
    for job in jobs:
        by_set.setdefault((job.object_name, job.skill, job.mode), []).append(job)
    summary: dict = {"recorded": 0, "skipped": 0, "failed": [], "damaged": []}
    demo_sets: dict = {}
    damaged: dict = {}
    work: list = []
    set_of: dict[str, tuple] = {}
    for set_key, set_jobs in list(by_set.items()):
        try:
            demo_sets[set_key] = demo_set = DemoSet.in_dir(out_dir, *set_key)
            have, damaged[set_key] = demo_set.check()
        except DatasetFileError as e:
            # An unreadable set file is never replaced: its demos may be rescued.
            summary["failed"].append(
                f"{e}; its {len(set_jobs)} demos not recorded (move the file "
                "aside to record the set anew)"
            )
            del by_set[set_key]
            continue
        # A damaged demo is not done: it is recorded again (the rest is kept).
        wanted = {j.demo_index for j in set_jobs}
        summary["damaged"] += [
            f"{e} ({'recorded again' if i in wanted else 'not asked for: kept'})"
            for i, e in damaged[set_key].items()
        ]
        todo = [j for j in set_jobs if overwrite or j.demo_index not in have]
        summary["skipped"] += len(set_jobs) - len(todo)
        for j in todo:
            key = f"{j.object_name} {j.skill} {j.mode} #{j.demo_index}"
            work.append(Job(key, RecordOne, {"job": j}, seed=j.teacher_seed))
            set_of[key] = set_key
    waiting: dict = {k: [] for k in by_set}

    def store(set_key) -> None:
        good = waiting[set_key]
        if good:
            demo_sets[set_key].extend(
                good, overwrite=overwrite, replace=damaged[set_key]
            )
            summary["recorded"] += len(good)
            waiting[set_key] = []

    desc = "record " + (
        " ".join(*by_set) if len(by_set) == 1 else f"{len(by_set)} sets"
    )
    try:
        for r in iter_jobs(
            work,
            backend=backend,
            workers=int(n_jobs),
            address=address,
            progress=desc if progress else False,
        ):
            if r.ok:
                waiting[set_of[r.key]].append(r.value)
                if len(waiting[set_of[r.key]]) >= batch:
                    store(set_of[r.key])
            else:
                summary["failed"].append(f"{r.key} (seed {r.seed}): {r.error}")
    finally:
        for set_key in by_set:
            store(set_key)
    return summary
