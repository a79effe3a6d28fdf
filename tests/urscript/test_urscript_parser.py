"""Parser: statements, expressions, newline rules, error reports; hostile input is a CompileError."""

from __future__ import annotations

import time

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.urscript import CompileError, ast, parse, parse_expression


def body(text: str) -> list[ast.Stmt]:
    return parse(text).body


def sexpr(e: ast.Node | None) -> object:
    """A compact structural dump of an expression for comparisons."""
    if e is None:
        return None
    if isinstance(e, ast.Num | ast.Bool | ast.Str):
        return e.value
    if isinstance(e, ast.Name):
        return e.id
    if isinstance(e, ast.Binary):
        return (e.op, sexpr(e.left), sexpr(e.right))
    if isinstance(e, ast.Unary):
        return (e.op, sexpr(e.operand))
    if isinstance(e, ast.ListLit):
        return ["list", *map(sexpr, e.items)]
    if isinstance(e, ast.PoseLit):
        return ["pose", *map(sexpr, e.items)]
    if isinstance(e, ast.Index):
        return ("[]", sexpr(e.target), *map(sexpr, e.indices))
    if isinstance(e, ast.Call):
        return ("call", e.func, *map(sexpr, e.args), *((k.name, sexpr(k.value)) for k in e.kwargs))
    if isinstance(e, ast.Run):
        return ("run", e.thread)
    raise AssertionError(e)


def ex(text: str) -> object:
    return sexpr(parse_expression(text))


# -- expressions ---------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "tree"),
    [
        ("1+2-3", ("-", ("+", 1, 2), 3)),
        ("4*5/6", ("/", ("*", 4, 5), 6)),
        ("(1+2)*3/(4-5)", ("/", ("*", ("+", 1, 2), 3), ("-", 4, 5))),
        ("a - b - c", ("-", ("-", "a", "b"), "c")),
        ("True or False and (1 == 2)", ("or", True, ("and", False, ("==", 1, 2)))),
        ("1 > 2 or 3 != 4 xor 5 < -6", ("or", (">", 1, 2), ("xor", ("!=", 3, 4), ("<", 5, -6)))),
        ("not 42 >= 87 and 87 <= 42", ("and", ("not", (">=", 42, 87)), ("<=", 87, 42))),
        ("a == not b", ("==", "a", ("not", "b"))),
        ("not not x", ("not", ("not", "x"))),
        ("-x * y", ("*", ("-", "x"), "y")),
        ("- - 3", ("-", -3)),
        ("-2147483648", -2147483648),
        ("2147483648", 2147483648.0),  # does not fit an int: a float [U]
        ("x % 5.0", ("%", "x", 5.0)),
        ("q[0] * f", ("*", ("[]", "q", 0), "f")),
        ("m[i, j]", ("[]", "m", "i", "j")),
        ("p[0]", ("[]", "p", 0)),
        ("p[1, 2]", ("[]", "p", 1, 2)),
        ("p[0, 0, 0, x[3], -1, 2.5]", ["pose", 0, 0, 0, ("[]", "x", 3), -1, 2.5]),
        ("[]", ["list"]),
        ("[1, [2, 3]]", ["list", 1, ["list", 2, 3]]),
        ("f()", ("call", "f")),
        ("pose_trans (a, b)", ("call", "pose_trans", "a", "b")),
        ("servoj(q, t=0.002, lookahead_time=0.1, gain=300)",
         ("call", "servoj", "q", ("t", 0.002), ("lookahead_time", 0.1), ("gain", 300))),
        ("tool_contact(direction=get_target_tcp_speed())",
         ("call", "tool_contact", ("direction", ("call", "get_target_tcp_speed")))),
        ("run t()", ("run", "t")),
        ("a or\n  b or\n\tc", ("or", ("or", "a", "b"), "c")),
        ("f(1,\n  2)", ("call", "f", 1, 2)),
        ('"a" + "b"', ("+", "a", "b")),
    ],
)  # fmt: skip
def test_expression_trees(text: str, tree: object) -> None:
    assert ex(text) == tree


@pytest.mark.parametrize(
    "text",
    ["1 +", "(1", "f(a=1, 2)", "f(a=1, a=2)", "p[1, 2, 3]", "p[]", "x[]", "x[1, 2, 3]", "3(1)", "1 2", "[1,]",
     "a = 1", "not", "run t", "run t(1)", "f(,)", "==1"],
)  # fmt: skip
def test_bad_expressions(text: str) -> None:
    with pytest.raises(CompileError):
        parse_expression(text)


def test_expression_positions() -> None:
    e = parse_expression("a +\n  b * c[2]")
    assert isinstance(e, ast.Binary) and (e.line, e.col) == (1, 3)
    assert isinstance(e.right, ast.Binary) and (e.right.line, e.right.col) == (2, 5)
    idx = e.right.right
    assert isinstance(idx, ast.Index) and (idx.line, idx.col) == (2, 8)
    assert (e.left.line, e.left.col) == (1, 1)
    call = parse_expression("  textmsg(x)")
    assert isinstance(call, ast.Call) and (call.line, call.col) == (1, 3)


