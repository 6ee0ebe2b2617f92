"""Frozen-dataclass configurations: checks of their fields, and their command-line form.

Convention: every config calls :func:`check_fields` in ``__post_init__``, which refuses a field
whose value does not match its annotation: ``int`` (not bool, not float), ``float`` (a finite
real number: NaN and inf are refused), ``bool``, ``str``, ``tuple[X, ...]``, a nested config,
and ``Literal[...]`` (one of the listed values); ranges are each config's own checks
(:func:`check_range` words them alike). :func:`add_config_arguments` shows ``Literal`` values
as argparse ``choices``. Every field becomes ``--field-name`` with its default and
``metadata["help"]``; booleans become ``--flag`` / ``--no-flag``; tuples take several values; a
field that is itself a config dataclass (a nested ``EstimatorConfig``, say) contributes its own
fields as options at the same level, so ``ove6d bench --topk 30`` sets
``BenchConfig.estimator.topk``; the nested field's ``metadata["hide"]`` names options the outer
config sets itself (they keep their defaults).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
import typing
from typing import Any, Literal, TypeVar

T = TypeVar("T")


def literal_choices(kind: Any) -> tuple | None:
    """The allowed values of a ``Literal`` type or of a tuple of one; None for other types."""
    if typing.get_origin(kind) is tuple:
        kind = typing.get_args(kind)[0]
    return typing.get_args(kind) if typing.get_origin(kind) is Literal else None


def check_fields(config: Any) -> None:
    """Raise ``TypeError`` (wrong type) or ``ValueError`` (NaN/inf, a value outside a
    ``Literal``'s choices) naming the field of the dataclass instance ``config``."""
    hints = typing.get_type_hints(type(config))
    for f in dataclasses.fields(config):
        problem = _mismatch(getattr(config, f.name), hints[f.name])
        if problem is not None:
            error, text = problem
            raise error(f"{type(config).__name__}.{f.name} {text}")


def check_range(config: Any, name: str, low: float | None = None, high: float | None = None,
                low_open: bool = False) -> None:
    """Raise ``ValueError`` unless ``low <= config.name <= high`` (``low <`` when ``low_open``);
    None: no bound on that side."""
    value = getattr(config, name)
    below = low is not None and (value <= low if low_open else value < low)
    if below or (high is not None and value > high):
        lo = "" if low is None else f"{'(' if low_open else '['}{low}, "
        hi = "" if high is None else f"{high}]"
        where = f"{lo or '(-inf, '}{hi or 'inf)'}"
        raise ValueError(f"{type(config).__name__}.{name} must lie in {where}, got {value!r}")


def _mismatch(value: Any, kind: Any) -> tuple[type[Exception], str] | None:
    """Why ``value`` does not fit the annotation ``kind`` (error class, text), or None."""
    origin = typing.get_origin(kind)
    if origin is Literal:
        allowed = typing.get_args(kind)
        return None if value in allowed else (ValueError, f"must be one of {allowed}, got "
                                               f"{value!r}")
    if origin is tuple:
        if not isinstance(value, tuple):
            return TypeError, f"must be a tuple, got {type(value).__name__} {value!r}"
        problems = (_mismatch(item, typing.get_args(kind)[0]) for item in value)
        return next((p for p in problems if p is not None), None)
    if kind is bool:
        ok = isinstance(value, bool)
    elif kind is int:
        ok = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    elif kind is float:
        if not isinstance(value, numbers.Real) or isinstance(value, bool):
            return TypeError, f"must be a number, got {type(value).__name__} {value!r}"
        return None if math.isfinite(value) else (ValueError, f"must be finite, got {value!r}")
    elif kind is str or dataclasses.is_dataclass(kind):
        ok = isinstance(value, kind)
    else:
        return None  # other annotations are the config's own business
    name = getattr(kind, "__name__", str(kind))
    return None if ok else (TypeError, f"must be {name}, got {type(value).__name__} {value!r}")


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
