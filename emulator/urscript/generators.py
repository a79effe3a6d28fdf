"""The generator code shape: code that may wait, as generator functions ``frame -> generator``.

A generator ``yield``s ``None`` when it consumed physical time (the rest of the frame) and
``SUSPEND`` when the instruction budget ran out (only a ``while`` loop checks the budget); the
scheduler resumes it in the next frame. Its return value is the expression's value, or the
statement's control signal (``None``, ``BREAK``, ``CONTINUE``, ``RETURN``), as in the plain shape
(:mod:`emulator.urscript.closures`), whose closures a block here calls directly where a statement
does not wait. The compiler (:mod:`emulator.urscript.compiler`) chooses the shape node by node.
"""

from __future__ import annotations

from typing import Any

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.compiled import (
    BREAK,
    CONTINUE,
    MAX_CALL_DEPTH,
    RETURN,
    SUSPEND,
    UNDEF,
    FunctionInfo,
    Gen,
    GenCode,
    GenStmt,
    Runtime,
    call_depth_error,
    runaway_error,
    wrap_builtin_error,
)
from urhil.emulator.urscript.errors import ScriptRuntimeError
from urhil.emulator.urscript.evaluate import Code, binary_op, get_index, truth, unary_op
from urhil.emulator.urscript.values import Pose, copy_value, type_name

waiting = True


def lift(code: Code) -> GenCode:
    """A plain closure as a generator function that returns its value without waiting."""
    def g(s: list) -> Gen:
        return code(s)
        yield  # pragma: no cover - makes this a generator

    return g


def copy(g: GenCode) -> GenCode:
    """``g`` with a by-value copy of its result."""
    def gcopy(s: list) -> Gen:
        v = yield from g(s)
        return copy_value(v)
    return gcopy


# -- expressions that contain a waiting call ------------------------------------------------------


def binary(lg: GenCode, rg: GenCode, node: ast.Binary) -> GenCode:
    op = node.op

    def gbin(s: list) -> Gen:
        a = yield from lg(s)
        if op == "and" or op == "or":
            ta = truth(a, node)
            if ta is (op == "or"):
                return ta
            return truth((yield from rg(s)), node)
        b = yield from rg(s)
        return binary_op(op, a, b, node)

    return gbin


def unary(og: GenCode, node: ast.Unary) -> GenCode:
    op = node.op

    def gun(s: list) -> Gen:
        return unary_op(op, (yield from og(s)), node)

    return gun


def index(tg: GenCode, ig: list[GenCode], node: ast.Index) -> GenCode:
    def gidx(s: list) -> Gen:
        c = yield from tg(s)
        idx = []
        for g in ig:
            idx.append((yield from g(s)))
        return get_index(c, idx, node)

    return gidx


def sequence(gs: list[GenCode], node: ast.ListLit | ast.PoseLit) -> GenCode:
    """A list or pose literal."""
    is_pose = isinstance(node, ast.PoseLit)

    def glist(s: list) -> Gen:
        vals = []
        for g in gs:
            vals.append((yield from g(s)))
        if is_pose:
            for v in vals:
                if type(v) is not int and type(v) is not float:
                    raise ScriptRuntimeError(node.line, node.col, "Type error: a pose element must be a "
                                             f"number, got {type_name(v)}")
            return Pose(vals)
        return vals

    return glist


# -- calls --------------------------------------------------------------------------------------


def user_call(info: FunctionInfo, gens: list[GenCode], node: ast.Call, rt: Runtime) -> GenCode:
    """A call of a script function whose arguments or body may wait."""
    hard = rt.hard_budget
    if info.blocking:
        def guser(s: list) -> Gen:
            rt.ops += 1
            if rt.ops > hard:
                raise runaway_error(node, rt.current.name)
            args = []
            for g in gens:
                args.append((yield from g(s)))
            return (yield from info.gen(args))  # type: ignore[misc]
        return guser

    def guser_sync(s: list) -> Gen:
        rt.ops += 1
        if rt.ops > hard:
            raise runaway_error(node, rt.current.name)
        args = []
        for g in gens:
            args.append((yield from g(s)))
        return info.sync(args)  # type: ignore[misc]
    return guser_sync


