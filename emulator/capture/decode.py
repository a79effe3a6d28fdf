"""The messages of a capture: reassembled TCP streams -> framed, dissected UR protocol messages.

Theory of operation
-------------------
1. ``streams.collect_streams`` gives every TCP connection with its two in-order byte streams.
2. Each connection gets a channel: from the emulator's sidecar (``<file>.pcap.json``) when there
   is one, else from the server port (UR ports, also shifted by the emulator's per-arm port
   offset of 100), else, for the program (reverse) sockets on 50001.., from the flavour: the
   urhil driver's or ur_client_library's, named by ``reverse=`` or found in the URScript the
   capture carries (the programs name their sockets).
3. Each direction is framed with the channel's framer (``emulator.faults.framing``). After a
   hole in the stream a lane re-synchronises: fixed-size messages by the known byte position,
   lines at the next newline, length-prefixed packages at the first offset where two plausible
   headers chain.
4. The messages of both directions of a connection go, in frame order, through the channel's
   session decoder: RTDE learns its recipes from the setup requests and replies (O / I) and
   the negotiated protocol version (V), and decodes data packages with them; URScript input is
   grouped into programs and statements; everything else is dissected message by message with
   the ``dissect`` layers.
"""

from __future__ import annotations

import bisect
import json
import struct
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from scapy.packet import Packet, Raw
from urhil.emulator.capture import dissect as d
from urhil.emulator.capture.streams import Chunk, Connection, collect_streams, read_packets
from urhil.emulator.faults import framing

UR_PORT_CHANNELS = {v: k for k, v in d.UR_PORTS.items()}
SCRIPT_CHANNELS = {"primary", "secondary", "realtime", "primary_ro", "secondary_ro", "realtime_ro"}
SOCKET_NAMES = {"reverse_socket": "urcl.reverse", "trajectory_socket": "urcl.trajectory",
                "script_command_socket": "urcl.script_command", "urhil_cmd": "urhil.command",
                "urhil_traj": "urhil.trajectory", "urhil_script": "urhil.script"}
URCL_BY_PORT = {50001: "urcl.reverse", 50002: "urcl.script_sender", 50003: "urcl.trajectory",
                50004: "urcl.script_command"}
URHIL_ROLES = ("urhil.command", "urhil.trajectory", "urhil.script", "urhil.program")
REVERSE_PREFIXES = ("urcl.", "urhil.", "socket:")
HUNT_LIMIT = 256 * 1024
_F64 = struct.Struct(">d")


@dataclass
class Message:
    frame: int
    time: float
    src: str
    dst: str
    channel: str
    to_robot: bool
    type: str
    summary: dict[str, Any]
    size: int
    packet: Packet | None = None
    ctrl: float | None = None
    gap: int = 0  # bytes missing from the stream just before this message
    note: str = ""
    fields: dict[str, Any] = field(default_factory=dict)
    raw: bytes = b""  # the message's bytes as framed

    def line(self, t0: float) -> str:
        ctrl = f" ctrl={self.ctrl:.3f}" if self.ctrl is not None else ""
        kv = " ".join(f"{k}={_short(v)}" for k, v in self.summary.items())
        note = f"  [{self.note}]" if self.note else ""
        return (f"{self.time - t0:11.6f}{ctrl}  {self.src} -> {self.dst}  {self.channel:<12} "
                f"{self.type:<24} {kv}{note}")

    def as_json(self) -> dict[str, Any]:
        out = {"frame": self.frame, "time": self.time, "ctrl": self.ctrl, "src": self.src,
               "dst": self.dst, "channel": self.channel,
               "direction": "to_robot" if self.to_robot else "from_robot", "type": self.type,
               "size": self.size, "summary": self.summary, "fields": self.fields}
        if self.gap:
            out["gap"] = self.gap
        if self.note:
            out["note"] = self.note
        return out


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_short(x) for x in v) + "]"
    if isinstance(v, str):
        return repr(v) if (" " in v or not v) and len(v) < 80 else (v if len(v) < 80 else repr(v[:77] + "..."))
    return str(v)


def _text(b: Any) -> Any:
    return b.decode("latin-1") if isinstance(b, (bytes, bytearray)) else b


