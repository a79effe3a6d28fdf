"""URScript parser: tokens -> :mod:`emulator.urscript.ast`, or a :class:`CompileError`.

Theory of operation: a free-form recursive-descent grammar in which every statement is
self-delimiting, so newlines and indentation carry no meaning (``global x = # c`` NEWLINE
``0    global y = 1`` is two statements). Blocks end at ``end`` (or ``elif``/``else``). The only
places a newline matters, to keep the greedy grammar from gluing two lines together:

* a ``(`` or ``[`` that starts a new line is never a call/index of the previous line's expression;
* ``return`` takes a value only from the same line (``return`` NEWLINE ``foo()`` is two statements).

Expression precedence, loosest first (all binary operators left-associative) [U: the manual gives
examples, not a table; this is the reading under which they all type-check]::

    or   xor   and   not   == != < <= > >=   + -   * / %   unary - +   call/index

``not`` binds looser than comparisons (``not 42 >= 87`` is ``not (42 >= 87)``). ``p[a, ..., f]`` with
six items is a pose literal; ``p[i]`` / ``p[i, j]`` index a variable named ``p`` (ur_rtde has a
parameter ``p``). Nesting and expression depth are bounded so hostile input yields a CompileError,
never a RecursionError.
"""

from __future__ import annotations

from collections.abc import Callable

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.errors import CompileError
from urhil.emulator.urscript.lexer import EOF, FLOAT, INT, LABEL, NAME, STRING, Token, source_line, tokenize
from urhil.emulator.urscript.values import INT_MAX, INT_MIN

_BINARY_PREC = {
    "or": 1, "xor": 2, "and": 3,
    "==": 5, "!=": 5, "<": 5, "<=": 5, ">": 5, ">=": 5,
    "+": 6, "-": 6, "*": 7, "/": 7, "%": 7,
}  # fmt: skip
NOT_PREC = 4  # operand of ``not`` is parsed at comparison level (5)
_BLOCK_END = frozenset({"end", "elif", "else", EOF})
_MAX_NESTING = 64  # brackets, calls, blocks, prefix operators (~11 Python frames each at worst)
_MAX_EXPR_DEPTH = 200  # tree depth of one expression, so compiling/evaluating it cannot overflow


def _int_or_float(v: int) -> int | float:
    # An integer literal that does not fit 32 bits is taken as a float [U].
    return v if INT_MIN <= v <= INT_MAX else float(v)