def builtin_call(fn: Any, blocking: bool, gens: list[GenCode], node: ast.Call) -> GenCode:
    """A call of a built-in that waits, or whose arguments wait."""
    def gbuiltin(s: list) -> Gen:
        args = []
        for g in gens:
            args.append((yield from g(s)))
        try:
            if blocking:
                return (yield from fn(*args))
            return fn(*args)
        except Exception as e:
            raise wrap_builtin_error(node, e) from None

    return gbuiltin


# -- statements ---------------------------------------------------------------------------------


def block(items: list[tuple[bool, Any]]) -> GenStmt:
    """(waits, code) per statement: a waiting one's generator, else its plain closure."""
    items_t = tuple(items)

    def gblk(s: list) -> Gen:
        for waits, c in items_t:
            r = (yield from c(s)) if waits else c(s)
            if r is not None:
                return r
        return None
    return gblk


def assign(store, g: GenCode) -> GenStmt:
    def gassign(s: list) -> Gen:
        store(s, (yield from g(s)))
    return gassign


def expr_stmt(g: GenCode) -> GenStmt:
    def gexpr_(s: list) -> Gen:
        yield from g(s)
    return gexpr_


def ret(g: GenCode | None) -> GenStmt:
    assert g is not None  # a bare return never waits

    def gret(s: list) -> Gen:
        s[0] = yield from g(s)
        return RETURN
    return gret


def if_(branches: tuple[tuple[GenCode, GenStmt, ast.IfBranch], ...], orelse: GenStmt | None) -> GenStmt:
    def gif(s: list) -> Gen:
        for cond, body, b in branches:
            c = yield from cond(s)
            if c is True or (c is not False and truth(c, b)):
                return (yield from body(s))
        if orelse is not None:
            return (yield from orelse(s))
        return None
    return gif


def kill(hg: GenCode, node: ast.Kill, rt: Runtime) -> GenStmt:
    def gkill(s: list) -> Gen:
        rt.kill((yield from hg(s)), node)
    return gkill


def enter_critical(rt: Runtime) -> GenStmt:
    def genter(s: list) -> Gen:
        while not rt.enter_critical():
            yield None
    return genter


def join(h: Code, rt: Runtime) -> GenStmt:
    def gjoin(s: list) -> Gen:
        handle = h(s)
        while not rt.finished(handle):
            yield None
    return gjoin


def while_(cond: Code | None, gcond: GenCode | None, body: Any, body_waits: bool,
           node: ast.While, rt: Runtime) -> GenStmt:
    """The loop; ``cond`` plain or ``gcond`` waiting, ``body`` a generator if ``body_waits``.
    Each pass counts against the budget: past it the thread suspends (outside a critical
    section), past the hard budget it is a runaway."""
    budget, hard = rt.budget, rt.hard_budget

    def gwhile(s: list) -> Gen:
        while True:
            c = cond(s) if cond is not None else (yield from gcond(s))  # type: ignore[misc]
            if not (c is True or (c is not False and truth(c, node))):
                return None
            r = (yield from body(s)) if body_waits else body(s)
            if r is not None and r is not CONTINUE:
                return None if r is BREAK else r
            rt.ops += 1
            if rt.ops > budget:
                if rt.crit_owner is not rt.current:
                    rt.current.where = node
                    yield SUSPEND
                elif rt.ops > hard:
                    raise runaway_error(node, rt.current.name)
    return gwhile


# -- functions ----------------------------------------------------------------------------------


def frame(gbody: GenStmt, nslots: int, npar: int, name: str, where: ast.Node, rt: Runtime):
    """A function that may wait (and every thread and program body): ``args -> generator``
    returning the return value, in a fresh locals list."""
    pad = [UNDEF] * (nslots - 1 - npar)

    def run_gen(args: list) -> Gen:
        frame = [None, *args, *pad]
        t = rt.current
        t.depth += 1
        if t.depth > MAX_CALL_DEPTH:
            t.depth -= 1
            raise call_depth_error(where, name)
        try:
            yield from gbody(frame)
        finally:
            t.depth -= 1
        return frame[0]

    return run_gen

