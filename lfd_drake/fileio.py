"""Atomic file writes: the one place where lfd_drake writes a file safely.

Everything the project saves (datasets aside, see :mod:`lfd_drake.data.store`) goes
through :func:`atomic_open`: the data is written to a temporary file in the target's
directory, flushed and fsync'ed, given the permissions a plain ``open`` would give
(``0o666`` less the umask; :func:`tempfile.mkstemp` alone would leave ``0o600``) and
renamed over the target. A crash leaves either the old file or the new one, never a
truncated one. An existing file is replaced only when ``overwrite`` is true.

One writer per kind of content, all on :func:`atomic_open`:
:func:`atomic_write_bytes`, :func:`atomic_write_text`, :func:`atomic_pickle`
(pickle, highest protocol), :func:`atomic_savez` (``numpy.savez`` archive,
compressed or not), :func:`atomic_torch_save` (``torch.save``) and
:func:`save_figure` (a matplotlib figure as PNG).
:func:`save_tagged_pickle` / :func:`load_tagged_pickle` are the format of the
fitted models saved by pickle: ``{"kind": <class name>, "model": <object>}``.
:func:`yaml_error_message` is the one line of a YAML syntax error for the readers
of YAML files (scenarios, dataset definitions).
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import os
import pickle
import tempfile
import warnings
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_open(
    path: str | os.PathLike[str], *, overwrite: bool = True
) -> Iterator[IO[bytes]]:
    """Opens a temporary binary file that replaces ``path`` when the block exits
    without an exception (and is removed when it raises).

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is false.
        IsADirectoryError: ``path`` is a directory.
    """
    path = Path(path)
    if path.is_dir():
        raise IsADirectoryError(f"{path}: is a directory; give a file name")
    if not overwrite and path.exists():
        raise FileExistsError(f"{path}: exists; pass overwrite=True to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(
            dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"
        )
    except OSError as e:  # named after the target, not the temporary file
        raise type(e)(e.errno, e.strerror, str(path)) from e
    try:
        with os.fdopen(fd, "wb") as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def atomic_write_bytes(
    path: str | os.PathLike[str], data: bytes, *, overwrite: bool = True
) -> None:
    """Writes ``data`` to ``path`` atomically (see :func:`atomic_open`)."""
    with atomic_open(path, overwrite=overwrite) as f:
        f.write(data)


def atomic_write_text(
    path: str | os.PathLike[str], text: str, *, overwrite: bool = True
) -> None:
    """Writes UTF-8 ``text`` to ``path`` atomically (see :func:`atomic_open`)."""
    atomic_write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


def atomic_pickle(
    path: str | os.PathLike[str], obj: Any, *, overwrite: bool = True
) -> None:
    """Pickles ``obj`` (highest protocol) to ``path`` atomically."""
    with atomic_open(path, overwrite=overwrite) as f:
        pickle.dump(obj, f, protocol=pickle.HIGHEST_PROTOCOL)


def save_tagged_pickle(
    path: str | os.PathLike[str], kind: str, obj: Any, *, overwrite: bool = True
) -> None:
    """Pickles ``{"kind": kind, "model": obj}`` to ``path`` atomically (read it
    back with :func:`load_tagged_pickle`)."""
    atomic_pickle(path, {"kind": kind, "model": obj}, overwrite=overwrite)


def load_tagged_pickle(path: str | os.PathLike[str], kind: str) -> Any:
    """The object a :func:`save_tagged_pickle` file of ``kind`` holds (pickle:
    only load trusted files).

    Raises:
        FileNotFoundError: ``path`` does not exist.
        ValueError: naming ``path``: not a pickle, or one of another kind.
    """
    path = Path(path)
    with open(path, "rb") as f:
        try:
            obj = pickle.load(f)
        except Exception as exc:  # noqa: BLE001 - unreadable / foreign file
            raise ValueError(f"{path}: not a readable {kind} file") from exc
    if not isinstance(obj, dict) or obj.get("kind") != kind:
        found = obj.get("kind") if isinstance(obj, dict) else type(obj).__name__
        raise ValueError(f"{path}: holds {found!r}, expected {kind!r}")
    return obj["model"]


def atomic_savez(
    path: str | os.PathLike[str],
    arrays: Mapping[str, np.ndarray],
    *,
    compressed: bool = False,
    overwrite: bool = True,
) -> None:
    """Writes ``arrays`` as a ``numpy.savez`` archive (``numpy.savez_compressed``
    with ``compressed``) to ``path`` atomically (the name is used as given: no
    ``.npz`` is appended)."""
    save = np.savez_compressed if compressed else np.savez
    with atomic_open(path, overwrite=overwrite) as f:
        save(f, **arrays)


def atomic_torch_save(
    path: str | os.PathLike[str], obj: Any, *, overwrite: bool = True
) -> None:
    """``torch.save`` of ``obj`` to ``path`` atomically."""
    import torch  # heavy and only needed here: not imported with this module

    with atomic_open(path, overwrite=overwrite) as f:
        torch.save(obj, f)


class LockedError(RuntimeError):
    """Another process holds the :func:`exclusive_lock`."""


@contextlib.contextmanager
def exclusive_lock(path: str | os.PathLike[str], busy: str) -> Iterator[None]:
    """Holds an exclusive ``flock`` on the file ``path`` (created if missing) for
    the block; the OS releases it when the process ends, however it ends.

    On a file system without ``flock`` support (some NFS mounts) the block runs
    unlocked, with a :class:`RuntimeWarning` naming ``path``: the work is not
    refused, but nothing then stops a second process.

    Raises:
        LockedError: ``busy``, when another process holds it.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise LockedError(busy) from None
        except OSError as e:  # ENOLCK, EOPNOTSUPP, ...: no locks on this mount
            warnings.warn(
                f"{path}: cannot lock it ({e.strerror or e}); going on unlocked, so "
                "nothing stops a second process from writing the same files",
                RuntimeWarning,
                stacklevel=3,
            )
        yield
    finally:
        os.close(fd)


def lock_held(path: str | os.PathLike[str]) -> bool:
    """Whether an :func:`exclusive_lock` on ``path`` is held now (by another process,
    or by another open of it in this one: ``flock`` locks belong to the open file)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:  # no locks on this file system: nothing can hold one
        return False
    finally:
        os.close(fd)
    return False


def save_figure(
    fig: Any, path: str | os.PathLike[str], dpi: int = 120, *, tight: bool = True
) -> None:
    """A matplotlib figure as a PNG at ``path``, written atomically (replacing);
    ``tight`` crops it to its artists (``bbox_inches="tight"``)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight" if tight else None)
    atomic_write_bytes(path, buf.getvalue())


def yaml_error_message(where: str, exc: BaseException) -> str:
    """``where: YAML syntax error at line L, column C: problem`` for PyYAML's
    ``yaml.YAMLError`` ``exc`` (its ``problem_mark``, 0-based, when it has one)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc)
    if mark is None:
        return f"{where}: YAML syntax error: {problem}"
    return (
        f"{where}: YAML syntax error at line {mark.line + 1}, column "
        f"{mark.column + 1}: {problem}"
    )
