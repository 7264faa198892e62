"""``lfd-drake teach`` in a real browser: headless Chromium (selenium + Debian's
chromium-driver) opens the Meshcat page, moves the end effector with the sliders'
keys and a typed slider value, clicks Keyframe and Save, and the demonstration is
then on disk with those keyframes and its physics label.

If the browser cannot start, the test fails with the reason (it is not skipped):
``.ci/run`` installs ``chromium-driver`` when it is missing.
"""

from __future__ import annotations

import shutil
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from lfd_drake.data.load import load_dataset
from lfd_drake.data.summary import summarize
from lfd_drake.demos.outcome import LabelOutcome
from lfd_drake.resources import diagrams_dir
from lfd_drake.tools.teach import HUMAN_INDEX_BASE, TeachSession, TeachSettings


def _chromium():
    """Headless Chromium, or pytest.fail with why it cannot start."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError as e:
        pytest.fail(f"selenium is not installed (the test extra): {e}")
    driver_path = shutil.which("chromedriver") or "/usr/bin/chromedriver"
    binary = shutil.which("chromium") or "/usr/bin/chromium"
    options = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu"):
        options.add_argument(arg)
    options.add_argument("--window-size=640,480")
    options.binary_location = binary
    options.page_load_strategy = "none"
    try:
        return webdriver.Chrome(service=Service(driver_path), options=options)
    except Exception as e:  # noqa: BLE001 - any reason the browser did not start
        pytest.fail(
            f"headless Chromium did not start (chromedriver {driver_path}, "
            f"chromium {binary}; install chromium-driver): {e}"
        )


def _wait(predicate, timeout: float, what: str) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _control(driver, name: str):
    """The lil-gui / dat.gui row of the control labelled ``name``."""
    from selenium.webdriver.common.by import By

    return driver.find_element(
        By.XPATH, f"//li[.//span[@class='property-name' and text()='{name}']]"
    )


def _script(
    driver, url: str, session: TeachSession, home: np.ndarray, errors: list
) -> None:
    """The person: keyframe at home, x + 5 cm by keys, keyframe, z - 6 cm typed
    into the slider, keyframe, Save. Runs in a thread (Meshcat and the session
    stay in the test's thread: Meshcat must be called from the thread that made
    it); it only reads the session."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys

    try:
        driver.get(url)
        _wait(
            lambda: driver.find_elements(By.XPATH, "//span[text()='Keyframe']"),
            30,
            "the Keyframe button",
        )
        # Software WebGL on a busy CPU renders the scene at a few frames per
        # second, and every click waits for a frame: render fewer pixels (the test
        # is about the controls; docs/teach_screenshot.py shows the full scene).
        driver.execute_script(
            "viewer.renderer.setPixelRatio(0.25);"
            "viewer.renderer.shadowMap.enabled = false;"
        )
        opener = driver.find_elements(By.CLASS_NAME, "close-button")
        if opener and "Open" in opener[0].text:
            opener[0].click()
        body = driver.find_element(By.TAG_NAME, "body")

        def keyframe(n: int) -> None:
            _control(driver, "Keyframe").click()
            _wait(lambda: len(session.keyframe_times) >= n, 30, f"keyframe {n}")

        def settle() -> None:
            # E reaches the slider pose (a segment of < 0.3 s, then tracking).
            time.sleep(1.5)

        keyframe(1)
        # The live monitor's verdict is in the page.
        _wait(
            lambda: driver.find_elements(
                By.XPATH,
                "//span[starts-with(text(), 'log-lik/frame ') and "
                "contains(text(), 'threshold')]",
            ),
            30,
            "the verdict",
        )
        # x + 0.05 m: ten presses of the increment key (step 0.005 m).
        body.send_keys("w" * 10)
        _wait(lambda: session.target.translation()[0] > home[0] + 0.045, 30, "x")
        settle()
        keyframe(2)
        # z - 0.06 m: typed into the slider's number box.
        box = _control(driver, "z [m]").find_element(By.TAG_NAME, "input")
        box.clear()
        box.send_keys(f"{home[2] - 0.06:.3f}", Keys.TAB)
        _wait(lambda: session.target.translation()[2] < home[2] - 0.055, 30, "z")
        settle()
        keyframe(3)
        _control(driver, "Save").click()
    except BaseException as e:  # noqa: BLE001 - reported by the test
        errors.append(e)
        session.quit = True


