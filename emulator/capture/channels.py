"""Which protocol a captured connection speaks (its channel), and which end is the robot.

In order: the emulator's sidecar (``<file>.pcap.json``) names each stream's channel; else the
server port does (the UR ports, also shifted by the emulator's per-arm port offset of 100); else,
for the program (reverse) sockets a robot program opens to the PC on 50001.., the flavour does:
the urhil driver's or ur_client_library's, named by ``reverse=`` or found in the URScript the
capture carries (the programs name their sockets).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from urhil.emulator.capture import dissect as d
from urhil.emulator.capture.lanes import SCRIPT_CHANNELS
from urhil.emulator.capture.streams import Connection
from urhil.models.ports import SOCKET_PREFIX

UR_PORT_CHANNELS = {v: k for k, v in d.UR_PORTS.items()}
PORT_OFFSET = 100  # the emulator's default port offset between arms sharing one address
SOCKET_NAMES = {"reverse_socket": "urcl.reverse", "trajectory_socket": "urcl.trajectory",
                "script_command_socket": "urcl.script_command", "urhil_cmd": "urhil.command",
                "urhil_traj": "urhil.trajectory", "urhil_script": "urhil.script"}
URCL_BY_PORT = {port: f"urcl.{name}" for name, port in d.URCL_PORTS.items()}
# The urhil driver's four sockets per arm, from the first reverse port on (left 50001-50004, ...).
URHIL_ROLES = ("urhil.command", "urhil.trajectory", "urhil.script", "urhil.program")
REVERSE_BASE = d.URCL_PORTS["reverse"]
REVERSE_ARMS = 8  # arms whose urhil sockets are recognised by port
REVERSE_PREFIXES = ("urcl.", "urhil.", SOCKET_PREFIX)


def load_sidecar(pcap: str | Path) -> dict[str, Any] | None:
    p = Path(str(pcap) + ".json")
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and data.get("format", "").startswith("urhil-capture/") else None


def sidecar_channels(side: dict[str, Any] | None) -> dict[frozenset, tuple[str, bool]]:
    out: dict[frozenset, tuple[str, bool]] = {}
    for s in (side or {}).get("streams", []):
        try:
            arm, peer = (str(s["arm"][0]), int(s["arm"][1])), (str(s["peer"][0]), int(s["peer"][1]))
        except (KeyError, IndexError, TypeError, ValueError):
            continue
        ch = str(s.get("channel", ""))
        if ch.startswith(SOCKET_PREFIX):
            ch = SOCKET_NAMES.get(ch[len(SOCKET_PREFIX):], ch)
        out[frozenset((arm, peer))] = (ch, arm)  # type: ignore[assignment]
    return out


def _ur_channel(port: int) -> str | None:
    for k in range(10):
        ch = UR_PORT_CHANNELS.get(port - PORT_OFFSET * k)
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
        if _urhil_role(c.server[1]) == "urhil.program" and b"request_program" in b"".join(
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
    role = _urhil_role(port)
    if role is not None:
        if flavour == "urhil":
            return role, c.client
        if port in URCL_BY_PORT:
            return URCL_BY_PORT[port], c.client
    return "raw", c.server


def _urhil_role(port: int) -> str | None:
    """The urhil socket a port is by its place after the first reverse port, if it is one."""
    k = port - REVERSE_BASE
    return URHIL_ROLES[k % len(URHIL_ROLES)] if 0 <= k <= len(URHIL_ROLES) * REVERSE_ARMS else None

