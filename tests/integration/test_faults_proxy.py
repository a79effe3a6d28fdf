"""``urhil proxy`` in its own process in front of an emulated arm, with ur_rtde as the client."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading

import numpy as np
import pytest
from urhil.emulator.control_client import ControlClient

from tests.integration.emulator_process import SubnetLease
from tests.integration.wait import sees_data_younger_than, until

rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")


@pytest.fixture
def proxy_process():
    procs = []

    def _start(*args: str) -> ControlClient:
        cmd = [sys.executable, "-m", "urhil.cli", "proxy", "--control-port", "0", *args]
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                             env={**os.environ, "PYTHONUNBUFFERED": "1"})
        procs.append(p)
        url = None
        for line in p.stdout:  # type: ignore[union-attr]
            if m := re.match(r"control: (\S+)", line):
                url = m.group(1)
            if line.strip() == "ready":
                break
        assert url, "proxy did not start"
        # Read on what it says: a pipe nobody reads fills up, and a proxy blocked writing its log
        # neither relays nor stops (SIGTERM then waits for ever).
        threading.Thread(target=p.stdout.read, daemon=True).start()  # type: ignore[union-attr]
        return ControlClient(url)

    yield _start
    for p in procs:
        p.terminate()
        assert p.wait(60) == 0  # a hang detector: a loaded host is slow to stop it


def test_ur_rtde_through_the_proxy_with_latency_and_slicing(start_emulator, proxy_process):
    emu = start_emulator("--model", "ur10e", "--arms", "1", "--boot", "running")
    arm = emu.endpoints["arm0"]
    lease = SubnetLease.acquire()  # the proxy's own loopback /24
    PROXY = lease.host(9)
    try:
        _through_the_proxy(emu, arm, PROXY, proxy_process)
    finally:
        lease.release()


def _through_the_proxy(emu, arm: str, PROXY: str, proxy_process) -> None:
    ctl = proxy_process("--upstream", arm, "--listen", PROXY)
    r = rtde_receive.RTDEReceiveInterface(PROXY, 500.0)
    d = dashboard_client.DashboardClient(PROXY)
    d.connect()
    try:
        assert d.robotmode() == "Robotmode: RUNNING"
        sees_data_younger_than(emu, r, 0.3)
        # The proxy has no cell clock: its latency is wall time, which the cell's controller time
        # (slower on a loaded host) cannot measure. What holds on any host: it delays the stream,
        # ur_rtde carries on through delay and slicing, and fresh data is back once it is cleared.
        ctl.add_fault(kind="latency", channel="rtde", direction="from_arm", delay=0.4)
        ctl.add_fault(kind="slice", channel=["rtde", "dashboard"], size=9, variation=8, seed=4)
        until(lambda: ctl.faults()[0]["stats"]["delayed"] > 100, 60, "100 delayed RTDE messages")
        t0 = r.getTimestamp()
        until(lambda: r.getTimestamp() > t0, 60, "ur_rtde's timestamp to advance through the faults")
        assert d.safetymode() == "Safetymode: NORMAL"
        target = [0.3, -1.4, 1.4, -1.6, -1.5, 0.2]
        emu.control.move("arm0", target, v=1.0, a=2.0)
        until(lambda: np.max(np.abs(np.subtract(r.getActualQ(), target))) < 0.01, 60, "the arm at its target")
        kinds = [e["kind"] for e in ctl.fault_log() if e["event"] == "inject"]
        assert kinds == ["latency", "slice"]
        ctl.clear_faults()
        sees_data_younger_than(emu, r, 0.3)
        assert r.isConnected()
        with pytest.raises(Exception, match="not available through the proxy"):
            ctl.add_fault(kind="protective_stop")
    finally:
        d.disconnect()
        r.disconnect()
