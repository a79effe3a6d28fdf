"""URScript program compiler: a parsed script -> one closure or generator function per node.

Theory of operation
-------------------
The whole program is resolved before it runs, as on the controller: every ``def``/``thread`` is
hoisted, every name is bound to a slot (a function's locals list, or the program's globals list),
and a name or function that exists nowhere is a ``compile_error_name_not_found:<name>:``. That
first pass, and the analysis of which code may wait, is :mod:`emulator.urscript.analysis`.

Code that can wait -- a ``while`` loop (the budget may suspend it), ``enter_critical``, ``join``,
a built-in that consumes physical time, or a call of a function containing any of those -- gets
the *generator shape* (:mod:`emulator.urscript.generators`); everything else the *plain shape*
(:mod:`emulator.urscript.closures`), closures that run without creating generator frames
(ur_rtde's register helpers, pose arithmetic). This module is the one compiler over both: for
each statement and call it decides the shape, compiles the children in the shape they need, and
hands them to the shape's builder for that node. The semantics (argument binding, scoping,
by-value copies, which statements a block runs) are decided here once; the shapes only differ in
how their closures call children (``c(s)`` or ``yield from g(s)``). A waiting block runs its
plain statements' closures directly.

A generator ``yield``s ``None`` when it consumed physical time (the rest of the frame) and
``SUSPEND`` when the instruction budget ran out; the scheduler (:mod:`emulator.urscript.interpreter`)
resumes it in the next frame. Statement code returns ``None`` or a control signal (``BREAK``,
``CONTINUE``, ``RETURN``); a function's return value travels in slot 0 of its locals list. Values
are copied (by-value semantics) where a stored list could otherwise be aliased: assignment,
argument passing and ``return`` of a name, an index or a list literal.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from urhil.emulator.urscript import analysis, ast, closures, generators
from urhil.emulator.urscript.compiled import (
    BREAK,
    CONSTANTS,
    CONTINUE,
    Builtin,
    CompiledProgram,
    FunctionInfo,
    GenCode,
    Runtime,
    needs_copy,
)
from urhil.emulator.urscript.errors import NAME_NOT_FOUND, CompileError
from urhil.emulator.urscript.evaluate import Code, compile_expr
from urhil.emulator.urscript.lexer import source_line
from urhil.emulator.urscript.values import Value


class Shape(Protocol):
    """A code shape: the module ``closures`` or ``generators``, the same builders in each."""

    waiting: bool

    def lift(self, code: Code, /) -> Any: ...
    def copy(self, code: Any, /) -> Any: ...
    def user_call(self, info: FunctionInfo, args: list, node: ast.Call, rt: Runtime, /) -> Any: ...
    def builtin_call(self, fn: Any, blocking: bool, args: list, node: ast.Call, /) -> Any: ...
    def assign(self, store: Any, val: Any, /) -> Any: ...
    def expr_stmt(self, e: Any, /) -> Any: ...
    def ret(self, val: Any, /) -> Any: ...
    def if_(self, branches: tuple, orelse: Any, /) -> Any: ...
    def kill(self, h: Any, node: ast.Kill, rt: Runtime, /) -> Any: ...


_NO_CODE = (ast.FuncDef, ast.Label, ast.Declare)  # compiled elsewhere, or nothing to run


class _Const:
    """A built-in's Python default, standing in for an argument the call leaves out."""

    __slots__ = ("value",)

    def __init__(self, value: Value) -> None:
        self.value = value


_MISSING = object()


