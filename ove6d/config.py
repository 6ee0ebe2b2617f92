"""Frozen-dataclass configurations exposed as command-line options.

Every field of a config dataclass becomes ``--field-name`` with the field's default and its
``metadata["help"]``; booleans become ``--flag`` / ``--no-flag``; tuples take several values.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any, TypeVar

T = TypeVar("T")


def add_config_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """Add one option per field of the dataclass ``config_cls`` to ``parser``."""
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        flag = "--" + f.name.replace("_", "-")
        kind = hints[f.name]
        help_text = f.metadata.get("help", "")
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        if kind is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=default, help=help_text)
        elif typing.get_origin(kind) is tuple:
            item = typing.get_args(kind)[0]
            parser.add_argument(flag, dest=f.name, type=item, nargs="+", default=default,
                                help=f"{help_text} (default: {' '.join(map(str, default))})")
        else:
            parser.add_argument(flag, dest=f.name, type=kind, default=default,
                                help=f"{help_text} (default: {default})")


def config_from_args(config_cls: type[T], args: argparse.Namespace) -> T:
    """Build ``config_cls`` from the parsed options added by :func:`add_config_arguments`."""
    values: dict[str, Any] = {}
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        value = getattr(args, f.name)
        values[f.name] = tuple(value) if typing.get_origin(hints[f.name]) is tuple else value
    return config_cls(**values)
