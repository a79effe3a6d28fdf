"""Pure URScript expression semantics: no threads, no clock; names and calls go through a scope.

Use :func:`compile_expr` once per expression node (the interpreter does this at load time) and call the
returned closure with a :class:`Scope` each time; :func:`evaluate` is the one-shot convenience. The
interpreter passes a :class:`Leaves` to compile names, calls and ``run`` its own way (slot-resolved
variables, bound built-ins); the operator closures are shared, and then take whatever context
object the leaves expect instead of a scope. The
operator helpers (:func:`binary_op`, :func:`unary_op`, :func:`truth`, :func:`get_index`,
:func:`set_index`, :func:`values_equal`) are public so the interpreter applies the same rules to
conditions and element assignment. Errors are :class:`ScriptRuntimeError` at the node's position.

Semantics [D = manual, V = required by client scripts, U = chosen, not pinned down by any source]:

* int op int -> int for ``+ - * %``, wrapped to 32 bits [D 32-bit, U wrap]; ``/`` always gives a float
  [U]; any float operand makes the result float. ``%`` truncates like C (sign of the dividend; ``fmod``
  for floats) [U]. Division or modulo by zero is a runtime error [U].
* ``string + string`` concatenates [D from memory of the manual's section 1.3 example
  ``"Hello" + ", " + "World!"``; the manual could not be re-checked here]; no other
  operator takes strings, and strings never mix with numbers (use ``str_cat``/``to_str``).
* Lists and poses combine element-wise with a list/pose of the same length or with a scalar on either
  side, for ``+ - * / %`` [V usage: spline code, U for the exact set]; the result is a pose if either
  operand is one. Matrices take part in no arithmetic [U].
* ``== !=`` never fail: numbers compare numerically (bools count as 0/1) [U], strings, lists and poses
  by value, mismatched kinds are unequal. ``< <= > >=`` take numbers only (not bools).
* ``and``/``or`` short-circuit [U] and give a bool; ``xor`` evaluates both; ``not``. Their operands,
  and conditions, must be bools or numbers (non-zero is true) [U].
* Indexing: an int index (not a bool or float), 0-based, in range, else a runtime error [D 0-based,
  U message]; ``m[i, j]`` on matrices and lists of lists. No indexing of strings.

Values returned may alias the scope's storage (a ``Name`` yields the stored list itself): callers copy
with :func:`emulator.urscript.values.copy_value` before storing, which gives by-value semantics.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from typing import Any, Protocol
from weakref import WeakKeyDictionary

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.errors import ScriptRuntimeError
from urhil.emulator.urscript.values import (
    INT_MAX,
    INT_MIN,
    Matrix,
    Pose,
    Value,
    copy_value,
    type_name,
    wrap_int,
)

Code = Callable[[Any], Value]  # a Scope, or the context object of the Leaves that compiled it


class Scope(Protocol):
    """What an expression needs from its surroundings."""

    def get(self, name: str, node: ast.Name) -> Value:
        """Value of a variable; raise ScriptRuntimeError if undefined."""
        ...

    def call(self, name: str, args: list[Value], kwargs: dict[str, Value], node: ast.Call) -> Value:
        """Call a built-in or script function."""
        ...

    def run(self, thread: str, node: ast.Run) -> Value:
        """Start a thread; return its handle."""
        ...


class DictScope:
    """A minimal scope: variables in a dict, functions as Python callables (tests, sec programs)."""

    def __init__(
        self,
        variables: dict[str, Value] | None = None,
        functions: dict[str, Callable[..., Value]] | None = None,
    ) -> None:
        self.variables = variables if variables is not None else {}
        self.functions = functions if functions is not None else {}

    def get(self, name: str, node: ast.Name) -> Value:
        try:
            return self.variables[name]
        except KeyError:
            raise ScriptRuntimeError(node.line, node.col, f"Variable '{name}' is not defined") from None

    def call(self, name: str, args: list[Value], kwargs: dict[str, Value], node: ast.Call) -> Value:
        fn = self.functions.get(name)
        if fn is None:
            raise ScriptRuntimeError(node.line, node.col, f"Function '{name}' is not defined")
        return fn(*args, **kwargs)

    def run(self, thread: str, node: ast.Run) -> Value:
        raise ScriptRuntimeError(node.line, node.col, "threads are not available here")


# -- errors --------------------------------------------------------------------------------------


def _type_error(node: ast.Node, message: str) -> ScriptRuntimeError:
    return ScriptRuntimeError(node.line, node.col, "Type error: " + message)


def _op_error(op: str, a: Value, b: Value, node: ast.Node) -> ScriptRuntimeError:
    return _type_error(node, f"operator '{op}' is not defined for {type_name(a)} and {type_name(b)}")


# -- scalar and element-wise arithmetic -----------------------------------------------------------


def _num(v: Value) -> bool:
    t = type(v)
    return t is int or t is float


def _seq(v: Value) -> bool:
    t = type(v)
    return t is list or t is Pose


def _scalar_op(op: str, a: Value, b: Value, node: ast.Node) -> Value:
    ta, tb = type(a), type(b)
    if ta is int and tb is int:
        return _int_op(op, a, b, node)
    if (ta is int or ta is float) and (tb is int or tb is float):
        return _float_op(op, float(a), float(b), node)
    if op == "+" and ta is str and tb is str:
        return a + b
    raise _op_error(op, a, b, node)


def _int_op(op: str, a: int, b: int, node: ast.Node) -> Value:
    pyop = _FAST_ARITH.get(op)
    if pyop is not None:
        return wrap_int(pyop(a, b))
    if b == 0:
        raise ScriptRuntimeError(node.line, node.col, "Division by zero")
    if op == "/":
        return a / b
    r = abs(a) % abs(b)  # C semantics: the remainder has the sign of the dividend
    return wrap_int(r if a >= 0 else -r)


def _float_op(op: str, x: float, y: float, node: ast.Node) -> float:
    pyop = _FAST_ARITH.get(op)
    if pyop is not None:
        return pyop(x, y)
    if y == 0.0:
        raise ScriptRuntimeError(node.line, node.col, "Division by zero")
    if op == "/":
        return x / y
    return math.fmod(x, y) if math.isfinite(x) else math.nan  # C fmod(inf, y) is NaN


def arith(op: str, a: Value, b: Value, node: ast.Node) -> Value:
    """``+ - * / %`` with the element-wise rules for lists and poses."""
    sa, sb = _seq(a), _seq(b)
    if not sa and not sb:
        return _scalar_op(op, a, b, node)
    if sa and sb:
        if len(a) != len(b):
            raise _type_error(node, f"operator '{op}' on lists of length {len(a)} and {len(b)}")
        pairs = zip(a, b, strict=True)
    elif sa and _num(b):
        pairs = zip(a, [b] * len(a), strict=True)
    elif sb and _num(a):
        pairs = zip([a] * len(b), b, strict=True)
    else:
        raise _op_error(op, a, b, node)
    pyop = _FAST_ARITH.get(op)
    out = []
    for x, y in pairs:
        tx, ty = type(x), type(y)
        if pyop is not None and (tx is float or tx is int) and (ty is float or ty is int):
            r = pyop(x, y)  # + - * of plain numbers: no checks needed beyond the int wrap
            out.append(wrap_int(r) if tx is int and ty is int else r)
        else:
            out.append(arith(op, x, y, node))
    return Pose(out) if type(a) is Pose or type(b) is Pose else out


# -- comparison and logic ------------------------------------------------------------------------


def values_equal(a: Value, b: Value) -> bool:
    """``==``: numeric for numbers (bools as 0/1), by value for strings, lists and poses."""
    ta, tb = type(a), type(b)
    if ta in _NUMERIC and tb in _NUMERIC:
        return bool(a == b)
    if ta is str or tb is str:
        return ta is tb and bool(a == b)
    if ta in _SEQS and tb in _SEQS:
        return len(a) == len(b) and all(values_equal(x, y) for x, y in zip(a, b, strict=True))
    return a is None and b is None


_NUMERIC = (int, float, bool)
_SEQS = (list, Pose, Matrix)


def _ordered(op: str, a: Value, b: Value, node: ast.Node) -> bool:
    if not (_num(a) and _num(b)):
        raise _op_error(op, a, b, node)
    if op == "<":
        return bool(a < b)
    if op == "<=":
        return bool(a <= b)
    if op == ">":
        return bool(a > b)
    return bool(a >= b)


def truth(v: Value, node: ast.Node) -> bool:
    """A condition's value: bools, or numbers (non-zero is true) [U]."""
    t = type(v)
    if t is bool:
        return v
    if t is int or t is float:
        return v != 0
    raise _type_error(node, f"expected a bool, got {type_name(v)}")


