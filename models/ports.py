"""The TCP ports of a UR controller and urhil's name for each (the channel of a connection).

Port numbers: UR's client-interface guide ("Remote Control Via TCP/IP": dashboard 29999,
primary 30001, secondary 30002, real-time 30003, RTDE 30004; 30011-30013 are the read-only
twins of 30001-30003, which ignore incoming URScript).
"""

from __future__ import annotations

PORTS: dict[str, int] = {
    "dashboard": 29999,
    "primary": 30001,
    "secondary": 30002,
    "realtime": 30003,
    "rtde": 30004,
    "primary_ro": 30011,
    "secondary_ro": 30012,
    "realtime_ro": 30013,
}
CHANNELS: tuple[str, ...] = tuple(PORTS)
# Spellings users write for a channel (fault specs, conditions, the CLI) -> the channel.
ALIASES: dict[str, str] = {"real-time": "realtime", "real_time": "realtime", "realtime-ro": "realtime_ro",
                           "primary-ro": "primary_ro", "secondary-ro": "secondary_ro"}
# Program sockets (a robot program's socket_open, by its socket name) are channels too: "socket:NAME".
SOCKET_PREFIX = "socket:"


def channel_name(text: str) -> str:
    """The channel a user's spelling names (aliases resolved; unknown names unchanged)."""
    return ALIASES.get(text, text)


def is_channel(name: str) -> bool:
    return name in PORTS or name.startswith(SOCKET_PREFIX)
