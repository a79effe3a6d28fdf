"""The HIL suite: runs against an emulated cell by default and unchanged against real arms
(``--ur-left IP --ur-right IP``). It uses nothing but the wire and the plugin's fixtures."""

from __future__ import annotations

import time

import pytest
from urhil.controller.driver import DashboardClient, PrimaryClient, RtdeConnection

rtde_receive = pytest.importorskip("rtde_receive")
rtde_control = pytest.importorskip("rtde_control")


def wait_for(predicate, timeout: float = 30.0) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.05)
    return True


def test_every_arm_answers_on_every_interface(ur_cell):
    for arm in ur_cell.arms.values():
        dash = DashboardClient(arm.host)
        dash.connect()
        version = dash.polyscope_version()
        assert version[0] in (3, 5)
        dash.close()
        primary = PrimaryClient(arm.host)
        primary.connect()
        assert wait_for(lambda p=primary: p.version is not None and p.state is not None, 60)
        assert primary.version.major == version[0]
        primary.close()
        r = rtde_receive.RTDEReceiveInterface(arm.host)
        assert len(r.getActualQ()) == 6
        assert r.getTimestamp() > 0
        r.disconnect()


def test_the_rtde_stream_has_no_gaps(ur_cell):
    conns = [RtdeConnection(arm.host, outputs=["timestamp", "actual_q", "robot_mode"]) for arm in ur_cell.arms.values()]
    for conn in conns:
        conn.connect()
    # One second of each controller's packages, however long it takes here.
    assert wait_for(lambda: all(c.packages >= round(c.frequency) for c in conns), 60)
    for conn in conns:
        conn.close()
        assert conn.gaps == 0


@pytest.mark.needs_motion
def test_power_up_and_a_small_joint_move(ur_cell):
    for arm in ur_cell.arms.values():
        dash = DashboardClient(arm.host)
        dash.connect()
        dash.power_up(timeout=60)
        dash.close()
    for arm in ur_cell.arms.values():
        c = rtde_control.RTDEControlInterface(arm.host)
        r = rtde_receive.RTDEReceiveInterface(arm.host)
        q0 = r.getActualQ()
        q1 = list(q0)
        q1[5] += 0.1  # wrist 3 only: safe on a real cell
        speed = 1.05 * ur_cell.speed_cap
        assert c.moveJ(q1, speed, 1.4 * ur_cell.speed_cap)
        assert wait_for(lambda r=r, q1=q1: abs(r.getActualQ()[5] - q1[5]) < 2e-3, 60)  # (r's newest state)
        assert c.moveJ(q0, speed, 1.4 * ur_cell.speed_cap)
        c.stopScript()
        c.disconnect()
        r.disconnect()


@pytest.mark.needs_safety_faults
def test_protective_stop_is_reported_and_unlocks_after_5_s(ur_cell, ur_faults):
    left = ur_cell.arms["left"]
    dash = DashboardClient(left.host)
    dash.connect()
    dash.power_up(timeout=60)
    r = rtde_receive.RTDEReceiveInterface(left.host)
    ur_faults.add(kind="protective_stop", arm="left")
    assert wait_for(lambda: dash.safety_mode().name == "PROTECTIVE_STOP", 60)
    t_stop = r.getTimestamp()  # the lockout runs on the controller's clock (a loaded host lags)
    with pytest.raises(Exception):  # noqa: B017 - the refusal's type is the driver's business
        dash.unlock_protective_stop()
    assert wait_for(lambda: r.getTimestamp() > t_stop + 5.1, 120)
    r.disconnect()
    dash.unlock_protective_stop()
    assert wait_for(lambda: dash.safety_mode().name == "NORMAL", 60)
    dash.close()


def test_a_stalled_rtde_link_times_ur_rtde_out_and_it_reconnects(ur_cell, ur_faults):
    left = ur_cell.arms["left"]
    ur_faults.add(kind="stall", arm="left", channel="rtde")  # the proxy, on real arms: first
    ur_faults.clear()
    r = rtde_receive.RTDEReceiveInterface(left.host)
    assert r.isConnected()
    ur_faults.add(kind="stall", arm="left", channel="rtde")  # until cleared
    assert wait_for(lambda: not r.isConnected(), 60)  # its reader gives up after ~2.5 s
    ur_faults.clear()
    assert r.reconnect()
    t0 = r.getTimestamp()
    assert wait_for(lambda: r.getTimestamp() > t0, 60)
    r.disconnect()


@pytest.mark.emulated_only
def test_physics_is_the_truth_behind_the_wire(ur_cell):
    arm = ur_cell.arms["left"]
    r = rtde_receive.RTDEReceiveInterface(arm.host)
    t, q = r.getTimestamp(), r.getActualQ()
    r.disconnect()
    trace = dict(ur_cell.control.trace("left", since=t - 0.01))
    assert trace.get(t) == q
