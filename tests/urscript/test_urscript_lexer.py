"""Lexer: token kinds, values and 1-based positions; bad input is a CompileError."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.urscript import CompileError
from urhil.emulator.urscript.lexer import KEYWORDS, tokenize


def kinds(text: str) -> list[tuple[str, object]]:
    return [(t.kind, t.value) for t in tokenize(text)[:-1]]


def test_numbers() -> None:
    assert kinds("12 0.008 1e-5 2.5E+3 .5 5. 7e2") == [
        ("INT", 12), ("FLOAT", 0.008), ("FLOAT", 1e-5), ("FLOAT", 2500.0), ("FLOAT", 0.5),
        ("FLOAT", 5.0), ("FLOAT", 700.0),
    ]  # fmt: skip


def test_huge_and_non_ascii_numbers() -> None:
    assert kinds("1" * 5000) == [("FLOAT", float("inf"))]  # Python's int() would refuse 5000 digits
    assert kinds("2147483648") == [("INT", 2147483648)]  # the parser turns it into a float
    with pytest.raises(CompileError):
        tokenize("x = \u0663")  # an Arabic-Indic digit is not a URScript digit


def test_keywords_names_and_operators() -> None:
    assert kinds("if a_1 >= -2:") == [
        ("if", "if"),
        ("NAME", "a_1"),
        (">=", ">="),
        ("-", "-"),
        ("INT", 2),
        (":", ":"),
    ]
    assert kinds("not x xor y and z or True") == [
        ("not", "not"), ("NAME", "x"), ("xor", "xor"), ("NAME", "y"), ("and", "and"), ("NAME", "z"),
        ("or", "or"), ("True", "True"),
    ]  # fmt: skip
    # Names the ur_rtde script uses as variables are not keywords.
    for name in ("p", "async", "time", "type", "sum", "dir", "q"):
        assert name not in KEYWORDS and kinds(name) == [("NAME", name)]
    assert {"enter_critical", "exit_critical", "sec", "halt", "run", "kill", "join"} <= KEYWORDS


def test_strings() -> None:
    assert kinds('"abc" \'d e\' "a\\"b" "x\\ny" "c:\\\\"') == [
        ("STRING", "abc"), ("STRING", "d e"), ("STRING", 'a"b'), ("STRING", "x\ny"), ("STRING", "c:\\"),
    ]  # fmt: skip


def test_comments_and_newline_flags() -> None:
    toks = tokenize("global x = # float register offset\n0    global y = 2 # tail")
    assert [(t.kind, t.line, t.col, t.nl) for t in toks] == [
        ("global", 1, 1, True), ("NAME", 1, 8, False), ("=", 1, 10, False), ("INT", 2, 1, True),
        ("global", 2, 6, False), ("NAME", 2, 13, False), ("=", 2, 15, False), ("INT", 2, 17, False),
        ("EOF", 2, 25, True),
    ]  # fmt: skip


def test_label_markers() -> None:
    assert kinds('$ 3 "MoveJ"') == [("LABEL", "3"), ("STRING", "MoveJ")]
    assert kinds("$5.4    sync()")[0] == ("LABEL", "5.4")
    assert kinds("$5.4|3.15 x")[0] == ("LABEL", "5.4|3.15")


@pytest.mark.parametrize(
    ("text", "line", "col", "token"),
    [
        ("x = @", 1, 5, "@"),
        ('a\n  b = "open', 2, 7, '"'),
        ("x = {1}", 1, 5, "{"),
        ("y;", 1, 2, ";"),
        ("$x", 1, 1, "$"),
    ],
)
def test_bad_characters(text: str, line: int, col: int, token: str) -> None:
    with pytest.raises(CompileError) as e:
        tokenize(text)
    assert (e.value.line, e.value.column, e.value.token) == (line, col, token)


_PIECES = st.sampled_from(
    ["x", "p", "abc_9", "def", "end", "elif", "True", "12", "3.5", "1e-3", '"s t"', "'q'", "==", "!=",
     "<=", ">=", "<", ">", "=", "+", "-", "*", "/", "%", "(", ")", "[", "]", ",", ":"]
)  # fmt: skip
_GAPS = st.sampled_from([" ", "  ", "\t", "\n", " # note\n", "\r\n", "\n\n   "])


@settings(max_examples=300)
@given(st.lists(st.tuples(_PIECES, _GAPS), min_size=1, max_size=30))
def test_positions_round_trip(pieces: list[tuple[str, str]]) -> None:
    text, expected = "", []
    line, col = 1, 1
    for piece, gap in pieces:
        expected.append((piece, line, col))
        text += piece + gap
        col += len(piece)
        for ch in gap:
            if ch == "\n":
                line, col = line + 1, 1
            else:
                col += 1
    toks = tokenize(text)[:-1]
    lines = text.split("\n")
    assert [(t.line, t.col) for t in toks] == [(ln, c) for _, ln, c in expected]
    for tok, (piece, ln, c) in zip(toks, expected, strict=True):
        assert lines[ln - 1][c - 1 :].startswith(piece)
        assert tok.kind == piece or tok.kind in ("NAME", "INT", "FLOAT", "STRING")


@settings(max_examples=500)
@given(st.text(max_size=80))
def test_random_text_never_crashes(text: str) -> None:
    try:
        toks = tokenize(text)
    except CompileError as e:
        assert 1 <= e.line <= text.count("\n") + 1 and e.column >= 1
    else:
        assert toks[-1].kind == "EOF"
