"""Splitting the URScript text a client writes to 30001/30002/30003 into programs.

Theory of operation
-------------------
The controller reads plain text and runs what it recognises as complete (UR's "Client Interface"
guide: a ``def`` program or a bare statement replaces the running program, a ``sec`` program runs
beside it):

* a ``def name():`` or ``sec name():`` block, complete at its matching ``end``;
* anything else outside a block: bare statements (python-urx sends ``movej(...)\\n``) and
  controller keywords (``stop program``), run as programs of their own.

``ScriptFramer.feed(data)`` takes bytes as they arrive (any split, ``\\r\\n`` or ``\\n``) and returns
the programs completed by them. Only whole lines are looked at; the unfinished tail of the last
line waits for the next read. A regex tokenizer that skips ``#`` comments and string literals
counts block openers (``def sec thread if while``) against ``end`` (inside a block it scans the
whole chunk in one pass, not line by line); a top-level block is complete when the count returns
to zero, or at an ``end`` line in column 0 (the documented program terminator: an unbalanced
program then fails in the compiler instead of swallowing every later program). Newlines inside a statement (ur_rtde's
``global x = # comment`` + newline + ``0``) do not matter: block boundaries are all we need.

Consecutive bare lines of one ``feed`` are grouped into one ``statements`` program, except lines
the caller marks as standalone (controller keywords), which are emitted alone so their order
relative to programs is kept. Blank lines, comment lines and ``$`` lines outside blocks are dropped.

Memory is bounded: if the unfinished line plus the open block exceed ``max_pending`` bytes, the
framer drops everything, sets ``overflowed`` and ignores all further input (the session closes
the connection: after losing part of a block, later lines could not be told from statements).
"""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

ProgramKind = Literal["def", "sec", "statements"]

# Strings and comments are matched (and ignored) so that keywords inside them do not count.
_STRING_OR_COMMENT = r'"(?:[^"\\\n]|\\.)*"?|\'(?:[^\'\\\n]|\\.)*\'?|#[^\n]*'
_KEYWORD = r"\b(def|sec|thread|if|while|end)\b"
_FIRST = r"(?=[\"'#dstiwe])"  # cheap first-character test: halves the scan time of sre
_LINE_TOKENS = re.compile(_FIRST + "(?:" + _STRING_OR_COMMENT + "|" + _KEYWORD + ")")
# Inside a block the whole chunk is scanned at once; group 1 is a column-0 "end" line.
_BLOCK_TOKENS = re.compile(_FIRST + "(?:" + _STRING_OR_COMMENT + r"|^(end)[^\S\n]*(?:#[^\n]*)?$|" + _KEYWORD + ")",
                           re.M)
_HEAD = re.compile(r"\s*(def|sec)\s+([A-Za-z_][A-Za-z0-9_]*)?")
DEFAULT_MAX_PENDING = 1 << 20  # bytes; real scripts are below 50 kB


@dataclass(frozen=True, slots=True)
class Program:
    kind: ProgramKind
    name: str | None  # def/sec name; None for statements or a malformed head
    text: str  # lines joined by "\n", with a final "\n"
    first_line: int  # 1-based line number of the first line in the connection's stream


def _depth_change(line: str) -> int:
    delta = 0
    for m in _LINE_TOKENS.finditer(line):
        word = m.group(1)
        if word is not None:
            delta += -1 if word == "end" else 1
    return delta


