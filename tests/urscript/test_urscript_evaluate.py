"""Expression semantics against an independent reference evaluator written here from the rules.

Random expression trees over ints, floats and bools are rendered to URScript text with minimal
parentheses and random whitespace/newlines/comments, parsed, evaluated, and compared with the
reference; the parsed operators must also sit at the positions where the renderer put them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.urscript import ScriptRuntimeError, ast, parse, parse_expression
from urhil.emulator.urscript.evaluate import (
    DictScope,
    compile_expr,
    evaluate,
    get_index,
    set_index,
    truth,
    values_equal,
)
from urhil.emulator.urscript.values import Matrix, Pose, copy_value, to_str, type_name, wrap_int

# -- the reference: a tiny tree type and the semantics as documented in evaluate.py's table -------


@dataclass
class Lit:
    value: int | float | bool


@dataclass
class Un:
    op: str  # "-" or "not"
    operand: object


@dataclass
class Bin:
    op: str
    left: object
    right: object


class RefError(Exception):
    def __init__(self, kind: str) -> None:
        self.kind = kind  # "type" or "zero"


def _is_num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _wrap(v: int) -> int:
    return (v + 2**31) % 2**32 - 2**31


def _ref_truth(v: object) -> bool:
    if isinstance(v, bool):
        return v
    if _is_num(v):
        return v != 0
    raise RefError("type")


def ref_eval(t: object) -> Any:
    if isinstance(t, Lit):
        return t.value
    if isinstance(t, Un):
        return _ref_unary(t.op, ref_eval(t.operand))
    assert isinstance(t, Bin)
    if t.op == "and":
        return _ref_truth(ref_eval(t.left)) and _ref_truth(ref_eval(t.right))
    if t.op == "or":
        return _ref_truth(ref_eval(t.left)) or _ref_truth(ref_eval(t.right))
    a: Any = ref_eval(t.left)
    b: Any = ref_eval(t.right)
    if t.op == "xor":
        return _ref_truth(a) != _ref_truth(b)
    if t.op in ("==", "!="):
        same = a == b  # numbers compare numerically, bools as 0/1
        return same if t.op == "==" else not same
    if not (_is_num(a) and _is_num(b)):
        raise RefError("type")
    if t.op in ("<", "<=", ">", ">="):
        return {"<": a < b, "<=": a <= b, ">": a > b, ">=": a >= b}[t.op]
    return _ref_arith(t.op, a, b)


def _ref_unary(op: str, v: Any) -> Any:
    if op == "not":
        return not _ref_truth(v)
    if not _is_num(v):
        raise RefError("type")
    return _wrap(-v) if isinstance(v, int) else -v


def _ref_arith(op: str, a: Any, b: Any) -> Any:
    both_int = isinstance(a, int) and isinstance(b, int)
    if op in ("/", "%") and b == 0:
        raise RefError("zero")
    if op == "/":
        return float(a) / float(b)
    if op == "%":
        if both_int:
            q = abs(a) // abs(b)
            q = q if (a < 0) == (b < 0) else -q
            return _wrap(a - b * q)
        if math.isinf(a) or math.isnan(a):
            return math.nan  # as C's fmod
        return math.fmod(a, b)
    if both_int:
        return _wrap({"+": a + b, "-": a - b, "*": a * b}[op])
    x, y = float(a), float(b)
    return {"+": x + y, "-": x - y, "*": x * y}[op]


# -- rendering with minimal parentheses, tracking operator positions ------------------------------

PREC = {"or": 1, "xor": 2, "and": 3, "==": 5, "!=": 5, "<": 5, "<=": 5, ">": 5, ">=": 5,
        "+": 6, "-": 6, "*": 7, "/": 7, "%": 7}  # fmt: skip


def prec(t: object) -> int:
    if isinstance(t, Bin):
        return PREC[t.op]
    if isinstance(t, Un):
        return 4 if t.op == "not" else 8
    return 10


class Emitter:
    def __init__(self, gaps: list[str]) -> None:
        self.text = ""
        self.line, self.col = 1, 1
        self.gaps = gaps
        self.ops: list[tuple[str, int, int]] = []  # binary operators in text order

    def emit(self, tok: str, op: str | None = None) -> None:
        if op is not None:
            self.ops.append((op, self.line, self.col))
        gap = self.gaps[len(self.text) % len(self.gaps)] if self.gaps else " "
        for ch in tok + gap:
            self.text += ch
            self.line, self.col = (self.line + 1, 1) if ch == "\n" else (self.line, self.col + 1)


def render_lit(v: int | float | bool) -> str:
    return str(v) if isinstance(v, bool | int) else repr(v)


def render(t: object, out: Emitter) -> None:
    def child(c: object, parens: bool) -> None:
        if parens:
            out.emit("(")
            render(c, out)
            out.emit(")")
        else:
            render(c, out)

    if isinstance(t, Lit):
        out.emit(render_lit(t.value))
    elif isinstance(t, Un):
        out.emit(t.op)
        child(t.operand, prec(t.operand) < (5 if t.op == "not" else 8))
    else:
        assert isinstance(t, Bin)
        p = PREC[t.op]
        child(t.left, prec(t.left) < p)
        out.emit(t.op, t.op)
        child(t.right, prec(t.right) <= p)


def parsed_ops(e: ast.Node) -> list[tuple[str, int, int]]:
    """Binary operators of a parsed tree, in order (in-order traversal = text order)."""
    if isinstance(e, ast.Binary):
        return [*parsed_ops(e.left), (e.op, e.line, e.col), *parsed_ops(e.right)]
    if isinstance(e, ast.Unary):
        return parsed_ops(e.operand)
    return []


# -- strategies -----------------------------------------------------------------------------------

INT32 = st.one_of(
    st.integers(0, 2**31 - 1),
    st.sampled_from([0, 1, 2, 3, 7, 2**31 - 1, 2**30, 65536, 46341]),
)
FLOATS = st.one_of(
    st.floats(min_value=0.0, max_value=1e300, allow_nan=False, allow_infinity=False),
    st.sampled_from([0.0, 0.5, 1.0, 2.5, 1e-5, 3.0]),
)
LEAVES = st.one_of(INT32, FLOATS, st.booleans()).map(Lit)
BINOPS = st.sampled_from(list(PREC))


def _extend(children: st.SearchStrategy[object]) -> st.SearchStrategy[object]:
    return st.one_of(
        st.builds(Bin, BINOPS, children, children),
        st.builds(Un, st.sampled_from(["-", "not"]), children),
    )


# Well-typed numeric and boolean trees reach deep semantics; untyped ones exercise the error paths.
NUM_TREES = st.recursive(
    st.one_of(INT32, FLOATS).map(Lit),
    lambda c: st.one_of(
        st.builds(Bin, st.sampled_from(["+", "-", "*", "/", "%"]), c, c), st.builds(Un, st.just("-"), c)
    ),
    max_leaves=10,
)
BOOL_TREES = st.recursive(
    st.one_of(
        st.booleans().map(Lit),
        st.builds(Bin, st.sampled_from(["==", "!=", "<", "<=", ">", ">="]), NUM_TREES, NUM_TREES),
    ),
    lambda c: st.one_of(
        st.builds(Bin, st.sampled_from(["and", "or", "xor", "==", "!="]), c, c),
        st.builds(Un, st.just("not"), c),
    ),
    max_leaves=8,
)
TREES = st.one_of(NUM_TREES, BOOL_TREES, st.recursive(LEAVES, _extend, max_leaves=16))
GAPS = st.lists(st.sampled_from([" ", "  ", "\n", "\t", " # note\n  "]), min_size=1, max_size=5)


def outcome(fn: Callable[[], object]) -> tuple[str, object]:
    try:
        return "ok", fn()
    except RefError as e:
        return e.kind, None
    except ScriptRuntimeError as e:
        return ("zero" if e.message == "Division by zero" else "type"), None


def same_value(a: object, b: object) -> bool:
    if type(a) is not type(b):
        return False
    if isinstance(a, float) and math.isnan(a):
        return math.isnan(b)  # type: ignore[arg-type]
    return a == b


@settings(max_examples=1500, deadline=None)
@given(TREES, GAPS)
def test_expressions_match_reference(tree: object, gaps: list[str]) -> None:
    out = Emitter(gaps)
    render(tree, out)
    expr = parse_expression(out.text)
    assert parsed_ops(expr) == out.ops, out.text
    got = outcome(lambda: evaluate(expr, DictScope()))
    want = outcome(lambda: ref_eval(tree))
    assert got[0] == want[0], out.text
    assert same_value(got[1], want[1]), (out.text, got, want)


@settings(max_examples=200, deadline=None)
@given(TREES)
def test_expression_as_statement_right_hand_side(tree: object) -> None:
    out = Emitter([" "])
    render(tree, out)
    (stmt,) = parse("  global r = # comment\n" + out.text + "\n").body
    assert isinstance(stmt, ast.Assign)
    assert outcome(lambda: evaluate(stmt.value, DictScope()))[0] == outcome(lambda: ref_eval(tree))[0]


# -- fixed cases from the manual's examples and the scripts' usage --------------------------------


def ev(text: str, **variables: object) -> object:
    return evaluate(parse_expression(text), DictScope(dict(variables)))


@pytest.mark.parametrize(
    ("text", "value"),
    [
        ("1+2-3", 0),
        ("4*5/6", 20 / 6),
        ("(1+2)*3/(4-5)", -9.0),
        ('"Hello" + ", " + "World!"', "Hello, World!"),
        ("True or False and (1 == 2)", True),
        ("1 > 2 or 3 != 4 xor 5 < -6", True),
        ("not 42 >= 87 and 87 <= 42", False),
        ('"Hello" != "World" and "abc" == "abc"', True),
        ("False or True and not False", True),
        ("87-13/3.1415", 87 - 13 / 3.1415),
        ("7 / 2", 3.5),
        ("-7 % 3", -1),
        ("7 % -3", 1),
        ("-7.5 % 2", -1.5),
        ("2147483647 + 1", -(2**31)),
        ("65536 * 65536", 0),
        ("async_wr_count * 65536", 127 * 65536),
        ("True == 1", True),
        ('"1" == 1', False),
        ("[1, 2] == [1, 2]", True),
        ("p[1, 2, 3, 4, 5, 6] == [1, 2, 3, 4, 5, 6]", True),
        ("[1, 2] != [1, 2, 3]", True),
    ],
)
def test_known_values(text: str, value: object) -> None:
    assert same_value(ev(text, async_wr_count=127), value)


def test_element_wise_arithmetic() -> None:
    q0, q1 = [1, 2, 3, 4, 5, 6], [0.5] * 6
    assert ev("(-3 * q0 + q1 * 3) / 2", q0=q0, q1=q1) == [
        (-3 * a + b * 3) / 2 for a, b in zip(q0, q1, strict=True)
    ]
    assert ev("q0 - q0", q0=q0) == [0] * 6 and type(ev("q0 - q0", q0=q0)) is list
    pose = ev("p[1, 2, 3, 0, 0, 0] + [1, 1, 1, 1, 1, 1]")
    assert type(pose) is Pose and pose == [2, 3, 4, 1, 1, 1]
    assert type(ev("2 * p[1, 2, 3, 0, 0, 0]")) is Pose
    assert ev("-q", q=[1, -2.5]) == [-1, 2.5]
    assert ev("q % 2", q=[5, -5]) == [1, -1]


@pytest.mark.parametrize(
    "text",
    ["[1, 2] + [1, 2, 3]", '"a" + 1', "1 + True", "True < False", '"a" < "b"', "[1] < [2]", "not \"x\"",
     "-\"x\"", '"a" and True', "m + m", "p[1, 2, 3, 4, 5, \"x\"]", "s[0]", "q[True]", "q[1.0]", "x[0, 0]"],
)  # fmt: skip
def test_type_errors(text: str) -> None:
    with pytest.raises(ScriptRuntimeError) as e:
        ev(text, m=Matrix([[1.0]]), s="abc", q=[1, 2], x=Pose([0] * 6))
    assert e.value.message.startswith("Type error")


def test_short_circuit_and_division_by_zero() -> None:
    assert ev("False and 1 / 0 == 1") is False
    assert ev("True or 1 % 0 == 1") is True
    for text in ("1 / 0", "1 % 0", "1.0 / 0.0", "5 % 0.0", "[1, 2] / 0"):
        with pytest.raises(ScriptRuntimeError, match="Division by zero"):
            ev(text)
    with pytest.raises(ScriptRuntimeError):
        ev("True xor 1 / 0 == 1")  # xor evaluates both sides


def test_index_errors_carry_positions() -> None:
    expr = parse_expression("1 +\n  q[6]")
    with pytest.raises(ScriptRuntimeError) as e:
        evaluate(expr, DictScope({"q": [0] * 6}))
    assert (e.value.line, e.value.column) == (2, 4)
    assert "Index out of bounds" in e.value.message
    with pytest.raises(ScriptRuntimeError, match="Index out of bounds"):
        ev("q[-1]", q=[1])
    with pytest.raises(ScriptRuntimeError) as e:
        ev("  undefined_var + 1")
    assert (e.value.line, e.value.column) == (1, 3)


def test_matrix_and_nested_indexing() -> None:
    m = Matrix.from_rows([[1.0, 2.0], [3.0, 4.0]])
    assert ev("m[1, 0]", m=m) == 3.0 and ev("m[0]", m=m) == [1.0, 2.0]
    assert ev("l[1, 1]", l=[[1, 2], [3, 4]]) == 4
    node = ast.Name(1, 1, "m")
    set_index(m, [0, 1], 9.5, node)
    assert m == [[1.0, 9.5], [3.0, 4.0]] and get_index(m, [0, 1], node) == 9.5
    with pytest.raises(ScriptRuntimeError):
        set_index(m, [2, 0], 1.0, node)


def test_set_index_keeps_pose_and_copies() -> None:
    node = ast.Name(1, 1, "x")
    pose = Pose([0.0] * 6)
    set_index(pose, [3], 1.5, node)
    assert type(pose) is Pose and pose[3] == 1.5
    with pytest.raises(ScriptRuntimeError):
        set_index(pose, [0], "a", node)
    outer: list[object] = [0, 0]
    inner = [1, 2]
    set_index(outer, [0], inner, node)
    inner[0] = 99
    assert outer[0] == [1, 2]  # stored by value


def test_calls_run_and_keyword_arguments() -> None:
    seen: list[tuple[list[object], dict[str, object]]] = []

    def servoj(*args: object, **kwargs: object) -> None:
        seen.append((list(args), kwargs))

    scope = DictScope(
        {"q": [0.0] * 6}, {"servoj": servoj, "norm": lambda v: math.sqrt(sum(x * x for x in v))}
    )
    evaluate(parse_expression("servoj(q, t=0.002, lookahead_time=0.1, gain=300)"), scope)
    assert seen == [([[0.0] * 6], {"t": 0.002, "lookahead_time": 0.1, "gain": 300})]
    assert evaluate(parse_expression("norm([3, 4]) * 2"), scope) == 10.0
    with pytest.raises(ScriptRuntimeError):
        evaluate(parse_expression("nope()"), scope)
    with pytest.raises(ScriptRuntimeError):
        evaluate(parse_expression("run t()"), scope)


def test_truth_and_equality_helpers() -> None:
    node = ast.Name(4, 2, "c")
    assert truth(True, node) and not truth(0, node) and truth(0.5, node)
    with pytest.raises(ScriptRuntimeError) as e:
        truth([1], node)
    assert (e.value.line, e.value.column) == (4, 2)
    assert values_equal(Pose([1] * 6), [1.0] * 6) and not values_equal("1", 1) and values_equal(None, None)


def test_values_helpers() -> None:
    assert wrap_int(2**31) == -(2**31) and wrap_int(-(2**31) - 1) == 2**31 - 1 and wrap_int(5) == 5
    assert to_str(Pose([0.605825, -0.720087, 0.233797, -0.0111368, -0.0111357, 1.5707312])) == (
        "p[0.605825,-0.720087,0.233797,-0.0111368,-0.0111357,1.57073]"
    )
    assert to_str([1, 2.5, True]) == "[1,2.5,True]" and to_str("s") == "s" and to_str(3.0) == "3"
    samples: list[object] = [None, True, 1, 1.0, "", [], Pose([0] * 6), Matrix()]
    assert [type_name(v) for v in samples] == [
        "none",
        "bool",
        "int",
        "float",
        "string",
        "list",
        "pose",
        "matrix",
    ]
    nested = [[1, 2], Pose([0] * 6)]
    c = copy_value(nested)
    assert c == nested and c[0] is not nested[0] and c[1] is not nested[1] and type(c[1]) is Pose


def test_compiled_code_is_reusable() -> None:
    code = compile_expr(parse_expression("x * 2 + 1"))
    assert [code(DictScope({"x": i})) for i in range(3)] == [1, 3, 5]


NUMS = st.one_of(st.integers(-(2**31), 2**31 - 1), st.floats(-1e6, 1e6, allow_nan=False))


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(["+", "-", "*", "/", "%"]),
    st.integers(1, 6).flatmap(
        lambda n: st.tuples(st.lists(NUMS, min_size=n, max_size=n), st.lists(NUMS, min_size=n, max_size=n))
    ),
    st.sampled_from(["list-list", "list-scalar", "scalar-list", "pose-list"]),
)
def test_element_wise_matches_scalar_reference(
    op: str, lists: tuple[list[Any], list[Any]], shape: str
) -> None:
    xs, ys = lists
    if shape == "list-scalar":
        ys = [ys[0]] * len(xs)
        a, b = xs, ys[0]
    elif shape == "scalar-list":
        xs = [xs[0]] * len(ys)
        a, b = xs[0], ys
    elif shape == "pose-list":
        xs, ys = (xs * 6)[:6], (ys * 6)[:6]
        a, b = Pose(xs), ys
    else:
        a, b = xs, ys
    want = [outcome(partial(ref_eval, Bin(op, Lit(x), Lit(y)))) for x, y in zip(xs, ys, strict=True)]
    got = outcome(lambda: ev(f"a {op} b", a=a, b=b))
    if any(kind != "ok" for kind, _ in want):
        assert got[0] == next(kind for kind, _ in want if kind != "ok")
        return
    assert got[0] == "ok" and type(got[1]) is (Pose if shape == "pose-list" else list)
    result: Any = got[1]
    assert all(same_value(g, w) for g, (_, w) in zip(result, want, strict=True))