# -- statements ----------------------------------------------------------------------------------


def test_program_and_functions() -> None:
    prog = body(
        "def prog():\n"
        "  def f(a, b=2, c=[1, 2]):\n    return a + b\n  end\n"
        "  thread t():\n    sync()\n  end\n"
        "  x = f(1)\n"
        "end\n"
    )
    assert len(prog) == 1 and isinstance(prog[0], ast.FuncDef)
    f, t, assign = prog[0].body
    assert isinstance(f, ast.FuncDef) and f.kind == "def" and [p.name for p in f.params] == ["a", "b", "c"]
    assert [sexpr(p.default) for p in f.params] == [None, 2, ["list", 1, 2]]
    assert isinstance(f.body[0], ast.Return) and sexpr(f.body[0].value) == ("+", "a", "b")
    assert isinstance(t, ast.FuncDef) and t.kind == "thread" and t.params == []
    assert isinstance(assign, ast.Assign) and assign.qualifier is None


def test_secondary_program() -> None:
    (sec,) = body("sec set_payload_sec():\n  set_payload(1.0, [0, 0, 0.1])\nend\n")
    assert isinstance(sec, ast.FuncDef) and sec.kind == "sec"
    with pytest.raises(CompileError):
        parse("def a():\n  sec b():\n  end\nend\n")


def test_if_elif_else_and_loops() -> None:
    # Indentation is irrelevant: ur_rtde indents some elifs deeper than their if.
    (stmt,) = body("if a == 1:\n  x = 1\n      elif a == 2:\n  x = 2\nelif (a == 3):\nelse:\n  x = 4\nend\n")
    assert isinstance(stmt, ast.If) and len(stmt.branches) == 3
    assert [sexpr(b.cond) for b in stmt.branches] == [("==", "a", 1), ("==", "a", 2), ("==", "a", 3)]
    assert stmt.branches[2].body == [] and len(stmt.orelse) == 1
    assert [(b.line, b.col) for b in stmt.branches] == [(1, 1), (3, 7), (5, 1)]
    (loop,) = body("while (True):\n  if x: break end\n  continue\nend\n")
    assert isinstance(loop, ast.While) and sexpr(loop.cond) is True
    inner, cont = loop.body
    assert isinstance(inner, ast.If) and isinstance(inner.branches[0].body[0], ast.Break)
    assert isinstance(cont, ast.Continue)


def test_long_elif_chain_is_flat() -> None:
    text = "if c == 0:\n  x = 0\n" + "".join(f"elif c == {i}:\n  x = {i}\n" for i in range(1, 400)) + "end\n"
    (stmt,) = body(text)
    assert isinstance(stmt, ast.If) and len(stmt.branches) == 400


def test_simple_statements() -> None:
    stmts = body(
        "global g\nlocal l = 3\nglobal force_thrd = run force_thread()\nkill force_thrd\njoin h\n"
        "enter_critical\nexit_critical\nhalt\nreturn\nq[0] = 1.5\nm[1, 2] = 0\nx[1][2] = 3\n"
    )
    assert [type(s).__name__ for s in stmts] == [
        "Declare", "Assign", "Assign", "Kill", "Join", "EnterCritical", "ExitCritical", "Halt", "Return",
        "Assign", "Assign", "Assign",
    ]  # fmt: skip
    g, loc, run = stmts[:3]
    assert isinstance(g, ast.Declare) and (g.qualifier, g.name) == ("global", "g")
    assert isinstance(loc, ast.Assign) and loc.qualifier == "local"
    assert isinstance(run, ast.Assign) and sexpr(run.value) == ("run", "force_thread")
    assert [sexpr(s.target) for s in stmts[9:]] == [  # type: ignore[union-attr]
        ("[]", "q", 0),
        ("[]", "m", 1, 2),
        ("[]", ("[]", "x", 1), 2),
    ]


def test_statements_need_no_newlines_and_ignore_indentation() -> None:
    # ur_rtde's offset injection (4.2 of the reference doc).
    stmts = body(
        "    global reg_offset_float = # float register offset\n"
        "0    global reg_offset_int = # int register offset\n"
        "0    global force_mode_type = 2\n"
    )
    assert [(s.target.id, sexpr(s.value)) for s in stmts] == [  # type: ignore[union-attr]
        ("reg_offset_float", 0),
        ("reg_offset_int", 0),
        ("force_mode_type", 2),
    ]
    assert len(body("x = 1 y = 2 f(x) if x: y = 3 end")) == 4


def test_newline_splits_call_and_index() -> None:
    a, b = body("x = a\n(b)\n")
    assert sexpr(a.value) == "a" and isinstance(b, ast.ExprStmt)  # type: ignore[union-attr]
    a, b = body("x = p\n[1, 2]\n")
    assert sexpr(a.value) == "p" and sexpr(b.expr) == ["list", 1, 2]  # type: ignore[union-attr]
    (c,) = body("x = f (1)\n")
    assert sexpr(c.value) == ("call", "f", 1)  # type: ignore[union-attr]


