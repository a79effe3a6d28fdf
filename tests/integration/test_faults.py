"""Faults through the control endpoint of an emulator process, seen by ur_rtde (the real client).

The cell runs on the real-time clock, so each test asserts only what holds however loaded the
host is: ages and instants in controller time, read on the side that makes them a bound (the
cell's time read after ur_rtde's newest timestamp can only overstate the data's age, read before
it only understate it), and conditions awaited with a deadline. The exact figures of each fault
are in tests/faults, on the virtual clock. Two emulator processes serve the module (booted powered
off, booted running); each test starts with no fault active and the arm in its booted state.
"""

from __future__ import annotations

import socket

import numpy as np
import pytest

from tests.integration.rtde_probe import RTDEProbe
from tests.integration.wait import controller_time as now
from tests.integration.wait import sees_data_younger_than, until, until_controller_time, until_equal

rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")

STEP = 0.002


def event_time(emu, fid: str, event: str) -> float:
    """The arm's controller time at a fault's ``inject`` or ``clear``."""
    until(lambda: any(e["id"] == fid and e["event"] == event for e in emu.control.fault_log()), 60,
          f"the {event} of {fid} in the fault log")
    return next(e["arm_time"]["arm0"] for e in emu.control.fault_log() if e["id"] == fid and e["event"] == event)


def start(shared_emulator, *extra: str):
    """One UR10e on a loopback /24 of its own, shared by the module's tests with the same boot
    (see ``shared_emulator``); returns it and its address, no fault active, in the booted state."""
    emu = shared_emulator("--model", "ur10e", "--arms", "1", *extra)
    emu.control.clear_faults()
    arm = emu.control.status()["arms"]["arm0"]
    if "running" in extra and arm["robot_mode"] != "RUNNING" and arm["safety_mode"] == "NORMAL":
        emu.control.power("arm0", "on")  # an earlier test left it powered down or braked
        emu.control.power("arm0", "brake_release")
        until_equal(lambda: emu.control.status()["arms"]["arm0"]["robot_mode"], "RUNNING", 60)
        arm = emu.control.status()["arms"]["arm0"]
    assert (arm["robot_mode"], arm["safety_mode"]) == ("RUNNING" if "running" in extra else "POWER_OFF",
                                                       "NORMAL"), arm
    return emu, emu.endpoints["arm0"]


def test_latency_shifts_the_age_of_ur_rtde_data(shared_emulator):
    emu, host = start(shared_emulator)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        sees_data_younger_than(emu, r, 0.3)  # before: fresh data
        fid = emu.control.add_fault(kind="latency", channel="rtde", direction="from_arm", delay=0.4)
        t_inject = event_time(emu, fid, "inject")
        # Every state made under the fault is at least 0.4 s old when ur_rtde holds it (the cell's
        # time is read after ur_rtde's: a slow read can only make the age look larger).
        ages: list[float] = []

        def delayed_data_for_a_while() -> bool:
            ts = r.getTimestamp()
            t = now(emu)
            if ts > t_inject:
                ages.append(t - ts)
            return ts > t_inject + 0.2
        until(delayed_data_for_a_while, 60, "0.2 s of delayed data")
        assert ages and min(ages) >= 0.4 - STEP - 1e-9, ages
        emu.control.clear_faults()
        sees_data_younger_than(emu, r, 0.3)  # after: fresh again
        assert r.isConnected()
    finally:
        r.disconnect()


def test_drops_leave_gaps_and_ur_rtde_carries_on(shared_emulator):
    emu, host = start(shared_emulator)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    p = RTDEProbe(host)
    try:
        p.setup(["timestamp"], 500.0)
        p.start()
        emu.control.add_fault(kind="drop", channel="rtde", direction="from_arm", types=["U"], p=0.2, seed=1)
        ts = np.array([p.next_data()[1] for _ in range(400)])
        steps = np.round(np.diff(ts) / STEP).astype(int)
        assert steps.min() >= 1 and (steps > 1).sum() > 20  # gaps in the timestamp sequence
        t0 = r.getTimestamp()
        until(lambda: r.getTimestamp() > t0, 60, "ur_rtde's timestamp to advance")
        assert r.isConnected()
        f = emu.control.faults()[0]
        assert f["stats"]["dropped"] > 20
    finally:
        p.close()
        r.disconnect()


def test_a_stall_makes_ur_rtde_time_out_then_it_reconnects(shared_emulator):
    emu, host = start(shared_emulator)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        until(r.getTimestamp, 60, "ur_rtde's first package")
        first = [c["number"] for c in emu.control.fault_connections() if c["channel"] == "rtde"]
        fid = emu.control.add_fault(kind="stall", channel="rtde")  # until cleared
        t_inject = event_time(emu, fid, "inject")
        until(lambda: not r.isConnected(), 60, "ur_rtde's reader to give up (2.5 s of silence)")
        # Nothing made after the stall began arrived (what was on the wire before it still did).
        t0 = r.getTimestamp()
        assert t0 <= t_inject + 1e-9, (t0, t_inject)
        emu.control.clear_faults(fid)
        assert r.reconnect()  # ur_rtde 1.6.5 does not reconnect by itself
        until(lambda: r.isConnected() and r.getTimestamp() > t0, 60, "data on the new connection")
        now_ = [c["number"] for c in emu.control.fault_connections() if c["channel"] == "rtde"]
        assert now_ and now_ != first  # a new connection
    finally:
        r.disconnect()


