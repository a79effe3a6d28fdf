"""ScriptFramer: URScript text in (any TCP split), complete programs out."""

from __future__ import annotations

import random

from hypothesis import given, settings
from hypothesis import strategies as st
from urhil.emulator.protocols.script_framing import Program, ScriptFramer


def feed_all(chunks: list[bytes], framer: ScriptFramer | None = None) -> list[Program]:
    f = framer or ScriptFramer()
    out: list[Program] = []
    for c in chunks:
        out += f.feed(c)
    return out


def units(programs: list[Program]) -> list[tuple[str, str | None, str]]:
    """Split-independent view: blocks whole, bare statements one line each (grouping depends on reads)."""
    res: list[tuple[str, str | None, str]] = []
    for p in programs:
        if p.kind == "statements":
            res += [("stmt", None, line) for line in p.text.splitlines()]
        else:
            res.append((p.kind, p.name, p.text))
    return res


def split_at(data: bytes, cuts: list[int]) -> list[bytes]:
    points = sorted({c % (len(data) + 1) for c in cuts})
    chunks, last = [], 0
    for p in points:
        chunks.append(data[last:p])
        last = p
    chunks.append(data[last:])
    return chunks


NESTED = (
    "def prog():\n"
    "  global x = 0\n"
    "  thread worker():\n"
    "    while True:\n"
    "      if x > 3:\n"
    '        textmsg("end of loop # not a comment")\n'
    "      elif x == 2:\n"
    "        send_end = 'end'  # end end end\n"
    "      else:\n"
    "        end_pose = p[0, 0, 0, 0, 0, 0]\n"
    "      end\n"
    "      sync()\n"
    "    end\n"
    "  end\n"
    "  t = run worker()\n"
    "  join t\n"
    "end\n"
)


def test_nested_blocks_strings_and_comments_do_not_end_the_program() -> None:
    progs = ScriptFramer().feed(NESTED.encode())
    assert progs == [Program("def", "prog", NESTED, 1)]


def test_program_is_not_complete_before_its_end_line() -> None:
    f = ScriptFramer()
    data = NESTED.encode()
    assert f.feed(data[:-4]) == []  # everything but "end\n"
    assert f.in_block
    assert f.feed(b"end") == []  # the line is not finished yet
    assert [p.name for p in f.feed(b"\n")] == ["prog"]
    assert not f.in_block and f.pending_bytes == 0


def test_sec_program_statements_and_def_in_one_read() -> None:
    # URCL sendScriptBlocking may coalesce a sec program and a def program (client-expectations §1.5).
    data = (b"sec sec_script():\n  set_standard_digital_out(0, True)\nend\n"
            b"def bad_code():\n  calldoesntexist()\nend\n\n"
            b"movej([0, -1.57, 1.57, -1.57, -1.57, 0], a=0.1, v=0.1, r=0)\n"
            b"textmsg(\"hi\")\n")
    progs = ScriptFramer().feed(data)
    assert [(p.kind, p.name, p.first_line) for p in progs] == [
        ("sec", "sec_script", 1), ("def", "bad_code", 4), ("statements", None, 8)]
    assert progs[1].text == "def bad_code():\n  calldoesntexist()\nend\n"
    assert progs[2].text.splitlines() == ["movej([0, -1.57, 1.57, -1.57, -1.57, 0], a=0.1, v=0.1, r=0)",
                                          'textmsg("hi")']


def test_bare_statements_of_separate_reads_are_separate_programs() -> None:
    f = ScriptFramer()
    a = f.feed(b"set_digital_out(0, True)\n")
    b = f.feed(b"set_digital_out(1, True)\n")
    assert [p.text for p in a + b] == ["set_digital_out(0, True)\n", "set_digital_out(1, True)\n"]
    assert [p.first_line for p in a + b] == [1, 2]


def test_standalone_lines_keep_their_place_between_statements() -> None:
    f = ScriptFramer(standalone=lambda line: line == "stop program")
    progs = f.feed(b"a()\nb()\nstop program\nc()\n")
    assert [p.text for p in progs] == ["a()\nb()\n", "stop program\n", "c()\n"]


def test_crlf_tabs_blank_and_comment_lines() -> None:
    data = b"# a comment\r\n\r\n   \r\ndef f():\r\n\tif True:\r\n\t\tx = 1\r\n\tend\r\nend\r\n$ 5.4\r\n"
    progs = ScriptFramer().feed(data)
    assert progs == [Program("def", "f", "def f():\n\tif True:\n\t\tx = 1\n\tend\nend\n", 4)]


def test_ur_rtde_register_offset_lines_inside_a_block() -> None:
    # ur_rtde's injected offsets leave "= # comment" and put the value at column 0 of the next line.
    text = ("def rtde_control():\n"
            "    global reg_offset_float = # float register offset\n"
            "0    global reg_offset_int = # int register offset\n"
            "0    global force_mode_type = 2\n"
            "    while True:\n"
            "        sync()\n"
            "    end\n"
            "end\n")
    assert ScriptFramer().feed(text.encode()) == [Program("def", "rtde_control", text, 1)]


