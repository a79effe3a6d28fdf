"""The messages of a capture: reassembled TCP streams -> framed, dissected UR protocol messages.

Theory of operation
-------------------
1. ``streams.collect_streams`` gives every TCP connection with its two in-order byte streams.
2. Each connection gets a channel (``channels.channel_of``): from the emulator's sidecar
   (``<file>.pcap.json``) when there is one, else from the server port, else, for the program
   (reverse) sockets, from the flavour of driver the capture shows.
3. Each direction is framed by a ``lanes.Lane`` with the channel's framer; after a hole in the
   stream the lane re-synchronises on the next message boundary.
4. The messages of both directions of a connection go, in frame order, through the channel's
   session decoder (``sessions``, ``rtde_session``): RTDE learns its recipes from the setup
   requests and replies (O / I) and the negotiated protocol version (V), and decodes data
   packages with them; URScript input is grouped into programs and statements; everything else
   is dissected message by message with the ``dissect`` layers.
5. Each message becomes a ``messages.Message`` (with the controller time of its frame, when the
   sidecar marks it), all connections' messages in frame order.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from urhil.emulator.capture import dissect as d
from urhil.emulator.capture.channels import channel_of, detect_flavour, load_sidecar, sidecar_channels
from urhil.emulator.capture.lanes import SCRIPT_CHANNELS, lanes_for
from urhil.emulator.capture.messages import Message, packet_fields
from urhil.emulator.capture.rtde_session import RTDESession
from urhil.emulator.capture.sessions import (
    REVERSE_SESSIONS,
    LineSession,
    Out,
    PrimarySession,
    RealtimeSession,
    ScriptSession,
    Session,
)
from urhil.emulator.capture.streams import Chunk, Connection, collect_streams, read_packets

__all__ = ["Decoded", "Message", "decode_connections", "decode_file", "message_json", "session_for"]


def session_for(channel: str) -> Session:
    if channel == "rtde":
        return RTDESession()
    if channel == "dashboard":
        return LineSession()
    if channel in SCRIPT_CHANNELS:
        return ScriptSession(RealtimeSession() if channel.startswith("realtime") else PrimarySession())
    make = REVERSE_SESSIONS.get(channel)
    return make() if make is not None else Session()


@dataclass
class Decoded:
    messages: list[Message]
    connections: list[dict[str, Any]]
    t0: float


def _ep(a: tuple[str, int]) -> str:
    return f"{a[0]}:{a[1]}" if ":" not in a[0] else f"[{a[0]}]:{a[1]}"


class _ControllerTime:
    """The controller time of a frame, from the sidecar's (frame, time) marks."""

    def __init__(self, sidecar: dict[str, Any] | None) -> None:
        self.marks = (sidecar or {}).get("controller_time") or []
        self.frames = [int(m[0]) for m in self.marks]

    def at(self, frame: int) -> float | None:
        if not self.frames:
            return None
        k = bisect.bisect_right(self.frames, frame) - 1
        return float(self.marks[k][1]) if k >= 0 else None


def _info(c: Connection, channel: str) -> dict[str, Any]:
    return {"client": _ep(c.client), "server": _ep(c.server), "channel": channel,
            "retransmitted": c.retransmitted, "out_of_order": c.out_of_order,
            "bytes_up": sum(len(x.data) for x in c.chunks[True]),
            "bytes_down": sum(len(x.data) for x in c.chunks[False])}


def _in_frame_order(c: Connection, robot_is_client: bool) -> list[tuple[int, int, bool, Chunk]]:
    """Both directions' chunks as (frame, index, to_robot, chunk), in frame order: replies must
    meet the requests before them."""
    items: list[tuple[int, int, bool, Chunk]] = []
    for up in (True, False):
        to_robot = up != robot_is_client  # client -> server is "to robot" unless the robot is the client
        items += [(ch.frame, i, to_robot, ch) for i, ch in enumerate(c.chunks[up])]
    items.sort(key=lambda x: (x[0], x[1]))
    return items


def _feed(session: Session, to_robot: bool, m: bytes) -> Out:
    try:
        return session.feed(to_robot, m)
    except Exception as e:  # a message no layer fits: say so, and go on with the next one
        return [("undecodable", {"bytes": len(m)}, None, f"{type(e).__name__}: {e}")]


def _decode_connection(c: Connection, channel: str, robot: tuple[str, int],
                       clock: _ControllerTime) -> list[Message]:
    robot_is_client = robot == c.client
    pc = c.server if robot_is_client else c.client
    to_lane, from_lane = lanes_for(channel)
    session = session_for(channel)
    out: list[Message] = []
    for frame, _i, to_robot, ch in _in_frame_order(c, robot_is_client):
        lane = to_lane if to_robot else from_lane
        msgs = lane.feed(ch.data, ch.gap)
        gap = lane.pending_gap if msgs else 0
        if msgs:
            lane.pending_gap = 0
        src, dst = (pc, robot) if to_robot else (robot, pc)
        for m in msgs:
            for kind, summary, pkt, note in _feed(session, to_robot, m):
                raw = bytes(pkt.text) if isinstance(pkt, d.URScriptText) else m
                out.append(Message(frame, ch.time, _ep(src), _ep(dst), channel, to_robot, kind, summary,
                                   len(raw), pkt, clock.at(frame), gap, note, raw=raw))
                gap = 0
    return out


def decode_file(path: str | Path, reverse: str = "auto", ports: dict[int, str] | None = None,
                channels: Iterable[str] | None = None) -> Decoded:
    side_raw = load_sidecar(path)
    conns = collect_streams(read_packets(path))
    return decode_connections(conns, reverse=reverse, ports=ports, channels=channels,
                              sidecar=side_raw)


def decode_connections(conns: list[Connection], reverse: str = "auto",
                       ports: dict[int, str] | None = None, channels: Iterable[str] | None = None,
                       sidecar: dict[str, Any] | None = None) -> Decoded:
    """The messages of these connections; ``channels`` keeps only those whose channel starts with
    one of them (``urcl`` keeps every ur_client_library socket)."""
    side = sidecar_channels(sidecar)
    flavour = detect_flavour(conns) if reverse == "auto" else reverse
    clock = _ControllerTime(sidecar)
    want = [w for w in (channels or []) if w]
    messages: list[Message] = []
    infos: list[dict[str, Any]] = []
    t0 = min((ch.time for c in conns for up in (True, False) for ch in c.chunks[up][:1]),
             default=0.0)
    for c in conns:
        channel, robot = channel_of(c, flavour, ports or {}, side)
        infos.append(_info(c, channel))
        if not want or any(channel.startswith(w) for w in want):
            messages += _decode_connection(c, channel, robot, clock)
    messages.sort(key=lambda m: m.frame)
    return Decoded(messages, infos, t0)


def message_json(m: Message, full: bool = False) -> dict[str, Any]:
    out = m.as_json()
    if full:
        out["fields"] = packet_fields(m.packet)
    return out
