"""Command lines from dataclasses: one flag per field, named after it, typed by its annotation.

``train.py``, ``sweep.py`` and ``python -m agents.integrations.rllib`` each describe their flags
as a dataclass of defaults (CleanRL's ``Args``); this builds their parsers.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any


class Parser(argparse.ArgumentParser):
    """argparse with errors on one line, at argparse's exit status."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


# Annotations a flag may have (as strings: the dataclasses use ``from __future__ import annotations``).
_TYPES = {"int": int, "float": float, "str": str, "float | None": float, "int | None": int}


def flag(name: str) -> str:
    """The flag of a field: ``total_timesteps`` -> ``--total-timesteps`` (a trailing ``_`` dropped)."""
    return "--" + name.rstrip("_").replace("_", "-")


def parser_of(cls: Any, prog: str, description: str | None = None, suppress: bool = False,
              appended: tuple[str, ...] = ()) -> Parser:
    """The command line of the dataclass ``cls``, ``description`` its ``--help`` text: one flag per
    field, ``--[no-]name`` for a bool, a repeatable flag for the fields in ``appended`` (lists), else
    a value of the field's type. With ``suppress`` only the flags given end up in the namespace (to
    tell them from defaults)."""
    parser = Parser(prog=prog, description=description, formatter_class=argparse.RawDescriptionHelpFormatter,
                    allow_abbrev=False)
    for field in dataclasses.fields(cls):
        default = argparse.SUPPRESS if suppress else (
            field.default_factory() if field.default_factory is not dataclasses.MISSING else field.default)
        if field.name in appended:
            parser.add_argument(flag(field.name), dest=field.name, action="append", default=default,
                                metavar="VALUE")
        elif str(field.type) in ("bool", "<class 'bool'>"):
            parser.add_argument(flag(field.name), dest=field.name, action=argparse.BooleanOptionalAction,
                                default=default)
        else:
            kind = _TYPES.get(str(field.type))
            if kind is None:
                raise TypeError(f"{cls.__name__}.{field.name}: no flag type for the annotation {field.type!r}")
            parser.add_argument(flag(field.name), dest=field.name, type=kind, default=default)
    return parser


def parse(cls: Any, argv: list[str] | None, prog: str, description: str | None = None,
          appended: tuple[str, ...] = ()) -> tuple[Any, Parser]:
    """(an instance of the dataclass ``cls`` from ``argv``, its parser for further errors)."""
    parser = parser_of(cls, prog, description, appended=appended)
    return cls(**vars(parser.parse_args(argv))), parser


def to_argv(values: dict[str, Any]) -> list[str]:
    """The command line that sets fields by name: ``{"seed": 2, "progress_bar": False}`` ->
    ``["--seed", "2", "--no-progress-bar"]``."""
    argv: list[str] = []
    for name, value in values.items():
        if isinstance(value, bool):
            argv.append(flag(name) if value else "--no-" + flag(name)[2:])
        else:
            argv += [flag(name), str(value)]
    return argv
