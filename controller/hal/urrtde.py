"""The ur_rtde backend: SDU's ur_rtde (PyPI) behind the ``ArmBackend`` interface.

State: ``RTDEReceiveInterface`` receives in its own C++ thread; it has no "wait for the next
package" call, so a small poll thread reads the timestamp every ``POLL`` s and, when it moved,
the other fields (re-read if a package landed in between), builds an ``ArmState`` and tells the
listener. The host arrival time is the poll time, up to one poll late; the clock estimator's
lower envelope absorbs that. Commands: ``RTDEControlInterface.servoJ`` per cycle (ur_rtde's own
robot-side script, uploaded when control starts), ``servoStop`` to hold; the control interface
runs in a child process of its own (``urrtde_control``: after a dropped link ur_rtde cannot be
retired in-process without risking a crash). Power-up and unlock go through ur_rtde's
``DashboardClient``.

Hold: ur_rtde's ``servoStop`` sends the stop at once but then waits until the script reports it
done, i.e. until the arm has decelerated (100-200 ms). It runs on a worker thread (ur_rtde releases
the GIL while it waits), so the supervisor's hold of the other arm follows within microseconds;
the next command of this arm waits for it to finish.

Faults, as ur_rtde 1.6.5 handles them: a dropped RTDE link -- the control interface reconnects
by itself and then keeps reconnecting and re-uploading its script (~5 times a second, never
settling), so the recovery replaces it: the old process is killed, a fresh one uploads the script;
a protective stop stops the script (``isProgramRunning`` false): ``write`` checks that first, as a
servoJ sent to a stopped script busy-waits for up to ~1 s before it returns False.
Its recovery (unlock, ``stopScript`` + ``reuploadScript``, replan) keeps the same RTDE sessions and
timestamps (no receive reconnect: ``reconnects`` stays 0); what follows it on a loaded host is late
states, not a broken clock: an emulator on a loaded 2-core host ran up to ~170 ms behind its cycle
grid around then (or re-anchored it after a 250 ms stall), so the supervisor may see ``stale`` a
few more times and recover again (no lockout then).
``gaps`` keeps the timestamp jumps over 50 ms for such post-mortems.

ur_rtde's calls hold the GIL while they block (socket writes, the receive interface's reconnect):
the control interface's waits (upload, stop) now block only its own process; everything here is
one short call per cycle. No lockstep: ur_rtde cannot answer the
emulator's lockstep register without a third RTDE connection (use the own backend).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

import numpy as np
from urhil.controller.hal.base import (
    ROBOT_RUNNING,
    ArmState,
    Array,
    HalError,
    LinkCallback,
    LinkStatus,
    StateCallback,
    rate_of,
)
from urhil.controller.hal.urrtde_control import ControlProcess
from urhil.models.series import E_SERIES_CYCLE_S, E_SERIES_MAJOR, cycle_s
from urhil.models.ur_enums import RobotMode, RuntimeState

POLL = 0.0004  # s between timestamp polls (the sleep overshoots to ~0.5 ms)
SERVO_LOOKAHEAD, SERVO_GAIN = 0.03, 2000  # as the own backend's robot program
STOP_ACC = 4.0  # rad/s², the hold's deceleration (as the own backend)
PROGRAM_STATES = {int(s): s.name for s in RuntimeState}


def _import() -> tuple[Any, Any, Any]:
    try:
        import dashboard_client
        import rtde_control
        import rtde_receive
    except ImportError as e:  # pragma: no cover - ur_rtde is a dependency of the dev env
        raise HalError("backend ur_rtde needs the ur_rtde package (pip install ur_rtde)") from e
    return rtde_receive, rtde_control, dashboard_client


class UrRtdeBackend:
    kind = "ur_rtde"

    def __init__(self, name: str, host: str, *, lockstep: bool = False) -> None:
        if lockstep:
            raise HalError("clock: lockstep needs backend: own (ur_rtde cannot answer the lockstep register)")
        self.name, self.host = name, host
        self._rr, _, self._dc = _import()  # rtde_control itself is imported by the control process
        self.period = E_SERIES_CYCLE_S
        self.recv: Any = None
        self.ctrl: ControlProcess | None = None
        self.dash: Any = None
        self._latest: ArmState | None = None
        self._arrivals: deque[float] = deque(maxlen=600)
        self._listener: StateCallback | None = None
        self._link_listener: LinkCallback | None = None
        self._seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._hold_thread: threading.Thread | None = None
        self._linked = False
        self.reconnects = 0  # RTDE receive reconnects made by the poll thread
        self.gaps: deque[tuple[float, float, float]] = deque(maxlen=100)  # (host, timestamp, dt) of gaps > 50 ms

    # -- lifecycle ----------------------------------------------------------------------------------

    def connect(self) -> None:
        self.dash = self._dc.DashboardClient(self.host)
        self.dash.connect()
        try:
            major = int(self.dash.polyscopeVersion().split()[-1].split(".")[0])
        except (ValueError, IndexError, RuntimeError):
            major = E_SERIES_MAJOR
        self.period = cycle_s(major)
        try:
            self.recv = self._rr.RTDEReceiveInterface(self.host, 1.0 / self.period)
        except RuntimeError as e:
            raise HalError(f"{self.name}: RTDE: {e}") from e
        self._stop.clear()
        self._thread = threading.Thread(target=self._poll, name=f"ur_rtde-{self.name}", daemon=True)
        self._thread.start()

    def close(self) -> None:
        try:
            self._join_hold()
        except HalError:
            pass  # closing anyway
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        for c in (self.ctrl, self.recv, self.dash):
            if c is not None:
                try:
                    c.disconnect()
                except RuntimeError:
                    pass

    def power_up(self, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        st = self._wait_state(end)
        if st.robot_mode == ROBOT_RUNNING:
            return
        self.dash.powerOn()
        while (st := self._wait_state(end)).robot_mode not in (RobotMode.IDLE, ROBOT_RUNNING):  # powered, brakes on
            self._sleep_until(end, "powered")
        self.dash.brakeRelease()
        while self._wait_state(end).robot_mode != ROBOT_RUNNING:
            self._sleep_until(end, "RUNNING")

    def _wait_state(self, end: float) -> ArmState:
        while (st := self._latest) is None:
            self._sleep_until(end, "a state")
        return st

    def _sleep_until(self, end: float, what: str) -> None:
        if time.monotonic() > end:
            raise HalError(f"{self.name}: not {what} in time")
        time.sleep(0.05)

    def start_control(self, timeout: float = 10.0) -> None:
        """Start ur_rtde's script: re-uploaded by the same interface while its RTDE link never
        dropped (a protective stop), else by a fresh interface in a fresh process (after a drop
        ur_rtde reconnects forever: urrtde_control)."""
        self._join_hold()
        try:
            c = self.ctrl
            if c is not None and c.alive and c.isConnected() and c.drops == 0:
                c.reuploadScript()
                end = time.monotonic() + timeout / 2
                while not c.isProgramRunning() and time.monotonic() < end:
                    time.sleep(0.05)
            if c is None or not c.isProgramRunning() or c.drops:
                if c is not None:
                    c.kill()
                self.ctrl = c = ControlProcess(self.host, timeout / 2)
        except RuntimeError as e:
            raise HalError(f"{self.name}: ur_rtde control script did not start: {e}") from e
        end = time.monotonic() + timeout / 2
        while not c.isProgramRunning():
            self._sleep_until(end, "running ur_rtde's control script")
        self._linked = True

    def stop_control(self) -> None:
        self._join_hold()
        self._linked = False
        if self.ctrl is not None:
            try:
                self.ctrl.stopScript()
            except RuntimeError:
                pass

    def unlock_protective_stop(self) -> None:
        try:
            self.dash.unlockProtectiveStop()
        except RuntimeError as e:  # within the 5 s lockout, or not stopped
            raise HalError(f"{self.name}: {e}") from e

    # -- state --------------------------------------------------------------------------------------

    def set_listener(self, fn: StateCallback | None, link: LinkCallback | None = None) -> None:
        self._listener = fn
        self._link_listener = link

    def _poll(self) -> None:
        r, last, up = self.recv, -1.0, True
        while not self._stop.is_set():
            time.sleep(POLL)
            try:
                connected = r.isConnected()
                if connected != up:
                    up = connected
                    if self._link_listener is not None:
                        self._link_listener(self.name, up)
                if not connected:
                    time.sleep(0.1)
                    r.reconnect()
                    self.reconnects += 1
                    continue
                t = r.getTimestamp()
                if t == last:
                    continue
                host = time.perf_counter()
                for _ in range(3):  # every field of the same package
                    vals = (r.getActualQ(), r.getActualQd(), r.getTargetQ(), r.getRobotMode(), r.getSafetyMode(),
                            r.getRuntimeState(), r.getSafetyStatusBits(), r.getSpeedScaling(),
                            r.getTargetSpeedFraction())
                    t2 = r.getTimestamp()
                    if t2 == t:
                        break
                    t = t2
            except RuntimeError:
                continue
            if last > 0 and t - last > 0.05:
                self.gaps.append((host, t, t - last))
            last = t
            self._seq += 1
            st = ArmState(self.name, self._seq, t, host, np.array(vals[0]), np.array(vals[1]), np.array(vals[2]),
                          int(vals[3]), int(vals[4]), int(vals[5]), int(vals[6]), float(vals[7]), float(vals[8]))
            self._latest = st
            self._arrivals.append(host)
            fn = self._listener
            if fn is not None:
                fn(st)

    def read(self) -> ArmState | None:
        return self._latest

    @property
    def state_link(self) -> bool:
        return self.recv is not None and bool(self.recv.isConnected())

    @property
    def control_link(self) -> bool:
        c = self.ctrl
        # After a drop ur_rtde's interface never settles (urrtde_control): not a link, even when
        # its flapping script shows running; the recovery's start_control replaces it.
        return self._linked and c is not None and c.drops == 0 and c.isConnected() and c.isProgramRunning()

    def ack(self) -> None:
        pass  # no lockstep

    # -- commands -----------------------------------------------------------------------------------

    def write(self, q: Array) -> None:
        c = self.ctrl
        if c is None or not self._linked:
            raise HalError(f"{self.name}: control not started")
        self._join_hold()
        # ur_rtde's own receive thread has the newest runtime state: a servoJ to a script a
        # protective stop has just stopped busy-waits (GIL held) for its ready flag, up to ~1 s.
        if not c.isProgramRunning():
            raise HalError(f"{self.name}: ur_rtde's control script is not running")
        try:  # streamed: a refusal (False) of an earlier target raises here (urrtde_control)
            c.stream("servoJ", q.tolist(), 0.5, 0.5, self.period, SERVO_LOOKAHEAD, SERVO_GAIN)
        except RuntimeError as e:  # (speed and acceleration: not used by servoj)
            raise HalError(f"{self.name}: servoJ: {e}") from e

    def hold(self) -> None:
        """Stop and hold: servoStop sent from a worker thread (see the module doc), at once."""
        c = self.ctrl
        if c is None:
            return
        self._join_hold()
        t = threading.Thread(target=self._servo_stop, args=(c,), name=f"ur_rtde-{self.name}-hold", daemon=True)
        self._hold_thread = t
        t.start()

    @staticmethod
    def _servo_stop(c: Any) -> None:
        try:
            c.servoStop(STOP_ACC)
        except RuntimeError:
            pass  # no script: the arm is stopped already

    def _join_hold(self, timeout: float = 5.0) -> None:
        t = self._hold_thread
        if t is None or t is threading.current_thread():
            return
        t.join(timeout)
        if t.is_alive():
            raise HalError(f"{self.name}: ur_rtde servoStop still waiting after {timeout} s")
        self._hold_thread = None

    def status(self) -> LinkStatus:
        st = self._latest
        now = time.perf_counter()
        try:
            program = self.dash.programState().strip()
        except Exception:
            program = PROGRAM_STATES.get(st.runtime_state, "unknown") if st is not None else "unknown"
        return LinkStatus(self.name, self.kind, self.state_link, self.control_link,
                          None if st is None else st.robot_mode, None if st is None else st.safety_mode,
                          program, rate_of(list(self._arrivals), now),
                          None if st is None else st.speed_scaling, None if st is None else now - st.t_host)
