"""Dashboard server facts read by both sides: the greeting and the reply texts.

As UR's "Dashboard Server" guides (CB-Series and e-Series) list them: one ``\\n``-terminated command
per line, one reply line per command, in order; the server greets first. A reply ending in ": "
is followed by the command's argument (``load x.urp`` -> ``Loading program: x.urp``).
"""

from __future__ import annotations

from enum import IntEnum

GREETING_HEAD = "Connected"  # what clients check of the greeting
GREETING = f"{GREETING_HEAD}: Universal Robots Dashboard Server"
UNKNOWN = "could not understand"  # the head of the reply to a command the server does not know

# The reply of each command that changes something, when it is done (or, for power, begun).
REPLY_OK: dict[str, str] = {
    "load": "Loading program: ",
    "load installation": "Loading installation: ",
    "play": "Starting program",
    "stop": "Stopped",
    "pause": "Pausing program",
    "quit": "Disconnected",
    "shutdown": "Shutting down",
    "power on": "Powering on",
    "power off": "Powering off",
    "brake release": "Brake releasing",
    "unlock protective stop": "Protective stop releasing",
    "close safety popup": "closing safety popup",
    "restart safety": "Restarting safety",
    "popup": "showing popup",
    "close popup": "closing popup",
    "addToLog": "Added log message",
    "saveLog": "Log saved to disk",
}
FAILED_TO_EXECUTE = "Failed to execute: "  # + the command (play, stop, pause)
FILE_NOT_FOUND = "File not found: "
UNLOCK_REFUSED = ("Cannot unlock protective stop until 5s after occurrence. "
                  "Always inspect cause of protective stop before unlocking")

# Heads of the answers to the state queries (then the enum's name, or the value).
ROBOT_MODE = "Robotmode: "
SAFETY_MODE = "Safetymode: "
SAFETY_STATUS = "Safetystatus: "
PROGRAM_RUNNING = "Program running: "
LOADED_PROGRAM = "Loaded program: "
POLYSCOPE_VERSION = "URSoftware "  # + the version and " (<build date>)"


class ProgramState(IntEnum):
    """The word ``programState`` answers, before the loaded program's file name (values are
    urhil's: the wire carries the name)."""

    STOPPED = 0
    PLAYING = 1
    PAUSED = 2
