"""The own-driver backend: ``controller.driver.ArmDriver`` behind the ``ArmBackend`` interface.

The driver's RTDE receive thread calls ``_on_sample`` per package; it converts the package to an
``ArmState`` (one small allocation per package), publishes it by reference assignment (atomic
in CPython: readers never see a half-written state) and tells the listener (the state pair).
Lockstep: a second RTDE input recipe holds ``input_int_register_47``. The backend answers
*cycles*: a cycle of the cell ends with this arm's state, or with a tick (an RTDE text message,
see emulator/services/rtde.py) when a fault held or dropped the state; a state older than the
last cycle end (released late by a latency fault) is data, not a cycle end. ``cycles`` counts
cycle ends, ``cycle_t`` is the controller time of the newest, ``cycle_state`` says whether it
came with a state; ``ack()`` answers the newest once. While ``auto_ack`` is set the receive
thread answers each cycle itself (the cell runs freely during setup, up to ``ack_until``) and
keeps the robot program alive on controller time; afterwards only the controller answers
(controller.lockstep). No thread works on the wall clock then: the reverse keepalive runs on
controller time (``keepalive()``), the RTDE link is re-established by ``relink()``, not by a
background thread.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np
from urhil.controller.driver import ArmDriver, DashboardError, ReverseError, ReversePorts, Sample
from urhil.controller.driver.rtde_codec import TextMessage
from urhil.controller.hal.base import (
    ArmState,
    Array,
    HalError,
    LinkCallback,
    LinkStatus,
    StateCallback,
    rate_of,
)
from urhil.models.lockstep import LOCKSTEP_FIELD, parse_tick
from urhil.models.series import E_SERIES_CYCLE_S, cycle_s

OUTPUTS = ("timestamp", "actual_q", "actual_qd", "target_q", "robot_mode", "safety_mode", "runtime_state",
           "safety_status_bits", "speed_scaling", "target_speed_fraction")


def _number(values: dict[str, object], key: str) -> float:
    """A scalar field of an output package (OUTPUTS: INT32, UINT32 or DOUBLE on the wire)."""
    v = values[key]
    if not isinstance(v, int | float):
        raise HalError(f"RTDE field {key}: a number expected, got {v!r}")
    return v


class OwnBackend:
    kind = "own"

    def __init__(self, name: str, host: str, *, reverse_ports: ReversePorts, pc_host: str = "127.0.0.1",
                 lockstep: bool = False, timeout: float = 5.0) -> None:
        self.name, self.host, self.lockstep = name, host, lockstep
        self.driver = ArmDriver(host, name=name, reverse_ports=reverse_ports, pc_host=pc_host,
                                rtde_outputs=OUTPUTS, auto_restart=False, on_package=self._on_sample,
                                timeout=timeout)
        if lockstep:
            self.driver.rtde.input_fields.append([LOCKSTEP_FIELD])
            self.driver.rtde.on_text = self._on_text
            self.driver.rtde.reconnect = False  # relink(), at a cycle the controller chooses
            self.driver.reverse.keepalive_thread = False  # keepalive(), on controller time
        self.driver.rtde.on_connection = self._on_connection
        self.period = E_SERIES_CYCLE_S
        self.auto_ack = True
        self.ack_until = float("inf")  # lockstep: auto_ack leaves states from this controller time unanswered
        self._latest: ArmState | None = None
        self._arrivals: deque[float] = deque(maxlen=600)
        self._listener: StateCallback | None = None
        self._link_listener: LinkCallback | None = None
        self._ack_lock = threading.Lock()
        self._acked = 0
        self.cycles = 0  # lockstep: cycle ends seen (states and ticks)
        self.cycle_t = float("-inf")  # controller time of the newest cycle end (this connection)
        self.cycle_state = False  # the newest cycle end came with a state
        self.cycle_listener: Callable[[str, float], None] | None = None  # (arm, controller time)

    # -- lifecycle ----------------------------------------------------------------------------------

    def connect(self) -> None:
        self.driver.connect()
        v = self.driver.rtde.version
        self.period = cycle_s(v.major) if v is not None else E_SERIES_CYCLE_S

    def close(self) -> None:
        self.driver.close()

    def power_up(self, timeout: float = 30.0) -> None:
        self.driver.power_up(timeout)

    def start_control(self, timeout: float = 10.0) -> None:
        try:
            self.driver.start_program(timeout)
        except Exception as e:
            raise HalError(f"{self.name}: robot program did not start: {e}") from e

    def stop_control(self) -> None:
        try:
            self.driver.stop()
        except (ReverseError, TimeoutError):
            pass

    def unlock_protective_stop(self) -> None:
        try:
            self.driver.dashboard.unlock_protective_stop()
        except DashboardError as e:
            raise HalError(str(e)) from e

    # -- state --------------------------------------------------------------------------------------

    def set_listener(self, fn: StateCallback | None, link: LinkCallback | None = None) -> None:
        self._listener = fn
        self._link_listener = link

    def _on_connection(self, up: bool) -> None:
        if up:
            self.cycle_t = float("-inf")  # a new connection (a restarted arm's clock starts again)
        fn = self._link_listener
        if fn is not None:
            fn(self.name, up)

    def _on_sample(self, s: Sample) -> None:
        v = s.values
        st = ArmState(self.name, s.seq, s.timestamp or 0.0, s.arrival_ns * 1e-9,
                      np.array(v["actual_q"]), np.array(v["actual_qd"]), np.array(v["target_q"]),
                      int(_number(v, "robot_mode")), int(_number(v, "safety_mode")), int(_number(v, "runtime_state")),
                      int(_number(v, "safety_status_bits")), float(_number(v, "speed_scaling")),
                      float(_number(v, "target_speed_fraction")))
        self._latest = st
        self._arrivals.append(st.t_host)
        fn = self._listener
        if fn is not None:
            fn(st)
        if self.lockstep and st.t_ctrl > self.cycle_t:
            self._cycle_end(st.t_ctrl, True)

    def _on_text(self, ev: TextMessage) -> None:
        t = parse_tick(ev.source, ev.message)
        if t is not None and t > self.cycle_t:
            self._cycle_end(t, False)

    def _cycle_end(self, t: float, with_state: bool) -> None:
        self.cycle_t, self.cycle_state = t, with_state
        self.cycles += 1
        fn = self.cycle_listener
        if fn is not None:
            fn(self.name, t)
        if self.auto_ack and t < self.ack_until - 1e-9:
            self.keepalive(t)
            self.ack()

    def keepalive(self, now: float) -> None:
        """Lockstep: keep an idle robot program alive on controller time ``now``."""
        try:
            self.driver.reverse.keepalive(now)
        except ReverseError:
            pass

    def settle(self) -> None:
        """Lockstep: handle what the robot program's sockets hold now (see ReverseServer.settle)."""
        self.driver.reverse.settle()

    def relink(self) -> bool:
        """Lockstep: try once, now, to re-open a lost RTDE connection; True if it is up."""
        rtde = self.driver.rtde
        if rtde.connected:
            return True
        try:
            rtde.close()
            rtde.connect()
        except Exception:
            return False
        return True

    def begin_program(self) -> int:
        """Lockstep: send the robot program (nothing waits); the link generation before it."""
        d = self.driver
        gen = d.reverse.generation
        d.program_starts += 1
        d._want_program = True
        d.primary.send_script(d.program_text())
        return gen

    def end_program(self) -> None:
        """Lockstep: ask the robot program to end (nothing waits)."""
        self.driver._want_program = False
        try:
            if self.driver.reverse.linked:
                self.driver.reverse.stop_program()
        except ReverseError:
            pass

    def robot_mode_request(self, what: str) -> None:
        """Lockstep: one dashboard request of the power-up ("power on" / "brake release")."""
        dash = self.driver.dashboard
        try:
            (dash.power_on if what == "power on" else dash.brake_release)()
        except DashboardError as e:
            raise HalError(str(e)) from e

    def read(self) -> ArmState | None:
        return self._latest

    @property
    def state_link(self) -> bool:
        return self.driver.rtde.connected

    @property
    def control_link(self) -> bool:
        return self.driver.reverse.linked

    @property
    def acked(self) -> int:
        """Lockstep: cycle ends answered (``cycles > acked``: the cell waits for this arm)."""
        return self._acked

    def ack(self) -> None:
        """Lockstep: answer the newest cycle end (once)."""
        if not self.lockstep:
            return
        with self._ack_lock:
            n = self.cycles
            if n <= self._acked:
                return
            self._acked = n
            try:
                self.driver.rtde.send_inputs(1, [n % 2**31])
            except Exception:
                pass

    # -- commands -----------------------------------------------------------------------------------

    def write(self, q: Array) -> None:
        try:
            self.driver.servo(q.tolist())
        except ReverseError as e:
            raise HalError(f"{self.name}: {e}") from e

    def hold(self) -> None:
        try:
            self.driver.idle()
        except ReverseError:
            pass  # no program: the arm is stopped already

    def status(self) -> LinkStatus:
        st = self._latest
        now = time.perf_counter()
        try:
            prog = self.driver.dashboard.program_state()
            program = f"{prog[0].name} {prog[1]}".strip()
        except Exception:
            program = "unknown"
        return LinkStatus(self.name, self.kind, self.state_link, self.control_link,
                          None if st is None else st.robot_mode, None if st is None else st.safety_mode,
                          program, rate_of(list(self._arrivals), now),
                          None if st is None else st.speed_scaling, None if st is None else now - st.t_host)
