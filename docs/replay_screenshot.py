"""A screenshot of an HTML replay (``lfd-drake replay X.npz --html OUT``) at a time.

Opens the replay in headless Chromium (selenium + Debian's chromium-driver, as
``tests/test_teach.py``), pauses its animation at ``--time`` seconds (past the end:
the last frame), hides the grid and axes, looks at the table from the front right
and saves a 640-pixel-wide PNG::

    python docs/replay_screenshot.py out/pour_html/positive.html --time 30 \\
        --out docs/images/replay_pour_bowl_positive.png
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from PIL import Image
from selenium import webdriver
from selenium.webdriver.chrome.options import Options
from selenium.webdriver.chrome.service import Service

#: Meshcat's three.js frame is y-up: world (x, y, z) is (x, z, -y) there.
CAMERA = (0.95, 0.5, 0.6)
TARGET = (0.45, 0.1, 0.05)

SEEK = """
const a = viewer.animator;
a.pause && a.pause();
a.seek(arguments[0]);
a.mixer.update(0);
viewer.set_property(['Grid'], 'visible', false);
viewer.set_property(['Axes'], 'visible', false);
viewer.camera.position.set(...arguments[1]);
viewer.controls.target.set(...arguments[2]);
viewer.controls.update();
return a.actions.length ? a.actions[0]._clip.duration : -1;
"""


def screenshot(html: Path, out: Path, at: float, width: int = 640) -> float:
    """Saves the replay's frame at ``at`` seconds to ``out``; returns the
    animation's duration [s]."""
    options = Options()
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--window-size=1100,800",
        "--use-gl=swiftshader",
        "--enable-unsafe-swiftshader",
    ):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service("/usr/bin/chromedriver"), options=options)
    try:
        driver.get(html.resolve().as_uri())
        time.sleep(8)  # the replay's meshes load
        duration = driver.execute_script(SEEK, at, CAMERA, TARGET)
        time.sleep(2)
        with tempfile.TemporaryDirectory() as tmp:
            raw = Path(tmp) / "raw.png"
            driver.save_screenshot(str(raw))
            image = Image.open(raw).convert("RGB")
    finally:
        driver.quit()
    w, h = image.size
    image = image.crop((150, 20, w - 150, h - 60))
    image = image.resize((width, round(width * image.size[1] / image.size[0])))
    out.parent.mkdir(parents=True, exist_ok=True)
    image.save(out, optimize=True)
    return float(duration)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("html", type=Path)
    parser.add_argument("--time", type=float, required=True, help="seconds")
    parser.add_argument("--out", type=Path, required=True, help="PNG file")
    args = parser.parse_args()
    duration = screenshot(args.html, args.out, args.time)
    print(f"wrote {args.out} (replay {duration:.1f} s long)")


if __name__ == "__main__":
    main()
