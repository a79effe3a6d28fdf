"""The compiler's first pass over a parsed program: names to slots, and which code may wait.

Scoping [D with U details]: names assigned in the program body (outside functions) and names
declared ``global`` anywhere are globals; inside a function a parameter, a ``local`` name, or an
assigned name that is not a global is a local; any other name read must be a global. Slot 0 of
a function's locals holds its return value, so parameters and locals count from 1.

A function *blocks* when it contains a ``while`` loop, ``enter_critical``, ``join``, a call of a
blocking built-in, or a call of a blocking function (a fixed point over the call graph). A node
*waits* when it contains such a call (and, for statements, such a loop, critical section or
join); the compiler gives waiting code the generator shape.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.compiled import UNDEF, Builtin, FunctionInfo
from urhil.emulator.urscript.errors import CompileError
from urhil.emulator.urscript.values import Value

_FIELDS: dict[type, tuple[str, ...]] = {}
_WAITING_STATEMENTS = (ast.While, ast.EnterCritical, ast.Join)


def children(n: ast.Node) -> Iterator[ast.Node]:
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


def walk_local(nodes: list[ast.Stmt] | list[ast.Node]) -> Iterator[ast.Node]:
    """Pre-order walk that does not enter nested function definitions."""
    stack: list[ast.Node] = list(reversed(nodes))
    while stack:
        n = stack.pop()
        yield n
        if isinstance(n, ast.FuncDef):
            continue
        stack.extend(reversed(list(children(n))))


def all_defs(nodes: list[ast.Stmt]) -> Iterator[ast.FuncDef]:
    """Every function definition, nested ones included, in source order."""
    stack: list[ast.Node] = list(reversed(nodes))
    while stack:
        n = stack.pop()
        if isinstance(n, ast.FuncDef):
            yield n
        stack.extend(reversed(list(children(n))))


def target_name(t: ast.Node) -> ast.Name:
    """The variable an assignment target stores into (``a`` of ``a[i, j]``)."""
    while isinstance(t, ast.Index):
        t = t.target
    assert isinstance(t, ast.Name)
    return t


class Waits:
    """Whether a node may wait (memoised per node; valid once ``resolve`` has run)."""

    def __init__(self, functions: dict[str, FunctionInfo], builtins: dict[str, Builtin]) -> None:
        self.functions = functions
        self.builtins = builtins
        self._memo: dict[tuple[int, bool], bool] = {}

    def __call__(self, n: ast.Node, statements: bool) -> bool:
        key = (id(n), statements)
        hit = self._memo.get(key)
        if hit is None:
            hit = self._memo[key] = self._waits(n, statements)
        return hit

    def _waits(self, n: ast.Node, statements: bool) -> bool:
        if isinstance(n, ast.Call):
            info = self.functions.get(n.func)
            if info is not None:
                if info.blocking and info.kind == "def":
                    return True
            else:
                b = self.builtins.get(n.func)
                if b is not None and b.blocking:
                    return True
        elif statements and isinstance(n, _WAITING_STATEMENTS):
            return True
        return not isinstance(n, ast.FuncDef) and any(self(c, statements) for c in children(n))


@dataclass
class Resolved:
    global_names: dict[str, int]  # name -> slot in ``globals``
    globals: list[Value]
    physical_calls: list[ast.Call]  # calls of time-consuming built-ins, in source order
    thread_runs: list[ast.Run]


ErrorAt = Callable[[ast.Node, str], CompileError]


def resolve(main: FunctionInfo, functions: dict[str, FunctionInfo], builtins: dict[str, Builtin],
            unsupported: frozenset[str], error: ErrorAt) -> Resolved:
    """Give every name a slot, note calls and waits; a name found nowhere raises ``error``."""
    funcs = [main, *functions.values()]
    nodes = {id(f): list(walk_local(f.body)) for f in funcs}
    global_names: dict[str, int] = {}
    for g in _globals(main, funcs, nodes):
        global_names.setdefault(g, len(global_names))
    for f in funcs:
        _local_slots(f, nodes[id(f)], global_names)
    out = Resolved(global_names, [UNDEF] * len(global_names), [], [])
    for f in funcs:
        _calls(f, nodes[id(f)], functions, builtins, unsupported, error, out)
    _propagate_blocking(funcs, functions)
    out.physical_calls.sort(key=lambda c: (c.line, c.col))
    return out


def _qualified(n: ast.Node, qualifier: str) -> str | None:
    """The name a ``global``/``local`` declaration or qualified assignment introduces."""
    if isinstance(n, ast.Declare) and n.qualifier == qualifier:
        return n.name
    if isinstance(n, ast.Assign) and n.qualifier == qualifier:
        return target_name(n.target).id
    return None


def _globals(main: FunctionInfo, funcs: list[FunctionInfo], nodes: dict[int, list[ast.Node]]) -> list[str]:
    """Names assigned in the program body, then names declared global anywhere."""
    out = [n.target.id for n in nodes[id(main)]
           if isinstance(n, ast.Assign) and n.qualifier != "local" and isinstance(n.target, ast.Name)]
    for f in funcs:
        out += [g for n in nodes[id(f)] if (g := _qualified(n, "global")) is not None]
    return out


def _local_slots(f: FunctionInfo, nodes: list[ast.Node], global_names: dict[str, int]) -> None:
    slots = f.locals
    for p in f.params:
        slots[p.name] = len(slots) + 1
    declared = {q for n in nodes if (q := _qualified(n, "local")) is not None}
    for n in nodes:
        if isinstance(n, ast.Assign) and isinstance(n.target, ast.Name):
            nm = n.target.id
            if n.qualifier == "global" or nm in slots:
                continue
            if nm in declared or n.qualifier == "local" or nm not in global_names:
                slots[nm] = len(slots) + 1
        elif isinstance(n, ast.Declare) and n.qualifier == "local" and n.name not in slots:
            slots[n.name] = len(slots) + 1


def _calls(f: FunctionInfo, nodes: list[ast.Node], functions: dict[str, FunctionInfo],
           builtins: dict[str, Builtin], unsupported: frozenset[str], error: ErrorAt,
           out: Resolved) -> None:
    """``f``'s calls (for the blocking analysis), its direct waits, built-in and thread names."""
    for n in nodes:
        if isinstance(n, _WAITING_STATEMENTS):
            f.blocking = True
        elif isinstance(n, ast.Call):
            if n.func in functions:
                f.calls.add(n.func)
            elif n.func in builtins:
                b = builtins[n.func]
                f.blocking = f.blocking or b.blocking
                if b.physical:
                    out.physical_calls.append(n)
            elif n.func not in unsupported:
                raise error(n, n.func)
        elif isinstance(n, ast.Run):
            t = functions.get(n.thread)
            if t is None or t.kind != "thread":
                raise error(n, n.thread)
            out.thread_runs.append(n)


def _propagate_blocking(funcs: list[FunctionInfo], functions: dict[str, FunctionInfo]) -> None:
    changed = True
    while changed:
        changed = False
        for f in funcs:
            if not f.blocking and any(functions[c].blocking for c in f.calls):
                f.blocking = changed = True