class _Compiler:
    """The program: hoisting, the first pass, then every function's frame."""

    def __init__(self, script: ast.Script, rt: Runtime, builtins: dict[str, Builtin],
                 unsupported: frozenset[str], name: str) -> None:
        self.rt = rt
        self.builtins = builtins
        self.unsupported = unsupported
        self.source = script.source
        self.functions: dict[str, FunctionInfo] = {}
        self.kind = "statements"
        self.name = name
        main_def, main_body, hoist = self._split_main(script.body)
        self.main = FunctionInfo(self.name, "main", main_def, main_body)
        for n in analysis.all_defs(hoist + main_body):
            if n.name not in self.functions:
                self.functions[n.name] = FunctionInfo(n.name, "thread" if n.kind == "thread" else "def",
                                                      n, n.body, list(n.params))
        self.waits = analysis.Waits(self.functions, builtins)

    def _split_main(self, body: list[ast.Stmt]) -> tuple[ast.FuncDef | None, list[ast.Stmt], list[ast.Stmt]]:
        """(the program's ``def``/``sec``, the main body, the definitions to hoist). A script of
        definitions only runs its first ``def``/``sec``; any other runs its statements."""
        prog = [s for s in body if isinstance(s, ast.FuncDef) and s.kind in ("def", "sec")]
        if prog and all(isinstance(s, ast.FuncDef) for s in body):
            main_def = prog[0]
            self.kind, self.name = main_def.kind, main_def.name
            return main_def, main_def.body, [s for s in body if s is not main_def]
        return (None, [s for s in body if not isinstance(s, ast.FuncDef)],
                [s for s in body if isinstance(s, ast.FuncDef)])

    def error(self, node: ast.Node, token: str) -> CompileError:
        return CompileError(node.line, node.col, f"name not found: {token}", token,
                            source_line(self.source, node.line), kind=NAME_NOT_FOUND)

    def compile(self) -> CompiledProgram:
        names = analysis.resolve(self.main, self.functions, self.builtins, self.unsupported, self.error)
        self.global_names, self.G = names.global_names, names.globals
        for f in [self.main, *self.functions.values()]:
            self._function(f)
        return CompiledProgram(self.name, self.kind, self.G, self.global_names, self.main,
                               self.functions, names.physical_calls, names.thread_runs)

    def _function(self, f: FunctionInfo) -> None:
        fc = _FunctionCompiler(self, f)
        if f.params:
            glob_only = _FunctionCompiler(self, FunctionInfo("<defaults>", "def", None, []))
            f.defaults = [compile_expr(p.default, glob_only) if p.default is not None else None
                          for p in f.params]
        nslots, npar = len(f.locals) + 1, len(f.params)
        where = f.node or ast.Name(1, 1, f.name)
        if f.blocking or f.kind != "def":  # threads and the main body are generators always
            f.gen = generators.frame(fc.block(f.body, generators), nslots, npar, f.name, where, self.rt)
        else:
            f.sync = closures.frame(fc.block(f.body, closures), nslots, npar, f.name, where, self.rt)


