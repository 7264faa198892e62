"""Where the packaged files are: models, scenarios, dataset definitions, weights.

The repository keeps the data folders at its top level, where users look for them:
``models/`` (SDF models and model directives, ``package://lfd_drake/...``),
``diagrams/`` (scenario files ``NAME.scenario.yaml``) and ``datasets/`` (dataset
definitions ``NAME.yaml``). ``pyproject.toml`` maps them into the package as
``lfd_drake.models``, ``lfd_drake.diagrams`` and ``lfd_drake.datasets``; the PCAE
weights live in ``lfd_drake/weights/``. This module finds them through
:mod:`importlib.resources`, so the same code works from a source checkout (editable
install) and from a wheel: nothing else in the package builds a path from
``__file__``.

Every function returns a real file-system path: Drake's ``PackageMap`` needs a
directory and a scenario's ``base:`` is read relative to its file. An installation
whose resources are not plain files (e.g. a zipped package) is refused with
:class:`ResourceError`; install the wheel normally (pip unpacks it).

A scenario or dataset definition is named either by a path or by a packaged name:
``scenario_file("box1")`` is ``diagrams/box1.scenario.yaml``; an unknown name fails
with a one-line error listing the known ones.
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

__all__ = [
    "DATASET_SUFFIX",
    "SCENARIO_SUFFIX",
    "ResourceError",
    "dataset_names",
    "dataset_spec_file",
    "datasets_dir",
    "diagrams_dir",
    "model_file",
    "models_dir",
    "scenario_file",
    "scenario_names",
    "weights_dir",
    "weights_file",
]

#: File name ending of a scenario in ``diagrams/``.
SCENARIO_SUFFIX = ".scenario.yaml"
#: File name ending of a dataset definition in ``datasets/``.
DATASET_SUFFIX = ".yaml"


class ResourceError(FileNotFoundError):
    """A packaged file not found; the message names it and the known ones."""


def _package_dir(package: str) -> Path:
    """The directory of ``package`` as a plain file-system path."""
    root = resources.files(package)
    if not isinstance(root, Path) or not root.is_dir():
        raise ResourceError(
            f"{package}: its files are not a directory on disk ({root!r}); "
            "install lfd_drake unzipped (pip install)"
        )
    return root


def models_dir() -> Path:
    """``models/``: the directory registered as ``package://lfd_drake``."""
    return _package_dir("lfd_drake.models")


def diagrams_dir() -> Path:
    """``diagrams/``: the packaged scenario files ``NAME.scenario.yaml``."""
    return _package_dir("lfd_drake.diagrams")


def datasets_dir() -> Path:
    """``datasets/``: the packaged dataset definitions ``NAME.yaml``."""
    return _package_dir("lfd_drake.datasets")


def weights_dir() -> Path:
    """``lfd_drake/weights/``: the shipped network weights."""
    return _package_dir("lfd_drake") / "weights"


def _names(directory: Path, suffix: str) -> list[str]:
    return sorted(
        p.name[: -len(suffix)] for p in directory.glob(f"*{suffix}") if p.is_file()
    )


def scenario_names() -> list[str]:
    """The packaged scenarios, e.g. ``['box1', 'box1_fast', ...]``."""
    return _names(diagrams_dir(), SCENARIO_SUFFIX)


def dataset_names() -> list[str]:
    """The packaged dataset definitions, e.g. ``['small', 'standard']``."""
    return _names(datasets_dir(), DATASET_SUFFIX)


def _named_or_path(
    name_or_path: str | os.PathLike, directory: Path, suffix: str, what: str
) -> Path:
    path = Path(name_or_path)
    if path.is_file():
        return path
    if path.is_dir():
        raise ResourceError(f"{path}: is a directory, not a {what} file")
    text = os.fspath(name_or_path)
    if os.sep not in text and "/" not in text:
        name = text[: -len(suffix)] if text.endswith(suffix) else text
        packaged = directory / f"{name}{suffix}"
        if packaged.is_file():
            return packaged
    known = ", ".join(_names(directory, suffix))
    raise ResourceError(
        f"{text}: no such {what} file and no packaged {what} of that name "
        f"(known: {known})"
    )


def scenario_file(name_or_path: str | os.PathLike) -> Path:
    """The scenario file ``name_or_path``: an existing file, or a packaged name
    (``box1`` or ``box1.scenario.yaml`` for ``diagrams/box1.scenario.yaml``).

    Raises:
        ResourceError: neither (the message lists the packaged names).
    """
    return _named_or_path(name_or_path, diagrams_dir(), SCENARIO_SUFFIX, "scenario")


def dataset_spec_file(name_or_path: str | os.PathLike) -> Path:
    """The dataset definition ``name_or_path``: an existing file, or a packaged name
    (``standard`` for ``datasets/standard.yaml``).

    Raises:
        ResourceError: neither (the message lists the packaged names).
    """
    return _named_or_path(
        name_or_path, datasets_dir(), DATASET_SUFFIX, "dataset definition"
    )


def model_file(name: str) -> Path:
    """The packaged model file ``name`` (e.g. ``box1.sdf``) in ``models/``.

    Raises:
        ResourceError: no such file (the message lists the models).
    """
    path = models_dir() / name
    if not path.is_file():
        models = models_dir().iterdir()
        known = ", ".join(
            sorted(p.name for p in models if p.suffix in (".sdf", ".yaml"))
        )
        raise ResourceError(f"{name}: no such packaged model (known: {known})")
    return path


def weights_file(name: str) -> Path:
    """The path of the shipped weights file ``name`` (e.g. ``pcae_generic.npz``).

    The path is returned whether or not the file exists: the loaders name a missing
    file and say how to make it (e.g. :func:`lfd_drake.perception.systems.LoadPcae`).
    """
    return weights_dir() / name