class _Parser:
    def __init__(self, text: str) -> None:
        self.text = text
        self.toks = tokenize(text)
        self.pos = 0
        self.nesting = 0
        self.depth = 0  # tree depth of the expression parsed last

    # -- token helpers ---------------------------------------------------------------------------
    @property
    def tok(self) -> Token:
        return self.toks[self.pos]

    def peek(self, k: int = 1) -> Token:
        return self.toks[min(self.pos + k, len(self.toks) - 1)]

    def advance(self) -> Token:
        t = self.toks[self.pos]
        if t.kind != EOF:
            self.pos += 1
        return t

    def error(self, message: str, tok: Token | None = None) -> CompileError:
        t = tok or self.tok
        return CompileError(t.line, t.col, message, t.text, source_line(self.text, t.line))

    def expect(self, kind: str, what: str | None = None) -> Token:
        t = self.tok
        if t.kind != kind:
            found = "end of script" if t.kind == EOF else repr(t.text)
            raise self.error(f"expected {what or repr(kind)}, found {found}")
        return self.advance()

    def enter(self) -> None:
        self.nesting += 1
        if self.nesting > _MAX_NESTING:
            raise self.error("nesting too deep")

    # -- statements ------------------------------------------------------------------------------
    def script(self) -> ast.Script:
        body = self.block(top=True)
        if self.tok.kind != EOF:
            raise self.error(f"unexpected {self.tok.text!r}")
        return ast.Script(1, 1, body, self.text)

    def block(self, top: bool = False) -> list[ast.Stmt]:
        self.enter()
        body: list[ast.Stmt] = []
        while self.tok.kind not in _BLOCK_END:
            body.append(self.statement(top))
        self.nesting -= 1
        return body

    def statement(self, top: bool) -> ast.Stmt:
        t = self.tok
        k = t.kind
        if k == "sec" and not top:
            raise self.error("a secondary program must be at the top level")
        keyword = _KEYWORD_STATEMENTS.get(k)
        if keyword is not None:
            return keyword(self, t)
        if k in _SIMPLE:
            self.advance()
            return _SIMPLE[k](t.line, t.col)
        return self.expression_statement(t)

    def while_(self, t: Token) -> ast.While:
        self.advance()
        cond = self.expression()
        self.expect(":")
        body = self.block()
        self.expect("end", "'end'")
        return ast.While(t.line, t.col, cond, body)

    def qualified(self, t: Token) -> ast.Assign | ast.Declare:
        """``global x`` / ``local x``, with an optional assignment."""
        self.advance()
        name = self.expect(NAME, "a variable name")
        if self.tok.kind == "=":
            self.advance()
            target = ast.Name(name.line, name.col, str(name.value))
            return ast.Assign(t.line, t.col, target, self.expression(), t.kind)
        return ast.Declare(t.line, t.col, t.kind, str(name.value))

    def return_(self, t: Token) -> ast.Return:
        self.advance()
        nxt = self.tok
        if not nxt.nl and _starts_expression(nxt):
            return ast.Return(t.line, t.col, self.expression())
        return ast.Return(t.line, t.col)

    def handle_statement(self, t: Token) -> ast.Kill | ast.Join:
        self.advance()
        handle = self.expression()
        cls = ast.Kill if t.kind == "kill" else ast.Join
        return cls(t.line, t.col, handle)

    def label(self, t: Token) -> ast.Label:
        self.advance()
        texts: list[str] = []
        while self.tok.kind == STRING and not self.tok.nl:
            texts.append(str(self.advance().value))
        return ast.Label(t.line, t.col, str(t.value), texts)

    def expression_statement(self, t: Token) -> ast.Assign | ast.ExprStmt:
        if not _starts_expression(t):
            found = "end of script" if t.kind == EOF else repr(t.text)
            raise self.error(f"unexpected {found}, expected a statement")
        expr = self.expression()
        if self.tok.kind == "=":
            eq = self.advance()
            if not _is_target(expr):
                raise self.error("cannot assign to this expression", eq)
            return ast.Assign(t.line, t.col, expr, self.expression())  # type: ignore[arg-type]
        return ast.ExprStmt(t.line, t.col, expr)

    def funcdef(self) -> ast.FuncDef:
        t = self.advance()
        name = self.expect(NAME, "a name")
        self.expect("(", "'('")
        params: list[ast.Param] = []
        seen: set[str] = set()
        while self.tok.kind != ")":
            p = self.expect(NAME, "a parameter name")
            if p.value in seen:
                raise self.error(f"duplicate parameter {p.value!r}", p)
            seen.add(str(p.value))
            default = None
            if self.tok.kind == "=":
                self.advance()
                default = self.expression()
            elif params and params[-1].default is not None:
                raise self.error("parameter without default after one with a default", p)
            params.append(ast.Param(p.line, p.col, str(p.value), default))
            if self.tok.kind != ",":
                break
            self.advance()
        self.expect(")", "')'")
        if params and t.kind != "def":
            raise self.error(f"a {t.kind} takes no parameters", name)
        self.expect(":", "':'")
        body = self.block()
        self.expect("end", "'end'")
        return ast.FuncDef(t.line, t.col, t.kind, str(name.value), params, body)

    def if_(self, t: Token) -> ast.If:
        self.advance()
        branches: list[ast.IfBranch] = []
        kw = t
        while True:
            cond = self.expression()
            self.expect(":", "':'")
            branches.append(ast.IfBranch(kw.line, kw.col, cond, self.block()))
            if self.tok.kind != "elif":
                break
            kw = self.advance()
        orelse: list[ast.Stmt] = []
        if self.tok.kind == "else":
            self.advance()
            self.expect(":", "':'")
            orelse = self.block()
        self.expect("end", "'end'")
        return ast.If(t.line, t.col, branches, orelse)

    # -- expressions -----------------------------------------------------------------------------
    def expression(self) -> ast.Expr:
        """One expression; its tree depth is left in ``self.depth``."""
        self.enter()
        e, self.depth = self.binary(1)
        self.nesting -= 1
        return e

    def binary(self, min_prec: int) -> tuple[ast.Expr, int]:
        """Precedence climbing; returns the expression and its tree depth."""
        left, ldepth = self.prefix()
        while True:
            op = self.tok
            prec = _BINARY_PREC.get(op.kind)
            if prec is None or prec < min_prec:
                return left, ldepth
            self.advance()
            right, rdepth = self.binary(prec + 1)
            ldepth = max(ldepth, rdepth) + 1
            if ldepth > _MAX_EXPR_DEPTH:
                raise self.error("expression too complex", op)
            left = ast.Binary(op.line, op.col, op.kind, left, right)

    def prefix(self) -> tuple[ast.Expr, int]:
        t = self.tok
        if t.kind == "not":
            self.advance()
            self.enter()
            operand, d = self.binary(NOT_PREC + 1)
            self.nesting -= 1
            return ast.Unary(t.line, t.col, "not", operand), d + 1
        if t.kind == "-" or t.kind == "+":
            self.advance()
            nxt = self.tok
            if nxt.kind in (INT, FLOAT) and not self._postfix_follows(1):
                self.advance()
                v = nxt.value
                assert isinstance(v, int | float)
                if t.kind == "-":
                    v = -v
                return ast.Num(t.line, t.col, _int_or_float(v) if isinstance(v, int) else v), 1
            self.enter()
            operand, d = self.prefix()
            self.nesting -= 1
            return ast.Unary(t.line, t.col, t.kind, operand), d + 1
        return self.postfix()

    def _postfix_follows(self, k: int) -> bool:
        n = self.peek(k)
        return n.kind in ("(", "[") and not n.nl

    def postfix(self) -> tuple[ast.Expr, int]:
        e = self.primary()
        depth = self.depth
        while True:
            t = self.tok
            if t.nl or t.kind not in ("(", "["):
                return e, depth
            if t.kind == "(":
                if not isinstance(e, ast.Name):
                    raise self.error("only a name can be called", t)
                e = self.call(e)
            else:
                self.advance()
                indices = self.expr_list("]")
                if not 1 <= len(indices) <= 2:
                    raise self.error("expected one or two indices", t)
                e = ast.Index(t.line, t.col, e, indices)
            depth = max(depth, self.depth) + 1
            if depth > _MAX_EXPR_DEPTH:
                raise self.error("expression too complex", t)

    def call(self, name: ast.Name) -> ast.Call:
        self.advance()  # "("
        self.enter()
        args: list[ast.Expr] = []
        kwargs: list[ast.Keyword] = []
        depth = 0
        while self.tok.kind != ")":
            t = self.tok
            if t.kind == NAME and self.peek().kind == "=":
                self.advance()
                self.advance()
                if any(k.name == t.value for k in kwargs):
                    raise self.error(f"keyword argument {t.value!r} repeated", t)
                kwargs.append(ast.Keyword(t.line, t.col, str(t.value), self.expression()))
            elif kwargs:
                raise self.error("positional argument after keyword argument", t)
            else:
                args.append(self.expression())
            depth = max(depth, self.depth)
            if self.tok.kind != ",":
                break
            self.advance()
        self.expect(")", "')'")
        self.nesting -= 1
        self.depth = depth
        return ast.Call(name.line, name.col, name.id, args, kwargs)

    def expr_list(self, close: str) -> list[ast.Expr]:
        """Comma-separated expressions up to ``close`` (consumed); a trailing comma is an error.
        ``self.depth`` becomes the deepest item's depth."""
        self.enter()
        items: list[ast.Expr] = []
        depth = 0
        if self.tok.kind != close:
            items.append(self.expression())
            depth = self.depth
            while self.tok.kind == ",":
                self.advance()
                items.append(self.expression())
                depth = max(depth, self.depth)
        self.expect(close, repr(close))
        self.nesting -= 1
        self.depth = depth
        return items

    def primary(self) -> ast.Expr:
        """A primary expression; leaves its tree depth in ``self.depth``."""
        t = self.tok
        k = t.kind
        self.depth = 1
        if k == INT:
            self.advance()
            assert isinstance(t.value, int)
            return ast.Num(t.line, t.col, _int_or_float(t.value))
        if k == FLOAT:
            self.advance()
            assert isinstance(t.value, float)
            return ast.Num(t.line, t.col, t.value)
        if k == "True" or k == "False":
            self.advance()
            return ast.Bool(t.line, t.col, k == "True")
        if k == STRING:
            self.advance()
            return ast.Str(t.line, t.col, str(t.value))
        if k == NAME:
            self.advance()
            if t.value == "p" and self.tok.kind == "[" and not self.tok.nl:
                return self.pose_or_index(t)
            return ast.Name(t.line, t.col, str(t.value))
        if k == "(":
            self.advance()
            e = self.expression()
            self.expect(")", "')'")
            return e
        if k == "[":
            self.advance()
            items = self.expr_list("]")
            self.depth += 1
            return ast.ListLit(t.line, t.col, items)
        if k == "run":
            self.advance()
            name = self.expect(NAME, "a thread name")
            self.expect("(", "'('")
            self.expect(")", "')'")
            return ast.Run(name.line, name.col, str(name.value))
        found = "end of script" if k == EOF else repr(t.text)
        raise self.error(f"unexpected {found}, expected an expression")

    def pose_or_index(self, p: Token) -> ast.Expr:
        bracket = self.advance()
        items = self.expr_list("]")
        self.depth += 1
        if len(items) == 6:
            return ast.PoseLit(p.line, p.col, items)
        if 1 <= len(items) <= 2:
            return ast.Index(bracket.line, bracket.col, ast.Name(p.line, p.col, "p"), items)
        raise self.error("a pose needs six values", bracket)


