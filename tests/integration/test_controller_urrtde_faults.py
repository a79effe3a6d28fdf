"""The ur_rtde backend (controller/hal/urrtde.py, SDU's ur_rtde unmodified; the emulator in its own
process, as ur_rtde holds the GIL while it blocks) across failures of its links and of its control
process, on the real-time clock: across a dropped link the servo targets never hang and the
backend replaces ur_rtde's control interface (which then reconnects forever); a crash of its
process is a failed call. A protective stop mid-carry on ur_rtde is test_controller_urrtde.py's;
the reaction and stop figures of faults mid-carry are bench/controller_faults.py's."""

from __future__ import annotations

import time

import pytest
from urhil.controller.hal import HalError
from urhil.controller.hal.urrtde_control import CALL_TIMEOUT

from tests.integration.controller_cell import controller_for

pytest.importorskip("rtde_control")


def wait_for(cond, c, timeout: float) -> bool:
    """Whether ``cond()`` came true within ``timeout`` s, checked on every state or link change."""
    end = time.monotonic() + timeout
    updates = c.sync.updates
    while not cond():
        if time.monotonic() > end:
            return False
        updates = c.sync.wait(updates, 0.05)
    return True


def _ur_rtde_cell(start_emulator):
    """A fresh UR10e cell and a connected controller on the ur_rtde backend."""
    emu = start_emulator("--model", "ur10e", "--boot", "running")
    c = controller_for(emu, "ur10e", backend="ur_rtde", stale_after=0.25)
    c.connect()
    return emu, c


def test_servo_targets_across_a_dropped_rtde_link_never_hang(start_emulator) -> None:
    """ur_rtde across a cut RTDE link: each servo target returns (or raises HalError), never hangs
    (a hang is the control process's CALL_TIMEOUT or forever; a call takes well under a second on
    an idle host, a loaded one's scheduling never a third of that timeout). ur_rtde's control
    interface then reconnects forever (urrtde_control), so the backend reports the control link
    down until start_control has replaced it; the receive interface reconnects by itself."""
    emu, c = _ur_rtde_cell(start_emulator)
    try:
        b = c.backends[0]
        q = c.q()[:6]
        emu.control.add_fault({"kind": "disconnect", "arm": "left", "channel": "rtde", "mode": "rst"})
        t0 = time.perf_counter()
        calls, errors = [], []
        while time.perf_counter() - t0 < 2.0:
            t1 = time.perf_counter()
            try:
                b.write(q)
            except HalError as e:
                errors.append(str(e))
            calls.append(time.perf_counter() - t1)
            time.sleep(0.002)
        print(f"ur_rtde, RTDE cut: {len(calls)} servo targets, slowest call {max(calls) * 1e3:.0f} ms, "
              f"{len(errors)} HalErrors ({errors[:1]}); control link {b.control_link}, state link {b.state_link}")
        assert max(calls) < CALL_TIMEOUT / 3
        assert not b.control_link  # a dropped control interface is no link, whatever its flapping script shows
        first = b.ctrl
        b.start_control()
        assert b.ctrl is not first and not first.alive  # replaced, the old process killed
        assert wait_for(lambda: b.control_link and b.state_link, c, 30.0)
        b.write(q)
        seq = c.sync.latest(0).seq
        assert wait_for(lambda: c.sync.latest(0).seq > seq, c, 30.0)  # states flow again
    finally:
        c.close()


def test_a_crashed_control_process_is_a_failed_call_not_a_crashed_controller(start_emulator) -> None:
    """ur_rtde's control interface runs in a child process (controller/hal/urrtde_control.py):
    a segfault there ends the child only; the backend sees a failed call and no control link,
    and start_control brings a fresh one."""
    import signal

    emu, c = _ur_rtde_cell(start_emulator)
    try:
        b = c.backends[0]
        q = c.q()[:6]
        b.write(q)
        child = b.ctrl
        child._proc.send_signal(signal.SIGSEGV)
        child._proc.wait(5.0)
        with pytest.raises(HalError):
            b.write(q)
        assert not b.control_link and b.state_link
        b.start_control()
        assert b.ctrl is not child and b.control_link
        b.write(q)
    finally:
        c.close()
