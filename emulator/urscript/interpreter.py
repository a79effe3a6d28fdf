"""The URScript interpreter: compiled programs run as cooperative threads, one frame per control cycle.

Theory of operation
-------------------
An :class:`Interpreter` is the program slot's engine (``start`` / ``step`` / ``stop``). ``start``
parses and compiles the program; a syntax or name error is reported as the controller does (a
runtime-exception message with line and column) and nothing runs. ``step`` is one frame: the
:class:`Scheduler` resumes every live thread once, in creation order (main first, threads started
during the frame run in it), each until it consumes physical time (``yield None``: sync, sleep,
motion, a blocking socket read, waiting on ``join``/``enter_critical``) or uses up its instruction
budget (``yield SUSPEND``). A thread that exhausts its budget for ``runaway_frames`` consecutive
frames stops the program with a runtime error. Nothing advances while ``step`` is not called, so
a paused program's timeouts, sleeps and motions are frozen.

``enter_critical`` takes one lock that only excludes other threads' critical sections (and the
budget suspension); blocking inside a critical section is allowed, as both client scripts need.
A killed or finished thread releases it.

All arm-specific behaviour (built-ins, messages, clean-up of motion, sockets and watchdogs) comes
from a :class:`Host`. ``sec`` programs run through :meth:`Interpreter.run_secondary`: at once, to
completion, with globals of their own; one that would consume physical time is refused with the
controller's "Runtime is too much behind".
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Protocol

from urhil.emulator.arm.messages import RobotMessage, RuntimeExceptionMessage
from urhil.emulator.arm.program import Program
from urhil.emulator.urscript import ast
from urhil.emulator.urscript.builtins import KNOWN_UNSUPPORTED
from urhil.emulator.urscript.compiled import (
    SUSPEND,
    Builtin,
    CompiledProgram,
    FunctionInfo,
    Halt,
    ThreadKilled,
    runaway_error,
)
from urhil.emulator.urscript.compiler import compile_program
from urhil.emulator.urscript.errors import CompileError, ScriptRuntimeError
from urhil.emulator.urscript.parser import parse
from urhil.emulator.urscript.values import Value

log = logging.getLogger(__name__)

TOO_MUCH_BEHIND = "Runtime is too much behind"  # [D: manual, "Secondary Program Limitations"]


class Host(Protocol):
    step_time: float

    def builtins(self) -> dict[str, Builtin]: ...
    def emit(self, message: RobotMessage) -> None: ...
    def begin(self, program: CompiledProgram) -> None: ...
    def frame(self) -> None: ...
    def end(self) -> None: ...
    def thread_ended(self, thread: ScriptThread) -> None: ...


class ScriptThread:
    __slots__ = ("handle", "name", "gen", "done", "depth", "where", "starved")

    def __init__(self, handle: int, name: str, gen: Any, where: ast.Node) -> None:
        self.handle = handle
        self.name = name
        self.gen = gen
        self.done = False
        self.depth = 0  # URScript call depth
        self.where: ast.Node = where  # the loop that last ran out of budget
        self.starved = 0  # consecutive frames that ended on the budget

    def __repr__(self) -> str:
        return f"<thread {self.name}#{self.handle}{' done' if self.done else ''}>"


class Scheduler:
    """The threads of one running program (implements compiler.Runtime)."""

    def __init__(self, report: Callable[[ScriptRuntimeError], None],
                 thread_ended: Callable[[ScriptThread], None], budget: int, hard_budget: int,
                 runaway_frames: int) -> None:
        self.report = report
        self.thread_ended = thread_ended
        self.budget = budget
        self.hard_budget = hard_budget
        self.runaway_frames = runaway_frames
        self.ops = 0
        self.current: ScriptThread | None = None
        self.crit_owner: ScriptThread | None = None
        self.crit_depth = 0
        self.threads: list[ScriptThread] = []
        self.by_handle: dict[int, ScriptThread] = {}
        self.next_handle = 1
        self.main: ScriptThread | None = None
        self.ended = False
        self.program: CompiledProgram | None = None

    def start(self, program: CompiledProgram) -> None:
        self.program = program
        info = program.main
        assert info.gen is not None
        where = info.node or ast.Name(1, 1, info.name)
        self.main = ScriptThread(0, info.name, None, where)
        self.threads.append(self.main)
        self.current = self.main
        self.main.gen = info.gen([])

    # -- Runtime protocol (called from compiled code) --------------------------------------------
    def spawn(self, info: FunctionInfo, node: ast.Run) -> int:
        h = self.next_handle
        self.next_handle += 1
        t = ScriptThread(h, info.name, None, node)
        assert info.gen is not None
        prev = self.current
        self.current = t
        try:
            t.gen = info.gen([])  # creating the generator runs nothing yet
        finally:
            self.current = prev
        self.threads.append(t)
        self.by_handle[h] = t
        return h

    def finished(self, handle: Value) -> bool:
        t = self.by_handle.get(handle) if type(handle) is int else None
        return t is None or t.done

    def kill(self, handle: Value, node: ast.Node) -> None:
        t = self.by_handle.get(handle) if type(handle) is int else None
        if t is None or t.done:
            return  # kill of 0 or of a finished thread is a no-op [V]
        if t is self.current:
            raise ThreadKilled()
        self._close(t)

    def enter_critical(self) -> bool:
        t = self.current
        if self.crit_owner is None or self.crit_owner is t:
            self.crit_owner = t
            self.crit_depth += 1
            return True
        return False

    def exit_critical(self) -> None:
        if self.crit_owner is self.current:
            self.crit_depth -= 1
            if self.crit_depth <= 0:
                self.crit_owner, self.crit_depth = None, 0

    # -- frames -----------------------------------------------------------------------------
    def frame(self) -> bool:
        """Run one frame; True once the program has ended."""
        if self.ended:
            return True
        threads = self.threads
        i = 0
        any_done = False
        while i < len(threads):
            t = threads[i]
            i += 1
            if t.done:
                any_done = True
                continue
            self.current = t
            self.ops = 0
            try:
                r = t.gen.send(None)
            except BaseException as e:  # the thread's end: _stopped tells which (or re-raises)
                if self._stopped(t, e) or t is self.main:
                    return self._end()
                any_done = True
                continue
            if r is SUSPEND:
                t.starved += 1
                if t.starved >= self.runaway_frames:
                    self.report(runaway_error(t.where, t.name))
                    return self._end()
            else:
                t.starved = 0
        self.current = None
        if any_done:
            self.threads = [t for t in self.threads if not t.done]
        return False

    def _stopped(self, t: ScriptThread, e: BaseException) -> bool:
        """Thread ``t`` raised ``e``: False if it finished (returned or killed itself), True if
        the program ends (halt, a runtime error); anything else is not the program's and goes on."""
        if isinstance(e, StopIteration | ThreadKilled):
            self._finished(t)
            return False
        if isinstance(e, Halt):
            return True
        if isinstance(e, Exception):
            self.report(_runtime_error(t, e))
            return True
        raise e

    def _finished(self, t: ScriptThread) -> None:
        t.done = True
        self.by_handle.pop(t.handle, None)
        if self.crit_owner is t:
            self.crit_owner, self.crit_depth = None, 0
        self.thread_ended(t)

    def _close(self, t: ScriptThread) -> None:
        prev = self.current
        self.current = t
        try:
            t.gen.close()  # runs the thread's finally blocks (motion owner, depth)
        except Exception:
            log.exception("urscript: error while killing thread %s", t.name)
        finally:
            self.current = prev
        self._finished(t)

    def _end(self) -> bool:
        self.close()
        return True

    def close(self) -> None:
        """Kill every thread (program end or stop)."""
        if self.ended:
            return
        self.ended = True
        for t in list(self.threads):
            if not t.done and t is not self.current:
                self._close(t)
            elif not t.done:
                self._finished(t)
        self.threads = []
        self.current = None
        self.crit_owner, self.crit_depth = None, 0


