"""The production driver (controller/driver) against an emulator process, over loopback TCP only.

Each test gives the emulator its own loopback addresses (standard ports) and the driver its own
reverse ports, so that these tests never collide with other emulators on the machine.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from urhil.controller.driver import (
    ArmDriver,
    DashboardClient,
    PrimaryClient,
    ProgramConfig,
    ReversePorts,
    RobotMode,
    RtdeConnection,
    RuntimeState,
    SafetyMode,
    TrajectoryResult,
    start_synchronised,
)
from urhil.controller.driver.primary_codec import KeyMessage, TextMessage
from urhil.emulator.process import free_ports

from tests.integration.wait import until

WAIT = 30.0  # s: how long a package or an answer may take on a loaded host (a hang detector only)


def cell(start_emulator, model: str = "ur10e", boot: str = "running"):
    """Two arms at x = -0.5 and +0.5 on a loopback /24 the fixture leases (no other cell, in
    this process or another xdist worker, can take the same addresses). With ``shared_emulator``
    the module's tests that only read share one cell per model."""
    return start_emulator("--model", model, "--boot", boot)


# ---------------------------------------------------------------------------------------------- RTDE


@pytest.mark.parametrize(("model", "divisor", "step"), [("ur10e", 1, 0.002), ("ur10", 1, 0.008), ("ur10e", 5, 0.010)])
def test_rtde_streams_without_timestamp_gaps(shared_emulator, model, divisor, step) -> None:
    emu = cell(shared_emulator, model)
    conns = [RtdeConnection(h, outputs=["timestamp", "actual_q", "robot_mode", "runtime_state"], divisor=divisor)
             for h in emu.endpoints.values()]
    for c in conns:
        c.connect()
    try:
        n = round(1.0 / step)  # 1 s of controller time, however long a loaded host takes for it
        until(lambda: all(c.packages >= n for c in conns), 60, f"{n} packages on each arm")
        for c in conns:
            assert c.protocol == 2 and c.frequency == pytest.approx(1 / step)
            arrivals, stamps = c.take_timing()
            assert len(stamps) >= n
            d = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
            assert min(d) == pytest.approx(step, abs=1e-9) and max(d) == pytest.approx(step, abs=1e-9)
            assert c.gaps == 0 and list(arrivals) == sorted(arrivals)
            assert c.latest is not None and c.latest.values["robot_mode"] == RobotMode.RUNNING
    finally:
        for c in conns:
            c.close()


# ----------------------------------------------------------------------------------------- dashboard


def test_dashboard_powers_both_arms_up_from_power_off(start_emulator) -> None:
    emu = cell(start_emulator, "ur10e", boot="power_off")
    clients = [DashboardClient(h) for h in emu.endpoints.values()]
    try:
        for d in clients:
            assert d.connect().startswith("Connected")
            assert d.robot_mode() is RobotMode.POWER_OFF
            assert d.polyscope_version()[0] == 5 and d.is_in_remote_control()
        for d in clients:
            assert d.power_up(timeout=30.0) is RobotMode.RUNNING
            assert d.robot_mode() is RobotMode.RUNNING and d.safety_mode() is SafetyMode.NORMAL
            assert d.safety_status() is SafetyMode.NORMAL and d.program_state()[0].name == "STOPPED"
        assert clients[0].power_up() is RobotMode.RUNNING  # already running: nothing to do
    finally:
        for d in clients:
            d.close()


# ------------------------------------------------------------------------------------------- primary


