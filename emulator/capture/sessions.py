"""Per-protocol decoders of a captured connection's messages (RTDE: ``rtde_session``).

A ``Session`` gets the framed messages of both directions of one connection in frame order and
gives, per message, ``(type, summary, packet, note)``: a short type name, the few fields worth a
line, the scapy packet (``dissect``) and a note on anything odd. Sessions that need no memory
dissect message by message; the script session groups URScript lines into programs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from scapy.packet import Packet
from urhil.emulator.capture import dissect as d
from urhil.emulator.capture.messages import packet_fields
from urhil.models.dashboard import GREETING_HEAD
from urhil.models.primary import PackageType

OutItem = tuple[str, dict[str, Any], Packet | None, str]  # (type, summary, packet, note)
Out = list[OutItem]


def text(b: Any) -> Any:
    """Bytes of a text field as str (latin-1: every byte is kept)."""
    return b.decode("latin-1") if isinstance(b, (bytes, bytearray)) else b


class Session:
    def feed(self, to_robot: bool, msg: bytes) -> Out:
        return [("raw", {"bytes": len(msg), "head": msg[:16].hex()}, None, "")]


# ---------------------------------------------------------------------------------------- primary
def _code(m: Packet) -> str:
    return f"C{m.code}A{m.argument}"


# Robot message layer -> its summary.
_MESSAGE_SUMMARIES: dict[type[Packet], Callable[[Packet], dict[str, Any]]] = {
    d.VersionMessage: lambda m: {"project": text(m.project_name),
                                 "version": f"{m.major}.{m.minor}.{m.bugfix}.{m.build_number}",
                                 "build_date": text(m.build_date)},
    d.KeyMessage: lambda m: {"title": text(m.title), "text": text(m.text), "code": m.code},
    d.ErrorCodeMessage: lambda m: {"code": _code(m), "level": d.REPORT_LEVELS.get(m.report_level, m.report_level),
                                   "text": text(m.text)},
    d.SafetyModeMessage: lambda m: {"safety_mode": d.SAFETY_MODES.get(m.safety_mode, m.safety_mode),
                                    "code": _code(m)},
    d.RuntimeExceptionMessage: lambda m: {"line": m.line, "column": m.column, "text": text(m.text)},
    d.TextMessage: lambda m: {"text": text(m.text)},
    d.ProgramLabelMessage: lambda m: {"text": text(m.text)},
    d.RequestValueMessage: lambda m: {"text": text(m.text)},
    d.PopupMessage: lambda m: {"title": text(m.title), "text": text(m.text)},
}


def _robot_message(p: Packet) -> OutItem:
    rm = p[d.RobotMessage]
    mt = d.MESSAGE_TYPES.get(rm.message_type, f"message_{rm.message_type}")
    summarise = _MESSAGE_SUMMARIES.get(type(rm.payload))
    summary = summarise(rm.payload) if summarise is not None else {"source": rm.source}
    return (f"robot_message.{mt}", summary, p, "")


def _state_summary(rs: Packet) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for sub in rs.subpackages:
        body = sub.payload
        if isinstance(body, d.RobotModeData):
            out["robot_mode"] = d.ROBOT_MODES.get(body.robot_mode, body.robot_mode)
            out["program_running"] = body.is_program_running
            out["protective_stopped"] = body.is_protective_stopped
        elif isinstance(body, d.JointData):
            out["q_actual"] = [j.q_actual for j in body.joints]
        elif isinstance(body, d.MasterboardData):
            out["safety_mode"] = d.SAFETY_MODES.get(body.safety_mode, body.safety_mode)
    out["subpackages"] = [d.STATE_TYPES.get(s.subtype, s.subtype) for s in rs.subpackages]
    return out


class PrimarySession(Session):
    def feed(self, to_robot: bool, msg: bytes) -> Out:
        p = d.URPrimary(msg)
        t = p.type
        if t == PackageType.ROBOT_STATE and p.haslayer(d.RobotState):
            return [("robot_state", _state_summary(p[d.RobotState]), p, "")]
        if t == PackageType.ROBOT_MESSAGE and p.haslayer(d.RobotMessage):
            return [_robot_message(p)]
        return [(d.PRIMARY_TYPES.get(t, f"type_{t}"), {"bytes": len(msg)}, p, "")]


class RealtimeSession(Session):
    def feed(self, to_robot: bool, msg: bytes) -> Out:
        p = d.URRealtime(msg)
        f = p.fields
        summary: dict[str, Any] = {"size": p.size, "timestamp": f.get("timestamp")}
        if "robot_mode" in f:
            summary["robot_mode"] = d.ROBOT_MODES.get(int(f["robot_mode"]), f["robot_mode"])
            summary["safety_mode"] = d.SAFETY_MODES.get(int(f["safety_mode"]), f["safety_mode"])
        if "program_state" in f:
            summary["program_state"] = d.RUNTIME_STATES.get(int(f["program_state"]), f["program_state"])
        if "q_actual" in f:
            summary["q_actual"] = f["q_actual"]
        return [("realtime", summary, p, "")]


# ---------------------------------------------------------------------------------------- text
class LineSession(Session):
    """Dashboard: commands and reply lines (the first line from the robot is the greeting)."""

    def __init__(self) -> None:
        self.replies = 0

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        p = d.DashboardLine(line=msg)
        line = msg.rstrip(b"\r\n").decode("latin-1")
        if to_robot:
            return [("command", {"line": line}, p, "")]
        self.replies += 1
        first = self.replies == 1 and line.startswith(GREETING_HEAD)
        return [("greeting" if first else "reply", {"line": line}, p, "")]


class ScriptSession(Session):
    """URScript a client sends: ``def``/``sec`` programs up to their column-0 ``end``, else
    single statements or controller keywords, one message each."""

    def __init__(self, back: Session | None = None) -> None:
        self.back = back
        self.block: list[bytes] = []

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        if not to_robot:
            return self.back.feed(False, msg) if self.back is not None else super().feed(False, msg)
        line = msg.rstrip(b"\r\n")
        if self.block:
            self.block.append(msg)
            if line.strip() == b"end" and not line[:1].isspace():
                return self._program()
            return []
        if line[:4] in (b"def ", b"sec ") and line.rstrip().endswith(b":"):
            self.block = [msg]
            return []
        if not line.strip():
            return []
        return [("statement", {"text": line.decode("latin-1")}, d.URScriptText(text=msg), "")]

    def _program(self) -> Out:
        body = b"".join(self.block)
        self.block = []
        head = body.split(b"\n", 1)[0].decode("latin-1")
        kind, _, rest = head.partition(" ")
        name = rest.split("(", 1)[0].strip()
        return [(f"program.{kind}", {"name": name, "lines": body.count(b"\n"), "bytes": len(body)},
                 d.URScriptText(text=body), "")]


class TextExchange(Session):
    """Program requests (robot -> PC ``request_program``) and the program text sent back."""

    def __init__(self) -> None:
        self.script = ScriptSession()

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        if not to_robot:
            return [("line", {"line": msg.rstrip(b"\r\n").decode("latin-1")}, d.DashboardLine(line=msg), "")]
        return self.script.feed(True, msg)


# ---------------------------------------------------------------------------------------- reverse sockets
class IntsSession(Session):
    """A reverse socket of fixed-size int32 messages: commands to the robot, results back."""

    def __init__(self, to_cls: type[Packet], from_cls: type[Packet] | None,
                 to_summary: Callable[[Packet], dict], kind: str) -> None:
        self.to_cls, self.from_cls, self.to_summary, self.kind = to_cls, from_cls, to_summary, kind

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        if to_robot:
            p = self.to_cls(msg)
            return [(self.kind, self.to_summary(p), p, "")]
        if self.from_cls is None:
            return super().feed(False, msg)
        p = self.from_cls(msg)
        return [("result", packet_fields(p), p, "")]


def _micro(values: Any) -> list[float]:
    return [v / 1e6 for v in values]  # the reverse sockets carry floats as int32 x 1e6


def _urcl_reverse(p: Packet) -> dict:
    return {"mode": d.URCL_CONTROL_MODES.get(p.control_mode, p.control_mode),
            "read_timeout_ms": p.read_timeout_ms, "values": _micro(p.values)}


def _urhil_command(p: Packet) -> dict:
    return {"mode": d.URHIL_MODES.get(p.mode, p.mode), "timeout_ms": p.timeout_ms,
            "values": (_micro(p.values) if p.mode in (2, 3) else list(p.values))}


# Reverse-socket channel -> its session.
REVERSE_SESSIONS: dict[str, Callable[[], Session]] = {
    "urcl.reverse": lambda: IntsSession(d.URCLReverseMessage, None, _urcl_reverse, "reverse"),
    "urcl.trajectory": lambda: IntsSession(d.URCLTrajectoryPoint, d.URCLResult, lambda p: {
        "motion_type": d.URCL_MOTION_TYPES.get(p.motion_type, p.motion_type),
        "target": _micro(p.block1), "duration": p.duration}, "trajectory_point"),
    "urcl.script_command": lambda: IntsSession(d.URCLScriptCommand, d.URCLResult, lambda p: {
        "command": d.URCL_SCRIPT_COMMANDS.get(p.command_code, p.command_code),
        "arguments": _micro(p.arguments[:6])}, "script_command"),
    "urhil.command": lambda: IntsSession(d.UrhilCommand, None, _urhil_command, "command"),
    "urhil.trajectory": lambda: IntsSession(d.UrhilTrajectoryPoint, d.UrhilTrajectoryResult, lambda p: {
        "trajectory_id": p.trajectory_id, "time": p.time_us / 1e6, "q": _micro(p.q)}, "trajectory_point"),
    "urhil.script": lambda: IntsSession(d.UrhilScriptCommand, d.UrhilScriptAck, lambda p: {
        "code": d.URHIL_SCRIPT_COMMANDS.get(p.code, p.code), "sequence": p.sequence,
        "arguments": _micro(p.arguments)}, "script_command"),
    "urcl.script_sender": TextExchange,
    "urhil.program": TextExchange,
}
