"""Action models from demonstrations: what a policy search starts from.

An :class:`ActionDemo` is the action part of one demonstration, the end-effector
pose ``X_OE`` in the perceived object frame ``O``: from a dataset
(:func:`ActionDemosFromDataset`) or recorded here with perception in the loop
(:func:`RecordActionDemos`), kept as JSON (:func:`SaveActionDemos`,
:func:`LoadActionDemos`). :func:`FitActionModel` fits a DMP (continuous mode) or a
keyframe HMM (keyframe mode) to them; the :class:`ActionModel` gives the policy
search its initial parameters and exploration (:meth:`ActionModel.MakeSearch`).

The front-door scenarios fit them to demonstrations of a deliberately imperfect
teacher (:func:`ImperfectTeacherStyle`: a real teacher style whose sweep stops just
short of tipping the lid over), recorded by :func:`RecordActionDemos`.
"""

from __future__ import annotations

import dataclasses as dc
import json
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from lfd_drake.demos.episode import EpisodeRunner
from lfd_drake.demos.outcome import OutcomeOf
from lfd_drake.demos.recorder import KEYFRAME_SAMPLE_DELAY
from lfd_drake.demos.styles import TEACHER_STYLES, TeacherStyle
from lfd_drake.demos.teachers import Teacher
from lfd_drake.fileio import atomic_write_text
from lfd_drake.learning.dmp import PoseDmp, default_n_bases
from lfd_drake.learning.dmp import demo_params as dmp_demo_params
from lfd_drake.learning.keyframe_model import KeyframeActionModel
from lfd_drake.learning.policy_search import (
    PI2ESCov,
    PI2ESCovConfig,
    covariances_from_samples,
)
from lfd_drake.sim.scenario import Scenario
from lfd_drake.sim.scripted import StartOpening

if TYPE_CHECKING:
    from lfd_drake.data.format import Demonstration
    from lfd_drake.learning.pcae import PcaeFeatures

__all__ = [
    "IMPERFECT_SWEEP_TO",
    "IMPERFECT_SWEEP_TO_KEYFRAME",
    "ActionDemo",
    "ActionDemosFromDataset",
    "ActionModel",
    "FitActionModel",
    "ImperfectTeacherStyle",
    "LoadActionDemos",
    "RecordActionDemos",
    "SaveActionDemos",
    "start_opening",
]

#: Where the imperfect teacher's sweep ends [rad of lid angle], per skill: open
#: stops short of vertical (about 1.53 rad; the lid falls back), close does not
#: push the open lid back past vertical (it falls open again). The scripted
#: reference sweeps to 1.8 (open) and 1.2 (close). Keyframe close
#: (:data:`IMPERFECT_SWEEP_TO_KEYFRAME`) stops further out.
IMPERFECT_SWEEP_TO: dict[str, tuple[float, float]] = {
    "open": (1.42, 1.50),
    "close": (1.56, 1.64),
}
#: The keyframe teacher's ranges. Its careful sweep ends at rest, but the lid
#: keeps moving: with close at 1.56-1.64 rad 5 of 6 box1 demos (and 13 of 15
#: rollouts of their keyframe model) closed the lid, so the initial policy had
#: nothing to learn; at 1.66-1.74 no demo and none of the first 18 exploration
#: rollouts on box1 closed it. 1.61-1.69 was chosen by a criterion on the initial
#: policy alone, fixed before any RL run with it: its greedy execution fails on
#: box1 and box2 while some of its initial exploration (x 8) succeeds (of 20
#: rollouts each: box1 4, box2 5; 1 of 5 box1 demos closed the lid, no box2 demo).
IMPERFECT_SWEEP_TO_KEYFRAME: dict[str, tuple[float, float]] = {
    "open": (1.42, 1.50),
    "close": (1.61, 1.69),
}


def start_opening(object_name: str, skill: str) -> float:
    """The opening an execution of ``skill`` starts from (closed / fully open lid
    or pulled-out drawer: :func:`lfd_drake.sim.scripted.StartOpening`)."""
    return float(StartOpening(object_name, skill))


# --------------------------------------------------------------------------- demos


@dc.dataclass
class ActionDemo:
    """The action part of one demonstration: what an action model is fitted to.

    ``time`` (T,) from the first observed frame, ``actions`` (T, 7) the
    end-effector pose in the perceived object frame ``X_OE`` (xyz + quaternion
    wxyz), observed frames only. ``success`` / ``final_opening`` are the physics'
    label (ground truth, reported only).
    """

    time: np.ndarray
    actions: np.ndarray
    success: bool = False
    final_opening: float = float("nan")
    teacher: str = ""
    #: (T, F) perceptual features of the same frames (when recorded here).
    features: np.ndarray | None = None


