"""Frozen-dataclass configurations: checks of their typed choices, and their command-line form.

Convention: a field typed ``Literal[...]`` (or ``tuple[Literal[...], ...]``) may only hold one
of the listed values; :func:`check_choices` enforces it (every config calls it in
``__post_init__``) and :func:`add_config_arguments` shows the values as argparse ``choices``.
Every field becomes ``--field-name`` with its default and ``metadata["help"]``; booleans
become ``--flag`` / ``--no-flag``; tuples take several values; a field that is itself a config
dataclass (a nested ``EstimatorConfig``, say) contributes its own fields as options at the
same level, so ``ove6d bench --topk 30`` sets ``BenchConfig.estimator.topk``; the nested
field's ``metadata["hide"]`` names options the outer config sets itself (they keep their
defaults).
"""

from __future__ import annotations

import argparse
import dataclasses
import typing
from typing import Any, Literal, TypeVar

T = TypeVar("T")


def literal_choices(kind: Any) -> tuple | None:
    """The allowed values of a ``Literal`` type or of a tuple of one; None for other types."""
    if typing.get_origin(kind) is tuple:
        kind = typing.get_args(kind)[0]
    return typing.get_args(kind) if typing.get_origin(kind) is Literal else None


def check_choices(config: Any) -> None:
    """Raise ``ValueError`` naming the field when a ``Literal`` field of the dataclass
    instance ``config`` holds a value outside its choices."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        allowed = literal_choices(hints[f.name])
        if allowed is None:
            continue
        value = getattr(config, f.name)
        values = value if typing.get_origin(hints[f.name]) is tuple else (value,)
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ValueError(f"{type(config).__name__}.{f.name} must be one of {allowed}, "
                             f"got {bad[0]!r}")


def _default(f: dataclasses.Field) -> Any:
    return f.default if f.default is not dataclasses.MISSING else f.default_factory()


def _flat_fields(config_cls: type, defaults: Any = None, hide: tuple[str, ...] = ()
                 ) -> list[tuple[dataclasses.Field, Any, Any]]:
    """(field, type, default) of every option of ``config_cls``, nested configs flattened
    (their defaults taken from the outer field's default instance), ``hide`` left out."""
    hints = typing.get_type_hints(config_cls)
    out: list[tuple[dataclasses.Field, Any, Any]] = []
    for f in dataclasses.fields(config_cls):
        if f.name in hide:
            continue
        default = _default(f) if defaults is None else getattr(defaults, f.name)
        if dataclasses.is_dataclass(hints[f.name]):
            out += _flat_fields(hints[f.name], default, tuple(f.metadata.get("hide", ())))
        else:
            out.append((f, hints[f.name], default))
    names = [f.name for f, _, _ in out]
    clashes = sorted({n for n in names if names.count(n) > 1})
    if clashes:
        raise TypeError(f"{config_cls.__name__}: nested configs repeat the options {clashes}")
    return out


def add_config_arguments(parser: argparse.ArgumentParser, config_cls: type) -> None:
    """Add one option per field of the dataclass ``config_cls`` (nested configs flattened)."""
    for f, kind, default in _flat_fields(config_cls):
        flag = "--" + f.name.replace("_", "-")
        help_text = f.metadata.get("help", "")
        choices = literal_choices(kind)
        if kind is bool:
            parser.add_argument(flag, dest=f.name, action=argparse.BooleanOptionalAction,
                                default=default, help=help_text)
        elif typing.get_origin(kind) is tuple:
            item = type(choices[0]) if choices else typing.get_args(kind)[0]
            parser.add_argument(flag, dest=f.name, type=item, nargs="+", default=default,
                                choices=choices,
                                help=f"{help_text} (default: {' '.join(map(str, default))})")
        else:
            item = type(choices[0]) if choices else kind
            parser.add_argument(flag, dest=f.name, type=item, default=default, choices=choices,
                                help=f"{help_text} (default: {default})")


def config_from_args(config_cls: type[T], args: argparse.Namespace, defaults: Any = None) -> T:
    """Build ``config_cls`` (and its nested configs) from the options added by
    :func:`add_config_arguments`; options it did not add (hidden ones) keep their defaults."""
    values: dict[str, Any] = {}
    hints = typing.get_type_hints(config_cls)
    for f in dataclasses.fields(config_cls):
        kind = hints[f.name]
        if dataclasses.is_dataclass(kind):
            nested = _default(f) if defaults is None else getattr(defaults, f.name)
            values[f.name] = config_from_args(kind, args, nested)
        elif hasattr(args, f.name):
            value = getattr(args, f.name)
            values[f.name] = tuple(value) if typing.get_origin(kind) is tuple else value
        elif defaults is not None:
            values[f.name] = getattr(defaults, f.name)
    return config_cls(**values)
