"""One decoded message of a capture and its output forms: a text line and JSON.

``Message`` is what ``decode`` gives per framed protocol message: where and when it was seen,
its channel and direction, a short type name and summary, and the scapy packet it dissected to.
``packet_fields`` turns a packet (all its layers) into JSON-able values for ``--full`` output.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from scapy.packet import Packet, Raw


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
