"""CleanRL-style command lines: a script's arguments are one dataclass; each field is a `--flag` (dashes or
underscores) with the field's default and the `help` text from the field's metadata."""
from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from typing import Any, TypeVar, get_type_hints

A = TypeVar("A")


def _bool(text: str) -> bool:
    if text.lower() in ("1", "true", "yes", "on"):
        return True
    if text.lower() in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"not a boolean: {text!r}")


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


def option(default: Any = dataclasses.MISSING, help: str = "", **kwargs: Any) -> Any:
    """A dataclass field with its command-line help (read by `parse_args`), so the help is written once."""
    return dataclasses.field(default=default, metadata={"help": help}, **kwargs)


def parse_args(cls: type[A], argv: Sequence[str] | None = None, description: str | None = None) -> A:
    """Parse `argv` into an instance of the dataclass `cls` (str, int, float, bool and `X | None` fields)."""
    parser = argparse.ArgumentParser(description=description or cls.__doc__,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        kind = hints[f.name]
        base = next((t for t in getattr(kind, "__args__", ()) if t is not type(None)), kind)
        flags = dict.fromkeys([f"--{f.name.replace('_', '-')}", f"--{f.name}"])
        extra = {"nargs": "?", "const": True} if base is bool else {}  # `--flag` alone means true
        parser.add_argument(*flags, dest=f.name, default=f.default,
                            type=_bool if base is bool else base, help=f.metadata.get("help", " "), **extra)
    return cls(**vars(parser.parse_args(argv)))
