"""Decoding one captured RTDE connection: its setup exchange, then its data packages.

A data package means nothing without its recipe, so the session follows the handshake as the two
ends did: the protocol version a V request asked for becomes the connection's once the reply
accepts it (it decides the O, U and M layouts), each O / I request's variable names wait for the
reply that gives their types and recipe id, and a U package is decoded with the recipe it names
(protocol 1: the one output recipe). Requests and replies pair up in order, as RTDE answers them.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

from scapy.packet import Packet
from urhil.emulator.capture import dissect as d
from urhil.emulator.capture.sessions import Out, OutItem, Session, text
from urhil.models.rtde import IN_USE, NOT_FOUND

_F64 = struct.Struct(">d")
Recipe = tuple[tuple[str, ...], tuple[str, ...]]  # (names, types)


def _names(b: bytes) -> tuple[str, ...]:
    return tuple(x.strip() for x in b.decode("latin-1").split(",") if x.strip())


def _not_found(names: tuple[str, ...], types: tuple[str, ...]) -> str:
    bad = [f"{n}:{t}" for n, t in zip(names, types, strict=False) if t in (NOT_FOUND, IN_USE)]
    return ", ".join(bad)


def _text_summary(p: Packet) -> dict[str, Any]:
    for cls in (d.RTDETextMessage, d.RTDETextMessageV1):
        if p.haslayer(cls):
            m = p[cls]
            out = {"message": text(m.message), "level": d.RTDE_LEVELS.get(m.warning_level, m.warning_level)}
            if cls is d.RTDETextMessage:
                out["source"] = text(m.source)
            return out
    return {}


def _looks_v2(body: bytes) -> bool:
    """An O request whose first 8 bytes are a plausible frequency: protocol 2 (when V was not seen)."""
    if len(body) < 8:
        return False
    f = _F64.unpack_from(body)[0]
    return 0.0 < f <= 10000.0


class RTDESession(Session):
    """RTDE: tracks the protocol version and the recipes of one connection."""

    def __init__(self) -> None:
        self.protocol = 1
        self.asked_version: list[int] = []
        self.asked_outputs: list[tuple[str, ...]] = []
        self.asked_inputs: list[tuple[str, ...]] = []
        self.outputs: dict[int, Recipe] = {}
        self.output_v1: Recipe | None = None
        self.inputs: dict[int, Recipe] = {}
        Handler = Callable[[str, type[Packet], bytes, bytes], Out]
        self._requests: dict[str, Handler] = {"V": self._version_request, "O": self._setup_outputs,
                                              "I": self._setup_inputs, "U": self._input_data,
                                              "M": self._text}
        self._replies: dict[str, Handler] = {"V": self._version_reply, "v": self._controller_version,
                                             "O": self._outputs_reply, "I": self._inputs_reply,
                                             "U": self._output_data, "S": self._accepted, "P": self._accepted,
                                             "M": self._text}

    def feed(self, to_robot: bool, msg: bytes) -> Out:
        cls = d.RTDEToRobot if to_robot else d.RTDEFromRobot
        t = chr(msg[2]) if len(msg) > 2 else "?"
        name = d.RTDE_TYPES.get(msg[2], "UNKNOWN") if len(msg) > 2 else "TRUNCATED"
        kind = f"{t} {name}" + ("" if to_robot or t not in "VvOISP" else " reply")
        handler = (self._requests if to_robot else self._replies).get(t, self._plain)
        return handler(kind, cls, msg, msg[3:])

    # -- requests (PC -> robot) ------------------------------------------------------------------

    def _plain(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        return [(kind, {}, cls(msg), "")]

    def _version_request(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        p = cls(msg)
        v = p.protocol_version if p.haslayer(d.RTDERequestProtocolVersion) else None
        self.asked_version.append(v if v is not None else 0)
        return [(kind, {"protocol_version": v}, p, "")]

    def _setup_outputs(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        if self.protocol >= 2 or _looks_v2(body):
            p = d.RTDEToRobot(msg[:3]) / d.RTDESetupOutputs(body)
            names = _names(p[d.RTDESetupOutputs].variables)
            summary = {"frequency": p[d.RTDESetupOutputs].output_frequency, "variables": list(names)}
        else:
            p = d.RTDEToRobot(msg[:3]) / d.RTDESetupOutputsV1(body)
            names = _names(body)
            summary = {"variables": list(names)}
        self.asked_outputs.append(names)
        return [(kind, summary, p, "")]

    def _setup_inputs(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        names = _names(body)
        self.asked_inputs.append(names)
        return [(kind, {"variables": list(names)}, cls(msg), "")]

    def _input_data(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        rid = body[0] if body else -1
        return [self._data(kind, msg, self.inputs.get(rid), True, rid)]

    def _text(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        p = cls(msg) if self.protocol >= 2 or cls is d.RTDEToRobot else (
            d.RTDEFromRobot(msg[:3]) / d.RTDETextMessageV1(body))
        return [(kind, _text_summary(p), p, "")]

    # -- replies (robot -> PC) -------------------------------------------------------------------

    def _version_reply(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        ok = body[:1] == b"\x01"
        asked = self.asked_version.pop(0) if self.asked_version else None
        if ok and asked:
            self.protocol = asked
        return [(kind, {"accepted": int(ok), "protocol": self.protocol}, cls(msg), "")]

    def _controller_version(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        p = cls(msg)
        if not p.haslayer(d.RTDEURControlVersion):
            return [(kind, {}, p, "")]
        v = p[d.RTDEURControlVersion]
        return [(kind, {"version": f"{v.major}.{v.minor}.{v.bugfix}.{v.build_number}"}, p, "")]

    def _outputs_reply(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        names = self.asked_outputs.pop(0) if self.asked_outputs else ()
        if self.protocol >= 2:
            p = cls(msg)
            rid: int | None = body[0] if body else 0
            types = _names(body[1:])
            if len(types) == len(names):
                self.outputs[rid or 0] = (names, types)
        else:  # protocol 1: no recipe id, one output recipe
            p = d.RTDEFromRobot(msg[:3]) / d.RTDESetupOutputsReplyV1(body)
            rid, types = None, _names(body)
            if len(types) == len(names):
                self.output_v1 = (names, types)
        return [(kind, {"recipe_id": rid, "types": list(types)}, p, _not_found(names, types))]

    def _inputs_reply(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        names = self.asked_inputs.pop(0) if self.asked_inputs else ()
        rid, types = (body[0] if body else 0), _names(body[1:])
        if rid and len(types) == len(names) and not {NOT_FOUND, IN_USE} & set(types):
            self.inputs[rid] = (names, types)
        return [(kind, {"recipe_id": rid, "types": list(types)}, cls(msg), _not_found(names, types))]

    def _output_data(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        if self.protocol >= 2:
            rid = body[0] if body else -1
            return [self._data(kind, msg, self.outputs.get(rid), True, rid)]
        return [self._data(kind, msg, self.output_v1, False, None)]

    def _accepted(self, kind: str, cls: type[Packet], msg: bytes, body: bytes) -> Out:
        return [(kind, {"accepted": body[0] if body else None}, cls(msg), "")]

    # -- data packages ---------------------------------------------------------------------------

    def _data(self, kind: str, msg: bytes, recipe: Recipe | None, with_id: bool, rid: int | None) -> OutItem:
        if recipe is None:
            return (kind, {"recipe_id": rid, "bytes": len(msg) - 3}, d.RTDEFromRobot(msg), "recipe unknown")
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
