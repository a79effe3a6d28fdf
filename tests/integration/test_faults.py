"""Faults through the control endpoint of an emulator process, seen by ur_rtde (the real client).

Timing is measured loosely (shared machine): the exact figures are in tests/faults, on the
virtual clock. Two emulator processes serve the module (booted powered off, booted running);
each test starts with no fault active and the arm in its booted state.
"""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from tests.integration.rtde_probe import RTDEProbe

rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")


def lag(emu, r, arm: str = "arm0") -> float:
    """Controller time now minus the newest timestamp ur_rtde holds (median of a few)."""
    out = []
    for _ in range(7):
        ts = r.getTimestamp()
        out.append(emu.control.status()["arms"][arm]["time"] - ts)
        time.sleep(0.03)
    return float(np.median(out))


def start(shared_emulator, *extra: str):
    """One UR10e on a loopback /24 of its own, shared by the module's tests with the same boot
    (see ``shared_emulator``); returns it and its address, no fault active, in the booted state."""
    emu = shared_emulator("--model", "ur10e", "--arms", "1", *extra)
    emu.control.clear_faults()
    arm = emu.control.status()["arms"]["arm0"]
    if "running" in extra and arm["robot_mode"] != "RUNNING" and arm["safety_mode"] == "NORMAL":
        emu.control.power("arm0", "on")  # an earlier test left it powered down or braked
        emu.control.power("arm0", "brake_release")
        wait_for(lambda: emu.control.status()["arms"]["arm0"]["robot_mode"], "RUNNING")
        arm = emu.control.status()["arms"]["arm0"]
    assert (arm["robot_mode"], arm["safety_mode"]) == ("RUNNING" if "running" in extra else "POWER_OFF",
                                                       "NORMAL"), arm
    return emu, emu.endpoints["arm0"]


def test_latency_shifts_the_age_of_ur_rtde_data(shared_emulator):
    emu, host = start(shared_emulator)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        before = lag(emu, r)
        emu.control.add_fault(kind="latency", channel="rtde", direction="from_arm", delay=0.4)
        time.sleep(0.8)
        during = lag(emu, r)
        emu.control.clear_faults()
        time.sleep(0.3)
        after = lag(emu, r)
        assert before < 0.15 and after < 0.15
        assert 0.3 < during - before < 0.6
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
        ts = np.array([x[1] for x in p.packages(0.8)])
        steps = np.round(np.diff(ts) / 0.002).astype(int)
        assert steps.min() >= 1 and (steps > 1).sum() > 20  # gaps in the timestamp sequence
        t0 = r.getTimestamp()
        time.sleep(0.2)
        assert r.getTimestamp() > t0 and r.isConnected()
        f = emu.control.faults()[0]
        assert f["stats"]["dropped"] > 20
    finally:
        p.close()
        r.disconnect()


def test_a_stall_makes_ur_rtde_time_out_then_it_reconnects(shared_emulator):
    emu, host = start(shared_emulator)
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        first = [c["number"] for c in emu.control.fault_connections() if c["channel"] == "rtde"]
        emu.control.add_fault(kind="stall", channel="rtde", duration=3.5)
        # Packages already on the wire when the stall began still arrive: the
        # last one is the reference, not whatever ur_rtde had when we asked.
        time.sleep(0.3)
        t0 = r.getTimestamp()
        deadline = time.monotonic() + 6
        while r.isConnected() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not r.isConnected()  # ur_rtde's reader gave up (2.5 s)
        assert r.getTimestamp() == t0  # nothing arrived while stalled
        time.sleep(1.5)
        r.reconnect()  # ur_rtde 1.6.5 does not reconnect by itself
        time.sleep(0.3)
        assert r.isConnected() and r.getTimestamp() > t0
        now = [c["number"] for c in emu.control.fault_connections() if c["channel"] == "rtde"]
        assert now and now != first  # a new connection
    finally:
        r.disconnect()


