"""ur_rtde's RTDEControlInterface, unmodified, against both arms of an emulated cell.

Its ~1200-line control script is uploaded over 30003 and run by the emulator's URScript
interpreter; every command goes through the RTDE register protocol of that script. One cell
per model serves both tests (the upload is the costly part); each test starts from a checked
state: both scripts running, both arms RUNNING and NORMAL.

Real time (ur_rtde is no lockstep client): every check waits on the condition (with a deadline
a loaded host never reaches) and compares what the cell's own cycles show (the RTDE target
against the commands, the joints against the target), never a wall-clock interval.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from urhil.models.kinematics import fk, matrix_to_pose, pose_to_matrix
from urhil.models.params import get_params

from tests.integration.conftest import node_failed

rtde_control = pytest.importorskip("rtde_control")
rtde_receive = pytest.importorskip("rtde_receive")
dashboard_client = pytest.importorskip("dashboard_client")

HOME = [0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
POSES = {"left": [0.3, -1.4, 1.4, -1.6, -1.5, 0.2], "right": [-0.3, -1.7, 1.6, -1.4, -1.6, -0.2]}


def wait_until(predicate, timeout: float = 30.0) -> bool:
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def close(a, b, tol):
    return float(np.max(np.abs(np.subtract(a, b)))) < tol


class Cell:
    """An emulated cell booted running, with ur_rtde's control and receive interfaces on both arms
    (constructing a control interface uploads and starts its script: the costly part)."""

    def __init__(self, emu, model: str) -> None:
        self.emu, self.model = emu, model
        self.rate = 500.0 if model == "ur10e" else 125.0
        self.ctrl = {arm: rtde_control.RTDEControlInterface(h) for arm, h in emu.endpoints.items()}
        self.recv = {arm: rtde_receive.RTDEReceiveInterface(h, self.rate) for arm, h in emu.endpoints.items()}

    def ready(self) -> bool:
        """What every test starts from: both scripts running, both arms running and not stopped."""
        if self.emu.proc.poll() is not None:
            return False
        status = self.emu.control.status()["arms"]
        return all(c.isConnected() and c.isProgramRunning() for c in self.ctrl.values()) and all(
            r.isConnected() and status[arm]["robot_mode"] == "RUNNING" and status[arm]["safety_mode"] == "NORMAL"
            for arm, r in self.recv.items())

    def close(self) -> None:
        for c in self.ctrl.values():
            c.disconnect()
        for r in self.recv.values():
            r.disconnect()


@pytest.fixture(scope="module", params=["ur10e", "ur10"])
def _cells(request, emulator_pool):
    """One cell per model for the module's tests; ``cell`` checks it before each test."""
    args = ("--model", request.param, "--boot", "running")
    holder: dict[str, Cell] = {}
    yield request.param, args, holder
    if "cell" in holder:
        holder.pop("cell").close()


@pytest.fixture
def cell(request, _cells, emulator_pool):
    model, args, holder = _cells
    c = holder.get("cell")
    if c is not None and not c.ready():  # a state no test may start from: begin anew
        holder.pop("cell").close()
        emulator_pool.drop(args)
        c = None
    if c is None:
        c = holder["cell"] = Cell(emulator_pool.get(args), model)
    assert c.ready()
    yield c.emu, c.model, c.rate, c.ctrl, c.recv
    if node_failed(request.node):  # the next test gets a fresh process
        holder.pop("cell").close()
        emulator_pool.drop(args)


