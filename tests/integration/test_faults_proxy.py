"""``urhil proxy`` in its own process in front of an emulated arm, with ur_rtde as the client."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from urhil.emulator.control_client import ControlClient

from tests.integration.emulator_process import SubnetLease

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
        return ControlClient(url)

    yield _start
    for p in procs:
        p.terminate()
        assert p.wait(10) == 0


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
        t0 = r.getTimestamp()
        time.sleep(0.3)
        assert r.getTimestamp() > t0

        def lag() -> float:
            return float(np.median([emu.control.status()["arms"]["arm0"]["time"] - r.getTimestamp()
                                    for _ in range(7)]))

        before = lag()
        ctl.add_fault(kind="latency", channel="rtde", direction="from_arm", delay=0.4)
        ctl.add_fault(kind="slice", channel=["rtde", "dashboard"], size=9, variation=8, seed=4)
        time.sleep(0.8)
        assert 0.3 < lag() - before < 0.6
        assert d.safetymode() == "Safetymode: NORMAL"
        emu.control.move("arm0", [0.3, -1.4, 1.4, -1.6, -1.5, 0.2], v=1.0, a=2.0)
        time.sleep(2.5)
        assert np.max(np.abs(np.subtract(r.getActualQ(), [0.3, -1.4, 1.4, -1.6, -1.5, 0.2]))) < 0.01
        kinds = [e["kind"] for e in ctl.fault_log() if e["event"] == "inject"]
        assert kinds == ["latency", "slice"]
        ctl.clear_faults()
        time.sleep(0.3)
        assert lag() < 0.15
        with pytest.raises(Exception, match="not available through the proxy"):
            ctl.add_fault(kind="protective_stop")
    finally:
        d.disconnect()
        r.disconnect()
