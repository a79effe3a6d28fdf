"""Pure URScript built-ins: math, strings, lists, pose algebra, and the two timing primitives.

Nothing here touches an arm; the arm-bound built-ins live in ``emulator.arm.script``. Bad
arguments raise :class:`BuiltinError`, which the call site turns into a runtime error at the
call's line and column. Pose conventions follow the manual [D]: ``pose_add`` adds positions and
multiplies rotations (R1 R2), ``pose_sub`` is its inverse (``pose_add(pose_sub(a, b), b) == a``),
``pose_trans`` composes frames. Marked [U] where the manual leaves the exact rule open.
"""

from __future__ import annotations

import math
import random as _random
from collections.abc import Generator
from typing import Any

import numpy as np
from urhil.emulator.urscript.compiled import UNDEF, BuiltinError, builtin, collect_builtins
from urhil.emulator.urscript.values import Matrix, Pose, Value, to_str, type_name, wrap_int
from urhil.models.kinematics import matrix_to_pose, matrix_to_rotvec, pose_to_matrix, rotvec_to_matrix


def num(v: Value) -> float | int:
    t = type(v)
    if t is int or t is float:
        return v
    raise BuiltinError(f"expected a number, got {type_name(v)}")


def fnum(v: Value) -> float:
    t = type(v)
    if t is float:
        return v
    if t is int:
        return float(v)
    raise BuiltinError(f"expected a number, got {type_name(v)}")


def vec(v: Value, n: int | None = None) -> list[float]:
    """A list or pose of numbers as floats (``n``: required length)."""
    t = type(v)
    if t is not list and t is not Pose:
        raise BuiltinError(f"expected a list, got {type_name(v)}")
    if n is not None and len(v) != n:
        raise BuiltinError(f"expected {n} values, got {len(v)}")
    out = []
    for x in v:
        tx = type(x)
        if tx is float:
            out.append(x)
        elif tx is int:
            out.append(float(x))
        else:
            raise BuiltinError(f"expected numbers, got {type_name(x)}")
    return out


def pose6(v: Value) -> list[float]:
    """A pose argument (a list of six numbers is accepted too [U])."""
    return vec(v, 6)


def as_pose(values: Any) -> Pose:
    return Pose(float(x) for x in values)


def to_matrix(p: list[float]) -> np.ndarray:
    return pose_to_matrix(p)


def from_matrix(t: np.ndarray) -> Pose:
    return Pose(matrix_to_pose(t))


def _finite(x: float, name: str) -> float:
    if math.isnan(x):
        raise BuiltinError(f"{name}: result is not a number")
    return x


