"""Motion layer of the dual-arm controller: pure computation (no network, threads or clocks).

path.py        geometric joint paths q(s) (linear, cubic spline)
trajectory.py  JointTrajectory: q(s(t)) on one time axis, sample(t), split(arm), replanning views
timing.py      TOPP-RA time parameterisation, closed-form joint moves, from_state replanning
cartesian.py   straight-line Cartesian paths with jump detection, dual-arm coordination
stopping.py    stop along the path; ruckig stops and online target smoothing
limits.py      joint limits and the command guard every target passes
"""

from urhil.controller.motion.cartesian import (
    CartesianPath,
    CartesianPathError,
    carry_trajectory,
    cartesian_path,
    dual_cartesian_path,
    require_fraction,
    straight_line,
    tcp_speed_cap,
)
from urhil.controller.motion.limits import (
    DEFAULT_QDD_MAX,
    CommandGuard,
    CycleGuard,
    JointLimits,
    LimitViolation,
    Violation,
    check,
    check_trajectory,
)
from urhil.controller.motion.path import PolyPath
from urhil.controller.motion.stopping import RuckigTrajectory, TargetSmoother, ruckig_stop, stop_along_path
from urhil.controller.motion.timing import PlanningError, from_state, joint_move, parameterize
from urhil.controller.motion.trajectory import JointTrajectory, TimeLaw, Trajectory

__all__ = [
    "DEFAULT_QDD_MAX",
    "CartesianPath",
    "CartesianPathError",
    "CommandGuard",
    "CycleGuard",
    "JointLimits",
    "JointTrajectory",
    "LimitViolation",
    "PlanningError",
    "PolyPath",
    "RuckigTrajectory",
    "TargetSmoother",
    "TimeLaw",
    "Trajectory",
    "Violation",
    "carry_trajectory",
    "cartesian_path",
    "check",
    "check_trajectory",
    "dual_cartesian_path",
    "from_state",
    "joint_move",
    "parameterize",
    "require_fraction",
    "ruckig_stop",
    "stop_along_path",
    "straight_line",
    "tcp_speed_cap",
]
