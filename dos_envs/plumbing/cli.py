"""CleanRL-style command lines: a command's arguments are one dataclass, so that a script, a test and a notebook
build the same object (`Args(out="x")`) and `--help` cannot drift from what the code reads. Every command of
the project parses through here, in one style:

- each field is a `--flag` (dashes or underscores), its help the `help` of `option()` and its default the
  field's, shown in `--help` beside every option;
- a bool is a switch: `--twins` / `--no-twins` (and `--twins=true|false`, so that a value can be passed on);
- a list (`list[X]`, `tuple[X, ...]`, `Sequence[X]`) takes one or more values, each of which may be a
  comma-separated list: `--cases 5 6 7` is `--cases 5,6,7`;
- a dict is a JSON object: `--agent-kwargs '{"gain": 0.5}'`;
- a field declared `option(positional=True)` (a list) takes the words that are not options, as typed (no
  comma splitting): `dos-train` reads its `key=value` config overrides so;
- a value that `__post_init__` refuses (a ValueError) is reported like a malformed flag: usage, then
  `<prog>: error: <message>`, exit status 2.

A command with subcommands (`dos-train train|eval|plot|ablations`) is one dataclass per subcommand, parsed by
`parse_command`; it may name a default subcommand, run when the first word is none of them, so that
`dos-train --config X` keeps meaning `dos-train train --config X`.
"""
from __future__ import annotations

import argparse
import collections.abc
import dataclasses
import inspect
import json
import sys
import textwrap
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any, TypeVar, get_args, get_origin, get_type_hints

A = TypeVar("A")
_HELP = ("-h", "--help")
_ITEM_NAMES = {int: "integers", float: "numbers"}


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"not a boolean: {text!r}")


def json_object(text: str, flag: str) -> dict:
    """`text` (the value of the command-line option `flag`) parsed as a JSON object; a ValueError whose
    message names the flag otherwise, for the command to print as its one-line refusal."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{flag} is not valid JSON ({err}): {text!r}") from None
    if not isinstance(value, dict):
        raise ValueError(f"{flag} must be a JSON object ({{...}}), got {text!r}")
    return value


def option(default: Any = dataclasses.MISSING, help: str = "", *, choices: Sequence[Any] | None = None,
           metavar: str | None = None, positional: bool = False, **kwargs: Any) -> Any:
    """A dataclass field with its command-line help (and, optionally, the values it may take, the name its
    value has in the usage line, or `positional` for the words that are no option), so the help is written
    once, beside the default. No default (and no `default_factory`): the option is required."""
    metadata = {"help": help, "choices": choices, "metavar": metavar, "positional": positional}
    return dataclasses.field(default=default, metadata=metadata, **kwargs)


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Descriptions as written (they hold example command lines); option help wrapped."""


class _Switch(argparse.Action):
    """A bool field: `--x` sets it, `--no-x` clears it (`--x=false` is rewritten to `--no-x` beforehand)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: Any) -> None:
        negated = [f"--no-{flag[2:]}" for flag in option_strings]
        super().__init__([*option_strings, *negated], dest, nargs=0, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # noqa: ARG002
        setattr(namespace, self.dest, not option_string.startswith("--no-"))


class _Json(argparse.Action):
    """A dict field: its value a JSON object (`json_object`, whose message already names the flag)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        try:
            setattr(namespace, self.dest, json_object(values, option_string))
        except ValueError as err:
            parser.error(str(err))


class _Items(argparse.Action):
    """A list option: its values, each split at commas, each converted to the item type."""

    def __init__(self, option_strings: list[str], dest: str, item: type = str, **kwargs: Any) -> None:
        self.item = item
        super().__init__(option_strings, dest, nargs="+", **kwargs)

    def __call__(self, parser, namespace, values, option_string=None) -> None:  # noqa: ARG002
        words = [word.strip() for value in values for word in value.split(",") if word.strip()]
        try:
            setattr(namespace, self.dest, [self.item(word) for word in words])
        except ValueError:
            kind = _ITEM_NAMES.get(self.item, f"{getattr(self.item, '__name__', 'item')} values")
            raise argparse.ArgumentError(self, f"expected comma-separated {kind}, got {' '.join(values)!r}") from None


def _kind(hint: Any) -> tuple[Any, bool]:
    """(the type a value is read as, whether the field is a list) of a field's annotation: `X | None` is X,
    `str | Path` its first member, `list[X]`, `tuple[X, ...]` and `Sequence[X]` lists of X."""
    origin, members = get_origin(hint), [t for t in get_args(hint) if t is not type(None)]
    if origin in (typing.Union, types.UnionType):
        return _kind(members[0])
    if origin in (list, tuple, collections.abc.Sequence):
        return members[0], True
    if origin is dict:
        return dict, False
    return hint, False


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


def _shown(value: Any) -> str:
    """A default as it would be typed on the command line."""
    if isinstance(value, dict):
        return json.dumps(value)
    if isinstance(value, (list, tuple)):
        return ",".join(map(str, value)) or "none"
    if value is None:
        return "none"
    return repr(value) if value == "" else str(value)


