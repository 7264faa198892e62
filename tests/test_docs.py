"""The documentation stays true: its Python examples run, its links resolve, and the
station's unconnected-input error is the one docs/architecture.md describes.

Rule for the examples: every fenced ```python block in README.md and docs/**/*.md
is run, unless the line just before its fence is ``<!-- no-test -->``. The runnable
blocks of one page are run in order as one program (a later block may use an
earlier one's names), in a fresh interpreter, from the repository root.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from lfd_drake.sim.scenario import LoadScenario
from lfd_drake.sim.station import MakeStation, ResetRobot

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").rglob("*.md")])
NO_TEST = "<!-- no-test -->"
FENCE = re.compile(r"^```python\n(.*?)^```", re.MULTILINE | re.DOTALL)
LINK = re.compile(r"\]\(([^)\s]+)\)")
NAME = re.compile(r"lfd_drake(?:\.[A-Za-z_][A-Za-z_0-9]*)+")


def runnable_blocks(text: str) -> list[str]:
    """The page's ```python blocks not marked ``<!-- no-test -->``."""
    blocks = []
    for m in FENCE.finditer(text):
        before = text[: m.start()].rstrip("\n").splitlines()
        if before and before[-1].strip() == NO_TEST:
            continue
        blocks.append(m.group(1))
    return blocks


def test_block_rule() -> None:
    text = "a\n```python\nx = 1\n```\n<!-- no-test -->\n```python\nraise\n```\n"
    assert runnable_blocks(text) == ["x = 1\n"]


PROGRAMS = {
    p.relative_to(ROOT).as_posix(): "\n".join(runnable_blocks(p.read_text()))
    for p in PAGES
    if runnable_blocks(p.read_text())
}


@pytest.mark.parametrize("page", sorted(PROGRAMS))
def test_python_examples_run(page: str, tmp_path: Path) -> None:
    script = tmp_path / "example.py"
    script.write_text(PROGRAMS[page])
    run = subprocess.run(
        [sys.executable, str(script)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, f"{page}:\n{run.stdout}\n{run.stderr[-4000:]}"
    if page == "docs/custom_diagram.md":
        # The monitor tells the scripted open from the path that stops at the lip.
        assert "scripted open: monitor success=True" in run.stdout, run.stdout
        assert "stops at the lip: monitor success=False" in run.stdout, run.stdout


def test_custom_diagram_example_is_tested() -> None:
    assert "docs/custom_diagram.md" in PROGRAMS


def test_readme_is_short() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


def anchors(text: str) -> set[str]:
    """GitHub's anchors of a page's headings (lower case, punctuation dropped,
    spaces to hyphens)."""
    out = set()
    for line in text.splitlines():
        if line.startswith("#"):
            title = line.lstrip("#").strip().lower()
            out.add(re.sub(r"[^\w\- ]", "", title).replace(" ", "-"))
    return out


@pytest.mark.parametrize("page", [p.relative_to(ROOT).as_posix() for p in PAGES])
def test_links_resolve_inside_the_repository(page: str) -> None:
    path = ROOT / page
    text = path.read_text()
    for target in LINK.findall(text):
        if re.match(r"[a-z]+://", target) or target.startswith("#"):
            continue
        file = (path.parent / target.split("#")[0]).resolve()
        assert file.is_relative_to(ROOT), f"{page}: {target} is outside the repository"
        assert file.exists(), f"{page}: {target} does not exist"
        if "#" in target and file.suffix == ".md":
            anchor = target.split("#", 1)[1]
            assert anchor in anchors(file.read_text()), f"{page}: no heading {target}"
    for outside in ("shared/", "NOTES.md"):
        assert outside not in text, f"{page} refers to {outside}"


def resolves(name: str) -> bool:
    """``a.b.C.d``: the longest importable module prefix, then attributes."""
    parts = name.split(".")
    for k in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:k]))
        except ImportError:
            continue
        try:
            for attr in parts[k:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


@pytest.mark.parametrize("page", [p.relative_to(ROOT).as_posix() for p in PAGES])
def test_named_modules_and_objects_exist(page: str) -> None:
    names = sorted(set(NAME.findall((ROOT / page).read_text())))
    missing = [n for n in names if not resolves(n)]
    assert not missing, f"{page} names what does not exist: {missing}"


@pytest.fixture(scope="module")
def scenario():
    return LoadScenario(filename=str(ROOT / "diagrams" / "box1.scenario.yaml"))


@pytest.mark.parametrize(
    "missing, fixed",
    [
        ("panda.X_WE_desired", "panda.gripper_width_desired"),
        ("panda.gripper_width_desired", "panda.X_WE_desired"),
    ],
)
def test_an_unconnected_station_input_is_named(scenario, missing, fixed) -> None:
    builder = DiagramBuilder()
    station = builder.AddSystem(MakeStation(scenario, include_cameras=False))
    simulator = Simulator(builder.Build())
    station_context = station.GetMyMutableContextFromRoot(
        simulator.get_mutable_context()
    )
    X_WE = ResetRobot(station, station_context, scenario)
    value = X_WE if fixed == "panda.X_WE_desired" else np.array([0.08])
    station.GetInputPort(fixed).FixValue(station_context, value)
    with pytest.raises(RuntimeError, match=rf"input '{re.escape(missing)}' is not"):
        simulator.AdvanceTo(0.1)


def test_station_runs_with_its_required_inputs_fixed(scenario) -> None:
    """``use_robot_state`` is optional; the two required inputs fixed suffice, and
    holding the start pose keeps the hand there."""
    station = MakeStation(scenario, include_cameras=False)
    simulator = Simulator(station)
    context = simulator.get_mutable_context()
    X_WE = ResetRobot(station, context, scenario)
    station.GetInputPort("panda.X_WE_desired").FixValue(context, X_WE)
    station.GetInputPort("panda.gripper_width_desired").FixValue(context, [0.08])
    simulator.AdvanceTo(0.5)
    X_now = station.GetOutputPort("panda.X_WE").Eval(context)
    assert np.linalg.norm(X_now.translation() - X_WE.translation()) < 5e-3
