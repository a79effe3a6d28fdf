"""Argument conversions the arm-bound built-ins share (bad input raises BuiltinError, which the
call site reports as a runtime error at the call)."""

from __future__ import annotations

import numpy as np
from urhil.emulator.urscript.builtins import _int, vec
from urhil.emulator.urscript.compiled import BuiltinError
from urhil.emulator.urscript.values import Value, type_name


def q6(v: Value) -> np.ndarray:
    """Six joint values (or a pose's six numbers) as an array."""
    return np.array(vec(v, 6))


def flag(v: Value) -> bool:
    """A bool argument (a number counts: non-zero is true)."""
    t = type(v)
    if t is bool:
        return v
    if t is int or t is float:
        return v != 0
    raise BuiltinError(f"expected a bool, got {type_name(v)}")


def index(v: Value, n: int, what: str) -> int:
    """An int in 0..n-1 (a register or port number)."""
    i = _int(v)
    if not 0 <= i < n:
        raise BuiltinError(f"{what} {i} out of range 0..{n - 1}")
    return i