def test_return_value_only_from_same_line() -> None:
    (f,) = body("def f():\n  return\n  g()\nend\n")
    assert isinstance(f, ast.FuncDef) and isinstance(f.body[0], ast.Return) and f.body[0].value is None
    assert len(f.body) == 2
    (f,) = body("def f(p):\n  return (p[0] < 1)\nend\n")
    assert sexpr(f.body[0].value) == ("<", ("[]", "p", 0), 1)  # type: ignore[union-attr]


def test_labels() -> None:
    stmts = body('$ 1 "BeforeStart"\n$ 2 "MoveJ" "breakAfter"\n$5.4 sync()\n')
    assert [type(s).__name__ for s in stmts] == ["Label", "Label", "Label", "ExprStmt"]
    assert [(s.marker, s.texts) for s in stmts[:3]] == [  # type: ignore[union-attr]
        ("1", ["BeforeStart"]),
        ("2", ["MoveJ", "breakAfter"]),
        ("5.4", []),
    ]


# -- errors --------------------------------------------------------------------------------------


def test_urcap_style_error_reports() -> None:
    # URSim answered this program with syntax_error_on_line:3:end: (an unclosed paren on line 2).
    with pytest.raises(CompileError) as e:
        parse('def unbalanced_parens():\n    textmsg("log ", get_actual_tcp_pose()\nend\n')
    assert (e.value.line, e.value.column, e.value.token) == (3, 1, "end")
    assert e.value.primary_text() == "syntax_error_on_line:3:end:"
    with pytest.raises(CompileError) as e:
        parse("def f():\n    movej([0, 1], a=0.25, v=1.0)\n    x = = 2\nend\n")
    assert (e.value.line, e.value.column) == (3, 9)
    assert e.value.primary_text() == "syntax_error_on_line:3:    x = = 2:"


def test_name_not_found_text_format() -> None:
    err = CompileError(2, 3, "name not found", "calldoesntexist", kind="compile_error_name_not_found")
    assert err.primary_text() == "compile_error_name_not_found:calldoesntexist:"


@pytest.mark.parametrize(
    ("text", "line", "col"),
    [
        ("def f():\n  x = 1\n", 3, 1),  # missing end: reported at end of script
        ("def f()\n  x = 1\nend\n", 2, 3),  # missing colon
        ("thread t(a):\nend\n", 1, 8),
        ("def f(a=1, b):\nend\n", 1, 12),
        ("def f(a, a):\nend\n", 1, 10),
        ("f() = 3\n", 1, 5),
        ("end\n", 1, 1),
        ("else:\n", 1, 1),
        ("x = 1 +\n", 2, 1),
        ("global 3 = 4\n", 1, 8),
        ("if x:\n  y = 1\nelse\n  y = 2\nend\n", 4, 3),
    ],
)
def test_error_positions(text: str, line: int, col: int) -> None:
    with pytest.raises(CompileError) as e:
        parse(text)
    assert (e.value.line, e.value.column) == (line, col)
    assert e.value.primary_text().startswith(f"syntax_error_on_line:{line}:")


@pytest.mark.parametrize(
    "text",
    ["(" * 5000, "-" * 5000 + "1", "not " * 3000 + "x", "[" * 5000, "if x:\n" * 3000,
     "x = " + " + ".join(["1"] * 5000), "f(" * 3000, "def f():\n" * 3000, "x = a" + "[0]" * 3000,
     "x = " + "-(" * 2000 + "1" + ")" * 2000],
)  # fmt: skip
def test_hostile_input_is_a_compile_error(text: str) -> None:
    t0 = time.perf_counter()
    with pytest.raises(CompileError):
        parse(text)
    assert time.perf_counter() - t0 < 5.0


_WORDS = st.sampled_from(
    ["def", "thread", "sec", "end", "if", "elif", "else", "while", "return", "break", "continue", "global",
     "local", "run", "kill", "join", "halt", "enter_critical", "exit_critical", "and", "or", "xor", "not",
     "True", "False", "x", "p", "f", "1", "2.5", '"s"', "(", ")", "[", "]", ",", ":", "=", "==", "+", "-",
     "*", "/", "%", "<", ">=", "!=", "$ 1", "# c"]
)  # fmt: skip
_SEPS = st.sampled_from([" ", "\n", "  ", "\n\t"])


@settings(max_examples=1000, deadline=1000)
@given(st.lists(st.tuples(_WORDS, _SEPS), max_size=40))
def test_random_token_soup_gives_script_or_compile_error(words: list[tuple[str, str]]) -> None:
    text = "".join(w + s for w, s in words)
    try:
        script = parse(text)
    except CompileError as e:
        assert 1 <= e.line <= text.count("\n") + 1 and e.column >= 1
        assert e.primary_text().startswith("syntax_error_on_line:")
    else:
        assert isinstance(script, ast.Script)


@settings(max_examples=500, deadline=1000)
@given(st.text(max_size=120))
def test_random_text_gives_script_or_compile_error(text: str) -> None:
    try:
        parse(text)
    except CompileError as e:
        assert e.line >= 1 and e.column >= 1
