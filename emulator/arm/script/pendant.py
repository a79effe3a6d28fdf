"""What a program shows the operator (log text, popups) and its own protective stop."""

from __future__ import annotations

from urhil.emulator.arm.arm import EmulatedArm
from urhil.emulator.arm.messages import PopupMessage, TextMessage
from urhil.emulator.arm.script.convert import flag
from urhil.emulator.urscript.compiled import builtin
from urhil.emulator.urscript.values import Value, to_str


class PendantBuiltins:
    def __init__(self, arm: EmulatedArm) -> None:
        self.arm = arm

    @builtin()
    def textmsg(self, s1: Value, s2: Value = "") -> None:
        self.arm._emit(TextMessage(to_str(s1) + to_str(s2)))

    @builtin()
    def popup(self, s: Value, title: Value = "Popup", warning: Value = False, error: Value = False,
              blocking: Value = False) -> None:
        block = flag(blocking)
        self.arm._emit(PopupMessage(to_str(title), to_str(s), flag(warning), flag(error), block))
        if block:  # a blocking popup holds the program until the operator continues: a pause [U]
            self.arm.pause()

    @builtin()
    def protective_stop(self) -> None:
        self.arm.protective_stop(text="Protective stop: protective_stop() called by the program")