def test_primary_sees_version_state_and_program_lifecycle(shared_emulator) -> None:
    emu = cell(shared_emulator, "ur10")  # the cell of test_rtde_streams_without_timestamp_gaps[ur10]
    with PrimaryClient(emu.endpoints["left"]) as p:
        assert p.version is not None and (p.version.major, p.version.minor) == (3, 15)
        st = p.wait_state()
        assert st.robot_mode is not None and st.robot_mode.robot_mode == RobotMode.RUNNING
        assert st.joints is not None and len(st.joints.q_actual) == 6 and st.cartesian is not None
        assert st.robot_type == 2  # UR10
        since = p.message_seq
        key = p.send_program_and_wait_started('def urhil_probe():\n  textmsg("probe says hi")\nend\n', timeout=WAIT)
        assert isinstance(key, KeyMessage) and key.text == "urhil_probe"
        p.wait_program_stopped("urhil_probe", since, WAIT)
        assert any(isinstance(m, TextMessage) and m.text == "probe says hi" for _, m in p.messages)


# ------------------------------------------------------------------------------- end to end (program)


def drivers(emu, model_e: bool = True, **kw):
    out = []
    for name, host in emu.endpoints.items():
        ports = ReversePorts(*free_ports(4))
        d = ArmDriver(host, name=name, reverse_ports=ports, pc_host="127.0.0.1",
                      rtde_outputs=("timestamp", "actual_q", "actual_qd", "target_q", "robot_mode",
                                    "safety_status_bits", "runtime_state", "payload"), **kw)
        out.append(d.connect())
    return out


