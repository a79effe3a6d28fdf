"""The program slot of one arm: which program runs, and its runtime state.

Theory of operation
-------------------
One slot per arm holds the primary program (a ``def`` program, bare statements sent as a
program, or a file loaded through the dashboard). ``runtime_state`` follows the real
controller's RTDE numbering and moves only through ``TRANSITIONS``; the transient states
(STOPPING, PAUSING, RESUMING) last until the arm reports that motion has settled, which for an
arm at rest is the next cycle. ``sec`` programs do not occupy the slot.

What runs inside the slot is an ``Engine``. The URScript interpreter is one; until it is
plugged in, ``NotExecuted`` reports on the primary interface that the program was received but
not executed, and the program ends at once, as an empty program would.

Every transition emits the key messages (PROGRAM_XXX_STARTED / STOPPED with the program name)
that clients such as ur_client_library wait for.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

from urhil.emulator.arm.enums import RuntimeState
from urhil.emulator.arm.messages import KeyMessage, RobotMessage, TextMessage
from urhil.models.primary import PROGRAM_STARTED, PROGRAM_STOPPED

S = RuntimeState

# (state, event) -> next state
TRANSITIONS: dict[tuple[RuntimeState, str], RuntimeState] = {
    (S.STOPPED, "start"): S.PLAYING,
    (S.PLAYING, "start"): S.STOPPING,  # a new program replaces the running one
    (S.PAUSED, "start"): S.STOPPING,
    (S.PLAYING, "pause"): S.PAUSING,
    (S.PAUSING, "settled"): S.PAUSED,
    (S.PAUSED, "play"): S.RESUMING,
    (S.RESUMING, "settled"): S.PLAYING,
    (S.PLAYING, "stop"): S.STOPPING,
    (S.PAUSING, "stop"): S.STOPPING,
    (S.PAUSED, "stop"): S.STOPPING,
    (S.RESUMING, "stop"): S.STOPPING,
    (S.STOPPING, "settled"): S.STOPPED,
    (S.PLAYING, "finished"): S.STOPPED,
}


@dataclass
class Program:
    name: str
    text: str
    source: str = "socket"  # "socket" (30001-30003), "dashboard" (loaded file)
    kind: str = "def"  # "def" or "statements"


class Engine(Protocol):
    def start(self, program: Program) -> list[RobotMessage]: ...
    def step(self) -> bool:
        """Run one cycle; True when the program has finished."""
        ...
    def stop(self) -> None: ...


class NotExecuted:
    """Stand-in engine: says plainly that nothing was run."""

    def start(self, program: Program) -> list[RobotMessage]:
        return [TextMessage(f"urhil: program '{program.name}' received but not executed: "
                            "this emulator build has no URScript interpreter")]

    def step(self) -> bool:
        return True

    def stop(self) -> None:
        pass


@dataclass
class ProgramSlot:
    engine: Engine = field(default_factory=NotExecuted)
    state: RuntimeState = RuntimeState.STOPPED
    program: Program | None = None
    _pending: Program | None = None
    outbox: list[RobotMessage] = field(default_factory=list)

    @property
    def running(self) -> bool:
        """The primary interface's isProgramRunning: true from start until stopped."""
        return self.state in (S.PLAYING, S.PAUSING, S.RESUMING)

    @property
    def paused(self) -> bool:
        return self.state == S.PAUSED

    def _go(self, event: str) -> bool:
        nxt = TRANSITIONS.get((self.state, event))
        if nxt is None:
            return False
        self.state = nxt
        return True

    # -- requests ---------------------------------------------------------------------------
    def start(self, program: Program) -> None:
        if self.state in (S.STOPPED,):
            self._begin(program)
        elif self._go("start"):
            self._pending = program
            self._end_current()
        else:  # STOPPING already: start after it
            self._pending = program

    def pause(self) -> bool:
        return self._go("pause")

    def play(self) -> bool:
        return self._go("play")

    def stop(self) -> bool:
        if self._go("stop"):
            self._end_current()
            return True
        return self.state == S.STOPPED

    # -- per cycle --------------------------------------------------------------------------
    def step(self, settled: bool) -> None:
        """Advance one control cycle. ``settled``: the arm's motion has come to rest."""
        if self.state in (S.STOPPING, S.PAUSING, S.RESUMING):
            if settled or self.state == S.RESUMING:
                self._go("settled")
            if self.state == S.STOPPED and self._pending is not None:
                nxt, self._pending = self._pending, None
                self._begin(nxt)
            return
        if self.state == S.PLAYING and self.engine.step():
            self._go("finished")
            self._end_current(already_stopped=True)

    def _begin(self, program: Program) -> None:
        # A program that does not compile never starts: the controller reports the error and
        # sends no PROGRAM_XXX_STARTED for it.
        check = getattr(self.engine, "check", None)
        errors = check(program) if check is not None else []
        if errors:
            self.outbox.extend(errors)
            self.program = None
            self.state = S.STOPPED
            return
        self.program = program
        self.state = S.PLAYING
        self.outbox.append(KeyMessage(PROGRAM_STARTED, program.name))
        self.outbox.extend(self.engine.start(program))

    def _end_current(self, already_stopped: bool = False) -> None:
        if self.program is not None:
            if not already_stopped:
                self.engine.stop()
            self.outbox.append(KeyMessage(PROGRAM_STOPPED, self.program.name))