def test_teach_in_browser(tmp_path: Path) -> None:
    t0 = time.monotonic()
    driver = _chromium()
    out = tmp_path / "demos"
    _synthetic_goal_model(tmp_path / "goal")
    settings = TeachSettings(
        scenario_file=str(diagrams_dir() / "box1.scenario.yaml"),
        skill="open",
        mode="keyframe",
        out=str(out),
        teacher="ada",
        seed=3,
        goal_model=str(tmp_path / "goal"),
        max_saves=1,
        max_seconds=400.0,  # a bound for a stuck page; a loaded CI machine is slow
        # The page renders the scene at each publish: software WebGL on a busy
        # CPU makes every click wait for a frame (see _script).
        publish_period=0.5,
    )
    try:
        session = TeachSession(settings, realtime_rate=1.0)
        home = session.page.pose().translation()
        errors: list[BaseException] = []
        thread = threading.Thread(
            target=_script,
            args=(driver, session.meshcat.web_url(), session, home, errors),
            daemon=True,
        )
        thread.start()
        session.Run()
        thread.join(timeout=10)
    finally:
        driver.quit()
    print(f"browser session: {time.monotonic() - t0:.1f} s")
    if errors:
        raise AssertionError(f"the browser script failed: {errors[0]!r}") from errors[0]

    # On disk: one human demo with the three keyframes.
    assert session.saved and session.saved[0]["demo_index"] == HUMAN_INDEX_BASE
    (demo,) = load_dataset(out, strict=True)
    assert demo.teacher == "human" and demo.params["teacher_name"] == "ada"
    assert demo.demo_index == HUMAN_INDEX_BASE
    assert demo.n_frames == 3
    kt = np.asarray(demo.params["keyframe_times"])
    assert len(kt) == 3 and np.all(np.diff(kt) > 1.0)
    # Perception sampled just after each press, as the recorder samples keyframes.
    np.testing.assert_allclose(demo.time - kt, 0.05, atol=1e-6)
    p = demo.X_WE[:, :3, 3]
    np.testing.assert_allclose(p[0], home, atol=0.01)
    np.testing.assert_allclose(p[1], home + [0.05, 0.0, 0.0], atol=0.01)
    np.testing.assert_allclose(p[2], home + [0.05, 0.0, -0.06], atol=0.01)
    assert not demo.no_observation.any()
    assert demo.params["monitor"]["frames"] == 3
    # The physics label: as the simulated teachers are labelled.
    success = LabelOutcome("open", demo.final_opening, demo.object_displacement, "box1")
    assert demo.success == success
    assert demo.label == ("positive" if success else "near_miss")
    assert demo.near_miss_kind == ("" if success else "human")
    assert demo.label_agrees
    # The lid was never touched (E stayed above it): a near miss, lid closed.
    assert not success and abs(demo.final_opening) < 0.01

    (row,) = summarize(out, strict=True)
    assert (row.n_human, row.human_teachers, row.n_teachers) == (1, ["ada"], 1)
    assert row.counts == "0+1"


def _synthetic_goal_model(directory: Path, dim: int = 128) -> None:
    """A PCA + goal HMM fitted on sequences that drift from one feature vector to
    another (a "skill" whose reversal the monitor rejects)."""
    from lfd_drake.learning.baselines import PcaRepresentation
    from lfd_drake.learning.goal_model import GoalHMM
    from lfd_drake.learning.goal_store import SaveGoalModel

    rng = np.random.default_rng(0)
    a, b = rng.normal(size=dim), rng.normal(size=dim)
    demos = []
    for _ in range(6):
        s = np.linspace(0.0, 1.0, 12)[:, None]
        demos.append(a + s * (b - a) + 0.05 * rng.normal(size=(12, dim)))
    rep = PcaRepresentation(n_components=3, seed=0)
    rep.fit([(x, np.zeros((len(x), 7))) for x in demos])
    hmm = GoalHMM(candidates=(2, 3), n_init=2, seed=0).fit(rep.transform_demos(demos))
    SaveGoalModel(directory, rep, hmm, method="pca", note="synthetic")
    return demos


