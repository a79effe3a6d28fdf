"""URScript front end (lexer, parser, AST) and expression semantics for the controller emulator.

``parse(text) -> ast.Script`` raises :class:`CompileError` (never anything else for bad input); its
``primary_text()`` is the runtime-exception text the controller sends. Expressions run through
:func:`compile_expr` / :func:`evaluate` against a :class:`Scope`; run-time failures are
:class:`ScriptRuntimeError` with the node's line and column.

Execution: ``analysis`` (the first pass: names to slots, which code may wait), ``compiler`` (one
compiler over two code shapes: ``closures`` for code that never waits, ``generators`` for code
that may), ``compiled`` (what compiled code is made of: signals, built-in declarations, the
compiled program), ``interpreter`` (the program slot's engine: threads per control cycle),
``builtins`` (pure built-ins), ``sockets`` (client sockets); the arm-bound built-ins are in
``emulator.arm.script``.
"""

from urhil.emulator.urscript import ast
from urhil.emulator.urscript.errors import CompileError, ScriptRuntimeError
from urhil.emulator.urscript.evaluate import DictScope, Scope, compile_expr, evaluate
from urhil.emulator.urscript.lexer import tokenize
from urhil.emulator.urscript.parser import parse, parse_expression
from urhil.emulator.urscript.values import Matrix, Pose, copy_value, to_str

__all__ = [
    "CompileError",
    "DictScope",
    "Matrix",
    "Pose",
    "Scope",
    "ScriptRuntimeError",
    "ast",
    "compile_expr",
    "copy_value",
    "evaluate",
    "parse",
    "parse_expression",
    "to_str",
    "tokenize",
]