_SIMPLE: dict[str, type[ast.Break | ast.Continue | ast.Halt | ast.EnterCritical | ast.ExitCritical]] = {
    "break": ast.Break,
    "continue": ast.Continue,
    "halt": ast.Halt,
    "enter_critical": ast.EnterCritical,
    "exit_critical": ast.ExitCritical,
}
# Statements that start with a keyword (or a label), by the token's kind.
_KEYWORD_STATEMENTS: dict[str, Callable[[_Parser, Token], ast.Stmt]] = {
    "def": lambda p, t: p.funcdef(), "thread": lambda p, t: p.funcdef(), "sec": lambda p, t: p.funcdef(),
    "if": _Parser.if_, "while": _Parser.while_, "global": _Parser.qualified, "local": _Parser.qualified,
    "return": _Parser.return_, "kill": _Parser.handle_statement, "join": _Parser.handle_statement,
    LABEL: _Parser.label,
}
_EXPR_START = frozenset({NAME, INT, FLOAT, STRING, "True", "False", "(", "[", "-", "+", "not", "run"})


def _starts_expression(t: Token) -> bool:
    return t.kind in _EXPR_START


def _is_target(e: ast.Expr) -> bool:
    while isinstance(e, ast.Index):
        e = e.target
    return isinstance(e, ast.Name)


def parse(text: str) -> ast.Script:
    """Parse a whole script message. Raises :class:`CompileError` and nothing else for bad input."""
    p = _Parser(text)
    try:
        return p.script()
    except RecursionError:  # belt and braces: the nesting limits should prevent this
        raise p.error("script too deeply nested") from None


def parse_expression(text: str) -> ast.Expr:
    """Parse a single expression (tests, ``interpreter_mode`` snippets)."""
    p = _Parser(text)
    try:
        e = p.expression()
    except RecursionError:
        raise p.error("expression too deeply nested") from None
    if p.tok.kind != EOF:
        raise p.error(f"unexpected {p.tok.text!r} after expression")
    return e