def test_live_monitor_matches_the_goal_model(tmp_path: Path) -> None:
    from lfd_drake.learning.goal_store import LoadGoalModel
    from lfd_drake.tools.teach import LiveMonitor

    demos = _synthetic_goal_model(tmp_path / "goal")
    rep, hmm, index = LoadGoalModel(tmp_path / "goal")
    assert index["method"] == "pca" and index["threshold"] == hmm.threshold_
    monitor = LiveMonitor.FromDirectory(tmp_path / "goal")
    # A goal model of other PCAE weights' features is refused, naming its folder.
    from lfd_drake.learning.goal_store import SaveGoalModel
    from lfd_drake.perception.systems import PcaeIdentity

    SaveGoalModel(tmp_path / "task_goal", rep, hmm, pcae=PcaeIdentity("task"))
    with pytest.raises(ValueError, match=r"task_goal.*PCAE 'task'.*'generic'"):
        LiveMonitor.FromDirectory(tmp_path / "task_goal")
    LiveMonitor.FromDirectory(tmp_path / "task_goal", "task")
    for x, want in ((demos[0], True), (demos[0][::-1], False)):
        monitor.reset()
        for frame in x:
            shown = monitor.update(frame, True)
        whole = hmm.monitor(rep.transform(x))
        assert shown["success"] is whole.success is want
        # The filter's log-likelihood per frame is the model's score.
        assert shown["score"] == pytest.approx(whole.score, abs=1e-6)
        assert shown["frames"] == len(x)
    # A frame without observation is a prediction step: nothing is scored.
    monitor.reset()
    shown = monitor.update(np.full(128, np.nan), False)
    assert shown["frames"] == 0 and shown["success"] is None


def test_continuous_demo_at_the_rate(tmp_path: Path) -> None:
    """Continuous mode without a browser: Start, 1 s of motion, Stop, Save."""
    _synthetic_goal_model(tmp_path / "goal")
    settings = TeachSettings(
        scenario_file=str(diagrams_dir() / "box1.scenario.yaml"),
        skill="open",
        mode="continuous",
        out=str(tmp_path / "demos"),
        teacher="grace",
        rate=10.0,
        goal_model=str(tmp_path / "goal"),
    )
    session = TeachSession(settings, realtime_rate=0.0)
    home = session.page.pose().translation()
    session.Press("Keyframe")  # not a button of continuous mode: ignored
    session.Press("Start")
    session.meshcat.SetSliderValue("y [m]", home[1] + 0.05)
    for _ in range(20):  # 1 s
        session.Step()
    session.Press("Stop")
    for _ in range(4):
        session.Step()
    verdict = session.page.lines["2 verdict"]
    assert verdict in ("verdict: SUCCESS", "verdict: FAILURE")
    assert session.page.lines["5 state"].endswith(", 11 frames")
    record = session.Save()
    # Saving starts a new episode: nothing recorded, E's sliders back at home.
    assert session.episode == 2 and not session.frames
    np.testing.assert_allclose(session.page.pose().translation(), home, atol=0.003)
    (demo,) = load_dataset(tmp_path / "demos", strict=True)
    assert record["demo_index"] == demo.demo_index == HUMAN_INDEX_BASE
    assert demo.mode == "continuous" and demo.params["rate"] == 10.0
    # 10 Hz from the Start press to the Stop press (1 s: both ends).
    assert demo.n_frames == 11
    np.testing.assert_allclose(np.diff(demo.time), 0.1, atol=1e-9)
    assert demo.X_WE[-1, 1, 3] - demo.X_WE[0, 1, 3] > 0.03
    assert demo.params["monitor"]["frames"] == 11
    assert demo.success == LabelOutcome(
        "open", demo.final_opening, demo.object_displacement, "box1"
    )
