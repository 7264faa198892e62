"""Policy improvement in Drake with the learned reward (thesis chapter 7).

:func:`RunPolicySearch` is the thesis's schedule over the executions of a
:class:`~lfd_drake.rl.rollout.RolloutDiagram`: a greedy (mean-parameter)
execution before the first episode and after each episode, ``n_episodes`` (5)
episodes of ``n_rollouts`` (6) rollouts, PI2-ES-Cov
(:class:`~lfd_drake.learning.policy_search.PI2ESCov`) over the DMP weights
(continuous) or the keyframe HMM's emission means (keyframe), from the action model
of :func:`~lfd_drake.rl.actions.FitActionModel`. After each episode its state
(search state with its Generator, every execution's record) is written atomically
to ``OUT/rl_state.json``; a re-run resumes from there and continues
bit-identically. Greedy executions (and with ``save_rollouts`` every rollout) are
saved as :class:`~lfd_drake.sim.replay.TrajectoryLog` files under ``OUT/replays``
(``lfd-drake replay --list OUT``) with a Meshcat HTML page each.

Seeding: execution ``k`` of episode ``e`` draws its object pose from
``default_rng([seed, 1 + e, k])``; greedy execution ``j`` of every checkpoint from
``default_rng([seed, 0, j])`` (the same poses at every checkpoint, so the greedy
curve compares policies, not poses); the search's own Generator is seeded with
``seed``.
"""

from __future__ import annotations

import contextlib
import dataclasses as dc
import json
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat, StartMeshcat
from tqdm import tqdm

from lfd_drake.execution import Job, backend_session, run_jobs
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.policy_search import (
    PI2ESCov,
    PI2ESCovConfig,
    from_json,
    to_json,
)
from lfd_drake.learning.reward import ranking_auc
from lfd_drake.rl.rollout import (
    RolloutDiagram,
    RolloutJob,
    RolloutResult,
    RolloutSpec,
)
from lfd_drake.sim.replay import ReplayInMeshcat, TrajectoryLog

__all__ = [
    "FAILED_RETURN",
    "STATE_FILE",
    "STATE_VERSION",
    "RlConfig",
    "RunPolicySearch",
    "return_auc",
]

#: Version of ``rl_state.json``.
STATE_VERSION = 1
STATE_FILE = "rl_state.json"


@dc.dataclass
class RlConfig:
    """The policy search's schedule and PI2-ES-Cov's settings (thesis 7.1).

    Attributes:
        n_episodes: updates (5).
        n_rollouts: rollouts per episode (6).
        n_elites, reuse_samples, weighting: see
            :class:`~lfd_drake.learning.policy_search.PI2ESCovConfig`.
        exploration_scale: multiplies the initial exploration covariances.
        n_greedy: greedy (mean-parameter) executions per checkpoint (1, the
            thesis), on the same object poses at every checkpoint.
        save_rollouts: also save every rollout's replay (not only the greedy ones).
        html: write a Meshcat HTML page per saved replay.
        seed: seeds the search and every object pose (module docstring).
        early_stop: stop a continuous rollout after its path once the monitor
            is this certain of success
            (:meth:`~lfd_drake.rl.rollout.RolloutDiagram.Rollout`); None
            (default): every rollout runs to its end, the thesis's protocol.
    """

    n_episodes: int = 5
    n_rollouts: int = 6
    n_elites: int = 5
    reuse_samples: bool = True
    weighting: str = "rank"
    exploration_scale: float = 1.0
    n_greedy: int = 1
    save_rollouts: bool = False
    html: bool = True
    seed: int = 0
    early_stop: float | None = None

    def search_config(self) -> PI2ESCovConfig:
        n_elites = self.n_elites
        if not self.reuse_samples:
            n_elites = min(n_elites, self.n_rollouts)
        return PI2ESCovConfig(
            n_rollouts=self.n_rollouts,
            n_elites=n_elites,
            reuse_samples=self.reuse_samples,
            weighting=self.weighting,  # type: ignore[arg-type]
        )