def binary_op(op: str, a: Value, b: Value, node: ast.Node) -> Value:
    """Any binary operator on two evaluated operands (``and``/``or`` without short-circuit)."""
    if op in _ARITH:
        return arith(op, a, b, node)
    if op == "==":
        return values_equal(a, b)
    if op == "!=":
        return not values_equal(a, b)
    if op in ("<", "<=", ">", ">="):
        return _ordered(op, a, b, node)
    ta, tb = truth(a, node), truth(b, node)
    if op == "and":
        return ta and tb
    if op == "or":
        return ta or tb
    if op == "xor":
        return ta != tb
    raise ScriptRuntimeError(node.line, node.col, f"unknown operator {op!r}")


_ARITH = frozenset("+-*/%")


def unary_op(op: str, v: Value, node: ast.Node) -> Value:
    if op == "not":
        return not truth(v, node)
    t = type(v)
    if t is int:
        return wrap_int(-v) if op == "-" else v
    if t is float:
        return -v if op == "-" else v
    if t is list or t is Pose:
        out = [unary_op(op, x, node) for x in v]
        return Pose(out) if t is Pose else out
    raise _type_error(node, f"unary '{op}' is not defined for {type_name(v)}")


# -- indexing ------------------------------------------------------------------------------------


def _checked_index(container: Value, i: Value, node: ast.Node) -> int:
    t = type(container)
    if t is not list and t is not Pose and t is not Matrix:
        raise _type_error(node, f"{type_name(container)} cannot be indexed")
    if type(i) is not int:
        raise _type_error(node, f"index must be an int, got {type_name(i)}")
    n = len(container)
    if not 0 <= i < n:
        raise ScriptRuntimeError(node.line, node.col, f"Index out of bounds: index {i}, length {n}")
    return i


