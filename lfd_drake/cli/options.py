"""Command-line options derived from dataclasses, and the one way to register a
command.

A dataclass field is an option when its ``metadata`` has a ``help``
(:mod:`lfd_drake.experiments.settings` declares them that way). The metadata may
also give ``flag`` (a name or a tuple of names; default ``--field-name``),
``choices``, ``metavar`` and ``parse`` (a function from the option's text to the
field's value). The type comes from the field's annotation (``int``, ``float``,
``str``, or one of them in a union: ``int | None``, ``str | Sequence[str]``); a
``bool`` field is a switch (``store_true``, or ``store_false`` for a ``--no-...``
flag). A field without a default is a required option.

The options have no argparse default: :func:`from_args` passes only the options
given on the command line, so the dataclass's defaults (or those of a
constructor such as ``RlSettings.quick``) are the only ones. The help shows the
dataclass default.

:func:`add_command` registers a (sub-)command with its handler named as
``"module:function"``: the handler's module is imported only when the command runs
(:func:`run_handler`), so that building the parser (``lfd-drake --help``) imports
no torch, hmmlearn or Drake.
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import importlib
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

__all__ = [
    "EXECUTION_TITLE",
    "add_command",
    "add_options",
    "from_args",
    "option_names",
    "run_handler",
]

T = TypeVar("T")

#: Title of the argument group of :class:`lfd_drake.experiments.settings.Execution`.
EXECUTION_TITLE = "parallel execution"


def _base_type(annotation: Any) -> Any:
    """``int`` / ``float`` / ``str`` / ``bool`` of an annotation (the first of them
    in a union)."""
    if annotation in (int, float, str, bool):
        return annotation
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        for arg in typing.get_args(annotation):
            if arg in (int, float, str, bool):
                return arg
    raise TypeError(f"no command-line type for {annotation!r}; give metadata 'parse'")


def _flags(field: dc.Field) -> tuple[str, ...]:
    flag = field.metadata.get("flag", "--" + field.name.replace("_", "-"))
    return (flag,) if isinstance(flag, str) else tuple(flag)


def option_names(cls: type) -> list[str]:
    """The names of ``cls``'s fields that are command-line options."""
    return [f.name for f in dc.fields(cls) if "help" in f.metadata]


def add_options(
    parser: argparse.ArgumentParser | Any,
    cls: type,
    *,
    exclude: Iterable[str] = (),
    title: str | None = None,
    defaults: bool = False,
) -> None:
    """Add an option for every field of the dataclass ``cls`` that has a ``help``
    (except ``exclude``), to ``parser`` or, with ``title``, to a new argument
    group of it. ``defaults``: the options default to the fields' defaults in the
    parsed namespace (for handlers that read the namespace; by default an option
    not given is absent, see :func:`from_args`)."""
    target = parser.add_argument_group(title) if title else parser
    hints = typing.get_type_hints(cls)
    skip = set(exclude)
    for f in dc.fields(cls):
        md = f.metadata
        if "help" not in md or f.name in skip:
            continue
        required = f.default is dc.MISSING and f.default_factory is dc.MISSING
        default = f.default if defaults and not required else argparse.SUPPRESS
        kw: dict[str, Any] = {"dest": f.name, "default": default}
        typ = bool if md.get("parse") is None and hints[f.name] is bool else None
        flags = _flags(f)
        if typ is bool:
            off = flags[0].startswith("--no-")
            kw["action"] = "store_false" if off else "store_true"
            kw["help"] = md["help"]
        else:
            kw["type"] = md.get("parse") or _base_type(hints[f.name])
            if "choices" in md:
                kw["choices"] = md["choices"]
            else:
                name = flags[0].lstrip("-").replace("-", "_").upper()
                kw["metavar"] = md.get("metavar", name)
            kw["required"] = required
            kw["help"] = md["help"]
            if not required and f.default not in (None, ""):
                kw["help"] += f" (default {f.default})"
        kw["help"] = kw["help"].replace("%", "%%")
        target.add_argument(*flags, **kw)


def from_args(cls: Callable[..., T], args: argparse.Namespace, **overrides: Any) -> T:
    """``cls(**given)``: the options of ``cls``'s fields that the command line gave
    (``vars(args)``), updated by ``overrides``. ``cls`` may also be a constructor
    of the dataclass (e.g. ``RlSettings.quick``)."""
    target = getattr(cls, "__self__", cls)  # a classmethod's class
    names = {f.name for f in dc.fields(target)}
    given = {k: v for k, v in vars(args).items() if k in names}
    return cls(**{**given, **overrides})


def add_command(
    subparsers: Any,
    name: str,
    handler: str,
    *,
    help: str,
    description: str | None = None,
) -> argparse.ArgumentParser:
    """A sub-command ``name`` of ``subparsers`` whose handler is the function
    ``"module:function"`` (called with the parsed arguments, returning the exit
    status; imported when the command runs)."""
    p = subparsers.add_parser(name, help=help, description=description or help)
    p.set_defaults(handler=handler, command_name=p.prog)
    return p


def run_handler(args: argparse.Namespace) -> int:
    """Import and call the handler of the parsed command (:func:`add_command`)."""
    module, _, function = args.handler.partition(":")
    fn = getattr(importlib.import_module(module), function)
    return int(fn(args) or 0)
