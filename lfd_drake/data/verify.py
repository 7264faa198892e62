"""Checking a dataset directory for damage: ``lfd-drake dataset verify DIR``.

:func:`verify_dataset` reads everything a dataset directory holds: every attribute
and all of every dataset of every demo in every set file (``DIR/*.h5``, which
verifies the HDF5 checksums the writer stores, see :mod:`lfd_drake.data.store`), each
demo validated as a :class:`~lfd_drake.data.format.Demonstration`, the feature
side-car files (``DIR/features/*.h5``, :mod:`lfd_drake.data.features`), the replays
(``DIR/replays/*.npz``, their zip CRCs) and the stored definition
(``DIR/dataset.yaml``). Each damaged file or demo is one
:class:`~lfd_drake.data.format.DatasetFileError` naming it.

Unlike the loaders, nothing is skipped: a second file holding the same set is read
too (the loaders report it as a duplicate). Files written before the checksums were
added are read the same way; damage to their data may go unnoticed.
"""

from __future__ import annotations

import dataclasses as dc
import os
import zipfile
from pathlib import Path

import yaml

from lfd_drake.data.features import FEATURES_DIR, read_sidecar
from lfd_drake.data.format import DatasetFileError
from lfd_drake.data.store import check_demo, demo_groups, open_set_file, read_demo

__all__ = ["VerifyReport", "verify_dataset"]

#: Sub-directory of the replays ``lfd-drake record --replays`` saves.
REPLAYS_DIR = "replays"
#: The stored dataset definition (:data:`lfd_drake.demos.build.DEFINITION_FILE`).
DEFINITION_FILE = "dataset.yaml"


@dc.dataclass
class VerifyReport:
    """What :func:`verify_dataset` read and what it found damaged.

    Attributes:
        files: set files read (damaged ones included).
        demos: demos read (damaged ones included).
        other_files: side-cars, replays and the definition read.
        errors: one per damaged file or demo (empty: all readable).
    """

    files: int = 0
    demos: int = 0
    other_files: int = 0
    errors: list[DatasetFileError] = dc.field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.errors

    def summary_line(self) -> str:
        """``"2 files, 8 demos, all readable"``, or how many are damaged."""
        extra = f" (and {self.other_files} other files)" if self.other_files else ""
        head = f"{_count(self.files, 'file')}, {_count(self.demos, 'demo')}{extra}"
        if self.ok:
            return f"{head}, all readable"
        bad_demos = sum(e.group is not None for e in self.errors)
        bad_files = len({e.path for e in self.errors if e.group is None})
        return (
            f"{head}: {_count(bad_files, 'file')} and {_count(bad_demos, 'demo')} "
            "damaged or unreadable"
        )


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _verify_set_file(path: Path, report: VerifyReport) -> None:
    report.files += 1
    try:
        with open_set_file(path) as (f, key):
            for attr in f.attrs:
                f.attrs[attr]
            groups = demo_groups(path, f)
            for i, name in groups.items():
                report.demos += 1
                try:
                    check_demo(path, f, name)
                    read_demo(path, f, key, i, name, clouds=True)
                except DatasetFileError as e:
                    report.errors.append(e)
    except DatasetFileError as e:
        report.errors.append(e)
    except Exception as e:  # damage the per-demo checks did not expect
        report.errors.append(DatasetFileError(path, f"{type(e).__name__}: {e}"))


def _verify_other(path: Path, report: VerifyReport) -> None:
    report.other_files += 1
    try:
        if path.suffix == ".h5":
            read_sidecar(path)
        elif path.suffix == ".npz":
            with zipfile.ZipFile(path) as z:
                bad = z.testzip()
            if bad is not None:
                raise ValueError(f"member {bad!r} fails its CRC check")
        else:
            yaml.safe_load(path.read_text(encoding="utf-8"))
    except Exception as e:
        reason = str(e).removeprefix(f"{path}: ")
        report.errors.append(DatasetFileError(path, reason))


def verify_dataset(directory: str | os.PathLike[str]) -> VerifyReport:
    """Reads everything under the dataset ``directory`` (see the module docstring).

    Raises:
        FileNotFoundError: ``directory`` is not a directory.
    """
    directory = Path(directory)
    if not directory.is_dir():
        raise FileNotFoundError(f"{directory}: no such dataset directory")
    report = VerifyReport()
    for path in sorted(directory.glob("*.h5")):
        if not path.name.startswith(".") and path.is_file():
            _verify_set_file(path, report)
    others = [
        *sorted((directory / FEATURES_DIR).glob("*.h5")),
        *sorted((directory / REPLAYS_DIR).glob("*.npz")),
        directory / DEFINITION_FILE,
    ]
    for path in others:
        if path.is_file() and not path.name.startswith("."):
            _verify_other(path, report)
    return report
