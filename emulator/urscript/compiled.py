"""What compiled URScript is made of: the words the compiler, its two code shapes and the
scheduler share.

Control signals (``BREAK``, ``CONTINUE``, ``RETURN``, ``SUSPEND``), the never-assigned slot
``UNDEF``, the exceptions that end threads (``Halt``, ``ThreadKilled``) and built-ins
(``BuiltinError``), the declaration of a built-in (``@builtin`` -> :class:`Builtin`), what
compiled code needs of the scheduler (:class:`Runtime`), a compiled function
(:class:`FunctionInfo`) and program (:class:`CompiledProgram`), and the few helpers both code
shapes apply at the same places (by-value copies, call-site errors).
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Generator
from dataclasses import dataclass, field
from typing import Any, Protocol

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.errors import ScriptRuntimeError
from urhil.emulator.urscript.evaluate import Code
from urhil.emulator.urscript.values import Matrix, Pose, Value, copy_value


class _Undef:
    __slots__ = ()

    def __repr__(self) -> str:
        return "UNDEF"


UNDEF = _Undef()  # a slot that was never assigned
SUSPEND = "suspend"  # yielded when the per-frame instruction budget is used up
BREAK, CONTINUE, RETURN = "break", "continue", "return"
CONSTANTS: dict[str, Value] = {"pi": math.pi}  # built-in variables [D: the manual's ``pi``]
MAX_CALL_DEPTH = 100  # URScript call depth [U]; well below Python's recursion limit

Gen = Generator[Any, None, Any]
Stmt = Callable[[list], Any]  # a statement closure: None or a control signal
GenStmt = Callable[[list], Gen]  # the same as a generator function
GenCode = Callable[[list], Gen]  # an expression as a generator function: returns its value


class Halt(BaseException):
    """``halt``: ends the whole program (a BaseException so built-in error wrapping passes it)."""


class ThreadKilled(BaseException):
    """A thread killed itself (``kill`` of its own handle)."""


class BuiltinError(Exception):
    """Raised by a built-in for bad arguments; the call site adds line and column."""


# -- built-ins -----------------------------------------------------------------------------------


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


# -- the program -----------------------------------------------------------------------------------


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


# -- helpers of both code shapes -----------------------------------------------------------------


def runaway_error(node: ast.Node, thread: str) -> ScriptRuntimeError:
    # The manual only says "an exception like 'Lost communication with Controller'" [U text].
    return ScriptRuntimeError(node.line, node.col, f"Thread '{thread}' used too much time "
                                                   "without consuming physical time")


def call_depth_error(where: ast.Node, name: str) -> ScriptRuntimeError:
    return ScriptRuntimeError(where.line, where.col, f"Call depth exceeded in '{name}'")


def wrap_builtin_error(node: ast.Call, e: Exception) -> ScriptRuntimeError:
    """The runtime error, at the call, for an exception raised inside a built-in."""
    if isinstance(e, ScriptRuntimeError):
        return e
    if isinstance(e, BuiltinError):
        return ScriptRuntimeError(node.line, node.col, f"{node.func}: {e}")
    if isinstance(e, RecursionError):
        return ScriptRuntimeError(node.line, node.col, "Call depth exceeded")
    # Any other failure inside a built-in is the program's fault (bad argument types/values).
    return ScriptRuntimeError(node.line, node.col, f"{node.func}: invalid arguments ({type(e).__name__}: {e})")


def needs_copy(e: ast.Expr) -> bool:
    """``e``'s value may alias stored data (a name, an index, a list literal's items)."""
    return isinstance(e, ast.Name | ast.Index | ast.ListLit)


def copying(code: Code) -> Code:
    """``code`` with a by-value copy of a list, pose or matrix result."""
    def c(s: Any) -> Value:
        v = code(s)
        t = type(v)
        return copy_value(v) if t is list or t is Pose or t is Matrix else v

    return c