def get_index(container: Value, indices: list[Value], node: ast.Node) -> Value:
    """``c[i]`` or ``c[i, j]``."""
    v = container[_checked_index(container, indices[0], node)]
    if len(indices) == 2:
        if type(container) is Pose:
            raise _type_error(node, "a pose has one index")
        v = v[_checked_index(v, indices[1], node)]
    return v


def set_index(container: Value, indices: list[Value], value: Value, node: ast.Node) -> None:
    """``c[i] = v`` / ``c[i, j] = v`` in place; a pose element must stay a number."""
    if len(indices) == 2:
        if type(container) is Pose:
            raise _type_error(node, "a pose has one index")
        container = container[_checked_index(container, indices[0], node)]
        indices = indices[1:]
    i = _checked_index(container, indices[0], node)
    if type(container) is Pose and not _num(value):
        raise _type_error(node, f"a pose element must be a number, got {type_name(value)}")
    container[i] = copy_value(value)


# -- compilation to closures ---------------------------------------------------------------------

_cache: WeakKeyDictionary[ast.Node, Code] = WeakKeyDictionary()


def evaluate(expr: ast.Expr, scope: Scope) -> Value:
    """Evaluate ``expr`` in ``scope`` (compiled once per node, then cached)."""
    code = _cache.get(expr)
    if code is None:
        code = _cache[expr] = compile_expr(expr)
    return code(scope)


class Leaves(Protocol):
    """Compiles the leaves of an expression for a context other than a :class:`Scope`."""

    def name(self, node: ast.Name) -> Code: ...
    def call(self, node: ast.Call) -> Code: ...
    def run(self, node: ast.Run) -> Code: ...


def compile_expr(node: ast.Expr, leaves: Leaves | None = None) -> Code:
    """Turn an expression tree into a closure ``scope -> value`` (or ``context -> value`` with
    ``leaves``)."""
    if leaves is not None:
        t = type(node)
        if t is ast.Name:
            return leaves.name(node)  # type: ignore[arg-type]
        if t is ast.Call:
            return leaves.call(node)  # type: ignore[arg-type]
        if t is ast.Run:
            return leaves.run(node)  # type: ignore[arg-type]
    builder = _BUILDERS.get(type(node))
    if builder is None:
        raise TypeError(f"not an expression node: {type(node).__name__}")
    return builder(node, leaves)


def _const(node: ast.Num | ast.Bool | ast.Str, leaves: Leaves | None = None) -> Code:
    v = node.value
    return lambda s: v


def _name(node: ast.Name, leaves: Leaves | None = None) -> Code:
    name = node.id
    return lambda s: s.get(name, node)


def _list(node: ast.ListLit, leaves: Leaves | None = None) -> Code:
    items = [compile_expr(e, leaves) for e in node.items]
    return lambda s: [f(s) for f in items]


def _pose(node: ast.PoseLit, leaves: Leaves | None = None) -> Code:
    items = [compile_expr(e, leaves) for e in node.items]

    def pose(s: Scope) -> Value:
        vals = [f(s) for f in items]
        for v, e in zip(vals, node.items, strict=True):
            if not _num(v):
                raise _type_error(e, f"a pose element must be a number, got {type_name(v)}")
        return Pose(vals)

    return pose