def test_column0_end_closes_an_unbalanced_program() -> None:
    # A missing inner "end": the column-0 terminator still delimits the program (the compiler then
    # reports it); the next program is framed normally instead of being swallowed.
    data = b"def broken():\n  if x:\n    y()\nend\ndef good():\n  z()\nend\n"
    progs = ScriptFramer().feed(data)
    assert [(p.name, p.first_line) for p in progs] == [("broken", 1), ("good", 5)]


def test_indented_end_that_balances_the_block_completes_it() -> None:
    assert [p.name for p in ScriptFramer().feed(b"def f():\n  x()\n  end\n")] == ["f"]


def test_one_line_program_and_bare_block() -> None:
    progs = ScriptFramer().feed(b"def f(): textmsg(1) end\nwhile True:\n  sync()\nend\nfoo()\n")
    assert [(p.kind, p.name) for p in progs] == [("def", "f"), ("statements", None), ("statements", None)]
    assert progs[1].text == "while True:\n  sync()\nend\n"
    assert progs[2].text == "foo()\n"


def test_unterminated_last_line_counts_at_finish() -> None:
    f = ScriptFramer()
    assert f.feed(b'textmsg("no newline")') == []
    assert [p.text for p in f.finish()] == ['textmsg("no newline")\n']
    f2 = ScriptFramer()
    f2.feed(b"def f():\n  x()\nend")  # final "end" without newline, then the peer closes
    assert [p.name for p in f2.finish()] == ["f"]


def test_open_block_at_finish_stays_pending_until_discarded() -> None:
    f = ScriptFramer()
    f.feed(b"def f():\n  x()\n")
    assert f.finish() == []
    assert f.discard() == len(b"def f():\n  x()\n")
    assert f.pending_bytes == 0


def test_overflow_drops_everything_and_ignores_the_rest() -> None:
    f = ScriptFramer(max_pending=1000)
    assert f.feed(b"x" * 600) == []
    assert not f.overflowed
    assert f.feed(b"y" * 600) == []
    assert f.overflowed and f.pending_bytes == 0
    assert f.feed(b"\nfoo()\n") == [] and f.pending_bytes == 0
    g = ScriptFramer(max_pending=1000)
    g.feed(b"def f():\n" + b"  x()\n" * 300)  # an open block counts too
    assert g.overflowed


def test_complete_programs_before_an_overflow_are_still_returned() -> None:
    f = ScriptFramer(max_pending=100)
    progs = f.feed(b"def a():\nend\n" + b"z" * 200)
    assert [p.name for p in progs] == ["a"] and f.overflowed


def test_many_programs_one_byte_at_a_time_in_linear_time() -> None:
    body = "".join(f"def p{i}():\n  textmsg(\"{i}\")\nend\n" for i in range(300)).encode()
    f = ScriptFramer()
    progs: list[Program] = []
    for i in range(len(body)):
        progs += f.feed(body[i:i + 1])
    assert [p.name for p in progs] == [f"p{i}" for i in range(300)]
    assert [p.first_line for p in progs] == [1 + 3 * i for i in range(300)]


PIECES = [
    NESTED,
    "sec s():\n  x = 1\nend\n",
    "movej([0, 0, 0, 0, 0, 0])\n",
    "textmsg(\"end\")\n",
    "# comment with def and end\n",
    "\n",
    "def g():\r\n\ttextmsg('if while end')\r\nend\r\n",
    "stop program\n",
    "x = 1 # if\n",
]


@settings(max_examples=200, deadline=None)
@given(st.lists(st.sampled_from(PIECES), min_size=1, max_size=12), st.lists(st.integers(0, 10**6), max_size=20))
def test_any_split_gives_the_same_programs(pieces: list[str], cuts: list[int]) -> None:
    data = "".join(pieces).encode()
    whole = feed_all([data])
    split = feed_all(split_at(data, cuts))
    assert units(split) == units(whole)
    assert [p.first_line for p in split if p.kind != "statements"] == \
           [p.first_line for p in whole if p.kind != "statements"]
    expected_blocks = [piece for piece in pieces if piece.lstrip().startswith(("def", "sec"))]
    assert [p.text for p in whole if p.kind != "statements"] == \
           [piece.replace("\r\n", "\n") for piece in expected_blocks]


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=300), max_size=20))
def test_random_bytes_never_raise_and_stay_bounded(chunks: list[bytes]) -> None:
    f = ScriptFramer(max_pending=2000)
    for c in chunks:
        for p in f.feed(c):
            assert p.text.endswith("\n")
        assert f.pending_bytes <= 2000
    f.finish()
    f.discard()
    assert f.pending_bytes == 0


def test_random_text_with_keywords_never_raises() -> None:
    rng = random.Random(7)
    words = ["def", "sec", "end", "if", "while", "thread", "x:", "\"", "'", "#", "\n", " ", "\t", "\r\n", "f():"]
    f = ScriptFramer()
    for _ in range(2000):
        f.feed("".join(rng.choice(words) for _ in range(rng.randint(0, 30))).encode())
    f.finish()