class ScriptFramer:
    def __init__(self, max_pending: int = DEFAULT_MAX_PENDING,
                 standalone: Callable[[str], bool] | None = None) -> None:
        self.max_pending = max_pending
        self._standalone = standalone
        self._partial = bytearray()  # unfinished last line
        self._line_no = 0  # lines consumed so far
        # open top-level block: depth > 0 while one is open
        self._depth = 0
        self._parts: list[str] = []
        self._size = 0
        self._kind: ProgramKind = "statements"
        self._name: str | None = None
        self._first = 0
        # bare lines of the current feed
        self._group: list[str] = []
        self._group_first = 0
        self.overflowed = False

    @property
    def pending_bytes(self) -> int:
        """Text held for an unfinished line or block (bytes; characters for non-ASCII blocks)."""
        return len(self._partial) + self._size

    @property
    def in_block(self) -> bool:
        return self._depth > 0

    def feed(self, data: bytes) -> list[Program]:
        out: list[Program] = []
        if self.overflowed or not data:
            return out
        cut = data.rfind(b"\n") + 1
        if cut == 0:
            self._partial += data
        else:
            if self._partial:
                self._partial += data[:cut]
                head = bytes(self._partial)
            else:
                head = data[:cut]
            self._partial = bytearray(data[cut:])
            self._scan(head, out)
        if self.pending_bytes > self.max_pending:
            self._overflow()
        return out

    def finish(self) -> list[Program]:
        """End of input: an unterminated last line still counts. A block left open stays
        pending (``discard`` drops it and tells its size)."""
        out: list[Program] = []
        if self._partial and not self.overflowed:
            raw, self._partial = bytes(self._partial), bytearray()
            self._scan(raw + b"\n", out)
        return out

    def discard(self) -> int:
        """Drop any unfinished line and open block; returns how many bytes were dropped."""
        n = self.pending_bytes
        self._partial = bytearray()
        self._reset_block()
        return n

    # -- internals -------------------------------------------------------------------------

    def _overflow(self) -> None:
        self.discard()
        self._group = []
        self.overflowed = True

    def _reset_block(self) -> None:
        self._parts = []
        self._size = 0
        self._depth = 0
        self._name = None

    def _scan(self, raw: bytes, out: list[Program]) -> None:
        """Consume complete lines (``raw`` ends with a newline). UTF-8 never encodes a newline
        inside a character, so the chunk decodes as its lines would one by one."""
        text = raw.decode("utf-8", "replace")
        if "\r" in text:
            text = text.replace("\r\n", "\n")
        pos, n = 0, len(text)
        while pos < n:
            if self._depth > 0:
                pos = self._scan_block(text, pos, out)
            else:
                eol = text.index("\n", pos)
                self._line_no += 1
                self._outside_line(text[pos:eol], out)
                pos = eol + 1
        self._flush_group(out)

    def _scan_block(self, text: str, pos: int, out: list[Program]) -> int:
        """Advance through an open block; returns where scanning continues."""
        closed_at = -1
        for m in _BLOCK_TOKENS.finditer(text, pos):
            if m.group(1) is not None:  # column-0 "end": the program terminator
                closed_at = m.end()
                break
            word = m.group(2)
            if word is not None:
                self._depth += -1 if word == "end" else 1
                if self._depth <= 0:
                    closed_at = m.end()
                    break
        end = len(text) if closed_at < 0 else text.index("\n", closed_at) + 1
        self._parts.append(text[pos:end])
        self._size += end - pos
        self._line_no += text.count("\n", pos, end)
        if closed_at >= 0:
            out.append(Program(self._kind, self._name, "".join(self._parts), self._first))
            self._reset_block()
        return end

    def _outside_line(self, line: str, out: list[Program]) -> None:
        stripped = line.strip()
        if not stripped or stripped[0] in "#$":
            return
        delta = _depth_change(line)
        head = _HEAD.match(line)
        if delta > 0:  # opens a block (def/sec, or a bare if/while/thread)
            self._flush_group(out)
            if head:
                self._kind = "def" if head.group(1) == "def" else "sec"
                self._name = head.group(2)
            else:
                self._kind, self._name = "statements", None
            self._parts = [line + "\n"]
            self._size = len(line) + 1
            self._depth = delta
            self._first = self._line_no
            return
        if head and delta == 0:  # one-line "def f(): ... end"
            self._flush_group(out)
            kind: ProgramKind = "def" if head.group(1) == "def" else "sec"
            out.append(Program(kind, head.group(2), line + "\n", self._line_no))
            return
        if self._standalone is not None and self._standalone(stripped):
            self._flush_group(out)
            out.append(Program("statements", None, line + "\n", self._line_no))
            return
        if not self._group:
            self._group_first = self._line_no
        self._group.append(line)

    def _flush_group(self, out: list[Program]) -> None:
        if self._group:
            self._group.append("")
            out.append(Program("statements", None, "\n".join(self._group), self._group_first))
            self._group = []
