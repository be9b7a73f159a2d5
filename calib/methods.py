"""The calibration methods, one enum per procedure, checked here and nowhere else."""

from __future__ import annotations

from enum import Enum
from typing import TypeVar


class SelfcalMethod(str, Enum):
    """Paper 000's translation self-calibration: the linear solve alone, or refined."""

    LINEAR = "linear"
    REFINED = "refined"


class WandMethod(str, Enum):
    """Paper 002's wand calibration: the evolution strategy alone, or refined by bundle adjustment."""

    ES = "es"
    BA = "ba"


MethodT = TypeVar("MethodT", SelfcalMethod, WandMethod)


def parse_method(enum: type[MethodT], value: str | Enum) -> MethodT:
    """``value`` as a member of ``enum``; ValueError naming the allowed values otherwise."""
    try:
        return enum(value)
    except ValueError:
        allowed = ", ".join(repr(m.value) for m in enum)
        raise ValueError(f"method must be one of {allowed}, got {value!r}") from None
