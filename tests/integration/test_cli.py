"""``urhil emulate`` as a user runs it."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys

import pytest
from urhil.emulator.config import STANDARD_PORTS
from urhil.emulator.process import SubnetLease

dashboard_client = pytest.importorskip("dashboard_client")


def test_port_offset_mode_serves_every_port_of_every_arm(start_emulator):
    lease = SubnetLease.acquire()  # one address for both arms, of a /24 no other suite uses now
    host = lease.host(5)
    emu = None
    try:
        emu = start_emulator("--host", host, "--arms", "2", "--model", "ur10e")
        for offset in (0, 100):
            for port in STANDARD_PORTS.values():
                with socket.create_connection((host, port + offset), timeout=10):
                    pass
        # ur_rtde's dashboard client may name the port: the second arm answers on 30099.
        d = dashboard_client.DashboardClient(host, 30099)
        d.connect()
        assert d.robotmode() == "Robotmode: POWER_OFF"
        d.disconnect()
    finally:
        if emu is not None:
            emu.stop()  # before the lease goes: the /24 is ours while the emulator serves it
        lease.release()  # (how fast the emulator is ready is bench/start_ready.py's figure)


def test_ctrl_c_stops_cleanly(start_emulator):
    emu = start_emulator()
    emu.proc.send_signal(signal.SIGINT)
    assert emu.proc.wait(60) == 0
    assert any(line.strip() == "stopped" for line in emu.lines)
    with pytest.raises(OSError):
        socket.create_connection((emu.endpoints["left"], 30004), timeout=1).close()


def test_bad_config_is_a_clear_error_not_a_traceback(tmp_path):
    f = tmp_path / "cell.yaml"
    f.write_text("arms:\n  - {host: 192.0.2.1}\n")
    r = subprocess.run([sys.executable, "-m", "urhil.cli", "emulate", "--config", str(f)],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2
    assert "not a loopback address" in r.stderr and "Traceback" not in r.stderr
