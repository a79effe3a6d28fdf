"""The interpreter core on a minimal host (no arm): scoping, threads, scheduling, errors, sec programs."""

from __future__ import annotations

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from urhil.emulator.arm.messages import RuntimeExceptionMessage, TextMessage
from urhil.emulator.arm.program import Program
from urhil.emulator.urscript.builtins import pure_builtins
from urhil.emulator.urscript.compiled import builtin, collect_builtins
from urhil.emulator.urscript.interpreter import TOO_MUCH_BEHIND, Interpreter
from urhil.emulator.urscript.values import to_str


class FakeHost:
    step_time = 0.002

    def __init__(self) -> None:
        self.messages: list = []
        self.frames = 0
        self.ended = 0
        self.thread_ends: list[str] = []

    @builtin()
    def textmsg(self, s1, s2=""):
        self.messages.append(TextMessage(to_str(s1) + to_str(s2)))

    @builtin()
    def frame_no(self):
        return self.frames

    def builtins(self):
        return {**pure_builtins(self.step_time), **collect_builtins(self)}

    def emit(self, m) -> None:
        self.messages.append(m)

    def begin(self, program) -> None:
        pass

    def frame(self) -> None:
        self.frames += 1

    def end(self) -> None:
        self.ended += 1

    def thread_ended(self, t) -> None:
        self.thread_ends.append(t.name)

    @property
    def texts(self) -> list[str]:
        return [m.text for m in self.messages if isinstance(m, TextMessage)]

    @property
    def errors(self) -> list[RuntimeExceptionMessage]:
        return [m for m in self.messages if isinstance(m, RuntimeExceptionMessage)]


def run(text: str, frames: int = 1000) -> tuple[Interpreter, FakeHost, int]:
    """Start ``text`` and step until it finishes; returns the frames it took."""
    host = FakeHost()
    it = Interpreter(host)
    host.messages.extend(it.start(Program("t", text)))
    for n in range(1, frames + 1):
        if it.step():
            return it, host, n
    return it, host, -1


def test_globals_locals_and_by_value() -> None:
    _, h, _ = run("""def prog():
  g = [1, 2, 3]
  def f(l):
    l[0] = 99
    return l
  end
  def set_g():
    g = [7]
  end
  def local_shadow():
    local g = 5
    return g
  end
  r = f(g)
  textmsg(g, r)
  textmsg(local_shadow(), g)
  set_g()
  textmsg(g)
  p = p[1, 2, 3, 0, 0, 0]
  q = p
  q[0] = 5
  textmsg(p, q)
end""")
    assert h.texts == ["[1,2,3][99,2,3]", "5[1,2,3]", "[7]", "p[1,2,3,0,0,0]p[5,2,3,0,0,0]"]
    assert not h.errors


def test_threads_run_join_kill_and_timing() -> None:
    _, h, n = run("""def prog():
  global count = 0
  thread counter():
    while True:
      count = count + 1
      sync()
    end
  end
  thread short():
    sleep(0.01)
    textmsg("short done at ", frame_no())
  end
  c = run counter()
  s = run short()
  join s
  kill c
  kill c
  kill 0
  join 0
  textmsg("count ", count)
end""")
    # sleep(0.01) is 5 frames of 2 ms; main (scheduled first) sees the join done a frame later,
    # after which it kills the counter before that frame's pass.
    assert h.texts == ["short done at 6", "count 6"]
    assert n == 7 and not h.errors
    assert "counter" in h.thread_ends and "short" in h.thread_ends


def test_critical_section_excludes_other_critical_sections_only() -> None:
    _, h, _ = run("""def prog():
  global log = ""
  thread other():
    textmsg("other runs while main holds the lock")
    enter_critical
    textmsg("other entered at ", frame_no())
    exit_critical
  end
  enter_critical
  t = run other()
  sleep(0.004)
  exit_critical
  join t
end""")
    assert h.texts == ["other runs while main holds the lock", "other entered at 3"]


def test_halt_ends_everything_and_return_from_main() -> None:
    _, h, n = run("""def prog():
  thread t():
    sync()
    halt
  end
  run t()
  while True:
    sync()
  end
end""")
    assert n == 2 and h.ended == 1
    _, h, n = run("def p():\n  textmsg(1)\n  return\n  textmsg(2)\nend")
    assert h.texts == ["1"] and n == 1


def test_runaway_thread_is_stopped_with_a_runtime_error() -> None:
    it, h, n = run("def p():\n  x = 0\n  while True:\n    x = x + 1\n  end\nend", frames=200)
    assert n == it.runaway_frames
    (err,) = h.errors
    assert (err.line, err.column) == (3, 3) and "used too much time" in err.text


def test_budget_suspends_but_a_burst_is_fine() -> None:
    # 25000 passes need three frames' budget but stop by themselves: no error.
    _, h, n = run("def p():\n  i = 0\n  while i < 25000:\n    i = i + 1\n  end\n  textmsg(i)\nend")
    assert h.texts == ["25000"] and n == 3 and not h.errors


@pytest.mark.parametrize(("body", "line", "col", "message"), [
    ("  calldoesntexist()\n", 3, 3, "compile_error_name_not_found:calldoesntexist:"),
    ("  x = y + 1\n", 3, 7, "compile_error_name_not_found:y:"),
    ("  h = run nothread()\n", 3, 11, "compile_error_name_not_found:nothread:"),
    ("  x = (1 + 2\n", 4, 1, "syntax_error_on_line:4:end:"),
])
def test_compile_errors_are_reported_and_nothing_runs(body: str, line: int, col: int, message: str) -> None:
    _, h, n = run("def f():\n  textmsg(\"ran\")\n" + body + "end")
    (err,) = h.errors
    assert (err.line, err.column, err.text) == (line, col, message)
    assert h.texts == [] and n == 1