def packet_fields(pkt: Packet | None) -> dict[str, Any]:
    """All fields of a packet and its payload layers, as JSON-able values (layers by name)."""
    out: dict[str, Any] = {}
    layer = pkt
    while layer is not None and not isinstance(layer, (Raw, type(None))) and layer.fields_desc:
        for f in layer.fields_desc:
            if f.name not in layer.fields:
                continue  # an absent conditional field
            out[f.name] = _jsonable(layer.getfieldval(f.name))
        layer = layer.payload if layer.payload and not isinstance(layer.payload, Raw) else None
    return out


def _jsonable(v: Any) -> Any:
    if isinstance(v, Packet):
        return packet_fields(v) | ({"_name": v.name} if hasattr(v, "name") else {})
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, (bytes, bytearray)):
        return v.decode("latin-1")
    if isinstance(v, (int, float, str)) or v is None:
        return v
    return str(v)


# ---------------------------------------------------------------------------------------- lanes
_PRIMARY_TYPES = (5, 16, 20, 22, 23, 24, 25)


def _plausible_rtde(buf: bytes, i: int) -> int:
    if len(buf) - i < 3:
        return -1
    n = (buf[i] << 8) | buf[i + 1]
    return n if n >= 3 and buf[i + 2] in d.RTDE_TYPES else 0


def _plausible_primary(buf: bytes, i: int) -> int:
    if len(buf) - i < 5:
        return -1
    n = int.from_bytes(buf[i:i + 4], "big", signed=True)
    return n if 5 <= n <= 1 << 16 and buf[i + 4] in _PRIMARY_TYPES else 0


def _plausible_realtime(buf: bytes, i: int) -> int:
    if len(buf) - i < 4:
        return -1
    n = int.from_bytes(buf[i:i + 4], "big", signed=True)
    return n if 812 <= n <= 4096 and (n - 4) % 8 == 0 else 0


class Lane:
    """Framing of one direction, with re-synchronisation after holes."""

    def __init__(self, make: Callable[[], framing.Framer], fixed: int = 0,
                 plausible: Callable[[bytes, int], int] | None = None, lines: bool = False) -> None:
        self.make, self.fixed, self.plausible, self.lines = make, fixed, plausible, lines
        self.framer = make()
        self.pos = 0  # bytes of the stream so far (holes included)
        self.hunt: bytes | None = None  # bytes searched for a boundary after a hole
        self.skipped = 0
        self.pending_gap = 0  # bytes lost before the next message this lane gives

    def feed(self, data: bytes, gap: int) -> list[bytes]:
        if gap:
            self.pos += gap
            self.pending_gap += gap
            self._resync()
        start = self.pos
        self.pos += len(data)
        if self.hunt is not None:
            return self._hunt(data)
        if self.fixed and self._skip_to_boundary:
            k = (-start) % self.fixed
            self._skip_to_boundary = False
            self.skipped += min(k, len(data))
            data = data[k:]
        return self._check(self.framer.split(data))

    _skip_to_boundary = False

    def _resync(self) -> None:
        self.framer = self.make()
        if self.fixed:
            self._skip_to_boundary = True
        elif self.plausible is not None or self.lines:
            self.hunt = b""

    def _check(self, msgs: list[bytes]) -> list[bytes]:
        if self.plausible is None:
            return msgs
        for k, m in enumerate(msgs):
            if self.plausible(m, 0) != len(m):  # the framer lost the boundaries
                self.framer = self.make()
                self.hunt = b""
                return msgs[:k] + self._hunt(m[1:] + b"".join(msgs[k + 1:]))
        return msgs

    def _hunt(self, data: bytes) -> list[bytes]:
        buf = (self.hunt or b"") + data
        if self.lines:
            i = buf.find(b"\n")
            if i < 0:
                self.hunt = buf[-HUNT_LIMIT:]
                return []
            self.hunt = None
            self.skipped += i + 1
            return self.framer.split(buf[i + 1:])
        assert self.plausible is not None
        i = 0
        while i < len(buf):
            n = self.plausible(buf, i)
            if n < 0:
                break  # need more bytes
            if n > 0:
                if i + n == len(buf):
                    break  # might be it: decide with the next bytes
                if i + n < len(buf):
                    m = self.plausible(buf, i + n)
                    if m < 0:
                        break
                    if m > 0:
                        self.hunt = None
                        self.skipped += i
                        return self._check(self.framer.split(buf[i:]))
                else:
                    break
            i += 1
        self.skipped += i
        buf = buf[i:]
        if len(buf) > HUNT_LIMIT:
            self.skipped += len(buf) - HUNT_LIMIT
            buf = buf[-HUNT_LIMIT:]
        self.hunt = buf
        return []


