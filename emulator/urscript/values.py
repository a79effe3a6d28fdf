"""URScript run-time values, mapped onto cheap Python objects.

=========  =====================================  ==========================================
URScript   Python                                 notes
=========  =====================================  ==========================================
none       ``None``                               result of a function without a return value
bool       ``bool``                               ``True`` / ``False``
int        ``int`` kept in [-2**31, 2**31)        32-bit signed [D]; overflow wraps [U]
float      ``float``                              IEEE double in practice [V: External Control]
string     ``str``                                byte strings on the controller; latin-1 here
list       ``list``                               fixed length after creation [U]
pose       :class:`Pose` (a ``list`` of 6)        ``p[x, y, z, rx, ry, rz]``
matrix     :class:`Matrix` (a ``list`` of rows)   5.23 built-ins (``get_jacobian``); ``m[i, j]``
=========  =====================================  ==========================================

Dispatch always tests ``type(v) is X``: ``bool`` is a subclass of ``int`` and ``Pose``/``Matrix`` are
subclasses of ``list`` in Python, but distinct types in URScript.
"""

from __future__ import annotations

from typing import Any

INT_MIN = -(2**31)
INT_MAX = 2**31 - 1

# Any URScript value (None, bool, int, float, str, list, Pose, Matrix, interpreter handles).
Value = Any


def wrap_int(v: int) -> int:
    """Two's-complement wrap to 32 bits (the controller's ints are 32-bit) [U: wrap vs error]."""
    if INT_MIN <= v <= INT_MAX:
        return v
    return ((v - INT_MIN) & 0xFFFFFFFF) + INT_MIN


class Pose(list[Any]):
    """A pose: exactly six numbers. Element-wise assignment keeps it a pose."""

    __slots__ = ()

    def __repr__(self) -> str:
        return to_str(self)


class Matrix(list[Any]):
    """A 2-D matrix as a list of row lists (what 5.23's ``get_mass_matrix`` etc. return)."""

    __slots__ = ()

    @classmethod
    def from_rows(cls, rows: list[list[float]]) -> Matrix:
        return cls([list(r) for r in rows])

    def __repr__(self) -> str:
        return to_str(self)


_TYPE_NAMES: dict[type, str] = {
    type(None): "none",
    bool: "bool",
    int: "int",
    float: "float",
    str: "string",
    list: "list",
    Pose: "pose",
    Matrix: "matrix",
}


def type_name(v: Value) -> str:
    return _TYPE_NAMES.get(type(v), type(v).__name__)


def copy_value(v: Value) -> Value:
    """Copy for by-value semantics: lists, poses and matrices are copied on assignment and calls."""
    t = type(v)
    if t is list:
        return [copy_value(x) if type(x) in _SEQ_TYPES else x for x in v]
    if t is Pose:
        return Pose(v)
    if t is Matrix:
        return Matrix([list(r) for r in v])
    return v


_SEQ_TYPES = (list, Pose, Matrix)


def _fmt_float(f: float) -> str:
    # The controller prints floats with 6 significant digits: a textmsg of a pose showed
    # p[0.605825,-0.720087,0.233797,-0.0111368,-0.0111357,1.57073] [V: URSim output].
    return format(f, "g")


def to_str(v: Value) -> str:
    """Text as ``textmsg`` / ``to_str`` / ``str_cat`` render it: lists and poses without spaces."""
    t = type(v)
    if t is str:
        return v
    if t is bool:
        return "True" if v else "False"
    if t is int:
        return str(v)
    if t is float:
        return _fmt_float(v)
    if t is Pose:
        return "p[" + ",".join(to_str(x) for x in v) + "]"
    if t is list or t is Matrix:
        return "[" + ",".join(to_str(x) for x in v) + "]"
    if v is None:
        return "None"
    return str(v)