class PureBuiltins:
    """Stateless built-ins (one instance per interpreter; ``random`` is seeded per program)."""

    def __init__(self, seed: int = 0) -> None:
        self._rng = _random.Random(seed)

    # -- math ----------------------------------------------------------------------------------
    @builtin()
    def sin(self, f: Value) -> float:
        return math.sin(fnum(f))

    @builtin()
    def cos(self, f: Value) -> float:
        return math.cos(fnum(f))

    @builtin()
    def tan(self, f: Value) -> float:
        return math.tan(fnum(f))

    @builtin()
    def asin(self, f: Value) -> float:
        x = fnum(f)
        if not -1.0 <= x <= 1.0:
            raise BuiltinError(f"argument {x} outside [-1, 1]")
        return math.asin(x)

    @builtin()
    def acos(self, f: Value) -> float:
        x = fnum(f)
        if not -1.0 <= x <= 1.0:
            raise BuiltinError(f"argument {x} outside [-1, 1]")
        return math.acos(x)

    @builtin()
    def atan(self, f: Value) -> float:
        return math.atan(fnum(f))

    @builtin()
    def atan2(self, x: Value, y: Value) -> float:
        # The manual: "arc tangent of x/y", quadrant from both signs [D].
        return math.atan2(fnum(x), fnum(y))

    @builtin()
    def sqrt(self, f: Value) -> float:
        x = fnum(f)
        if x < 0.0:
            raise BuiltinError(f"square root of negative number {x}")
        return math.sqrt(x)

    @builtin()
    def pow(self, base: Value, exponent: Value) -> float:
        b, e = fnum(base), fnum(exponent)
        try:
            r = math.pow(b, e)
        except (ValueError, OverflowError):
            raise BuiltinError(f"pow({b}, {e}) is undefined") from None
        return r

    @builtin()
    def log(self, b: Value, f: Value) -> float:
        # log(b, f): the logarithm of f to the base b [D].
        base, x = fnum(b), fnum(f)
        if base <= 0.0 or base == 1.0 or x <= 0.0:
            raise BuiltinError(f"log({base}, {x}) is undefined")
        return math.log(x) / math.log(base)

    @builtin()
    def floor(self, f: Value) -> int:
        x = fnum(f)
        if not math.isfinite(x):
            raise BuiltinError("floor of a non-finite number")
        return wrap_int(math.floor(x))

    @builtin()
    def ceil(self, f: Value) -> int:
        x = fnum(f)
        if not math.isfinite(x):
            raise BuiltinError("ceil of a non-finite number")
        return wrap_int(math.ceil(x))

    @builtin()
    def d2r(self, d: Value) -> float:
        return math.radians(fnum(d))

    @builtin()
    def r2d(self, r: Value) -> float:
        return math.degrees(fnum(r))

    @builtin()
    def abs(self, f: Value) -> float | int:  # [U: not in every manual version]
        x = num(f)
        return wrap_int(-x) if type(x) is int and x < 0 else (-x if x < 0 else x)

    @builtin()
    def min(self, a: Value, b: Value) -> float | int:  # [U]
        x, y = num(a), num(b)
        return x if x <= y else y

    @builtin()
    def max(self, a: Value, b: Value) -> float | int:  # [U]
        x, y = num(a), num(b)
        return x if x >= y else y

    @builtin()
    def norm(self, a: Value) -> float:
        # number: |a|; pose: norm of the position part; list: Euclidean [D/U for pose]
        t = type(a)
        if t is int or t is float or t is bool:
            return float(abs(a))
        if t is Pose:
            x, y, z = vec(a)[:3]
            return math.sqrt(x * x + y * y + z * z)
        return math.sqrt(sum(x * x for x in vec(a)))

    @builtin()
    def normalize(self, v: Value) -> list[float]:
        xs = vec(v)
        n = math.sqrt(sum(x * x for x in xs))
        if n == 0.0:
            raise BuiltinError("cannot normalize a zero vector")
        return [x / n for x in xs]

    @builtin()
    def random(self) -> float:
        return self._rng.random()

    @builtin()
    def binary_list_to_integer(self, l: Value) -> int:  # noqa: E741 - the manual's name
        if type(l) is not list:
            raise BuiltinError(f"expected a list, got {type_name(l)}")
        out = 0
        for i, b in enumerate(l[:32]):
            if type(b) is not bool:
                raise BuiltinError(f"expected bools, got {type_name(b)}")
            out |= int(b) << i
        return wrap_int(out)

    @builtin()
    def integer_to_binary_list(self, x: Value) -> list[bool]:
        if type(x) is not int:
            raise BuiltinError(f"expected an int, got {type_name(x)}")
        u = x & 0xFFFFFFFF
        return [bool(u >> i & 1) for i in range(32)]

    # -- lists and strings -----------------------------------------------------------------------
    @builtin()
    def get_list_length(self, v: Value) -> int:
        if type(v) not in (list, Pose, Matrix):  # a matrix: its rows [U]
            raise BuiltinError(f"expected a list, got {type_name(v)}")
        return len(v)

    @builtin()
    def length(self, v: Value) -> int:
        if type(v) in (list, Pose, Matrix, str):
            return len(v)
        raise BuiltinError(f"expected a list or string, got {type_name(v)}")

    @builtin()
    def str_cat(self, op1: Value, op2: Value) -> str:
        return to_str(op1) + to_str(op2)

    @builtin()
    def to_str(self, val: Value) -> str:
        return to_str(val)

    @builtin()
    def to_num(self, str_: Value) -> float | int:
        if type(str_) is not str:
            raise BuiltinError(f"expected a string, got {type_name(str_)}")
        s = str_.strip()
        try:
            v = int(s, 10)
        except ValueError:
            try:
                f = float(s)
            except ValueError:
                raise BuiltinError(f"'{str_}' is not a number") from None
            if math.isnan(f) and s.lower() != "nan":
                raise BuiltinError(f"'{str_}' is not a number") from None
            return f
        return wrap_int(v) if -(2**31) <= v < 2**31 else float(v)

    @builtin()
    def str_len(self, str_: Value) -> int:
        return len(_string(str_))

    @builtin()
    def str_empty(self, str_: Value) -> bool:
        return len(_string(str_)) == 0

    @builtin()
    def str_at(self, src: Value, index: Value) -> str:
        s = _string(src)
        i = _int(index)
        if not 0 <= i < len(s):
            raise BuiltinError(f"index {i} out of range for a string of length {len(s)}")
        return s[i]

    @builtin()
    def str_sub(self, src: Value, index: Value, len: Value = -1) -> str:
        s = _string(src)
        i, n = _int(index), _int(len)
        if not 0 <= i <= s.__len__():
            raise BuiltinError(f"index {i} out of range")
        return s[i:] if n < 0 else s[i:i + n]

    @builtin()
    def str_find(self, src: Value, target: Value, start_from: Value = 0) -> int:
        return _string(src).find(_string(target), max(0, _int(start_from)))

    # -- poses -----------------------------------------------------------------------------------
    @builtin()
    def pose_trans(self, p_from: Value, p_from_to: Value) -> Pose:
        return from_matrix(to_matrix(pose6(p_from)) @ to_matrix(pose6(p_from_to)))

    @builtin()
    def pose_inv(self, p_from: Value) -> Pose:
        t = to_matrix(pose6(p_from))
        r = t[:3, :3].T
        inv = np.eye(4)
        inv[:3, :3] = r
        inv[:3, 3] = -r @ t[:3, 3]
        return from_matrix(inv)

    @builtin()
    def pose_add(self, p_1: Value, p_2: Value) -> Pose:
        a, b = pose6(p_1), pose6(p_2)
        r = rotvec_to_matrix(a[3:]) @ rotvec_to_matrix(b[3:])
        return as_pose([a[0] + b[0], a[1] + b[1], a[2] + b[2], *matrix_to_rotvec(r)])

    @builtin()
    def pose_sub(self, p_to: Value, p_from: Value) -> Pose:
        a, b = pose6(p_to), pose6(p_from)
        r = rotvec_to_matrix(a[3:]) @ rotvec_to_matrix(b[3:]).T
        return as_pose([a[0] - b[0], a[1] - b[1], a[2] - b[2], *matrix_to_rotvec(r)])

    @builtin()
    def point_dist(self, p_from: Value, p_to: Value) -> float:
        a, b = pose6(p_from), pose6(p_to)
        return math.dist(a[:3], b[:3])

    @builtin()
    def pose_dist(self, p_from: Value, p_to: Value) -> float:
        # Position distance combined with the rotation angle between the two, so that two poses
        # differing only in orientation are apart [U: the manual gives no formula].
        a, b = pose6(p_from), pose6(p_to)
        r = rotvec_to_matrix(a[3:]).T @ rotvec_to_matrix(b[3:])
        ang = float(np.linalg.norm(matrix_to_rotvec(r)))
        return math.sqrt(math.dist(a[:3], b[:3]) ** 2 + ang * ang)

    @builtin()
    def interpolate_pose(self, p_from: Value, p_to: Value, alpha: Value) -> Pose:
        a, b, s = pose6(p_from), pose6(p_to), fnum(alpha)
        return as_pose(interpolate(a, b, s))

    @builtin()
    def rotvec2rpy(self, rotation_vector: Value) -> list[float]:
        r = rotvec_to_matrix(vec(rotation_vector, 3))
        pitch = math.atan2(-r[2, 0], math.hypot(r[0, 0], r[1, 0]))
        if abs(math.cos(pitch)) < 1e-12:
            return [0.0, pitch, math.atan2(-r[0, 1], r[1, 1])]
        return [math.atan2(r[2, 1], r[2, 2]), pitch, math.atan2(r[1, 0], r[0, 0])]

    @builtin()
    def rpy2rotvec(self, rpy_vector: Value) -> list[float]:
        from urhil.models.kinematics import rpy_to_matrix

        r, p, y = vec(rpy_vector, 3)
        return [float(x) for x in matrix_to_rotvec(rpy_to_matrix(r, p, y))]

    @builtin()
    def wrench_trans(self, T_from_to: Value, w_from: Value) -> list[float]:
        t = to_matrix(pose6(T_from_to))
        w = vec(w_from, 6)
        r, p = t[:3, :3], t[:3, 3]
        f_from = np.array(w[:3])
        m_from = np.array(w[3:])
        # w_to = [R^T f, R^T (m - p x f)]: the same wrench seen from the frame T_from_to.
        f_to = r.T @ f_from
        m_to = r.T @ (m_from - np.cross(p, f_from))
        return [*(float(x) for x in f_to), *(float(x) for x in m_to)]


