"""Real-time interface (port 30003) facts: the packet layout and its size per software version.

As UR's "Client Interface" guide ("Remote Control Via TCP/IP", the real-time client interface)
lists them: ``int32 message size`` followed by doubles only, integral quantities (modes, bit
masks) as doubles holding the integer. Each software generation appended fields to the same
layout, so a version's packet is a prefix of the newest one. The release boundaries of the sizes
are best guesses (the clients read the size field and what fits in it).
"""

from __future__ import annotations

from urhil.models.series import is_e_series

# (name, doubles) in packet order; "internal_*" are UR's and sent as 0.
FIELDS: tuple[tuple[str, int], ...] = (
    ("timestamp", 1), ("q_target", 6), ("qd_target", 6), ("qdd_target", 6), ("i_target", 6),
    ("m_target", 6), ("q_actual", 6), ("qd_actual", 6), ("i_actual", 6), ("i_control", 6),
    ("tool_vector_actual", 6), ("tcp_speed_actual", 6), ("tcp_force", 6), ("tool_vector_target", 6),
    ("tcp_speed_target", 6), ("digital_input_bits", 1), ("motor_temperatures", 6),
    ("controller_timer", 1), ("test_value", 1), ("robot_mode", 1), ("joint_modes", 6),
    ("safety_mode", 1), ("internal_1", 6), ("tool_accelerometer", 3), ("internal_2", 6),
    ("speed_scaling", 1), ("linear_momentum_norm", 1), ("internal_3", 1), ("internal_4", 1),
    ("v_main", 1), ("v_robot", 1), ("i_robot", 1), ("v_actual", 6),
    ("digital_outputs", 1), ("program_state", 1),  # 3.2+
    ("elbow_position", 3), ("elbow_velocity", 3),  # 3.5+
    ("safety_status", 1),  # 3.10+, 5.4+
    ("unused", 3), ("payload_mass", 1), ("payload_cog", 3), ("payload_inertia", 6),  # 5.10+
)
SIZE_FIELD = 4  # the int32 message size
FULL_SIZE = SIZE_FIELD + 8 * sum(n for _name, n in FIELDS)  # 1220
SIZES = (1044, 1060, 1108, 1116, FULL_SIZE)  # every size a version sends


def offset(name: str) -> int:
    """Byte offset of a field from the packet start."""
    at = SIZE_FIELD
    for n, count in FIELDS:
        if n == name:
            return at
        at += 8 * count
    raise KeyError(name)


def packet_size(major: int, minor: int) -> int:
    """Packet size of software ``major.minor``: 1044 bytes for 3.0-3.1, 1060 for 3.2-3.4, 1108 for
    3.5-3.9 and 5.0-5.3, 1116 for 3.10+ and 5.4-5.9, 1220 for 5.10+."""
    v = (major, minor)
    if is_e_series(major):
        return 1108 if v < (5, 4) else 1116 if v < (5, 10) else FULL_SIZE
    if v < (3, 2):
        return 1044
    return 1060 if v < (3, 5) else 1108 if v < (3, 10) else 1116
