"""The package finds its files installed as well as from the checkout.

``lfd_drake.resources`` must find every packaged scenario, model, dataset definition
and weights file, and the wheel must carry them (``models/``, ``diagrams/`` and
``datasets/`` are mapped into the package by ``pyproject.toml``). The full check,
a wheel installed into a fresh virtual environment rendering a scenario, is
``.ci/wheel_check.sh`` (run by ``.ci/run``).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from lfd_drake import resources

#: The repository root (the tests live in the checkout).
REPO = Path(__file__).resolve().parents[1]
#: The checkout's data folders and the package each is installed as.
DATA_FOLDERS = {"models": "models", "diagrams": "diagrams", "datasets": "datasets"}
SCENARIOS = sorted(
    p.name.removesuffix(".scenario.yaml")
    for p in (REPO / "diagrams").glob("*.scenario.yaml")
)
MODELS = sorted(
    p.name for p in (REPO / "models").iterdir() if p.suffix in (".sdf", ".yaml")
)


def test_the_checkout_has_the_data_the_tests_expect():
    assert {"box1", "box1_fast", "box2", "drawer", "oct1", "sqr1"} <= set(SCENARIOS)
    assert {"box1.sdf", "table.sdf", "panda.dmd.yaml"} <= set(MODELS)


@pytest.mark.parametrize("name", SCENARIOS)
def test_every_scenario_is_found_by_name_and_by_path(name):
    path = resources.scenario_file(name)
    assert path.is_file() and path.name == f"{name}.scenario.yaml"
    assert path.read_bytes() == (REPO / "diagrams" / path.name).read_bytes()
    assert resources.scenario_file(f"{name}.scenario.yaml") == path
    assert resources.scenario_file(path) == path
    assert resources.scenario_file(str(path)) == path


def test_scenario_names_are_the_checkouts():
    assert resources.scenario_names() == SCENARIOS


def test_an_unknown_scenario_names_the_known_ones(tmp_path):
    with pytest.raises(resources.ResourceError) as e:
        resources.scenario_file("box7")
    message = str(e.value)
    assert "\n" not in message and message.startswith("box7: ")
    assert "known: " + ", ".join(SCENARIOS) in message
    with pytest.raises(FileNotFoundError, match="missing.scenario.yaml: no such"):
        resources.scenario_file(tmp_path / "missing.scenario.yaml")


@pytest.mark.parametrize("name", MODELS)
def test_every_model_is_found(name):
    path = resources.model_file(name)
    assert path.parent == resources.models_dir()
    assert path.read_bytes() == (REPO / "models" / name).read_bytes()


def test_an_unknown_model_names_the_known_ones():
    with pytest.raises(resources.ResourceError, match=r"box7\.sdf: .*box1\.sdf"):
        resources.model_file("box7.sdf")


def test_every_package_uri_resolves_in_the_models_dir():
    # Directives and scenarios name models as package://lfd_drake/FILE; the station
    # registers resources.models_dir() as the package lfd_drake.
    assert (resources.models_dir() / "package.xml").is_file()
    texts = [p.read_text() for p in (REPO / "diagrams").glob("*.yaml")]
    texts += [(REPO / "models" / name).read_text() for name in MODELS]
    uris = {u for t in texts for u in re.findall(r"package://lfd_drake/([\w./-]+)", t)}
    assert "box1.sdf" in uris and "panda.dmd.yaml" in uris
    missing = sorted(u for u in uris if not (resources.models_dir() / u).is_file())
    assert not missing


def test_dataset_definitions_and_weights_are_found():
    assert resources.dataset_names() == sorted(
        p.stem for p in (REPO / "datasets").glob("*.yaml")
    )
    for name in resources.dataset_names():
        assert resources.dataset_spec_file(name).is_file()
    with pytest.raises(resources.ResourceError, match=r"known: small, standard"):
        resources.dataset_spec_file("huge")
    # The shipped PCAE encoder must be there: nothing trains it at install time.
    assert resources.weights_file("pcae_task.npz").is_file()


def test_the_package_list_names_every_package_folder():
    tomllib = pytest.importorskip("tomllib")
    config = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    folders = {
        ".".join(p.parent.relative_to(REPO).parts)
        for p in (REPO / "lfd_drake").rglob("__init__.py")
        if "__pycache__" not in p.parts
    }
    mapped = {f"lfd_drake.{package}" for package in DATA_FOLDERS.values()}
    assert set(config["packages"]) == folders | mapped
    assert config["package-dir"] == {
        f"lfd_drake.{package}": folder for folder, package in DATA_FOLDERS.items()
    }


def _build_wheel(out: Path) -> Path:
    """Builds the wheel from a clean copy of the sources (no stale build/)."""
    src = out / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    ignore = shutil.ignore_patterns("__pycache__")
    for name in ("lfd_drake", *DATA_FOLDERS):
        shutil.copytree(REPO / name, src / name, ignore=ignore)
    cmd = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation"]
    r = subprocess.run(
        [*cmd, "--quiet", "-w", str(out / "wheel"), str(src)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    (wheel,) = (out / "wheel").glob("lfd_drake-*.whl")
    return wheel


def test_the_wheel_holds_the_modules_models_scenarios_datasets_and_weights(tmp_path):
    names = set(zipfile.ZipFile(_build_wheel(tmp_path)).namelist())
    expected = {
        p.relative_to(REPO).as_posix()
        for p in (REPO / "lfd_drake").rglob("*")
        if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
    }
    for folder, package in DATA_FOLDERS.items():
        expected |= {
            f"lfd_drake/{package}/{p.name}"
            for p in (REPO / folder).iterdir()
            if p.is_file() and p.suffix in (".sdf", ".yaml", ".xml", ".py")
        }
    assert "lfd_drake/models/box1.sdf" in expected
    assert "lfd_drake/diagrams/box1.scenario.yaml" in expected
    assert "lfd_drake/datasets/standard.yaml" in expected
    assert "lfd_drake/weights/pcae_task.npz" in expected
    assert sorted(expected - names) == []