class _Replays:
    """Saves replays under ``out/replays`` (npz + optional HTML)."""

    def __init__(self, out: Path | None, html: bool, done: set[str]) -> None:
        self.dir = None if out is None else Path(out) / "replays"
        self.html = html
        self.done = done
        self._meshcat: Meshcat | None = None

    def save(self, name: str, traj: TrajectoryLog | None) -> dict:
        """Saves ``traj`` as ``name`` (nothing without an ``out`` or a
        trajectory); returns the record's ``replay`` / ``html`` paths."""
        if self.dir is None or traj is None:
            return {}
        npz = self.dir / f"{name}.npz"
        # A file of this name not recorded in the state belongs to an interrupted
        # episode that is being recomputed (identically): replaced, said so.
        if npz.exists() and name not in self.done:
            warnings.warn(
                f"{npz}: left by an interrupted run; replaced",
                RuntimeWarning,
                stacklevel=2,
            )
        traj.save(npz, overwrite=name not in self.done)
        out = {"replay": str(npz)}
        if self.html:
            if self._meshcat is None:
                self._meshcat = StartMeshcat()
            html = self.dir / f"{name}.html"
            ReplayInMeshcat(
                traj, self._meshcat, html_out=html, overwrite=name not in self.done
            )
            out["html"] = str(html)
        return out


def _accuracy(records: list[dict]) -> float | None:
    judged = [
        r["monitor_correct"] for r in records if r.get("monitor_correct") is not None
    ]
    if not judged:
        return None
    return float(np.mean(judged))


#: A failed execution's return when nothing else in its batch succeeded (returns
#: are sums of belief x normalised values, so 0 is the lowest possible).
FAILED_RETURN = 0.0


def _failed_record(name: str, seed: list[int], error: str, ret: float) -> dict:
    """The record of an execution that raised: its error and seed, the worst
    return of its batch, no success, no monitor verdict."""
    return {
        "name": name,
        "failed": True,
        "error": error,
        "seed": [int(x) for x in seed],
        "return": float(ret),
        "success": False,
        "monitor_success": False,
        "monitor_correct": None,
        "final_opening": None,
    }


#: One execution to run: ``(theta, seed, name, save its replay)``.
Execution = tuple[np.ndarray, list[int], str, bool]


