"""Traffic-log records -> a standard pcap file (Ethernet, IPv4, TCP), plus a JSON sidecar.

Theory of operation
-------------------
The transports recorded payload chunks, not packets; this module dresses them as the TCP
segments a capture on the wire would have shown, so Wireshark, tshark and scapy reassemble the
streams: real addresses and ports of both ends, a SYN / SYN-ACK / ACK when the stream's start
was recorded, one segment per chunk (cut so a whole frame stays within 65535 bytes), sequence
numbers ``ISN + 1 + offset`` per direction, the acknowledgement of what the other side had sent
by then, FIN or RST when a side closed (and the other side's FIN after it: the arm closed its
socket, the kernel finished the exchange). Records lost from the ring show as a sequence gap,
as bytes missing from a real capture would. Checksums are computed (RFC 1071).

Timestamps are the wall clock (``timebase="wall"``) or the arm's controller time
(``"controller"``), in nanoseconds (pcap magic ``a1b23c4d``). The sidecar ``<file>.json`` names
the channel of every stream (a program socket's port says nothing about its protocol) and maps
frame numbers to controller time; ``urhil capture decode`` reads it when it is there.
"""

from __future__ import annotations

import hashlib
import json
import socket
import struct
import sys
from array import array
from collections.abc import Iterable
from pathlib import Path
from typing import BinaryIO

from urhil.emulator.capture.recorder import DATA, FIN, IN, OPEN, OUT, RST, Record, Stream

LINKTYPE_ETHERNET = 1
PCAP_MAGIC_NS = 0xA1B23C4D
MAX_SEGMENT = 65535 - 54  # a whole frame within 65535 bytes (scapy's reader cuts longer ones)
SIDECAR_FORMAT = "urhil-capture/1"

_GLOBAL = struct.Struct("<IHHiIII")
_RECORD = struct.Struct("<IIII")
_ETH = struct.Struct("!6s6sH")
_IP = struct.Struct("!BBHHHBBH4s4s")
_TCP = struct.Struct("!HHIIBBHHH")
_PSEUDO = struct.Struct("!4s4sBBH")
F_FIN, F_SYN, F_RST, F_PSH, F_ACK = 0x01, 0x02, 0x04, 0x08, 0x10
_SWAP = sys.byteorder == "little"


def checksum(*parts: bytes) -> int:
    """Internet checksum of the concatenation (every part but the last has an even length)."""
    total = 0
    for p in parts:
        if len(p) % 2:
            p = p + b"\0"
        total += sum(array("H", p))
    while total >> 16:
        total = (total & 0xFFFF) + (total >> 16)
    total = ~total & 0xFFFF
    return ((total >> 8) | ((total & 0xFF) << 8)) if _SWAP else total


def _mac(ip: bytes) -> bytes:
    return b"\x02\x00" + ip  # locally administered, derived from the address


def _isn(s: Stream, direction: int) -> int:
    h = hashlib.blake2s(f"{s.sid}|{s.arm_addr}|{s.peer_addr}|{direction}".encode(), digest_size=4)
    return int.from_bytes(h.digest(), "big")


class _Flow:
    """Sequence state of one stream while its records are written."""

    __slots__ = ("s", "ip", "port", "isn", "fin", "ip_id", "handshake")

    def __init__(self, s: Stream) -> None:
        self.s = s
        arm_ip, peer_ip = socket.inet_aton(s.arm_addr[0]), socket.inet_aton(s.peer_addr[0])
        # per direction (IN = peer -> arm, OUT = arm -> peer): source address and port
        self.ip = {IN: (peer_ip, arm_ip), OUT: (arm_ip, peer_ip)}
        self.port = {IN: (s.peer_addr[1], s.arm_addr[1]), OUT: (s.arm_addr[1], s.peer_addr[1])}
        self.isn = {IN: _isn(s, IN), OUT: _isn(s, OUT)}
        self.fin = {IN: False, OUT: False}
        self.ip_id = {IN: 0, OUT: 0}
        self.handshake = False

    def seq(self, d: int, offset: int) -> int:
        return (self.isn[d] + 1 + offset) & 0xFFFFFFFF

    def ack(self, d: int, peer_offset: int) -> int:
        o = 1 - d
        return (self.isn[o] + 1 + peer_offset + self.fin[o]) & 0xFFFFFFFF

    def frame(self, d: int, seq: int, ack: int, flags: int, payload: bytes = b"") -> bytes:
        src, dst = self.ip[d]
        sport, dport = self.port[d]
        tcp = _TCP.pack(sport, dport, seq, ack, 5 << 4, flags, 65535, 0, 0)
        csum = checksum(_PSEUDO.pack(src, dst, 0, 6, len(tcp) + len(payload)), tcp, payload)
        tcp = tcp[:16] + struct.pack("!H", csum) + tcp[18:]
        self.ip_id[d] = (self.ip_id[d] + 1) & 0xFFFF
        ip = _IP.pack(0x45, 0, 40 + len(payload), self.ip_id[d], 0x4000, 64, 6, 0, src, dst)
        ip = ip[:10] + struct.pack("!H", checksum(ip)) + ip[12:]
        return _ETH.pack(_mac(dst), _mac(src), 0x0800) + ip + tcp + payload


