"""What one emulated arm shows the outside world, refreshed once per control cycle.

Every protocol codec (RTDE, primary, real-time, dashboard) reads its values from an ``ArmStatus``
and from nothing else, so all channels report the same state for the same cycle. The arm writes
it at the end of each cycle (after physics), on the cell's one thread; codecs only read it.

Units are the controller's: radians, metres, seconds, rotation vectors for orientations, poses
as (x, y, z, rx, ry, rz) in the arm's UR Base frame. Vectors are tuples of Python floats so that
``struct.pack`` takes them without conversion.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from urhil.emulator.arm.enums import ControlMode, JointMode, RobotMode, RuntimeState, SafetyMode
from urhil.emulator.version import SoftwareVersion
from urhil.models.rtde import REGISTERS
from urhil.models.safety import safety_status_bits
from urhil.models.ur_enums import robot_status_bits

Vec6 = tuple[float, float, float, float, float, float]
Vec3 = tuple[float, float, float]
ZERO6: Vec6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass
class Registers:
    """General-purpose RTDE registers, both directions (ints and doubles 0-47, bits 0-127)."""

    input_int: list[int] = field(default_factory=lambda: [0] * REGISTERS)
    input_double: list[float] = field(default_factory=lambda: [0.0] * REGISTERS)
    input_bits: int = 0  # bit n = input_bit_register n, 0 .. BIT_REGISTERS - 1
    output_int: list[int] = field(default_factory=lambda: [0] * REGISTERS)
    output_double: list[float] = field(default_factory=lambda: [0.0] * REGISTERS)
    output_bits: int = 0  # bit n = output_bit_register n, 0 .. BIT_REGISTERS - 1


@dataclass
class IOState:
    """Controller and tool I/O. Digital bit words: 0-7 standard, 8-15 configurable, 16-17 tool."""

    digital_in: int = 0
    digital_out: int = 0
    analog_in: list[float] = field(default_factory=lambda: [0.0, 0.0])  # mA or V
    analog_out: list[float] = field(default_factory=lambda: [0.004, 0.004])  # A or V (4 mA)
    analog_io_types: int = 0  # bits 0-3: AI0, AI1, AO0, AO1 domain; 0 current, 1 voltage
    tool_analog_in: list[float] = field(default_factory=lambda: [0.0, 0.0])
    tool_analog_input_types: int = 0
    tool_output_voltage: int = 0  # 0, 12 or 24 V
    tool_output_current: float = 0.0
    tool_temperature: float = 27.0
    io_current: float = 0.0
    euromap67_input_bits: int = 0
    euromap67_output_bits: int = 0


@dataclass
class ArmStatus:
    # identity
    name: str = "arm"
    version: SoftwareVersion = SoftwareVersion(5, 15, 0, 0)
    robot_type: int = 2  # UR10 (the "e" is not encoded; series = type + major version)
    serial_number: str = "20185500001"
    step_time: float = 0.002  # s, one control cycle

    # time: controller time is tick * step_time, above 40 s at boot as on a booted robot
    tick: int = 0
    time: float = 0.0

    # joints
    q_actual: Vec6 = ZERO6
    qd_actual: Vec6 = ZERO6
    q_target: Vec6 = ZERO6
    qd_target: Vec6 = ZERO6
    qdd_target: Vec6 = ZERO6
    current_actual: Vec6 = ZERO6  # A
    current_target: Vec6 = ZERO6
    current_window: Vec6 = ZERO6
    moment_target: Vec6 = ZERO6  # Nm
    torque_actual: Vec6 = ZERO6  # Nm, servo torque applied in physics
    joint_control_output: Vec6 = ZERO6
    joint_temperatures: Vec6 = (25.0, 25.0, 25.0, 25.0, 25.0, 25.0)
    joint_voltage: Vec6 = ZERO6
    joint_modes: tuple[int, ...] = (int(JointMode.POWER_OFF),) * 6

    # TCP, in the arm's Base frame
    tcp_pose_actual: Vec6 = ZERO6
    tcp_speed_actual: Vec6 = ZERO6
    tcp_force_actual: Vec6 = ZERO6
    tcp_pose_target: Vec6 = ZERO6
    tcp_speed_target: Vec6 = ZERO6
    tcp_offset: Vec6 = ZERO6
    flange_pose_actual: Vec6 = ZERO6
    elbow_position: Vec3 = ZERO3
    elbow_velocity: Vec3 = ZERO3
    tool_accelerometer: Vec3 = (0.0, 0.0, 9.81)
    momentum: float = 0.0
    tcp_force_scalar: float = 0.0

    # payload
    payload_mass: float = 0.0
    payload_cog: Vec3 = ZERO3
    payload_inertia: Vec6 = ZERO6

    # modes
    robot_mode: RobotMode = RobotMode.POWER_OFF
    safety_mode: SafetyMode = SafetyMode.NORMAL  # 1-11 family
    safety_status: SafetyMode = SafetyMode.NORMAL  # extended family (12+)
    control_mode: ControlMode = ControlMode.POSITION
    runtime_state: RuntimeState = RuntimeState.STOPPED
    is_robot_connected: bool = True
    is_real_robot_enabled: bool = True
    is_power_on: bool = False
    is_emergency_stopped: bool = False
    is_protective_stopped: bool = False
    is_program_running: bool = False
    is_program_paused: bool = False
    teach_button_pressed: bool = False
    power_button_pressed: bool = False
    speed_slider: float = 1.0  # target_speed_fraction, 0..1
    speed_scaling: float = 1.0  # trajectory limiter scaling, 0..1
    speed_fraction_limit: float = 1.0
    script_control_line: int = 0
    loaded_program: str | None = None  # dashboard-loaded program path

    # electrical (plausible constants of a powered arm; 0 when powered off)
    main_voltage: float = 48.0
    robot_voltage: float = 0.0
    robot_current: float = 0.0
    masterboard_temperature: float = 31.0

    external_force_torque: Vec6 = ZERO6  # RTDE input, used with ft_rtde_input_enable

    # I/O and registers
    io: IOState = field(default_factory=IOState)
    registers: Registers = field(default_factory=Registers)

    # execution time of the last cycle, ms (RTDE actual_execution_time)
    execution_time_ms: float = 0.0

    @property
    def robot_status_bits(self) -> int:
        return robot_status_bits(self.is_power_on, self.is_program_running, self.teach_button_pressed,
                                 self.power_button_pressed)

    @property
    def safety_status_bits(self) -> int:
        """RTDE safety_status_bits, derived from the safety status."""
        return safety_status_bits(self.safety_status)
