"""Takes docs/images/teach.png: the teaching page with a goal model's live verdict.

Records six simulated positives of box1 open (keyframe mode), trains the goal model
on them ("ours", 150 epochs, seed 0; written with
:func:`lfd_drake.learning.goal_store.SaveGoalModel`), starts
:class:`lfd_drake.tools.teach.TeachSession` with it and drives the page in headless
Chromium (selenium + Debian's chromium-driver, as ``tests/test_teach.py``):
a keyframe at home, E 12 cm forward by keys, a keyframe, 15 cm down, a keyframe,
then the screenshot::

    python docs/teach_screenshot.py [--work DIR] [--out docs/images/teach.png]
"""

from __future__ import annotations

import argparse
import shutil
import threading
import time
from pathlib import Path

from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service
from selenium.webdriver.common.by import By

from lfd_drake.cli import main as lfd_drake
from lfd_drake.data.load import load_arrays
from lfd_drake.learning.goal_store import SaveGoalModel
from lfd_drake.resources import diagrams_dir
from lfd_drake.rl.goal import TrainGoalModel
from lfd_drake.tools.teach import TeachSession, TeachSettings

DOCS = Path(__file__).resolve().parent


def goal_model(work: Path) -> Path:
    demos, model = work / "demos", work / "goal_model"
    if not (model / "goal_model.json").exists():
        lfd_drake(
            ["record", "--object", "box1", "--skill", "open", "--mode", "keyframe",
             "--positives", "6", "--near-misses", "0", "--seed", "0",
             "--out", str(demos)]
        )  # fmt: skip
        positives = load_arrays(
            demos, object="box1", skill="open", mode="keyframe", label="positive"
        )
        rep, hmm, _, _ = TrainGoalModel("ours", "keyframe", positives, epochs=150)
        SaveGoalModel(model, rep, hmm, object="box1", skill="open", mode="keyframe",
                      method="ours", seed=0)  # fmt: skip
    return model


def wait(predicate, timeout: float = 300.0) -> None:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise TimeoutError("the page did not answer")
        time.sleep(0.1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", default="/tmp/teach_shot")
    parser.add_argument("--out", default=str(DOCS / "images" / "teach.png"))
    args = parser.parse_args()
    work = Path(args.work)
    model = goal_model(work)
    options = Options()
    for arg in ("--headless=new", "--no-sandbox", "--window-size=1200,900"):
        options.add_argument(arg)
    options.binary_location = shutil.which("chromium") or "/usr/bin/chromium"
    options.page_load_strategy = "none"
    service = Service(shutil.which("chromedriver") or "/usr/bin/chromedriver")
    driver = webdriver.Chrome(service=service, options=options)
    settings = TeachSettings(
        scenario_file=str(diagrams_dir() / "box1.scenario.yaml"),
        skill="open",
        mode="keyframe",
        out=str(work / "taught"),
        teacher="ada",
        goal_model=str(model),
        max_seconds=600.0,
    )
    session = TeachSession(settings)
    session.meshcat.SetCameraPose([1.3, -0.9, 0.9], [0.45, 0.0, 0.2])
    url = session.meshcat.web_url()

    def control(name: str):
        return driver.find_element(
            By.XPATH, f"//li[.//span[@class='property-name' and text()='{name}']]"
        )

    def script() -> None:
        try:
            driver.get(url)
            wait(lambda: driver.find_elements(By.XPATH, "//span[text()='Keyframe']"))
            opener = driver.find_elements(By.CLASS_NAME, "close-button")
            if opener and "Open" in opener[0].text:
                opener[0].click()
            # Fold the scene tree, so that the teaching controls fit the page.
            driver.find_element(
                By.XPATH, "//li[@class='title' and text()='Scene']"
            ).click()
            body = driver.find_element(By.TAG_NAME, "body")
            for n, keys in enumerate(("", "w" * 24, "f" * 30), start=1):
                body.send_keys(keys) if keys else None
                time.sleep(3)
                control("Keyframe").click()
                wait(lambda n=n: len(session.keyframe_times) >= n)
            time.sleep(4)
            driver.save_screenshot(args.out)
            print(f"wrote {args.out}")
        finally:
            session.quit = True

    thread = threading.Thread(target=script, daemon=True)
    thread.start()
    session.Run()
    thread.join(timeout=30)
    driver.quit()


if __name__ == "__main__":
    main()
