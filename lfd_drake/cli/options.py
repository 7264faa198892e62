"""Command-line options derived from dataclasses, and the one way to register a
command.

A dataclass field is an option when its ``metadata`` has a ``help``
(:mod:`lfd_drake.experiments.settings` and :mod:`lfd_drake.tools.settings` declare
them that way). The metadata may also give ``flag`` (a name or a tuple of names;
default ``--field-name``), ``choices``, ``metavar``, ``parse`` (a function from the
option's text to the field's value; its ``ValueError`` or ``OSError`` is reported
as argparse reports a bad value), ``group`` (the title of the argument group the
option goes in) and, for a number, its bounds: ``min`` (inclusive; default 0, so
counts, seeds and durations are never negative; ``None``: unbounded),
``positive`` (``True``: strictly above 0, for durations, rates and factors) and
``max`` (inclusive). Every ``float`` option must be finite (:func:`number`).
The type comes from the field's annotation (``int``, ``float``,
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
no torch, hmmlearn or Drake; :func:`add_commands` registers several
(:class:`Command`, made by decorating each command's options function with
:func:`command`).
"""

from __future__ import annotations

import argparse
import dataclasses as dc
import importlib
import inspect
import math
import types
import typing
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

__all__ = [
    "EXECUTION_TITLE",
    "Command",
    "add_command",
    "add_commands",
    "add_options",
    "command",
    "from_args",
    "number",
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


def _parse_type(parse: Callable[[str], Any]) -> Callable[[str], Any]:
    """``parse`` as an argparse type: its ``ValueError`` / ``OSError`` (e.g. a
    missing file) is an argparse error with the exception's message."""

    def convert(text: str) -> Any:
        try:
            return parse(text)
        except (ValueError, OSError) as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    convert.__name__ = parse.__name__
    return convert


def number(
    kind: type = int,
    *,
    min: float | None = 0,  # noqa: A002 - the metadata's key
    positive: bool = False,
    max: float | None = None,  # noqa: A002
) -> Callable[[str], Any]:
    """An argparse type for a number option: ``kind`` (``int`` or ``float``) of
    the text, finite, ``>= min`` (``None``: no lower bound), ``> 0`` with
    ``positive`` and ``<= max``; otherwise an argparse error saying which."""

    def convert(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            what = "an integer" if kind is int else "a number"
            raise argparse.ArgumentTypeError(f"expects {what}, got {text!r}") from None
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
        if positive and value <= 0:
            raise argparse.ArgumentTypeError(f"must be positive, got {text}")
        if min is not None and value < min:
            raise argparse.ArgumentTypeError(f"must be >= {min}, got {text}")
        if max is not None and value > max:
            raise argparse.ArgumentTypeError(f"must be <= {max}, got {text}")
        return value

    convert.__name__ = kind.__name__
    return convert


def _field_type(field: dc.Field, annotation: Any) -> Callable[[str], Any]:
    """The argparse type of a (non-switch) field's option: its ``parse``, or its
    base type, a number with the metadata's bounds (:func:`number`)."""
    md = field.metadata
    if md.get("parse") is not None:
        return _parse_type(md["parse"])
    base = _base_type(annotation)
    if base in (int, float):
        return number(
            base,
            min=md.get("min", 0),
            positive=md.get("positive", False),
            max=md.get("max"),
        )
    return base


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
    group of it (a field's ``metadata["group"]``: to the group of that title).
    ``defaults``: the options default to the fields' defaults in the parsed
    namespace (for handlers that read the namespace; by default an option not
    given is absent, see :func:`from_args`)."""
    target = parser.add_argument_group(title) if title else parser
    groups: dict[str, Any] = {}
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
            kw["type"] = _field_type(f, hints[f.name])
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
        if "group" in md and md["group"] not in groups:
            groups[md["group"]] = parser.add_argument_group(md["group"])
        (groups[md["group"]] if "group" in md else target).add_argument(*flags, **kw)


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


@dc.dataclass(frozen=True)
class Command:
    """A command to register (:func:`add_commands`): the arguments of
    :func:`add_command` and ``options``, the function that adds the command's
    options to its parser. Made by the decorator :func:`command`."""

    name: str
    handler: str
    options: Callable[[argparse.ArgumentParser], None]
    help: str
    description: str | None = None


def command(
    name: str, handler: str
) -> Callable[[Callable[[argparse.ArgumentParser], None]], Command]:
    """Decorates the function that adds a command's options: the :class:`Command`
    ``name`` whose handler is ``handler`` (``"module:function"``). The function's
    docstring is the command's help: its first paragraph the help in the list of
    commands, the paragraphs after it the description of the command's
    ``--help`` (default: the help)."""

    def make(options: Callable[[argparse.ArgumentParser], None]) -> Command:
        first, _, rest = inspect.cleandoc(options.__doc__ or "").partition("\n\n")
        # argparse re-wraps both: a paragraph's lines joined by spaces.
        description = " ".join(rest.split()) or None
        return Command(name, handler, options, " ".join(first.split()), description)

    return make


def add_commands(subparsers: Any, commands: Iterable[Command]) -> None:
    """Register the ``commands`` (:func:`add_command`, then their options)."""
    for c in commands:
        p = add_command(
            subparsers, c.name, c.handler, help=c.help, description=c.description
        )
        c.options(p)


def run_handler(args: argparse.Namespace) -> int:
    """Import and call the handler of the parsed command (:func:`add_command`)."""
    module, _, function = args.handler.partition(":")
    fn = getattr(importlib.import_module(module), function)
    return int(fn(args) or 0)