def ActionDemosFromDataset(demos: list[Demonstration]) -> list[ActionDemo]:
    """:class:`ActionDemo` s of :class:`lfd_drake.data.format.Demonstration` s."""
    out = []
    for d in demos:
        mask = np.asarray(d.valid_mask, dtype=bool)
        t = np.asarray(d.time, dtype=np.float64)[mask]
        out.append(
            ActionDemo(
                time=t - t[0],
                actions=np.asarray(d.actions_valid(), dtype=np.float64),
                success=bool(d.success),
                final_opening=float(d.final_opening),
                teacher=str(d.teacher),
            )
        )
    return out


def ImperfectTeacherStyle(
    skill: str,
    base: str = "quick",
    mode: str = "continuous",
    sweep_to: tuple[float, float] | None = None,
) -> TeacherStyle:
    """A teacher style whose sweep ends just short of success (see
    :data:`IMPERFECT_SWEEP_TO`, :data:`IMPERFECT_SWEEP_TO_KEYFRAME` for ``mode``
    ``"keyframe"``; ``sweep_to`` another range [rad]): ``base``'s habits
    otherwise."""
    s = TEACHER_STYLES[base]
    table = IMPERFECT_SWEEP_TO_KEYFRAME if mode == "keyframe" else IMPERFECT_SWEEP_TO
    lo_hi = (
        table[skill] if sweep_to is None else (float(sweep_to[0]), float(sweep_to[1]))
    )
    field = "sweep_to_open" if skill == "open" else "sweep_to_close"
    return dc.replace(
        s,
        name=f"{base}_short",
        description=f"{s.description}; stops the {skill} sweep at {lo_hi} rad",
        # A steady hand at the lip (the scripted contact), so the sweep's end is
        # what goes wrong, not the contact.
        pitch_deg=(23.0, 27.0),
        press=(0.005, 0.007),
        lateral=(-0.005, 0.005),
        along_open=(0.98, 1.0),
        along_close=(0.7, 0.8),
        **{field: lo_hi},
    )


