"""Teaching the Panda from a browser: ``lfd-drake teach``.

``lfd-drake teach --scenario diagrams/box1.scenario.yaml --skill open --mode keyframe
--out DIR --teacher NAME [--goal-model DIR] [--rate HZ] [--seed S]`` starts the
station in real time with Meshcat and prints the page's URL. The person moves the
end effector E with pose sliders (world x, y, z [m], roll, pitch, yaw [deg]) or their
keys, opens and closes the gripper (slider), and presses buttons (or their keys, see
:data:`BUTTON_KEYS` and :data:`SLIDER_KEYS`):

* ``Keyframe`` (keyframe mode): perception is sampled
  :data:`~lfd_drake.demos.recorder.KEYFRAME_SAMPLE_DELAY` after the press, as the
  recorder samples a simulated teacher's keyframes;
* ``Start`` / ``Stop`` (continuous mode): perception is sampled at ``--rate`` Hz;
* ``Save``: the station holds the last pose for
  :data:`SETTLE_SECONDS` (as the simulated teachers settle), the demonstration is
  labelled by physics (:func:`~lfd_drake.demos.outcome.OutcomeOf`) and appended to
  ``DIR/{object}_{skill}_{mode}.h5`` (:class:`~lfd_drake.data.store.DemoSet`), then a
  new episode starts;
* ``Discard``: drops what was recorded and starts a new episode;
* ``Reset``: a new episode, the object drawn anew from the scenario's distribution;
* ``Quit``: ends the session.

A human demonstration is a :class:`~lfd_drake.data.format.Demonstration` like any
other: ``teacher = "human"`` (:data:`HUMAN_TEACHER`), the person's name in
``params["teacher_name"]``; its ``label`` comes from physics (``positive`` when the
skill succeeded, else ``near_miss`` with ``near_miss_kind = "human"``), so
``label_agrees`` is true; demo indices start at :data:`HUMAN_INDEX_BASE`, clear of
the simulated teachers' ``2 i`` / ``2 i + 1``. Learning code loads it like any demo.

With ``--goal-model DIR`` (:mod:`lfd_drake.learning.goal_store`) every perceived
frame goes through the representation and the goal HMM's forward filter: the page
shows the belief's most likely state, the log-likelihood per frame against the
threshold and the verdict (:meth:`~lfd_drake.learning.goal_model.GoalHMM.monitor`
of the frames so far).

The simulation runs at real-time rate 1: the session paces it itself, sleeping in
Python between the simulator's steps (as ``Simulator.set_target_realtime_rate(1)``
would, but that sleeps inside ``AdvanceTo`` holding Python's GIL, which starves
other Python threads such as a browser driver); the simulator's own target rate is
0. When the machine cannot keep up (the rate over the last second below
:data:`SLOW_RATE`) the page says so; a lag of more than :data:`MAX_LAG` seconds is
not caught up (the clock restarts from now).

:class:`TeachSession` is the loop: :meth:`TeachSession.Step` advances the
simulation by one poll period and handles what the page sent, so that a test (or a
script) can drive it; :meth:`TeachSession.Run` steps until ``Quit``, a number of
saves or a wall-clock limit.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import Context

from lfd_drake.data.format import RECORDING_LOCK, Demonstration
from lfd_drake.data.spec import default_scenario
from lfd_drake.data.store import DemoSet
from lfd_drake.data.summary import HUMAN_TEACHER
from lfd_drake.demos.episode import EpisodeResult, EpisodeRunner
from lfd_drake.demos.outcome import Outcome, OutcomeOf
from lfd_drake.demos.recorder import KEYFRAME_SAMPLE_DELAY
from lfd_drake.fileio import exclusive_lock
from lfd_drake.learning.goal_store import LoadGoalModel
from lfd_drake.perception.systems import LoadPcae, PcaeIdentity, PcaeMismatch
from lfd_drake.sim.scenario import DumpScenario, LoadScenario
from lfd_drake.sim.scripted import StartOpening
from lfd_drake.sim.station import ResetRobot
from lfd_drake.sim.systems import MakePosePath

__all__ = [
    "BUTTON_KEYS",
    "HUMAN_INDEX_BASE",
    "HUMAN_KIND",
    "HUMAN_TEACHER",
    "SLIDER_KEYS",
    "LiveMonitor",
    "TeachSession",
    "TeachSettings",
    "teach_main",
]

#: ``near_miss_kind`` of a human demonstration that physics labels a near miss.
HUMAN_KIND = "human"
#: Demo index of the first human demonstration of a set (then +1 each).
HUMAN_INDEX_BASE = 50000
#: Simulated seconds between two polls of the page.
POLL_PERIOD = 0.05
#: Meshcat's publish period [s] (a browser renders the scene at this rate).
PUBLISH_PERIOD = 0.05
#: The status lines in the page change at most this often [s].
PAGE_PERIOD = 0.25
#: Seconds the station holds the last pose after Save before it is labelled.
SETTLE_SECONDS = 1.5
#: Below this real-time rate (over the last second) the page warns.
SLOW_RATE = 0.8
#: A lag behind real time beyond this [s] is dropped, not caught up.
MAX_LAG = 0.5
#: Speed limits of E toward the slider pose [m/s], [rad/s].
LINEAR_SPEED = 0.25
ANGULAR_SPEED = 1.0
#: The buttons and their keys (JavaScript key codes).
#: Meshcat's page takes keys wherever the focus is, also in a slider's number
#: box: so no key that typing a number needs (digits, ".", "-", Enter, Backspace).
BUTTON_KEYS = {
    "Keyframe": "Space",
    "Start": "KeyB",
    "Stop": "KeyE",
    "Save": "KeyV",
    "Discard": "KeyC",
    "Reset": "KeyX",
    "Quit": "KeyQ",
}
#: Slider name -> (decrement key, increment key, half range, step).
SLIDER_KEYS = {
    "x [m]": ("KeyS", "KeyW", 0.45, 0.005),
    "y [m]": ("KeyD", "KeyA", 0.45, 0.005),
    "z [m]": ("KeyF", "KeyR", 0.45, 0.005),
    "roll [deg]": ("KeyU", "KeyO", 180.0, 1.0),
    "pitch [deg]": ("KeyK", "KeyI", 180.0, 1.0),
    "yaw [deg]": ("KeyJ", "KeyL", 180.0, 1.0),
}
GRIPPER_SLIDER = "gripper [m]"
GRIPPER_KEYS = ("KeyN", "KeyM")
MAX_GRIPPER_WIDTH = 0.08


@dc.dataclass(frozen=True)
class TeachSettings:
    """What ``lfd-drake teach`` is given (see the module docstring)."""

    scenario_file: str
    skill: str
    mode: str
    out: str
    teacher: str
    object_name: str | None = None
    rate: float = 10.0
    seed: int = 0
    goal_model: str | None = None
    pcae: str | None = None
    max_seconds: float | None = None
    max_saves: int | None = None
    #: Meshcat's publish period [s].
    publish_period: float = PUBLISH_PERIOD

    def __post_init__(self) -> None:
        if self.skill not in ("open", "close"):
            raise ValueError(f"--skill must be open or close, got {self.skill!r}")
        if self.mode not in ("keyframe", "continuous"):
            raise ValueError(
                f"--mode must be keyframe or continuous, got {self.mode!r}"
            )
        if not self.teacher.strip():
            raise ValueError("--teacher must name the person")
        if not self.rate > 0:
            raise ValueError(f"--rate must be positive, got {self.rate}")


class LiveMonitor:
    """The goal model judging the frames as they come (Drake-free).

    ``update(features, observed)`` encodes one frame with the representation, steps
    the goal HMM's forward filter (a frame without observation is a prediction step
    only) and returns the state shown in the page: ``state`` (most likely state of
    the belief), ``score`` (log-likelihood per observed frame, or the raw one, as
    the model compares), ``threshold`` and ``verdict``
    (:meth:`~lfd_drake.learning.goal_model.GoalHMM.monitor` of the frames so far).
    """

    def __init__(self, representation: Any, hmm: Any) -> None:
        self.representation = representation
        self.hmm = hmm
        self.reset()

    @classmethod
    def FromDirectory(
        cls, directory: str | Path, pcae: str | None = None
    ) -> LiveMonitor:
        """The monitor of a goal-model directory (:func:`LoadGoalModel`); raises a
        ``ValueError`` naming it when it was trained on features of other PCAE
        weights than ``pcae`` (a file or variant; None: the default)."""
        representation, hmm, index = LoadGoalModel(directory)
        made = index.get("pcae")
        differ = PcaeMismatch(made, pcae) if isinstance(made, dict) else None
        if differ:
            raise ValueError(
                f"{directory}: the goal model was trained on features of the PCAE "
                f"{differ[0]!r}, this session perceives with {differ[1]!r}; set "
                "LFD_DRAKE_PCAE or --pcae"
            )
        return cls(representation, hmm)

    def reset(self) -> None:
        self.filter = self.hmm.forward_filter()
        self.latents: list[np.ndarray] = []
        self.last: dict[str, Any] = {}

    def update(self, features: np.ndarray, observed: bool) -> dict[str, Any]:
        x = np.asarray(features, dtype=np.float64).reshape(1, -1)
        if observed and np.all(np.isfinite(x)):
            z = np.asarray(self.representation.transform(x))[0]
            self.latents.append(z)
            belief, ll = self.filter.update(z)
        else:
            belief, ll = self.filter.skip()
        hmm = self.hmm
        score = self.filter.normalized_log_likelihood if hmm.normalize_by_length else ll
        out: dict[str, Any] = {
            "state": int(np.argmax(belief)),
            "belief": float(np.max(belief)),
            "score": float(score),
            "threshold": float(hmm.threshold_),
            "frames": len(self.latents),
            "verdict": "no frames yet",
            "success": None,
        }
        if self.latents:
            result = hmm.monitor(np.asarray(self.latents))
            out["success"] = bool(result.success)
            out["verdict"] = "success" if result.success else result.reason
        self.last = out
        return out


class _Page:
    """The controls in the Meshcat page: sliders, buttons and status lines.

    Meshcat has no text element, so each status line is a button whose label is
    the text (replaced when it changes; clicking it does nothing)."""

    def __init__(self, meshcat: Meshcat, mode: str, X_WE: RigidTransform) -> None:
        self.meshcat = meshcat
        self.buttons = [
            b
            for b in BUTTON_KEYS
            if not (mode == "keyframe" and b in ("Start", "Stop"))
            and not (mode == "continuous" and b == "Keyframe")
        ]
        self.center = self._pose_values(X_WE)
        for (name, (dec, inc, half, step)), v in zip(
            SLIDER_KEYS.items(), self.center, strict=True
        ):
            meshcat.AddSlider(name, v - half, v + half, step, v, dec, inc)
        meshcat.AddSlider(
            GRIPPER_SLIDER, 0.0, MAX_GRIPPER_WIDTH, 0.002, 0.0, *GRIPPER_KEYS
        )
        for b in self.buttons:
            meshcat.AddButton(b, BUTTON_KEYS[b])
        self.clicks = {b: 0 for b in self.buttons}
        self.lines: dict[str, str] = {}
        self._shown: list[str] = []
        self._flushed = 0.0

    @staticmethod
    def _pose_values(X_WE: RigidTransform) -> list[float]:
        rpy = np.degrees(RollPitchYaw(X_WE.rotation()).vector())
        return [*X_WE.translation(), *rpy]

    def set_pose(self, X_WE: RigidTransform, gripper: float) -> None:
        for name, v in zip(SLIDER_KEYS, self._pose_values(X_WE), strict=True):
            self.meshcat.SetSliderValue(name, float(v))
        self.meshcat.SetSliderValue(GRIPPER_SLIDER, float(gripper))

    def pose(self) -> RigidTransform:
        v = [self.meshcat.GetSliderValue(n) for n in SLIDER_KEYS]
        return RigidTransform(RollPitchYaw(np.radians(v[3:])), v[:3])

    def gripper(self) -> float:
        return float(self.meshcat.GetSliderValue(GRIPPER_SLIDER))

    def pressed(self) -> list[str]:
        """The buttons clicked since the last call, in the order of the panel."""
        out = []
        for b in self.buttons:
            n = self.meshcat.GetButtonClicks(b)
            out += [b] * (n - self.clicks[b])
            self.clicks[b] = n
        return out

    def show(self, key: str, text: str | None) -> None:
        """Sets status line ``key`` to ``text`` (None removes it); the lines are
        shown in the order of their keys, by :meth:`flush`."""
        if text is None:
            self.lines.pop(key, None)
        else:
            self.lines[key] = text

    def flush(self, force: bool = False) -> None:
        """Shows the status lines (in the order of their keys) when they changed,
        at most every :data:`PAGE_PERIOD` seconds unless ``force``."""
        wanted = [self.lines[k] for k in sorted(self.lines)]
        now = time.perf_counter()
        if wanted == self._shown or (not force and now - self._flushed < PAGE_PERIOD):
            return
        for label in self._shown:
            self.meshcat.DeleteButton(label)
        for label in wanted:
            self.meshcat.AddButton(label)
        self._shown = wanted
        self._flushed = now


class TeachSession:
    """One teaching session: the station, the page and the demonstration so far.

    Build it, then call :meth:`Step` repeatedly (or :meth:`Run`). ``meshcat``
    defaults to a new Meshcat server (``port``: its port, default the first free one
    from 7000). ``realtime_rate`` is the simulator's target (1: real time; 0: as
    fast as possible, for checks without a person).
    """

    def __init__(
        self,
        settings: TeachSettings,
        *,
        meshcat: Meshcat | None = None,
        port: int | None = None,
        realtime_rate: float = 1.0,
    ) -> None:
        self.settings = s = settings
        self.scenario = LoadScenario(
            filename=s.scenario_file,
            data=f"{{cameras: {{camera: {{rgb: false}}}}, visualization: "
            f"{{publish_period: {s.publish_period}}}}}",
        )
        names = [o.name for o in self.scenario.objects]
        self.object_name = s.object_name or (names[0] if names else "")
        if self.object_name not in names:
            raise ValueError(
                f"object {self.object_name!r} is not in {s.scenario_file} "
                f"(objects: {', '.join(names) or 'none'})"
            )
        if meshcat is None:
            params = MeshcatParams()
            if port is not None:
                params.port = int(port)
            meshcat = Meshcat(params)
        self.meshcat = meshcat
        self.runner = EpisodeRunner(
            self.scenario,
            meshcat=meshcat,
            include_cameras=True,
            perception_object=self.object_name,
            pcae=LoadPcae(s.pcae),
            camera_holds=False,
            record_period=None,
        )
        self.monitor = (
            LiveMonitor.FromDirectory(s.goal_model, s.pcae) if s.goal_model else None
        )
        self.simulator = self.runner.simulator
        self.simulator.set_target_realtime_rate(0.0)  # paced by _pace, see above
        self.realtime_rate = float(realtime_rate)
        self.saved: list[dict[str, Any]] = []
        self.quit = False
        self.episode = 0
        self.page: _Page | None = None
        self.Reset()

    # ------------------------------------------------------------------ episodes

    @property
    def context(self) -> Context:
        return self.simulator.get_mutable_context()

    def _station_context(self) -> Context:
        return self.runner.station.GetMyMutableContextFromRoot(self.context)

    def Reset(self) -> None:
        """A new episode: object drawn from the scenario (seeded by the session's
        seed and the episode number), the robot at home, nothing recorded."""
        s = self.settings
        rng = np.random.default_rng([int(s.seed), self.episode])
        self.episode_seed = int(s.seed) * 100000 + self.episode
        self.episode += 1
        start = StartOpening(self.object_name, s.skill)
        self.X_WO = self.runner.Reset(rng, {self.object_name: start})
        X_home = ResetRobot(self.runner.station, self._station_context(), self.scenario)
        self.gripper = float(self.scenario.robot.initial_gripper_width)
        self.target = X_home
        self._hold(X_home)
        self.simulator.Initialize()
        self._start_position = self._object_position()
        self.openings: list[float] = [self._opening()]
        self.opening_times: list[float] = [0.0]
        self.frames: list[dict[str, Any]] = []
        self.keyframe_times: list[float] = []
        self.recording = False
        self._next_sample = 0.0
        self._rate_mark = (0.0, time.perf_counter())
        self._clock = (0.0, time.perf_counter())
        if self.monitor is not None:
            self.monitor.reset()
        if self.page is None:
            self.page = _Page(self.meshcat, s.mode, X_home)
        self.page.set_pose(X_home, self.gripper)
        self._show_status()
        if self.monitor is not None:
            self._show_monitor(None)

    def _hold(self, X: RigidTransform) -> None:
        t = self.context.get_time()
        self.runner.source.SetTrajectory(
            self.runner.source.GetMyMutableContextFromRoot(self.context),
            MakePosePath([t, t + 1.0], [X, X]),
        )

    def _desired(self) -> RigidTransform:
        src = self.runner.source
        return src.get_output_port().Eval(src.GetMyContextFromRoot(self.context))

    def _move_to(self, X_target: RigidTransform) -> None:
        """A segment from the current desired pose to ``X_target`` within the speed
        limits (a new one whenever the sliders move)."""
        X_now = self._desired()
        dist = np.linalg.norm(X_target.translation() - X_now.translation())
        angle = X_now.rotation().InvertAndCompose(X_target.rotation())
        theta = float(angle.ToAngleAxis().angle())
        duration = max(POLL_PERIOD, dist / LINEAR_SPEED, theta / ANGULAR_SPEED)
        t = self.context.get_time()
        self.runner.source.SetTrajectory(
            self.runner.source.GetMyMutableContextFromRoot(self.context),
            MakePosePath([t, t + duration], [X_now, X_target]),
        )
        self.target = X_target

    def _opening(self) -> float:
        obj = next(o for o in self.scenario.objects if o.name == self.object_name)
        port = self.runner.station.GetOutputPort(f"{obj.name}.{obj.opening_signal}")
        return float(port.Eval(self._station_context())[0])

    def _object_position(self) -> np.ndarray:
        port = self.runner.station.GetOutputPort(
            f"{self.object_name}.ground_truth_X_WO"
        )
        return np.array(port.Eval(self._station_context()).translation())

    # ------------------------------------------------------------------ sampling

    def _sample(self) -> dict[str, Any]:
        """One frame of what the robot perceives (the recorder's fields), read
        from the runner's exported perception ports."""
        frame = self.runner.Sample(self.context, self._station_context())
        valid = not frame["no_observation"]
        self.frames.append(frame)
        if self.monitor is not None:
            self._show_monitor(self.monitor.update(frame["features"], valid))
        return frame

    def _show_monitor(self, m: dict[str, Any] | None) -> None:
        """The monitor's lines (short: the panel is narrow)."""
        page = self.page
        if m is None or m["success"] is None:
            page.show("2 verdict", "verdict: no frames yet")
            for key in ("3 why", "4 score", "5 state"):
                page.show(key, None)
            return
        page.show("2 verdict", f"verdict: {'SUCCESS' if m['success'] else 'FAILURE'}")
        short = {"log-likelihood below threshold": "below threshold"}
        reasons = [] if m["success"] else m["verdict"].split("; ")
        reasons = [short.get(r, r.replace("final state", "state")) for r in reasons]
        page.show("3 why", ("why: " + "; ".join(reasons)) if reasons else None)
        page.show(
            "4 score",
            f"log-lik/frame {m['score']:.2f} (threshold {m['threshold']:.2f})",
        )
        page.show(
            "5 state",
            f"state {m['state']} (p {m['belief']:.2f}), {m['frames']} frames",
        )

    def _pace(self) -> None:
        """Sleeps until the wall clock has caught up with the simulation."""
        if self.realtime_rate <= 0:
            return
        sim0, wall0 = self._clock
        t = self.context.get_time()
        ahead = wall0 + (t - sim0) / self.realtime_rate - time.perf_counter()
        if ahead > 0:
            time.sleep(ahead)
        elif ahead < -MAX_LAG:
            self._clock = (t, time.perf_counter())

    def _advance(self, t: float) -> None:
        """Advances to ``t``, logging the opening, sampling in continuous mode."""
        while self.context.get_time() < t - 1e-9:
            t_next = min(t, self.context.get_time() + POLL_PERIOD)
            if self.recording:
                t_next = min(t_next, self._next_sample)
            self.simulator.AdvanceTo(t_next)
            self._pace()
            if self.recording and self.context.get_time() >= self._next_sample - 1e-9:
                self._sample()
                self._next_sample += 1.0 / self.settings.rate
        self.openings.append(self._opening())
        self.opening_times.append(self.context.get_time())

    # ---------------------------------------------------------------- the loop

    def Step(self) -> list[str]:
        """Handles what the page sent (sliders, then buttons), then advances the
        simulation by :data:`POLL_PERIOD`. Returns the buttons handled."""
        page = self.page
        X = page.pose()
        if not np.allclose(X.GetAsMatrix4(), self.target.GetAsMatrix4(), atol=1e-6):
            self._move_to(X)
        width = page.gripper()
        if width != self.gripper:
            self.gripper = width
            self.runner.diagram.GetInputPort("gripper").FixValue(self.context, [width])
        pressed = page.pressed()
        for button in pressed:
            self.Press(button)
            if self.quit:
                return pressed
        self._advance(self.context.get_time() + POLL_PERIOD)
        self._check_rate()
        page.flush(force=bool(pressed))
        return pressed

    def Press(self, button: str) -> None:
        """Does what the page's button ``button`` does (one of :data:`BUTTON_KEYS`;
        those of the other mode do nothing)."""
        if button not in self.page.buttons:
            return
        if button == "Keyframe":
            t = self.context.get_time()
            self.keyframe_times.append(t)
            self._advance(t + KEYFRAME_SAMPLE_DELAY)
            self._sample()
        elif button == "Start" and not self.recording:
            self.recording = True
            self._next_sample = self.context.get_time()
        elif button == "Stop":
            self.recording = False
        elif button == "Save":
            self.Save()
        elif button in ("Discard", "Reset"):
            self.Reset()
        elif button == "Quit":
            self.quit = True
        self._show_status()

    def _show_status(self) -> None:
        n = len(self.frames)
        what = (
            f"{len(self.keyframe_times)} keyframes"
            if self.settings.mode == "keyframe"
            else ("recording, " if self.recording else "") + f"{n} frames"
        )
        self.page.show("0 status", f"episode {self.episode}: {what}")
        if self.saved:
            r = self.saved[-1]
            self.page.show("1 saved", f"saved #{r['demo_index']}: {r['label']}")

    def _check_rate(self) -> None:
        """The real-time rate over the last second or more; a warning when slow."""
        t, wall = self.context.get_time(), time.perf_counter()
        t0, w0 = self._rate_mark
        if self.realtime_rate <= 0 or wall - w0 < 1.0:
            return
        rate = (t - t0) / (wall - w0)
        self._rate_mark = (t, wall)
        self.measured_rate = rate
        slow = rate < SLOW_RATE * self.realtime_rate
        self.page.show(
            "6 warning",
            f"SLOW: simulation at {rate:.1f} x real time" if slow else None,
        )

    def Run(self) -> list[dict[str, Any]]:
        """Steps until Quit, ``max_saves`` saves or ``max_seconds`` of wall time;
        returns what was saved (one dict per demonstration)."""
        s = self.settings
        start = time.perf_counter()
        while not self.quit:
            if s.max_saves is not None and len(self.saved) >= s.max_saves:
                break
            if (
                s.max_seconds is not None
                and time.perf_counter() - start > s.max_seconds
            ):
                break
            self.Step()
        return self.saved

    # ------------------------------------------------------------------ saving

    def Outcome(self) -> Outcome:
        """The physics' verdict on the episode so far (ground truth)."""
        moved = float(np.linalg.norm(self._object_position() - self._start_position))
        result = EpisodeResult(
            X_WO=self.X_WO,
            final_opening={self.object_name: self.openings[-1]},
            opening_times=np.asarray(self.opening_times),
            openings={self.object_name: np.asarray(self.openings)},
            object_displacement={self.object_name: moved},
            sim_seconds=self.context.get_time(),
            wall_seconds=0.0,
        )
        return OutcomeOf(result, self.object_name, self.settings.skill)

    def Save(self) -> dict[str, Any] | None:
        """Settles, labels and stores the demonstration; then a new episode.
        Returns what was stored (None, with a status line, when nothing was
        recorded)."""
        self.recording = False
        if not self.frames:
            self.page.show("0 status", "nothing to save: record first")
            return None
        self._advance(self.context.get_time() + SETTLE_SECONDS)
        outcome = self.Outcome()
        demo = self._demonstration(outcome)
        out = Path(self.settings.out)
        out.mkdir(parents=True, exist_ok=True)
        with exclusive_lock(out / RECORDING_LOCK, f"{out}: a recording is writing it"):
            demo_set = DemoSet.in_dir(
                out, self.object_name, self.settings.skill, self.settings.mode
            )
            have = [i for i in demo_set.existing_indices() if i >= HUMAN_INDEX_BASE]
            demo.demo_index = max(have) + 1 if have else HUMAN_INDEX_BASE
            demo_set.append(demo)
        record = {
            "file": str(demo_set.path),
            "demo_index": demo.demo_index,
            "label": demo.label,
            "success": demo.success,
            "final_opening": demo.final_opening,
            "frames": demo.n_frames,
            "keyframe_times": list(self.keyframe_times),
        }
        self.saved.append(record)
        self.Reset()
        return record

    def _demonstration(self, outcome: Outcome) -> Demonstration:
        s = self.settings
        frames = {k: np.asarray([f[k] for f in self.frames]) for k in self.frames[0]}
        params = {
            "teacher_name": s.teacher,
            "interface": "meshcat",
            "episode": self.episode - 1,
            "episode_seed": self.episode_seed,
            "keyframe_times": list(self.keyframe_times),
            "rate": s.rate if s.mode == "continuous" else None,
            "true_X_WO": self.X_WO[self.object_name].GetAsMatrix4().tolist(),
            "realtime_rate": getattr(self, "measured_rate", None),
            "pcae": PcaeIdentity(s.pcae),
            "monitor": dict(self.monitor.last) if self.monitor is not None else None,
        }
        return Demonstration(
            object=self.object_name,
            skill=s.skill,
            mode=s.mode,
            label=outcome.label,
            near_miss_kind="" if outcome.success else HUMAN_KIND,
            teacher=HUMAN_TEACHER,
            teacher_seed=self.episode_seed,
            demo_index=HUMAN_INDEX_BASE,
            final_opening=outcome.final_opening,
            max_opening=outcome.max_opening,
            object_displacement=outcome.displacement,
            success=outcome.success,
            label_agrees=True,
            scenario_yaml=DumpScenario(self.scenario),
            params=json.loads(json.dumps(params)),
            time=frames["time"],
            q=frames["q"],
            X_WE=frames["X_WE"],
            X_WO=frames["X_WO"],
            action=frames["action"],
            features=frames["features"].astype(np.float32),
            no_observation=frames["no_observation"].astype(bool),
            lid_angle_true=frames["lid_angle_true"],
        )


def teach_main(args: argparse.Namespace) -> int:
    """``lfd-drake teach ...``: prints the URL, teaches until Quit (or the limits),
    prints one line per saved demonstration."""
    import torch

    torch.set_num_threads(1)
    scenario = args.scenario or str(default_scenario(args.object or "box1", args.skill))
    settings = TeachSettings(
        scenario_file=scenario,
        skill=args.skill,
        mode=args.mode,
        out=args.out,
        teacher=args.teacher,
        object_name=args.object,
        rate=args.rate,
        seed=args.seed,
        goal_model=args.goal_model,
        pcae=args.pcae,
        max_seconds=args.max_seconds,
        max_saves=args.max_saves,
    )
    session = TeachSession(settings, port=args.port)
    print(
        f"teach {session.object_name} {settings.skill} ({settings.mode}): open "
        f"{session.meshcat.web_url()}",
        flush=True,
    )
    keys = ", ".join(f"{b} {BUTTON_KEYS[b]}" for b in session.page.buttons)
    print(f"buttons (keys): {keys}", flush=True)
    for record in session.Run():
        print(json.dumps(record), flush=True)
    return 0