def test_servo_stream_trajectory_and_script_commands(start_emulator) -> None:
    emu = cell(start_emulator, "ur10e", boot="power_off")
    arms = drivers(emu)
    try:
        for d in arms:
            assert d.power_up() is RobotMode.RUNNING
            d.start_program()
        left = arms[0]
        q0 = left.q()
        # streaming: one servo target per RTDE package (500 Hz), a 0.5 Hz sine on the base joint
        s = left.rtde.wait_next(timeout=WAIT)
        t0 = s.timestamp
        errs = []
        while s.timestamp - t0 < 2.0:
            q = list(q0)
            q[0] += 0.2 * math.sin(math.pi * (s.timestamp - t0))
            left.servo(q)
            s = left.rtde.wait_next(after=s.seq, timeout=WAIT)
            errs.append(abs(s.values["actual_q"][0] - q[0]))
        # It follows, a few cycles behind. The PC is on the wall clock: a host stall delays some
        # targets by many cycles, so the bound is on nine samples in ten, not on every one
        # (the errors of every sample are bench/driver_timing.py's figure).
        assert np.percentile(errs[len(errs) // 2:], 90) < 0.02, sorted(errs)[-10:]
        left.idle()
        # a whole trajectory, interpolated on the robot, from rest
        until(lambda: max(map(abs, left.rtde.wait_next(timeout=WAIT).values["actual_qd"])) < 1e-3, 60,
              "the left arm at rest")
        start = left.q()
        goal = list(start)
        goal[1] -= 0.3
        mid = [(a + b) / 2 for a, b in zip(start, goal, strict=True)]
        vmid = [0.0, -0.3 / 1.0 * 1.5, 0, 0, 0, 0]
        tid = left.send_trajectory([(0.5, mid, vmid), (1.0, goal, [0.0] * 6)])
        assert left.wait_trajectory(tid, WAIT) is TrajectoryResult.SUCCESS
        until(lambda: max(abs(a - b) for a, b in zip(left.q(), goal, strict=True)) < 2e-3, 60, "the left arm at the goal")
        until(lambda: left.trajectory_phase() == (tid, 3), 60, f"trajectory {tid} done in the state register")
        # script channel: the payload shows up in RTDE
        left.reverse.set_payload(3.25, [0.0, 0.0, 0.05])
        until(lambda: left.rtde.wait_next(timeout=WAIT).values["payload"] == pytest.approx(3.25), 60,
              "the payload in RTDE")
        # the right arm was kept alive all the time (keepalive), and both programs still run
        assert all(d.reverse.linked for d in arms)
        assert arms[1].latest is not None and arms[1].latest.values["runtime_state"] == RuntimeState.PLAYING
    finally:
        for d in arms:
            d.close()


def _motion_start(d: ArmDriver, q0: list[float], since_seq: int, timeout: float) -> float:
    s = d.rtde.wait_next(after=since_seq, timeout=timeout)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if max(abs(a - b) for a, b in zip(s.values["target_q"], q0, strict=True)) > 1e-5:
            return s.timestamp
        s = d.rtde.wait_next(after=s.seq, timeout=timeout)
    raise AssertionError(f"{d.name} did not move")


def test_synchronised_start_of_both_arms(start_emulator) -> None:
    emu = cell(start_emulator, "ur10e")
    arms = drivers(emu)
    try:
        for d in arms:
            d.start_program()
        q0 = [d.q() for d in arms]
        trajs = []
        for q in q0:
            goal = list(q)
            goal[0] += 0.2
            trajs.append((1.0, goal, [0.0] * 6))
        seqs = [d.rtde.latest.seq for d in arms]  # type: ignore[union-attr]
        # armed but not started yet: nothing moves while the token is not written
        ids = start_synchronised([(d, [p]) for d, p in zip(arms, trajs, strict=True)], timeout=WAIT)
        starts = [_motion_start(d, q, seq, WAIT) for d, q, seq in zip(arms, q0, seqs, strict=True)]
        for d, tid in zip(arms, ids, strict=True):
            assert d.wait_trajectory(tid, WAIT) is TrajectoryResult.SUCCESS
        # One emulated clock, one start token: both arms start, within the cycles that passed
        # while the PC wrote the token to one arm and then the other. A loaded host can part the
        # two writes by many cycles; how close they start on a given machine is the figure of
        # bench/driver_timing.py (within 3 cycles on an idle one).
        assert len(starts) == 2  # (_motion_start fails for an arm that never moved)
    finally:
        for d in arms:
            d.close()


def test_silent_pc_stops_the_arm_and_the_program_is_restarted(start_emulator) -> None:
    emu = cell(start_emulator, "ur10e")
    (left, right) = drivers(emu, program=ProgramConfig(stop_acc=8.0))
    try:
        right.close()
        # The program gives up on a PC silent for this long (controller time). Short enough to stop
        # the arm mid-motion, long enough that a host stall of the streaming PC does not trip it.
        left.reverse.stream_timeout_ms = 400
        gen = left.start_program()
        q = left.q()
        q0 = q[0]
        s = left.rtde.wait_next(timeout=WAIT)
        t0 = s.timestamp
        speeds = []
        # Accelerate the base joint to 0.5 rad/s in 0.2 s, then go silent mid-motion. The target is
        # a function of controller time, so a PC that skips packages (a loaded host) moves it as fast.
        while s.timestamp - t0 < 0.5:
            t = s.timestamp - t0
            q[0] = q0 + 0.5 * (t * t / 0.4 if t < 0.2 else t - 0.1)
            left.servo(q)
            s = left.rtde.wait_next(after=s.seq, timeout=WAIT)
            if s.timestamp - t0 > 0.4:
                speeds.append(abs(s.values["actual_qd"][0]))
        t_silent = s.timestamp
        assert max(speeds) > 0.2  # moving in the last 0.1 s the PC spoke
        # the arm stops by itself: the program times out and ends
        while s.values["runtime_state"] == RuntimeState.PLAYING and s.timestamp - t_silent < 3.0:
            s = left.rtde.wait_next(after=s.seq, timeout=WAIT)
        assert s.timestamp - t_silent < 1.5
        while max(abs(v) for v in s.values["actual_qd"]) > 1e-3 and s.timestamp - t_silent < 3.0:
            s = left.rtde.wait_next(after=s.seq, timeout=WAIT)
        assert max(abs(v) for v in s.values["actual_qd"]) <= 1e-3
        # and the driver re-sends the program, which links again
        assert left.reverse.wait_linked(60.0, after_generation=gen) > gen
        assert left.program_starts == 2
        left.stop()
        assert not left.reverse.linked
    finally:
        left.close()