class _SearchRun:
    """The state of one :func:`RunPolicySearch`: the records of the executions
    so far (``checkpoints``: greedy; ``episodes``: rollouts), the state file,
    the replays, how the executions run (``backend``) and the progress bar."""

    def __init__(
        self,
        rollouts: RolloutDiagram | RolloutSpec,
        cfg: RlConfig,
        out_dir: Path | None,
        search: PI2ESCov,
        *,
        record_frames: bool,
        backend: str,
        workers: int,
        address: str | None,
    ) -> None:
        self.cfg = cfg
        self.search = search
        self.rollouts = rollouts
        self.spec = rollouts if isinstance(rollouts, RolloutSpec) else None
        self.diagram = None if self.spec is not None else rollouts
        self.record_frames = record_frames
        self.backend = backend
        self.workers = workers
        self.address = address
        self.out_dir = out_dir
        self.state_path = None if out_dir is None else out_dir / STATE_FILE
        self.checkpoints: list[list[dict]] = []
        self.episodes: list[list[dict]] = []
        self.seconds = 0.0
        self.asked = dc.asdict(cfg)
        self.stop_kw = (
            {} if cfg.early_stop is None else {"early_stop": float(cfg.early_stop)}
        )
        self.replays: _Replays | None = None
        self.bar: Any = None
        self.t_start = 0.0

    def load_state(self, resume: bool) -> None:
        """Continues the state file when there is one (its config must match)."""
        state_path = self.state_path
        if state_path is not None and state_path.exists():
            if not resume:
                raise FileExistsError(
                    f"{state_path}: a policy search is there; resume it or pick "
                    "another OUT"
                )
            state = json.loads(state_path.read_text())
            if state.get("version") != STATE_VERSION:
                raise ValueError(f"{state_path}: state version {state.get('version')}")
            # Fields added since the file was written take their defaults.
            saved = {**dc.asdict(RlConfig()), **state["config"]}
            if saved != self.asked:
                raise ValueError(
                    f"{state_path}: saved with config {state['config']}, asked for "
                    f"{self.asked}; use another OUT"
                )
            self.search.load_state_dict(from_json(state["search"]))
            self.checkpoints, self.episodes = state["checkpoints"], state["episodes"]
            self.seconds = float(state.get("seconds", 0.0))
        done = {
            Path(r["replay"]).stem
            for rs in self.checkpoints + self.episodes
            for r in rs
            if "replay" in r
        }
        self.replays = _Replays(self.out_dir, self.cfg.html, done)
        self.t_start = time.perf_counter()

    def record(
        self, res: RolloutResult, name: str, seed: list[int], save: bool
    ) -> dict:
        """An execution's record (with its replay saved when ``save``)."""
        rec = res.record()
        rec["name"] = name
        rec["seed"] = [int(x) for x in seed]
        if save:
            rec.update(self.replays.save(name, res.trajectory))
            t, a = res.lid_trace
            rec["lid_angle"] = {
                "t": np.round(t, 4).tolist(),
                "angle": np.round(a, 4).tolist(),
            }
        if self.record_frames and res.frames is not None:
            rec["frames"] = {k: np.asarray(v).tolist() for k, v in res.frames.items()}
        return rec

    def _run_serial(
        self, batch: list[Execution]
    ) -> list[tuple[RolloutResult | None, str | None]]:
        """The executions here, one after the other: ``(result, error)`` s."""
        outcomes: list[tuple[RolloutResult | None, str | None]] = []
        if self.diagram is None:
            self.diagram = self.spec.Build()
        for theta, seed, name, _ in batch:
            try:
                res = self.diagram.Rollout(
                    theta,
                    np.random.default_rng(seed),
                    record_frames=self.record_frames,
                    metadata={"execution": name},
                    **self.stop_kw,
                )
                outcomes.append((res, None))
            except Exception as e:  # noqa: BLE001 - recorded, the search goes on
                outcomes.append((None, f"{type(e).__name__}: {e}"))
            self.bar.update(1)
            if outcomes[-1][0] is not None:
                self.bar.set_postfix(ret=f"{outcomes[-1][0].ret:.2f}")
        return outcomes

    def _run_jobs(
        self, batch: list[Execution]
    ) -> list[tuple[RolloutResult | None, str | None]]:
        """The executions as jobs of the backend: ``(result, error)`` s."""
        job_spec = self.rollouts.spec if self.spec is None else self.spec
        jobs = [
            Job(
                key=name,
                fn=RolloutJob,
                kwargs={
                    "spec": job_spec,
                    "theta": np.asarray(theta, dtype=np.float64),
                    "rng_seed": list(seed),
                    "record_frames": self.record_frames,
                    "metadata": {"execution": name},
                    "keep_trajectory": bool(save),
                    **self.stop_kw,
                },
            )
            for theta, seed, name, save in batch
        ]
        results = run_jobs(
            jobs, backend=self.backend, workers=self.workers, address=self.address
        )
        outcomes = [(r.value, None) if r.ok else (None, str(r.error)) for r in results]
        self.bar.update(len(batch))
        return outcomes

    def run_batch(self, batch: list[Execution]) -> list[dict]:
        """Executes ``(theta, seed, name, save)`` s; records in the same order."""
        if self.backend == "serial":
            outcomes = self._run_serial(batch)
        else:
            outcomes = self._run_jobs(batch)
        ok = [res.ret for res, _ in outcomes if res is not None]
        worst = float(min(ok)) if ok else FAILED_RETURN
        recs = []
        for (res, err), (_, seed, name, save) in zip(outcomes, batch, strict=True):
            if res is None:
                warnings.warn(
                    f"{name} (seed {list(seed)}) failed: {err}; recorded with "
                    f"return {worst}",
                    RuntimeWarning,
                    stacklevel=3,
                )
                recs.append(_failed_record(name, seed, str(err), worst))
            else:
                recs.append(self.record(res, name, seed, save))
        return recs

    def greedy(self, checkpoint: int) -> list[dict]:
        """The greedy executions of a checkpoint (the search's mean)."""
        cfg = self.cfg
        return self.run_batch(
            [
                (
                    self.search.mean_,
                    [cfg.seed, 0, j],
                    f"greedy_ep{checkpoint:02d}_{j}",
                    True,
                )
                for j in range(cfg.n_greedy)
            ]
        )

    def episode(self) -> None:
        """The next episode's rollouts, the search's update from their returns,
        then the greedy checkpoint after it."""
        cfg, search = self.cfg, self.search
        e = len(self.episodes)
        if search.n_updates_ != e:
            raise RuntimeError(f"search has {search.n_updates_} updates at episode {e}")
        thetas = search.ask()
        recs = self.run_batch(
            [
                (
                    theta,
                    [cfg.seed, 1 + e, k],
                    f"rollout_ep{e + 1:02d}_{k}",
                    cfg.save_rollouts,
                )
                for k, theta in enumerate(thetas)
            ]
        )
        search.tell(thetas, np.array([r["return"] for r in recs]))
        self.episodes.append(recs)
        self.checkpoints.append(self.greedy(e + 1))

    def save_state(self) -> None:
        """Writes the state file (atomically), when there is an ``out``."""
        if self.state_path is None:
            return
        state = {
            "version": STATE_VERSION,
            "config": self.asked,
            "search": to_json(self.search.state_dict()),
            "checkpoints": self.checkpoints,
            "episodes": self.episodes,
            "seconds": self.seconds + time.perf_counter() - self.t_start,
            "report": _report(self.cfg, self.search, self.checkpoints, self.episodes),
        }
        atomic_write_text(self.state_path, json.dumps(state))

    def run(self, progress: bool) -> dict:
        """The schedule from where the state is; returns the report."""
        cfg = self.cfg
        total = cfg.n_greedy * (cfg.n_episodes + 1) + cfg.n_rollouts * cfg.n_episodes
        session: Any = contextlib.nullcontext()
        if self.backend != "serial":
            # One pool / Ray instance for the whole search: workers keep their diagram.
            session = backend_session(self.backend, self.workers, self.address)
        with session:
            self.bar = tqdm(total=total, desc="rl", disable=not progress)
            self.bar.update(
                len(self.episodes) * (cfg.n_rollouts + cfg.n_greedy)
                + cfg.n_greedy * bool(self.checkpoints)
            )
            if not self.checkpoints:
                self.checkpoints.append(self.greedy(0))
                self.save_state()
            while len(self.episodes) < cfg.n_episodes:
                self.episode()
                self.save_state()
            self.bar.close()
        report = _report(cfg, self.search, self.checkpoints, self.episodes)
        report["seconds"] = self.seconds + time.perf_counter() - self.t_start
        return report


