"""URScript lexer: text -> tokens with 1-based line/column.

Newlines are plain whitespace to the grammar (ur_rtde's rendered script continues an assignment on
the line after a comment and starts the next statement on that same line); each token only records
whether a newline preceded it (``nl``), which the parser uses to split ``a`` NEWLINE ``(b)`` into two
statements instead of a call. Comments run from ``#`` to the end of the line.

Accepted beyond the manual's examples [U, chosen permissively]: floats ``.5`` / ``5.``, single-quoted
strings, backslash escapes ``\\" \\' \\\\ \\n \\t \\r`` in strings. ``$`` starts a label marker: PolyScope's
``$ 3 "MoveJ"`` label lines and ur_rtde's unrendered ``$5.4`` / ``$5.4|3.15`` version markers both lex
as one ``LABEL`` token (the number part), so they never crash the parser.
"""

from __future__ import annotations

import re

from urhil.emulator.urscript.errors import CompileError

KEYWORDS = frozenset(
    {
        "def", "thread", "sec", "end", "if", "elif", "else", "while", "return", "break",
        "continue", "global", "local", "run", "kill", "join", "halt", "enter_critical",
        "exit_critical", "and", "or", "xor", "not", "True", "False",
    }
)  # fmt: skip

# Token kinds: a keyword or operator's own text, or one of these.
NAME, INT, FLOAT, STRING, LABEL, EOF = "NAME", "INT", "FLOAT", "STRING", "LABEL", "EOF"

_MASTER = re.compile(
    r"""
    (?P<ws>[ \t\r\f\v]+)
  | (?P<nl>\n)
  | (?P<comment>\#[^\n]*)
  | (?P<name>[A-Za-z_][A-Za-z0-9_]*)
  | (?P<float>(?:[0-9]+\.[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?|[0-9]+[eE][+-]?[0-9]+)
  | (?P<int>[0-9]+)
  | (?P<op>==|!=|<=|>=|[-+*/%<>=()\[\],:])
  | (?P<dq>"(?:[^"\\\n]|\\.)*")
  | (?P<sq>'(?:[^'\\\n]|\\.)*')
  | (?P<label>\$[ \t]*[0-9]+(?:\.[0-9]+)?(?:\|[0-9]+(?:\.[0-9]+)?)?)
  | (?P<bad>["'][^\n]*|.)
    """,
    re.VERBOSE,
)

_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "\\": "\\", '"': '"', "'": "'"}
_ESCAPE_RE = re.compile(r"\\(.)")


class Token:
    __slots__ = ("kind", "value", "line", "col", "nl")

    def __init__(self, kind: str, value: object, line: int, col: int, nl: bool) -> None:
        self.kind = kind  # keyword/operator text, or NAME/INT/FLOAT/STRING/LABEL/EOF
        self.value = value  # identifier text, number, decoded string, raw text for the rest
        self.line = line
        self.col = col
        self.nl = nl  # a newline separates this token from the previous one

    @property
    def text(self) -> str:
        """The token as it would be quoted in an error message."""
        if self.kind == EOF:
            return ""
        if self.kind == STRING:
            return '"' + str(self.value) + '"'
        return str(self.value)

    def __repr__(self) -> str:
        return f"Token({self.kind!r}, {self.value!r}, {self.line}, {self.col})"


def _unescape(body: str) -> str:
    if "\\" not in body:
        return body
    return _ESCAPE_RE.sub(lambda m: _ESCAPES.get(m.group(1), "\\" + m.group(1)), body)


def source_line(text: str, line: int) -> str:
    """The text of 1-based ``line`` (empty past the end)."""
    lines = text.split("\n")
    return lines[line - 1].rstrip("\r") if 1 <= line <= len(lines) else ""


def tokenize(text: str) -> list[Token]:
    """Split URScript text into tokens; the list always ends with an EOF token."""
    tokens: list[Token] = []
    append = tokens.append
    line, line_start, nl = 1, 0, True
    for m in _MASTER.finditer(text):
        kind = m.lastgroup
        if kind == "ws" or kind == "comment":
            continue
        if kind == "nl":
            line += 1
            line_start = m.end()
            nl = True
            continue
        start = m.start()
        col = start - line_start + 1
        raw = m.group()
        if kind == "name":
            append(Token(raw if raw in KEYWORDS else NAME, raw, line, col, nl))
        elif kind == "op":
            append(Token(raw, raw, line, col, nl))
        elif kind == "int":
            if len(raw) <= 18:
                append(Token(INT, int(raw), line, col, nl))
            else:  # far beyond 32 bits (and Python's int() refuses > 4300 digits): a float [U]
                append(Token(FLOAT, float(raw), line, col, nl))
        elif kind == "float":
            append(Token(FLOAT, float(raw), line, col, nl))
        elif kind == "dq" or kind == "sq":
            append(Token(STRING, _unescape(raw[1:-1]), line, col, nl))
        elif kind == "label":
            append(Token(LABEL, raw[1:].strip(), line, col, nl))
        else:
            what = "unterminated string" if raw[0] in "\"'" else f"unexpected character {raw!r}"
            raise CompileError(line, col, what, raw[:1], source_line(text, line))
        nl = False
    tokens.append(Token(EOF, "", line, len(text) - line_start + 1, True))
    return tokens
