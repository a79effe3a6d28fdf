"""Real-time interface (30003, read-only twin 30013): one fixed-layout packet per control cycle.

Theory of operation
-------------------
The packet is ``int32 size`` followed by doubles only, integral quantities (modes, bit masks) as
doubles holding the integer. Each software generation appended fields to the same layout, so
every version's packet is a prefix of the newest one (``models.realtime`` holds the layout and the
size per version, as UR's "Client Interface" guide lists them). ``RealtimeEncoder`` packs the full
1220-byte layout with one precompiled ``Struct`` (size field set to the version's size) and cuts it
to length; the cell builds it once per cycle and sends the same bytes to every client.

Streaming starts on accept, with no handshake. What a client writes is URScript, framed and
reported exactly as on 30002; 30013 rejects it (see ``primary_session.ScriptInput``).
"""

from __future__ import annotations

import struct

from urhil.emulator.arm.status import ArmStatus
from urhil.emulator.protocols.primary_session import ScriptInput
from urhil.emulator.protocols.script_framing import DEFAULT_MAX_PENDING
from urhil.models.realtime import FIELDS, FULL_SIZE, packet_size
from urhil.models.series import SoftwareVersion

_FULL = struct.Struct(f">i{sum(n for _name, n in FIELDS)}d")
_Z2, _Z3, _Z6 = (0.0,) * 2, (0.0,) * 3, (0.0,) * 6


def realtime_size(version: SoftwareVersion) -> int:
    """Packet size of this software version (the release boundaries are [U])."""
    return packet_size(version.major, version.minor)


class RealtimeEncoder:
    def __init__(self, version: SoftwareVersion) -> None:
        self.size = realtime_size(version)

    def encode(self, s: ArmStatus) -> bytes:
        io = s.io
        packed = _FULL.pack(
            self.size,
            s.time,
            *s.q_target, *s.qd_target, *s.qdd_target, *s.current_target, *s.moment_target,
            *s.q_actual, *s.qd_actual, *s.current_actual, *s.joint_control_output,
            *s.tcp_pose_actual, *s.tcp_speed_actual, *s.tcp_force_actual,
            *s.tcp_pose_target, *s.tcp_speed_target,
            io.digital_in,  # offset 684
            *s.joint_temperatures,
            s.execution_time_ms,  # "controller timer" (unit as RTDE actual_execution_time)
            0.0,  # test value
            s.robot_mode,  # offset 756
            *s.joint_modes,
            s.safety_mode,  # offset 812
            *_Z6, *s.tool_accelerometer, *_Z6,
            s.speed_scaling, s.momentum, *_Z2,  # offset 940
            s.main_voltage, s.robot_voltage, s.robot_current, *s.joint_voltage,
            io.digital_out,  # offset 1044, 3.2+
            s.runtime_state,  # program state
            *s.elbow_position, *s.elbow_velocity,  # 3.5+
            s.safety_status,  # offset 1108, 3.10+/5.4+
            *_Z3, s.payload_mass, *s.payload_cog, *s.payload_inertia,  # 5.10+
        )
        return packed if self.size == FULL_SIZE else packed[:self.size]


_encoders: dict[int, RealtimeEncoder] = {}


def encode_realtime(status: ArmStatus, version: SoftwareVersion) -> bytes:
    size = realtime_size(version)
    enc = _encoders.get(size)
    if enc is None:
        enc = _encoders[size] = RealtimeEncoder(version)
    return enc.encode(status)


class RealtimeSession(ScriptInput):
    """One connection on 30003 (accepts URScript as 30002) or 30013 (``readonly``)."""

    def __init__(self, readonly: bool, max_pending: int = DEFAULT_MAX_PENDING) -> None:
        super().__init__(readonly, max_pending)

    def initial_bytes(self, status: ArmStatus) -> bytes:
        return b""  # no greeting: the first packet is the next cycle's

    def wants_message(self, message_type: int) -> bool:
        return False  # the real-time port carries no robot messages