def test_moves_ik_and_servo_tracking_on_both_arms(cell):
    emu, model, rate, ctrl, recv = cell
    params = get_params(model)
    for arm, c in ctrl.items():
        assert c.isProgramRunning()
        assert c.moveJ(POSES[arm], 1.0, 1.4)
        assert close(recv[arm].getActualQ(), POSES[arm], 2e-3)

        pose = recv[arm].getActualTCPPose()
        assert close(pose, matrix_to_pose(fk(params, recv[arm].getActualQ())), 1e-6)
        q_ik = c.getInverseKinematics(pose)
        assert np.allclose(pose_to_matrix(matrix_to_pose(fk(params, q_ik))), pose_to_matrix(pose), atol=1e-6)

        up = list(pose)
        up[2] += 0.08
        assert c.moveL(up, 0.25, 1.2)
        assert close(recv[arm].getActualTCPPose()[:3], up[:3], 2e-3)

        target = list(pose)
        target[1] += 0.05
        assert c.moveJ_IK(target, 1.0, 1.4)
        assert close(recv[arm].getActualTCPPose()[:3], target[:3], 2e-3)

        assert c.speedJ([0.2, 0, 0, 0, 0, 0], 1.0, 0.0)
        assert wait_until(lambda r=recv[arm]: abs(r.getActualQd()[0] - 0.2) < 0.02)
        c.speedStop(2.0)
        assert wait_until(lambda r=recv[arm]: close(r.getActualQd(), [0] * 6, 1e-3))

        # stopJ ends an asynchronous move part-way (a slow one: 3 s of motion).
        assert c.moveJ(HOME, 0.1, 1.0, True)
        assert wait_until(lambda r=recv[arm]: max(abs(v) for v in r.getActualQd()) > 0.05)
        c.stopJ(2.0)
        assert wait_until(lambda r=recv[arm]: close(r.getActualQd(), [0] * 6, 1e-3))
        assert not close(recv[arm].getActualQ(), HOME, 0.05)
        assert c.moveJ(POSES[arm], 1.0, 1.4)

    # servoJ at the arm's rate for 4 s (two periods), both arms, joint 0 tracking a sine and joint 3
    # its opposite. Each RTDE package shows the servo target of its cycle and the joints: the target
    # holds the commanded offsets (joint 3 mirroring joint 0 in every cycle, exactly), the sine
    # followed both ways, the joints tracking the target. How far the target gets toward the sine's
    # peaks and how closely the joints follow it depend on the stream's pace, which a loaded host
    # sets (idle: +-0.2 rad of the 0.25, 1.6-1.9 mrad median; 5-fold loaded: +-0.09 rad, 19 mrad).
    dt = 1.0 / rate
    q0 = {arm: recv[arm].getActualQ() for arm in ctrl}
    samples: dict[str, list[tuple[list[float], list[float]]]] = {arm: [] for arm in ctrl}
    n = int(4.0 / dt)
    for i in range(n):
        t_start = ctrl["left"].initPeriod()
        s = 0.25 * math.sin(2 * math.pi * 0.5 * i * dt)
        for arm, c in ctrl.items():
            q = list(q0[arm])
            q[0] += s
            q[3] -= s
            c.servoJ(q, 0.5, 0.5, dt, 0.1, 300)
        if i % 5 == 0 and i > rate:  # after a second: the servo filter starts from the last target
            for arm in ctrl:
                samples[arm].append((recv[arm].getTargetQ(), recv[arm].getActualQ()))
        ctrl["left"].waitPeriod(t_start)
    for c in ctrl.values():
        c.servoStop()
    for arm, got in samples.items():
        target = np.array([t for t, _ in got]) - q0[arm]
        actual = np.array([a for _, a in got]) - q0[arm]
        mirror = np.abs(target[:, 0] + target[:, 3])
        track = np.abs(actual[:, 0] - target[:, 0])
        print(f"{model} {arm}: servoJ target joint 0 {target[:, 0].min():.3f}..{target[:, 0].max():.3f} rad, "
              f"joint 3 mirror error max {mirror.max() * 1e6:.2f} urad; joints vs target median "
              f"{np.median(track) * 1e3:.2f} mrad, max {track.max() * 1e3:.2f} mrad over {len(got)} samples")
        assert target[:, 0].max() > 0.02 and target[:, 0].min() < -0.02, f"{arm}: the sine not followed"
        assert mirror.max() < 1e-5, f"{arm}: the servo target is not the commanded one"
        assert np.median(track) < 0.05, f"{arm}: the joints do not track the servo target"
    for arm in ctrl:
        assert wait_until(lambda r=recv[arm]: close(r.getActualQd(), [0] * 6, 5e-3))


def test_protective_stop_unlock_reupload_and_reconnect(cell):
    emu, model, rate, ctrl, recv = cell
    left = ctrl["left"]
    assert left.triggerProtectiveStop()
    assert wait_until(recv["left"].isProtectiveStopped)
    assert recv["left"].getSafetyMode() == 3
    assert not recv["right"].isProtectiveStopped()  # the other arm is untouched
    assert ctrl["right"].isProgramRunning()
    t_stop = recv["left"].getTimestamp()
    dash = dashboard_client.DashboardClient(emu.endpoints["left"])
    dash.connect()
    # within the 5 s lockout of controller time (a loaded host's cell lags the wall clock; a test
    # process stalled past the lockout could not tell, and says so)
    early = recv["left"].getTimestamp() < t_stop + 4.0
    if early:
        with pytest.raises(RuntimeError):
            dash.unlockProtectiveStop()
    else:
        print("the test reached the unlock after the lockout: its refusal not checked")
    assert wait_until(lambda: recv["left"].getTimestamp() > t_stop + 5.1, 30.0)
    dash.unlockProtectiveStop()
    dash.disconnect()
    assert wait_until(lambda: not recv["left"].isProtectiveStopped())
    assert left.reuploadScript()
    assert wait_until(left.isProgramRunning)
    assert left.moveJ(POSES["left"], 1.0, 1.4)

    # Disconnect and reconnect: the script keeps running; a new interface takes over.
    left.disconnect()
    assert left.reconnect()
    assert left.isProgramRunning()
    assert left.moveJ(HOME, 1.0, 1.4)
    assert close(recv["left"].getActualQ(), HOME, 2e-3)