def _lanes(channel: str) -> tuple[Lane, Lane]:
    """(to robot, from robot) lanes of a channel."""
    if channel == "dashboard":
        return Lane(framing.Lines, lines=True), Lane(framing.Lines, lines=True)
    if channel == "rtde":
        return (Lane(framing.rtde, plausible=_plausible_rtde),
                Lane(framing.rtde, plausible=_plausible_rtde))
    if channel in SCRIPT_CHANNELS:
        back = (Lane(framing.realtime, plausible=_plausible_realtime) if channel.startswith("realtime")
                else Lane(framing.primary, plausible=_plausible_primary))
        return Lane(framing.Lines, lines=True), back
    sizes = {"urcl.reverse": (32, 0), "urcl.trajectory": (84, 4), "urcl.script_command": (112, 4),
             "urhil.command": (32, 0), "urhil.trajectory": (56, 8), "urhil.script": (32, 4)}
    if channel in sizes:
        a, b = sizes[channel]
        return (Lane(lambda: framing.Fixed(a), fixed=a),
                Lane(lambda: framing.Fixed(b), fixed=b) if b else Lane(framing.Framer))
    if channel in ("urcl.script_sender", "urhil.program"):
        return Lane(framing.Lines, lines=True), Lane(framing.Lines, lines=True)
    return Lane(framing.Framer), Lane(framing.Framer)


# ---------------------------------------------------------------------------------------- sessions
Out = list[tuple[str, dict[str, Any], Packet | None, str]]  # (type, summary, packet, note)


class Session:
    def feed(self, to_robot: bool, msg: bytes) -> Out:
        return [("raw", {"bytes": len(msg), "head": msg[:16].hex()}, None, "")]


def _names(b: bytes) -> tuple[str, ...]:
    return tuple(x.strip() for x in b.decode("latin-1").split(",") if x.strip())