def RecordActionDemos(
    scenario: Scenario,
    object_name: str,
    skill: str,
    mode: str,
    n: int,
    seed: int,
    *,
    style: TeacherStyle | None = None,
    pcae: PcaeFeatures | None = None,
    rate: float = 10.0,
    progress: bool = True,
) -> list[ActionDemo]:
    """Records ``n`` demonstrations of ``style`` (default the imperfect teacher)
    with perception in the loop, as :mod:`lfd_drake.demos.recorder` does, but keeps
    every one whatever its outcome (an imperfect teacher's demos may fail).

    Keyframe mode samples at the keyframes, continuous mode at ``rate`` Hz; only
    the actions (``X_OE`` in the perceived object frame) are kept.
    """
    style = ImperfectTeacherStyle(skill, mode=mode) if style is None else style
    runner = EpisodeRunner(
        scenario,
        include_cameras=True,
        perception_object=object_name,
        pcae=pcae,
        camera_holds=False,
        record_period=None,
    )
    teacher = Teacher(style, int(seed), mode=mode)
    out = []
    for i in tqdm(range(int(n)), desc=f"record {style.name}", disable=not progress):
        plan = teacher.Plan(object_name, skill, i)
        world = teacher.Rng(object_name, skill, i, 0, "world")
        X_WO = runner.Reset(world, {object_name: start_opening(object_name, skill)})
        if mode == "keyframe":
            times = list(np.asarray(plan.keyframe_times) + KEYFRAME_SAMPLE_DELAY)
        else:
            times = list(plan.continuous_times(rate))
        result = runner.Run(
            list(plan.path_times),
            plan.path_W(X_WO[object_name]),
            X_WO=X_WO,
            sample_times=times,
        )
        f = result.frames
        valid = ~np.asarray(f["no_observation"], dtype=bool)
        if valid.sum() < 2:
            warnings.warn(
                f"imperfect demo {i}: fewer than 2 observed frames, skipped",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        t = np.asarray(f["time"], dtype=np.float64)[valid]
        outcome = OutcomeOf(result, object_name, skill)
        out.append(
            ActionDemo(
                time=t - t[0],
                actions=np.asarray(f["action"], dtype=np.float64)[valid],
                success=bool(outcome.success),
                final_opening=float(outcome.final_opening),
                teacher=style.name,
                features=np.asarray(f["features"], dtype=np.float32)[valid],
            )
        )
    return out


def SaveActionDemos(
    path: str | Path, demos: list[ActionDemo], *, overwrite: bool = False
) -> Path:
    """Writes the demos as one JSON file (atomically; not a ``.npz``, so that
    ``lfd-drake replay --list`` does not take it for a trajectory)."""
    rows = [
        {
            "time": d.time.tolist(),
            "actions": d.actions.tolist(),
            "success": bool(d.success),
            "final_opening": float(d.final_opening),
            "teacher": d.teacher,
        }
        for d in demos
    ]
    atomic_write_text(Path(path), json.dumps(rows), overwrite=overwrite)
    return Path(path)


def LoadActionDemos(path: str | Path) -> list[ActionDemo]:
    """Reads a file written by :func:`SaveActionDemos`."""
    rows = json.loads(Path(path).read_text())
    return [
        ActionDemo(
            time=np.asarray(r["time"], dtype=np.float64),
            actions=np.asarray(r["actions"], dtype=np.float64),
            success=bool(r["success"]),
            final_opening=float(r["final_opening"]),
            teacher=str(r["teacher"]),
        )
        for r in rows
    ]


# --------------------------------------------------------------------------- models


def _mean_pose(poses: np.ndarray) -> np.ndarray:
    """Mean of (N, 7) poses: mean position, sign-aligned normalised mean quaternion."""
    P = np.asarray(poses, dtype=np.float64)
    q = P[:, 3:] / np.linalg.norm(P[:, 3:], axis=1, keepdims=True)
    q = np.where((q @ q[0])[:, None] < 0, -q, q)
    m = q.mean(axis=0)
    return np.r_[P[:, :3].mean(axis=0), m / np.linalg.norm(m)]


@dc.dataclass
class ActionModel:
    """A fitted action model and what a policy search needs from it.

    ``mode`` ``"continuous"``: ``model`` a :class:`~lfd_drake.learning.dmp.PoseDmp`
    with the demos' mean weights, ``start_pose_O`` / ``goal_pose_O`` the demos'
    mean start and goal, ``duration`` their mean length; ``demo_params`` the
    weights fitted to each demo (their covariance initialises the exploration).
    ``"keyframe"``: ``model`` a
    :class:`~lfd_drake.learning.keyframe_model.KeyframeActionModel` whose emission
    means are the parameters and whose emission variances the exploration.
    """

    mode: str
    model: PoseDmp | KeyframeActionModel
    duration: float
    start_pose_O: np.ndarray | None = None
    goal_pose_O: np.ndarray | None = None
    demo_params: np.ndarray | None = None

    def initial_params(self) -> np.ndarray:
        """The parameters the search starts from (n_bases or n_states, n_dims)."""
        return np.asarray(self.model.get_params(), dtype=np.float64).copy()

    def exploration_covariances(self, scale: float = 1.0) -> np.ndarray:
        """Initial exploration covariances (n_bases, n_dims, n_dims)."""
        if self.mode == "keyframe":
            return scale * np.asarray(self.model.exploration_covariances())
        return covariances_from_samples(self.demo_params, scale=scale)

    def MakeSearch(
        self, config: PI2ESCovConfig | None = None, seed: int = 0, scale: float = 1.0
    ) -> PI2ESCov:
        """A :class:`PI2ESCov` from the initial parameters and covariances."""
        return PI2ESCov(
            self.initial_params(), self.exploration_covariances(scale), config, seed
        )


def FitActionModel(
    demos: list[ActionDemo],
    mode: str,
    skill: str,
    *,
    n_bases: int | None = None,
    n_states: int | None = None,
    seed: int = 0,
) -> ActionModel:
    """Fits a DMP (continuous; ``n_bases`` default 20 open / 10 close, the thesis)
    or a keyframe HMM (keyframe) to the demos' actions ``X_OE``."""
    if not demos:
        raise ValueError("no demonstrations to fit an action model to")
    if mode == "continuous":
        n_bases = default_n_bases(skill) if n_bases is None else int(n_bases)
        pairs = [(d.time, d.actions) for d in demos]
        params = dmp_demo_params(pairs, n_bases)
        dmp = PoseDmp(n_bases).fit(*pairs[0])
        dmp.set_params(params.mean(axis=0))
        return ActionModel(
            mode=mode,
            model=dmp,
            duration=float(np.mean([d.time[-1] for d in demos])),
            start_pose_O=_mean_pose(np.array([d.actions[0] for d in demos])),
            goal_pose_O=_mean_pose(np.array([d.actions[-1] for d in demos])),
            demo_params=params,
        )
    if mode == "keyframe":
        model = KeyframeActionModel(n_states=n_states, seed=seed).fit(
            [d.actions for d in demos], [d.time for d in demos]
        )
        traj = model.generate("most_likely")
        return ActionModel(mode=mode, model=model, duration=float(traj.t[-1]))
    raise ValueError(f"mode must be 'continuous' or 'keyframe', got {mode!r}")