def test_unsupported_builtin_names_itself() -> None:
    _, h, _ = run("def f():\n  textmsg(\"a\")\n  x = get_conveyor_tick_count()\n  textmsg(\"b\")\nend")
    (err,) = h.errors
    assert h.texts == ["a"] and (err.line, err.column) == (3, 7) and "get_conveyor_tick_count" in err.text


def test_unsupported_builtin_with_a_waiting_argument_names_itself() -> None:
    _, h, _ = run("def f():\n  def one():\n    sync()\n    return 1\n  end\n  textmsg(\"a\")\n"
                  "  x = get_flag(one())\n  textmsg(\"b\")\nend")
    (err,) = h.errors
    assert h.texts == ["a"] and (err.line, err.column) == (7, 7) and "get_flag" in err.text


def test_runtime_errors_carry_position() -> None:
    _, h, _ = run("def f():\n  l = [1, 2]\n  x = l[5]\nend")
    (err,) = h.errors
    assert (err.line, err.column) == (3, 8) and "out of bounds" in err.text
    _, h, _ = run("def f():\n  x = sqrt(-1)\nend")
    (err,) = h.errors
    assert (err.line, err.column) == (2, 7) and err.text.startswith("sqrt:")


def test_recursion_is_a_runtime_error() -> None:
    _, h, _ = run("def f():\n  def r(n):\n    return r(n + 1)\n  end\n  r(0)\nend")
    (err,) = h.errors
    assert "depth" in err.text


def test_secondary_programs() -> None:
    host = FakeHost()
    it = Interpreter(host)
    assert it.run_secondary("sec s():\n  textmsg(\"sec \", 1 + 1)\nend", "s") == []
    assert host.texts == ["sec 2"]
    (err,) = it.run_secondary("sec s():\n  textmsg(1)\n  sleep(1)\nend", "s")
    assert (err.line, err.column, err.text) == (3, 3, TOO_MUCH_BEHIND)
    assert host.texts == ["sec 2"]  # refused before running
    (err,) = it.run_secondary("sec s():\n  while True:\n  end\nend", "s")
    assert err.text == TOO_MUCH_BEHIND


# -- robustness ------------------------------------------------------------------------------------

_ATOMS = ["x", "y", "l", "1", "2.5", "True", "\"s\"", "[1, 2]", "p[1, 2, 3, 0, 0, 0]", "l[0]", "f(x)",
          "sqrt(x)", "str_cat(x, y)", "norm(l)", "-x", "not y", "run t()"]
_OPS = ["+", "-", "*", "/", "%", "==", "!=", "<", ">=", "and", "or", "xor"]


@st.composite
def _expr(draw: st.DrawFn, depth: int = 0) -> str:
    if depth > 2 or draw(st.booleans()):
        return draw(st.sampled_from(_ATOMS))
    return f"({draw(_expr(depth + 1))} {draw(st.sampled_from(_OPS))} {draw(_expr(depth + 1))})"


@st.composite
def _stmt(draw: st.DrawFn, depth: int = 0) -> str:
    kind = draw(st.integers(0, 9 if depth < 2 else 5))
    e = draw(_expr())
    if kind <= 2:
        return f"{draw(st.sampled_from(['x', 'y', 'l', 'l[1]', 'global x', 'local y']))} = {e}"
    if kind == 3:
        return f"textmsg({e})"
    if kind == 4:
        return draw(st.sampled_from(["sync()", "break", "continue", "return", "halt", "kill x",
                                     "join x", "enter_critical", "exit_critical"]))
    if kind == 5:
        return f"x = f({e})"
    body = "\n".join(draw(st.lists(_stmt(depth + 1), max_size=3)))
    if kind <= 7:
        return f"if {e}:\n{body}\nelse:\n{body}\nend"
    return f"while {e}:\n{body}\nsync()\nend"


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(body=st.lists(_stmt(), max_size=6))
def test_random_programs_only_give_controller_errors(body: list[str]) -> None:
    text = ("def prog():\n  x = 1\n  y = False\n  l = [0, 1]\n"
            "  def f(a):\n    return a\n  end\n  thread t():\n    sync()\n  end\n"
            + "\n".join(body) + "\nend\n")
    it, h, _ = run(text, frames=60)
    it.stop()
    for m in h.messages:
        assert isinstance(m, TextMessage | RuntimeExceptionMessage)
        if isinstance(m, RuntimeExceptionMessage):
            assert "internal error" not in m.text and m.line >= 1 and m.column >= 1


@settings(max_examples=200, deadline=None)
@given(text=st.text(alphabet="def():\n end+-*/[]p,.0123456789xyz\"'=<>!#runkiljoswhTF", max_size=80))
def test_random_text_never_crashes(text: str) -> None:
    it, h, _ = run(text, frames=30)
    it.stop()
    assert all("internal error" not in m.text for m in h.errors)
    assert it.run_secondary(text, "s") is not None


def test_check_hook_reports_without_starting_and_feeds_start() -> None:
    host = FakeHost()
    it = Interpreter(host)
    bad = Program("b", "def b():\n  nothere()\nend")
    (err,) = it.check(bad)
    assert err.text == "compile_error_name_not_found:nothere:" and not it.running
    good = Program("g", "def g():\n  textmsg(\"ok\")\nend")
    assert it.check(good) == []
    assert it.start(good) == [] and it.running
    it.step()
    assert host.texts == ["ok"]
