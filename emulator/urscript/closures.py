"""The plain code shape: code that never waits, as closures ``frame -> value``.

Plain closures run without creating generator frames, which keeps pure code (ur_rtde's register
helpers, pose arithmetic, a function without a loop) cheap on every cycle. Expressions are the
closures of :func:`emulator.urscript.evaluate.compile_expr`; this module adds the leaves the
compiler resolves (slots, calls, ``run``), statements, blocks and a function's frame. A
statement closure returns ``None`` or a control signal (``BREAK``, ``CONTINUE``, ``RETURN``).

The compiler (:mod:`emulator.urscript.compiler`) chooses between this shape and the generator
shape (:mod:`emulator.urscript.generators`) node by node; both build the same semantics.
"""

from __future__ import annotations

from typing import Any

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.compiled import (
    MAX_CALL_DEPTH,
    RETURN,
    UNDEF,
    FunctionInfo,
    Halt,
    Runtime,
    Stmt,
    call_depth_error,
    copying,
    runaway_error,
    wrap_builtin_error,
)
from urhil.emulator.urscript.errors import ScriptRuntimeError
from urhil.emulator.urscript.evaluate import Code, set_index, truth
from urhil.emulator.urscript.values import Value, copy_value

waiting = False


# -- leaves -------------------------------------------------------------------------------------


def _undefined(node: ast.Node, name: str) -> ScriptRuntimeError:
    return ScriptRuntimeError(node.line, node.col, f"Variable '{name}' is not defined")


def load_local(i: int, node: ast.Name) -> Code:
    nm = node.id

    def local(s: list) -> Value:
        v = s[i]
        if v is UNDEF:
            raise _undefined(node, nm)
        return v
    return local


def load_global(G: list[Value], g: int, node: ast.Name) -> Code:
    nm = node.id

    def glob(s: list) -> Value:
        v = G[g]
        if v is UNDEF:
            raise _undefined(node, nm)
        return v
    return glob


def const(v: Value) -> Code:
    return lambda s: v


def spawn(rt: Runtime, info: FunctionInfo, node: ast.Run) -> Code:
    return lambda s: rt.spawn(info, node)


def raiser(node: ast.Call, message: str) -> Code:
    def r(s: list) -> Value:
        raise ScriptRuntimeError(node.line, node.col, message)
    return r


def default_arg(info: FunctionInfo, i: int) -> Code:
    # Defaults are compiled after the signature is known; look them up at call time.
    def d(s: list) -> Value:
        code = info.defaults[i]
        assert code is not None
        return copy_value(code(s))
    return d


# -- calls --------------------------------------------------------------------------------------


def lift(code: Code) -> Code:
    """A plain closure in this shape: itself (the generator shape wraps it)."""
    return code


copy = copying


def user_call(info: FunctionInfo, codes: list[Code], node: ast.Call, rt: Runtime) -> Code:
    assert not info.blocking  # the compiler gives a call of a blocking function the generator shape
    hard = rt.hard_budget

    def call_user(s: list) -> Value:
        rt.ops += 1
        if rt.ops > hard:
            raise runaway_error(node, rt.current.name)
        return info.sync([c(s) for c in codes])  # type: ignore[misc]

    return call_user


def builtin_call(fn: Any, blocking: bool, codes: list[Code], node: ast.Call) -> Code:
    """A call of a built-in that does not wait, specialised by arity (the common ones)."""
    assert not blocking
    n = len(codes)
    if n == 0:
        def call0(s: list) -> Value:
            try:
                return fn()
            except Exception as e:
                raise wrap_builtin_error(node, e) from None
        return call0
    if n == 1:
        a0 = codes[0]

        def call1(s: list) -> Value:
            try:
                return fn(a0(s))
            except Exception as e:
                raise wrap_builtin_error(node, e) from None
        return call1
    if n == 2:
        a0, a1 = codes

        def call2(s: list) -> Value:
            try:
                return fn(a0(s), a1(s))
            except Exception as e:
                raise wrap_builtin_error(node, e) from None
        return call2

    def calln(s: list) -> Value:
        try:
            return fn(*[c(s) for c in codes])
        except Exception as e:
            raise wrap_builtin_error(node, e) from None
    return calln


# -- stores -------------------------------------------------------------------------------------


def store_local(i: int):
    def set_local(s: list, v: Value) -> None:
        s[i] = v
    return set_local


def store_global(G: list[Value], g: int):
    def set_global(s: list, v: Value) -> None:
        G[g] = v
    return set_global


def store_item(container: Code, idx: list[Code], node: ast.Index):
    if len(idx) == 1:
        i0 = idx[0]

        def set_item(s: list, v: Value) -> None:
            set_index(container(s), [i0(s)], v, node)
        return set_item

    def set_item2(s: list, v: Value) -> None:
        set_index(container(s), [f(s) for f in idx], v, node)
    return set_item2


# -- statements ---------------------------------------------------------------------------------


def block(codes: list[Stmt]) -> Stmt:
    if not codes:
        return lambda s: None
    if len(codes) == 1:
        return codes[0]
    codes_t = tuple(codes)

    def blk(s: list) -> Any:
        for c in codes_t:
            r = c(s)
            if r is not None:
                return r
        return None
    return blk


def assign(store, val: Code) -> Stmt:
    def assign(s: list) -> None:
        store(s, val(s))
    return assign


def expr_stmt(e: Code) -> Stmt:
    def expr(s: list) -> None:
        e(s)
    return expr


def ret(val: Code | None) -> Stmt:
    if val is None:
        return lambda s: RETURN

    def ret(s: list) -> Any:
        s[0] = val(s)
        return RETURN
    return ret


def if_(branches: tuple[tuple[Code, Stmt, ast.IfBranch], ...], orelse: Stmt | None) -> Stmt:
    def if_(s: list) -> Any:
        for cond, body, b in branches:
            c = cond(s)
            if c is True or (c is not False and truth(c, b)):
                return body(s)
        return orelse(s) if orelse is not None else None
    return if_


def kill(h: Code, node: ast.Kill, rt: Runtime) -> Stmt:
    def kill(s: list) -> None:
        rt.kill(h(s), node)
    return kill


def exit_critical(rt: Runtime) -> Stmt:
    def exit_critical(s: list) -> None:
        rt.exit_critical()
    return exit_critical


def signal(sig: str) -> Stmt:
    """``break`` / ``continue``."""
    return lambda s: sig


def halt() -> Stmt:
    def halt(s: list) -> None:
        raise Halt()
    return halt



# -- functions ----------------------------------------------------------------------------------


def frame(body: Stmt, nslots: int, npar: int, name: str, where: ast.Node, rt: Runtime):
    """A function that never waits: ``args -> return value``, in a fresh locals list."""
    pad = [UNDEF] * (nslots - 1 - npar)

    def run_sync(args: list) -> Value:
        frame = [None, *args, *pad]
        t = rt.current
        t.depth += 1
        if t.depth > MAX_CALL_DEPTH:
            t.depth -= 1
            raise call_depth_error(where, name)
        try:
            body(frame)
        finally:
            t.depth -= 1
        return frame[0]

    return run_sync