def _unary(node: ast.Unary, leaves: Leaves | None = None) -> Code:
    f = compile_expr(node.operand, leaves)
    op = node.op
    if op == "not":
        operand = node.operand
        return lambda s: not truth(f(s), operand)
    return lambda s: unary_op(op, f(s), node)


def _binary(node: ast.Binary, leaves: Leaves | None = None) -> Code:
    lf, rf, op = compile_expr(node.left, leaves), compile_expr(node.right, leaves), node.op
    if op == "and" or op == "or":
        return _logic_code(op == "or", lf, rf, node)
    if op in _FAST_ARITH:
        return _arith_code(op, _FAST_ARITH[op], lf, rf, node)
    if op in _ARITH:
        return lambda s: arith(op, lf(s), rf(s), node)
    if op == "==" or op == "!=":
        negate = op == "!="

        def eq(s: Scope) -> Value:
            a, b = lf(s), rf(s)
            ta = type(a)
            if ta is type(b) and (ta is int or ta is float or ta is str or ta is bool):
                return (a == b) is not negate
            return values_equal(a, b) is not negate

        return eq
    if op in _COMPARE:
        cmp = _COMPARE[op]

        def compare(s: Scope) -> Value:
            a, b = lf(s), rf(s)
            ta, tb = type(a), type(b)
            if (ta is int or ta is float) and (tb is int or tb is float):
                return cmp(a, b)
            raise _op_error(op, a, b, node)

        return compare
    return lambda s: binary_op(op, lf(s), rf(s), node)


_FAST_ARITH: dict[str, Callable[[Value, Value], Value]] = {
    "+": operator.add,
    "-": operator.sub,
    "*": operator.mul,
}
_COMPARE: dict[str, Callable[[Value, Value], bool]] = {
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
}


def _logic_code(is_or: bool, lf: Code, rf: Code, node: ast.Binary) -> Code:
    # Short-circuit; bools skip truth() (the common case in long ``cmd == a or cmd == b`` chains).
    def code(s: Scope) -> Value:
        a = lf(s)
        if a is not True and a is not False:
            a = truth(a, node)
        if a is is_or:
            return a
        b = rf(s)
        return b if b is True or b is False else truth(b, node)

    return code


def _arith_code(op: str, pyop: Callable[[Value, Value], Value], lf: Code, rf: Code, node: ast.Binary) -> Code:
    # Fast path for plain numbers (an int32 converts to float exactly, so Python's mixed arithmetic
    # equals the float rule); lists, strings and errors go through arith().
    def code(s: Scope) -> Value:
        a, b = lf(s), rf(s)
        ta, tb = type(a), type(b)
        if ta is int and tb is int:
            r = pyop(a, b)
            return r if INT_MIN <= r <= INT_MAX else wrap_int(r)
        if (ta is float and (tb is float or tb is int)) or (ta is int and tb is float):
            return pyop(a, b)
        return arith(op, a, b, node)

    return code


def _index(node: ast.Index, leaves: Leaves | None = None) -> Code:
    tf = compile_expr(node.target, leaves)
    idx = [compile_expr(e, leaves) for e in node.indices]
    if len(idx) == 1:
        i0 = idx[0]

        def index1(s: Scope) -> Value:
            c, i = tf(s), i0(s)
            tc = type(c)
            if (tc is list or tc is Pose) and type(i) is int and 0 <= i < len(c):
                return c[i]
            return get_index(c, [i], node)

        return index1
    return lambda s: get_index(tf(s), [f(s) for f in idx], node)


def _call(node: ast.Call, leaves: Leaves | None = None) -> Code:
    name = node.func
    args = [compile_expr(e, leaves) for e in node.args]
    kwargs = [(k.name, compile_expr(k.value, leaves)) for k in node.kwargs]
    if not kwargs:
        return lambda s: s.call(name, [f(s) for f in args], {}, node)
    return lambda s: s.call(name, [f(s) for f in args], {k: f(s) for k, f in kwargs}, node)


def _run(node: ast.Run, leaves: Leaves | None = None) -> Code:
    thread = node.thread
    return lambda s: s.run(thread, node)


_BUILDERS: dict[type, Callable[..., Code]] = {
    ast.Num: _const,
    ast.Bool: _const,
    ast.Str: _const,
    ast.Name: _name,
    ast.ListLit: _list,
    ast.PoseLit: _pose,
    ast.Unary: _unary,
    ast.Binary: _binary,
    ast.Index: _index,
    ast.Call: _call,
    ast.Run: _run,
}