def _runtime_error(t: ScriptThread, e: Exception) -> ScriptRuntimeError:
    """The runtime error a failure in thread ``t`` reports (called in the except block)."""
    if isinstance(e, ScriptRuntimeError):
        return e
    if isinstance(e, RecursionError):
        return ScriptRuntimeError(t.where.line, t.where.col, "Call depth exceeded")
    log.exception("urscript: internal error in thread %s", t.name)
    return ScriptRuntimeError(t.where.line, t.where.col, f"urhil internal error: {type(e).__name__}: {e}")


def exception_message(e: CompileError | ScriptRuntimeError) -> RuntimeExceptionMessage:
    return RuntimeExceptionMessage(e.line, e.column, e.primary_text())


class Interpreter:
    """The program slot's engine for one arm (see the module docstring)."""

    budget = 10_000  # loop passes and calls per thread per frame before it is suspended [U]
    hard_budget = 200_000  # inside a critical section or straight-line code: error at once [U]

    def __init__(self, host: Host) -> None:
        self.host = host
        self.sched: Scheduler | None = None
        self.program: CompiledProgram | None = None
        # Consecutive over-budget frames before the runaway error: 0.1 s of controller time,
        # at least 10 frames [U: doc 5.6 suggests 10 frames on CB3, 50 on e-Series].
        self.runaway_frames = max(10, round(0.1 / host.step_time))
        self._builtins: dict[str, Builtin] | None = None
        self._prepared: tuple[str, CompiledProgram | None, Scheduler] | None = None

    @property
    def builtins(self) -> dict[str, Builtin]:
        if self._builtins is None:
            self._builtins = self.host.builtins()
        return self._builtins

    @property
    def running(self) -> bool:
        return self.sched is not None

    # -- compile ----------------------------------------------------------------------------
    def _new_scheduler(self) -> Scheduler:
        return Scheduler(self._report, self.host.thread_ended, self.budget, self.hard_budget,
                         self.runaway_frames)

    def compile(self, text: str, name: str, sched: Scheduler | None = None
                ) -> tuple[CompiledProgram | None, list[RobotMessage]]:
        """Parse and resolve ``text``; (program, []) or (None, [the controller's error message])."""
        sched = sched or self._new_scheduler()
        try:
            script = parse(text)
            return compile_program(script, sched, self.builtins, KNOWN_UNSUPPORTED, name), []
        except CompileError as e:
            return None, [exception_message(e)]
        except RecursionError:
            return None, [RuntimeExceptionMessage(1, 1, "syntax_error_on_line:1::")]
        except Exception as e:
            log.exception("urscript: internal compile error")
            return None, [RuntimeExceptionMessage(1, 1, f"urhil internal error: {type(e).__name__}: {e}")]

    def check(self, program: Program) -> list[RobotMessage]:
        """Pre-start hook: the controller's messages if ``program`` must not start (syntax or
        name error), else []. The compiled program is kept for the ``start`` that follows."""
        sched = self._new_scheduler()
        compiled, errors = self.compile(program.text, program.name, sched)
        self._prepared = (program.text, compiled, sched) if compiled is not None else None
        return errors

    # -- Engine protocol ----------------------------------------------------------------------
    def start(self, program: Program) -> list[RobotMessage]:
        self.stop()
        prepared, self._prepared = self._prepared, None
        if prepared is not None and prepared[0] == program.text:
            _, compiled, sched = prepared
        else:
            sched = self._new_scheduler()
            compiled, errors = self.compile(program.text, program.name, sched)
            if compiled is None:
                return errors
        assert compiled is not None
        self.program = compiled
        self.sched = sched
        self.host.begin(compiled)
        sched.start(compiled)
        return []

    def step(self) -> bool:
        s = self.sched
        if s is None:
            return True
        self.host.frame()
        if s.ended:  # ended by a host event (watchdog "stop")
            self._end()
            return True
        if s.frame():
            self._end()
            return True
        return False

    def stop(self) -> None:
        s = self.sched
        if s is not None:
            s.close()
            self._end()

    def end_program(self) -> None:
        """Stop the program from a host event (watchdog, fault): step() then reports finished."""
        if self.sched is not None:
            self.sched.close()

    def _end(self) -> None:
        self.sched = None
        self.program = None
        self.host.end()

    def _report(self, e: ScriptRuntimeError) -> None:
        log.info("urscript runtime error %d:%d: %s", e.line, e.column, e.message)
        self.host.emit(exception_message(e))

    # -- secondary programs --------------------------------------------------------------------
    def run_secondary(self, program_text: str, name: str = "secondary") -> list[RobotMessage]:
        """Run a ``sec`` program (or bare statements) now, to completion, beside the primary one.
        Returns the messages to report (errors); its text messages go out through the host."""
        sched = self._new_scheduler()
        compiled, errors = self.compile(program_text, name, sched)
        if compiled is None:
            return errors
        offending: list[ast.Node] = [*compiled.physical_calls, *compiled.thread_runs]
        if offending:
            n = min(offending, key=lambda c: (c.line, c.col))
            return [RuntimeExceptionMessage(n.line, n.col, TOO_MUCH_BEHIND)]
        out: list[RobotMessage] = []

        def report(e: ScriptRuntimeError) -> None:
            out.append(exception_message(e))

        sched.report = report
        sched.thread_ended = lambda t: None
        sched.start(compiled)
        main = sched.main
        assert main is not None
        try:
            while True:
                sched.current, sched.ops = main, 0
                r = main.gen.send(None)
                # Waiting or running out of budget: this cannot finish within one cycle.
                out.append(RuntimeExceptionMessage(main.where.line, main.where.col, TOO_MUCH_BEHIND)
                           if r is SUSPEND else RuntimeExceptionMessage(1, 1, TOO_MUCH_BEHIND))
                break
        except (StopIteration, Halt, ThreadKilled):
            pass
        except ScriptRuntimeError as e:
            report(e)
        except RecursionError:
            out.append(RuntimeExceptionMessage(1, 1, "Call depth exceeded"))
        except Exception as e:
            log.exception("urscript: internal error in secondary program")
            out.append(RuntimeExceptionMessage(1, 1, f"urhil internal error: {type(e).__name__}: {e}"))
        finally:
            sched.close()
        return out
