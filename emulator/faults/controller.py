"""Controller and safety faults: what an injection does to one arm, and what its clearance undoes.

Every safety fault goes through the arm's one safety state machine (``arm.event``), so the RTDE
bits, the primary safety-mode message, the error code and the dashboard replies follow from the
same state as for a real collision. One-shot faults (a protective stop, a violation) latch as on
a real arm: clearing them from the fault list does not unlock anything; the client recovers with
the real commands. Faults with a duration (a pressed e-stop, a safeguard input, reduced mode, a
slider, a popup) undo themselves on clearance.
"""

from __future__ import annotations

from typing import Any

from urhil.emulator.arm.enums import ReportLevel, RuntimeState
from urhil.emulator.arm.messages import ErrorCodeMessage, PopupMessage, RuntimeExceptionMessage, Stamped
from urhil.emulator.arm.modes import Event, Refused


def _emit(arm, message) -> None:
    arm.outbox.append(Stamped(arm.now, message))


def _refusals(notices) -> list[str]:
    return [n.reason for n in notices if isinstance(n, Refused)]


def inject(kind: str, arm, p: dict[str, Any], memo: dict[str, Any]) -> dict[str, Any]:
    """Apply ``kind`` to ``arm``; ``memo`` keeps what ``clear`` needs. Returns log details."""
    if kind == "protective_stop":
        notices = arm.event(Event.PROTECTIVE_STOP, code=p["code"], argument=p["argument"],
                            text=p["text"] or "Protective stop (injected)")
        return {"refused": _refusals(notices)} if _refusals(notices) else {}
    if kind in ("safeguard_stop", "robot_estop", "system_estop", "violation", "fault"):
        ev = {"safeguard_stop": Event.SAFEGUARD_STOP, "robot_estop": Event.ROBOT_ESTOP,
              "system_estop": Event.SYSTEM_ESTOP, "violation": Event.VIOLATION,
              "fault": Event.FAULT}[kind]
        refused = _refusals(arm.event(ev))
        memo["applied"] = not refused
        return {"refused": refused} if refused else {}
    if kind == "reduced_mode":
        refused = _refusals(arm.event(Event.REDUCED_ON))
        memo["applied"] = not refused
        return {"refused": refused} if refused else {}
    if kind == "power_loss":
        arm.power_off()
        if p["code"]:
            _emit(arm, ErrorCodeMessage(p["code"], 0, ReportLevel.FAULT, p["text"]))
        return {}
    if kind == "runtime_exception":
        _emit(arm, RuntimeExceptionMessage(p["line"], p["column"], p["text"]))
        was = arm.slot.state.name
        if arm.slot.state != RuntimeState.STOPPED:
            arm.stop()
        return {"program": was}
    if kind == "program_halt":
        was = arm.slot.state.name
        arm.stop()
        return {"program": was}
    if kind == "speed_slider":
        memo["was"] = arm.status.speed_slider
        arm.status.speed_slider = float(p["fraction"])
        return {"was": memo["was"]}
    if kind == "popup":
        _emit(arm, PopupMessage(p["title"], p["text"], warning=p["warning"], error=p["error"],
                                blocking=p["blocking"]))
        memo["paused"] = bool(p["blocking"] and arm.slot.state == RuntimeState.PLAYING and arm.pause())
        return {"paused_program": memo["paused"]}
    raise ValueError(f"not a controller fault: {kind}")


def clear(kind: str, arm, p: dict[str, Any], memo: dict[str, Any]) -> dict[str, Any]:
    if kind == "safeguard_stop" and memo.get("applied") and p["auto_reset"]:
        return {"refused": _refusals(arm.event(Event.SAFEGUARD_RESET))}
    if kind in ("robot_estop", "system_estop") and memo.get("applied") and p["release_on_clear"]:
        return {"refused": _refusals(arm.event(Event.ESTOP_RELEASE))}
    if kind == "reduced_mode" and memo.get("applied"):
        return {"refused": _refusals(arm.event(Event.REDUCED_OFF))}
    if kind == "speed_slider" and "was" in memo:
        arm.status.speed_slider = memo["was"]
        return {"restored": memo["was"]}
    if kind == "popup" and memo.get("paused") and arm.slot.state == RuntimeState.PAUSED:
        return {"resumed": arm.play()}
    return {}
