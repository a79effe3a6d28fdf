"""ur_rtde's DashboardClient against an emulated cell: power, brakes, modes, protective stop."""

from __future__ import annotations

import pytest

from tests.integration.wait import until, until_controller_time

dashboard_client = pytest.importorskip("dashboard_client")

INTO_THE_OTHER_ARM = [0.0, -0.5, 0.5, -1.57, -1.57, 0.0]


def wait_for(fn, expected: str, timeout: float = 60.0) -> str:
    """``fn()``'s first answer that contains ``expected``."""
    def answer() -> str:
        got = fn()
        return got if expected in got else ""
    return until(answer, timeout, f"an answer with {expected!r}")


@pytest.mark.parametrize("model", ["ur10", "ur10e"])
def test_power_on_brake_release_and_a_collision_stop(start_emulator, model):
    emu = start_emulator("--model", model)
    dash = {}
    for arm, host in emu.endpoints.items():
        d = dashboard_client.DashboardClient(host)
        d.connect()
        dash[arm] = d
    try:
        for d in dash.values():
            assert d.robotmode() == "Robotmode: POWER_OFF"
            assert d.safetymode() == "Safetymode: NORMAL"
            version = d.polyscopeVersion()
            assert version == ("5.15.0.114234" if model == "ur10e" else "3.15.8.106339")
            if model == "ur10e":
                assert d.isInRemoteControl() is True
                serial = d.getSerialNumber()
                assert serial.isdigit() and serial.startswith("20")
            assert d.programState().startswith("STOPPED")
            d.powerOn()
        for d in dash.values():
            assert wait_for(d.robotmode, "IDLE") == "Robotmode: IDLE"
            d.brakeRelease()
        for d in dash.values():
            assert wait_for(d.robotmode, "RUNNING") == "Robotmode: RUNNING"

        emu.control.move("left", INTO_THE_OTHER_ARM, v=0.5, a=1.0)
        got = wait_for(dash["left"].safetymode, "PROTECTIVE_STOP")
        t_stop = emu.control.status()["arms"]["left"]["time"]  # the lockout runs on the controller's clock
        assert got == "Safetymode: PROTECTIVE_STOP"
        # The struck arm detects the collision too.
        assert wait_for(dash["right"].safetymode, "PROTECTIVE_STOP") == "Safetymode: PROTECTIVE_STOP"
        with pytest.raises(RuntimeError, match="5s"):
            dash["left"].unlockProtectiveStop()
        assert dash["left"].safetymode() == "Safetymode: PROTECTIVE_STOP"
        # A loaded host makes the cell lag the wall clock: wait out 5 s of controller time.
        until_controller_time(emu, t_stop + 5.1, "left")
        for d in dash.values():
            d.unlockProtectiveStop()
            assert d.safetymode() == "Safetymode: NORMAL"
            assert d.robotmode() == "Robotmode: RUNNING"
        # Recovered: the left arm can move back home (and gets there without another stop).
        home = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
        emu.control.move("left", home, v=0.5, a=1.0)

        def home_reached() -> bool:
            left = emu.control.status()["arms"]["left"]
            return left["motion_done"] and max(abs(a - b) for a, b in zip(left["q_actual"], home, strict=True)) < 2e-3
        until(home_reached, 60, "the left arm back home")
        assert dash["left"].safetymode() == "Safetymode: NORMAL"
    finally:
        for d in dash.values():
            d.disconnect()