class _FunctionCompiler:
    """Compiles one function's statements and expressions (implements evaluate.Leaves)."""

    def __init__(self, pc: _Compiler, f: FunctionInfo) -> None:
        self.pc = pc
        self.f = f
        self.rt = pc.rt

    # -- leaves of plain expressions (evaluate.Leaves) -----------------------------------------
    def name(self, node: ast.Name) -> Code:
        nm = node.id
        i = self.f.locals.get(nm)
        if i is not None:
            return closures.load_local(i, node)
        g = self.pc.global_names.get(nm)
        if g is not None:
            return closures.load_global(self.pc.G, g, node)
        if nm in CONSTANTS:
            return closures.const(CONSTANTS[nm])
        raise self.pc.error(node, nm)

    def run(self, node: ast.Run) -> Code:
        return closures.spawn(self.rt, self.pc.functions[node.thread], node)

    def call(self, node: ast.Call) -> Code:
        return self._call(node, closures)

    # -- expressions, in either shape ----------------------------------------------------------
    def expr(self, e: ast.Expr, sh: Shape) -> Any:
        """``e`` in shape ``sh`` (a waiting expression's parts that do not wait are plain)."""
        if not sh.waiting:
            return compile_expr(e, self)
        if not self.pc.waits(e, False):
            return generators.lift(compile_expr(e, self))
        return _WAITING_EXPRESSIONS[type(e)](self, e)

    def value(self, e: Any, sh: Shape) -> Any:
        """An expression whose value is stored or passed on: copied where it could alias."""
        if isinstance(e, _Const):
            return sh.lift(closures.const(e.value))
        if sh.waiting and not self.pc.waits(e, False):
            return generators.lift(self.value(e, closures))
        code = self.expr(e, sh)
        return sh.copy(code) if needs_copy(e) else code

    def _binary(self, e: ast.Binary) -> GenCode:
        return generators.binary(self.expr(e.left, generators), self.expr(e.right, generators), e)

    def _unary(self, e: ast.Unary) -> GenCode:
        return generators.unary(self.expr(e.operand, generators), e)

    def _index(self, e: ast.Index) -> GenCode:
        return generators.index(self.expr(e.target, generators),
                                [self.expr(i, generators) for i in e.indices], e)

    def _sequence(self, e: ast.ListLit | ast.PoseLit) -> GenCode:
        return generators.sequence([self.expr(i, generators) for i in e.items], e)

    # -- calls ---------------------------------------------------------------------------------
    def _call(self, node: ast.Call, sh: Shape) -> Any:
        info = self.pc.functions.get(node.func)
        if info is not None:
            if info.kind == "thread":
                raise self.pc.error(node, node.func)
            args = [self.value(e, sh) if e is not None else sh.lift(closures.default_arg(info, i))
                    for e, i in self._args_user(info, node)]
            return sh.user_call(info, args, node, self.rt)
        b = self.pc.builtins.get(node.func)
        if b is None:
            return sh.lift(closures.raiser(node, f"urhil: built-in '{node.func}' is not supported by "
                                                 "this emulator"))
        return sh.builtin_call(b.fn, b.blocking, [self.value(e, sh) for e in self._args_builtin(b, node)],
                               node)

    def _arg_error(self, node: ast.Node, message: str, token: str, kind: str) -> CompileError:
        return CompileError(node.line, node.col, message, token, source_line(self.pc.source, node.line),
                            kind=kind)

    def _args_user(self, info: FunctionInfo, node: ast.Call) -> list[tuple[ast.Expr | None, int]]:
        """(expression or None for the default, parameter index) for every parameter."""
        params = info.params
        if len(node.args) > len(params):
            raise self._arg_error(node, f"too many arguments to {node.func}", node.func, _WRONG_COUNT)
        given: list[ast.Expr | None] = [*node.args, *([None] * (len(params) - len(node.args)))]
        names = [p.name for p in params]
        for k in node.kwargs:
            if k.name not in names:
                raise self._arg_error(k, f"unknown argument {k.name}", k.name, _UNKNOWN_ARG)
            given[names.index(k.name)] = k.value
        for g, p in zip(given, params, strict=True):
            if g is None and p.default is None:
                raise self._arg_error(node, f"missing argument {p.name} to {node.func}", node.func,
                                      _WRONG_COUNT)
        return [(g, i) for i, g in enumerate(given)]

    def _args_builtin(self, b: Builtin, node: ast.Call) -> list[ast.Expr | _Const]:
        """Argument expressions in parameter order, Python default values for gaps."""
        if b.varargs:
            if node.kwargs:
                raise self._arg_error(node, f"{node.func} takes no keyword arguments", node.func,
                                      _UNKNOWN_ARG)
            return list(node.args)
        params = b.params
        if len(node.args) > len(params):
            raise self._arg_error(node, f"too many arguments to {node.func}", node.func, _WRONG_COUNT)
        given: list[Any] = [*node.args, *([_MISSING] * (len(params) - len(node.args)))]
        for k in node.kwargs:
            if k.name not in params:
                raise self._arg_error(k, f"unknown argument {k.name}", k.name, _UNKNOWN_ARG)
            given[params.index(k.name)] = k.value
        while given and given[-1] is _MISSING:
            given.pop()
        nreq = b.required
        if len(given) < nreq or _MISSING in given[:nreq]:
            i = len(given) if _MISSING not in given[:nreq] else given.index(_MISSING)
            raise self._arg_error(node, f"missing argument {params[i]} to {node.func}", node.func,
                                  _WRONG_COUNT)
        return [_Const(b.defaults[i - nreq]) if g is _MISSING else g for i, g in enumerate(given)]

    # -- statements ----------------------------------------------------------------------------
    def block(self, stmts: list[ast.Stmt], sh: Shape) -> Any:
        """A statement list in shape ``sh``; in a waiting block each statement takes the shape
        it needs."""
        stmts = [s for s in stmts if not isinstance(s, _NO_CODE)]
        if not sh.waiting:
            return closures.block([self.stmt(s, closures) for s in stmts])
        return generators.block([(w, self.stmt(s, generators if w else closures))
                                 for s in stmts for w in (self.pc.waits(s, True),)])

    def stmt(self, st: ast.Stmt, sh: Shape) -> Any:
        return _STATEMENTS[type(st)](self, st, sh)

    def _assign(self, st: ast.Assign, sh: Shape) -> Any:
        return sh.assign(self._store(st.target, st.qualifier), self.value(st.value, sh))

    def _expr_stmt(self, st: ast.ExprStmt, sh: Shape) -> Any:
        return sh.expr_stmt(self.expr(st.expr, sh))

    def _return(self, st: ast.Return, sh: Shape) -> Any:
        return sh.ret(self.value(st.value, sh) if st.value is not None else None)

    def _if(self, st: ast.If, sh: Shape) -> Any:
        branches = tuple((self.expr(b.cond, sh), self.block(b.body, sh), b) for b in st.branches)
        return sh.if_(branches, self.block(st.orelse, sh) if st.orelse else None)

    def _kill(self, st: ast.Kill, sh: Shape) -> Any:
        return sh.kill(self.expr(st.handle, sh), st, self.rt)

    def _while(self, st: ast.While, sh: Shape) -> Any:
        cond_waits = self.pc.waits(st.cond, False)
        body_waits = any(self.pc.waits(s, True) for s in st.body)
        return generators.while_(None if cond_waits else compile_expr(st.cond, self),
                                 self.expr(st.cond, generators) if cond_waits else None,
                                 self.block(st.body, generators if body_waits else closures),
                                 body_waits, st, self.rt)

    def _join(self, st: ast.Join, sh: Shape) -> Any:
        return generators.join(compile_expr(st.handle, self), self.rt)

    def _store(self, target: ast.Target, qualifier: str | None) -> Callable[[list, Value], None]:
        if isinstance(target, ast.Name):
            nm = target.id
            i = self.f.locals.get(nm) if qualifier != "global" else None
            if i is not None:
                return closures.store_local(i)
            g = self.pc.global_names.get(nm)
            if g is None:  # pragma: no cover - resolve() gives every assigned name a slot
                raise self.pc.error(target, nm)
            return closures.store_global(self.pc.G, g)
        return closures.store_item(compile_expr(target.target, self),
                                   [compile_expr(e, self) for e in target.indices], target)