def test_a_reset_is_seen_as_a_reset(shared_emulator):
    emu, host = start(shared_emulator)
    d = dashboard_client.DashboardClient(host)
    d.connect()
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    try:
        assert d.robotmode() == "Robotmode: POWER_OFF"
        emu.control.add_fault(kind="disconnect", channel=["dashboard", "rtde"], mode="rst")
        time.sleep(0.3)
        with pytest.raises(RuntimeError, match="reset by peer"):
            d.robotmode()
        assert not r.isConnected()
        s = socket.create_connection((host, 29999), timeout=2)
        s.recv(100)
        emu.control.add_fault(kind="disconnect", channel="dashboard", mode="rst")
        s.settimeout(2)
        with pytest.raises(ConnectionResetError):
            s.sendall(b"robotmode\n")
            time.sleep(0.2)
            s.sendall(b"robotmode\n")
            s.recv(100)
            s.recv(100)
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
        assert wait_for(lambda: r.getTimestamp() > t0 + 1.0, True, 10.0)
        target = [0.3, -1.4, 1.4, -1.6, -1.5, 0.2]
        wait_for(lambda: bool(np.max(np.abs(np.subtract(r.getActualQ(), target))) < 0.01), True, 10.0)
        assert np.max(np.abs(np.subtract(r.getActualQ(), [0.3, -1.4, 1.4, -1.6, -1.5, 0.2]))) < 0.01
        assert r.getRobotMode() == 7 and d.robotmode() == "Robotmode: RUNNING"
        assert d.safetystatus() == "Safetystatus: NORMAL"
        assert emu.control.faults()[0]["stats"]["messages"] > 100
    finally:
        d.disconnect()
        r.disconnect()


def wait_for(fn, want, timeout: float = 5.0):
    end = time.monotonic() + timeout
    while (got := fn()) != want and time.monotonic() < end:
        time.sleep(0.05)
    return got


def test_protective_stop_and_estop_agree_on_every_channel(shared_emulator):
    emu, host = start(shared_emulator, "--boot", "running")
    r = rtde_receive.RTDEReceiveInterface(host, 500.0)
    d = dashboard_client.DashboardClient(host)
    d.connect()
    try:
        first = max((e["seq"] + 1 for e in emu.control.fault_log()), default=0)  # this test's entries
        emu.control.add_fault(kind="protective_stop", code=153, text="Collision detected (injected)")
        t_stop = emu.control.status()["arms"]["arm0"]["time"]  # the lockout runs on the controller's clock
        assert wait_for(r.getSafetyMode, 3) == 3
        bits = r.getSafetyStatusBits()
        assert bits & (1 << 2) and not bits & 1
        assert d.safetymode() == "Safetymode: PROTECTIVE_STOP"
        assert d.safetystatus() == "Safetystatus: PROTECTIVE_STOP"
        with pytest.raises(RuntimeError, match="5s"):
            d.unlockProtectiveStop()
        # A loaded host makes the cell lag the wall clock: wait out 5 s of controller time.
        assert wait_for(lambda: emu.control.status()["arms"]["arm0"]["time"] > t_stop + 5.1, True, 30.0)
        d.unlockProtectiveStop()
        assert wait_for(r.getSafetyMode, 1) == 1 and d.safetymode() == "Safetymode: NORMAL"
        log = emu.control.fault_log(since=first)
        assert [e["event"] for e in log] == ["add", "inject", "clear", "remove"]

        fid = emu.control.add_fault(kind="robot_estop")
        assert wait_for(r.getSafetyMode, 7) == 7  # ROBOT_EMERGENCY_STOP
        assert wait_for(d.robotmode, "Robotmode: POWER_OFF") == "Robotmode: POWER_OFF"
        d.powerOn()
        time.sleep(1.0)
        assert d.robotmode() == "Robotmode: POWER_OFF"  # refused until released
        emu.control.clear_faults(fid)
        assert wait_for(d.safetymode, "Safetymode: NORMAL") == "Safetymode: NORMAL"
        d.powerOn()
        assert wait_for(d.robotmode, "Robotmode: IDLE") == "Robotmode: IDLE"
    finally:
        d.disconnect()
        r.disconnect()