def _reset_seen(call) -> str:
    """The error of ``call()`` once the connection is reset ("" while it still answers)."""
    try:
        call()
    except (RuntimeError, ConnectionResetError) as e:
        return str(e) or type(e).__name__
    return ""


def test_a_reset_is_seen_as_a_reset(shared_emulator):
    emu, host = start(shared_emulator)
    d = dashboard_client.DashboardClient(host)
    d.connect()
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        assert d.robotmode() == "Robotmode: POWER_OFF"
        emu.control.add_fault(kind="disconnect", channel=["dashboard", "rtde"], mode="rst")
        assert "reset by peer" in until(lambda: _reset_seen(d.robotmode), 60, "the dashboard client's reset")
        until(lambda: not r.isConnected(), 60, "ur_rtde to see the reset")
        s = socket.create_connection((host, 29999), timeout=30)
        s.recv(100)
        emu.control.add_fault(kind="disconnect", channel="dashboard", mode="rst")
        s.settimeout(30)

        def ask() -> None:  # a reply, or the reset; a FIN would be the wrong answer
            s.sendall(b"robotmode\n")
            assert s.recv(100), "closed with a FIN, not a reset"
        until(lambda: _reset_seen(ask), 60, "the raw client's reset")
        s.close()
    finally:
        d.disconnect()
        r.disconnect()


def test_slicing_does_not_break_ur_rtde(shared_emulator):
    emu, host = start(shared_emulator, "--boot", "running")
    emu.control.add_fault(kind="slice", channel=["rtde", "dashboard"], size=7, variation=6, seed=2)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    d = dashboard_client.DashboardClient(host)
    d.connect()
    try:
        t0 = r.getTimestamp()
        emu.control.move("arm0", [0.3, -1.4, 1.4, -1.6, -1.5, 0.2], v=1.0, a=2.0)
        # 1 s of controller time through the sliced stream (a loaded host's cell lags the wall clock)
        until(lambda: r.getTimestamp() > t0 + 1.0, 60, "1 s of sliced data")
        target = [0.3, -1.4, 1.4, -1.6, -1.5, 0.2]
        until(lambda: np.max(np.abs(np.subtract(r.getActualQ(), target))) < 0.01, 60, "the arm at its target")
        assert r.getRobotMode() == 7 and d.robotmode() == "Robotmode: RUNNING"
        assert d.safetystatus() == "Safetystatus: NORMAL"
        assert emu.control.faults()[0]["stats"]["messages"] > 100
    finally:
        d.disconnect()
        r.disconnect()


def test_protective_stop_and_estop_agree_on_every_channel(shared_emulator):
    emu, host = start(shared_emulator, "--boot", "running")
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    d = dashboard_client.DashboardClient(host)
    d.connect()
    try:
        first = max((e["seq"] + 1 for e in emu.control.fault_log()), default=0)  # this test's entries
        emu.control.add_fault(kind="protective_stop", code=153, text="Collision detected (injected)")
        t_stop = now(emu)  # the lockout runs on the controller's clock (this is after the stop)
        until_equal(r.getSafetyMode, 3, 60)
        bits = r.getSafetyStatusBits()
        assert bits & (1 << 2) and not bits & 1
        assert d.safetymode() == "Safetymode: PROTECTIVE_STOP"
        assert d.safetystatus() == "Safetystatus: PROTECTIVE_STOP"
        with pytest.raises(RuntimeError, match="5s"):
            d.unlockProtectiveStop()
        # A loaded host makes the cell lag the wall clock: wait out 5 s of controller time.
        until_controller_time(emu, t_stop + 5.1)
        d.unlockProtectiveStop()
        until_equal(r.getSafetyMode, 1, 60)
        assert d.safetymode() == "Safetymode: NORMAL"
        log = emu.control.fault_log(since=first)
        assert [e["event"] for e in log] == ["add", "inject", "clear", "remove"]

        fid = emu.control.add_fault(kind="robot_estop")
        until_equal(r.getSafetyMode, 7, 60)  # ROBOT_EMERGENCY_STOP
        until_equal(d.robotmode, "Robotmode: POWER_OFF", 60)
        d.powerOn()
        t_on = now(emu)  # 1 s of controller time later (power-on would have left POWER_OFF by then) ...
        until_controller_time(emu, t_on + 1.0)
        assert d.robotmode() == "Robotmode: POWER_OFF"  # ... it is still refused until released
        emu.control.clear_faults(fid)
        until_equal(d.safetymode, "Safetymode: NORMAL", 60)
        d.powerOn()
        until_equal(d.robotmode, "Robotmode: IDLE", 60)
    finally:
        d.disconnect()
        r.disconnect()