class RTDESession(Session):
    """RTDE: tracks the protocol version and the recipes of one connection."""

    def __init__(self) -> None:
        self.protocol = 1
        self.asked_version: list[int] = []
        self.asked_outputs: list[tuple[str, ...]] = []
        self.asked_inputs: list[tuple[str, ...]] = []
        self.outputs: dict[int, tuple[tuple[str, ...], tuple[str, ...]]] = {}
        self.output_v1: tuple[tuple[str, ...], tuple[str, ...]] | None = None
        self.inputs: dict[int, tuple[tuple[str, ...], tuple[str, ...]]] = {}

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        cls = d.RTDEToRobot if to_robot else d.RTDEFromRobot
        t = chr(msg[2]) if len(msg) > 2 else "?"
        body = msg[3:]
        name = d.RTDE_TYPES.get(msg[2], "UNKNOWN") if len(msg) > 2 else "TRUNCATED"
        kind = f"{t} {name}" + ("" if to_robot or t not in "VvOISP" else " reply")
        if to_robot:
            return self._request(t, kind, cls, msg, body)
        return self._reply(t, kind, cls, msg, body)

    def _request(self, t: str, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        if t == "V":
            p = cls(msg)
            v = p.protocol_version if p.haslayer(d.RTDERequestProtocolVersion) else None
            self.asked_version.append(v if v is not None else 0)
            return [(kind, {"protocol_version": v}, p, "")]
        if t == "O":
            if self.protocol >= 2 or self._looks_v2(body):
                p = d.RTDEToRobot(msg[:3]) / d.RTDESetupOutputs(body)
                names = _names(p[d.RTDESetupOutputs].variables)
                summary = {"frequency": p[d.RTDESetupOutputs].output_frequency, "variables": list(names)}
            else:
                p = d.RTDEToRobot(msg[:3]) / d.RTDESetupOutputsV1(body)
                names = _names(body)
                summary = {"variables": list(names)}
            self.asked_outputs.append(names)
            return [(kind, summary, p, "")]
        if t == "I":
            p = cls(msg)
            names = _names(body)
            self.asked_inputs.append(names)
            return [(kind, {"variables": list(names)}, p, "")]
        if t == "U":
            rid = body[0] if body else -1
            recipe = self.inputs.get(rid)
            return [self._data(kind, msg, recipe, True, rid)]
        if t == "M":
            p = cls(msg)
            return [(kind, _text_summary(p), p, "")]
        p = cls(msg)
        return [(kind, {}, p, "")]

    @staticmethod
    def _looks_v2(body: bytes) -> bool:
        if len(body) < 8:
            return False
        f = _F64.unpack_from(body)[0]
        return 0.0 < f <= 10000.0

    def _reply(self, t: str, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:  # noqa: C901 - to split (#11)
        if t == "V":
            p = cls(msg)
            ok = body[:1] == b"\x01"
            asked = self.asked_version.pop(0) if self.asked_version else None
            if ok and asked:
                self.protocol = asked
            return [(kind, {"accepted": int(ok), "protocol": self.protocol}, p, "")]
        if t == "v":
            p = cls(msg)
            if p.haslayer(d.RTDEURControlVersion):
                v = p[d.RTDEURControlVersion]
                return [(kind, {"version": f"{v.major}.{v.minor}.{v.bugfix}.{v.build_number}"}, p, "")]
            return [(kind, {}, p, "")]
        if t == "O":
            names = self.asked_outputs.pop(0) if self.asked_outputs else ()
            if self.protocol >= 2:
                p = cls(msg)
                rid, types = (body[0] if body else 0), _names(body[1:])
                if len(types) == len(names):
                    self.outputs[rid] = (names, types)
            else:
                p = d.RTDEFromRobot(msg[:3]) / d.RTDESetupOutputsReplyV1(body)
                rid, types = None, _names(body)
                if len(types) == len(names):
                    self.output_v1 = (names, types)
            return [(kind, {"recipe_id": rid, "types": list(types)}, p, _not_found(names, types))]
        if t == "I":
            names = self.asked_inputs.pop(0) if self.asked_inputs else ()
            p = cls(msg)
            rid, types = (body[0] if body else 0), _names(body[1:])
            if rid and len(types) == len(names) and not {"NOT_FOUND", "IN_USE"} & set(types):
                self.inputs[rid] = (names, types)
            return [(kind, {"recipe_id": rid, "types": list(types)}, p, _not_found(names, types))]
        if t == "U":
            if self.protocol >= 2:
                rid = body[0] if body else -1
                return [self._data(kind, msg, self.outputs.get(rid), True, rid)]
            return [self._data(kind, msg, self.output_v1, False, None)]
        if t in "SP":
            p = cls(msg)
            return [(kind, {"accepted": body[0] if body else None}, p, "")]
        if t == "M":
            if self.protocol >= 2:
                p = cls(msg)
            else:
                p = d.RTDEFromRobot(msg[:3]) / d.RTDETextMessageV1(body)
            return [(kind, _text_summary(p), p, "")]
        return [(kind, {}, cls(msg), "")]

    def _data(self, kind: str, msg: bytes, recipe: tuple | None, with_id: bool,
              rid: int | None) -> tuple[str, dict[str, Any], Packet | None, str]:
        if recipe is None:
            p = d.RTDEFromRobot(msg)
            return (kind, {"recipe_id": rid, "bytes": len(msg) - 3}, p, "recipe unknown")
        names, types = recipe
        size = d.recipe_size(types)
        need = (size or 0) + (1 if with_id else 0)
        body = msg[3:]
        if size is None or len(body) != need:
            return (kind, {"recipe_id": rid, "bytes": len(body)}, d.RTDEFromRobot(msg),
                    f"size {len(body)} does not fit the recipe ({need})")
        cls = d.recipe_class(names, types, with_id)
        p = d.RTDEFromRobot(msg[:3]) / cls(body)
        rec = p[cls]
        summary: dict[str, Any] = {"recipe_id": rid} if with_id else {}
        for n in names:
            summary[n] = rec.getfieldval(d.recipe_field_name(n))
        return (kind, summary, p, "")


def _not_found(names: tuple[str, ...], types: tuple[str, ...]) -> str:
    bad = [f"{n}:{t}" for n, t in zip(names, types, strict=False) if t in ("NOT_FOUND", "IN_USE")]
    return ", ".join(bad)


def _text_summary(p: Packet) -> dict[str, Any]:
    for cls in (d.RTDETextMessage, d.RTDETextMessageV1):
        if p.haslayer(cls):
            m = p[cls]
            out = {"message": _text(m.message), "level": d.RTDE_LEVELS.get(m.warning_level, m.warning_level)}
            if cls is d.RTDETextMessage:
                out["source"] = _text(m.source)
            return out
    return {}


class PrimarySession(Session):
    def feed(self, to_robot: bool, msg: bytes) -> Out:
        p = d.URPrimary(msg)
        t = p.type
        if t == 16 and p.haslayer(d.RobotState):
            return [("robot_state", _state_summary(p[d.RobotState]), p, "")]
        if t == 20 and p.haslayer(d.RobotMessage):
            rm = p[d.RobotMessage]
            mt = d.MESSAGE_TYPES.get(rm.message_type, f"message_{rm.message_type}")
            body = rm.payload
            summary: dict[str, Any] = {"source": rm.source}
            if isinstance(body, d.VersionMessage):
                summary = {"project": _text(body.project_name),
                           "version": f"{body.major}.{body.minor}.{body.bugfix}.{body.build_number}",
                           "build_date": _text(body.build_date)}
            elif isinstance(body, d.KeyMessage):
                summary = {"title": _text(body.title), "text": _text(body.text), "code": body.code}
            elif isinstance(body, d.ErrorCodeMessage):
                summary = {"code": f"C{body.code}A{body.argument}",
                           "level": d.REPORT_LEVELS.get(body.report_level, body.report_level),
                           "text": _text(body.text)}
            elif isinstance(body, d.SafetyModeMessage):
                summary = {"safety_mode": d.SAFETY_MODES.get(body.safety_mode, body.safety_mode),
                           "code": f"C{body.code}A{body.argument}"}
            elif isinstance(body, d.RuntimeExceptionMessage):
                summary = {"line": body.line, "column": body.column, "text": _text(body.text)}
            elif isinstance(body, (d.TextMessage, d.ProgramLabelMessage, d.RequestValueMessage)):
                summary = {"text": _text(body.text)}
            elif isinstance(body, d.PopupMessage):
                summary = {"title": _text(body.title), "text": _text(body.text)}
            return [(f"robot_message.{mt}", summary, p, "")]
        return [(d.PRIMARY_TYPES.get(t, f"type_{t}"), {"bytes": len(msg)}, p, "")]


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


class LineSession(Session):
    """Dashboard: commands and reply lines (the first line from the robot is the greeting)."""

    def __init__(self) -> None:
        self.replies = 0

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        p = d.DashboardLine(line=msg)
        text = msg.rstrip(b"\r\n").decode("latin-1")
        if to_robot:
            return [("command", {"line": text}, p, "")]
        self.replies += 1
        first = self.replies == 1 and text.startswith("Connected")
        return [("greeting" if first else "reply", {"line": text}, p, "")]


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
        text = line.decode("latin-1")
        return [("statement", {"text": text}, d.URScriptText(text=msg), "")]

    def _program(self) -> Out:
        text = b"".join(self.block)
        self.block = []
        head = text.split(b"\n", 1)[0].decode("latin-1")
        kind, _, rest = head.partition(" ")
        name = rest.split("(", 1)[0].strip()
        return [(f"program.{kind}", {"name": name, "lines": text.count(b"\n"), "bytes": len(text)},
                 d.URScriptText(text=text), "")]


def _ints_session(to_cls: type[Packet], from_cls: type[Packet] | None,
                  to_summary: Callable[[Packet], dict], kind: str) -> Session:
    class _S(Session):
        def feed(self, to_robot: bool, msg: bytes) -> Out:
            if to_robot:
                p = to_cls(msg)
                return [(kind, to_summary(p), p, "")]
            if from_cls is None:
                return super().feed(False, msg)
            p = from_cls(msg)
            return [("result", packet_fields(p), p, "")]
    return _S()


def _urcl_reverse(p: Packet) -> dict:
    return {"mode": d.URCL_CONTROL_MODES.get(p.control_mode, p.control_mode),
            "read_timeout_ms": p.read_timeout_ms, "values": [v / 1e6 for v in p.values]}


def _urhil_command(p: Packet) -> dict:
    return {"mode": d.URHIL_MODES.get(p.mode, p.mode), "timeout_ms": p.timeout_ms,
            "values": ([v / 1e6 for v in p.values] if p.mode in (2, 3) else list(p.values))}


def session_for(channel: str) -> Session:
    if channel == "rtde":
        return RTDESession()
    if channel == "dashboard":
        return LineSession()
    if channel in SCRIPT_CHANNELS:
        return ScriptSession(RealtimeSession() if channel.startswith("realtime") else PrimarySession())
    if channel == "urcl.reverse":
        return _ints_session(d.URCLReverseMessage, None, _urcl_reverse, "reverse")
    if channel == "urcl.trajectory":
        return _ints_session(d.URCLTrajectoryPoint, d.URCLResult, lambda p: {
            "motion_type": d.URCL_MOTION_TYPES.get(p.motion_type, p.motion_type),
            "target": [v / 1e6 for v in p.block1], "duration": p.duration}, "trajectory_point")
    if channel == "urcl.script_command":
        return _ints_session(d.URCLScriptCommand, d.URCLResult, lambda p: {
            "command": d.URCL_SCRIPT_COMMANDS.get(p.command_code, p.command_code),
            "arguments": [v / 1e6 for v in p.arguments[:6]]}, "script_command")
    if channel == "urhil.command":
        return _ints_session(d.UrhilCommand, None, _urhil_command, "command")
    if channel == "urhil.trajectory":
        return _ints_session(d.UrhilTrajectoryPoint, d.UrhilTrajectoryResult, lambda p: {
            "trajectory_id": p.trajectory_id, "time": p.time_us / 1e6,
            "q": [v / 1e6 for v in p.q]}, "trajectory_point")
    if channel == "urhil.script":
        return _ints_session(d.UrhilScriptCommand, d.UrhilScriptAck, lambda p: {
            "code": d.URHIL_SCRIPT_COMMANDS.get(p.code, p.code), "sequence": p.sequence,
            "arguments": [v / 1e6 for v in p.arguments]}, "script_command")
    if channel in ("urcl.script_sender", "urhil.program"):
        return _TextExchange()
    return Session()


class _TextExchange(Session):
    """Program requests (robot -> PC ``request_program``) and the program text sent back."""

    def __init__(self) -> None:
        self.script = ScriptSession()

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        if not to_robot:
            return [("line", {"line": msg.rstrip(b"\r\n").decode("latin-1")}, d.DashboardLine(line=msg), "")]
        return self.script.feed(True, msg)


# ---------------------------------------------------------------------------------------- channels
def _ep(a: tuple[str, int]) -> str:
    return f"{a[0]}:{a[1]}" if ":" not in a[0] else f"[{a[0]}]:{a[1]}"


def load_sidecar(pcap: str | Path) -> dict[str, Any] | None:
    p = Path(str(pcap) + ".json")
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format", "").startswith("urhil-capture/") else None


def _sidecar_channels(side: dict[str, Any] | None) -> dict[frozenset, tuple[str, bool]]:
    out: dict[frozenset, tuple[str, bool]] = {}
    for s in (side or {}).get("streams", []):
        try:
            arm, peer = (str(s["arm"][0]), int(s["arm"][1])), (str(s["peer"][0]), int(s["peer"][1]))
        except (KeyError, IndexError, TypeError, ValueError):
            continue
        ch = str(s.get("channel", ""))
        if ch.startswith("socket:"):
            ch = SOCKET_NAMES.get(ch[7:], ch)
        out[frozenset((arm, peer))] = (ch, arm)  # type: ignore[assignment]
    return out


def _ur_channel(port: int) -> str | None:
    for k in range(10):
        ch = UR_PORT_CHANNELS.get(port - 100 * k)
        if ch is not None:
            return ch
    return None


def detect_flavour(conns: list[Connection]) -> str:
    """urhil or urcl, from the socket names in the URScript the capture carries."""
    for c in conns:
        if _ur_channel(c.server[1]) in SCRIPT_CHANNELS:
            text = b"".join(ch.data for ch in c.chunks[True])
            if b"urhil_cmd" in text or b"urhil_traj" in text:
                return "urhil"
            if b"reverse_socket" in text or b"trajectory_socket" in text:
                return "urcl"
    for c in conns:  # urhil's program port is the 4th: the robot asks for its program there
        if (c.server[1] - 50001) % 4 == 3 and b"request_program" in b"".join(
                ch.data for ch in c.chunks[True][:2]):
            return "urhil"
    return "urcl"


def channel_of(c: Connection, flavour: str, overrides: dict[int, str],
               side: dict[frozenset, tuple[str, Any]]) -> tuple[str, tuple[str, int]]:
    """(channel, robot address) of a connection."""
    hit = side.get(frozenset((c.client, c.server)))
    if hit is not None:
        return hit[0], hit[1]
    for port, robot in ((c.server[1], c.server), (c.client[1], c.client)):
        if port in overrides:
            ch = overrides[port]
            return ch, (robot if not ch.startswith(REVERSE_PREFIXES) else
                        (c.client if robot == c.server else c.server))
    found = _ur_channel(c.server[1])
    if found is None and c.saw_syn is False:
        alt = _ur_channel(c.client[1])
        if alt is not None:  # no SYN: the first sender was the robot
            c.client, c.server = c.server, c.client
            c.chunks = {True: c.chunks[False], False: c.chunks[True]}
            return alt, c.server
    if found is not None:
        return found, c.server
    port = c.server[1]
    if 50001 <= port <= 50001 + 4 * 8:
        if flavour == "urhil":
            return URHIL_ROLES[(port - 50001) % 4], c.client
        if port in URCL_BY_PORT:
            return URCL_BY_PORT[port], c.client
    return "raw", c.server


# ---------------------------------------------------------------------------------------- decode
@dataclass
class Decoded:
    messages: list[Message]
    connections: list[dict[str, Any]]
    t0: float


def decode_file(path: str | Path, reverse: str = "auto", ports: dict[int, str] | None = None,
                channels: Iterable[str] | None = None) -> Decoded:
    side_raw = load_sidecar(path)
    conns = collect_streams(read_packets(path))
    return decode_connections(conns, reverse=reverse, ports=ports, channels=channels,
                              sidecar=side_raw)


def decode_connections(conns: list[Connection], reverse: str = "auto",
                       ports: dict[int, str] | None = None, channels: Iterable[str] | None = None,
                       sidecar: dict[str, Any] | None = None) -> Decoded:
    side = _sidecar_channels(sidecar)
    flavour = detect_flavour(conns) if reverse == "auto" else reverse
    marks = (sidecar or {}).get("controller_time") or []
    mark_frames = [int(m[0]) for m in marks]
    want = [w for w in (channels or []) if w]
    messages: list[Message] = []
    infos: list[dict[str, Any]] = []
    t0 = min((ch.time for c in conns for up in (True, False) for ch in c.chunks[up][:1]),
             default=0.0)
    for c in conns:
        channel, robot = channel_of(c, flavour, ports or {}, side)
        robot_is_client = robot == c.client
        infos.append({"client": _ep(c.client), "server": _ep(c.server), "channel": channel,
                      "retransmitted": c.retransmitted, "out_of_order": c.out_of_order,
                      "bytes_up": sum(len(x.data) for x in c.chunks[True]),
                      "bytes_down": sum(len(x.data) for x in c.chunks[False])})
        if want and not any(channel == w or channel.startswith(w + ".") or channel.startswith(w)
                            for w in want):
            continue
        to_lane, from_lane = _lanes(channel)
        session = session_for(channel)
        # Both directions in frame order: replies must meet the requests before them.
        items: list[tuple[int, int, bool, Chunk]] = []
        for up in (True, False):
            to_robot = up != robot_is_client  # client -> server is "to robot" unless the robot is the client
            for i, ch in enumerate(c.chunks[up]):
                items.append((ch.frame, i, to_robot, ch))
        items.sort(key=lambda x: (x[0], x[1]))
        for frame, _i, to_robot, ch in items:
            lane = to_lane if to_robot else from_lane
            msgs = lane.feed(ch.data, ch.gap)
            gap = lane.pending_gap if msgs else 0
            if msgs:
                lane.pending_gap = 0
            pc = c.server if robot_is_client else c.client
            src, dst = (pc, robot) if to_robot else (robot, pc)
            for m in msgs:
                try:
                    outs = session.feed(to_robot, m)
                except Exception as e:
                    outs = [("undecodable", {"bytes": len(m)}, None, f"{type(e).__name__}: {e}")]
                for kind, summary, pkt, note in outs:
                    ctrl = None
                    if mark_frames:
                        k = bisect.bisect_right(mark_frames, frame) - 1
                        ctrl = float(marks[k][1]) if k >= 0 else None
                    raw = bytes(pkt.text) if isinstance(pkt, d.URScriptText) else m
                    messages.append(Message(frame, ch.time, _ep(src), _ep(dst), channel, to_robot,
                                            kind, summary, len(raw), pkt, ctrl, gap, note, raw=raw))
                    gap = 0
    messages.sort(key=lambda m: m.frame)
    return Decoded(messages, infos, t0)


def message_json(m: Message, full: bool = False) -> dict[str, Any]:
    out = m.as_json()
    if full:
        out["fields"] = packet_fields(m.packet)
    return out
