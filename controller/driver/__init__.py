"""Production network driver for one UR arm (and the synchronised start of several).

Layers, each protocol sans-IO first (``*_codec.py``: pure bytes <-> events) with a thin socket
and thread layer on top:

* ``rtde`` (over ``rtde_codec``): RTDE client with a receive thread, arrival times, reconnect.
* ``dashboard`` (over ``dashboard_codec``): dashboard requests and the power-up waits.
* ``primary`` (over ``primary_codec``): version, robot state, robot messages; URScript out.
* ``robot_program`` + ``urhil_control.script``: the robot-side control program.
* ``reverse`` (over ``reverse_codec``): the PC-side servers the robot program connects to.
* ``arm``: ``ArmDriver`` combining them; ``start_synchronised`` for several arms.

The controller never imports the emulator: the two meet over TCP only, as on a real cell.
"""

from urhil.controller.driver.arm import DEFAULT_OUTPUTS, ArmDriver, DriverError, start_synchronised
from urhil.controller.driver.dashboard import DashboardClient, DashboardError
from urhil.controller.driver.enums import ProgramState, RobotMode, RuntimeState, SafetyMode
from urhil.controller.driver.primary import PrimaryClient, PrimaryError, ProgramError
from urhil.controller.driver.reverse import ReverseError, ReversePorts, ReverseServer
from urhil.controller.driver.reverse_codec import Mode, ScriptCommand, TrajectoryResult
from urhil.controller.driver.robot_program import ProgramConfig, render
from urhil.controller.driver.rtde import RtdeConnection, RtdeError, RtdeInUse, RtdeNotFound, Sample

__all__ = [
    "ArmDriver", "DriverError", "start_synchronised", "DEFAULT_OUTPUTS",
    "DashboardClient", "DashboardError", "PrimaryClient", "PrimaryError", "ProgramError",
    "RtdeConnection", "RtdeError", "RtdeInUse", "RtdeNotFound", "Sample",
    "ReverseServer", "ReversePorts", "ReverseError", "Mode", "ScriptCommand", "TrajectoryResult",
    "ProgramConfig", "render", "RobotMode", "SafetyMode", "RuntimeState", "ProgramState",
]
