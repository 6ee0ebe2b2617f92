import argparse
import math
from dataclasses import dataclass, field
from typing import Literal

import pytest

from ove6d.config import add_config_arguments, check_fields, check_range, config_from_args


@dataclass(frozen=True)
class Inner:
    level: Literal["low", "high"] = "low"
    gain: float = 1.0

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "gain", 0, 10, low_open=True)


@dataclass(frozen=True)
class Outer:
    steps: int = 3
    rate: float = 0.5
    enabled: bool = True
    name: str = "x"
    sizes: tuple[int, ...] = (1, 2)
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self) -> None:
        check_fields(self)


def test_defaults_and_values_of_the_right_types_pass():
    Outer()
    Outer(steps=4, rate=2, enabled=False, name="y", sizes=(3,), inner=Inner("high"))


@pytest.mark.parametrize("bad, error, text", [
    ({"steps": 3.0}, TypeError, "Outer.steps must be int, got float 3.0"),
    ({"steps": True}, TypeError, "Outer.steps must be int"),
    ({"steps": math.nan}, TypeError, "Outer.steps must be int"),
    ({"rate": math.nan}, ValueError, "Outer.rate must be finite, got nan"),
    ({"rate": math.inf}, ValueError, "Outer.rate must be finite"),
    ({"rate": "0.5"}, TypeError, "Outer.rate must be a number"),
    ({"enabled": "no"}, TypeError, "Outer.enabled must be bool, got str 'no'"),
    ({"enabled": 1}, TypeError, "Outer.enabled must be bool"),
    ({"name": 3}, TypeError, "Outer.name must be str"),
    ({"sizes": [1, 2]}, TypeError, "Outer.sizes must be a tuple"),
    ({"sizes": (1, 2.5)}, TypeError, "Outer.sizes must be int, got float 2.5"),
    ({"inner": "low"}, TypeError, "Outer.inner must be Inner"),
])
def test_wrong_types_and_non_finite_numbers_are_refused_naming_the_field(bad, error, text):
    with pytest.raises(error, match=text.replace("(", r"\(")):
        Outer(**bad)


def test_literals_and_ranges_are_refused_with_the_allowed_values():
    with pytest.raises(ValueError, match=r"Inner.level must be one of \('low', 'high'\)"):
        Inner(level="medium")
    with pytest.raises(ValueError, match=r"Inner.gain must lie in \(0, 10\], got 0"):
        Inner(gain=0)
    with pytest.raises(ValueError, match=r"Inner.gain must lie in \(0, 10\], got 11"):
        Inner(gain=11)
    Inner(gain=10)


def test_nested_configs_come_from_flat_options():
    parser = argparse.ArgumentParser()
    add_config_arguments(parser, Outer)
    config = config_from_args(Outer, parser.parse_args(["--steps", "7", "--level", "high",
                                                       "--no-enabled", "--sizes", "4", "5"]))
    assert config == Outer(steps=7, enabled=False, sizes=(4, 5), inner=Inner(level="high"))
    with pytest.raises(SystemExit):
        parser.parse_args(["--level", "medium"])