def RunPolicySearch(
    rollouts: RolloutDiagram | RolloutSpec,
    config: RlConfig | None = None,
    out: str | Path | None = None,
    *,
    search: PI2ESCov | None = None,
    progress: bool = True,
    resume: bool = True,
    record_frames: bool = False,
    backend: str = "serial",
    workers: int = 1,
    address: str | None = None,
) -> dict:
    """PI2-ES-Cov with greedy checkpoints (module docstring); returns the report.

    The report (also the last ``rl_state.json``'s ``report``) has
    ``greedy_success`` (success ratio of the greedy executions per checkpoint,
    the initial one first), ``greedy_return``, ``rollout_success`` and
    ``rollout_return`` per episode, ``monitoring_accuracy_during_rl`` (the
    monitor's verdict against the ground truth over every execution),
    ``greedy_monitoring_accuracy``, ``replays`` / ``html`` (saved files), the
    per-execution ``checkpoints`` and ``episodes`` records, ``search_history``
    and timings. ``search`` defaults to the action model's
    :meth:`~lfd_drake.rl.actions.ActionModel.MakeSearch`. With ``out`` and
    ``resume``, a state file there is continued (its config must match).

    **Parallel rollouts.** ``backend`` ``"serial"`` (default) runs every
    execution here, one after the other; ``"local"`` / ``"ray"``
    (:func:`lfd_drake.execution.run_jobs`, ``workers`` processes, Ray at
    ``address``) dispatch each episode's rollouts (and the greedy executions)
    as jobs: the workers rebuild the diagram from
    :attr:`~lfd_drake.rl.rollout.RolloutDiagram.spec` once each. Every
    execution's object pose comes from its own seed (module docstring), so the
    results do not depend on the backend or worker count.
    Live Meshcat shows only serial executions.

    **Failures.** An execution that raises (in any backend; a crashed worker
    too) is recorded with ``failed: True``, its ``error`` and ``seed``, no
    success and no monitor verdict (left out of the accuracies); its return is
    the lowest return of the other executions of its batch (the episode's
    rollouts), :data:`FAILED_RETURN` when none succeeded, and the search goes
    on with it.
    """
    cfg = RlConfig() if config is None else config
    if backend not in ("serial", "local", "ray"):
        raise ValueError(f"backend must be serial, local or ray, got {backend!r}")
    if search is None:
        search = rollouts.action_model.MakeSearch(
            cfg.search_config(), cfg.seed, cfg.exploration_scale
        )
    run = _SearchRun(
        rollouts,
        cfg,
        None if out is None else Path(out),
        search,
        record_frames=record_frames,
        backend=backend,
        workers=workers,
        address=address,
    )
    run.load_state(resume)
    return run.run(progress)