_WRONG_COUNT = "compile_error_wrong_number_of_arguments"
_UNKNOWN_ARG = "compile_error_unknown_argument"

# Expressions that contain a waiting call, in the generator shape (a waiting expression is a
# call, or has one among its operands, items or indices).
_WAITING_EXPRESSIONS: dict[type, Callable[[_FunctionCompiler, Any], GenCode]] = {
    ast.Call: lambda fc, e: fc._call(e, generators),
    ast.Binary: _FunctionCompiler._binary,
    ast.Unary: _FunctionCompiler._unary,
    ast.Index: _FunctionCompiler._index,
    ast.ListLit: _FunctionCompiler._sequence,
    ast.PoseLit: _FunctionCompiler._sequence,
}

# Statements, by node type: (compiler, statement, shape) -> code of that shape. A loop, a
# critical section's entry and a join always wait; the rest wait when an expression in them does.
_STATEMENTS: dict[type, Callable[[_FunctionCompiler, Any, Shape], Any]] = {
    ast.Assign: _FunctionCompiler._assign,
    ast.ExprStmt: _FunctionCompiler._expr_stmt,
    ast.Return: _FunctionCompiler._return,
    ast.If: _FunctionCompiler._if,
    ast.Kill: _FunctionCompiler._kill,
    ast.While: _FunctionCompiler._while,
    ast.Join: _FunctionCompiler._join,
    ast.EnterCritical: lambda fc, st, sh: generators.enter_critical(fc.rt),
    ast.ExitCritical: lambda fc, st, sh: closures.exit_critical(fc.rt),
    ast.Break: lambda fc, st, sh: closures.signal(BREAK),
    ast.Continue: lambda fc, st, sh: closures.signal(CONTINUE),
    ast.Halt: lambda fc, st, sh: closures.halt(),
}


def compile_program(script: ast.Script, rt: Runtime, builtins: dict[str, Builtin],
                    unsupported: frozenset[str] = frozenset(), name: str = "program") -> CompiledProgram:
    """Resolve and compile a parsed script. Raises CompileError (name not found, bad arguments)."""
    return _Compiler(script, rt, builtins, unsupported, name).compile()