def interpolate(a: list[float], b: list[float], s: float) -> list[float]:
    """Pose interpolation: position linear, orientation along the shortest rotation."""
    ra = rotvec_to_matrix(a[3:])
    rel = matrix_to_rotvec(ra.T @ rotvec_to_matrix(b[3:]))
    r = ra @ rotvec_to_matrix(rel * s)
    return [a[0] + (b[0] - a[0]) * s, a[1] + (b[1] - a[1]) * s, a[2] + (b[2] - a[2]) * s,
            *(float(x) for x in matrix_to_rotvec(r))]


def _string(v: Value) -> str:
    if type(v) is not str:
        raise BuiltinError(f"expected a string, got {type_name(v)}")
    return v


def _int(v: Value) -> int:
    if type(v) is int:
        return v
    if type(v) is float and v.is_integer():
        return int(v)
    raise BuiltinError(f"expected an int, got {type_name(v)}")


class TimeBuiltins:
    """``sync`` and ``sleep``: the two built-ins that only consume time."""

    def __init__(self, step_time: float) -> None:
        self.step_time = step_time

    @builtin(blocking=True)
    def sync(self) -> Generator[None, None, None]:
        yield None

    @builtin(blocking=True)
    def sleep(self, t: Value) -> Generator[None, None, None]:
        frames = frames_for(fnum(t), self.step_time)
        for _ in range(frames):
            yield None