def return_auc(checkpoints: list, episodes: list) -> float | None:
    """Does the learned return rank a run's executions by their outcome? The ROC
    AUC (:func:`~lfd_drake.learning.reward.ranking_auc`) of the returns of every
    execution that did not fail (``rl_state.json``'s ``checkpoints`` and
    ``episodes``) against their success."""
    ok = [r for rs in checkpoints + episodes for r in rs if not r.get("failed")]
    return ranking_auc(
        [bool(r["success"]) for r in ok], [float(r["return"]) for r in ok]
    )


def _report(cfg: RlConfig, search: PI2ESCov, checkpoints: list, episodes: list) -> dict:
    every = [r for rs in checkpoints + episodes for r in rs]
    greedy = [r for rs in checkpoints for r in rs]
    files = [r for r in every if "replay" in r]

    def means(groups: list, key: str) -> list[float | None]:
        # Failed executions have no final opening: left out of its mean.
        vals = [[r[key] for r in rs if r.get(key) is not None] for rs in groups]
        return [float(np.mean(v)) if v else None for v in vals]

    failed = [
        {k: r[k] for k in ("name", "seed", "error", "return")}
        for r in every
        if r.get("failed")
    ]
    return {
        "failed": failed,
        "greedy_success": means(checkpoints, "success"),
        "greedy_return": means(checkpoints, "return"),
        "greedy_final_opening": means(checkpoints, "final_opening"),
        "greedy_monitor_success": means(checkpoints, "monitor_success"),
        "rollout_success": means(episodes, "success"),
        "rollout_return": means(episodes, "return"),
        "monitoring_accuracy_during_rl": _accuracy(every),
        "return_auc": return_auc(checkpoints, episodes),
        "greedy_monitoring_accuracy": _accuracy(greedy),
        "n_executions": len(every),
        "replays": [r["replay"] for r in files],
        "html": [r["html"] for r in files if "html" in r],
        "checkpoints": checkpoints,
        "episodes": episodes,
        "search_history": search.history_,
        "config": dc.asdict(cfg),
    }