def _add_fields(parser: argparse.ArgumentParser, cls: type) -> set[str]:
    """One argument per field of the dataclass `cls`; returns the option strings of its switches."""
    hints, switches = get_type_hints(cls), set()
    for f in dataclasses.fields(cls):
        base, is_list = _kind(hints[f.name])
        meta, default = f.metadata, _default(f)
        required = default is dataclasses.MISSING
        text = (meta.get("help") or "") + (" (required)" if required else f" (default: {_shown(default)})")
        kwargs: dict[str, Any] = {"help": text.strip().replace("%", "%%")}
        if meta.get("metavar"):
            kwargs["metavar"] = meta["metavar"]
        if meta.get("choices") is not None:
            kwargs["choices"] = meta["choices"]
        if meta.get("positional"):
            if not is_list:
                raise TypeError(f"{cls.__name__}.{f.name}: a positional field must be a list")
            parser.add_argument(f.name, nargs="*", type=base, default=default, **kwargs)
            continue
        flags = list(dict.fromkeys([f"--{f.name.replace('_', '-')}", f"--{f.name}"]))
        if not required:
            kwargs["default"] = default
        if base is bool:
            parser.add_argument(*flags, dest=f.name, action=_Switch, required=required, **kwargs)
            switches.update(flags)
        elif is_list:
            parser.add_argument(*flags, dest=f.name, action=_Items, item=base, required=required, **kwargs)
        elif base is dict:
            kwargs.setdefault("metavar", "JSON")
            parser.add_argument(*flags, dest=f.name, action=_Json, required=required, **kwargs)
        else:
            parser.add_argument(*flags, dest=f.name, type=base, required=required, **kwargs)
    return switches


def _switch_values(argv: list[str], switches: set[str], parser: argparse.ArgumentParser) -> list[str]:
    """`--x=true` as `--x` and `--x=false` as `--no-x`, for the switches among `argv` (up to a `--`)."""
    result = []
    for i, word in enumerate(argv):
        if word == "--":
            return result + argv[i:]
        flag, sep, value = word.partition("=")
        if sep and flag in switches:
            try:
                word = flag if _bool(value) else f"--no-{flag[2:]}"
            except ValueError as err:
                parser.error(f"argument {flag}: {err}")
        result.append(word)
    return result


def _description(cls: type, description: str | None) -> str | None:
    """`description`, else the class's own docstring (not the signature dataclass writes in its place)."""
    if description is not None:
        return description
    doc = cls.__dict__.get("__doc__")
    return inspect.cleandoc(doc) if doc and not doc.startswith(cls.__name__ + "(") else None


def _build(cls: type[A], namespace: argparse.Namespace, parser: argparse.ArgumentParser) -> A:
    try:
        return cls(**vars(namespace))
    except ValueError as err:
        parser.error(str(err))


def parse_args(cls: type[A], argv: Sequence[str] | None = None, *, prog: str | None = None,
               description: str | None = None) -> A:
    """`argv` (default: the process's) parsed into an instance of the dataclass `cls` (module docstring)."""
    parser = argparse.ArgumentParser(prog=prog, description=_description(cls, description), formatter_class=_Formatter)
    return _parse(cls, parser, _add_fields(parser, cls), list(sys.argv[1:] if argv is None else argv))


def _parse(cls: type[A], parser: argparse.ArgumentParser, switches: set[str], argv: list[str]) -> A:
    """Options and positional words in any order (`--config X a=1 --resume b=2`)."""
    return _build(cls, parser.parse_intermixed_args(_switch_values(argv, switches, parser)), parser)


def parse_command(commands: Mapping[str, type], argv: Sequence[str] | None = None, *, prog: str,
                  description: str | None = None, default: str | None = None) -> tuple[str, Any]:
    """(the subcommand's name, its dataclass instance) of `argv`: `commands` maps each name to its dataclass,
    whose docstring's first line lists it in `<prog> --help` and whose docstring is its own `--help`. With
    `default`, a first word that names no subcommand (an option, or nothing at all) runs that one."""
    if default is not None and default not in commands:
        raise ValueError(f"default command {default!r} is not one of {list(commands)}")
    epilog = None if default is None else textwrap.fill(
        f"Without a command, {prog} runs `{default}`: `{prog} [options]` is `{prog} {default} [options]`. "
        f"`{prog} COMMAND --help` lists a command's options.", width=100)
    parser = argparse.ArgumentParser(prog=prog, description=description, epilog=epilog, formatter_class=_Formatter)
    chooser = parser.add_subparsers(dest="_command", metavar="COMMAND", required=True,
                                    title="commands" + ("" if default is None else f" (default: {default})"))
    parsers, switches = {}, {}
    for name, cls in commands.items():
        text = _description(cls, None)
        parsers[name] = chooser.add_parser(name, help=text.splitlines()[0] if text else None, description=text,
                                           formatter_class=_Formatter)
        switches[name] = _add_fields(parsers[name], cls)
    argv = list(sys.argv[1:] if argv is None else argv)
    if default is not None and (not argv or (argv[0] not in commands and argv[0] not in _HELP)):
        argv.insert(0, default)
    if not argv or argv[0] not in commands:
        parser.parse_args(argv)  # the top-level help, or the error naming the valid commands; exits
    name = argv[0]
    return name, _parse(commands[name], parsers[name], switches[name], argv[1:])