def frames_for(t: float, step: float) -> int:
    """Whole frames a duration takes (rounded up, a hair of float noise tolerated)."""
    if not t > 0.0:
        return 0
    if not math.isfinite(t):
        return 2**62
    return max(1, math.ceil(t / step - 1e-9))


def pure_builtins(step_time: float, seed: int = 0) -> dict:
    return collect_builtins(PureBuiltins(seed), TimeBuiltins(step_time))


# Names of the controller's built-ins (URScript manual, 3.15 / 5.x) that this emulator does not
# implement: calling one stops the program with a runtime error naming it, instead of the
# compile error an unknown name gets.
KNOWN_UNSUPPORTED = frozenset("""
    conveyor_pulse_decode encoder_enable_pulse_decode encoder_enable_set_tick_count
    encoder_get_tick_count encoder_set_tick_count encoder_unwind_delta_tick_count
    get_conveyor_tick_count set_conveyor_tick_count track_conveyor_circular track_conveyor_linear
    stop_conveyor_tracking position_deviation_warning reset_revolution_counter
    set_safety_mode_transition_hardness set_pos set_joint_torque_limits
    rpc_factory xmlrpc_server_call path_offset_enable path_offset_disable path_offset_set
    path_offset_set_alpha_filter path_offset_set_max_offset path_offset_get
    screw_driving tool_wrench_limit_set tool_wrench_limit_disable
    modbus_add_signal modbus_delete_signal modbus_get_signal_status modbus_send_custom_command
    modbus_set_digital_input_action modbus_set_output_register modbus_set_output_signal
    modbus_set_signal_update_frequency modbus_set_runstate_dependent_choice
    read_port_bit read_port_register write_port_bit write_port_register
    socket_read_ascii_float_list request_boolean_from_primary_client request_float_from_primary_client
    request_integer_from_primary_client request_string_from_primary_client
    set_runstate_outputs set_flag get_flag set_euromap_output get_euromap_output get_euromap_input
    set_euromap_runstate_dependent_choice get_analog_out transpose inv det
    get_mass_matrix get_coriolis_and_centrifugal_torques get_jacobian_time_derivative
    direct_torque interpreter_mode end_interpreter clear_interpreter skipbuffer_interpreter
    get_config_variable socket_open_tls
""".split())

__all__ = ["KNOWN_UNSUPPORTED", "UNDEF", "PureBuiltins", "TimeBuiltins", "frames_for", "pure_builtins"]