class PcapWriter:
    """Writes records of one arm; ``frames`` counts what was written (Wireshark numbering)."""

    def __init__(self, out: BinaryIO, timebase: str = "wall") -> None:
        if timebase not in ("wall", "controller"):
            raise ValueError(f"timebase is wall or controller, got {timebase!r}")
        self.out = out
        self.timebase = timebase
        self.frames = 0
        self.flows: dict[int, _Flow] = {}
        self.ctrl_marks: list[tuple[int, float]] = []  # (first frame, controller time) changes
        out.write(_GLOBAL.pack(PCAP_MAGIC_NS, 2, 4, 0, 0, 262144, LINKTYPE_ETHERNET))

    def _emit(self, t_wall: float, t_ctrl: float, frame: bytes) -> None:
        t = t_wall if self.timebase == "wall" else t_ctrl
        ns = int(round(t * 1e9))
        sec, nsec = divmod(max(ns, 0), 1_000_000_000)
        self.out.write(_RECORD.pack(sec & 0xFFFFFFFF, nsec, len(frame), len(frame)))
        self.out.write(frame)
        self.frames += 1
        if not self.ctrl_marks or self.ctrl_marks[-1][1] != t_ctrl:
            self.ctrl_marks.append((self.frames, t_ctrl))

    def write(self, records: Iterable[Record]) -> None:
        for _serial, wall, ctrl, s, kind, d, offset, peer_offset, data in records:
            f = self.flows.get(s.sid)
            if f is None:
                f = self.flows[s.sid] = _Flow(s)
                f.handshake = kind == OPEN and s.fresh
            if kind == OPEN:
                if f.handshake:
                    c = OUT if not s.arm_is_server else IN  # the side that connected
                    self._emit(wall, ctrl, f.frame(c, f.isn[c], 0, F_SYN))
                    self._emit(wall, ctrl, f.frame(1 - c, f.isn[1 - c], f.seq(c, 0), F_SYN | F_ACK))
                    self._emit(wall, ctrl, f.frame(c, f.seq(c, 0), f.seq(1 - c, 0), F_ACK))
            elif kind == DATA:
                ack = f.ack(d, peer_offset)
                for i in range(0, len(data), MAX_SEGMENT):
                    piece = data[i:i + MAX_SEGMENT]
                    self._emit(wall, ctrl, f.frame(d, f.seq(d, offset + i), ack, F_PSH | F_ACK, piece))
            elif kind == FIN:
                if not f.fin[d]:
                    self._emit(wall, ctrl, f.frame(d, f.seq(d, offset), f.ack(d, peer_offset),
                                                   F_FIN | F_ACK))
                    f.fin[d] = True
                    if f.fin[1 - d]:  # the last ACK of the close
                        o = 1 - d
                        self._emit(wall, ctrl, f.frame(o, f.seq(o, peer_offset + 1),
                                                       f.ack(o, offset), F_ACK))
            elif kind == RST:
                self._emit(wall, ctrl, f.frame(d, f.seq(d, offset + f.fin[d]), f.ack(d, peer_offset),
                                               F_RST | F_ACK))
                f.fin[IN] = f.fin[OUT] = True  # nothing follows a reset

    def finish(self, last_wall: float, last_ctrl: float) -> None:
        """The other side's FIN (and the last ACK) of streams one side closed."""
        for f in self.flows.values():
            if f.fin[IN] == f.fin[OUT]:
                continue
            d = IN if f.fin[OUT] else OUT  # the side that has not closed yet
            offs = f.s.offsets
            self._emit(last_wall, last_ctrl, f.frame(d, f.seq(d, offs[d]), f.ack(d, offs[1 - d]),
                                                     F_FIN | F_ACK))
            f.fin[d] = True
            self._emit(last_wall, last_ctrl, f.frame(1 - d, f.seq(1 - d, offs[1 - d] + 1),
                                                     f.ack(1 - d, offs[d]), F_ACK))


def write_capture(records: list[Record], path: str | Path, arm: str = "",
                  timebase: str = "wall", dropped: int = 0) -> Path:
    """Write ``path`` (pcap) and ``path + '.json'`` (sidecar); returns the pcap path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as fh:
        w = PcapWriter(fh, timebase)
        w.write(records)
        if records:
            w.finish(records[-1][1], records[-1][2])
    streams = []
    for f in w.flows.values():
        s = f.s
        streams.append({"sid": s.sid, "channel": s.channel, "arm": list(s.arm_addr),
                        "peer": list(s.peer_addr), "arm_is_server": s.arm_is_server})
    side = {"format": SIDECAR_FORMAT, "arm": arm, "timebase": timebase, "frames": w.frames,
            "dropped_records": dropped, "streams": streams,
            "controller_time": [[n, t] for n, t in w.ctrl_marks]}
    Path(str(path) + ".json").write_text(json.dumps(side))
    return path
