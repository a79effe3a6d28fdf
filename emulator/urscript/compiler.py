"""URScript program compiler: a parsed script -> closures (pure code) and generators (code that waits).

Theory of operation
-------------------
The whole program is resolved before it runs, as on the controller: every ``def``/``thread`` is
hoisted, every name is bound to a slot (a function's locals list, or the program's globals list),
and a name or function that exists nowhere is a ``compile_error_name_not_found:<name>:``.

Scoping [D with U details]: names assigned in the program body (outside functions) and names
declared ``global`` anywhere are globals; inside a function a parameter, a ``local`` name, or an
assigned name that is not a global is a local; any other name read must be a global.

Code that can wait -- a ``while`` loop (the budget may suspend it), ``enter_critical``, ``join``,
a built-in that consumes physical time, or a call of a function containing any of those -- is
compiled to generator functions; everything else to plain closures, which run without creating
generator frames (ur_rtde's register helpers, pose arithmetic). A generator ``yield``s ``None``
when it consumed physical time (the rest of the frame) and ``SUSPEND`` when the instruction budget
ran out; the scheduler (:mod:`emulator.urscript.interpreter`) resumes it in the next frame.

Statement closures return ``None`` or a control signal (``BREAK``, ``CONTINUE``, ``RETURN``); a
function's return value travels in slot 0 of its locals list. Values are copied (by-value
semantics) where a stored list could otherwise be aliased: assignment, argument passing and
``return`` of a name, an index or a list literal.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Generator, Iterator
from dataclasses import dataclass, field
from typing import Any, Protocol

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.errors import NAME_NOT_FOUND, CompileError, ScriptRuntimeError
from urhil.emulator.urscript.evaluate import Code, compile_expr, get_index, set_index, truth
from urhil.emulator.urscript.lexer import source_line
from urhil.emulator.urscript.values import Matrix, Pose, Value, copy_value, type_name


class _Undef:
    __slots__ = ()

    def __repr__(self) -> str:
        return "UNDEF"


UNDEF = _Undef()  # a slot that was never assigned
SUSPEND = "suspend"  # yielded when the per-frame instruction budget is used up
BREAK, CONTINUE, RETURN = "break", "continue", "return"
CONSTANTS: dict[str, Value] = {"pi": math.pi}  # built-in variables [D: the manual's ``pi``]
MAX_CALL_DEPTH = 100  # URScript call depth [U]; well below Python's recursion limit


class Halt(BaseException):
    """``halt``: ends the whole program (a BaseException so built-in error wrapping passes it)."""


class ThreadKilled(BaseException):
    """A thread killed itself (``kill`` of its own handle)."""


class BuiltinError(Exception):
    """Raised by a built-in for bad arguments; the call site adds line and column."""


Gen = Generator[Any, None, Any]
Stmt = Callable[[list], Any]
GenStmt = Callable[[list], Gen]


@dataclass
class Builtin:
    """A built-in function. ``blocking``: ``fn`` returns a generator (it waits). ``physical``:
    it consumes physical time (refused in ``sec`` programs). Parameters come from ``fn``'s
    signature: positional order and Python defaults are the URScript ones."""

    name: str
    fn: Callable[..., Any]
    blocking: bool = False
    physical: bool = False
    params: tuple[str, ...] = ()
    defaults: tuple[Any, ...] = ()  # for the trailing parameters
    varargs: bool = False

    def __post_init__(self) -> None:
        sig = inspect.signature(self.fn)
        names, defaults = [], []
        for p in sig.parameters.values():
            if p.kind is p.VAR_POSITIONAL:
                self.varargs = True
                continue
            names.append(p.name)
            if p.default is not p.empty:
                defaults.append(p.default)
        self.params = tuple(names)
        self.defaults = tuple(defaults)

    @property
    def required(self) -> int:
        return len(self.params) - len(self.defaults)


def builtin(name: str | None = None, blocking: bool = False, physical: bool | None = None):
    """Decorator for built-in implementations (``physical`` defaults to ``blocking``)."""

    def wrap(fn: Callable[..., Any]) -> Callable[..., Any]:
        fn._urscript = (name or fn.__name__.rstrip("_"), blocking,  # type: ignore[attr-defined]
                        blocking if physical is None else physical)
        return fn

    return wrap


def collect_builtins(*owners: object) -> dict[str, Builtin]:
    """Every ``@builtin`` method or function of the given objects/modules, by URScript name."""
    out: dict[str, Builtin] = {}
    for owner in owners:
        for attr in dir(owner):
            fn = getattr(owner, attr, None)
            spec = getattr(fn, "_urscript", None)
            if spec is not None and callable(fn):
                name, blocking, physical = spec
                out[name] = Builtin(name, fn, blocking, physical)
    return out


class Runtime(Protocol):
    """What compiled code needs from the scheduler."""

    ops: int  # instructions (loop passes, calls) since the current thread was resumed
    budget: int  # per-frame instruction budget before a thread is suspended
    hard_budget: int  # never exceeded, even inside a critical section or plain code
    current: Any  # the running thread: has ``depth``, ``where``
    crit_owner: Any

    def spawn(self, thread: FunctionInfo, node: ast.Run) -> int: ...
    def kill(self, handle: Value, node: ast.Node) -> None: ...
    def finished(self, handle: Value) -> bool: ...
    def enter_critical(self) -> bool: ...
    def exit_critical(self) -> None: ...


@dataclass(eq=False)
class FunctionInfo:
    name: str
    kind: str  # "def", "thread", "main"
    node: ast.FuncDef | None
    body: list[ast.Stmt]
    params: list[ast.Param] = field(default_factory=list)
    locals: dict[str, int] = field(default_factory=dict)  # name -> slot (slot 0: return value)
    blocking: bool = False
    calls: set[str] = field(default_factory=set)
    sync: Callable[[list], Value] | None = None
    gen: Callable[[list], Gen] | None = None
    defaults: list[Code | None] = field(default_factory=list)


@dataclass
class CompiledProgram:
    name: str
    kind: str  # "def", "sec" or "statements"
    globals: list[Value]
    global_names: dict[str, int]
    main: FunctionInfo
    functions: dict[str, FunctionInfo]
    physical_calls: list[ast.Call]  # calls of time-consuming built-ins, in source order
    thread_runs: list[ast.Run]


def runaway_error(node: ast.Node, thread: str) -> ScriptRuntimeError:
    # The manual only says "an exception like 'Lost communication with Controller'" [U text].
    return ScriptRuntimeError(node.line, node.col, f"Thread '{thread}' used too much time "
                                                   "without consuming physical time")


# -- analysis ------------------------------------------------------------------------------------


_FIELDS: dict[type, tuple[str, ...]] = {}


def _children(n: ast.Node) -> Iterator[ast.Node]:
    names = _FIELDS.get(type(n))
    if names is None:
        names = _FIELDS[type(n)] = tuple(f for f in n.__dataclass_fields__
                                         if f not in ("line", "col", "source"))
    for name in names:
        v = getattr(n, name)
        if isinstance(v, ast.Node):
            yield v
        elif isinstance(v, list):
            for x in v:
                if isinstance(x, ast.Node):
                    yield x


def _walk_local(nodes: list[ast.Stmt] | list[ast.Node]) -> Iterator[ast.Node]:
    """Pre-order walk that does not enter nested function definitions."""
    stack: list[ast.Node] = list(reversed(nodes))
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, ast.FuncDef):
            continue
        stack.extend(reversed(list(_children(n))))


def _target_name(t: ast.Node) -> ast.Name:
    while isinstance(t, ast.Index):
        t = t.target
    assert isinstance(t, ast.Name)
    return t


class _Compiler:
    def __init__(self, script: ast.Script, rt: Runtime, builtins: dict[str, Builtin],
                 unsupported: frozenset[str], name: str) -> None:
        self.script = script
        self.rt = rt
        self.builtins = builtins
        self.unsupported = unsupported
        self.source = script.source
        self.functions: dict[str, FunctionInfo] = {}
        self.global_names: dict[str, int] = {}
        self.G: list[Value] = []
        self.physical_calls: list[ast.Call] = []
        self.thread_runs: list[ast.Run] = []
        self.kind = "statements"
        self.name = name
        self._waits: dict[tuple[int, bool], bool] = {}
        body = script.body
        prog = [s for s in body if isinstance(s, ast.FuncDef) and s.kind in ("def", "sec")]
        if prog and all(isinstance(s, ast.FuncDef) for s in body):
            main_def = prog[0]
            self.kind = main_def.kind
            self.name = main_def.name
            main_body = main_def.body
            hoist = [s for s in body if s is not main_def]
        else:
            main_def = None
            main_body = [s for s in body if not isinstance(s, ast.FuncDef)]
            hoist = [s for s in body if isinstance(s, ast.FuncDef)]
        self.main = FunctionInfo(self.name, "main", main_def, main_body)
        for n in self._all_defs(hoist + main_body):
            if n.name not in self.functions:
                self.functions[n.name] = FunctionInfo(n.name, "thread" if n.kind == "thread" else "def",
                                                      n, n.body, list(n.params))

    def _all_defs(self, nodes: list[ast.Stmt]) -> Iterator[ast.FuncDef]:
        stack: list[ast.Node] = list(reversed(nodes))
        while stack:
            n = stack.pop()
            if isinstance(n, ast.FuncDef):
                yield n
            stack.extend(reversed(list(_children(n))))

    def node_waits(self, n: ast.Node, statements: bool) -> bool:
        key = (id(n), statements)
        hit = self._waits.get(key)
        if hit is not None:
            return hit
        r = False
        if isinstance(n, ast.Call):
            info = self.functions.get(n.func)
            if info is not None:
                r = info.blocking and info.kind == "def"
            else:
                b = self.builtins.get(n.func)
                r = b is not None and b.blocking
        elif statements and isinstance(n, ast.While | ast.EnterCritical | ast.Join):
            r = True
        if not r and not isinstance(n, ast.FuncDef):
            r = any(self.node_waits(c, statements) for c in _children(n))
        self._waits[key] = r
        return r

    def error(self, node: ast.Node, token: str) -> CompileError:
        return CompileError(node.line, node.col, f"name not found: {token}", token,
                            source_line(self.source, node.line), kind=NAME_NOT_FOUND)

    # -- pass 1: names -------------------------------------------------------------------------
    def resolve(self) -> None:  # noqa: C901 - to split (#11)
        glob: list[str] = []
        funcs = [self.main, *self.functions.values()]
        nodes = {id(f): list(_walk_local(f.body)) for f in funcs}
        for n in nodes[id(self.main)]:
            if isinstance(n, ast.Assign) and n.qualifier != "local" and isinstance(n.target, ast.Name):
                glob.append(n.target.id)
        for f in funcs:
            for n in nodes[id(f)]:
                if isinstance(n, ast.Declare | ast.Assign) and getattr(n, "qualifier", None) == "global":
                    glob.append(n.name if isinstance(n, ast.Declare) else _target_name(n.target).id)
        for g in glob:
            if g not in self.global_names:
                self.global_names[g] = len(self.G)
                self.G.append(UNDEF)
        for f in funcs:
            slots = f.locals
            for p in f.params:
                slots[p.name] = len(slots) + 1
            local_q = {n.name if isinstance(n, ast.Declare) else _target_name(n.target).id
                       for n in nodes[id(f)]
                       if isinstance(n, ast.Declare | ast.Assign) and getattr(n, "qualifier", None) == "local"}
            for n in nodes[id(f)]:
                if isinstance(n, ast.Assign) and isinstance(n.target, ast.Name):
                    nm = n.target.id
                    if n.qualifier == "global" or nm in slots:
                        continue
                    if nm in local_q or n.qualifier == "local" or (nm not in self.global_names):
                        slots[nm] = len(slots) + 1
                elif isinstance(n, ast.Declare) and n.qualifier == "local" and n.name not in slots:
                    slots[n.name] = len(slots) + 1
            # calls, for the blocking analysis; direct waits
            for n in nodes[id(f)]:
                if isinstance(n, ast.While | ast.EnterCritical | ast.Join):
                    f.blocking = True
                elif isinstance(n, ast.Call):
                    if n.func in self.functions:
                        f.calls.add(n.func)
                    elif n.func in self.builtins:
                        b = self.builtins[n.func]
                        if b.blocking:
                            f.blocking = True
                        if b.physical:
                            self.physical_calls.append(n)
                    elif n.func not in self.unsupported:
                        raise self.error(n, n.func)
                elif isinstance(n, ast.Run):
                    t = self.functions.get(n.thread)
                    if t is None or t.kind != "thread":
                        raise self.error(n, n.thread)
                    self.thread_runs.append(n)
        changed = True
        while changed:
            changed = False
            for f in [self.main, *self.functions.values()]:
                if not f.blocking and any(self.functions[c].blocking for c in f.calls):
                    f.blocking = changed = True
        self.physical_calls.sort(key=lambda c: (c.line, c.col))

    # -- pass 2: code --------------------------------------------------------------------------
    def compile(self) -> CompiledProgram:
        self.resolve()
        for f in [self.main, *self.functions.values()]:
            self._function(f)
        return CompiledProgram(self.name, self.kind, self.G, self.global_names, self.main,
                               self.functions, self.physical_calls, self.thread_runs)

    def _function(self, f: FunctionInfo) -> None:
        fc = _FunctionCompiler(self, f)
        if f.params:
            glob_only = _FunctionCompiler(self, FunctionInfo("<defaults>", "def", None, []))
            f.defaults = [compile_expr(p.default, glob_only) if p.default is not None else None
                          for p in f.params]
        nslots = len(f.locals) + 1
        npar = len(f.params)
        pad = [UNDEF] * (nslots - 1 - npar)
        rt = self.rt
        name = f.name
        where = f.node or ast.Name(1, 1, name)
        if f.blocking or f.kind != "def":
            gbody = fc.gen_block(f.body)

            def run_gen(args: list) -> Gen:
                frame = [None, *args, *pad]
                t = rt.current
                t.depth += 1
                if t.depth > MAX_CALL_DEPTH:
                    t.depth -= 1
                    raise ScriptRuntimeError(where.line, where.col, f"Call depth exceeded in '{name}'")
                try:
                    yield from gbody(frame)
                finally:
                    t.depth -= 1
                return frame[0]

            f.gen = run_gen
        else:
            body = fc.block(f.body)

            def run_sync(args: list) -> Value:
                frame = [None, *args, *pad]
                t = rt.current
                t.depth += 1
                if t.depth > MAX_CALL_DEPTH:
                    t.depth -= 1
                    raise ScriptRuntimeError(where.line, where.col, f"Call depth exceeded in '{name}'")
                try:
                    body(frame)
                finally:
                    t.depth -= 1
                return frame[0]

            f.sync = run_sync


def _needs_copy(e: ast.Expr) -> bool:
    return isinstance(e, ast.Name | ast.Index | ast.ListLit)


def _copying(code: Code) -> Code:
    def c(s: Any) -> Value:
        v = code(s)
        t = type(v)
        return copy_value(v) if t is list or t is Pose or t is Matrix else v

    return c


def _undefined(node: ast.Node, name: str) -> ScriptRuntimeError:
    return ScriptRuntimeError(node.line, node.col, f"Variable '{name}' is not defined")


def _wrap_builtin_error(node: ast.Call, e: Exception) -> ScriptRuntimeError:
    if isinstance(e, ScriptRuntimeError):
        return e
    if isinstance(e, BuiltinError):
        return ScriptRuntimeError(node.line, node.col, f"{node.func}: {e}")
    if isinstance(e, RecursionError):
        return ScriptRuntimeError(node.line, node.col, "Call depth exceeded")
    # Any other failure inside a built-in is the program's fault (bad argument types/values).
    return ScriptRuntimeError(node.line, node.col, f"{node.func}: invalid arguments ({type(e).__name__}: {e})")


class _FunctionCompiler:
    """Compiles one function's statements and expressions (implements evaluate.Leaves)."""

    def __init__(self, pc: _Compiler, f: FunctionInfo) -> None:
        self.pc = pc
        self.f = f
        self.rt = pc.rt

    # -- leaves (evaluate.Leaves) --------------------------------------------------------------
    def name(self, node: ast.Name) -> Code:
        nm = node.id
        i = self.f.locals.get(nm)
        if i is not None:
            def local(s: list) -> Value:
                v = s[i]
                if v is UNDEF:
                    raise _undefined(node, nm)
                return v
            return local
        g = self.pc.global_names.get(nm)
        if g is not None:
            G = self.pc.G

            def glob(s: list) -> Value:
                v = G[g]
                if v is UNDEF:
                    raise _undefined(node, nm)
                return v
            return glob
        if nm in CONSTANTS:
            c = CONSTANTS[nm]
            return lambda s: c
        raise self.pc.error(node, nm)

    def run(self, node: ast.Run) -> Code:
        info = self.pc.functions[node.thread]
        rt = self.rt
        return lambda s: rt.spawn(info, node)

    def call(self, node: ast.Call) -> Code:
        code = self._call(node, None)
        assert code is not None
        return code

    def _args_user(self, info: FunctionInfo, node: ast.Call) -> list[tuple[ast.Expr | None, int]]:
        """(expression or None for the default, parameter index) for every parameter."""
        params = info.params
        if len(node.args) > len(params):
            raise CompileError(node.line, node.col, f"too many arguments to {node.func}", node.func,
                               source_line(self.pc.source, node.line),
                               kind="compile_error_wrong_number_of_arguments")
        given: list[ast.Expr | None] = [*node.args, *([None] * (len(params) - len(node.args)))]
        names = [p.name for p in params]
        for k in node.kwargs:
            if k.name not in names:
                raise CompileError(k.line, k.col, f"unknown argument {k.name}", k.name,
                                   source_line(self.pc.source, k.line),
                                   kind="compile_error_unknown_argument")
            given[names.index(k.name)] = k.value
        for g, p in zip(given, params, strict=True):
            if g is None and p.default is None:
                raise CompileError(node.line, node.col, f"missing argument {p.name} to {node.func}",
                                   node.func, source_line(self.pc.source, node.line),
                                   kind="compile_error_wrong_number_of_arguments")
        return [(g, i) for i, g in enumerate(given)]

    def _args_builtin(self, b: Builtin, node: ast.Call) -> list[ast.Expr | Value]:
        """Argument expressions in parameter order, Python default values for gaps."""
        if b.varargs:
            if node.kwargs:
                raise CompileError(node.line, node.col, f"{node.func} takes no keyword arguments",
                                   node.func, source_line(self.pc.source, node.line),
                                   kind="compile_error_unknown_argument")
            return list(node.args)
        params = b.params
        if len(node.args) > len(params):
            raise CompileError(node.line, node.col, f"too many arguments to {node.func}", node.func,
                               source_line(self.pc.source, node.line),
                               kind="compile_error_wrong_number_of_arguments")
        given: list[Any] = [*node.args, *([_MISSING] * (len(params) - len(node.args)))]
        for k in node.kwargs:
            if k.name not in params:
                raise CompileError(k.line, k.col, f"unknown argument {k.name}", k.name,
                                   source_line(self.pc.source, k.line),
                                   kind="compile_error_unknown_argument")
            given[params.index(k.name)] = k.value
        while given and given[-1] is _MISSING:
            given.pop()
        nreq = b.required
        out: list[Any] = []
        for i, g in enumerate(given):
            if g is _MISSING:
                if i < nreq:
                    raise CompileError(node.line, node.col, f"missing argument {params[i]} to {node.func}",
                                       node.func, source_line(self.pc.source, node.line),
                                       kind="compile_error_wrong_number_of_arguments")
                out.append(_Const(b.defaults[i - nreq]))
            else:
                out.append(g)
        if len(given) < nreq:
            raise CompileError(node.line, node.col, f"missing argument {params[len(given)]} to {node.func}",
                               node.func, source_line(self.pc.source, node.line),
                               kind="compile_error_wrong_number_of_arguments")
        return out

    def _argcode(self, e: Any) -> Code:
        if isinstance(e, _Const):
            v = e.value
            return lambda s: v
        code = compile_expr(e, self)
        return _copying(code) if _needs_copy(e) else code

    def _call(self, node: ast.Call, gen: bool | None) -> Code | None:  # noqa: C901 - to split (#11)
        """Plain closure for a call (gen=None/False), or None if the call must wait."""
        rt = self.rt
        info = self.pc.functions.get(node.func)
        if info is not None:
            if info.kind == "thread":
                raise self.pc.error(node, node.func)
            if info.blocking:
                return None
            argspec = self._args_user(info, node)
            codes = [self._argcode(e) if e is not None else _default_code(info, i) for e, i in argspec]
            hard = rt.hard_budget

            def user_call(s: list) -> Value:
                rt.ops += 1
                if rt.ops > hard:
                    raise runaway_error(node, rt.current.name)
                return info.sync([c(s) for c in codes])  # type: ignore[misc]

            return user_call
        b = self.pc.builtins.get(node.func)
        if b is None:
            msg = f"urhil: built-in '{node.func}' is not supported by this emulator"
            return _raiser(node, msg)
        if b.blocking:
            return None
        fn = b.fn
        codes = [self._argcode(e) for e in self._args_builtin(b, node)]
        n = len(codes)
        if n == 0:
            def call0(s: list) -> Value:
                try:
                    return fn()
                except Exception as e:
                    raise _wrap_builtin_error(node, e) from None
            return call0
        if n == 1:
            a0 = codes[0]

            def call1(s: list) -> Value:
                try:
                    return fn(a0(s))
                except Exception as e:
                    raise _wrap_builtin_error(node, e) from None
            return call1
        if n == 2:
            a0, a1 = codes

            def call2(s: list) -> Value:
                try:
                    return fn(a0(s), a1(s))
                except Exception as e:
                    raise _wrap_builtin_error(node, e) from None
            return call2

        def calln(s: list) -> Value:
            try:
                return fn(*[c(s) for c in codes])
            except Exception as e:
                raise _wrap_builtin_error(node, e) from None
        return calln

    # -- expressions that may wait ---------------------------------------------------------------
    def waits(self, e: ast.Node) -> bool:
        """``e`` contains a call that may wait (memoised per node)."""
        return self.pc.node_waits(e, False)

    def gexpr(self, e: ast.Expr) -> Callable[[list], Gen]:  # noqa: C901 - to split (#11)
        """A generator function evaluating ``e`` (which contains a waiting call)."""
        if not self.waits(e):
            code = compile_expr(e, self)

            def plain(s: list) -> Gen:
                return code(s)
                yield  # pragma: no cover - makes this a generator

            return plain
        if isinstance(e, ast.Call):
            return self._gcall(e)
        if isinstance(e, ast.Binary):
            lg, rg, op = self.gexpr(e.left), self.gexpr(e.right), e.op
            from urhil.emulator.urscript.evaluate import binary_op

            def gbin(s: list) -> Gen:
                a = yield from lg(s)
                if op == "and" or op == "or":
                    ta = truth(a, e)
                    if ta is (op == "or"):
                        return ta
                    return truth((yield from rg(s)), e)
                b = yield from rg(s)
                return binary_op(op, a, b, e)

            return gbin
        if isinstance(e, ast.Unary):
            og, op = self.gexpr(e.operand), e.op
            from urhil.emulator.urscript.evaluate import unary_op

            def gun(s: list) -> Gen:
                return unary_op(op, (yield from og(s)), e)

            return gun
        if isinstance(e, ast.Index):
            tg = self.gexpr(e.target)
            ig = [self.gexpr(i) for i in e.indices]

            def gidx(s: list) -> Gen:
                c = yield from tg(s)
                idx = []
                for g in ig:
                    idx.append((yield from g(s)))
                return get_index(c, idx, e)

            return gidx
        if isinstance(e, ast.ListLit | ast.PoseLit):
            gs = [self.gexpr(i) for i in e.items]
            is_pose = isinstance(e, ast.PoseLit)

            def glist(s: list) -> Gen:
                vals = []
                for g in gs:
                    vals.append((yield from g(s)))
                if is_pose:
                    for v in vals:
                        if type(v) is not int and type(v) is not float:
                            raise ScriptRuntimeError(e.line, e.col, "Type error: a pose element must be a "
                                                     f"number, got {type_name(v)}")
                    return Pose(vals)
                return vals

            return glist
        raise AssertionError(f"unexpected waiting expression {type(e).__name__}")  # pragma: no cover

    def _gcall(self, node: ast.Call) -> Callable[[list], Gen]:
        info = self.pc.functions.get(node.func)
        rt = self.rt
        hard = rt.hard_budget
        if info is not None:
            argspec = self._args_user(info, node)
            gens = [self._gargcode(e) if e is not None else _as_gen(_default_code(info, i))
                    for e, i in argspec]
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
                args = []
                for g in gens:
                    args.append((yield from g(s)))
                return info.sync(args)  # type: ignore[misc]
            return guser_sync
        b = self.pc.builtins[node.func]
        fn = b.fn
        gens = [self._gargcode(e) for e in self._args_builtin(b, node)]
        blocking = b.blocking

        def gbuiltin(s: list) -> Gen:
            args = []
            for g in gens:
                args.append((yield from g(s)))
            try:
                if blocking:
                    return (yield from fn(*args))
                return fn(*args)
            except Exception as e:
                raise _wrap_builtin_error(node, e) from None

        return gbuiltin

    def _gargcode(self, e: Any) -> Callable[[list], Gen]:
        if isinstance(e, _Const) or not self.waits(e):
            return _as_gen(self._argcode(e))
        g = self.gexpr(e)
        if not _needs_copy(e):
            return g

        def gcopy(s: list) -> Gen:
            v = yield from g(s)
            return copy_value(v)
        return gcopy

    # -- statements --------------------------------------------------------------------------------
    def stmt_waits(self, st: ast.Stmt) -> bool:
        """``st`` may wait: a waiting call, or a loop, critical section or join in it."""
        return self.pc.node_waits(st, True)

    def block(self, stmts: list[ast.Stmt]) -> Stmt:
        codes = [self.stmt(s) for s in stmts if not isinstance(s, ast.FuncDef | ast.Label | ast.Declare)]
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

    def gen_block(self, stmts: list[ast.Stmt]) -> GenStmt:
        items = tuple((w, self.gstmt(s) if w else self.stmt(s))
                      for s in stmts if not isinstance(s, ast.FuncDef | ast.Label | ast.Declare)
                      for w in (self.stmt_waits(s),))

        def gblk(s: list) -> Gen:
            for waits, c in items:
                r = (yield from c(s)) if waits else c(s)
                if r is not None:
                    return r
            return None
        return gblk

    def _store(self, target: ast.Target, qualifier: str | None) -> Callable[[list, Value], None]:
        if isinstance(target, ast.Name):
            nm = target.id
            i = self.f.locals.get(nm) if qualifier != "global" else None
            if i is not None:
                def set_local(s: list, v: Value) -> None:
                    s[i] = v
                return set_local
            g = self.pc.global_names.get(nm)
            if g is None:  # pragma: no cover - resolve() gives every assigned name a slot
                raise self.pc.error(target, nm)
            G = self.pc.G

            def set_global(s: list, v: Value) -> None:
                G[g] = v
            return set_global
        container = compile_expr(target.target, self)
        idx = [compile_expr(e, self) for e in target.indices]
        node = target
        if len(idx) == 1:
            i0 = idx[0]

            def set_item(s: list, v: Value) -> None:
                set_index(container(s), [i0(s)], v, node)
            return set_item

        def set_item2(s: list, v: Value) -> None:
            set_index(container(s), [f(s) for f in idx], v, node)
        return set_item2

    def stmt(self, st: ast.Stmt) -> Stmt:  # noqa: C901 - to split (#11)
        """A statement that never waits, as a plain closure."""
        t = type(st)
        if t is ast.Assign:
            assert isinstance(st, ast.Assign)
            store = self._store(st.target, st.qualifier)
            val = compile_expr(st.value, self)
            if _needs_copy(st.value):
                val = _copying(val)

            def assign(s: list) -> None:
                store(s, val(s))
            return assign
        if t is ast.ExprStmt:
            assert isinstance(st, ast.ExprStmt)
            e = compile_expr(st.expr, self)

            def expr(s: list) -> None:
                e(s)
            return expr
        if t is ast.If:
            assert isinstance(st, ast.If)
            branches = tuple((compile_expr(b.cond, self), self.block(b.body), b) for b in st.branches)
            orelse = self.block(st.orelse) if st.orelse else None

            def if_(s: list) -> Any:
                for cond, body, b in branches:
                    c = cond(s)
                    if c is True or (c is not False and truth(c, b)):
                        return body(s)
                return orelse(s) if orelse is not None else None
            return if_
        if t is ast.Return:
            assert isinstance(st, ast.Return)
            if st.value is None:
                return lambda s: RETURN
            val = compile_expr(st.value, self)
            if _needs_copy(st.value):
                val = _copying(val)

            def ret(s: list) -> Any:
                s[0] = val(s)
                return RETURN
            return ret
        if t is ast.Break:
            return lambda s: BREAK
        if t is ast.Continue:
            return lambda s: CONTINUE
        if t is ast.Halt:
            def halt(s: list) -> None:
                raise Halt()
            return halt
        if t is ast.Kill:
            assert isinstance(st, ast.Kill)
            h = compile_expr(st.handle, self)
            rt = self.rt

            def kill(s: list) -> None:
                rt.kill(h(s), st)
            return kill
        if t is ast.ExitCritical:
            rt = self.rt

            def exit_critical(s: list) -> None:
                rt.exit_critical()
            return exit_critical
        if t is ast.Label or t is ast.Declare or t is ast.FuncDef:
            return lambda s: None
        raise AssertionError(f"statement {t.__name__} must be compiled as waiting")  # pragma: no cover

    def gstmt(self, st: ast.Stmt) -> GenStmt:  # noqa: C901 - to split (#11)
        """A statement that may wait, as a generator function."""
        t = type(st)
        rt = self.rt
        if t is ast.Assign:
            assert isinstance(st, ast.Assign)
            store = self._store(st.target, st.qualifier)
            g = self._gargcode(st.value)

            def gassign(s: list) -> Gen:
                store(s, (yield from g(s)))
            return gassign
        if t is ast.ExprStmt:
            assert isinstance(st, ast.ExprStmt)
            g = self.gexpr(st.expr)

            def gexpr_(s: list) -> Gen:
                yield from g(s)
            return gexpr_
        if t is ast.Return:
            assert isinstance(st, ast.Return)
            assert st.value is not None
            g = self._gargcode(st.value)

            def gret(s: list) -> Gen:
                s[0] = yield from g(s)
                return RETURN
            return gret
        if t is ast.If:
            assert isinstance(st, ast.If)
            branches = tuple((self.gexpr(b.cond), self.gen_block(b.body), b) for b in st.branches)
            orelse = self.gen_block(st.orelse) if st.orelse else None

            def gif(s: list) -> Gen:
                for cond, body, b in branches:
                    c = yield from cond(s)
                    if c is True or (c is not False and truth(c, b)):
                        return (yield from body(s))
                if orelse is not None:
                    return (yield from orelse(s))
                return None
            return gif
        if t is ast.While:
            assert isinstance(st, ast.While)
            return self._while(st)
        if t is ast.EnterCritical:
            def genter(s: list) -> Gen:
                while not rt.enter_critical():
                    yield None
            return genter
        if t is ast.Join:
            assert isinstance(st, ast.Join)
            h = compile_expr(st.handle, self)

            def gjoin(s: list) -> Gen:
                handle = h(s)
                while not rt.finished(handle):
                    yield None
            return gjoin
        if t is ast.Kill:
            assert isinstance(st, ast.Kill)
            hg = self.gexpr(st.handle)

            def gkill(s: list) -> Gen:
                rt.kill((yield from hg(s)), st)
            return gkill
        raise AssertionError(f"unexpected waiting statement {t.__name__}")  # pragma: no cover

    def _while(self, st: ast.While) -> GenStmt:
        rt = self.rt
        cond_waits = self.waits(st.cond)
        cond = compile_expr(st.cond, self) if not cond_waits else None
        gcond = self.gexpr(st.cond) if cond_waits else None
        body_waits = any(self.stmt_waits(s) for s in st.body)
        body = self.gen_block(st.body) if body_waits else self.block(st.body)
        budget, hard = rt.budget, rt.hard_budget

        def gwhile(s: list) -> Gen:
            while True:
                c = cond(s) if cond is not None else (yield from gcond(s))  # type: ignore[misc]
                if not (c is True or (c is not False and truth(c, st))):
                    return None
                r = (yield from body(s)) if body_waits else body(s)
                if r is not None and r is not CONTINUE:
                    return None if r is BREAK else r
                rt.ops += 1
                if rt.ops > budget:
                    if rt.crit_owner is not rt.current:
                        rt.current.where = st
                        yield SUSPEND
                    elif rt.ops > hard:
                        raise runaway_error(st, rt.current.name)
        return gwhile


class _Const:
    __slots__ = ("value",)

    def __init__(self, value: Value) -> None:
        self.value = value


_MISSING = object()


def _default_code(info: FunctionInfo, i: int) -> Code:
    # Defaults are compiled after the signature is known; look them up at call time.
    def d(s: list) -> Value:
        code = info.defaults[i]
        assert code is not None
        return copy_value(code(s))
    return d


def _as_gen(code: Code) -> Callable[[list], Gen]:
    def g(s: list) -> Gen:
        return code(s)
        yield  # pragma: no cover
    return g


def _raiser(node: ast.Call, message: str) -> Code:
    def r(s: list) -> Value:
        raise ScriptRuntimeError(node.line, node.col, message)
    return r


def compile_program(script: ast.Script, rt: Runtime, builtins: dict[str, Builtin],
                    unsupported: frozenset[str] = frozenset(), name: str = "program") -> CompiledProgram:
    """Resolve and compile a parsed script. Raises CompileError (name not found, bad arguments)."""
    return _Compiler(script, rt, builtins, unsupported, name).compile()
